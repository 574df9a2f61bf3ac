"""The logs PX4 users' tools open, from one real ``slung sitl`` run (issue 14): a ULog per
autopilot (``logs/vehicle<i>.ulg``, PX4's topics, read by pyulog as Flight Review and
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
              "vehicle_status", "hover_thrust_estimate", "vehicle_acceleration", "vehicle_thrust_setpoint",
              "formation_setpoint", "formation_l1_estimate", "formation_swing_estimate"}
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
    """pyulog opens logs/vehicle1.ulg and vehicle2.ulg; every topic is there at 100 Hz (600
    records in 6 s, +1 for t = 6 s; GNSS 10 Hz); vehicle_local_position equals the truth's
    position at the same stamps within the EKF's error; the parameters are in the header."""
    from pyulog import ULog
    truth = _truth(run.out)
    t_us = np.round(truth["t"] * 1e6).astype(np.int64)
    for agent in (1, 2):
        log = ULog(str(run.out / "logs" / f"vehicle{agent}.ulg"))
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
        assert topics["formation_setpoint"].data["mode"][-1] == 0  # L1
        assert ("formation_reference" in topics) == (agent == 1)  # vehicle 1 builds the Reference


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


ACC_BIAS_MAX = 0.4  # m/s^2, EKF_ACC_B_LIM (estimator_params.py; PX4's EKF2_ABL_LIM): |raw - corrected| per axis
ACC_MEAN_TOL = 0.05  # m/s^2 per axis: the EKF's remaining bias error after 2 s
ACC_RMS_TOL = 0.2  # m/s^2: IMU noise per sample, lever arm, a 20 ms central difference (measured 0.045 and 0.071)
F32_REL = 2.0 ** -23  # float32's relative rounding (ULog floats) of float64 series values


def _at(series_t, stamps_us):
    """Row index of each stamp [us] in the series' t [s] (every stamp must be a row's)."""
    t_us = np.round(series_t * 1e6).astype(np.int64)
    idx = np.searchsorted(t_us, stamps_us)
    assert (idx < len(t_us)).all() and (t_us[idx] == stamps_us).all()
    return idx


def _close(ulog_values, series_values, what):
    """ULog float32 against the float64 series: equal to float32 rounding (one ulp of the value,
    plus 1e-30 for exact zeros)."""
    bound = np.abs(series_values) * F32_REL + 1e-30
    err = np.abs(ulog_values - series_values)
    assert (err <= bound).all(), (what, float(err.max()))


def test_formation_topics_equal_the_time_series_at_their_stamps(run):
    """formation_setpoint.accel, formation_l1_estimate.accel (agents 1, 2),
    formation_swing_estimate (agent 1: the swing the series records is node 1's) and
    formation_reference (vehicle 1) at their timestamp_sample equal timeseries.csv's a_sp<i>,
    a_l1_<i>, swing_est, swing_rate_est and r_ref, v_ref, wp_index at that t, to float32 rounding;
    each topic is logged every formation step (100 Hz, 600 records in 6 s, +1)."""
    from pyulog import ULog
    data = np.genfromtxt(run.out / "timeseries.csv", delimiter=",", names=True)
    ts = {name: data[name] for name in data.dtype.names}
    for agent in (1, 2):
        log = ULog(str(run.out / "logs" / f"vehicle{agent}.ulg"))
        topics = {d.name: d.data for d in log.data_list}
        for name in ("formation_setpoint", "formation_l1_estimate", "formation_swing_estimate") + (
                ("formation_reference",) if agent == 1 else ()):
            assert abs(len(topics[name]["timestamp"]) - (DURATION_S * 100 + 1)) <= 1, name  # 100 Hz
        sp = topics["formation_setpoint"]
        have = sp["timestamp_sample"] > 0  # step 0 flies the trim (FORM_SP_DELAY 1: no setpoint yet)
        assert have.sum() >= DURATION_S * 100 - 1 and (sp["timestamp"][have] - sp["timestamp_sample"][have] == 10_000).all()
        idx = _at(ts["t"], sp["timestamp_sample"][have])
        for j, c in enumerate("ned"):
            _close(sp[f"accel[{j}]"][have], ts[f"a_sp{agent}_{c}"][idx], f"a_sp{agent}_{c}")
            l1 = topics["formation_l1_estimate"]
            _close(l1[f"accel[{j}]"][have], ts[f"a_l1_{agent}_{c}"][idx], f"a_l1_{agent}_{c}")
        assert np.abs(topics["formation_l1_estimate"]["accel[0]"][have]).max() > 1e-4  # the L1 layer acts
        if agent == 1:
            sw = topics["formation_swing_estimate"]
            _close(sw["zeta"][have], ts["swing_est"][idx], "swing_est")
            _close(sw["zeta_dot"][have], ts["swing_rate_est"][idx], "swing_rate_est")
            ref = topics["formation_reference"]
            assert (ref["timestamp_sample"] == ref["timestamp"]).all()
            k = _at(ts["t"], ref["timestamp_sample"])
            for j, c in enumerate("ned"):
                _close(ref[f"position[{j}]"], ts[f"r_ref_{c}"][k], f"r_ref_{c}")
                _close(ref[f"velocity[{j}]"], ts[f"v_ref_{c}"][k], f"v_ref_{c}")
            assert (ref["mission_index"] == ts["wp_index"][k]).all()
            assert ref["position[0]"][-1] > 5.0  # tc1's leg 1: North at 2 m/s from t = 0


def test_vehicle_acceleration_and_thrust_setpoint(run):
    """vehicle_acceleration (100 Hz) is the specific force in body FRD: against the truth's
    (dv/dt - g e_z in NED by central differences of truth.csv's velocity, rotated into the body
    by its quaternion) the mean error is below ACC_MEAN_TOL and the RMS below ACC_RMS_TOL (the
    IMU's per-sample noise, lever arm and the finite difference); it is the raw sample minus the
    EKF's bias (|sensor_combined - vehicle_acceleration| = |bias| below the EKF's bias limit);
    vehicle_thrust_setpoint.xyz = (0, 0, vehicle_rates_setpoint.thrust_body[2]), in (-1, 0)."""
    from pyulog import ULog
    from contract.frames import quat_to_dcm
    g = 9.80665  # m/s^2, the plant's standard gravity
    truth = _truth(run.out)
    t_us = np.round(truth["t"] * 1e6).astype(np.int64)
    dt = np.diff(truth["t"])[0]
    for agent in (1, 2):
        topics = {d.name: d.data for d in ULog(str(run.out / "logs" / f"vehicle{agent}.ulg")).data_list}
        acc = topics["vehicle_acceleration"]
        assert abs(len(acc["timestamp"]) - (DURATION_S * 100 + 1)) <= 1
        f = np.column_stack([acc[f"xyz[{j}]"] for j in range(3)])
        sc = topics["sensor_combined"]
        raw = np.column_stack([sc[f"accelerometer_m_s2[{j}]"] for j in range(3)])
        assert np.abs(raw - f).max() < ACC_BIAS_MAX, np.abs(raw - f).max()
        idx = np.searchsorted(t_us, acc["timestamp"])
        ok = (idx > 0) & (idx < len(t_us) - 1) & (acc["timestamp"] > 2e6)  # after the EKF converged
        k = idx[ok]
        v = np.column_stack([truth[f"v{agent}_{c}"] for c in "ned"])
        a_ned = (v[k + 1] - v[k - 1]) / (2 * dt) - np.array([0.0, 0.0, g])
        q = np.column_stack([truth[f"q{agent}_{c}"] for c in "wxyz"])
        f_true = np.array([quat_to_dcm(q[i]).T @ a_ned[n] for n, i in enumerate(k)])
        err = f[ok] - f_true
        assert np.abs(err.mean(axis=0)).max() < ACC_MEAN_TOL, err.mean(axis=0)
        assert np.sqrt((err ** 2).mean()) < ACC_RMS_TOL, np.sqrt((err ** 2).mean())
        assert abs(f[ok][:, 2].mean() + g) < 0.5  # near a hover: -g on z
        th = topics["vehicle_thrust_setpoint"]
        rs = topics["vehicle_rates_setpoint"]
        assert (th["xyz[0]"] == 0).all() and (th["xyz[1]"] == 0).all()
        assert (th["xyz[2]"] == rs["thrust_body[2]"]).all() and (-1 < th["xyz[2]"][ok]).all() and (th["xyz[2]"][ok] < 0).all()
