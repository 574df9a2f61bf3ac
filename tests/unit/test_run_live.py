"""``slung run --live``'s view (ground_station/inprocess/live.py) and the ``run`` command's
refusals: the pacing holds the wall clock to t / speed on a fake clock (the sleeps are what
the simulated time asks: 0.5 s per simulated second at 2x), unpaced never sleeps, and options the
command does not honour are refused naming them."""
import numpy as np
import pytest

pytestmark = pytest.mark.unit


class _Clock:
    """A wall clock that advances by the sleeps and by ``work_s`` per reading (the run's own cost)."""

    def __init__(self, work_s):
        self.now, self.work_s = 100.0, work_s

    def __call__(self):
        self.now += self.work_s
        return self.now

    def sleep(self, s):
        assert s > 0
        self.now += s


def _rows(n):
    from ground_station.reports.timeseries import N_COLUMNS, SLICES
    rows = np.zeros((n, N_COLUMNS))
    rows[:, SLICES["t"].start] = np.arange(n) * 0.01  # 100 Hz
    return rows


@pytest.mark.parametrize("speed, work_s, slept_s", [(2.0, 0.001, 0.004 + 99 * 0.003),
                                                    (1.0, 0.02, 0.0), (0.0, 0.001, 0.0)])
def test_pacing_holds_the_wall_clock_to_the_simulated_time(speed, work_s, slept_s):
    """101 rows, 1.00 s simulated. At 2x with 1 ms of work per clock reading the view sleeps
    5 ms - 1 ms before row 1 (one reading since row 0), then 5 ms - 2 ms per row (the reading
    after the last sleep and this row's); at 1x with 20 ms of work per row the
    run is slower than real time and never sleeps; unpaced (max) never sleeps."""
    from ground_station.inprocess.live import LiveRunView
    clock = _Clock(work_s)
    view = LiveRunView(0, ((0.0, 5.0, 0.0), (0.0, -5.0, 0.0)), speed, clock=clock, sleep=clock.sleep)
    try:
        for k, row in enumerate(_rows(101)):
            view.row(k, row)
    finally:
        view.close()
    assert view.slept_s == pytest.approx(slept_s, abs=1e-9)
    t0, t1, wall = view.span
    assert (t0, t1) == (0.0, 1.0) and view.messages == 101 + 21 + 2  # /formation, /scene 20 Hz, /tf 1 Hz
    if speed == 2.0:
        assert wall == pytest.approx(0.5, abs=2e-3)  # 1 s at 2x: 0.5 s wall (to one reading's work)


@pytest.mark.parametrize("argv, words", [
    (["--speed", "2"], "--speed 2: paces the run for a live viewer, give it with --live"),
    (["--live-port", "8800"], "--live-port 8800: a port 0..65535 (0: any free one), with --live"),
    (["--live", "--speed", "-1"], "--speed -1: a finite sim/wall ratio > 0, or max"),
])
def test_run_refuses_what_it_does_not_honour(argv, words):
    from ground_station.cli import build_parser, run_refusals
    a = build_parser().parse_args(["run", "--scenario", "tc1"] + argv)
    (got,) = run_refusals(a)
    assert got.startswith(words)
    assert run_refusals(build_parser().parse_args(["run", "--scenario", "tc1", "--live", "--speed", "max"])) == []
