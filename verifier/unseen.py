"""Road users the sensors cannot see: the road beyond the range the object list is complete for.

An object list says nothing about the road further away than its sensor range, so there may be anything
there that behaves legally. Where a lane leaves the range circle (its traffic moving away from the ego),
the worst is a vehicle standing just beyond the limit; where a lane enters it (its traffic coming towards
the ego), a vehicle entering at the limit at the lane's legal top speed, or anything slower behind it.
Lanes the ego's own traffic drives on (its route and the lanes reachable from it by lane changes) get no
entering vehicle: traffic from behind there is governed by the follower and cut-in rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .road import RoadMap

STANDING_LENGTH = 0.5       # [m] along the lane: a standing vehicle is anywhere beyond its near end


@dataclass(frozen=True)
class Phantom:
    """An unseen road user at arc length ``s`` of lane ``lane_id``: it occupies [s, s + v_max t + length]
    along every chain from that lane at time t after ``t`` (v_max 0: standing)."""

    lane_id: str
    s: float
    v_max: float
    length: float
    t: float


def unseen_road_users(road: RoadMap, x: float, y: float, t: float, sensor_range: float,
                      own_lanes: frozenset[str], speeding_factor: float) -> tuple[Phantom, ...]:
    """The phantoms of an object list complete within ``sensor_range`` of (x, y), measured at time ``t``."""
    if not math.isfinite(sensor_range):
        return ()
    out = []
    for lane in road.lanes.values():
        f = lane.frame
        outside = np.hypot(f.points[:, 0] - x, f.points[:, 1] - y) > sensor_range
        flips = np.flatnonzero(outside[1:] != outside[:-1])
        for i in flips.tolist():
            s = _crossing(f.s_vertex[i], f.s_vertex[i + 1], f.points[i], f.points[i + 1], x, y, sensor_range)
            if outside[i + 1]:                         # the lane leaves the circle: a standing vehicle
                out.append(Phantom(lane.id, s, 0.0, STANDING_LENGTH, t))
            elif lane.id not in own_lanes:             # it enters: the fastest legal vehicle coming in
                out.append(Phantom(lane.id, s, lane.speed_limit * (1 + speeding_factor), 0.0, t))
    return tuple(out)


def _crossing(s0: float, s1: float, p0: np.ndarray, p1: np.ndarray, x: float, y: float, r: float) -> float:
    """Arc length where the segment p0 -> p1 (one end inside the circle of radius r around (x, y), the
    other outside) crosses the circle, by bisection."""
    lo, hi = 0.0, 1.0
    inside0 = math.hypot(p0[0] - x, p0[1] - y) <= r
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        px, py = p0 + mid * (p1 - p0)
        if (math.hypot(px - x, py - y) <= r) == inside0:
            lo = mid
        else:
            hi = mid
    return float(s0 + 0.5 * (lo + hi) * (s1 - s0))
