"""Formation node process: ``python -m autopilot.processes.formation_node --agent 1|2 ...``.

Per formation step (stamp t_k = 10 ms multiples, lockstep):
  node 1: waits for both agents' Estimate and the Reference stamped t_k, runs
          ``FormationNodeCore`` (baseline for Agent 1, L1 for both), publishes Agent 1's
          Setpoint and Agent 2's L1Share;
  node 2: waits for both Estimates, the Reference and the L1Share stamped t_k, publishes
          Agent 2's Setpoint.
A domain error of the formation cores is a flight event (``autopilot/formation/fallback.py``):
the node falls back (without the swing feedback, the baseline alone, hover) with one log line
per transition and says its level in Setpoint.mode (the autopilot tells the ground station);
node 1 sends no L1 share from the baseline level on. Missing data is handled as flight
software must: node 2 flies the baseline alone (Setpoint mode BASELINE) for a step whose L1
share is missing, and takes the share again when it returns; after a whole ``--share-timeout``
without anything from node 1 (node 1 dead or stopped) it stops waiting for it each step.
The share is missing when node 1's Setpoint of the same stamp arrives without it (node 1
publishes the share before its setpoint on one Zenoh session, and node 2 takes both through one
subscriber, so they arrive in that order: the decision needs no wall-clock wait and is
deterministic), or when neither arrives within
``--share-timeout`` s (node 1 silent; ``--data-timeout`` for the first step, start-up). With
``--controller baseline`` node 2 expects no share. Without estimates or reference the node
publishes nothing and the autopilot holds position on its own (see ``autopilot/processes/autopilot_node.py``).
Each fallback and each recovery is one log line. The setpoint of stamp t_k is applied by the
autopilots from t_k + FORM_SP_DELAY x 10 ms (``autopilot/processes/autopilot_node.py``), so the node has the next
period's inner-loop steps to compute it. ``--log FILE`` writes, as the run goes, the messages every
step used and sent (``autopilot/protocols/message_log.py``; the SITL launcher builds its time series
from them).

Fault injection for tests (deterministic, simulation time): ``--drop-share-window START END``
makes node 1 withhold the L1 share for the stamps START <= t < END [s] (a cut of Agent 1's L1
messages to Agent 2; node 1 logs the start and the end of the cut). ``--forge-estimate T AGENT
DN DE DD``: the step stamped T [s] uses AGENT's Estimate moved by (DN, DE, DD) m NED, as one
forged sample would be (give it to both nodes; ``runner.run(forge=...)`` flies the same).
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.formation.core import FormationNodeCore
from autopilot.nominal import PARAMS as NOMINAL
from autopilot.protocols.param_server import ParamServer
from autopilot.params import parse_assignments
from autopilot.processes.record_stream import RecordStream
from contract.output_budget import limit_from_env
from autopilot.formation.fallback import LEVEL_BASELINE
from autopilot.protocols.messages import E_POS, MODE_HOVER, Estimate, L1Share, Reference, Setpoint
from contract.exit_codes import EXIT_OK, exit_now
from contract.ports import ZENOH_PORT_BASE
from contract.step_trace import StepTrace
from contract.timing import DECIMATION, PERIOD_USEC, STEP_USEC
from autopilot.links.zenoh_link import (ROLE_FORMATION_1, ROLE_FORMATION_2, SPIN_S, Inbox, ZenohLink, declare_alive,
                                  wait_alive)

RESEND_S = 0.1  # s (wall) without the next step's data: publish this node's last outputs again
NODE_SPIN_S = 0.0  # s, default polling of a wait: data comes ~5 inner steps after the last outputs (block)


class Stopped(Exception):
    """SIGTERM / SIGINT: leave the loop at once."""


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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agent", type=int, choices=(1, 2), required=True)
    ap.add_argument("--controller", choices=("baseline", "l1"), default="l1")
    ap.add_argument("--separation", type=float, nargs=3, default=(0.0, 10.0, 0.0), metavar=("N", "E", "D"),
                    help="formation separation gamma_bar = r_1 - r_2 [m, NED]")
    ap.add_argument("--namespace", default="default", help="Zenoh key namespace of this run")
    ap.add_argument("--zenoh-base-port", type=int, default=ZENOH_PORT_BASE)
    ap.add_argument("--zenoh-router", default=None, help="optional router endpoint (client mode)")
    ap.add_argument("--data-timeout", type=float, default=10.0,
                    help="s of wall time to wait for estimates/reference before saying so")
    ap.add_argument("--share-timeout", type=float, default=0.2,
                    help="s of wall time node 2 waits for the L1 share before flying the baseline")
    ap.add_argument("--spin-us", type=float, default=NODE_SPIN_S * 1e6,
                    help="us a wait for Zenoh data polls (yielding the CPU) before it naps "
                         f"(default {NODE_SPIN_S * 1e6:g}; 0: nap at once)")
    ap.add_argument("--unmatched", choices=("dynamic", "static", "off"), default="dynamic")
    ap.add_argument("--log", type=Path, default=None,
                    help="write the messages of every step, as the run goes, to this file (formation_log.py format): "
                         "the setpoint sent, and on node 1 the estimates and reference it used")
    ap.add_argument("--param", action="append", metavar="NAME=VALUE",
                    help="formation parameter (nominal.py: gains, FORM_MASS_FF, ...; repeatable); "
                         "names this node does not use are accepted and ignored (the vehicles' own)")
    ap.add_argument("--drop-share-window", type=float, nargs=2, default=None, metavar=("START", "END"),
                    help="node 1 only, fault injection: withhold the L1 share for START <= t < END [s sim time]")
    ap.add_argument("--forge-estimate", type=float, nargs=5, default=None, metavar=("T", "AGENT", "DN", "DE", "DD"),
                    help="fault injection: the step stamped T [s sim time] uses AGENT's estimate moved by "
                         "(DN, DE, DD) m NED (one forged sample)")
    return ap


def forged(e: Estimate, offset_m) -> Estimate:
    """A copy of Estimate ``e`` with its position moved by ``offset_m`` (3,) [m] NED (the
    runner's ``forge`` does the same)."""
    values = e.values.copy()
    values[E_POS:E_POS + 3] += np.asarray(offset_m, float)
    return Estimate.from_values(e.agent, e.time_usec, values, e.seq)


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    if a.drop_share_window is not None:
        lo, hi = a.drop_share_window
        if a.agent != 1 or not 0.0 <= lo < hi:
            ap.error(f"--drop-share-window {lo:g} {hi:g}: node 1 only, with 0 <= START < END [s]")
    drop_us = None if a.drop_share_window is None else tuple(round(x * 1e6) for x in a.drop_share_window)
    if a.forge_estimate is not None and (a.forge_estimate[1] not in (1.0, 2.0) or a.forge_estimate[0] < 0.0):
        ap.error(f"--forge-estimate: T >= 0 s and AGENT 1 or 2; got {a.forge_estimate[:2]}")
    forge_us = None if a.forge_estimate is None else round(a.forge_estimate[0] * 1e6)
    if not 0.0 <= a.spin_us <= 1e5:
        ap.error(f"--spin-us {a.spin_us:g}: allowed 0 .. 100000 us")
    spin_s = a.spin_us * 1e-6
    expect_share = a.agent == 2 and a.controller == "l1"
    tag = f"[formation {a.agent}]"
    try:
        given = ParamServer(values=parse_assignments(a.param)).values  # checks names and ranges
    except (KeyError, ValueError) as e:
        ap.error(str(e))
    values = {k: v for k, v in given.items() if k in NOMINAL}
    values.update({"FORM_GAMMA_X": a.separation[0], "FORM_GAMMA_Y": a.separation[1]})
    mass_ff = values["FORM_MASS_FF"] > 0.5
    node = FormationNodeCore(a.agent, a.controller, values, a.unmatched)
    warm_up(a.agent, a.controller, values, a.unmatched)
    link = ZenohLink(a.namespace, ROLE_FORMATION_1 if a.agent == 1 else ROLE_FORMATION_2,
                     a.zenoh_base_port, a.zenoh_router, log_prefix=tag)
    ref_box = link.inbox("reference", None, Reference.decode)
    share_box = sp1_box = None
    if expect_share:
        # one subscriber for the share, node 1's setpoint (their order) and the estimates: its key
        # expression matches them all, so separate estimate subscribers would take each sample twice
        share_box, sp1_box, *est = link.ordered_inboxes([("l1_share", 2, L1Share.decode), ("setpoint", 1, Setpoint.decode),
                                                         ("estimate", 1, Estimate.decode), ("estimate", 2, Estimate.decode)])
    else:
        est = [link.inbox("estimate", i, Estimate.decode) for i in (1, 2)]
    alive_token = declare_alive(link, f"formation{a.agent}")  # noqa: F841 (kept for the process's life)
    other = f"formation{3 - a.agent}"
    missing = wait_alive(link, [other], a.data_timeout)
    print(f"{tag} {other} " + ("not reachable on Zenoh within %g s: going on" % a.data_timeout if missing
                               else "reachable on Zenoh"), file=sys.stderr, flush=True)
    stop = {"flag": False}
    last_out: list = []  # (topic, agent, payload) published at the last step, for wait_or_resend

    resends = [0]

    def resend():
        for topic, agent, payload in last_out:
            link.publish(topic, agent, payload)
        resends[0] += 1
        if last_out and resends[0] <= 3:
            print(f"{tag} waiting for t = {stamp / 1e6:.2f} s: last outputs published again", file=sys.stderr,
                  flush=True)

    def on_signal(signum, _frame):
        # raise, not only flag: the main thread may be inside an inbox wait of up to
        # --data-timeout s, which a flag would not cut short (a 10 s delay of every stop)
        stop["flag"] = True
        raise Stopped(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(f"{tag} up: controller {a.controller}, namespace {a.namespace}", file=sys.stderr, flush=True)
    record = (RecordStream(a.log, limit=limit_from_env(),  # written as the run goes, rotated under a served
                           log=lambda line: print(f"{tag} {line}", file=sys.stderr, flush=True))  # session's limit
              if a.log else None)
    trace = StepTrace.from_env(f"formation{a.agent}", DECIMATION)  # benchmarks/trace_sitl.py (off by default)
    stamp = 0
    share_missing = False
    share_seen = False
    node1_silent = False  # node 1 sent nothing for a whole --share-timeout: do not wait for it each step
    share_cut = False
    bad_inputs = 0  # steps whose inputs the formation could not use (no setpoint sent)
    seq = 0
    try:
        while not stop["flag"]:
            w0 = time.perf_counter()
            e1 = wait_or_resend(est[0], stamp, a.data_timeout, resend, spin_s)
            e2 = wait_or_resend(est[1], stamp, a.data_timeout, resend, spin_s) if e1 is not None else None
            ref = wait_or_resend(ref_box, stamp, a.data_timeout, resend, spin_s) if e2 is not None else None
            if ref is None:
                if stop["flag"]:
                    break
                print(f"{tag} no estimates/reference for t = {stamp / 1e6:.2f} s within {a.data_timeout} s; "
                      "waiting (the autopilots hover on their own)", file=sys.stderr, flush=True)
                # resynchronise on the newest stamp seen
                newest = max(est[0].latest_stamp, est[1].latest_stamp, ref_box.latest_stamp)
                if newest > stamp:
                    stamp = newest
                continue
            w1 = time.perf_counter()
            t = stamp * 1e-6
            if forge_us is not None and stamp == forge_us:  # --forge-estimate: one forged sample
                if a.forge_estimate[1] == 1.0:
                    e1 = forged(e1, a.forge_estimate[2:])
                else:
                    e2 = forged(e2, a.forge_estimate[2:])
                print(f"{tag} t = {t:.2f} s: forged estimate of agent {a.forge_estimate[1]:.0f} "
                      f"(--forge-estimate)", file=sys.stderr, flush=True)
            share = None
            if share_box is not None:
                # until node 1 has answered once, wait as long as for the estimates (start-up)
                wait_s = 0.0 if node1_silent else a.share_timeout if share_seen else a.data_timeout
                msg, heard = wait_share(share_box, sp1_box, stamp, wait_s, spin_s)
                share_seen = True
                if heard == node1_silent:
                    print(f"{tag} formation node 1 " + ("heard again" if heard else f"silent for {wait_s:g} s")
                          + f" at t = {t:.2f} s", file=sys.stderr, flush=True)
                node1_silent = not heard
                if msg is None:
                    if not share_missing:
                        print(f"{tag} L1 share missing at t = {t:.2f} s: flying the baseline alone",
                              file=sys.stderr, flush=True)
                    share_missing = True
                else:
                    share = msg.force
                    if share_missing:
                        print(f"{tag} L1 share back at t = {t:.2f} s", file=sys.stderr, flush=True)
                    share_missing = False
            w2 = time.perf_counter()
            if mass_ff and ref.payload_mass_kg > 0.0 and ref.payload_mass_kg != node.trim_payload_mass:
                node.set_payload_mass(ref.payload_mass_kg)  # FORM_MASS_FF: the mission's USER_1 fired
                print(f"{tag} trim forces for a {ref.payload_mass_kg:.1f} kg payload from t = {t:.2f} s "
                      "(FORM_MASS_FF)", file=sys.stderr, flush=True)
            # a domain error is a flight event: the core falls back (fallback.py) and never raises
            # on data; anything else it raises still becomes a hover setpoint, not a dead node
            try:
                accel, l1_own, l1_other = node.step(t, e1, e2, ref.position, ref.velocity,
                                                    ref.jump if np.any(ref.jump) else None, share=share)
                mode = node.setpoint_mode(share_missing=expect_share and share is None)
            except Exception as e:  # noqa: BLE001 (a flight, not a traceback)
                bad_inputs += 1
                if bad_inputs <= 3 or bad_inputs % 1000 == 0:
                    print(f"{tag} t = {t:.2f} s: formation step failed ({type(e).__name__}: {e}): hover setpoint; "
                          f"{bad_inputs} such steps", file=sys.stderr, flush=True)
                accel, l1_own, l1_other, mode = np.zeros(3), np.zeros(3), None, MODE_HOVER
            for tr in node.transitions:  # each fallback and recovery: one log line (the autopilot tells the GCS)
                print(f"{tag} t = {t:.2f} s: {tr.text()}", file=sys.stderr, flush=True)
            node.transitions.clear()
            last_out.clear()
            if a.agent == 1 and l1_other is not None and node.level < LEVEL_BASELINE:
                cut = drop_us is not None and drop_us[0] <= stamp < drop_us[1]
                if cut and not share_cut:
                    print(f"{tag} L1 share withheld from t = {t:.2f} s (--drop-share-window)", file=sys.stderr,
                          flush=True)
                elif share_cut and not cut:
                    print(f"{tag} L1 share sent again from t = {t:.2f} s", file=sys.stderr, flush=True)
                share_cut = cut
                if not cut:
                    last_out.append(("l1_share", 2, L1Share(stamp, l1_other, seq).encode()))
            m = node.core.gains.m
            last_out.append(("setpoint", a.agent, Setpoint(a.agent, stamp, accel, 0.0, l1_own / m,
                                                           np.array([node.zeta, node.zeta_dot]), mode, seq).encode()))
            for topic, agent, payload in last_out:  # the share first, then the setpoint (wait_share relies on it)
                link.publish(topic, agent, payload)
            if trace:  # waiting, estimates and reference in, share in (node 2), published
                trace.add(stamp // STEP_USEC, w0, w1, w2, time.perf_counter())
            if record is not None:  # what this step used and sent (node 1 also the estimates and reference)
                if a.agent == 1:
                    record += (e1.encode(), e2.encode(), ref.encode())
                record.append(last_out[-1][2])
            seq += 1
            stamp += PERIOD_USEC
    except Stopped as e:
        print(f"{tag} {e.args[0]}: stopping", file=sys.stderr, flush=True)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):  # a second signal must not cut the clean-up short
            signal.signal(sig, signal.SIG_IGN)
        link.close()
        if record is not None:
            record.close()
        print(f"{tag} stopped at t = {stamp / 1e6:.2f} s" + (f"; {len(record)} messages in {a.log}" if record is not None
                                                              else ""), file=sys.stderr, flush=True)
    return EXIT_OK


if __name__ == "__main__":
    exit_now(main())  # outputs closed: no slow interpreter teardown
