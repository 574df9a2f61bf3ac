"""The formation node's message log written as the run goes (``autopilot/protocols/message_log.py``
format: records of a little-endian u32 length and one encoded message), so that memory stays
flat in a long session and a stop, however late, only closes the file.

``RecordStream`` takes what the node's list took (``+=`` a tuple of messages, ``append`` one);
the file is flushed at most every FLUSH_S of wall time and on ``close``. A node killed between
two flushes leaves whole records up to the last flush and perhaps a truncated tail, which
``read_record`` drops. With a served session's size limit (``contract/output_budget.py``,
``limit`` bytes in all) the log rotates within its part of it: ``formation<a>.<n>.msgs``
segments, the oldest deleted, each rotation said in the sidecar and on ``log``.
"""
from __future__ import annotations

import struct
import time
from pathlib import Path

from contract.output_budget import Rotation, part_bytes

FLUSH_S = 0.5  # s of wall time between two flushes
_LEN = struct.Struct("<I")
_STAMP = struct.Struct("<Q")  # a message's time_usec, bytes 8..16 of its header (messages.py)


class RecordStream:
    def __init__(self, path: str | Path, clock=time.monotonic, limit: int | None = None, log=None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._clock = clock
        self._flushed = clock()
        self.n = 0  # records written
        kind = self.path.name if self.path.name in ("formation1.msgs", "formation2.msgs") else "formation1.msgs"
        self.rotation = Rotation([self.path], part_bytes(limit, kind))
        self._log = log
        self._bytes = 0  # in the live segment

    def append(self, message: bytes) -> None:
        if self.rotation.active and self.rotation.due(self._bytes):  # before a record: no segment is empty
            self._rotate()
        self._f.write(_LEN.pack(len(message)) + message)
        self.n += 1
        self._bytes += _LEN.size + len(message)
        if self.rotation.active:
            self.rotation.note(_STAMP.unpack_from(message, 8)[0] * 1e-6 if len(message) >= 16 else None)
        now = self._clock()
        if now - self._flushed >= FLUSH_S:
            self._f.flush()
            self._flushed = now

    def _rotate(self) -> None:
        self._f.close()
        gone = self.rotation.rotate()
        self._f = open(self.path, "wb")
        self._bytes = 0
        if gone and self._log is not None:
            d = self.rotation.deleted
            self._log(f"output limit: deleted {', '.join(p.name for p in gone)} ({d['records']} records up to "
                      f"t = {d['last_t_s']:.2f} s deleted so far)")

    def __iadd__(self, messages):
        for m in messages:
            self.append(m)
        return self

    def __len__(self) -> int:
        return self.n

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
            self.rotation.close()
