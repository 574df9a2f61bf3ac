"""The vehicle side of the MAVLink mission microservice, as a pure state machine.

https://mavlink.io/en/services/mission.html, with PX4's choices (``mavlink_mission.cpp``):
* upload: MISSION_COUNT -> MISSION_REQUEST_INT(0) -> MISSION_ITEM_INT(0) -> ... ->
  MISSION_ACK(ACCEPTED). Each item is validated on arrival (``mission.validate_item``); the
  first bad one is answered with its MAV_MISSION_RESULT and ends the upload. The new mission
  replaces the old one atomically only when the last item was accepted: a rejected, cancelled
  or timed-out upload leaves the previous mission in place.
* a lost item: the request is resent every ``retry_timeout_s`` (PX4: 0.25 s) up to
  ``max_retries`` times (default 20: PX4's 5 s protocol timeout); then MISSION_ACK
  OPERATION_CANCELLED and STATUSTEXT. A duplicate of an item already received is answered
  by re-requesting the expected one; an item ahead of the expected one gets INVALID_SEQUENCE.
* download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT(k) -> MISSION_ITEM_INT(k);
  the GCS's MISSION_ACK ends it. The legacy MISSION_ITEM / MISSION_REQUEST (float lat/lon)
  are understood as PX4 does (answered in kind).
* MISSION_CLEAR_ALL, MISSION_SET_CURRENT (answered with MISSION_CURRENT; refused with a
  STATUSTEXT on a vehicle that does not run the mission, :attr:`MissionProtocol.runs_mission`).
* Only MAV_MISSION_TYPE_MISSION is stored; fence and rally get MAV_MISSION_UNSUPPORTED.
* Every field of an item must be finite (:func:`check_item_fields`: only the param4 yaw of a
  waypoint, takeoff or land may be NaN, "keep") and x/y within latitude/longitude range, after
  ``checks.validate_item`` checked what each command means, and then the formation's
  capabilities (``checks.check_capability``: the geofence around home, the lowest height for
  the load, the heaviest payload) when the owner gives :attr:`MissionProtocol.limits`. Each
  refusal is a MISSION_ACK with its MAV_MISSION_RESULT and a STATUSTEXT with the whole reason.
  An accepted mission that holds a NAV_LAND or the WPL home row gets a STATUSTEXT saying how
  they are flown (LAND: a hover at RTL_DESCEND_ALT, no touchdown; the home row: not flown).
* A transaction belongs to its sender: (sysid, compid) and the ``origin`` the link saw it come
  from (its UDP address). Another sender's MISSION_COUNT during an upload is DENIED (PX4:
  "busy"); the same ids from another origin (two ground stations both 255/190) is a conflict:
  the upload is cancelled for both (OPERATION_CANCELLED to the partner, DENIED to the
  newcomer), the stored mission stays, and neither gets a mix.
* Writes (MISSION_COUNT, items, MISSION_CLEAR_ALL, MISSION_SET_CURRENT) from an unsigned frame
  while MAVLink signing is on (``authenticated`` False) get MAV_MISSION_DENIED and a STATUSTEXT,
  and change nothing.

Time is the simulation time in microseconds passed in. ``handle`` and ``tick`` return the
messages to send (pymavlink message objects, addressed to the sender); changes for the owner
are queued as actions (:meth:`take_actions`), reasons for people as log lines (:meth:`take_log`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.protocols.message_requests import statustext  # one STATUSTEXT builder (whole texts; the link chunks)

from autopilot.mission.checks import (CMD_LAND, CMD_TAKEOFF, CMD_WAYPOINT, MissionItemError, check_capability,
                                      check_lat_lon, is_home_row, validate_item)
from contract.mission_item import MissionItem

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
RETRY_TIMEOUT_S = 0.25  # s, PX4 MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT (mavlink_mission.h)
MAX_RETRIES = 20  # resends of one request: 20 x 0.25 s = PX4's 5 s MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
MAX_ITEMS = 500  # items per mission (PX4's DM_KEY_WAYPOINTS_OFFBOARD size is 500 on small boards)
YAW_PARAM4 = frozenset({CMD_WAYPOINT, CMD_TAKEOFF, CMD_LAND})  # param4 yaw, NaN: keep the heading (common.xml)


@dataclass(frozen=True)
class MissionChanged:
    """Action: the stored mission was replaced (upload accepted, or cleared: ``items == ()``)."""

    items: tuple
    version: int


@dataclass(frozen=True)
class MissionSetCurrent:
    """Action: the GCS made item ``seq`` current (the executor should restart from it)."""

    seq: int


def item_from_msg(msg) -> MissionItem:
    """MISSION_ITEM_INT (or the legacy float MISSION_ITEM: lat/lon in deg) -> MissionItem."""
    if msg.get_type() == "MISSION_ITEM":  # what is no int32 degE7 becomes INT32_MAX: refused as a position
        x, y = (int(round(v * 1e7)) if math.isfinite(v) and abs(v) * 1e7 < 2 ** 31 - 1 else 2 ** 31 - 1
                for v in (msg.x, msg.y))
    else:
        x, y = int(msg.x), int(msg.y)
    return MissionItem(int(msg.seq), int(msg.frame), int(msg.command), float(msg.param1), float(msg.param2),
                       float(msg.param3), float(msg.param4), x, y, float(msg.z), int(msg.autocontinue))


_PARAM_RESULTS = {"param1": mavlink.MAV_MISSION_INVALID_PARAM1, "param2": mavlink.MAV_MISSION_INVALID_PARAM2,
                  "param3": mavlink.MAV_MISSION_INVALID_PARAM3, "param4": mavlink.MAV_MISSION_INVALID_PARAM4,
                  "z": mavlink.MAV_MISSION_INVALID_PARAM7}
WRITES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"})


def check_item_fields(item: MissionItem) -> None:
    """MissionItemError (INVALID_PARAMn naming the field) unless every float field is finite
    (the param4 yaw of NAV_WAYPOINT / TAKEOFF / LAND may be NaN: keep the heading) and x, y are a latitude and a
    longitude [degE7] for every command, positional or not."""
    for name, code in _PARAM_RESULTS.items():
        v = getattr(item, name)
        if math.isfinite(v) or (name == "param4" and item.command in YAW_PARAM4 and math.isnan(v)):
            continue
        raise MissionItemError(code, f"mission item {item.seq}: {name} {v} is not finite")
    check_lat_lon(item, f"mission item {item.seq}")


def item_to_msg(item: MissionItem, target_system: int, target_component: int, current: bool, int_mode: bool = True):
    """MissionItem -> MISSION_ITEM_INT (or MISSION_ITEM with lat/lon in deg when ``int_mode`` is False)."""
    if int_mode:
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, item.seq, item.frame, item.command, int(current), item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, MISSION)
    return mavlink.MAVLink_mission_item_message(
        target_system, target_component, item.seq, item.frame, item.command, int(current), item.autocontinue,
        item.param1, item.param2, item.param3, item.param4, item.x * 1e-7, item.y * 1e-7, item.z, MISSION)


class MissionProtocol:
    """Mission storage and transfer for one vehicle (see the module docstring).

    items: the initial mission (a sequence of MissionItem, assumed valid); the attributes
    ``retry_timeout_s``, ``max_retries`` (MIS_RETRY_TOUT, MIS_RETRY_MAX) may be changed at run time.
    ``limits``: None (no capability checks) or a callable returning the vehicle's current
    ``checks.MissionLimits`` (called at every item, so a changed parameter acts at the next upload).
    """

    def __init__(self, items=(), *, retry_timeout_s: float = RETRY_TIMEOUT_S, max_retries: int = MAX_RETRIES,
                 max_items: int = MAX_ITEMS, limits=None):
        self.items: tuple = tuple(items)
        self.current_seq = 0
        self.version = 0  # +1 at every accepted change of the mission
        self.retry_timeout_s = float(retry_timeout_s)
        self.max_retries = int(max_retries)
        self.max_items = int(max_items)
        self.limits = limits
        self.state = "idle"  # "idle" | "receiving" (upload) | "sending" (download)
        self.runs_mission = True  # False on a vehicle that follows another's mission: SET_CURRENT refused
        self._partner = (0, 0)
        self.partner_origin = None  # where the transaction's sender is (the link's UDP address)
        self._outbox: list = []  # (origin, message) for someone other than the current sender
        self._count = 0
        self._received: list = []
        self._retries = 0
        self._t_last = 0
        self._int_mode = True
        self._last_upload = None  # (partner, count) of the last accepted upload, for a lost final ACK
        self._actions: list = []
        self._log: list[str] = []

    # --- owner interface ---
    def take_actions(self) -> list:
        out, self._actions = self._actions, []
        return out

    def take_log(self) -> list[str]:
        out, self._log = self._log, []
        return out

    def take_outbox(self) -> list:
        """[(origin, message)] to send to someone other than the sender of the message handled."""
        out, self._outbox = self._outbox, []
        return out

    def set_current(self, seq: int) -> None:
        """The executor moved on: remember the current item (for downloads' ``current`` flag)."""
        self.current_seq = int(seq)

    # --- messages ---
    def _ack(self, to, result: int, mission_type: int = MISSION):
        return mavlink.MAVLink_mission_ack_message(to[0], to[1], result, mission_type)

    def _request(self, seq: int):
        cls = mavlink.MAVLink_mission_request_int_message if self._int_mode else mavlink.MAVLink_mission_request_message
        return cls(self._partner[0], self._partner[1], seq, MISSION)

    def _replace(self, items: tuple) -> None:
        self.items = tuple(items)
        self.current_seq = 0
        self.version += 1
        self._actions.append(MissionChanged(self.items, self.version))

    _origin = None  # origin of the message being handled

    def _cancel_upload(self, why: str) -> None:
        self._log.append(f"mission upload from {self._partner} ended: {why}; the previous mission "
                         f"({len(self.items)} items) stays")
        self.state = "idle"

    def handle(self, msg, t_usec: int, authenticated: bool = True, origin=None) -> list:
        """Process one mission message addressed to this vehicle; returns the replies (to its sender).

        ``authenticated`` False: unsigned while signing is on (writes refused); ``origin``: where
        it came from (hashable; the link passes the UDP address; None: unknown)."""
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if not authenticated and kind in WRITES:
            self._log.append(f"{kind} from {src} at {origin} refused: unsigned frame (MAVLink signing is on)")
            return [self._ack(src, mavlink.MAV_MISSION_DENIED, mission_type),
                    statustext(mavlink.MAV_SEVERITY_WARNING, "mission write refused: unsigned")]
        if (self.state == "receiving" and src == self._partner and kind in ("MISSION_COUNT", "MISSION_ITEM_INT",
                                                                          "MISSION_ITEM", "MISSION_ACK")
                and origin is not None and self.partner_origin is not None and origin != self.partner_origin):
            return self._conflict(kind, src, origin)
        self._origin = origin
        if kind in ("MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST",
                    "MISSION_CLEAR_ALL") and mission_type != MISSION:
            if not (kind == "MISSION_CLEAR_ALL" and mission_type == mavlink.MAV_MISSION_TYPE_ALL):
                self._log.append(f"{kind}: mission_type {mission_type} not supported (allowed: 0 mission)")
                return [self._ack(src, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        handler = {"MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
                   "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
                   "MISSION_REQUEST": self._on_request, "MISSION_ACK": self._on_ack,
                   "MISSION_CLEAR_ALL": self._on_clear, "MISSION_SET_CURRENT": self._on_set_current}.get(kind)
        if handler is None:
            return []
        return handler(msg, src, int(t_usec))

    def _conflict(self, kind, src, origin) -> list:
        """The transaction's ids from a second origin: two senders would mix their missions."""
        self._cancel_upload(f"{kind} with the same ids {src} from a second origin {origin} "
                            f"(two ground stations with one system/component id)")
        self._outbox.append((self.partner_origin, self._ack(src, mavlink.MAV_MISSION_OPERATION_CANCELLED)))
        self._outbox.append((self.partner_origin, statustext(mavlink.MAV_SEVERITY_WARNING,
                                                             "Mission upload cancelled: duplicate sender ids")))
        return [self._ack(src, mavlink.MAV_MISSION_DENIED),
                statustext(mavlink.MAV_SEVERITY_WARNING, "Mission upload cancelled: duplicate sender ids")]

    def _on_count(self, msg, src, t):
        if self.state == "receiving" and src != self._partner:
            self._log.append(f"MISSION_COUNT from {src} ignored: upload from {self._partner} in progress")
            return [self._ack(src, mavlink.MAV_MISSION_DENIED)]
        if self.state == "receiving":
            self._log.append(f"MISSION_COUNT again from {src}: upload restarted")
        count = int(msg.count)
        if count > self.max_items:
            self.state = "idle"
            self._log.append(f"MISSION_COUNT {count}: more than the {self.max_items} items this vehicle stores")
            return [self._ack(src, mavlink.MAV_MISSION_NO_SPACE)]
        if count == 0:
            self.state = "idle"
            self._replace(())
            self._log.append(f"empty mission uploaded by {src}: mission cleared")
            return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)]
        self.state, self._partner, self._count, self.partner_origin = "receiving", src, count, self._origin
        self._received, self._retries, self._t_last, self._int_mode = [], 0, t, True
        return [self._request(0)]

    def _on_item(self, msg, src, t):
        seq = int(msg.seq)
        if self.state != "receiving":
            if self._last_upload == (src, seq + 1) and self.items and seq == len(self.items) - 1:
                return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)]  # our final ACK was lost: repeat it
            self._log.append(f"{msg.get_type()} seq {seq} from {src} ignored: no upload in progress")
            return [self._ack(src, mavlink.MAV_MISSION_ERROR)]
        if src != self._partner:
            self._log.append(f"{msg.get_type()} from {src} ignored: upload from {self._partner} in progress")
            return [self._ack(src, mavlink.MAV_MISSION_DENIED)]
        if getattr(msg, "mission_type", MISSION) != MISSION:
            self._cancel_upload(f"item {seq} has mission_type {msg.mission_type} (allowed: 0 mission)")
            return [self._ack(src, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
        self._int_mode = msg.get_type() == "MISSION_ITEM_INT"
        expected = len(self._received)
        if seq < expected:  # a repeat (our request crossed it): ask again for the one we need
            self._t_last = t
            return [self._request(expected)]
        if seq > expected:
            self._cancel_upload(f"item seq {seq} out of sequence (expected {expected})")
            return [self._ack(src, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
        try:
            item = item_from_msg(msg)
        except ValueError as e:  # a wire value the item type cannot hold: refused, never raised
            self._cancel_upload(f"rejected: item {seq}: {e}")
            return [self._ack(src, mavlink.MAV_MISSION_ERROR),
                    statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission rejected: item {seq}: {e}")]
        try:
            validate_item(item)  # what each command means (the command first: UNSUPPORTED before a field)
            check_item_fields(item)  # ... and every field finite
            if self.limits is not None:
                check_capability(item, self.limits())  # ... and what the formation can fly
        except MissionItemError as e:
            self._cancel_upload(f"rejected: {e}")
            return [self._ack(src, e.result), statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission rejected: {e}")]
        self._received.append(item)
        self._retries, self._t_last = 0, t
        if len(self._received) < self._count:
            return [self._request(len(self._received))]
        self.state = "idle"
        self._last_upload = (src, self._count)
        self._replace(tuple(self._received))
        self._log.append(f"mission of {self._count} items accepted from {src}")
        return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED)] + self._notices()

    def _notices(self) -> list:
        """STATUSTEXTs that say how the accepted mission's LAND items and WPL home row are flown."""
        out = []
        home = self.limits().home if self.limits is not None else None
        if home is not None and self.items and is_home_row(self.items[0], home):
            out.append(statustext(mavlink.MAV_SEVERITY_INFO, "Mission: item 0 is the WPL home row (home on the "
                                                             "ground): stored, not flown"))
        lands = [it.seq for it in self.items if it.command == CMD_LAND]
        if lands:
            out.append(statustext(mavlink.MAV_SEVERITY_NOTICE,
                                  f"Mission: NAV_LAND (item {', '.join(map(str, lands))}) hovers at RTL_DESCEND_ALT "
                                  f"above ground: no touchdown, there is no ground model"))
        return out

    def _on_request_list(self, msg, src, t):
        if self.state == "receiving":
            self._log.append(f"MISSION_REQUEST_LIST from {src} refused: upload in progress")
            return [self._ack(src, mavlink.MAV_MISSION_DENIED)]
        self.state, self._partner, self._t_last, self.partner_origin = "sending", src, t, self._origin
        return [mavlink.MAVLink_mission_count_message(src[0], src[1], len(self.items), MISSION)]

    def _on_request(self, msg, src, t):
        seq = int(msg.seq)
        if self.state == "receiving":
            self._log.append(f"{msg.get_type()} from {src} refused: upload in progress")
            return [self._ack(src, mavlink.MAV_MISSION_DENIED)]
        if not 0 <= seq < len(self.items):
            self.state = "idle"
            self._log.append(f"{msg.get_type()} seq {seq} from {src}: not in the mission (0..{len(self.items) - 1})")
            return [self._ack(src, mavlink.MAV_MISSION_INVALID_SEQUENCE)]
        self.state, self._partner, self._t_last, self.partner_origin = "sending", src, t, self._origin
        return [item_to_msg(self.items[seq], src[0], src[1], seq == self.current_seq,
                            msg.get_type() == "MISSION_REQUEST_INT")]

    def _on_ack(self, msg, src, t):
        if self.state == "receiving" and src == self._partner:
            self._cancel_upload(f"cancelled by the GCS (MISSION_ACK {msg.type})")
        elif self.state == "sending" and src == self._partner:
            self.state = "idle"
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                self._log.append(f"mission download by {src} ended with MISSION_ACK {msg.type}")
        return []

    def _on_clear(self, msg, src, t):
        if self.state == "receiving":
            self._cancel_upload(f"MISSION_CLEAR_ALL from {src}")
        self.state = "idle"
        self._replace(())
        self._log.append(f"mission cleared by {src}")
        return [self._ack(src, mavlink.MAV_MISSION_ACCEPTED, getattr(msg, "mission_type", MISSION))]

    def _on_set_current(self, msg, src, t):
        seq = int(msg.seq)
        if not self.runs_mission:
            self._log.append(f"MISSION_SET_CURRENT seq {seq} from {src} refused: this vehicle follows vehicle 1's mission")
            return [statustext(mavlink.MAV_SEVERITY_WARNING, "WP CURR refused: the mission runs on vehicle 1")]
        if not 0 <= seq < len(self.items):
            self._log.append(f"MISSION_SET_CURRENT seq {seq} from {src}: not in the mission (0..{len(self.items) - 1})")
            return [statustext(mavlink.MAV_SEVERITY_WARNING, f"WP CURR: seq {seq} not in list of {len(self.items)}")]
        self.current_seq = seq
        self._actions.append(MissionSetCurrent(seq))
        return [mavlink.MAVLink_mission_current_message(seq, len(self.items), 0, 0)]

    def tick(self, t_usec: int) -> list:
        """Retries and timeouts at simulation time ``t_usec`` [us]; returns the messages to send."""
        t = int(t_usec)
        timeout_us = self.retry_timeout_s * 1e6
        if self.state == "receiving" and t - self._t_last >= timeout_us:
            if self._retries < self.max_retries:
                self._retries += 1
                self._t_last = t
                return [self._request(len(self._received))]
            seq = len(self._received)
            self._cancel_upload(f"timed out waiting for item {seq} of {self._count} after {self.max_retries} "
                                f"retries of {self.retry_timeout_s:g} s")
            return [self._ack(self._partner, mavlink.MAV_MISSION_OPERATION_CANCELLED),
                    statustext(mavlink.MAV_SEVERITY_WARNING, f"Mission upload timeout at item {seq}")]
        if self.state == "sending" and t - self._t_last >= timeout_us * (self.max_retries + 1):
            self.state = "idle"
            self._log.append(f"mission download by {self._partner}: no request for "
                             f"{timeout_us * (self.max_retries + 1) / 1e6:g} s, transfer closed")
        return []
