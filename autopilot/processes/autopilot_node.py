"""Autopilot process of one octarotor: ``python -m autopilot.processes.autopilot_node --instance I ...``.

Links (PX4 SITL conventions): MAVLink HIL to the simulator on TCP 127.0.0.1:4560+I (the
simulator listens; HIL_SENSOR / HIL_GPS in, HIL_ACTUATOR_CONTROLS out, one reply per
HIL_SENSOR); MAVLink to ground stations on UDP from 18570+I to 14550 (sysid I+1); Zenoh to the
formation nodes (``autopilot/protocols/messages.py``).

Per HIL_SENSOR (step k, t_k = time_usec), the order of ``ground_station/inprocess/runner.py``:
 1. estimator (``VehicleAutopilot.on_sensor``, then ``on_gps`` if this step's HIL_GPS came);
 2. if k is a formation step (every 10 ms): scheduled failures due now are forwarded to the
    simulator; Agent 1 runs the mission (forwarding payload-mass items to the simulator); the
    Estimate (and Reference) of t_k are made; the formation Setpoint stamped
    t_k - FORM_SP_DELAY x 10 ms is awaited and applied (FORM_SP_DELAY, read at start: 1 by
    default, so that the formation nodes compute while the next period's inner steps run; the
    in-process runner applies the same delay; 0: Estimate and Reference are published first
    and the setpoint of this very step is awaited);
 3. inner loops -> HIL_ACTUATOR_CONTROLS stamped t_k;
 4. on a formation step, while the simulator integrates: Estimate and Reference published
    (FORM_SP_DELAY 1), ground-station messages (mission, parameters, commands), telemetry.
Without a setpoint for ``--setpoint-timeout`` s, or on a MODE_HOVER setpoint (the formation's
fallback level 3), the vehicle holds its position on its own (a PD loop on the acceleration
setpoint around its trim), says so in a STATUSTEXT and a log line, and takes the formation
setpoints again as soon as they return; every change of the setpoints' mode (the formation's
fallback chain, ``autopilot/formation/fallback.py``: swing feedback dropped, L1 off, hover, and
each recovery) is a STATUSTEXT too (``SetpointFollower``).

Ground-station link security (issue 12): ``--signing-key FILE`` (32-byte key as 64 hex
characters, ``contract.signing``) turns MAVLink 2 signing on: the vehicle signs what it sends
and refuses unsigned commands, parameter writes and mission writes (``autopilot/links/gcs_link.py``).
What a ground station asks is done or refused, never ACCEPTED and ignored: disarm in flight is
refused unless forced (PX4's 21196), and a forced one stops the rotors (zero actuator outputs);
PX4's AUTO modes move the formation's reference (``_set_mode``: HOLD pauses, AUTO.MISSION resumes,
TAKEOFF / RTL / LAND fly ``autopilot/mission/modes.py``); MISSION_SET_CURRENT restarts Agent 1's
running mission at that item (before the start, or during a mode: the item AUTO.MISSION starts
from). Vehicle 2 reports the formation's mission progress (MISSION_CURRENT, MISSION_ITEM_REACHED)
from Agent 1's Reference.

Before the first step the process answers the ground station (mission upload, parameters,
arm, mission start) and reports ready to the simulator by a HEARTBEAT with the armed flag
when it is armed and its mission started (``--serve``: at once) and both formation nodes
answer on Zenoh (liveliness, ``formation_node.wait_alive``; ``--formation-wait``).
"""
from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import sys
import time

import numpy as np

from contract import hil, ports  # noqa: E402  (contract.hil sets MAVLINK20 before pymavlink loads)
from contract.exit_codes import EXIT_LINK_LOST, EXIT_OK, exit_now  # noqa: E402
from contract.hil import GPS_FIELDS, SENSOR_FIELDS, Framer, gps_fields, mavlink, sensor_fields  # noqa: E402
from contract.step_trace import StepTrace  # noqa: E402
from contract.signing import SigningKeyError, read_key_file  # noqa: E402
from contract.timing import DECIMATION, PERIOD_USEC, STEP_USEC  # noqa: E402
from autopilot.protocols.commands import Arm, CommandHandler, InjectFailure, SetMode, StartMission  # noqa: E402
from autopilot.formation.core import FormationCore  # noqa: E402
from autopilot.estimation.battery import BatteryModel  # noqa: E402
from autopilot.links.gcs_link import GcsLink, VehicleStatus  # noqa: E402
from autopilot.protocols.hil_decode import decode_hil_gps  # noqa: E402
from autopilot.protocols.hil_wire import HilFrames, token_frame  # noqa: E402
from autopilot.protocols.messages import Estimate, Reference, Setpoint  # noqa: E402
from autopilot.mission.executor import MissionExecutor, mission_options  # noqa: E402
from autopilot.mission.modes import mode_items  # noqa: E402
from autopilot.mission.checks import MissionLimits  # noqa: E402
from autopilot.protocols.mission_protocol import MissionProtocol, MissionSetCurrent  # noqa: E402
from autopilot.nominal import PARAMS as NOMINAL  # noqa: E402
from autopilot.protocols.param_server import ParamRefused, ParamServer  # noqa: E402
from autopilot.estimation import estimator_params  # noqa: E402
from autopilot.formation import live_params  # noqa: E402
from autopilot.links.param_link import VehicleParamLink  # noqa: E402
from autopilot.nominal import LIVE_FORMATION  # noqa: E402
from autopilot.params import parse_assignments  # noqa: E402
from autopilot.control.vehicle import LIVE_CONTROL_PARAMS, VehicleAutopilot, vehicle_options  # noqa: E402
from autopilot.formation.fallback import SetpointFollower  # noqa: E402
from autopilot.links.zenoh_link import AHEAD_USEC, ZenohLink, declare_alive, wait_alive  # noqa: E402
from autopilot.processes.flight_log import open_flight_log  # noqa: E402
from autopilot.processes.formation_node import ComposedFormation  # noqa: E402

SENSOR_ID = hil.SENSOR.id
# phases of the loop, timed per HIL step: waiting for (and parsing) the simulator's messages,
# estimator, the formation step (every 5th: ground station, mission, Zenoh), control and reply
PHASES = ("wait_hil", "estimator", "formation", "control_reply")
SPIN_S = 200e-6  # s, default: poll the HIL link this long (yielding the CPU) before sleeping in select()
RESEND_S = 0.1  # s (wall) without the setpoint: publish this step's Estimate (and Reference) again


class LinkLost(Exception):
    pass


class HilClient:
    """TCP MAVLink link to the simulator (client side)."""

    def __init__(self, host: str, port: int, sysid: int, timeout_s: float, tag: str, spin_s: float = SPIN_S,
                 token: str | None = None):
        """``token``: the run's HIL token (contract.hil), sent first on the connection."""
        deadline = time.monotonic() + timeout_s
        last = None
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError as e:
                last = e
                if time.monotonic() > deadline:
                    raise LinkLost(f"no simulator on tcp {host}:{port} within {timeout_s:.0f} s ({last})") from None
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=hil.AUTOPILOT_COMPONENT)
        self.framer = Framer(sysid, hil.AUTOPILOT_COMPONENT)  # one sequence for both packers
        if token:  # before anything else: the simulator serves only the autopilot it launched
            self.sock.setblocking(True)
            self.sock.sendall(token_frame(self.framer, token))
            self.sock.setblocking(False)
        self.frames = HilFrames()
        self.tag = tag
        self.timeout_s = timeout_s
        self.spin_s = spin_s
        self.bad = 0

    def send(self, msg) -> None:
        """A pymavlink message (heartbeat, command)."""
        self.mav.seq = self.framer.seq
        self.framer.seq = (self.framer.seq + 1) & 0xFF
        self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes) -> None:
        """Write ``data``: one non-blocking send when the socket buffer has room (always, in
        lockstep), else waits for room, up to the link timeout."""
        view = memoryview(data)
        deadline = None
        try:
            while view:
                try:
                    view = view[self.sock.send(view):]
                except BlockingIOError:
                    if deadline is None:
                        deadline = time.monotonic() + self.timeout_s
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise LinkLost(f"simulator link: the simulator read nothing for {self.timeout_s:g} s") from None
                    select.select([], [self.sock], [], left)
        except OSError as e:
            raise LinkLost(f"simulator link: {e}") from None

    def receive(self, timeout_s: float) -> list:
        """Messages that arrived within ``timeout_s`` (empty list on timeout): ``(msgid,
        payload)`` for HIL_SENSOR and HIL_GPS, pymavlink messages for the rest
        (``hil_wire.HilFrames``).

        Polls for ``spin_s`` first (a sleeping process takes ~60 us to wake on a virtual
        machine, the simulator ~50 us to answer), giving the CPU away between tries."""
        data = None
        spin_until = time.perf_counter() + self.spin_s
        try:
            while True:
                try:
                    data = self.sock.recv(65536)
                    break
                except BlockingIOError:
                    if time.perf_counter() >= spin_until:
                        break
                    os.sched_yield()
            if data is None:
                r, _, _ = select.select([self.sock], [], [], timeout_s)
                if not r:
                    return []
                try:
                    data = self.sock.recv(65536)
                except BlockingIOError:
                    return []
        except OSError as e:
            raise LinkLost(f"simulator link: {e}") from None
        if not data:
            raise LinkLost("the simulator closed the link")
        out = []
        for m in self.frames.feed(data):
            if type(m) is not tuple and m.get_type() == "BAD_DATA":
                self.bad += 1
                if self.bad <= 10:
                    print(f"{self.tag} dropped bad data on the HIL link", file=sys.stderr, flush=True)
                continue
            out.append(m)
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def _signing_key(path):
    """The key of ``--signing-key FILE`` (None without the option); SystemExit naming the file."""
    if not path:
        return None
    try:
        return read_key_file(path)
    except SigningKeyError as e:
        raise SystemExit(f"--signing-key: {e}") from None


def _parse_params(pairs) -> dict:
    try:
        return parse_assignments(pairs)
    except ValueError as e:
        raise SystemExit(str(e)) from None


class Node:
    """The autopilot process's state and its step (see the module docstring)."""

    def __init__(self, a):
        self.a = a
        self.i = a.instance
        self.agent = a.instance + 1
        self.tag = f"[autopilot {self.i}]"
        lat_e7, lon_e7, alt = a.home
        self.origin = (math.radians(lat_e7 * 1e-7), math.radians(lon_e7 * 1e-7), float(alt))
        try:
            self.hil_token = hil.token_from(a.hil_token)  # --hil-token, else the environment's
        except hil.TokenError as e:
            raise SystemExit(str(e)) from None
        try:
            self.params = ParamServer(values=_parse_params(a.param))
        except (KeyError, ValueError) as e:
            raise SystemExit(f"--param: {e}") from None
        self.missions = MissionProtocol(retry_timeout_s=self.params.get("MIS_RETRY_TOUT"),
                                        max_retries=int(self.params.get("MIS_RETRY_MAX")),
                                        limits=lambda: MissionLimits.from_params(self.params.values, self.origin))
        self.missions.runs_mission = self.agent == 1  # Agent 2 follows Agent 1's mission
        self.commands = CommandHandler(self.params, self.missions, runs_mission=self.agent == 1)
        self.commands.before_start = True  # simulation time 0 until the first step (wait_ready polls on wall time)
        self.start_seq = 0  # the item AUTO.MISSION starts from (MISSION_SET_CURRENT before the start)
        self.gcs = GcsLink(self.i, self.agent, self.params, self.missions, self.commands,
                           bind=(a.host, a.local_port if a.local_port else ports.VEHICLE_PORT_BASE + self.i),
                           gcs=(a.gcs_host, a.gcs_port), home=self.origin, signing_key=_signing_key(a.signing_key),
                           api=None if a.api_port < 0 else ((a.host, a.api_local_port or ports.API_LOCAL_PORT_BASE + self.i),
                                                            (a.gcs_host, a.api_port or ports.API_PORT_BASE + self.i)))
        self.battery = BatteryModel(self.params.values)  # BATTERY_STATUS: fed by the commanded shaft power
        if a.signing_key:
            self.log(f"MAVLink signing on (key file {a.signing_key}): unsigned commands and writes are refused")
        # the trim and slots from the nominal model the formation nodes are given (--param VEH_MASS, LOAD_MASS, ...)
        try:
            fc = FormationCore("baseline", live_params.formation_values(self.params.values, a.separation))
        except ValueError as e:
            raise SystemExit(f"--param: {e}") from None
        for name, sep in (("FORM_GAMMA_X", a.separation[0]), ("FORM_GAMMA_Y", a.separation[1])):
            self.params.store(name, sep)  # served as flown: the run's separation
        self.slot = fc.slots[self.i]
        self.start_reference = np.array(a.start_reference, float)
        self.a_trim = fc.trim_setpoint(self.agent, self.start_reference)
        self.ap = VehicleAutopilot(self.i, self.origin, self.a_trim, **vehicle_options(self.params.values))
        self.params.on_change(self._param_changed)
        self.omega_max = NOMINAL["ROT_OMEGA_MAX"].default
        self.controls = np.zeros(16, dtype=np.float32)  # HIL_ACTUATOR_CONTROLS.controls of this step
        self.zenoh = ZenohLink(a.namespace, self.i, a.zenoh_base_port, a.zenoh_router, log_prefix=self.tag)
        # --formation-node: the vehicle's formation node composed into this process (formation_node.py)
        self.formation = ComposedFormation(a.formation_node, self.zenoh, self.agent, self.tag) if a.formation_node \
            else None
        self.setpoints = self.formation.setpoints if self.formation is not None else \
            self.zenoh.inbox("setpoint", self.agent, Setpoint.decode, ahead_usec=AHEAD_USEC)
        self.live = VehicleParamLink(self.zenoh, self.agent, self.tag)  # formation parameters in flight
        self.params.add_check(self._check_param)
        self.formation_stamp = -1  # us, the last formation step's stamp (its Estimate is out); -1: none yet
        self.alive_token = declare_alive(self.zenoh, f"autopilot{self.agent}")
        self.armed = False
        self.mission: MissionExecutor | None = None
        self.mode = "HOLD"
        self.mode_run = False  # self.mission flies a mode (TAKEOFF, RTL, LAND), not the stored mission
        self.resume_seq: int | None = None  # the stored mission's item a HOLD or a mode interrupted
        self.rotors_stopped = False  # a forced disarm in flight: zero actuator outputs from then on
        self.reached = (-1, 0)  # (last item reached, how many) of the stored mission: Reference, vehicle 2
        self.leader_reference = None  # vehicle 2: Agent 1's Reference inbox (its mission progress)
        self.leader_progress = (-1, 0)  # vehicle 2: (current item, reached count) last reported
        self.leader_finished = False  # vehicle 2: vehicle 1's Reference says the formation's mission is done
        self.failures: list[InjectFailure] = []
        self.gps = None
        self.fallback = False  # the setpoint inbox went stale (no setpoint within --setpoint-timeout)
        self.follower = SetpointFollower(self.a_trim)  # what the vehicle flies from the formation's setpoints
        self.reference = (self.start_reference.copy(), np.zeros(3))
        self.hil: HilClient | None = None
        self.last_reference: bytes | None = None  # Agent 1: this step's Reference
        self.last_reference_msg: Reference | None = None  # the same as a message (the flight log's)
        self.mission_payload_kg = 0.0  # kg, the last payload-mass item that fired (Reference.payload_mass_kg)
        self.agent2_estimates = None  # Agent 1 with MIS_ACC_MODE 2: Agent 2's Estimates
        self.agent2_position = self.start_reference - self.slot  # Agent 2's start slot until one came
        self.agent2_missing = False
        self.last_outputs: list = []  # (topic, agent, payload) published at the last formation step
        self.resend_set: list = []  # what _wait_setpoint publishes again: the last two steps' outputs
        self.sp_delay = int(self.params.get("FORM_SP_DELAY"))  # formation periods (param_server)
        self.zenoh_spin_s = 1e-6 * a.spin_us
        self.resends = 0
        self.had_setpoint = False
        self.seq = 0
        self.steps = 0
        self.phase_s = [0.0, 0.0, 0.0, 0.0]  # s of wall time: PHASES (logged at the end)
        self.trace = StepTrace.from_env(f"autopilot{self.agent}")  # benchmarks/trace_sitl.py (off by default)
        self.last_setpoint = None  # the formation Setpoint applied last (the flight log's formation_setpoint)
        self.flight_log = open_flight_log(self, a.ulog)  # --ulog: PX4 topics as ULog (flight_log.py)

    def log(self, text: str) -> None:
        print(f"{self.tag} {text}", file=sys.stderr, flush=True)

    def _check_param(self, name: str, value: float) -> None:
        """Before a formation parameter is stored: ParamRefused with the reason if the formation
        could not fly the new set (``live_params.check``)."""
        if name in LIVE_FORMATION:
            values = live_params.formation_values(self.params.values, self.a.separation)
            values[name] = value
            try:
                live_params.check(values)
            except ValueError as e:
                raise ParamRefused(f"{name} {value:g} refused: {e}") from None

    def _param_changed(self, name: str, value: float) -> None:
        """A PARAM_SET the vehicle applies in flight (param_server.RUNTIME_PARAMS; the others are
        refused by the server: they act at start only, issue 13)."""
        if name in LIVE_FORMATION:  # both formation nodes, from the next formation step on
            stamp = 0 if self.formation_stamp < 0 else self.formation_stamp + PERIOD_USEC
            self.live.publish(name, value, stamp)
            self.log(f"{name} = {value:g}: to the formation nodes from t = {stamp * 1e-6:.2f} s")
        elif name in estimator_params.LIVE:
            self.ap.estimator.set_param(name, value)
            self.log(f"{name} = {value:g}: applied to the estimator from the next sensor sample")
        elif name == "MIS_RETRY_TOUT":
            self.missions.retry_timeout_s = float(value)
        elif name == "MIS_RETRY_MAX":
            self.missions.max_retries = int(value)
        elif name in LIVE_CONTROL_PARAMS:
            self.ap.set_control_params(self.params.values)
            self.log(f"{name} = {value:g}: applied to the control chain")
        elif name.startswith("BAT1_"):
            self.battery.set_param(name, value)
        elif name == "MPC_USE_HTE":
            self.ap.use_hover_thrust_estimate(value > 0.5)
            self.log(f"MPC_USE_HTE = {value:g}: the thrust conversion "
                     + ("uses the hover-thrust estimate" if value > 0.5 else "is the nominal one"))

    # ------------------------------------------------------------ ground station
    def _poll_gcs(self, t_us: int) -> list:
        """``GcsLink.poll``; an error in it (a ground-station-side bug) is logged, with the
        protocol cores' pending log lines, and the vehicle flies on: input from a ground station
        must never end the flight."""
        try:
            return self.gcs.poll(t_us)
        except Exception as e:
            self.log(f"ground-station link error (ignored, flight continues): {type(e).__name__}: {e}")
            try:
                self.gcs._drain_logs()
            except Exception:
                pass
            return []

    def _actions(self, actions, t_s: float) -> None:
        for act in actions:
            if isinstance(act, Arm):
                self.armed = act.armed
                self.log("armed" if act.armed else "disarmed")
                if not act.armed and self.commands.in_flight:  # forced (the handler refuses the rest)
                    self.rotors_stopped = True
                    self.gcs.statustext(mavlink.MAV_SEVERITY_CRITICAL, "forced disarm in flight: rotors stopped")
                    self.log(f"forced disarm in flight at t = {t_s:.2f} s: zero actuator outputs from now on")
            elif isinstance(act, StartMission):
                self._start_mission(act.first_seq, t_s)
            elif isinstance(act, SetMode):
                self._set_mode(act.mode, t_s)
            elif isinstance(act, MissionSetCurrent):
                if self.mission is not None and self.agent == 1 and not self.mode_run:
                    try:
                        self.mission.start(t_s, act.seq)
                    except ValueError as e:  # the running mission is not the stored one (uploaded since)
                        self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"WP CURR {act.seq}: not in the running mission")
                        self.log(f"MISSION_SET_CURRENT {act.seq} not applied: {e}")
                        continue
                    self.log(f"mission restarted at item {act.seq} at t = {t_s:.2f} s (MISSION_SET_CURRENT)")
                else:
                    self.start_seq = act.seq
                    if self.resume_seq is not None:  # interrupted by HOLD or a mode: resume there
                        self.resume_seq = act.seq
            elif isinstance(act, InjectFailure):
                self.failures.append(act)
                self.log(f"failure scheduled: motor {act.motor} loses {act.speed_loss:.0%} at t = "
                         f"{act.activation_time_s:.2f} s")

    def _set_mode(self, mode: str, t_s: float) -> None:
        """PX4's AUTO modes for the formation (commands.py): HOLD stops the reference where it is
        (a pause of the mission that AUTO.MISSION resumes from its current item), AUTO.MISSION
        starts or resumes the stored mission, TAKEOFF / RTL / LAND fly a one-item mission of that
        command from where the reference is (``autopilot/mission/modes.py``)."""
        running = self.mission is not None and not self.mission.finished
        if running and not self.mode_run:
            self.resume_seq = self.mission.current_seq
        if mode == "AUTO.MISSION":
            if not (self.mode == "AUTO.MISSION" and running):
                self._start_mission(self.start_seq if self.resume_seq is None else self.resume_seq, t_s)
            return
        speed = (self.mission.speed_m_s if self.mission is not None  # a mode flies at the mission's speed
                 else self.params.get("MPC_XY_CRUISE"))
        if self.mission is not None:  # the reference stops where it is (HOLD) or starts from there
            self.reference = (self.reference[0].copy(), np.zeros(3))
        self.mission, self.mode_run, self.mode = None, False, mode
        self.commands.mission_running = False
        if mode != "HOLD":
            items = mode_items(mode, speed, self.params.values)
            self.mission = MissionExecutor(items, self.origin, self.slot, self.reference[0],
                                           self.params.get("MIS_WP_TOUT"), **mission_options(self.params.values))
            self.mission.start(t_s, 0)
            self.mode_run = True
        if mode == "AUTO.LAND":
            self.gcs.statustext(mavlink.MAV_SEVERITY_NOTICE, f"LAND: descending to RTL_DESCEND_ALT "
                                f"{self.params.get('RTL_DESCEND_ALT'):g} m and hovering: no touchdown, no ground model")
        self.log(f"mode {mode} at t = {t_s:.2f} s")

    def _start_mission(self, seq: int, t_s: float) -> None:
        items = list(self.missions.items)
        if not items:
            self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, "mission start refused: no mission")
            return
        options = mission_options(self.params.values)
        self.mode_run, self.resume_seq, self.reached = False, None, (-1, 0)
        self.mission = MissionExecutor(items, self.origin, self.slot if self.agent == 1 else -self.slot,
                                       self.reference[0], self.params.get("MIS_WP_TOUT"), **options)
        if self.agent == 1 and options["acceptance"].startswith("centre") and self.agent2_estimates is None:
            # the formation's centre needs Agent 2's estimate (of the previous formation period)
            self.agent2_estimates = self.zenoh.inbox("estimate", 2, Estimate.decode)
        self.mission.start(t_s, seq)
        self.mode = "AUTO.MISSION"
        self.commands.mission_running = True
        if self.agent == 2 and self.leader_reference is None:  # vehicle 2 reports Agent 1's progress
            self.leader_reference = self.zenoh.inbox("reference", None, Reference.decode)
        self.log(f"mission of {len(items)} items started at t = {t_s:.2f} s")

    def wait_ready(self) -> None:
        """Serve the ground station until armed with the mission started (or --serve)."""
        t0 = time.monotonic()
        while not (self.a.serve or (self.armed and self.mission is not None)):
            t_us = int((time.monotonic() - t0) * 1e6)
            self._actions(self._poll_gcs(t_us), 0.0)
            self.gcs.send_telemetry(t_us, self._status())
            time.sleep(0.01)
        # the formation mesh must be up before step 0 (no step-0 sample lost to discovery)
        deadline = time.monotonic() + self.a.formation_wait
        while missing := wait_alive(self.zenoh, ["formation1", "formation2"], 0.2):
            t_us = int((time.monotonic() - t0) * 1e6)
            self._actions(self._poll_gcs(t_us), 0.0)
            self.gcs.send_telemetry(t_us, self._status())
            if time.monotonic() > deadline:
                self.log(f"{' and '.join(missing)} not reachable on Zenoh within {self.a.formation_wait:g} s: "
                         "starting anyway (the vehicle holds position without setpoints)")
                break
        self.hil.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_PX4,
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
            mavlink.MAV_STATE_ACTIVE, 3))
        self.commands.in_flight = True  # from the first step on, a disarm would be a lie: refused
        self.commands.before_start = False
        self.log("ready: armed and mission started" if not self.a.serve else "ready (serve mode)")

    def _status(self) -> VehicleStatus:
        est = self.ap.estimator
        m = self.mission
        if self.agent == 2 and self.leader_progress[0] >= 0:
            seq = self.leader_progress[0]  # the formation's mission, as vehicle 1 runs it
        else:
            seq = (self.resume_seq or 0) if (m is None or self.mode_run) else m.current_seq
        if self.agent == 2 and self.leader_progress[0] >= 0:
            finished = self.leader_finished
        else:
            finished = m is not None and m.finished and not self.mode_run
        active = m is not None and not m.finished and not self.mode_run
        # MISSION_CURRENT.mission_state as PX4 sends it: COMPLETE once the last item is done (what
        # MAVSDK's is_mission_finished reads), ACTIVE while it runs, NOT_STARTED otherwise
        state = (mavlink.MISSION_STATE_COMPLETE if finished else
                 mavlink.MISSION_STATE_ACTIVE if active else mavlink.MISSION_STATE_NOT_STARTED)
        rates = self.ap._last_gyro - est.gyro_bias  # the estimated body rates [rad/s] (PX4: vehicle_angular_velocity)
        return VehicleStatus(self.armed, self.mode, est.position.copy(), est.velocity.copy(), est.quat.copy(),
                             rates, seq, len(self.missions.items), state,
                             self.ap.hover_thrust_estimate(), gps=self.gps, battery=self.battery.state(),
                             estimator={"initialised": est.initialised, "status": est.status,
                                        "variances": est.covariance_diagonal()},
                             throttle=float(np.mean((self.ap.rotor_cmd / self.omega_max) ** 2)))

    # ------------------------------------------------------------ lockstep
    def step(self, t_us: int, values: np.ndarray, fields_updated: int) -> None:
        """One HIL_SENSOR (values (13,) float32, hil_decode's order): estimator, (formation step),
        control, HIL_ACTUATOR_CONTROLS."""
        t0 = time.perf_counter()
        t = t_us * 1e-6
        k = t_us // STEP_USEC
        ap = self.ap
        ap.on_hil_sensor(t, values, fields_updated)
        if self.gps is not None and self.gps[0] == t_us:
            ap.on_gps(t, decode_hil_gps(self.gps[1]))
        t1 = time.perf_counter()
        formation = k % DECIMATION == 0
        if formation:
            self._formation_step(t_us, t)
        t2 = time.perf_counter()
        ap.control_hil(t, self.omega_max, self.controls)
        if self.rotors_stopped:  # a forced disarm in flight (PX4: outputs to disarmed = stop)
            self.controls[:] = 0.0
        self.hil.send_bytes(self.hil.framer.frame(hil.CONTROLS, hil.controls_payload(t_us, self.controls, hil.LOCKSTEP,
                                                                                   hil.ARMED_MODE)))
        self.steps += 1
        t3 = time.perf_counter()
        if formation:  # while the simulator integrates: what the lockstep does not wait for
            self._after_formation_step(t_us, t)
            if self.flight_log is not None:
                self.flight_log.step(self, t_us)
        if self.formation is not None:  # composed: its step as soon as its inputs are in
            self.formation.poll()
        t4 = time.perf_counter()
        if self.trace:  # start (HIL_SENSOR in), estimated, setpoint taken, replied, after-reply work done
            self.trace.add(k, t0, t1, t2, t3, t4)
        ph = self.phase_s
        ph[1] += t1 - t0
        ph[2] += t2 - t1 + t4 - t3
        ph[3] += t3 - t2

    def _formation_step(self, t_us: int, t: float) -> None:
        """The part of a formation step the reply waits for: scheduled failures and payload-mass
        items go to the simulator before it integrates (as the in-process runner applies them),
        the estimate is taken, the setpoint stamped t_k - FORM_SP_DELAY T is awaited and applied."""
        self.formation_stamp = t_us
        if t_us == 0:  # formation parameters set before the start: again, the nodes surely subscribed
            self.live.republish(0)
        for f in [f for f in self.failures if f.activation_time_s <= t + 1e-9]:
            self.failures.remove(f)
            self.hil.send(f.to_command_long(self.i))
            self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"failure injected: motor {f.motor} "
                                f"-{f.speed_loss:.0%} at t = {t:.2f} s")
            self.log(f"failure forwarded to the simulator at t = {t:.2f} s: motor {f.motor} -{f.speed_loss:.0%}")
        self.commands.scheduled_failures = len(self.failures)  # bounds what a ground station may queue
        sample = self.ap.formation_estimate(self.agent, t_us, self.seq)
        if self.agent == 1:
            self._mission_step(t_us, t, sample.position)
        elif self.leader_reference is not None:
            self._follow_progress(t_us)
        est = sample.encode()
        self.seq += 1
        # this step's outputs, and the previous step's (the setpoint awaited may be that one's)
        outputs = [("estimate", self.agent, est)] + ([("reference", None, self.last_reference)]
                                                     if self.last_reference is not None else [])
        self.resend_set, self.last_outputs = self.last_outputs + outputs, outputs
        if self.sp_delay == 0:  # the setpoint of this very step: publish now and wait for it
            self._publish(outputs)
        sp_stamp = t_us - self.sp_delay * PERIOD_USEC
        if sp_stamp < 0:
            return  # step 0 with FORM_SP_DELAY 1: the vehicle flies its trim setpoint
        sp = self._wait_setpoint(sp_stamp)
        self.last_setpoint = sp
        if sp is not None:
            self.had_setpoint = True
        elif not self.fallback:
            waited = self.a.setpoint_timeout if self.had_setpoint else self.a.first_setpoint_timeout
            self.log(f"no formation setpoint for t = {sp_stamp * 1e-6:.2f} s within {waited:g} s")
        # the fallback chain's end (autopilot/formation/fallback.py): a MODE_HOVER setpoint or none
        # is the position hold; each change is a STATUSTEXT and a log line
        accel, notes = self.follower.fly(t, sp, sample.position, sample.velocity)
        for severity, text, line in notes:
            self.log(line)
            self.gcs.statustext(getattr(mavlink, f"MAV_SEVERITY_{severity}"), text)
        self.fallback = self.follower.stale
        self.ap.set_accel_setpoint(accel)

    def _after_formation_step(self, t_us: int, t: float) -> None:
        """After the reply: this step's Estimate and Reference out (FORM_SP_DELAY 1: they are
        used from the next step on), ground-station messages in, telemetry out."""
        if self.sp_delay:
            self._publish(self.last_outputs)
        for name, value in self.live.peer_changes():  # the other vehicle's formation parameters
            self.params.store(name, value)
            self.log(f"{name} = {value:g} set on the other vehicle: stored")
        self._actions(self._poll_gcs(t_us), t)
        kq = self.params.get("ROT_KQ") * self.ap.density_ratio
        self.battery.step(kq * float(np.sum(np.abs(self.ap.rotor_cmd) ** 3)), PERIOD_USEC * 1e-6)  # P = k_Q sum w^3
        self.gcs.send_telemetry(t_us, self._status())

    def _publish(self, outputs) -> None:
        for topic, agent, payload in outputs:
            self.zenoh.publish(topic, agent, payload)
            if self.formation is not None:  # composed: the same bytes to its own formation node
                self.formation.hand_over(topic, agent, payload)

    def _wait_setpoint(self, stamp: int):
        """The formation Setpoint stamped ``stamp``, or None after --setpoint-timeout (at once while
        in the fallback). While waiting, this step's and the previous step's Estimate (and Agent
        1's Reference) are published again every RESEND_S: a sample lost to Zenoh (start-up)
        stalls the lockstep, and a duplicate of the same stamp and bytes changes nothing for a
        receiver."""
        if self.fallback:
            return self.setpoints.wait(stamp, 0.0)
        # the first setpoint may take the formation nodes' start-up: wait as they do for data
        timeout = self.a.setpoint_timeout if self.had_setpoint else self.a.first_setpoint_timeout
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            sp = self.setpoints.wait(stamp, max(0.0, min(RESEND_S, left)), self.zenoh_spin_s)
            if sp is not None or left <= RESEND_S:
                return sp
            for topic, agent, payload in self.resend_set:
                self.zenoh.publish(topic, agent, payload)
            self.resends += 1
            if self.resends <= 3:
                self.log(f"setpoint for t = {stamp * 1e-6:.2f} s not there after {RESEND_S:g} s: estimates "
                         "published again" + ("; further resends are not logged" if self.resends == 3 else ""))

    def _mission_step(self, t_us: int, t: float, position) -> None:
        jump = np.zeros(3)
        index, finished = -1, False
        if self.mission is not None:
            r, v, jump, events = self.mission.update(t, position, self._agent2_position(t_us))
            for ev in events:
                if self.flight_log is not None:
                    self.flight_log.mission_event(t_us, ev)
                if ev.kind == "payload_mass":
                    self.mission_payload_kg = ev.value
                    self.hil.send(mavlink.MAVLink_command_long_message(
                        self.agent, hil.SIM_COMPONENT, hil.CMD_PAYLOAD_MASS, 0, ev.value, 0, 0, 0, 0, 0, 0))
                    self.log(f"item {ev.seq}: payload mass {ev.value:.1f} kg (forwarded to the simulator)")
                elif ev.kind == "reached" and not self.mode_run:
                    self.gcs.mission_item_reached(ev.seq)
                    self.reached = (ev.seq, self.reached[1] + 1)
                elif ev.kind == "current" and not self.mode_run:
                    self.gcs.mission_current(ev.seq)
                elif ev.kind == "timeout":
                    self.gcs.statustext(mavlink.MAV_SEVERITY_WARNING, f"waypoint {ev.seq} timed out; moving on")
                elif ev.kind == "finished":
                    self.gcs.statustext(mavlink.MAV_SEVERITY_INFO, f"{self.mode} done: holding" if self.mode_run
                                        else "mission finished")
            index, finished = self.mission.waypoint_index, self.mission.finished
            self.reference = (r, v)
        r, v = self.reference
        current = self.mission.current_seq if self.mission is not None and not self.mode_run else -1
        self.last_reference_msg = Reference(t_us, r, v, jump, index, finished, self.seq, self.mission_payload_kg,
                                            current, *self.reached)
        self.last_reference = self.last_reference_msg.encode()

    def _follow_progress(self, t_us: int) -> None:
        """Vehicle 2: report the formation's mission progress as vehicle 1 runs it (the Reference
        of the previous formation period: MISSION_CURRENT on a new item, MISSION_ITEM_REACHED on a
        new reach), so that a ground station sees both vehicles' progress."""
        ref = self.leader_reference.wait(t_us - PERIOD_USEC, 0.0) if t_us >= PERIOD_USEC else None
        if ref is None or ref.current_item < 0:
            return
        current, count = self.leader_progress
        if ref.current_item != current:
            self.gcs.mission_current(ref.current_item)
        if ref.reached_count != count and ref.reached_count > 0 and ref.reached_item >= 0:
            self.gcs.mission_item_reached(ref.reached_item)
        self.leader_progress = (ref.current_item, ref.reached_count)
        self.leader_finished = bool(ref.finished)

    def _agent2_position(self, t_us: int):
        """Agent 2's estimated position of the previous formation period (MIS_ACC_MODE 2), as the
        in-process runner takes it; its start slot before the first; the last one received if
        Agent 2's estimate does not come within --setpoint-timeout (logged once)."""
        box = self.agent2_estimates
        if box is None:
            return None
        stamp = t_us - PERIOD_USEC
        if stamp >= 0:
            est = box.wait(stamp, 0.0 if self.agent2_missing else self.a.setpoint_timeout, self.zenoh_spin_s)
            if est is not None:
                self.agent2_position = est.position
                if self.agent2_missing:
                    self.log(f"Agent 2's estimate back at t = {t_us * 1e-6:.2f} s (mission acceptance)")
                self.agent2_missing = False
            elif not self.agent2_missing:
                self.agent2_missing = True
                self.log(f"Agent 2's estimate for t = {stamp * 1e-6:.2f} s missing: the mission's centre "
                         "acceptance uses its last known position")
        return self.agent2_position

    def run(self) -> int:
        self.hil = HilClient(self.a.hil_host, self.a.hil_port if self.a.hil_port else ports.HIL_PORT_BASE + self.i, self.agent,
                             self.a.link_timeout, self.tag, self.a.spin_us * 1e-6, self.hil_token)
        self.log(f"connected to the simulator; GCS link on udp {self.gcs.address[0]}:{self.gcs.address[1]}")
        self.wait_ready()
        last = time.monotonic()
        while True:
            w0 = time.perf_counter()
            msgs = self.hil.receive(0.5)
            self.phase_s[0] += time.perf_counter() - w0
            if not msgs:
                if time.monotonic() - last > self.a.link_timeout:
                    raise LinkLost(f"no HIL_SENSOR from the simulator for {self.a.link_timeout:.0f} s")
                self._actions(self._poll_gcs(self.steps * STEP_USEC), self.steps * STEP_USEC * 1e-6)
                continue
            last = time.monotonic()
            for m in msgs:
                if type(m) is tuple:  # the fast path: (msgid, payload)
                    if m[0] == SENSOR_ID:
                        self.step(*sensor_fields(m[1]))
                    else:
                        self.gps = gps_fields(m[1])
                    continue
                kind = m.get_type()
                if kind == "HIL_SENSOR":  # the same message through pymavlink (after resyncing)
                    self.step(int(m.time_usec), np.array([getattr(m, f) for f in SENSOR_FIELDS], dtype=np.float32),
                              int(m.fields_updated))
                elif kind == "HIL_GPS":
                    self.gps = (int(m.time_usec), [getattr(m, f) for f in GPS_FIELDS])
                elif kind == "COMMAND_ACK":
                    self.log(f"simulator acknowledged command {m.command}: result {m.result}")

    def phase_report(self) -> str:
        """Wall time per HIL step in each phase of the loop (where the lockstep time goes)."""
        n = max(1, self.steps)
        return ", ".join(f"{name} {1e6 * v / n:.0f}" for name, v in zip(PHASES, self.phase_s))

    def close(self) -> None:
        if self.steps:
            self.log(f"{self.steps} HIL steps; wall us per step: {self.phase_report()}")
        for fn in (lambda: self.hil and self.hil.close(), self.gcs.close,
                   lambda: self.formation and self.formation.close(), self.zenoh.close,
                   lambda: self.flight_log and self.flight_log.close()):
            try:
                fn()
            except Exception as e:  # best effort at shutdown, but say what failed
                self.log(f"close: {e}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instance", type=int, choices=(0, 1), required=True, help="vehicle instance (sysid = instance + 1)")
    ap.add_argument("--hil-host", default=ports.HOST)
    ap.add_argument("--hil-port", type=int, default=0,
                    help=f"simulator TCP port (default {ports.HIL_PORT_BASE} + instance)")
    ap.add_argument("--host", default=ports.HOST, help="local address of the GCS link")
    ap.add_argument("--local-port", type=int, default=0,
                    help=f"local UDP port (default {ports.VEHICLE_PORT_BASE} + instance)")
    ap.add_argument("--gcs-host", default=ports.HOST)
    ap.add_argument("--gcs-port", type=int, default=ports.GCS_PORT)
    ap.add_argument("--api-port", type=int, default=0,
                    help=f"UDP port the API link sends to (default {ports.API_PORT_BASE} + instance; -1: no API link)")
    ap.add_argument("--api-local-port", type=int, default=0,
                    help=f"local UDP port of the API link (default {ports.API_LOCAL_PORT_BASE} + instance)")
    ap.add_argument("--namespace", default="default", help="Zenoh key namespace of this run")
    ap.add_argument("--zenoh-base-port", type=int, default=ports.ZENOH_PORT_BASE)
    ap.add_argument("--zenoh-router", default=None)
    ap.add_argument("--home", type=float, nargs=3, default=(455026000, 91560000, 122.0),
                    metavar=("LAT_E7", "LON_E7", "ALT_M"), help="mission home = shared local NED origin")
    ap.add_argument("--separation", type=float, nargs=3, default=(0.0, 10.0, 0.0), metavar=("N", "E", "D"))
    ap.add_argument("--start-reference", type=float, nargs=3, default=(0.0, 0.0, -20.0), metavar=("N", "E", "D"),
                    help="reference point before the mission starts [m NED]")
    ap.add_argument("--setpoint-timeout", type=float, default=1.0, help="s (wall) to wait for a formation setpoint")
    ap.add_argument("--first-setpoint-timeout", type=float, default=10.0,
                    help="s (wall) to wait for the first formation setpoint (start-up of the formation nodes)")
    ap.add_argument("--link-timeout", type=float, default=20.0, help="s (wall) of simulator silence that ends the run")
    ap.add_argument("--formation-wait", type=float, default=60.0,
                    help="s (wall) to wait for both formation nodes on Zenoh before reporting ready")
    ap.add_argument("--spin-us", type=float, default=SPIN_S * 1e6,
                    help=f"us to poll the HIL link (yielding the CPU) before sleeping (default {SPIN_S * 1e6:g}; 0: sleep)")
    ap.add_argument("--serve", action="store_true", help="report ready at once (hold the start point)")
    ap.add_argument("--param", action="append", metavar="NAME=VALUE", help="initial parameter value (repeatable)")
    ap.add_argument("--hil-token", metavar="HEX", default=None,
                    help=f"the run's HIL token (16-32 hex digits; default: ${hil.TOKEN_ENV}, else none), sent first "
                         "to the simulator, which serves only the autopilot that presents it")
    ap.add_argument("--signing-key", metavar="FILE", default=None,
                    help="MAVLink 2 signing key file (64 hex characters = 32 bytes; 'slung gcs keygen FILE' makes one): "
                         "sign what the GCS link sends, refuse unsigned commands and writes (default: signing off)")
    ap.add_argument("--formation-node", metavar="ARGS", default=None,
                    help="run this vehicle's formation node composed into this process (slung sitl --formation "
                         "composed), ARGS its options as one string (python -m autopilot.processes.formation_node "
                         "--help; --agent must be this vehicle's); default: none (a separate process)")
    ap.add_argument("--ulog", metavar="FILE", default=None,
                    help="write the flight log (PX4 topics, parameters, STATUSTEXT) as ULog to FILE "
                         "(autopilot/processes/flight_log.py; default: none)")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    if not 0.0 <= a.spin_us <= 1e5:
        ap.error(f"--spin-us {a.spin_us:g}: allowed 0 .. 100000 us")
    node = Node(a)

    def on_signal(signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    try:
        return node.run()
    except KeyboardInterrupt:
        node.log(f"stopped by signal after {node.steps} steps")
        return EXIT_OK
    except LinkLost as e:
        node.log(f"link lost: {e}")
        return EXIT_LINK_LOST
    finally:
        # a second signal (the launcher's, after a Ctrl-C that reached the whole group) must not
        # cut the close short with a traceback
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        node.close()


if __name__ == "__main__":
    exit_now(main())  # outputs closed: no slow interpreter teardown
