"""The vehicle's battery as the autopilot estimates it (pure; explicit dt), for BATTERY_STATUS.

The autopilot has no current sensor in this SITL, so it takes the power it commands: the
rotor shaft power of its own rotor model, P = sum_i k_Q Omega_i^3 (``nominal.ROT_KQ`` and the
rotor speed commands; the paper's E_prop integrand, SPEC-NOTES §6), divided by BAT1_ETA for the
motors' and controllers' losses. The pack is BAT1_N_CELLS LiPo cells in series with
BAT1_CAPACITY; its open-circuit voltage falls linearly from BAT1_V_CHARGED to BAT1_V_EMPTY
per cell with the charge used, which is the inverse of PX4's voltage-based state of charge
(``battery.cpp``, BAT1_V_CHARGED / BAT1_V_EMPTY, PX4's defaults 4.05 V / 3.6 V). No internal
resistance, no temperature. The capacity is a parameter: the paper gives none. The defaults
are a heavy-lift pack of this class: 24S (~90 V, so that the ~14 kW of shaft power of a 70 kg
octarotor carrying half of the 100 kg load, ~190 A, fits BATTERY_STATUS's current field of at
most 327.67 A) and 44 Ah (~3.9 kWh, ~14 min of that hover).
"""
from __future__ import annotations

from autopilot.params import ParamSpec, defaults, table

PARAMS = table(
    ParamSpec("BAT1_CAPACITY", 44_000.0, "mAh", 1_000.0, 1_000_000.0,
              "battery capacity (PX4 BAT1_CAPACITY); applied at the next start"),
    ParamSpec("BAT1_N_CELLS", 24.0, "-", 1.0, 32.0, "cells in series (PX4 BAT1_N_CELLS); applied at the next start"),
    ParamSpec("BAT1_V_CHARGED", 4.05, "V", 3.0, 4.5, "cell voltage when full (PX4 BAT1_V_CHARGED default)"),
    ParamSpec("BAT1_V_EMPTY", 3.6, "V", 2.5, 4.0, "cell voltage when empty (PX4 BAT1_V_EMPTY default)"),
    ParamSpec("BAT1_ETA", 0.85, "-", 0.1, 1.0,
              "electrical to shaft power efficiency of motors and controllers (not in the paper: assumed)"),
)
INTEGER = frozenset({"BAT1_N_CELLS"})


class BatteryModel:
    """Charge used so far, fed with the shaft power each step (``step(power_w, dt_s)``)."""

    def __init__(self, values: dict | None = None):
        v = defaults(PARAMS) | {k: float(x) for k, x in (values or {}).items() if k in PARAMS}
        self.capacity_mah = v["BAT1_CAPACITY"]
        self.cells = int(v["BAT1_N_CELLS"])
        self.v_full, self.v_empty = v["BAT1_V_CHARGED"], v["BAT1_V_EMPTY"]
        self.eta = v["BAT1_ETA"]
        self.consumed_mah = 0.0
        self.consumed_wh = 0.0
        self.current_a = 0.0
        self.power_w = 0.0

    def set_param(self, name: str, value: float) -> None:
        """Live: the cell voltages and the efficiency (the next step uses them)."""
        if name == "BAT1_V_CHARGED":
            self.v_full = float(value)
        elif name == "BAT1_V_EMPTY":
            self.v_empty = float(value)
        elif name == "BAT1_ETA":
            self.eta = float(value)

    @property
    def remaining(self) -> float:
        """State of charge 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def voltage_v(self) -> float:
        return self.cells * (self.v_empty + (self.v_full - self.v_empty) * self.remaining)

    def step(self, shaft_power_w: float, dt_s: float) -> None:
        """Draw the electrical power for ``shaft_power_w`` [W] for ``dt_s`` [s]."""
        if dt_s <= 0.0:
            return
        self.power_w = max(0.0, float(shaft_power_w)) / self.eta
        self.current_a = self.power_w / self.voltage_v
        self.consumed_mah += self.current_a * dt_s / 3.6  # A s -> mAh
        self.consumed_wh += self.power_w * dt_s / 3600.0

    def state(self) -> dict:
        """What BATTERY_STATUS / SYS_STATUS carry (SI; ``time_remaining_s`` at the present current)."""
        left_mah = self.capacity_mah - self.consumed_mah
        t_left = 3.6 * left_mah / self.current_a if self.current_a > 0 else 0.0
        return {"voltage_v": self.voltage_v, "current_a": self.current_a, "consumed_mah": self.consumed_mah,
                "consumed_wh": self.consumed_wh, "remaining": self.remaining, "time_remaining_s": t_left}
