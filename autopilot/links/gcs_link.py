"""The autopilot's ground-station link: MAVLink 2 over UDP (PX4 SITL ports, sitl.md).

Autopilot i (sysid i + 1, component 1 MAV_COMP_ID_AUTOPILOT1) binds 127.0.0.1:18570 + i, streams
telemetry to 127.0.0.1:14550 (and to every GCS address it has heard from), and answers each
message to the address it came from. With ``api`` it also has PX4 SITL's second (API) link:
it binds 127.0.0.1:14580 + i and streams to 127.0.0.1:14540 + i, where classic MAVSDK
(``udpin://:14540``) and MAVROS listen; both links share the protocols. An address heard on
the API socket is kept as (host, port, "api") and answered from that socket. The only socket code of the vehicle's MAVLink side: the
protocols are the pure cores ``mission_protocol``, ``param_server`` and ``commands``.

* :meth:`GcsLink.poll` reads the pending datagrams (non-blocking) within a budget per call
  (:data:`POLL_MAX_DATAGRAMS` datagrams, :data:`POLL_MAX_BYTES` bytes, :data:`POLL_MAX_FRAMES`
  frames; at most :data:`DATAGRAM_MAX_BYTES` of one datagram are parsed): a flood costs each
  formation step a bounded time, the rest waits in (or overflows) the kernel's buffer. Each
  datagram is parsed with pymavlink's ``parse_buffer`` (a fresh parser per datagram: a UDP
  datagram holds whole frames, so a bad one cannot spoil the next; with signing, the parsers
  share one ``contract.signing.LinkSigning``). Garbage, bad CRCs, truncated frames and refused
  signatures are dropped and counted (:attr:`GcsLink.bad_input`): in each :data:`LOG_SUMMARY_S`
  s of link time the first :data:`LOG_FIRST` get a log line ``[autopilot i] dropped ...``, the
  others one summary line with their counts at the end of the window.
  Messages are dispatched by type, each on its own (an error in one is logged and costs no
  other), the replies sent, the mission protocol's retries/timeouts and the paced parameter
  lists run, and the actions for the node returned (commands.Arm, StartMission, SetMode,
  InjectFailure; mission_protocol.MissionChanged, MissionSetCurrent).
  MAV_CMD_SET_MESSAGE_INTERVAL is applied here (the link owns the telemetry rates), and
  MAV_CMD_GET_MESSAGE_INTERVAL / REQUEST_MESSAGE answered (``message_requests``); TIMESYNC
  requests are answered with the simulation time, as PX4 answers with its boot time.
* MAVLink 2 signing (``signing_key``; ``contract.signing`` has the rules): everything sent is
  signed; a frame whose signature fails is dropped; an unsigned frame is refused, except
  RADIO_STATUS (``contract.signing.UNSIGNED_ALLOWED``: PX4's and ArduPilot's choice; why not
  HEARTBEAT is written there). Refusals are answered where the sender needs to know, within
  :data:`UNSIGNED_REPLIES_PER_POLL` replies per poll: commands COMMAND_ACK DENIED, PARAM_SET
  PARAM_ERROR, mission writes MISSION_ACK DENIED, each with a STATUSTEXT; other unsigned
  messages (reads, heartbeats) are dropped and counted. Only signed senders become telemetry
  destinations.
* :meth:`GcsLink.send_telemetry` streams at simulation-time rates the messages of
  ``message_requests.STREAMS`` (PX4's defaults; HOME_POSITION also at once when it changes).
  STATUSTEXT longer than 50 characters goes as MAVLink 2 chunks (id, chunk_seq), whoever made it.
Times are the simulation time in microseconds, as everywhere in the lockstep.
"""
from __future__ import annotations

import socket
import sys
import time
from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

from autopilot.protocols.commands import GetMessageInterval, RequestMessage, SetMessageInterval
from autopilot.protocols.message_requests import (SENSORS, STREAMS, MessageSource, VehicleStatus,  # noqa: F401
                                                  euler_zyx, mission_current, timesync_reply)
from contract.ports import API_LOCAL_PORT_BASE, API_PORT_BASE, GCS_PORT, HOST, VEHICLE_PORT_BASE
from contract.signing import UNSIGNED_ALLOWED, LinkSigning

COMP_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
ACCEPTED_TARGET_COMPONENTS = (0, COMP_ID, mavlink.MAV_COMP_ID_MISSIONPLANNER)  # as PX4's CHECK_SYSID_COMPID_MISSION
MAX_PEERS = 8  # GCS addresses remembered for telemetry
MISSION_MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                              "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                              "MISSION_SET_CURRENT"})
PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
COMMAND_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE"})
STATUSTEXT_LEN = 50  # characters of one STATUSTEXT (common.xml)
API = "api"  # the tag of an address heard on the API socket
# unsigned while signing is on: these are answered with a refusal, every other one is dropped
ANSWERED_WHEN_UNSIGNED = COMMAND_MESSAGES | {"PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
                                             "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT"}
POLL_MAX_DATAGRAMS = 64  # datagrams read per poll (one poll per 10 ms formation step)
POLL_MAX_BYTES = 16_384  # bytes read per poll
POLL_MAX_FRAMES = 128  # MAVLink frames handled per poll
DATAGRAM_MAX_BYTES = 2_048  # bytes parsed of one datagram (a MAVLink 2 frame is at most 280 bytes)
UNSIGNED_REPLIES_PER_POLL = 2  # refusals answered to unsigned senders per poll (the rest: dropped, counted)
LOG_FIRST = 5  # bad-input events logged one line each per window; the others are counted
LOG_SUMMARY_S = 10.0  # s of link time: the window (one summary line of the counted ones at its end)


class GcsLink:
    """UDP MAVLink link of autopilot ``instance`` (0, 1) with system id ``sysid``.

    bind: local (host, port), default ("127.0.0.1", 18570 + instance); port 0 picks a free one
    (see :attr:`address`). gcs: where telemetry goes, default ("127.0.0.1", 14550). home: (lat,
    lon [rad], alt [m]) for GLOBAL_POSITION_INT (None: that message is not sent). log:
    ``callable(str)`` for the log lines (default: stderr with the ``[autopilot i]`` prefix).
    signing_key: 32 bytes (``contract.signing.read_key_file``) turns MAVLink 2 signing on
    (None: off, every frame accepted); signing_link_id: the link id this end signs with;
    clock: Unix time [s] for the signing timestamps (the only wall-clock use of the link).
    """

    def __init__(self, instance: int, sysid: int, param_server, mission_protocol, commands, bind=None,
                 gcs=(HOST, GCS_PORT), *, home=None, log=None, signing_key: bytes | None = None,
                 signing_link_id: int = 0, clock=time.time, api=None):
        self.instance = int(instance)
        self.sysid = int(sysid)
        self.params = param_server
        self.missions = mission_protocol
        self.commands = commands
        self.home = None if home is None else tuple(float(h) for h in home)
        self.gcs = (str(gcs[0]), int(gcs[1]))
        self._log_fn = log
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(tuple(bind) if bind is not None else (HOST, VEHICLE_PORT_BASE + self.instance))
        except OSError as e:
            self._sock.close()
            raise OSError(f"[autopilot {self.instance}] cannot bind the GCS link to {bind}: {e}") from None
        self._sock.setblocking(False)
        self.address = self._sock.getsockname()
        self._api_sock, self.api_target, self.api_address = None, None, None
        if api is True:
            api = ((HOST, API_LOCAL_PORT_BASE + self.instance), (HOST, API_PORT_BASE + self.instance))
        if api is not None:
            self._api_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self._api_sock.bind(tuple(api[0]))
            except OSError as e:  # as a PX4 mavlink instance that cannot start: the GCS link goes on
                self._api_sock.close()
                self._api_sock = None
                self.log(f"API link not started: cannot bind {api[0][0]}:{api[0][1]} ({e}); the GCS link serves alone")
            else:
                self._api_sock.setblocking(False)
                self.api_address = self._api_sock.getsockname()
                self.api_target = (str(api[1][0]), int(api[1][1]), API)
        self.source = MessageSource(self.sysid, self.home)
        self.last_status: VehicleStatus | None = None
        self.commands.can_send = lambda msg_id: self.source.available(msg_id, self.last_status)
        self._mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=COMP_ID)
        self.signing = None if signing_key is None else LinkSigning(signing_key, signing_link_id, clock)
        if self.signing is not None:
            self.signing.attach(self._mav)
        self._peers: list = []  # GCS addresses heard from, most recent last
        self._addr_of: dict = {}  # (sysid, compid) -> address
        self._interval = {k: v[1] for k, v in STREAMS.items()}  # message id -> interval [us] (-1 off)
        self._due = {k: 0 for k in STREAMS}
        self._text_id = 0
        self.counters = {"received": 0, "dropped": 0, "sent": 0, "refused_unsigned": 0, "deferred_polls": 0}
        self.bad_input: Counter = Counter()  # kind -> count, over the link's life
        self._bad_pending: Counter = Counter()  # since the last summary line
        self._bad_logged = 0
        self._summary_t = None
        self._unsigned_replies = 0

    # --- plumbing ---
    def log(self, text: str) -> None:
        if self._log_fn is not None:
            self._log_fn(f"[autopilot {self.instance}] {text}")
        else:
            print(f"[autopilot {self.instance}] {text}", file=sys.stderr, flush=True)

    def _send(self, msg, addr) -> None:
        """Send ``msg`` to ``addr`` ((host, port): the GCS socket; (host, port, "api"): the API
        socket); a STATUSTEXT over 50 characters goes as chunks."""
        if msg.get_type() == "STATUSTEXT" and len(_text_bytes(msg.text)) > STATUSTEXT_LEN and not msg.id:
            for chunk in self._chunks(msg.severity, _text_bytes(msg.text)):
                self._send(chunk, addr)
            return
        if self.signing is not None:
            self.signing.tick()
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        sock = self._sock
        if len(addr) == 3:
            sock, addr = self._api_sock, addr[:2]
        try:
            sock.sendto(buf, addr)
            self.counters["sent"] += 1
        except OSError as e:
            self.log(f"send {msg.get_type()} to {addr} failed: {e}")

    def _destinations(self) -> list:
        fixed = [self.gcs] + ([self.api_target] if self.api_target is not None else [])
        return fixed + [p for p in self._peers if p not in fixed]

    def broadcast(self, msg) -> None:
        """Send ``msg`` to the configured GCS and every GCS address heard from."""
        for addr in self._destinations():
            self._send(msg, addr)

    def _drain_logs(self) -> None:
        for core in (self.missions, self.params, self.commands):
            for line in core.take_log():
                self.log(line)

    def _bad(self, kind: str, detail: str) -> None:
        """One piece of bad input: counted; logged in full only for the first LOG_FIRST of a
        LOG_SUMMARY_S window (the rest of the window: one summary line with the counts)."""
        self.counters["dropped"] += 1
        self.bad_input[kind] += 1
        if self._bad_logged < LOG_FIRST:
            self._bad_logged += 1
            more = f"; more bad input in the next {LOG_SUMMARY_S:g} s is only counted" \
                if self._bad_logged == LOG_FIRST else ""
            self.log(f"dropped {detail}{more}")
        else:
            self._bad_pending[kind] += 1

    def _summarise_bad(self, t: int) -> None:
        if self._summary_t is None or t < self._summary_t:  # first poll; or sim time restarted (lockstep)
            self._summary_t = t
        if t - self._summary_t < LOG_SUMMARY_S * 1e6:
            return
        if self._bad_pending:
            kinds = ", ".join(f"{k} {n}" for k, n in sorted(self._bad_pending.items()))
            self.log(f"dropped {sum(self._bad_pending.values())} more bad inputs in the last "
                     f"{(t - self._summary_t) * 1e-6:.0f} s ({kinds})")
        self._bad_pending.clear()
        self._bad_logged = 0
        self._summary_t = t

    # --- receiving ---
    def poll(self, t_usec: int) -> list:
        """Read and handle the pending datagrams, within the poll budget, at simulation time
        ``t_usec``; returns the actions."""
        t = int(t_usec)
        actions: list = []
        budget = {"bytes": POLL_MAX_BYTES, "frames": POLL_MAX_FRAMES}
        self._unsigned_replies = 0
        if self.signing is not None:
            self.signing.tick()
        socks = [(self._sock, None)] + ([(self._api_sock, API)] if self._api_sock is not None else [])
        for _ in range(POLL_MAX_DATAGRAMS):
            if budget["bytes"] <= 0 or budget["frames"] <= 0 or not socks:
                break
            sock, tag = socks[0]
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                socks.pop(0)  # this socket is empty: the next one
                continue
            except ConnectionError:  # an ICMP error of an earlier send on some systems
                continue
            budget["bytes"] -= len(data)
            self._datagram(data, addr if tag is None else (addr[0], addr[1], tag), t, actions, budget)
        else:
            self.counters["deferred_polls"] += 1  # datagrams may be left for the next poll
        for reply in self.missions.tick(t):
            self._send(reply, self._mission_destination(reply))
        for origin, reply in self.params.tick(t):
            self._send(reply, origin)
        self._summarise_bad(t)
        self._drain_logs()
        return actions

    def _mission_destination(self, reply):
        if self.missions.partner_origin is not None:
            return self.missions.partner_origin
        return self._addr_of.get((getattr(reply, "target_system", 0), getattr(reply, "target_component", 0)), self.gcs)

    def _parser(self):
        if self.signing is not None:
            return self.signing.parser()
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _datagram(self, data: bytes, addr, t: int, actions: list, budget: dict) -> None:
        if len(data) > DATAGRAM_MAX_BYTES:
            self._bad("oversize", f"{len(data) - DATAGRAM_MAX_BYTES} bytes of a {len(data)}-byte datagram from {addr} "
                                  f"(parsed: the first {DATAGRAM_MAX_BYTES})")
            data = data[:DATAGRAM_MAX_BYTES]
        parser = self._parser()
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed frames even when robust
            self._bad("malformed", f"a datagram of {len(data)} bytes from {addr}: {e}")
            return
        for k, m in enumerate(msgs):
            if budget["frames"] <= 0:
                self._bad("over budget", f"{len(msgs) - k} frames of a datagram from {addr}: "
                                         f"{POLL_MAX_FRAMES} frames per poll")
                return
            budget["frames"] -= 1
            kind = m.get_type()
            if kind == "BAD_DATA":
                reason = getattr(m, "reason", "bad data")
                self._bad("signature" if reason == "Invalid signature" else "crc" if "CRC" in reason else "bad data",
                          f"{len(m.get_msgbuf())} bytes from {addr}: {reason}")
                continue
            if kind.startswith("UNKNOWN"):
                self._bad("unknown id", f"message id {m.get_msgId()} from {addr}: not in common.xml")
                continue
            self.counters["received"] += 1
            try:
                self._dispatch(m, addr, t, actions)
            except Exception as e:  # one message's error costs no other message of the poll
                self.log(f"{kind} from {addr} not handled: {type(e).__name__}: {e}")
        if parser.buf_len() > 0:
            self._bad("truncated", f"a truncated frame of {parser.buf_len()} bytes from {addr}")

    def _dispatch(self, m, addr, t: int, actions: list) -> None:
        target = getattr(m, "target_system", 0)
        if target not in (0, self.sysid):
            return  # another vehicle's
        if getattr(m, "target_component", 0) not in ACCEPTED_TARGET_COMPONENTS:
            return  # another component of ours (none exist)
        kind = m.get_type()
        authenticated = self.signing is None or m.get_signed()
        if not authenticated:
            if m.get_msgId() in UNSIGNED_ALLOWED:
                return  # RADIO_STATUS: taken unsigned, nothing to do with it
            self.counters["refused_unsigned"] += 1
            if kind not in ANSWERED_WHEN_UNSIGNED or self._unsigned_replies >= UNSIGNED_REPLIES_PER_POLL:
                self._bad("unsigned", f"unsigned {kind} from {addr} (MAVLink signing is on)")
                return
            self._unsigned_replies += 1
        else:
            if addr in self._peers:
                self._peers.remove(addr)
            self._peers = (self._peers + [addr])[-MAX_PEERS:]
            self._addr_of[(m.get_srcSystem(), m.get_srcComponent())] = addr
        replies: list = []
        if kind in MISSION_MESSAGES:
            replies = self.missions.handle(m, t, authenticated, addr)
            actions.extend(self.missions.take_actions())
            for origin, msg in self.missions.take_outbox():
                self._send(msg, origin)
        elif kind in PARAM_MESSAGES:
            replies = self.params.handle(m, t, authenticated, addr)
        elif kind in COMMAND_MESSAGES:
            replies, action = self.commands.handle(m, t, authenticated)
            if isinstance(action, SetMessageInterval):
                self._set_interval(action)
            elif isinstance(action, GetMessageInterval):
                replies.append(mavlink.MAVLink_message_interval_message(action.message_id,
                                                                        self._interval.get(action.message_id, 0)))
            elif isinstance(action, RequestMessage):
                msg = self.source.build(action.message_id, t, self.last_status)
                replies.extend(msg if isinstance(msg, list) else [] if msg is None else [msg])
            elif action is not None:
                actions.append(action)
        elif kind == "TIMESYNC":
            reply = timesync_reply(m, t)
            replies = [] if reply is None else [reply]
        for r in replies:
            self._send(r, addr)
        if not authenticated:  # the cores' reasons for an unsigned sender: rate-limited as bad input
            for core in (self.missions, self.params, self.commands):
                for line in core.take_log():
                    self._bad("unsigned", f"{line} [{addr}]")

    def _set_interval(self, a: SetMessageInterval) -> None:
        self._interval[a.message_id] = STREAMS[a.message_id][1] if a.interval_us == 0 else a.interval_us
        self._due[a.message_id] = 0
        self.log(f"{STREAMS[a.message_id][0]} interval set to {self._interval[a.message_id]} us")

    # --- sending ---
    def send_telemetry(self, t_usec: int, status: VehicleStatus) -> None:
        """Stream the telemetry that is due at simulation time ``t_usec`` [us]."""
        t = int(t_usec)
        self.last_status = status
        for msg_id, interval in self._interval.items():
            if interval <= 0 or t < self._due[msg_id]:
                continue
            due = self._due[msg_id] + interval
            self._due[msg_id] = due if due > t else t + interval  # keep the phase unless far behind
            msg = self.source.build(msg_id, t, status)
            for m in (msg if isinstance(msg, list) else [] if msg is None else [msg]):
                self.broadcast(m)

    def set_home(self, home, t_usec: int = 0) -> None:
        """A new home (lat, lon [rad], alt [m]): HOME_POSITION at once (PX4: on change)."""
        self.home = tuple(float(h) for h in home)
        self.source.home = self.home
        self.broadcast(self.source.home_position(t_usec))

    @staticmethod
    def _mission_current_msg(seq: int, total: int, state: int, mode: str = "AUTO.MISSION"):
        return mission_current(seq, total, state, mode)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to the GCS; texts over 50 characters go as chunks (id, chunk_seq; common.xml)."""
        raw = text.encode("ascii", "replace")
        for m in self._chunks(severity, raw):
            self.broadcast(m)

    def _chunks(self, severity: int, raw: bytes) -> list:
        """STATUSTEXT messages of ``raw``: one if it fits, else chunks with one new id."""
        if len(raw) <= STATUSTEXT_LEN:
            return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
        self._text_id = self._text_id % 65535 + 1
        chunks = [raw[k:k + STATUSTEXT_LEN] for k in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # the last chunk must be shorter than 50 (a NUL ends the text)
        return [mavlink.MAVLink_statustext_message(severity, c, self._text_id, k) for k, c in enumerate(chunks)]

    def mission_current(self, seq: int, total: int | None = None, state: int = mavlink.MISSION_STATE_ACTIVE) -> None:
        """MISSION_CURRENT now (on a change of the current item; it is also streamed at 1 Hz)."""
        self.missions.set_current(seq)
        n = len(self.missions.items) if total is None else total
        self.broadcast(self._mission_current_msg(seq, n, state))

    def mission_item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED for waypoint item ``seq``."""
        self.broadcast(mavlink.MAVLink_mission_item_reached_message(int(seq)))

    def send_to_gcs(self, msg) -> None:
        """Any other message to the GCS (e.g. a COMMAND_ACK the node completes later)."""
        self.broadcast(msg)

    def close(self) -> None:
        self._sock.close()
        if self._api_sock is not None:
            self._api_sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _text_bytes(text) -> bytes:
    return text if isinstance(text, bytes) else str(text).encode("ascii", "replace")
