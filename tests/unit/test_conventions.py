"""Frame conventions fixed once: NED world, FRD body, quaternion [w, x, y, z] body -> NED."""
import math

import numpy as np
import pytest

from contract.frames import euler_to_quat, quat_to_dcm, quat_to_euler

pytestmark = pytest.mark.unit


def test_positive_roll_lowers_the_right_side():
    R = quat_to_dcm(euler_to_quat(0.3, 0.0, 0.0))
    # body y (right wing) gets a positive Down component; thrust (-z_B) leans to +East
    assert R[2, 1] == pytest.approx(math.sin(0.3), abs=1e-15)
    assert (-R[:, 2])[1] == pytest.approx(math.sin(0.3), abs=1e-15)


def test_positive_pitch_raises_the_nose_and_yaw_turns_right():
    R = quat_to_dcm(euler_to_quat(0.0, 0.2, 0.0))
    assert R[2, 0] == pytest.approx(-math.sin(0.2), abs=1e-15)  # nose up: forward axis points less Down
    R = quat_to_dcm(euler_to_quat(0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(R[:, 0], [0.0, 1.0, 0.0], atol=1e-15)  # yaw 90 deg: nose East


def test_euler_round_trip_and_unit_quaternion():
    for ang in [(0.1, -0.2, 2.5), (-1.0, 0.5, -3.0), (0.0, 0.0, 0.0)]:
        q = euler_to_quat(*ang)
        assert q @ q == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(quat_to_euler(q), ang, atol=1e-12)
