"""The simulator's side of one MAVLink HIL link (TCP, MAVLink 2): framing of what it sends
(byte-identical to pymavlink's pack), parsing of what it receives (a fast path for
HIL_ACTUATOR_CONTROLS, pymavlink for everything else, resynchronising after bad bytes), and
the run's end as an exception with an exit code. The lockstep around it is
``simulator/hil_server.py``; the autopilot's side is ``autopilot/hil_wire.py`` (the two
packages may not import each other).
"""
from __future__ import annotations

import os
import select
import socket
import struct
import sys
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

from simulator.hil_codec import encode_hil_gps  # noqa: E402

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_START, EXIT_LINK, EXIT_PLANT = 0, 1, 2, 3, 4, 5
SIM_COMPID = mavlink.MAV_COMP_ID_USER1  # 25: the simulated hardware
MAX_BAD_DATA_LINES = 10  # bad-data log lines per link; later ones are only counted
RECV_BYTES = 65536
MAGIC = (0xFD, 0xFE)  # MAVLink 2, MAVLink 1 frame starts
STALL_S = 0.05  # s, a partial frame held this long while its link is quiet is a false start


def log(msg: str) -> None:
    print(f"[simulator] {msg}", file=sys.stderr, flush=True)


class RunEnd(Exception):
    """Ends the run with an exit code and a reason (a line for people)."""

    def __init__(self, code: int, reason: str):
        super().__init__(reason)
        self.code, self.reason = code, reason


# ---------------------------------------------------------------------- MAVLink 2 framing
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_U64 = struct.Struct("<Q")
_SENSOR_TAIL = struct.Struct("<IB")  # fields_updated, id
_GPS = struct.Struct("<QiiiHHHhhhHBBBH")
_CRC = struct.Struct("<H")


class Framer:
    """MAVLink 2 frames of one sender, byte-identical to pymavlink's ``MAVLink_message.pack``
    (unsigned, incompat/compat flags 0, trailing zero bytes of the payload trimmed)."""

    def __init__(self, sysid: int, compid: int):
        self.sysid, self.compid, self.seq = sysid, compid, 0

    def frame(self, msg_class, payload: bytes) -> bytes:
        body = payload.rstrip(b"\0") or b"\0"
        mid = msg_class.id
        head = _V2_HEADER.pack(0xFD, len(body), 0, 0, self.seq, self.sysid, self.compid, mid & 0xFFFF, mid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        crc = x25crc(head[1:] + body + bytes((msg_class.crc_extra,))).crc
        return head + body + _CRC.pack(crc)


def sensor_payload(time_usec: int, values: np.ndarray, fields_updated: int) -> bytes:
    """HIL_SENSOR payload from ``hil_codec`` values (13,) float32 (id 0: the first instance)."""
    return _U64.pack(time_usec) + values.tobytes() + _SENSOR_TAIL.pack(fields_updated, 0)


def controls_to_speeds(controls_1, controls_2, omega_max: float, out: np.ndarray) -> None:
    """Both vehicles' HIL_ACTUATOR_CONTROLS.controls -> rotor speed commands ``out`` (2, 8)
    [rad/s]: ``hil_codec.decode_actuator_controls`` (clip to [0, 1], times omega_max) in one call."""
    c = np.array((controls_1[:8], controls_2[:8]), dtype=np.float64)  # lists (pymavlink) or tuples (Reply)
    np.clip(c, 0.0, 1.0, out=c)
    np.multiply(c, omega_max, out=out)


def gps_payload(frame) -> bytes:
    """HIL_GPS payload (``hil_codec.encode_hil_gps`` values; id 0, yaw 0 = not available)."""
    t, g = encode_hil_gps(frame)
    lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix, sats = (int(c) for c in g)
    return _GPS.pack(t, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix, sats, 0, 0)


CONTROLS_ID = mavlink.MAVLink_hil_actuator_controls_message.id  # 93 (< 256: one byte of the msgid)
_CONTROLS = mavlink.MAVLink_hil_actuator_controls_message.unpacker  # <QQ16fB: time_usec, flags, controls, mode
_CONTROLS_CRC_EXTRA = bytes((mavlink.MAVLink_hil_actuator_controls_message.crc_extra,))


@dataclass(slots=True)
class Reply:
    """A HIL_ACTUATOR_CONTROLS decoded on the fast path (the fields ``_drain`` reads)."""

    time_usec: int
    flags: int
    controls: tuple  # 16 floats (float32 values), 0..1 per motor
    mode: int


# ---------------------------------------------------------------------- one vehicle's link
class Link:
    """The TCP connection of vehicle ``index`` (0, 1): parser, inbox, what the vehicle asked for."""

    def __init__(self, index: int, sock: socket.socket, peer, timeout_s: float):
        self.index, self.sock, self.peer, self.timeout_s = index, sock, peer, timeout_s
        self.name = f"vehicle {index + 1} (port {sock.getsockname()[1]})"
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.framer = Framer(index + 1, SIM_COMPID)
        self.parser = self._new_parser()
        self.inbox: deque = deque()
        self.ready = False  # an armed HEARTBEAT seen
        self.state_every = 0  # send HIL_STATE_QUATERNION every n steps (0: not asked)
        self.bad_events = self.bad_bytes = self.bad_lines = 0
        self.notes: dict = {}  # kind of dropped input -> count

    @staticmethod
    def _new_parser():
        p = mavlink.MAVLink(None)
        p.robust_parsing = True  # bad bytes come back as BAD_DATA instead of raising
        return p

    def send(self, data: bytes) -> None:
        """Write ``data`` (non-blocking socket; waits up to the link timeout if the peer's
        buffer is full)."""
        try:
            n = self.sock.send(data)
            if n == len(data):
                return
            view = memoryview(data)[n:]
            deadline = time.monotonic() + self.timeout_s
            while view:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RunEnd(EXIT_LINK, f"{self.name}: the autopilot read nothing for "
                                            f"{self.timeout_s:g} s (send buffer full)")
                select.select([], [self.sock], [], left)
                try:
                    view = view[self.sock.send(view):]
                except BlockingIOError:
                    pass
        except OSError as e:
            raise RunEnd(EXIT_LINK, f"{self.name}: link lost while sending ({e.strerror or e})") from None

    def receive(self) -> bool:
        """Read what is there, parse it into ``inbox`` (True if bytes came); raises RunEnd when
        the peer closed."""
        try:
            data = self.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return False
        except ConnectionResetError:
            raise RunEnd(EXIT_LINK, f"{self.name}: the autopilot closed the HIL link (connection reset)") from None
        except OSError as e:
            raise RunEnd(EXIT_LINK, f"{self.name}: link lost ({e.strerror or e})") from None
        if not data:
            raise RunEnd(EXIT_LINK, f"{self.name}: the autopilot closed the HIL link")
        if data[0] == 0xFD and not self.holds_partial_frame():
            data = self._fast_replies(data)
        if data:
            self._parse(data)
        return True

    def _fast_replies(self, data: bytes) -> bytes:
        """Decode the leading whole, valid, unsigned MAVLink 2 HIL_ACTUATOR_CONTROLS frames of
        ``data`` straight into ``inbox`` (pymavlink's parser costs ~17 us a message, this ~3);
        returns the bytes from the first other frame on, for ``_parse``."""
        i, n = 0, len(data)
        while n - i >= 12 and data[i] == 0xFD and data[i + 2] == 0:
            length = data[i + 1]
            end = i + 12 + length
            if data[i + 7] != CONTROLS_ID or data[i + 8] or data[i + 9] or length > _CONTROLS.size or end > n:
                break
            crc = x25crc(data[i + 1:i + 10 + length])
            crc.accumulate(_CONTROLS_CRC_EXTRA)
            if crc.crc != _CRC.unpack_from(data, end - 2)[0]:
                break
            payload = data[i + 10:i + 10 + length]
            v = _CONTROLS.unpack(payload + bytes(_CONTROLS.size - length))
            self.inbox.append(Reply(v[0], v[1], v[2:18], v[18]))
            i = end
        return data[i:]

    def _parse(self, data: bytes) -> None:
        """Feed received bytes to the pymavlink parser; good messages go to ``inbox``."""
        dropped = [0, 0, ""]  # pieces, bytes, first reason
        while data:
            m = self.parser.parse_char(data)
            data = b""
            while m is not None:
                tp = type(m)
                if tp is mavlink.MAVLink_bad_data or tp is mavlink.MAVLink_unknown:
                    # an unknown message id is not CRC-checked: as likely noise as a real frame
                    raw = bytes(m.data)
                    rescan = len(raw) > 1 and raw[0] in MAGIC
                    dropped[0] += 1
                    dropped[1] += 1 if rescan else len(raw)
                    dropped[2] = dropped[2] or (m.reason if tp is mavlink.MAVLink_bad_data else
                                                f"unknown message id {m.get_type()[8:]}")
                    if rescan:
                        # rescan from the byte after the (false or corrupted) frame start, so that
                        # real frames inside its claimed length are not lost
                        data = raw[1:] + self._unparsed()
                        self.parser = self._new_parser()
                        break
                else:
                    self.inbox.append(m)
                if not self.parser.buf:  # all consumed (pymavlink resets buf then): skip an empty call
                    break
                m = self.parser.parse_char(b"")
        if dropped[0]:
            self._bad(*dropped)

    def _unparsed(self) -> bytes:
        """Bytes the parser holds but has not decoded yet (pymavlink keeps them in buf)."""
        return bytes(self.parser.buf[self.parser.buf_index:])

    def holds_partial_frame(self) -> bool:
        return len(self.parser.buf) > self.parser.buf_index

    def resync_stalled(self) -> None:
        """A frame start that stays incomplete while the peer is quiet is taken as a false start
        (a real frame arrives in one piece within microseconds on TCP): drop its first byte and
        rescan, so that real frames inside its claimed length are read."""
        raw = self._unparsed()
        if raw:
            self._bad(1, 1, f"incomplete frame start stalled for {STALL_S * 1e3:g} ms ({len(raw)} bytes held)")
            self.parser = self._new_parser()
            self._parse(raw[1:])

    def _bad(self, pieces: int, n: int, reason: str) -> None:
        self.bad_events += pieces
        self.bad_bytes += n
        self.bad_lines += 1
        if self.bad_lines <= MAX_BAD_DATA_LINES:
            more = "; further bad data on this link is counted, not logged" \
                if self.bad_lines == MAX_BAD_DATA_LINES else ""
            log(f"{self.name}: dropped {n} bytes of bad data in {pieces} piece(s) (first: {reason}){more}")

    def note(self, key: str, msg: str, limit: int = 1) -> None:
        """Log ``msg`` for the first ``limit`` occurrences of ``key`` on this link."""
        n = self.notes.get(key, 0) + 1
        self.notes[key] = n
        if n <= limit:
            log(f"{self.name}: {msg}" + ("; further ones are only counted" if n == limit and limit > 1 else ""))

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
