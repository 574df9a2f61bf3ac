"""What the vehicle can send, and at what rate: PX4's stream table and request handling (pure).

Every message the GCS link sends by itself is listed once in :data:`STREAMS` with its default
interval (PX4's ``mavlink_main.cpp`` "normal" mode rates where PX4 streams it; -1: sent on
change or request only). A ground station changes an interval with MAV_CMD_SET_MESSAGE_INTERVAL,
reads it with MAV_CMD_GET_MESSAGE_INTERVAL (answered by MESSAGE_INTERVAL, as PX4), and asks for
one copy of any of them with MAV_CMD_REQUEST_MESSAGE (param1 = id; the legacy
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES and MAV_CMD_REQUEST_PROTOCOL_VERSION are the same
request for AUTOPILOT_VERSION and PROTOCOL_VERSION). :class:`MessageSource` builds each message
from a :class:`VehicleStatus` (SI units inside, MAVLink units made here only).

PX4 facts carried over (PX4-Autopilot src/modules/mavlink): AUTOPILOT_VERSION's capabilities
(``Mavlink::send_autopilot_capabilities``) are set here only where this vehicle does the thing
(no FTP, no offboard setpoints, no fence or rally: QGroundControl then does not ask for them);
parameters are encoded bytewise (an INT32 parameter's bits in the float field, as PX4);
PROTOCOL_VERSION says MAVLink 2 (version 200, min 100, max 200); TIMESYNC requests (tc1 = 0)
are answered with tc1 = the vehicle's time in ns and ts1 echoed (``Timesync::handle_message``);
a request for a message the vehicle cannot send is DENIED.
PROTOCOL_VERSION (id 300) is not in pymavlink's ``common`` dialect here: it is declared below
(:class:`ProtocolVersionMessage`, CRC extra 217 from common.xml) and registered with the
parser, so that both ends of our own links decode it.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimation.ekf_update import S_TR_BARO, S_TR_HDG, S_TR_POS, S_TR_VEL
from autopilot.estimation.nav_geodesy import reproject_ned
from contract.frames import quat_to_euler

FLIGHT_SW_VERSION = (0, 1, 0)  # pyproject.toml's version of the project (major, minor, patch)
FIRMWARE_VERSION_TYPE = mavlink.FIRMWARE_VERSION_TYPE_DEV  # the low byte of flight_sw_version
VENDOR_UID = 0x534C554E47000000  # "SLUNG" in the high bytes; the vehicle's system id in the low byte
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT  # MISSION_ITEM is still accepted
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
MAVLINK_VERSION = 200  # PROTOCOL_VERSION.version / max_version: MAVLink 2 (x 100)
MAVLINK_MIN_VERSION = 100
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS)
MSG_ID_PROTOCOL_VERSION = 300

M = mavlink  # short alias for the table
# message id -> (name, default interval [us]; -1: not streamed, sent on change or on request)
STREAMS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: ("HEARTBEAT", 1_000_000),
    M.MAVLINK_MSG_ID_SYS_STATUS: ("SYS_STATUS", 1_000_000),  # PX4 normal: 1 Hz
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: ("EXTENDED_SYS_STATE", 1_000_000),  # PX4 normal: 1 Hz
    M.MAVLINK_MSG_ID_ATTITUDE: ("ATTITUDE", 100_000),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: ("LOCAL_POSITION_NED", 100_000),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: ("GLOBAL_POSITION_INT", 100_000),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: ("GPS_RAW_INT", 1_000_000),  # PX4 normal: 1 Hz
    M.MAVLINK_MSG_ID_VFR_HUD: ("VFR_HUD", 250_000),  # PX4 normal: 4 Hz
    M.MAVLINK_MSG_ID_BATTERY_STATUS: ("BATTERY_STATUS", 2_000_000),  # PX4 normal: 0.5 Hz
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: ("ESTIMATOR_STATUS", 2_000_000),  # PX4 normal: 0.5 Hz
    M.MAVLINK_MSG_ID_HOME_POSITION: ("HOME_POSITION", 2_000_000),  # PX4 normal: 0.5 Hz, and on change
    M.MAVLINK_MSG_ID_MISSION_CURRENT: ("MISSION_CURRENT", 1_000_000),
    # the hover-thrust estimate (PX4's hover_thrust_estimate topic): HTE_THR [normalised],
    # HTE_INNOV [m/s^2], HTE_RATIO [-], one NAMED_VALUE_FLOAT each
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: ("NAMED_VALUE_FLOAT", 500_000),
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: ("AUTOPILOT_VERSION", -1),  # on request (PX4: the same)
    MSG_ID_PROTOCOL_VERSION: ("PROTOCOL_VERSION", -1),  # on request
}
del M
STATIC = frozenset({mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, MSG_ID_PROTOCOL_VERSION,
                    mavlink.MAVLINK_MSG_ID_HOME_POSITION})  # built without the vehicle's status


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (common.xml id 300): version, min_version, max_version (x 100), the
    8-byte hashes of the message definitions and of the library (zeros: not tracked here)."""

    id = MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int, spec_version_hash=(0,) * 8,
                 library_version_hash=(0,) * 8):
        mavlink.MAVLink_message.__init__(self, ProtocolVersionMessage.id, ProtocolVersionMessage.msgname)
        self._fieldnames = ProtocolVersionMessage.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = int(version), int(min_version), int(max_version)
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash),
            force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(MSG_ID_PROTOCOL_VERSION, ProtocolVersionMessage)  # decoders know it from now on


@dataclass
class VehicleStatus:
    """What the telemetry needs, in SI units (NED world, FRD body, quaternion [w, x, y, z] body -> NED)."""

    armed: bool
    mode: str  # "AUTO.MISSION" | "HOLD"
    position_ned: np.ndarray  # (3,) m, about home
    velocity_ned: np.ndarray  # (3,) m/s
    quaternion: np.ndarray  # (4,) -
    body_rates: np.ndarray  # (3,) rad/s, FRD, estimated (gyro minus the EKF's gyro bias)
    mission_seq: int = 0
    mission_total: int = 0
    mission_state: int = mavlink.MISSION_STATE_UNKNOWN  # MISSION_STATE enum (common.xml)
    hover_thrust: dict | None = None  # VehicleAutopilot.hover_thrust_estimate() (PX4 hover_thrust_estimate)
    gps: tuple | None = None  # (time [us], HIL_GPS integer values in contract.hil.GPS_FIELDS order); None: no fix yet
    battery: dict | None = None  # autopilot.estimation.battery.BatteryModel.state(); None: no battery model
    estimator: dict | None = None  # {"initialised", "status" (ekf_update S_*), "variances" (15,)}; None: unknown
    throttle: float = 0.0  # collective thrust command, 0..1 of the rotors' maximum
    in_air: bool = True  # MAV_LANDED_STATE: the plant has no ground, the SITL starts hovering


def euler_zyx(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (ZYX) of the body -> NED quaternion [w, x, y, z] (``contract.frames``)."""
    return quat_to_euler(np.asarray(q, dtype=np.float64))


def _clamp_int(v: float, lo: int, hi: int) -> int:
    return int(max(lo, min(hi, round(v))))


@dataclass
class MessageSource:
    """Builds the messages of :data:`STREAMS` for vehicle ``sysid`` whose home (the NED origin)
    is ``home`` = (lat, lon [rad], alt [m AMSL]) or None (then the global messages are not sent)."""

    sysid: int
    home: tuple | None = None

    def available(self, msg_id: int, s: VehicleStatus | None) -> bool:
        """Whether a request for ``msg_id`` can be answered now (REQUEST_MESSAGE: DENIED if not)."""
        if msg_id not in STREAMS:
            return False
        if s is None and msg_id not in STATIC:
            return False
        if msg_id in (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_HOME_POSITION):
            return self.home is not None
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            return s is not None and s.gps is not None
        if msg_id == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            return s is not None and bool(s.hover_thrust)
        if msg_id == mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
            return s is not None and s.estimator is not None
        return True

    def autopilot_version(self):
        major, minor, patch = FLIGHT_SW_VERSION
        version = (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_VERSION_TYPE
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, VENDOR_UID | (self.sysid & 0xFF))

    @staticmethod
    def protocol_version():
        return ProtocolVersionMessage(MAVLINK_VERSION, MAVLINK_MIN_VERSION, MAVLINK_VERSION)

    def home_position(self, t_us: int):
        lat, lon, alt = self.home
        return mavlink.MAVLink_home_position_message(
            int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)), int(round(alt * 1000.0)),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(t_us))

    def build(self, msg_id: int, t_us: int, s: VehicleStatus):
        """The message ``msg_id`` at simulation time ``t_us`` [us] (a list for NAMED_VALUE_FLOAT;
        None when there is nothing to tell, see :meth:`available`)."""
        t = int(t_us)
        ms = (t // 1000) & 0xFFFFFFFF
        if not self.available(msg_id, s):
            return None
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if msg_id == MSG_ID_PROTOCOL_VERSION:
            return self.protocol_version()
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self.home_position(t)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            from autopilot.protocols.commands import px4_custom_mode
            base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)  # PX4: AUTO modes
            if s.armed:
                base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            return mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_OCTOROTOR, mavlink.MAV_AUTOPILOT_PX4, base, px4_custom_mode(s.mode),
                mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY, 3)
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            b = s.battery
            sensors = SENSORS | (mavlink.MAV_SYS_STATUS_SENSOR_BATTERY if b else 0)
            if b:
                volt, amp, left = (_clamp_int(b["voltage_v"] * 1000.0, 0, 65534),
                                   _clamp_int(b["current_a"] * 100.0, 0, 32767), _clamp_int(b["remaining"] * 100.0, 0, 100))
            else:  # no battery model: the "unknown" values of common.xml
                volt, amp, left = 65535, -1, -1
            return mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 0, volt, amp, left, 0, 0, 0, 0, 0, 0)
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mavlink.MAVLink_extended_sys_state_message(
                mavlink.MAV_VTOL_STATE_UNDEFINED,
                mavlink.MAV_LANDED_STATE_IN_AIR if s.in_air else mavlink.MAV_LANDED_STATE_ON_GROUND)
        p, v = np.asarray(s.position_ned, float), np.asarray(s.velocity_ned, float)
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = euler_zyx(s.quaternion)
            w = np.asarray(s.body_rates, float)
            return mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, w[0], w[1], w[2])
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mavlink.MAVLink_local_position_ned_message(ms, p[0], p[1], p[2], v[0], v[1], v[2])
        if msg_id == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = reproject_ned(p[0], p[1], p[2], *self.home)
            cm = [_clamp_int(c * 100.0, -32768, 32767) for c in v]
            hdg = int(round(math.degrees(euler_zyx(s.quaternion)[2]) * 100.0)) % 36000
            return mavlink.MAVLink_global_position_int_message(
                ms, int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)), int(round(alt * 1000.0)),
                int(round(-p[2] * 1000.0)), cm[0], cm[1], cm[2], hdg)
        if msg_id == mavlink.MAVLINK_MSG_ID_GPS_RAW_INT:
            t_fix, g = s.gps  # lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix_type, satellites_visible
            eph, epv = int(g[3]), int(g[4])
            return mavlink.MAVLink_gps_raw_int_message(
                int(t_fix), int(g[10]), int(g[0]), int(g[1]), int(g[2]), eph, epv, int(g[5]), int(g[9]), int(g[11]),
                int(g[2]), eph * 10, epv * 10, 0, 0, 0)  # alt_ellipsoid: the receiver gives AMSL only; h/v_acc mm
        if msg_id == mavlink.MAVLINK_MSG_ID_VFR_HUD:
            lat, lon, alt = reproject_ned(p[0], p[1], p[2], *self.home) if self.home else (0.0, 0.0, -p[2])
            heading = int(round(math.degrees(euler_zyx(s.quaternion)[2]))) % 360
            ground = float(math.hypot(v[0], v[1]))
            # no airspeed sensor: airspeed = groundspeed (common.xml allows "a speed appropriate
            # for the vehicle type"; wind is not known to the autopilot)
            return mavlink.MAVLink_vfr_hud_message(ground, ground, heading, _clamp_int(100.0 * s.throttle, 0, 100),
                                                   float(alt), float(-v[2]))
        if msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
            return battery_status(s.battery)
        if msg_id == mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS:
            return estimator_status(t, s.estimator)
        if msg_id == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return mission_current(s.mission_seq, s.mission_total, s.mission_state, s.mode)
        if msg_id == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            h = s.hover_thrust
            return [mavlink.MAVLink_named_value_float_message(ms, name, float(h[key]))
                    for name, key in ((b"HTE_THR", "hover_thrust"), (b"HTE_INNOV", "accel_innov"),
                                      (b"HTE_RATIO", "accel_innov_test_ratio"))]
        return None


def mission_current(seq: int, total: int, state: int, mode: str = "AUTO.MISSION"):
    return mavlink.MAVLink_mission_current_message(int(seq), int(total) if total > 0 else 65535, int(state),
                                                   1 if mode == "AUTO.MISSION" else 2)


def battery_status(b: dict | None):
    """BATTERY_STATUS of the battery model's state; ``None`` (no model): PX4's "no battery"
    values of common.xml (voltages UINT16_MAX, current / consumed / remaining -1)."""
    cells = [65535] * 10
    if not b:
        return mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                                      32767, cells, -1, -1, -1, -1)
    # no cell voltages: the pack's voltage in the first fields, 65534 mV each, the rest in the next
    # (PX4's BATTERY_STATUS stream does the same for packs over 65.5 V; readers sum up to UINT16_MAX)
    left = _clamp_int(b["voltage_v"] * 1000.0, 0, 65534 * 10)
    for k in range(10):
        cells[k] = min(left, 65534)
        left -= cells[k]
        if left <= 0:
            break
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
        _clamp_int(b["current_a"] * 100.0, 0, 32767), _clamp_int(b["consumed_mah"], 0, 2 ** 31 - 1),
        _clamp_int(b["consumed_wh"] * 360.0, 0, 2 ** 31 - 1),  # hJ = Wh x 3600 / 100
        _clamp_int(b["remaining"] * 100.0, 0, 100), _clamp_int(b["time_remaining_s"], 0, 2 ** 31 - 1),
        mavlink.MAV_BATTERY_CHARGE_STATE_OK if b["remaining"] > 0.15 else mavlink.MAV_BATTERY_CHARGE_STATE_LOW)


def estimator_status(t_us: int, e: dict):
    """ESTIMATOR_STATUS from the EKF's status vector (test ratios, ekf_update.S_*) and its
    covariance diagonal (position accuracy = 1-sigma), as PX4's ESTIMATOR_STATUS stream."""
    flags = 0
    if e["initialised"]:
        flags = (mavlink.ESTIMATOR_ATTITUDE | mavlink.ESTIMATOR_VELOCITY_HORIZ | mavlink.ESTIMATOR_VELOCITY_VERT
                 | mavlink.ESTIMATOR_POS_HORIZ_REL | mavlink.ESTIMATOR_POS_HORIZ_ABS | mavlink.ESTIMATOR_POS_VERT_ABS
                 | mavlink.ESTIMATOR_PRED_POS_HORIZ_REL | mavlink.ESTIMATOR_PRED_POS_HORIZ_ABS)
    st, var = np.asarray(e["status"], float), np.asarray(e["variances"], float)
    ratio = lambda k, n=1: float(np.max(st[k:k + n]))  # noqa: E731
    return mavlink.MAVLink_estimator_status_message(
        int(t_us), flags, ratio(S_TR_VEL, 3), ratio(S_TR_POS, 2), ratio(S_TR_BARO), ratio(S_TR_HDG), 0.0, 0.0,
        float(math.sqrt(max(0.0, var[3] + var[4]))), float(math.sqrt(max(0.0, var[5]))))


def statustext(severity: int, text: str):
    """One STATUSTEXT with the whole text (the GCS link sends a text over 50 characters as
    MAVLink 2 chunks; a packer that is not the link's keeps the first 50)."""
    return mavlink.MAVLink_statustext_message(severity, text.encode("ascii", "replace"), 0, 0)


def timesync_reply(msg, t_us: int):
    """PX4's answer to a TIMESYNC request (tc1 == 0): tc1 = our time [ns], ts1 echoed; None
    for a TIMESYNC that is itself a reply (tc1 != 0: PX4 uses it to estimate its offset)."""
    if msg.tc1 != 0:
        return None
    return mavlink.MAVLink_timesync_message(int(t_us) * 1000, int(msg.ts1))
