"""A served session's size limit (contract/output_budget.py) as each writer applies it: the
truth log (csv + ULog), the formation message logs and the autopilot ULogs rotate in
segments, keep the newest, delete the oldest, and say so in their sidecar; what is kept is byte
for byte what an unlimited writer wrote of the same rows; the ground station reads the kept
segments (arrays, ``recording.read_messages``) exactly as the message-by-message reader did."""
from __future__ import annotations

import json

import numpy as np
import pytest

from autopilot.processes.record_stream import RecordStream
from autopilot.protocols.message_log import read_record, write_record
from autopilot.protocols.messages import Estimate, MessageError, Reference, Setpoint
from contract.output_budget import (KEEP_SEGMENTS, LIMIT_ENV, MIN_SEGMENT_BYTES, RESERVE, SHARES, kept_files, limit_from_env,
                                    part_bytes, read_rotation, segment_path)
from ground_station.sitl.recording import check_truth, read_messages, read_truth, record_from
from simulator.process.truth_log import COLUMN_NAMES, TruthLog
from tests.unit.test_truth_log import _fly, TRUTH

pytestmark = pytest.mark.unit


def test_limit_from_the_environment_and_the_shares():
    """LIMIT_ENV in bytes (absent or 0: None); anything else a ValueError naming the variable;
    the shares of the outputs (two autopilot ULogs) sum to 1 less the reserve for the rest."""
    assert limit_from_env({}) is None and limit_from_env({LIMIT_ENV: "0"}) is None
    assert limit_from_env({LIMIT_ENV: "300000000"}) == 300_000_000
    for bad in ("-1", "3e8", "lots"):
        with pytest.raises(ValueError, match=LIMIT_ENV):
            limit_from_env({LIMIT_ENV: bad})
    assert sum(SHARES.values()) + SHARES["autopilot.ulg"] == pytest.approx(1.0 - RESERVE, abs=1e-12)
    assert part_bytes(None, "truth.csv") is None
    with pytest.raises(ValueError, match="output kind 'x.csv'"):
        part_bytes(1000, "x.csv")


def test_truth_log_rotates_within_its_part_and_keeps_the_newest_rows_byte_for_byte(tmp_path):
    """300 rows under a 700 kB limit (truth's part 226 kB: segments of MIN_SEGMENT_BYTES): at
    most KEEP_SEGMENTS closed segments beside the live file, the csv + ULog bytes within the
    part plus one segment; kept + deleted rows = 300; the kept rows read back (read_truth) are
    the last rows of an unlimited log of the same flight, byte for byte; every kept ULog
    segment opens in pyulog; the ground station's check passes with the summary's deletions."""
    from pyulog import ULog
    limit = 700_000
    full = TruthLog(TRUTH, tmp_path / "full", flush_rows=7, flush_s=1e9)
    _fly(full, 300)
    full.close()
    log = TruthLog(TRUTH, tmp_path / "sim", flush_rows=7, flush_s=1e9, limit=limit)
    _fly(log, 300)
    log.close()
    sim = tmp_path / "sim"
    rot = read_rotation(sim / "truth.csv")
    part = part_bytes(limit, "truth.csv") + part_bytes(limit, "truth.ulg")
    assert rot["segment_bytes"] == max(part // (KEEP_SEGMENTS + 1), MIN_SEGMENT_BYTES)
    kept = [s["records"] for s in rot["kept"]]
    assert len(rot["kept"]) == KEEP_SEGMENTS + 1 and rot["deleted"]["segments"] >= 1
    assert sum(kept) + rot["deleted"]["records"] == 300 == log.n
    assert log.rows_deleted == rot["deleted"]["records"]
    on_disk = sum(p.stat().st_size for p in sim.glob("truth*.*") if p.suffix in (".csv", ".ulg"))
    assert on_disk <= (KEEP_SEGMENTS + 1) * rot["segment_bytes"] + 7 * 3400  # one batch of 7 rows over at most
    names, rows = read_truth(sim / "truth.csv")
    assert names == COLUMN_NAMES and len(rows) == sum(kept)
    full_lines = (tmp_path / "full" / "truth.csv").read_text().splitlines()
    kept_lines = [l for p in kept_files(sim / "truth.csv") for l in p.read_text().splitlines()[1:]]
    assert kept_lines == full_lines[-len(kept_lines):]
    assert rot["deleted"]["last_t_s"] < rot["kept"][0]["first_t_s"]
    for s in rot["kept"]:
        ulog = ULog(str(sim / s["files"][1]))
        stamps = next(d for d in ulog.data_list if d.name == "payload_groundtruth").data["timestamp"]
        assert len(stamps) == s["records"] and stamps[-1] == pytest.approx(s["last_t_s"] * 1e6, abs=1)
    (sim / "simulator_summary.json").write_text(json.dumps({
        "truth_rows": log.rows_written, "truth_last_t_s": log.last_t_s, "outputs_incomplete": [],
        "truth_rows_deleted": log.rows_deleted}))
    check_truth(sim / "truth.csv", rows, 0)  # complete: no exception


def test_no_limit_writes_one_file_and_no_sidecar(tmp_path):
    """Without a limit (every run that is not served) nothing rotates: one truth.csv, no sidecar."""
    log = TruthLog(TRUTH, tmp_path, flush_rows=7, flush_s=1e9)
    _fly(log, 30)
    log.close()
    assert read_rotation(tmp_path / "truth.csv") is None and kept_files(tmp_path / "truth.csv") == [tmp_path / "truth.csv"]
    assert not list(tmp_path.glob("truth.1.*"))


def _messages(rng, n):
    out = []
    for k in range(n):
        t = 10_000 * k
        for a in (1, 2):
            out.append(Estimate(a, t, rng.normal(size=3), rng.normal(size=3), rng.normal(size=4), rng.normal(size=3),
                                float(rng.uniform(1000, 2000)), k, 700.0 + k, 0.5, -0.1))
        out.append(Reference(t, rng.normal(size=3), rng.normal(size=3), np.zeros(3), k // 50, k == n - 1, k, 30.0))
        out.append(Setpoint(1, t, rng.normal(size=3), 0.0, rng.normal(size=3), rng.normal(size=2), k % 3, k))
    return out


def test_array_reader_equals_the_message_reader(tmp_path):
    """read_messages (arrays) against read_record (one object per message) on 1,000 records of
    every kind: the same stamps, agents, flags and float64 fields (0 differences); a cut tail
    is dropped the same way; an unknown type and a non-finite field raise MessageError naming
    the file and the byte offset as read_record does."""
    msgs = _messages(np.random.default_rng(4), 250)
    path = tmp_path / "formation1.msgs"
    write_record(path, [m.encode() for m in msgs])
    path.write_bytes(path.read_bytes()[:-3])  # a node killed inside its last record
    objs = read_record(path)
    arr = read_messages(path)
    est = [m for m in objs if isinstance(m, Estimate)]
    assert len(est) == len(arr[1].t) == 500
    assert np.array_equal(np.array([e.values for e in est]), arr[1].values)
    assert np.array_equal([e.agent for e in est], arr[1].agent) and np.array_equal([e.time_usec for e in est], arr[1].t)
    sp = [m for m in objs if isinstance(m, Setpoint)]
    assert len(sp) == 249 == len(arr[3].t)  # the cut record was the last Setpoint
    assert np.array_equal([s.mode for s in sp], arr[3].flags)
    assert np.array_equal(np.array([[*s.accel, s.yaw, *s.l1_accel, *s.swing] for s in sp]), arr[3].values)
    refs = [m for m in objs if isinstance(m, Reference)]
    assert np.array_equal([r.finished for r in refs], arr[2].flags == 1)
    assert np.array_equal([r.mission_index for r in refs], np.trunc(arr[2].values[:, 9]))
    bad = tmp_path / "bad.msgs"
    write_record(bad, [msgs[0].encode(), b"\x02\x09" + bytes(20)])
    with pytest.raises(MessageError, match=r"bad\.msgs: record at byte 156: unknown message type 9"):
        read_messages(bad)
    nan = Setpoint(1, 0, np.array([np.nan, 0, 0])).encode()
    write_record(bad, [msgs[0].encode(), nan])
    with pytest.raises(MessageError, match=r"bad\.msgs: record at byte 156: Setpoint: non-finite field"):
        read_messages(bad)
    with pytest.raises(MessageError, match="non-finite"):
        read_record(bad)


def test_record_stream_rotates_and_the_record_joins_the_kept_segments(tmp_path):
    """4,000 messages of formation node 1 under a 1 MB limit (its part 81 kB: segments of
    MIN_SEGMENT_BYTES): the kept segments hold the newest messages in order, kept + deleted =
    4,000, a log line per deletion; the record built from them (record_from) has the last
    logged setpoint per stamp as the dictionary the Recorder kept did."""
    msgs = _messages(np.random.default_rng(5), 1000)
    lines = []
    path = tmp_path / "formation1.msgs"
    stream = RecordStream(path, limit=1_000_000, log=lines.append)
    stream += tuple(m.encode() for m in msgs)
    stream.close()
    rot = read_rotation(path)
    assert rot["deleted"]["records"] + sum(s["records"] for s in rot["kept"]) == 4000
    assert len(lines) == rot["deleted"]["segments"] >= 1 and "output limit: deleted formation1.1.msgs" in lines[0]
    assert not segment_path(path, 1).exists()
    kept = [m for p in kept_files(path) for m in read_record(p)]
    assert [m.encode() for m in kept] == [m.encode() for m in msgs[-len(kept):]]
    rec = record_from([], [path])
    sp = [m for m in kept if isinstance(m, Setpoint)]
    assert np.array_equal(rec.setpoint[1].t, [s.time_usec for s in sp]) and len(rec.setpoint[2].t) == 0
    assert np.array_equal(rec.reference.t, [m.time_usec for m in kept if isinstance(m, Reference)])


@pytest.mark.parametrize("argv, limit, refused", [
    (("--serve",), 300_000_000, None),  # DEFAULT_LIMIT_MB
    (("--serve", "--max-output-mb", "12"), 12_000_000, None),
    (("--serve", "--max-output-mb", "0"), None, None),  # no limit
    ((), None, None),  # a run of the scenario's duration: every output whole
    (("--max-output-mb", "12"), None, "--max-output-mb 12: a limit of served sessions (--serve)"),
    (("--serve", "--max-output-mb", "-1"), None, "--max-output-mb -1: a size in MB >= 0"),
    (("--serve", "--max-output-mb", "nan"), None, "--max-output-mb nan: a size in MB >= 0"),
])
def test_the_cli_limit_and_its_refusals(argv, limit, refused):
    """``slung sitl --max-output-mb``: the limit in bytes the launcher gives the processes, and
    what is refused before anything starts (the reason named)."""
    from ground_station import cli
    a = cli.build_parser().parse_args(["sitl", "--scenario", "tc1", *argv])
    got = cli.sitl_refusals(a)
    if refused is None:
        assert got == [] and cli._output_limit(a) == limit
    else:
        assert len(got) == 1 and got[0].startswith(refused), got
