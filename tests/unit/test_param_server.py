"""The MAVLink parameter protocol (https://mavlink.io/en/services/parameter.html), PX4 behaviour."""
from autopilot.params import MISSION_LIMITS
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.control import control_params

from autopilot.estimation import battery, estimator_params, hover_thrust

from autopilot import nominal
from autopilot.protocols.param_server import (INTEGER_PARAMS, LIST_VALUES_PER_TICK, MAX_LISTS, PARAMS, RUNTIME_PARAMS,
                                              ParamServer)
from contract.param_encoding import decode
from autopilot.params import ParamSpec, table

pytestmark = pytest.mark.unit

gcs_mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
parser = mavlink.MAVLink(None)


def wire(msg, mav):
    return parser.parse_buffer(msg.pack(mav))[0]


def send(server, msg, **kw):
    return [wire(r, vehicle_mav) for r in server.handle(wire(msg, gcs_mav), 0, **kw)]


def drain(server):
    """Tick until no list is in flight; returns [(sender, PARAM_VALUE)] and the ticks it took."""
    out, ticks = [], 0
    while server.lists_in_flight:
        out += [(k, wire(m, vehicle_mav)) for k, m in server.tick()]
        ticks += 1
    return out, ticks


def param_set(name, value, ptype=mavlink.MAV_PARAM_TYPE_REAL32):
    return mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, ptype)


def test_list_serves_the_union_with_index_and_count():
    server = ParamServer()
    n_expected = (len(nominal.PARAMS) + len(control_params.PARAMS) + len(estimator_params.PARAMS)
                  + len(hover_thrust.PARAMS) + len(battery.PARAMS) + len(PARAMS) + len(MISSION_LIMITS))
    assert send(server, mavlink.MAVLink_param_request_list_message(1, 1)) == []  # paced: tick() sends
    sent, ticks = drain(server)
    replies = [m for _, m in sent]
    assert {k for k, _ in sent} == {(255, 190)}
    assert ticks == -(-n_expected // LIST_VALUES_PER_TICK)  # at most 10 values per tick
    assert len(replies) == n_expected  # every parameter once: the tables share no name
    assert [r.param_index for r in replies] == list(range(n_expected))
    assert {r.param_count for r in replies} == {n_expected}
    # PX4's types: INT32 for the integer and boolean parameters (SYS_FAILURE_EN is INT32 in PX4's
    # parameter file), REAL32 for the rest; INT32 values bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    assert {r.param_id for r in replies if r.param_type == mavlink.MAV_PARAM_TYPE_INT32} == set(INTEGER_PARAMS)
    assert {r.param_type for r in replies} == {mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32}
    names = [r.param_id for r in replies]
    assert names == sorted(names)  # PX4's alphabetical order
    by_name = {r.param_id: decode(r.param_value, r.param_type) for r in replies}
    assert by_name["MIS_RETRY_MAX"] == 20.0 and by_name["FORM_SP_DELAY"] == 1.0  # the integers, decoded
    # the defaults, as float32 (PARAM_VALUE's field type)
    assert by_name["FORM_KDELTA_X"] == np.float32(nominal.PARAMS["FORM_KDELTA_X"].default)
    assert by_name["MC_ROLL_P"] == np.float32(control_params.PARAMS["MC_ROLL_P"].default)
    assert by_name["SYS_FAILURE_EN"] == 0.0  # PX4's default: injection disabled
    assert by_name["MIS_WP_TOUT"] == 60.0  # SPEC-NOTES §5


def test_read_by_name_and_by_index():
    server = ParamServer()
    r = send(server, mavlink.MAVLink_param_request_read_message(1, 1, b"L1_FS_K", -1))[0]
    assert r.param_id == "L1_FS_K" and r.param_value == pytest.approx(1.5, abs=0.0)  # Section 4.3
    r2 = send(server, mavlink.MAVLink_param_request_read_message(1, 1, b"", r.param_index))[0]
    assert r2.param_id == "L1_FS_K"
    assert send(server, mavlink.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)) == []
    assert "no such parameter" in server.take_log()[0]


def test_set_in_range_notifies_and_echoes():
    server = ParamServer(runtime=None)  # every parameter writable (a table whose owner applies each)
    seen = []
    server.on_change(lambda name, value: seen.append((name, value)))
    r = send(server, param_set("FORM_KEPS_Y", 2.25))
    assert r[0].param_id == "FORM_KEPS_Y" and r[0].param_value == 2.25
    assert server.get("FORM_KEPS_Y") == 2.25 and seen == [("FORM_KEPS_Y", 2.25)]


def test_set_out_of_range_answers_the_unchanged_value():
    server = ParamServer(runtime=None)
    seen = []
    server.on_change(lambda name, value: seen.append(name))
    r = send(server, param_set("FORM_KDELTA_Z", 250.0))  # range [0, 100] 1/s^2 (nominal.py)
    assert r[0].get_type() == "PARAM_VALUE" and r[0].param_value == 0.25  # PX4: the unchanged value
    assert r[1].get_type() == "STATUSTEXT" and "0..100" in r[1].text
    assert server.get("FORM_KDELTA_Z") == 0.25 and seen == []
    assert "outside the allowed range [0, 100]" in server.take_log()[0]
    for bad in (float("nan"), 0.5):  # not finite; not a whole number for the boolean
        name = "FORM_KDELTA_Z" if math.isnan(bad) else "SYS_FAILURE_EN"
        before = server.get(name)
        assert send(server, param_set(name, bad))[0].param_value == before


def test_float32_echo_of_a_bound_is_accepted():
    server = ParamServer(tables=(table(ParamSpec("TEST_GAIN", 0.05, "-", 0.0, 0.1, "a gain bounded by 0.1")),),
                         runtime={"TEST_GAIN"})
    assert float(np.float32(0.1)) > 0.1  # IEEE 754: float32(0.1) = 0.100000001490116: a float64 check would refuse
    r = send(server, param_set("TEST_GAIN", 0.1))
    assert r[0].param_value == np.float32(0.1) and server.get("TEST_GAIN") == 0.1  # the bound is stored
    r = send(server, param_set("TEST_GAIN", 0.1001))
    assert r[0].param_value == np.float32(0.1) and server.get("TEST_GAIN") == 0.1  # beyond it: refused, unchanged


def test_unknown_set_and_failure_gate_parameter():
    server = ParamServer(values={"SYS_FAILURE_EN": 1.0})
    assert server.get("SYS_FAILURE_EN") == 1.0
    r = send(server, param_set("NOT_A_PARAM", 1.0))
    assert [m.get_type() for m in r] == ["PARAM_ERROR", "STATUSTEXT"]
    assert r[0].error == mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST and (r[0].target_system, r[0].target_component) == (255, 190)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ParamServer(values={"SYS_FAILURE_EN": 2.0})


def test_a_parameter_read_only_at_start_is_refused_in_flight():
    """Only RUNTIME_PARAMS act when set: a gain read once at start gets PARAM_ERROR READ_ONLY,
    no PARAM_VALUE (an echo would say it was applied), and keeps its value."""
    server = ParamServer()
    seen = []
    server.on_change(lambda name, value: seen.append(name))
    r = send(server, param_set("FORM_GAMMA_Y", 12.0))
    assert [m.get_type() for m in r] == ["PARAM_ERROR", "STATUSTEXT"]
    assert r[0].error == mavlink.MAV_PARAM_ERROR_READ_ONLY and r[0].param_id == "FORM_GAMMA_Y"
    assert "start" in r[1].text and server.get("FORM_GAMMA_Y") == nominal.PARAMS["FORM_GAMMA_Y"].default and seen == []
    assert RUNTIME_PARAMS <= set(server.names)  # every runtime name is served
    r = send(server, param_set("MPC_USE_HTE", 1.0))  # one that acts (autopilot_node applies it)
    assert [m.get_type() for m in r] == ["PARAM_VALUE"] and decode(r[0].param_value, r[0].param_type) == 1.0
    assert r[0].param_type == mavlink.MAV_PARAM_TYPE_INT32 and seen == ["MPC_USE_HTE"]


def test_unsigned_param_set_is_refused():
    """Signing on, frame unsigned: PARAM_ERROR PERMISSION_DENIED + STATUSTEXT, nothing written."""
    server = ParamServer()
    r = send(server, param_set("SYS_FAILURE_EN", 1.0), authenticated=False)
    assert [m.get_type() for m in r] == ["PARAM_ERROR", "STATUSTEXT"]
    assert r[0].error == mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED and "unsigned" in r[1].text
    assert server.get("SYS_FAILURE_EN") == 0.0


def test_list_requests_are_paced_and_one_per_sender():
    """4,680 PARAM_REQUEST_LIST from one sender (one 64 KB datagram of them) make one list, not
    4,680 x N values; a fifth sender waits; every tick sends at most 10 values."""
    server = ParamServer()
    n = len(server.names)
    req = wire(mavlink.MAVLink_param_request_list_message(1, 1), gcs_mav)
    for _ in range(4680):
        assert server.handle(req, 0, sender="A") == []
    for s in ("B", "C", "D", "E"):
        server.handle(req, 0, sender=s)
    assert server.lists_in_flight == MAX_LISTS  # E dropped (logged)
    assert any("dropped" in line for line in server.take_log())
    sent, ticks = drain(server)
    assert len(sent) == MAX_LISTS * n and max(len(server.tick()), 0) == 0
    assert {k: sum(1 for s, _ in sent if s == k) for k in "ABCD"} == {k: n for k in "ABCD"}
    assert ticks == -(-MAX_LISTS * n // LIST_VALUES_PER_TICK)
