"""PX4's ULog file format, written as a stream: what our processes and the user's log tools
(pyulog, Flight Review, PlotJuggler) agree on.

Format (PX4 developer guide, "ULog File Format", version 1; little endian, packed, no implicit
alignment): a 16-byte header (magic ``ULog\\x01\\x12\\x35``, version 1, start time [us]), then
messages ``uint16 size, uint8 type, payload``. Definitions first: the flag bits 'B' (must be
the first message), formats 'F' (``name:type field;type[n] field;...``, the first field
``uint64_t timestamp`` [us]), infos 'I' and initial parameters 'P'. The first subscription 'A'
starts the data section: data 'D' (``uint16 msg_id`` then the packed fields), logged strings
'L' (``uint8 level`` as the ASCII digit '0' EMERG .. '7' DEBUG, ``uint64 timestamp``, text),
changed parameters 'P' and sync markers 'S'.

The writer takes a binary file object; every call writes whole messages, so a file flushed at
any point is a valid log up to that point (``flush`` after a step keeps what was flown).
"""
from __future__ import annotations

import struct
from typing import BinaryIO, Sequence

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))

# ULog type name -> struct code (PX4's table: sizes 1, 2, 4, 8; float 4, double 8, bool/char 1)
TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
         "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d",
         "bool": "?", "char": "c"}
# PX4 msg type (msg/*.msg) -> ULog type: PX4's msg files name float32/uint8, the logger's
# formats float/uint8_t (PX4's Tools/msg/px_generate_uorb_topic_files.py type map)
MSG_TYPES = {"float32": "float", "float64": "double", "bool": "bool", "char": "char", "int8": "int8_t",
             "uint8": "uint8_t", "int16": "int16_t", "uint16": "uint16_t", "int32": "int32_t", "uint32": "uint32_t",
             "int64": "int64_t", "uint64": "uint64_t"}
LEVELS = {"EMERG": 0, "ALERT": 1, "CRIT": 2, "ERR": 3, "WARNING": 4, "NOTICE": 5, "INFO": 6, "DEBUG": 7}


class ULogError(ValueError):
    """A format or a record that ULog cannot hold; the message names the field."""


def _field(spec: str) -> tuple[str, int, str]:
    """``"float[3] xyz"`` -> ("float", 3, "xyz"); count 0 for a scalar."""
    try:
        type_part, name = spec.split()
    except ValueError:
        raise ULogError(f"ULog field {spec!r}: expected '<type>[<n>] <name>'") from None
    count = 0
    if "[" in type_part:
        type_part, n = type_part[:-1].split("[")
        count = int(n)
        if count < 1:
            raise ULogError(f"ULog field {spec!r}: array length {count} must be >= 1")
    if type_part not in TYPES:
        raise ULogError(f"ULog field {spec!r}: type {type_part!r} not one of {sorted(TYPES)}")
    return type_part, count, name


def msg_fields(name: str, text: str) -> tuple[str, ...]:
    """The ULog fields of a message declared in PX4's msg syntax (``msg/*.msg``): one
    ``<type>[<n>] <name>  # [unit] comment`` per line; comment lines, blank lines and constants
    (``uint8 MODE_L1 = 0``) declare no field. ``name`` is for the error message only."""
    out = []
    for n, line in enumerate(text.splitlines(), start=1):
        code = line.split("#", 1)[0].strip()
        if not code or "=" in code:
            continue
        try:
            type_part, field = code.split()
        except ValueError:
            raise ULogError(f"msg {name!r} line {n}: {line.strip()!r}: expected '<type>[<n>] <name>'") from None
        base, _, count = type_part.partition("[")
        if base not in MSG_TYPES:
            raise ULogError(f"msg {name!r} line {n}: type {base!r} not one of {sorted(MSG_TYPES)}")
        out.append(f"{MSG_TYPES[base]}[{count} {field}" if count else f"{MSG_TYPES[base]} {field}")  # count: "3]"
    return tuple(out)


def msg_constants(text: str) -> dict[str, int | float]:
    """The constants of a message in PX4's msg syntax (``uint8 MODE_NONE = 255``) by name."""
    out: dict[str, int | float] = {}
    for line in text.splitlines():
        code = line.split("#", 1)[0].strip()
        if "=" in code:
            decl, value = (part.strip() for part in code.split("=", 1))
            kind, name = decl.split()
            out[name] = float(value) if kind.startswith("float") else int(value)
    return out


class Format:
    """One message format: its ULog definition string and the struct that packs a record."""

    def __init__(self, name: str, fields: Sequence[str]):
        parsed = [_field(f) for f in fields]
        if not parsed or parsed[0][:2] != ("uint64_t", 0) or parsed[0][2] != "timestamp":
            raise ULogError(f"ULog format {name!r}: the first field must be 'uint64_t timestamp'")
        self.name = name
        self.fields = parsed
        self.definition = f"{name}:" + "".join(
            f"{t}[{n}] {f};" if n else f"{t} {f};" for t, n, f in parsed)
        packed = list(parsed)
        while packed[-1][2].startswith("_padding"):  # PX4's logger never writes trailing padding
            packed.pop()
        codes = "".join(f"{n}s" if t == "char" and n else (f"{n}{TYPES[t]}" if n else TYPES[t])
                        for t, n, _ in packed)
        self.struct = struct.Struct("<" + codes)
        self.n_values = sum(1 if (n == 0 or t == "char") else n for t, n, _ in packed)


class ULogWriter:
    """Streaming writer: ``add_format``/``info``/``param`` before the first ``subscribe``; then
    ``write`` records, ``log`` strings, changed ``param``s. All times in microseconds."""

    def __init__(self, f: BinaryIO, start_usec: int):
        self._f = f
        self._formats: dict[str, Format] = {}
        self._subs: list[Format] = []
        self._records: list[struct.Struct] = []  # per msg_id: header, msg_id and fields in one struct
        self._data = False
        f.write(MAGIC + bytes((VERSION,)) + struct.pack("<Q", int(start_usec)))
        self._msg(b"B", bytes(16) + bytes(24))  # no compat/incompat flags, nothing appended

    def _msg(self, kind: bytes, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ULogError(f"ULog message {kind.decode()!r}: {len(payload)} bytes > 65535")
        self._f.write(struct.pack("<HB", len(payload), kind[0]) + payload)

    def _definitions_only(self, what: str) -> None:
        if self._data:
            raise ULogError(f"ULog {what}: only in the definitions section (before the first subscribe)")

    def add_format(self, name: str, fields: Sequence[str]) -> Format:
        self._definitions_only(f"format {name!r}")
        if name in self._formats:
            raise ULogError(f"ULog format {name!r} defined twice")
        fmt = self._formats[name] = Format(name, fields)
        self._msg(b"F", fmt.definition.encode())
        return fmt

    def info(self, key: str, value) -> None:
        """``info("sys_name", "slung")``: strings as ``char[n]``, ints as int32_t, floats as float."""
        self._definitions_only(f"info {key!r}")
        self._msg(b"I", self._key_value(key, value))

    def param(self, name: str, value) -> None:
        """A parameter (PX4's types: int32_t for integers and booleans, float for the rest);
        after the first subscribe it records a change."""
        self._msg(b"P", self._key_value(name, value, strings=False))

    @staticmethod
    def _key_value(key: str, value, strings: bool = True) -> bytes:
        if isinstance(value, str) and strings:
            raw = value.encode()
            k = f"char[{len(raw)}] {key}".encode()
        elif isinstance(value, (bool, int)) and not isinstance(value, float):
            raw, k = struct.pack("<i", int(value)), f"int32_t {key}".encode()
        elif isinstance(value, float):
            raw, k = struct.pack("<f", value), f"float {key}".encode()
        else:
            raise ULogError(f"ULog key {key!r}: value {value!r} is not a str, int or float")
        if len(k) > 255:
            raise ULogError(f"ULog key {key!r}: longer than 255 bytes")
        return bytes((len(k),)) + k + raw

    def subscribe(self, name: str, multi_id: int = 0) -> int:
        """Start logging format ``name`` (instance ``multi_id``); returns the msg_id for ``write``."""
        if name not in self._formats:
            raise ULogError(f"ULog subscribe {name!r}: no such format (known: {sorted(self._formats)})")
        msg_id = len(self._subs)
        fmt = self._formats[name]
        self._subs.append(fmt)
        self._records.append(struct.Struct("<HBH" + fmt.struct.format[1:]))
        self._data = True
        self._msg(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode())
        return msg_id

    def write(self, msg_id: int, values: Sequence) -> None:
        """One record of subscription ``msg_id``: the fields' values in order, arrays flattened
        (a ``char[n]`` field takes one bytes value), trailing ``_padding`` fields left out."""
        rec = self._records[msg_id]
        try:  # one pack: uint16 size, uint8 'D', uint16 msg_id, the fields
            self._f.write(rec.pack(rec.size - 3, 0x44, msg_id, *values))
        except struct.error as e:
            fmt = self._subs[msg_id]
            raise ULogError(f"ULog record of {fmt.name!r}: {e} ({fmt.n_values} values expected)") from None

    def log(self, level: str, usec: int, text: str) -> None:
        """A logged string, ``level`` one of LEVELS (PX4's syslog levels)."""
        if level not in LEVELS:
            raise ULogError(f"ULog log level {level!r}: one of {list(LEVELS)}")
        self._msg(b"L", struct.pack("<BQ", ord("0") + LEVELS[level], int(usec)) + text.encode()[:65000])

    def sync(self) -> None:
        self._msg(b"S", SYNC_MAGIC)

    def flush(self) -> None:
        self._f.flush()
