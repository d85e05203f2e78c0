"""Plain-data (JSON-ready) forms of the verifier's inputs: a scene, its trajectories, the parameters and the
road map, so that a scene can be stored and verified again elsewhere (``fsgw replay-scene``)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import numpy as np

from .errors import InputError
from .model import EgoState, ObjClass, Obstacle, Scene, Trajectory
from .params import Params
from .road import FORMAT, VERSION, RoadMap, parse_road_map

TRAJECTORY_FIELDS = ("x", "y", "yaw", "v", "a", "kappa")


def trajectory_to_dict(tr: Trajectory) -> dict:
    return {"t0": tr.t0, "dt": tr.dt, **{k: getattr(tr, k).tolist() for k in TRAJECTORY_FIELDS}}


def trajectory_from_dict(d: Mapping[str, Any]) -> Trajectory:
    return Trajectory(t0=float(d["t0"]), dt=float(d["dt"]),
                      **{k: np.asarray(d[k], dtype=float) for k in TRAJECTORY_FIELDS})


def scene_to_dict(scene: Scene) -> dict:
    obstacles = [dict(dataclasses.asdict(o), obj_class=o.obj_class.name) for o in scene.obstacles]
    return {"ego": dataclasses.asdict(scene.ego), "obstacles": obstacles,
            "intended": trajectory_to_dict(scene.intended),
            "sensor_range": scene.sensor_range if math.isfinite(scene.sensor_range) else None}


def scene_from_dict(d: Mapping[str, Any]) -> Scene:
    try:
        obstacles = tuple(Obstacle(**dict(o, obj_class=ObjClass[o["obj_class"]])) for o in d["obstacles"])
        rng = d.get("sensor_range")
        return Scene(EgoState(**d["ego"]), obstacles, trajectory_from_dict(d["intended"]),
                     sensor_range=math.inf if rng is None else float(rng))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"not a scene record: {exc}") from exc


def params_to_dict(params: Params) -> dict:
    return dataclasses.asdict(params)


def road_to_dict(road: RoadMap) -> dict:
    """The map in its file format (verifier/maps/README.md)."""
    lanes = [{"id": ln.id, "centerline": ln.centerline.tolist(), "width": ln.width, "speed_limit": ln.speed_limit,
              "kind": ln.kind, "left": ln.left, "right": ln.right, "successors": list(ln.successors)}
             for ln in road.lanes.values()]
    return {"format": FORMAT, "version": VERSION, "name": road.name, "lanes": lanes}


def road_from_dict(d: Mapping[str, Any]) -> RoadMap:
    return parse_road_map(d, source="<record>")
