"""The autopilot's nominal knowledge of its vehicle, payload and formation.

This is what the flight software believes, written by hand from the paper (Table B.1,
Section 4.3) and from an identification of the rotor; it is separate from the plant's
truth (``simulator/plant/truth.py``) on purpose: the controllers must not know the true world.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.params import ParamSpec, table

G_NOMINAL = 9.80665  # m/s^2, standard gravity; Eq. (22)'s trim uses it (SPEC-NOTES §1)

PARAMS = table(
    # --- vehicle and payload (Table B.1) ---
    ParamSpec("VEH_MASS", 70.0, "kg", 1.0, 500.0, "nominal mass of one octarotor m (Table B.1)"),
    ParamSpec("VEH_JXX", 10.61, "kg m^2", 0.01, 1000.0, "nominal roll inertia J_11 (Table B.1)"),
    ParamSpec("VEH_JYY", 10.31, "kg m^2", 0.01, 1000.0, "nominal pitch inertia J_22 (Table B.1)"),
    ParamSpec("VEH_JZZ", 19.74, "kg m^2", 0.01, 1000.0, "nominal yaw inertia J_33 (Table B.1)"),
    ParamSpec("LOAD_MASS", 100.0, "kg", 0.0, 1000.0, "nominal payload mass m_l; the controllers keep it (SPEC-NOTES §5)"),
    ParamSpec("CABLE_LEN", 15.0, "m", 0.5, 100.0, "nominal cable length L (Table B.1)"),
    # d of Eq. (21), SPEC-NOTES §7: the payload's quadratic drag F = 1/2 rho C_d A |v| v
    # (C_d = 0.5, A = 0.785 m^2, rho = 1.225 kg/m^3 ISA sea level) acts on the swing as the
    # generalised force Q = -1/2 rho C_d A l^3 |zeta_dot| zeta_dot (v = l zeta_dot, l = 14.142 m
    # for gamma = 10 m), i.e. 680.0 kg m^2 x |zeta_dot| zeta_dot. Linearised by harmonic balance
    # (equal energy loss per cycle, factor 8 / (3 pi)) for a low swing of 2 deg amplitude at the
    # pendulum frequency sqrt(g / l) = 0.8327 rad/s (swing rate 0.0291 rad/s, payload 0.41 m/s):
    # d = 8 / (3 pi) * 680.0 * 0.0291 = 16.8 N m s (damping ratio of the held pendulum 5e-4).
    ParamSpec("LOAD_DRAG_D", 16.8, "N m s", 0.0, 1000.0,
              "swing drag coefficient d of Eq. (21): payload drag linearised at a 2 deg swing (SPEC-NOTES §7)"),
    # the payload's quadratic drag itself (the swing estimator's process model uses it whole, on
    # the payload velocity in still air): F = -1/2 rho C_d A |v| v, Table B.1, SPEC-NOTES §7
    ParamSpec("LOAD_CD", 0.5, "-", 0.0, 5.0, "payload drag coefficient C_d, a sphere (Table B.1, SPEC-NOTES §7)"),
    ParamSpec("LOAD_AREA", 0.785, "m^2", 0.0, 100.0, "payload reference area A_l = pi 0.5^2 (Table B.1)"),
    # --- vehicle aerodynamics (what the cable-force reading of the swing estimator subtracts) ---
    ParamSpec("AIR_DENSITY", 1.225, "kg/m^3", 0.5, 1.5,
              "air density the drag models assume: ISA sea level (Section 4.1; tc1 flies at 142 m: 1.208)"),
    ParamSpec("VEH_DRAG_AX", 0.22, "m^2", 0.0, 10.0,
              "frame flat-plate drag area along x_B, F = -1/2 rho A |V| V per body axis (Table B.1)"),
    ParamSpec("VEH_DRAG_AY", 0.22, "m^2", 0.0, 10.0, "frame flat-plate drag area along y_B (Table B.1)"),
    ParamSpec("VEH_DRAG_AZ", 1.03, "m^2", 0.0, 10.0, "frame flat-plate drag area along z_B (Table B.1)"),
    # --- rotor model: identified on a static-thrust test at hover, ISA sea level (k_T, k_Q of the
    # bench rotor: thrust and torque over Omega^2 at zero wind; constant at all speeds) ---
    ParamSpec("ROT_KT", 3.4041e-3, "N s^2", 1e-5, 1.0, "rotor thrust coefficient: T = k_T Omega^2"),
    ParamSpec("ROT_KQ", 1.970e-4, "N m s^2", 1e-7, 1.0, "rotor torque coefficient: Q = k_Q Omega^2"),
    # in-plane (H) force of a rotor in edgewise flow at hover inflow, the rotor's momentum drag
    # (PX4's EKF2_MCOEF idea): H = -c_H Omega V_inplane, from the same identification as k_T
    # (blade element + uniform inflow with Table B.1 blade data at the hover inflow ratio
    # 0.0867: c_H = rho A R [(sigma a / 4) lambda (theta_0 L1 + theta_t L2) + (sigma cd0 / 2) D2]);
    # constant within 0.1 % for rotor thrusts 120-180 N and in-plane speeds to 2 m/s. Per vehicle
    # at hover (8 rotors, 208 rad/s): 4.3 N per m/s, i.e. 0.75 deg of swing reading at 1.5 m/s.
    ParamSpec("ROT_HCOEF", 2.566e-3, "N s^2/m", 0.0, 1.0,
              "rotor in-plane force per rotor speed and in-plane airspeed: H = c_H Omega V (momentum drag)"),
    ParamSpec("ROT_RHO_REF", 1.225, "kg/m^3", 0.5, 1.5, "air density at which ROT_KT, ROT_KQ were identified (ISA sea level)"),
    ParamSpec("ROT_RHO_COMP", 1.0, "-", 0.0, 1.0,
              "1: scale the rotor model by the air density from the barometer (p / (R T)), as ArduPilot's "
              "motor air-density ratio; 0: use ROT_KT, ROT_KQ as identified"),
    ParamSpec("ROT_ARM", 1.19, "m", 0.1, 5.0, "rotor hub circle radius of the octa-X"),
    ParamSpec("ROT_OMEGA_MIN", 30.0, "rad/s", 0.0, 1000.0, "lowest commanded rotor speed (idle)"),
    ParamSpec("ROT_OMEGA_MAX", 360.0, "rad/s", 10.0, 2000.0, "highest commanded rotor speed"),
    ParamSpec("ROT_TAU", 0.05, "s", 0.001, 1.0, "rotor speed first-order lag (Section 4.1)"),
    # --- formation (Section 4.3) ---
    ParamSpec("FORM_GAMMA_X", 0.0, "m", -30.0, 30.0, "prescribed separation gamma_bar_x = r_1 - r_2, North (Section 4.3)"),
    ParamSpec("FORM_GAMMA_Y", 10.0, "m", -30.0, 30.0, "prescribed separation gamma_bar_y = r_1 - r_2, East (Section 4.3)"),
    ParamSpec("FORM_KDELTA_X", 0.25, "1/s^2", 0.0, 100.0, "formation position gain K_delta_x (Section 4.3)"),
    ParamSpec("FORM_KDELTA_Y", 0.25, "1/s^2", 0.0, 100.0, "formation position gain K_delta_y (Section 4.3)"),
    ParamSpec("FORM_KDELTA_Z", 0.25, "1/s^2", 0.0, 100.0, "formation position gain K_delta_z (Section 4.3)"),
    ParamSpec("FORM_KEPS_X", 1.5, "1/s", 0.0, 100.0, "formation velocity gain K_epsilon_x (Section 4.3)"),
    ParamSpec("FORM_KEPS_Y", 1.5, "1/s", 0.0, 100.0, "formation velocity gain K_epsilon_y (Section 4.3)"),
    ParamSpec("FORM_KEPS_Z", 1.5, "1/s", 0.0, 100.0, "formation velocity gain K_epsilon_z (Section 4.3)"),
    ParamSpec("FORM_MASS_FF", 0.0, "-", 0.0, 1.0,
              "1: the trim forces of Eq. (22) follow the payload mass of the mission's MAV_CMD_USER_1 items "
              "when they fire (feed-forward); 0 (default): the controllers keep LOAD_MASS, the mass change "
              "is an unknown disturbance (SPEC-NOTES §5)"),
    ParamSpec("FORM_KP_SWING", 0.0, "1/s^2", 0.0, 100.0, "load controller swing-angle gain k_p, Eq. (28) (Section 4.3)"),
    ParamSpec("FORM_KD_SWING", 0.0, "1/s", 0.0, 100.0, "load controller swing-rate gain k_d, Eq. (28) (Section 4.3)"),
    ParamSpec("FORM_RATE_HZ", 100.0, "Hz", 10.0, 500.0, "formation and L1 rate, 1/T_s (Section 4.1, SPEC-NOTES §8)"),
    # --- L1 (Section 4.3) ---
    ParamSpec("L1_FS_K", 1.5, "-", 0.0, 100.0, "forward-swing L1 feedback gain K_fs = diag(k, k) (Section 4.3)"),
    ParamSpec("L1_FS_TAU", 15.0, "s", 0.01, 1000.0, "forward-swing filter D_fs = 1 / (tau s + 1) (Section 4.3)"),
    ParamSpec("L1_LV_K_LAT", 5.0, "-", 0.0, 100.0, "lateral-vertical L1 gain, lateral inputs (Section 4.3)"),
    ParamSpec("L1_LV_K_VERT", 7.5, "-", 0.0, 100.0, "lateral-vertical L1 gain, vertical inputs (Section 4.3)"),
    ParamSpec("L1_LV_TAU_LAT", 10.0, "s", 0.01, 1000.0, "lateral-vertical filter time constant, lateral (Section 4.3)"),
    ParamSpec("L1_LV_TAU_VERT", 15.0, "s", 0.01, 1000.0, "lateral-vertical filter time constant, vertical (Section 4.3)"),
    # omega_r: D H_m^-1 H_um is biproper (H_m^-1 H_um has relative degree -1, D relative degree 1), so
    # sigma_hat would reach u in the same sample (a 1 cm jump of a position estimate: 147 N at once).
    # The roll-off omega_r / (s + omega_r) on that path makes u strictly proper. 5 rad/s: 5x the
    # fastest closed-loop pole (0.94 rad/s), 8x the L1 filters' bandwidth (1 + K) / tau <= 0.6
    # rad/s, about the lowest inner-loop bandwidth the formation asks for (4.7 rad/s,
    # formation.INNER_LOOP_SEPARATION). tc1, seed 1, omega_r = 2 / 5 / 10 / 20 rad/s: e_p_av 1.025 /
    # 1.012 / 1.014 / 1.008 m (1.008 with the feed-through, baseline 1.747), start-up peak of the
    # L1 force 10 / 25 / 49 / 94 N (522 N with the feed-through).
    ParamSpec("L1_UM_ROLLOFF", 5.0, "rad/s", 0.1, 1000.0,
              "roll-off omega_r of the L1 unmatched compensation, strictly proper output (issue 10)"),
)

# the formation and L1 parameters that act when set in flight (PARAM_SET to either vehicle): the
# autopilot checks the new set (the closed loop of Eq. (31) Hurwitz, the L1 preconditions of
# ``l1_adaptive.L1Channel``), then both formation nodes apply it from one formation step on
# (``autopilot/formation/live_params.py``, ``messages.ParamUpdate``: this order is its slot order).
# The gains keep the L1 predictor's and filters' state (a bumpless change of the matrices).
# Start-only, with the reason: FORM_GAMMA_* (the slots: the geometry the missions and the trim are
# built for), FORM_RATE_HZ (the lockstep's structure), the vehicle, payload and rotor model
# (VEH_*, LOAD_*, CABLE_LEN, AIR_DENSITY, ROT_*: the linearisation, the allocation and the swing
# estimator are built from them once).
LIVE_FORMATION = ("FORM_KDELTA_X", "FORM_KDELTA_Y", "FORM_KDELTA_Z", "FORM_KEPS_X", "FORM_KEPS_Y", "FORM_KEPS_Z",
                  "FORM_KP_SWING", "FORM_KD_SWING", "FORM_MASS_FF", "L1_FS_K", "L1_FS_TAU", "L1_LV_K_LAT",
                  "L1_LV_K_VERT", "L1_LV_TAU_LAT", "L1_LV_TAU_VERT", "L1_UM_ROLLOFF")
START_ONLY_REASON = {  # why a parameter of this table is read once (the PARAM_SET refusal's text)
    "FORM_GAMMA_X": "formation geometry", "FORM_GAMMA_Y": "formation geometry", "FORM_RATE_HZ": "lockstep rate",
}
for _name in PARAMS:
    if _name not in LIVE_FORMATION and _name not in START_ONLY_REASON:
        START_ONLY_REASON[_name] = "nominal model"


def nominal_inertia() -> np.ndarray:
    """(3, 3) kg m^2, the diagonal inertia the autopilot assumes (products unknown to it)."""
    return np.diag([PARAMS["VEH_JXX"].default, PARAMS["VEH_JYY"].default, PARAMS["VEH_JZZ"].default])


def rotor_positions(arm_m: float = PARAMS["ROT_ARM"].default) -> np.ndarray:
    """(8, 2) m, nominal hub positions (x forward, y right) of the octa-X.

    Rotor k (1..8) at azimuth 22.5 deg + (k-1) 45 deg clockwise from the nose, seen from
    above; rotor 1 counter-clockwise, spins alternating (the same numbering the plant and
    MAV_CMD_INJECT_FAILURE use).
    """
    az = [math.radians(22.5 + 45.0 * k) for k in range(8)]
    return np.array([[arm_m * math.cos(a), arm_m * math.sin(a)] for a in az])


def rotor_spins() -> np.ndarray:
    """(8,) +1 counter-clockwise seen from above (reaction yaw torque +z_B), -1 clockwise."""
    return np.array([1.0, -1.0] * 4)
