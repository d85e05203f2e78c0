"""Test and benchmark scenes: the paper's three experiments and helpers to build trajectories on a lane
(pure data, not part of the installed product)."""

from __future__ import annotations

import math

import numpy as np

from verifier.model import EgoState, ObjClass, Obstacle, Scene, Trajectory
from verifier.road import RoadMap, load_road_map, parse_road_map, sample_map_path


def road(name: str):
    return load_road_map(sample_map_path(name))


def lane_trajectory(lane, s0: float, v0: float, accel: float, duration: float = 5.0, dt: float = 0.1,
                    v_max: float = 40.0, t0: float = 0.0, offset: float = 0.0) -> Trajectory:
    """A trajectory along a lane centerline from arc length s0 with constant acceleration (speed clipped)."""
    n = int(round(duration / dt)) + 1
    t = dt * np.arange(n)
    v = np.clip(v0 + accel * t, 0.0, v_max)
    a = np.where((v > 0.0) & (v < v_max), accel, 0.0)
    s = s0 + np.r_[0.0, np.cumsum(0.5 * (v[:-1] + v[1:]) * dt)]
    f = lane.frame
    x, y = f.to_cartesian(s, np.full(n, offset))
    yaw = f.heading_at(s)
    kappa = f.curvature_at(s)
    return Trajectory(t0, dt, x, y, yaw, v, a, kappa)


def ego_from(traj: Trajectory) -> EgoState:
    return EgoState(traj.t0, float(traj.x[0]), float(traj.y[0]), float(traj.yaw[0]), float(traj.v[0]),
                    float(traj.a[0]), float(traj.kappa[0]))


def static_obstacle_scene():
    """Paper Sec. VI-A: a static obstacle in the lane and a malicious planner that accelerates."""
    m = road("urban_crossing")
    lane = m.lanes["east_in"]
    intended = lane_trajectory(lane, 5.0, 3.0, 2.0, duration=5.0)
    obs = (Obstacle(1, ObjClass.STATIC, 0.0, 60.0, -1.75, 0.0, 0.0, 4.0, 2.0),)
    return m, Scene(ego_from(intended), obs, intended)


def cut_in_scene():
    """Paper Sec. VI-B: a vehicle cuts in from the left lane; escape to the shoulder."""
    m = road("straight_2lane_shoulder")
    lane = m.lanes["right"]
    intended = lane_trajectory(lane, 40.0, 15.0, 0.0, duration=5.0)
    car = Obstacle(7, ObjClass.CAR, 0.0, 84.0, 2.6, -0.15, 4.0, 4.5, 1.9)
    return m, Scene(ego_from(intended), (car,), intended)


def pedestrian_scene():
    """Paper Sec. VI-C: a pedestrian steps out between cars parked on the shoulder and crosses the ego
    lane at 1.5 m/s; the escape is the adjacent left lane."""
    m = road("straight_2lane_shoulder")
    lane = m.lanes["right"]
    intended = lane_trajectory(lane, 40.0, 12.2, 0.3, duration=5.0)
    ped = Obstacle(9, ObjClass.PEDESTRIAN, 0.0, 66.0, -2.8, math.pi / 2, 1.5, 0.5, 0.5)
    parked = (Obstacle(10, ObjClass.STATIC, 0.0, 62.5, -3.5, 0.0, 0.0, 4.5, 1.9),
              Obstacle(11, ObjClass.STATIC, 0.0, 69.5, -3.5, 0.0, 0.0, 4.5, 1.9))
    return m, Scene(ego_from(intended), (ped,) + parked, intended)


def random_traffic(m, lane_ids, n: int, rng: np.random.Generator, s_range=(0.0, 300.0), t: float = 0.0):
    """n cars on the given lanes at random arc lengths and legal speeds (a generic busy road)."""
    out = []
    for i in range(n):
        lane = m.lanes[lane_ids[int(rng.integers(len(lane_ids)))]]
        s = float(rng.uniform(*s_range)) % max(lane.length - 1.0, 1.0)
        x, y = lane.frame.to_cartesian(s, float(rng.uniform(-0.3, 0.3)))
        yaw = float(lane.frame.heading_at(s)) + float(rng.uniform(-0.03, 0.03))
        out.append(Obstacle(100 + i, ObjClass.CAR, t, float(x), float(y), yaw,
                            float(rng.uniform(0.0, lane.speed_limit)), 4.5, 1.9))
    return tuple(out)




def grid_town(n: int, block: float = 100.0, speed_limit: float = 13.9) -> RoadMap:
    """A synthetic town of n x n crossings ``block`` m apart: two-way roads (one 3.5 m lane per direction,
    straight on through every crossing), 4 n (n - 1) lanes. For scaling tests and benchmarks."""
    lanes = []

    def line(x0, y0, x1, y1, k=50):
        return [[x0 + (x1 - x0) * i / k, y0 + (y1 - y0) * i / k] for i in range(k + 1)]

    def lane(lid, pts, left, succ):
        lanes.append({"id": lid, "centerline": pts, "width": 3.5, "speed_limit": speed_limit,
                      "left": left, "right": None, "successors": succ})

    L = block
    for r in range(n):
        for c in range(n - 1):
            e, w = f"h{r}_{c}_e", f"h{r}_{c}_w"
            lane(e, line(c * L, r * L - 1.75, (c + 1) * L, r * L - 1.75), w, [f"h{r}_{c + 1}_e"] if c + 2 < n else [])
            lane(w, line((c + 1) * L, r * L + 1.75, c * L, r * L + 1.75), e, [f"h{r}_{c - 1}_w"] if c > 0 else [])
    for c in range(n):
        for r in range(n - 1):
            no, so = f"v{c}_{r}_n", f"v{c}_{r}_s"
            lane(no, line(c * L + 1.75, r * L, c * L + 1.75, (r + 1) * L), so, [f"v{c}_{r + 1}_n"] if r + 2 < n else [])
            lane(so, line(c * L - 1.75, (r + 1) * L, c * L - 1.75, r * L), no, [f"v{c}_{r - 1}_s"] if r > 0 else [])
    return parse_road_map({"format": "fsgw-road-map", "version": 1, "name": f"grid_town_{n}", "lanes": lanes},
                          source=f"grid_town({n})")
