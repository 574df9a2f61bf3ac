"""Wall-clock stamps of a window of lockstep steps, for ``benchmarks/trace_sitl.py``.

Off unless ``SLUNG_TRACE_STEPS=K0:K1`` (plant steps, 2 ms each) and ``SLUNG_TRACE_DIR`` are in
the environment. A process records ``time.perf_counter()`` stamps (CLOCK_MONOTONIC on Linux:
one clock for every process of the machine) of each step k in [K0, K1) and writes them once,
as ``<dir>/<name>.json`` [[k, t_0, ..], ..] in s, when the window ends. Every process of the
SITL uses this one class (simulator, autopilots, formation nodes).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

ENV_STEPS, ENV_DIR = "SLUNG_TRACE_STEPS", "SLUNG_TRACE_DIR"


class StepTrace:
    """``add(k, *stamps)`` for every step; kept only inside the window. ``None`` from
    :meth:`from_env` when tracing is off (the callers test ``if trace``)."""

    def __init__(self, path: Path, k0: int, k1: int, stride: int = 1):
        self.path, self.k0, self.k1, self.stride = path, k0, k1, stride
        self.rows: list = []

    @classmethod
    def from_env(cls, name: str, stride: int = 1) -> "StepTrace | None":
        """The trace of process ``name`` stamping every ``stride``-th step, or None (off)."""
        steps, folder = os.environ.get(ENV_STEPS), os.environ.get(ENV_DIR)
        if not steps or not folder:
            return None
        k0, k1 = (int(v) for v in steps.split(":"))
        return cls(Path(folder) / f"{name}.json", k0, k1, stride)

    def add(self, k: int, *stamps: float) -> None:
        if self.k0 <= k < self.k1:
            self.rows.append([k, *stamps])
            if k + self.stride >= self.k1:  # the window's last step of this process
                self.path.write_text(json.dumps(self.rows))
