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
