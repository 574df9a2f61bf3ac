"""Faults are flight events (issue 12), end to end as real processes: ``slung sitl`` flies on
through a forged sample and a motor off, keeps the survivors flying when a formation node is
killed and reports the run as degraded, and names the autopilot that stopped answering.

Each test starts ``python -m ground_station.cli sitl`` on a cut of tc1 (conftest.py); the
in-process runner (``runner.run``) gives the reference numbers where the run is deterministic.
"""
from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from ground_station.inprocess.runner import run
from ground_station.reports.timeseries import SLICES
from ground_station.scenario import load_scenario
from tests.integration.conftest import float_indicator_diffs, short_scenario

pytestmark = pytest.mark.integration

STARTUP_S = 60.0  # s, generous: a busy machine
REL_TOL = 1e-9  # issue 6: the SITL's indicators equal the runner's (measured 0: bit-identical states)
FORGE = (1.0, 2, (0.0, -40.0, 0.0))  # t [s], agent, offset [m]: Agent 2 40 m off (> 1.98 L = 29.7 m)


@pytest.mark.parametrize("formation", ["separate", "composed"])
def test_forged_sample_flies_on_degraded_and_equals_slung_run(sitl, tmp_path, formation):
    """One forged sample (both nodes' --forge-estimate, the runner's forge): the swing estimate
    leaves its domain at t = 1.00 s, both vehicles fly without the swing feedback for the 1 s
    hysteresis (fallback.RECOVER_S) and recover at 2.00 s; the run ends 0 as degraded with the
    fallbacks counted exactly as ``slung run`` counts them (1 entry, 1 recovery, 100 steps per
    vehicle), every float indicator within 1e-9 of the runner's, and each autopilot's
    STATUSTEXT of the fallback and of the recovery in events.txt. The same with the nodes composed
    into their autopilots (``--formation composed``, issue 15: the fault-injection options reach
    the node inside its autopilot, which logs its lines)."""
    name = "forged" if formation == "separate" else "forgedc"
    scen = short_scenario(tmp_path, "tc1", 3.0, name)
    t, agent, off = FORGE
    forge = ["--forge-estimate", str(t), str(agent), *map(str, off)]
    env = {"SLUNG_SITL_EXTRA_ARGS": json.dumps({"formation1": forge, "formation2": forge})}
    r = sitl(scen, name, extra_cli=("--formation", formation), env_extra=env)
    assert r.wait(STARTUP_S + 90.0) == 0, r.stderr()[-3000:]
    r.assert_clean()
    ind = json.loads((r.out / "indicators.json").read_text())
    ref = run(load_scenario(str(scen)), "l1", 1, forge=FORGE).indicators
    assert ind["degraded"] is True and ind["fallbacks"] == ref["fallbacks"], (ind["fallbacks"], ref["fallbacks"])
    for v in ("vehicle1", "vehicle2"):
        assert ind["fallbacks"][v]["entered"]["no_swing"] == 1 and ind["fallbacks"][v]["recoveries"] == 1
        assert ind["fallbacks"][v]["steps"]["no_swing"] == 100
    diffs = float_indicator_diffs(ind, ref)
    worst = max(diffs, key=diffs.get)
    assert len(diffs) >= 9 and diffs[worst] <= REL_TOL, f"{worst}: sitl {ind[worst]!r} vs run {ref[worst]!r}"
    events = (r.out / "events.txt").read_text()
    for v in (1, 2):
        if formation == "separate":  # the launcher's line from the separate node's log
            assert f"vehicle {v} formation falls back to no_swing" in events, events
        assert f"vehicle {v} STATUSTEXT WARNING: formation fallback: swing feedback dropped" in events, events
        assert f"vehicle {v} STATUSTEXT INFO: formation: swing feedback back" in events, events
    assert "falls back to no_swing (from nominal): swing estimator" in r.log(
        "formation1" if formation == "separate" else "autopilot1")
    assert "Traceback" not in r.stderr()


def test_motor_off_injected_over_mavlink_flies_on(sitl, tmp_path):
    """MAV_CMD_INJECT_FAILURE with a full loss of motor 2 of vehicle 1 at 20 s (the launcher
    sends it over MAVLink before the start, the autopilot forwards it to the simulator at its
    activation time; an earlier time is refused as "past" while the autopilot's clock before the
    start is its wall time since it came up, ~3 s here: noted in the report):
    the run flies on to its end (exit 0) with the autopilot's STATUSTEXT in events.txt and the
    same indicators as ``slung run`` (1e-9). The octarotor keeps the formation's domain with 7
    motors: no fallback is needed (degraded false, measured the same in the runner)."""
    scen = short_scenario(tmp_path, "tc1", 21.0, "motoroff",
                          faults=[{"t_s": 20.0, "vehicle": 1, "motor": 2, "speed_loss": 1.0}])
    r = sitl(scen, "motoroff")
    assert r.wait(STARTUP_S + 90.0) == 0, r.stderr()[-3000:]
    r.assert_clean()
    ind = json.loads((r.out / "indicators.json").read_text())
    ref = run(load_scenario(str(scen)), "l1", 1).indicators
    diffs = float_indicator_diffs(ind, ref)
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= REL_TOL, f"{worst}: sitl {ind[worst]!r} vs run {ref[worst]!r}"
    assert ind["degraded"] is ref["degraded"] is False and ind["fallbacks"] == ref["fallbacks"]
    events = (r.out / "events.txt").read_text()
    assert "vehicle 1 STATUSTEXT WARNING: failure injected: motor 2 -100% at t = 20.00 s" in events, events


def test_killed_formation_node_vehicle_hovers_run_degraded(sitl, tmp_path):
    """SIGKILL of formation node 1 while the lockstep runs: autopilot 1 gets no setpoints, holds
    its position (STATUSTEXT "formation lost: holding position") and vehicle 2 flies on with the
    baseline alone; the run reaches its duration and ends 0 as degraded, naming formation1 (in
    the output, indicators.json and events.txt). Vehicle 1 stays within 3 m of where it was 1 s
    after the kill for the rest of the run (the hold is critically damped at 1 rad/s, the
    autopilot's HOLD_KP/KD)."""
    scen = short_scenario(tmp_path, "tc1", 12.0, "killf1")
    r = sitl(scen, "killf1")
    r.wait_for(r"lockstep running", STARTUP_S)
    time.sleep(0.5)
    os.kill(r.pids()["formation1"], signal.SIGKILL)
    code = r.wait(STARTUP_S + 120.0)
    err = r.stderr()
    assert code == 0, err[-3000:]
    r.assert_clean()
    assert "formation1 ended (killed by SIGKILL)" in err and "completed degraded" in err, err[-3000:]
    ind = json.loads((r.out / "indicators.json").read_text())
    assert ind["degraded"] is True and "killed by SIGKILL" in ind["fallbacks"]["processes_lost"]["formation1"]
    assert any("formation1" in x for x in ind["incomplete"])
    events = (r.out / "events.txt").read_text()
    assert "vehicle 1 STATUSTEXT WARNING: formation lost: holding position" in events, events
    assert "process formation1 ended (killed by SIGKILL)" in events, events
    assert "formation node 1 silent" in r.log("formation2")
    summary = json.loads((r.out / "sim" / "simulator_summary.json").read_text())
    assert summary["reason"].startswith("duration") and abs(summary["sim_time_s"] - 12.0) < 0.02
    held = [line for line in r.log("autopilot1").splitlines() if "no formation setpoint at t = " in line]
    t_hold = float(held[0].split("t = ")[1].split(" s")[0])
    ts = np.loadtxt(r.out / "timeseries.csv", delimiter=",", skiprows=1)
    after = ts[:, SLICES["t"].start] >= t_hold + 1.0
    r1 = ts[after][:, SLICES["r1"]]
    drift = np.max(np.linalg.norm(r1 - r1[0], axis=1))
    print(f"\nformation1 killed: vehicle 1 holds from t = {t_hold:.2f} s, drift {drift:.3f} m afterwards")
    assert after.sum() > 100 and drift < 3.0


def test_stopped_autopilot_is_named(sitl, tmp_path):
    """SIGSTOP of autopilot 2 while the lockstep runs: every other process waits for it (the
    simulator for its HIL answer). The launcher names autopilot2 (per-child liveness: its
    process state T), not the simulator or autopilot 1 that noticed; exit 2, everything reaped
    (the stopped child gets SIGKILL after the 10 s SIGTERM grace), no orphans."""
    scen = short_scenario(tmp_path, "tc1", 60.0, "stopap2")
    r = sitl(scen, "stopap2")
    r.wait_for(r"lockstep running", STARTUP_S)
    time.sleep(0.5)
    pid = r.pids()["autopilot2"]
    t0 = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    code = r.wait(60.0)
    took = time.monotonic() - t0
    err = r.stderr()
    r.assert_clean()
    assert code == 2, err[-2000:]
    assert "process autopilot2 stopped answering (process state T" in err, err[-2000:]
    assert "simulator died" not in err and "process autopilot1" not in err
    print(f"\nautopilot2 SIGSTOP: named after {took:.1f} s: {err.strip().splitlines()[-1]}")
    assert took < 30.0  # named before the simulator's own 30 s HIL timeout (world.json link_timeout_s)
