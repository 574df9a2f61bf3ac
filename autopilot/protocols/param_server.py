"""The MAVLink parameter protocol for the flight software's parameters (vehicle side, pure).

Serves the union of the topic tables (``nominal.PARAMS``: vehicle, formation and L1 gains;
``control_params.PARAMS``: flight control; ``estimator_params.PARAMS``: EKF) plus this module's
own table (mission, failure injection and link settings), https://mavlink.io/en/services/parameter.html:
* PARAM_REQUEST_LIST -> one PARAM_VALUE per parameter (its type as PX4 gives it: INT32 for
  the integer and boolean ones, :data:`INTEGER_PARAMS`, REAL32 for the rest; INT32 values
  encoded bytewise, ``contract.param_encoding``; index in the alphabetical order PX4 uses, count), paced as PX4 paces it: :meth:`ParamServer.tick` sends
  at most :data:`LIST_VALUES_PER_TICK` values per call (one call per formation step: 1000
  values per second of simulation time); a sender has at most one list in flight (a repeated
  request restarts it), at most :data:`MAX_LISTS` senders at once;
* PARAM_REQUEST_READ (by name, or by index when param_index >= 0) -> PARAM_VALUE;
* PARAM_SET -> checked against the declared range; accepted: stored, owners notified through
  the callbacks, PARAM_VALUE with the new value; out of range (or not an integer for the
  integer-valued ones): PARAM_VALUE with the unchanged value, as PX4 does, plus a log line and
  a STATUSTEXT naming the range. Refused without a PARAM_VALUE, with PARAM_ERROR and a
  STATUSTEXT: an unknown name (MAV_PARAM_ERROR_DOES_NOT_EXIST); a parameter that does not act
  when changed in flight (READ_ONLY: it is read once at start, set it with ``--param``; the
  STATUSTEXT says why, :func:`start_only_reason`; the ones that act are :data:`RUNTIME_PARAMS`);
  an unsigned PARAM_SET while MAVLink signing is on (PERMISSION_DENIED). A value in range that
  its owner cannot apply (a check registered with :meth:`ParamServer.add_check` raises
  :class:`ParamRefused`: e.g. formation gains whose closed loop is not Hurwitz) is refused as an
  out-of-range one: the unchanged value echoed and a STATUSTEXT with the reason. A served
  parameter that is echoed is a parameter that acts.
A PARAM_SET's value is read by its param_type (INT32: bytewise, as PX4; a REAL32 PARAM_SET of
an integer parameter is taken as the number it holds, as MAVProxy and older tools send it).
Values travel as float32: the range check is done in float32, so a GCS echoing the float32 of
a bound is accepted (and the bound stored).
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from autopilot.control import control_params

from autopilot.estimation import battery, estimator_params, hover_thrust

from autopilot import nominal
from autopilot.nominal import LIVE_FORMATION, START_ONLY_REASON
from autopilot.protocols.message_requests import statustext  # whole texts: the link chunks them
from autopilot.protocols.mission_protocol import MAX_RETRIES, RETRY_TIMEOUT_S
from autopilot.params import MISSION_LIMITS, ParamSpec, table
from contract import timing
from contract.param_encoding import decode, encode

PARAMS = table(
    ParamSpec("SYS_FAILURE_EN", 0.0, "-", 0.0, 1.0,
              "1 enables MAV_CMD_INJECT_FAILURE (PX4 SYS_FAILURE_EN, default 0 as PX4; the SITL launcher sets 1)"),
    ParamSpec("FORM_SP_DELAY", 1.0, "periods", 0.0, 1.0,
              "formation setpoints computed from the estimates at t_k are applied from t_k + FORM_SP_DELAY x 10 ms: "
              "1 (default) lets the Zenoh round trip overlap the next period's inner-loop steps (a fixed, "
              "deterministic transport delay); 0 waits for them within the step"),
    ParamSpec("MIS_WP_TOUT", 60.0, "s", 1.0, 3600.0,
              "a waypoint not reached this long after the reference got to it is given up (SPEC-NOTES §5)"),
    ParamSpec("MIS_ACC_RAD", 0.5, "m", 0.01, 100.0,
              "acceptance radius of a waypoint whose param2 is 0 (SPEC-NOTES §5: 0.5 m; PX4 NAV_ACC_RAD)"),
    ParamSpec("MIS_ACC_MODE", 3.0, "-", 0.0, 3.0,
              "what must be within the acceptance radius of a waypoint (SPEC-NOTES §5): 0 Agent 1 at its "
              "slot WP + d_bar_1 in 3D (the literal reading), 1 the same in North and East only, 2 the "
              "formation's centre (r_1 + r_2) / 2 at WP in 3D (Agent 2's estimate of the previous "
              "formation period), 3 (default) the centre in North and East only: the reading closest to "
              "Table 3 (`slung study`)"),
    ParamSpec("MIS_TOUT_PAYLD", 0.0, "-", 0.0, 1.0,
              "payload-mass items after a waypoint that timed out: 0 skipped (default: the load is only "
              "taken or dropped where the formation got to), 1 applied as if it had been reached"),
    ParamSpec("MPC_XY_CRUISE", 0.0, "m/s", 0.0, 10.0,
              "reference speed of a mission's legs before any DO_CHANGE_SPEED and after one with param2 -2 "
              "(PX4 MPC_XY_CRUISE, whose default is 5 m/s; 0 here, the default: the reference steps to each "
              "waypoint, SPEC-NOTES §5, as tc1 and tc2 fly); read at every mission start and mode change"),
    ParamSpec("MIS_RETRY_TOUT", RETRY_TIMEOUT_S, "s", 0.01, 10.0,
              "mission upload: resend MISSION_REQUEST_INT after this much simulation time (PX4: 0.25 s)"),
    ParamSpec("MIS_RETRY_MAX", float(MAX_RETRIES), "-", 0.0, 1000.0,
              "mission upload: resends of one request before the upload is cancelled (20 x 0.25 s = PX4's 5 s)"),
)
INTEGER_PARAMS = frozenset({"SYS_FAILURE_EN", "FORM_SP_DELAY", "MIS_ACC_MODE", "MIS_TOUT_PAYLD", "MIS_RETRY_MAX", "MPC_USE_HTE",
                            "FORM_MASS_FF"}) | battery.INTEGER  # must be whole numbers
# what acts when set in flight, and who applies it (every other parameter is read once at start)
RUNTIME_PARAMS = frozenset({
    "SYS_FAILURE_EN",  # commands.CommandHandler reads it at every MAV_CMD_INJECT_FAILURE
    "MPC_USE_HTE",  # autopilot_node: VehicleAutopilot.use_hover_thrust_estimate
    "MIS_WP_TOUT", "MIS_ACC_RAD", "MIS_ACC_MODE", "MIS_TOUT_PAYLD", "MPC_XY_CRUISE",  # read at every mission start
    "MIS_RETRY_TOUT", "MIS_RETRY_MAX",  # autopilot_node: MissionProtocol.retry_timeout_s / max_retries
    "BAT1_V_CHARGED", "BAT1_V_EMPTY", "BAT1_ETA",  # autopilot_node: BatteryModel.set_param
}) | frozenset(control_params.PARAMS) - {"MC_RATE_HZ"} | frozenset(MISSION_LIMITS) | frozenset(LIVE_FORMATION) \
    | estimator_params.LIVE
# LIVE_FORMATION (nominal.py): checked by the autopilot, applied by both formation nodes from one
# formation step (autopilot/formation/live_params.py); estimator_params.LIVE: autopilot_node:
# Estimator.set_param, from the next sample; control: autopilot_node: VehicleAutopilot.set_control_params (control.vehicle.LIVE_CONTROL_PARAMS: every
# gain and limit of the attitude, rate and thrust chain; MC_RATE_HZ is the inner loop's structure, read at
# start); MISSION_LIMITS (params.py): read at every upload, mission start and mode change
PARAM_ERROR_TYPE_MISMATCH = 7  # MAV_PARAM_ERROR_TYPE_MISMATCH (common.xml; newer than this pymavlink)
LIST_VALUES_PER_TICK = 10  # PARAM_VALUEs of running lists per tick (all senders together)
MAX_LISTS = 4  # senders with a PARAM_REQUEST_LIST in flight at once
TABLES = (nominal.PARAMS, control_params.PARAMS, estimator_params.PARAMS, hover_thrust.PARAMS, battery.PARAMS, PARAMS,
          MISSION_LIMITS)


START_ONLY = {**START_ONLY_REASON, "MC_RATE_HZ": "inner-loop rate", "FORM_SP_DELAY": "lockstep structure",
              "EKF_INIT_ATT": "initial EKF uncertainty", "EKF_INIT_GYR_B": "initial EKF uncertainty",
              "EKF_INIT_ACC_B": "initial EKF uncertainty", "EKF_MAG_DECL": "site magnetic field",
              "EKF_MAG_INCL": "site magnetic field"}


def start_only_reason(name: str) -> str:
    """Why ``name`` is read at start only (the READ_ONLY refusal's STATUSTEXT names it)."""
    return START_ONLY.get(name, "read once")


class ParamRefused(ValueError):
    """A value in range that the parameter's owner cannot apply; the text (the STATUSTEXT) says why."""


class ParamServer:
    """Parameter store and protocol. ``tables``: ParamSpec dicts to serve (default :data:`TABLES`);
    ``values``: initial overrides {name: value} (each checked against its range); ``runtime``:
    the names a PARAM_SET may change (default :data:`RUNTIME_PARAMS`; None: all)."""

    def __init__(self, tables=TABLES, values: dict | None = None, runtime=RUNTIME_PARAMS):
        specs: dict[str, ParamSpec] = {}
        for t in tables:
            for name, spec in t.items():
                if name in specs:
                    raise ValueError(f"parameter {name} is declared in two tables")
                specs[name] = spec
        self.names = sorted(specs)  # PX4 serves parameters in alphabetical order
        self.specs = {n: specs[n] for n in self.names}
        self._index = {n: k for k, n in enumerate(self.names)}
        self.values = {n: float(s.default) for n, s in self.specs.items()}
        self.runtime = None if runtime is None else frozenset(runtime)
        self._callbacks: list = []
        self._checks: list = []
        self._log: list[str] = []
        self._lists: dict = {}  # sender -> index of the next PARAM_VALUE of its list
        for name, v in (values or {}).items():
            self.set(name, v)
        # the rates are the lockstep's structure (contract/timing.py): another value is refused at start,
        # with the reason, instead of being served and ignored
        if "MC_RATE_HZ" in self.values and "FORM_RATE_HZ" in self.values:
            timing.check_rates(self.values["MC_RATE_HZ"], self.values["FORM_RATE_HZ"])

    # --- owner interface ---
    def on_change(self, callback) -> None:
        """Register ``callback(name, value)``, called after every accepted PARAM_SET or :meth:`set`."""
        self._callbacks.append(callback)

    def add_check(self, check) -> None:
        """Register ``check(name, value)``, called before a value is stored: it raises
        :class:`ParamRefused` with the reason for a value its owner cannot apply."""
        self._checks.append(check)

    def store(self, name: str, value: float) -> float:
        """Keep ``value`` (range-checked) without the checks and callbacks: a value another owner
        already applied (the other vehicle's formation parameter, ``param_link``)."""
        v = self._checked(name, float(value))
        self.values[name] = v
        return v

    def get(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> float:
        """Set a parameter locally; raises KeyError / ValueError (naming the range) if not allowed."""
        if name not in self.specs:
            raise KeyError(f"parameter {name!r} does not exist")
        v = self._checked(name, float(value))
        for check in self._checks:
            check(name, v)
        self.values[name] = v
        for cb in self._callbacks:
            cb(name, v)
        return v

    def take_log(self) -> list[str]:
        out, self._log = self._log, []
        return out

    def _checked(self, name: str, v: float) -> float:
        spec = self.specs[name]
        lo, hi = np.float32(spec.minimum), np.float32(spec.maximum)
        if not (math.isfinite(v) and lo <= np.float32(v) <= hi):
            raise ValueError(f"parameter {name}: {v:g} {spec.unit} outside the allowed range "
                             f"[{spec.minimum:g}, {spec.maximum:g}] {spec.unit}")
        if name in INTEGER_PARAMS and v != round(v):
            raise ValueError(f"parameter {name}: {v:g} is not a whole number (allowed: integers in "
                             f"[{spec.minimum:g}, {spec.maximum:g}])")
        return min(max(v, spec.minimum), spec.maximum)

    # --- protocol ---
    @staticmethod
    def param_type(name: str) -> int:
        """MAV_PARAM_TYPE of ``name`` as PX4 declares such a parameter: INT32 or REAL32."""
        return mavlink.MAV_PARAM_TYPE_INT32 if name in INTEGER_PARAMS else mavlink.MAV_PARAM_TYPE_REAL32

    def param_value(self, name: str):
        """PARAM_VALUE for ``name`` (its type, bytewise-encoded value, index and count)."""
        ptype = self.param_type(name)
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), encode(self.values[name], ptype),
                                                   ptype, len(self.names), self._index[name])

    def _error(self, msg, name: str, error: int, why: str) -> list:
        self._log.append(f"PARAM_SET {name!r} from {(msg.get_srcSystem(), msg.get_srcComponent())} refused: {why}")
        return [mavlink.MAVLink_param_error_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    name.encode("ascii", "replace")[:16], -1, error),
                statustext(mavlink.MAV_SEVERITY_WARNING, why)]

    def handle(self, msg, t_usec: int, authenticated: bool = True, sender=None) -> list:
        """Process PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET; returns the replies.

        ``authenticated`` False: the frame was unsigned while signing is on (PARAM_SET refused).
        ``sender``: who the list's values go to (any hashable, handed back by :meth:`tick`;
        default the source (sysid, compid))."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            key = (msg.get_srcSystem(), msg.get_srcComponent()) if sender is None else sender
            if key not in self._lists and len(self._lists) >= MAX_LISTS:
                self._log.append(f"PARAM_REQUEST_LIST from {key} dropped: {MAX_LISTS} lists already in flight")
                return []
            self._lists[key] = 0  # a repeat restarts the sender's list: never two in flight
            return []
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index >= len(self.names):
                    self._log.append(f"PARAM_REQUEST_READ index {msg.param_index}: only {len(self.names)} parameters")
                    return []
                return [self.param_value(self.names[msg.param_index])]
            if msg.param_id not in self.specs:
                self._log.append(f"PARAM_REQUEST_READ {msg.param_id!r}: no such parameter")
                return []
            return [self.param_value(msg.param_id)]
        if kind == "PARAM_SET":
            name = msg.param_id
            if not authenticated:
                return self._error(msg, name, mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED,
                                   f"{name[:16]}: unsigned, signing required")
            if name not in self.specs:
                return self._error(msg, name, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST, f"Param {name[:16]} unknown")
            if self.runtime is not None and name not in self.runtime:
                return self._error(msg, name, mavlink.MAV_PARAM_ERROR_READ_ONLY,
                                   f"{name}: read at start only ({start_only_reason(name)}; --param)")
            if msg.param_type not in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32):
                return self._error(msg, name, PARAM_ERROR_TYPE_MISMATCH,
                                   f"{name}: type {msg.param_type}, use {'INT32' if name in INTEGER_PARAMS else 'REAL32'}")
            value = decode(msg.param_value, msg.param_type)
            if msg.param_type == mavlink.MAV_PARAM_TYPE_INT32 and name not in INTEGER_PARAMS:
                return self._error(msg, name, PARAM_ERROR_TYPE_MISMATCH, f"{name} is REAL32, not INT32")
            try:
                self.set(name, value)
            except ParamRefused as e:
                self._log.append(f"PARAM_SET {name} = {value:g} refused, value unchanged: {e}")
                return [self.param_value(name), statustext(mavlink.MAV_SEVERITY_WARNING, str(e))]
            except ValueError as e:
                self._log.append(f"PARAM_SET refused, value unchanged: {e}")
                spec = self.specs[name]
                return [self.param_value(name),
                        statustext(mavlink.MAV_SEVERITY_WARNING, f"{name} range {spec.minimum:g}..{spec.maximum:g}")]
            return [self.param_value(name)]
        return []

    def tick(self, t_usec: int = 0) -> list:
        """The next PARAM_VALUEs of the lists in flight: [(sender, PARAM_VALUE)], at most
        :data:`LIST_VALUES_PER_TICK`, the senders served in turn."""
        out = []
        while self._lists and len(out) < LIST_VALUES_PER_TICK:
            for key in list(self._lists):
                k = self._lists[key]
                out.append((key, self.param_value(self.names[k])))
                if k + 1 >= len(self.names):
                    del self._lists[key]
                else:
                    self._lists[key] = k + 1
                if len(out) >= LIST_VALUES_PER_TICK:
                    break
        return out

    @property
    def lists_in_flight(self) -> int:
        return len(self._lists)
