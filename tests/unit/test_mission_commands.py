"""Missions as QGroundControl, MAVSDK and MAVProxy make them (issue 13) and the capability checks
before they are accepted (issue 12): every item type and frame flown by the executor, the WPL
home row, a .plan with Takeoff and RTL, and the refusal texts.

Golden values: positions from the PX4 sphere (R = 6371000 m: 100 m North is 100 / R rad of
latitude) up to the degE7 quantisation (1.1 cm); the smoothstep's duration distance / speed
(SPEC-NOTES §2); PX4's RTL (climb to RTL_RETURN_ALT if lower, home, descend to RTL_DESCEND_ALT);
Eq. (22) with SPEC-NOTES §1 for the trim forces behind the liftable mass.
"""
import math
import os
import re

import numpy as np
import pytest
from pymavlink import mavutil, mavwp
from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimation.nav_geodesy import EARTH_RADIUS_PX4
from autopilot.mission.checks import (MissionItemError, MissionLimits, check_capability, is_home_row, max_payload_kg,
                                      validate_item)
from autopilot.mission.executor import MissionExecutor, item_local_ned
from autopilot.mission.modes import mode_items
from autopilot.protocols.mission_protocol import MissionProtocol, item_to_msg
from autopilot.protocols.param_server import ParamServer
from contract.mission_item import MissionItem
from ground_station.missions.mission_io import read_mission
from ground_station.scenario import MISSION_DIR

pytestmark = pytest.mark.unit

HOME = (math.radians(45.5026), math.radians(9.1560), 122.0)  # simulator/plant/truth.py home
LAT0_E7, LON0_E7 = 455026000, 91560000
SLOT1 = np.array([0.0, 5.0, 0.0])  # d_bar_1 for gamma_bar = [0, 10, 0] m
DT = 0.01  # s, the formation period
PARAMS = ParamServer().values
LIMITS = MissionLimits.from_params(PARAMS, HOME)
QUANT_M = 0.012  # m, one degE7 of latitude (1.1 cm)
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
PARSER = mavlink.MAVLink(None)


def north_e7(north_m: float) -> int:
    """degE7 latitude of the point ``north_m`` due North of home on the PX4 sphere."""
    return round(math.degrees(HOME[0] + north_m / EARTH_RADIUS_PX4) * 1e7)


def fly(items, start, t_end, speed_items=(), **kw):
    """Run a mission with Agent 1 exactly at its slot of the reference (perfect tracking) at
    100 Hz; returns (events [(t, kind, seq)], reference positions by sample)."""
    ex = MissionExecutor(items, HOME, SLOT1, start, 60.0, acceptance="slot", **kw)
    ex.start(0.0)
    r = np.asarray(start, float)
    events, refs = [], []
    for k in range(int(round(t_end / DT)) + 1):
        t = k * DT
        r, _, _, evs = ex.update(t, r + SLOT1)
        events += [(t, e.kind, e.seq) for e in evs]
        refs.append(r.copy())
    return ex, events, np.array(refs)


def distinct(refs):
    """The successive distinct reference points (step mode)."""
    out = [refs[0]]
    for r in refs[1:]:
        if np.max(np.abs(r - out[-1])) > 1e-9:
            out.append(r)
    return np.array(out)


@pytest.mark.parametrize("frame, z", [(0, 152.0), (3, 30.0), (5, 152.0), (6, 30.0)])
def test_waypoint_in_every_global_frame_is_the_geodesic_point(frame, z):
    """100 m North at 30 m above home: frames 0/5 carry AMSL (home 122 m + 30), 3/6 relative."""
    item = MissionItem(0, frame, 16, 0.0, 0.0, 0.0, math.nan, north_e7(100.0), LON0_E7, z)
    validate_item(item)
    check_capability(item, LIMITS)
    target = item_local_ned(item, HOME)
    assert target == pytest.approx([100.0, 0.0, -30.0], abs=QUANT_M)
    _, events, refs = fly([item], [0.0, 0.0, -20.0], 0.05)
    assert refs[0] == pytest.approx(target, abs=1e-12)  # step mode: the reference jumps there
    assert (DT, "reached", 0) in events  # hold 0: reached at the first sample Agent 1 is at its new slot


def test_loiter_time_holds_its_time_even_beyond_the_waypoint_timeout():
    """NAV_LOITER_TIME 90 s (longer than MIS_WP_TOUT 60 s): reached at 90 s, not timed out."""
    item = MissionItem(0, 6, 19, 90.0, 0.0, 0.0, 0.0, north_e7(20.0), LON0_E7, 30.0)
    _, events, refs = fly([item], [0.0, 0.0, -30.0], 91.0)
    reached = [t for t, k, s in events if k == "reached"]
    # Agent 1 is at the new slot from the sample after the step (0.01 s): 90 s later
    assert reached == [pytest.approx(90.0 + DT, abs=1e-9)] and not [e for e in events if e[1] == "timeout"]
    assert refs[-1] == pytest.approx([20.0, 0.0, -30.0], abs=QUANT_M)


def test_takeoff_climbs_where_the_formation_is_or_flies_to_its_point():
    """PX4's in-air takeoff: x = y = 0 -> straight up to z where the reference is; else the point."""
    up = MissionItem(0, 6, 22, z=35.0)
    _, events, refs = fly([up], [5.0, -3.0, -20.0], 0.05)
    assert refs[-1] == pytest.approx([5.0, -3.0, -35.0], abs=1e-12)
    assert [k for _, k, _ in events][:2] == ["current", "reached"]
    there = MissionItem(0, 3, 22, 0.0, 0.0, 0.0, math.nan, north_e7(10.0), LON0_E7, 25.0)
    _, _, refs = fly([there], [0.0, 0.0, -20.0], 0.05)
    assert refs[-1] == pytest.approx([10.0, 0.0, -25.0], abs=QUANT_M)


def test_rtl_climbs_returns_and_descends_as_px4_does():
    """From 30 m North at 20 m: climb to RTL_RETURN_ALT 60 m, home at 60 m, descend to
    RTL_DESCEND_ALT 20 m and hover; one MISSION_ITEM_REACHED after the last phase."""
    _, events, refs = fly([MissionItem(0, 2, 20)], [30.0, 0.0, -20.0], 1.0)
    assert distinct(refs) == pytest.approx(np.array([[30.0, 0.0, -60.0], [0.0, 0.0, -60.0], [0.0, 0.0, -20.0]]))
    assert [(k, s) for _, k, s in events] == [("current", 0), ("reached", 0), ("finished", 0)]
    # already above RTL_RETURN_ALT: no climb, home at the current height
    _, _, refs = fly([MissionItem(0, 2, 20)], [30.0, 0.0, -80.0], 1.0)
    assert distinct(refs) == pytest.approx(np.array([[0.0, 0.0, -80.0], [0.0, 0.0, -20.0]]))


def test_rtl_at_a_speed_takes_distance_over_speed_per_leg():
    """2 m/s from 30 m North at 60 m: home leg 30 m / 2 = 15 s (half way at 7.5 s: the
    smoothstep's midpoint), descent 40 m / 2 = 20 s: done at 35 s."""
    speed = MissionItem(0, 2, 178, 1.0, 2.0, -1.0)
    ex, events, refs = fly([speed, MissionItem(1, 2, 20)], [30.0, 0.0, -60.0], 36.0)
    assert refs[750] == pytest.approx([15.0, 0.0, -60.0], abs=1e-9)
    assert refs[1500] == pytest.approx([0.0, 0.0, -60.0], abs=1e-9)
    assert ex.finished_at_s == pytest.approx(35.0, abs=DT)


def test_land_hovers_at_the_descend_height_for_good():
    """NAV_LAND, no ground model: down to RTL_DESCEND_ALT (20 m) where it is, reached, held."""
    ex, events, refs = fly([MissionItem(0, 2, 21)], [12.0, 4.0, -50.0], 2.0)
    assert refs[-1] == pytest.approx([12.0, 4.0, -20.0], abs=1e-12) and ex.finished
    assert [(k, s) for _, k, s in events] == [("current", 0), ("reached", 0), ("finished", 0)]
    _, _, refs = fly([MissionItem(0, 2, 21)], [12.0, 4.0, -50.0], 0.5, rtl_descend_alt_m=30.0)
    assert refs[-1] == pytest.approx([12.0, 4.0, -30.0], abs=1e-12)


def test_delay_holds_the_reference_for_its_time():
    item = MissionItem(0, 2, 93, 7.0, -1.0, -1.0, -1.0)
    ex, events, refs = fly([item], [3.0, 2.0, -40.0], 8.0)
    assert np.all(np.abs(refs - [3.0, 2.0, -40.0]) < 1e-12)
    assert ex.finished_at_s == pytest.approx(7.0, abs=1e-9)
    with pytest.raises(MissionItemError, match="time-of-day"):  # the UTC form (param1 -1)
        validate_item(MissionItem(0, 2, 93, -1.0, 12.0, 30.0, 0.0))


def test_change_speed_minus_one_keeps_and_minus_two_restores_the_default():
    wp = MissionItem(2, 6, 16, 0.0, 0.0, 0.0, math.nan, north_e7(20.0), LON0_E7, 20.0)
    keep = [MissionItem(0, 2, 178, 1.0, 2.0, -1.0), MissionItem(1, 2, 178, 1.0, -1.0, -1.0), wp]
    ex, _, refs = fly(keep, [0.0, 0.0, -20.0], 11.0)
    assert refs[500][0] == pytest.approx(10.0, abs=QUANT_M)  # 2 m/s kept: half of 20 m at 5 s
    default = [keep[0], MissionItem(1, 2, 178, 1.0, -2.0, -1.0), wp]
    _, _, refs = fly(default, [0.0, 0.0, -20.0], 0.05)
    assert refs[0][0] == pytest.approx(20.0, abs=QUANT_M)  # the default: a step


def test_wpl_home_row_is_recognised_and_not_flown():
    row = MissionItem(0, 0, 16, 0.0, 0.0, 0.0, 0.0, LAT0_E7, LON0_E7, 122.0)
    assert is_home_row(row, HOME)
    assert not is_home_row(MissionItem(0, 6, 16, x=LAT0_E7, y=LON0_E7, z=0.0), HOME)  # relative frame
    assert not is_home_row(MissionItem(0, 0, 16, x=LAT0_E7, y=LON0_E7, z=172.0), HOME)  # 50 m up: a waypoint
    assert not is_home_row(MissionItem(1, 0, 16, x=LAT0_E7, y=LON0_E7, z=122.0), HOME)  # not item 0
    wp = MissionItem(1, 6, 16, 0.0, 0.0, 0.0, math.nan, north_e7(20.0), LON0_E7, 20.0)
    ex, events, _ = fly([row, wp], [0.0, 0.0, -20.0], 0.05)
    assert events[0][1:] == ("current", 1) and ex.waypoint_count == 1


def mavproxy_items(path):
    """What MAVProxy's ``wp load`` sends: pymavlink's MAVWPLoader rows (home row included) as
    MISSION_ITEM_INT with x, y = int(deg * 1e7) (MAVProxy mission_item_protocol.wp_to_mission_item_int)."""
    os.environ["MAVLINK20"] = "1"  # as MAVProxy runs it (MAVLink 2: mission_type in MISSION_ITEM)
    mavutil.set_dialect("common")
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    loader.load(str(path))
    out = []
    for k in range(loader.count()):
        w = loader.wp(k)
        x, y = (int(w.x * 1.0e7), int(w.y * 1.0e7)) if w.command == 16 else (int(w.x), int(w.y))
        out.append(MissionItem(w.seq, w.frame, w.command, w.param1, w.param2, w.param3, w.param4, x, y, w.z,
                               w.autocontinue))
    return out


def upload(proto, items):
    """A GCS upload through the protocol; the final replies as the handler made them (not cut)."""
    replies = proto.handle(PARSER.parse_buffer(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0).pack(GCS))[0], 0)
    t = 0
    while replies and replies[0].get_type() == "MISSION_REQUEST_INT":
        t += 10_000
        msg = item_to_msg(items[replies[0].seq], 1, 1, replies[0].seq == 0)
        replies = proto.handle(PARSER.parse_buffer(msg.pack(GCS))[0], t)
    return replies


def test_mavproxy_wp_load_of_tc1_is_accepted_and_flies_tc1():
    """mission_files/tc1.waypoints as MAVProxy sends it (5 items, the home row first): accepted,
    and flown with the timeline of tc1's own 4-item mission (Eq. (49): holds end at 25 and 50 s)."""
    items = mavproxy_items(MISSION_DIR / "tc1.waypoints")
    assert len(items) == 5 and items[0].frame == 0 and items[0].z == 122.0
    proto = MissionProtocol(limits=lambda: LIMITS)
    replies = upload(proto, items)
    assert replies[0].type == mavlink.MAV_MISSION_ACCEPTED and len(proto.items) == 5
    assert "WPL home row" in replies[1].text
    _, events, _ = fly(items, [0.0, 0.0, -20.0], 50.1)
    own = read_mission(MISSION_DIR / "tc1.waypoints").items
    _, own_events, _ = fly(own, [0.0, 0.0, -20.0], 50.1)
    reached = [(t, s) for t, k, s in events if k == "reached"]
    # the legs end 15 m / 1 m/s and 20 m / 1.333 m/s after they start (+ the degE7 quantisation of
    # the points: the first sample after), each hold 10 s
    assert reached == [(pytest.approx(25.0, abs=DT + 1e-9), 2), (pytest.approx(50.0, abs=DT + 1e-9), 4)]
    assert [t for t, k, _ in own_events if k == "reached"] == pytest.approx([t for t, _ in reached], abs=1e-9)
    for a, b in ((items[2], own[1]), (items[4], own[3])):  # MAVProxy truncates deg * 1e7: within 1 degE7
        assert item_local_ned(a, HOME) == pytest.approx(item_local_ned(b, HOME), abs=QUANT_M)


def test_qgc_plan_with_takeoff_loiter_and_rtl_is_accepted_and_flown():
    m = read_mission(MISSION_DIR / "qgc_takeoff_rtl.plan")
    assert [(it.command, it.frame) for it in m.items] == [(22, 3), (16, 3), (19, 3), (20, 2)]
    proto = MissionProtocol(limits=lambda: LIMITS)
    assert upload(proto, list(m.items))[0].type == mavlink.MAV_MISSION_ACCEPTED
    _, events, refs = fly(list(m.items), [0.0, 0.0, -20.0], 12.0)
    expected = [[0.0, 0.0, -30.0], [20.0, 0.0, -30.0], [20.0, 20.0, -30.0],  # takeoff, waypoint, loiter 10 s
                [20.0, 20.0, -60.0], [0.0, 0.0, -60.0], [0.0, 0.0, -20.0]]  # RTL
    assert distinct(refs) == pytest.approx(np.array(expected), abs=QUANT_M)
    assert [s for _, k, s in events if k == "reached"] == [0, 1, 2, 3]


def test_liftable_payload_is_where_the_trim_force_meets_the_thrust_margin():
    """Eq. (22): each vehicle holds (m + m_l/2) g up and (m_l/2) g (5 / sqrt(15^2 - 5^2)) across;
    at the largest allowed mass that force is MIS_THR_MAX x 8 k_T Omega_max^2."""
    g = 9.80665
    m_l = max_payload_kg(PARAMS)
    up, across = (70.0 + m_l / 2) * g, m_l / 2 * g * 5.0 / math.sqrt(200.0)
    full = 8 * PARAMS["ROT_KT"] * PARAMS["ROT_OMEGA_MAX"] ** 2
    assert math.hypot(up, across) == pytest.approx(0.7 * full, rel=1e-12)
    # tc1's 100 kg (SPEC-NOTES §1: u = [0, 173.36, -1176.80] N) is 34 % of full thrust
    assert 50 * g * 5.0 / math.sqrt(200.0) == pytest.approx(173.36, abs=0.01)
    assert 150.0 < m_l < 2000.0  # tc2's heaviest (150 kg) is liftable, the issue's 2000 kg is not


def refusal(item, limits=LIMITS):
    proto = MissionProtocol(limits=lambda: limits)
    replies = upload(proto, [item])
    assert len(proto.items) == 0  # nothing stored
    return replies[0].type, replies[1].text


def test_refusals_name_the_field_the_value_and_the_limit_in_full():
    t, text = refusal(MissionItem(0, 2, 31010, 2000.0))
    m_l = max_payload_kg(PARAMS)
    assert t == mavlink.MAV_MISSION_INVALID_PARAM1
    assert text == (f"Mission rejected: mission item 0 (USER_1 payload mass): param1 payload mass 2000 kg above the "
                    f"{m_l:.0f} kg the formation can lift (MIS_THR_MAX of the nominal full thrust)")
    assert len(text) > 50  # never cut here (the GCS link chunks STATUSTEXT)
    t, text = refusal(MissionItem(0, 6, 16, 0.0, 0.0, 0.0, math.nan, 0, 0, 20.0))  # lat 0, lon 0
    assert t == mavlink.MAV_MISSION_INVALID_PARAM5_X and "GF_MAX_HOR_DIST 1000 m" in text
    # the great-circle distance from home to (0, 0) on the PX4 sphere (spherical law of cosines)
    c = math.acos(math.cos(HOME[0]) * math.cos(HOME[1]))
    assert int(re.search(r"(\d+) m from home", text).group(1)) == pytest.approx(c * EARTH_RADIUS_PX4, abs=1.0)
    assert 5.0e6 < c * EARTH_RADIUS_PX4 < 5.2e6  # the issue's "about 5,100 km"
    t, text = refusal(MissionItem(0, 6, 16, 0.0, 0.0, 0.0, math.nan, LAT0_E7, LON0_E7, 10.0))
    assert t == mavlink.MAV_MISSION_INVALID_PARAM7 and "below 17 m" in text and "CABLE_LEN" in text
    t, text = refusal(MissionItem(0, 6, 16, 0.0, 0.0, 0.0, math.nan, LAT0_E7, LON0_E7, 400.0))
    assert t == mavlink.MAV_MISSION_INVALID_PARAM7 and "GF_MAX_VER_DIST 300 m" in text
    fence = MissionLimits.from_params({**PARAMS, "GF_MAX_HOR_DIST": 15.0}, HOME)
    t, text = refusal(MissionItem(0, 6, 16, 0.0, 0.0, 0.0, math.nan, north_e7(20.0), LON0_E7, 30.0), fence)
    assert t == mavlink.MAV_MISSION_INVALID_PARAM5_X and "20 m from home" in text and "15 m" in text


@pytest.mark.parametrize("item, result", [
    (MissionItem(0, 2, 31010, 100.0, math.nan), mavlink.MAV_MISSION_INVALID_PARAM2),  # NaN in an unread field
    (MissionItem(0, 2, 31010, math.nan), mavlink.MAV_MISSION_INVALID_PARAM1),
    (MissionItem(0, 2, 31010, 100.0, x=2 ** 31 - 1), mavlink.MAV_MISSION_INVALID_PARAM5_X),
    (MissionItem(0, 2, 178, 1.0, math.inf), mavlink.MAV_MISSION_INVALID_PARAM2),
    (MissionItem(0, 2, 93, 1e30), mavlink.MAV_MISSION_INVALID_PARAM1),  # a delay queued for ever
    (MissionItem(0, 6, 19, -5.0, x=LAT0_E7, y=LON0_E7, z=30.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    (MissionItem(0, 10, 16, x=LAT0_E7, y=LON0_E7, z=30.0), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),  # terrain
    (MissionItem(0, 2, 84), mavlink.MAV_MISSION_UNSUPPORTED),  # VTOL takeoff
])
def test_unflyable_values_are_refused_with_their_field(item, result):
    assert refusal(item)[0] == result


def test_land_upload_says_how_it_is_flown():
    proto = MissionProtocol(limits=lambda: LIMITS)
    replies = upload(proto, [MissionItem(0, 2, 21)])
    assert replies[0].type == mavlink.MAV_MISSION_ACCEPTED
    assert "NAV_LAND (item 0) hovers at RTL_DESCEND_ALT" in replies[1].text and "no ground model" in replies[1].text


def test_modes_are_one_item_missions_from_where_the_reference_is():
    """AUTO.TAKEOFF to MIS_TAKEOFF_ALT (20 m), AUTO.LAND to RTL_DESCEND_ALT, AUTO.RTL; a running
    mission's speed is kept (a DO_CHANGE_SPEED first)."""
    _, _, refs = fly(mode_items("AUTO.TAKEOFF", 0.0, {**PARAMS, "MIS_TAKEOFF_ALT": 45.0}), [7.0, 1.0, -20.0], 0.05)
    assert refs[-1] == pytest.approx([7.0, 1.0, -45.0], abs=1e-12)
    items = mode_items("AUTO.RTL", 2.0, PARAMS)
    assert [it.command for it in items] == [178, 20] and items[0].param2 == 2.0
    _, _, refs = fly(mode_items("AUTO.LAND", 0.0, PARAMS), [7.0, 1.0, -50.0], 0.05)
    assert refs[-1] == pytest.approx([7.0, 1.0, -20.0], abs=1e-12)
