"""Closed loop on a recording: the recorded road users replayed as they were, one recorded vehicle
replaced by the ego, driven by the nominal planner through the gateway over CAN (``run_scenario``).

The others do not react to the ego: when the ego drives differently from the car it replaces (it brakes
for a fail-safe, say), recorded followers may run into it; the contract monitor classifies that as the
follower's (rule FOLLOWER), and a collision with a road user that kept every rule as the ego's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from verifier import Params

from .recording import Recording
from .scenario import Scenario


class RecordingError(ValueError):
    """A recorded vehicle that cannot be the ego (not on a lane at the start, too short a record)."""


def recorded_scenario(rec: Recording, ego_id: int, map_dir: Path, t_start: float | None = None,
                      params: Params | None = None) -> Scenario:
    """A Scenario of ``rec`` from ``t_start`` (default: the ego's first record) to the end of the ego's
    record, the ego in place of ``ego_id``; its road is written as a map file into ``map_dir``."""
    if rec.road_document is None:
        raise RecordingError(f"{rec.name}: no road document to give the gateway")
    track = rec.track(ego_id)
    t0 = track.t0 if t_start is None else float(t_start)
    duration = min(track.t_end, rec.t_end) - t0
    if not track.covers(t0) or duration < 1.0:
        raise RecordingError(f"{rec.name}: vehicle {ego_id} has less than 1 s of record from t = {t0:.2f} s")
    x, y, yaw, v, _ = track.state(t0)
    back = (params or Params()).vehicle.center_offset            # the ego's reference point is its rear axle
    rx, ry = x - back * math.cos(yaw), y - back * math.sin(yaw)
    hits = rec.road.locate(rx, ry, yaw)
    if not hits:
        raise RecordingError(f"{rec.name}: vehicle {ego_id} is on no lane at t = {t0:.2f} s")
    lane, s, d = hits[0]
    map_dir.mkdir(parents=True, exist_ok=True)
    map_path = map_dir / f"{rec.name}.json"
    map_path.write_text(json.dumps(rec.road_document))
    agents = [{"type": "recorded", "id": tr.obj_id, "track": tr, "t_offset": t0}
              for tr in rec.tracks if tr.obj_id != ego_id]
    return Scenario(name=f"{rec.name}:{ego_id}", map=str(map_path), duration=round(duration, 3),
                    ego={"lane": lane, "s": s, "d": d, "v": v}, planner={"kind": "nominal", "v_des": None},
                    agents=agents, description=f"recorded traffic of {rec.name}, vehicle {ego_id} as the ego")
