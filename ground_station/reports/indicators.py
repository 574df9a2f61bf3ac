"""Performance indicators of Section 4.2 (Eqs. (46)-(48)) with SPEC-NOTES §6, from a run's log.

All from the TRUE states (the paper's simulation scores the plant, not the estimates):
    delta_i = r_bar_i - r_i = (r_r + d_bar_i) - r_i,  eps_i = v_r - v_i       (Section 3.2)
    e_p = ||[delta_1; delta_2]||,  e_v = ||[eps_1; eps_2]||                   (Section 4.2)
    e_p_av = int_0^t_m e_p dt / t_m  (Eq. (46)),  e_v_av likewise (Eq. (47))
    E_prop = int_0^t_m sum_j Q_j Omega_j dt of Agent 1, in Wh                 (Eq. (48))
Besides the paper's two-agent norm, the per-agent RMS e_p / sqrt(2) (SPEC-NOTES §6) and the
ratio of Agent 1's shaft power to the momentum-theory ideal power of the same thrust.
"""
from __future__ import annotations

import math

import numpy as np

from autopilot.formation.fallback import count_transitions, mode_events


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    if len(t) < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def compute_indicators(t: np.ndarray, r1: np.ndarray, r2: np.ndarray, v1: np.ndarray, v2: np.ndarray,
                       r_ref: np.ndarray, v_ref: np.ndarray, slot1: np.ndarray, slot2: np.ndarray,
                       shaft_power_1: np.ndarray, ideal_power_1: np.ndarray, t_m: float) -> dict:
    """Indicators over [0, t_m].

    t: (n,) s; r1, r2, v1, v2: (n, 3) true positions [m] and velocities [m/s], NED;
    r_ref, v_ref: (n, 3) reference point and velocity; slot1, slot2: (3,) d_bar_i [m];
    shaft_power_1: (n,) W, sum over Agent 1's rotors of Q Omega; ideal_power_1: (n,) W,
    momentum-theory ideal power of Agent 1's rotor thrusts; t_m [s].
    """
    sel = t <= t_m + 1e-9
    t = t[sel]
    delta1 = r_ref[sel] + slot1 - r1[sel]
    delta2 = r_ref[sel] + slot2 - r2[sel]
    eps1 = v_ref[sel] - v1[sel]
    eps2 = v_ref[sel] - v2[sel]
    e_p = np.sqrt(np.sum(delta1 ** 2, axis=1) + np.sum(delta2 ** 2, axis=1))
    e_v = np.sqrt(np.sum(eps1 ** 2, axis=1) + np.sum(eps2 ** 2, axis=1))
    duration = max(t_m, 1e-9)
    energy_j = _trapezoid(shaft_power_1[sel], t)
    ideal_j = _trapezoid(ideal_power_1[sel], t)
    return {
        "t_m": float(t_m),
        "e_p_av": _trapezoid(e_p, t) / duration,
        "e_v_av": _trapezoid(e_v, t) / duration,
        "e_p_max": float(np.max(e_p)) if len(e_p) else 0.0,
        "e_v_max": float(np.max(e_v)) if len(e_v) else 0.0,
        "E_prop": energy_j / 3600.0,
        "e_p_av_per_agent_rms": _trapezoid(e_p, t) / duration / math.sqrt(2.0),
        "e_p_max_per_agent_rms": (float(np.max(e_p)) if len(e_p) else 0.0) / math.sqrt(2.0),
        "power_ratio_to_ideal": energy_j / ideal_j if ideal_j > 0 else float("nan"),
        "mean_shaft_power_W": energy_j / duration,
    }


# The paper's Tables 1 and 3, for the comparison printout.
PAPER_TABLES = {
    "tc1": {"baseline": {"e_p_av": 2.20, "e_v_av": 0.29, "e_p_max": 3.34, "e_v_max": 1.56, "E_prop": 564.90},
            "l1": {"e_p_av": 0.87, "e_v_av": 0.26, "e_p_max": 1.58, "e_v_max": 1.52, "E_prop": 557.97}},
    "tc2": {"baseline": {"t_m": 143.89, "e_p_av": 7.88, "e_p_max": 31.11, "E_prop": 1245.10},
            "l1": {"t_m": 126.96, "e_p_av": 5.42, "e_p_max": 28.80, "E_prop": 1116.60}},
}


def fallback_indicators(stamps_s, modes, l1: bool) -> dict:
    """indicators.json's fallback counts from both vehicles' formation Setpoint modes by step
    (``fallback.count_transitions``): "fallbacks" {"vehicle1": {...}, "vehicle2": {...}},
    "fallback_events" (how many level changes) and "degraded" (a vehicle left the nominal level).
    The SITL's launcher computes the same from the setpoints the nodes logged
    (``sitl/reporting.py``)."""
    per = {f"vehicle{i + 1}": count_transitions(m, l1) for i, m in enumerate(modes)}
    changes = sum(sum(v["entered"].values()) + v["recoveries"] for v in per.values())
    degraded = any(any(v["steps"].values()) for v in per.values())
    return {"fallbacks": per, "fallback_events": changes, "degraded": degraded}


def fallback_event_lines(stamps_s, modes, l1: bool) -> list:
    """(t [s], line) for every change of a vehicle's formation level (``fallback.mode_events``)."""
    out = []
    for i, m in enumerate(modes):
        out += mode_events(stamps_s, m, i + 1, l1)
    return sorted(out, key=lambda e: e[0])
