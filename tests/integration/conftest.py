"""Shared fixtures of the SITL integration tests: free port offsets, launching ``slung sitl`` as
a real subprocess, and a process-group killer that guarantees no orphans and no bound ports.

``slung sitl --port-offset N`` uses TCP 4560+N+i (simulator), UDP 18570+N+i and 14580+N+i
(autopilots), UDP 14550+N (ground station), 14540+N+i (API clients) and TCP 7450+10N+j, j = 0..4 (Zenoh) (contract/ports.py Ports).
An offset is used only when every one of these ports is free (``ground_station.sitl.supervision.busy_ports``,
which binds them as the servers do). Each launcher is started in a new session
(``start_new_session``): it and all five children share one process group, which the fixture
kills with SIGKILL at teardown whatever the test did; the children's pids come from the run's
``pids.json``. Process liveness is checked without psutil: ``os.kill(pid, 0)`` plus the state
letter in ``/proc/<pid>/stat`` (a zombie is dead).
"""
from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from contract.ports import Ports
from ground_station.sitl.supervision import busy_ports

OFFSET_RANGE = (20, 2400)  # keeps Zenoh 7450+10N+4 < 32768, below Linux's ephemeral port range
_used_offsets: set[int] = set()


def pid_alive(pid: int) -> bool:
    """True if ``pid`` runs (a zombie counts as dead)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def group_members(pgid: int) -> list[int]:
    """Live pids whose process group is ``pgid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append(int(d.name))
    return out


def free_offset() -> int:
    """A port offset none of whose SITL ports is bound (and not handed out in this session)."""
    for _ in range(200):
        off = random.randrange(*OFFSET_RANGE)
        if any(abs(off - u) < 2 for u in _used_offsets):  # sim ports of N and N+1 overlap
            continue
        # the API link sends to 14540+N+i: GCS 14550+M of another run at |N - M| = 10, its API
        # socket 14580+M at 40 (ports a run sends to but does not bind are not in busy_ports)
        if any(abs(abs(off - u) - d) < 2 for u in _used_offsets for d in (10, 40)):
            continue
        if not busy_ports(Ports(off)):
            _used_offsets.add(off)
            return off
    raise RuntimeError("no free SITL port offset found in 200 tries")


def short_scenario(tmp_path: Path, base: str, duration_s: float, name: str, **changes) -> Path:
    """A copy of mission_files/<base>.json with ``duration_s`` and other top-level ``changes``."""
    root = Path(__file__).resolve().parents[2]
    doc = json.loads((root / "mission_files" / f"{base}.json").read_text())
    doc.update(duration_s=duration_s, name=name, **changes)
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc, indent=1))
    return path


class SitlRun:
    """One ``slung sitl`` launcher subprocess (own session) with its output folder and logs."""

    def __init__(self, scenario: Path, out: Path, offset: int, extra_cli=(), env_extra=None):
        self.out, self.offset, self.ports = out, offset, Ports(offset)
        out.mkdir(parents=True, exist_ok=True)
        self.stdout_path, self.stderr_path = out.parent / f"{out.name}.stdout", out.parent / f"{out.name}.stderr"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("SLUNG_SITL_EXTRA_ARGS", None)
        env.update(env_extra or {})
        self.t0 = time.monotonic()
        with open(self.stdout_path, "w") as so, open(self.stderr_path, "w") as se:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "ground_station.cli", "sitl", "--scenario", str(scenario), "--out", str(out),
                 "--port-offset", str(offset), *extra_cli], stdout=so, stderr=se, stdin=subprocess.DEVNULL,
                env=env, start_new_session=True, cwd=str(Path(__file__).resolve().parents[2]))
        self.pgid = self.proc.pid
        self.child_pids: dict[str, int] = {}

    # --- observation ---
    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def stdout(self) -> str:
        return self.stdout_path.read_text()

    def log(self, name: str) -> str:
        p = self.out / "logs" / f"{name}.log"
        return p.read_text() if p.exists() else ""

    def pids(self) -> dict[str, int]:
        p = self.out / "pids.json"
        if p.exists():
            try:
                self.child_pids.update(json.loads(p.read_text()))
            except json.JSONDecodeError:
                pass  # being written
        return dict(self.child_pids)

    def wait_for(self, what, timeout_s: float, where: str = "simulator"):
        """Wait until regex ``what`` appears in log ``where`` (or "stderr"); returns the match."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            text = self.stderr() if where == "stderr" else self.log(where)
            m = re.search(what, text)
            if m:
                self.pids()
                return m
            if self.proc.poll() is not None:
                raise AssertionError(f"slung sitl ended (exit {self.proc.returncode}) before {what!r} in {where}:\n"
                                     f"{self.stderr()[-3000:]}")
            time.sleep(0.05)
        raise AssertionError(f"no {what!r} in {where} within {timeout_s} s:\n{self.stderr()[-3000:]}")

    def wait(self, timeout_s: float) -> int:
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"slung sitl still running after {timeout_s} s:\n{self.stderr()[-3000:]}") from None
        self.pids()
        return code

    def alive(self) -> list[str]:
        """Names (and pids) of this run's processes that still run: launcher, children, group."""
        out = []
        if pid_alive(self.proc.pid) and self.proc.poll() is None:
            out.append(f"launcher {self.proc.pid}")
        out += [f"{n} {p}" for n, p in self.pids().items() if pid_alive(p)]
        out += [f"group member {p}" for p in group_members(self.pgid)
                if p != self.proc.pid and p not in self.child_pids.values()]
        return out

    def assert_clean(self, settle_s: float = 3.0) -> None:
        """No process of this run left and none of its ports bound (after ``settle_s`` at most)."""
        deadline = time.monotonic() + settle_s
        while (left := self.alive()) or busy_ports(self.ports):
            if time.monotonic() > deadline:
                raise AssertionError(f"left behind: processes {left}, ports {busy_ports(self.ports)}")
            time.sleep(0.05)

    def kill_all(self) -> list[str]:
        """SIGKILL the whole group and every recorded child; returns what was still alive."""
        left = self.alive()
        for sig_target in [self.pgid]:
            try:
                os.killpg(sig_target, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for p in self.pids().values():
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass
        return left


@pytest.fixture
def sitl(tmp_path):
    """``start(scenario, name, extra_cli=(), env_extra=None) -> SitlRun`` on a free port offset.
    Teardown: SIGKILL every process of every run; fails the test if any was still alive."""
    runs: list[SitlRun] = []

    def start(scenario: Path, name: str = "sitl", extra_cli=(), env_extra=None) -> SitlRun:
        run = SitlRun(scenario, tmp_path / name, free_offset(), extra_cli, env_extra)
        runs.append(run)
        return run

    yield start
    leftovers = []
    for run in runs:
        leftovers += run.kill_all()
        _used_offsets.discard(run.offset)
    assert not leftovers, f"processes still alive at teardown (killed now): {leftovers}"


@pytest.fixture(scope="session", autouse=True)
def _numba_cores_compiled():
    """Compile every numba core once before the first SITL starts: on a fresh machine (CI) five
    processes compiling the same code over two cores take minutes, longer than the tests wait
    for heartbeats."""
    from ground_station.sitl.warm_up import numba_cache_is_cold, warm_up_cores
    if numba_cache_is_cold():
        warm_up_cores()


def float_indicator_diffs(sitl: dict, ref: dict) -> dict:
    """{indicator: relative difference} of every float indicator of ``ref`` (the runner's) in
    ``sitl`` (the SITL's indicators.json)."""
    return {k: abs(sitl[k] - v) / max(abs(v), 1e-300) for k, v in ref.items()
            if isinstance(v, float) and k in sitl}
