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

The step itself is :class:`autopilot.processes.formation_component.FormationComponent`, the
one piece of code this process's loop and a composed node (``slung sitl --formation composed``:
the component inside its vehicle's autopilot process, :func:`composed_formation`) both run.

Fault injection for tests (deterministic, simulation time): ``--drop-share-window START END``
makes node 1 withhold the L1 share for the stamps START <= t < END [s] (a cut of Agent 1's L1
messages to Agent 2; node 1 logs the start and the end of the cut). ``--forge-estimate T AGENT
DN DE DD``: the step stamped T [s] uses AGENT's Estimate moved by (DN, DE, DD) m NED, as one
forged sample would be (give it to both nodes; ``runner.run(forge=...)`` flies the same).
"""
from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from autopilot.nominal import PARAMS as NOMINAL
from autopilot.protocols.param_server import ParamServer
from autopilot.params import parse_assignments
from autopilot.processes.formation_component import (NODE_SPIN_S, ComponentOptions, FormationComponent,
                                                     local_inbox, warm_up)
from autopilot.processes.record_stream import RecordStream
from autopilot.protocols.messages import Estimate, Reference, Setpoint, key
from contract.output_budget import limit_from_env
from contract.exit_codes import EXIT_OK, exit_now
from contract.ports import ZENOH_PORT_BASE
from autopilot.links.zenoh_link import (AHEAD_USEC, ROLE_FORMATION_1, ROLE_FORMATION_2, ZenohLink, declare_alive,
                                        wait_alive)


class Stopped(Exception):
    """SIGTERM / SIGINT: leave the loop at once."""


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


def options(ap: argparse.ArgumentParser, a) -> ComponentOptions:
    """The component's options from the parsed arguments, checked (``ap.error`` names the option)."""
    if a.drop_share_window is not None:
        lo, hi = a.drop_share_window
        if a.agent != 1 or not 0.0 <= lo < hi:
            ap.error(f"--drop-share-window {lo:g} {hi:g}: node 1 only, with 0 <= START < END [s]")
    drop_us = None if a.drop_share_window is None else tuple(round(x * 1e6) for x in a.drop_share_window)
    if a.forge_estimate is not None and (a.forge_estimate[1] not in (1.0, 2.0) or a.forge_estimate[0] < 0.0):
        ap.error(f"--forge-estimate: T >= 0 s and AGENT 1 or 2; got {a.forge_estimate[:2]}")
    forge = None if a.forge_estimate is None else (round(a.forge_estimate[0] * 1e6), int(a.forge_estimate[1]),
                                                   *a.forge_estimate[2:])
    if not 0.0 <= a.spin_us <= 1e5:
        ap.error(f"--spin-us {a.spin_us:g}: allowed 0 .. 100000 us")
    try:
        given = ParamServer(values=parse_assignments(a.param)).values  # checks names and ranges
    except (KeyError, ValueError) as e:
        ap.error(str(e))
    values = {k: v for k, v in given.items() if k in NOMINAL}
    values.update({"FORM_GAMMA_X": a.separation[0], "FORM_GAMMA_Y": a.separation[1]})
    return ComponentOptions(a.agent, a.controller, values, a.unmatched, a.data_timeout, a.share_timeout,
                            a.spin_us * 1e-6, drop_us, forge)


FINISH_S = 0.5  # s (wall) a composed node waits at the end for the inputs of its last stamp


class ComposedFormation:
    """A formation node composed into its vehicle's autopilot process (``autopilot_node
    --formation-node "ARGS"``, ARGS this module's options): the same component on the
    autopilot's Zenoh session, its own vehicle's Estimate (and Agent 1's Reference) taken in
    memory from ``hand_over``, its Setpoint put into ``setpoints`` (the autopilot's setpoint
    inbox, whose wait runs the step if it has not run yet); ``poll`` runs the step as soon as
    its inputs are in. Its liveliness token is the node's (``formation<a>``)."""

    def __init__(self, argstring: str, link, agent: int, log_prefix: str):
        ap = build_parser()
        ap.prog = "--formation-node"
        a = ap.parse_args(shlex.split(argstring))
        if a.agent != agent:
            ap.error(f"--agent {a.agent}: a composed node is its own vehicle's (agent {agent})")
        o = options(ap, a)
        self.tag = f"{log_prefix} [formation {agent} composed]"
        warm_up(o.agent, o.controller, o.values, o.unmatched)
        self.local = {("estimate", agent): local_inbox(key(link.namespace, "estimate", agent), Estimate.decode)}
        if agent == 1:
            self.local[("reference", None)] = local_inbox(key(link.namespace, "reference"), Reference.decode)
        self.setpoints = local_inbox(key(link.namespace, "setpoint", agent), Setpoint.decode,
                                     ahead_usec=AHEAD_USEC, log_prefix=log_prefix)
        self.record = (RecordStream(a.log, limit=limit_from_env(),  # rotated under a served session's limit
                                    log=lambda line: print(f"{self.tag} {line}", file=sys.stderr, flush=True))
                       if a.log else None)
        self.log_path = a.log
        self.component = FormationComponent(o, link, self.tag, self.record, local=self.local,
                                            own_setpoint=self.setpoints)
        self.setpoints.channel.drive = self._drive
        self.failed = False
        self.alive_token = declare_alive(link, f"formation{agent}")
        print(f"{self.tag} up: controller {o.controller}, in the autopilot's process", file=sys.stderr, flush=True)

    def hand_over(self, topic: str, agent, payload: bytes) -> None:
        """A message the autopilot publishes: its own vehicle's ones are the component's inputs too."""
        box = self.local.get((topic, agent))
        if box is not None:
            box.put(payload)

    def poll(self) -> None:
        if not self.failed:
            try:
                self.component.poll()
            except Exception as e:  # noqa: BLE001 (the separate node's process would have ended)
                self._fail(e)

    def _drive(self, ready, timeout_s: float) -> bool:
        if self.failed:
            return False
        try:
            return self.component.run_until(ready, timeout_s)
        except Exception as e:  # noqa: BLE001
            self._fail(e)
            return False

    def _fail(self, e: Exception) -> None:
        """An error outside the formation core's own fallbacks: the composed node ends as a
        separate one would (its liveliness token goes; no more setpoints: the vehicle holds
        position, the other node flies the baseline), and the autopilot flies on."""
        self.failed = True
        print(f"{self.tag} ended ({type(e).__name__}: {e}) at t = {self.component.stamp / 1e6:.2f} s: "
              "no more formation setpoints", file=sys.stderr, flush=True)
        try:
            self.alive_token.undeclare()
        except Exception:  # noqa: BLE001 (best effort: the session may be closing)
            pass

    def close(self, finish_s: float = FINISH_S) -> None:
        """The steps of the stamps its autopilot published but that were not needed before the
        run ended (the last one: the simulator stops before the next HIL step would run it),
        within ``finish_s`` of wall time, so that the log holds every stamp as a separate node's."""
        last = self.local[("estimate", self.component.o.agent)].latest_stamp
        if not self.failed:
            try:
                self.component.finish(last, finish_s)
            except Exception as e:  # noqa: BLE001 (at the end: say so, close the rest)
                print(f"{self.tag} last step: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        if self.record is not None:
            self.record.close()
        print(f"{self.tag} stopped at t = {self.component.stamp / 1e6:.2f} s"
              + (f"; {len(self.record)} messages in {self.log_path}" if self.record is not None else ""),
              file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    o = options(ap, a)
    tag = f"[formation {a.agent}]"
    warm_up(o.agent, o.controller, o.values, o.unmatched)
    link = ZenohLink(a.namespace, ROLE_FORMATION_1 if a.agent == 1 else ROLE_FORMATION_2,
                     a.zenoh_base_port, a.zenoh_router, log_prefix=tag)
    record = (RecordStream(a.log, limit=limit_from_env(),  # written as the run goes, rotated under a served
                           log=lambda line: print(f"{tag} {line}", file=sys.stderr, flush=True))  # session's limit
              if a.log else None)
    comp = FormationComponent(o, link, tag, record)
    alive_token = declare_alive(link, f"formation{a.agent}")  # noqa: F841 (kept for the process's life)
    other = f"formation{3 - a.agent}"
    missing = wait_alive(link, [other], a.data_timeout)
    print(f"{tag} {other} " + ("not reachable on Zenoh within %g s: going on" % a.data_timeout if missing
                               else "reachable on Zenoh"), file=sys.stderr, flush=True)
    stop = {"flag": False}

    def on_signal(signum, _frame):
        # raise, not only flag: the main thread may be inside an inbox wait of up to
        # --data-timeout s, which a flag would not cut short (a 10 s delay of every stop)
        stop["flag"] = True
        raise Stopped(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(f"{tag} up: controller {a.controller}, namespace {a.namespace}", file=sys.stderr, flush=True)
    try:
        while not stop["flag"]:
            comp.step()
    except Stopped as e:
        print(f"{tag} {e.args[0]}: stopping", file=sys.stderr, flush=True)
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):  # a second signal must not cut the clean-up short
            signal.signal(sig, signal.SIG_IGN)
        link.close()
        if record is not None:
            record.close()
        print(f"{tag} stopped at t = {comp.stamp / 1e6:.2f} s" + (f"; {len(record)} messages in {a.log}"
                                                                   if record is not None else ""),
              file=sys.stderr, flush=True)
    return EXIT_OK


if __name__ == "__main__":
    exit_now(main())  # outputs closed: no slow interpreter teardown
