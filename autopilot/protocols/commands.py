"""COMMAND_LONG handling (MAVLink command protocol, vehicle side): COMMAND_ACK + an action.

https://mavlink.io/en/services/command.html. Pure: the handler answers every COMMAND_LONG
(and COMMAND_INT, params 5/6 read from x/y) with a COMMAND_ACK whose MAV_RESULT is the truth:
ACCEPTED means the node will do it, anything else comes with a STATUSTEXT naming the field
and why. Each param a command reads must be finite and in its range (params a command does
not read are ignored: MAVSDK sends NaN for them); one bad command never affects another
message: an unexpected error in a handler is answered MAV_RESULT_FAILED. With MAVLink signing
on, a command from an unsigned sender is DENIED ("signing required"). The action is a small
dataclass that the autopilot node executes. Supported:

* MAV_CMD_COMPONENT_ARM_DISARM (400): param1 1 arm / 0 disarm, param2 21196 forced -> :class:`Arm`.
  PX4's meaning: disarming in flight (after the lockstep started: :attr:`CommandHandler.in_flight`)
  is DENIED unless forced; a forced disarm in flight is ACCEPTED and stops the rotors (the node
  sends zero actuator outputs from then on: the plant has no ground, the formation falls); arming
  again after it is DENIED (no in-air restart). Arming an armed vehicle is ACCEPTED (no change).
* MAV_CMD_MISSION_START (300): param1 first item, param2 last item (only the end is
  supported) -> :class:`StartMission`; DENIED without a mission ("no mission uploaded") or with
  param1 outside it.
* MAV_CMD_DO_SET_MODE (176): param1 base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2
  PX4 custom main mode, param3 sub mode (px4_custom_mode.h). PX4's AUTO modes for the formation
  (main 4; what each does: ``autopilot/processes/autopilot_node.py`` ``_set_mode``):
  HOLD = AUTO.LOITER (sub 3: the reference stops where it is; during a mission a pause that
  AUTO.MISSION resumes), AUTO.MISSION (4: DENIED without a mission), AUTO.TAKEOFF (2: straight
  up / down to MIS_TAKEOFF_ALT where the formation is: it is airborne from the start),
  AUTO.RTL (5: PX4's RTL, hover at RTL_DESCEND_ALT above home), AUTO.LAND (6: descend to
  RTL_DESCEND_ALT where it is and hover: no touchdown, no ground model; said in a STATUSTEXT).
  HOLD, TAKEOFF, RTL and LAND are DENIED on a vehicle that does not run the mission
  (:attr:`CommandHandler.runs_mission`: Agent 2 follows Agent 1's reference); every other mode
  (MANUAL, POSCTL, OFFBOARD, ...) is DENIED naming it -> :class:`SetMode`. The legacy SET_MODE
  message (custom_mode = main << 16 | sub << 24, PX4's px4_custom_mode) is mapped onto it.
* MAV_CMD_INJECT_FAILURE (420), gated by SYS_FAILURE_EN (0: DENIED, as PX4): param1 failure
  unit (only FAILURE_UNIT_SYSTEM_MOTOR 101), param2 failure type (FAILURE_TYPE_OK 0: healthy
  again, OFF 1: speed loss 1, SLOW 5: speed loss = param4), param3 motor instance 1..8 (0 =
  all). Documented extensions (the standard leaves them unused): param4 = speed-loss fraction
  in [0, 1] for SLOW; param5 = activation time [s of simulation time], 0 or NaN = now, at most
  :data:`MAX_SCHEDULE_S` ahead, at most :data:`MAX_SCHEDULED_FAILURES` pending; a time in the past is DENIED (so a scheduled fault is applied
  at the same step in every run, lockstep). Other units or types: UNSUPPORTED. -> :class:`InjectFailure`.
* MAV_CMD_SET_MESSAGE_INTERVAL (511): param1 message id (any of ``message_requests.STREAMS``),
  param2 interval [us] (-1 off, 0 default, >= 10000) -> :class:`SetMessageInterval`;
  MAV_CMD_GET_MESSAGE_INTERVAL (510): param1 message id -> :class:`GetMessageInterval` (the
  link answers MESSAGE_INTERVAL: the interval, -1 off, 0 not available; as PX4).
* MAV_CMD_REQUEST_MESSAGE (512): param1 message id -> :class:`RequestMessage` (the link sends
  it after the ACK); DENIED when the vehicle cannot send it (now): :attr:`CommandHandler.can_send`.
  param1 = MESSAGE_INTERVAL (244) with param2 = an id is GET_MESSAGE_INTERVAL (common.xml).
  The legacy MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520) and MAV_CMD_REQUEST_PROTOCOL_VERSION
  (519) request AUTOPILOT_VERSION and PROTOCOL_VERSION, as PX4 answers them.
* NaN (MAVSDK's and QGroundControl's "unused") in a param means its default wherever a
  command has one (below); a command that needs the value refuses NaN, naming the param.
* anything else: MAV_RESULT_UNSUPPORTED.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.protocols.message_requests import MSG_ID_PROTOCOL_VERSION, STREAMS, statustext
from contract.hil import CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_MOTOR, SIM_COMPONENT
from contract.timing import PERIOD_USEC

# PX4 custom modes (src/modules/commander/px4_custom_mode.h)
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_TAKEOFF = 2
PX4_SUB_MODE_AUTO_LOITER = 3  # "HOLD"
PX4_SUB_MODE_AUTO_MISSION = 4
PX4_SUB_MODE_AUTO_RTL = 5
PX4_SUB_MODE_AUTO_LAND = 6
MODES = {(PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION): "AUTO.MISSION",
         (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LOITER): "HOLD",
         (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_TAKEOFF): "AUTO.TAKEOFF",
         (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_RTL): "AUTO.RTL",
         (PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_LAND): "AUTO.LAND"}
PX4_MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
                  8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}  # px4_custom_mode.h, for refusal texts
PX4_AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET",
                      9: "PRECLAND", 10: "VTOL_TAKEOFF"}
REFERENCE_MODES = frozenset({"HOLD", "AUTO.TAKEOFF", "AUTO.RTL", "AUTO.LAND"})  # move the formation's reference
ARM_FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (common.xml)
MOTORS = 8
MAX_SCHEDULE_S = 86_400.0  # s of simulation time: how far ahead a failure may be scheduled (param5)
MAX_SCHEDULED_FAILURES = 64  # failures accepted and not yet applied (beyond: DENIED)

# what the GCS link can send and its default intervals: message_requests.STREAMS (declared once there)
TELEMETRY = {k: v for k, v in STREAMS.items() if v[1] > 0}  # streamed by default: id -> (name, interval [us])
MIN_INTERVAL_US = PERIOD_USEC  # us, the formation period: nothing new to tell faster than 100 Hz


def px4_custom_mode(mode: str) -> int:
    """HEARTBEAT custom_mode of a supported PX4 mode name (main mode byte 2, sub mode byte 3)."""
    main, sub = next(k for k, v in MODES.items() if v == mode)
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Arm:
    armed: bool
    forced: bool = False


@dataclass(frozen=True)
class StartMission:
    first_seq: int


@dataclass(frozen=True)
class SetMode:
    mode: str  # a value of MODES: "AUTO.MISSION" | "HOLD" | "AUTO.TAKEOFF" | "AUTO.RTL" | "AUTO.LAND"


@dataclass(frozen=True)
class InjectFailure:
    """Rotor speed loss: motor 1..8 (0 = all) turns ``speed_loss`` (0..1) slower than commanded
    from ``activation_time_s`` [s, simulation time] on."""

    motor: int
    speed_loss: float
    activation_time_s: float

    def to_command_long(self, vehicle_instance: int):
        """The COMMAND_LONG the autopilot forwards on its HIL link (sitl.md): target sysid i + 1,
        component 25; always FAILURE_TYPE_SLOW with param4 = loss (OK and OFF normalised), param5 = 0 (now)."""
        return mavlink.MAVLink_command_long_message(
            vehicle_instance + 1, SIM_COMPONENT, CMD_INJECT_FAILURE, 0,
            FAILURE_UNIT_SYSTEM_MOTOR, mavlink.FAILURE_TYPE_SLOW, self.motor, self.speed_loss, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RequestMessage:
    message_id: int


@dataclass(frozen=True)
class GetMessageInterval:
    message_id: int


@dataclass(frozen=True)
class SetMessageInterval:
    message_id: int
    interval_us: int  # -1 off, 0 default, else the interval


class Refused(Exception):
    def __init__(self, result: int, why: str):
        super().__init__(why)
        self.result = result


def _whole(v: float, what: str, lo: int, hi: int) -> int:
    """``v`` as an int if it is a finite whole number in [lo, hi]; else Refused(DENIED) naming ``what``."""
    if not (math.isfinite(v) and v == int(v) and lo <= v <= hi):
        raise Refused(mavlink.MAV_RESULT_DENIED, f"{what} {v:g}: whole {lo}..{hi}")
    return int(v)


class CommandHandler:
    """COMMAND_LONG -> (replies, action). ``params``: the ParamServer (reads SYS_FAILURE_EN);
    ``missions``: the MissionProtocol (reads the stored mission's length); ``runs_mission``:
    False on a vehicle that follows another's mission (HOLD is refused there)."""

    def __init__(self, params, missions, *, runs_mission: bool = True):
        self.params = params
        self.missions = missions
        self.runs_mission = bool(runs_mission)  # this vehicle runs the formation's mission (Agent 1)
        self.in_flight = False  # the node sets it when the lockstep starts (disarm is then refused)
        # True until the lockstep's first step: simulation time is then 0, whatever ``t_usec`` the
        # caller's clock (wall time, for the protocols' retries) gives (an INJECT_FAILURE at 0.5 s
        # sent 3 s after start-up is 0.5 s ahead, not in the past)
        self.before_start = False
        self.mission_running = False  # the node sets it while a mission runs (kept for the node's status)
        self.rotors_stopped = False  # a forced disarm in flight stopped the rotors: arming again is refused
        self.scheduled_failures = 0  # accepted, not yet applied (the node keeps it current)
        self.can_send = lambda message_id: message_id in STREAMS  # the GCS link sets its own check
        self._log: list[str] = []

    def take_log(self) -> list[str]:
        out, self._log = self._log, []
        return out

    def handle(self, msg, t_usec: int, authenticated: bool = True):
        """COMMAND_LONG / COMMAND_INT (or legacy SET_MODE) addressed to us -> (list of replies,
        action or None). ``authenticated`` False (signing on, the frame unsigned): DENIED."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = msg.get_type()
        if kind == "SET_MODE":
            command = mavlink.MAV_CMD_DO_SET_MODE
            p = (float(msg.base_mode), float((msg.custom_mode >> 16) & 0xFF), float((msg.custom_mode >> 24) & 0xFF),
                 0.0, 0.0, 0.0, 0.0)
        elif kind == "COMMAND_INT":
            command = int(msg.command)
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        else:
            command = int(msg.command)
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        handler = {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm, mavlink.MAV_CMD_MISSION_START: self._start,
                   mavlink.MAV_CMD_DO_SET_MODE: self._mode, mavlink.MAV_CMD_INJECT_FAILURE: self._failure,
                   mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._interval,
                   mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_interval,
                   mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
                   mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                       lambda p, t: self._request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
                   mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION:
                       lambda p, t: self._request(MSG_ID_PROTOCOL_VERSION)}.get(command)
        replies, action = [], None
        if not authenticated:
            result = mavlink.MAV_RESULT_DENIED
            why = f"cmd {command} refused: unsigned, signing required"
            self._log.append(f"{kind} {command} from {src} refused: unsigned frame (MAVLink signing is on)")
            replies.append(statustext(mavlink.MAV_SEVERITY_WARNING, why))
        elif handler is None:
            result = mavlink.MAV_RESULT_UNSUPPORTED
            self._log.append(f"{kind} {command} from {src}: not supported")
        else:
            try:
                action = handler(p, 0.0 if self.before_start else int(t_usec) * 1e-6)
                result = mavlink.MAV_RESULT_ACCEPTED
            except Refused as e:
                result = e.result
                self._log.append(f"{kind} {command} from {src} refused: {e}")
                replies.append(statustext(mavlink.MAV_SEVERITY_WARNING, str(e)))
            except Exception as e:  # a bug here must not cost the other messages of the poll
                action, result = None, mavlink.MAV_RESULT_FAILED
                self._log.append(f"{kind} {command} from {src} failed: {type(e).__name__}: {e}")
                replies.append(statustext(mavlink.MAV_SEVERITY_ERROR, f"cmd {command} failed: {type(e).__name__}"))
        ack = mavlink.MAVLink_command_ack_message(command, result, 0, 0, src[0], src[1])
        return [ack] + replies, action

    def _arm(self, p, t):
        if p[0] not in (0.0, 1.0):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"arm: param1 {p[0]:g} (allowed 1 arm, 0 disarm)")
        forced = p[1] == ARM_FORCE_MAGIC
        if p[0] == 1.0 and self.rotors_stopped:
            raise Refused(mavlink.MAV_RESULT_DENIED, "arm refused: the rotors were stopped in flight by a forced "
                                                     "disarm; no in-air restart")
        if p[0] == 0.0 and self.in_flight and not forced:
            raise Refused(mavlink.MAV_RESULT_DENIED, "disarm refused: in flight (no landing in this SITL); "
                                                     f"param2 {ARM_FORCE_MAGIC} forces it and stops the rotors")
        if p[0] == 0.0 and self.in_flight:
            self.rotors_stopped = True
        return Arm(p[0] == 1.0, forced)

    def _start(self, p, t):
        n = len(self.missions.items)
        if n == 0:
            raise Refused(mavlink.MAV_RESULT_DENIED, "mission start refused: no mission uploaded")
        first = p[0]
        if not (math.isfinite(first) and first == int(first) and 0 <= first < n):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"mission start refused: param1 first item {first:g} "
                                                     f"not in the mission's items 0..{n - 1}")
        return StartMission(int(first))

    def _mode(self, p, t):
        for k, name, hi in ((0, "base mode", 255), (1, "custom main mode", 255), (2, "custom sub mode", 255)):
            _whole(p[k], f"set mode: param{k + 1} {name}", 0, hi)
        if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise Refused(mavlink.MAV_RESULT_DENIED, "set mode: base mode lacks CUSTOM_MODE_ENABLED")
        key = (int(p[1]), int(p[2]))
        if key not in MODES:
            main = PX4_MAIN_MODES.get(key[0], "unknown")
            name = f"AUTO.{PX4_AUTO_SUB_MODES.get(key[1], 'unknown')}" if key[0] == PX4_MAIN_MODE_AUTO else main
            supported = ", ".join(f"{v} {m}/{s}" for (m, s), v in MODES.items())
            raise Refused(mavlink.MAV_RESULT_DENIED, f"mode {name} ({key[0]}/{key[1]}) unsupported: the formation "
                                                     f"flies PX4's AUTO modes {supported}")
        mode = MODES[key]
        if mode in REFERENCE_MODES and not self.runs_mission:
            raise Refused(mavlink.MAV_RESULT_DENIED, f"{mode} refused: vehicle 1 runs the formation's reference "
                                                     "(this vehicle follows it); send the mode to system 1")
        if mode == "AUTO.MISSION" and not self.missions.items:
            raise Refused(mavlink.MAV_RESULT_DENIED, "AUTO.MISSION refused: no mission uploaded")
        height = {"AUTO.TAKEOFF": "MIS_TAKEOFF_ALT", "AUTO.RTL": "RTL_RETURN_ALT"}.get(mode)
        if height and self.params.get(height) > self.params.get("GF_MAX_VER_DIST"):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"{mode} refused: {height} {self.params.get(height):g} m is above "
                                                     f"the geofence GF_MAX_VER_DIST {self.params.get('GF_MAX_VER_DIST'):g} m")
        return SetMode(mode)

    def _failure(self, p, t):
        if self.params.get("SYS_FAILURE_EN") < 0.5:
            raise Refused(mavlink.MAV_RESULT_DENIED, "Failure injection disabled (SYS_FAILURE_EN 0)")
        unit, ftype, inst, loss, t_act = p[:5]
        if math.isnan(t_act):
            t_act = 0.0  # NaN (unused, as MAVSDK's failure plugin sends it): the default, now
        if ftype != mavlink.FAILURE_TYPE_SLOW and math.isnan(loss):
            loss = 0.0  # not read for OK and OFF
        for k, name, value in ((0, "unit", unit), (1, "type", ftype), (2, "motor", inst), (3, "speed loss", loss),
                               (4, "time", t_act)):
            if not math.isfinite(value):
                raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: param{k + 1} {name} {value:g} not finite"
                              + (" (SLOW needs the speed loss 0..1)" if k == 3 else ""))
        if unit != FAILURE_UNIT_SYSTEM_MOTOR:
            raise Refused(mavlink.MAV_RESULT_UNSUPPORTED, f"failure unit {unit:g} unsupported "
                                                  f"({FAILURE_UNIT_SYSTEM_MOTOR} motor only)")
        losses = {mavlink.FAILURE_TYPE_OK: 0.0, mavlink.FAILURE_TYPE_OFF: 1.0, mavlink.FAILURE_TYPE_SLOW: loss}
        if ftype not in losses:
            raise Refused(mavlink.MAV_RESULT_UNSUPPORTED, f"failure type {ftype:g} unsupported (0 OK, 1 OFF, 5 SLOW)")
        if not (math.isfinite(inst) and inst == int(inst) and 0 <= inst <= MOTORS):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: motor {inst:g} not in 1..{MOTORS} (0 all)")
        loss = losses[ftype]
        if not (math.isfinite(loss) and 0.0 <= loss <= 1.0):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: param4 speed loss {loss:g} not in [0, 1]")
        if not (math.isfinite(t_act) and t_act >= 0.0):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: param5 time {t_act:g} s must be >= 0 (0 now)")
        if t_act > 0.0 and t_act < t - 1e-9:
            raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: param5 time {t_act:g} s is past (now {t:.3f} s)")
        if t_act > t + MAX_SCHEDULE_S:
            raise Refused(mavlink.MAV_RESULT_DENIED, f"failure: param5 time {t_act:g} s > now + {MAX_SCHEDULE_S:g} s")
        if self.scheduled_failures >= MAX_SCHEDULED_FAILURES:
            raise Refused(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                          f"failure: {MAX_SCHEDULED_FAILURES} already scheduled")
        self.scheduled_failures += 1
        return InjectFailure(int(inst), float(loss), float(t_act) if t_act > 0.0 else t)

    @staticmethod
    def _interval(p, t):
        msg_id, interval = p[0], p[1]
        _whole(msg_id, "message interval: param1 message id", 0, 2 ** 24 - 1)
        if msg_id not in STREAMS:
            raise Refused(mavlink.MAV_RESULT_DENIED, f"message interval: id {msg_id:g} not sent by this vehicle")
        if not (interval in (-1.0, 0.0) or (math.isfinite(interval) and MIN_INTERVAL_US <= interval <= 2 ** 31 - 1)):
            raise Refused(mavlink.MAV_RESULT_DENIED, f"message interval {interval:g} us: -1, 0 or >= {MIN_INTERVAL_US}")
        return SetMessageInterval(int(msg_id), int(interval))

    @staticmethod
    def _get_interval(p, t):
        return GetMessageInterval(_whole(p[0], "get message interval: param1 message id", 0, 2 ** 24 - 1))

    def _request_message(self, p, t):
        msg_id = _whole(p[0], "request message: param1 message id", 0, 2 ** 24 - 1)
        if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return GetMessageInterval(_whole(p[1], "request MESSAGE_INTERVAL: param2 message id", 0, 2 ** 24 - 1))
        return self._request(msg_id)

    def _request(self, msg_id: int):
        if not self.can_send(msg_id):
            name = STREAMS[msg_id][0] if msg_id in STREAMS else f"message {msg_id}"
            raise Refused(mavlink.MAV_RESULT_DENIED, f"request: {name} not available on this vehicle")
        return RequestMessage(msg_id)
