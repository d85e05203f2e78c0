"""The gateway's scene for Foxglove (foxglove-sdk, the optional extra ``fsgw[foxglove]``): written to an MCAP
file (``fsgw replay --mcap OUT``) or served live over Foxglove's WebSocket protocol (``[foxglove]`` in the
configuration, off by default, loopback by default). Fed by the gateway's diagnostics tap, so it sees what
the Zenoh diagnostics see.

Topics, in the map frame ``map``, times the gateway's clock (replay: the log's):
- ``/fsgw/scene`` (foxglove.SceneUpdate): entity ``lanes`` (boundary lines, again every LANES_EVERY_S),
  ``ego`` (a box at the last valid ego state), ``objects`` (a box per object of the verified scene),
  ``trajectory`` (the intended part green, the fail-safe part red, of each adopted trajectory);
- ``/fsgw/cycle`` (JSON, schema below): the mode, verdict, time-to-react, reason, faults and the cycle's
  stage timings.
"""

from __future__ import annotations

import math

import numpy as np

SCENE_TOPIC = "/fsgw/scene"
CYCLE_TOPIC = "/fsgw/cycle"
FRAME = "map"
LANES_EVERY_S = 3.0        # viewers that join late, and MCAP seeks, see the lanes within this time
HEIGHT = 1.5              # [m] of the boxes drawn
CYCLE_SCHEMA = {"type": "object", "title": "fsgw.Cycle", "properties": {
    "cycle": {"type": "integer"}, "t": {"type": "number"}, "mode": {"type": "string"},
    "verdict": {"type": "string"}, "time_to_react": {"type": ["number", "null"]}, "reason": {"type": "string"},
    "faults": {"type": "array", "items": {"type": "string"}}, "cycle_ms": {"type": "number"},
    "budget_ms": {"type": ["number", "null"]}, "stages_ms": {"type": "object"}}}
COLORS = {"lane": (0.55, 0.6, 0.65, 1.0), "ego": (0.9, 0.9, 0.92, 1.0), "vehicle": (0.85, 0.65, 0.15, 0.8),
          "pedestrian": (0.9, 0.5, 0.2, 0.9), "intended": (0.18, 0.62, 0.36, 1.0), "failsafe": (0.85, 0.27, 0.23, 1.0)}


class FoxgloveView:
    """A diagnostics tap ``(kind, payload)`` that logs the scene to its own foxglove Context's sinks."""

    def __init__(self, road, vehicle, mcap_path: str | None = None, listen: tuple[str, int] | None = None) -> None:
        import foxglove
        from foxglove.channels import SceneUpdateChannel

        self.ctx = foxglove.Context()
        self.writer = foxglove.open_mcap(mcap_path, allow_overwrite=True, context=self.ctx) if mcap_path else None
        self.server = (foxglove.start_server(name="fsgw", host=listen[0], port=listen[1], context=self.ctx)
                       if listen else None)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=self.ctx)
        self.cycles = foxglove.Channel(CYCLE_TOPIC, schema=CYCLE_SCHEMA, context=self.ctx)
        self.lane_lines = [_line(pts, COLORS["lane"], 0.1) for pts in _lane_boundaries(road)]
        self._lanes_t = -math.inf
        self.ego_size = (vehicle.length, vehicle.width, HEIGHT)
        self.ego_ahead = vehicle.center_offset          # the ego state is at the rear axle, the box at the centre

    @property
    def port(self) -> int | None:
        return None if self.server is None else self.server.port

    def __call__(self, kind: str, payload) -> None:
        if kind == "cycle":
            self._cycle(payload)
        elif kind == "trajectory":
            self._trajectory(payload)
        elif kind == "objects":
            self._objects(payload)

    def _log(self, t: float, entity) -> None:
        from foxglove.messages import SceneUpdate

        self.scene.log(SceneUpdate(entities=[entity]), log_time=_ns(t))

    def _cycle(self, rec) -> None:
        t = rec.t
        if t - self._lanes_t >= LANES_EVERY_S or t < self._lanes_t:
            self._lanes_t = t
            self._log(t, _entity(t, "lanes", lines=self.lane_lines))
        if rec.ego:
            e, c = rec.ego, self.ego_ahead
            box = _cube(e["x"] + c * math.cos(e["yaw"]), e["y"] + c * math.sin(e["yaw"]), e["yaw"], self.ego_size,
                        COLORS["ego"])
            self._log(t, _entity(t, "ego", cubes=[box]))
        self.cycles.log({"cycle": rec.cycle, "t": t, "mode": rec.mode, "verdict": rec.verdict,
                         "time_to_react": None if math.isnan(rec.time_to_react) else rec.time_to_react,
                         "reason": rec.reason, "faults": list(rec.faults), "cycle_ms": rec.cycle_ms,
                         "budget_ms": None if math.isnan(rec.budget_ms) else rec.budget_ms,
                         "stages_ms": {k: float(v) for k, v in rec.stages_ms.items()}}, log_time=_ns(t))

    def _trajectory(self, verdict) -> None:
        tr, k = verdict.trajectory, verdict.failsafe_start_index
        pts = np.column_stack([tr.x, tr.y])
        self._log(tr.t0, _entity(tr.t0, "trajectory", lines=[_line(pts[:k + 1], COLORS["intended"], 0.3),
                                                              _line(pts[k:], COLORS["failsafe"], 0.3)]))

    def _objects(self, scene) -> None:
        kind = {o.obj_id: "pedestrian" if o.obj_class.name == "PEDESTRIAN" else "vehicle" for o in scene.obstacles}
        cubes = [_cube(o.x, o.y, o.yaw, (o.length, o.width, HEIGHT), COLORS[kind[o.obj_id]]) for o in scene.obstacles]
        self._log(scene.ego.t, _entity(scene.ego.t, "objects", cubes=cubes))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        if self.server is not None:
            self.server.stop()
            self.server = None


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _lane_boundaries(road, points: int = 200) -> list[np.ndarray]:
    out = []
    for lane in road.lanes.values():
        s = np.linspace(0.0, lane.length, int(min(points, max(2, 2 * len(lane.centerline)))))
        for side in (0.5, -0.5):
            x, y = lane.frame.to_cartesian(s, np.full_like(s, side * lane.width))
            out.append(np.column_stack([x, y]))
    return out


def _entity(t: float, name: str, cubes=(), lines=()):
    from foxglove.messages import Duration, SceneEntity, Timestamp

    sec = math.floor(t)
    return SceneEntity(timestamp=Timestamp(sec=max(0, sec), nsec=int((t - sec) * 1e9)), frame_id=FRAME, id=name,
                       lifetime=Duration(sec=0, nsec=0), cubes=list(cubes), lines=list(lines))


def _color(rgba):
    from foxglove.messages import Color

    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(x: float, y: float, yaw: float):
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(position=Vector3(x=float(x), y=float(y), z=0.0),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def _cube(x: float, y: float, yaw: float, size, rgba):
    from foxglove.messages import CubePrimitive, Vector3

    return CubePrimitive(pose=_pose(x, y, yaw), size=Vector3(x=float(size[0]), y=float(size[1]), z=float(size[2])),
                         color=_color(rgba))


def _line(pts: np.ndarray, rgba, thickness: float):
    from foxglove.messages import LinePrimitive, LinePrimitiveLineType, Point3

    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0, 0.0), thickness=thickness,
                         scale_invariant=False, points=[Point3(x=float(p[0]), y=float(p[1]), z=0.0) for p in pts],
                         color=_color(rgba))
