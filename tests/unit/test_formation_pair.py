"""The fused formation step (both nodes in one kernel, the in-process runner's path) gives the
same numbers as the two formation node processes' separate ``step`` calls, bit for bit: the
SITL and `slung run` stand on this (issue 6: same indicators)."""
import numpy as np
import pytest

from autopilot.formation.core import FormationNodeCore, step_pair
from autopilot.formation.pointmass_model import trim_forces
from autopilot.protocols.messages import Estimate

pytestmark = pytest.mark.unit


def _samples(k, rng):
    """Two agents hovering around their slots with small motions and IMU-like noise."""
    t = 0.01 * k
    out = []
    for i, (y, sign) in enumerate(((5.0, 1.0), (-5.0, -1.0))):
        roll = sign * 0.1462 + 0.01 * np.sin(0.7 * t + i)
        q = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
        thrust = 1189.5 + 5.0 * np.sin(0.3 * t)
        f_body = np.array([0.0, 0.0, -thrust / 70.0]) + rng.normal(0.0, 0.0067, 3)
        out.append(Estimate(i + 1, round(t * 1e6), np.array([0.3 * np.sin(0.5 * t), y + 0.05 * np.cos(t), -20.0]),
                            np.array([0.15 * np.cos(0.5 * t), -0.05 * np.sin(t), 0.0]), q, f_body, float(thrust)))
    return out


@pytest.mark.parametrize("controller", ["l1", "baseline"])
def test_pair_equals_two_steps(controller):
    pair = [FormationNodeCore(a, controller) for a in (1, 2)]
    solo = [FormationNodeCore(a, controller) for a in (1, 2)]
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    r_ref, v_ref = np.array([0.0, 0.0, -20.0]), np.zeros(3)
    for k in range(400):
        jump = np.array([10.0, 0.0, 0.0]) if k == 200 else None  # one waypoint step (SPEC-NOTES §8)
        if jump is not None:
            r_ref = r_ref + jump
        s_a, s_b = _samples(k, rng_a), _samples(k, rng_b)
        a1, l1, share, a2 = step_pair(pair[0], pair[1], 0.01 * k, s_a[0], s_a[1], r_ref, v_ref, jump)
        b1, m1, share_b = solo[0].step(0.01 * k, s_b[0], s_b[1], r_ref, v_ref, jump)
        b2, _, _ = solo[1].step(0.01 * k, s_b[0], s_b[1], r_ref, v_ref, jump, share=share_b)
        for x, y in ((a1, b1), (l1, m1), (a2, b2), (share, share_b)):
            assert np.array_equal(x, y), f"step {k}: {x} != {y}"
        assert pair[0].zeta == solo[0].zeta and pair[1].zeta == solo[1].zeta
    # sanity: the trim force of Eq. (22) shows in the setpoints (u / m + g e_z, SPEC-NOTES §1)
    u1, _ = trim_forces(70.0, 100.0, 15.0, 9.80665, np.array([0.0, 10.0, 0.0]))
    assert abs(b1[1] - u1[1] / 70.0) < 1.0  # lateral: 2.48 m/s^2 plus the small feedback


def test_swing_domain_error_is_a_flight_event_not_a_crash():
    """Issue 12's first crash trigger: the vehicles 40 m apart (more than 1.98 L = 29.7 m, outside
    the frame of Eqs. (3)-(8)) made the swing estimator raise and the formation node die. Now the
    step flies without the swing feedback (zeta = 0, fallback level 1), counted and explained; back
    in the domain the level holds for the hysteresis (fallback.RECOVER_STEPS). Bad inputs (NaN) no
    longer raise: the node hovers (level 3; tests/unit/test_fallback.py)."""
    import math
    from autopilot.formation.core import FormationNodeCore
    from autopilot.formation.fallback import LEVEL_HOVER, LEVEL_NO_SWING
    node = FormationNodeCore(1, "l1")
    ref = np.array([0.0, 0.0, -50.0])
    from autopilot.protocols.messages import Estimate

    def hover(agent, position):
        return Estimate(agent, 0, position, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, -16.8]),
                        1177.0)
    far1, far2 = hover(1, ref + [0.0, 20.0, 0.0]), hover(2, ref - [0.0, 20.0, 0.0])
    a, l1_own, l1_other = node.step(0.0, far1, far2, ref, np.zeros(3))
    assert node.swing_dropped == 1 and "1.98 L" in node.swing_error and node.level == LEVEL_NO_SWING
    assert np.all(np.isfinite(a)) and node.zeta == 0.0 and not node.swing_valid
    # the baseline still pulls Agent 1 back to its slot 15 m inward: a_y < 0 beyond the trim's
    assert a[1] < 173.36 / 70.0 - 1.0
    near1, near2 = hover(1, ref + [0.0, 5.0, 0.0]), hover(2, ref - [0.0, 5.0, 0.0])
    node.step(0.01, near1, near2, ref, np.zeros(3))
    assert node.swing_dropped == 2 and node.level == LEVEL_NO_SWING  # the hysteresis: 1 of 100 good steps
    bad = hover(1, np.array([math.nan, 5.0, -50.0]))
    node.step(0.02, bad, near2, ref, np.zeros(3))
    assert node.level == LEVEL_HOVER and "r1 is not finite" in node.swing_error
