"""Bounded outputs of a served session (issues 12, 14): the size limit and the rotation rule.

A served session (``slung sitl --serve``) may run all day. Its streamed outputs are held under
one total size limit, ``slung sitl --serve --max-output-mb N`` (default DEFAULT_LIMIT_MB; 0: no
limit), which the launcher gives every process in the environment variable LIMIT_ENV [bytes].
A run that is not served has no limit: nothing is ever rotated and every output is whole.

The rule is PX4's logger's: a log file per session and, when more than SDLOG_DIRS_MAX log
directories exist or the card runs short of space, the oldest is deleted first. Here each
output is written in segments: the live segment keeps the output's name (``truth.csv``); a
full one is closed and renamed with its number (``truth.1.csv``, ``truth.2.csv``, ... in the
order written), and when more than KEEP_SEGMENTS closed segments exist the oldest is deleted.
Each output's part of the limit is SHARES[kind] (each output's bytes per simulated second,
measured, over their sum, of the limit less RESERVE for the rest: every output keeps about the
same window of the latest simulated time) and a segment is that part / (KEEP_SEGMENTS + 1), so an output stays within its part
(one write at most over it). What the launcher derives from them after the session
(timeseries.csv, setpoints.csv, the figures) covers the same window; the first two have shares,
the figures live in the reserve.

Nothing is dropped silently: every rotated output has a sidecar ``<file>.rotation.json``
(rewritten at each rotation and at close) with its kept segments in order, each with its
first and last stamp [s] and record count, and what was deleted (segments, records, the
simulated time they spanned). The launcher reads them (``kept_files``, ``read_rotation``)
into indicators.json ("outputs_rotated", "window_s") and events.txt.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

LIMIT_ENV = "SLUNG_OUTPUT_LIMIT_BYTES"  # the limit [bytes] in every child's environment (absent: none)
DEFAULT_LIMIT_MB = 300.0  # MB (1e6 bytes), served sessions' default
KEEP_SEGMENTS = 3  # closed segments kept per output beside the live one
MIN_SEGMENT_BYTES = 64 * 1024  # a segment is never smaller (a tiny limit still keeps whole batches)

# bytes per simulated second of each output (tc1 served at 100 Hz, 40 simulated minutes: truth.csv
# 389 MB, timeseries.csv 430 MB, each autopilot ULog 122 MB, formation 1's log 129 MB; the others
# from a 5-minute session), the ground station's derived outputs included
RATES = {
    "truth.csv": 162_000, "truth.ulg": 52_000, "autopilot.ulg": 51_000, "formation1.msgs": 54_000,
    "formation2.msgs": 10_000, "timeseries.csv": 180_000, "setpoints.csv": 37_000,
}
RESERVE = 0.1  # of the limit left to the rest: figures, process logs, world/indicator/summary files, the tlog
SHARES = {k: (1.0 - RESERVE) * v / (sum(RATES.values()) + RATES["autopilot.ulg"])  # two autopilot ULogs
          for k, v in RATES.items()}


def limit_from_env(environ=os.environ) -> int | None:
    """The size limit [bytes] the launcher set (LIMIT_ENV), None without one or at 0; a value
    that is not a non-negative integer is a ValueError naming the variable."""
    raw = environ.get(LIMIT_ENV, "").strip()
    if not raw:
        return None
    try:
        v = int(raw)
    except ValueError:
        v = -1
    if v < 0:
        raise ValueError(f"{LIMIT_ENV}={raw!r}: a size in bytes, an integer >= 0 (0: no limit)")
    return v or None


def part_bytes(limit: int | None, kind: str) -> int | None:
    """Bytes of the limit an output of ``kind`` (a SHARES key) may use, None without a limit."""
    if limit is None:
        return None
    if kind not in SHARES:
        raise ValueError(f"output kind {kind!r}: allowed {', '.join(SHARES)}")
    return int(limit * SHARES[kind])


def segment_path(path: Path, n: int) -> Path:
    """The closed segment n (1 = the first written) of the output at ``path``: truth.csv -> truth.1.csv."""
    path = Path(path)
    return path.with_name(f"{path.stem}.{n}{path.suffix}")


def sidecar_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".rotation.json")


class Rotation:
    """The segments of one output (one or several files rotated together, ``paths``; the
    first names the sidecar) under ``part`` bytes (None: no limit, never rotates).

    The writer calls ``note(t_s, records)`` as it writes (stamps [s] of simulated time),
    asks ``due(live_bytes)`` after a write, and when due closes its files, calls ``rotate()``
    and opens fresh files at the same paths; ``close()`` at its end writes the sidecar."""

    def __init__(self, paths, part: int | None):
        self.paths = [Path(p) for p in paths]
        self.part = part
        self.segment_bytes = None if part is None else max(part // (KEEP_SEGMENTS + 1), MIN_SEGMENT_BYTES)
        self.kept: list[dict] = []  # closed segments kept, oldest first
        self.deleted = {"segments": 0, "records": 0, "bytes": 0, "first_t_s": None, "last_t_s": None}
        self._n = 0  # closed segments so far
        self._live = self._fresh()

    @staticmethod
    def _fresh() -> dict:
        return {"first_t_s": None, "last_t_s": None, "records": 0}

    @property
    def active(self) -> bool:
        return self.part is not None

    def note(self, t_s: float | None, records: int = 1) -> None:
        """``records`` written to the live segment, the last stamped t_s [s] (None: no stamp)."""
        live = self._live
        live["records"] += records
        if t_s is not None:
            if live["first_t_s"] is None:
                live["first_t_s"] = float(t_s)
            live["last_t_s"] = float(t_s)

    def due(self, live_bytes: int) -> bool:
        return self.part is not None and live_bytes >= self.segment_bytes

    def rotate(self) -> list[Path]:
        """Rename the live files (closed by the writer) to segment n, delete the oldest beyond
        KEEP_SEGMENTS; returns the files deleted."""
        self._n += 1
        seg = dict(self._live, n=self._n, bytes=0)
        for p in self.paths:
            if p.exists():
                seg["bytes"] += p.stat().st_size
                os.replace(p, segment_path(p, self._n))
        self.kept.append(seg)
        self._live = self._fresh()
        gone = []
        while len(self.kept) > KEEP_SEGMENTS:
            old = self.kept.pop(0)
            for p in self.paths:
                q = segment_path(p, old["n"])
                if q.exists():
                    q.unlink()
                    gone.append(q)
            d = self.deleted
            d["segments"] += 1
            d["records"] += old["records"]
            d["bytes"] += old["bytes"]
            if d["first_t_s"] is None:
                d["first_t_s"] = old["first_t_s"]
            if old["last_t_s"] is not None:
                d["last_t_s"] = old["last_t_s"]
        self.write_sidecar()
        return gone

    def state(self) -> dict:
        return {"files": [p.name for p in self.paths], "limit_part_bytes": self.part,
                "segment_bytes": self.segment_bytes, "keep_segments": KEEP_SEGMENTS,
                "kept": [dict(s, files=[segment_path(p, s["n"]).name for p in self.paths]) for s in self.kept]
                + [dict(self._live, n=None, files=[p.name for p in self.paths])],
                "deleted": dict(self.deleted)}

    def write_sidecar(self) -> None:
        if self.part is None:
            return
        side = sidecar_path(self.paths[0])
        tmp = side.with_name(side.name + ".tmp")
        tmp.write_text(json.dumps(self.state(), indent=1) + "\n")
        os.replace(tmp, side)  # whole or the previous one, never half

    def close(self) -> None:
        self.write_sidecar()


def read_rotation(path: Path) -> dict | None:
    """The sidecar of the output at ``path`` (None: it never had a limit)."""
    side = sidecar_path(path)
    return json.loads(side.read_text()) if side.exists() else None


def kept_files(path: Path) -> list[Path]:
    """The files of the output at ``path`` still on disk, oldest first: its closed segments
    then the live file; just ``[path]`` for an output never rotated. (Files rotated together,
    truth.csv and truth.ulg: the sidecar is named after the first, each segment lists both.)"""
    path = Path(path)
    rot = read_rotation(path)
    if rot is None:
        return [path]
    return [path.with_name(s["files"][0]) for s in rot["kept"]]
