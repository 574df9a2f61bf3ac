"""The formation as Foxglove sees it: channel names and the 3D scene of one instant, shared by the
simulator's live view (``simulator/process/live_view.py``, WebSocket) and the run's MCAP
(``ground_station/reports/mcap.py``), so that both show the same thing.

- ``/tf`` (foxglove.FrameTransforms): frame ``ned`` (the mission's local NED, SI) under
  ``world`` (ENU, z up, Foxglove's 3D convention): a half turn about (1, 1, 0)/sqrt(2);
- ``/scene`` (foxglove.SceneUpdate) in ``ned``: agent 1 and 2 as boxes at their position and
  attitude, the payload as a sphere, the two cables as lines from each vehicle to the payload,
  and (when known) the reference point and each agent's slot target as small spheres;
- ``/formation`` (JSON, FORMATION_SCHEMA's fields): the numbers to plot beside the scene.

foxglove-sdk is imported when a scene is first made (only runs that ask for a view load it).
"""
from __future__ import annotations

import json
import math

SCENE_TOPIC, TF_TOPIC, FORMATION_TOPIC = "/scene", "/tf", "/formation"
VEHICLE_SIZE_M = (1.8, 1.8, 0.5)  # m, the box drawn for an octarotor (N, E, D extent)
PAYLOAD_SIZE_M = 0.8  # m, the sphere drawn for the payload
COLORS = {"agent1": (0.12, 0.47, 0.71), "agent2": (1.0, 0.5, 0.05), "payload": (0.17, 0.63, 0.17),
          "reference": (0.5, 0.5, 0.5), "cable": (0.2, 0.2, 0.2)}


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple:
    """ZYX Euler [rad] -> quaternion (w, x, y, z), body FRD -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def json_schema(fields: dict) -> bytes:
    """JSON schema of a flat message: {name: 1 (a number) or n (an array of n numbers)}."""
    props = {k: ({"type": "number"} if n == 1 else {"type": "array", "items": {"type": "number"}})
             for k, n in fields.items()}
    return json.dumps({"type": "object", "properties": props}).encode()


class SceneChannels:
    """The three channels on a foxglove Context (an MCAP file's or a live server's)."""

    def __init__(self, ctx, formation_fields: dict):
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        self.tf = FrameTransformsChannel(TF_TOPIC, context=ctx)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=ctx)
        self.formation = foxglove.Channel(FORMATION_TOPIC, message_encoding="json", context=ctx,
                                          schema=foxglove.Schema(name="slung.Formation", encoding="jsonschema",
                                                                 data=json_schema(formation_fields)))

    def log_frames(self, t_ns: int = 0) -> None:
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
        h = math.sqrt(0.5)
        self.tf.log(FrameTransforms(transforms=[FrameTransform(
            timestamp=Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000), parent_frame_id="world",
            child_frame_id="ned", translation=Vector3(x=0.0, y=0.0, z=0.0),
            rotation=Quaternion(x=h, y=h, z=0.0, w=0.0))]), log_time=t_ns)

    def log_scene(self, t_ns: int, r1, q1, r2, q2, r_l, r_ref=None, slots=None) -> None:
        """Positions (3,) [m NED], attitudes q (w, x, y, z); r_ref and slots ((3,), (3,)) optional."""
        from foxglove.messages import (Color, CubePrimitive, LinePrimitive, LinePrimitiveLineType, Point3, Pose,
                                       Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3)

        def color(name, a=1.0):
            r, g, b = COLORS[name]
            return Color(r=r, g=g, b=b, a=a)

        def pose(p, q=(1.0, 0.0, 0.0, 0.0)):
            return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                        orientation=Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3])))

        def point(p):
            return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))

        stamp = Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
        ents = []
        for i, r, q in ((1, r1, q1), (2, r2, q2)):
            ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id=f"agent{i}", cubes=[CubePrimitive(
                pose=pose(r, q), size=Vector3(x=VEHICLE_SIZE_M[0], y=VEHICLE_SIZE_M[1], z=VEHICLE_SIZE_M[2]),
                color=color(f"agent{i}"))]))
            ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id=f"cable{i}", lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineStrip, pose=pose((0.0, 0.0, 0.0)), thickness=0.05,
                points=[point(r), point(r_l)], color=color("cable"))]))
        ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id="payload", spheres=[SpherePrimitive(
            pose=pose(r_l), size=Vector3(x=PAYLOAD_SIZE_M, y=PAYLOAD_SIZE_M, z=PAYLOAD_SIZE_M),
            color=color("payload"))]))
        if r_ref is not None and all(math.isfinite(c) for c in r_ref):
            marks = [SpherePrimitive(pose=pose(r_ref), size=Vector3(x=0.4, y=0.4, z=0.4), color=color("reference"))]
            for i, s in enumerate(slots or (), start=1):
                marks.append(SpherePrimitive(pose=pose([r_ref[j] + s[j] for j in range(3)]),
                                             size=Vector3(x=0.3, y=0.3, z=0.3), color=color(f"agent{i}", 0.5)))
            ents.append(SceneEntity(timestamp=stamp, frame_id="ned", id="reference", spheres=marks))
        self.scene.log(SceneUpdate(entities=ents), log_time=t_ns)

    def log_formation(self, t_ns: int, values: dict) -> None:
        """One /formation message: {field: number or sequence}, NaN written as null (JSON has no NaN)."""
        def clean(v):
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            v = float(v)
            return v if math.isfinite(v) else None
        self.formation.log({k: clean(v) for k, v in values.items()}, log_time=t_ns)


LIVE_PORT_ENV = "SLUNG_LIVE_PORT"  # the simulator's live-view port when its option is not given (slung sitl --live)
DEFAULT_LIVE_PORT = 8765  # Foxglove's default WebSocket port
