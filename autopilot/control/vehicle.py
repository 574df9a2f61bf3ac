"""One vehicle's flight software below the formation layer: estimator + inner loops.

The autopilot process and the in-process runner both drive this object with the same
decoded HIL samples (``autopilot/protocols/hil_decode.py``) in the same order:

    on_sensor(t, sample, fields_updated)   every HIL_SENSOR (500 Hz): IMU predict, mag, baro
    on_gps(t, fix)                          every HIL_GPS (10 Hz)
    set_accel_setpoint(a_sp, yaw_sp)        from the formation node (100 Hz), held
    control(t) -> rotor speed commands      after each HIL_SENSOR

Time comes from the sample timestamps only. The EKF's local NED origin is a common
reference (the mission's home, as MAVLink's SET_GPS_GLOBAL_ORIGIN sets it), so that both
vehicles' estimates live in one frame.

Fast paths for the in-process runner (same numbers, fewer Python steps): ``on_hil_sensor``
takes the raw float32 HIL_SENSOR values and ``control_hil`` writes the float32
HIL_ACTUATOR_CONTROLS values, each one numba call (``_sensor_core``, ``_control_core``) that
chains the same cores in the same order as the dict path (decode, EKF predict, accelerometer
sum, mag, baro; rate = gyro - bias, ``inner_step``, encode). ``on_sensor`` runs the same
``_sensor_core``, so the SITL autopilot and the runner share one implementation.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from contract.compiled import bind_on_first_call
from autopilot.control.accel_setpoint import accel_to_attitude
from autopilot.control.control_params import AC_SIZE, ATT_SIZE, RC_SIZE
from autopilot.estimation.ekf_predict import X_BA, X_BG, X_P, X_Q, X_V, ekf_predict
from autopilot.estimation.ekf_update import fuse_baro, fuse_mag_heading
from autopilot.estimation.estimator import Estimator
from autopilot.estimation import hover_thrust as hte
from autopilot.estimation.hover_thrust import hte_sample, scaled_accel_setpoint, thrust_scale, thrust_up_fraction, vertical_acceleration
from contract.hil import FLAG_ABS_PRESSURE, FLAGS_IMU, FLAGS_MAG
from autopilot.protocols.messages import (E_ACCEL, E_HOVER, E_INNOV, E_POS, E_QUAT, E_RATIO, E_SIZE, E_THRUST,
                                           E_VEL, Estimate)
from autopilot.protocols.hil_decode import (SM_ACCEL, SM_GYRO, SM_MAG,
                                  SM_PRESSURE, SM_SIZE, SM_TEMPERATURE, decode_hil_sensor_into,
                                  encode_actuator_controls_into)
from autopilot.estimation.nav_geodesy import baro_altitude
from autopilot.control.control_params import PARAMS as CONTROL_PARAMS
from autopilot.nominal import PARAMS as NOMINAL
from autopilot.control.control_params import AC_G, AC_MASS, max_collective_thrust
from autopilot.control.rate_control import D_SIZE, D_THRUST, D_UNALLOC, RS_SIZE, InnerLoop, inner_step

R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air (ISO 2533)

# the vehicle's float64 sensor buffer: the last decoded sample (hil_decode SM_* layout), the
# held IMU and magnetometer values, the bias-corrected specific force summed since the last
# formation sample (body FRD, m/s^2)
V_SAMPLE, V_GYRO, V_ACCEL, V_MAG, V_ACC_SUM = 0, SM_SIZE, SM_SIZE + 3, SM_SIZE + 6, SM_SIZE + 9
V_SIZE = SM_SIZE + 12

# the inner loop's arrays in one float64 block (one kernel argument instead of eight): name,
# shape; InnerLoop keeps its attributes as views into the block (same values, updated in place)
N_ROT = 8  # rotors of the allocation (nominal.py octarotor)
CTL_FIELDS = (("rate_state", (RS_SIZE,)), ("omega_prev", (N_ROT,)), ("diag", (D_SIZE,)),
              ("acc_cfg", (AC_SIZE,)), ("att_cfg", (ATT_SIZE,)), ("rate_cfg", (RC_SIZE,)),
              ("B", (4, N_ROT)), ("B_inv", (N_ROT, 4)))
C_RS = 0
C_OMP = C_RS + RS_SIZE
C_DIAG = C_OMP + N_ROT
C_ACC = C_DIAG + D_SIZE
C_ATT = C_ACC + AC_SIZE
C_RC = C_ATT + ATT_SIZE
C_B = C_RC + RC_SIZE
C_BINV = C_B + 4 * N_ROT
C_B0 = C_BINV + 4 * N_ROT  # then the vehicle's own: nominal-density B and B_inv (ROT_RHO_REF)
C_B0INV = C_B0 + 4 * N_ROT
C_SIZE = C_B0INV + 4 * N_ROT


@njit(cache=True)
def _sensor_core(flags, run_est, dt, buf, x, P, aux, status, work, prm, blk, rho_ref, rho_comp):
    """One sensor sample (already in buf[V_SAMPLE:], SI) -> held values and the estimator.

    flags: HIL_SENSOR fields_updated; run_est: the estimator is initialised; dt [s]: IMU
    interval for ``ekf_predict`` (0 on the first sample); blk (C_SIZE,) the control block;
    rho_ref [kg/m^3], rho_comp (bool): ROT_RHO_REF, ROT_RHO_COMP. Order as the dict path always
    had: hold mag, baro density scaling of the rotor model, hold IMU, then IMU predict and the
    specific-force sum, mag fusion, baro fusion. Returns the new density ratio, or -1.0 when
    this sample did not set one.
    """
    ratio = -1.0
    if flags & FLAG_ABS_PRESSURE and rho_comp:  # thrust ~ rho Omega^2: B = B0 rho / rho_ref
        rho = buf[V_SAMPLE + SM_PRESSURE] / (R_AIR * buf[V_SAMPLE + SM_TEMPERATURE])
        ratio = rho / rho_ref
        for i in range(4 * N_ROT):
            blk[C_B + i] = blk[C_B0 + i] * ratio
            blk[C_BINV + i] = blk[C_B0INV + i] / ratio
    if flags & FLAGS_MAG:
        for i in range(3):
            buf[V_MAG + i] = buf[V_SAMPLE + SM_MAG + i]
    if flags & FLAGS_IMU:
        for i in range(3):
            buf[V_GYRO + i] = buf[V_SAMPLE + SM_GYRO + i]
            buf[V_ACCEL + i] = buf[V_SAMPLE + SM_ACCEL + i]
    if not run_est:
        return ratio
    if flags & FLAGS_IMU:
        ekf_predict(x, P, aux, work, buf[V_GYRO:V_GYRO + 3], buf[V_ACCEL:V_ACCEL + 3], dt, prm)
        for i in range(3):
            buf[V_ACC_SUM + i] += buf[V_ACCEL + i] - x[X_BA + i]
    if flags & FLAGS_MAG:
        fuse_mag_heading(x, P, status, buf[V_MAG:V_MAG + 3], prm)
    if flags & FLAG_ABS_PRESSURE:
        fuse_baro(x, P, aux, status, baro_altitude(buf[V_SAMPLE + SM_PRESSURE]), prm)
    return ratio


@njit(cache=True)
def _hil_sensor_core(values, flags, run_est, dt, buf, x, P, aux, status, work, prm, blk, rho_ref, rho_comp):
    """``decode_hil_sensor_into`` of the float32 HIL_SENSOR values (13,), then ``_sensor_core``."""
    decode_hil_sensor_into(values, buf[V_SAMPLE:V_SAMPLE + SM_SIZE])
    return _sensor_core(flags, run_est, dt, buf, x, P, aux, status, work, prm, blk, rho_ref, rho_comp)


@njit(cache=True)
def _control_core(blk, x, q, buf, a_sp, yaw_sp, dt, u_min, u_max, lag_gain, rotor_tau, omega_max,
                  controls, hte_st, hte_cfg, run_hte):
    """Hover-thrust estimate, then rate = held gyro - estimated gyro bias, ``inner_step`` -> rotor
    speed commands (8,) [rad/s].

    blk (C_SIZE,): the inner loop's arrays (CTL_FIELDS); x: the estimator state (gyro and
    accelerometer bias, velocity); q (4,) attitude; buf (V_SIZE,) the held sensor values.
    run_hte (0/1, the estimator is initialised): the vertical acceleration of this sample with
    the thrust the inner loop allocated at the previous step go to ``hover_thrust.hte_sample``;
    the acceleration setpoint is scaled by the estimate in use (``thrust_scale``) before the
    chain. With omega_max > 0 also the HIL_ACTUATOR_CONTROLS values
    (``encode_actuator_controls``) into controls (16,) float32.
    """
    g = blk[C_ACC + AC_G]
    if run_hte:
        t_alloc = blk[C_DIAG + D_THRUST] - blk[C_DIAG + D_UNALLOC]
        if t_alloc > 0.0:
            f = np.empty(3)
            for i in range(3):
                f[i] = buf[V_ACCEL + i] - x[X_BA + i]
            vxy = np.sqrt(x[X_V] * x[X_V] + x[X_V + 1] * x[X_V + 1])
            hte_sample(hte_st, hte_cfg, dt, vertical_acceleration(q, f, g),
                       t_alloc * thrust_up_fraction(q) / hte_cfg[hte.HC_TFULL], x[X_V + 2], vxy)
    a_use = np.empty(3)
    scaled_accel_setpoint(a_sp, thrust_scale(hte_st, hte_cfg), g, a_use)
    rate = np.empty(3)
    for i in range(3):
        rate[i] = buf[V_GYRO + i] - x[X_BG + i]
    cmd = inner_step(blk[C_RS:C_OMP], blk[C_OMP:C_DIAG], q, rate, a_use, yaw_sp, dt, blk[C_ACC:C_ATT],
                     blk[C_ATT:C_RC], blk[C_RC:C_B], blk[C_B:C_BINV].reshape((4, N_ROT)),
                     blk[C_BINV:C_B0].reshape((N_ROT, 4)), u_min, u_max, lag_gain, rotor_tau,
                     blk[C_DIAG:C_ACC])
    if omega_max > 0.0:
        encode_actuator_controls_into(cmd, omega_max, controls)
    return cmd


@njit(cache=True)
def _estimate_core(x, buf, accel_n, out):
    """The Estimate's position, velocity, quat (``messages.E_*`` layout of out (E_SIZE,)) from the
    estimator state x, and the mean bias-corrected specific force over accel_n IMU samples (the
    held sample minus the bias if none); resets the sum in buf."""
    for i in range(3):
        out[E_POS + i] = x[X_P + i]
        out[E_VEL + i] = x[X_V + i]
    for i in range(4):
        out[E_QUAT + i] = x[X_Q + i]
    for i in range(3):
        if accel_n:
            out[E_ACCEL + i] = buf[V_ACC_SUM + i] / accel_n
        else:
            out[E_ACCEL + i] = buf[V_ACCEL + i] - x[X_BA + i]
        buf[V_ACC_SUM + i] = 0.0


def position_hold_setpoint(a_trim, kp: float, kd: float, r_hold, r, v, v_ref=None) -> np.ndarray:
    """The position-hold law on the kinematic acceleration setpoint (3,) NED [m/s^2]:

        a_sp = a_trim + kp (r_hold - r) - kd (v - v_ref)

    a_trim (3,) [m/s^2] the setpoint that holds the vehicle at rest; kp [1/s^2], kd [1/s];
    r_hold, r (3,) NED [m] the hold point and the position; v, v_ref (3,) [m/s] the velocity and
    the hold point's (None: at rest). The autopilot process's fallback without formation
    setpoints and the single-vehicle scenario's position loop."""
    dv = v if v_ref is None else v - v_ref
    return a_trim + kp * (r_hold - r) - kd * dv


LIVE_CONTROL_PARAMS = frozenset(CONTROL_PARAMS) - {"MC_RATE_HZ"}  # VehicleAutopilot.set_control_params


def vehicle_options(values: dict) -> dict:
    """VehicleAutopilot's keyword options from parameter values by name (the served tables'
    union, e.g. ``ParamServer.values`` or ``--param``): each table's names go to its core."""
    from autopilot.control import control_params
    from autopilot.estimation import estimator_params
    pick = lambda table: {k: float(v) for k, v in values.items() if k in table}  # noqa: E731
    return {"control_overrides": pick(control_params.PARAMS), "estimator_params": pick(estimator_params.PARAMS),
            "hte_params": pick(hte.PARAMS), "nominal_values": pick(NOMINAL)}


def _pack_inner(inner: InnerLoop) -> np.ndarray:
    """Move the InnerLoop's arrays into one (C_SIZE,) block; its attributes become views.
    The block's B0, B0_inv hold copies of B, B_inv (the rotor model at ROT_RHO_REF)."""
    blk = np.empty(C_SIZE)
    blk[C_B0:C_B0INV] = np.asarray(inner.B).ravel()
    blk[C_B0INV:C_SIZE] = np.asarray(inner.B_inv).ravel()
    o = 0
    for name, shape in CTL_FIELDS:
        a = getattr(inner, name)
        if a.shape != shape or a.dtype != np.float64:
            raise ValueError(f"VehicleAutopilot: InnerLoop.{name} has shape {a.shape} {a.dtype}; "
                             f"allowed {shape} float64")
        n = a.size
        view = blk[o:o + n].reshape(shape)
        view[...] = a
        setattr(inner, name, view)
        o += n
    return blk


class VehicleAutopilot:
    """Estimator and control chain of one octarotor (agent index 0 or 1).

    origin: (lat [rad], lon [rad], alt [m]) of the shared local NED frame.
    a_sp0: initial kinematic acceleration setpoint (3,) NED [m/s^2], e.g. the hover trim of
    the formation; it also gives the initial attitude guess of the estimator (the attitude
    the autopilot was holding: a hot start in hover).
    """

    def __init__(self, index: int, origin: tuple, a_sp0, yaw_sp: float = 0.0,
                 control_overrides: dict | None = None, estimator_params: dict | None = None,
                 hte_params: dict | None = None, nominal_values: dict | None = None):
        """``nominal_values``: the vehicle model the control chain assumes (``nominal.py`` names:
        VEH_MASS, VEH_J*, ROT_KT, ROT_KQ, ROT_ARM, ROT_OMEGA_MIN/MAX, ROT_TAU, ROT_RHO_*; each
        range-checked, the rest at their defaults; read once, at start)."""
        self.index = index
        self.origin = tuple(float(c) for c in origin)
        nv = {k: p.default for k, p in NOMINAL.items()}
        nv.update({k: NOMINAL[k].check(x) for k, x in (nominal_values or {}).items() if k in NOMINAL})
        self.nominal = nv
        self.estimator = Estimator(estimator_params)
        self.inner = InnerLoop(control_overrides, nv)
        self.a_sp = np.array(a_sp0, dtype=float)
        self.yaw_sp = float(yaw_sp)
        self._t_ctrl: float | None = None
        self._buf = np.zeros(V_SIZE)  # layout V_*
        self._last_gyro = self._buf[V_GYRO:V_GYRO + 3]  # views, written by _sensor_core
        self._last_accel = self._buf[V_ACCEL:V_ACCEL + 3]
        self._mag_held = self._buf[V_MAG:V_MAG + 3]
        self._accel_sum = self._buf[V_ACC_SUM:V_ACC_SUM + 3]  # bias-corrected specific force summed since the last snapshot
        self._mag: np.ndarray | None = None  # _mag_held once a magnetometer sample came
        self._pressure: float | None = None
        self._q_level = np.array([1.0, 0.0, 0.0, 0.0])  # attitude used before the estimator starts
        self._no_controls = np.zeros(16, dtype=np.float32)
        self.rotor_cmd = np.zeros(8)
        self.inner_rate_hz = CONTROL_PARAMS["MC_RATE_HZ"].default  # Hz
        self.inner_period = 1.0 / self.inner_rate_hz  # s
        self._rho_ref = nv["ROT_RHO_REF"]
        self._rho_comp = nv["ROT_RHO_COMP"] > 0.5
        self._ctl = _pack_inner(self.inner)
        self._B0 = self._ctl[C_B0:C_B0INV].reshape((4, N_ROT))  # rotor model at ROT_RHO_REF
        self._B0_inv = self._ctl[C_B0INV:C_SIZE].reshape((N_ROT, 4))
        self.density_ratio = 1.0  # air density / ROT_RHO_REF applied to the rotor model
        self._accel_n = 0
        # hover-thrust estimator (hover_thrust.py): the nominal hover thrust T_h0 is the vertical
        # thrust of the setpoint the vehicle starts with (the formation trim of Eq. (22), or m g)
        acc = self.inner.acc_cfg
        hv = hte.values(hte_params)
        self.nominal_hover_thrust = float(acc[AC_MASS] * (acc[AC_G] - self.a_sp[2]))  # N
        self.hte_cfg = hte.config(hv, self.nominal_hover_thrust, float(acc[AC_G]),
                                  max_collective_thrust(nv),
                                  float(self.inner_rate_hz))
        self.hte_state = hte.new_state(hv, self.hte_cfg, self.nominal_hover_thrust)
        # the kernels this object calls (numba dispatchers; ``bind_kernels`` makes them direct)
        self._hil_sensor_kernel = _hil_sensor_core
        self._control_kernel = _control_core
        self._estimate_kernel = _estimate_core

    def bind_kernels(self) -> None:
        """Call the sensor, control and estimate kernels through their compiled entries from
        their next call on (``contract.compiled.bind_on_first_call``: the same machine code
        without the per-call type resolution). Only for a caller that passes the same arrays
        (types) on every call: the in-process lockstep, whose HIL_SENSOR values and
        HIL_ACTUATOR_CONTROLS rows are fixed buffers; not the autopilot process, whose values
        come from the wire."""
        for attribute, kernel in (("_hil_sensor_kernel", _hil_sensor_core), ("_control_kernel", _control_core),
                                  ("_estimate_kernel", _estimate_core)):
            setattr(self, attribute, bind_on_first_call(self, attribute, kernel))

    # ------------------------------------------------------------------ sensors
    def on_sensor(self, t: float, sample: dict, fields_updated: int) -> None:
        """One HIL_SENSOR at time t [s] (decoded SI sample, fields_updated bitmask)."""
        b = self._buf
        if fields_updated & FLAGS_MAG:
            b[V_SAMPLE + SM_MAG:V_SAMPLE + SM_MAG + 3] = sample["mag"]
        if fields_updated & FLAG_ABS_PRESSURE:
            b[V_SAMPLE + SM_PRESSURE] = sample["pressure"]
            b[V_SAMPLE + SM_TEMPERATURE] = sample["temperature"]
        if fields_updated & FLAGS_IMU:
            b[V_SAMPLE + SM_GYRO:V_SAMPLE + SM_GYRO + 3] = sample["gyro"]
            b[V_SAMPLE + SM_ACCEL:V_SAMPLE + SM_ACCEL + 3] = sample["accel"]
        self.on_hil_sensor(t, None, fields_updated)

    def on_hil_sensor(self, t: float, values, fields_updated: int) -> None:
        """``on_sensor`` of the raw HIL_SENSOR: values (13,) float32 in the field order of
        ``simulator.process.hil_codec.SENSOR_FIELDS`` (MAVLink units), decoded as ``decode_hil_sensor``.
        (values None: the decoded sample is already in the buffer, as ``on_sensor`` puts it.)"""
        est = self.estimator
        run_est = est.initialised
        dt = 0.0
        if run_est and fields_updated & FLAGS_IMU:  # as Estimator.predict: dt from the IMU stamps
            dt = est.imu_interval(t)
            self._accel_n += 1
        if values is None:
            ratio = _sensor_core(fields_updated, run_est, dt, self._buf, est.x, est.P, est.aux, est.status,
                                 est.work, est.prm, self._ctl, self._rho_ref, self._rho_comp)
        else:
            ratio = self._hil_sensor_kernel(values, fields_updated, run_est, dt, self._buf, est.x, est.P, est.aux,
                                     est.status, est.work, est.prm, self._ctl, self._rho_ref, self._rho_comp)
        if fields_updated & FLAGS_MAG:
            self._mag = self._mag_held
        if fields_updated & FLAG_ABS_PRESSURE:
            self._pressure = float(self._buf[V_SAMPLE + SM_PRESSURE])
            if self._rho_comp:
                self.density_ratio = ratio

    def on_gps(self, t: float, fix: dict) -> None:
        """One HIL_GPS (decoded): initialise the estimator on the first fix, then fuse."""
        est = self.estimator
        if not est.initialised:
            if self._mag is None:
                return
            _, q_guess, _, _ = accel_to_attitude(self.a_sp, self.yaw_sp, self.inner.acc_cfg)
            est.initialise(fix["lat"], fix["lon"], fix["alt"], fix["vel_ned"], self._mag,
                           q_guess=q_guess, pressure=self._pressure, origin=self.origin)
            est.predict(t, self._last_gyro, self._last_accel)  # first IMU sample of the filter
            return
        est.update_gnss(fix["lat"], fix["lon"], fix["alt"], fix["vel_ned"])

    # ------------------------------------------------------------------ setpoints, control
    def set_accel_setpoint(self, a_sp, yaw_sp: float | None = None) -> None:
        """Kinematic acceleration setpoint (3,) NED [m/s^2] (thrust = m (a_sp - g e_z))."""
        self.a_sp[:] = a_sp
        if yaw_sp is not None:
            self.yaw_sp = float(yaw_sp)

    def control(self, t: float, q=None, rate=None) -> np.ndarray:
        """Rotor speed commands (8,) [rad/s] after the sensor sample at time t [s].

        dt is the interval between two calls' sample times; the first call uses the nominal
        inner-loop period. ``q``, ``rate``: attitude and body rate to use instead of the
        estimates (the runner's explicitly named oracle mode only).
        """
        if q is None and rate is None:
            return self._control(t, 0.0, self._no_controls)
        dt = self.inner_period if self._t_ctrl is None else t - self._t_ctrl
        self._t_ctrl = t
        if q is None:
            q = self.estimator.quat if self.estimator.initialised else self._q_level.copy()
        if rate is None:
            rate = self._last_gyro - self.estimator.gyro_bias
        self.rotor_cmd = self.inner.step(q, rate, self.a_sp, self.yaw_sp, dt)
        return self.rotor_cmd

    def control_hil(self, t: float, omega_max: float, controls: np.ndarray) -> np.ndarray:
        """``control(t)``, and its HIL_ACTUATOR_CONTROLS values (``encode_actuator_controls``
        with omega_max [rad/s] > 0) written into controls (16,) float32; returns the commands."""
        if not omega_max > 0.0:
            raise ValueError(f"control_hil: omega_max = {omega_max} rad/s must be > 0")
        return self._control(t, float(omega_max), controls)

    def _control(self, t: float, omega_max: float, controls: np.ndarray) -> np.ndarray:
        dt = self.inner_period if self._t_ctrl is None else t - self._t_ctrl
        self._t_ctrl = t
        if not dt > 0.0:
            raise ValueError(f"InnerLoop.step: dt = {dt} s must be > 0 (from the sample timestamps)")
        est, inn = self.estimator, self.inner
        self.rotor_cmd = self._control_kernel(self._ctl, est.x, est.quat if est.initialised else self._q_level,
                                       self._buf, self.a_sp, float(self.yaw_sp), float(dt), inn.u_min,
                                       inn.u_max, inn.lag_gain, inn.rotor_tau, omega_max, controls,
                                       self.hte_state, self.hte_cfg, int(est.initialised))
        return self.rotor_cmd

    def set_control_params(self, overrides: dict) -> None:
        """Control gains and limits changed in flight (``LIVE_CONTROL_PARAMS``; PX4's controllers
        take them at their next parameter update): the attitude and rate configurations and the
        acceleration chain's tilt and thrust limits are rewritten in place in the control block;
        integrators, filters and the allocation keep their state. ``overrides``: control
        parameters by name (the others keep their defaults)."""
        from autopilot.control import control_params as cp
        v = cp.values({k: x for k, x in overrides.items() if k in cp.PARAMS})
        inn = self.inner
        inn.att_cfg[...] = cp.attitude_config(v)
        inn.rate_cfg[...] = cp.rate_config(v, cp.inertia_of(self.nominal))
        acc = cp.accel_config(v, self.nominal)
        for k in (cp.AC_TILT, cp.AC_TMIN, cp.AC_TMAX):
            inn.acc_cfg[k] = acc[k]
        inn.lag_gain = v["MC_LAG_COMP"]

    def use_hover_thrust_estimate(self, on: bool) -> None:
        """MPC_USE_HTE in flight: the thrust conversion takes (or stops taking) the estimate in use."""
        self.hte_cfg[hte.HC_USE] = 1.0 if on else 0.0

    # ------------------------------------------------------------------ outputs
    def hover_thrust_estimate(self) -> dict:
        """PX4's ``hover_thrust_estimate`` topic: hover_thrust (normalised) and in N, its variance,
        accel_innov [m/s^2], accel_innov_var, accel_innov_test_ratio, accel_noise_var, valid, and
        the scale the thrust conversion uses (T_h / T_h0; 1 with MPC_USE_HTE = 0)."""
        st, cfg = self.hte_state, self.hte_cfg
        return {"hover_thrust": float(st[hte.HT_EST]), "hover_thrust_n": float(st[hte.HT_EST] * cfg[hte.HC_TFULL]),
                "hover_thrust_var": float(st[hte.HT_VAR]), "accel_innov": float(st[hte.HT_INNOV]),
                "accel_innov_var": float(st[hte.HT_INNOV_VAR]), "accel_innov_test_ratio": float(st[hte.HT_RATIO]),
                "accel_noise_var": float(st[hte.HT_ACCVAR]), "valid": bool(st[hte.HT_VALID] > 0.5),
                "thrust_scale": float(thrust_scale(st, cfg))}

    def formation_estimate(self, agent: int, time_usec: int, seq: int = 0) -> Estimate:
        """What the formation layer receives at a formation step, the Zenoh ``Estimate`` of
        ``agent`` (1 or 2) stamped ``time_usec`` [us]:

        position, velocity (NED, m, m/s), quat [w, x, y, z], the bias-corrected specific force
        (body FRD, m/s^2) averaged over the IMU samples since the previous call, and the
        collective thrust [N] of the last inner-loop step (nominal rotor model); for the logs,
        the hover-thrust estimate [N], its last innovation test ratio and innovation [m/s^2].
        """
        v = np.empty(E_SIZE)
        self._estimate_kernel(self.estimator.x, self._buf, self._accel_n, v)
        self._accel_n = 0
        st = self.hte_state
        v[E_THRUST] = self.inner.diag[D_THRUST]
        v[E_HOVER] = st[hte.HT_EST] * self.hte_cfg[hte.HC_TFULL]
        v[E_RATIO] = st[hte.HT_RATIO]
        v[E_INNOV] = st[hte.HT_INNOV]
        return Estimate.from_values(agent, time_usec, v, seq)
