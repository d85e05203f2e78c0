"""CommonRoad scenarios (XML or protobuf, read with commonroad-io: ``pip install fsgw[commonroad]``) as
``Recording``s: the lanelet network becomes a road map, the recorded road users tracks.

Lanelets become lanes (centerline, the median of their widths, left/right neighbours, successors); a
lanelet's speed limit is its MAX_SPEED sign, or ``default_speed_limit`` where it has none. Sidewalks,
crosswalks and bicycle lanes are left out (pedestrians and cyclists are predicted without lanes there);
shoulders stay shoulders. Dynamic obstacles become tracks of their class, static ones standing tracks.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from verifier import ObjClass, parse_road_map

from .recording import Recording, Track

DEFAULT_SPEED_LIMIT = 36.1          # [m/s] 130 km/h where a lanelet has no sign (an upper bound on roads
                                    # without one: other traffic is predicted up to it plus the speeding factor)
LEFT_OUT = {"SIDEWALK", "CROSSWALK", "BICYCLE_LANE"}
CLASSES = {"CAR": ObjClass.CAR, "TAXI": ObjClass.CAR, "PRIORITY_VEHICLE": ObjClass.CAR, "TRUCK": ObjClass.TRUCK,
           "BUS": ObjClass.TRUCK, "TRAIN": ObjClass.TRUCK, "MOTORCYCLE": ObjClass.MOTORCYCLE,
           "BICYCLE": ObjClass.BICYCLE, "PEDESTRIAN": ObjClass.PEDESTRIAN, "PARKED_VEHICLE": ObjClass.STATIC,
           "CONSTRUCTION_ZONE": ObjClass.STATIC, "ROAD_BOUNDARY": ObjClass.STATIC, "BUILDING": ObjClass.STATIC,
           "PILLAR": ObjClass.STATIC, "MEDIAN_STRIP": ObjClass.STATIC, "UNKNOWN": ObjClass.UNKNOWN}


class CommonRoadError(ValueError):
    """A CommonRoad file that cannot be read or has no road this verifier can use."""


def load_commonroad(path: str | os.PathLike, default_speed_limit: float = DEFAULT_SPEED_LIMIT) -> Recording:
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError as exc:  # pragma: no cover - the extra is missing
        raise CommonRoadError("reading CommonRoad needs commonroad-io: pip install 'fsgw[commonroad]'") from exc
    p = Path(path)
    try:
        scenario, _ = CommonRoadFileReader(str(p)).open()
    except Exception as exc:  # noqa: BLE001 - the reader raises many kinds for a bad file
        raise CommonRoadError(f"{p}: cannot read as a CommonRoad scenario ({exc})") from exc
    doc = road_document(scenario.lanelet_network, p.stem, default_speed_limit)
    road = parse_road_map(doc, source=str(p))
    tracks = tuple(t for t in (_track(o, scenario.dt, dynamic=True) for o in scenario.dynamic_obstacles) if t)
    tracks += tuple(t for t in (_track(o, scenario.dt, dynamic=False) for o in scenario.static_obstacles) if t)
    return Recording(name=p.stem, road=road, dt=float(scenario.dt), tracks=tracks, road_document=doc)


# ----------------------------------------------------------------------------- the road
def road_document(network, name: str, default_speed_limit: float) -> dict:
    """The lanelet network as an fsgw-road-map document (verifier/maps/README.md)."""
    kept = {ll.lanelet_id: ll for ll in network.lanelets if not {t.name for t in ll.lanelet_type} & LEFT_OUT}
    if not kept:
        raise CommonRoadError(f"{name}: no lanelet for vehicles")
    limits = _speed_limits(network)
    lanes = []
    for lid, ll in kept.items():
        pts = np.asarray(ll.center_vertices, dtype=float)
        width = float(np.median(np.hypot(*(np.asarray(ll.left_vertices) - np.asarray(ll.right_vertices)).T)))
        ref = lambda other: str(other) if other in kept else None                       # noqa: E731
        succ = [str(s) for s in ll.successor if s in kept and _joins(pts, kept[s])]
        lanes.append({"id": str(lid), "centerline": pts.tolist(), "width": min(max(width, 0.5), 20.0),
                      "speed_limit": min(max(limits.get(lid, default_speed_limit), 0.1), 100.0),
                      "kind": "shoulder" if "SHOULDER" in {t.name for t in ll.lanelet_type} else "driving",
                      "left": ref(ll.adj_left), "right": ref(ll.adj_right), "successors": succ})
    return {"format": "fsgw-road-map", "version": 1, "name": name,
            "description": "converted from a CommonRoad lanelet network", "lanes": lanes}


def _joins(pts: np.ndarray, successor) -> bool:
    start = np.asarray(successor.center_vertices, dtype=float)[0]
    return float(np.hypot(*(start - pts[-1]))) < 0.5


def _speed_limits(network) -> dict[int, float]:
    """lanelet id -> the lowest MAX_SPEED of the signs it references [m/s]."""
    signs = {}
    for ts in getattr(network, "traffic_signs", []):
        for el in ts.traffic_sign_elements:
            if el.traffic_sign_element_id.name == "MAX_SPEED" and el.additional_values:
                try:
                    signs[ts.traffic_sign_id] = min(signs.get(ts.traffic_sign_id, math.inf),
                                                    float(el.additional_values[0]))
                except ValueError:
                    continue
    out = {}
    for ll in network.lanelets:
        vals = [signs[s] for s in getattr(ll, "traffic_signs", ()) if s in signs]
        if vals:
            out[ll.lanelet_id] = min(vals)
    return out


# ----------------------------------------------------------------------------- the road users
def _size(shape) -> tuple[float, float]:
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius)
    v = np.asarray(getattr(shape, "vertices", [[0.0, 0.0], [0.5, 0.5]]), dtype=float)
    span = v.max(axis=0) - v.min(axis=0)
    return float(max(span.max(), 0.1)), float(max(span.min(), 0.1))


def _track(obstacle, dt: float, dynamic: bool) -> Track | None:
    cls = CLASSES.get(obstacle.obstacle_type.name, ObjClass.UNKNOWN)
    length, width = _size(obstacle.obstacle_shape)
    states = [obstacle.initial_state]
    if dynamic and obstacle.prediction is not None and hasattr(obstacle.prediction, "trajectory"):
        states += list(obstacle.prediction.trajectory.state_list)
    states.sort(key=lambda s: s.time_step)
    rows = []
    for st in states:
        pos = np.asarray(st.position, dtype=float)
        if pos.shape != (2,):                                    # a shape or set of positions: not a track
            return None
        rows.append((st.time_step * dt, pos[0], pos[1], float(getattr(st, "orientation", 0.0) or 0.0),
                     float(getattr(st, "velocity", 0.0) or 0.0), float(getattr(st, "acceleration", 0.0) or 0.0)))
    r = np.array(rows)
    if not dynamic:
        cls = ObjClass.STATIC if cls in (ObjClass.UNKNOWN, ObjClass.CAR, ObjClass.TRUCK) else cls
    return Track(obj_id=int(obstacle.obstacle_id), obj_class=cls, length=min(max(length, 0.1), 50.0),
                 width=min(max(width, 0.1), 10.0), t0=float(r[0, 0]), dt=dt, x=r[:, 1], y=r[:, 2], yaw=r[:, 3],
                 v=r[:, 4], a=r[:, 5], standing=not dynamic)
