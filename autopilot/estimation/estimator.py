"""Per-vehicle navigation estimator: a 15-state error-state EKF in the manner of PX4 EKF2.

Cores (numba, pure): :func:`autopilot.estimation.ekf_predict.ekf_predict` (500 Hz strapdown and
covariance), :mod:`autopilot.estimation.ekf_update` (GNSS position/velocity, baro height, magnetic
heading), :func:`ekf_init` below. :class:`Estimator` is a thin wrapper that owns the arrays,
converts the raw sensor units (geodetic GNSS fix, pressure) with the autopilot's own
:mod:`autopilot.estimation.nav_geodesy`, and takes dt from the IMU timestamps.

Design choices (documented for the reviewer):
* Attitude error in NED ("global" rotation vector), biases in body axes.
* No accelerometer levelling in flight: on a vehicle pulled by a 520 N cable or
  accelerating, the specific force is not -g; tilt is observed only through the velocity
  error it makes (GNSS velocity), as in EKF2. Optional levelling at init when static.
* Baro: height relative to the origin, with the offset tracked slowly against the EKF
  height (GNSS leads), see ekf_update.fuse_baro.
* Magnetometer: tilt-compensated heading (declination EKF_MAG_DECL). Its Jacobian carries
  the tan(inclination) x tilt-error term, but the tilt is a Schmidt "consider" state of
  that update: the heading never corrects the tilt, and the filter does not mistake the
  tilt-induced heading error for white noise. Heading fusion starts once the tilt has
  aligned (EKF2 tilt_align), with a one-off yaw reset to the magnetic heading.
* No Earth-rate compensation of the gyro (15 urad/s x cos(lat), far below the gyro noise of
  the paper); no GNSS delay buffer (the plant reports fixes without latency).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.estimation.ekf_predict import (A_TIME, E_BA, E_BG, E_P, E_TH, E_V, N_AUX, N_ERR, N_X,
                                   X_BA, X_BG, X_P, X_Q, X_V, ekf_predict, normalize_quat,
                                   quat_mul_into)
from autopilot.estimation.ekf_update import (N_STATUS, fuse_baro, fuse_gnss, fuse_mag_heading,
                                  heading_innovation)
from autopilot.estimation.estimator_params import PARAMS, index
from autopilot.estimation.estimator_params import (P_GPS_P_D, P_GPS_P_NE, P_GPS_V_D, P_GPS_V_NE,
                                        P_INIT_ACC_B, P_INIT_ATT, P_INIT_GYR_B, P_MAG_DECL,
                                        pack_params)
from autopilot.estimation.nav_geodesy import baro_altitude, normal_gravity, project_ned


@njit(cache=True)
def ekf_init(x, P, aux, status, q_guess, pos_ned, vel_ned, mag_body, prm):
    """Initialise the filter from a first GNSS fix, a magnetometer sample and an attitude guess.

    q_guess (4,) body->NED: its tilt is kept, its yaw replaced by the tilt-compensated
    magnetic heading (declination EKF_MAG_DECL). pos_ned, vel_ned (3,) from the fix; biases
    zero. P diagonal: EKF_INIT_ATT^2 per attitude axis, the GNSS variances, the initial
    bias variances. Baro offset is set by the first baro sample after init.
    """
    for i in range(N_X):
        x[i] = 0.0
    for i in range(4):
        x[X_Q + i] = q_guess[i]
    normalize_quat(x)
    d_yaw = heading_innovation(x[X_Q:X_Q + 4], mag_body, prm[P_MAG_DECL])
    if not math.isnan(d_yaw):
        rz = np.array([math.cos(0.5 * d_yaw), 0.0, 0.0, math.sin(0.5 * d_yaw)])
        quat_mul_into(rz, x[X_Q:X_Q + 4], x[X_Q:X_Q + 4])
        normalize_quat(x)
    for i in range(3):
        x[X_P + i] = pos_ned[i]
        x[X_V + i] = vel_ned[i]
    P[:, :] = 0.0
    for i in range(3):
        P[E_TH + i, E_TH + i] = prm[P_INIT_ATT] ** 2
        P[E_BG + i, E_BG + i] = prm[P_INIT_GYR_B] ** 2
        P[E_BA + i, E_BA + i] = prm[P_INIT_ACC_B] ** 2
    P[E_P, E_P] = P[E_P + 1, E_P + 1] = prm[P_GPS_P_NE] ** 2
    P[E_P + 2, E_P + 2] = prm[P_GPS_P_D] ** 2
    P[E_V, E_V] = P[E_V + 1, E_V + 1] = prm[P_GPS_V_NE] ** 2
    P[E_V + 2, E_V + 2] = prm[P_GPS_V_D] ** 2
    aux[:] = 0.0
    status[:] = 0.0


def level_quat_from_accel(accel_body: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """(4,) attitude with roll/pitch from a static specific force (3,) [m/s^2, body] and ``yaw``.

    Valid only at rest (specific force = -g): roll = atan2(-f_y, -f_z),
    pitch = atan2(f_x, sqrt(f_y^2 + f_z^2)).
    """
    f = np.asarray(accel_body, dtype=float)
    roll = math.atan2(-f[1], -f[2])
    pitch = math.atan2(f[0], math.hypot(f[1], f[2]))
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


class Estimator:
    """One vehicle's navigation filter. Methods take SI sensor values and timestamps [s].

    Outputs (attributes, views into the state, updated in place): ``quat`` (4,) [w, x, y, z]
    body->NED, ``position`` (3,) NED [m] about the origin (the first fix), ``velocity``
    (3,) NED [m/s], ``gyro_bias`` (3,) [rad/s], ``accel_bias`` (3,) [m/s^2]; methods
    :meth:`covariance_diagonal` (15,) and the ``status`` vector (see ekf_update.S_*).
    """

    def __init__(self, params: dict[str, float] | None = None):
        self._user_params = dict(params or {})
        self.prm = pack_params(self._user_params)
        self.x = np.zeros(N_X)
        self.x[X_Q] = 1.0
        self.P = np.zeros((N_ERR, N_ERR))
        self.aux = np.zeros(N_AUX)
        self.status = np.zeros(N_STATUS)
        self._work = np.zeros((N_ERR, N_ERR))
        self.initialised = False
        self.origin = (0.0, 0.0, 0.0)  # lat [rad], lon [rad], alt [m] of the NED origin
        self._t_imu = None
        self.quat = self.x[X_Q:X_Q + 4]
        self.position = self.x[X_P:X_P + 3]
        self.velocity = self.x[X_V:X_V + 3]
        self.gyro_bias = self.x[X_BG:X_BG + 3]
        self.accel_bias = self.x[X_BA:X_BA + 3]

    def set_param(self, name: str, value: float) -> None:
        """Change parameter ``name`` (``estimator_params.LIVE`` in flight) from the next sample on:
        the packed vector is written in place (the cores read it each call) and the value kept for
        a later ``initialise``. ValueError naming the range."""
        k = index(name)  # KeyError for an unknown name
        self.prm[k] = self._user_params[name] = PARAMS[name].check(value)

    # ------------------------------------------------------------------ init
    def initialise(self, lat: float, lon: float, alt: float, vel_ned, mag_body, q_guess=None,
                   accel_static=None, pressure: float | None = None,
                   origin: tuple | None = None) -> None:
        """Start the filter at the first GNSS fix (lat, lon [rad], alt [m], vel (3,) [m/s]).

        ``origin`` (lat [rad], lon [rad], alt [m]) is the local NED origin (a shared home, as
        MAVLink SET_GPS_GLOBAL_ORIGIN sets it); default: the fix itself. Tilt from
        ``q_guess`` (4,), or from ``accel_static`` (3,) [m/s^2] when the vehicle is known to
        be at rest; yaw from ``mag_body`` (3,) [gauss]. ``pressure`` [Pa], if given, sets
        the baro offset now (else the first baro sample does).
        """
        origin = (lat, lon, alt) if origin is None else origin
        for name, v in (("lat", lat), ("origin lat", origin[0])):
            if not (-math.pi / 2 <= v <= math.pi / 2):
                raise ValueError(f"initialise: {name} {v} rad outside [-pi/2, pi/2]")
        self.origin = tuple(float(c) for c in origin)
        self.prm = pack_params(self._user_params, gravity=normal_gravity(lat, alt))
        if accel_static is not None:
            q0 = level_quat_from_accel(accel_static)
        elif q_guess is not None:
            q0 = np.asarray(q_guess, dtype=float)
        else:
            raise ValueError("initialise: give q_guess (4,) or accel_static (3,) for the tilt")
        pos0 = np.array(project_ned(lat, lon, alt, *self.origin))
        ekf_init(self.x, self.P, self.aux, self.status, q0, pos0,
                 np.asarray(vel_ned, dtype=float), np.asarray(mag_body, dtype=float), self.prm)
        self.initialised = True
        self._t_imu = None
        if pressure is not None:
            fuse_baro(self.x, self.P, self.aux, self.status, baro_altitude(pressure), self.prm)

    # ------------------------------------------------------------------ sensors
    def predict(self, t: float, gyro, accel) -> None:
        """IMU sample at time t [s]: body rate (3,) [rad/s], specific force (3,) [m/s^2]."""
        ekf_predict(self.x, self.P, self.aux, self._work, gyro, accel, self.imu_interval(t), self.prm)

    def imu_interval(self, t: float) -> float:
        """dt [s] from the previous IMU sample's time to this one's, t [s] (0 for the first
        sample since ``initialise``: ``ekf_predict`` then only stores it); t is remembered."""
        dt = 0.0 if self._t_imu is None else t - self._t_imu
        self._t_imu = t
        return dt

    @property
    def work(self) -> np.ndarray:
        """(N_ERR, N_ERR) scratch matrix of ``ekf_predict`` (no meaning between calls)."""
        return self._work

    def update_gnss(self, lat: float, lon: float, alt: float, vel_ned) -> None:
        """GNSS fix: geodetic lat, lon [rad], alt [m] (WGS84 ellipsoid), velocity NED (3,) [m/s]."""
        n, e, d = project_ned(lat, lon, alt, *self.origin)
        fuse_gnss(self.x, self.P, self.aux, self.status, np.array([n, e, d]),
                  np.asarray(vel_ned, dtype=float), self.prm)

    def update_baro(self, pressure: float, temperature: float | None = None) -> None:
        """Barometer: static pressure [Pa]. The temperature [K] is not used (ISA altitude, as PX4)."""
        fuse_baro(self.x, self.P, self.aux, self.status, baro_altitude(pressure), self.prm)

    def update_mag(self, mag_body) -> None:
        """Magnetometer sample (3,) [gauss, body FRD]."""
        fuse_mag_heading(self.x, self.P, self.status, np.asarray(mag_body, dtype=float), self.prm)

    # ------------------------------------------------------------------ outputs
    def covariance_diagonal(self) -> np.ndarray:
        """(15,) variances: attitude [rad^2] (NED axes), pos [m^2], vel [(m/s)^2], biases."""
        return np.diag(self.P).copy()

    @property
    def time(self) -> float:
        """Filter time [s]: sum of the IMU intervals since init."""
        return float(self.aux[A_TIME])
