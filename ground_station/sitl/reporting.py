"""What ``slung sitl`` reports of a run: its indicators and its events, in ``slung run``'s terms.

The indicators are computed as ``slung run`` computes them (``ground_station.reports.indicators``),
from the series the recording gives (``recording.series_from_logs``) over the rows the mission's
Reference covers, with the SITL's own figures beside them (start-up time, the simulator's wall
time and real-time factor).
"""
from __future__ import annotations

import numpy as np

from ground_station.reports.indicators import compute_indicators, fallback_event_lines, fallback_indicators
from ground_station.reports.timeseries import SLICES, TimeSeries


def fault_event(f) -> tuple[float, str]:
    """The event line of a scheduled motor fault (a ``scenario.Fault``) at its activation time [s]."""
    return f.t_s, f"fault: vehicle {f.vehicle} motor {f.motor} loses {f.speed_loss:.0%} speed"


def mission_end_s(rec) -> float:
    """Stamp [s] of the first Reference flagged finished (``rec``: the run's
    ``recording.FormationRecord``): the mission ended there, as in ``slung run`` (the launcher
    saw it some steps later)."""
    ref = rec.reference
    return float(ref.t[(ref.flags & 1) == 1].min()) * 1e-6


def cut_at(ts: TimeSeries, t_end_s: float) -> None:
    """Drop the rows of ``ts`` after ``t_end_s`` [s] (the series ends where the mission ended)."""
    ts.n = int(np.searchsorted(ts.data[:ts.n, SLICES["t"].start], t_end_s + 1e-9))


def sitl_indicators(s, controller: str, seed: int, ts: TimeSeries, mission_end: float | None, serve: bool,
                    startup_s: float, sim_summary: dict) -> dict:
    """``slung run``'s indicators of scenario ``s`` flown in the SITL, from its series ``ts``.

    mission_end: the mission's end [s] when it ended the run (``stop: mission_complete``), else
    None; serve: the run was served (its time t_m is that of the last recorded Reference);
    startup_s: wall seconds until all five processes were up; sim_summary: the simulator's
    ``simulator_summary.json`` (its wall time and real-time factor)."""
    d = ts.arrays()
    ok = np.isfinite(d["r_ref"][:, 0])  # the rows with the mission's Reference
    if serve:
        t_m = float(d["t"][ok][-1]) if ok.any() else 0.0
    elif s.stop == "fixed":
        t_m = s.duration_s
    else:
        t_m = mission_end if mission_end is not None else float(d["t"][-1])
    keep = np.nonzero(ok)[0]
    slot1, slot2 = s.slots_ned_m
    ind = compute_indicators(d["t"][keep], d["r1"][keep], d["r2"][keep], d["v1"][keep], d["v2"][keep],
                             d["r_ref"][keep], d["v_ref"][keep], slot1, slot2, d["shaft_power_1"][keep],
                             d["ideal_power_1"][keep], t_m)
    ind.update({"scenario": s.name, "controller": controller, "seed": seed, "nav": "ekf", "swing": "estimator",
                "mode": "sitl", "startup_s": startup_s, "sim_wall_s": sim_summary.get("wall_s"),
                "sim_real_time_factor": sim_summary.get("real_time_factor")})
    return ind


def sitl_fallbacks(rec, l1: bool, lost: dict, t_end_s: float | None = None) -> tuple[dict, list]:
    """(indicators, events) of the fallback chain from the Setpoints the formation nodes logged
    (``rec``: the run's ``recording.FormationRecord``; their modes, ``fallback.py``), as
    ``slung run`` reports them (``reports.indicators.fallback_indicators``), and the formation
    nodes that were lost (``lost``: name -> why; their vehicles held position and their logs
    may be missing: listed under "incomplete"). t_end_s: the series' end (the mission's),
    later stamps are left out."""
    t_s, modes = rec.setpoint_modes(t_end_s)
    ind = fallback_indicators(t_s, modes, l1)
    events = fallback_event_lines(t_s, modes, l1)
    if lost:
        ind["fallbacks"]["processes_lost"] = dict(lost)
        ind["degraded"] = True
        ind["incomplete"] = sorted(f"logs/{n}.msgs (estimates and setpoints of {n}, in the time series as "
                                   "empty columns)" for n in lost)
    return ind, events


ROTATED_OUTPUTS = ("sim/truth.csv", "logs/autopilot1.ulg", "logs/autopilot2.ulg", "logs/formation1.msgs",
                   "logs/formation2.msgs")  # the streamed outputs a served session's size limit rotates


def rotation_report(out, ts: TimeSeries, limit_bytes: int | None) -> tuple[dict, list]:
    """(indicators, events) of a served session's size limit (``contract/output_budget.py``):
    "output_limit_bytes", "outputs_rotated" (per output: segments kept and deleted, records and
    simulated span deleted, from its rotation sidecar) and "window_s" (the simulated time the
    indicators cover: the series' rows with the mission's Reference, [first, last] s), and an
    event line per output that lost its oldest segments. Without a limit: the limit None and
    the window the whole series."""
    from contract.output_budget import read_rotation
    d = ts.arrays()
    ok = np.isfinite(d["r_ref"][:, 0])
    window = [float(d["t"][ok][0]), float(d["t"][ok][-1])] if ok.any() else None
    ind = {"output_limit_bytes": limit_bytes, "window_s": window, "outputs_rotated": {}}
    events = []
    for name in ROTATED_OUTPUTS:
        rot = read_rotation(out / name)
        if rot is None:
            continue
        gone = rot["deleted"]
        ind["outputs_rotated"][name] = {"segments_kept": len(rot["kept"]), "segments_deleted": gone["segments"],
                                        "records_deleted": gone["records"], "bytes_deleted": gone["bytes"],
                                        "deleted_t_s": [gone["first_t_s"], gone["last_t_s"]]}
        if gone["segments"]:
            events.append((float(gone["last_t_s"] or 0.0),
                           f"output limit: {name}: {gone['segments']} oldest segments deleted ({gone['records']} "
                           f"records, {gone['bytes'] / 1e6:.1f} MB, t = {gone['first_t_s']:.2f}-"
                           f"{gone['last_t_s']:.2f} s); kept {len(rot['kept'])} segments"))
    if window is not None and ind["outputs_rotated"]:
        events.append((window[0], f"indicators computed over t = {window[0]:.2f}-{window[1]:.2f} s (the truth the size "
                                  "limit kept, its rows with the mission's Reference)"))
    return ind, events
