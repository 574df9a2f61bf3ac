"""A run as MCAP for Foxglove (``run.mcap``, foxglove-sdk): the formation in 3D and its time series.

Channels (log time = the simulated time since the start [ns]):
- ``/tf`` (foxglove.FrameTransforms, once): frame ``ned`` (the mission's local NED, SI) under
  ``world`` (ENU, z up, Foxglove's 3D convention): a half turn about (1, 1, 0)/sqrt(2);
- ``/scene`` (foxglove.SceneUpdate, every SCENE_EVERY-th row: 20 Hz) in ``ned``: agent 1 and 2
  as boxes at their true position and attitude, the payload as a sphere, the two cables as
  lines from each vehicle to the payload, the reference point and each agent's slot target
  (reference + slot) as small spheres;
- ``/formation`` (JSON, every row: 100 Hz; its JSON schema lists the fields): t [s], per agent
  true and estimated position [m NED], acceleration setpoint and L1 part [m/s^2 NED], the
  payload's position [m NED], the reference point [m NED], the swing angle true and estimated
  [rad]: the plots a reader wants next to the 3D view.

Written from the run's time series after the run (``slung run`` and ``slung sitl`` give the same
series), so the MCAP of a SITL run equals that of the in-process run of the same scenario.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

SCENE_EVERY = 5  # rows (100 Hz) per scene update: 20 Hz
VEHICLE_SIZE_M = (1.8, 1.8, 0.5)  # m, the box drawn for an octarotor (N, E, D extent)
PAYLOAD_SIZE_M = 0.8  # m, the sphere drawn for the payload
COLORS = {"agent1": (0.12, 0.47, 0.71), "agent2": (1.0, 0.5, 0.05), "payload": (0.17, 0.63, 0.17),
          "reference": (0.5, 0.5, 0.5), "cable": (0.2, 0.2, 0.2)}
FORMATION_FIELDS = ("t", "r1", "r2", "r1_est", "r2_est", "a_sp1", "a_sp2", "a_l1_1", "a_l1_2", "r_l", "r_ref",
                    "swing", "swing_est")


def _euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple:
    """ZYX Euler [rad] -> quaternion (w, x, y, z), body FRD -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def _finite(v) -> list:
    """JSON has no NaN: a missing value is null."""
    return [float(x) if math.isfinite(x) else None for x in np.atleast_1d(v)]


def write_mcap(path: Path, d: dict, slots: tuple) -> int:
    """``d``: the run's arrays (``TimeSeries.arrays()``), ``slots``: each agent's slot relative to
    the reference [m NED]. Writes ``path``; returns the number of messages."""
    import foxglove
    from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
    from foxglove.messages import (Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive,
                                   LinePrimitiveLineType, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
                                   SpherePrimitive, Timestamp, Vector3)
    ctx = foxglove.Context()  # this file's own: nothing else logged in the process reaches it
    path = Path(path)
    writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx)
    n = 0
    try:
        tf = FrameTransformsChannel("/tf", context=ctx)
        scene = SceneUpdateChannel("/scene", context=ctx)
        schema = {"type": "object", "properties": {
            f: ({"type": "number"} if d[f].ndim == 1 else {"type": "array", "items": {"type": "number"}})
            for f in FORMATION_FIELDS}}
        formation = foxglove.Channel("/formation", message_encoding="json", context=ctx,
                                     schema=foxglove.Schema(name="slung.Formation", encoding="jsonschema",
                                                            data=json.dumps(schema).encode()))
        h = math.sqrt(0.5)
        tf.log(FrameTransforms(transforms=[FrameTransform(
            timestamp=Timestamp(sec=0, nsec=0), parent_frame_id="world", child_frame_id="ned",
            translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=Quaternion(x=h, y=h, z=0.0, w=0.0))]), log_time=0)
        n += 1

        def color(name, a=1.0):
            r, g, b = COLORS[name]
            return Color(r=r, g=g, b=b, a=a)

        def pose(p, q=(1.0, 0.0, 0.0, 0.0)):
            return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                        orientation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3]))

        t = d["t"]
        for k in range(len(t)):
            ns = int(round(t[k] * 1e9))
            formation.log({f: (_finite(d[f][k])[0] if d[f].ndim == 1 else _finite(d[f][k])) for f in FORMATION_FIELDS},
                          log_time=ns)
            n += 1
            if k % SCENE_EVERY:
                continue
            stamp = Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
            rl = d["r_l"][k]
            ents = []
            for i in (1, 2):
                r = d[f"r{i}"][k]
                ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id=f"agent{i}", cubes=[CubePrimitive(
                    pose=pose(r, _euler_to_quat(*d[f"att{i}"][k])), size=Vector3(
                        x=VEHICLE_SIZE_M[0], y=VEHICLE_SIZE_M[1], z=VEHICLE_SIZE_M[2]), color=color(f"agent{i}"))]))
                ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id=f"cable{i}", lines=[LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip, pose=pose((0, 0, 0)), thickness=0.05,
                    points=[Point3(x=float(r[0]), y=float(r[1]), z=float(r[2])),
                            Point3(x=float(rl[0]), y=float(rl[1]), z=float(rl[2]))], color=color("cable"))]))
            ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id="payload", spheres=[SpherePrimitive(
                pose=pose(rl), size=Vector3(x=PAYLOAD_SIZE_M, y=PAYLOAD_SIZE_M, z=PAYLOAD_SIZE_M),
                color=color("payload"))]))
            ref = d["r_ref"][k]
            if np.isfinite(ref).all():
                marks = [SpherePrimitive(pose=pose(ref), size=Vector3(x=0.4, y=0.4, z=0.4), color=color("reference"))]
                marks += [SpherePrimitive(pose=pose(ref + np.asarray(s)), size=Vector3(x=0.3, y=0.3, z=0.3),
                                          color=color(f"agent{i}", 0.5)) for i, s in ((1, slots[0]), (2, slots[1]))]
                ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id="reference", spheres=marks))
            scene.log(SceneUpdate(entities=ents), log_time=ns)
            n += 1
    finally:
        writer.close()
    return n
