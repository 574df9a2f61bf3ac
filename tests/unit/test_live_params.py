"""Control parameters changed in flight reach the loop (issue 13): the same rate error gives a
torque that scales with the new MC_ROLLRATE_P, and the thrust cap follows MPC_THR_MAX."""
from __future__ import annotations

import math

import numpy as np

from autopilot.control import control_params as cp
from autopilot.control.vehicle import LIVE_CONTROL_PARAMS, VehicleAutopilot
from autopilot.estimation.battery import BatteryModel
from autopilot.protocols.param_server import RUNTIME_PARAMS

ORIGIN = (math.radians(45.5026), math.radians(9.156), 122.0)
A_HOVER = np.array([0.0, 0.0, 0.0])


def test_control_gains_are_rewritten_in_the_control_block():
    ap = VehicleAutopilot(0, ORIGIN, A_HOVER)
    p0 = ap.inner.rate_cfg[cp.RC_P].copy()
    assert p0 == cp.PARAMS["MC_ROLLRATE_P"].default
    ap.set_control_params({"MC_ROLLRATE_P": 2.0 * p0, "MPC_THR_MAX": 0.5})
    assert ap.inner.rate_cfg[cp.RC_P] == 2.0 * p0  # the view into the block the numba core reads
    assert np.shares_memory(ap.inner.rate_cfg, ap._ctl)
    t_full = cp.max_collective_thrust()
    assert math.isclose(ap.inner.acc_cfg[cp.AC_TMAX], 0.5 * t_full, rel_tol=1e-12)
    # every served control parameter but the loop rate acts in flight (param_server.RUNTIME_PARAMS)
    assert LIVE_CONTROL_PARAMS == set(cp.PARAMS) - {"MC_RATE_HZ"} and LIVE_CONTROL_PARAMS <= RUNTIME_PARAMS


def test_battery_model_energy_balance():
    """1 h at 9 kW shaft power with eta 0.9: 10 kWh drawn (energy balance), charge by V = n (V_e +
    (V_f - V_e) soc) (the inverse of PX4's voltage-based estimate)."""
    b = BatteryModel({"BAT1_ETA": 0.9, "BAT1_CAPACITY": 1_000_000.0})
    for _ in range(3600):
        b.step(9000.0, 1.0)
    assert math.isclose(b.consumed_wh, 10_000.0, rel_tol=1e-12)
    s = b.state()
    cells = 24
    assert math.isclose(s["voltage_v"], cells * (3.6 + 0.45 * s["remaining"]), rel_tol=1e-12)
    # charge: the integral of P / V(t); V falls, so it exceeds 10 kWh / the full voltage
    assert b.consumed_mah > 10_000.0 / (cells * 4.05) * 1000.0
