"""The formation's fallback chain (issue 12, ``autopilot/formation/fallback.py``): each level
entered and left with its counts, the Setpoint.mode it flies, the autopilot's hover hold and its
STATUSTEXT, the cores falling back instead of raising, and the in-process runner flying on
through the crash triggers of the issue (a 2000 kg payload item, one forged sample)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from autopilot.formation.core import FormationNodeCore, step_pair
from autopilot.formation.fallback import (LEVEL_BASELINE, LEVEL_HOVER, LEVEL_NO_SWING, LEVEL_NOMINAL, NO_SWING,
                                          RECOVER_STEPS, FallbackChain, SetpointFollower, count_transitions,
                                          level_of, mode_change_text, setpoint_mode)
from autopilot.protocols.messages import MODE_BASELINE, MODE_HOVER, MODE_L1, Estimate

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[2]
REF = np.array([0.0, 0.0, -50.0])


def _hover(agent, position, t_us=0):
    """A vehicle at rest at ``position`` carrying its half of the 100 kg payload (thrust 1177 N =
    (70 + 50) kg g, specific force -16.8 m/s^2 = -1177 / 70)."""
    return Estimate(agent, t_us, position, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                    np.array([0.0, 0.0, -16.8]), 1177.0)


def _pair(dy_m=5.0):
    return _hover(1, REF + [0.0, dy_m, 0.0]), _hover(2, REF - [0.0, dy_m, 0.0])


def test_chain_degrades_at_once_and_recovers_after_the_hysteresis():
    """RECOVER_S = 1 s at the 100 Hz formation rate: 100 consecutive good steps (the PX4 EKF2
    pattern of a continuous passing period before a source is healthy again)."""
    assert RECOVER_STEPS == 100
    c = FallbackChain(1)
    tr = c.update(0.0, LEVEL_NO_SWING, "geometry")
    assert tr is not None and tr.degraded and c.level == LEVEL_NO_SWING and c.entered["no_swing"] == 1
    for k in range(1, RECOVER_STEPS):  # 99 good steps: still level 1
        assert c.update(0.01 * k, LEVEL_NOMINAL) is None
        c.flown()
    assert c.level == LEVEL_NO_SWING
    c.update(1.0, LEVEL_NO_SWING)  # one bad step resets the streak
    for k in range(RECOVER_STEPS - 1):
        assert c.update(1.01 + 0.01 * k, LEVEL_NOMINAL) is None
    tr = c.update(2.0, LEVEL_NOMINAL)
    assert tr is not None and not tr.degraded and c.level == LEVEL_NOMINAL and c.recoveries == 1
    assert c.steps["no_swing"] == 99  # counted where flown() was called
    # hover straight away, then back to the worst level the recovery window needed (baseline)
    assert c.update(3.0, LEVEL_HOVER).new == LEVEL_HOVER and c.entered["hover"] == 1
    for k in range(RECOVER_STEPS):
        c.update(3.01 + 0.01 * k, LEVEL_BASELINE if k == 50 else LEVEL_NO_SWING)
    assert c.level == LEVEL_BASELINE and c.recoveries == 2
    with pytest.raises(ValueError, match="allowed 0..3"):
        c.update(4.0, 4)


def test_setpoint_modes_and_their_statustext():
    """The mode byte keeps messages.py's MODE_L1 0 / MODE_BASELINE 1 / MODE_HOVER 2 and marks
    level 1 with bit NO_SWING (4); each change of mode is one STATUSTEXT (MAV_SEVERITY names)."""
    for l1 in (True, False):
        for level in range(4):
            assert level_of(setpoint_mode(level, l1), l1) == (level if l1 or level != 2 else LEVEL_NO_SWING)
    assert setpoint_mode(0, True) == MODE_L1 and setpoint_mode(0, False) == MODE_BASELINE
    assert setpoint_mode(1, True) == MODE_L1 | NO_SWING and setpoint_mode(3, True) == MODE_HOVER
    assert mode_change_text(None, MODE_L1) is None and mode_change_text(MODE_L1, MODE_L1) is None
    assert mode_change_text(MODE_L1, MODE_L1 | NO_SWING)[0] == "WARNING"
    assert mode_change_text(MODE_L1, MODE_BASELINE | NO_SWING)[0] == "WARNING"
    assert mode_change_text(MODE_BASELINE, MODE_HOVER)[0] == "CRITICAL"
    assert mode_change_text(MODE_HOVER, MODE_L1)[0] == "INFO"
    assert all(len(mode_change_text(a, b)[1]) <= 50 for a in range(6) for b in range(6)
               if mode_change_text(a, b) is not None)  # STATUSTEXT.text is char[50]
    counts = count_transitions([0, 4, 4, 0, 1, 2, 2, 0], True)
    assert counts == {"entered": {"no_swing": 1, "baseline": 1, "hover": 1}, "recoveries": 2,
                      "steps": {"no_swing": 2, "baseline": 1, "hover": 2}}


def test_follower_holds_position_on_hover_and_without_setpoints():
    """The autopilot's end: a MODE_HOVER setpoint or none flies the position hold around where the
    hover began (a_trim + 1 (r_hold - r) - 2 v: vehicle.position_hold_setpoint, HOLD_KP/KD), a
    formation setpoint its own acceleration; every change is one note (STATUSTEXT + log line)."""
    trim = np.array([0.0, 2.48, -9.8])

    class Sp:
        def __init__(self, mode, accel):
            self.mode, self.accel = mode, np.asarray(accel, float)
    f = SetpointFollower(trim)
    a, notes = f.fly(0.0, Sp(MODE_L1, [1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert np.array_equal(a, [1.0, 0.0, 0.0]) and notes == []
    a, notes = f.fly(0.01, Sp(MODE_HOVER, [0.0, 0.0, 0.0]), np.array([1.0, 0.0, -20.0]), np.zeros(3))
    assert np.allclose(a, trim, atol=0.0) and notes[0][0] == "CRITICAL"
    a, notes = f.fly(0.02, None, np.array([2.0, 0.0, -20.0]), np.array([0.5, 0.0, 0.0]))
    assert np.allclose(a, trim + [-1.0 - 1.0, 0.0, 0.0], rtol=0, atol=1e-12)  # 1 m past, 0.5 m/s away
    assert notes[0][:2] == ("WARNING", "formation lost: holding position") and f.stale
    a, notes = f.fly(0.03, Sp(MODE_L1, [0.5, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert [n[1] for n in notes] == ["formation setpoints back", "formation setpoints back after hover"]
    assert np.array_equal(a, [0.5, 0.0, 0.0]) and not f.hold.active and f.changes == 4


def test_swing_domain_error_no_swing_level_and_recovery():
    """Issue 12's first trigger: vehicles 40 m apart (> 1.98 L = 29.7 m) leave the frame of Eqs.
    (3)-(8). The node flies level 1 (zeta = 0, the baseline and L1 on), counted; back in the
    domain it keeps level 1 for the hysteresis (the estimator runs meanwhile) and recovers on the
    100th good step."""
    node = FormationNodeCore(1, "l1")
    far = (_hover(1, REF + [0.0, 20.0, 0.0]), _hover(2, REF - [0.0, 20.0, 0.0]))
    a, l1_own, l1_other = node.step(0.0, *far, REF, np.zeros(3))
    assert node.level == LEVEL_NO_SWING and "1.98 L" in node.swing_error and node.swing_dropped == 1
    assert np.all(np.isfinite(a)) and node.zeta == 0.0 and node.setpoint_mode() == MODE_L1 | NO_SWING
    assert a[1] < 173.36 / 70.0 - 1.0  # the baseline pulls Agent 1 back to its slot (trim lateral 2.48 m/s^2)
    assert [tr.new for tr in node.transitions] == [LEVEL_NO_SWING]
    for k in range(1, RECOVER_STEPS + 1):
        node.step(0.01 * k, *_pair(), REF, np.zeros(3))
        assert node.level == (LEVEL_NO_SWING if k < RECOVER_STEPS else LEVEL_NOMINAL), k
    assert node.swing_dropped == RECOVER_STEPS and node.chain.recoveries == 1
    assert node.swing.result()[0] != 0.0 or node.zeta == node.swing.result()[0]  # the estimate is in use again


def test_nan_input_and_non_finite_outputs_fall_back_instead_of_raising():
    """A NaN position (the estimator's E_NONFINITE, formerly a ValueError that killed the node):
    the baseline cannot be computed either, so the node flies level 3 (hover, zeros, MODE_HOVER).
    A non-finite L1 output (its predictor state corrupted here on purpose) is level 2: L1 reset
    and off, the baseline alone."""
    node = FormationNodeCore(1, "l1")
    node.step(0.0, *_pair(), REF, np.zeros(3))
    bad = _hover(1, np.array([math.nan, 5.0, -50.0]))
    a, l1_own, l1_other = node.step(0.01, bad, _pair()[1], REF, np.zeros(3))
    assert node.level == LEVEL_HOVER and node.setpoint_mode() == MODE_HOVER
    assert np.array_equal(a, np.zeros(3)) and np.array_equal(l1_other, np.zeros(3))
    assert "r1 is not finite" in node.swing_error
    n2 = FormationNodeCore(1, "l1")
    n2.step(0.0, *_pair(), REF, np.zeros(3))
    n2.core.channels[0].xhat[:] = np.inf  # the forward-swing channel's predictor
    a, l1_own, l1_other = n2.step(0.01, *_pair(), REF, np.zeros(3))
    # the law is strictly proper (l1_step: u(k) reads the filter state of k - 1): the corrupted
    # predictor shows in u one step later
    assert n2.level == LEVEL_NOMINAL and np.all(np.isfinite(l1_own))
    a, l1_own, l1_other = n2.step(0.02, *_pair(), REF, np.zeros(3))
    assert n2.level == LEVEL_BASELINE and n2.setpoint_mode() == MODE_BASELINE | NO_SWING
    assert np.all(np.isfinite(a)) and np.array_equal(l1_own, np.zeros(3)) and np.array_equal(l1_other, np.zeros(3))
    assert np.all(np.isfinite(n2.core.channels[0].xhat)) and not n2.core.channels[0].started  # reset, at rest
    for k in range(3, RECOVER_STEPS + 3):
        n2.step(0.01 * k, *_pair(), REF, np.zeros(3))
    assert n2.level == LEVEL_NOMINAL and n2.core.channels[0].started  # L1 back, restarted at Eq. (35)


def test_pair_equals_two_nodes_through_a_fallback():
    """The runner's fused pair step and the two processes' steps (node 2 without a share while
    node 1 flies level >= 2) give the same numbers and levels step by step, through a geometry
    error, a hover (NaN) and the recoveries: what keeps ``slung run`` = ``slung sitl`` for a
    faulted run."""
    pair = [FormationNodeCore(a, "l1") for a in (1, 2)]
    solo = [FormationNodeCore(a, "l1") for a in (1, 2)]
    for k in range(260):
        e1, e2 = _pair(5.0 + 0.01 * np.sin(0.1 * k))
        if k == 10:
            e1, e2 = _pair(20.0)  # 40 m apart: level 1
        if k == 130:
            e1 = _hover(1, np.array([math.nan, 5.0, -50.0]))  # level 3
        t = 0.01 * k
        res = step_pair(pair[0], pair[1], t, e1, e2, REF, np.zeros(3))
        a1, l1, share = solo[0].step(t, e1, e2, REF, np.zeros(3))
        share_sent = share if solo[0].level < LEVEL_BASELINE else None
        a2, l1_2, _ = solo[1].step(t, e1, e2, REF, np.zeros(3), share=share_sent)
        assert np.array_equal(res, np.array([a1, l1, l1_2, a2])), k
        assert [p.level for p in pair] == [s.level for s in solo], k
        assert pair[1].setpoint_mode(pair[0].level >= 2) == solo[1].setpoint_mode(share_sent is None), k
    assert pair[0].chain.entered == {"no_swing": 1, "baseline": 0, "hover": 1}
    assert pair[0].chain.recoveries == 2 and pair[0].level == LEVEL_NOMINAL


def _scenario(tmp_path, base, name, **changes):
    doc = json.loads((ROOT / "mission_files" / f"{base}.json").read_text())
    doc.update(name=name, **changes)
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(doc))
    return str(p)


def test_runner_flies_on_through_a_2000_kg_payload_item(tmp_path):
    """The issue's mission trigger in the in-process runner: a payload-mass item of 2000 kg (20
    times tc2's, far beyond the two 70 kg vehicles' thrust) at 0.5 s. The run used to raise the
    swing estimator's ValueError; now it completes with the fallbacks counted (measured: level 1
    entered at 2.63 s, both vehicles) and as many recoveries as entries minus the ones still open."""
    from ground_station.inprocess.runner import run
    from ground_station.scenario import load_scenario
    ref = {"type": "waypoints", "acceptance_radius_m": 0.5, "hold_s": 0.5, "timeout_s": 60.0,
           "waypoints": [{"ned_m": [0.0, 0.0, -50.0], "payload_mass_kg": 2000.0},
                         {"ned_m": [10.0, 0.0, -50.0], "payload_mass_kg": 100.0}]}
    r = run(load_scenario(_scenario(tmp_path, "tc2", "heavy", duration_s=4.0, reference=ref)), "l1", 1)
    ind = r.indicators
    assert ind["degraded"] is True and r.series.n == 401  # every step of 4 s flown and logged
    for v in ("vehicle1", "vehicle2"):
        f = ind["fallbacks"][v]
        assert f["entered"]["no_swing"] >= 1 and f["recoveries"] <= f["entered"]["no_swing"]
    falls = [t for t, e in r.events if "vehicle 1 formation falls back to no_swing" in e]
    assert abs(falls[0] - 2.63) < 0.005, r.events


def test_runner_counts_one_forged_sample_exactly(tmp_path):
    """One forged sample (Agent 2's estimate 40 m off at t = 1.00 s, ``forge``): both vehicles
    fly level 1 from 1.00 s and recover on the 100th good step (RECOVER_S = 1 s) at 2.00 s:
    exactly 1 entry, 1 recovery and 100 steps each, 4 events; the e_p_av of the run stays
    within 5 cm of the unforged run's (the swing feedback is a small term; measured 0.357 m)."""
    from ground_station.inprocess.runner import run
    from ground_station.scenario import load_scenario
    s = load_scenario(_scenario(tmp_path, "tc1", "forge", duration_s=3.0))
    r = run(s, "l1", 1, forge=(1.0, 2, (0.0, -40.0, 0.0)))
    clean = run(s, "l1", 1)
    for v in ("vehicle1", "vehicle2"):
        assert r.indicators["fallbacks"][v] == {"entered": {"no_swing": 1, "baseline": 0, "hover": 0},
                                                "recoveries": 1, "steps": {"no_swing": 100, "baseline": 0, "hover": 0}}
    assert r.indicators["fallback_events"] == 4 and r.indicators["degraded"] is True
    assert [round(t, 2) for t, e in r.events if "formation" in e] == [1.0, 1.0, 2.0, 2.0]
    assert clean.indicators["degraded"] is False and clean.indicators["fallback_events"] == 0
    assert abs(r.indicators["e_p_av"] - clean.indicators["e_p_av"]) < 0.05
