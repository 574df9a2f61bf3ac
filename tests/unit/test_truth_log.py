"""The simulator's streamed truth log (simulator/process/truth_log.py): the file of a completed
run is byte for byte np.savetxt's (what the log wrote at the end before it streamed; the SITL's
indicators and the bit-identity test read it), a stop leaves whole rows only, and the ground
station refuses a file shorter than the simulator's summary says (recording.check_truth)."""
import json

import numpy as np
import pytest

from ground_station.sitl.recording import IncompleteOutput, check_truth
from simulator.plant.trim import hover_trim
from simulator.plant.truth import TRUTH
from simulator.plant.world import World
from simulator.process.truth_log import COLUMN_NAMES, N_COLUMNS, TruthLog, fill_row

pytestmark = pytest.mark.unit


def _fly(log, n_rows, rows=None):
    """Record ``n_rows`` rows of a hovering world, 5 plant steps apart; keep each row in ``rows``."""
    trim = hover_trim(TRUTH)
    world = World(TRUTH, trim.state, trim.rotor_cmd, seed=3)
    cmd = trim.rotor_cmd.copy()
    cmd[0, 2] *= 0.9  # something moves: rows differ in every digit
    for r in range(n_rows):
        k = 5 * r
        log.record(k, k * world.dt, world.plant, cmd)
        if rows is not None:
            row = np.full(N_COLUMNS, np.nan)
            fill_row(row, k * world.dt, float(k), world.plant.x, world.plant.aux, cmd, world.plant.health,
                     float(world.plant.payload_mass), TRUTH.home_alt_m, TRUTH.rotor_radius)
            rows.append(row)
        for _ in range(5):
            world.step(cmd)


def test_streamed_file_equals_savetxt_byte_for_byte(tmp_path):
    """23 rows in batches of 7 (3 full batches and a part on close) == one np.savetxt of all 23
    with the format the log used before it streamed (fmt %.17g, ',' and a header without '#')."""
    rows = []
    log = TruthLog(TRUTH, tmp_path / "sim", flush_rows=7, flush_s=1e9)
    _fly(log, 23, rows)
    assert log.rows_written == 21 and log.n == 23  # 3 batches of 7 written, 2 rows waiting
    log.close()
    ref = tmp_path / "ref.csv"
    np.savetxt(ref, np.array(rows), delimiter=",", header=",".join(COLUMN_NAMES), comments="", fmt="%.17g")
    assert (tmp_path / "sim" / "truth.csv").read_bytes() == ref.read_bytes()
    assert log.rows_written == 23 and log.last_t_s == pytest.approx(22 * 5 * 0.002, abs=1e-12)
    assert (tmp_path / "sim" / "truth_columns.txt").read_text().startswith("column group")


def test_rows_reach_the_file_within_the_wall_interval(tmp_path):
    """A clock past FLUSH_S writes the rows at once (before the batch is full): a killed
    simulator loses at most that interval, and only whole rows."""
    now = [0.0]
    log = TruthLog(TRUTH, tmp_path, flush_rows=1000, flush_s=0.5, clock=lambda: now[0])
    _fly(log, 3)
    assert log.rows_written == 0  # 3 rows buffered, no time passed
    now[0] = 0.6
    _fly(log, 1)
    assert log.rows_written == 4  # all 4 written by the row past the interval
    lines = (tmp_path / "truth.csv").read_text().split("\n")  # the file as a kill would leave it
    assert len(lines) == 6 and lines[-1] == "" and all(len(l.split(",")) == N_COLUMNS for l in lines[:-1])


def _summary(path, **kw):
    path.write_text(json.dumps({"truth_rows": 4, "truth_last_t_s": 0.03, "outputs_incomplete": [], **kw}))


def test_the_ground_station_refuses_an_incomplete_truth_log(tmp_path):
    """check_truth: 4 rows up to 0.03 s as the summary says pass; 3 rows, another last stamp, no
    summary, or a summary naming an incomplete output are refused, naming the file."""
    csv = tmp_path / "truth.csv"
    t = np.array([[0.0], [0.01], [0.02], [0.03]])
    _summary(tmp_path / "simulator_summary.json")
    check_truth(csv, t, 0)  # complete: no exception
    with pytest.raises(IncompleteOutput, match=r"truth.csv: 3 rows up to t = 0.02 s, but the simulator wrote 4"):
        check_truth(csv, t[:3], 0)
    _summary(tmp_path / "simulator_summary.json", truth_last_t_s=0.04)
    with pytest.raises(IncompleteOutput, match="incomplete"):
        check_truth(csv, t, 0)
    _summary(tmp_path / "simulator_summary.json", outputs_incomplete=["truth.csv (2 rows written): No space"])
    with pytest.raises(IncompleteOutput, match="could not complete truth.csv"):
        check_truth(csv, t, 0)
    (tmp_path / "simulator_summary.json").unlink()
    with pytest.raises(IncompleteOutput, match="simulator_summary.json is missing"):
        check_truth(csv, t, 0)


def test_truth_ulog_holds_the_same_rows(tmp_path):
    """truth.ulg beside truth.csv: pyulog reads it; agent 2's ground-truth position (multi_id 1)
    and the payload's swing equal the CSV's columns at the same stamps to float32 rounding
    (ULog floats are 4-byte: relative 6e-8)."""
    from pyulog import ULog
    from simulator.process.truth_log import read_truth_csv
    log = TruthLog(TRUTH, tmp_path, flush_rows=4, flush_s=1e9)
    _fly(log, 10)
    log.close()
    csv = read_truth_csv(tmp_path / "truth.csv")
    ulog = ULog(str(tmp_path / "truth.ulg"))
    pos = next(d for d in ulog.data_list if d.name == "vehicle_local_position_groundtruth" and d.multi_id == 1)
    pay = next(d for d in ulog.data_list if d.name == "payload_groundtruth")
    assert list(pos.data["timestamp"]) == [round(t * 1e6) for t in csv["t"]]  # 10 rows, stamps in us
    np.testing.assert_allclose(pos.data["x"], csv["r2_n"], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(pos.data["z"], csv["r2_d"], rtol=1e-6)
    np.testing.assert_allclose(pay.data["swing_angle"], csv["swing"], rtol=1e-6, atol=1e-7)
    assert {d.name for d in ulog.data_list} == {"vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth",
                                                "vehicle_angular_velocity_groundtruth", "rotor_groundtruth",
                                                "payload_groundtruth"}


def test_an_output_that_cannot_be_completed_fails_the_stop_naming_it(tmp_path):
    """The disk refuses the last batch (the file swapped for /dev/full: ENOSPC on write): the
    simulator's stop turns exit 0 into 1, names truth.csv and the rows it did write in the
    reason and in simulator_summary.json, and the ground station's check refuses the series."""
    from simulator.plant.world_config import WorldConfig
    from simulator.process.hil_server import HilServer
    cfg = WorldConfig(start_positions_ned_m=((0.0, 5.0, -20.0), (0.0, -5.0, -20.0)))
    server = HilServer(cfg, tmp_path / "sim")
    server.truth_log = log = TruthLog(TRUTH, tmp_path / "sim", flush_rows=1000, flush_s=1e9)
    _fly(log, 3)
    log._f.close()
    log._f = open("/dev/full", "w")  # the disk is full from now on
    code = server.finish(0, "duration 1 s reached")
    summary = json.loads((tmp_path / "sim" / "simulator_summary.json").read_text())
    assert code == 1 and summary["exit_code"] == 1
    assert summary["outputs_incomplete"][0].startswith("truth.csv (0 rows written): ")
    assert "No space left on device" in summary["reason"]
    with pytest.raises(IncompleteOutput, match="could not complete truth.csv"):
        check_truth(tmp_path / "sim" / "truth.csv", np.zeros((0, 1)), 0)
