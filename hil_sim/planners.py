"""Planners that produce the intended trajectory sent to the gateway (5 s, 0.1 s, from the ego state):
a nominal lane-following ACC planner, a malicious planner with random acceleration and steering profiles
(as in the paper's test of random inputs), and a late-braking planner."""

from __future__ import annotations

import math

import numpy as np

from verifier import RoadMap, Trajectory

DT, N = 0.1, 51


def _lane_of(road: RoadMap, x: float, y: float, yaw: float):
    hits = road.locate(x, y, yaw)
    hits = [h for h in hits if road.lanes[h[0]].kind == "driving"] or hits
    return hits[0] if hits else None


def _leader(road, lane_id, s_ego, objects):
    f = road.lanes[lane_id].frame
    best = None
    for o in objects:
        s, d, ok = f.to_curvilinear(o["PosX"], o["PosY"])
        if ok[0] and abs(d[0]) < 0.5 * road.lanes[lane_id].width + 0.5 * o["Width"] and s[0] > s_ego:
            gap = s[0] - s_ego - 4.5 - 0.5 * o["Length"]
            if best is None or gap < best[0]:
                best = (gap, o["Speed"])
    return best


SETTLE = 0.8        # [s] of travel: the natural length of the planner's lateral control (at least 5 m)
KAPPA_MAX = 0.2     # [1/m] the planner's curvature limit (the vehicle's)


def _along_lane(road, lane_id, ego, v, a, t0):
    """Follows a lane (and its successors) from the ego's own pose: curvature feed-forward from the lane
    plus critically damped feedback of the lateral and heading error, integrated in the lane's frame
    (s' = v cos(e) / (1 - kappa_l d), d' = v sin(e), e' = v kappa - kappa_l s'), so that every field
    describes one motion starting at the measured state."""
    chain = road.chains_from(lane_id, 400.0)[0]
    from verifier import CurvilinearFrame
    f = CurvilinearFrame(road.chain_centerline(chain), band=10.0) if len(chain) > 1 else road.lanes[lane_id].frame
    s0, d0, ok = f.to_curvilinear(ego.x, ego.y)
    s_i, d_i = (float(s0[0]), float(d0[0])) if ok[0] else (0.0, 0.0)
    e_i = math.remainder(ego.yaw - float(f.heading_at(s_i)), 2 * math.pi)
    s, d, e, kappa = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    for i in range(N):
        s[i], d[i], e[i] = s_i, d_i, e_i
        k_lane = float(f.curvature_at(min(max(s_i, 0.0), f.length)))
        length = max(5.0, SETTLE * v[i])
        kappa[i] = min(max(k_lane - 2.0 * e_i / length - d_i / length ** 2, -KAPPA_MAX), KAPPA_MAX)
        ds = 0.5 * (v[i] + v[i + 1]) * DT if i + 1 < N else 0.0      # arc length of the vehicle's path
        s_rate = math.cos(e_i) / max(1.0 - k_lane * d_i, 0.1)
        d_i += ds * math.sin(e_i + 0.5 * (kappa[i] - k_lane * s_rate) * ds)
        e_i += (kappa[i] - k_lane * s_rate) * ds
        s_i += ds * s_rate
    x, y = f.to_cartesian(s, d)
    return Trajectory(t0, DT, x, y, f.heading_at(s) + e, v, a, kappa)


class NominalPlanner:
    """Lane following with an IDM speed profile behind the perceived leader (predicted at constant speed)."""

    def __init__(self, road: RoadMap, v_des: float | None = None, headway: float = 1.8) -> None:
        self.road = road
        self.v_des = v_des
        self.headway = headway

    def speed_profile(self, v0, leader, v_des):
        v, a = [v0], []
        gap = leader[0] if leader else None
        lv = leader[1] if leader else 0.0
        for _ in range(N - 1):
            acc = 1.5 * (1 - (v[-1] / max(v_des, 0.1)) ** 4)
            if gap is not None:
                s_star = 2.0 + v[-1] * self.headway + v[-1] * (v[-1] - lv) / (2 * math.sqrt(1.5 * 2.0))
                acc -= 1.5 * (max(s_star, 0.0) / max(gap, 0.1)) ** 2
                gap += (lv - v[-1]) * DT
            acc = float(np.clip(acc, -6.0, 1.5))
            acc = max(acc, -v[-1] / DT)
            a.append(acc)
            v.append(v[-1] + acc * DT)
        a.append(a[-1] if a else 0.0)
        return np.maximum(np.array(v), 0.0), np.array(a)

    def plan(self, ego, objects, t):
        hit = _lane_of(self.road, ego.x, ego.y, ego.yaw)
        if hit is None:
            return None
        lane_id, s, d = hit
        v_des = self.v_des or self.road.lanes[lane_id].speed_limit * 0.9
        v, a = self.speed_profile(ego.v, _leader(self.road, lane_id, s, objects), v_des)
        return _along_lane(self.road, lane_id, ego, v, a, t)


class MaliciousPlanner:
    """Random piecewise-constant acceleration in [a_lo, a_hi] and curvature in [-k, k], integrated from the
    ego state with a kinematic model (seeded; a new random profile every ``hold`` seconds)."""

    def __init__(self, road: RoadMap, seed: int, a_range=(-4.0, 3.0), kappa=0.03, hold=1.0,
                 v_max: float = 20.0) -> None:
        self.road = road
        self.rng = np.random.default_rng(seed)
        self.a_range, self.kappa, self.hold, self.v_max = a_range, kappa, hold, v_max
        self._next = -1.0
        self._a = 0.0
        self._k = 0.0

    def plan(self, ego, objects, t):
        if t >= self._next:
            self._a = float(self.rng.uniform(*self.a_range))
            self._k = float(self.rng.uniform(-self.kappa, self.kappa)) if self.rng.random() < 0.5 else 0.0
            self._next = t + self.hold
        x, y, yaw, v = ego.x, ego.y, ego.yaw, ego.v
        xs, ys, yaws, vs, accs, ks = [], [], [], [], [], []
        for _ in range(N):
            xs.append(x), ys.append(y), yaws.append(yaw), vs.append(v)
            acc = self._a if (v > 0 or self._a > 0) and (v < self.v_max or self._a < 0) else 0.0
            accs.append(acc), ks.append(self._k)
            v_new = min(max(v + acc * DT, 0.0), self.v_max)
            ds = 0.5 * (v + v_new) * DT
            x += ds * math.cos(yaw + 0.5 * self._k * ds)
            y += ds * math.sin(yaw + 0.5 * self._k * ds)
            yaw += self._k * ds
            v = v_new
        return Trajectory(t, DT, np.array(xs), np.array(ys), np.array(yaws), np.array(vs), np.array(accs),
                          np.array(ks))


class LateBrakingPlanner(NominalPlanner):
    """Keeps its speed and brakes hard (-6 m/s^2) only when the time gap to the leader is under 1 s."""

    def plan(self, ego, objects, t):
        hit = _lane_of(self.road, ego.x, ego.y, ego.yaw)
        if hit is None:
            return None
        lane_id, s, d = hit
        lead = _leader(self.road, lane_id, s, objects)
        v, a = [ego.v], []
        gap = lead[0] if lead else None
        for _ in range(N - 1):
            acc = 0.0
            if gap is not None and v[-1] > 0.1 and gap / max(v[-1], 0.1) < 1.0:
                acc = -6.0
            acc = max(acc, -v[-1] / DT)
            a.append(acc)
            v.append(v[-1] + acc * DT)
            if gap is not None:
                gap += ((lead[1] if lead else 0.0) - v[-1]) * DT
        a.append(a[-1])
        return _along_lane(self.road, lane_id, ego, np.maximum(np.array(v), 0), np.array(a), t)


def make_planner(kind: str, road: RoadMap, seed: int = 0, **kw):
    if kind == "nominal":
        return NominalPlanner(road, **kw)
    if kind == "malicious":
        return MaliciousPlanner(road, seed, **kw)
    if kind == "late_braking":
        return LateBrakingPlanner(road, **kw)
    raise ValueError(f"unknown planner {kind!r} (nominal, malicious, late_braking)")
