"""Parameters of the per-vehicle control chain below the formation layer, PX4 style.

Acceleration setpoint -> attitude -> body rate -> allocation (``accel_setpoint.py``,
``attitude_control.py``, ``rate_control.py``, ``allocation.py``). Names follow PX4's
(MC_ROLL_P, MC_ROLLRATE_P, MPC_TILTMAX_AIR, ...), values are this vehicle's, SI inside.

Units, a choice made on purpose: the rate controller computes an angular-acceleration
setpoint [rad/s^2] and multiplies it by the nominal inertia (``nominal_inertia()``) to get a
torque [N m]. So MC_*RATE_P is in (rad/s^2)/(rad/s) = 1/s, MC_*RATE_I in 1/s^2, MC_*RATE_D
dimensionless, and the gains stay valid when the inertia is re-identified. PX4's normalised
thrust units are kept only for MPC_THR_MIN/MAX (fractions of the collective thrust at
ROT_OMEGA_MAX, read from ``nominal.py`` so ROT_KT updates carry through).

The gains come from the loop model and design in the docstring of ``rate_control.py``;
the figures that design predicts are the DESIGN_* constants below (the tests check them).
"""
from __future__ import annotations

import math

import numpy as np

from autopilot import nominal
from contract import timing
from autopilot.params import ParamSpec, defaults, table

PARAMS = table(
    # --- rates ---
    ParamSpec("MC_RATE_HZ", 500.0, "Hz", 50.0, 2000.0,
              "rate of the attitude, rate and allocation loops; 500 Hz puts 5 inner steps in each "
              "10 ms formation period, one per plant step (250 Hz would not divide 10 ms)"),
    # --- acceleration setpoint -> attitude and thrust (PX4 PositionControl, acceleration part) ---
    ParamSpec("MPC_TILTMAX_AIR", math.radians(45.0), "rad", math.radians(5.0), math.radians(70.0),
              "largest tilt of the thrust vector from the vertical; 45 deg (PX4's default) is above "
              "the ~30 deg the paper's largest demand needs (28 m step of test case 2 plus the trim), "
              "and still leaves the thrust at 1.41 x hover, within MPC_THR_MAX"),
    ParamSpec("MPC_THR_MIN", 0.12, "-", 0.0, 0.5,
              "lowest collective thrust as a fraction of 8 k_T Omega_max^2 (PX4 default 0.12); "
              "keeps roll/pitch authority in fast descents"),
    ParamSpec("MPC_THR_MAX", 0.9, "-", 0.1, 1.0,
              "highest collective thrust as a fraction of 8 k_T Omega_max^2; 10 % of the rotors' "
              "range stays for attitude at full collective (hover with the load share is ~0.33)"),
    # --- attitude (PX4 AttitudeControl) ---
    ParamSpec("MC_ROLL_P", 6.5, "1/s", 0.0, 20.0, "roll angle error -> roll rate setpoint gain"),
    ParamSpec("MC_PITCH_P", 6.5, "1/s", 0.0, 20.0, "pitch angle error -> pitch rate setpoint gain"),
    ParamSpec("MC_YAW_P", 2.8, "1/s", 0.0, 10.0, "yaw angle error -> yaw rate setpoint gain (PX4 default)"),
    ParamSpec("MC_YAW_WEIGHT", 0.4, "-", 0.0, 1.0,
              "share of the yaw error kept in the full attitude error (PX4 default 0.4): roll and "
              "pitch come first, yaw follows"),
    ParamSpec("MC_ROLLRATE_MAX", math.radians(90.0), "rad/s", 0.1, 10.0,
              "roll rate setpoint limit (90 deg/s: a 10 deg step asks 65 deg/s, stays linear)"),
    ParamSpec("MC_PITCHRATE_MAX", math.radians(90.0), "rad/s", 0.1, 10.0, "pitch rate setpoint limit"),
    ParamSpec("MC_YAWRATE_MAX", math.radians(30.0), "rad/s", 0.05, 10.0,
              "yaw rate setpoint limit; yaw authority is only ~1.7-2.9 rad/s^2 (rotor drag torque)"),
    # --- body rates (PX4 RateControl), angular-acceleration units, times nominal J ---
    ParamSpec("MC_ROLLRATE_P", 45.0, "1/s", 0.0, 200.0, "roll rate P: (rad/s^2) per (rad/s) of rate error"),
    ParamSpec("MC_ROLLRATE_I", 45.0, "1/s^2", 0.0, 500.0, "roll rate I: integrator zero at I/P = 1 rad/s"),
    ParamSpec("MC_ROLLRATE_D", 1.1, "-", 0.0, 5.0,
              "roll rate D on the measured angular acceleration; damps the rotor lag pole"),
    ParamSpec("MC_ROLLRATE_FF", 0.0, "1/s", 0.0, 50.0, "roll rate setpoint feed-forward (PX4 default 0)"),
    ParamSpec("MC_RR_INT_LIM", 10.0, "rad/s^2", 0.0, 100.0,
              "roll integrator limit (106 N m; a rotor 15 % slow needs ~4.3 rad/s^2)"),
    ParamSpec("MC_PITCHRATE_P", 45.0, "1/s", 0.0, 200.0, "pitch rate P"),
    ParamSpec("MC_PITCHRATE_I", 45.0, "1/s^2", 0.0, 500.0, "pitch rate I"),
    ParamSpec("MC_PITCHRATE_D", 1.1, "-", 0.0, 5.0, "pitch rate D on the measured angular acceleration"),
    ParamSpec("MC_PITCHRATE_FF", 0.0, "1/s", 0.0, 50.0, "pitch rate setpoint feed-forward"),
    ParamSpec("MC_PR_INT_LIM", 10.0, "rad/s^2", 0.0, 100.0, "pitch integrator limit"),
    ParamSpec("MC_YAWRATE_P", 10.0, "1/s", 0.0, 200.0, "yaw rate P"),
    ParamSpec("MC_YAWRATE_I", 5.0, "1/s^2", 0.0, 500.0, "yaw rate I"),
    ParamSpec("MC_YAWRATE_D", 0.0, "-", 0.0, 5.0, "yaw rate D (PX4 default 0)"),
    ParamSpec("MC_YAWRATE_FF", 0.0, "1/s", 0.0, 50.0, "yaw rate setpoint feed-forward"),
    ParamSpec("MC_YR_INT_LIM", 1.5, "rad/s^2", 0.0, 100.0, "yaw integrator limit (30 N m, about the yaw authority)"),
    ParamSpec("MC_DTERM_CUTOFF", 30.0, "Hz", 0.0, 250.0,
              "first-order low-pass on the differentiated rate for the D term (PX4 IMU_DGYRO_CUTOFF "
              "default 30 Hz); 0 disables the filter"),
    # --- rotor command ---
    ParamSpec("MC_LAG_COMP", 0.0, "-", 0.0, 1.0,
              "fraction of the rotor lag ROT_TAU cancelled by a lead on the speed command "
              "(Omega_c = Omega + k tau dOmega/dt); 0 (off) is what the gains were designed for"),
)

# the lockstep runs one inner step per plant step and DECIMATION of them per formation period
# (contract/timing.py): the rates' defaults must say the same; checked once, when this loads
timing.check_rates(PARAMS["MC_RATE_HZ"].default, nominal.PARAMS["FORM_RATE_HZ"].default)

# ---- Figures predicted by the design (rate_control.py docstring), checked by the tests ----
DESIGN_ROLL_SETTLE_S = 0.42  # s, 2 % settling of a 10 deg roll step, continuous design model
DESIGN_ROLL_OVERSHOOT = 0.0005  # -, overshoot of that step (0.05 %), continuous design model
DESIGN_ATT_BW_RAD_S = 11.0  # rad/s, -3 dB of roll/roll_sp = a_y/a_y_sp, continuous design model
DESIGN_RATE_XOVER_RAD_S = 32.0  # rad/s, rate loop crossover (loop broken at the actuator)
DESIGN_RATE_PM_DEG = 59.0  # deg, rate loop phase margin
DESIGN_ATT_XOVER_RAD_S = 6.8  # rad/s, attitude loop crossover (broken at the angle feedback)
DESIGN_ATT_PM_DEG = 71.6  # deg, attitude loop phase margin
DESIGN_INPUT_PM_DEG = 51.3  # deg, both loops closed, broken at the actuator (crossover 30.0 rad/s)
DESIGN_INPUT_DELAY_MARGIN_S = 0.030  # s, extra actuator delay that the input loop tolerates
DESIGN_INPUT_GAIN_MARGIN = 12.6  # -, factor on the torque (22.0 dB at 220 rad/s), input loop
DESIGN_YAW_SETTLE_S = 1.05  # s, 2 % settling of a 10 deg yaw step, continuous design model
FORMATION_FASTEST_POLE = 1.31  # rad/s, an upper bound: the payload-free double integrator with
# K_delta = 0.25, K_eps = 1.5 (s^2 + 1.5 s + 0.25 = 0); the coupled formation of Eq. (31) has its
# fastest pole at 0.9385 rad/s (`slung model --json`), so the 5x separation holds with margin

# ---- packed configuration vectors for the numba cores ----
# attitude: ATT_P (3), ATT_YAW_W (1), ATT_RATE_MAX (3)
ATT_P, ATT_YAW_W, ATT_RATE_MAX, ATT_SIZE = 0, 3, 4, 7
# rate: P (3), I (3), D (3), FF (3), INT_LIM (3), D-filter cutoff Hz (1), inertia diag (3)
RC_P, RC_I, RC_D, RC_FF, RC_ILIM, RC_DCUT, RC_J, RC_SIZE = 0, 3, 6, 9, 12, 15, 16, 19
# accel setpoint: mass, g, tilt max, thrust min [N], thrust max [N]
AC_MASS, AC_G, AC_TILT, AC_TMIN, AC_TMAX, AC_SIZE = 0, 1, 2, 3, 4, 5


def values(overrides: dict[str, float] | None = None) -> dict[str, float]:
    """Defaults of this table, with ``overrides`` checked against each parameter's range."""
    v = defaults(PARAMS)
    for k, x in (overrides or {}).items():
        if k not in PARAMS:
            raise ValueError(f"unknown control parameter {k!r}; known: {sorted(PARAMS)}")
        v[k] = PARAMS[k].check(x)
    return v


def max_collective_thrust(nominal_values: dict[str, float] | None = None) -> float:
    """N, n_rotors k_T Omega_max^2 from the nominal rotor model (never a hard-coded k_T)."""
    nv = nominal_values or defaults(nominal.PARAMS)
    return len(nominal.rotor_spins()) * nv["ROT_KT"] * nv["ROT_OMEGA_MAX"] ** 2


def attitude_config(v: dict[str, float]) -> np.ndarray:
    """(ATT_SIZE,) float64 for ``attitude_control.attitude_rate_setpoint``."""
    c = np.empty(ATT_SIZE)
    c[ATT_P:ATT_P + 3] = v["MC_ROLL_P"], v["MC_PITCH_P"], v["MC_YAW_P"]
    c[ATT_YAW_W] = v["MC_YAW_WEIGHT"]
    c[ATT_RATE_MAX:ATT_RATE_MAX + 3] = v["MC_ROLLRATE_MAX"], v["MC_PITCHRATE_MAX"], v["MC_YAWRATE_MAX"]
    return c


def inertia_of(nominal_values: dict[str, float]) -> np.ndarray:
    """(3, 3) kg m^2, the diagonal inertia of VEH_JXX, VEH_JYY, VEH_JZZ in ``nominal_values``."""
    return np.diag([nominal_values["VEH_JXX"], nominal_values["VEH_JYY"], nominal_values["VEH_JZZ"]])


def rate_config(v: dict[str, float], inertia: np.ndarray | None = None) -> np.ndarray:
    """(RC_SIZE,) float64 for ``rate_control``; ``inertia`` (3, 3) kg m^2, diagonal used."""
    J = nominal.nominal_inertia() if inertia is None else np.asarray(inertia, float)
    c = np.empty(RC_SIZE)
    for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
        c[RC_P + i] = v[f"MC_{ax}RATE_P"]
        c[RC_I + i] = v[f"MC_{ax}RATE_I"]
        c[RC_D + i] = v[f"MC_{ax}RATE_D"]
        c[RC_FF + i] = v[f"MC_{ax}RATE_FF"]
    c[RC_ILIM:RC_ILIM + 3] = v["MC_RR_INT_LIM"], v["MC_PR_INT_LIM"], v["MC_YR_INT_LIM"]
    c[RC_DCUT] = v["MC_DTERM_CUTOFF"]
    c[RC_J:RC_J + 3] = J[0, 0], J[1, 1], J[2, 2]
    return c


def accel_config(v: dict[str, float], nominal_values: dict[str, float] | None = None) -> np.ndarray:
    """(AC_SIZE,) float64 for ``accel_setpoint.accel_to_attitude`` (mass and k_T from nominal.py)."""
    nv = nominal_values or defaults(nominal.PARAMS)
    t_full = max_collective_thrust(nv)
    c = np.empty(AC_SIZE)
    c[AC_MASS] = nv["VEH_MASS"]
    c[AC_G] = nominal.G_NOMINAL
    c[AC_TILT] = v["MPC_TILTMAX_AIR"]
    c[AC_TMIN] = v["MPC_THR_MIN"] * t_full
    c[AC_TMAX] = v["MPC_THR_MAX"] * t_full
    if c[AC_TMIN] >= c[AC_TMAX]:
        raise ValueError(f"MPC_THR_MIN ({v['MPC_THR_MIN']}) must be below MPC_THR_MAX ({v['MPC_THR_MAX']})")
    return c
