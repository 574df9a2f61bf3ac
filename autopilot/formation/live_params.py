"""Formation and L1 parameters acting in flight (issue 13): checked by the autopilot that takes
the PARAM_SET, carried on Zenoh (``messages.ParamUpdate``), applied by both formation nodes from
the same formation step.

The flow, deterministic for a given schedule of PARAM_SETs:
1. Autopilot i receives a PARAM_SET of a name in ``nominal.LIVE_FORMATION``. It checks the new set
   with :func:`check` (both nodes' cores built from it: the baseline closed loop of Eq. (31)
   Hurwitz, the L1 preconditions of ``l1_adaptive.L1Channel``); a set the formation cannot fly is
   refused with the reason (PARAM_VALUE with the old value, STATUSTEXT) and nothing changes.
2. Accepted, it publishes a ParamUpdate on its own key ``param_update/<i>`` stamped with the
   first formation step whose Estimate it has not published yet (``param_link.VehicleParamLink``, :class:`Outbox`). Both
   nodes wait for that step's Estimates, which autopilot i publishes after the update on the
   same Zenoh session, so the update is there when they compute the step.
3. Each node calls ``param_link.NodeParamLink.apply_due`` once per formation step, before its step: updates
   stamped at or before the step are applied in (stamp, agent, seq) order (:func:`retune`:
   new baseline gains, new L1 matrices, the L1 predictor's and filters' state kept). The other
   autopilot takes the value into its own parameter store (``param_link.VehicleParamLink.peer_changes``), so
   both vehicles serve the same value.
This module is the pure part (no Zenoh, no clock); ``autopilot/links/param_link.py`` carries the
messages and calls it.
"""
from __future__ import annotations

import numpy as np

from autopilot.formation.baseline import FP_UBAR
from autopilot.formation.core import FormationNodeCore
from autopilot.nominal import LIVE_FORMATION, PARAMS as NOMINAL
from autopilot.protocols.messages import PARAM_SLOTS, ParamUpdate

if len(LIVE_FORMATION) > PARAM_SLOTS:
    raise ValueError(f"nominal.LIVE_FORMATION has {len(LIVE_FORMATION)} names; ParamUpdate carries {PARAM_SLOTS}")
SLOT = {name: j for j, name in enumerate(LIVE_FORMATION)}
GAINS = frozenset(LIVE_FORMATION) - {"FORM_MASS_FF"}  # the ones that rebuild the cores


def formation_values(values: dict, separation) -> dict:
    """The formation's parameter values from a vehicle's store (``ParamServer.values``): the
    nominal.py names, with the run's separation gamma_bar (N, E) [m] as the nodes take it."""
    out = {k: float(v) for k, v in values.items() if k in NOMINAL}
    for name, sep in (("FORM_GAMMA_X", separation[0]), ("FORM_GAMMA_Y", separation[1])):
        given = out.get(name, NOMINAL[name].default)
        if given != NOMINAL[name].default and given != float(sep):
            raise ValueError(f"{name} = {given:g} m: the separation is the scenario's separation_ned_m "
                             f"({float(separation[0]):g}, {float(separation[1]):g}) m; set it there")
        out[name] = float(sep)
    return out


def check(values: dict, controller: str = "l1", unmatched: str = "dynamic") -> None:
    """ValueError naming the reason if a formation node could not fly ``values`` (nominal.py names).
    Both nodes' cores are built ("l1" and "dynamic": the superset of the preconditions)."""
    for agent in (1, 2):
        FormationNodeCore(agent, controller, values, unmatched)


def retune(node, values: dict, controller: str, unmatched: str) -> None:
    """Give formation node core ``node`` (``core.FormationNodeCore``) the gains of ``values``:
    the baseline gains of Eqs. (27)-(28) (the trim forces in use are kept: FORM_MASS_FF), the
    linear model and closed loop, the L1 channels' matrices (their state kept). ValueError (and
    nothing changed) if the set cannot be flown."""
    fresh = FormationNodeCore(node.agent, controller, values, unmatched)  # raises before any change
    core, new = node.core, fresh.core
    trim = core.fp[FP_UBAR:FP_UBAR + 6].copy()
    core.fp[:] = new.fp  # a view of the node's block: the kernel reads it from this step on
    core.fp[FP_UBAR:FP_UBAR + 6] = trim
    core.gains, core.model, core.closed_loop = new.gains, new.model, new.closed_loop
    if core.channels is not None and new.channels is not None:
        for ch, ch_new in zip(core.channels, new.channels):
            ch.take_matrices(ch_new)


class LiveFormation:
    """A formation node's live values: the updates of both autopilots applied at their stamp.

    ``values``: the values the node's core was built from; ``controller``, ``unmatched``: the
    node's. :meth:`offer` takes decoded updates as they come, :meth:`apply_due` applies them."""

    def __init__(self, values: dict, controller: str, unmatched: str):
        self.values = dict(values)
        self.controller, self.unmatched = controller, unmatched
        self.pending: list[ParamUpdate] = []
        self.applied = 0  # values changed so far

    @property
    def mass_ff(self) -> bool:
        """FORM_MASS_FF as it stands at this step."""
        return self.values["FORM_MASS_FF"] > 0.5

    def offer(self, update: ParamUpdate) -> None:
        self.pending.append(update)

    def apply_due(self, node, stamp: int) -> list[str]:
        """Before the formation step stamped ``stamp`` [us] of ``node`` (``core.FormationNodeCore``):
        apply every update stamped at or before it, in (stamp, agent, seq) order. Returns the log
        lines (one per value changed; a late update, stamped before ``stamp``, says how late)."""
        if not self.pending:
            return []
        due = sorted((u for u in self.pending if u.time_usec <= stamp), key=lambda u: (u.time_usec, u.agent, u.seq))
        if not due:
            return []
        self.pending[:] = [u for u in self.pending if u.time_usec > stamp]
        before = dict(self.values)
        lines = []
        for u in due:
            for name, v in u.items(LIVE_FORMATION):
                if self.values.get(name) != v:
                    self.values[name] = v
                    late = f", {(stamp - u.time_usec) * 1e-6:.2f} s late" if u.time_usec < stamp else ""
                    lines.append(f"{name} = {v:g} from autopilot {u.agent} applied at t = {stamp * 1e-6:.2f} s{late}")
        if not lines:
            return []
        try:
            if any(before.get(n) != self.values[n] for n in GAINS):
                retune(node, self.values, self.controller, self.unmatched)
        except ValueError as e:  # the autopilot checked the same set: a bug, said loudly
            self.values = before
            return [f"t = {stamp * 1e-6:.2f} s: parameter update NOT applied ({e}); the old values stay"]
        if before["FORM_MASS_FF"] > 0.5 and not self.mass_ff and node.trim_payload_mass != node.core.gains.m_l:
            node.set_payload_mass(node.core.gains.m_l)  # FORM_MASS_FF off: the trim of LOAD_MASS again
        self.applied += len(lines)
        return lines


class Outbox:
    """An autopilot's updates: one ParamUpdate per stamp holding every value set for it."""

    def __init__(self, agent: int):
        self.agent = agent
        self.last: ParamUpdate | None = None
        self._seq = 0

    def add(self, name: str, value: float, stamp: int) -> ParamUpdate:
        """``name`` = ``value`` from the formation step stamped ``stamp`` [us] on: the message to put."""
        if self.last is None or self.last.time_usec != stamp:
            self._seq += 1
            self.last = ParamUpdate(self.agent, stamp, 0, np.zeros(PARAM_SLOTS), self._seq)
        j = SLOT[name]
        self.last.mask |= 1 << j
        self.last.values[j] = float(value)
        return self.last
