"""COMMAND_LONG -> COMMAND_ACK with the right MAV_RESULT and the action (common.xml, PX4 behaviour)."""
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.protocols.commands import (MAX_SCHEDULE_S, Arm, CommandHandler, InjectFailure, SetMessageInterval, SetMode,
                                StartMission,
                                px4_custom_mode)
from autopilot.mission.executor import items_from_local
from autopilot.protocols.mission_protocol import MissionProtocol
from autopilot.protocols.param_server import ParamServer

pytestmark = pytest.mark.unit

gcs_mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
parser = mavlink.MAVLink(None)
HOME = (0.7941, 0.1598, 122.0)  # rad, rad, m (about Milan)
ACCEPTED, DENIED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED


def wire(msg, mav):
    return parser.parse_buffer(msg.pack(mav))[0]


def full_text(h, command, *p):
    """The STATUSTEXT as the handler makes it (whole; one MAVLink frame carries 50 characters)."""
    p = list(p) + [0.0] * (7 - len(p))
    replies, _ = h.handle(wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p), gcs_mav), 0)
    return replies[1].text


def handler(failure_enabled=True, mission=True):
    params = ParamServer(values={"SYS_FAILURE_EN": 1.0 if failure_enabled else 0.0})
    items = items_from_local([("waypoint", (10.0, 0.0, -50.0), 5.0, 0.5), ("payload", 150.0)], HOME) if mission else ()
    return CommandHandler(params, MissionProtocol(items))


def cmd(h, command, *p, t_s=0.0):
    p = list(p) + [0.0] * (7 - len(p))
    replies, action = h.handle(wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p), gcs_mav),
                               int(round(t_s * 1e6)))
    replies = [wire(r, vehicle_mav) for r in replies]
    ack = replies[0]
    assert ack.get_type() == "COMMAND_ACK" and ack.command == command
    assert (ack.target_system, ack.target_component) == (255, 190)  # answered to the sender
    return ack.result, action, replies[1:]


def test_arm_disarm():
    h = handler()
    assert cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)[:2] == (ACCEPTED, Arm(True, False))
    assert cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)[:2] == (ACCEPTED, Arm(False, True))
    result, action, texts = cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)
    assert (result, action) == (DENIED, None) and texts[0].get_type() == "STATUSTEXT"


def test_mission_start_needs_a_mission():
    assert cmd(handler(), mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)[:2] == (ACCEPTED, StartMission(0))
    assert cmd(handler(), mavlink.MAV_CMD_MISSION_START, 1.0)[:2] == (ACCEPTED, StartMission(1))
    assert cmd(handler(), mavlink.MAV_CMD_MISSION_START, 2.0)[:2] == (DENIED, None)  # only items 0, 1
    assert cmd(handler(mission=False), mavlink.MAV_CMD_MISSION_START)[:2] == (DENIED, None)


def test_set_mode_px4_custom_modes():
    h = handler()
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert cmd(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, 4.0)[:2] == (ACCEPTED, SetMode("AUTO.MISSION"))
    assert cmd(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, 3.0)[:2] == (ACCEPTED, SetMode("HOLD"))
    assert cmd(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 3.0, 0.0)[:2] == (DENIED, None)  # POSCTL: not offered
    assert cmd(h, mavlink.MAV_CMD_DO_SET_MODE, 0.0, 4.0, 4.0)[:2] == (DENIED, None)  # no custom-mode flag
    # PX4's px4_custom_mode union: main mode in byte 2, sub mode in byte 3
    assert px4_custom_mode("AUTO.MISSION") == 0x04040000 and px4_custom_mode("HOLD") == 0x03040000
    replies, action = h.handle(wire(mavlink.MAVLink_set_mode_message(1, 1, 0x03040000), gcs_mav), 0)
    assert action == SetMode("HOLD") and replies[0].result == ACCEPTED


def test_inject_failure_gated_by_sys_failure_en():
    result, action, texts = cmd(handler(failure_enabled=False), mavlink.MAV_CMD_INJECT_FAILURE, 101.0, 5.0, 2.0, 0.15)
    assert (result, action) == (DENIED, None)
    assert "SYS_FAILURE_EN" in texts[0].text


def test_inject_failure_motor_speed_loss():
    h = handler()
    F = mavlink.MAV_CMD_INJECT_FAILURE
    # tc1's fault (SPEC-NOTES §3): rotor 2 of Agent 1 loses 15 % from t = 28 s, scheduled at t = 0
    result, action, _ = cmd(h, F, 101.0, 5.0, 2.0, 0.15, 28.0, t_s=0.0)
    assert result == ACCEPTED and action.motor == 2 and action.activation_time_s == 28.0
    assert action.speed_loss == pytest.approx(0.15, abs=1e-7)  # float32 on the wire
    assert cmd(h, F, 101.0, 5.0, 3.0, 0.5, 0.0, t_s=12.5)[1] == InjectFailure(3, 0.5, 12.5)  # 0 = now
    assert cmd(h, F, 101.0, 1.0, 0.0)[1] == InjectFailure(0, 1.0, 0.0)  # OFF, all motors
    assert cmd(h, F, 101.0, 0.0, 4.0)[1] == InjectFailure(4, 0.0, 0.0)  # OK: healthy again
    for p, expect in [((101.0, 5.0, 9.0, 0.1), DENIED),  # motor 9 of 8
                      ((101.0, 5.0, 2.0, 1.5), DENIED),  # loss beyond 100 %
                      ((101.0, 5.0, 2.0, float("nan")), DENIED),
                      ((101.0, 5.0, 2.0, 0.1, 3.0), DENIED),  # 3 s is in the past at t = 5 s
                      ((100.0, 5.0, 1.0, 0.1), UNSUPPORTED),  # FAILURE_UNIT_SENSOR_GYRO
                      ((101.0, 3.0, 1.0, 0.1), UNSUPPORTED)]:  # FAILURE_TYPE_STUCK
        assert cmd(h, F, *p, t_s=5.0)[:2] == (expect, None)


def test_forwarded_command_goes_to_the_simulated_hardware():
    fwd = wire(InjectFailure(2, 0.15, 28.0).to_command_long(0), vehicle_mav)
    # sitl.md: target_system i + 1, target_component 25 (MAV_COMP_ID_USER1)
    assert (fwd.target_system, fwd.target_component, fwd.command) == (1, 25, 420)
    assert (fwd.param1, fwd.param2, fwd.param3, fwd.param5) == (101.0, 5.0, 2.0, 0.0)
    assert fwd.param4 == pytest.approx(0.15, abs=1e-7)


def test_message_interval_and_unknown_commands():
    h = handler()
    I = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert cmd(h, I, 30.0, 50_000.0)[:2] == (ACCEPTED, SetMessageInterval(30, 50_000))  # ATTITUDE at 20 Hz
    assert cmd(h, I, 30.0, -1.0)[:2] == (ACCEPTED, SetMessageInterval(30, -1))
    assert cmd(h, I, 30.0, 2_000.0)[:2] == (DENIED, None)  # faster than the 100 Hz formation step
    assert cmd(h, I, 105.0, 100_000.0)[:2] == (DENIED, None)  # HIGHRES_IMU is not streamed
    assert cmd(h, mavlink.MAV_CMD_NAV_TAKEOFF)[:2] == (UNSUPPORTED, None)
    assert cmd(h, 4242)[:2] == (UNSUPPORTED, None)


NAN, INF = float("nan"), float("inf")


def test_every_param_a_command_reads_must_be_finite():
    """NaN / inf in a read param: DENIED with a STATUSTEXT naming the param (issue 12: NaN in
    DO_SET_MODE raised inside the handler and went unanswered)."""
    h = handler()
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    for p, field in [((NAN, 4.0, 4.0), "param1"), ((flag, INF, 4.0), "param2"), ((flag, 4.0, -INF), "param3"),
                     ((flag + 0.5, 4.0, 4.0), "param1"), ((flag, 4.0, 300.0), "param3")]:
        result, action, texts = cmd(h, mavlink.MAV_CMD_DO_SET_MODE, *p)
        assert (result, action) == (DENIED, None) and field in texts[0].text, (p, texts[0].text)
    F = mavlink.MAV_CMD_INJECT_FAILURE
    for k in range(4):
        p = [101.0, 5.0, 2.0, 0.1, 0.0]
        p[k] = NAN
        result, action, texts = cmd(h, F, *p, t_s=1.0)
        assert (result, action) == (DENIED, None) and f"param{k + 1}" in texts[0].text
    # NaN where the command has a default means that default (common.xml): param5 NaN = now;
    # param4 is read only by SLOW (MAVSDK's failure plugin sends NaN in params 4-7 for OFF)
    result, action, _ = cmd(h, F, 101.0, 5.0, 2.0, 0.1, NAN, t_s=1.0)
    assert result == ACCEPTED and abs(action.activation_time_s - 1.0) < 1e-12 and abs(action.speed_loss - 0.1) < 1e-7
    result, action, _ = cmd(h, F, 101.0, 1.0, 2.0, NAN, NAN, NAN, NAN, t_s=1.0)
    assert result == ACCEPTED and action.speed_loss == 1.0 and action.motor == 2
    # unused params may be NaN (MAVSDK sends NaN for them)
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 0.0, NAN, NAN)[0] == ACCEPTED
    assert cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, NAN)[0] == DENIED
    assert cmd(h, mavlink.MAV_CMD_MISSION_START, NAN)[0] == DENIED
    assert cmd(h, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, NAN)[0] == DENIED


def test_before_the_first_step_now_is_simulation_time_zero():
    """The autopilot polls the ground station on wall time before the lockstep starts (its
    protocols' retries need a running clock): until the first step (``before_start``) a command's
    "now" is simulation time 0, so a fault at 0.5 s sent 3.2 s after start-up is 0.5 s ahead
    (was DENIED "past"), 0 = now is t = 0, and the schedule bound counts from 0."""
    h = handler()
    h.before_start = True
    F = mavlink.MAV_CMD_INJECT_FAILURE
    result, action, _ = cmd(h, F, 101.0, 5.0, 2.0, 0.15, 0.5, t_s=3.2)
    assert result == ACCEPTED and action == InjectFailure(2, pytest.approx(0.15, abs=1e-7), 0.5)
    assert cmd(h, F, 101.0, 5.0, 3.0, 0.5, 0.0, t_s=3.2)[1] == InjectFailure(3, 0.5, 0.0)
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, MAX_SCHEDULE_S, t_s=3.2)[0] == ACCEPTED  # 0 + the bound
    h.before_start = False  # the lockstep started: the caller's time is simulation time
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 0.5, t_s=3.2)[:2] == (DENIED, None)  # now in the past


def test_activation_time_is_bounded():
    h = handler()
    F = mavlink.MAV_CMD_INJECT_FAILURE
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 1e30, t_s=1.0)[:2] == (DENIED, None)
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 1.0 + MAX_SCHEDULE_S, t_s=1.0)[0] == ACCEPTED  # the bound itself
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 1.0 + MAX_SCHEDULE_S + 1.0, t_s=1.0)[0] == DENIED


def test_unsigned_commands_are_denied():
    h = handler()
    for command, p in [(mavlink.MAV_CMD_INJECT_FAILURE, (101.0, 5.0, 2.0, 0.1)),
                       (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,)), (mavlink.MAV_CMD_MISSION_START, (0.0,))]:
        msg = wire(mavlink.MAVLink_command_long_message(1, 1, command, 0, *(list(p) + [0.0] * (7 - len(p)))), gcs_mav)
        replies, action = h.handle(msg, 0, authenticated=False)
        replies = [wire(r, vehicle_mav) for r in replies]
        assert action is None and replies[0].result == DENIED and "unsigned" in replies[1].text


def test_no_ack_that_does_not_tell_the_truth():
    """PX4's meaning of arming (commander: disarm in flight only when forced, 21196) and the
    formation's AUTO modes: refused with the reason, never ACCEPTED and ignored."""
    h = handler()
    flag = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)[:2] == (ACCEPTED, Arm(False, False))  # before the start
    h.in_flight = True
    result, action, texts = cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    assert (result, action) == (DENIED, None) and "in flight" in texts[0].text
    # the whole reason leaves the handler (the GCS link sends it as MAVLink 2 chunks of 50)
    replies, _ = h.handle(wire(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0), gcs_mav), 0)
    assert replies[1].text == ("disarm refused: in flight (no landing in this SITL); param2 21196 forces "
                                        "it and stops the rotors")
    assert cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)[:2] == (ACCEPTED, Arm(False, True))
    result, action, texts = cmd(h, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)  # no in-air restart
    assert (result, action) == (DENIED, None) and "rotors were stopped" in texts[0].text
    for sub, mode in ((3, "HOLD"), (2, "AUTO.TAKEOFF"), (5, "AUTO.RTL"), (6, "AUTO.LAND"), (4, "AUTO.MISSION")):
        assert cmd(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, float(sub))[:2] == (ACCEPTED, SetMode(mode))
    result, action, texts = cmd(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 3.0, 0.0)  # POSCTL
    assert (result, action) == (DENIED, None) and "POSCTL" in texts[0].text
    assert "AUTO.RTL 4/5" in full_text(h, mavlink.MAV_CMD_DO_SET_MODE, flag, 3.0, 0.0)
    follower = CommandHandler(ParamServer(), MissionProtocol(), runs_mission=False)
    for sub in (3, 2, 5, 6):
        result, _, texts = cmd(follower, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, float(sub))
        assert result == DENIED and "vehicle 1" in texts[0].text
    result, _, texts = cmd(handler(mission=False), mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, 4.0)
    assert result == DENIED and "no mission" in texts[0].text
    result, _, texts = cmd(handler(mission=False), mavlink.MAV_CMD_MISSION_START, 0.0)
    assert result == DENIED and "no mission uploaded" in texts[0].text
    # a mode's target outside the geofence: GF_MAX_VER_DIST 100 m < RTL_RETURN_ALT 120 m
    fenced = CommandHandler(ParamServer(values={"GF_MAX_VER_DIST": 100.0, "RTL_RETURN_ALT": 120.0}), MissionProtocol())
    result, _, texts = cmd(fenced, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, 5.0)
    assert result == DENIED and "GF_MAX_VER_DIST 100 m" in full_text(fenced, mavlink.MAV_CMD_DO_SET_MODE, flag, 4.0, 5.0)


def test_an_error_inside_a_handler_is_failed_not_raised():
    h = handler()
    h.params = None  # _failure reads SYS_FAILURE_EN from it: AttributeError inside the handler
    result, action, texts = cmd(h, mavlink.MAV_CMD_INJECT_FAILURE, 101.0, 5.0, 2.0, 0.1)
    assert (result, action) == (mavlink.MAV_RESULT_FAILED, None) and "failed" in texts[0].text


def test_command_int_reads_x_y_as_params_5_6():
    h = handler()
    msg = wire(mavlink.MAVLink_command_int_message(1, 1, 0, mavlink.MAV_CMD_INJECT_FAILURE, 0, 0, 101.0, 5.0, 2.0,
                                                   0.25, 3, 0, 0.0), gcs_mav)
    replies, action = h.handle(msg, 1_000_000)
    assert replies[0].result == ACCEPTED and action == InjectFailure(2, 0.25, 3.0)


def test_pending_failures_are_bounded():
    from autopilot.protocols.commands import MAX_SCHEDULED_FAILURES
    h = handler()
    F = mavlink.MAV_CMD_INJECT_FAILURE
    for _ in range(MAX_SCHEDULED_FAILURES):
        assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 100.0)[0] == ACCEPTED
    result, action, texts = cmd(h, F, 101.0, 5.0, 2.0, 0.1, 100.0)
    assert (result, action) == (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, None) and "scheduled" in texts[0].text
    h.scheduled_failures = 0  # the node applied them
    assert cmd(h, F, 101.0, 5.0, 2.0, 0.1, 100.0)[0] == ACCEPTED
