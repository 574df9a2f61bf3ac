"""The logs PX4 users' tools open, from one real ``slung sitl`` run (issue 14): a ULog per
autopilot (``logs/autopilot<i>.ulg``, PX4's topics, read by pyulog as Flight Review and
PlotJuggler read them), the truth as ULog (``sim/truth.ulg``), a ``.tlog`` of the ground
station's MAVLink link (``logs/gcs.tlog``, read by pymavlink as MAVProxy reads it), and the
truth log complete against the simulator's summary (issue 12)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.integration.conftest import short_scenario

pytestmark = pytest.mark.integration

DURATION_S = 6.0  # s of tc1: hover start and the first 6 s of leg 1, the gust from 5.5 s
PX4_TOPICS = {"vehicle_local_position", "vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_rates_setpoint",
              "vehicle_angular_velocity", "actuator_motors", "sensor_combined", "vehicle_gps_position",
              "vehicle_status", "hover_thrust_estimate", "formation_setpoint"}
EKF_POS_TOL_M = 0.5  # m: the EKF's position error in these 6 s (GNSS noise ~0.5 m 1-sigma horizontal, fused)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from tests.integration.conftest import SitlRun, free_offset
    tmp = tmp_path_factory.mktemp("logs")
    r = SitlRun(short_scenario(tmp, "tc1", DURATION_S, "tc1logs"), tmp / "run", free_offset())
    try:
        code = r.wait(240.0)
        assert code == 0, r.stderr()[-3000:]
        yield r
    finally:
        r.kill_all()


def _truth(out):
    from simulator.process.truth_log import read_truth_csv
    return read_truth_csv(out / "sim" / "truth.csv")


def test_every_autopilot_ulog_has_px4_topics_and_matches_the_truth(run):
    """pyulog opens logs/autopilot1.ulg and autopilot2.ulg; every topic is there at 100 Hz (600
    records in 6 s, +1 for t = 6 s; GNSS 10 Hz); vehicle_local_position equals the truth's
    position at the same stamps within the EKF's error; the parameters are in the header."""
    from pyulog import ULog
    truth = _truth(run.out)
    t_us = np.round(truth["t"] * 1e6).astype(np.int64)
    for agent in (1, 2):
        log = ULog(str(run.out / "logs" / f"autopilot{agent}.ulg"))
        topics = {d.name: d for d in log.data_list}
        assert PX4_TOPICS <= set(topics), sorted(PX4_TOPICS - set(topics))
        lp = topics["vehicle_local_position"].data
        n = len(lp["timestamp"])
        assert abs(n - DURATION_S * 100) <= 2, n  # 100 Hz
        assert abs(len(topics["vehicle_gps_position"].data["timestamp"]) - DURATION_S * 10) <= 2  # 10 Hz
        idx = np.searchsorted(t_us, lp["timestamp"])
        assert (t_us[idx] == lp["timestamp"]).all()  # every stamp is a truth row's stamp
        err = np.hypot(lp["x"] - truth[f"r{agent}_n"][idx], lp["y"] - truth[f"r{agent}_e"][idx])
        late = lp["timestamp"] > 2e6  # after the EKF converged (2 s)
        assert err[late].max() < EKF_POS_TOL_M, err[late].max()
        assert np.abs(lp["z"] - truth[f"r{agent}_d"][idx])[late].max() < EKF_POS_TOL_M
        st = topics["vehicle_status"].data
        assert st["arming_state"][-1] == 2 and st["nav_state"][-1] == 3 and st["system_id"][0] == agent
        motors = topics["actuator_motors"].data
        assert 0.2 < motors["control[0]"][-1] < 1.0 and np.isnan(motors["control[8]"]).all()
        assert log.initial_parameters["FORM_SP_DELAY"] == 1.0 and "MPC_USE_HTE" in log.initial_parameters
        if agent == 1:  # Agent 1's reference moves North on leg 1 (tc1: 2 m/s from t = 0)
            ref = topics["formation_setpoint"].data
            assert ref["ref_position[0]"][-1] > 5.0 and ref["mode"][-1] == 0  # L1


def test_truth_ulog_and_truth_csv_are_complete(run):
    """sim/truth.csv has the rows the summary says (601: 0..6 s at 100 Hz) and sim/truth.ulg the
    same stamps; its agent-1 position equals the CSV's to float32 rounding."""
    from pyulog import ULog
    truth = _truth(run.out)
    summary = json.loads((run.out / "sim" / "simulator_summary.json").read_text())
    assert summary["truth_rows"] == len(truth["t"]) == 601 and summary["outputs_incomplete"] == []
    assert summary["truth_last_t_s"] == pytest.approx(DURATION_S, abs=1e-9)
    log = ULog(str(run.out / "sim" / "truth.ulg"))
    pos = next(d for d in log.data_list if d.name == "vehicle_local_position_groundtruth" and d.multi_id == 0)
    np.testing.assert_allclose(pos.data["x"], truth["r1_n"], rtol=1e-6, atol=1e-5)


def test_gcs_tlog_replays_in_pymavlink(run):
    """logs/gcs.tlog: pymavlink's tlog reader gives HEARTBEATs of both vehicles (sysid 1 and 2,
    1 Hz) and of the ground station itself, the mission upload and the arm command."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(run.out / "logs" / "gcs.tlog"))
    counts: dict = {}
    while (m := log.recv_match()) is not None:
        key = (m.get_type(), m.get_srcSystem())
        counts[key] = counts.get(key, 0) + 1
    assert counts.get(("HEARTBEAT", 1), 0) >= DURATION_S / 2 and counts.get(("HEARTBEAT", 2), 0) >= DURATION_S / 2
    assert counts.get(("HEARTBEAT", 255), 0) >= 1  # the station's own (sysid 255, as QGC's)
    assert any(t == "MISSION_ITEM_INT" for t, _ in counts) and counts.get(("COMMAND_LONG", 255), 0) >= 2
