"""Rotor loads of the plant: blade element theory with a uniform momentum inflow.

One rigid propeller (no flapping, precone 0, Table B.1), disk normal -z_B. Blade data from
the plant record (Table B.1, SPEC-NOTES §7): n_b blades of mean chord c (solidity
sigma = n_b c / (pi R)), lift slope a, linear twist theta(x) = theta_0 + theta_t x (x = r/R),
profile drag cd0, root cut-out x0, tip-loss factor B.

Derivation (small angles, uniform inflow, azimuth average; own derivation after Leishman,
Principles of Helicopter Aerodynamics, 2nd ed., 2006, Ch. 3 and Johnson, Rotorcraft
Aeromechanics, 2013, Ch. 5). Blade section at x, azimuth psi measured from downwind in the
direction of rotation:
    U_T = Omega R (x + mu sin psi),  U_P = Omega R lambda   (lambda > 0: flow down the disk)
    dL = 1/2 rho c a (theta U_T^2 - U_P U_T) dr,  dD = 1/2 rho c cd0 U_T^2 dr
    dT = dL,  in-plane force against the blade motion dF = (U_P/U_T) dL + dD,
    dQ = r dF,  dH = dF sin psi   (H positive downwind: along the in-plane relative wind).
With <.> the azimuth mean, <(x + mu s)^2> = x^2 + mu^2/2, <(x + mu s) s> = mu/2,
<(x + mu s)^2 s> = x mu, and lift integrated over [x0, B], drag over [x0, 1]
(L_n = (B^n - x0^n)/n, D_n = (1 - x0^n)/n):
    C_T = (sigma a/2) [theta_0 (L3 + mu^2 L1/2) + theta_t (L4 + mu^2 L2/2) - lambda L2]
    C_Q = (sigma a/2) [lambda (theta_0 L3 + theta_t L4) - lambda^2 L2]
          + (sigma cd0/2) (D4 + mu^2 D2/2)
    C_H = (sigma a/2) lambda mu (theta_0 L1 + theta_t L2)/2 + (sigma cd0/2) mu D2
with T = rho A (Omega R)^2 C_T, Q = rho A (Omega R)^2 R C_Q, H = rho A (Omega R)^2 C_H,
A = pi R^2. For x0 = 0, B = 1 these are the classical C_Q0 = sigma cd0 (1 + mu^2)/8 and
C_H0 = sigma cd0 mu/4. Energy check (lift does no work in the blade frame):
C_Q + mu C_H = lambda C_T + (sigma cd0/2)(D4 + 3 mu^2 D2/2), i.e. shaft power =
T (V_c + v_i) - H V + profile power. Neglected: drag's share of thrust, radial (yawed) flow
drag (Johnson's radial drag would raise C_H0 up to sigma cd0 mu/2), reverse flow, stall,
Reynolds and Mach effects, the hub moments of a rigid rotor, and the lift of a stopped
rotor (omega = 0 gives zero loads). Valid for mu and |lambda| small (<~ 0.3).

Inflow (Glauert, uniform): lambda = lambda_c + lambda_i, lambda_c = V_c / (Omega R),
    lambda_i = C_T / (2 B^2 sqrt(mu^2 + lambda^2)).
Tip loss: the lift stops at B R, so the momentum disk is the lifting disk, A_e = B^2 A
(v_h = sqrt(T / (2 rho A_e))); hover induced power is then ideal / B.
Vortex-ring state: in the normalised variables x = V_c / v_h (climb > 0) and m = V / v_h,
the Glauert equation is solved on the normal-working branch for x >= x_A(m) and on the
windmill-brake branch (smallest root) for x <= x_B(m); in between, where momentum theory
has no physical solution, v_i / v_h is a cubic that matches the momentum values and slopes
at both ends (C1 in x). The band boundaries are those of Johnson's baseline model: W.
Johnson, "Model for Vortex Ring State Influence on Rotorcraft Flight Dynamics",
NASA/TP-2005-213477, 2005 (x_A = -1.5, x_B = -2.1, both moved up by 0.2 (m/0.75)^2, the
band narrowed for m > 0.375 and dropped for m >= 0.75; we fade the cubic into the momentum
solution for 0.62 < m < 0.75 so that the model is continuous in m too). Negative thrust
mirrors the axis (v_i = -v_h f(-x, m)).
The inflow is solved to |d lambda| <= 1e-14 + 1e-13 |lambda| (Newton on the momentum
equation with a sign-change bracket; a bracketed Illinois solve of the full model when the
state is in or near the vortex-ring band), so results agree to ~1e-12 whatever lam_guess.
"""
import math

import numpy as np
from numba import njit

# Johnson (2005), baseline model, in units of v_h. Values as given for it on pp. 23-24 of
# NASA/TP-2005-213477 by the TU Braunschweig implementation that cites it (we did not
# have the TP itself); the cubic and the fade below are our own.
VRS_X_A = -1.5  # V_c/v_h where the empirical curve leaves the normal-working-state solution
VRS_X_B = -2.1  # V_c/v_h where it joins the windmill-brake-state solution
VRS_M_C = 0.75  # V/v_h (edgewise) at and above which momentum theory is used everywhere
VRS_SHIFT = 0.2  # rise of both boundaries at m = VRS_M_C, scaled by (m / VRS_M_C)^2
VRS_NARROW = 0.7  # narrowing of the band for m > VRS_M_C / 2
M_UNIQUE = math.sqrt(2.0 / (3.0 * math.sqrt(3.0)))  # 0.6204: for m above it the Glauert
# equation has exactly one root at every x (d/dlambda of its residual > 0 everywhere)
_TOL_ABS = 1e-14  # inflow ratio, absolute part of the convergence tolerance
_TOL_REL = 1e-13  # inflow ratio, relative part


# ---------------------------------------------------------------- normalised induced velocity
@njit(cache=True)
def _glauert_root(x, m, smallest):
    """Root u >= 0 of u = 1 / sqrt(m^2 + (x + u)^2) (Glauert, normalised by v_h).

    ``smallest``: the windmill-brake root (Newton from u = 0, monotone on the concave
    branch); otherwise the unique root (bracketed Newton). Returns (u, du/dx).
    """
    hi = 1.0 + max(0.0, -x)  # residual >= 0 there
    if m > 0.0:
        hi = min(hi, 1.0 / m)
    lo = 0.0
    u = 0.0 if smallest else min(hi, 0.5 * (-x + math.sqrt(x * x + 4.0)) if x > -2.0 else hi)
    for _ in range(200):
        lam = x + u
        s2 = m * m + lam * lam
        s = math.sqrt(s2)
        h = u - 1.0 / s
        dh = 1.0 + lam / (s2 * s)
        if h < 0.0:
            lo = u
        else:
            hi = u
        new = u - h / dh if dh > 0.0 else -1.0
        if not (lo <= new <= hi):
            new = 0.5 * (lo + hi)
        step = new - u
        u = new
        if abs(step) <= 1e-14 * u + 1e-300:
            break
    lam = x + u
    s2 = m * m + lam * lam
    dh = 1.0 + lam / (s2 * math.sqrt(s2))
    return u, 1.0 / dh - 1.0


@njit(cache=True)
def vrs_band(m):
    """(x_A, x_B): normalised climb rates bounding the vortex-ring band at edgewise m >= 0."""
    r = m / VRS_M_C
    xa = VRS_X_A + VRS_SHIFT * r * r
    xb = VRS_X_B + VRS_SHIFT * r * r
    if r > 0.5:
        xb += VRS_NARROW * (xa - xb) * (2.0 * r - 1.0) ** 3
    return xa, xb


@njit(cache=True)
def induced_velocity_ratio(x, m):
    """v_i / v_h for positive thrust at climb ratio x = V_c / v_h and edgewise m = V / v_h >= 0.

    Momentum theory outside the vortex-ring band, Johnson's (2005) band boundaries, a C1
    cubic (Hermite) across the band, faded into the (then unique) momentum root for
    M_UNIQUE < m < VRS_M_C. Continuous in x and m, C1 in x.
    """
    if x >= 0.0 or m >= VRS_M_C:
        return _glauert_root(x, m, False)[0]
    xa, xb = vrs_band(m)
    if x >= xa:
        return _glauert_root(x, m, False)[0]
    if x <= xb:
        return _glauert_root(x, m, True)[0]
    ua, da = _glauert_root(xa, m, False)
    ub, db = _glauert_root(xb, m, True)
    h = xa - xb
    t = (x - xb) / h
    t2 = t * t
    t3 = t2 * t
    u = ((2.0 * t3 - 3.0 * t2 + 1.0) * ub + (t3 - 2.0 * t2 + t) * h * db
         + (-2.0 * t3 + 3.0 * t2) * ua + (t3 - t2) * h * da)
    if m > M_UNIQUE:
        # the momentum root is unique here: fade the empirical deviation out linearly so
        # that the model is continuous across m = VRS_M_C as well (our addition to Johnson)
        um = _glauert_root(x, m, False)[0]
        u = um + (VRS_M_C - m) / (VRS_M_C - M_UNIQUE) * (u - um)
    return u


@njit(cache=True)
def _induced_velocity(w, vc, vip, tau0, tau1, b2):
    """v_i [m/s] of the full model at total inflow w [m/s] (thrust/(rho A) = tau0 + tau1 w)."""
    t = tau0 + tau1 * w
    if t == 0.0:
        return 0.0
    sgn = 1.0 if t > 0.0 else -1.0
    vh = math.sqrt(abs(t) / (2.0 * b2))
    return sgn * vh * induced_velocity_ratio(sgn * vc / vh, vip / vh)


@njit(cache=True)
def _momentum_root_is_physical(w, vc, vip, tau0, tau1, b2):
    """True when a root w of the Glauert equation is the branch the full model selects."""
    t = tau0 + tau1 * w
    if t == 0.0:
        return True
    sgn = 1.0 if t > 0.0 else -1.0
    vh = math.sqrt(abs(t) / (2.0 * b2))
    x = sgn * vc / vh
    m = vip / vh
    if x >= 0.0 or m >= VRS_M_C:
        return True  # the Glauert root is unique
    xa, xb = vrs_band(m)
    if x >= xa:
        return True  # unique as well (checked against the roots of the quartic, m < 0.75)
    if x > xb:
        return False  # inside the band: the empirical curve applies
    if m > M_UNIQUE:
        return True
    lam = sgn * w / vh  # normalised total flow; smallest root lies on the concave branch
    s2 = m * m + lam * lam
    return lam < -m / math.sqrt(2.0) and 1.0 + lam / (s2 * math.sqrt(s2)) > 0.0


@njit(cache=True)
def _solve_full(vc, vip, tau0, tau1, b2, lo, hi, tol):
    """Bracketed Illinois solve of w - vc - v_i(w) = 0 (monotone in w) on [lo, hi]."""
    flo = lo - vc - _induced_velocity(lo, vc, vip, tau0, tau1, b2)
    fhi = hi - vc - _induced_velocity(hi, vc, vip, tau0, tau1, b2)
    if flo == 0.0:
        return lo
    if fhi == 0.0:
        return hi
    side = 0
    w = 0.5 * (lo + hi)
    for _ in range(200):
        w = (lo * fhi - hi * flo) / (fhi - flo)
        if not (min(lo, hi) < w < max(lo, hi)):
            w = 0.5 * (lo + hi)
        f = w - vc - _induced_velocity(w, vc, vip, tau0, tau1, b2)
        if f == 0.0 or abs(hi - lo) <= tol:
            break
        if (f > 0.0) == (fhi > 0.0):
            hi, fhi = w, f
            if side == 1:
                flo *= 0.5
            side = 1
        else:
            lo, flo = w, f
            if side == -1:
                fhi *= 0.5
            side = -1
    return w


# ---------------------------------------------------------------- rotor loads
OMEGA_STOPPED_RAD_S = 1e-6  # rad/s: below this a rotor is stopped (a failed motor's speed decays
# exponentially and would reach subnormal floats, where tau1 = 0 divides by zero; loads there are ~1e-12 N)


@njit(cache=True)
def rotor_loads(omega, v_rel_body, rho, p, lam_guess):
    """Thrust, torque and H force of one rotor (blade element + uniform momentum inflow).

    omega [rad/s] rotor speed magnitude (<= OMEGA_STOPPED_RAD_S: stopped, all loads zero);
    v_rel_body (3,) [m/s] hub velocity relative to the air, body FRD (disk normal -z_B);
    rho [kg/m^3]; p the plant record, ``simulator.plant.truth.plant_record()[0]``;
    lam_guess [-] previous inflow ratio (warm start only; NaN/inf allowed).
    Returns (thrust [N] along -z_B, negative only when the blades are driven to negative lift,
    e.g. a fast climb at low speed; torque [N m] opposing rotation, shaft power = torque*omega,
    negative in the windmill state; h_x, h_y [N] body in-plane force, along the in-plane
    relative wind (opposing the hub's in-plane motion through the air) while lambda > 0;
    lam [-] total inflow ratio, positive down through the disk).
    """
    if not (omega > OMEGA_STOPPED_RAD_S) and omega == omega:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    radius = p.rotor_radius
    u_tip = omega * radius
    area = math.pi * radius * radius
    rho_a = rho * area
    sig = p.solidity
    a = p.lift_slope
    th0 = p.theta_root
    tht = p.theta_twist
    cd0 = p.cd0
    x0 = p.root_cutout
    bb = p.tip_loss
    b2 = bb * bb
    l1 = bb - x0
    l2 = 0.5 * (b2 - x0 * x0)
    l3 = (b2 * bb - x0 * x0 * x0) / 3.0
    l4 = 0.25 * (b2 * b2 - x0 * x0 * x0 * x0)
    d2 = 0.5 * (1.0 - x0 * x0)
    d4 = 0.25 * (1.0 - x0 * x0 * x0 * x0)
    vx = v_rel_body[0]
    vy = v_rel_body[1]
    vc = -v_rel_body[2]  # climb: hub moving toward -z_B, air flows down through the disk
    vip2 = vx * vx + vy * vy
    vip = math.sqrt(vip2)
    k_lift = 0.5 * sig * a
    pitch3 = th0 * l3 + tht * l4
    pitch1 = th0 * l1 + tht * l2
    # thrust / (rho A) = tau0 + tau1 w, w = total inflow velocity [m/s]   (C_T above)
    tau0 = k_lift * (pitch3 * u_tip * u_tip + 0.5 * pitch1 * vip2)
    tau1 = -k_lift * l2 * u_tip
    w0 = -tau0 / tau1  # inflow at which the thrust vanishes
    lo = min(vc, w0)
    hi = max(vc, w0)
    tol = _TOL_ABS * u_tip
    # --- Newton on G(w) = 2 B^2 (w - vc) sqrt(V^2 + w^2) - (tau0 + tau1 w), bracketed
    g_lo = 2.0 * b2 * (lo - vc) * math.sqrt(vip2 + lo * lo) - (tau0 + tau1 * lo)
    w = lam_guess * u_tip
    if not (lo < w < hi):
        w = 0.5 * (lo + hi)
    converged = lo == hi
    for _ in range(100):
        if converged:
            break
        s = math.sqrt(vip2 + w * w)
        g = 2.0 * b2 * (w - vc) * s - (tau0 + tau1 * w)
        dg = 2.0 * b2 * (s + ((w - vc) * w / s if s > 0.0 else 0.0)) - tau1
        if g == 0.0:
            break
        if (g > 0.0) == (g_lo > 0.0):
            lo = w
        else:
            hi = w
        new = w - g / dg if dg > 0.0 else lo - 1.0
        if not (min(lo, hi) <= new <= max(lo, hi)):
            new = 0.5 * (lo + hi)
        step = new - w
        w = new
        converged = abs(step) <= tol + _TOL_REL * abs(w)
    if not _momentum_root_is_physical(w, vc, vip, tau0, tau1, b2):
        w = _solve_full(vc, vip, tau0, tau1, b2, min(vc, w0), max(vc, w0),
                        tol + _TOL_REL * abs(w))
    # --- loads (closed forms of the module docstring)
    thrust = rho_a * (tau0 + tau1 * w)
    k_drag = 0.5 * sig * cd0
    torque = rho_a * radius * (k_lift * (w * u_tip * pitch3 - w * w * l2)
                               + k_drag * (d4 * u_tip * u_tip + 0.5 * d2 * vip2))
    h_per_v = rho_a * (0.5 * k_lift * w * pitch1 + k_drag * d2 * u_tip)  # H / V [N s/m]
    return thrust, torque, -h_per_v * vx, -h_per_v * vy, w / u_tip


# ---------------------------------------------------------------- helpers
@njit(cache=True)
def rotor_speed_for_thrust(thrust, v_rel_body, rho, p):
    """Rotor speed [rad/s] giving ``thrust`` [N] > 0 at relative velocity v_rel_body (3,) [m/s].

    ``p``: the plant record element ``plant_record()[0]``.
    Illinois (regula falsi) on the model itself, to 1e-13 relative in omega.
    """
    lo = 0.0
    f_lo = -thrust
    hi = 100.0
    lam = 0.05
    f_hi = -thrust
    for _ in range(80):
        t, _q, _hx, _hy, lam = rotor_loads(hi, v_rel_body, rho, p, lam)
        f_hi = t - thrust
        if f_hi > 0.0:
            break
        lo = hi
        f_lo = f_hi
        hi *= 2.0
    om = hi
    side = 0
    for _ in range(200):
        om = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        t, _q, _hx, _hy, lam = rotor_loads(om, v_rel_body, rho, p, lam)
        f = t - thrust
        if f == 0.0 or hi - lo <= 1e-13 * hi:
            break
        if f > 0.0:
            hi, f_hi = om, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = om, f
            if side == -1:
                f_hi *= 0.5
            side = -1
    return om


def _record(p):
    """The record itself from ``plant_record()`` (a one-element array) or from its element."""
    return p[0] if isinstance(p, np.ndarray) else p


def hover_speed_for_thrust(thrust, rho, p):
    """Rotor speed [rad/s] giving ``thrust`` [N] at zero relative wind (hover), air density rho.

    ``p``: ``plant_record()`` or its element.
    """
    if not (thrust > 0.0 and math.isfinite(thrust)):
        raise ValueError(f"hover_speed_for_thrust: thrust = {thrust!r} N; allowed: finite > 0")
    if not (rho > 0.0 and math.isfinite(rho)):
        raise ValueError(f"hover_speed_for_thrust: rho = {rho!r} kg/m^3; allowed: finite > 0")
    return rotor_speed_for_thrust(float(thrust), np.zeros(3), float(rho), _record(p))


def hover_coefficients(rho, p):
    """(k_T [N s^2], k_Q [N m s^2]): T = k_T omega^2, Q = k_Q omega^2 at zero relative wind.

    Exact at zero wind: the model has no Reynolds or Mach effects, so C_T, C_Q do not vary
    with omega. ``p``: ``plant_record()`` or its element.
    """
    om = 100.0
    t, q, _hx, _hy, _lam = rotor_loads(om, np.zeros(3), float(rho), _record(p), 0.05)
    return t / om ** 2, q / om ** 2


def ideal_hover_power(thrust, rho, radius):
    """Momentum-theory ideal hover power [W] = T^1.5 / sqrt(2 rho A), A = pi R^2."""
    return thrust ** 1.5 / math.sqrt(2.0 * rho * math.pi * radius * radius)
