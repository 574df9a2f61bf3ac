"""The formation node's message log written as the run goes (``autopilot/protocols/message_log.py``
format: records of a little-endian u32 length and one encoded message), so that memory stays
flat in a long session and a stop, however late, only closes the file.

``RecordStream`` takes what the node's list took (``+=`` a tuple of messages, ``append`` one);
the file is flushed at most every FLUSH_S of wall time and on ``close``. A node killed between
two flushes leaves whole records up to the last flush and perhaps a truncated tail, which
``read_record`` drops.
"""
from __future__ import annotations

import struct
import time
from pathlib import Path

FLUSH_S = 0.5  # s of wall time between two flushes
_LEN = struct.Struct("<I")


class RecordStream:
    def __init__(self, path: str | Path, clock=time.monotonic):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._clock = clock
        self._flushed = clock()
        self.n = 0  # records written

    def append(self, message: bytes) -> None:
        self._f.write(_LEN.pack(len(message)) + message)
        self.n += 1
        now = self._clock()
        if now - self._flushed >= FLUSH_S:
            self._f.flush()
            self._flushed = now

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
