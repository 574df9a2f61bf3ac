"""The formation node as a component (ARCHITECTURE.md: a formation node runs as its own process
or composed into its vehicle's autopilot process, as ROS 2 composes nodes into one container).

:class:`FormationComponent` is the one formation step of a node, used by both ways of running it:

- **separate** (``python -m autopilot.processes.formation_node``): the node's own process and
  Zenoh session; its main calls :meth:`FormationComponent.step` in a loop, each call blocking
  until the inputs of the next stamp are there (``formation_node.py``);
- **composed** (``autopilot_node --formation-node "ARGS"``): inside the vehicle's autopilot
  process, on the autopilot's Zenoh session. The messages are the same Estimate, Reference,
  Setpoint and L1Share, encoded and decoded as in the separate node; those of the node's own
  vehicle are handed over in memory (:class:`LocalChannel`: the bytes the autopilot would have
  published, decoded by the same inbox), those of the other vehicle (its Estimate, Agent 1's
  Reference, the L1 share and node 1's Setpoint) still cross Zenoh. The autopilot drives the
  component: :meth:`poll` after each HIL reply runs the step as soon as its inputs are in
  (between HIL steps, while the simulator integrates), and the autopilot's wait for the
  setpoint stamped t_k - FORM_SP_DELAY T runs it at the latest then (:class:`LocalChannel`).
  The numbers depend only on the messages: when the step runs changes no bit.

Per formation step (stamp t_k = 10 ms multiples, lockstep), :meth:`step`:
  node 1: waits for both agents' Estimate and the Reference stamped t_k, runs
          ``FormationNodeCore`` (baseline for Agent 1, L1 for both), publishes Agent 2's
          L1Share and then Agent 1's Setpoint;
  node 2: waits for both Estimates, the Reference and the L1Share stamped t_k, publishes
          Agent 2's Setpoint.
The inputs of a step are taken in one place, :meth:`_inputs` (a hook for what a step takes
besides the messages goes there). The fault behaviour (fallback chain, share cut, node 1 silent,
forged estimates) is the node's docstring's (``formation_node.py``).
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from autopilot.formation.core import FormationNodeCore
from autopilot.formation.fallback import LEVEL_BASELINE
from autopilot.links.param_link import NodeParamLink
from autopilot.links.zenoh_link import SPIN_S, Inbox
from autopilot.processes.record_stream import RecordStream
from autopilot.protocols.messages import E_POS, MODE_HOVER, Estimate, L1Share, Reference, Setpoint
from contract.step_trace import StepTrace
from contract.timing import DECIMATION, PERIOD_USEC, STEP_USEC

RESEND_S = 0.1  # s (wall) without the next step's data: publish this node's last outputs again
NODE_SPIN_S = 0.0  # s, default polling of a wait: data comes ~5 inner steps after the last outputs (block)


def warm_up(agent: int, controller: str, values: dict, unmatched: str) -> None:
    """One step of a scratch FormationNodeCore at the nominal hover (the node's own core is not
    touched): compiles or loads the numba cores before the lockstep, so the first formation
    step costs what every step costs instead of up to a second of compilation."""
    scratch = FormationNodeCore(agent, controller, values, unmatched)
    g = np.array([values["FORM_GAMMA_X"], values["FORM_GAMMA_Y"], 0.0])
    ref = np.array([0.0, 0.0, -20.0])
    s1, s2 = (Estimate(i, 0, ref + sign * 0.5 * g, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]),
                       np.array([0.0, 0.0, -9.80665]), 0.0) for i, sign in ((1, 1.0), (2, -1.0)))
    scratch.step(0.0, s1, s2, ref, np.zeros(3), None, share=np.zeros(3) if agent == 2 else None)
    scratch.step(0.01, s1, s2, ref, np.zeros(3), None, share=np.zeros(3) if agent == 2 else None)


def wait_or_resend(box, stamp: int, timeout_s: float, resend, spin_s: float = SPIN_S):
    """``box.wait(stamp, timeout_s)`` in slices of RESEND_S, calling ``resend()`` between them.

    Lockstep makes a lost sample a stall: nobody moves on until it is there. The node's outputs
    of the previous step are published again while it waits (same stamp, same bytes: a receiver
    keeps one message per stamp, so a duplicate changes nothing), which heals a sample lost to
    Zenoh at start-up (seen: a step-0 Estimate reaching the recorder but not the nodes)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        msg = box.wait(stamp, max(0.0, min(RESEND_S, left)), spin_s)
        if msg is not None or left <= RESEND_S:
            return msg
        resend()


def wait_share(share_box: Inbox, setpoint_1_box: Inbox, stamp: int, timeout_s: float, spin_s: float = SPIN_S):
    """Node 2: (the L1Share stamped ``stamp`` or None, heard). The share is None when it is
    missing: node 1's Setpoint of the same stamp came without it (both boxes share one channel
    and the share precedes the setpoint on node 1's session, so the share would be there), or
    neither came within ``timeout_s`` s of wall time (heard False: node 1 is silent). The normal
    path returns as the share arrives."""
    share_box.channel.wait_until(lambda: share_box.has(stamp) or setpoint_1_box.has(stamp), timeout_s, spin_s)
    sp1 = setpoint_1_box.take(stamp)
    share = share_box.take(stamp)
    return share, share is not None or sp1 is not None


def forged(e: Estimate, offset_m) -> Estimate:
    """A copy of Estimate ``e`` with its position moved by ``offset_m`` (3,) [m] NED (the
    runner's ``forge`` does the same)."""
    values = e.values.copy()
    values[E_POS:E_POS + 3] += np.asarray(offset_m, float)
    return Estimate.from_values(e.agent, e.time_usec, values, e.seq)


class LocalChannel:
    """An in-memory channel for the inboxes of a composed component's own vehicle (the messages
    its autopilot hands over, ``Inbox.put`` with the same bytes it publishes): nothing to pump;
    a wait runs ``drive(ready, timeout_s)`` (the component's step, for the autopilot's setpoint
    inbox) or, without one, only looks (the autopilot put the message before the step asks)."""

    def __init__(self, drive=None):
        self.drive = drive

    def pump(self) -> bool:
        return False

    def wait_until(self, ready, timeout_s: float, spin_s: float = SPIN_S) -> bool:
        if ready():
            return True
        return self.drive(ready, timeout_s) if self.drive is not None else False


def local_inbox(name: str, decode, drive=None, ahead_usec: int | None = None, log_prefix: str = "") -> Inbox:
    """An :class:`Inbox` fed in memory (:class:`LocalChannel`)."""
    box = Inbox(name, decode, log_prefix=log_prefix, ahead_usec=ahead_usec)
    box.channel = LocalChannel(drive)
    return box


@dataclass
class ComponentOptions:
    """What a formation node is told at start (``formation_node.build_parser``'s options)."""
    agent: int
    controller: str
    values: dict  # the formation parameters (nominal.py names) with the separation
    unmatched: str = "dynamic"
    data_timeout_s: float = 10.0
    share_timeout_s: float = 0.2
    spin_s: float = NODE_SPIN_S
    drop_share_us: tuple | None = None  # (start, end) us: node 1 withholds the share (--drop-share-window)
    forge: tuple | None = None  # (T us, agent, dn, de, dd) (--forge-estimate)


@dataclass
class StepInputs:
    """Everything one formation step takes (:meth:`FormationComponent._inputs`)."""
    stamp: int  # us
    e1: Estimate
    e2: Estimate
    ref: Reference
    share: np.ndarray | None  # node 2: Agent 2's L1 share [N], None when missing (or not expected)


class FormationComponent:
    """One formation node's step and state, on a Zenoh link (see the module docstring).

    ``link``: the Zenoh session it publishes and subscribes on (its own process's, or its
    autopilot's when composed). ``local``: None for the separate node; for a composed one the
    topics handed over in memory, {("estimate", own agent), ("reference", None) (node 1)} ->
    an inbox from :func:`local_inbox` that the autopilot puts into, and ``own_setpoint``: the
    inbox the component puts its own vehicle's Setpoint into (it is then not published, but for
    node 1, whose Setpoint node 2 also takes over Zenoh)."""

    def __init__(self, o: ComponentOptions, link, tag: str, record: RecordStream | None = None,
                 local: dict | None = None, own_setpoint: Inbox | None = None):
        self.o = o
        self.link = link
        self.tag = tag
        self.record = record
        self.own_setpoint = own_setpoint
        self.expect_share = o.agent == 2 and o.controller == "l1"
        self.node = FormationNodeCore(o.agent, o.controller, o.values, o.unmatched)
        # parameters set in flight (live_params.py); made before the node's liveliness token
        self.live = NodeParamLink(link, o.values, o.controller, o.unmatched, tag)
        local = local or {}
        self.ref_box = local.get(("reference", None)) or link.inbox("reference", None, Reference.decode)
        self.share_box = self.sp1_box = None
        if self.expect_share:
            # one subscriber for the share, node 1's setpoint (their order) and the estimates: its key
            # expression matches them all, so separate estimate subscribers would take each sample twice
            self.share_box, self.sp1_box, *est = link.ordered_inboxes(
                [("l1_share", 2, L1Share.decode), ("setpoint", 1, Setpoint.decode),
                 ("estimate", 1, Estimate.decode), ("estimate", 2, Estimate.decode)])
            # composed: its own Estimate comes in memory (the subscriber's sample of it is not routed)
            est = [local.get(("estimate", i)) or est[i - 1] for i in (1, 2)]
            for b in est:
                if b.channel is not self.share_box.channel:
                    self.share_box.channel._route.pop(b.name, None)
        else:
            est = [local.get(("estimate", i)) or link.inbox("estimate", i, Estimate.decode) for i in (1, 2)]
        self.est = est
        self.trace = StepTrace.from_env(f"formation{o.agent}", DECIMATION)  # benchmarks/trace_sitl.py (off by default)
        self.stamp = 0  # us, the stamp of the next step
        self.seq = 0
        self.share_missing = False
        self.share_seen = False
        self.node1_silent = False  # node 1 sent nothing for a whole --share-timeout: do not wait for it each step
        self.share_cut = False
        self.bad_inputs = 0  # steps whose inputs the formation could not use (no setpoint sent)
        self.last_out: list = []  # (topic, agent, payload) published at the last step, for wait_or_resend
        self.resends = 0
        self._w1 = 0.0  # perf_counter when the estimates and reference were in (the step trace)

    def log(self, text: str) -> None:
        print(f"{self.tag} {text}", file=sys.stderr, flush=True)

    # ------------------------------------------------------------ outputs
    def _publish(self, topic: str, agent: int, payload: bytes) -> None:
        if self.own_setpoint is not None and topic == "setpoint" and agent == self.o.agent:
            self.own_setpoint.put(payload)  # in memory to its own autopilot
            if agent != 1:
                return  # node 1's Setpoint also goes to node 2 (the share's order: wait_share)
        self.link.publish(topic, agent, payload)

    def resend(self) -> None:
        for topic, agent, payload in self.last_out:
            self._publish(topic, agent, payload)
        self.resends += 1
        if self.last_out and self.resends <= 3:
            self.log(f"waiting for t = {self.stamp / 1e6:.2f} s: last outputs published again")

    # ------------------------------------------------------------ the step
    def ready(self) -> bool:
        """Whether every input of the next step has come (nothing waits): the composed node's
        ``poll`` runs the step then. Node 2 is ready when the share or node 1's Setpoint of
        the stamp came, or once node 1 is silent."""
        s = self.stamp
        for box in (*self.est, self.ref_box):
            box.channel.pump()
            if not box.has(s):
                return False
        if self.share_box is None or self.node1_silent:
            return True
        self.share_box.channel.pump()
        return self.share_box.has(s) or self.sp1_box.has(s)

    def poll(self) -> bool:
        """Run the next step if its inputs are all there (never waits); whether it ran."""
        if not self.ready():
            return False
        self.step()
        return True

    def _inputs(self, max_wait_s: float | None) -> StepInputs | None:
        """The one place a step takes its inputs: the Estimates, the Reference and (node 2) the
        share stamped ``self.stamp``, waited for (``data_timeout_s``, at most ``max_wait_s``),
        the fault injection applied. None when they did not come (logged; the step is retried
        on the newest stamp seen)."""
        o, stamp = self.o, self.stamp
        timeout = o.data_timeout_s if max_wait_s is None else min(o.data_timeout_s, max_wait_s)
        e1 = wait_or_resend(self.est[0], stamp, timeout, self.resend, o.spin_s)
        e2 = wait_or_resend(self.est[1], stamp, timeout, self.resend, o.spin_s) if e1 is not None else None
        ref = wait_or_resend(self.ref_box, stamp, timeout, self.resend, o.spin_s) if e2 is not None else None
        if ref is None:
            return None
        self._w1 = time.perf_counter()
        t = stamp * 1e-6
        if o.forge is not None and stamp == o.forge[0]:  # --forge-estimate: one forged sample
            if o.forge[1] == 1:
                e1 = forged(e1, o.forge[2:])
            else:
                e2 = forged(e2, o.forge[2:])
            self.log(f"t = {t:.2f} s: forged estimate of agent {o.forge[1]:.0f} (--forge-estimate)")
        share = None
        if self.share_box is not None:
            # until node 1 has answered once, wait as long as for the estimates (start-up)
            wait_s = 0.0 if self.node1_silent else o.share_timeout_s if self.share_seen else o.data_timeout_s
            msg, heard = wait_share(self.share_box, self.sp1_box, stamp, wait_s, o.spin_s)
            self.share_seen = True
            if heard == self.node1_silent:
                self.log("formation node 1 " + ("heard again" if heard else f"silent for {wait_s:g} s")
                         + f" at t = {t:.2f} s")
            self.node1_silent = not heard
            if msg is None:
                if not self.share_missing:
                    self.log(f"L1 share missing at t = {t:.2f} s: flying the baseline alone")
                self.share_missing = True
            else:
                share = msg.force
                if self.share_missing:
                    self.log(f"L1 share back at t = {t:.2f} s")
                self.share_missing = False
        return StepInputs(stamp, e1, e2, ref, share)

    def step(self, max_wait_s: float | None = None) -> bool:
        """One formation step for ``self.stamp`` (the loop body of the separate node): inputs,
        the core (a domain error is a fallback, anything else a hover setpoint), the outputs
        (the share first, then the setpoint), the log. False when the inputs did not come
        within the wait (the next call tries the newest stamp seen)."""
        w0 = time.perf_counter()
        inp = self._inputs(max_wait_s)
        o, node, stamp = self.o, self.node, self.stamp
        if inp is None:
            if max_wait_s is not None:
                # composed: a slice of the autopilot's wait, which says what is missing. No
                # resynchronising here: the other vehicle's resend brings this stamp's message
                # together with the next stamp's, and jumping to the newest would skip the
                # stamp the autopilot waits for (measured: a run off slung run's numbers)
                return False
            self.log(f"no estimates/reference for t = {stamp / 1e6:.2f} s within {o.data_timeout_s:g} s; "
                     "waiting (the autopilots hover on their own)")
            newest = max(self.est[0].latest_stamp, self.est[1].latest_stamp, self.ref_box.latest_stamp)
            if newest > stamp:  # resynchronise on the newest stamp seen
                self.stamp = newest
            return False
        w1, w2 = self._w1, time.perf_counter()
        t = stamp * 1e-6
        ref, share = inp.ref, inp.share
        self.live.apply_due(node, stamp)  # formation / L1 parameters set in flight, from their stamp
        if self.live.mass_ff and ref.payload_mass_kg > 0.0 and ref.payload_mass_kg != node.trim_payload_mass:
            node.set_payload_mass(ref.payload_mass_kg)  # FORM_MASS_FF: the mission's USER_1 fired
            self.log(f"trim forces for a {ref.payload_mass_kg:.1f} kg payload from t = {t:.2f} s (FORM_MASS_FF)")
        # a domain error is a flight event: the core falls back (fallback.py) and never raises
        # on data; anything else it raises still becomes a hover setpoint, not a dead node
        try:
            accel, l1_own, l1_other = node.step(t, inp.e1, inp.e2, ref.position, ref.velocity,
                                                ref.jump if np.any(ref.jump) else None, share=share)
            mode = node.setpoint_mode(share_missing=self.expect_share and share is None)
        except Exception as e:  # noqa: BLE001 (a flight, not a traceback)
            self.bad_inputs += 1
            if self.bad_inputs <= 3 or self.bad_inputs % 1000 == 0:
                self.log(f"t = {t:.2f} s: formation step failed ({type(e).__name__}: {e}): hover setpoint; "
                         f"{self.bad_inputs} such steps")
            accel, l1_own, l1_other, mode = np.zeros(3), np.zeros(3), None, MODE_HOVER
        for tr in node.transitions:  # each fallback and recovery: one log line (the autopilot tells the GCS)
            self.log(f"t = {t:.2f} s: {tr.text()}")
        node.transitions.clear()
        out = self.last_out
        out.clear()
        if o.agent == 1 and l1_other is not None and node.level < LEVEL_BASELINE:
            drop = o.drop_share_us
            cut = drop is not None and drop[0] <= stamp < drop[1]
            if cut and not self.share_cut:
                self.log(f"L1 share withheld from t = {t:.2f} s (--drop-share-window)")
            elif self.share_cut and not cut:
                self.log(f"L1 share sent again from t = {t:.2f} s")
            self.share_cut = cut
            if not cut:
                out.append(("l1_share", 2, L1Share(stamp, l1_other, self.seq).encode()))
        m = node.core.gains.m
        out.append(("setpoint", o.agent, Setpoint(o.agent, stamp, accel, 0.0, l1_own / m,
                                                  np.array([node.zeta, node.zeta_dot]), mode, self.seq).encode()))
        for topic, agent, payload in out:  # the share first, then the setpoint (wait_share relies on it)
            self._publish(topic, agent, payload)
        if self.trace:  # waiting, estimates and reference in, share in (node 2), published
            self.trace.add(stamp // STEP_USEC, w0, w1, w2, time.perf_counter())
        if self.record is not None:  # what this step used and sent (node 1 also the estimates and reference)
            if o.agent == 1:
                self.record += (inp.e1.encode(), inp.e2.encode(), ref.encode())
            self.record.append(out[-1][2])
        self.seq += 1
        self.stamp += PERIOD_USEC
        return True

    def run_until(self, ready, timeout_s: float) -> bool:
        """Composed: steps until ``ready()`` (the autopilot's setpoint is in) or ``timeout_s`` of
        wall time; whether it is ready. A LocalChannel's ``drive``."""
        deadline = time.monotonic() + timeout_s
        while not ready():
            if self.poll():  # inputs in: no wait
                continue
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            if not self.step(max_wait_s=left):
                self.resend()  # the last outputs again: a lost sample must not stall the other vehicle
        return True

    def finish(self, last_stamp: int, timeout_s: float) -> None:
        """Composed, at the end: the steps up to ``last_stamp`` whose inputs come within
        ``timeout_s`` of wall time (a missing one ends it)."""
        deadline = time.monotonic() + timeout_s
        while self.stamp <= last_stamp:
            if not self.poll():
                left = deadline - time.monotonic()
                if left <= 0.0 or not self.step(max_wait_s=left):
                    return
