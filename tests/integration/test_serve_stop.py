"""A long accelerated serve session under a small size limit stopped by SIGINT (issues 12 and
14): every child is gone within 2 s of the signal, the launcher ends 0, the whole run folder
is under the limit, and every output is complete: the truth log has every row the simulator's
summary counts less those the rotation deleted (and says it deleted), every ULog segment reads
and the newest reaches the end of the session, the formation logs and the indicators cover the
kept window, which indicators.json and events.txt name. The simulator's memory stays flat
while it serves, and its live Foxglove view (``--live``) answers a WebSocket client with the
truth as it flies."""
from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from tests.integration.conftest import SitlRun, free_offset, pid_alive

pytestmark = pytest.mark.integration

SERVE_WALL_S = 150.0  # s of wall time served at --speed max (0.5-2.5x real time on this 2-core machine)
LIMIT_MB = 12.0  # the session's size limit (--max-output-mb): ~20 s of simulated time of every output
STOP_S = 2.0  # s from SIGINT until every child has ended (issue 14)
RSS_GROWTH_MB = 10.0  # MB the simulator's resident memory may grow between 10 s and the end of serving


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _live_formation_stamp(port: int) -> float:
    """Connect to the simulator's live view as Foxglove does, subscribe to /formation and return
    the ``t`` [s] of the first message (the simulated time it shows)."""
    from tests.unit.test_live_view import WsClient
    client = WsClient(port)
    channels = {}
    while "/formation" not in channels:
        op, data = client.recv()
        if op == 1 and json.loads(data)["op"] == "advertise":
            channels.update({c["topic"]: c["id"] for c in json.loads(data)["channels"]})
    client.send_json({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channels["/formation"]}]})
    while True:
        op, data = client.recv()
        if op == 2 and data[0] == 0x01:
            client.s.close()
            return json.loads(data[13:])["t"]


def test_long_serve_session_stops_within_2_s_with_every_output_complete(tmp_path):
    from pyulog import ULog
    from autopilot.protocols.message_log import read_record
    live_port = _free_port()
    run = SitlRun(Path("tc1"), tmp_path / "serve", free_offset(),
                  extra_cli=("--serve", "--speed", "max", "--live", "--live-port", str(live_port),
                             "--max-output-mb", str(LIMIT_MB)))
    try:
        run.wait_for(r"serving: ground stations on udp", 120.0, where="stderr")
        pids = run.pids()
        live_t = _live_formation_stamp(live_port)  # s, the simulated time of a live /formation message
        time.sleep(10.0)
        rss_early = _rss_mb(pids["simulator"])
        time.sleep(SERVE_WALL_S - 10.0)
        rss_late = _rss_mb(pids["simulator"])
        t_sig = time.monotonic()
        os.killpg(run.pgid, signal.SIGINT)
        while any(pid_alive(p) for p in pids.values()) and time.monotonic() - t_sig < 15.0:
            time.sleep(0.02)
        stop_s = time.monotonic() - t_sig
        assert run.wait(120.0) == 0, run.stderr()[-3000:]
        run.assert_clean()
    finally:
        run.kill_all()
    out = run.out
    summary = json.loads((out / "sim" / "simulator_summary.json").read_text())
    sim_s = summary["sim_time_s"]
    print(f"\nserved {sim_s:.1f} s simulated in {SERVE_WALL_S:.0f} s wall; children stopped {stop_s:.2f} s after "
          f"SIGINT; simulator RSS {rss_early:.1f} -> {rss_late:.1f} MB")
    assert stop_s < STOP_S
    assert 0.0 <= live_t <= sim_s  # the live view served the session's truth while it ran
    assert rss_late - rss_early < RSS_GROWTH_MB
    assert sim_s > 0.3 * SERVE_WALL_S  # flew the whole time (unpaced: 0.8-1.4x real time on this shared machine)
    from contract.output_budget import kept_files, read_rotation
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(f"run folder {size / 1e6:.2f} MB under a limit of {LIMIT_MB:g} MB")
    assert size < LIMIT_MB * 1e6
    rot = read_rotation(out / "sim" / "truth.csv")
    assert rot["deleted"]["segments"] >= 1  # the session outgrew the limit: the oldest truth was deleted
    rows = sum(p.read_text().count("\n") - 1 for p in kept_files(out / "sim" / "truth.csv"))
    assert rows == summary["truth_rows"] - summary["truth_rows_deleted"] and summary["outputs_incomplete"] == []
    assert summary["truth_rows_deleted"] == rot["deleted"]["records"] > 0
    assert summary["truth_last_t_s"] == pytest.approx(sim_s, abs=0.011)  # the last row: within one period
    for name in ("logs/vehicle1.ulg", "logs/vehicle2.ulg", "sim/truth.csv"):
        segments = kept_files(out / name)
        if name.endswith(".csv"):
            segments = [p.with_suffix(".ulg") for p in segments]
        assert len(segments) >= 2, name  # rotated
        for k, seg in enumerate(segments):
            log = ULog(str(seg))  # every segment a whole ULog, none without data
            assert log.data_list, seg
            last = max(int(d.data["timestamp"][-1]) for d in log.data_list)
            if k == len(segments) - 1:
                assert abs(last * 1e-6 - sim_s) < 0.05, (seg, last, sim_s)  # read to the end of the session
    msgs = read_record(kept_files(out / "logs" / "formation2.msgs")[-1])
    assert abs(msgs[-1].time_usec * 1e-6 - sim_s) < 0.05
    ts = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert len(ts) == rows
    ind = json.loads((out / "indicators.json").read_text())
    assert ind["t_m"] == pytest.approx(sim_s, abs=0.05)
    assert ind["output_limit_bytes"] == int(LIMIT_MB * 1e6)
    w0, w1 = ind["window_s"]
    assert w1 == pytest.approx(sim_s, abs=0.05) and 0.0 < w0 < w1  # computed over the window kept
    assert ind["outputs_rotated"]["sim/truth.csv"]["records_deleted"] == summary["truth_rows_deleted"]
    events = (out / "events.txt").read_text()
    assert "output limit: sim/truth.csv:" in events and f"indicators computed over t = {w0:.2f}" in events


def test_a_stopped_autopilot_is_named_while_serving(tmp_path):
    """SIGSTOP of autopilot 1 in a served session: it keeps its sockets and its Zenoh
    liveliness, the lockstep waits for it. The launcher names autopilot1 from its process state
    (T, two looks 1 s apart) well before the simulator's 30 s HIL timeout, not the simulator
    that waits for it; non-zero exit, every child reaped (the stopped one after the SIGTERM grace)."""
    run = SitlRun(Path("tc1"), tmp_path / "serve", free_offset(), extra_cli=("--serve", "--speed", "max"))
    try:
        run.wait_for(r"serving: ground stations on udp", 120.0, where="stderr")
        time.sleep(2.0)
        t0 = time.monotonic()
        os.kill(run.pids()["autopilot1"], signal.SIGSTOP)
        code = run.wait(60.0)
        took = time.monotonic() - t0
        err = run.stderr()
        run.assert_clean()
    finally:
        run.kill_all()
    print(f"\nautopilot1 SIGSTOP while serving: exit {code} after {took:.1f} s: {err.strip().splitlines()[-1]}")
    assert code == 2, err[-2000:]
    assert "process autopilot1 stopped answering (process state T" in err, err[-2000:]
    assert "process simulator" not in err and "process autopilot2" not in err
    assert took < 30.0  # before the simulator's HIL link timeout (world.json link_timeout_s 30 s)
