"""Body-rate PID -> torque setpoint (PX4 RateControl), and the inner loop that composes
acceleration setpoint, attitude, rate and allocation for one vehicle.

Rate law, per axis i (PX4 ``RateControl::update``; derivative on the measurement):

    alpha_sp = P e + I_int - D d(omega)/dt|filtered + FF omega_sp,   e = omega_sp - omega
    tau_sp   = J_ii alpha_sp                                          [N m]

Units: the gains act in angular-acceleration units (control_params docstring) and the
nominal inertia turns alpha_sp [rad/s^2] into torque, so the design below holds for any J.
Anti-windup (PX4 ``updateIntegral``): an axis flagged +1 by the allocation integrates only
negative errors, -1 only positive ones; the I gain fades with large errors (400 deg/s) and
the integrator is clipped to MC_*_INT_LIM.

Design (roll; pitch is the same, J_22 differs by 3 %, and the units make J drop out).
Loop model: rigid body alpha = tau / J, rotor first-order lag tau_m = 0.05 s (Section 4.1)
on the torque (exact for small signals in squared speed: d(Omega^2) = 2 Omega dOmega), one
2 ms sample delay plus the 1 ms of the zero-order hold, D filter 30 Hz:

    omega / alpha_c = exp(-0.003 s) / (s (0.05 s + 1))

Rate loop. Without delay, filter and I the loop closes as omega / omega_sp =
P / (tau_m s^2 + (1 + D) s + P): omega_n = sqrt(P / tau_m), zeta = (1 + D) / (2 omega_n tau_m).
P = 45 1/s, D = 1.1 give omega_n = 30 rad/s, zeta = 0.70: the D term supplies the damping
the rotor pole (20 rad/s) takes away, so the rate loop can close above the rotor pole; the
3 ms cost 5 deg there. I = 45 1/s^2 puts the integrator zero at 1 rad/s, a decade below.
Rate loop alone, broken at the actuator: crossover 32 rad/s, phase margin 59 deg, gain
margin 22 dB at 222 rad/s.
Attitude loop. P_att = 6.5 1/s (PX4's MC_ROLL_P default, by coincidence) gives the outer
crossover at 6.8 rad/s, 4.7 x below the rate crossover (cascade separation), phase margin
71.6 deg, gain margin 15.4 dB at 30 rad/s. Closed-loop poles (continuous model, Pade
delay): -11.8, -18.5 +- 17.8j, -0.99 (next to the integrator zero at -1), and filter/delay
poles beyond -100. Both loops closed and broken at the actuator (the margins that matter
for the rotors): crossover 30.0 rad/s, phase margin 51.3 deg = 30 ms of extra delay, gain
margin 22.0 dB (x 12.6) at 220 rad/s. Predicted 10 deg roll step: 2 % settling 0.42 s,
overshoot 0.05 %; -3 dB bandwidth of roll / roll_sp 11.0 rad/s. (Measured on the discrete
500 Hz test model, tests/unit/test_attitude_rate.py: 0.418 s, no overshoot, 11.0 rad/s,
delay margin 28-30 ms, gain margin x 11.5-12.)
Why this speed and no faster: the peak angular acceleration of a 10 deg step is about
P P_att 0.1745 = 51 rad/s^2, i.e. 540 N m, against ~740 N m of roll torque around the loaded
trim (148 N per rotor, thrust held; ~430 N m for the vehicle alone): a faster loop would
saturate the rotors on ordinary steps. It is fast enough: lateral acceleration a_y = g phi
follows a_y,sp with the attitude bandwidth, 11 rad/s on this model (~10 rad/s measured on the
full plant, where rotor heave damping adds lag), which is ~10 x the formation loop's fastest
pole (0.9385 rad/s, Eq. (31)) and 12 x the pendulum modes (~0.8 rad/s); vertical acceleration
follows the thrust through the rotor lag alone (20 rad/s).
Yaw: P_att = 2.8 1/s, P = 10 1/s, I = 5 1/s^2, D = 0 (rate loop omega_n = 14 rad/s,
zeta = 0.71, crossover 9.1 rad/s, PM 61 deg; attitude crossover 3.0 rad/s, PM 73 deg, settling
~1.05 s): yaw authority is small (rotor drag torque) and the formation does not need yaw.
Noise: with sigma_omega = 0.095 deg/s (Section 4.1) the filtered D term makes ~0.5 rad/s^2
rms, ~6 N m, about 1 % of the roll authority.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.control import control_params as cp
from autopilot import nominal
from autopilot.control.accel_setpoint import accel_to_attitude
from autopilot.control.allocation import allocate, allocation_tables, lag_compensate
from autopilot.control.attitude_control import attitude_rate_setpoint
from autopilot.params import defaults

# rate controller state (float64 array): integrator [rad/s^2] (3), filtered angular
# acceleration [rad/s^2] (3), previous rate [rad/s] (3), initialised flag (1)
RS_INT, RS_DLP, RS_PREV, RS_INIT, RS_SIZE = 0, 3, 6, 9, 10
_I_FADE_RATE = math.radians(400.0)  # rad/s, PX4 updateIntegral: I gain -> 0 at this error


def rate_state_new() -> np.ndarray:
    """(RS_SIZE,) zeroed rate-controller state."""
    return np.zeros(RS_SIZE)


@njit(cache=True)
def rate_torque(state, rate, rate_sp, dt, cfg):
    """Torque setpoint [N m] (3,) and rate error [rad/s] (3,); updates the D-term state.

    state (RS_SIZE,) in place; rate, rate_sp (3,) rad/s body FRD; dt [s] > 0 from the sample
    timestamps; cfg (RC_SIZE,) from ``control_params.rate_config``.
    """
    if state[RS_INIT] == 0.0:
        for i in range(3):
            state[RS_PREV + i] = rate[i]
            state[RS_DLP + i] = 0.0
        state[RS_INIT] = 1.0
    fc = cfg[cp.RC_DCUT]
    a = dt / (dt + 1.0 / (2.0 * math.pi * fc)) if fc > 0.0 else 1.0
    torque = np.empty(3)
    err = np.empty(3)
    for i in range(3):
        raw = (rate[i] - state[RS_PREV + i]) / dt if dt > 0.0 else 0.0
        state[RS_DLP + i] += a * (raw - state[RS_DLP + i])
        state[RS_PREV + i] = rate[i]
        e = rate_sp[i] - rate[i]
        err[i] = e
        alpha = (cfg[cp.RC_P + i] * e + state[RS_INT + i] - cfg[cp.RC_D + i] * state[RS_DLP + i]
                 + cfg[cp.RC_FF + i] * rate_sp[i])
        torque[i] = cfg[cp.RC_J + i] * alpha
    return torque, err


@njit(cache=True)
def rate_integrate(state, err, saturation, dt, cfg):
    """Integrator update with anti-windup; state (RS_SIZE,) in place.

    err (3,) rad/s from ``rate_torque``; saturation (3,) per torque axis from the allocation
    (+1: no more positive torque available, -1: no more negative, 0: free).
    """
    for i in range(3):
        e = err[i]
        if saturation[i] > 0.0:
            e = min(e, 0.0)
        elif saturation[i] < 0.0:
            e = max(e, 0.0)
        fade = e / _I_FADE_RATE
        fade = max(0.0, 1.0 - fade * fade)
        v = state[RS_INT + i] + fade * cfg[cp.RC_I + i] * e * dt
        lim = cfg[cp.RC_ILIM + i]
        state[RS_INT + i] = min(max(v, -lim), lim)


# diagnostics written by inner_step: thrust [N], q_sp (4), rate_sp (3) rad/s, torque_sp (3)
# N m, unallocated (4), saturation (4), accel-setpoint limit flags (1)
D_THRUST, D_QSP, D_RATESP, D_TORQUE, D_UNALLOC, D_SAT, D_LIMFLAGS, D_SIZE = 0, 1, 5, 8, 11, 15, 19, 20


@njit(cache=True)
def inner_step(rate_state, omega_prev, q, rate, a_sp, yaw_sp, dt, acc_cfg, att_cfg, rate_cfg,
               B, B_inv, u_min, u_max, lag_gain, rotor_tau, diag):
    """One inner step of one vehicle -> rotor speed commands [rad/s] (n,).

    rate_state (RS_SIZE,) and omega_prev (n,) [rad/s, last allocated speeds, for the lag
    compensation; NaN before the first step] are the explicit state, updated in place; q (4,) attitude estimate body->NED;
    rate (3,) body rate estimate [rad/s]; a_sp (3,) NED [m/s^2]; yaw_sp [rad]; dt [s];
    diag (D_SIZE,) receives the intermediate setpoints. Order: a_sp -> (T, q_sp) -> rate_sp
    -> torque -> allocation -> integrator with this step's saturation.
    """
    thrust, q_sp, _, flags = accel_to_attitude(a_sp, yaw_sp, acc_cfg)
    rate_sp = attitude_rate_setpoint(q, q_sp, att_cfg)
    torque, err = rate_torque(rate_state, rate, rate_sp, dt, rate_cfg)
    demand = np.empty(4)
    demand[0] = thrust
    demand[1:] = torque
    omega, unalloc, sat = allocate(demand, B, B_inv, u_min, u_max)
    rate_integrate(rate_state, err, sat[1:], dt, rate_cfg)
    if omega_prev[0] != omega_prev[0]:  # NaN: first step, no lead yet
        omega_prev[:] = omega
    if lag_gain > 0.0:
        cmd = lag_compensate(omega, omega_prev, lag_gain, rotor_tau, dt, math.sqrt(u_min), math.sqrt(u_max))
    else:
        cmd = omega
    omega_prev[:] = omega
    diag[D_THRUST] = thrust
    diag[D_QSP:D_QSP + 4] = q_sp
    diag[D_RATESP:D_RATESP + 3] = rate_sp
    diag[D_TORQUE:D_TORQUE + 3] = torque
    diag[D_UNALLOC:D_UNALLOC + 4] = unalloc
    diag[D_SAT:D_SAT + 4] = sat
    diag[D_LIMFLAGS] = flags
    return cmd


class InnerLoop:
    """Thin wrapper: the inner control chain of one vehicle with its state made explicit.

    ``InnerLoop(overrides, nominal_values)`` reads ``control_params`` and ``nominal.py``;
    ``step(q, rate, a_sp, yaw_sp, dt)`` -> (8,) rotor speed commands [rad/s]. ``state()`` /
    ``set_state()`` expose the integrators, D-term filter and last speeds; ``diag`` holds the
    last intermediate setpoints (layout D_*).
    """

    def __init__(self, overrides: dict[str, float] | None = None,
                 nominal_values: dict[str, float] | None = None):
        v = cp.values(overrides)
        nv = nominal_values or defaults(nominal.PARAMS)
        self.acc_cfg = cp.accel_config(v, nv)
        self.att_cfg = cp.attitude_config(v)
        self.rate_cfg = cp.rate_config(v, cp.inertia_of(nv))
        self.B, self.B_inv, self.u_min, self.u_max = allocation_tables(nv)
        self.lag_gain = v["MC_LAG_COMP"]
        self.rotor_tau = nv["ROT_TAU"]
        self.rate_state = rate_state_new()
        self.omega_prev = np.full(self.B.shape[1], np.nan)  # NaN: set on the first step
        self.diag = np.zeros(D_SIZE)

    def step(self, q, rate, a_sp, yaw_sp: float, dt: float) -> np.ndarray:
        if not dt > 0.0:
            raise ValueError(f"InnerLoop.step: dt = {dt} s must be > 0 (from the sample timestamps)")
        return inner_step(self.rate_state, self.omega_prev, np.asarray(q, float), np.asarray(rate, float),
                          np.asarray(a_sp, float), float(yaw_sp), float(dt), self.acc_cfg, self.att_cfg,
                          self.rate_cfg, self.B, self.B_inv, self.u_min, self.u_max, self.lag_gain,
                          self.rotor_tau, self.diag)

    def state(self) -> np.ndarray:
        """(RS_SIZE + n,) copy of [rate state, last allocated speeds]."""
        return np.concatenate([self.rate_state, self.omega_prev])

    def set_state(self, s) -> None:
        s = np.asarray(s, float)
        self.rate_state[:] = s[:RS_SIZE]
        self.omega_prev[:] = s[RS_SIZE:]
