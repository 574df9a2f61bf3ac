"""The simulator process: the plant behind one MAVLink HIL link per vehicle, in lockstep.

    python -m simulator.process.hil_server --config world.json [--out DIR] [--no-gate] [--speed X]
                                           [--hil-token HEX] [--live-port PORT]

Links (PX4 SITL conventions, /work/shared sitl design): the simulator listens on TCP
host:port_i (default 127.0.0.1:4560 + i) for vehicle i = 0, 1 and serves one autopilot on
each; MAVLink 2, sent with srcSystem = i + 1, srcComponent = 25 (MAV_COMP_ID_USER1, the
simulated hardware); TCP_NODELAY. ``time_usec`` = 2000 k of step k is the only clock.
With a per-run token (``--hil-token`` or the environment variable SLUNG_HIL_TOKEN) a port is
served only to a connection whose first frame is AUTH_KEY carrying it (``contract.hil``
handshake, ``simulator/process/hil_gate.py``); without one, to the first connection. Every
other connection, during the start and the run, is closed at once, counted in the summary
("refused", by reason) and logged rate-limited; the run goes on. Each link is read at most
``hil_link.RECV_BYTES`` per poll.

Start gate: after both connections are accepted (within ``start_timeout_s``), the simulator
waits until each autopilot reports ready on its HIL link by a HEARTBEAT whose base_mode has
MAV_MODE_FLAG_SAFETY_ARMED (128) set: the autopilot sends it when it is armed and its mission
is started, or at once in serve mode. Only then is step 0 sent. ``--no-gate`` sends step 0 as
soon as both links are up. Commands received during the gate (below) apply before step 0.

Lockstep, per step k (the order of ``ground_station/inprocess/runner.py``):
 1. per vehicle, one write holding HIL_STATE_QUATERNION (truth at t_k, only if the vehicle asked
    for message 115 with MAV_CMD_SET_MESSAGE_INTERVAL), HIL_GPS (when the GNSS sample is due,
    10 Hz) and last HIL_SENSOR (every step; fields_updated: IMU 0x3F every step, magnetometer
    0x1C0 every 5th, barometer 0x1A00 every 10th). HIL_SENSOR closes the step's messages.
 2. the simulator reads each link until it holds HIL_ACTUATOR_CONTROLS with time_usec = t_k and
    flags bit 0 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP): one reply per HIL_SENSOR. Messages that
    precede it on the link are handled in order first: COMMAND_LONG (target 25) of
    MAV_CMD_INJECT_FAILURE (param1 101 motor, param2 5 slow / 0 ok / 1 off, param3 motor 1..8
    or 0 = all, param4 speed-loss fraction [0, 1]) -> ``plant.set_rotor_health``,
    MAV_CMD_USER_1 (param1 payload mass [kg], contract.hil MASS_MIN_KG..MASS_MAX_KG) -> ``plant.set_payload_mass``,
    MAV_CMD_SET_MESSAGE_INTERVAL (param1 115, param2 interval [us], -1 off); each is answered at
    once with COMMAND_ACK (ACCEPTED, DENIED for bad values, UNSUPPORTED otherwise, with a log
    line). Messages after the reply belong to the next step. Stale or non-lockstep replies are
    dropped with a log line; so are garbage bytes and corrupted frames (the parser resyncs).
 3. every 5th step one truth row (``simulator.process.truth_log``), then the plant integrates to t_{k+1}.
The run ends after ``duration_s`` (the replies to the last HIL_SENSOR, at t = duration, are
awaited; the plant does not step past it), on SIGINT/SIGTERM, or when a link is lost.

Details: float32 command params are read as the shortest decimal that rounds to them (0.15f ->
0.15, ``contract.hil.f32_decimal``; the in-process runner applies the same values); a frame
start that stays incomplete for STALL_S while its link is quiet is taken as a false start and
rescanned; one TCP write per vehicle and step.

Exit status (``contract/exit_codes.py``): 0 duration reached or signal; 1 internal error; 2 bad world file or options;
3 start failed (port in use, no connection or no ready heartbeat within start_timeout_s);
4 link lost (no reply within link_timeout_s, link closed); 5 plant state non-finite. The reason
is the last log line and, with ``--out``, in simulator_summary.json (steps, wall and CPU time,
real-time factor, reason, accepted events, dropped input, refused connections, the truth rows written
and their last stamp, the outputs that could not be completed) beside truth.csv, truth.ulg and
truth_columns.txt, which are streamed as the run goes (``truth_log.py``): a stop only flushes the
last batch, and an output that cannot be completed turns exit 0 into 1 with its name in the reason.
``--live-port`` (or SLUNG_LIVE_PORT) serves a Foxglove live view of the truth on 127.0.0.1
(``live_view.py``). Log: one line per notable event on stderr, prefix ``[simulator]``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import time
from pathlib import Path

import numpy as np

from contract import hil
from contract.exit_codes import EXIT_INTERNAL, EXIT_LINK_LOST, EXIT_OK, EXIT_PLANT, EXIT_START, EXIT_USAGE, exit_now
from contract.ports import HIL_PORT_BASE
from contract.hil import (FAILURE_OFF, FAILURE_OK, FAILURE_SLOW, FAILURE_UNIT_SYSTEM_MOTOR, LOCKSTEP, MASS_MAX_KG,
                          MASS_MIN_KG, SIM_COMPONENT, mavlink)
from contract.step_trace import StepTrace
from contract.timing import DECIMATION
from simulator.plant.geodesy import ned_to_geodetic
from simulator.process.hil_codec import encode_hil_gps, encode_hil_sensor_pair
from simulator.process.hil_gate import PortGate
from simulator.process.hil_link import MAX_BAD_DATA_LINES, STALL_S, Link, Reply, RunEnd, controls_to_speeds, log
from simulator.process.truth_log import TruthLog
from contract.output_budget import limit_from_env
from contract.foxglove_scene import LIVE_PORT_ENV
from simulator.plant.world import World
from simulator.plant.world_config import (WorldConfig, WorldConfigError, build_world, load_world_config,
                                    parse_world_config, world_truth)

ARMED = hil.READY_FLAG
# the lockstep loop's phases, timed per step (simulator_summary.json "wall_us_per_step")
PHASES = ("sense_encode", "send", "wait_replies", "decode_log_step")
SPIN_S = 200e-6  # s, default: poll the links this long (yielding the CPU) before sleeping in poll()
G_MG = 9.80665 / 1000.0  # m/s^2 per milli-g (HIL_STATE_QUATERNION accelerations)
GATE_EVERY = 50  # steps (0.1 s simulated): how often the lockstep loop refuses connections waiting on its ports


# ---------------------------------------------------------------------- the simulator
class HilServer:
    """The lockstep loop around one World: ``listen``, ``accept``, ``wait_ready``, ``run``."""

    def __init__(self, cfg: WorldConfig, out_dir: Path | None, gate: bool = True, spin_s: float = SPIN_S,
                 token: str | None = None, live_port: int | None = None):
        self.cfg, self.out_dir, self.gate = cfg, out_dir, gate
        self.token = token  # contract.hil handshake token (None: the first connection is served)
        self.port_gates: list[PortGate] = []
        self.spin_s = spin_s  # s of polling before sleeping on a reply (0: sleep at once)
        self.world = self.truth_log = self.live = None
        self.live_port = live_port
        self.links: list[Link] = []
        self.listeners: list[socket.socket] = []
        self.events: list[dict] = []
        self.k = 0
        self.dt = world_truth(cfg).dt  # s, plant step
        self.loop_start = None  # perf_counter() when step 0 was sent
        self.phase_s = [0.0, 0.0, 0.0, 0.0]  # s of wall time: PHASES of the lockstep loop
        self.trace = StepTrace.from_env("simulator")  # benchmarks/trace_sitl.py (off by default)
        self.slot_s = [0.0] * DECIMATION  # s of wall time of whole steps, by k mod 5 (0: formation step)
        self.slot_n = [0] * DECIMATION

    # ------------------------------------------------------------ start
    def listen(self) -> None:
        host = self.cfg.host
        for i, port in enumerate(self.cfg.ports):
            try:
                self.listeners.append(socket.create_server((host, port), backlog=8))
            except OSError as e:
                raise RunEnd(EXIT_START, f"vehicle {i + 1}: cannot listen on {host}:{port} "
                                         f"({e.strerror or e})") from None
            self.port_gates.append(PortGate(i, self.listeners[-1], self.token, log=log))
        log("listening on " + ", ".join(f"{host}:{p} (vehicle {i + 1})" for i, p in enumerate(self.cfg.ports))
            + ("; autopilots must present the run's token (AUTH_KEY)" if self.token else ""))

    def build(self) -> None:
        t0 = time.perf_counter()
        self.world, trim = build_world(self.cfg)
        self.plant = self.world.plant
        self.live = live_view(self.live_port)  # --live-port: Foxglove view of the truth (live_view.py)
        self.truth_log = TruthLog(self.plant.truth, self.out_dir, live=self.live,  # streamed from the first row
                                  limit=limit_from_env())  # a served session's size limit (output_budget.py)
        # compile (or load from cache) the numba cores before the lockstep loop: a scratch copy
        scratch = World(self.plant.truth, trim.state, trim.rotor_cmd, seed=0)
        scratch.sense()
        scratch.step(trim.rotor_cmd)
        log(f"world built in {time.perf_counter() - t0:.2f} s: seed {self.cfg.seed}, payload "
            f"{self.cfg.payload_mass_kg:g} kg, trim residual {trim.max_acceleration:.1e}, duration "
            + ("until a signal" if self.cfg.duration_s is None else f"{self.cfg.duration_s:g} s"))

    def accept(self, deadline: float) -> None:
        """One autopilot per port (``hil_gate.PortGate``: the token's handshake, if any); the
        ports stay open so that later connections are refused, not queued."""
        links: list = [None, None]
        gates = self.port_gates
        while True:
            now = time.monotonic()
            for g in gates:
                if links[g.index] is None and (got := g.poll(now)) is not None:
                    conn, peer, first = got
                    links[g.index] = link = Link(g.index, conn, peer, self.cfg.link_timeout_s)
                    log(f"{link.name}: autopilot connected from {peer[0]}:{peer[1]}"
                        + (" (token accepted)" if self.token else ""))
                    link.feed(first)
                elif links[g.index] is not None:
                    g.poll(now)  # refuse a second connection while waiting for the other port
            waiting = [g for g in gates if links[g.index] is None]
            if not waiting:
                break
            left = deadline - now
            if left <= 0:
                raise RunEnd(EXIT_START, "; ".join(
                    f"vehicle {g.index + 1}: no autopilot connected to {self.cfg.host}:{self.cfg.ports[g.index]} "
                    f"within {self.cfg.start_timeout_s:g} s"
                    + (f" ({g.n_refused()} connection(s) refused: {', '.join(sorted(g.refused))})"
                       if g.refused else "") for g in waiting))
            hs = [d for g in gates if (d := g.next_deadline()) is not None]
            wait = min([left] + [max(0.0, d - now) + 1e-3 for d in hs])
            select.select([s for g in gates for s in g.sockets()], [], [], wait)
        self.links = links

    def refuse_late(self) -> None:
        """Accept and close whatever waits on the served ports (counted, logged rate-limited)."""
        for g in self.port_gates:
            g.poll()

    def wait_ready(self, deadline: float) -> None:
        """The start gate: each autopilot's HEARTBEAT with MAV_MODE_FLAG_SAFETY_ARMED."""
        socks = {l.sock: l for l in self.links}
        listeners = [g.listener for g in self.port_gates]
        while True:
            for link in self.links:
                self._drain(link, None)
            waiting = [l for l in self.links if not l.ready]
            if not waiting:
                return
            left = deadline - time.monotonic()
            if left <= 0:
                raise RunEnd(EXIT_START, "; ".join(
                    f"{l.name}: connected, but no HEARTBEAT with MAV_MODE_FLAG_SAFETY_ARMED within "
                    f"{self.cfg.start_timeout_s:g} s (autopilot not armed or mission not started; "
                    f"--no-gate starts without it)" for l in waiting))
            ready, _, _ = select.select(list(socks) + listeners, [], [], left)
            for s in ready:
                if s in socks:
                    socks[s].receive()
                else:
                    self.refuse_late()

    # ------------------------------------------------------------ inbound messages
    def _drain(self, link: Link, t_usec):
        """Handle ``link``'s queued messages in order up to its reply for ``t_usec`` (returned;
        None if not there yet). Later messages stay queued for the next step."""
        inbox = link.inbox
        while inbox:
            m = inbox.popleft()
            tp = type(m)
            if tp is Reply:  # HIL_ACTUATOR_CONTROLS (the link makes every one a Reply)
                if m.time_usec == t_usec and m.flags & LOCKSTEP:
                    return m
                self._drop_reply(link, m, t_usec)
            elif tp is mavlink.MAVLink_command_long_message:
                self._command(link, m)
            elif tp is mavlink.MAVLink_heartbeat_message:
                if m.base_mode & ARMED and not link.ready:
                    link.ready = True
                    log(f"{link.name}: ready (armed HEARTBEAT from {m.get_srcSystem()}/{m.get_srcComponent()})")
            else:
                link.note(m.get_type(), f"ignoring {m.get_type()} on the HIL link")
        return None

    def _drop_reply(self, link: Link, m, t_usec) -> None:
        if t_usec is None:
            link.note("early", f"dropped HIL_ACTUATOR_CONTROLS at time_usec {m.time_usec} before step 0")
        elif not m.flags & LOCKSTEP:
            link.note("nolockstep", f"dropped HIL_ACTUATOR_CONTROLS without the lockstep flag (flags {m.flags})")
        elif m.time_usec < t_usec:
            link.note("stale", f"dropped a stale HIL_ACTUATOR_CONTROLS (time_usec {m.time_usec}, "
                               f"expected {t_usec}: one reply per HIL_SENSOR)", MAX_BAD_DATA_LINES)
        else:
            link.note("future", f"dropped HIL_ACTUATOR_CONTROLS for time_usec {m.time_usec}, ahead of "
                                f"the simulator's {t_usec}", MAX_BAD_DATA_LINES)

    def _command(self, link: Link, m) -> None:
        i = link.index
        if m.target_system not in (0, i + 1) or m.target_component not in (0, SIM_COMPONENT):
            link.note("target", f"ignoring COMMAND_LONG {m.command} addressed to {m.target_system}/"
                                f"{m.target_component} (the simulator is {i + 1}/{SIM_COMPONENT} on this link)")
            return
        if m.command == hil.CMD_INJECT_FAILURE:
            result, text = self._fault(i, m)
        elif m.command == hil.CMD_PAYLOAD_MASS:
            result, text = self._payload_mass(m)
        elif m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result, text = self._interval(link, m)
        else:
            result, text = mavlink.MAV_RESULT_UNSUPPORTED, f"COMMAND_LONG {m.command} not supported by the simulator"
        t = self.k * self.dt
        if result == mavlink.MAV_RESULT_ACCEPTED:
            self.events.append({"t_s": t, "step": self.k, "vehicle": i + 1, "text": text})
        log(f"t = {t:.3f} s, {link.name}: {text} -> {mavlink.enums['MAV_RESULT'][result].name}")
        ack = hil.command_ack_payload(m.command, result, m.get_srcSystem(), m.get_srcComponent())
        link.send(link.framer.frame(hil.COMMAND_ACK, ack))

    def _fault(self, i: int, m):
        unit, ftype, motor, loss = m.param1, m.param2, m.param3, m.param4
        if unit != FAILURE_UNIT_SYSTEM_MOTOR:
            return mavlink.MAV_RESULT_UNSUPPORTED, (f"MAV_CMD_INJECT_FAILURE unit {unit:g} not supported "
                                                    f"(only {FAILURE_UNIT_SYSTEM_MOTOR} = motor)")
        if ftype not in (FAILURE_OK, FAILURE_OFF, FAILURE_SLOW):
            return mavlink.MAV_RESULT_UNSUPPORTED, (f"MAV_CMD_INJECT_FAILURE type {ftype:g} not supported "
                                                    "(0 ok, 1 off, 5 slow)")
        if not (math.isfinite(motor) and motor == int(motor) and 0 <= motor <= 8):
            return mavlink.MAV_RESULT_DENIED, f"motor instance param3 = {motor:g} outside 1..8 (0 = all)"
        loss = hil.f32_decimal(loss)
        if ftype == FAILURE_SLOW and not 0.0 <= loss <= 1.0:
            return mavlink.MAV_RESULT_DENIED, f"speed-loss fraction param4 = {loss:g} outside [0, 1]"
        delivered = {FAILURE_OK: 1.0, FAILURE_OFF: 0.0, FAILURE_SLOW: 1.0 - loss}[int(ftype)]
        motors = range(1, 9) if motor == 0 else (int(motor),)
        for r in motors:
            self.plant.set_rotor_health(i, r, delivered)
        which = "all motors" if motor == 0 else f"motor {int(motor)}"
        return mavlink.MAV_RESULT_ACCEPTED, (f"fault: vehicle {i + 1} {which} deliver {delivered:.6g} of the "
                                             f"command from step {self.k}")

    def _payload_mass(self, m):
        mass = hil.payload_mass_kg(m.param1)
        if not MASS_MIN_KG <= mass <= MASS_MAX_KG:
            return mavlink.MAV_RESULT_DENIED, (f"payload mass param1 = {mass:g} kg outside "
                                               f"[{MASS_MIN_KG:g}, {MASS_MAX_KG:g}] kg")
        self.plant.set_payload_mass(mass)
        return mavlink.MAV_RESULT_ACCEPTED, f"payload mass {mass:g} kg from step {self.k}"

    def _interval(self, link: Link, m):
        msg_id, interval = m.param1, m.param2
        if msg_id != mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            return mavlink.MAV_RESULT_UNSUPPORTED, (f"message interval of message {msg_id:g}: only "
                                                    "HIL_STATE_QUATERNION (115) is configurable")
        if interval == -1:
            link.state_every = 0
            return mavlink.MAV_RESULT_ACCEPTED, "HIL_STATE_QUATERNION off"
        if not (math.isfinite(interval) and interval >= 0):
            return mavlink.MAV_RESULT_DENIED, f"interval param2 = {interval:g} us: allowed -1 (off), 0 or > 0"
        link.state_every = max(1, round(interval * 1e-6 / self.dt))
        return mavlink.MAV_RESULT_ACCEPTED, f"HIL_STATE_QUATERNION every {link.state_every} step(s)"

    # ------------------------------------------------------------ outbound truth
    def _state_payload(self, i: int, t_usec: int) -> bytes:
        """HIL_STATE_QUATERNION of vehicle i at t_k (the truth; MAVLink units)."""
        p = self.plant
        tr = p.truth
        pos, vel, q, w = p.position(i), p.velocity(i), p.quaternion(i), p.body_rates(i)
        lat, lon, h = ned_to_geodetic(pos[0], pos[1], pos[2], math.radians(tr.home_lat_deg),
                                      math.radians(tr.home_lon_deg), tr.home_alt_m)
        air = float(np.linalg.norm(vel - p.wind_lin[i]))
        acc = p.specific_force(i) / G_MG

        def i16(v):
            return int(min(max(round(v), -32767), 32767))

        def u16(v):
            return int(min(max(round(v), 0), 65535))
        return hil.state_quaternion_payload(t_usec, *(float(c) for c in q), *(float(c) for c in w),
                             round(math.degrees(lat) * 1e7), round(math.degrees(lon) * 1e7), round(h * 1000.0),
                             *(i16(c * 100.0) for c in vel), u16(air * 100.0), u16(air * 100.0),
                             *(i16(c) for c in acc))

    # ------------------------------------------------------------ lockstep
    def _wait_replies(self, k: int, t_usec: int, poller, by_fd):
        links = self.links
        replies = [self._drain(links[0], t_usec), self._drain(links[1], t_usec)]
        if replies[0] is not None and replies[1] is not None:
            return replies
        spin_until = time.perf_counter() + self.spin_s
        while time.perf_counter() < spin_until:
            # a sleeping process takes ~60 us to wake on a virtual machine, an autopilot ~40 us
            # to answer: poll the links for a moment first, giving the CPU away between tries
            for link in links:
                if replies[link.index] is None and link.receive():
                    replies[link.index] = self._drain(link, t_usec)
            if replies[0] is not None and replies[1] is not None:
                return replies
            os.sched_yield()
        timeout = self.cfg.link_timeout_s
        deadline = time.monotonic() + timeout
        while replies[0] is None or replies[1] is None:
            left = deadline - time.monotonic()
            if left <= 0:
                names = " and ".join(l.name for l, r in zip(links, replies) if r is None)
                raise RunEnd(EXIT_LINK_LOST, f"{names}: no HIL_ACTUATOR_CONTROLS (lockstep) for step {k} "
                                        f"(time_usec {t_usec}) within {timeout:g} s: the link is silent")
            stalled = [l for l, r in zip(links, replies) if r is None and l.holds_partial_frame()]
            events = poller.poll(1000.0 * (min(left, STALL_S) if stalled else left))
            if not events:
                for link in stalled:
                    link.resync_stalled()
                    replies[link.index] = self._drain(link, t_usec)
            for fd, _ in events:
                link = by_fd[fd]
                link.receive()
                if replies[link.index] is None:
                    replies[link.index] = self._drain(link, t_usec)
        return replies

    def run(self) -> None:
        """Steps until the duration (RunEnd(EXIT_OK)), a lost link or a signal (RunEnd)."""
        world, plant, links, log_ = self.world, self.plant, self.links, self.truth_log
        dt = world.dt
        n_steps = None if self.cfg.duration_s is None else int(round(self.cfg.duration_s / dt))
        speed = self.cfg.speed
        omega_max = plant.truth.omega_max
        poller = select.poll()
        by_fd = {}
        for link in links:
            poller.register(link.sock, select.POLLIN)
            by_fd[link.sock.fileno()] = link
        sensor_cls, gps_cls, state_cls = hil.SENSOR, hil.GPS, hil.STATE_QUATERNION
        cmd = np.empty((2, 8))
        k = self.k = world.k
        self.loop_start = time.perf_counter()
        self.cpu_start = os.times()
        log(f"sending step 0 ({'gate passed' if self.gate else 'no gate'}); lockstep running"
            + (f" at {speed:g}x real time" if speed > 0 else ""))
        suite_frames = [s.frames for s in world.suites]  # the (1,) records World.sense fills
        values = np.zeros((2, 13), dtype="<f4")
        phase = self.phase_s  # wall time per phase of the loop (summary: where the time goes)
        by_slot, by_slot_n = self.slot_s, self.slot_n
        t_prev = 0.0
        clock = time.perf_counter
        while True:
            t0 = clock()
            frames = world.sense()
            t_usec = int(frames[0]["time_usec"])
            flags = encode_hil_sensor_pair(suite_frames[0], suite_frames[1], values)  # hil_codec's numbers
            if not np.isfinite(values).all():  # never a NaN on the wire: the plant's state went bad
                raise RunEnd(EXIT_PLANT, f"the sensor values became non-finite at t = {k * dt:.3f} s "
                                         "(the plant state is not finite)")
            out = []  # both vehicles' bytes first, then two writes back to back
            for i in (0, 1):
                link = links[i]
                fr = link.framer
                data = b""
                if link.state_every and k % link.state_every == 0:
                    data = fr.frame(state_cls, self._state_payload(i, t_usec))
                if flags[2 * i + 1]:  # GNSS sample due
                    data += fr.frame(gps_cls, hil.gps_payload(*encode_hil_gps(frames[i])))
                out.append(data + fr.frame(sensor_cls, hil.sensor_payload(t_usec, values[i], flags[2 * i])))
            t1 = clock()
            links[0].send(out[0])
            links[1].send(out[1])
            t2 = clock()
            replies = self._wait_replies(k, t_usec, poller, by_fd)
            t3 = clock()
            if controls_to_speeds(replies[0].controls, replies[1].controls, omega_max, cmd):
                self._nan_controls(replies)
            if k % DECIMATION == 0:
                if not np.isfinite(plant.x).all():
                    raise RunEnd(EXIT_PLANT, f"the plant state became non-finite at t = {k * dt:.3f} s")
                log_.record(k, k * dt, plant, cmd)
            if n_steps is not None and k >= n_steps:
                raise RunEnd(EXIT_OK, f"duration {self.cfg.duration_s:g} s reached")
            world.step(cmd)
            k += 1
            self.k = k
            t4 = clock()
            phase[0] += t1 - t0
            phase[1] += t2 - t1
            phase[2] += t3 - t2
            phase[3] += t4 - t3
            if self.trace:  # step k - 1: start, frames made, sent, replies in, integrated
                self.trace.add(k - 1, t0, t1, t2, t3, t4)
            if k > 1:  # the previous step, start to start, by its place in the formation period
                by_slot[(k - 2) % DECIMATION] += t0 - t_prev
                by_slot_n[(k - 2) % DECIMATION] += 1
            t_prev = t0
            if k % GATE_EVERY == 0:
                self.refuse_late()
            if speed > 0:
                ahead = self.loop_start + k * dt / speed - time.perf_counter()
                if ahead > 0.0005:
                    time.sleep(ahead)

    def _nan_controls(self, replies) -> None:
        for link, r in zip(self.links, replies):
            n = sum(1 for c in r.controls[:8] if c != c)
            if n:
                link.note("nan_controls", f"{n} NaN motor control(s) in HIL_ACTUATOR_CONTROLS at time_usec "
                                          f"{r.time_usec}: taken as 0 (motor stopped)")

    # ------------------------------------------------------------ end
    def finish(self, code: int, reason: str) -> int:
        """Close the links, write the outputs (if ``--out``), log the reason; returns ``code``."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        for link in self.links:
            if link is not None:
                link.close()
        for g in self.port_gates:
            g.close()
        for ls in self.listeners:
            ls.close()
        wall = 0.0 if self.loop_start is None else time.perf_counter() - self.loop_start
        now = os.times()
        user, sys_ = ((0.0, 0.0) if self.loop_start is None else
                      (now.user - self.cpu_start.user, now.system - self.cpu_start.system))
        cpu = user + sys_
        sim = self.k * self.dt
        incomplete = self._close_outputs()  # [what could not be completed, and why]
        if incomplete and code == EXIT_OK:
            code, reason = EXIT_INTERNAL, f"{reason}; outputs incomplete: {'; '.join(incomplete)}"
        summary = {
            "reason": reason, "exit_code": code, "steps": self.k, "sim_time_s": sim, "wall_s": wall,
            "real_time_factor": sim / wall if wall > 0 else None,
            "us_per_step": 1e6 * wall / self.k if self.k else None,
            "cpu_user_s": user, "cpu_system_s": sys_, "cpu_us_per_step": 1e6 * cpu / self.k if self.k else None,
            "wall_us_per_step": {name: 1e6 * v / self.k if self.k else None for name, v in zip(PHASES, self.phase_s)},
            "wall_us_per_step_by_k_mod_5": [1e6 * v / n if n else None for v, n in zip(self.slot_s, self.slot_n)],
            "truth_rows": 0 if self.truth_log is None else self.truth_log.rows_written,
            "truth_last_t_s": None if self.truth_log is None else self.truth_log.last_t_s,
            "truth_rows_deleted": 0 if self.truth_log is None else self.truth_log.rows_deleted,  # rotation
            "outputs_incomplete": incomplete,
            "seed": self.cfg.seed, "gate": self.gate, "events": self.events,
            "dropped": {f"vehicle {l.index + 1}": {"bad_data_events": l.bad_events, "bad_data_bytes": l.bad_bytes,
                                                   **l.notes} for l in self.links if l is not None},
            "refused": {f"vehicle {g.index + 1}": dict(g.refused) for g in self.port_gates},
        }
        if self.out_dir is not None:
            try:
                self.out_dir.mkdir(parents=True, exist_ok=True)
                (self.out_dir / "simulator_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
            except OSError as e:
                log(f"FAILED: simulator_summary.json not written: {e}")
                code = code or EXIT_INTERNAL
        rtf = f", {sim / wall:.1f}x real time" if wall > 0 else ""
        log(f"{'stopped' if code == EXIT_OK else 'FAILED'}: {reason} ({self.k} steps, {sim:.3f} s simulated, "
            f"{wall:.2f} s wall{rtf}); exit {code}")
        return code

    def _close_outputs(self) -> list[str]:
        """Complete every streamed output; returns the ones that could not be, with the reason."""
        incomplete = []
        if self.truth_log is not None:
            try:
                self.truth_log.close()
            except OSError as e:
                incomplete.append(f"truth.csv ({self.truth_log.rows_written} rows written): {e}")
        if self.live is not None:
            try:
                self.live.close()
            except Exception as e:  # the view is no output: say so and go on
                log(f"live view: close failed: {e}")
        return incomplete


def live_view(port: int | None):
    """The live view on ``port`` (None or 0: none; ``live_view.LiveView``), logged."""
    if not port:
        return None
    from simulator.process.live_view import LiveView
    from simulator.process.truth_log import SLICES
    try:
        view = LiveView(port, SLICES)
    except Exception as e:  # a view that cannot start never stops the run
        log(f"live view not started on 127.0.0.1:{port}: {e}; running without it")
        return None
    log(f"live view: Foxglove WebSocket on ws://127.0.0.1:{view.port}")
    return view


def _on_signal(signum, _frame):
    raise RunEnd(EXIT_OK, f"stopped by {signal.Signals(signum).name}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m simulator.process.hil_server",
                                 description="Lockstep MAVLink HIL simulator: the plant of two octarotors and a "
                                             "slung payload, one TCP link per autopilot (PX4 SITL ports).")
    ap.add_argument("--config", type=Path, help="world file (simulator.plant.world_config); default: a hover "
                                                "world at the tc1 start, running until a signal")
    ap.add_argument("--out", type=Path, help="folder for truth.csv, truth_columns.txt, simulator_summary.json")
    ap.add_argument("--no-gate", action="store_true", help="send step 0 without waiting for armed heartbeats")
    ap.add_argument("--host", help="listen address (default from the world file: 127.0.0.1)")
    ap.add_argument("--port-base", type=int, help=f"vehicle i listens on PORT_BASE + i (default {HIL_PORT_BASE})")
    ap.add_argument("--duration", type=float, help="simulated seconds (overrides the world file)")
    pace = ap.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, help="target sim/wall time ratio (0: as fast as possible)")
    pace.add_argument("--realtime", action="store_true", help="same as --speed 1")
    ap.add_argument("--link-timeout", type=float, help="s, longest wait for a reply in the loop")
    ap.add_argument("--spin-us", type=float, default=SPIN_S * 1e6,
                    help="us to poll for the replies (yielding the CPU) before sleeping; 0: sleep at once "
                         f"(default {SPIN_S * 1e6:g})")
    ap.add_argument("--start-timeout", type=float, help="s, longest wait for connections and ready heartbeats")
    ap.add_argument("--live-port", type=int, default=None,
                    help="serve a Foxglove live view of the truth on ws://127.0.0.1:PORT (live_view.py; default: "
                         f"the environment variable {LIVE_PORT_ENV}, else none)")
    ap.add_argument("--hil-token", metavar="HEX",
                    help=f"per-run token ({hil.TOKEN_HEX_MIN}..{hil.TOKEN_HEX_MAX} hex digits): serve only autopilots "
                         "whose first frame is AUTH_KEY with it (contract.hil); default: the environment variable "
                         f"{hil.TOKEN_ENV}, else none (the first connection is served)")
    return ap


def parse_args(argv=None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def configure(args) -> WorldConfig:
    """The world file with the command line's overrides, checked by the same loader."""
    cfg = (load_world_config(args.config) if args.config is not None
           else WorldConfig(start_positions_ned_m=((0.0, 5.0, -20.0), (0.0, -5.0, -20.0))))
    doc = cfg.to_dict()
    if args.host is not None:
        doc["link"]["host"] = args.host
    if args.port_base is not None:
        doc["link"]["ports"] = [args.port_base, args.port_base + 1]
    if args.duration is not None:
        doc["duration_s"] = args.duration
    if args.realtime:
        doc["speed"] = 1.0
    elif args.speed is not None:
        doc["speed"] = args.speed
    if args.link_timeout is not None:
        doc["link"]["link_timeout_s"] = args.link_timeout
    if args.start_timeout is not None:
        doc["link"]["start_timeout_s"] = args.start_timeout
    return parse_world_config(doc, str(args.config or "command line"))


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        cfg = configure(args)
    except WorldConfigError as e:
        log(f"FAILED: {e}")
        return EXIT_USAGE
    if not 0.0 <= args.spin_us <= 1e5:
        log(f"FAILED: --spin-us {args.spin_us:g}: allowed 0 .. 100000 us")
        return EXIT_USAGE
    try:
        token = hil.token_from(args.hil_token)
    except hil.TokenError as e:
        log(f"FAILED: {e}")
        return EXIT_USAGE
    live_port = args.live_port if args.live_port is not None else int(os.environ.get(LIVE_PORT_ENV, "0") or 0)
    server = HilServer(cfg, args.out, gate=not args.no_gate, spin_s=args.spin_us * 1e-6, token=token,
                       live_port=live_port)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    try:
        server.listen()
        deadline = time.monotonic() + cfg.start_timeout_s
        server.build()
        server.accept(deadline)
        if server.gate:
            server.wait_ready(deadline)
        server.run()
    except RunEnd as end:
        return server.finish(end.code, end.reason)
    except Exception as e:  # a bug: still write what there is, and say so
        import traceback
        traceback.print_exc()
        return server.finish(EXIT_INTERNAL, f"internal error: {e!r}")
    return server.finish(EXIT_OK, "done")


if __name__ == "__main__":
    exit_now(main())  # outputs closed: no slow interpreter teardown
