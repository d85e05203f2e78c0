"""The independent check before a verified trajectory is adopted.

The vehicle's rectangular footprint against every box of the full occupancy (no pruning by the ego's
reach), as polygons in the map frame (shapely). It shares no code with the verifier's constraints or
collision checks (three circles, s/d bounds, cut-in rule); it uses the reference frame only to draw the
boxes and to measure along the road. It reads the assumptions' rule 2 by itself (gateway/legal_changers.py):
a vehicle that is not in the ego's lane ahead of it at the start (one in another lane, or one wholly
behind the ego) can only be in the ego's lane after changing into it, leaving the ego its safe distance, so
its boxes there are drawn only from where such a changer can be at each moment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from verifier import CurvilinearFrame, ObjClass, Params, RoadMap, Scene, Trajectory, VehicleParams
from verifier.prediction import OccupancySet

from .legal_changers import T_STEP, ChangerBound

VEHICLES = (ObjClass.CAR, ObjClass.TRUCK, ObjClass.MOTORCYCLE, ObjClass.BICYCLE)
NEAR = 6.0              # [m] boxes further than this from the ego's sweep (along or across) cannot touch it
EDGE_STEP = 1.0         # [m] a box's curved edges drawn with points this far apart along s
SWEEP_POSES = 2         # poses inside an interval besides its ends, for the swept footprint
INSTANTS = 5            # moments per interval at which the boxes of changers are drawn and tested
TOUCH = 0.01            # [m] a changer at its least position touches the front it left its distance to (less
                        # the table's interpolation slack, under 1 mm): not a collision


@dataclass(frozen=True)
class Violation:
    """The first interval in which the footprint meets a box, and whose box it is."""

    interval: int
    t: float                    # start of the interval, on the trajectory's clock
    obstacle_id: int            # negative: an unseen road user beyond the sensor range

    def describe(self) -> str:
        who = f"obstacle {self.obstacle_id}" if self.obstacle_id >= 0 else "an unseen road user"
        return f"the verified trajectory meets {who}'s occupancy in interval {self.interval} (t = {self.t:.2f} s)"


class IndependentCheck:
    """The check on one map with one vehicle's parameters (its rule-2 table built once)."""

    def __init__(self, road: RoadMap, params: Params) -> None:
        self.road = road
        self.vp = params.vehicle
        self.prediction = pp = params.prediction
        self.bound = ChangerBound(pp.cut_in_reaction_time, abs(params.vehicle.a_lon_min), pp.vehicle.a_max)

    def check(self, traj: Trajectory, occ: OccupancySet, frame: CurvilinearFrame, scene: Scene) -> Violation | None:
        """None if the footprint along ``traj`` meets no box of ``occ`` a road user may legally be in."""
        if abs(traj.dt - occ.dt) > 1e-9 or abs(traj.t0 - occ.t0) > 1e-6:
            raise ValueError("trajectory and occupancy must share their time grid")
        n = min(len(traj) - 1, occ.steps)
        hulls, lo, hi = _sweeps(traj, n, self.vp, frame)
        rows = np.arange(int(occ.offsets[0]), int(occ.offsets[n]))
        k = occ.step[rows]
        near = ((occ.s_hi[rows] >= lo[k, 0] - NEAR) & (occ.s_lo[rows] <= hi[k, 0] + NEAR)
                & (occ.d_hi[rows] >= lo[k, 1] - NEAR) & (occ.d_lo[rows] <= hi[k, 1] + NEAR))
        rows = rows[near]
        changing = self._changer_rows(rows, occ, frame, scene)
        found = [v for v in (self._plain(rows[~changing], occ, frame, hulls, lo, hi, traj.dt),
                             self._changers(rows[changing], occ, frame, traj, scene)) if v is not None]
        return min(found, key=lambda v: v.interval) if found else None

    # ------------------------------------------------------------------ boxes drawn as they are
    @staticmethod
    def _plain(rows, occ, frame, hulls, lo, hi, dt) -> Violation | None:
        if rows.size == 0:
            return None
        k = occ.step[rows]
        s_lo = np.maximum(occ.s_lo[rows], lo[k, 0] - NEAR)        # only the part near the sweep is drawn
        s_hi = np.minimum(occ.s_hi[rows], hi[k, 0] + NEAR)
        keep = s_lo <= s_hi
        rows, k, s_lo, s_hi = rows[keep], k[keep], s_lo[keep], s_hi[keep]
        if rows.size == 0:
            return None
        hit = np.flatnonzero(shapely.intersects(hulls[k], _box_polygons(frame, s_lo, s_hi, occ.d_lo[rows],
                                                                           occ.d_hi[rows])))
        return _first(hit, rows, k, occ, dt)

    # ------------------------------------------------------------------ rule 2
    def _changer_rows(self, rows, occ, frame, scene) -> np.ndarray:
        """Which rows are a changer's possible positions in the ego's lane (rule 2 bounds them)."""
        lanes = self._ego_lanes(scene)                   # locating the ego on the map: once per check
        changer = self._changers_of(scene, len(occ.obstacle_ids), lanes)
        if rows.size == 0 or not changer.any():
            return np.zeros(rows.size, dtype=bool)
        s_mid = 0.5 * (occ.s_lo[rows] + occ.s_hi[rows])
        d_mid = 0.5 * (occ.d_lo[rows] + occ.d_hi[rows])
        return changer[occ.obs[rows]] & self._in_ego_lanes(frame, lanes, s_mid, d_mid)

    def _changers_of(self, scene: Scene, count: int, lanes: list) -> np.ndarray:
        """Per obstacle index: a vehicle that is not ahead of the ego in a lane the ego is in at the start."""
        out = np.zeros(count + 1, dtype=bool)
        idx = [i for i, o in enumerate(scene.obstacles) if o.obj_class in VEHICLES]
        if not lanes or not idx:
            return out
        ego = scene.ego
        o = [scene.obstacles[i] for i in idx]
        x, y, yaw = (np.array([getattr(b, k) for b in o]) for k in ("x", "y", "yaw"))
        corners = _box_corners(x, y, yaw, np.array([b.length for b in o]), np.array([b.width for b in o]))
        ahead = ((corners[..., 0] - ego.x) * math.cos(ego.yaw) + (corners[..., 1] - ego.y) * math.sin(ego.yaw))
        in_lane = np.zeros(len(idx), dtype=bool)
        for lane in lanes:
            in_lane |= _in_lane(lane, x, y, yaw)
        out[idx] = ~in_lane | (ahead.max(axis=1) < -self.vp.rear_overhang)
        return out

    def _ego_lanes(self, scene: Scene) -> list:
        """The lanes the ego's footprint is in at the start (any corner; heading along the lane)."""
        e = scene.ego
        corners = _footprints(np.array([e.x]), np.array([e.y]), np.array([e.yaw]), self.vp)[0]
        box = (*corners.min(axis=0), *corners.max(axis=0))
        out = []
        for lane in self.road.lanes.values():
            if not lane.frame.may_contain(box):
                continue                                  # wholly away from the lane (a cheap test)
            s, d, ok = lane.frame.to_curvilinear(corners[:, 0], corners[:, 1])
            inside = ok & (np.abs(d) <= 0.5 * lane.width) & (s >= 0) & (s <= lane.length)
            heading = lane.frame.heading_at(np.where(inside, s, 0.0))
            along = np.abs(np.remainder(e.yaw - heading + math.pi, 2 * math.pi) - math.pi) <= 0.5 * math.pi
            if np.any(inside & along):
                out.append(lane)
        return sorted(out, key=lambda ln: ln.id)

    def _in_ego_lanes(self, frame, lanes: list, s_mid, d_mid) -> np.ndarray:
        """Does (s_mid, d_mid) of the frame lie in a lane the ego is in or a lane continuing one?"""
        out = np.zeros(s_mid.shape, dtype=bool)
        names = {lid for lane in lanes for chain in self.road.chains_from(lane.id, 600.0)
                 for lid in chain}
        if not names:
            return out
        x, y = frame.to_cartesian(s_mid, d_mid)
        for lid in names:
            ln = self.road.lanes[lid]
            s, d, ok = ln.frame.to_curvilinear(x, y)
            out |= ok & (np.abs(d) <= 0.5 * ln.width) & (s >= 0) & (s <= ln.length)
        return out

    def _changers(self, rows, occ, frame, traj, scene) -> Violation | None:
        """The changers' boxes in the ego's lane, drawn at INSTANTS moments of their interval from the
        least position a legal changer can have then, against the footprint at that moment."""
        if rows.size == 0:
            return None
        K = min(len(traj) - 1, occ.steps)
        x, y, yaw, v = _poses(traj, np.arange(K * INSTANTS + 1) / INSTANTS)        # every moment
        corners = _footprints(x, y, yaw, self.vp)[:, 1:3]                          # the two front corners
        s, _, ok = frame.to_curvilinear(corners[..., 0], corners[..., 1])
        front = np.where(ok.all(axis=1), s.max(axis=1), -np.inf)   # the foremost point (off the frame: no bound)
        k = occ.step[rows]
        at = k[:, None] * INSTANTS + np.arange(INSTANTS + 1)[None, :]             # (rows, moments)
        least = self._least_positions(rows, occ, front, v, traj.t0, traj.dt, np.unique(at), scene)
        # (a changer at its least position touches the front it left its distance to: not a collision)
        s_lo = np.maximum(occ.s_lo[rows][:, None], least[occ.obs[rows][:, None], at] + TOUCH)
        s_hi = np.minimum(occ.s_hi[rows][:, None], front[at] + NEAR)
        real = s_lo <= s_hi
        if not real.any():
            return None
        r_idx, _ = np.nonzero(real)
        polys = _box_polygons(frame, s_lo[real], s_hi[real], occ.d_lo[rows][r_idx], occ.d_hi[rows][r_idx])
        corners = _footprints(x[at[real]], y[at[real]], yaw[at[real]], self.vp)
        hit = np.flatnonzero(shapely.intersects(shapely.polygons(corners), polys))
        return _first(hit, rows[r_idx], k[r_idx], occ, traj.dt)

    def _least_positions(self, rows, occ, front, v, t0, dt, moments, scene) -> np.ndarray:
        """(obstacles, all moments): the least position a legal changer can be at, at the given moments
        (elsewhere inf): over its entries (every T_STEP, where one of its boxes reaches the safe gap ahead of
        the ego's front at its top speed then), the table's bound."""
        count = len(occ.obstacle_ids) + 1
        per = max(int(round(T_STEP / (dt / INSTANTS))), 1)                  # moments per entry step
        entries = np.arange(0, front.size, per)
        t_entry = t0 + entries * (dt / INSTANTS)
        tau = (moments[None, :] - entries[:, None]) * (dt / INSTANTS)
        later = tau >= -1e-9
        k = occ.step[rows]
        ke = entries // INSTANTS                                            # the interval of each entry
        out = np.full((count, front.size), np.inf)
        for c in np.unique(occ.obs[rows]).tolist():
            top = self._top_speed(scene.obstacles[c], t_entry)
            need = front[entries] + self.bound.entry_gap(v[entries], top)
            can = np.zeros(entries.size, dtype=bool)
            for r, kk in zip(rows[occ.obs[rows] == c].tolist(), k[occ.obs[rows] == c].tolist()):
                here = ke == kk
                can[here] |= occ.s_hi[r] >= need[here]
            if not can.any():
                continue
            e = np.flatnonzero(can)                                         # only the entries it can make
            gain = self.bound.least_gain(v[entries[e]][:, None], np.where(later[e], tau[e], 0.0), top[e, None])
            cand = np.where(later[e], front[entries[e]][:, None] + gain, np.inf)
            out[c, moments] = cand.min(axis=0)
        return out

    def _top_speed(self, o, t: np.ndarray) -> np.ndarray:
        """The fastest the obstacle can be at times t: its speed plus its acceleration limit (or the larger
        one it was seen with) since it was measured, no speed limit."""
        lim = self.prediction.bicycle if o.obj_class == ObjClass.BICYCLE else self.prediction.vehicle
        return max(o.v, 0.0) + max(lim.a_max, abs(o.a)) * np.maximum(t - o.t, 0.0)


def _first(hit, rows, k, occ, dt) -> Violation | None:
    if hit.size == 0:
        return None
    first = hit[np.argmin(k[hit])]
    kk = int(k[first])
    return Violation(kk, kk * dt, int(occ.obstacle_ids[occ.obs[rows[first]]]))


def _poses(traj: Trajectory, u: np.ndarray):
    """x, y, yaw, v at fractional sample indices u (linear between samples)."""
    i = np.minimum(np.floor(u).astype(int), len(traj) - 2)
    w = u - i
    yaw = np.unwrap(traj.yaw)
    return tuple(arr[i] * (1 - w) + arr[i + 1] * w for arr in (traj.x, traj.y, yaw, traj.v))


def _footprints(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, vp: VehicleParams) -> np.ndarray:
    """Corners (m, 4, 2) of the vehicle's rectangle at rear-axle poses."""
    u = np.array([-vp.rear_overhang, vp.length - vp.rear_overhang, vp.length - vp.rear_overhang,
                  -vp.rear_overhang])
    w = 0.5 * vp.width * np.array([-1.0, -1.0, 1.0, 1.0])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([x[:, None] + c * u - s * w, y[:, None] + s * u + c * w], axis=-1)


def _sweeps(traj: Trajectory, n: int, vp: VehicleParams, frame: CurvilinearFrame):
    """Per interval k < n: the convex hull of the footprints at its start, SWEEP_POSES poses inside and its
    end (poses interpolated linearly), and the (s, d) bounding box of those corners."""
    u = np.arange(n)[:, None] + np.linspace(0.0, 1.0, SWEEP_POSES + 2)[None, :]
    x, y, yaw, _ = _poses(traj, u.ravel())
    corners = _footprints(x, y, yaw, vp).reshape(n, -1, 2)
    hulls = shapely.convex_hull(shapely.multipoints(corners))
    s, d, ok = frame.to_curvilinear(corners[..., 0], corners[..., 1])
    lo = np.stack([s.min(axis=1), d.min(axis=1)], axis=1)
    hi = np.stack([s.max(axis=1), d.max(axis=1)], axis=1)
    off = ~ok.all(axis=1)                     # a corner off the frame: no box is left out by distance
    lo[off], hi[off] = -np.inf, np.inf
    return hulls, lo, hi


def _box_polygons(frame: CurvilinearFrame, s_lo, s_hi, d_lo, d_hi) -> np.ndarray:
    """Curvilinear boxes as map-frame polygons, their curved edges sampled every EDGE_STEP (at most)."""
    m = int(min(max(np.ceil(np.max(s_hi - s_lo) / EDGE_STEP), 1), 64)) + 1
    t = np.linspace(0.0, 1.0, m)[None, :]
    ss = s_lo[:, None] + (s_hi - s_lo)[:, None] * t                               # (r, m)
    ring_s = np.concatenate([ss, ss[:, ::-1]], axis=1)
    ring_d = np.concatenate([np.repeat(d_lo[:, None], m, 1), np.repeat(d_hi[:, None], m, 1)], axis=1)
    x, y = frame.to_cartesian(ring_s, ring_d)
    return shapely.polygons(np.stack([x, y], axis=-1))


def _box_corners(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                 width: np.ndarray) -> np.ndarray:
    """The corners (m, 4, 2) of boxes centred at (x, y)."""
    a = 0.5 * length[:, None] * np.array([-1.0, -1.0, 1.0, 1.0])
    b = 0.5 * width[:, None] * np.array([-1.0, 1.0, -1.0, 1.0])
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return np.stack([x[:, None] + c * a - s * b, y[:, None] + s * a + c * b], axis=-1)


def _in_lane(lane, x: np.ndarray, y: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Which of the points (x, y) lie in the lane, heading along it."""
    s, d, ok = lane.frame.to_curvilinear(x, y)
    inside = ok & (np.abs(d) <= 0.5 * lane.width)
    return inside & (np.cos(yaw - lane.frame.heading_at(np.where(inside, s, 0.0))) > 0.0)
