"""The mission executor core: a mission's items -> the formation reference r_r(t), v_r(t).

A mission is a list of the contract's :class:`contract.mission_item.MissionItem`, exactly as
MAVLink carries them (lat/lon degE7, altitude float32 m, params float32); what may be in one is
checked in ``autopilot/mission/checks.py`` (the table of commands and frames). How each is flown
by the formation's reference point (PX4's meaning where the formation can do it):

* ``NAV_WAYPOINT`` (16): fly to the point; reached when the acceptance test (MIS_ACC_MODE)
  holds for param1 s within param2 m (0: MIS_ACC_RAD; sitl.md, SPEC-NOTES §5).
* ``NAV_LOITER_TIME`` (19): a waypoint at the point with hold param1 s and the default radius
  (a multicopter loiters on the spot: PX4 ignores the loiter radius for it).
* ``NAV_TAKEOFF`` (22): the formation is airborne from the start (the plant has no ground), so
  this is PX4's in-air takeoff: a waypoint at the item's point, or straight up / down to z at
  the current horizontal position when x = y = 0.
* ``NAV_LAND`` (21): no touchdown (there is no ground model): the reference moves to the item's
  point (x = y = 0: where it is) at RTL_DESCEND_ALT above home and the formation hovers there
  for good (PX4 RTL_LAND_DELAY = -1); MISSION_ITEM_REACHED when it is there, and the mission
  ends. The upload's STATUSTEXT says so.
* ``NAV_RETURN_TO_LAUNCH`` (20): PX4's RTL: climb to RTL_RETURN_ALT if lower, fly home at that
  height, descend to RTL_DESCEND_ALT and hover there (RTL_LAND_DELAY = -1). Three phases, each
  accepted like a waypoint with hold 0; MISSION_ITEM_REACHED after the last.
* ``NAV_DELAY`` (93): the reference holds where it is for param1 s.
* ``DO_CHANGE_SPEED`` (178): param2 = average speed [m/s] of the following legs; the reference
  moves along a C1 smoothstep 3 s^2 - 2 s^3 of duration distance / speed (SPEC-NOTES §2).
  0 (or no such item): the reference steps (SPEC-NOTES §5); -1 no change; -2 the default (step).
* ``USER_1`` (31010): payload-mass event, param1 = new payload mass [kg], executed when the
  move before it was reached (skipped if it timed out: the load is only taken or dropped where
  the vehicle got to).
* The WPL home row sent as item 0 (``checks.is_home_row``) is stored, not flown.

:class:`MissionExecutor` is pure: the caller passes the simulation time and Agent 1's position.
It replaces ``reference.py``'s ``smoothstep_trajectory`` / ``WaypointMission`` for missions and
reproduces them (tests/unit/test_mission.py), up to the degE7 quantisation of the waypoints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimation.nav_geodesy import reproject_ned
from autopilot.mission.checks import (  # noqa: F401 (re-exported: the checks' old home)
    ALT_MAX_M, ALT_MIN_M, CMD_CHANGE_SPEED, CMD_DELAY, CMD_LAND, CMD_LOITER_TIME, CMD_RTL, CMD_TAKEOFF, CMD_WAYPOINT,
    DO_FRAMES, FRAME_MISSION, HOLD_MAX_S, LAT_LIMIT_E7, LON_LIMIT_E7, NAV_COMMANDS, RADIUS_MAX_M, SPEED_DEFAULT,
    SPEED_MAX_M_S, SPEED_NO_CHANGE, SUPPORTED_COMMANDS, WAYPOINT_FRAMES, MissionItemError, has_position, is_home_row,
    item_ned, validate_item, validate_mission)
from contract.hil import CMD_PAYLOAD_MASS  # MAV_CMD_USER_1, param1 = payload mass [kg]
from contract.mission_item import MissionItem, f32

TIME_EPS_S = 1e-9  # s, tolerance of time comparisons (sums of 0.01 s samples), as reference.py
_ZERO3 = np.zeros(3)  # read only
ACCEPTANCE_MODES = ("slot", "horizontal", "centre", "centre-horizontal")  # MIS_ACC_MODE 0..3 (SPEC-NOTES §5)
TIMEOUT_PAYLOAD = ("skip", "apply")  # MIS_TOUT_PAYLD 0, 1
RTL_RETURN_ALT_M, RTL_DESCEND_ALT_M = 60.0, 20.0  # m above home: the defaults of RTL_RETURN_ALT, RTL_DESCEND_ALT


def mission_options(values: dict) -> dict:
    """MissionExecutor keyword options from served parameter values (MIS_ACC_RAD, MIS_ACC_MODE,
    MIS_TOUT_PAYLD, RTL_RETURN_ALT, RTL_DESCEND_ALT; missing names take their defaults)."""
    return {"default_radius_m": float(values.get("MIS_ACC_RAD", 0.5)),
            "acceptance": ACCEPTANCE_MODES[int(values.get("MIS_ACC_MODE", 0))],
            "timeout_payload": TIMEOUT_PAYLOAD[int(values.get("MIS_TOUT_PAYLD", 0))],
            "rtl_return_alt_m": float(values.get("RTL_RETURN_ALT", RTL_RETURN_ALT_M)),
            "rtl_descend_alt_m": float(values.get("RTL_DESCEND_ALT", RTL_DESCEND_ALT_M)),
            "default_speed_m_s": float(values.get("MPC_XY_CRUISE", 0.0))}


def _new_speed(current: float, param2: float, default: float = 0.0) -> float:
    """The reference speed [m/s] after a DO_CHANGE_SPEED with ``param2`` (-1: no change, -2: the
    default ``default``, MPC_XY_CRUISE: 0 = step, SPEC-NOTES §5)."""
    if param2 == SPEED_NO_CHANGE:
        return current
    if param2 == SPEED_DEFAULT:
        return float(default)
    return float(param2)


# --- builders (the ground station and the in-process runner): local NED -> MAVLink numbers ---

def waypoint_from_local(seq: int, ned_m, home, hold_s: float, radius_m: float, yaw_deg: float = math.nan) -> MissionItem:
    """A NAV_WAYPOINT at the local NED point ``ned_m`` (3,) [m] about ``home`` (lat, lon [rad], alt [m]).

    lat/lon by PX4's reprojection (nav_geodesy), rounded to degE7 as MAVLink carries them;
    params and z rounded to float32, so the item equals what a MISSION_ITEM_INT round trip gives.
    """
    lat, lon, _ = reproject_ned(float(ned_m[0]), float(ned_m[1]), float(ned_m[2]), *home)
    return MissionItem(seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, CMD_WAYPOINT, f32(hold_s), f32(radius_m),
                       0.0, f32(yaw_deg), int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)),
                       f32(-float(ned_m[2])))


def change_speed(seq: int, speed_m_s: float) -> MissionItem:
    """A DO_CHANGE_SPEED item (param1 = 1 ground speed, param2 = speed [m/s], param3 = -1 throttle unchanged)."""
    return MissionItem(seq, FRAME_MISSION, CMD_CHANGE_SPEED, 1.0, f32(speed_m_s), -1.0, 0.0)


def payload_mass(seq: int, mass_kg: float) -> MissionItem:
    """A USER_1 payload-mass event (param1 = new payload mass [kg], sitl.md)."""
    return MissionItem(seq, FRAME_MISSION, CMD_PAYLOAD_MASS, f32(mass_kg))


def items_from_local(steps, home) -> list[MissionItem]:
    """Mission items from local steps, numbered in order.

    ``steps``: sequence of ``("waypoint", ned_m (3,), hold_s, radius_m)``, ``("speed", m_s)`` or
    ``("payload", mass_kg)``; ``home``: (lat, lon [rad], alt [m]).
    """
    out = []
    for k, st in enumerate(steps):
        if st[0] == "waypoint":
            out.append(waypoint_from_local(k, st[1], home, st[2], st[3]))
        elif st[0] == "speed":
            out.append(change_speed(k, st[1]))
        elif st[0] == "payload":
            out.append(payload_mass(k, st[1]))
        else:
            raise ValueError(f"mission step {k}: kind {st[0]!r}; allowed 'waypoint', 'speed', 'payload'")
    validate_mission(out)
    return out


def item_local_ned(item: MissionItem, home) -> np.ndarray:
    """(3,) [m] the local NED point of a waypoint item about ``home`` (lat, lon [rad], alt [m]).

    North/East by PX4's projection of lat/lon (degE7 * 1e-7 deg, as PX4's mission parser);
    Down = -z exactly in the relative altitude frames, home altitude - z in the absolute ones.
    """
    return np.array(item_ned(item, home))


@dataclass(frozen=True)
class MissionEvent:
    """What the mission did at one update.

    kind: "current" (new current item: MISSION_CURRENT), "reached" (MISSION_ITEM_REACHED),
    "timeout" (waypoint given up: STATUSTEXT warning), "speed" (value = m/s), "payload_mass"
    (value = kg: forward MAV_CMD_USER_1 to the simulator), "payload_skipped" (the waypoint
    before it timed out), "finished" (seq = last item).
    """

    kind: str
    seq: int
    value: float = math.nan


class MissionExecutor:
    """Runs a mission for the formation reference point (Agent 1's mission, sitl.md).

    items: validated :class:`MissionItem` list; home: (lat, lon [rad], alt [m]); slot_offset:
    d_bar_1 (3,) [m] (Agent 1's slot relative to the reference point); start_reference (3,)
    NED [m]: the reference before the mission starts; wp_timeout_s: MIS_WP_TOUT (SPEC-NOTES §5).
    acceptance (MIS_ACC_MODE, SPEC-NOTES §5): "slot" (Agent 1 within the radius of its slot in
    3D), "horizontal" (the same in North and East), "centre" (the formation's centre
    (r_1 + r_2) / 2 within the radius of the waypoint: ``update`` then needs Agent 2's position),
    "centre-horizontal" (the centre, North and East only).
    timeout_payload (MIS_TOUT_PAYLD): "skip" the payload items of a timed-out waypoint, or "apply".

    Semantics (sitl.md; SPEC-NOTES §2, §5):
    * A waypoint becomes current at t_act. Step mode (no positive speed): the reference jumps to
      it at that sample. Smooth mode: it moves from where it is to the waypoint along the
      smoothstep over T = distance / speed, arriving at t_arr = t_act + T.
    * From arrival on, the waypoint is reached when Agent 1 stays within the acceptance radius
      of its slot WP + d_bar_1 for the hold time (leaving the ball restarts the clock). The clock
      starts at the sample Agent 1 is first seen inside, except when it is inside at the first
      sample after a between-samples arrival: then at t_arr itself (so a smooth leg's timeline
      does not depend on the sampling phase: tc1 holds at exactly 15..25 s).
    * It times out wp_timeout_s after arrival; the mission then moves on (event "timeout") and
      skips the payload events that belong to that waypoint.
    * On completion the next items run at once: DO_CHANGE_SPEED sets the speed, USER_1 emits a
      payload event, the next waypoint becomes current (in smooth mode at the exact completion
      time, in step mode at the sample). A waypoint made current by a completion is first tested
      at the next sample; one made current by :meth:`start` in the same sample.
    """

    def __init__(self, items, home, slot_offset, start_reference, wp_timeout_s: float = 60.0, *,
                 default_radius_m: float = 0.5, acceptance: str = "slot", timeout_payload: str = "skip",
                 rtl_return_alt_m: float = RTL_RETURN_ALT_M, rtl_descend_alt_m: float = RTL_DESCEND_ALT_M,
                 default_speed_m_s: float = 0.0):
        """``default_speed_m_s``: the reference speed [m/s] of legs before any DO_CHANGE_SPEED and
        after one with param2 = -2 (MPC_XY_CRUISE; 0: steps, SPEC-NOTES §5)."""
        items = list(items)
        validate_mission(items)
        self.items = items
        self.home = tuple(float(h) for h in home)
        self.slot_offset = np.asarray(slot_offset, float).reshape(3)
        self.wp_timeout_s = float(wp_timeout_s)
        self.default_radius_m = float(default_radius_m)  # SPEC-NOTES §5: 0.5 m
        if acceptance not in ACCEPTANCE_MODES:
            raise ValueError(f"mission acceptance {acceptance!r}: allowed {ACCEPTANCE_MODES} (MIS_ACC_MODE 0..3)")
        if timeout_payload not in TIMEOUT_PAYLOAD:
            raise ValueError(f"mission timeout_payload {timeout_payload!r}: allowed {TIMEOUT_PAYLOAD} (MIS_TOUT_PAYLD 0, 1)")
        self.acceptance = acceptance  # SPEC-NOTES §5 readings
        self.timeout_payload = timeout_payload
        self.rtl_return_alt_m = float(rtl_return_alt_m)  # m above home (RTL_RETURN_ALT)
        self.rtl_descend_alt_m = float(rtl_descend_alt_m)  # m above home (RTL_DESCEND_ALT): RTL's and LAND's hover
        self._skip = [is_home_row(it, self.home) for it in items]  # the WPL home row: stored, not flown
        self._targets = [item_local_ned(it, self.home) if it.command in (CMD_WAYPOINT, CMD_LOITER_TIME, CMD_TAKEOFF,
                                                                         CMD_LAND) else None for it in items]
        self._hold = np.asarray(start_reference, float).reshape(3).copy()  # reference when no waypoint is current
        if not (0.0 <= default_speed_m_s < float("inf")):
            raise ValueError(f"mission default speed {default_speed_m_s!r} m/s: allowed a finite speed >= 0 "
                             "(MPC_XY_CRUISE)")
        self.default_speed_m_s = float(default_speed_m_s)
        self._speed = self.default_speed_m_s
        self._wp = None  # the current waypoint's state (dict)
        self._skip_payload = False
        self._t_prev = -math.inf
        self.started = False
        self.finished = False
        self.finished_at_s: float | None = None
        self.current_seq = 0
        self.waypoint_index = 0  # waypoints completed (0-based index of the current target)
        self.reached: list[int] = []
        self.timed_out: list[int] = []
        self._pending_start: tuple | None = None

    # --- control ---
    def start(self, t_s: float, seq: int = 0) -> None:
        """Start (or restart) the mission at item ``seq`` at time ``t_s`` [s]; effective at the next update."""
        if not 0 <= seq < max(1, len(self.items)):
            raise ValueError(f"start: seq {seq} outside [0, {len(self.items) - 1}]")
        self._pending_start = (float(t_s), int(seq))

    # --- reference ---
    def _reference_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        w = self._wp
        if w is None:
            return self._hold.copy(), np.zeros(3)
        if w["smooth"] and t < w["t_arr"]:
            t_act = w["t_act"]
            if t <= t_act:
                return w["a"].copy(), np.zeros(3)
            T = w["T"]  # t_arr - t_act
            s = (t - t_act) / T
            # SPEC-NOTES §2: r = a + (b - a) (3 s^2 - 2 s^3), v = (b - a) (6 s - 6 s^2) / T, in
            # Python floats per axis (the same IEEE operations as on the arrays, fewer calls)
            p = 3.0 * s * s - 2.0 * s ** 3
            q = 6.0 * s - 6.0 * s * s
            a0, a1, a2 = w["a_f"]
            d0, d1, d2 = w["d_f"]  # b - a
            return (np.array([a0 + d0 * p, a1 + d1 * p, a2 + d2 * p]),
                    np.array([d0 * q / T, d1 * q / T, d2 * q / T]))
        return w["target"].copy(), np.zeros(3)

    def _phases(self, k: int, a: np.ndarray) -> list:
        """The targets item k flies to in turn, from the reference ``a`` (3,) [m]: [(target (3,)
        [m NED], hold [s], radius [m], extra timeout [s])] (the class docstring)."""
        it = self.items[k]
        c = it.command
        default = self.default_radius_m
        if c == CMD_WAYPOINT:
            return [(self._targets[k], float(it.param1), float(it.param2) if it.param2 > 0.0 else default, 0.0)]
        if c == CMD_LOITER_TIME:  # the hold may be longer than the timeout: the timeout counts to get there
            return [(self._targets[k], float(it.param1), default, float(it.param1))]
        if c == CMD_TAKEOFF:
            t = self._targets[k] if has_position(it) else np.array([a[0], a[1], self._targets[k][2]])
            return [(t, 0.0, default, 0.0)]
        if c == CMD_LAND:
            t = self._targets[k] if has_position(it) else a
            return [(np.array([t[0], t[1], -self.rtl_descend_alt_m]), 0.0, default, 0.0)]
        if c == CMD_RTL:  # PX4 RTL: climb if lower than RTL_RETURN_ALT, fly home, descend (and hover)
            h = max(-float(a[2]), self.rtl_return_alt_m)
            out = [(np.array([a[0], a[1], -h]), 0.0, default, 0.0)] if -float(a[2]) < self.rtl_return_alt_m else []
            return out + [(np.array([0.0, 0.0, -h]), 0.0, default, 0.0),
                          (np.array([0.0, 0.0, -self.rtl_descend_alt_m]), 0.0, default, 0.0)]
        # CMD_DELAY: hold where the reference is; always "inside"
        return [(np.array(a, float), float(it.param1), math.inf, float(it.param1))]

    def _begin_phase(self, k: int, phase: tuple, rest: list, t_exact: float, t_sample: float) -> bool:
        """Make ``phase`` of item k current; returns True if the reference steps there."""
        target, hold, radius, extra = phase
        smooth = self._speed > 0.0
        t_act = t_exact if smooth else t_sample
        a = self._reference_at(t_act)[0]  # the leg starts where the reference is
        T = float(np.linalg.norm(target - a)) / self._speed if smooth else 0.0
        self._wp = {"seq": k, "target": target, "a": a, "smooth": smooth, "t_act": t_act,
                    "t_arr": t_act + T, "hold": hold, "radius": radius, "inside_since": None,
                    "a_f": tuple(a.tolist()), "d_f": tuple((target - a).tolist()), "rest": rest,
                    "timeout": self.wp_timeout_s + extra}
        self._wp["T"] = self._wp["t_arr"] - t_act  # as _reference_at used it
        return not smooth

    def _advance(self, seq: int, t_exact: float, t_sample: float, events: list) -> bool:
        """Run items from ``seq`` until a move becomes current; returns True if that was a step."""
        for k in range(seq, len(self.items)):
            it = self.items[k]
            if self._skip[k]:
                continue  # the WPL home row
            if it.command == CMD_CHANGE_SPEED:
                self._speed = _new_speed(self._speed, it.param2, self.default_speed_m_s)
                events.append(MissionEvent("speed", k, self._speed))
            elif it.command == CMD_PAYLOAD_MASS:
                events.append(MissionEvent("payload_skipped" if self._skip_payload else "payload_mass", k, float(it.param1)))
            else:
                start = self._reference_at(t_exact if self._speed > 0.0 else t_sample)[0]
                first, *rest = self._phases(k, start)
                stepped = self._begin_phase(k, first, rest, t_exact, t_sample)
                self._skip_payload = False
                self.current_seq = k
                events.append(MissionEvent("current", k))
                return stepped
        # no move left: the mission is finished; the reference holds where it is
        self._hold = self._reference_at(t_exact)[0]
        self._wp = None
        self.finished = True
        self.finished_at_s = t_exact
        events.append(MissionEvent("finished", len(self.items) - 1))
        return False

    def update(self, t_s: float, agent1_position, agent2_position=None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                                 list[MissionEvent]]:
        """Advance to time ``t_s`` [s] with Agent 1's position (3,) NED [m] (and Agent 2's, which
        the "centre" acceptance needs: the formation's centre is their mean).

        Returns r_ref (3,) [m], v_ref (3,) [m/s] (NED), jump (3,) [m] (the step the reference
        made at this sample, zero for smooth motion: for the L1 predictor shift, SPEC-NOTES §8)
        and the list of :class:`MissionEvent`.
        """
        t = float(t_s)
        w = self._wp
        # fast path, the same results: nothing to evaluate (not started, finished) or the
        # reference still travelling (_evaluate would return at once)
        if self._pending_start is None and (not self.started or w is None or t < w["t_arr"] - TIME_EPS_S):
            self._t_prev = t
            r, v = self._reference_at(t)
            return r, v, np.zeros(3), []
        events: list[MissionEvent] = []
        r_before = self._reference_at(t)[0]
        stepped = False
        if self._pending_start is not None:
            t0, seq = self._pending_start
            self._pending_start = None
            self.started, self.finished, self.finished_at_s = True, False, None
            self._skip_payload = False
            before = self.items[:seq]
            self._speed = self.default_speed_m_s
            for it in before:
                if it.command == CMD_CHANGE_SPEED:
                    self._speed = _new_speed(self._speed, it.param2, self.default_speed_m_s)
            self.waypoint_index = sum(1 for k, it in enumerate(before) if self._is_move(k))
            if self.items:
                stepped = self._advance(seq, t0, t, events)
                if self._wp is not None:  # tested in its first sample, as WaypointMission at t = 0
                    stepped = self._evaluate(t, self._tested(agent1_position, agent2_position), events) or stepped
            else:
                self.finished, self.finished_at_s = True, t0
        elif self.started and self._wp is not None:
            stepped = self._evaluate(t, self._tested(agent1_position, agent2_position), events)
        self._t_prev = t
        r, v = self._reference_at(t)
        jump = r - r_before if stepped else np.zeros(3)
        return r, v, jump, events

    def _tested(self, agent1_position, agent2_position) -> tuple:
        """(point, offset): the acceptance test measures point - (waypoint + offset): Agent 1 and its
        slot offset d_bar_1, or the formation's centre (r_1 + r_2) / 2 and no offset."""
        p1 = np.asarray(agent1_position, float)
        if not self.acceptance.startswith("centre"):
            return p1, self.slot_offset
        if agent2_position is None:
            raise ValueError(f"mission acceptance {self.acceptance!r}: update() needs Agent 2's position")
        return 0.5 * (p1 + np.asarray(agent2_position, float)), _ZERO3

    def _evaluate(self, t: float, tested: tuple, events: list) -> bool:
        w = self._wp
        if t < w["t_arr"] - TIME_EPS_S:
            return False  # the reference is still travelling
        pos, offset = tested
        err = pos - (w["target"] + offset)
        if self.acceptance.endswith("horizontal"):
            err = err[:2]
        t_done = None
        if math.sqrt(err.dot(err)) < w["radius"]:  # = np.linalg.norm(err): sqrt of the same dot
            if w["inside_since"] is None:
                # first seen inside: since the arrival if that happened after the previous sample
                w["inside_since"] = w["t_arr"] if self._t_prev < w["t_arr"] - TIME_EPS_S else t
            if t - w["inside_since"] >= w["hold"] - TIME_EPS_S:
                t_done = w["inside_since"] + w["hold"]
                self.reached.append(w["seq"])
                events.append(MissionEvent("reached", w["seq"]))
        else:
            w["inside_since"] = None
        if t_done is None and t - w["t_arr"] >= w["timeout"] - TIME_EPS_S:
            t_done = w["t_arr"] + w["timeout"]
            self.timed_out.append(w["seq"])
            events.append(MissionEvent("timeout", w["seq"], w["timeout"]))
        if t_done is None:
            return False
        if w["rest"]:  # the next phase of the same item (RTL): no event, the item is not done
            if events[-1].kind == "reached":
                events.pop()
                self.reached.pop()
            first, *rest = w["rest"]
            return self._begin_phase(w["seq"], first, rest, min(t_done, t), t)
        self._skip_payload = events[-1].kind == "timeout" and self.timeout_payload == "skip"
        self.waypoint_index += 1
        # the next waypoint is not tested in this sample (it was made current by it)
        return self._advance(w["seq"] + 1, min(t_done, t), t, events)

    @property
    def speed_m_s(self) -> float:
        """The reference's speed for the next legs [m/s] (0: steps), as DO_CHANGE_SPEED set it."""
        return self._speed

    def _is_move(self, k: int) -> bool:
        """Item k is a move or hold the mission waits for (a NAV command, not the home row)."""
        return self.items[k].command in NAV_COMMANDS and not self._skip[k]

    @property
    def waypoint_count(self) -> int:
        """The moves and holds of the mission (NAV items but the WPL home row)."""
        return sum(1 for k in range(len(self.items)) if self._is_move(k))
