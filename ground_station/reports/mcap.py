"""A run as MCAP for Foxglove (``run.mcap``, foxglove-sdk): the formation in 3D and its time series.

Channels (``contract/foxglove_scene.py``, the live view's too; log time = the simulated time
since the start [ns]): ``/tf`` once; ``/scene`` every SCENE_EVERY-th row (20 Hz) with the true
positions and attitudes, the reference point and the slot targets;
- ``/formation`` (JSON, every row: 100 Hz; its JSON schema lists the fields): t [s], per agent
  true and estimated position [m NED], acceleration setpoint and L1 part [m/s^2 NED], the
  payload's position [m NED], the reference point [m NED], the swing angle true and estimated
  [rad], and the simulator live view's: the payload's velocity [m/s NED], the true swing rate
  [rad/s], the payload mass [kg], the cable tensions [N]: the plots a reader wants next to the
  3D view.

Written from the run's time series after the run (``slung run`` and ``slung sitl`` give the same
series), so the MCAP of a SITL run equals that of the in-process run of the same scenario; the
in-process run's live view (``ground_station/inprocess/live.py``) publishes the same messages
row by row as the run goes (``log_step``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from contract.foxglove_scene import SceneChannels, euler_to_quat

SCENE_EVERY = 5  # rows (100 Hz) per scene update: 20 Hz
FORMATION_FIELDS = ("t", "r1", "r2", "r1_est", "r2_est", "a_sp1", "a_sp2", "a_l1_1", "a_l1_2", "r_l", "r_ref",
                    "swing", "swing_est",
                    # and the rest of what the simulator's live view plots (simulator/process/live_view.py
                    # FIELDS), so that slung run --live shows every plot slung sitl --live shows
                    "v_l", "swing_rate", "payload_mass", "cable_tension_1", "cable_tension_2")


SCENE_FIELDS = ("r1", "att1", "r2", "att2", "r_l", "r_ref")  # what /scene draws (att: ZYX Euler [rad])


def formation_channels(ctx) -> SceneChannels:
    """The run's channels on a foxglove Context (an MCAP file's or a live server's), /formation
    with FORMATION_FIELDS (their sizes from the time series' layout)."""
    from ground_station.reports.timeseries import SLICES
    return SceneChannels(ctx, {f: SLICES[f].stop - SLICES[f].start for f in FORMATION_FIELDS})


def log_step(ch: SceneChannels, k: int, values: dict, slots: tuple) -> int:
    """Row ``k`` of the run (``values``: field -> number or (3,) array, FORMATION_FIELDS and
    SCENE_FIELDS): /formation every row, /scene every SCENE_EVERY-th. Returns the messages logged."""
    ns = int(round(float(values["t"]) * 1e9))
    ch.log_formation(ns, {f: (values[f].tolist() if isinstance(values[f], np.ndarray) else values[f])
                          for f in FORMATION_FIELDS})
    if k % SCENE_EVERY:
        return 1
    ch.log_scene(ns, values["r1"], euler_to_quat(*values["att1"]), values["r2"], euler_to_quat(*values["att2"]),
                 values["r_l"], values["r_ref"], [np.asarray(s, float) for s in slots])
    return 2


def row_values(row: np.ndarray) -> dict:
    """One row of ``TimeSeries.data`` -> the fields log_step reads (1-column groups as numbers)."""
    from ground_station.reports.timeseries import SLICES
    out = {}
    for f in FORMATION_FIELDS + SCENE_FIELDS:
        sl = SLICES[f]
        out[f] = float(row[sl.start]) if sl.stop - sl.start == 1 else row[sl]
    return out


def write_mcap(path: Path, d: dict, slots: tuple) -> int:
    """``d``: the run's arrays (``TimeSeries.arrays()``), ``slots``: each agent's slot relative to
    the reference [m NED]. Writes ``path``; returns the number of messages."""
    import foxglove
    ctx = foxglove.Context()  # this file's own: nothing else logged in the process reaches it
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx)
    n = 0
    try:
        ch = formation_channels(ctx)
        ch.log_frames(0)
        n += 1
        for k in range(len(d["t"])):
            n += log_step(ch, k, {f: d[f][k] for f in FORMATION_FIELDS + SCENE_FIELDS}, slots)
    finally:
        writer.close()
    return n
