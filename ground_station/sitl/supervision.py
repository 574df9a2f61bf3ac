"""Supervision of the SITL's five child processes: their command lines, their start and stop,
each child's liveness, and the ports they need.

``start_children`` starts the simulator, two autopilots and two formation nodes as separate OS
processes (``python -m``; logs in ``out/logs/<name>.log``, pids in ``out/pids.json``);
:class:`Processes` watches every child (a thread a child records when it ended, so a cascade is
blamed on the first process that ended) and stops and reaps every one on every path;
``outcome`` tells a normal end from a failure and names the process that caused it.

Test / fault-injection hook: the environment variable ``SLUNG_SITL_EXTRA_ARGS`` holds a JSON
object {process name: [arguments]} appended to that child's command line, e.g.
``{"formation1": ["--drop-share-window", "2", "3"]}`` (processes: simulator, autopilot1,
autopilot2, formation1, formation2; with ``--formation composed`` a formation node's arguments
go to the node inside its autopilot). Unknown names are an error.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from contract.exit_codes import EXIT_LINK_LOST
from contract.ports import HOST, N_VEHICLES, N_ZENOH_PEERS, PROCESS_NAMES, Ports

PR_SET_PDEATHSIG = 1  # linux/prctl.h
EXTRA_ARGS_ENV = "SLUNG_SITL_EXTRA_ARGS"


# ``python -c PROFILE_WRAPPER OUT.prof MODULE ARGS...``: runs MODULE as ``python -m`` would, under
# cProfile (main thread), and keeps its exit status (``python -m cProfile`` turns every exit into 0)
PROFILE_WRAPPER = """
import cProfile, runpy, sys
out, sys.argv = sys.argv[1], sys.argv[2:]
prof, code = cProfile.Profile(), 0
prof.enable()
try:
    runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
except SystemExit as e:
    code = e.code
finally:
    prof.disable()
    prof.dump_stats(out)
sys.exit(code)
"""


class SitlError(RuntimeError):
    """The SITL cannot go on: a child died (named, with its exit and last log line), a port is
    taken, a process was not reachable, an upload was rejected."""


class SitlInterrupted(SitlError):
    """The launcher was stopped by SIGINT / SIGTERM; every child has been stopped."""


def _set_parent_death_signal() -> None:
    """In the child before exec (Linux): SIGTERM when the launcher dies, even by SIGKILL, so a
    killed ``slung sitl`` leaves no orphans (prctl PR_SET_PDEATHSIG; elsewhere a no-op)."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def describe_exit(code: int | None) -> str:
    """'exit 4' or 'killed by SIGKILL' for a Popen return code."""
    if code is None:
        return "running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit {code}"


class Processes:
    """The child processes, their logs, and their lifetime.

    A watcher thread per child records when it ended (``deaths``: name -> (monotonic time,
    return code), in the order they ended), so that a cascade (a killed autopilot makes the
    simulator and the other autopilot end) is blamed on the first process that ended. Every
    child's pid is written to ``out/pids.json`` (for tests and people who want to look).
    """

    def __init__(self, out: Path, profile: bool = False):
        self.out = out
        self.profile = profile  # run each child under cProfile: out/profile/<name>.prof
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs = {}
        self.deaths: dict[str, tuple[float, int]] = {}
        self.cpu: dict[str, tuple[float, float]] = {}  # name -> (user, system) CPU seconds at exit
        self.env: dict[str, str] = {}  # added to every child's environment (the run's secrets: trust.py)
        self._lock = threading.Lock()
        self._changed = threading.Event()

    def start(self, name: str, args: list[str]) -> None:
        log = open(self.out / "logs" / f"{name}.log", "w")
        self.logs[name] = log
        env = dict(os.environ, PYTHONUNBUFFERED="1", **self.env)
        cmd = [sys.executable, "-m", *args]
        if self.profile:
            (self.out / "profile").mkdir(exist_ok=True)
            cmd = [sys.executable, "-c", PROFILE_WRAPPER, str(self.out / "profile" / f"{name}.prof"), *args]
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, env=env, preexec_fn=_set_parent_death_signal)
        self.procs[name] = p
        (self.out / "pids.json").write_text(json.dumps({n: q.pid for n, q in self.procs.items()}) + "\n")
        threading.Thread(target=self._watch, args=(name, p), name=f"watch-{name}", daemon=True).start()

    def _watch(self, name: str, p: subprocess.Popen) -> None:
        try:  # reap with os.wait4 to keep the child's CPU times (the per-process profile)
            _, status, ru = os.wait4(p.pid, 0)
            code = os.waitstatus_to_exitcode(status)
            p.returncode = code
            self.cpu[name] = (ru.ru_utime, ru.ru_stime)
        except ChildProcessError:  # already reaped by Popen.wait elsewhere
            code = p.wait()
        with self._lock:
            self.deaths.setdefault(name, (time.monotonic(), code))
        self._changed.set()

    def wait_change(self, timeout_s: float) -> None:
        """Sleep until a child ends or ``timeout_s`` passed."""
        self._changed.wait(timeout_s)
        self._changed.clear()

    def dead(self) -> list[tuple[str, int]]:
        """(name, return code) of the children that ended, first ended first."""
        with self._lock:
            return [(n, c) for n, (_, c) in sorted(self.deaths.items(), key=lambda kv: kv[1][0])]

    def code(self, name: str) -> int | None:
        with self._lock:
            d = self.deaths.get(name)
        return None if d is None else d[1]

    def wait_for(self, name: str, timeout_s: float) -> int | None:
        """Return code of ``name`` once it ended within ``timeout_s``, else None."""
        deadline = time.monotonic() + timeout_s
        while (c := self.code(name)) is None and time.monotonic() < deadline:
            self.wait_change(min(0.05, max(0.0, deadline - time.monotonic())))
        return c

    def stopped(self) -> list[str]:
        """Names of the children that run but are stopped (Linux /proc state T or t: SIGSTOP,
        SIGTSTP, a tracer): they answer nothing while they keep their sockets."""
        out = []
        for n, p in self.procs.items():
            if self.code(n) is None and process_state(p.pid) in ("T", "t"):
                out.append(n)
        return out

    def state(self, name: str) -> str | None:
        """The child's Linux process state (R, S, T, Z, ...), None when it is gone."""
        p = self.procs[name]
        return process_state(p.pid) if self.code(name) is None else None

    def last_line(self, name: str) -> str:
        try:
            lines = (self.out / "logs" / f"{name}.log").read_text().strip().splitlines()
            return lines[-1] if lines else "(no output)"
        except OSError:
            return "(no log)"

    def stop(self, names=None, timeout_s: float = 10.0) -> None:
        """SIGTERM, then SIGKILL after ``timeout_s``; every stopped child is reaped."""
        names = list(self.procs) if names is None else names
        for n in names:
            p = self.procs[n]
            if p.poll() is None:
                try:
                    p.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + timeout_s
        for n in names:
            p = self.procs[n]
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"[sitl] {n} (pid {p.pid}) ignored SIGTERM for {timeout_s:g} s: SIGKILL", file=sys.stderr)
                p.kill()
                p.wait()
        for n in names:
            log = self.logs.get(n)
            if log and not log.closed:
                log.close()


def process_state(pid: int) -> str:
    """The state letter of ``pid`` in /proc/<pid>/stat (R, S, D, T, t, Z, ...; "" if unknown)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return ""


def extra_args() -> dict[str, list[str]]:
    """The child arguments of ``SLUNG_SITL_EXTRA_ARGS`` (see the module docstring)."""
    raw = os.environ.get(EXTRA_ARGS_ENV, "").strip()
    if not raw:
        return {}
    try:
        doc = json.loads(raw)
    except json.JSONDecodeError as e:
        raise SitlError(f"{EXTRA_ARGS_ENV}: not JSON ({e})") from None
    if not isinstance(doc, dict) or any(k not in PROCESS_NAMES or not isinstance(v, list) for k, v in doc.items()):
        raise SitlError(f"{EXTRA_ARGS_ENV}: expected {{name: [arguments]}} with names in {', '.join(PROCESS_NAMES)}")
    return {k: [str(x) for x in v] for k, v in doc.items()}


def busy_ports(ports: Ports, serve: bool = False) -> list[str]:
    """The run's loopback ports that something else holds: the ones the SITL binds itself, TCP
    4560+off+i (simulator) and 7450+10 off+j (Zenoh, j = 0..4), UDP 18570+off+i and 14580+off+i
    (the autopilots' GCS and API links), and UDP 14550+off (GCS) unless ``serve``: a serving
    SITL only sends there, as PX4 SITL does, so a ground station already listening is welcome."""
    import socket
    vehicles = range(N_VEHICLES)
    wanted = [("tcp", ports.sim(i)) for i in vehicles] + [("tcp", ports.zenoh + j) for j in range(N_ZENOH_PEERS)] \
        + [("udp", ports.local(i)) for i in vehicles] + [("udp", ports.api_local(i)) for i in vehicles] \
        + ([] if serve else [("udp", ports.gcs)])
    busy = []
    for proto, port in wanted:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM) as so:
            if proto == "tcp":  # as the servers bind (TIME_WAIT of a previous run is no obstacle)
                so.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                so.bind((HOST, port))
            except OSError:
                busy.append(f"{proto} {HOST}:{port}")
    return busy


FORMATIONS = ("separate", "composed")  # slung sitl --formation: the formation nodes' processes
# s (wall), composed: how long a vehicle's setpoint (its autopilot) and Agent 2's L1 share (node 2)
# are waited for. Composed, both wait only for the other vehicle's process, which the lockstep
# waits for anyway (node 1 computes the share and its setpoint before autopilot 1 can reply), so
# a long wait costs no flight time and keeps the numbers off the wall clock on a loaded machine
# (separate: 1 s and 0.2 s, which a process descheduled that long turns into a fallback). A
# composed node that ended (formation_node.ComposedFormation) is not waited for at all.
COMPOSED_WAIT_S = 10.0


def start_children(procs: "Processes", out: Path, s, controller: str, ports: Ports, namespace: str, home,
                   param_args: list[str], serve: bool, formation_logs: list[Path], extra: dict,
                   autopilot_args: list[str] = (), formation: str = "separate") -> None:
    """Start the five processes of scenario ``s``: the simulator on ``out/world.json``, autopilots
    1 and 2 (HIL, MAVLink and Zenoh ports of ``ports``, the mission's ``home``, the formation's
    separation and start reference) and formation nodes 1 and 2 (``controller``, their logs
    ``formation_logs``); ``param_args`` (``--param NAME=VALUE`` ...) go to the autopilots and the
    nodes, ``autopilot_args`` (the signing key) to the autopilots, ``extra`` ({name: [arguments]}, ``extra_args``) to the child it names. Serve mode keeps the start gate too: the autopilots report ready at once, once the
    formation mesh is up, so even a served run starts in lockstep from its first step.
    ``formation`` "composed": each formation node runs inside its vehicle's autopilot process
    (``autopilot_node --formation-node ARGS``, ARGS the node's own command line with the
    ``extra`` arguments named for it): three processes instead of five."""
    if formation not in FORMATIONS:
        raise SitlError(f"--formation {formation!r}: allowed {', '.join(FORMATIONS)}")
    procs.start("simulator", ["simulator.process.hil_server", "--config", str(out / "world.json"),
                              "--out", str(out / "sim")] + extra.get("simulator", []))
    common = ["--namespace", namespace, "--zenoh-base-port", str(ports.zenoh)]
    waits = ["--share-timeout", str(COMPOSED_WAIT_S)] if formation == "composed" else []
    nodes = {a: ["--agent", str(a), "--controller", controller, "--separation", *map(str, s.separation_ned_m),
                 "--log", str(formation_logs[a - 1])] + waits + param_args + common + extra.get(f"formation{a}", [])
             for a in (1, 2)}
    for i in range(N_VEHICLES):
        composed = ["--formation-node", shlex.join(nodes[i + 1]), "--setpoint-timeout", str(COMPOSED_WAIT_S)] \
            if formation == "composed" else []
        procs.start(f"autopilot{i + 1}", ["autopilot.processes.autopilot_node", "--instance", str(i),
                                          "--hil-port", str(ports.sim(i)), "--local-port", str(ports.local(i)),
                                          "--api-port", str(ports.api(i)), "--api-local-port", str(ports.api_local(i)),
                                          "--gcs-port", str(ports.gcs),
                                          "--home", str(home.lat_e7), str(home.lon_e7), str(home.alt_m),
                                          "--separation", *map(str, s.separation_ned_m),
                                          "--start-reference", *map(str, s.start_reference_ned_m),
                                          "--ulog", str(out / "logs" / f"vehicle{i + 1}.ulg")]  # flight_log.py
                    + param_args + common + list(autopilot_args) + (["--serve"] if serve else []) + composed
                    + extra.get(f"autopilot{i + 1}", []))
    if formation == "separate":
        for a in (1, 2):
            procs.start(f"formation{a}", ["autopilot.processes.formation_node"] + nodes[a])


END_GRACE_S = 10.0  # s an autopilot's "link lost" may precede the simulator's normal exit (it closes the
#                     links first, then writes truth.csv: a long run takes a few seconds)
CLEAN_STOP_GRACE_S = 1.0  # s a child's clean exit waits for the launcher's own signal


_SILENT = re.compile(r"vehicle (\d+) \(port \d+\)")


def silent_autopilots(simulator_line: str) -> list[str]:
    """The autopilots a simulator's "link is silent" end names (``hil_server``'s lockstep wait:
    "vehicle 1 (port 4560) and vehicle 2 (port 4561): no HIL_ACTUATOR_CONTROLS ... the link is
    silent", or ``hil_link``'s "vehicle 2 (port 4561): the autopilot read nothing for 30 s"),
    e.g. ["autopilot1"]; [] for any other line."""
    if "the link is silent" in simulator_line:
        head = simulator_line.split(": no HIL_ACTUATOR_CONTROLS")[0]
    elif "the autopilot read nothing" in simulator_line:  # hil_link: its send buffer stayed full
        head = simulator_line.split(": the autopilot read nothing")[0]
    else:
        return []
    return [f"autopilot{m}" for m in _SILENT.findall(head)]


def outcome(procs: Processes, started: bool, tolerated=()) -> str | None:
    """None while every child runs; "done" when the simulator ended normally (exit 0); else
    raises SitlError naming the first child that ended, how, and its last log line.

    ``tolerated``: children whose end is a flight event, not the run's (the formation nodes once
    the run flies: their vehicles hold position without setpoints); the caller reports them.
    At a normal end the simulator closes the HIL links before it writes its outputs and exits,
    so the autopilots may end first with "link lost" (exit 4): that alone is no failure if the
    simulator then exits 0 within END_GRACE_S."""
    dead = [(n, c) for n, c in procs.dead() if n not in tolerated]
    if not dead:
        return None
    first, code = dead[0]
    killed = [(n, c) for n, c in dead if c < 0]
    if killed:  # a child killed by a signal is the cause, not the ones that lost their link to it
        first, code = killed[0]
    if started and first == "simulator" and code == 0:
        return "done"
    if started and first.startswith("autopilot") and code == EXIT_LINK_LOST:
        if procs.wait_for("simulator", END_GRACE_S) == 0:
            return "done"
    if code == 0 and first != "simulator":
        # a child that ended cleanly was stopped by a signal: a Ctrl-C to the process group
        # reaches the children first; give our own SIGINT a moment to arrive (KeyboardInterrupt)
        time.sleep(CLEAN_STOP_GRACE_S)
    if procs.code("simulator") == EXIT_LINK_LOST and not killed:  # its end says who went silent
        hung = silent_autopilots(procs.last_line("simulator"))
        if hung:  # the simulator noticed; the autopilot is the one that stopped answering (busy, hung or stopped)
            how = ", ".join(f"{n} (process state {procs.state(n) or 'gone'})" for n in hung)
            raise SitlError(f"process {hung[0]} stopped answering: its HIL link was silent until the simulator's "
                            f"link timeout ended the run ({how}); simulator: {procs.last_line('simulator')}")
    rest = [f"{n} {describe_exit(c)}" for n, c in procs.dead() if n != first and n not in tolerated]
    then = f" (then: {', '.join(rest)})" if rest else ""
    raise SitlError(f"process {first} died ({describe_exit(code)}): {procs.last_line(first)}{then}")
