"""How a parameter's value travels in PARAM_VALUE / PARAM_SET's float field (both ends use this).

PX4 encodes bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, mavlink.io
services/parameter.html#parameter-encoding): an INT32 parameter's 4 bytes are copied into the
float field, a REAL32 one is the float itself. The vehicle says so in AUTOPILOT_VERSION.
"""
from __future__ import annotations

import struct

MAV_PARAM_TYPE_INT32 = 6  # common.xml MAV_PARAM_TYPE
MAV_PARAM_TYPE_REAL32 = 9
INT32_MIN, INT32_MAX = -2 ** 31, 2 ** 31 - 1


def encode(value: float, param_type: int) -> float:
    """The float to put in param_value for ``value`` of ``param_type`` (INT32 or REAL32)."""
    if param_type == MAV_PARAM_TYPE_INT32:
        v = int(round(value))
        if not INT32_MIN <= v <= INT32_MAX:
            raise ValueError(f"{value!r} does not fit INT32")
        return struct.unpack("<f", struct.pack("<i", v))[0]
    return float(value)


def decode(wire: float, param_type: int) -> float:
    """The value a param_value of ``param_type`` stands for (INT32: its bytes; else the float)."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)
