"""Mission items and the mission executor against reference.py (the runner's reference today).

The executor must reproduce tc1's smoothstep legs (SPEC-NOTES §2) and tc2's WaypointMission
(SPEC-NOTES §5). MAVLink carries waypoints in degE7, so a NED point comes back quantised:
half a unit (0.5e-7 deg) of arc on PX4's 6371 km sphere is Q = 5.56 mm. Two checks each:
exact (1e-9) against reference.py fed the *quantised* waypoints, and within the quantisation
against reference.py fed the scenario's exact numbers.
"""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.mission.executor import (MissionExecutor, MissionItemError, item_local_ned, items_from_local,
                                        payload_mass, validate_item, validate_mission, waypoint_from_local)
from autopilot.estimation.nav_geodesy import EARTH_RADIUS_PX4
from contract.mission_item import MissionItem
from autopilot.mission.reference import Leg, WaypointMission, smoothstep_trajectory
from ground_station.scenario import load_scenario
from simulator.plant.truth import TRUTH

pytestmark = pytest.mark.unit

HOME = (math.radians(TRUTH.home_lat_deg), math.radians(TRUTH.home_lon_deg), TRUTH.home_alt_m)
Q = 0.5e-7 * math.pi / 180.0 * EARTH_RADIUS_PX4  # m, half a degE7 unit of latitude arc: 5.56 mm
SLOT1 = np.array([0.0, 5.0, 0.0])  # d_bar_1 = gamma_bar / 2 for gamma_bar = [0, 10, 0] m (Section 4.3)
DT = 0.01  # s, formation period (100 Hz)


def test_quantisation_of_a_waypoint_is_within_half_a_degE7_unit():
    # Q from the definition of degE7 on PX4's sphere (nav_geodesy.EARTH_RADIUS_PX4)
    assert Q == pytest.approx(5.56e-3, abs=1e-5)
    worst = 0.0
    for ned in ([15.0, 0.0, -20.0], [35.0, 0.0, -20.0], [-10.0, 10.0, -50.0], [123.4, -56.7, -80.25]):
        item = waypoint_from_local(0, ned, HOME, 5.0, 0.5)
        back = item_local_ned(item, HOME)
        assert abs(back[0] - ned[0]) <= Q * 1.0001
        assert abs(back[1] - ned[1]) <= Q * math.cos(HOME[0]) * 1.0001  # a longitude unit is cos(lat) shorter
        assert back[2] == ned[2]  # altitude is float32 metres: exact for these values
        worst = max(worst, float(np.max(np.abs(back - ned))))
    assert worst > 1e-4  # the quantisation is real (not an identity by accident)


@pytest.mark.parametrize("item, result, word", [
    (MissionItem(0, 6, 84, x=455026000, y=91560000, z=20.0), mavlink.MAV_MISSION_UNSUPPORTED, "command 84"),  # VTOL takeoff
    (MissionItem(0, 6, 16, 5.0, 0.5, x=910000000, y=91560000, z=20.0), mavlink.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    (MissionItem(0, 6, 16, 5.0, 0.5, x=455026000, y=-1800000001, z=20.0), mavlink.MAV_MISSION_INVALID_PARAM6_Y, "longitude"),
    (MissionItem(0, 6, 16, 5.0, 0.5, x=455026000, y=91560000, z=-5.0), mavlink.MAV_MISSION_INVALID_PARAM7, "altitude"),
    (MissionItem(0, 6, 16, 5.0, 0.5, x=455026000, y=91560000, z=float("nan")), mavlink.MAV_MISSION_INVALID_PARAM7, "altitude"),
    (MissionItem(0, 6, 16, -1.0, 0.5, x=455026000, y=91560000, z=20.0), mavlink.MAV_MISSION_INVALID_PARAM1, "hold"),
    (MissionItem(0, 6, 16, 5.0, -0.5, x=455026000, y=91560000, z=20.0), mavlink.MAV_MISSION_INVALID_PARAM2, "radius"),
    (MissionItem(0, 1, 16, 5.0, 0.5, x=455026000, y=91560000, z=20.0), mavlink.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
    (MissionItem(0, 2, 31010, 0.05), mavlink.MAV_MISSION_INVALID_PARAM1, "mass"),
    (MissionItem(0, 2, 31010, 2500.0), mavlink.MAV_MISSION_INVALID_PARAM1, "mass"),
    (MissionItem(0, 2, 178, 1.0, 99.0), mavlink.MAV_MISSION_INVALID_PARAM2, "speed"),
    (MissionItem(0, 6, 16, 5.0, 0.5, x=455026000, y=91560000, z=20.0, autocontinue=0), mavlink.MAV_MISSION_UNSUPPORTED, "autocontinue"),
])
def test_invalid_items_get_the_mavlink_result_of_their_field(item, result, word):
    # MAV_MISSION_RESULT per field: common.xml (PARAM1 = param1, PARAM5_X = x/lat, PARAM7 = z/alt)
    with pytest.raises(MissionItemError) as e:
        validate_item(item)
    assert e.value.result == result
    assert word in str(e.value)


def test_sequence_numbers_must_count_up():
    items = [payload_mass(0, 150.0), payload_mass(2, 125.0)]
    with pytest.raises(MissionItemError) as e:
        validate_mission(items)
    assert e.value.result == mavlink.MAV_MISSION_INVALID_SEQUENCE


# --- tc1: smoothstep legs ---

def tc1_items():
    # sitl.md "Missions": tc1 as a mission
    return items_from_local([("speed", 1.0), ("waypoint", (15.0, 0.0, -20.0), 10.0, 1000.0),
                             ("speed", 1.3333333), ("waypoint", (35.0, 0.0, -20.0), 10.0, 1000.0)], HOME)


def run_executor(ex, t_end, agent=lambda t, ex: np.zeros(3)):
    out = []
    ex.start(0.0)
    for k in range(int(round(t_end / DT)) + 1):
        t = k * DT
        r, v, jump, ev = ex.update(t, agent(t, ex))
        out.append((t, r, v, jump, ev))
    return out


def test_tc1_executor_is_the_smoothstep_timeline_of_its_quantised_waypoints():
    items = tc1_items()
    start = np.array([0.0, 0.0, -20.0])
    w1, w2 = item_local_ned(items[1], HOME), item_local_ned(items[3], HOME)
    v1, v2 = items[0].param2, items[2].param2  # float32 speeds as MAVLink carries them
    T1 = np.linalg.norm(w1 - start) / v1
    T2 = np.linalg.norm(w2 - w1) / v2
    # arrival, hold 10 s from arrival, next leg at once (sitl.md: tc1 timing)
    legs = [Leg(0.0, T1, tuple(start), tuple(w1)), Leg(T1 + 10.0, T1 + 10.0 + T2, tuple(w1), tuple(w2))]
    ex = MissionExecutor(items, HOME, SLOT1, start, 60.0)
    rows = run_executor(ex, 55.0)
    err_r = max(np.max(np.abs(r - smoothstep_trajectory(legs, t)[0])) for t, r, v, j, e in rows)
    err_v = max(np.max(np.abs(v - smoothstep_trajectory(legs, t)[1])) for t, r, v, j, e in rows)
    assert err_r < 1e-9 and err_v < 1e-9
    assert all(not np.any(j) for *_, j, e in rows)  # smooth: never a step
    reached = [(t, e.seq) for t, r, v, j, ev in rows for e in ev if e.kind == "reached"]
    # first sample at or after the analytic completion times T1 + 10 and T1 + 20 + T2
    assert [s for _, s in reached] == [1, 3]
    assert reached[0][0] == pytest.approx(math.ceil((T1 + 10.0) / DT - 1e-6) * DT, abs=1e-9)
    assert ex.finished and ex.finished_at_s == pytest.approx(T1 + 20.0 + T2, abs=1e-9)


def test_tc1_executor_matches_the_runner_legs_within_the_quantisation():
    legs = [Leg(*leg) for leg in load_scenario("tc1").legs]
    ex = MissionExecutor(tc1_items(), HOME, SLOT1, np.array([0.0, 0.0, -20.0]), 60.0)
    rows = run_executor(ex, 50.0)
    err_r = max(np.max(np.abs(r - smoothstep_trajectory(legs, t)[0])) for t, r, v, j, e in rows)
    err_v = max(np.max(np.abs(v - smoothstep_trajectory(legs, t)[1])) for t, r, v, j, e in rows)
    # end-point errors <= Q and a start-time shift <= Q / v of the second leg at its 2 m/s peak
    # (1.5 x 20 m / 15 s) add up to less than 2.5 Q = 1.4 cm; velocity: (Q / 15 s) x 1.5 x 2 + peak
    # acceleration 0.53 m/s^2 x Q / v: < 5 mm/s
    assert err_r < 2.5 * Q
    assert err_v < 5e-3
    assert err_r > 1e-5  # the quantisation shows (so the bound is what is tested)
    print(f"tc1: max |r - r_legs| = {err_r * 1e3:.2f} mm, max |v - v_legs| = {err_v * 1e3:.2f} mm/s")


# --- tc2: step reference, acceptance by Agent 1's slot ---

def tc2_items(s):
    steps = []
    for wp in s.waypoints:  # sitl.md: WAYPOINT hold 5 s radius 0.5 m, then USER_1 with m_i
        steps += [("waypoint", wp.ned_m, s.hold_s, s.acceptance_radius_m), ("payload", wp.payload_mass_kg)]
    return items_from_local(steps, HOME)


def tc2_agent(index, t, moved_at):
    """Synthetic Agent 1: 2 m outside its slot for 3 s after each switch, then 0.1 m inside;
    never inside at waypoint 3 (index 2: a timeout), and out again for 0.5 s during the hold of
    waypoint 5 (index 4: restarts the hold clock)."""
    dt = t - moved_at
    outside = dt < 3.0 or index == 2 or (index == 4 and 5.0 <= dt < 5.5)
    return np.array([2.0 if outside else 0.1, 0.0, 0.0])


@pytest.mark.parametrize("quantised", [True, False])
def test_tc2_executor_reproduces_waypoint_mission(quantised):
    s = load_scenario("tc2")
    items = tc2_items(s)
    timeout = 20.0  # s, shorter than MIS_WP_TOUT's 60 s to keep the test fast
    wps = np.array([item_local_ned(it, HOME) for it in items[::2]]) if quantised else np.array([w.ned_m for w in s.waypoints])
    start = np.array(s.start_reference_ned_m)
    ref = WaypointMission(wps, SLOT1, start, s.acceptance_radius_m, s.hold_s, timeout)
    ex = MissionExecutor(items, HOME, SLOT1, start, timeout)
    ex.start(0.0)
    ref_events, ex_events, err_r, jumps_equal = [], [], 0.0, True
    for k in range(int(200.0 / DT)):
        t = k * DT
        idx = min(ref.index, len(wps) - 1)
        pos = wps[idx] + SLOT1 + tc2_agent(ref.index, t, ref.moved_at)
        r_prev = ref.reference()[0]
        for kind, i in ref.update(t, pos):
            ref_events.append((k, kind, i))
        r_ref, v_ref = ref.reference()
        r, v, jump, ev = ex.update(t, pos)
        for e in ev:
            if e.kind in ("reached", "timeout"):
                ex_events.append((k, e.kind, e.seq // 2))  # waypoint i is item 2 i
            elif e.kind in ("payload_mass", "payload_skipped"):
                ex_events.append((k, e.kind, e.value))
        err_r = max(err_r, float(np.max(np.abs(r - r_ref))), float(np.max(np.abs(v - v_ref))))
        if k > 0:  # at t = 0 the executor reports the start step, WaypointMission none (see report)
            jumps_equal &= bool(np.all(np.abs(jump - (r_ref - r_prev)) <= (1e-9 if quantised else 2 * Q)))
        if ref.finished and ex.finished:
            break
    assert ref.finished and ex.finished
    # same events at the same samples; payload masses of Table 2 when WP_i is reached, none after a timeout
    masses = {i: w.payload_mass_kg for i, w in enumerate(s.waypoints)}
    expected = []
    for k, kind, i in ref_events:
        expected.append((k, kind, i))
        expected.append((k, "payload_mass" if kind == "reached" else "payload_skipped", pytest.approx(masses[i], abs=1e-4)))
    assert ex_events == expected
    assert [i for _, kind, i in ref_events if kind == "timeout"] == [2]  # the agent never enters at WP3
    assert sum(kind == "reached" for _, kind, _ in ref_events) == 6
    assert ex.timed_out == [2 * i for i in ref.timed_out]
    assert ex.finished_at_s == pytest.approx(ref.finished_at, abs=1e-9)
    assert err_r <= (1e-9 if quantised else Q * 1.0001)
    assert jumps_equal


def test_reference_holds_before_start_and_steps_at_start():
    items = items_from_local([("payload", 150.0), ("waypoint", (10.0, 0.0, -50.0), 5.0, 0.5)], HOME)
    ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0)
    r, v, jump, ev = ex.update(0.0, np.zeros(3))
    assert np.array_equal(r, [0.0, 0.0, -50.0]) and ev == []  # not started: holds the start reference
    ex.start(1.0)
    r, v, jump, ev = ex.update(1.0, np.zeros(3))
    assert [e.kind for e in ev] == ["payload_mass", "current"] and ev[0].value == 150.0 and ev[1].seq == 1
    assert jump[0] == pytest.approx(10.0, abs=Q) and r[0] == pytest.approx(10.0, abs=Q)


def test_horizontal_only_acceptance_ignores_height():
    items = items_from_local([("waypoint", (10.0, 0.0, -50.0), 1.0, 0.5)], HOME)
    for horizontal, expect in ((False, []), (True, [1.0])):
        ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0,
                             acceptance="horizontal" if horizontal else "slot")
        ex.start(0.0)
        pos = item_local_ned(items[0], HOME) + SLOT1 + [0.0, 0.0, 3.0]  # 3 m low (SPEC-NOTES §5 option)
        done = [k * DT for k in range(300) for e in ex.update(k * DT, pos)[3] if e.kind == "reached"]
        assert done == pytest.approx(expect, abs=1e-9)


def test_centre_acceptance_cancels_a_symmetric_inward_pull():
    """SPEC-NOTES §5 reading (MIS_ACC_MODE 2 / 3): a heavier load pulls both vehicles 1.2 m inward
    and 3 m low. Agent 1 alone is never inside 0.5 m of its slot; the formation's centre
    (r_1 + r_2) / 2 is exactly at the waypoint in North/East (the pulls cancel) and 3 m low in 3D."""
    items = items_from_local([("waypoint", (10.0, 0.0, -50.0), 1.0, 0.5)], HOME)
    target = item_local_ned(items[0], HOME)
    pull = np.array([0.0, 1.2, 0.0])
    low = np.array([0.0, 0.0, 3.0])
    p1, p2 = target + SLOT1 - pull + low, target - SLOT1 + pull + low
    expect = {"slot": [], "horizontal": [], "centre": [], "centre-horizontal": [1.0]}
    for mode, want in expect.items():
        ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0, acceptance=mode)
        ex.start(0.0)
        done = [k * DT for k in range(300) for e in ex.update(k * DT, p1, p2)[3] if e.kind == "reached"]
        assert done == pytest.approx(want, abs=1e-9), mode
    ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0, acceptance="centre")
    ex.start(0.0)
    with pytest.raises(ValueError, match="needs Agent 2's position"):
        ex.update(0.0, p1)


def test_timed_out_waypoint_payload_is_skipped_or_applied():
    """MIS_TOUT_PAYLD: the USER_1 item after a waypoint that timed out (60 s after the step) is
    skipped (0, the literal reading) or applied (1) at the timeout."""
    items = items_from_local([("waypoint", (10.0, 0.0, -50.0), 5.0, 0.5), ("payload", 150.0),
                              ("waypoint", (10.0, -10.0, -50.0), 5.0, 0.5)], HOME)
    far = np.array([0.0, 0.0, -50.0])  # never reaches WP1
    for mode, kind in (("skip", "payload_skipped"), ("apply", "payload_mass")):
        ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0, timeout_payload=mode)
        ex.start(0.0)
        events = [(k * DT, e) for k in range(6100) for e in ex.update(k * DT, far)[3]]
        out = [(t, e.value) for t, e in events if e.kind == kind]
        assert out == [(pytest.approx(60.0, abs=1e-9), 150.0)], mode
        assert [e.kind for _, e in events].count("timeout") == 1


def test_mission_options_map_the_served_parameters():
    from autopilot.mission.executor import mission_options
    assert mission_options({"MIS_ACC_MODE": 3.0, "MIS_TOUT_PAYLD": 1.0, "MIS_ACC_RAD": 0.7}) == {
        "default_radius_m": 0.7, "acceptance": "centre-horizontal", "timeout_payload": "apply",
        "rtl_return_alt_m": 60.0, "rtl_descend_alt_m": 20.0,  # RTL_RETURN_ALT, RTL_DESCEND_ALT defaults
        "default_speed_m_s": 0.0}  # MPC_XY_CRUISE's default: steps (tc1, tc2)


def test_a_plan_without_change_speed_flies_the_cruise_speed():
    """MPC_XY_CRUISE 2 m/s (PX4 flies a plan without DO_CHANGE_SPEED at its cruise speed): the 30 m
    leg is the smoothstep of duration 30 m / 2 m/s = 15 s (SPEC-NOTES §2): half way at 7.5 s, peak
    speed 1.5 x 2 m/s at mid-leg (d/dt of 3 s^2 - 2 s^3 at s = 1/2: 1.5 / T), no jump; 0 (the
    default) steps as before."""
    from autopilot.mission.executor import mission_options
    steps = [("waypoint", (30.0, 0.0, -50.0), 0.0, 0.5), ("speed", 4.0), ("speed", -2.0),
             ("waypoint", (0.0, 0.0, -50.0), 0.0, 0.5)]
    items = items_from_local(steps, HOME)
    ex = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0,
                         **mission_options({"MPC_XY_CRUISE": 2.0}))
    ex.start(0.0)
    r, v, jump, _ = ex.update(0.0, np.zeros(3))
    assert np.all(jump == 0.0) and r[0] == pytest.approx(0.0, abs=Q)
    r, v, _, _ = ex.update(7.5, np.zeros(3))
    assert r[0] == pytest.approx(15.0, abs=2 * Q) and v[0] == pytest.approx(1.5 * 2.0, rel=1e-6)
    assert ex.speed_m_s == 2.0
    step = MissionExecutor(items, HOME, SLOT1, [0.0, 0.0, -50.0], 60.0, **mission_options({}))
    step.start(0.0)
    r, v, jump, _ = step.update(0.0, np.zeros(3))
    assert jump[0] == pytest.approx(30.0, abs=Q)  # MPC_XY_CRUISE 0: the reference steps (SPEC-NOTES §5)
