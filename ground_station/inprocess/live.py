"""``slung run --live``: the in-process run shown in Foxglove as it flies, paced to the wall clock.

A Foxglove WebSocket server (foxglove-sdk) on 127.0.0.1 only, publishing what ``run.mcap``
holds (``ground_station/reports/mcap.py``: ``/scene`` both vehicles, the payload, the cables,
the reference and the slots at 20 Hz; ``/formation`` the time series at 100 Hz; ``/tf`` once a
second, so that a viewer that connects late gets the frames), from each row of the run's time
series as the runner writes it. Open Foxglove, "Open connection", ws://127.0.0.1:PORT.

Pacing: PX4 SITL runs in real time by default (a speed factor changes it), which is what a
person watching needs; ``slung run`` alone runs as fast as it can. So ``--live`` paces the run
at SPEED sim seconds per wall second (default 1, ``--speed X`` or ``--speed max``): after each
formation step the run sleeps until the wall clock reaches t / SPEED since the first row. The
pacing only waits: the runner's numbers are those of the unpaced run (the observer reads the
row, it writes nothing back).
"""
from __future__ import annotations

import time

from ground_station.reports.mcap import formation_channels, log_step, row_values

HOST = "127.0.0.1"
TF_EVERY = 100  # rows (100 Hz) per /tf: 1 Hz


class LiveRunView:
    """``LiveRunView(port, slots, speed)``; ``row(k, row)`` for each row of the time series
    (``runner.run(observer=view.row)``); ``close()``. speed: sim/wall ratio, 0 = unpaced."""

    def __init__(self, port: int, slots: tuple, speed: float = 1.0, clock=time.monotonic, sleep=time.sleep):
        import foxglove
        if not speed >= 0.0:
            raise ValueError(f"--speed {speed!r}: a sim/wall ratio > 0 or max")
        self.ctx = foxglove.Context()  # the view's own: nothing else in the process reaches it
        try:
            self.server = foxglove.start_server(name="slung run (in-process)", host=HOST, port=int(port),
                                                context=self.ctx)
        except RuntimeError as e:
            raise RuntimeError(f"live view: cannot serve on ws://{HOST}:{port}: {e} (choose another --live-port)") from None
        self.port = self.server.port
        self.ch = formation_channels(self.ctx)
        self.slots = slots
        self.speed = float(speed)
        self._clock, self._sleep = clock, sleep
        self._wall0 = None
        self.messages = 0
        self.slept_s = 0.0
        self.span = None  # (first t, last t [s], wall [s] from the first row's publication to the last's)

    def row(self, k: int, row) -> None:
        """Row k ((N_COLUMNS,) of ``TimeSeries.data``) published, then the pacing wait."""
        values = row_values(row)
        t = values["t"]
        if k % TF_EVERY == 0:
            self.ch.log_frames(int(round(t * 1e9)))
            self.messages += 1
        self.messages += log_step(self.ch, k, values, self.slots)
        now = self._clock()
        if self.span is None:
            self._wall0, self._t0 = now, t
        if self.speed > 0.0:
            wait = self._wall0 + (t - self._t0) / self.speed - now
            if wait > 0.0:
                self._sleep(wait)
                self.slept_s += wait
                now = self._clock()
        self.span = (self._t0, t, now - self._wall0)

    def summary(self) -> str:
        """What the view did, for the command's last lines."""
        if self.span is None:
            return "live view: nothing published"
        t0, t1, wall = self.span
        asked = "unpaced" if self.speed == 0 else f"{self.speed:g}x real time asked"
        return (f"live view: t = {t0:.2f}-{t1:.2f} s published in {wall:.3f} s wall ({asked}; slept "
                f"{self.slept_s:.3f} s), {self.messages} messages")

    def close(self) -> None:
        self.server.stop()
