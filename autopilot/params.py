"""Parameter declarations of the flight software, PX4 style.

Each parameter is declared once, in the topic module that owns it (``nominal.py``,
``control_params.py``, ...), with a PX4-style name (at most 16 characters, the MAVLink
PARAM_* id limit), default, unit, allowed range and one sentence of meaning. The
parameter protocol (PARAM_REQUEST_LIST, PARAM_SET) serves the union of all topic tables.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    """One tunable or nominal value of the flight software."""

    name: str  # PX4-style id, <= 16 characters, e.g. "FORM_KDELTA_XY"
    default: float
    unit: str  # SI unit, "-" when dimensionless
    minimum: float
    maximum: float
    description: str

    def __post_init__(self):
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than 16 characters (MAVLink param_id)")
        if not self.minimum <= self.default <= self.maximum:
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.minimum}, {self.maximum}]")

    def check(self, value: float) -> float:
        """Return ``value`` if allowed, else raise ValueError naming the parameter and its range."""
        v = float(value)
        if not (self.minimum <= v <= self.maximum):
            raise ValueError(f"parameter {self.name}: {v} {self.unit} outside the allowed range "
                             f"[{self.minimum}, {self.maximum}] {self.unit}")
        return v


def table(*specs: ParamSpec) -> dict[str, ParamSpec]:
    """A topic's parameter table keyed by name; duplicate names are an error."""
    out: dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in out:
            raise ValueError(f"parameter {s.name} declared twice")
        out[s.name] = s
    return out


def defaults(specs: dict[str, ParamSpec]) -> dict[str, float]:
    """Name -> default value for a table."""
    return {k: s.default for k, s in specs.items()}


def parse_assignments(pairs, where: str = "--param") -> dict[str, float]:
    """``["NAME=VALUE", ...]`` -> {NAME: float}; ValueError naming the entry if one is malformed."""
    out: dict[str, float] = {}
    for p in pairs or []:
        name, _, value = str(p).partition("=")
        name = name.strip()
        try:
            v = float(value)
        except ValueError:
            v = None
        if not name or v is None:
            raise ValueError(f"{where} {p!r}: expected NAME=VALUE with a number (e.g. MPC_USE_HTE=0)")
        out[name] = v
    return out


# ---- mission and command capability limits (issues 12 and 13; read at every mission upload,
# mission start and mode change: they act when set in flight). PX4's names where PX4 has the
# parameter (its geofence GF_*, its takeoff and return MIS_TAKEOFF_ALT / RTL_*); the ranges keep
# the slung payload (CABLE_LEN 15 m below the vehicles) above the ground this plant does not model.
MISSION_LIMITS = table(
    ParamSpec("GF_MAX_HOR_DIST", 1000.0, "m", 10.0, 100000.0,
              "geofence: largest horizontal distance from home of any mission position or mode target; "
              "items beyond are refused at upload (PX4 GF_MAX_HOR_DIST; PX4's 0 = off is not offered)"),
    ParamSpec("GF_MAX_VER_DIST", 300.0, "m", 20.0, 10000.0,
              "geofence: largest height above home of any mission position or mode target (PX4 GF_MAX_VER_DIST)"),
    ParamSpec("MIS_TAKEOFF_ALT", 20.0, "m", 17.0, 1000.0,
              "height above home of the AUTO.TAKEOFF mode's climb (PX4 MIS_TAKEOFF_ALT; the formation is "
              "already airborne, so takeoff is a vertical move of the reference)"),
    ParamSpec("RTL_RETURN_ALT", 60.0, "m", 17.0, 1000.0,
              "RTL: climb to at least this height above home before flying home (PX4 RTL_RETURN_ALT, default 60 m)"),
    ParamSpec("RTL_DESCEND_ALT", 20.0, "m", 17.0, 1000.0,
              "RTL and LAND: descend to this height above home and hover there for good (PX4 RTL_DESCEND_ALT with "
              "RTL_LAND_DELAY = -1: no touchdown, there is no ground model); >= CABLE_LEN + 2 m keeps the load clear"),
    ParamSpec("MIS_THR_MAX", 0.7, "-", 0.1, 1.0,
              "largest fraction of a vehicle's full thrust (8 k_T Omega_max^2) the formation's hover with a "
              "mission's payload mass may take; the rest is the control margin; heavier USER_1 items are refused"),
)
