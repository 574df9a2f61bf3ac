"""One formation step (T_s = 0.01 s): baseline control of both agents and, on Agent 1, the L1 layer.

Shared by the formation node processes and the in-process runner. Inputs are what the
flight software knows: both vehicles' state estimates, the reference point and the swing
estimate; outputs are forces [N] and the PX4-style kinematic acceleration setpoints
(``a_px4 = u / m + g e_z``, see ``autopilot/formation/baseline.py``).

    u_i = u_i^(FC) + u_i^(LC)               Eqs. (27), (28)   (both nodes, own vehicle)
    u^(L1) = [u_fs; u_lv] -> u_1^(L1), u_2^(L1)  Eqs. (33)-(42)  (Agent 1 for both)
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.formation import pointmass_model as pm
from autopilot.formation.baseline import (FP_UBAR, N_FP, baseline_closed_loop, formation_force, formation_params,
                                 gains_from_params, px4_accel_setpoint)
from autopilot.formation.l1_adaptive import build_channels, channel_errors, l1_step_packed, vehicle_forces
from autopilot.protocols.messages import MODE_BASELINE, MODE_L1, E_ACCEL, E_POS, E_QUAT, E_THRUST, E_VEL, Estimate
from autopilot.formation.linear_model import linearise_hover
from autopilot.nominal import PARAMS
from autopilot.formation.swing_estimator import N_PRM, N_ST, error_text, swing_step
from autopilot.formation.fallback import (LEVEL_BASELINE, LEVEL_HOVER, LEVEL_NO_SWING, LEVEL_NOMINAL, FallbackChain,
                                          setpoint_mode)

CONTROLLERS = ("baseline", "l1")
_NO_JUMP = np.zeros(3)  # read only: the kernel's ref_jump when there is none


class FormationCore:
    """Formation and L1 computations with the nominal model (``autopilot/nominal.py``).

    controller: "baseline" or "l1"; values: optional parameter overrides by name;
    unmatched: L1 unmatched compensation mode ("dynamic", "static", "off").
    """

    def __init__(self, controller: str = "l1", values: dict | None = None, unmatched: str = "dynamic"):
        if controller not in CONTROLLERS:
            raise ValueError(f"controller {controller!r}: allowed {CONTROLLERS}")
        self.controller = controller
        self.gains = gains_from_params(values)
        fg = self.gains
        v = {k: s.default for k, s in PARAMS.items()}
        v.update({k: PARAMS[k].check(x) for k, x in (values or {}).items() if k in PARAMS})
        self.model = linearise_hover(fg.m, fg.m_l, fg.L, fg.g, v["LOAD_DRAG_D"], fg.gamma_bar)
        self.closed_loop = baseline_closed_loop(self.model, fg)  # raises if not Hurwitz
        self.fp = formation_params(fg)
        self.slots = (0.5 * fg.gamma_bar, -0.5 * fg.gamma_bar)  # d_bar_1, d_bar_2 (Section 3.2)
        self.channels = None
        if controller == "l1":
            self.channels = build_channels(self.closed_loop.A_m_fs, self.model.B_fs,
                                           self.closed_loop.A_m_lv, self.model.B_lv, values, unmatched)
    def baseline_force(self, agent: int, r, v, r_ref, v_ref, zeta: float, zeta_dot: float, x_h) -> np.ndarray:
        """u_i^(FC) + u_i^(LC) (3,) [N] for agent 1 or 2 (Eqs. (27), (28))."""
        return formation_force(agent, np.asarray(r, float), np.asarray(v, float), np.asarray(r_ref, float),
                               np.asarray(v_ref, float), float(zeta), float(zeta_dot),
                               np.asarray(x_h, float), self.fp)

    def bind(self, fp: np.ndarray) -> None:
        """Move the baseline gains ``fp`` (N_FP,) into the float64 view ``fp`` (e.g. of a caller's
        packed block; the values are copied): from then on ``self.fp`` is that view."""
        fp[:] = self.fp
        self.fp = fp

    def trim_setpoint(self, agent: int, r_ref) -> np.ndarray:
        """PX4 kinematic acceleration setpoint (3,) [m/s^2] of agent 1 or 2 at rest in its slot
        about the reference point r_ref (3,) NED [m], no swing: the trim forces of Eq. (22)
        through the baseline law. What an autopilot flies before its first formation setpoint
        (the runner's and the autopilot process's start) and holds around when it has none."""
        r_ref = np.asarray(r_ref, float)
        zeros = np.zeros(3)
        d1, d2 = self.slots
        u = self.baseline_force(agent, r_ref + (d1 if agent == 1 else d2), zeros, r_ref, zeros, 0.0, 0.0,
                                self.swing_axis(r_ref + d1, r_ref + d2))
        return self.accel_setpoint(u)

    def accel_setpoint(self, force) -> np.ndarray:
        """Force (3,) [N] -> PX4 kinematic acceleration setpoint (3,) [m/s^2]."""
        return px4_accel_setpoint(np.asarray(force, float), self.gains.m, self.gains.g)

    @staticmethod
    def swing_axis(r1, r2) -> np.ndarray:
        """x_H of Eq. (3) from the two agents' positions."""
        return pm.frame_x_axis(np.asarray(r1, float), np.asarray(r2, float))


_F64 = np.dtype(np.float64)


def _f64(x) -> np.ndarray:
    """x as a contiguous 1-d float64 array: x itself when it is one (the common case, cheap
    tests), else a converted copy (as ``np.asarray(x, float)`` of a vector)."""
    if type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1 and x.strides[0] == 8:
        return x
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))


# --- one node's arrays in one float64 block (one kernel argument instead of fifteen; numba's
# dispatcher costs ~0.1 us per array argument). The objects keep their attributes as views of
# it (``SwingEstimator.bind``, ``FormationCore.bind``, ``L1Channel.bind``).
B_ST = 0  # swing estimator state (N_ST)
B_PRM = B_ST + N_ST  # swing estimator parameters (N_PRM)
B_OUT = B_PRM + N_PRM  # swing estimator outputs (6)
B_FP = B_OUT + 6  # baseline gains (N_FP, formation_params)
B_SLOTS = B_FP + N_FP  # d_bar_1, d_bar_2 (2, 3) [m]
B_EFS = B_SLOTS + 6  # forward-swing error state (6), the kernel's scratch
B_ELV = B_EFS + 6  # lateral-vertical error state (8), the kernel's scratch
B_RES = B_ELV + 8  # kernel outputs (4, 3): a_1, l1_1, share (l1_2), a_2
B_M = B_RES + 12  # vehicle mass m [kg]
B_G = B_M + 1  # gravity g [m/s^2]
B_CH = B_G + 2  # (even: the matrix blocks keep 16-byte alignment) L1 channel blocks from here
# lay (int64): where the L1 channel blocks are (node 1 with controller "l1"; else zeros)
L_HAS_L1, L_FS_ST, L_FS_MAT, L_FS_N, L_FS_M, L_FS_NS, L_LV_ST, L_LV_MAT, L_LV_N, L_LV_M, L_LV_NS = range(11)


@njit(cache=True)
def _l1_part(blk, lay, k_st, k_mat, k_n, k_m, k_ns, x, started):
    """l1_step_packed on the channel whose block offsets and sizes are lay[k_*]."""
    n, m, ns = lay[k_n], lay[k_m], lay[k_ns]
    o_st, o_mat = lay[k_st], lay[k_mat]
    size_mat = 3 * n * n + n * m + ns * ns + ns * n + m * ns  # l1_adaptive.packed_sizes
    l1_step_packed(x, started, blk[o_st:o_st + 2 * n + ns + m], blk[o_mat:o_mat + size_mat], n, m, ns)
    return blk[o_st + 2 * n + ns:o_st + 2 * n + ns + m]  # u


@njit(cache=True)
def node_kernel(agent, estimate, t, e1, e2, r_ref, v_ref, jump, share, zeta, zeta_dot, blk, lay, fs_started,
                lv_started):
    """One formation step of node ``agent``: swing estimate, x_H (Eq. 3), baseline (Eqs. 27, 28),
    L1 (node 1, Eqs. 33-42; a reference step moves the predictors with it, SPEC-NOTES §8),
    setpoint (``px4_accel_setpoint``).

    e1, e2: both agents' Zenoh ``Estimate.values`` (E_SIZE,) (messages.E_* layout: position,
    velocity NED [m, m/s], quat, accel_body [m/s^2], thrust [N], ...); r_ref, v_ref (3,);
    jump (3,) [m] the reference step (zeros: none); share (3,) [N] node 2's L1 force (node 2).
    estimate (0/1): run the swing estimator, else use zeta, zeta_dot [rad, rad/s]. blk, lay:
    the node's block (B_*) and channel layout (L_*); *_started (0/1) as ``L1Channel.started``.
    Writes blk[B_RES:B_RES + 9] = a_px4 [m/s^2], l1_own [N], l1_other [N] (node 2: share).
    Returns 0 or the swing estimator's error code (then at once, nothing changed). Flags are
    ints and outputs go to the block: bools and returned arrays cost far more per call.
    """
    p1, v1 = e1[E_POS:E_POS + 3], e1[E_VEL:E_VEL + 3]
    p2, v2 = e2[E_POS:E_POS + 3], e2[E_VEL:E_VEL + 3]
    if estimate:
        code = swing_step(blk[B_ST:B_PRM], blk[B_PRM:B_OUT], t, p1, v1, e1[E_QUAT:E_QUAT + 4],
                          e1[E_ACCEL:E_ACCEL + 3], e1[E_THRUST], p2, v2, e2[E_QUAT:E_QUAT + 4],
                          e2[E_ACCEL:E_ACCEL + 3], e2[E_THRUST], blk[B_OUT:B_FP])
        if code != 0:
            return code
        zeta = blk[B_OUT]
        zeta_dot = blk[B_OUT + 1]
    fp = blk[B_FP:B_SLOTS]
    x_h = pm.frame_x_axis(p1, p2)
    if agent == 1:
        u = formation_force(1, p1, v1, r_ref, v_ref, zeta, zeta_dot, x_h, fp)
        if lay[L_HAS_L1]:
            shift = False
            for k in range(3):
                if jump[k] != 0.0:
                    shift = True
            if shift:  # the predictors move with the error jump -d_ref (positions only)
                dfs = np.array([-jump[0], 0.0, -jump[0], 0.0, 0.0, 0.0])
                dlv = np.array([-jump[1], 0.0, -jump[1], 0.0, -jump[2], 0.0, -jump[2], 0.0])
                for k in range(6):
                    blk[lay[L_FS_ST] + k] += dfs[k]
                for k in range(8):
                    blk[lay[L_LV_ST] + k] += dlv[k]
            e_fs, e_lv = blk[B_EFS:B_ELV], blk[B_ELV:B_RES]
            channel_errors(p1, v1, p2, v2, zeta, zeta_dot, r_ref + blk[B_SLOTS:B_SLOTS + 3], v_ref,
                           r_ref + blk[B_SLOTS + 3:B_EFS], v_ref, e_fs, e_lv)
            u_fs = _l1_part(blk, lay, L_FS_ST, L_FS_MAT, L_FS_N, L_FS_M, L_FS_NS, e_fs, fs_started)
            u_lv = _l1_part(blk, lay, L_LV_ST, L_LV_MAT, L_LV_N, L_LV_M, L_LV_NS, e_lv, lv_started)
            l1_own, l1_other = vehicle_forces(u_fs, u_lv)
        else:
            l1_own = np.zeros(3)
            l1_other = np.zeros(3)
    else:
        u = formation_force(2, p2, v2, r_ref, v_ref, zeta, zeta_dot, x_h, fp)
        l1_own = share
        l1_other = share
    a = px4_accel_setpoint(u + l1_own, blk[B_M], blk[B_G])
    for k in range(3):
        blk[B_RES + k] = a[k]
        blk[B_RES + 3 + k] = l1_own[k]
        blk[B_RES + 6 + k] = l1_other[k]
    return 0


@njit(cache=True)
def _same_bits(a, b):
    """True if a and b (same length) hold the same float64 bit patterns."""
    ai, bi = a.view(np.uint64), b.view(np.uint64)
    for k in range(ai.shape[0]):
        if ai[k] != bi[k]:
            return False
    return True


@njit(cache=True)
def pair_kernel(estimate, t, e1, e2, r_ref, v_ref, jump, zeta, zeta_dot, blk1, lay1, blk2, lay2, fs_started,
                lv_started):
    """Node 1's :func:`node_kernel`, then node 2's with node 1's share, in one call. Writes
    blk1[B_RES:B_RES + 12] = a_1, l1_1, share, a_2. Returns code_1 + 1000 code_2 (code_1 nonzero:
    node 2 did not run).

    Node 2's swing estimator gets the same inputs as node 1's: when its state and parameters
    hold the same bits as node 1's before the step, its update is node 1's result copied (the
    same numbers ``swing_step`` would compute again).
    """
    same = estimate and _same_bits(blk1[B_ST:B_OUT], blk2[B_ST:B_OUT])
    c1 = node_kernel(1, estimate, t, e1, e2, r_ref, v_ref, jump, jump, zeta, zeta_dot, blk1, lay1, fs_started,
                     lv_started)
    if c1 != 0:
        return c1
    share = blk1[B_RES + 6:B_RES + 9].copy()
    est2 = estimate
    if same:
        blk2[B_ST:B_FP] = blk1[B_ST:B_FP]  # state and outputs
        zeta, zeta_dot, est2 = blk2[B_OUT], blk2[B_OUT + 1], 0
    c2 = node_kernel(2, est2, t, e1, e2, r_ref, v_ref, jump, share, zeta, zeta_dot, blk2, lay2, 0, 0)
    for k in range(3):
        blk1[B_RES + 9 + k] = blk2[B_RES + k]
    return 1000 * c2


class FormationNodeCore:
    """The computation of formation node ``agent`` (1 or 2) at one formation step.

    Shared by the formation node processes and the in-process runner, so both compute the same
    numbers in the same order. Node 1 runs the baseline for Agent 1 and, with controller "l1",
    the L1 layer for both agents; node 2 runs the baseline for Agent 2 and adds the share node 1
    sent. Each node estimates the swing itself from both agents' samples (the same inputs give
    the same estimate on both nodes). The samples are the agents' Zenoh ``Estimate`` messages
    (``autopilot/protocols/messages.py``; ``VehicleAutopilot.formation_estimate`` in the runner).

    The numbers of one step come from one kernel call (:func:`node_kernel`; both nodes at once:
    :func:`step_pair`, :func:`pair_kernel`) on the node's packed block (B_*); ``swing``, ``core``
    and its channels keep their arrays as views of it.
    """

    def __init__(self, agent: int, controller: str = "l1", values: dict | None = None,
                 unmatched: str = "dynamic", swing_params: dict | None = None):
        from autopilot.formation.swing_estimator import SwingEstimator
        if agent not in (1, 2):
            raise ValueError(f"formation node agent {agent}: allowed 1 or 2")
        self.agent = agent
        self.core = FormationCore(controller if agent == 1 else "baseline", values, unmatched)
        if swing_params is None:  # the nominal model the formation was given (VEH_MASS, CABLE_LEN, drags, ...)
            from autopilot.formation.swing_estimator import NOMINAL_KEYS
            swing_params = {k: v for k, v in (values or {}).items() if k in NOMINAL_KEYS}
        self.swing = SwingEstimator(swing_params)
        self.zeta = 0.0
        self.zeta_dot = 0.0
        self.swing_valid = False
        self._zeros = np.zeros(3)
        self._trim_mass = float(self.core.gains.m_l)
        self.swing_dropped = 0  # formation steps flown without the swing feedback (a domain error)
        self.swing_error = ""  # the last such error's message
        self.chain = FallbackChain(agent)  # the fallback level this node flies (fallback.py)
        self.transitions: list = []  # fallback.Transition of each change of level (the caller takes them)
        self._l1_run = controller == "l1"  # the run's controller (node 2: it expects node 1's L1 share)
        self._pack()

    def _pack(self) -> None:
        """Build the block and layout; swing, core and channels move their arrays into it."""
        c = self.core
        chans = c.channels if self.agent == 1 else None
        sizes = [ch.packed_size() for ch in chans] if chans is not None else []
        blk = np.zeros(B_CH + sum(a + b for a, b in sizes))
        lay = np.zeros(11, dtype=np.int64)
        self.swing.bind(blk[B_ST:B_PRM], blk[B_PRM:B_OUT], blk[B_OUT:B_FP])
        c.bind(blk[B_FP:B_SLOTS])
        blk[B_SLOTS:B_SLOTS + 3] = c.slots[0]
        blk[B_SLOTS + 3:B_SLOTS + 6] = c.slots[1]
        blk[B_M], blk[B_G] = c.gains.m, c.gains.g
        o = B_CH
        if chans is not None:
            lay[L_HAS_L1] = 1
            for ch, (n_st, n_mat), k in zip(chans, sizes, (L_FS_ST, L_LV_ST)):
                ch.bind(blk[o:o + n_st], blk[o + n_st:o + n_st + n_mat])
                lay[k], lay[k + 1] = o, o + n_st
                lay[k + 2], lay[k + 3], lay[k + 4] = ch.dims
                o += n_st + n_mat
        self._blk, self._lay = blk, lay
        self._lay_off = lay.copy()  # the same block with L1 off (fallback level 2 and the baseline probe)
        self._lay_off[L_HAS_L1] = 0

    @property
    def trim_payload_mass(self) -> float:
        """kg, the payload mass the trim forces of Eq. (22) are computed for (LOAD_MASS at start)."""
        return self._trim_mass

    def set_payload_mass(self, mass_kg: float) -> None:
        """Recompute the trim forces u_bar_1, u_bar_2 of Eq. (22) for payload mass ``mass_kg`` [kg]
        (FORM_MASS_FF: the mission's MAV_CMD_USER_1 item fired); gains, slots and the L1 model keep
        the nominal values."""
        m = float(mass_kg)
        if not (m > 0.0 and math.isfinite(m)):
            raise ValueError(f"set_payload_mass: {mass_kg!r} kg; allowed a finite mass > 0")
        fg = self.core.gains
        u1, u2 = pm.trim_forces(fg.m, m, fg.L, fg.g, fg.gamma_bar)  # Eq. (22)
        fp = self.core.fp  # a view of the block (_pack)
        fp[FP_UBAR:FP_UBAR + 3] = u1
        fp[FP_UBAR + 3:FP_UBAR + 6] = u2
        self._trim_mass = m

    def drop_swing(self, code: int) -> str:
        """Book a step flown without the swing feedback after the estimator's error ``code``:
        counted, its message kept, zeta = zeta_dot = 0 and not valid. Returns the message."""
        self.swing_dropped += 1
        if code:
            self.swing_error = error_text(code, self.swing.prm)
        self.zeta, self.zeta_dot, self.swing_valid = 0.0, 0.0, False
        return self.swing_error

    def _started(self) -> tuple[int, int]:
        """The L1 channels' ``started`` flags as the kernels take them (0, 0 without L1)."""
        if not self._lay[L_HAS_L1]:
            return 0, 0
        fs, lv = self.core.channels
        return int(fs.started), int(lv.started)

    @property
    def has_l1(self) -> bool:
        """This node runs the L1 layer (node 1 with controller "l1")."""
        return bool(self._lay[L_HAS_L1])

    @property
    def level(self) -> int:
        """The fallback level this node flies (``fallback.py``: 0 nominal .. 3 hover)."""
        return self.chain.level

    def setpoint_mode(self, share_missing: bool = False) -> int:
        """Setpoint.mode of this step (``fallback.setpoint_mode``); node 2 with ``share_missing``
        flies the baseline alone (level 2) for that step."""
        mode = setpoint_mode(self.chain.level, self._l1_run)
        if share_missing and self._l1_run and mode & 3 == MODE_L1:
            mode = (mode & ~3) | MODE_BASELINE  # the baseline alone, the swing feedback as the level says
        return mode

    def _result(self) -> np.ndarray:
        return self._blk[B_RES:B_RES + 9]

    def _swing_update(self, t: float, x1, x2) -> int:
        """The swing estimator alone on both Estimates' values (the kernel's first part): 0 or its
        error code (then nothing changed)."""
        blk = self._blk
        return swing_step(blk[B_ST:B_PRM], blk[B_PRM:B_OUT], t, x1[E_POS:E_POS + 3], x1[E_VEL:E_VEL + 3],
                          x1[E_QUAT:E_QUAT + 4], x1[E_ACCEL:E_ACCEL + 3], x1[E_THRUST], x2[E_POS:E_POS + 3],
                          x2[E_VEL:E_VEL + 3], x2[E_QUAT:E_QUAT + 4], x2[E_ACCEL:E_ACCEL + 3], x2[E_THRUST],
                          blk[B_OUT:B_FP])

    def _take_swing(self, estimated: bool) -> None:
        """After a step at level 0: the swing used is the estimator's (estimated), else the oracle's
        (kept by the caller; not stored, as before)."""
        if estimated:
            self.zeta, self.zeta_dot, self.swing_valid = self.swing.result()

    def _mark_l1(self) -> None:
        if self._lay[L_HAS_L1]:
            for ch in self.core.channels:
                ch.mark_started()

    def _runner(self, t, x1, x2, r_ref, v_ref, jump, l1_share):
        """run(lay, zeta, zeta_dot): this node's kernel on this step's inputs without the estimator."""
        agent, blk = self.agent, self._blk

        def run(lay, zeta, zeta_dot):
            fs, lv = self._started()
            node_kernel(agent, 0, t, x1, x2, r_ref, v_ref, jump, l1_share, zeta, zeta_dot, blk, lay, fs, lv)
        return run

    def _degraded(self, t: float, run, x1, x2, swing, code: int, tried: bool) -> None:
        """This node's step when the kernel's one call did not do (an estimator error, a non-finite
        output) or the node already flies a fallback level: the fallback chain (``fallback.py``).

        run(lay, zeta, zeta_dot): this node's kernel without the estimator (``_runner``).
        ``code``: the estimator's error of the first call (0: none, or no first call); ``tried``:
        the first call ran to its end (the estimator and the L1 channels took this step's sample)
        and an output was not finite."""
        reason = ""
        if swing is not None or tried:
            swing_ok = True
        else:
            if code == 0:
                code = self._swing_update(t, x1, x2)
            swing_ok = code == 0
            if not swing_ok:
                reason = error_text(code, self.swing.prm)
        if swing is not None:
            z, zd = float(swing[0]), float(swing[1])
        elif swing_ok:
            z, zd = self.swing.result()[:2]
        else:
            z, zd = 0.0, 0.0
        needed = LEVEL_NOMINAL if swing_ok else LEVEL_NO_SWING
        res = self._result()
        has_l1 = bool(self._lay[L_HAS_L1])
        if tried and has_l1:  # L1 has taken a sample that gave a non-finite output: it cannot run again now
            needed, reason = LEVEL_BASELINE, "L1 output not finite"
        run(self._lay_off, 0.0, 0.0)  # the baseline alone, no swing (no state changes): can it fly at all?
        if not _finite(res[0:3]):
            needed, reason = LEVEL_HOVER, "formation setpoint not finite"
        self._note(self.chain.update(t, needed, reason))
        if self.chain.level <= LEVEL_NO_SWING:
            if self.chain.level == LEVEL_NO_SWING:
                z, zd = 0.0, 0.0
            run(self._lay, z, zd)
            if has_l1:
                if _finite(res[0:9]):
                    self._mark_l1()
                else:  # the L1 layer failed now: baseline alone
                    self._note(self.chain.update(t, LEVEL_BASELINE, "L1 output not finite"))
        level = self.chain.level
        if level >= LEVEL_BASELINE and has_l1:
            for ch in self.core.channels:  # at rest until L1 is taken again: it restarts at Eq. (35)
                ch.reset()
        if level == LEVEL_BASELINE:
            run(self._lay_off, 0.0, 0.0)
        elif level == LEVEL_HOVER:
            res[:] = 0.0  # no formation setpoint: the autopilot holds its position (MODE_HOVER)
        if level >= LEVEL_NO_SWING:
            self.drop_swing(0 if swing_ok else code)
        else:
            self._take_swing(swing is None)
        self.chain.flown()

    def _note(self, tr) -> None:
        if tr is not None:
            self.transitions.append(tr)

    def step(self, t: float, e1: Estimate, e2: Estimate, r_ref, v_ref, ref_jump=None, share=None, swing=None):
        """Forces for this node's agent at time t [s] from both agents' Estimates e1, e2.

        Returns (accel_setpoint (3,) m/s^2 PX4 kinematic, l1_force_own (3,) N,
        l1_force_agent2 (3,) N or None). ``share``: node 2's L1 force from node 1 (None: baseline
        only). ``swing``: (zeta, zeta_dot) to use instead of the estimate (oracle runs only).
        An error of the swing estimator, a non-finite L1 or formation output is a flight event:
        the node falls back (``fallback.py``: without the swing feedback, the baseline alone,
        hover), ``level`` and ``setpoint_mode()`` say what it flies, ``transitions`` lists every
        change; nothing raises. At level 3 the outputs are zeros (the autopilot holds).
        """
        agent = self.agent
        if agent == 1:
            l1_share = self._zeros  # not read
        else:
            l1_share = np.zeros(3) if share is None else _f64(share)
        t, x1, x2 = float(t), e1.values, e2.values
        r_ref, v_ref = _f64(r_ref), _f64(v_ref)
        jump = _NO_JUMP if ref_jump is None else _f64(ref_jump)
        blk, lay = self._blk, self._lay
        estimate, z, zd = (1, 0.0, 0.0) if swing is None else (0, float(swing[0]), float(swing[1]))
        code = 0
        if self.chain.level == LEVEL_NOMINAL:  # the one kernel call of a nominal step
            fs_started, lv_started = self._started()
            code = node_kernel(agent, estimate, t, x1, x2, r_ref, v_ref, jump, l1_share, z, zd, blk, lay,
                               fs_started, lv_started)
            if code == 0 and _finite(blk[B_RES:B_RES + 9]):
                self._take_swing(estimate == 1)
                self._mark_l1()
            else:
                self._degraded(t, self._runner(t, x1, x2, r_ref, v_ref, jump, l1_share), x1, x2, swing, code,
                               code == 0)
        else:
            self._degraded(t, self._runner(t, x1, x2, r_ref, v_ref, jump, l1_share), x1, x2, swing, 0, False)
        r = blk[B_RES:B_RES + 9].reshape(3, 3).copy()  # fresh arrays for the caller
        if agent == 2:
            return r[0], (l1_share if self.chain.level < LEVEL_HOVER else np.zeros(3)), None
        return r[0], r[1], r[2]


def _finite(x) -> bool:
    """Every value of x finite (a sum is NaN or inf as soon as one is)."""
    s = float(x.sum())
    return s - s == 0.0


def step_pair(node1: FormationNodeCore, node2: FormationNodeCore, t: float, e1: Estimate, e2: Estimate, r_ref,
              v_ref, ref_jump=None, swing=None) -> np.ndarray:
    """``node1.step(...)`` then ``node2.step(..., share=<node 1's share>)`` in one kernel call
    (:func:`pair_kernel`): the same numbers and state changes as the two calls (the in-process
    runner's formation step). Returns a fresh (4, 3) array: a_1 [m/s^2], l1_1 [N], share = l1_2
    [N], a_2 [m/s^2].
    """
    if node1.agent != 1 or node2.agent != 2:
        raise ValueError(f"step_pair: nodes of agents {node1.agent}, {node2.agent}; allowed 1 then 2")
    t, x1, x2 = float(t), e1.values, e2.values
    r_ref, v_ref = _f64(r_ref), _f64(v_ref)
    jump = _NO_JUMP if ref_jump is None else _f64(ref_jump)
    b1, l1, b2, l2 = node1._blk, node1._lay, node2._blk, node2._lay
    estimate, z, zd = (1, 0.0, 0.0) if swing is None else (0, float(swing[0]), float(swing[1]))
    c1 = c2 = -1  # -1: not called
    if node1.chain.level == LEVEL_NOMINAL and node2.chain.level == LEVEL_NOMINAL:  # one kernel call
        fs_started, lv_started = node1._started()
        code = pair_kernel(estimate, t, x1, x2, r_ref, v_ref, jump, z, zd, b1, l1, b2, l2, fs_started, lv_started)
        if code == 0 and _finite(b1[B_RES:B_RES + 12]):
            for node in (node1, node2):
                node._take_swing(estimate == 1)
            node1._mark_l1()
            return b1[B_RES:B_RES + 12].reshape(4, 3).copy()
        c1, c2 = code % 1000, (code // 1000 if code % 1000 == 0 else -1)
    # a fallback (fallback.py): node 1, then node 2 with node 1's share (none from level 2 on), as
    # the two processes do; what the pair call already did stands where it may
    node1_ok = c1 == 0 and _finite(b1[B_RES:B_RES + 9])
    if node1_ok:
        node1._take_swing(estimate == 1)
        node1._mark_l1()
    else:
        node1._degraded(t, node1._runner(t, x1, x2, r_ref, v_ref, jump, _NO_JUMP), x1, x2, swing, max(c1, 0),
                        c1 == 0)
    share = b1[B_RES + 6:B_RES + 9].copy() if node1.chain.level < LEVEL_BASELINE else np.zeros(3)
    if node1_ok and c2 == 0 and _finite(b2[B_RES:B_RES + 3]):
        node2._take_swing(estimate == 1)  # node 2's part of the pair call stands
    else:  # c2 == 0: node 2's estimator took this step's sample in the pair call
        node2._degraded(t, node2._runner(t, x1, x2, r_ref, v_ref, jump, share), x1, x2, swing, max(c2, 0),
                        c2 == 0)
    b1[B_RES + 6:B_RES + 9] = share if node2.chain.level < LEVEL_HOVER else 0.0  # what node 2 flew (its step's l1)
    b1[B_RES + 9:B_RES + 12] = b2[B_RES:B_RES + 3]
    return b1[B_RES:B_RES + 12].reshape(4, 3).copy()
