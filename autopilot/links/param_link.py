"""Zenoh side of the formation parameters acting in flight (``autopilot/formation/live_params.py``):
each autopilot publishes ``messages.ParamUpdate`` on its own key ``param_update/<agent>`` (the
ACL of ``zenoh_auth`` lets only it), the formation nodes take both autopilots' and apply them at
their stamp, the other autopilot takes them into its parameter store.
"""
from __future__ import annotations

import sys

from autopilot.formation.live_params import LiveFormation, Outbox
from autopilot.links.zenoh_link import Channel
from autopilot.nominal import LIVE_FORMATION
from autopilot.protocols.messages import PREFIX, VERSION, MessageError, ParamUpdate, key


class _Box:
    """What a Channel routes one key's samples to (``zenoh_link.Channel``): decoded ParamUpdates
    handed to ``sink``; one that does not decode is dropped, counted and logged (the first 3)."""

    def __init__(self, name: str, sink, tag: str):
        self.name, self.sink, self.tag = name, sink, tag
        self.channel = None
        self.dropped = 0

    def put(self, payload: bytes) -> None:
        try:
            self.sink(ParamUpdate.decode(payload))
        except MessageError as e:
            self.dropped += 1
            if self.dropped <= 3:
                print(f"{self.tag} dropped a param_update sample ({self.dropped} so far): {e}", file=sys.stderr,
                      flush=True)


def _channel(link, agents, sink, tag: str) -> Channel:
    boxes = [_Box(key(link.namespace, "param_update", a), sink, tag) for a in agents]
    expr = boxes[0].name if len(boxes) == 1 else f"{PREFIX}/v{VERSION}/{link.namespace}/param_update/*"
    return Channel(link.session, expr, boxes, boxes[0].name)


class NodeParamLink:
    """A formation node's live parameters. Make it before the node declares its liveliness token
    (an autopilot that saw the token then reaches this subscriber); call :meth:`apply_due` once
    per formation step, before the step. ``values``, ``controller``, ``unmatched``: what the
    node's core was built with."""

    def __init__(self, link, values: dict, controller: str, unmatched: str, tag: str):
        self.live = LiveFormation(values, controller, unmatched)
        self.tag = tag
        self._channel = _channel(link, (1, 2), self.live.offer, tag)

    @property
    def mass_ff(self) -> bool:
        return self.live.mass_ff

    def apply_due(self, node, stamp: int) -> None:
        """The updates stamped at or before ``stamp`` [us] applied to ``node`` (one log line each)."""
        self._channel.pump()
        for line in self.live.apply_due(node, stamp):
            print(f"{self.tag} {line}", file=sys.stderr, flush=True)


class VehicleParamLink:
    """An autopilot's side: publishes what its PARAM_SETs changed, takes the other autopilot's."""

    def __init__(self, link, agent: int, tag: str):
        self.link, self.agent = link, agent
        self.outbox = Outbox(agent)
        self._peer: list[ParamUpdate] = []
        self._channel = _channel(link, (3 - agent,), self._peer.append, tag)

    def publish(self, name: str, value: float, stamp: int) -> None:
        """``name`` = ``value`` from the formation step stamped ``stamp`` [us] on."""
        self.link.publish("param_update", self.agent, self.outbox.add(name, value, stamp).encode())

    def republish(self, stamp: int) -> None:
        """Put the last update again if it applies from ``stamp`` on (those set before the first
        step, when a formation node may not have subscribed yet)."""
        last = self.outbox.last
        if last is not None and last.time_usec >= stamp:
            self.link.publish("param_update", self.agent, last.encode())

    def peer_changes(self) -> list[tuple[str, float]]:
        """[(name, value)] the other autopilot published since the last call, in its order."""
        self._channel.pump()
        if not self._peer:
            return []
        out = [item for u in sorted(self._peer, key=lambda u: (u.time_usec, u.seq)) for item in u.items(LIVE_FORMATION)]
        self._peer.clear()
        return out
