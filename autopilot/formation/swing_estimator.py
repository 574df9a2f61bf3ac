"""Swing angle and rate of the slung payload from the vehicles' own sensors (no extra sensor).

The idea is Ref. 22's (Remark 3): each vehicle's accelerometer sees the cable's pull, so the
cable direction, hence the payload position and the swing angle zeta of Fig. 2, follows from
IMU, attitude and the commanded thrust; a model-based filter fuses it with the pendulum
dynamics for a low-noise, low-lag angle and rate. The filter here is our own design: a
three-state Kalman filter on x = [zeta, zeta_dot, b] (b: unmodelled swing acceleration).

Per vehicle i, every formation period (10 ms):
  a_i = R_i f_i + g e3                         inertial acceleration, Eq. (2)  [m/s^2]
  F_i = m R_i f_i + k_i T_i R_i e3 - A_i       cable force on vehicle i, NED   [N]
since f_i = (thrust + cable + aero) / m in body axes, thrust = -T_i z_B; T_i is the commanded
collective thrust passed through the rotor lag ROT_TAU and k_i a thrust-scale factor
calibrated on line (below). A_i = R_i A_b is the vehicle's aerodynamic force in still air (no
wind estimate exists onboard), from its estimated velocity V = R_i^T v_i (body):
  A_b = -c_H Omega_sum [V_x, V_y, 0] - 1/2 rho [A_x |V_x| V_x, A_y |V_y| V_y, A_z |V_z| V_z],
the rotors' in-plane H force (ROT_HCOEF, Omega_sum = sqrt(n T_i / k_T) for n equal rotor speeds)
and the frame drag (VEH_DRAG_A*, Table B.1). Unmodelled, the H force alone, 4.3 N per m/s per
vehicle, reads as a swing of 0.5 deg per m/s of forward speed (tc1 flies at up to 2 m/s).
The cable runs from the hook
H_i = r_i + h R_i e3 (h = SWG_HOOK_DZ, 5 cm below the CG, Table B.1, SPEC-NOTES §7) toward
the payload, so r_l ~= H_i + L F_i / |F_i|. Both estimates are averaged (the separation-
direction errors of the two cancel to first order) and zeta is read with the point-mass
model's inverse of Eq. (8), relative to the CG midpoint as the paper defines it.

Prediction: the payload equation of the point-mass model projected on e = dw/dzeta / l (the
cable forces drop out, Eqs. (8)-(21)):
  l zeta_ddot = e . (g e3 - a_m - w_vp - (dw/dgamma) gamma_ddot + D_l / m_l) + l b,
with a_m = (a_1 + a_2) / 2, gamma_ddot = a_1 - a_2 from the accelerometers, w = r_l - r_m and
w_vp its velocity-product acceleration (``pointmass_model.offset_jet``). D_l is the payload's
quadratic drag in still air (SPEC-NOTES §7, LOAD_CD, LOAD_AREA): D_l = -1/2 rho C_d A |v_l| v_l
on the payload velocity v_l = v_m + dw/dt (Eq. 8 differentiated, v_m = (v_1 + v_2) / 2 from
the vehicles' estimates); for a held pendulum it is Eq. (21)'s d term before linearisation.

Thrust-scale calibration: with rigid cables the payload lies in the plane bisecting H_1 H_2,
so c_i . y = -/+ |H_1 - H_2| / (2 L) (y the unit vector H_2 -> H_1). Each step a Newton step
on that constraint gives a measured k_i, low-passed with SWG_KT_TAU. A thrust error eps adds
-eps u_i (u_i the thrust vector) to F_i; for a vehicle holding still (u_i = -(m g + F_i)) this
scales tan(zeta) by (1 + eps) m_l / ((1 + eps) m_l + 2 eps m) = 0.961 for eps = +3 % without
the calibration; during accelerations u_i's horizontal part adds a further bias.

Slack cable (|F_i| < SWG_TEN_MIN or pulling upward): that vehicle is not used; with both slack
the filter predicts only and flags ``valid = False``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from contract.frames import quat_to_dcm
from autopilot.nominal import G_NOMINAL, PARAMS as NOMINAL, rotor_positions
from autopilot.params import ParamSpec, table
from autopilot.formation.pointmass_model import offset_jet, payload_position, swing_angle

PARAMS = table(
    ParamSpec("SWG_ACC_NSE", 0.015, "m/s^2", 1e-6, 1.0,
              "accelerometer noise 1-sigma of the 10 ms average of 5 samples: the paper's 100 Hz figure "
              "(Section 4.1; the simulated 500 Hz samples carry 0.015 x sqrt 5 each)"),
    ParamSpec("SWG_ATT_NSE", 5.0e-4, "rad", 1e-7, 0.1,
              "attitude error 1-sigma per axis of the EKF estimate (Section 4.1 sensor: 3.1e-4 rad, with margin)"),
    ParamSpec("SWG_POS_NSE", 0.05, "m", 0.0, 10.0,
              "relative position error 1-sigma; only enters the one-cable measurement"),
    ParamSpec("SWG_Q_ACC", 1.0e-6, "rad^2/s^3", 0.0, 1.0,
              "white swing-acceleration process noise PSD (model errors of the pendulum prediction)"),
    ParamSpec("SWG_Q_BIAS", 1.0e-6, "rad^2/s^5", 0.0, 1.0,
              "random-walk PSD of b, the unmodelled swing acceleration (wind on the payload, cable elasticity)"),
    ParamSpec("SWG_INIT_RATE", 0.2, "rad/s", 1e-4, 10.0,
              "initial 1-sigma of zeta_dot (the filter starts at zeta_dot = 0)"),
    ParamSpec("SWG_INIT_BIAS", 0.02, "rad/s^2", 1e-6, 10.0,
              "initial 1-sigma of b (about 30 N of steady payload drag at l = 14 m)"),
    ParamSpec("SWG_RATE_OK", 0.01, "rad/s", 1e-5, 10.0,
              "zeta_dot 1-sigma below which the estimate is flagged valid"),
    ParamSpec("SWG_TEN_MIN", 60.0, "N", 0.0, 1e4,
              "tension below which a cable counts as slack (hover tension at Eq. 22: 520 N)"),
    ParamSpec("SWG_GATE", 6.0, "-", 1.0, 1e3,
              "innovation gate in sigmas; a measurement outside it is not fused"),
    ParamSpec("SWG_REJ_TIME", 0.5, "s", 0.01, 100.0,
              "time of consecutive gated-out measurements after which the filter restarts"),
    ParamSpec("SWG_HOOK_DZ", 0.05, "m", -1.0, 1.0,
              "hook below the CG along +z_B: WL_P - WL_H = 0.05 m (Table B.1, SPEC-NOTES §7)"),
    ParamSpec("SWG_KT_TAU", 5.0, "s", 0.0, 1e4,
              "time constant of the thrust-scale calibration; 0 switches it off (k = 1)"),
    ParamSpec("SWG_KT_LIM", 0.15, "-", 0.0, 0.5,
              "largest thrust-scale correction |k - 1| (and largest accepted step of one sample)"),
    ParamSpec("SWG_DT_MAX", 0.1, "s", 0.001, 10.0,
              "longest gap between updates; a longer one restarts the filter"),
)

# packed parameter vector
(P_M, P_ML, P_L, P_G, P_TAU, P_RHO, P_LCD, P_LAREA, P_AX, P_AY, P_AZ, P_HC, P_KT, P_NROT,
 P_ACC, P_ATT, P_POS, P_QA, P_QB, P_IR, P_IB, P_ROK, P_TMIN, P_GATE, P_REJ, P_HOOK, P_KTAU, P_KLIM,
 P_DTMAX) = range(29)
N_PRM = 29
_NOMINAL_KEYS = ("VEH_MASS", "LOAD_MASS", "CABLE_LEN", "ROT_TAU", "AIR_DENSITY", "LOAD_CD", "LOAD_AREA",
                 "VEH_DRAG_AX", "VEH_DRAG_AY", "VEH_DRAG_AZ", "ROT_HCOEF", "ROT_KT")
NOMINAL_KEYS = _NOMINAL_KEYS  # the nominal.py names the estimator reads
N_ROTORS = rotor_positions().shape[0]  # 8, the octa-X of autopilot/nominal.py
_SWG_KEYS = ("SWG_ACC_NSE", "SWG_ATT_NSE", "SWG_POS_NSE", "SWG_Q_ACC", "SWG_Q_BIAS",
             "SWG_INIT_RATE", "SWG_INIT_BIAS", "SWG_RATE_OK", "SWG_TEN_MIN", "SWG_GATE",
             "SWG_REJ_TIME", "SWG_HOOK_DZ", "SWG_KT_TAU", "SWG_KT_LIM", "SWG_DT_MAX")

# state vector
S_T, S_INIT, S_X, S_P, S_TLAG, S_K, S_REJ, S_TEN, S_USED, S_ZMEAS = 0, 1, 2, 5, 14, 16, 18, 19, 21, 22
N_ST = 23
FIELDS = ("t", "r1", "v1", "q1", "f1_body", "T1", "r2", "v2", "q2", "f2_body", "T2")
E_NONFINITE, E_SHAPE, E_QNORM, E_THRUST, E_TIME, E_GEOM = 100, 200, 300, 400, 500, 600


def pack_params(values: dict[str, float] | None = None) -> np.ndarray:
    """(N_PRM,) float64 vector for :func:`swing_step`: defaults overridden by ``values``.

    Accepts the SWG_* names above and the nominal names of ``autopilot/nominal.py`` in
    ``_NOMINAL_KEYS`` (masses, cable length, rotor lag and the drag models); each is range-checked.
    Setting ROT_HCOEF and VEH_DRAG_A* to 0 removes the vehicle aerodynamics from the cable-force
    reading, LOAD_CD = 0 the payload drag from the prediction.
    """
    vals = {k: NOMINAL[k].default for k in _NOMINAL_KEYS}
    vals.update({k: PARAMS[k].default for k in _SWG_KEYS})
    for name, v in (values or {}).items():
        spec = PARAMS.get(name) or (NOMINAL[name] if name in _NOMINAL_KEYS else None)
        if spec is None:
            raise ValueError(f"unknown swing-estimator parameter {name!r}; known: "
                             f"{', '.join(_NOMINAL_KEYS + _SWG_KEYS)}")
        vals[name] = spec.check(v)
    out = np.empty(N_PRM)
    out[P_G] = G_NOMINAL
    for i, name in ((P_M, "VEH_MASS"), (P_ML, "LOAD_MASS"), (P_L, "CABLE_LEN"), (P_TAU, "ROT_TAU"),
                    (P_RHO, "AIR_DENSITY"), (P_LCD, "LOAD_CD"), (P_LAREA, "LOAD_AREA"), (P_AX, "VEH_DRAG_AX"),
                    (P_AY, "VEH_DRAG_AY"), (P_AZ, "VEH_DRAG_AZ"), (P_HC, "ROT_HCOEF"), (P_KT, "ROT_KT")):
        out[i] = vals[name]
    out[P_NROT] = N_ROTORS
    for i, name in enumerate(_SWG_KEYS):
        out[P_ACC + i] = vals[name]
    return out


@njit(cache=True)
def _dcm(q):
    """(3, 3) R = body->NED of the normalised quaternion q (4,) [w, x, y, z]."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    qn = np.empty(4)
    for j in range(4):
        qn[j] = q[j] / n
    return quat_to_dcm(qn)


@njit(cache=True)
def swing_accel(gam, gam_d, gam_dd, a_m, v_m, zeta, zeta_d, b, prm):
    """Payload equation of the module doc: (zeta_ddot [rad/s^2], d zeta_ddot / d zeta [1/s^2],
    d zeta_ddot / d zeta_dot [1/s]).

    gam, gam_d, gam_dd : (3,) separation r_1 - r_2 and its first two derivatives [m, m/s, m/s^2];
    a_m, v_m : (3,) midpoint acceleration [m/s^2] and velocity [m/s] (NED); b : unmodelled swing
    acceleration [rad/s^2]. The payload drag D_l acts on v_l = v_m + dw/dt in still air; its
    zeta derivative (through e) is left out of the second output (second order in the drag).
    """
    L = prm[P_L]
    w = np.empty((3, 3))
    offset_jet(gam, gam_d, zeta, zeta_d, L, w)  # w[2]: velocity-product part of w_ddot
    wg = np.empty((3, 3))
    offset_jet(gam, gam_dd, zeta, 0.0, L, wg)  # wg[1]: (dw/dgamma) gamma_ddot
    wz = np.empty((3, 3))
    offset_jet(gam, np.zeros(3), zeta, 1.0, L, wz)  # wz[1] = dw/dzeta = l e
    l = math.sqrt(wz[0, 0] ** 2 + wz[0, 1] ** 2 + wz[0, 2] ** 2)
    s_e = 0.0
    s_l = 0.0
    for k in range(3):
        acc = -a_m[k] - w[2, k] - wg[1, k]
        if k == 2:
            acc += prm[P_G]
        s_e += wz[1, k] * acc
        s_l += wz[0, k] * acc
    zdd = s_e / (l * l) + b
    dzd = 0.0
    kd = 0.5 * prm[P_RHO] * prm[P_LCD] * prm[P_LAREA]  # D_l = -kd |v_l| v_l [N]
    if kd > 0.0 and prm[P_ML] > 0.0:
        vl = v_m + w[1]  # payload velocity, air at rest [m/s]
        sp = math.sqrt(vl[0] ** 2 + vl[1] ** 2 + vl[2] ** 2)
        ev = wz[1, 0] * vl[0] + wz[1, 1] * vl[1] + wz[1, 2] * vl[2]  # l e . v_l
        c = kd / (prm[P_ML] * l * l)
        zdd -= c * sp * ev  # e . D_l / (m_l l)
        if sp > 0.0:
            dzd = -c * (sp * l * l + ev * ev / sp)  # d v_l / d zeta_dot = l e
    return zdd, -s_l / (l * l), dzd  # d e / d zeta = -l_hat


@njit(cache=True)
def _bad_vec(v, n):
    """0 if v has length n and finite entries, else E_SHAPE or E_NONFINITE."""
    if v.shape[0] != n:
        return E_SHAPE
    for k in range(n):
        if not math.isfinite(v[k]):
            return E_NONFINITE
    return 0


@njit(cache=True)
def _check_inputs(t, r1, v1, q1, f1, T1, r2, v2, q2, f2, T2):
    """0 or the error code (kind + index into FIELDS) of the first bad input."""
    if not math.isfinite(t):
        return E_NONFINITE
    vecs = (r1, v1, q1, f1, r2, v2, q2, f2)
    idx = (1, 2, 3, 4, 6, 7, 8, 9)
    for j in range(8):
        e = _bad_vec(vecs[j], 4 if idx[j] in (3, 8) else 3)
        if e != 0:
            return e + idx[j]
    if not math.isfinite(T1):
        return E_NONFINITE + 5
    if not math.isfinite(T2):
        return E_NONFINITE + 10
    if T1 < 0.0:
        return E_THRUST + 5
    if T2 < 0.0:
        return E_THRUST + 10
    if abs(math.sqrt(q1[0] ** 2 + q1[1] ** 2 + q1[2] ** 2 + q1[3] ** 2) - 1.0) > 0.01:
        return E_QNORM + 3
    if abs(math.sqrt(q2[0] ** 2 + q2[1] ** 2 + q2[2] ** 2 + q2[3] ** 2) - 1.0) > 0.01:
        return E_QNORM + 8
    return 0


@njit(cache=True)
def _mm(A, B):
    """3 x 3 product A B (explicit loops: cheap to compile, no BLAS)."""
    C = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                C[i, j] += A[i, k] * B[k, j]
    return C


@njit(cache=True)
def _init_filter(st, zm, var, prm):
    st[S_INIT] = 1.0
    st[S_X] = zm
    st[S_X + 1] = 0.0
    st[S_X + 2] = 0.0
    st[S_P:S_P + 9] = 0.0
    st[S_P] = var
    st[S_P + 4] = prm[P_IR] ** 2
    st[S_P + 8] = prm[P_IB] ** 2
    st[S_REJ] = 0.0


@njit(cache=True)
def vehicle_aero(R, v, T, prm, out):
    """Aerodynamic force A_i [N] (NED, into out (3,)) on a vehicle in still air (module doc).

    R (3, 3) body->NED; v (3,) NED velocity [m/s]; T [N] collective thrust (its rotor speeds
    Omega_j = sqrt(T / (n k_T)), all equal): rotor H force -c_H Omega_sum V_xy plus the frame's
    flat-plate drag -1/2 rho A_k |V_k| V_k per body axis (V = R^T v).
    """
    osum = math.sqrt(max(T, 0.0) * prm[P_NROT] / prm[P_KT])  # sum of the rotor speeds [rad/s]
    hq = 0.5 * prm[P_RHO]
    ab = np.empty(3)
    for j in range(3):
        vb = R[0, j] * v[0] + R[1, j] * v[1] + R[2, j] * v[2]
        area = prm[P_AX] if j == 0 else (prm[P_AY] if j == 1 else prm[P_AZ])
        ab[j] = -hq * area * abs(vb) * vb
        if j < 2:
            ab[j] -= prm[P_HC] * osum * vb
    for k in range(3):
        out[k] = R[k, 0] * ab[0] + R[k, 1] * ab[1] + R[k, 2] * ab[2]


@njit(cache=True)
def _thrust_and_forces(st, prm, first, dt, T1, T2, R1, R2, f1, f2, r1, r2, v1, v2, acc, Fb, F, hook):
    """Lagged thrust, accelerations and cable forces of both vehicles (module doc), in place.

    acc (2, 3) a_i [m/s^2]; Fb (2, 3) T_i R_i e3 [N]; F (2, 3) cable force [N]; hook (2, 3) [m].
    The rotor lag: period mean of a first-order lag with the command held (ZOH) over dt.
    F_i has the vehicle's still-air aerodynamic force (:func:`vehicle_aero`) taken out.
    """
    aero = np.empty(3)
    tau, m = prm[P_TAU], prm[P_M]
    for i in range(2):
        T = T1 if i == 0 else T2
        if first or tau <= 0.0:
            st[S_TLAG + i] = T
            Tm = T
        else:
            ex = math.exp(-dt / tau)
            Tm = T + (st[S_TLAG + i] - T) * tau / dt * (1.0 - ex)
            st[S_TLAG + i] = T + (st[S_TLAG + i] - T) * ex
        R = R1 if i == 0 else R2
        f = f1 if i == 0 else f2
        r = r1 if i == 0 else r2
        vehicle_aero(R, v1 if i == 0 else v2, Tm, prm, aero)
        for k in range(3):
            rf = R[k, 0] * f[0] + R[k, 1] * f[1] + R[k, 2] * f[2]
            acc[i, k] = rf + (prm[P_G] if k == 2 else 0.0)  # Eq. (2)
            Fb[i, k] = Tm * R[k, 2]
            F[i, k] = m * rf + st[S_K + i] * Fb[i, k] - aero[k]
            hook[i, k] = r[k] + prm[P_HOOK] * R[k, 2]
        st[S_TEN + i] = math.sqrt(F[i, 0] ** 2 + F[i, 1] ** 2 + F[i, 2] ** 2)


@njit(cache=True)
def _predict(st, prm, dt, gam, g_d, v_m, acc):
    """Propagate x and P over dt: midpoint rule on the payload equation, Phi to second order.

    gam, g_d (3,) separation [m] and its rate [m/s]; v_m (3,) midpoint velocity [m/s];
    acc (2, 3) the vehicles' accelerations a_i [m/s^2] (module doc)."""
    a_m = 0.5 * (acc[0] + acc[1])
    g_dd = acc[0] - acc[1]
    z, zd, b = st[S_X], st[S_X + 1], st[S_X + 2]
    zdd0, dfdz, dfdzd = swing_accel(gam, g_d, g_dd, a_m, v_m, z, zd, b, prm)
    zdd1, _, _ = swing_accel(gam, g_d, g_dd, a_m, v_m, z + 0.5 * dt * zd, zd + 0.5 * dt * zdd0, b, prm)
    st[S_X] = z + dt * (zd + 0.5 * dt * zdd0)
    st[S_X + 1] = zd + dt * zdd1
    Ad = np.zeros((3, 3))
    Ad[0, 1] = dt
    Ad[1, 0] = dfdz * dt
    Ad[1, 1] = dfdzd * dt
    Ad[1, 2] = dt
    Phi = _mm(Ad, Ad)
    for i in range(3):
        for j in range(3):
            Phi[i, j] = 0.5 * Phi[i, j] + Ad[i, j] + (1.0 if i == j else 0.0)
    qa, qb = prm[P_QA], prm[P_QB]
    Q = np.empty((3, 3))
    Q[0, 0] = qa * dt ** 3 / 3.0 + qb * dt ** 5 / 20.0
    Q[0, 1] = Q[1, 0] = qa * dt ** 2 / 2.0 + qb * dt ** 4 / 8.0
    Q[1, 1] = qa * dt + qb * dt ** 3 / 3.0
    Q[0, 2] = Q[2, 0] = qb * dt ** 3 / 6.0
    Q[1, 2] = Q[2, 1] = qb * dt ** 2 / 2.0
    Q[2, 2] = qb * dt
    P = st[S_P:S_P + 9].reshape((3, 3))
    PP = _mm(_mm(Phi, P), Phi.T)
    for i in range(3):
        for j in range(3):
            P[i, j] = PP[i, j] + Q[i, j]


@njit(cache=True)
def _update(st, prm, dt, zm, var):
    """Fuse zm [rad] (variance var): the period mean, zeta(t) - zeta_dot dt / 2. True if fused."""
    P = st[S_P:S_P + 9].reshape((3, 3))
    h1 = -0.5 * dt
    PH = np.empty(3)
    for k in range(3):
        PH[k] = P[k, 0] + h1 * P[k, 1]
    S = PH[0] + h1 * PH[1] + var
    nu = zm - (st[S_X] + h1 * st[S_X + 1])
    if nu * nu > prm[P_GATE] ** 2 * S:
        st[S_REJ] += dt
        if st[S_REJ] > prm[P_REJ]:
            _init_filter(st, zm, var, prm)  # consistently gated out: restart on the data
        return False
    for a in range(3):
        st[S_X + a] += PH[a] / S * nu
    for a in range(3):
        for c in range(3):
            P[a, c] -= PH[a] * PH[c] / S
    st[S_REJ] = 0.0
    return True


@njit(cache=True)
def _calibrate(st, prm, dt, hook, Fb, F):
    """Thrust-scale step on the in-plane constraint c_i . y = -/+ |H_1 - H_2| / (2 L) (module doc)."""
    y = hook[0] - hook[1]
    half = 0.5 * math.sqrt(y[0] ** 2 + y[1] ** 2 + y[2] ** 2)
    for i in range(2):
        s = (-half if i == 0 else half) / prm[P_L]
        fy, fb, by, ti = 0.0, 0.0, 0.0, st[S_TEN + i]
        for k in range(3):
            fy += F[i, k] * y[k] / (2.0 * half)
            fb += F[i, k] * Fb[i, k]
            by += Fb[i, k] * y[k] / (2.0 * half)
        h = fy / ti - s
        dh = by / ti - fy * fb / ti ** 3  # d h / d k_i
        if abs(dh) > 0.05:
            step = -h / dh  # Newton step: the k_i this sample measures, minus k_i
            if abs(step) < prm[P_KLIM]:
                k_new = st[S_K + i] + dt / max(prm[P_KTAU], dt) * step
                st[S_K + i] = min(1.0 + prm[P_KLIM], max(1.0 - prm[P_KLIM], k_new))


@njit(cache=True)
def swing_step(st, prm, t, r1, v1, q1, f1, T1, r2, v2, q2, f2, T2, out):
    """One 100 Hz update of the estimator state ``st`` (N_ST,); returns 0 or an error code.

    Inputs as :meth:`SwingEstimator.update`. out (6,): [zeta rad, zeta_dot rad/s, r_l (3) m
    NED, valid 0/1]. Error code = kind (E_*) + index into FIELDS (or E_TIME / E_GEOM).
    """
    err = _check_inputs(t, r1, v1, q1, f1, T1, r2, v2, q2, f2, T2)
    if err != 0:
        return err
    gam = r1 - r2
    beta = math.sqrt(gam[0] ** 2 + gam[1] ** 2)
    gnorm = math.sqrt(beta * beta + gam[2] ** 2)
    L = prm[P_L]
    if beta < 0.1 or gnorm > 1.98 * L:
        return E_GEOM
    first = st[S_INIT] == 0.0
    dt = 0.0
    if not first:
        dt = t - st[S_T]
        if dt <= 0.0:
            return E_TIME
        if dt > prm[P_DTMAX]:
            first = True  # a gap: restart (the thrust-scale calibration is kept)
    st[S_T] = t
    R1, R2 = _dcm(q1), _dcm(q2)
    acc, Fb, F, hook = np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3))
    _thrust_and_forces(st, prm, first, dt, T1, T2, R1, R2, f1, f2, r1, r2, v1, v2, acc, Fb, F, hook)
    # --- measurement: payload from the taut cable(s), zeta by the inverse of Eq. (8)
    n_t = 0
    used_bits = 0
    zm, var = 0.0, 0.0
    rl = np.zeros(3)
    for i in range(2):
        ten = st[S_TEN + i]
        if ten > prm[P_TMIN] and F[i, 2] > 0.0:  # taut: pulls, and downward
            n_t += 1
            used_bits += 1 << i
    for i in range(2):
        if (used_bits >> i) & 1:
            ten = st[S_TEN + i]
            for k in range(3):
                rl[k] += (hook[i, k] + L * F[i, k] / ten) / n_t
            var += (prm[P_ATT] ** 2 + (prm[P_M] * prm[P_ACC] / ten) ** 2) / (n_t * n_t)
    if n_t > 0:
        zm = swing_angle(r1, r2, rl)
        if n_t == 1:  # separation-direction error, no longer cancelled between the two
            var += 0.5 * prm[P_POS] ** 2 / (L * L - 0.25 * gnorm * gnorm)
    st[S_ZMEAS] = zm
    st[S_USED] = used_bits
    used = False
    if first:
        st[S_INIT] = 0.0
        if n_t > 0:
            _init_filter(st, zm, var, prm)
            used = True
    else:
        _predict(st, prm, dt, gam, v1 - v2, 0.5 * (v1 + v2), acc)
        if n_t > 0:
            used = _update(st, prm, dt, zm, var)
        if used and n_t == 2 and prm[P_KTAU] > 0.0:
            _calibrate(st, prm, dt, hook, Fb, F)
    # --- outputs
    zeta = st[S_X]
    rl_out = payload_position(r1, r2, zeta, L)  # Eq. (8), plus the mean hook offset
    for k in range(3):
        out[2 + k] = rl_out[k] + 0.5 * prm[P_HOOK] * (R1[k, 2] + R2[k, 2])
    out[0] = zeta
    out[1] = st[S_X + 1]
    ok = used and st[S_INIT] == 1.0 and math.sqrt(max(st[S_P + 4], 0.0)) < prm[P_ROK]
    out[5] = 1.0 if ok else 0.0
    return 0


def is_domain_error(code: int) -> bool:
    """True for an error code of the estimator's domain (the vehicles' geometry leaves the frame of
    Eqs. (3)-(8), or time did not advance), as against bad inputs (non-finite, wrong shape, not a
    unit quaternion, negative thrust): the formation can fly on without the swing feedback."""
    return code != 0 and (code // 100) * 100 in (E_TIME, E_GEOM)


def error_text(code: int, prm: np.ndarray) -> str:
    """The message of a nonzero :func:`swing_step` error code (names the field and the range)."""
    return _error_text(code, prm)


def _error_text(code: int, prm: np.ndarray) -> str:
    kind, idx = (code // 100) * 100, code % 100
    name = FIELDS[idx] if idx < len(FIELDS) else "?"
    if kind == E_NONFINITE:
        return f"swing estimator: {name} is not finite (NaN or inf); allowed: finite numbers"
    if kind == E_SHAPE:
        n = 4 if name in ("q1", "q2") else 3
        return f"swing estimator: {name} must have shape ({n},)"
    if kind == E_QNORM:
        return f"swing estimator: {name} is not a unit quaternion; allowed norm 1 +/- 0.01"
    if kind == E_THRUST:
        return f"swing estimator: {name} is negative; allowed collective thrust >= 0 N"
    if kind == E_TIME:
        return "swing estimator: t did not increase since the previous update; allowed t > t_prev"
    if kind == E_GEOM:
        return (f"swing estimator: r1 - r2 must have a horizontal separation >= 0.1 m and a length "
                f"< 1.98 L = {1.98 * prm[P_L]:.2f} m (frame of Eqs. 3-8 undefined otherwise)")
    return f"swing estimator: error code {code}"


_F64 = np.dtype(np.float64)


def _arr(x) -> np.ndarray:
    """x as a contiguous 1-d float64 array (one compiled specialisation of the core).

    The common case (already one: a plain float64 vector with unit stride) returns x itself
    after cheap tests; anything else is converted (a copy)."""
    if type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1 and x.strides[0] == 8:
        return x
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))


class SwingEstimator:
    """Swing angle zeta and rate of Fig. 2 at the formation rate from both vehicles' data.

    Attributes after each update: ``tension`` (2,) [N] estimated cable tensions,
    ``thrust_scale`` (2,) calibrated k_i, ``cables_used`` 0..3 (bit 0 vehicle 1, bit 1
    vehicle 2), ``covariance`` (3, 3) of [zeta, zeta_dot, b], ``measured_zeta`` [rad].
    """

    def __init__(self, params: dict[str, float] | None = None):
        self.prm = pack_params(params)
        self.st = np.zeros(N_ST)
        self.st[S_K:S_K + 2] = 1.0
        self._out = np.zeros(6)

    def reset(self) -> None:
        """Forget the filter state (the thrust-scale calibration is kept)."""
        self.st[S_INIT] = 0.0

    def update(self, t, r1, v1, q1, f1_body, T1, r2, v2, q2, f2_body, T2):
        """One formation period; returns (zeta [rad], zeta_dot [rad/s], r_l_hat (3,) [m], valid).

        t [s] (dt from successive calls); r_i (3,) NED [m]; v_i (3,) NED [m/s] (separation rate
        and the still-air drag models); q_i (4,)
        [w, x, y, z] body->NED; f_i_body (3,) FRD [m/s^2] bias-corrected specific force,
        mean of the period's IMU samples; T_i [N] commanded collective thrust k_T sum
        Omega_cmd^2 held over the period (the estimator applies the rotor lag ROT_TAU).
        """
        code = swing_step(self.st, self.prm, float(t), _arr(r1), _arr(v1), _arr(q1), _arr(f1_body),
                          float(T1), _arr(r2), _arr(v2), _arr(q2), _arr(f2_body), float(T2), self._out)
        if code != 0:
            raise ValueError(_error_text(code, self.prm))
        o = self._out
        return float(o[0]), float(o[1]), o[2:5].copy(), bool(o[5] > 0.5)

    def bind(self, state: np.ndarray, params: np.ndarray, outputs: np.ndarray) -> None:
        """Move the state (N_ST,), parameters (N_PRM,) and outputs (6,) into the given float64
        views (e.g. of a caller's packed block; the values are copied): from then on ``st``,
        ``prm`` and the outputs are those views, and a caller's kernel may run ``swing_step`` on them."""
        state[:] = self.st
        params[:] = self.prm
        outputs[:] = self._out
        self.st, self.prm, self._out = state, params, outputs

    def result(self) -> tuple[float, float, bool]:
        """(zeta [rad], zeta_dot [rad/s], valid) of the last update (``update`` or a caller's kernel)."""
        o = self._out
        return float(o[0]), float(o[1]), bool(o[5] > 0.5)

    def raise_for(self, code: int) -> None:
        """Raise the ValueError of a nonzero :func:`swing_step` error code (see ``update``)."""
        raise ValueError(_error_text(code, self.prm))

    @property
    def tension(self) -> np.ndarray:
        return self.st[S_TEN:S_TEN + 2].copy()

    @property
    def thrust_scale(self) -> np.ndarray:
        return self.st[S_K:S_K + 2].copy()

    @property
    def cables_used(self) -> int:
        return int(self.st[S_USED])

    @property
    def covariance(self) -> np.ndarray:
        return self.st[S_P:S_P + 9].reshape(3, 3).copy()

    @property
    def measured_zeta(self) -> float:
        return float(self.st[S_ZMEAS])
