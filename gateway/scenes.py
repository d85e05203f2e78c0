"""Scenes the independent check refused, as files ``fsgw replay-scene`` verifies again.

A scene file (JSON, ``fsgw-scene`` version 1) holds everything a verification depends on: the map, the
parameters, the scene, and the trajectory the verifier returned with the violation found in it. At most
``limit`` files are written per directory (a verifier that is wrong in every cycle must not fill the disk).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from verifier import Params, RoadMap, Scene, Trajectory
from verifier.records import (params_to_dict, road_from_dict, road_to_dict, scene_from_dict, scene_to_dict,
                              trajectory_from_dict, trajectory_to_dict)

FORMAT = "fsgw-scene"
VERSION = 1


def scene_record(scene: Scene, road: RoadMap, params: Params, returned: Trajectory, violation: str) -> dict:
    return {"format": FORMAT, "version": VERSION, "violation": violation, "map": road_to_dict(road),
            "params": params_to_dict(params), "scene": scene_to_dict(scene),
            "returned": trajectory_to_dict(returned)}


def write_scene(directory: str | os.PathLike, record: dict, limit: int) -> Path | None:
    """Write ``record`` as a new file in ``directory``; None when ``limit`` files are there already."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if sum(1 for _ in d.glob("scene-*.json")) >= limit:
        return None
    path = d / f"scene-{time.strftime('%Y%m%dT%H%M%S')}-{time.monotonic_ns() % 10 ** 9:09d}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record))
    tmp.replace(path)
    return path


def read_scene(path: str | os.PathLike) -> tuple[RoadMap, Params, Scene, Trajectory, str]:
    """(map, parameters, scene, the trajectory the verifier returned, the violation found in it)."""
    data: Any = json.loads(Path(path).read_text())
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("version") != VERSION:
        raise ValueError(f"{path}: not an {FORMAT} version {VERSION} file")
    return (road_from_dict(data["map"]), Params.from_dict(data["params"]), scene_from_dict(data["scene"]),
            trajectory_from_dict(data["returned"]), str(data.get("violation", "")))
