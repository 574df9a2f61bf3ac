"""Frame conventions, fixed once for the plant and the flight software: NED world, FRD body,
quaternion [w, x, y, z] (Hamilton, body -> NED), SI units.

``quat_to_dcm(q)`` returns R such that v_NED = R @ v_body. Euler angles are ZYX
(yaw psi, pitch theta, roll phi), as in the paper's Section 2.1. numba kernels
(``cache=True``): the plant's dynamics, the estimator and the log kernels call them from
their own kernels; called from Python they take a (4,) float64 array. The arithmetic is the
one both sides had before it moved here, operation for operation (runs stay bit-identical).
Pinned by ``tests/unit/test_conventions.py``.
"""
import math

import numpy as np
from numba import njit


@njit(cache=True)
def quat_to_dcm(q):
    """(4,) unit quaternion body->NED -> (3, 3) R with v_NED = R v_body."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return R


@njit(cache=True)
def euler_to_quat(roll, pitch, yaw):
    """ZYX Euler angles [rad] -> unit quaternion body->NED [w, x, y, z]."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit(cache=True)
def quat_to_euler(q):
    """Unit quaternion body->NED -> (roll, pitch, yaw) [rad], ZYX."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = min(1.0, max(-1.0, s))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
