"""The ground station's side of MAVLink: heartbeats, mission, command and parameter protocols,
and a telemetry snapshot, on one UDP socket (127.0.0.1:14550 by default, as PX4 SITL).

Vehicles (sitl.md): autopilot i has sysid i + 1, compid 1, sends from 127.0.0.1:18570 + i to
the GCS port and answers the address a GCS message came from. The client learns each vehicle's
address from its packets (before that it uses 127.0.0.1:18570 + sysid - 1), parses with
pymavlink's MAVLink 2 ``common`` dialect (one parser per peer address) and sends as sysid 255,
compid 190 (MAV_COMP_ID_MISSIONPLANNER), with its own HEARTBEAT (MAV_TYPE_GCS) at 1 Hz while it
is being polled.

Protocols (mavlink.io, services/mission.md, command.md, parameter.md):
* mission upload: MISSION_COUNT -> answer MISSION_REQUEST_INT (or the deprecated MISSION_REQUEST)
  with MISSION_ITEM_INT -> MISSION_ACK, whose MAV_MISSION_RESULT is returned; download:
  MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT / MISSION_ITEM_INT per item ->
  MISSION_ACK(ACCEPTED) from us; clear: MISSION_CLEAR_ALL -> MISSION_ACK. Timeouts and retries as
  the spec recommends ("Timeouts and Retries"): 1500 ms default, 250 ms for mission items,
  at most 5 retries; out-of-sequence messages are recoverable.
* COMMAND_LONG resent with confirmation + 1 until COMMAND_ACK (MAV_RESULT_IN_PROGRESS extends
  the wait); PARAM_SET / PARAM_REQUEST_READ answered by PARAM_VALUE.

MAVLink 2 signing (``signing_key``, ``contract.signing``): the client signs everything it sends
(link id ``signing_link_id``, default the process id modulo 256, so that two ground stations
with the same system/component ids are two streams) and takes from vehicles only frames that
carry a valid signature (RADIO_STATUS excepted, as the vehicles do); what it refused is
counted (:attr:`GroundStation.refused`) and named when a wait for a vehicle times out.
A PARAM_ERROR answer to PARAM_SET / PARAM_REQUEST_READ raises :class:`ParamRefused`.

Everything blocks in the calling thread (no background thread): each wait pumps the socket,
so telemetry stays current while a protocol runs. Errors raise :class:`GcsError` subclasses
whose message is one line naming the vehicle and what was missing.
"""
from __future__ import annotations

import math
import os
import socket
import time
from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from contract.hil import CMD_INJECT_FAILURE, FAILURE_SLOW, FAILURE_UNIT_SYSTEM_MOTOR
from contract.param_encoding import decode, encode
from contract.ports import GCS_PORT, HOST, VEHICLE_PORT_BASE
from contract.signing import UNSIGNED_ALLOWED, LinkSigning
from ground_station.missions.mission_io import MissionItem

GCS_HOST = HOST
GCS_SYSID = 255  # ground stations' customary system id
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
MISSION_TIMEOUT_S = 1.5  # mavlink.io mission protocol: default timeout before resending
MISSION_ITEM_TIMEOUT_S = 0.25  # mavlink.io mission protocol: timeout waiting for a mission item
MISSION_RETRIES = 5  # mavlink.io mission protocol: maximum retries
COMMAND_TIMEOUT_S = 1.0  # s before COMMAND_LONG is resent (QGC / MAVSDK use about 1 s)
RECV_BUFFER_BYTES = 4 << 20  # asked for the GCS socket (the kernel caps it at net.core.rmem_max)
COMMAND_RETRIES = 5
HEARTBEAT_PERIOD_S = 1.0  # GCS heartbeat rate 1 Hz (mavlink.io heartbeat service)
POLL_MAX_DATAGRAMS = 512  # datagrams read per poll() call (telemetry of two vehicles: ~70/s)
STATUSTEXT_KEEP = 20  # last STATUSTEXT lines kept per vehicle
SWING_VALUE_NAME = "SWING"  # NAMED_VALUE_FLOAT with the estimated swing angle [rad], if a vehicle sends it
MAV_CMD_INJECT_FAILURE = CMD_INJECT_FAILURE  # 420
FAILURE_TYPE_SLOW = FAILURE_SLOW  # 5
ARM_FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2 to force (common.xml)
PX4_CUSTOM_MAIN_MODE_AUTO = 4  # PX4 px4_custom_mode.h
PX4_CUSTOM_SUB_MODE_AUTO_MISSION = 4


class GcsError(RuntimeError):
    """A ground-station operation failed; the message is one line (vehicle, operation, reason)."""


class GcsTimeout(GcsError):
    """The peer did not answer within the timeout and retries."""


class ParamRefused(GcsError):
    """PARAM_ERROR from the vehicle (``error``: MAV_PARAM_ERROR)."""

    def __init__(self, msg: str, error: int):
        super().__init__(msg)
        self.error = error


class CommandFailed(GcsError):
    """COMMAND_ACK with a result other than MAV_RESULT_ACCEPTED."""

    def __init__(self, msg: str, result: int):
        super().__init__(msg)
        self.result = result


def enum_name(enum: str, value: int) -> str:
    """MAVLink enum entry name, e.g. enum_name('MAV_MISSION_RESULT', 3) -> 'MAV_MISSION_UNSUPPORTED'."""
    e = mavlink.enums.get(enum, {})
    return e[value].name if value in e else f"{enum}({value})"


def command_name(command: int) -> str:
    return enum_name("MAV_CMD", command)


@dataclass(frozen=True)
class MissionAck:
    """Outcome of a mission upload or clear: result (MAV_MISSION_RESULT), its name, and the item
    the vehicle answered last (the rejected one for a NACK; None if no item was sent)."""
    result: int
    name: str
    item: int | None = None

    @property
    def ok(self) -> bool:
        return self.result == mavlink.MAV_MISSION_ACCEPTED


@dataclass
class VehicleStatus:
    """Telemetry of one vehicle, as last received. Wall-clock times are time.monotonic() [s].

    position_ned / velocity_ned: (3,) [m], [m/s] from LOCAL_POSITION_NED (local NED about home);
    attitude_rpy: (3,) [rad] from ATTITUDE; mission_current: MISSION_CURRENT.seq (total and
    mission_state as sent); last_reached: MISSION_ITEM_REACHED.seq; statustext: (severity, text);
    swing_angle [rad]: NAMED_VALUE_FLOAT "SWING" if sent.
    """
    sysid: int
    address: tuple | None = None
    last_heartbeat: float | None = None
    heartbeats: int = 0
    vehicle_type: int | None = None
    autopilot: int | None = None
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    time_boot_ms: int | None = None
    position_ned: tuple | None = None
    velocity_ned: tuple | None = None
    attitude_rpy: tuple | None = None
    mission_current: int | None = None
    mission_total: int | None = None
    mission_state: int | None = None
    last_reached: int | None = None
    swing_angle: float | None = None
    statustext: list = field(default_factory=list)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def heartbeat_age(self, now: float | None = None) -> float:
        """Seconds since the last heartbeat (inf if none)."""
        if self.last_heartbeat is None:
            return math.inf
        return (time.monotonic() if now is None else now) - self.last_heartbeat


class GroundStation:
    """A MAVLink ground station on UDP ``host:port`` (port 0: any free port, see ``.port``).

    announce: send a HEARTBEAT each second to every vehicle :meth:`wait_heartbeat` waits for
    (default: when ``port`` is 0), so that vehicles streaming elsewhere answer this station too.

    signing_key: 32 bytes (``contract.signing.read_key_file``) to sign and check (None: off)."""

    def __init__(self, port: int = GCS_PORT, host: str = GCS_HOST, sysid: int = GCS_SYSID,
                 compid: int = GCS_COMPID, vehicle_host: str = "127.0.0.1",
                 vehicle_port_base: int = VEHICLE_PORT_BASE, heartbeat: bool = True,
                 signing_key: bytes | None = None, signing_link_id: int | None = None, announce: bool | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # room for a few seconds of two vehicles' telemetry between two reads (each small datagram
        # costs ~1 KiB of the buffer: Linux's default ~208 KiB fills in under a second at 4x real time)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise GcsError(f"cannot listen on UDP {host}:{port}: {e.strerror or e}") from None
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = None
        if signing_key is not None:
            self.signing = LinkSigning(signing_key, os.getpid() & 0xFF if signing_link_id is None else signing_link_id,
                                       time.time)
            self.signing.attach(self._mav)
        self.refused: Counter = Counter()  # "unsigned" / "signature": frames from peers not taken
        self._parsers: dict = {}
        self._vehicle_host, self._vehicle_port_base = vehicle_host, vehicle_port_base
        self._heartbeat = heartbeat
        self._last_hb_sent = -math.inf
        self._last_announce = -math.inf
        # a station not on the port the vehicles send to (port 0, a serving SITL's launcher)
        # announces itself to each vehicle it waits for: they answer every address they hear from
        self._announce = (port == 0) if announce is None else bool(announce)
        self.vehicles: dict[int, VehicleStatus] = {}
        self.tlog = None  # a client.tlog.TlogWriter: every packet sent and every one taken, as QGC logs them

    # --- lifetime ---
    def close(self) -> None:
        self.sock.close()
        if self.tlog is not None:
            self.tlog.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- transport ---
    def address(self, sysid: int) -> tuple:
        """Where messages to ``sysid`` go: the address it sends from, else 127.0.0.1:18570 + sysid - 1."""
        v = self.vehicles.get(sysid)
        if v is not None and v.address is not None:
            return v.address
        return (self._vehicle_host, self._vehicle_port_base + sysid - 1)

    def send(self, sysid: int, msg) -> None:
        """Encode ``msg`` (a pymavlink message object) and send it to vehicle ``sysid``."""
        if self.signing is not None:
            self.signing.tick()
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        try:
            self.sock.sendto(buf, self.address(sysid))
            if self.tlog is not None:
                self.tlog.write(buf)
        except OSError as e:
            raise GcsError(f"vehicle {sysid}: cannot send {msg.get_type()}: {e.strerror or e}") from None

    def announce(self, address: tuple) -> None:
        """One GCS HEARTBEAT to ``address`` (host, port): a vehicle that sends its telemetry
        elsewhere learns this station (it answers every address it hears from), as a ground
        station's "connect to" does."""
        if self.signing is not None:
            self.signing.tick()
        hb = self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                        mavlink.MAV_STATE_ACTIVE)
        buf = hb.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        try:
            self.sock.sendto(buf, (str(address[0]), int(address[1])))
            if self.tlog is not None:
                self.tlog.write(buf)
        except OSError as e:
            raise GcsError(f"announce to {address[0]}:{address[1]}: {e.strerror or e}") from None

    def _send_heartbeats(self, now: float) -> None:
        if not self._heartbeat or now - self._last_hb_sent < HEARTBEAT_PERIOD_S:
            return
        self._last_hb_sent = now
        hb = self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                        mavlink.MAV_STATE_ACTIVE)
        for sysid in list(self.vehicles):
            self.send(sysid, hb)

    def poll(self, timeout_s: float = 0.0) -> list:
        """Receive for up to ``timeout_s`` (returns as soon as something arrived); update the
        telemetry; return the messages received (pymavlink objects)."""
        import select
        now = time.monotonic()
        self._send_heartbeats(now)
        out = []
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        budget = POLL_MAX_DATAGRAMS
        while ready and budget > 0:
            budget -= 1
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except ConnectionResetError:  # ICMP port unreachable from a peer that went away
                continue
            parser = self._parsers.get(addr)
            if parser is None:
                if len(self._parsers) >= 64:  # peers come and go (and a flood may spoof many)
                    self._parsers.clear()
                parser = self._parsers[addr] = self.signing.parser() if self.signing else mavlink.MAVLink(None)
                parser.robust_parsing = True
            try:
                msgs = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                msgs = []
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if getattr(m, "reason", "") == "Invalid signature":
                        self.refused["signature"] += 1
                    continue
                if self.signing is not None and not m.get_signed() and m.get_msgId() not in UNSIGNED_ALLOWED:
                    self.refused["unsigned"] += 1
                    continue
                self._update(m, addr)
                out.append(m)
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf())
            ready, _, _ = select.select([self.sock], [], [], 0.0)
        return out

    def _update(self, m, addr) -> None:
        sysid = m.get_srcSystem()
        t = m.get_type()
        if m.get_srcComponent() != AUTOPILOT_COMPID or sysid == self._mav.srcSystem:
            return
        if t == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
            return  # another ground station
        v = self.vehicles.get(sysid)
        if v is None:
            if t != "HEARTBEAT":
                return  # a vehicle is known from its first heartbeat
            v = self.vehicles[sysid] = VehicleStatus(sysid)
        v.address = addr
        if t == "HEARTBEAT":
            v.last_heartbeat = time.monotonic()
            v.heartbeats += 1
            v.vehicle_type, v.autopilot = m.type, m.autopilot
            v.base_mode, v.custom_mode, v.system_status = m.base_mode, m.custom_mode, m.system_status
        elif t == "LOCAL_POSITION_NED":
            v.time_boot_ms = m.time_boot_ms
            v.position_ned, v.velocity_ned = (m.x, m.y, m.z), (m.vx, m.vy, m.vz)
        elif t == "ATTITUDE":
            v.attitude_rpy = (m.roll, m.pitch, m.yaw)
        elif t == "MISSION_CURRENT":
            v.mission_current = m.seq
            v.mission_total = getattr(m, "total", None)
            v.mission_state = getattr(m, "mission_state", None)
        elif t == "MISSION_ITEM_REACHED":
            v.last_reached = m.seq
        elif t == "STATUSTEXT":
            v.statustext.append((m.severity, m.text))
            del v.statustext[:-STATUSTEXT_KEEP]
        elif t == "NAMED_VALUE_FLOAT" and m.name == SWING_VALUE_NAME:
            v.swing_angle = m.value

    def _wait(self, sysid: int, match, timeout_s: float):
        """Pump until a message from ``sysid`` satisfies ``match(m)`` (returns it) or the timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            for m in self.poll(max(0.0, min(remaining, 0.05))):
                if m.get_srcSystem() == sysid and match(m):
                    return m
            if remaining <= 0:
                return None

    # --- heartbeats and status ---
    def wait_heartbeat(self, sysids, timeout_s: float = 5.0) -> None:
        """Wait until every vehicle in ``sysids`` has sent a heartbeat; GcsTimeout names the first missing."""
        sysids = [sysids] if isinstance(sysids, int) else list(sysids)
        deadline = time.monotonic() + timeout_s
        while True:
            missing = [s for s in sysids if s not in self.vehicles]
            if not missing:
                return
            now = time.monotonic()
            if self._announce and now - self._last_announce >= HEARTBEAT_PERIOD_S:
                self._last_announce = now  # the vehicles learn this station from it (PX4 does the same)
                for s in missing:
                    self.announce(self.address(s))
            if time.monotonic() >= deadline:
                raise GcsTimeout(f"vehicle {missing[0]}: no heartbeat within {timeout_s:g} s "
                                 f"(listening on UDP {GCS_HOST}:{self.port}){self._refusals()}")
            self.poll(0.05)

    def _refusals(self) -> str:
        """What signing refused, for a timeout's message ('' if nothing)."""
        if not self.refused:
            return ""
        hint = "the vehicle does not sign: is its --signing-key set?" if self.refused["unsigned"] else \
            "wrong key or replayed frames"
        return f"; refused {self.refused['unsigned']} unsigned and {self.refused['signature']} badly signed frames ({hint})"

    def status(self) -> dict:
        """{sysid: VehicleStatus} snapshot (copies) of all vehicles heard so far."""
        import copy
        return {s: copy.deepcopy(v) for s, v in sorted(self.vehicles.items())}

    # --- mission protocol ---
    def _mission_msg(self, sysid, m, types):
        return m.get_type() in types and getattr(m, "mission_type", 0) == mavlink.MAV_MISSION_TYPE_MISSION \
            and getattr(m, "target_system", self._mav.srcSystem) in (0, self._mav.srcSystem)

    def upload_mission(self, sysid: int, items, timeout_s: float = MISSION_TIMEOUT_S,
                       retries: int = MISSION_RETRIES) -> MissionAck:
        """Upload ``items`` (MissionItem, seq 0..n-1) to ``sysid``; returns the vehicle's MISSION_ACK.

        A NACK is returned (``ack.ok`` False, ``ack.item`` = the item answered last), not raised;
        no answer after ``retries`` resends of ``timeout_s`` each raises GcsTimeout.
        """
        items = list(items)
        for j, it in enumerate(items):
            if it.seq != j:
                raise GcsError(f"vehicle {sysid}: mission upload: item {j} has seq {it.seq}; expected {j}")
        count = self._mav.mission_count_encode(sysid, AUTOPILOT_COMPID, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        last_sent, tries, pending = None, 0, count
        self.send(sysid, count)
        while True:
            m = self._wait(sysid, lambda m: self._mission_msg(
                sysid, m, ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")), timeout_s)
            if m is None:
                tries += 1
                if tries > retries:
                    what = "MISSION_REQUEST_INT for item 0" if last_sent is None else \
                        f"MISSION_REQUEST_INT or MISSION_ACK after item {last_sent}"
                    raise GcsTimeout(f"vehicle {sysid}: mission upload: no {what} after {retries} retries "
                                     f"of {timeout_s:g} s")
                self.send(sysid, pending)  # resend what the vehicle has not answered
                continue
            if m.get_type() == "MISSION_ACK":
                return MissionAck(m.type, enum_name("MAV_MISSION_RESULT", m.type), last_sent)
            seq = m.seq
            if not 0 <= seq < len(items):
                self.send(sysid, self._mav.mission_ack_encode(sysid, AUTOPILOT_COMPID,
                                                              mavlink.MAV_MISSION_INVALID_SEQUENCE,
                                                              mavlink.MAV_MISSION_TYPE_MISSION))
                raise GcsError(f"vehicle {sysid}: mission upload: vehicle requested item {seq} of {len(items)}")
            it = items[seq]
            pending = self._mav.mission_item_int_encode(
                sysid, AUTOPILOT_COMPID, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x, it.y, it.z, mavlink.MAV_MISSION_TYPE_MISSION)
            if last_sent is None or seq > last_sent:
                tries = 0  # progress
            last_sent = seq
            self.send(sysid, pending)

    def download_mission(self, sysid: int, timeout_s: float = MISSION_TIMEOUT_S,
                         item_timeout_s: float = MISSION_ITEM_TIMEOUT_S,
                         retries: int = MISSION_RETRIES) -> list[MissionItem]:
        """Read the mission of ``sysid``; returns its items (MissionItem). GcsError on NACK or silence."""
        req = self._mav.mission_request_list_encode(sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_TYPE_MISSION)
        m = self._exchange(sysid, req, ("MISSION_COUNT", "MISSION_ACK"), timeout_s, retries,
                           "mission download: no MISSION_COUNT")
        if m.get_type() == "MISSION_ACK":
            raise GcsError(f"vehicle {sysid}: mission download refused: {enum_name('MAV_MISSION_RESULT', m.type)}")
        items = []
        for seq in range(m.count):
            req = self._mav.mission_request_int_encode(sysid, AUTOPILOT_COMPID, seq, mavlink.MAV_MISSION_TYPE_MISSION)
            r = self._exchange(sysid, req, ("MISSION_ITEM_INT", "MISSION_ACK"), item_timeout_s, retries,
                               f"mission download: no MISSION_ITEM_INT {seq}",
                               accept=lambda r, seq=seq: r.get_type() == "MISSION_ACK" or r.seq == seq)
            if r.get_type() == "MISSION_ACK":
                raise GcsError(f"vehicle {sysid}: mission download cancelled at item {seq}: "
                               f"{enum_name('MAV_MISSION_RESULT', r.type)}")
            try:
                items.append(MissionItem(r.seq, r.frame, r.command, r.param1, r.param2, r.param3, r.param4,
                                         r.x, r.y, r.z, r.autocontinue))
            except ValueError as e:
                self.send(sysid, self._mav.mission_ack_encode(sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_INVALID,
                                                              mavlink.MAV_MISSION_TYPE_MISSION))
                raise GcsError(f"vehicle {sysid}: mission download: item {seq}: {e}") from None
        self.send(sysid, self._mav.mission_ack_encode(sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_ACCEPTED,
                                                      mavlink.MAV_MISSION_TYPE_MISSION))
        return items

    def clear_mission(self, sysid: int, timeout_s: float = MISSION_TIMEOUT_S,
                      retries: int = MISSION_RETRIES) -> MissionAck:
        """MISSION_CLEAR_ALL; returns the vehicle's MISSION_ACK."""
        req = self._mav.mission_clear_all_encode(sysid, AUTOPILOT_COMPID, mavlink.MAV_MISSION_TYPE_MISSION)
        m = self._exchange(sysid, req, ("MISSION_ACK",), timeout_s, retries, "mission clear: no MISSION_ACK")
        return MissionAck(m.type, enum_name("MAV_MISSION_RESULT", m.type))

    def _exchange(self, sysid, msg, types, timeout_s, retries, what, accept=None):
        for _ in range(retries + 1):
            self.send(sysid, msg)
            m = self._wait(sysid, lambda m: self._mission_msg(sysid, m, types) and (accept is None or accept(m)),
                           timeout_s)
            if m is not None:
                return m
        raise GcsTimeout(f"vehicle {sysid}: {what} after {retries} retries of {timeout_s:g} s")

    # --- command protocol ---
    def command_long(self, sysid: int, command: int, params=(), timeout_s: float = COMMAND_TIMEOUT_S,
                     retries: int = COMMAND_RETRIES, compid: int = AUTOPILOT_COMPID) -> int:
        """COMMAND_LONG (params: up to 7 floats, missing ones 0) until COMMAND_ACK; returns MAV_RESULT.

        Resends with confirmation + 1 after each ``timeout_s``; MAV_RESULT_IN_PROGRESS restarts
        the wait. GcsTimeout if no final ACK after ``retries`` resends.
        """
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"command {command_name(command)}: {len(params)} params; at most 7")
        confirmation = 0
        while confirmation <= retries:
            self.send(sysid, self._mav.command_long_encode(sysid, compid, command, confirmation, *p))
            while True:
                ack = self._wait(sysid, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                                 and getattr(m, "target_system", 0) in (0, self._mav.srcSystem), timeout_s)
                if ack is None or ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                    break
            if ack is not None:
                return ack.result
            confirmation += 1
        raise GcsTimeout(f"vehicle {sysid}: {command_name(command)}: no COMMAND_ACK after {retries} retries "
                         f"of {timeout_s:g} s{self._refusals()}")

    def _command_checked(self, sysid, command, params, **kw) -> int:
        r = self.command_long(sysid, command, params, **kw)
        if r != mavlink.MAV_RESULT_ACCEPTED:
            raise CommandFailed(f"vehicle {sysid}: {command_name(command)}: {enum_name('MAV_RESULT', r)}", r)
        return r

    def arm(self, sysid: int, **kw) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1; CommandFailed unless accepted."""
        return self._command_checked(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), **kw)

    def disarm(self, sysid: int, force: bool = False, **kw) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0 (param2 = 21196 forces); CommandFailed unless accepted."""
        return self._command_checked(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                     (0.0, ARM_FORCE_MAGIC if force else 0.0), **kw)

    def mission_start(self, sysid: int, first_item: int = 0, last_item: int = 0, **kw) -> int:
        """MAV_CMD_MISSION_START (param1 first item, param2 last item); CommandFailed unless accepted."""
        return self._command_checked(sysid, mavlink.MAV_CMD_MISSION_START, (first_item, last_item), **kw)

    def set_mode(self, sysid: int, base_mode: int = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                 custom_main: int = PX4_CUSTOM_MAIN_MODE_AUTO, custom_sub: int = PX4_CUSTOM_SUB_MODE_AUTO_MISSION,
                 **kw) -> int:
        """MAV_CMD_DO_SET_MODE (default: PX4 AUTO.MISSION); CommandFailed unless accepted."""
        return self._command_checked(sysid, mavlink.MAV_CMD_DO_SET_MODE, (base_mode, custom_main, custom_sub), **kw)

    def inject_failure(self, sysid: int, motor: int, loss: float, at_s: float = 0.0, **kw) -> int:
        """MAV_CMD_INJECT_FAILURE (sitl.md): param1 101 (motor), param2 5 (slow), param3 motor 1..8
        (0 = all), param4 speed-loss fraction [0, 1], param5 activation time [s sim time] (0 = now)."""
        if not (isinstance(motor, int) and 0 <= motor <= 8):
            raise ValueError(f"motor {motor!r}: allowed 0 (all) or 1..8")
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss {loss!r}: allowed fraction in [0, 1]")
        if not (math.isfinite(at_s) and at_s >= 0.0):
            raise ValueError(f"activation time {at_s!r} s: allowed >= 0 (0 = now)")
        return self._command_checked(sysid, MAV_CMD_INJECT_FAILURE,
                                     (FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_SLOW, motor, loss, at_s), **kw)

    # --- parameter protocol ---
    def param_set(self, sysid: int, name: str, value: float, param_type: int | None = mavlink.MAV_PARAM_TYPE_REAL32,
                  timeout_s: float = MISSION_TIMEOUT_S, retries: int = MISSION_RETRIES) -> float:
        """PARAM_SET until the PARAM_VALUE echo; returns the value the vehicle reports (decoded by
        its type). ``param_type`` None: the vehicle's own type of ``name`` (read first; INT32 is
        sent bytewise, as PX4 expects); REAL32 (default): the number itself, which this vehicle
        also takes for an INT32 parameter."""
        if param_type is None:
            param_type = self.param_read(sysid, name, timeout_s, retries)[1]
        msg = self._mav.param_set_encode(sysid, AUTOPILOT_COMPID, _param_id(name), encode(value, param_type),
                                         param_type)
        return self._param_exchange(sysid, msg, name, timeout_s, retries, "PARAM_SET")[0]

    def param_get(self, sysid: int, name: str, timeout_s: float = MISSION_TIMEOUT_S,
                  retries: int = MISSION_RETRIES) -> float:
        """PARAM_REQUEST_READ by name; returns the value PARAM_VALUE carries (decoded by its type)."""
        return self.param_read(sysid, name, timeout_s, retries)[0]

    def param_read(self, sysid: int, name: str, timeout_s: float = MISSION_TIMEOUT_S,
                   retries: int = MISSION_RETRIES) -> tuple[float, int]:
        """PARAM_REQUEST_READ by name; returns (value, MAV_PARAM_TYPE)."""
        msg = self._mav.param_request_read_encode(sysid, AUTOPILOT_COMPID, _param_id(name), -1)
        return self._param_exchange(sysid, msg, name, timeout_s, retries, "PARAM_REQUEST_READ")

    def param_list(self, sysid: int, timeout_s: float = 10.0) -> dict[str, tuple[float, int]]:
        """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for any index missing when the
        list went quiet (as QGroundControl does); {name: (value, MAV_PARAM_TYPE)}."""
        self.send(sysid, self._mav.param_request_list_encode(sysid, AUTOPILOT_COMPID))
        got: dict[int, tuple[str, float, int]] = {}
        count = None
        deadline = time.monotonic() + timeout_s
        quiet_since = time.monotonic()
        while time.monotonic() < deadline:
            for m in self.poll(0.05):
                if m.get_srcSystem() == sysid and m.get_type() == "PARAM_VALUE":
                    count = m.param_count
                    got[m.param_index] = (m.param_id, decode(m.param_value, m.param_type), m.param_type)
                    quiet_since = time.monotonic()
            if count is not None and len(got) >= count:
                return {n: (v, t) for n, v, t in got.values()}
            if count is not None and time.monotonic() - quiet_since > 0.5:
                for k in [k for k in range(count) if k not in got][:10]:
                    self.send(sysid, self._mav.param_request_read_encode(sysid, AUTOPILOT_COMPID, b"", k))
                quiet_since = time.monotonic()
        raise GcsTimeout(f"vehicle {sysid}: parameter list incomplete after {timeout_s:g} s "
                         f"({len(got)} of {count if count is not None else '?'}){self._refusals()}")

    def _param_exchange(self, sysid, msg, name, timeout_s, retries, what) -> tuple[float, int]:
        for _ in range(retries + 1):
            self.send(sysid, msg)
            m = self._wait(sysid, lambda m: m.get_type() in ("PARAM_VALUE", "PARAM_ERROR") and m.param_id == name,
                           timeout_s)
            if m is not None and m.get_type() == "PARAM_ERROR":
                v = self.vehicles.get(sysid)
                why = f" ({v.statustext[-1][1]})" if v and v.statustext else ""
                raise ParamRefused(f"vehicle {sysid}: {what} {name} refused: "
                                   f"{enum_name('MAV_PARAM_ERROR', m.error)}{why}", m.error)
            if m is not None:
                return decode(m.param_value, m.param_type), m.param_type  # INT32: bytewise, as PX4
        raise GcsTimeout(f"vehicle {sysid}: {what} {name}: no PARAM_VALUE after {retries} retries of {timeout_s:g} s"
                         f"{self._refusals()}")


def _param_id(name: str) -> bytes:
    b = name.encode("ascii")
    if not 1 <= len(b) <= 16:
        raise ValueError(f"parameter name {name!r}: 1..16 ASCII characters")
    return b
