"""Parameters of the navigation estimator (error-state EKF), PX4 EKF2 style.

Each value is declared once as a ``ParamSpec`` (name <= 16 characters, unit, range, meaning).
The numba cores read them from one packed float64 vector built by :func:`pack_params`;
the ``P_*`` constants are the indices into that vector.

Sensor figures are the paper's Section 4.1 (the receiver's and the IMU's data-sheet values,
which the flight software may know); the rest are tuning choices with their reason.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.params import ParamSpec, defaults, table

PARAMS = table(
    # --- process noise (prediction) ---
    ParamSpec("EKF_GYR_NOISE", math.radians(0.095) * math.sqrt(5.0), "rad/s", 1e-5, 1.0,
              "gyro white noise, 1-sigma per 500 Hz IMU sample: Section 4.1's 0.095 deg/s holds "
              "for the 100 Hz onboard computer, x sqrt(500 / 100) = 0.212 deg/s; angle "
              "random walk added per step is (sigma dt)^2"),
    ParamSpec("EKF_ACC_NOISE", 0.015 * math.sqrt(5.0), "m/s^2", 1e-4, 10.0,
              "accelerometer white noise, 1-sigma per 500 Hz IMU sample: Section 4.1's "
              "0.015 m/s^2 holds for the 100 Hz onboard computer, x sqrt(500 / 100) = "
              "0.0335 m/s^2; velocity random walk added per step is (sigma dt)^2"),
    ParamSpec("EKF_GYR_B_NOISE", 1.0e-5, "rad/s^1.5", 0.0, 1e-2,
              "gyro bias random walk; the paper's gyro has no bias drift, a MEMS in-run "
              "instability of ~0.002 deg/s per minute is allowed so the bias stays trackable"),
    ParamSpec("EKF_ACC_B_NOISE", 2.0e-5, "m/s^2.5", 0.0, 1e-1,
              "accelerometer bias random walk; the paper's biases are constant, this keeps "
              "the bias states open (~1.5e-4 m/s^2 per minute)"),
    # --- initial uncertainty ---
    ParamSpec("EKF_INIT_ATT", math.radians(6.0), "rad", 1e-4, 1.0,
              "initial 1-sigma of each attitude error axis; covers the 5 deg guess error"),
    ParamSpec("EKF_INIT_GYR_B", math.radians(0.3), "rad/s", 1e-6, 0.5,
              "initial 1-sigma of each gyro bias (biases start at zero)"),
    ParamSpec("EKF_INIT_ACC_B", 0.03, "m/s^2", 1e-5, 2.0,
              "initial 1-sigma of each accelerometer bias (biases start at zero): 1.5x the "
              "paper's largest component (0.02 m/s^2). In a steady hover the tilt / "
              "horizontal-bias split is unobservable; a wider prior lets the EKF's "
              "linearisation errors walk the estimate along it (0.05 gave 0.15 deg)"),
    # --- measurement noise (Section 4.1) ---
    ParamSpec("EKF_GPS_P_NE", 0.074, "m", 1e-3, 100.0, "GNSS horizontal position 1-sigma (Section 4.1)"),
    ParamSpec("EKF_GPS_P_D", 0.034, "m", 1e-3, 100.0, "GNSS vertical position 1-sigma (Section 4.1)"),
    ParamSpec("EKF_GPS_V_NE", 0.009, "m/s", 1e-4, 10.0, "GNSS horizontal velocity 1-sigma (Section 4.1)"),
    ParamSpec("EKF_GPS_V_D", 0.005, "m/s", 1e-4, 10.0, "GNSS vertical velocity 1-sigma (Section 4.1)"),
    ParamSpec("EKF_BARO_NOISE", 0.3, "m", 1e-3, 100.0,
              "barometric height 1-sigma; above the sensor's ~0.1 m to cover rotor downwash "
              "and the initial offset, so GNSS height leads and baro smooths"),
    ParamSpec("EKF_HEAD_NOISE", 0.02, "rad", 1e-4, 1.0,
              "magnetic heading 1-sigma (~1.1 deg: local field disturbance and the tilt error "
              "times tan(inclination) enter the tilt-compensated heading)"),
    # --- innovation gates (PX4 EKF2 defaults) ---
    ParamSpec("EKF_GPS_P_GATE", 5.0, "SD", 1.0, 100.0, "GNSS position innovation gate (EKF2_GPS_P_GATE)"),
    ParamSpec("EKF_GPS_V_GATE", 5.0, "SD", 1.0, 100.0, "GNSS velocity innovation gate (EKF2_GPS_V_GATE)"),
    ParamSpec("EKF_BARO_GATE", 5.0, "SD", 1.0, 100.0, "barometric height innovation gate (EKF2_BARO_GATE)"),
    ParamSpec("EKF_HDG_GATE", 5.0, "SD", 1.0, 100.0, "magnetic heading innovation gate"),
    ParamSpec("EKF_GPS_TOUT", 1.0, "s", 0.1, 60.0,
              "after this long without an accepted GNSS position (velocity), the position "
              "(velocity) is reset to the measurement"),
    ParamSpec("EKF_TILT_ALIGN", math.radians(0.5), "rad", 1e-4, 0.5,
              "tilt 1-sigma (sqrt of the two horizontal attitude variances) below which the "
              "yaw is aligned to the magnetometer and heading fusion starts (EKF2 tilt_align)"),
    # --- the autopilot's knowledge of the Earth ---
    ParamSpec("EKF_MAG_DECL", math.radians(3.2), "rad", -math.pi, math.pi,
              "magnetic declination at the operating site, East positive (WMM, Milan ~3.2 deg E)"),
    ParamSpec("EKF_MAG_INCL", math.radians(62.0), "rad", -1.45, 1.45,
              "magnetic inclination (dip) at the operating site, down positive (WMM, Milan "
              "~62 deg); sets the tilt term of the heading Jacobian"),
    ParamSpec("EKF_BARO_TAU", 60.0, "s", 1.0, 3600.0,
              "time constant of the baro offset tracker (baro height minus EKF height), so "
              "that slow pressure drift does not pull the height away from GNSS"),
    # --- state limits ---
    ParamSpec("EKF_ACC_B_LIM", 0.4, "m/s^2", 0.0, 5.0, "accelerometer bias estimate limit per axis (EKF2_ABL_LIM)"),
    ParamSpec("EKF_GYR_B_LIM", math.radians(10.0), "rad/s", 0.0, 1.0, "gyro bias estimate limit per axis"),
)

# what acts when set in flight (``Estimator.set_param`` writes the packed vector in place, from the
# next sensor sample on): noises, gates, timeouts, the baro tracker, the bias limits. Start-only:
# EKF_INIT_* (read once, at the first GNSS fix) and the site's magnetic field EKF_MAG_DECL / _INCL.
LIVE = frozenset(PARAMS) - {"EKF_INIT_ATT", "EKF_INIT_GYR_B", "EKF_INIT_ACC_B", "EKF_MAG_DECL", "EKF_MAG_INCL"}

# indices into the packed parameter vector: the order of PARAMS, then the derived entries.
# The numba cores freeze these integers into their on-disk cache, and numba does not track
# imports: after changing this table, clear autopilot/__pycache__/*.nbi / *.nbc.
_ORDER = list(PARAMS)
P_GYR_NOISE = _ORDER.index("EKF_GYR_NOISE")
P_ACC_NOISE = _ORDER.index("EKF_ACC_NOISE")
P_GYR_B_NOISE = _ORDER.index("EKF_GYR_B_NOISE")
P_ACC_B_NOISE = _ORDER.index("EKF_ACC_B_NOISE")
P_INIT_ATT = _ORDER.index("EKF_INIT_ATT")
P_INIT_GYR_B = _ORDER.index("EKF_INIT_GYR_B")
P_INIT_ACC_B = _ORDER.index("EKF_INIT_ACC_B")
P_GPS_P_NE = _ORDER.index("EKF_GPS_P_NE")
P_GPS_P_D = _ORDER.index("EKF_GPS_P_D")
P_GPS_V_NE = _ORDER.index("EKF_GPS_V_NE")
P_GPS_V_D = _ORDER.index("EKF_GPS_V_D")
P_BARO_NOISE = _ORDER.index("EKF_BARO_NOISE")
P_HEAD_NOISE = _ORDER.index("EKF_HEAD_NOISE")
P_GPS_P_GATE = _ORDER.index("EKF_GPS_P_GATE")
P_GPS_V_GATE = _ORDER.index("EKF_GPS_V_GATE")
P_BARO_GATE = _ORDER.index("EKF_BARO_GATE")
P_HDG_GATE = _ORDER.index("EKF_HDG_GATE")
P_GPS_TOUT = _ORDER.index("EKF_GPS_TOUT")
P_TILT_ALIGN = _ORDER.index("EKF_TILT_ALIGN")
P_MAG_DECL = _ORDER.index("EKF_MAG_DECL")
P_MAG_INCL = _ORDER.index("EKF_MAG_INCL")
P_BARO_TAU = _ORDER.index("EKF_BARO_TAU")
P_ACC_B_LIM = _ORDER.index("EKF_ACC_B_LIM")
P_GYR_B_LIM = _ORDER.index("EKF_GYR_B_LIM")
P_GRAVITY = len(_ORDER)  # m/s^2, derived: WGS84 normal gravity at the first GNSS fix (set at init)
N_PARAMS = P_GRAVITY + 1


def index(name: str) -> int:
    """Where parameter ``name`` sits in the packed vector (KeyError naming the known ones)."""
    if name not in PARAMS:
        raise KeyError(f"unknown estimator parameter {name!r}; known: {', '.join(PARAMS)}")
    return _ORDER.index(name)


def pack_params(values: dict[str, float] | None = None, gravity: float = 9.80665) -> np.ndarray:
    """(N_PARAMS,) float64 vector for the cores: defaults overridden by ``values`` (checked).

    ``gravity`` [m/s^2] is the local gravity magnitude (the wrapper sets it at init from the
    GNSS latitude with :func:`autopilot.estimation.nav_geodesy.normal_gravity`).
    """
    vals = defaults(PARAMS)
    for name, v in (values or {}).items():
        if name not in PARAMS:
            raise ValueError(f"unknown estimator parameter {name!r}; known: {', '.join(PARAMS)}")
        vals[name] = PARAMS[name].check(v)
    if not 9.7 <= gravity <= 9.9:
        raise ValueError(f"gravity {gravity} m/s^2 outside the allowed range [9.7, 9.9] m/s^2")
    out = np.empty(N_PARAMS)
    for i, name in enumerate(_ORDER):
        out[i] = vals[name]
    out[P_GRAVITY] = gravity
    return out
