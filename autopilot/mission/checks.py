"""What a mission item may be, and what the formation can fly: the checks before an upload is accepted.

Two layers, both pure (no home, no parameters needed for the first):

* :func:`validate_item`: what each supported command means and the range of every field it
  reads (the MAV_MISSION_RESULT names the field). Supported commands and frames, PX4's meaning:

  ========================  ===================================  =============================
  command                   frames                               fields read
  ========================  ===================================  =============================
  16 NAV_WAYPOINT           0, 3, 5, 6 (global; 0/5 altitude     p1 hold [s], p2 acceptance
                            AMSL, 3/6 relative to home)          radius [m] (0: MIS_ACC_RAD),
                                                                 p4 yaw (NaN keep), x, y, z
  19 NAV_LOITER_TIME        0, 3, 5, 6                           p1 time [s], x, y, z (p2-p4
                                                                 heading / radius / xtrack: MC
                                                                 ignores them, as PX4)
  20 NAV_RETURN_TO_LAUNCH   any of 0, 2, 3, 5, 6                 none
  21 NAV_LAND               0, 2, 3, 5, 6                        x, y (0/0: where it is)
  22 NAV_TAKEOFF            0, 3, 5, 6                           x, y (0/0: where it is), z
  93 NAV_DELAY              0, 2, 3, 5, 6                        p1 delay [s] (>= 0; the UTC
                                                                 time of day form is refused)
  178 DO_CHANGE_SPEED       0, 2, 3, 5, 6                        p2 speed [m/s] (-1 no change,
                                                                 -2 default = step, 0 step)
  31010 USER_1              0, 2, 3, 5, 6                        p1 payload mass [kg]
  ========================  ===================================  =============================

* :func:`check_capability` with :class:`MissionLimits` (from the served parameters and the
  vehicle's home): the geofence around home (GF_MAX_HOR_DIST, GF_MAX_VER_DIST), the lowest
  height that keeps the slung load off the ground this plant does not model (CABLE_LEN + 2 m),
  and the heaviest payload the formation can hover with its control margin (MIS_THR_MAX of
  the nominal full thrust, :func:`max_payload_kg`). Every refusal names the field, its value
  and the allowed range, in full (the GCS link splits long STATUSTEXTs).

The WPL home row: a ``QGC WPL 110`` file's line 0 is the home (mavlink.io file formats);
MAVProxy's ``wp load`` sends it as mission item 0 (NAV_WAYPOINT, frame GLOBAL, altitude AMSL),
as ArduPilot numbers its missions. Item 0 that is a NAV_WAYPOINT in an absolute-altitude global
frame at the vehicle's home (within :data:`HOME_ROW_TOLERANCE_M` horizontally and vertically:
a point on the ground at home) is that row (:func:`is_home_row`): stored and downloaded as
sent, not flown (flying it would be a touchdown), as ArduPilot keeps its own home.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimation.nav_geodesy import project_ned
from contract.hil import CMD_PAYLOAD_MASS, MASS_MAX_KG, MASS_MIN_KG  # MAV_CMD_USER_1, param1 = payload mass [kg]
from contract.mission_item import MissionItem

CMD_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT  # 16
CMD_LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME  # 19
CMD_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH  # 20
CMD_LAND = mavlink.MAV_CMD_NAV_LAND  # 21
CMD_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF  # 22
CMD_DELAY = mavlink.MAV_CMD_NAV_DELAY  # 93
CMD_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED  # 178
COMMAND_NAMES = {CMD_WAYPOINT: "NAV_WAYPOINT", CMD_LOITER_TIME: "NAV_LOITER_TIME", CMD_RTL: "NAV_RETURN_TO_LAUNCH",
                 CMD_LAND: "NAV_LAND", CMD_TAKEOFF: "NAV_TAKEOFF", CMD_DELAY: "NAV_DELAY",
                 CMD_CHANGE_SPEED: "DO_CHANGE_SPEED", CMD_PAYLOAD_MASS: "USER_1 payload mass"}
SUPPORTED_COMMANDS = tuple(COMMAND_NAMES)
NAV_COMMANDS = frozenset({CMD_WAYPOINT, CMD_LOITER_TIME, CMD_RTL, CMD_LAND, CMD_TAKEOFF, CMD_DELAY})  # move or hold
POSITION_COMMANDS = frozenset({CMD_WAYPOINT, CMD_LOITER_TIME, CMD_TAKEOFF})  # x, y, z is a point to fly to

FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # 0: altitude AMSL
FRAME_MISSION = mavlink.MAV_FRAME_MISSION  # 2: DO commands (QGroundControl's choice)
FRAME_GLOBAL_INT = mavlink.MAV_FRAME_GLOBAL_INT  # 5: altitude AMSL
ABSOLUTE_FRAMES = (FRAME_GLOBAL, FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)  # 3, 6
WAYPOINT_FRAMES = ABSOLUTE_FRAMES + RELATIVE_FRAMES  # the global frames QGC and MAVSDK use
DO_FRAMES = (FRAME_GLOBAL, FRAME_MISSION, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
             FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)  # coordinates not read
_FRAME_TEXT = {0: "0 GLOBAL", 2: "2 MISSION", 3: "3 GLOBAL_RELATIVE_ALT", 5: "5 GLOBAL_INT",
               6: "6 GLOBAL_RELATIVE_ALT_INT"}

# Ranges of the fields (MAVLink units). Each names its reason.
LAT_LIMIT_E7 = 900_000_000  # |lat| <= 90 deg
LON_LIMIT_E7 = 1_800_000_000  # |lon| <= 180 deg
ALT_MIN_M, ALT_MAX_M = 0.0, 1000.0  # relative to home: not below the (flat) home ground; 1 km bounds the ISA/geodesy use
AMSL_MIN_M, AMSL_MAX_M = -1000.0, 10000.0  # m, an absolute altitude (frames 0, 5) before home is known
HOLD_MAX_S = 3600.0  # s, one hour (hold, loiter and delay times)
RADIUS_MAX_M = 100_000.0  # m; tc1 uses 1000 m to make the hold purely timed (sitl.md)
SPEED_MAX_M_S = 30.0  # m/s, far above what a 170 kg slung formation flies
SPEED_NO_CHANGE, SPEED_DEFAULT = -1.0, -2.0  # DO_CHANGE_SPEED param2 (common.xml)
PAYLOAD_CLEARANCE_M = 2.0  # m between the hanging load and the ground at the lowest allowed height
HOME_ROW_TOLERANCE_M = 1.0  # m: an item 0 this close to home on the ground is the WPL home row


class MissionItemError(ValueError):
    """A mission item that cannot be flown; ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, result: int, message: str):
        super().__init__(message)
        self.result = result


def _finite(v: float) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def _name(item: MissionItem) -> str:
    return f"mission item {item.seq} ({COMMAND_NAMES.get(item.command, item.command)})"


def _frames_text(frames) -> str:
    return ", ".join(_FRAME_TEXT[f] for f in frames)


def validate_item(item: MissionItem) -> None:
    """Raise :class:`MissionItemError` (with the MAV_MISSION_RESULT) if ``item`` cannot be flown.

    The message names the field and the allowed range.
    """
    s = _name(item)
    if item.command not in SUPPORTED_COMMANDS:
        allowed = ", ".join(f"{c} {n}" for c, n in COMMAND_NAMES.items())
        raise MissionItemError(mavlink.MAV_MISSION_UNSUPPORTED,
                               f"mission item {item.seq}: command {item.command} is not supported (allowed: {allowed})")
    if item.autocontinue != 1:
        raise MissionItemError(mavlink.MAV_MISSION_UNSUPPORTED,
                               f"{s}: autocontinue {item.autocontinue} is not supported (allowed: 1)")
    frames = WAYPOINT_FRAMES if item.command in POSITION_COMMANDS else DO_FRAMES
    if item.frame not in frames:
        why = " (no terrain data)" if item.frame in (10, 11) else ""
        raise MissionItemError(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"{s}: frame {item.frame}{why} is not supported (allowed: {_frames_text(frames)})")
    c = item.command
    if c in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_DELAY):
        what = {CMD_WAYPOINT: "hold time", CMD_LOITER_TIME: "loiter time", CMD_DELAY: "delay"}[c]
        if c == CMD_DELAY and _finite(item.param1) and item.param1 < 0.0:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM1,
                                   f"{s}: param1 delay {item.param1:g} s: the time-of-day form (param1 -1, "
                                   f"param2-4 UTC hour/minute/second) is not supported: give the delay in [0, "
                                   f"{HOLD_MAX_S:g}] s")
        if not (_finite(item.param1) and 0.0 <= item.param1 <= HOLD_MAX_S):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM1,
                                   f"{s}: param1 {what} {item.param1} s outside [0, {HOLD_MAX_S}] s")
    if c == CMD_WAYPOINT:
        if not (_finite(item.param2) and 0.0 <= item.param2 <= RADIUS_MAX_M):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM2,
                                   f"{s}: param2 acceptance radius {item.param2} m outside [0, {RADIUS_MAX_M}] m "
                                   f"(0: default radius)")
        if not (math.isnan(item.param4) or (_finite(item.param4) and -360.0 <= item.param4 <= 360.0)):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM4,
                                   f"{s}: param4 yaw {item.param4} deg outside [-360, 360] deg (NaN: keep)")
    if c in POSITION_COMMANDS or c == CMD_LAND:
        check_lat_lon(item, s, "x latitude", "y longitude")
    if c in POSITION_COMMANDS:
        lo, hi, ref = ((AMSL_MIN_M, AMSL_MAX_M, "AMSL") if item.frame in ABSOLUTE_FRAMES
                       else (ALT_MIN_M, ALT_MAX_M, "above home"))
        if not (_finite(item.z) and lo <= item.z <= hi):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM7,
                                   f"{s}: z altitude {item.z} m outside [{lo}, {hi}] m {ref}")
    elif c == CMD_CHANGE_SPEED:
        if not (_finite(item.param2) and (item.param2 in (SPEED_NO_CHANGE, SPEED_DEFAULT)
                                          or 0.0 <= item.param2 <= SPEED_MAX_M_S)):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM2,
                                   f"{s}: param2 speed {item.param2} m/s outside [0, {SPEED_MAX_M_S}] m/s "
                                   f"(0: step reference, -1: no change, -2: default)")
    elif c == CMD_PAYLOAD_MASS:
        if not (_finite(item.param1) and MASS_MIN_KG <= item.param1 <= MASS_MAX_KG):
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM1,
                                   f"{s}: param1 payload mass {item.param1} kg outside [{MASS_MIN_KG}, {MASS_MAX_KG}] kg")


def validate_mission(items) -> None:
    """Validate every item and the sequence numbers (item k must have seq k)."""
    for k, item in enumerate(items):
        if item.seq != k:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_SEQUENCE,
                                   f"mission item at position {k} has seq {item.seq} (expected {k})")
        validate_item(item)


def has_position(item: MissionItem) -> bool:
    """True if a TAKEOFF / LAND item names a point (x, y not both 0); else it acts where the formation is."""
    return not (item.x == 0 and item.y == 0)


def item_ned(item: MissionItem, home) -> tuple[float, float, float]:
    """(north, east, down) [m] of an item's x, y, z about ``home`` (lat, lon [rad], alt [m AMSL]).

    North/East by PX4's projection of lat/lon (degE7 * 1e-7 deg, as PX4's mission parser);
    Down = -z in the relative frames (3, 6), home altitude - z in the absolute ones (0, 5).
    """
    n, e, _ = project_ned(math.radians(item.x * 1e-7), math.radians(item.y * 1e-7), home[2], *home)
    down = -float(item.z) if item.frame not in ABSOLUTE_FRAMES else float(home[2]) - float(item.z)
    return n, e, down


def is_home_row(item: MissionItem, home) -> bool:
    """True for a ``QGC WPL 110`` home row sent as item 0 (module docstring): a NAV_WAYPOINT in
    an absolute-altitude global frame on the ground at ``home`` (lat, lon [rad], alt [m])."""
    if item.seq != 0 or item.command != CMD_WAYPOINT or item.frame not in ABSOLUTE_FRAMES:
        return False
    if not (-LAT_LIMIT_E7 <= item.x <= LAT_LIMIT_E7 and -LON_LIMIT_E7 <= item.y <= LON_LIMIT_E7
            and _finite(item.z)):
        return False
    n, e, d = item_ned(item, home)
    return math.hypot(n, e) <= HOME_ROW_TOLERANCE_M and abs(d) <= HOME_ROW_TOLERANCE_M


def max_payload_kg(values: dict) -> float:
    """The heaviest payload [kg] the two vehicles can hover with, each taking at most MIS_THR_MAX
    of its full thrust 8 k_T Omega_max^2 (nominal values: ROT_KT, ROT_OMEGA_MAX, VEH_MASS,
    CABLE_LEN, FORM_GAMMA_X/Y in ``values``).

    Each vehicle carries its weight and half the load's along the cable (Eq. (22) with gamma_bar:
    vertical (m + m_l / 2) g, horizontal (m_l / 2) g (|gamma| / 2) / h, h = sqrt(L^2 - (|gamma| / 2)^2)),
    so |u|^2 = ((m + m_l/2) g)^2 + ((m_l/2) g k)^2 with k = (|gamma|/2) / h; solved for m_l.
    tc1's 100 kg: |u| = 1189.5 N against 3529 N full thrust (Eq. (22): u = [0, 173.36, -1176.80] N).
    """
    from autopilot.nominal import G_NOMINAL
    g = G_NOMINAL
    t_allowed = values["MIS_THR_MAX"] * 8.0 * values["ROT_KT"] * values["ROT_OMEGA_MAX"] ** 2  # N per vehicle
    m = values["VEH_MASS"]
    half_gap = 0.5 * math.hypot(values["FORM_GAMMA_X"], values["FORM_GAMMA_Y"])
    length = values["CABLE_LEN"]
    if half_gap >= length:
        return 0.0
    k = half_gap / math.sqrt(length * length - half_gap * half_gap)
    # (m + x)^2 + (k x)^2 = (T / g)^2 with x = m_l / 2: (1 + k^2) x^2 + 2 m x + m^2 - (T/g)^2 = 0
    a, b, c = 1.0 + k * k, 2.0 * m, m * m - (t_allowed / g) ** 2
    if c >= 0.0:
        return 0.0  # not even the empty vehicles
    return 2.0 * (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)


@dataclass(frozen=True)
class MissionLimits:
    """What the formation can fly (served parameter values and the vehicle's home).

    home: (lat, lon [rad], alt [m AMSL]); max_horizontal_m: GF_MAX_HOR_DIST; max_height_m:
    GF_MAX_VER_DIST; min_height_m: CABLE_LEN + PAYLOAD_CLEARANCE_M; max_payload_kg:
    :func:`max_payload_kg`.
    """

    home: tuple
    max_horizontal_m: float
    max_height_m: float
    min_height_m: float
    max_payload_kg: float

    @classmethod
    def from_params(cls, values: dict, home) -> "MissionLimits":
        return cls(tuple(float(h) for h in home), float(values["GF_MAX_HOR_DIST"]), float(values["GF_MAX_VER_DIST"]),
                   float(values["CABLE_LEN"]) + PAYLOAD_CLEARANCE_M, max_payload_kg(values))

    def check_point(self, north: float, east: float, height: float, what: str) -> None:
        """MissionItemError unless the point (north, east [m] from home, height [m] above home) is
        within the geofence and high enough for the load; ``what`` names it in the message."""
        dist = math.hypot(north, east)
        if not dist <= self.max_horizontal_m:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                                   f"{what}: {dist:.0f} m from home, outside the geofence GF_MAX_HOR_DIST "
                                   f"{self.max_horizontal_m:g} m")
        if not height <= self.max_height_m:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM7,
                                   f"{what}: height {height:.1f} m above home, above the geofence GF_MAX_VER_DIST "
                                   f"{self.max_height_m:g} m")
        if not height >= self.min_height_m:
            raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM7,
                                   f"{what}: height {height:.1f} m above home is below {self.min_height_m:g} m "
                                   f"(the load hangs CABLE_LEN below the vehicles; there is no ground model)")


def check_capability(item: MissionItem, limits: MissionLimits) -> None:
    """MissionItemError unless the formation can fly ``item`` (already :func:`validate_item`-ed):
    its point inside the geofence and high enough, its payload mass liftable. The WPL home row
    (:func:`is_home_row`) passes: it is not flown."""
    s = _name(item)
    if is_home_row(item, limits.home):
        return
    if item.command in POSITION_COMMANDS or (item.command == CMD_LAND and has_position(item)):
        n, e, d = item_ned(item, limits.home)
        if item.command == CMD_LAND:
            d = -limits.min_height_m  # LAND: only the horizontal point counts (it hovers at RTL_DESCEND_ALT)
        elif item.command == CMD_TAKEOFF and not has_position(item):
            n = e = 0.0  # TAKEOFF where the formation is: the point is checked when it flies (height here)
        limits.check_point(n, e, -d, f"{s}: position")
    elif item.command == CMD_PAYLOAD_MASS and not item.param1 <= limits.max_payload_kg:
        raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"{s}: param1 payload mass {item.param1:g} kg above the {limits.max_payload_kg:.0f} kg "
                               f"the formation can lift (MIS_THR_MAX of the nominal full thrust)")


def check_lat_lon(item, prefix: str, x_name: str = "x", y_name: str = "y") -> None:
    """x / y [degE7] inside the latitude / longitude ranges, else MissionItemError naming them
    (the wire check of every item and the positional check of flown items share it)."""
    if not -LAT_LIMIT_E7 <= item.x <= LAT_LIMIT_E7:
        raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                               f"{prefix}: {x_name} {item.x} degE7 outside [-90, 90] deg")
    if not -LON_LIMIT_E7 <= item.y <= LON_LIMIT_E7:
        raise MissionItemError(mavlink.MAV_MISSION_INVALID_PARAM6_Y,
                               f"{prefix}: {y_name} {item.y} degE7 outside [-180, 180] deg")
