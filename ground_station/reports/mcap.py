"""A run as MCAP for Foxglove (``run.mcap``, foxglove-sdk): the formation in 3D and its time series.

Channels (``contract/foxglove_scene.py``, the live view's too; log time = the simulated time
since the start [ns]): ``/tf`` once; ``/scene`` every SCENE_EVERY-th row (20 Hz) with the true
positions and attitudes, the reference point and the slot targets;
- ``/formation`` (JSON, every row: 100 Hz; its JSON schema lists the fields): t [s], per agent
  true and estimated position [m NED], acceleration setpoint and L1 part [m/s^2 NED], the
  payload's position [m NED], the reference point [m NED], the swing angle true and estimated
  [rad]: the plots a reader wants next to the 3D view.

Written from the run's time series after the run (``slung run`` and ``slung sitl`` give the same
series), so the MCAP of a SITL run equals that of the in-process run of the same scenario.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from contract.foxglove_scene import SceneChannels, euler_to_quat

SCENE_EVERY = 5  # rows (100 Hz) per scene update: 20 Hz
FORMATION_FIELDS = ("t", "r1", "r2", "r1_est", "r2_est", "a_sp1", "a_sp2", "a_l1_1", "a_l1_2", "r_l", "r_ref",
                    "swing", "swing_est")


def write_mcap(path: Path, d: dict, slots: tuple) -> int:
    """``d``: the run's arrays (``TimeSeries.arrays()``), ``slots``: each agent's slot relative to
    the reference [m NED]. Writes ``path``; returns the number of messages."""
    import foxglove
    ctx = foxglove.Context()  # this file's own: nothing else logged in the process reaches it
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx)
    n = 0
    try:
        ch = SceneChannels(ctx, {f: 1 if d[f].ndim == 1 else d[f].shape[1] for f in FORMATION_FIELDS})
        ch.log_frames(0)
        n += 1
        t = d["t"]
        for k in range(len(t)):
            ns = int(round(t[k] * 1e9))
            ch.log_formation(ns, {f: (d[f][k] if d[f].ndim == 1 else d[f][k].tolist()) for f in FORMATION_FIELDS})
            n += 1
            if k % SCENE_EVERY == 0:
                ch.log_scene(ns, d["r1"][k], euler_to_quat(*d["att1"][k]), d["r2"][k], euler_to_quat(*d["att2"][k]),
                             d["r_l"][k], d["r_ref"][k], [np.asarray(s, float) for s in slots])
                n += 1
    finally:
        writer.close()
    return n
