"""``slung sitl --formation composed`` end to end as real processes (issue 15: a faster SITL by
composition): each formation node runs inside its vehicle's autopilot process (three processes:
the simulator and two autopilots), the same component and messages as the separate nodes, the
vehicles' traffic (Agent 1's Estimate, Reference, L1 share and Setpoint; Agent 2's Estimate) on
Zenoh with the run's credentials and ACL. The in-process runner gives the reference numbers, as
for the separate nodes (test_sitl_run.py, test_sitl_faults.py, which also flies its forged
sample with the nodes composed).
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
COMPOSED = ("--formation", "composed")


def test_composed_tc1_equals_slung_run(sitl, tmp_path):
    """The whole of tc1 (50 s: gust, turbulence, the rotor fault injected over MAVLink at 28 s)
    with the formation nodes composed: exit 0, three processes (no formation process), every
    float indicator within 1e-9 relative of ``slung run`` (measured: 1.6e-16 at most, one
    rounding of an indicator; e_p_av equal to the last bit), the time series' states equal to 1e-9, both nodes' message logs complete (5001
    setpoints each), the Zenoh credentials on."""
    scen = short_scenario(tmp_path, "tc1", 50.0, "tc1composed")
    r = sitl(scen, "composed", extra_cli=COMPOSED)
    code = r.wait(STARTUP_S + 60.0 + 5.0 * 50.0)
    assert code == 0, r.stderr()[-3000:]
    r.assert_clean()
    assert sorted(r.pids()) == ["autopilot1", "autopilot2", "simulator"]
    assert "3 processes up" in r.stderr() and "composed formation nodes" in r.stderr()
    for i in (1, 2):
        assert f"[formation {i} composed] up: controller l1" in r.log(f"autopilot{i}")
    assert json.loads((r.out / "zenoh" / "zenoh_auth.json").read_text())["composed"] is True
    ind = json.loads((r.out / "indicators.json").read_text())
    ref = run(load_scenario(str(scen)), "l1", 1)
    diffs = float_indicator_diffs(ind, ref.indicators)
    worst = max(diffs, key=diffs.get)
    assert len(diffs) >= 9 and diffs[worst] <= REL_TOL, f"{worst}: sitl {ind[worst]!r} vs run {ref.indicators[worst]!r}"
    ts = np.loadtxt(r.out / "timeseries.csv", delimiter=",", skiprows=1)
    assert ts.shape[0] == 5001
    runner = ref.series.arrays()
    for col in ("r1", "r2", "v1", "v2", "r_l", "omega1", "r1_est", "a_sp1", "a_sp2", "a_l1_2", "swing_est",
                "hover_thrust_1", "hte_ratio_2"):
        assert np.max(np.abs(ts[:, SLICES[col]].reshape(runner[col].shape) - runner[col])) <= 1e-9, col
    sp = np.loadtxt(r.out / "setpoints.csv", delimiter=",", skiprows=1)
    assert (sp[:, 1] == 1).sum() == 5001 and (sp[:, 1] == 2).sum() == 5001
    summary = json.loads((r.out / "sim" / "simulator_summary.json").read_text())
    print(f"\ncomposed tc1: lockstep {summary['wall_s']:.1f} s ({summary['real_time_factor']:.2f}x real time); "
          f"worst indicator {worst} {diffs[worst]:.1e}")


def test_composed_share_cut_agent2_falls_back_and_recovers(sitl, tmp_path):
    """Node 1 (inside autopilot 1) withholds Agent 2's L1 share for 1.0 <= t < 2.5 s: node 2
    (inside autopilot 2), which takes the share and node 1's Setpoint over Zenoh, flies the
    baseline exactly in the window (150 BASELINE setpoints, 0 N of L1) and L1 outside it, as
    the separate nodes do (test_sitl_run.py)."""
    scen = short_scenario(tmp_path, "tc1", 4.0, "cutc")
    env = {"SLUNG_SITL_EXTRA_ARGS": json.dumps({"formation1": ["--drop-share-window", "1.0", "2.5"]})}
    r = sitl(scen, "cutc", extra_cli=COMPOSED, env_extra=env)
    assert r.wait(STARTUP_S + 60.0) == 0, r.stderr()[-3000:]
    r.assert_clean()
    log2 = r.log("autopilot2")
    assert "L1 share withheld from t = 1.00 s" in r.log("autopilot1")
    assert log2.count("L1 share missing") == 1 and "L1 share missing at t = 1.00 s" in log2
    assert log2.count("L1 share back") == 1 and "L1 share back at t = 2.50 s" in log2
    sp = np.loadtxt(r.out / "setpoints.csv", delimiter=",", skiprows=1)
    t, agent, mode = sp[:, 0], sp[:, 1].astype(int), sp[:, 2].astype(int)
    a2 = agent == 2
    assert a2.sum() == 401 and (agent == 1).sum() == 401
    cut = a2 & (t >= 1.0 - 1e-9) & (t < 2.5 - 1e-9)
    assert cut.sum() == 150 and np.all(mode[cut] == 1)  # MODE_BASELINE (autopilot/protocols/messages.py)
    assert np.all(mode[a2 & ~cut] == 0) and np.all(mode[agent == 1] == 0)  # MODE_L1
    assert np.all(sp[cut, 6:9] == 0.0)


def test_composed_killed_autopilot_is_named(sitl, tmp_path):
    """SIGKILL of autopilot 2 (with its formation node inside) while the lockstep runs: the
    command ends within 15 s with exit 2 naming autopilot2 and the signal, no orphans."""
    scen = short_scenario(tmp_path, "tc1", 60.0, "killc")
    r = sitl(scen, "killc", extra_cli=COMPOSED)
    r.wait_for(r"lockstep running", STARTUP_S)
    time.sleep(0.5)
    t0 = time.monotonic()
    os.kill(r.pids()["autopilot2"], signal.SIGKILL)
    code = r.wait(20.0)
    took = time.monotonic() - t0
    err = r.stderr()
    r.assert_clean()
    assert code == 2 and "process autopilot2 died (killed by SIGKILL)" in err, err[-2000:]
    assert "Traceback" not in err
    assert took < 15.0
