"""Rotor model of the plant: blade element theory + momentum inflow (simulator/plant/rotor.py).

Golden values come from closed forms derived independently here (hover and axial-climb
quadratics of blade element + momentum theory), from momentum theory itself (v_h, the
climb and windmill-brake branches), from energy conservation, and from the paper's trim
forces (Eq. (22), SPEC-NOTES §1). Table B.1 data via the plant record.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from simulator.plant import rotor
from simulator.plant.atmosphere import isa
from simulator.plant.truth import TRUTH, plant_record

pytestmark = pytest.mark.unit

REC = plant_record()[0]
RHO = isa(0.0)[0]  # 1.2250 kg/m^3, ISA sea level (ISO 2533)
# Trim force of one vehicle, Eq. (22) (SPEC-NOTES §1): |[0, 173.36, -1176.80]| = 1189.50 N
# (= (2*70 + 100)/2 kg * 9.80665 / cos(0.1462)), shared by eight rotors.
T_VEHICLE = math.hypot(173.36, 1176.80)
T_ROTOR = T_VEHICLE / 8.0  # 148.69 N

R = TRUTH.rotor_radius
AREA = math.pi * R * R
SIG, A, TH0, THT = TRUTH.solidity, TRUTH.lift_slope, TRUTH.theta_root, TRUTH.theta_twist
X0, B = TRUTH.root_cutout, TRUTH.tip_loss
L1, L2 = B - X0, (B**2 - X0**2) / 2.0
L3, L4 = (B**3 - X0**3) / 3.0, (B**4 - X0**4) / 4.0
D2, D4 = (1.0 - X0**2) / 2.0, (1.0 - X0**4) / 4.0
P3 = TH0 * L3 + THT * L4  # integral of theta(x) x^2 over [x0, B]


def _axial_inflow(lam_c):
    """Inflow ratio of blade element + momentum theory in climb (lam_c >= 0), closed form.

    2 B^2 (lam - lam_c) lam = (sigma a / 2) (P3 - lam L2): the positive root of a quadratic.
    """
    qa = 2.0 * B * B
    qb = 0.5 * SIG * A * L2 - 2.0 * B * B * lam_c
    qc = -0.5 * SIG * A * P3
    return (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)


def _ct(lam):
    """C_T at zero advance ratio (blade element theory, lift over [x0, B])."""
    return 0.5 * SIG * A * (P3 - lam * L2)


def _loads(omega, v, lam_guess=0.05, rec=REC, rho=RHO):
    return rotor.rotor_loads(omega, np.asarray(v, dtype=float), rho, rec, lam_guess)


@pytest.fixture(scope="module")
def omega_hover():
    return rotor.hover_speed_for_thrust(T_ROTOR, RHO, plant_record())


def test_hover_speed_is_the_closed_form_and_plausible(omega_hover):
    lam = _axial_inflow(0.0)
    omega_ref = math.sqrt(T_ROTOR / (RHO * AREA * R * R * _ct(lam)))  # T = rho A (Omega R)^2 C_T
    assert omega_hover == pytest.approx(omega_ref, rel=1e-11)  # 208.99 rad/s (1996 rpm)
    assert _loads(omega_hover, [0, 0, 0])[0] == pytest.approx(T_ROTOR, rel=1e-11)
    # plausible: tip Mach 0.31 (large multirotor propellers hover at ~0.25-0.45) and hover at
    # 58 % of omega_max = 360 rad/s, a thrust margin (360/209)^2 = 3.0 for control
    tip_mach = omega_hover * R / 340.29  # ISA sea-level speed of sound
    assert 0.25 < tip_mach < 0.45
    assert TRUTH.omega_min < omega_hover < 0.65 * TRUTH.omega_max


def test_hover_power_exceeds_ideal_and_figure_of_merit(omega_hover):
    thrust, torque, _, _, lam = _loads(omega_hover, [0, 0, 0])
    power = torque * omega_hover
    ideal = rotor.ideal_hover_power(thrust, RHO, R)
    assert ideal == pytest.approx(thrust**1.5 / math.sqrt(2.0 * RHO * AREA), rel=1e-14)
    assert power > ideal
    fm = ideal / power
    # closed form: FM = (C_T^1.5 / sqrt 2) / (lam C_T + sigma cd0 D4 / 2) = 0.727 with cd0 = 0.03
    ct = _ct(lam)
    fm_ref = ct**1.5 / math.sqrt(2.0) / (lam * ct + 0.5 * SIG * TRUTH.cd0 * D4)
    assert fm == pytest.approx(fm_ref, rel=1e-11)
    # uniform inflow with tip loss: induced power = ideal / B, so FM < B (= 0.97)
    assert fm < B


def test_figure_of_merit_band(omega_hover):
    # Plausible hover FM 0.6-0.8: 0.75-0.8 is the best whirl-tower value of full-scale rotors
    # (Leishman, Principles of Helicopter Aerodynamics, 2006, Ch. 2; Gessow & Myers 1952),
    # propellers of ~1 m at Re ~ 5e5 reach 0.6-0.75. truth.py's cd0 = 0.03 (mean section drag
    # at this blade's 8-17 deg hover angles of attack, C_T/sigma = 0.13) gives 0.727.
    rec = plant_record(TRUTH)[0]
    om = rotor.hover_speed_for_thrust(T_ROTOR, RHO, rec)
    thrust, torque, _, _, _ = _loads(om, [0, 0, 0], rec=rec)
    fm = rotor.ideal_hover_power(thrust, RHO, R) / (torque * om)
    assert 0.6 <= fm <= 0.8
    lam = _axial_inflow(0.0)
    fm_ref = _ct(lam) ** 1.5 / math.sqrt(2.0) / (lam * _ct(lam) + 0.5 * SIG * TRUTH.cd0 * D4)
    assert fm == pytest.approx(fm_ref, rel=1e-11)  # 0.727


@pytest.mark.parametrize("rho", [RHO, isa(2000.0)[0]])
def test_hover_induced_velocity_is_momentum_theory(omega_hover, rho):
    thrust, _, _, _, lam = _loads(omega_hover, [0, 0, 0], rho=rho)
    v_h = math.sqrt(thrust / (2.0 * rho * math.pi * (B * R) ** 2))  # A_eff = pi (B R)^2
    assert lam * omega_hover * R == pytest.approx(v_h, rel=1e-11)  # 9.07 m/s at sea level


def test_torque_is_induced_plus_profile_power_at_hover(omega_hover):
    thrust, torque, _, _, lam = _loads(omega_hover, [0, 0, 0])
    u = omega_hover * R
    induced = thrust * lam * u  # T v_i
    profile = RHO * AREA * u**3 * SIG * TRUTH.cd0 * (1.0 - X0**4) / 8.0  # sigma cd0 / 8 form
    assert torque * omega_hover == pytest.approx(induced + profile, rel=1e-12)  # 1573 W


@pytest.mark.parametrize("v", [[6.0, 0.0, -3.0], [0.0, -9.0, 2.0], [12.0, 5.0, 0.0]])
def test_energy_balance_in_climb_and_edgewise_flow(omega_hover, v):
    # Lift does no work in the blade frame: Q Omega = T (V_c + v_i) - H V + P_profile(mu),
    # P_profile = rho A (Omega R)^3 (sigma cd0 / 2) (D4 + 3 mu^2 D2 / 2) (Johnson 2013, Ch. 5)
    thrust, torque, hx, hy, lam = _loads(omega_hover, v)
    u = omega_hover * R
    mu = math.hypot(v[0], v[1]) / u
    h_along_motion = (hx * v[0] + hy * v[1]) / math.hypot(v[0], v[1])
    profile = RHO * AREA * u**3 * 0.5 * SIG * TRUTH.cd0 * (D4 + 1.5 * mu * mu * D2)
    power_ref = thrust * lam * u + h_along_motion * math.hypot(v[0], v[1]) + profile
    assert torque * omega_hover == pytest.approx(power_ref, rel=1e-12)


def test_thrust_falls_with_climb_rate(omega_hover):
    climbs = np.arange(0.0, 10.01, 0.5)
    thrusts = np.array([_loads(omega_hover, [0, 0, -vc])[0] for vc in climbs])
    assert np.all(np.diff(thrusts) < 0.0)
    u = omega_hover * R
    lam = _axial_inflow(10.0 / u)
    assert thrusts[-1] == pytest.approx(RHO * AREA * u * u * _ct(lam), rel=1e-11)  # 111.0 N
    # induced velocity on the climb branch: v_i = -V_c/2 + sqrt(V_c^2/4 + v_h^2)
    thrust, _, _, _, lam_out = _loads(omega_hover, [0, 0, -10.0])
    v_h = math.sqrt(thrust / (2.0 * RHO * math.pi * (B * R) ** 2))
    assert lam_out * u - 10.0 == pytest.approx(-5.0 + math.sqrt(25.0 + v_h**2), rel=1e-11)


@pytest.mark.parametrize("m", [0.0, 0.3, 0.5, 0.7])
def test_vortex_ring_curve_is_continuous_at_its_boundaries(m):
    xa, xb = rotor.vrs_band(m)
    eps = 1e-9
    f = rotor.induced_velocity_ratio
    for x in (xa, xb):
        assert abs(f(x + eps, m) - f(x - eps, m)) < 1e-7
        # C1: one-sided slopes agree (the cubic matches the momentum slopes at both ends)
        h = 1e-6
        slope_right = (f(x + h, m) - f(x, m)) / h
        slope_left = (f(x, m) - f(x - h, m)) / h
        assert slope_right == pytest.approx(slope_left, abs=1e-4)
    # across the edgewise limit m = 0.75 where the band ends (Johnson 2005)
    for x in np.linspace(-1.6, -1.2, 9):
        assert abs(rotor.induced_velocity_ratio(x, rotor.VRS_M_C - 1e-10)
                   - rotor.induced_velocity_ratio(x, rotor.VRS_M_C)) < 1e-8


def test_vortex_ring_curve_meets_momentum_branches_in_axial_flow():
    f = rotor.induced_velocity_ratio
    assert f(-1.5, 0.0) == pytest.approx(2.0, rel=1e-12)  # (-x + sqrt(x^2 + 4)) / 2
    assert f(-2.1, 0.0) == pytest.approx((2.1 - math.sqrt(0.41)) / 2.0, rel=1e-12)  # windmill
    assert f(0.0, 0.0) == pytest.approx(1.0, rel=1e-12)  # hover
    peak = max(f(x, 0.0) for x in np.linspace(-2.1, -1.5, 601))
    # the VRS curve peaks near 2 v_h: Johnson's (2005) baseline is 2.0 at x_A, measured
    # axial-descent data peak at about 2 (Leishman 2006, Ch. 2, vortex-ring-state data)
    assert 1.8 <= peak <= 2.3


def test_descent_loads_finite_and_continuous_through_vortex_ring(omega_hover):
    descents = np.arange(0.0, 60.0, 0.01)
    out = np.array([_loads(omega_hover, [0, 0, vd]) for vd in descents])
    assert np.all(np.isfinite(out))
    thrust, lam = out[:, 0], out[:, 4]
    u = omega_hover * R
    v_h = np.sqrt(np.abs(thrust) / (2.0 * RHO * math.pi * (B * R) ** 2))
    x = -descents / v_h
    assert x.max() > -1.5 and x.min() < -2.1  # the sweep crosses the whole band
    # largest thrust step per 1 cm/s: the steepest slope is ~22 N per m/s (in the band)
    assert np.max(np.abs(np.diff(thrust))) < 0.3
    for x_blend in (-1.5, -2.1):  # thrust at +-1e-6 m/s around the blend points
        k = int(np.argmin(np.abs(x - x_blend)))
        lo, hi = descents[k - 2], descents[k + 2]
        for _ in range(60):  # bisection on the descent rate that puts x on the blend point
            mid = 0.5 * (lo + hi)
            t_mid = _loads(omega_hover, [0, 0, mid])[0]
            x_mid = -mid / math.sqrt(t_mid / (2.0 * RHO * math.pi * (B * R) ** 2))
            lo, hi = (mid, hi) if x_mid > x_blend else (lo, mid)
        t_minus = _loads(omega_hover, [0, 0, mid - 1e-6])[0]
        t_plus = _loads(omega_hover, [0, 0, mid + 1e-6])[0]
        assert abs(t_plus - t_minus) < 1e-4  # 2e-6 m/s times a slope below 50 N/(m/s)
    # windmill-brake state at 60 m/s: v_i = -V_c/2 - sqrt(V_c^2/4 - v_h^2), V_c = -60 m/s
    th, tq, _, _, lm = _loads(omega_hover, [0, 0, 60.0])
    vh = math.sqrt(th / (2.0 * RHO * math.pi * (B * R) ** 2))
    assert lm * u + 60.0 == pytest.approx(30.0 - math.sqrt(900.0 - vh * vh), rel=1e-10)
    assert lm < 0.0 and tq < 0.0  # flow up through the disk; the air drives the rotor


def test_h_force_grows_with_advance_ratio_and_opposes_motion(omega_hover):
    u = omega_hover * R
    heading = math.radians(30.0)
    mus = np.linspace(0.0, 0.15, 16)
    h = []
    for mu in mus:
        v = [mu * u * math.cos(heading), mu * u * math.sin(heading), 0.0]
        thrust, torque, hx, hy, lam = _loads(omega_hover, v)
        h.append(math.hypot(hx, hy))
        if mu > 0.0:
            cos_angle = (hx * v[0] + hy * v[1]) / (h[-1] * mu * u)
            assert cos_angle == pytest.approx(-1.0, abs=1e-12)  # against the hub's motion
            # C_H = (sigma/2) [a lam mu (th0 L1 + tht L2)/2 + cd0 mu D2]
            ch = 0.5 * SIG * (A * lam * mu * (TH0 * L1 + THT * L2) / 2.0 + TRUTH.cd0 * mu * D2)
            assert h[-1] == pytest.approx(RHO * AREA * u * u * ch, rel=1e-12)
    assert h[0] == 0.0
    assert np.all(np.diff(h) > 0.0)
    # thrust depends on mu too (advancing-blade dynamic pressure, less induced velocity):
    # Glauert lam = C_T(lam, mu) / (2 B^2 sqrt(mu^2 + lam^2)) solved here with scipy's brentq
    mu = 0.15

    def glauert(lam):
        ct = 0.5 * SIG * A * (P3 + mu * mu * (TH0 * L1 + THT * L2) / 2.0 - lam * L2)
        return lam - ct / (2.0 * B * B * math.hypot(mu, lam))

    lam_ref = brentq(glauert, 1e-6, 0.5, xtol=1e-15)
    ct_ref = 0.5 * SIG * A * (P3 + mu * mu * (TH0 * L1 + THT * L2) / 2.0 - lam_ref * L2)
    t15 = _loads(omega_hover, [mu * u, 0, 0])[0]
    assert t15 == pytest.approx(RHO * AREA * u * u * ct_ref, rel=1e-10)  # 196 N
    assert t15 > 1.2 * T_ROTOR


STATES = [  # (omega rad/s, v_rel body m/s): hover, climb, edgewise + gust, VRS, windmill,
    (209.0, [0.0, 0.0, 0.0]),  # and a fast climb at low speed (negative thrust)
    (209.0, [0.0, 0.0, -8.0]),
    (230.0, [12.0, -10.0, 1.0]),
    (209.0, [0.0, 0.0, 25.0]),
    (209.0, [3.0, 0.0, 28.0]),
    (209.0, [0.0, 0.0, 55.0]),
    (60.0, [0.0, 0.0, -30.0]),
]


@pytest.mark.parametrize("omega, v", STATES)
def test_result_does_not_depend_on_warm_start(omega, v):
    ref = np.array(_loads(omega, v, lam_guess=0.0))
    scale = np.max(np.abs(ref[:4]))
    for guess in (-1.0, 0.3, 5.0, float("nan")):
        out = np.array(_loads(omega, v, lam_guess=guess))
        assert np.all(np.abs(out[:4] - ref[:4]) <= 1e-10 * scale)
        assert out[4] == pytest.approx(ref[4], rel=1e-10, abs=1e-13)


def test_negative_thrust_mirrors_the_windmill_branch():
    # Fast climb at low speed: blades at negative lift, the mirrored problem is a
    # windmill-brake descent: v_i = -(V_c/2 - sqrt(V_c^2/4 - v_h^2)), V_c = 30 m/s
    thrust, _, _, _, lam = _loads(60.0, [0, 0, -30.0])
    assert thrust < 0.0
    v_h = math.sqrt(-thrust / (2.0 * RHO * math.pi * (B * R) ** 2))
    assert lam * 60.0 * R - 30.0 == pytest.approx(-(15.0 - math.sqrt(225.0 - v_h**2)), rel=1e-10)


def test_stopped_rotor_gives_zeros():
    assert _loads(0.0, [5.0, -3.0, 8.0]) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert np.all(np.isfinite(_loads(1e-9, [5.0, -3.0, 8.0])))


def test_hover_coefficients_and_speed_for_thrust_in_wind():
    k_t, k_q = rotor.hover_coefficients(RHO, plant_record())
    lam = _axial_inflow(0.0)
    assert k_t == pytest.approx(RHO * AREA * R**2 * _ct(lam), rel=1e-12)  # 3.404e-3 N s^2
    q_coef = lam * _ct(lam) + 0.5 * SIG * TRUTH.cd0 * D4  # C_Q at hover
    assert k_q == pytest.approx(RHO * AREA * R**3 * q_coef, rel=1e-12)  # 1.723e-4 N m s^2
    for om in (120.0, 300.0):  # no Reynolds or Mach effects: exactly Omega^2
        assert _loads(om, [0, 0, 0])[0] == pytest.approx(k_t * om * om, rel=1e-12)
    v = np.array([8.0, 0.0, 0.0])
    om = rotor.rotor_speed_for_thrust(T_ROTOR, v, RHO, REC)
    assert _loads(om, v)[0] == pytest.approx(T_ROTOR, rel=1e-11)
    with pytest.raises(ValueError, match="thrust"):
        rotor.hover_speed_for_thrust(-1.0, RHO, REC)


@pytest.mark.parametrize("omega", [5e-324, 1e-300, 1e-9, rotor.OMEGA_STOPPED_RAD_S])
def test_a_failed_rotor_decaying_to_subnormal_speed_is_stopped(omega):
    """A motor at health 0 decays exponentially: its speed passes through subnormal floats,
    where u_tip underflows to 0 and the inflow solve divided by zero (the simulator died on an
    accepted INJECT_FAILURE). Below OMEGA_STOPPED_RAD_S the rotor is stopped: loads exactly 0."""
    assert _loads(omega, [0.0, 0.0, 0.0]) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert _loads(omega, [3.0, -2.0, 1.0]) == (0.0, 0.0, 0.0, 0.0, 0.0)


def test_thrust_just_above_the_stop_threshold_is_negligible():
    """At 1e-3 rad/s in still air the thrust is ~ (omega / omega_hover)^2 of the hover thrust:
    far below a newton; the threshold hides no load that matters."""
    t = _loads(1e-3, [0.0, 0.0, 0.0])[0]
    assert math.isfinite(t) and abs(t) < 1e-6
