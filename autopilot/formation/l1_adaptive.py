"""L1 piecewise-constant augmentation, Eqs. (33)-(42), one instance per channel.

Channel plant (Eq. 33): x' = A_m x + B_m (omega u + f_1) + B_um f_2, y = C_m x, with x the
error from the desired state (SPEC-NOTES §8, so r_g = 0), u the L1 force [N] per input.
Forward-swing: x = [r_x1, v_x1, r_x2, v_x2, zeta, zeta_dot], u = [u_x1, u_x2], y = [r_x1, r_x2].
Lateral-vertical: x = [r_y1, v_y1, r_y2, v_y2, r_z1, v_z1, r_z2, v_z2],
u = [u_y1, u_y2, u_z1, u_z2], y = [r_y1, r_y2, r_z1, r_z2].

Per sample k (period T_s, SPEC-NOTES §8), with x_tilde = x_hat - x:
  sigma_hat(k) = -B^-1 Phi(T_s)^-1 e^{A_m T_s} x_tilde(k)              Eqs. (36)-(39)
  u(k) = output of u(s) = -K D(s) (omega_0 u + sigma_hat_1 + R(s) eta_hat_2m)   Eqs. (41)-(42)
  x_hat(k+1) = e^{A_m T_s} x_hat + Phi (B_m omega_0 u(k) + B sigma_hat(k))   Eq. (35), ZOH
with B = [B_m B_um], Phi(T_s) = int_0^T_s e^{A_m t} dt = A_m^-1 (e^{A_m T_s} - I) (Eq. 38,
identity n x n, SPEC-NOTES §8) and eta_hat_2m = H_m^-1 H_um sigma_hat_2 (Hovakimyan & Cao,
L1 Adaptive Control Theory, SIAM 2010, Sec. 3.3), H_m = C_m (sI - A_m)^-1 B_m,
H_um = C_m (sI - A_m)^-1 B_um, R(s) = omega_r / (s + omega_r) (below).

Realising D H_m^-1 H_um (proper although H_m^-1 H_um is not): with C_m B_m = 0 and
N = C_m A_m B_m T invertible (uniform relative degree 2; T = diag(tau)),
G_2(s) = H_m(s) D(s)^-1 = C_m (sI - A_m)^-1 B_2, B_2 = A_m B_m T + B_m, has relative degree 1,
and w = G_2^-1 H_um sigma_2 = D H_m^-1 H_um sigma_2 is realised by the inverse system written
in the coordinates delta = x_inverse - x_um, which stay in ker C_m = span(Z):
  xi' = Z^T Pi A_m Z xi - Z^T Pi B_um sigma_2,  w = N^-1 (C_m B_um sigma_2 - C_m A_m Z xi),
  Pi = I - B_2 N^-1 C_m.
Its poles are the zeros of H_m (minimum phase required) and -1/tau_i.

Strictly proper (issue 10): H_m has relative degree 2 and H_um relative degree 1 (the position
rows of B_um, C_m B_um != 0), so D H_m^-1 H_um is biproper: w has the feed-through
N^-1 C_m B_um sigma_2, and sigma_hat(k) is, up to e^{A_m T_s}, the one-step prediction residual,
an impulse of ~|dx| / T_s when an estimate jumps. Fed through, a 1 cm jump of a position
estimate moved u by 147 N in the same sample and every 10 Hz GNSS correction stepped the
vertical command. The law therefore applies the roll-off R(s) = omega_r / (s + omega_r) to w
(L1_UM_ROLLOFF, 5 rad/s: 5x the fastest closed-loop pole, 8x the L1 filters' bandwidth
(1 + K) / tau; |R| > 0.99 and its lag < 8 deg below 0.7 rad/s, where the L1 loop acts):
u = -K (x_D + R w), x_D = D (u + sigma_1).
The matched loop is the paper's; R D H_m^-1 H_um has relative degree 1 and the same DC gain.
The control law (filter state x_D, xi, z = R w; u = -K (x_D + z)) is one LTI system driven by
the piecewise-constant sigma_hat, discretised exactly at T_s, with no direct term: u(k) depends
on sigma_hat(0..k-1) only, as Theorem 1's strictly proper D(s) and C(s) assume.

For the forward-swing channel the zeros of H_m are the held pendulum,
s = -d / (2 m_l l^2) +- j sqrt(g / l): with the linearised payload drag d they are stable but
lightly damped (damping ratio ~5e-4), so "dynamic" compensation has a sharp resonance at
0.833 rad/s. ``unmatched="static"`` (DC gain H_m(0)^-1 H_um(0) behind D(s)) and "off" are
offered as documented alternatives; the default follows the book.

Preconditions checked at construction (ValueError naming the figure): A_m Hurwitz,
B_m^T B_um = 0 and [B_m B_um] nonsingular, (A_m, B_m) controllable, (A_m, C_m) observable,
H_m minimum phase ("dynamic"), and ||e^{A_m T_s}||_P < 1 in the Lyapunov norm
|x|_P = sqrt(x^T P x) of Theorem 1's V (A_m^T P + P A_m = -I).

Theorem 1 as printed asks ||e^{A_m T_s}|| <= 1 - alpha in the spectral norm. With the paper's
gains that hypothesis FAILS: ||e^{A_m T_s}||_2 = 1.0436 (forward-swing), 1.0037
(lateral-vertical). A_m is non-normal (A_m^T A_m != A_m A_m^T: velocity integrates into
position with gain 1, position returns to velocity with K_delta = 0.25 1/s^2, the swing couples
in mixed m, m/s, rad units): its logarithmic norm mu_2 = lambda_max((A_m + A_m^T) / 2) is
positive although every eigenvalue has Re < 0, so ||e^{A_m t}||_2 = 1 + mu_2 t + O(t^2) > 1
for a short step t = T_s; a smaller T_s does not help.
The contraction of Appendix A is argued on V = x_tilde^T P x_tilde, so the norm the proof needs
is ||.||_P, in which e^{A_m T_s} contracts (alpha_P = 1 - ||e^{A_m T_s}||_P > 0); that is the
figure checked, and both are in ``figures`` (expm_norm_2, alpha_2 < 0, expm_norm_P, alpha_P).
The small-gain DC condition ||C(0)|| = K / (1 + K) < 1 (omega_0 = I, D(0) = I) holds for every
K > 0: it is reported (figures["C0"]), not checked.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.linalg import expm, null_space, solve_continuous_lyapunov

UNMATCHED_MODES = ("dynamic", "static", "off")
BM_ORTH_TOL = 1e-12  # |B_m^T B_um| relative to |B_m|, Theorem 1's B_m^T B_um = 0
COND_MAX = 1e12  # largest acceptable condition number of B = [B_m B_um]
_F64 = np.dtype(np.float64)
MIN_PHASE_MARGIN = 1e-7  # 1/s: zeros of H_m must satisfy Re < -margin (a zero on the axis is rounding)


@njit(cache=True)
def l1_step(x, xhat, s, sig, u, Gad, Ad, PhiBm, PhiB, Phic, Gamc, Cc):
    """One L1 sample. x (n,) error state; updates xhat (n,), s (filter), sig (n,), u (m,) in place.

    Gad (n, n) = -B^-1 Phi^-1 e^{A_m T_s}; Ad (n, n) = e^{A_m T_s}; PhiBm (n, m) = Phi B_m omega_0;
    PhiB (n, n) = Phi B; Phic, Gamc, Cc: discrete control law s' = Phic s + Gamc sig, u = Cc s.
    The law is strictly proper (no sig -> u feed-through): u(k) reads the filter state built from
    sigma_hat up to sample k - 1, so a jump of x at sample k moves u(k) by exactly 0.
    """
    xt = xhat - x  # x_tilde, Eq. (39)
    sig[:] = Gad @ xt  # Eqs. (36)-(37)
    u[:] = Cc @ s  # Eqs. (41)-(42), r_g = 0 (SPEC-NOTES §8); strictly proper D(s)
    s[:] = Phic @ s + Gamc @ sig
    xhat[:] = Ad @ xhat + PhiBm @ u + PhiB @ sig  # Eq. (35), exact over T_s (ZOH)


@njit(cache=True)
def _block(mats, o, rows, cols):
    """The (rows, cols) matrix stored flat (C order) in mats from offset o, and the next offset."""
    return mats[o:o + rows * cols].reshape((rows, cols)), o + rows * cols


def packed_sizes(n: int, m: int, ns: int) -> tuple[int, int]:
    """(state block, matrix block) sizes of :func:`l1_step_packed` for n states, m inputs and
    ns control-law states: 2 n + ns + m and the seven matrices of :func:`l1_step`."""
    return 2 * n + ns + m, 3 * n * n + n * m + ns * ns + ns * n + m * ns


@njit(cache=True)
def l1_step_packed(x, started, state, mats, n, m, ns):
    """``L1Channel.step`` on the packed blocks: state (2 n + ns + m,) = [x_hat, s, sigma, u],
    mats = the seven matrices of :func:`l1_step` in its argument order, flattened (C order);
    n states, m inputs, ns control-law states. started False: x_hat(0) = x first (Eq. 35)."""
    xhat = state[0:n]
    if not started:
        xhat[:] = x  # Eq. (35): x_hat(0) = x_0
    Gad, o = _block(mats, 0, n, n)
    Ad, o = _block(mats, o, n, n)
    PhiBm, o = _block(mats, o, n, m)
    PhiB, o = _block(mats, o, n, n)
    Phic, o = _block(mats, o, ns, ns)
    Gamc, o = _block(mats, o, ns, n)
    Cc, o = _block(mats, o, m, ns)
    l1_step(x, xhat, state[n:n + ns], state[n + ns:2 * n + ns], state[2 * n + ns:2 * n + ns + m],
            Gad, Ad, PhiBm, PhiB, Phic, Gamc, Cc)


def _integral_expm(A: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A dt}, int_0^dt e^{A t} dt) from one augmented exponential (no A^-1 needed)."""
    n = A.shape[0]
    aug = np.zeros((2 * n, 2 * n))
    aug[:n, :n] = A
    aug[:n, n:] = np.eye(n)
    E = expm(aug * dt)
    return E[:n, :n], E[:n, n:]


def unmatched_basis(B_m: np.ndarray) -> np.ndarray:
    """(n, n - m) orthonormal basis of null(B_m^T): unit vectors on rows where B_m is zero,
    the null space of the remaining block elsewhere (so B_m^T B_um = 0 up to rounding)."""
    zero_rows = np.where(~B_m.any(axis=1))[0]
    other = np.where(B_m.any(axis=1))[0]
    cols = []
    for r in zero_rows:
        e = np.zeros(B_m.shape[0])
        e[r] = 1.0
        cols.append(e)
    if other.size:
        ns = null_space(B_m[other].T)
        for j in range(ns.shape[1]):
            e = np.zeros(B_m.shape[0])
            e[other] = ns[:, j]
            cols.append(e)
    return np.column_stack(cols) if cols else np.zeros((B_m.shape[0], 0))


class L1Channel:
    """The L1 layer of one decoupled channel (forward-swing or lateral-vertical)."""

    def __init__(self, name: str, A_m, B_m, outputs, k, tau, Ts: float, unmatched: str = "dynamic",
                 rolloff: float | None = None):
        """A_m (n, n) Hurwitz; B_m (n, m) [per N]; outputs: m state indices of y = C_m x;
        k (m,) L1 gains K = diag(k) [-]; tau (m,) filter time constants of D(s) [s]; Ts [s];
        rolloff: omega_r [rad/s] of the unmatched path's roll-off R(s) = omega_r / (s + omega_r)
        (module doc, "Strictly proper"); None: L1_UM_ROLLOFF's default (``autopilot/nominal.py``).

        unmatched: "dynamic" eta_2m = H_m^-1(s) H_um(s) sigma_2 (Hovakimyan & Cao Sec. 3.3, the
        default); "static" its DC gain H_m(0)^-1 H_um(0) (no lightly damped poles, same steady
        state); "off" matched compensation only.
        """
        if unmatched not in UNMATCHED_MODES:
            raise ValueError(f"L1 {name}: unmatched = {unmatched!r}, allowed {UNMATCHED_MODES}")
        A = np.array(A_m, dtype=float)
        Bm = np.array(B_m, dtype=float)
        n, m = Bm.shape
        self.name, self.n, self.m, self.Ts = name, n, m, float(Ts)
        k = np.asarray(k, dtype=float)
        tau = np.asarray(tau, dtype=float)
        if k.shape != (m,) or tau.shape != (m,) or np.any(k <= 0) or np.any(tau <= 0):
            raise ValueError(f"L1 {name}: gains k {k} and filter time constants tau {tau} s must be "
                             f"{m} positive numbers")
        if not Ts > 0:
            raise ValueError(f"L1 {name}: T_s = {Ts} s must be > 0")
        if rolloff is None:
            from autopilot.nominal import PARAMS
            rolloff = PARAMS["L1_UM_ROLLOFF"].default
        if not rolloff > 0:
            raise ValueError(f"L1 {name}: unmatched roll-off omega_r = {rolloff} rad/s must be > 0")
        C = np.zeros((m, n))
        C[np.arange(m), np.asarray(outputs)] = 1.0
        self.C_m = C
        self.figures: dict = {}

        # --- preconditions (Section 3.3, Theorem 1) ---
        eig = np.linalg.eigvals(A)
        if not np.max(eig.real) < 0:
            raise ValueError(f"L1 {name}: A_m is not Hurwitz, max Re(eig) = {np.max(eig.real):.4g} 1/s")
        Bum = unmatched_basis(Bm)
        B = np.hstack([Bm, Bum])
        orth = np.linalg.norm(Bm.T @ Bum) / np.linalg.norm(Bm)
        cond = np.linalg.cond(B) if B.shape[1] == n else np.inf
        if orth > BM_ORTH_TOL or not cond < COND_MAX:
            raise ValueError(f"L1 {name}: need B_m^T B_um = 0 and [B_m B_um] nonsingular; got "
                             f"|B_m^T B_um|/|B_m| = {orth:.3g} (max {BM_ORTH_TOL}), cond = {cond:.3g} "
                             f"(max {COND_MAX:g})")
        Ad, Phi = _integral_expm(A, self.Ts)  # Eq. (38): Phi = A_m^-1 (e^{A_m Ts} - I)
        P = solve_continuous_lyapunov(A.T, -np.eye(n))  # Theorem 1 with Q = I
        R = np.linalg.cholesky(P).T  # |x|_P = |R x|
        norm_P = float(np.linalg.norm(R @ Ad @ np.linalg.inv(R), 2))
        norm_2 = float(np.linalg.norm(Ad, 2))
        if not norm_P < 1.0:
            raise ValueError(f"L1 {name}: ||e^(A_m T_s)||_P = {norm_P:.8f} >= 1 (P: A_m^T P + P A_m = -I); "
                             f"reduce T_s = {self.Ts} s")
        # Theorem 1 as printed asks ||e^(A_m T_s)|| <= 1 - alpha in the spectral norm; recorded, not
        # enforced: with the paper's gains it fails (module doc), the P norm above is what is used.
        self.figures.update(expm_norm_P=norm_P, expm_norm_2=norm_2, alpha_P=1.0 - norm_P,
                            alpha_2=1.0 - norm_2, spectral_norm_hypothesis_holds=bool(norm_2 < 1.0),
                            log_norm_2=float(np.max(np.linalg.eigvalsh(0.5 * (A + A.T)))),
                            cond_B=float(cond), bm_bum_orth=float(orth),
                            eig_A_m=eig, ctrb_rank=int(np.linalg.matrix_rank(
                                np.hstack([np.linalg.matrix_power(A, i) @ Bm for i in range(n)]))),
                            obsv_rank=int(np.linalg.matrix_rank(
                                np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(n)]))))
        if self.figures["ctrb_rank"] < n or self.figures["obsv_rank"] < n:
            raise ValueError(f"L1 {name}: (A_m, B_m) must be controllable and (A_m, C_m) observable; "
                             f"ranks {self.figures['ctrb_rank']}, {self.figures['obsv_rank']} of {n}")
        # C(0) = K D(0) (I + K D(0))^-1 = K / (1 + K) with omega_0 = I, D(0) = I (Eq. 40): a figure,
        # not a check (it is < 1 for every K > 0, the only gains accepted above)
        self.figures["C0"] = k / (1.0 + k)

        # --- unmatched compensation D H_m^-1 H_um, realised in state space (module doc) ---
        T = np.diag(tau)
        if np.max(np.abs(C @ Bm)) != 0.0:
            raise ValueError(f"L1 {name}: C_m B_m must be 0 (outputs are positions, inputs forces)")
        N = C @ A @ Bm @ T
        if not np.linalg.cond(N) < COND_MAX:
            raise ValueError(f"L1 {name}: C_m A_m B_m is singular: H_m has no uniform relative degree 2")
        Ninv = np.linalg.inv(N)
        B2 = A @ Bm @ T + Bm
        Pi = np.eye(n) - B2 @ Ninv @ C
        Z = unmatched_basis(C.T)  # orthonormal basis of ker C_m (unit vectors on the non-outputs)
        Axi = Z.T @ Pi @ A @ Z
        Bxi = -Z.T @ Pi @ Bum
        Cw = -Ninv @ C @ A @ Z
        Dw = Ninv @ C @ Bum
        zeros = np.linalg.eigvals(Axi)  # zeros of H_m and -1/tau_i
        self.figures["eig_unmatched_filter"] = zeros
        if unmatched == "dynamic" and not np.max(zeros.real) < -MIN_PHASE_MARGIN:
            raise ValueError(f"L1 {name}: H_m is not minimum phase (zero at Re = {np.max(zeros.real):.4g} "
                             f"1/s); eta_2m = H_m^-1 H_um sigma_2 would be unstable. Use d > 0 "
                             f"(LOAD_DRAG_D) or unmatched='static' / 'off'")
        Hm0 = C @ np.linalg.solve(-A, Bm)  # H_m(0)
        F0 = np.linalg.solve(Hm0, C @ np.linalg.solve(-A, Bum))  # H_m(0)^-1 H_um(0)
        self.figures["unmatched_dc_gain"] = F0
        if unmatched != "dynamic":
            Bxi = np.zeros_like(Bxi)
            Cw = np.zeros_like(Cw)
            Dw = np.zeros_like(Dw)
        # control law, states [x_D (m), xi (nx), z (m)]: x_D = D (omega_0 u + sigma_1) (plus
        # D F0 sigma_2 when "static"), xi the realisation of w = D H_m^-1 H_um sigma_2, z = R w the
        # roll-off R(s) = omega_r / (s + omega_r) of w, u = -K (x_D + z). D H_m^-1 H_um is biproper
        # (w = Cw xi + Dw sigma_2, Dw != 0); R makes the unmatched path strictly proper, so u has
        # no feed-through from sigma_hat (module doc, "Strictly proper").
        nx = Z.shape[1]
        wr = float(rolloff)
        Ti = np.diag(1.0 / tau)
        Kd = np.diag(k)  # omega_0 = I (Section 4.3)
        ns = 2 * m + nx
        iz = slice(m + nx, ns)
        Ac = np.zeros((ns, ns))
        Ac[:m, :m] = -Ti @ (np.eye(m) + Kd)
        Ac[:m, iz] = -Ti @ Kd
        Ac[m:m + nx, m:m + nx] = Axi
        Ac[iz, m:m + nx] = wr * Cw
        Ac[iz, iz] = -wr * np.eye(m)
        Bc = np.zeros((ns, n))
        Bc[:m, :m] = Ti
        if unmatched == "static":
            Bc[:m, m:] = Ti @ F0
        Bc[m:m + nx, m:] = Bxi
        Bc[iz, m:] = wr * Dw
        Cc = np.hstack([-Kd, np.zeros((m, nx)), -Kd])
        Dc = np.zeros((m, n))  # strictly proper: no sigma_hat -> u feed-through
        Phic, Intc = _integral_expm(Ac, self.Ts)
        self.figures["unmatched_rolloff_radps"] = wr
        self.figures["feedthrough_Dw_norm"] = float(np.linalg.norm(Kd @ Dw, 2))  # |K D H_m^-1 H_um|(inf)
        self.figures["feedthrough_norm"] = float(np.linalg.norm(Dc, 2))
        self.figures["eig_control_law"] = np.linalg.eigvals(Ac)
        # continuous realisation, kept for tests and reports
        self.A_m, self.B_m, self.B_um, self.B = A, Bm, Bum, B
        self.law_c = (Ac, Bc, Cc, Dc)  # Dc = 0, kept so the realisation reads as (A, B, C, D)
        self.unmatched = (Axi, Bxi, Cw, Dw)
        # the discrete matrices of l1_step, packed in one block in its argument order (every
        # size even, so each view keeps the block's 16-byte alignment), _mats their views
        mats = (-np.linalg.solve(B, np.linalg.solve(Phi, Ad)), Ad, Phi @ Bm, Phi @ B, Phic, Intc @ Bc, Cc)
        self._dims = (n, m, ns)
        self._shapes = tuple(a.shape for a in mats)
        self._mblk = np.concatenate([a.ravel() for a in mats])
        # the state in one block: xhat (n), s (ns), sigma (n), u (m); the attributes are views
        self._state = np.zeros(2 * n + ns + m)
        self._views()
        self._started = False

    def _views(self) -> None:
        """xhat, s, sigma, u and the matrices of l1_step as views of the two blocks."""
        n, m, ns = self._dims
        st = self._state
        self.xhat = st[0:n]
        self.s = st[n:n + ns]
        self.sigma = st[n + ns:2 * n + ns]
        self.u = st[2 * n + ns:2 * n + ns + m]
        views, o = [], 0
        for shape in self._shapes:
            size = shape[0] * shape[1]
            views.append(self._mblk[o:o + size].reshape(shape))
            o += size
        self._mats = tuple(views)

    def bind(self, state: np.ndarray, mats: np.ndarray) -> None:
        """Move the channel's state and matrices into ``state`` (2 n + ns + m,) and ``mats``
        (float64 views, e.g. of a caller's packed block; the values are copied): from then on
        the attributes are views of them. ``packed_size()`` gives the two sizes."""
        state[:] = self._state
        mats[:] = self._mblk
        self._state, self._mblk = state, mats
        self._views()

    def take_matrices(self, other: "L1Channel") -> None:
        """The discrete law and predictor of ``other`` (a channel of the same dimensions built with
        new gains, ``autopilot/formation/live_params.py``) copied into this channel's matrix block;
        the state (x_hat, filter, sigma_hat, u) and ``started`` are kept: a bumpless retune."""
        if other.dims != self._dims:
            raise ValueError(f"L1 {self.name}: dimensions {other.dims} differ from {self._dims}")
        self._mblk[:] = other._mblk
        self.A_m, self.B_m, self.B_um, self.B = other.A_m, other.B_m, other.B_um, other.B
        self.law_c, self.unmatched, self.figures = other.law_c, other.unmatched, other.figures

    @property
    def dims(self) -> tuple[int, int, int]:
        """(n, m, ns): error-state, control and control-law state sizes (``l1_step_packed``)."""
        return self._dims

    @property
    def started(self) -> bool:
        """The predictor has taken its first sample (``l1_step_packed``'s ``started``)."""
        return self._started

    def mark_started(self) -> None:
        """A caller's kernel ran ``l1_step_packed`` on the blocks of ``bind``: the predictor started."""
        self._started = True

    def packed_size(self) -> tuple[int, int]:
        """(size of the state block, size of the matrix block) of ``bind`` / ``l1_step_packed``."""
        return self._state.size, self._mblk.size

    def reset(self, x0=None) -> None:
        """Restart: predictor at x0 (default: the first measured state), filters at rest."""
        self.s[:] = 0.0
        self.sigma[:] = 0.0
        self.u[:] = 0.0
        self._started = x0 is not None
        self.xhat[:] = 0.0 if x0 is None else np.asarray(x0, dtype=float)

    def step(self, x) -> np.ndarray:
        """One sample with the error state x (n,); returns the L1 force u (m,) [N] to hold over T_s."""
        if not (type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1 and x.flags.c_contiguous):
            x = np.ascontiguousarray(x, dtype=np.float64)
        n, m, ns = self._dims
        l1_step_packed(x, int(self._started), self._state, self._mblk, n, m, ns)
        self._started = True
        return self.u.copy()

    def shift_predictor(self, delta_x) -> None:
        """Reference step (SPEC-NOTES §8): the error state jumps by delta_x (n,) = e_new - e_old
        at one instant; move x_hat by the same amount so x_tilde, hence sigma_hat, is unchanged."""
        self.xhat += np.asarray(delta_x, dtype=float)


def build_channels(A_m_fs, B_fs, A_m_lv, B_lv, values: dict | None = None,
                   unmatched: str = "dynamic") -> tuple[L1Channel, L1Channel]:
    """The two channels with the Section 4.3 gains (names of ``autopilot/nominal.py``)."""
    from autopilot.nominal import PARAMS
    v = {k: s.default for k, s in PARAMS.items()}
    for key, x in (values or {}).items():
        if key in PARAMS:
            v[key] = PARAMS[key].check(x)
    Ts = 1.0 / v["FORM_RATE_HZ"]  # SPEC-NOTES §8
    fs = L1Channel("forward-swing", A_m_fs, B_fs, [0, 2], [v["L1_FS_K"]] * 2, [v["L1_FS_TAU"]] * 2, Ts,
                   unmatched, v["L1_UM_ROLLOFF"])
    lv = L1Channel("lateral-vertical", A_m_lv, B_lv, [0, 2, 4, 6],
                   [v["L1_LV_K_LAT"]] * 2 + [v["L1_LV_K_VERT"]] * 2,
                   [v["L1_LV_TAU_LAT"]] * 2 + [v["L1_LV_TAU_VERT"]] * 2, Ts, unmatched, v["L1_UM_ROLLOFF"])
    return fs, lv


@njit(cache=True)
def channel_errors(r1, v1, r2, v2, zeta, zeta_dot, r1_des, v1_des, r2_des, v2_des, e_fs, e_lv):
    """Error states (filled in place): e_fs (6,) and e_lv (8,) in the order of Eq. (24).

    Inputs (3,) NED [m, m/s]; desired swing is zero (Section 3.2, x_d).
    """
    e_fs[0] = r1[0] - r1_des[0]
    e_fs[1] = v1[0] - v1_des[0]
    e_fs[2] = r2[0] - r2_des[0]
    e_fs[3] = v2[0] - v2_des[0]
    e_fs[4] = zeta
    e_fs[5] = zeta_dot
    for j in range(2):  # j = 0: lateral (y), j = 1: vertical (z)
        a = j + 1
        e_lv[4 * j + 0] = r1[a] - r1_des[a]
        e_lv[4 * j + 1] = v1[a] - v1_des[a]
        e_lv[4 * j + 2] = r2[a] - r2_des[a]
        e_lv[4 * j + 3] = v2[a] - v2_des[a]


@njit(cache=True)
def vehicle_forces(u_fs, u_lv):
    """Per-vehicle L1 forces (u1, u2), each (3,) [N, NED], from u_fs = [u_x1, u_x2] and
    u_lv = [u_y1, u_y2, u_z1, u_z2]. Divide by the mass for the acceleration share (Eq. 42 text)."""
    u1 = np.array([u_fs[0], u_lv[0], u_lv[2]])
    u2 = np.array([u_fs[1], u_lv[1], u_lv[3]])
    return u1, u2


@njit(cache=True)
def vehicle_accels(u_fs, u_lv, m):
    """Per-vehicle L1 acceleration contributions a = u / m (3,) [m/s^2], Section 3.3."""
    u1, u2 = vehicle_forces(u_fs, u_lv)
    return u1 / m, u2 / m
