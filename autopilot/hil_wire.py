"""MAVLink 2 wire format of the autopilot's HIL link, fast path: HIL_SENSOR and HIL_GPS in,
HIL_ACTUATOR_CONTROLS out, 500 times a second.

pymavlink's generic parser and packer cost ~17 us and ~24 us per message in Python; these cost
a few. Everything is taken from pymavlink's generated classes (message id, CRC extra, wire
struct), so nothing about the messages is typed twice; frames are MAVLink 2 (0xFD), unsigned,
trailing zero bytes of the payload trimmed as the protocol requires (byte-identical to
``MAVLink_message.pack``; ``tests/unit/test_hil_wire.py``). Any other frame (COMMAND_ACK, a
signed or MAVLink 1 frame, garbage) goes to a pymavlink parser in stream order, which reports
bad data and resynchronises as before.

(``simulator/hil_server.py`` has the simulator's side of the same protocol; the two packages
may not import each other.)
"""
from __future__ import annotations

import os
import struct

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

STX_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")  # stx, len, incompat, compat, seq, sysid, compid, msgid (24 bit)
HEADER_LEN, CRC_LEN = 10, 2
_CRC = struct.Struct("<H")
SENSOR = mavlink.MAVLink_hil_sensor_message
GPS = mavlink.MAVLink_hil_gps_message
CONTROLS = mavlink.MAVLink_hil_actuator_controls_message
FAST_IN = {SENSOR.id: SENSOR, GPS.id: GPS}
# HIL_SENSOR's wire order: time_usec (u64), the 13 float32 values xacc .. temperature in the
# order of autopilot.hil_decode (common.xml order), fields_updated (u32), id (u8)
SENSOR_VALUES_OFFSET = 8
_SENSOR_TAIL = struct.Struct("<IB")
_CONTROLS_HEAD = struct.Struct("<QQ")  # time_usec, flags; then controls float32[16], mode u8
# the values' field names in wire order (the order of autopilot.hil_decode): HIL_SENSOR xacc ..
# temperature, HIL_GPS lat .. satellites_visible
SENSOR_FIELDS = tuple(SENSOR.ordered_fieldnames[1:14])
GPS_FIELDS = tuple(GPS.ordered_fieldnames[1:13])
assert SENSOR_FIELDS[0] == "xacc" and SENSOR_FIELDS[-1] == "temperature" and GPS_FIELDS[-1] == "satellites_visible"
assert CONTROLS.unpacker.format == "<QQ16fB"


class HilFrames:
    """Splits the bytes of the HIL link into messages, in stream order.

    ``feed(data)`` returns a list whose items are either ``(msgid, payload)`` for HIL_SENSOR
    and HIL_GPS (payload: the full-length wire payload, zero-extended) or pymavlink message
    objects for everything else (``BAD_DATA`` included). A frame split across reads waits for
    its rest."""

    def __init__(self):
        self._pending = b""
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def _slow(self, data: bytes) -> list:
        return list(self.parser.parse_buffer(data) or [])

    def feed(self, data: bytes) -> list:
        buf = self._pending + data if self._pending else data
        self._pending = b""
        if len(self.parser.buf) > self.parser.buf_index:  # pymavlink holds a partial frame: it goes on
            return self._slow(buf)
        out, i, n = [], 0, len(buf)
        while i < n:
            if buf[i] != STX_V2 or n - i < HEADER_LEN:
                if buf[i] == STX_V2:  # a header split across reads
                    self._pending = buf[i:]
                    return out
                out += self._slow(buf[i:])  # not a MAVLink 2 frame start: pymavlink resyncs
                return out
            length, incompat = buf[i + 1], buf[i + 2]
            msgid = buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16
            end = i + HEADER_LEN + length + CRC_LEN
            cls = FAST_IN.get(msgid)
            if cls is None or incompat != 0 or length > cls.unpacker.size:
                if end > n:
                    out += self._slow(buf[i:])
                    return out
                out += self._slow(buf[i:end])  # another message: pymavlink decodes it
                i = end
                continue
            if end > n:
                self._pending = buf[i:]
                return out
            crc = x25crc(buf[i + 1:i + HEADER_LEN + length])
            crc.accumulate(bytes((cls.crc_extra,)))
            if crc.crc != _CRC.unpack_from(buf, end - CRC_LEN)[0]:
                out += self._slow(buf[i:])  # corrupted: pymavlink reports it and rescans
                return out
            payload = buf[i + HEADER_LEN:i + HEADER_LEN + length]
            if length < cls.unpacker.size:
                payload += bytes(cls.unpacker.size - length)
            out.append((msgid, payload))
            i = end
        return out


def sensor_fields(payload: bytes) -> tuple[int, np.ndarray, int]:
    """HIL_SENSOR payload -> (time_usec, float32 values (13,) in hil_decode's order, fields_updated)."""
    t_usec = int.from_bytes(payload[0:8], "little")
    # a writable copy: a read-only array is another numba signature than the runner's (a compile)
    values = np.frombuffer(payload, dtype="<f4", count=13, offset=SENSOR_VALUES_OFFSET).copy()
    fields_updated, _ = _SENSOR_TAIL.unpack_from(payload, SENSOR_VALUES_OFFSET + 52)
    return t_usec, values, fields_updated


def gps_fields(payload: bytes) -> tuple[int, tuple]:
    """HIL_GPS payload -> (time_usec, the values in hil_decode.decode_hil_gps's order)."""
    v = GPS.unpacker.unpack(payload)
    return v[0], v[1:13]  # lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, satellites_visible


class Framer:
    """MAVLink 2 frames of one sender (unsigned, trailing zero bytes of the payload trimmed)."""

    def __init__(self, sysid: int, compid: int):
        self.sysid, self.compid, self.seq = sysid, compid, 0

    def frame(self, cls, payload: bytes) -> bytes:
        body = payload.rstrip(b"\0") or b"\0"
        head = HEADER.pack(STX_V2, len(body), 0, 0, self.seq, self.sysid, self.compid, cls.id & 0xFFFF, cls.id >> 16)
        self.seq = (self.seq + 1) & 0xFF
        crc = x25crc(head[1:] + body)
        crc.accumulate(bytes((cls.crc_extra,)))
        return head + body + _CRC.pack(crc.crc)

    def actuator_controls(self, time_usec: int, controls: np.ndarray, flags: int, mode: int) -> bytes:
        """HIL_ACTUATOR_CONTROLS with ``controls`` (16,) float32."""
        payload = _CONTROLS_HEAD.pack(time_usec, flags) + controls.astype("<f4", copy=False).tobytes() \
            + bytes((mode,))
        return self.frame(CONTROLS, payload)
