"""``slung sitl``: the multi-process SITL with one command.

Starts the lockstep simulator, two autopilots and two formation nodes as separate OS
processes (``--formation composed``: each formation node inside its vehicle's autopilot
process, three processes; ``supervision.start_children``), then acts as the ground station over MAVLink (UDP 14550): waits for both
vehicles, enables failure injection (SYS_FAILURE_EN), uploads the scenario's mission to both,
schedules the scenario's faults (MAV_CMD_INJECT_FAILURE with the activation time in param5),
arms both and starts the mission. It follows the mission's Reference on Zenoh while the
simulator writes the truth and the formation nodes log the estimates and setpoints of every
step (``logs/formation<a>.msgs``); at the end it stops every process and writes the same
outputs as ``slung run``. A formation node that dies or stops answering is a flight event: its
vehicle holds position, the others fly on, and the run ends 0 as degraded (indicators.json
"degraded", "fallbacks", "incomplete"; events.txt). If another process dies or stops answering
(per-child liveness: its process state, its Zenoh liveliness), the others are stopped and the
command fails naming it; Ctrl-C stops everything. Every STATUSTEXT the vehicles send goes to
events.txt. ``--serve`` starts the processes
holding the formation at the scenario's start and waits for any ground station (SIGINT ends it
and writes the outputs of what was flown).

Besides ``slung run``'s outputs the run folder holds ``world.json`` (the simulator's world
file, ``WorldConfig.from_scenario``: the same translation as the runner's), ``logs/<process>.log``,
``logs/vehicle<i>.ulg`` (autopilot i's flight log as ULog, i = 1, 2 = its MAVLink system id:
``autopilot/processes/flight_log.py``), ``logs/gcs.tlog`` (this ground station's MAVLink link),
``pids.json`` (each child's pid), ``processes.json`` (each child's CPU seconds), ``sim/``
(truth.csv, truth.ulg and the simulator's summary) and ``setpoints.csv`` (``recording.write_setpoints``).

This module only orchestrates; each job has its module: ``supervision`` (the five processes,
their liveness, the ports; the ``SLUNG_SITL_EXTRA_ARGS`` test hook), ``warm_up`` (numba),
``recording`` (Zenoh and the nodes' logs -> the time series) and ``reporting`` (indicators,
events).
"""
from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.links.zenoh_link import wait_alive
from autopilot.protocols.param_server import ParamServer
from contract.ports import HOST, N_VEHICLES, Ports, sysid
from ground_station.client.fly import start_scenario
from ground_station.client.mavlink_client import GcsError, GroundStation
from ground_station.client.tlog import TlogWriter
from ground_station.missions.mission_build import default_home
from ground_station.reports.timeseries import TimeSeries
from ground_station.scenario import Scenario
from ground_station.sitl import trust
from ground_station.sitl.recording import SERVE_KEEP, Recorder, mission_events, series_from_logs, write_setpoints
from ground_station.sitl.reporting import (cut_at, fault_event, mission_end_s, rotation_report, sitl_fallbacks,
                                          sitl_indicators)
from contract.output_budget import LIMIT_ENV
from ground_station.sitl.supervision import (FORMATIONS, Processes, SitlError, SitlInterrupted, busy_ports,
                                             describe_exit, extra_args, outcome, start_children)
from ground_station.sitl.warm_up import numba_cache_is_cold, warm_up_cores
from simulator.plant.world_config import WorldConfig, parse_world_config

HEARTBEAT_TIMEOUT_S = 180.0  # s for both vehicles' first heartbeat (the first start may compile the numba cores)
ZENOH_TIMEOUT_S = 120.0  # s for every process to be reachable on Zenoh
SIM_START_TIMEOUT_S = 120.0  # s the simulator waits for both HIL links and their ready heartbeats (world.json)
SIM_LINK_TIMEOUT_S = 30.0  # s, longest silence of a HIL link inside the lockstep loop (world.json)
POLL_S = 0.05  # s between two looks at the children, the GCS socket and the Zenoh queue
PROGRESS_EVERY_S = 10.0  # s of simulated time between two progress lines
IN_FLIGHT_S = 0.2  # s for the last Zenoh samples in flight before the processes are stopped


@dataclass
class SitlResult:
    """What ``slung sitl`` flew, in ``slung run``'s terms (``runner.RunResult``) plus the start-up."""
    indicators: dict
    series: TimeSeries
    events: list  # [(t [s], text)]: the faults scheduled over MAVLink
    wall_s: float  # s, wall time from the start of the processes to the outputs
    startup_s: float  # s, wall time until all five processes were up (NaN if they never were)


@dataclass
class _Flight:
    """The state of one run while it flies (filled by :func:`_fly`)."""
    rec: Recorder | None = None
    events: list | None = None
    finished_at: float | None = None  # s, when the launcher saw the mission finished (it ended the run)
    interrupted: bool = False  # SIGINT or SIGTERM
    startup_s: float = math.nan
    statustexts: list = field(default_factory=list)  # [(t [s], line)]: the vehicles' STATUSTEXT, lost children
    lost: dict = field(default_factory=dict)  # formation node -> why it is gone (the run goes on, degraded)


def param_arguments(s: Scenario, params: dict | None) -> list[str]:
    """``--param NAME=VALUE`` for every served parameter of a run of ``s`` whose value (the
    scenario file's, then ``params``) differs from its default; names and ranges are checked
    (ValueError) before anything starts, as ``runner.run`` checks them."""
    from ground_station.inprocess.runner import run_params  # (lazy: the launcher itself runs no core)
    pv = run_params(s, params)
    defaults = ParamServer().values
    return [a for k in sorted(pv) if pv[k] != defaults[k] for a in ("--param", f"{k}={pv[k]!r}")]


def sitl_world(s: Scenario, seed: int, ports: Ports, duration_s: float | None, speed: float) -> WorldConfig:
    """The simulator's world of scenario ``s`` (``WorldConfig.from_scenario``: the runner's
    translation) on the run's HIL ports, checked as the simulator will read it
    (WorldConfigError, a ValueError naming the field and its range, e.g. a negative speed)."""
    cfg = WorldConfig.from_scenario(s, seed, ports=(ports.sim(0), ports.sim(1)), duration_s=duration_s,
                                    speed=speed, start_timeout_s=SIM_START_TIMEOUT_S,
                                    link_timeout_s=SIM_LINK_TIMEOUT_S)
    parse_world_config(cfg.to_dict(), "slung sitl's world (world.json)")
    return cfg


def run_sitl(s: Scenario, controller: str = "l1", seed: int = 1, out: Path | None = None, *, port_offset: int = 0,
             serve: bool = False, speed: float = 0.0, progress: bool = True, duration_s: float | None = None,
             profile: bool = False, params: dict | None = None, signing: bool = True,
             signing_passphrase: str | None = None, formation: str = "separate",
             output_limit_bytes: int | None = None) -> SitlResult:
    """Fly scenario ``s`` as separate processes; returns its indicators, series and events.

    Raises SitlError (a child died: named, with its exit and last log line; a port is taken; an
    upload was rejected) and SitlInterrupted (SIGINT / SIGTERM). Whatever happens, every child
    is stopped and reaped before this returns or raises. In serve mode SIGINT is the normal end:
    the outputs of what was flown are returned. ``profile``: every child runs under cProfile
    (main thread) and writes ``out/profile/<process>.prof`` (``python -m pstats`` reads it).
    ``params``: parameter values by name over the scenario file's (as ``runner.run``): every one
    that differs from its default is given to the autopilots and formation nodes as
    ``--param NAME=VALUE`` at start. ``duration_s``: simulated time (default: the scenario's;
    in serve mode until a signal). ``signing``, ``signing_passphrase``: MAVLink 2 signing of the
    ground-station links (``trust.py``: on by default, the key in ``out``). ``formation``:
    "separate" (each formation node its own process) or "composed" (each inside its vehicle's
    autopilot process, ``supervision.start_children``; the vehicles' traffic still on Zenoh).
    ``output_limit_bytes``: a served session's size limit of its outputs (``contract/output_budget.py``:
    rotated segments, the oldest deleted, every deletion reported; None: no limit).
    """
    if formation not in FORMATIONS:
        raise SitlError(f"formation {formation!r}: allowed {', '.join(FORMATIONS)}")
    param_args = param_arguments(s, params)  # checked before anything starts
    out = Path(out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    ports = Ports(port_offset)
    busy = busy_ports(ports, serve)
    if busy:
        raise SitlError(f"port offset {port_offset}: in use: {', '.join(busy)} (choose another --port-offset)")
    extra = extra_args()
    if duration_s is None:
        duration_s = None if serve else s.duration_s
    sitl_world(s, seed, ports, duration_s, speed).save(out / "world.json")
    if numba_cache_is_cold():
        if progress:
            print("[sitl] first run of these sources: compiling the numba cores once (about a minute)",
                  file=sys.stderr, flush=True)
        took = warm_up_cores()
        if progress:
            print(f"[sitl] compiled in {took:.0f} s", file=sys.stderr, flush=True)
    wall0 = time.perf_counter()
    procs = Processes(out, profile)
    run_trust = trust.create(out, signing, signing_passphrase, composed=formation == "composed")
    procs.env.update(run_trust.env())
    if output_limit_bytes is not None:
        procs.env[LIMIT_ENV] = str(int(output_limit_bytes))  # every writer's part of it (output_budget.py)
    if progress:
        print(f"[sitl] {run_trust.describe()}; HIL token and Zenoh credentials fresh for this run",
              file=sys.stderr, flush=True)
    flight = _fly(s, controller, out, ports, param_args, extra, serve, progress, procs, wall0, run_trust, formation)
    rec = flight.rec
    if flight.interrupted and (not serve or rec is None):
        raise SitlInterrupted(f"interrupted by SIGINT or SIGTERM: all {len(procs.procs)} processes stopped "
                              f"({', '.join(f'{n} {describe_exit(c)}' for n, c in procs.dead())})")
    if progress and flight.interrupted:
        print("[sitl] serve mode ended by a signal: all processes stopped; writing the outputs", file=sys.stderr)
    sim_summary = _simulator_summary(out, serve, flight.finished_at, duration_s, len(procs.procs))
    time.sleep(0.05)  # let the watcher threads store the last CPU times
    cpu = {n: {"user_s": u, "system_s": k} for n, (u, k) in sorted(procs.cpu.items())}
    (out / "processes.json").write_text(json.dumps(cpu, indent=1) + "\n")
    write_setpoints(out / "setpoints.csv", rec)
    ts = series_from_logs(out / "sim" / "truth.csv", rec)
    mission_end = None
    if s.stop == "mission_complete" and flight.finished_at is not None:
        mission_end = mission_end_s(rec.data)  # t_m and the series end there, as in slung run
        cut_at(ts, mission_end)
    ind = sitl_indicators(s, controller, seed, ts, mission_end, serve, flight.startup_s, sim_summary)
    fallback_ind, fallback_events = sitl_fallbacks(rec.data, controller == "l1", flight.lost,
                                                   mission_end)
    ind.update(fallback_ind)
    rotation_ind, rotation_events = rotation_report(out, ts, output_limit_bytes)
    ind.update(rotation_ind)
    events = sorted((flight.events or []) + fallback_events + flight.statustexts + rotation_events
                    + mission_events(out / "logs" / "vehicle1.ulg"), key=lambda e: e[0])
    if progress and ind["degraded"]:
        print(f"[sitl] the run completed degraded: {ind['fallback_events']} fallback transitions"
              + (f"; gone: {', '.join(f'{n} ({w})' for n, w in flight.lost.items())}" if flight.lost else ""),
              file=sys.stderr, flush=True)
    return SitlResult(ind, ts, events, time.perf_counter() - wall0, flight.startup_s)


def _simulator_summary(out: Path, serve: bool, finished_at: float | None, duration_s: float | None,
                       n_procs: int) -> dict:
    """The simulator's ``sim/simulator_summary.json``; raises SitlInterrupted / SitlError when a
    run that was not served nor ended by its mission stopped before its duration."""
    path = out / "sim" / "simulator_summary.json"
    summary = json.loads(path.read_text()) if path.exists() else {}
    reason = str(summary.get("reason", "no simulator summary"))
    if not serve and finished_at is None and "SIGINT" in reason:
        # a Ctrl-C to the whole process group: the simulator saw it before we did
        raise SitlInterrupted(f"interrupted by SIGINT or SIGTERM: all {n_procs} processes stopped "
                              f"(the simulator at t = {summary.get('sim_time_s', math.nan):.2f} s)")
    if not serve and finished_at is None and not reason.startswith("duration"):
        raise SitlError(f"the simulator stopped early at t = {summary.get('sim_time_s', math.nan):.2f} s "
                        f"of {duration_s:g} s: {reason}")
    return summary


def _fly(s: Scenario, controller: str, out: Path, ports: Ports, param_args: list[str], extra: dict, serve: bool,
         progress: bool, procs: Processes, wall0: float, run_trust: trust.RunTrust,
         formation: str = "separate") -> _Flight:
    """Start the processes (five, three composed), wait until they are up, fly (or serve) the run, and stop and reap
    every child whatever happens; SIGINT / SIGTERM end the flight (``interrupted``)."""
    flight = _Flight(events=[])
    namespace = f"run{uuid.uuid4().hex[:8]}"
    formation_logs = [out / "logs" / f"formation{a}.msgs" for a in (1, 2)]
    home = default_home()
    main_thread = threading.current_thread() is threading.main_thread()

    def on_term(signum, _frame):
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term) if main_thread else None
    old_int_user = signal.signal(signal.SIGINT, on_term) if main_thread else None  # Ctrl-C, explicitly
    try:
        start_children(procs, out, s, controller, ports, namespace, home, param_args, serve, formation_logs, extra,
                       run_trust.autopilot_args(), formation)
        flight.rec = rec = Recorder(namespace, ports.zenoh, formation_logs, run_trust.zenoh_credentials(),
                                    keep=SERVE_KEEP if serve else None)  # serving: memory flat all day
        if main_thread:  # a native library must not have taken Ctrl-C away from us
            signal.signal(signal.SIGINT, on_term)
        # serving: the launcher listens on a free port (the vehicles learn it from its heartbeats),
        # 14550 is the outside ground station's, whether it is already open or not
        with GroundStation(port=0 if serve else ports.gcs, vehicle_port_base=ports.local(0),
                           signing_key=run_trust.signing_key) as gcs:
            gcs.tlog = TlogWriter(out / "logs" / "gcs.tlog")  # the link's MAVLink traffic (client/tlog.py)
            _wait_up(gcs, procs, rec)
            flight.startup_s = time.perf_counter() - wall0
            if progress:
                print(f"[sitl] {len(procs.procs)} processes up in {flight.startup_s:.1f} s ({formation} formation "
                      f"nodes); namespace {namespace}", file=sys.stderr)
            if serve:
                gcs.close()  # the port is the outside ground station's now (QGC, MAVProxy, a script)
                print(f"[sitl] serving: ground stations on udp {HOST}:{ports.gcs}; Ctrl-C stops", file=sys.stderr,
                      flush=True)
                watch = _Liveness()
                while outcome(procs, started=True, tolerated=FORMATION_NODES) is None:
                    procs.wait_change(POLL_S)
                    rec.poll()
                    ref = rec.latest_reference  # a stopped child is named while serving too
                    _watch_children(procs, rec, flight, watch, ref.time_usec * 1e-6 if ref else 0.0, progress)
            else:
                _start_mission(gcs, s, home, flight.events)
                _follow(gcs, s, procs, rec, flight, progress)
    except KeyboardInterrupt:
        flight.interrupted = True
    finally:
        if main_thread:  # a second Ctrl-C must not cut the clean-up short
            old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            if flight.rec is not None:
                time.sleep(IN_FLIGHT_S)  # the last Zenoh samples in flight
            procs.stop()
            if flight.rec is not None:
                flight.rec.close()
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, old_int_user if old_int_user is not None else old_int)
                signal.signal(signal.SIGTERM, old_term)
    return flight


def _wait_up(gcs: GroundStation, procs: Processes, rec: Recorder) -> None:
    """Until both vehicles' heartbeats arrived and every process is reachable on Zenoh (the
    recorder must hear every process from step 0 on), watching the children meanwhile."""
    deadline = time.monotonic() + HEARTBEAT_TIMEOUT_S
    while True:  # the first start may compile the numba cores: be patient, but watch the children
        outcome(procs, started=False)
        try:
            gcs.wait_heartbeat([sysid(i) for i in range(N_VEHICLES)], timeout_s=1.0)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise SitlError(f"the vehicles sent no heartbeat within {HEARTBEAT_TIMEOUT_S:g} s") from None
    missing = wait_alive(rec.link, ["autopilot1", "autopilot2", "formation1", "formation2"], 0.0)
    deadline = time.monotonic() + ZENOH_TIMEOUT_S
    while missing:
        outcome(procs, started=False)
        gcs.poll(0.0)
        if time.monotonic() > deadline:
            raise SitlError(f"{', '.join(missing)}: not reachable on Zenoh within {ZENOH_TIMEOUT_S:g} s")
        missing = wait_alive(rec.link, missing, 0.5)


def _start_mission(gcs: GroundStation, s: Scenario, home, events: list) -> None:
    """``client.fly.start_scenario`` (upload, faults, arm, start), its faults as ``events``; a
    rejected upload or command is a SitlError."""
    try:
        events.extend(fault_event(f) for f in start_scenario(gcs, s, home))
    except GcsError as e:
        raise SitlError(str(e)) from None


def _follow(gcs: GroundStation, s: Scenario, procs: Processes, rec: Recorder, flight: _Flight,
            progress: bool) -> None:
    """Until the simulator ends (its duration) or the mission finished (``stop:
    mission_complete``: the simulator is stopped then): progress from the recorded Reference,
    the vehicles' STATUSTEXT, and each child's liveness (:func:`_watch_children`)."""
    last_print = -PROGRESS_EVERY_S
    watch = _Liveness()
    while outcome(procs, started=True, tolerated=FORMATION_NODES) is None:
        # sleep, then read what came: a process blocked on the socket would be woken
        # by every telemetry datagram (a wake-up costs the busy cores ~50 us)
        time.sleep(POLL_S)
        msgs = gcs.poll(0.0)
        rec.poll()
        ref = rec.latest_reference
        t = ref.time_usec * 1e-6 if ref is not None else 0.0
        _take_statustexts(msgs, t, flight, progress)
        _watch_children(procs, rec, flight, watch, t, progress)
        if ref is not None:
            if progress and t - last_print >= PROGRESS_EVERY_S:
                last_print = t
                print(f"  t = {t:6.1f} s", file=sys.stderr, flush=True)
            if s.stop == "mission_complete" and ref.finished and flight.finished_at is None:
                flight.finished_at = t
                procs.stop(["simulator"])  # the mission is done: end the run here


FORMATION_NODES = ("formation1", "formation2")  # their end is a flight event: the vehicle holds position
LIVENESS_EVERY_S = 1.0  # s (wall) between two looks at every child's state
STOPPED_LOOKS = 2  # consecutive looks a child must be stopped (state T) to have stopped answering
STALL_S = 15.0  # s (wall) without a new Reference: the lockstep stalls; ask every child's Zenoh liveliness


@dataclass
class _Liveness:
    """The launcher's per-child liveness watch (wall clock: the launcher is no lockstep member)."""
    next_look: float = 0.0
    stopped_looks: dict = None
    last_stamp: int = -1
    last_change: float = 0.0

    def __post_init__(self):
        self.stopped_looks = {}
        self.last_change = time.monotonic()


def _take_statustexts(msgs, t: float, flight: _Flight, progress: bool) -> None:
    """The vehicles' STATUSTEXT (fallbacks, failures, the mission) as events at the latest
    Reference's time t [s] (when the ground station received them)."""
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        sev = _SEVERITY.get(int(m.severity), str(m.severity))
        text = m.text if isinstance(m.text, str) else bytes(m.text).decode("ascii", "replace")
        line = f"vehicle {m.get_srcSystem()} STATUSTEXT {sev}: {text.rstrip(chr(0))}"
        flight.statustexts.append((t, line))
        if progress and sev in ("CRITICAL", "WARNING"):
            print(f"[sitl] t = {t:.2f} s: {line}", file=sys.stderr, flush=True)


_SEVERITY = {0: "EMERGENCY", 1: "ALERT", 2: "CRITICAL", 3: "ERROR", 4: "WARNING", 5: "NOTICE", 6: "INFO", 7: "DEBUG"}


def _watch_children(procs: Processes, rec: Recorder, flight: _Flight, watch: _Liveness, t: float,
                    progress: bool) -> None:
    """Per-child liveness. A formation node that ended or stopped answering is a fallback (its
    vehicle holds position on its own, the other flies on): an event, counted, the run goes on
    as degraded. An autopilot or the simulator that stopped answering (stopped, state T) stalls
    the lockstep for everyone: SitlError naming it, not the process that noticed. Without a new
    Reference for STALL_S the children's Zenoh liveliness names the ones gone."""
    for n, code in procs.dead():
        if n in FORMATION_NODES and n not in flight.lost:
            _lose(flight, n, t, f"ended ({describe_exit(code)}): {procs.last_line(n)}", progress)
    now = time.monotonic()
    ref = rec.latest_reference
    stamp = ref.time_usec if ref is not None else -1
    if stamp != watch.last_stamp:
        watch.last_stamp, watch.last_change = stamp, now
    if now < watch.next_look:
        return
    watch.next_look = now + LIVENESS_EVERY_S
    stopped = set(procs.stopped())
    for n in list(watch.stopped_looks):
        if n not in stopped:
            del watch.stopped_looks[n]
    for n in stopped:
        watch.stopped_looks[n] = watch.stopped_looks.get(n, 0) + 1
        if watch.stopped_looks[n] < STOPPED_LOOKS:
            continue
        why = f"stopped answering (process state T: stopped by a signal, e.g. SIGSTOP) at t = {t:.2f} s"
        if n in FORMATION_NODES:
            if n not in flight.lost:
                _lose(flight, n, t, why, progress)
        else:
            raise SitlError(f"process {n} {why}; the lockstep waits for it (pid {procs.procs[n].pid})")
    _watch_composed(procs, rec, flight, t, progress)
    if ref is not None and now - watch.last_change > STALL_S:
        watch.last_change = now  # ask again only after another STALL_S
        names = [n for n in ("autopilot1", "autopilot2", "formation1", "formation2")
                 if n not in flight.lost and (n in procs.procs and procs.code(n) is None or _host(procs, n))]
        gone = wait_alive(rec.link, names, 1.0)
        if progress:
            print(f"[sitl] no new Reference for {STALL_S:g} s at t = {t:.2f} s; not answering on Zenoh: "
                  f"{', '.join(gone) or 'none'}", file=sys.stderr, flush=True)
        fatal = [n for n in gone if n not in FORMATION_NODES]
        if fatal:
            raise SitlError(f"process {fatal[0]} stopped answering (no Zenoh liveliness, the lockstep stalled "
                            f"{STALL_S:g} s at t = {t:.2f} s)")


def _host(procs: Processes, name: str) -> str | None:
    """The autopilot process a composed formation node ``name`` runs in (None: not composed)."""
    host = f"autopilot{name[-1]}"
    if name in FORMATION_NODES and name not in procs.procs and procs.code(host) is None and host in procs.procs:
        return host
    return None


def _watch_composed(procs: Processes, rec: Recorder, flight: _Flight, t: float, progress: bool) -> None:
    """Composed formation nodes (``--formation composed``): one whose liveliness token is gone
    while its autopilot's is there ended inside that process (``formation_node.ComposedFormation``:
    an error outside the core's fallbacks): a flight event as a separate node's end."""
    hosted = {n: h for n in FORMATION_NODES if n not in flight.lost and (h := _host(procs, n))}
    if not hosted or procs.code("simulator") is not None:
        return
    gone = wait_alive(rec.link, [*hosted, *hosted.values()], 0.2)
    for n, h in hosted.items():
        if n in gone and h not in gone:
            _lose(flight, n, t, f"ended inside {h} (its Zenoh liveliness token is gone): {procs.last_line(h)}",
                  progress)


def _lose(flight: _Flight, name: str, t: float, why: str, progress: bool) -> None:
    """A formation node is gone: its vehicle holds position (the autopilot's fallback)."""
    vehicle = name[-1]
    flight.lost[name] = why
    flight.statustexts.append((t, f"process {name} {why}: vehicle {vehicle} holds position "
                                  "(no formation setpoints), the other flies on"))
    if progress:
        print(f"[sitl] t = {t:.2f} s: {name} {why}; vehicle {vehicle} holds position, the run goes on (degraded)",
              file=sys.stderr, flush=True)
