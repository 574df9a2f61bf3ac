"""``slung run --live --mcap`` as a user types it (issue 14): the in-process run serves the same
Foxglove channels as ``slung sitl --live`` on 127.0.0.1 while it flies, paced to the wall clock,
and writes ``run.mcap``; a real WebSocket client (tests/foxglove_ws.py) connects to the command's
process and receives the channels; the MCAP is read back with the ``mcap`` reader; the run's
numbers are those of the unpaced runner without a viewer, bit for bit."""
from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.foxglove_ws import WsClient
from tests.integration.conftest import short_scenario

pytestmark = pytest.mark.integration

DURATION_S = 3.0  # s of tc1 (hover start, leg 1)
SPEED = 2.0  # sim s per wall s: paced, and short
CLOCK_TOL_S = 0.002  # s: the summary prints the wall span to 1 ms


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(port: int, proc, timeout_s: float = 120.0) -> WsClient:
    """The command's server comes up after its imports: retry until it answers."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return WsClient(port)
        except (ConnectionRefusedError, AssertionError, OSError):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runfox")
    scen = short_scenario(tmp, "tc1", DURATION_S, "tc1fox")
    out, port = tmp / "out", _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "run", "--scenario", str(scen), "--out",
                             str(out), "--live", "--live-port", str(port), "--speed", f"{SPEED:g}", "--mcap"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    received: list = []
    try:
        client = _connect(port, proc)
        channels = client.advertised({"/scene", "/tf", "/formation"})
        subs = {1: "/formation", 2: "/scene", 3: "/tf"}
        client.send_json({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[topic]["id"]} for i, topic in subs.items()]})
        client.s.settimeout(300.0)
        while (m := client.message()) is not None:
            received.append((subs[m[0]], m[1], m[2], time.monotonic()))
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr[-3000:]
    yield scen, out, channels, received, stderr


def test_a_websocket_client_receives_the_runs_channels_paced(live_run):
    """/scene (foxglove.SceneUpdate), /tf and /formation (JSON) are advertised; the client,
    subscribed from the start of the flight, receives /formation rows at 100 Hz of simulated
    time, /scene at 20 Hz, in order. The pacing, measured where it acts (the view's summary on
    stderr: from the first row's publication to the last's): the wall span is at least the
    simulated span / SPEED (a sleep never ends early; CLOCK_TOL_S for the clock's reading)."""
    _, out, channels, received, stderr = live_run
    assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate" and channels["/formation"]["encoding"] == "json"
    form = [(t_ns, data, wall) for topic, t_ns, data, wall in received if topic == "/formation"]
    scene = [t_ns for topic, t_ns, _, _ in received if topic == "/scene"]
    assert len(form) >= 100 * DURATION_S * 0.5, len(form)  # at least the second half of the flight
    steps = np.diff([t for t, _, _ in form])
    assert (steps == 10_000_000).all()  # ns: every row, 100 Hz
    assert set(np.diff(scene)) == {50_000_000} and len(scene) >= len(form) // 5 - 1  # 20 Hz
    m = re.search(r"live view: t = ([0-9.]+)-([0-9.]+) s published in ([0-9.]+) s wall \(2x real time", stderr)
    assert m, stderr[-2000:]
    t0, t1, wall = (float(g) for g in m.groups())
    assert (t0, t1) == (0.0, DURATION_S) and wall >= (t1 - t0) / SPEED - CLOCK_TOL_S, (wall, t1 - t0)


def test_the_live_rows_equal_the_mcap_and_the_time_series(live_run):
    """run.mcap (mcap reader): /tf 1, /scene every 5th row, /formation every row of
    timeseries.csv; each /formation message received live is byte-equal to the MCAP's at its log
    time, and its r1 equals timeseries.csv's row at that t (float64 through JSON: exact)."""
    from mcap.reader import make_reader
    _, out, _, received, _ = live_run
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    n = len(data["t"])
    assert n == int(DURATION_S * 100) + 1
    counts, mcap_form = {}, {}
    with open(out / "run.mcap", "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/formation":
                mcap_form[msg.log_time] = msg.data
    assert counts == {"/tf": 1, "/scene": (n + 4) // 5, "/formation": n}
    t_ns = np.round(data["t"] * 1e9).astype(np.int64)
    live = [(t, d) for topic, t, d, _ in received if topic == "/formation"]
    for t, d in live:
        assert d == mcap_form[t]
        k = int(np.searchsorted(t_ns, t))
        msg = json.loads(d)
        assert msg["r1"] == [data["r1_n"][k], data["r1_e"][k], data["r1_d"][k]]


def test_the_viewer_changes_no_number(live_run):
    """The paced run with a viewer and the runner alone (no observer, unpaced) give the same
    time series, every column of every row equal (timeseries.csv round-trips float64), and the
    same indicators."""
    from ground_station.inprocess.runner import run
    from ground_station.scenario import load_scenario
    scen, out, _, _, _ = live_run
    ref = run(load_scenario(str(scen)), "l1", 1)
    got = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    want = ref.series.data[:ref.series.n]
    assert got.shape == want.shape and np.array_equal(got, want, equal_nan=True)
    ind = json.loads((out / "indicators.json").read_text())
    for k in ("e_p_av", "e_p_max", "e_v_av", "E_prop"):
        assert ind[k] == ref.indicators[k], k
