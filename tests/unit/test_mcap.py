"""ground_station/reports/mcap.py: the run's MCAP read back with the mcap library (the reader
Foxglove's own tools are built on): the scene at 20 Hz, the formation series at 100 Hz, and a
value equal to the series it came from."""
import json

import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_mcap_holds_the_scene_and_the_series(tmp_path):
    from mcap.reader import make_reader
    from ground_station.reports.mcap import write_mcap
    from ground_station.reports.timeseries import TimeSeries
    n = 50  # 0.5 s at 100 Hz
    ts = TimeSeries(n)
    ts.n = n
    d = ts.arrays()
    d["t"][:] = np.arange(n) * 0.01
    for i, e in ((1, 5.0), (2, -5.0)):
        d[f"r{i}"][:] = np.column_stack([2.0 * d["t"], np.full(n, e), np.full(n, -20.0)])  # 2 m/s North
        d[f"att{i}"][:] = 0.0
    d["r_l"][:] = np.column_stack([2.0 * d["t"], np.zeros(n), np.full(n, -12.0)])
    d["r_ref"][:] = np.column_stack([2.0 * d["t"], np.zeros(n), np.full(n, -20.0)])
    d["swing"][:] = 0.1
    count = write_mcap(tmp_path / "run.mcap", d, ((0.0, 5.0, 0.0), (0.0, -5.0, 0.0)))
    topics: dict = {}
    last = None
    with open(tmp_path / "run.mcap", "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.topic == "/formation":
                last = (msg.log_time, json.loads(msg.data))
            else:
                assert schema.name in ("foxglove.SceneUpdate", "foxglove.FrameTransforms")
    assert topics == {"/tf": 1, "/scene": n // 5, "/formation": n} and count == 1 + n // 5 + n
    assert last[0] == 490_000_000  # ns, t = 0.49 s
    assert last[1]["r1"][0] == pytest.approx(0.98, abs=1e-12) and last[1]["swing"] == pytest.approx(0.1)
    assert last[1]["r1_est"] == [None, None, None]  # not in this series: NaN -> null


def test_the_runs_plots_include_the_simulators_live_plots():
    """``slung run --live``/``run.mcap`` /formation carries every field ``slung sitl --live``'s
    does (simulator/process/live_view.py FIELDS), with the same sizes (the time series' groups)."""
    from ground_station.reports.mcap import FORMATION_FIELDS
    from ground_station.reports.timeseries import SLICES
    from simulator.process.live_view import FIELDS
    assert set(FIELDS) <= set(FORMATION_FIELDS)
    assert all(SLICES[f].stop - SLICES[f].start == n for f, n in FIELDS.items())
