"""The predictor (SPOT-style; T-RO 2021 Sec. II Def. 2): the occupancy of every obstacle over the
horizon, per class: lane-following M2 intersected with M1, M1 alone off the lanes, pedestrians' discs,
static footprints, and the unseen road users beyond the sensor range."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..frame import CurvilinearFrame, FrameSet
from ..model import ObjClass, Obstacle
from ..params import ClassLimits, PredictionParams
from ..road import RoadMap
from ..unseen import Phantom
from .lanes import CHAIN_LENGTH, LaneTables, chain_outlines
from .occupancy import OccupancySet, Rows, assemble, boxes
from .reach import capped_reach, closest_distance, furthest_distance, pedestrian_reach


@dataclass(frozen=True)
class EgoLanes:
    """The ego's lanes (its route's), the lanes its footprint is in at the prediction's start, and its
    extent along the reference path then, and its stopping distance for rule 2's gap (eq. 4's ego terms)."""

    lanes: frozenset[str]
    rear: float
    front: float
    occupied: frozenset[str] = frozenset()
    stopping: float = 0.0


def map_tables(road: RoadMap, shared: dict) -> None:
    """Fill ``shared`` with what every Predictor of the map uses: all lane frames as one set (obstacles onto
    lanes), each lane's same-direction neighbours, and every lane's chain outlines."""
    if "lane_frames" not in shared:
        shared["lane_frames"] = FrameSet([road.lanes[lid].frame for lid in road.lanes])
    if "neighbours" not in shared:
        shared["neighbours"] = {lid: road.same_direction_neighbours(lid) for lid in road.lanes}
    for lid in road.lanes:
        chain_outlines(road, lid, CHAIN_LENGTH, shared)


class Predictor:
    """Computes OccupancySets on one road map for one reference frame (tables built once)."""

    def __init__(self, road: RoadMap, ref: CurvilinearFrame, params: PredictionParams,
                 chain_length: float = CHAIN_LENGTH, shared: dict | None = None) -> None:
        """``shared``: what does not depend on the reference frame, for every Predictor of one map."""
        self.road = road
        self.ref = ref
        self.p = params
        shared = {} if shared is None else shared
        self.tables = LaneTables(road, ref, chain_length, shared)
        self.lane_ids = list(road.lanes)
        map_tables(road, shared)
        self.lane_frames = shared["lane_frames"]
        self._neigh = shared["neighbours"]
        self._reach_memo: dict[tuple[str, ...], tuple[np.ndarray, float]] = {}
        self._lane_index = {lid: j for j, lid in enumerate(self.lane_ids)}
        # every lane's chains as flat arrays: lane j owns chains chain_start[j] .. chain_start[j+1]-1
        chains = [ch for lid in self.lane_ids for ch in self.tables.chains[lid]]
        self._chain_start = np.cumsum([0] + [len(self.tables.chains[lid]) for lid in self.lane_ids])
        self._chain_offset = np.array([ch.offset for ch in chains], dtype=np.int64)
        self._chain_count = np.array([ch.count for ch in chains], dtype=np.int64)
        self._chain_first = np.array([ch.first for ch in chains], dtype=np.int64)
        self._chain_length = np.array([ch.length for ch in chains])
        self._chain_same = np.array([ch.same_dir for ch in chains], dtype=bool)
        # lateral extent of all lanes near the reference path (for the "can it reach the road" test)
        spans = np.abs(self.tables.d_extent).ravel()
        finite = spans[np.isfinite(spans)]
        self.road_half_width = (float(np.max(finite)) if finite.size else 0.0) + params.frame_margin

    def limits(self, cls: ObjClass) -> ClassLimits | None:
        if cls in (ObjClass.CAR, ObjClass.TRUCK, ObjClass.MOTORCYCLE):
            return self.p.vehicle
        if cls == ObjClass.BICYCLE:
            return self.p.bicycle
        if cls == ObjClass.UNKNOWN:
            return self.p.unknown
        return None

    def _reachable(self, located: tuple[str, ...]) -> tuple[np.ndarray, float]:
        """Lane indices of reachable_lanes(located) (its order) and their highest speed limit (memoised: the
        map does not change)."""
        hit = self._reach_memo.get(located)
        if hit is None:
            lanes = self.reachable_lanes(list(located))
            hit = self._reach_memo[located] = (np.array([self._lane_index[lid] for lid in lanes], dtype=np.int64),
                                               max(self.road.lanes[lid].speed_limit for lid in lanes))
        return hit

    def lanes_touched(self, x: np.ndarray, y: np.ndarray, yaw: float) -> frozenset[str]:
        """The lanes (heading along ``yaw``) containing any of the points (x, y): those a footprint is in."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        s_all, d_all, active = self.lane_frames.project(x, y)
        return frozenset(self.lane_ids[j] for j in active.tolist()
                         if self._in_lane(j, s_all[j], d_all[j], np.full(x.shape, yaw)).any())

    def _in_lane(self, j: int, s: np.ndarray, d: np.ndarray, yaw: np.ndarray, widen: float = 0.0) -> np.ndarray:
        """Points projected to (s, d) on lane j that lie in it (or within ``widen`` of its edges) with a heading
        along it."""
        lane = self.road.lanes[self.lane_ids[j]]
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(s) & (np.abs(d) <= 0.5 * lane.width + widen) & (s >= 0) & (s <= lane.length)
        h = lane.frame.heading_at(np.where(inside, s, 0.0))
        return inside & (np.abs(np.remainder(yaw - h + math.pi, 2 * math.pi) - math.pi) <= self.p.heading_tolerance)

    def _locate_strays(self, on_lane: np.ndarray, s_all: np.ndarray, d_all: np.ndarray, active: np.ndarray,
                       yaw: np.ndarray, following: np.ndarray) -> None:
        """Lane-following obstacles whose centre is in no lane but within ``lane_edge_tolerance`` of one (a
        gap between lanes drawn apart, the road's edge) are on the lanes that near (in place)."""
        stray = following & ~on_lane.any(axis=0)
        if not stray.any() or self.p.lane_edge_tolerance <= 0:
            return
        for j in active.tolist():
            on_lane[j] |= stray & self._in_lane(j, s_all[j], d_all[j], yaw, self.p.lane_edge_tolerance)

    def _touched(self, attrs: np.ndarray, centred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lanes, obstacles): the lanes (heading along the obstacle's) its footprint's corners are in, for the
        obstacles marked ``centred`` (lane-following ones whose centre is on a lane). A vehicle over a lane
        line is in both lanes: a lane box covers only its lane's band, and its entry into the other lane has
        happened (rule 2 is not for it). With how deep its footprint reaches into each lane [m]."""
        x, y, yaw, _, length, width = attrs
        out = np.zeros((len(self.lane_ids), x.size), dtype=bool)
        depth = np.zeros((len(self.lane_ids), x.size))
        if not centred.any():
            return out, depth
        c, s = np.cos(yaw), np.sin(yaw)
        u = np.array([-0.5, 0.5, 0.5, -0.5])[:, None] * length
        w = np.array([-0.5, -0.5, 0.5, 0.5])[:, None] * width
        cx, cy = (x + c * u - s * w).ravel(), (y + s * u + c * w).ravel()     # (4 * n,) corner-major
        s_all, d_all, active = self.lane_frames.project(cx, cy)
        owner = np.tile(np.arange(x.size), 4)
        for j in active.tolist():
            hit = self._in_lane(j, s_all[j], d_all[j], np.tile(yaw, 4)) & centred[owner]
            out[j, owner[hit]] = True
            np.maximum.at(depth[j], owner[hit], 0.5 * self.road.lanes[self.lane_ids[j]].width - np.abs(d_all[j][hit]))
        return out, depth

    def _ego_mask(self, ego: EgoLanes) -> np.ndarray:
        return np.array([lid in ego.occupied for lid in self.lane_ids], dtype=bool)

    def _ego_rows(self, ego: EgoLanes) -> np.ndarray:
        return np.flatnonzero(self._ego_mask(ego))

    def _beside(self, ego: EgoLanes | None, attrs: np.ndarray, centre: np.ndarray, touched: np.ndarray,
                depth: np.ndarray) -> np.ndarray:
        """Per obstacle, how far to widen its lane boxes (0: not at all): rule BESIDE holds a vehicle whose
        centre is outside the lanes the ego is in, whose footprint reaches into one of them, beside the ego
        (its front ahead of the ego's rear, its rear less than rule 2's gap ahead of the ego's front): it goes
        no deeper while it is that close, so its own lanes' boxes reach that far (plus the rule's tolerance)
        into the ego's, and any deeper position is a cut-in (rule 2). One seen moving into the ego's lane
        faster than ``beside_lateral_speed`` breaks the rule: it is in the ego's lane, free to move in it."""
        out = np.zeros(attrs.shape[1])
        if ego is None or not ego.occupied:
            return out
        rows = self._ego_rows(ego)
        cand = touched[rows].any(axis=0) & ~centre[rows].any(axis=0)
        if not cand.any():
            return out
        x, y, yaw, v, length, width = attrs
        s, d, ok = self.ref.to_curvilinear(x, y)
        gap = np.maximum(ego.stopping - np.maximum(v, 0.0) ** 2 / (2 * self.p.vehicle.a_max), 0.0)
        rel = yaw - self.ref.heading_at(np.nan_to_num(s))
        es = np.abs(0.5 * length * np.cos(rel)) + np.abs(0.5 * width * np.sin(rel))
        with np.errstate(invalid="ignore"):
            # moving into the ego's lane faster than lane keeping does: a lane change seen, no rule to hold it
            inward = -np.sign(d) * v * np.sin(rel) > self.p.beside_lateral_speed
            beside = cand & ok & ~inward & (s - es < ego.front + gap) & (s + es > ego.rear)
        out[beside] = depth[np.ix_(rows, np.flatnonzero(beside))].max(axis=0) + self.p.beside_tolerance
        return out

    def reachable_lanes(self, start: list[str]) -> list[str]:
        """Lanes reachable by legal lane changes (same-direction neighbours, transitively)."""
        seen = list(start)
        i = 0
        while i < len(seen):
            for n in self._neigh[seen[i]]:
                if n in seen:
                    continue
                if self.road.lanes[n].kind == "shoulder" and not self.p.others_use_shoulder:
                    continue
                seen.append(n)
            i += 1
        return seen

    def predict(self, obstacles: tuple[Obstacle, ...], t0: float, dt: float, steps: int,
                ego: EgoLanes | None = None,
                relevant: np.ndarray | None = None, phantoms: tuple[Phantom, ...] = ()) -> OccupancySet:
        """Occupancy of every obstacle over the intervals [t0 + k dt, t0 + (k+1) dt], k < steps.

        ``ego``: the ego's lanes and extent at t0, to mark the rows of vehicles changing into them
        (``OccupancySet.cut_in``). None: no row is marked.
        ``relevant``: (steps,) upper bounds on s; boxes of interval k lying wholly beyond relevant[k] are
        left out (the caller's bound on where the ego can be; verify.py). None: every box.
        ``phantoms``: unseen road users beyond the sensor range (verifier.unseen), after the obstacles.
        """
        # long: the per-class dispatch and the gathering of the lane-following obstacles' columns are one
        # pass over the obstacles (their rows are then assembled at once, vectorised, in _lane_following)
        p = self.p
        margin = (p.frame_margin + p.tracking_margin_lon, p.frame_margin + p.tracking_margin_lat)   # (s, d)
        k = np.arange(steps)
        parts: list[Rows] = []
        n = len(obstacles)
        on_lane = np.zeros((len(self.lane_ids), n), dtype=bool)    # obstacle i located on lane j
        s_proj = np.full((len(self.lane_ids), n), np.nan)             # its arc length on lane j
        ok_proj = np.zeros((len(self.lane_ids), n), dtype=bool)
        sliver = np.zeros(n)                                          # _beside
        if n:
            # per-obstacle attributes once: (x, y, yaw, v, length, width) columns
            attrs = np.array([(o.x, o.y, o.yaw, o.v, o.length, o.width) for o in obstacles], dtype=float).T
            ox, oy, oyaw = attrs[0], attrs[1], attrs[2]
            # (lane, obstacle) projections once per lane, vectorised over obstacles (as lists: the loop
            # below is scalar): on the lane, within its width and length, heading along it
            s_all, d_all, active = self.lane_frames.project(ox, oy)
            for j in active.tolist():                   # lanes whose band may hold an obstacle
                on_lane[j] = self._in_lane(j, s_all[j], d_all[j], oyaw)
                s_proj[j] = s_all[j]
                ok_proj[j] = np.isfinite(s_all[j])
            following = np.array([getattr(self.limits(o.obj_class), "lane_following", False) for o in obstacles],
                                 dtype=bool)
            self._locate_strays(on_lane, s_all, d_all, active, oyaw, following)
            touched, depth = self._touched(attrs, on_lane.any(axis=0) & following)
            sliver = self._beside(ego, attrs, on_lane, touched, depth)
            on_lane |= touched
        if sliver.any():                     # rule BESIDE: not in the ego's lane, held at its depth (_beside)
            on_lane[np.ix_(self._ego_rows(ego), np.flatnonzero(sliver))] = False
        located_on: list[list[str]] = [[] for _ in range(n)]
        for j, i in zip(*(q.tolist() for q in np.nonzero(on_lane))):
            located_on[i].append(self.lane_ids[j])
        taus: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        lf_i, lf_a, lf_vm, lf_vs, lf_t, lf_reach, lf_loc = [], [], [], [], [], [], []
        for i, o in enumerate(obstacles):
            tau = taus.get(o.t)
            if tau is None:                                  # objects of one list share their time stamp
                tau = taus[o.t] = (np.maximum(t0 + k * dt - o.t, 0.0), np.maximum(t0 + (k + 1) * dt - o.t, 0.0))
            tau_a, tau_b = tau
            if o.obj_class == ObjClass.STATIC:
                parts.append(self._static(i, o, k, margin))
                continue
            if o.obj_class == ObjClass.PEDESTRIAN:
                parts.append(self._pedestrian(i, o, k, tau_a, tau_b, margin))
                continue
            lim = self.limits(o.obj_class)
            a_max = max(lim.a_max, abs(o.a))                 # observed violation: enlarge a_max
            backward = o.v < -0.1                            # observed violation: allow backward
            located = ()
            if lim.lane_following and not backward:
                located = tuple(located_on[i])
            if not located:
                parts.append(self._m1_only(i, o, k, tau_a, tau_b, lim, a_max, margin))
                continue
            reach, v_limit = self._reachable(located)
            vmax = v_limit * (1 + lim.speeding_factor)
            if o.v > vmax:
                vmax = math.inf                                # observed violation: drop the speed limit
            lf_i.append(i)
            lf_a.append(a_max)
            lf_vm.append(vmax)
            lf_vs.append(lim.v_switch)
            lf_t.append(o.t)
            lf_reach.append(reach)
            lf_loc.append(located)
        if lf_i:
            pairs = self._pairs(lf_i, lf_reach, lf_loc, s_proj, ok_proj, ego, obstacles)
            if pairs[0].size:
                tau_of = [taus[t] for t in lf_t]
                lf_obs = (np.array(lf_i), np.array(lf_a), np.array(lf_vm), np.array(lf_vs), tau_of)
                parts.append(self._lane_following(pairs, obstacles, lf_obs, k, margin, relevant,
                                                  np.take(attrs, lf_obs[0], axis=1), sliver[lf_obs[0]]))
        if phantoms:
            parts.append(self._phantom_rows(n, phantoms, t0, dt, k, margin))
        if relevant is not None:
            # boxes wholly beyond relevant[k] (the comparison is False for the NaN rows of a masked part)
            # (cut-in rows are kept: where a changer may enter depends on them, verifier.cut_in)
            parts = [part.masked((part.s_lo <= relevant[part.step]) | part.cut_in) for part in parts]
        ids = tuple(o.obj_id for o in obstacles) + tuple(-(i + 1) for i in range(len(phantoms)))
        return assemble(parts, t0, dt, steps, ids)

    def _phantom_rows(self, first: int, phantoms: tuple[Phantom, ...], t0: float, dt: float, k: np.ndarray,
                      margin: tuple[float, float]) -> Rows:
        """Rows of the unseen road users: along every chain from a phantom's lane, [s, s + v_max t + length]
        at full lane width (it may have any speed up to v_max, or stand)."""
        K = len(k)
        idx, step, lo, hi, owner = [], [], [], [], []
        for i, ph in enumerate(phantoms):
            j = self._lane_index[ph.lane_id]
            tb = np.maximum(t0 + (k + 1) * dt - ph.t, 0.0)
            for c in range(int(self._chain_start[j]), int(self._chain_start[j + 1])):
                clen = float(self._chain_length[c])
                idx.append(np.full(K, c))
                step.append(k)
                lo.append(np.full(K, min(max(ph.s, 0.0), clen)))
                hi.append(np.clip(ph.s + ph.v_max * tb + ph.length, 0.0, clen))
                owner.append(np.full(K, first + i))
        if not idx:
            return boxes(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), *([np.zeros(0)] * 4), margin,
                            0.0)
        c = np.concatenate(idx)
        s_lo, s_hi, d_lo, d_hi = self.tables.query(self._chain_offset[c], self._chain_count[c],
                                                   self._chain_first[c], np.concatenate(lo), np.concatenate(hi))
        a_brake = np.array([self.p.vehicle.a_max if ph.v_max > 0 else 0.0 for ph in phantoms])
        own = np.concatenate(owner)
        return boxes(np.concatenate(step), own, s_lo, s_hi, d_lo, d_hi, margin, a_brake[own - first])

    # ------------------------------------------------------------------ lane following (M2 ∩ M1)
    def _pairs(self, lf_i, lf_reach, lf_loc, s_proj, ok_proj, ego: EgoLanes | None, obstacles):
        """Every (lane-following obstacle, reachable lane chain) pair on which it projects: its row among
        the lane-following obstacles, the chain index, the arc length on the lane and whether the pair is a
        cut-in (a chain from one of the ego's lanes, its route's and those its footprint is in, that is not
        the obstacle's own, or the own lane of a vehicle behind the ego: in a lane the ego is in, a vehicle
        behind it is its follower there). In the order obstacle, reachable lane (its own lanes first), chain."""
        lens = np.array([len(r) for r in lf_reach])
        lane = np.concatenate(lf_reach)
        owner = np.repeat(np.arange(len(lf_i)), lens)
        obs = np.asarray(lf_i)[owner]
        # the first len(located) lanes of a reach list are the obstacle's own (reachable_lanes)
        own = (np.arange(lane.size) - np.repeat(np.cumsum(lens) - lens, lens)
               < np.repeat(np.array([len(loc) for loc in lf_loc]), lens))
        ok = ok_proj[lane, obs]
        lane, owner, obs, own = lane[ok], owner[ok], obs[ok], own[ok]
        cut_in = np.zeros(lane.size, dtype=bool)
        may_follow = np.ones(lane.size, dtype=bool)
        if ego is not None and lane.size:
            in_ego = np.array([lid in ego.lanes or lid in ego.occupied for lid in self.lane_ids], dtype=bool)
            behind, on_frame = self._behind(ego, [obstacles[i] for i in lf_i])
            leads = ~behind & np.array([not ego.occupied.isdisjoint(loc) for loc in lf_loc], dtype=bool)
            cut_in = in_ego[lane] & (~own | behind[owner]) & ~leads[owner]
            # a follower is wholly behind the ego, or comes along its lane from off the frame (judged where
            # it enters the ego's band): one beside the ego in its lane is a leader (rule FOLLOWER)
            may_follow = (behind | ~on_frame)[owner]
        s0 = s_proj[lane, obs]
        cs = self._chain_start[lane]
        nch = self._chain_start[lane + 1] - cs
        rep = np.repeat(np.arange(lane.size), nch)
        within = np.arange(rep.size) - np.repeat(np.cumsum(nch) - nch, nch)
        return owner[rep], cs[rep] + within, s0[rep], cut_in[rep], may_follow[rep]

    def _behind(self, ego: EgoLanes, obs: list[Obstacle]) -> tuple[np.ndarray, np.ndarray]:
        """Per obstacle: wholly behind the ego's rear along the reference path (its front behind it), and
        whether its position is on the reference frame at all."""
        if not obs:
            return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
        s, _, ok = self.ref.to_curvilinear(np.array([o.x for o in obs]), np.array([o.y for o in obs]))
        half = 0.5 * np.hypot([o.length for o in obs], [o.width for o in obs])
        return ok & (s + half < ego.rear), ok

    def _lane_following(self, pairs, obstacles, lf_obs, k, margin, relevant=None, attrs=None,
                        sliver: np.ndarray | None = None) -> Rows:
        """M2 along every (obstacle, reachable lane chain) pair, clipped by the obstacle's M1 box.

        The reach along the lane (closest / furthest distance) depends only on the
        obstacle, so it is computed once per obstacle and gathered for its pairs. ``relevant``: boxes
        whose least s exceeds relevant[k] are dropped before the M1 clipping (see ``predict``). ``attrs``:
        the (x, y, yaw, v, length, width) rows of the lane-following obstacles (None: from the obstacles).
        ``sliver``: per lane-following obstacle, how far its boxes reach past its lanes (``_beside``).
        """
        # long: every step is a whole-array operation over all (pair, interval) boxes at once; the shared
        # (P, K) arrays would otherwise be passed between helpers on the prediction's hot path
        row, chain, s0, cut_in_p, may_follow = pairs
        P = row.size
        K = len(k)
        which, a, vm, vs, tau_of = lf_obs
        a, vm, vs = a[:, None], vm[:, None], vs[:, None]
        if all(t is tau_of[0] for t in tau_of):          # one time stamp (the usual object list)
            ta = np.broadcast_to(tau_of[0][0], (len(tau_of), K))
            tb = np.broadcast_to(tau_of[0][1], (len(tau_of), K))
        else:
            ta = np.stack([t[0] for t in tau_of])
            tb = np.stack([t[1] for t in tau_of])
        lf = [obstacles[i] for i in which]
        if attrs is None:
            attrs = np.array([(o.x, o.y, o.yaw, o.v, o.length, o.width) for o in lf], dtype=float).T
        v0 = attrs[3][:, None]
        half_o = 0.5 * attrs[4][:, None]
        near = closest_distance(v0, ta, a) - half_o                      # (O, K)
        far = furthest_distance(v0, tb, a, vs, vm) + half_o
        stop_o = np.maximum(v0[:, 0], 0) ** 2 / (2 * a[:, 0]) - half_o[:, 0]
        off = self._chain_offset[chain]
        cnt = self._chain_count[chain]
        first = self._chain_first[chain]
        clen = self._chain_length[chain][:, None]
        same = self._chain_same[chain]
        sig0 = s0[:, None]
        lo = np.clip(sig0 + near[row], 0.0, clen)
        hi = np.clip(sig0 + far[row], 0.0, clen)
        O = np.repeat(off, K)
        C = np.repeat(cnt, K)
        s_lo, s_hi, d_lo, d_hi = self.tables.query(O, C, np.repeat(first, K), lo.ravel(), hi.ravel())
        if sliver is not None and sliver.any():
            w = np.repeat(sliver[row], K)
            d_lo, d_hi = d_lo - w, d_hi + w
        pair = np.repeat(np.arange(P), K)              # pair and interval of each flat entry
        step = np.tile(k, P)
        if relevant is not None:
            # M1 only raises s_lo: a box dropped here would stay beyond relevant[k] after the clipping (cut-in
            # rows stay: where a changer may enter depends on them)
            idx = np.flatnonzero((s_lo - margin[0] <= relevant[step]) | cut_in_p[pair])
            s_lo, s_hi, d_lo, d_hi, pair, step = s_lo[idx], s_hi[idx], d_lo[idx], d_hi[idx], pair[idx], step[idx]
        # earliest stop position of the max-braking behaviour, through the slab table
        stop_sig = np.clip(sig0[:, 0] + stop_o[row], 0.0, clen[:, 0] - 1e-9)
        stop_idx = self.tables.slab(off, cnt, first, stop_sig)
        stop = self.tables.slab_s_lo[stop_idx][pair]
        sameK = same[pair]
        s_stop = np.where(sameK, np.maximum(s_lo, stop), s_lo)
        # M1: clip with the acceleration-based box where it is informative (first seconds), and only for
        # the (obstacle, interval) pairs that still have a box
        obs_row = row[pair]
        need = None
        if relevant is not None:
            need = np.zeros((len(lf), K), dtype=bool)
            need[obs_row, step] = True
        b = self._disc_boxes(lf, ta, tb, a[:, 0], limit_width=12.0, need=need, attrs=attrs)
        at = obs_row * K + step
        S0, S1, D0, D1 = (np.take(q, at) for q in b)
        s_lo = np.maximum(s_lo, S0)
        s_hi = np.minimum(s_hi, S1)
        d_lo = np.maximum(d_lo, D0)
        d_hi = np.minimum(d_hi, D1)
        s_stop = np.maximum(s_stop, s_lo)
        ob = which[obs_row]
        ab = a[obs_row, 0]
        keep = (s_lo <= s_hi) & (d_lo <= d_hi) & np.isfinite(s_lo) & np.isfinite(d_lo)
        # unfiltered columns and their mask: _assemble selects and sorts the rows in one gather
        ms, md = margin
        cut = cut_in_p[pair]
        v_hi = np.minimum(np.maximum(v0[obs_row, 0], 0.0) + a[obs_row, 0] * tb[obs_row, step],
                          np.maximum(vm[obs_row, 0], v0[obs_row, 0]))
        return Rows(step=step, obs=ob, s_lo=s_lo - ms, s_hi=s_hi + ms, d_lo=d_lo - md, d_hi=d_hi + md,
                    s_stop=s_stop - ms, a_brake=ab, follow=sameK & ~cut & may_follow[pair], cut_in=cut, v_hi=v_hi,
                    keep=keep)

    def _disc_boxes(self, obs: list[Obstacle], ta: np.ndarray, tb: np.ndarray, a_max: np.ndarray,
                    limit_width: float, body: np.ndarray | None = None, need: np.ndarray | None = None,
                    attrs: np.ndarray | None = None) -> list[np.ndarray]:
        """M1 for several obstacles at once (rows): centre moving at v0 along the heading, disc
        0.5 a_max t^2, plus the body; boxes (O, K) with +-inf where uninformative, off the frame or not
        in ``need`` (an (O, K) mask; None: everywhere). ``attrs``: the obstacles' (x, y, yaw, v, length,
        width) rows, if the caller has them."""
        O, K = ta.shape
        out = [np.full((O, K), -np.inf), np.full((O, K), np.inf), np.full((O, K), -np.inf),
               np.full((O, K), np.inf)]
        rad = 0.5 * a_max[:, None] * tb * tb
        use = rad <= limit_width
        if need is not None:
            use &= need
        if not np.any(use):
            return out
        if attrs is None:
            attrs = np.array([(o.x, o.y, o.yaw, o.v, o.length, o.width) for o in obs], dtype=float).T
        x, y, yaw, v = (attrs[j][:, None] for j in range(4))
        # interval k spans the sample times ta[k] and tb[k] = ta[k+1]: project each sample once
        times = np.concatenate([ta[:, :1], tb], axis=1)                      # (O, K+1)
        need = np.zeros((O, K + 1), dtype=bool)
        need[:, :-1] = use
        need[:, 1:] |= use
        tt = times[need]
        X = np.broadcast_to(x, (O, K + 1))[need] + np.broadcast_to(v * np.cos(yaw), (O, K + 1))[need] * tt
        Y = np.broadcast_to(y, (O, K + 1))[need] + np.broadcast_to(v * np.sin(yaw), (O, K + 1))[need] * tt
        s_pts, d_pts, _ = self.ref.to_curvilinear(X, Y)
        S = np.full((O, K + 1), np.nan)
        D = np.full((O, K + 1), np.nan)
        S[need] = s_pts
        D[need] = d_pts
        sa, sb = S[:, :-1][use], S[:, 1:][use]
        da, db = D[:, :-1][use], D[:, 1:][use]
        ok2 = np.isfinite(sa) & np.isfinite(sb)
        if body is None:
            L = np.broadcast_to(attrs[4][:, None], (O, K))[use]
            W = np.broadcast_to(attrs[5][:, None], (O, K))[use]
            rel = np.broadcast_to(yaw, (O, K))[use] - self.ref.heading_at(np.nan_to_num(sa))
            es = np.abs(0.5 * L * np.cos(rel)) + np.abs(0.5 * W * np.sin(rel))
            ed = np.abs(0.5 * L * np.sin(rel)) + np.abs(0.5 * W * np.cos(rel))
        else:
            es = ed = np.broadcast_to(body[:, None], (O, K))[use]
        r = rad[use]
        rows, cols = np.nonzero(use)
        rows, cols = rows[ok2], cols[ok2]
        out[0][rows, cols] = (np.minimum(sa, sb) - es - r)[ok2]
        out[1][rows, cols] = (np.maximum(sa, sb) + es + r)[ok2]
        out[2][rows, cols] = (np.minimum(da, db) - ed - r)[ok2]
        out[3][rows, cols] = (np.maximum(da, db) + ed + r)[ok2]
        return out

    def _require_in_band(self, o: Obstacle, reach: float) -> None:
        """An obstacle outside the frame band is irrelevant only if it cannot reach the road in time."""
        s0, d0, ok = self.ref.to_curvilinear(o.x, o.y)
        if ok[0]:
            return
        dist = float(np.min(np.hypot(self.ref.points[:, 0] - o.x, self.ref.points[:, 1] - o.y)))
        if dist - reach - 0.5 * math.hypot(o.length, o.width) > self.road_half_width:
            return
        raise InputError(f"obstacle {o.obj_id} at ({o.x:.1f}, {o.y:.1f}) is outside the verification band "
                         f"({self.ref.band:.0f} m) but could reach the road within the horizon")

    def _m1_only(self, i, o, k, ta, tb, lim, a_max, margin) -> Rows:
        """Vehicles on no lane (or wrong-way, or unknown class): M1 with a speed cap only."""
        cap = lim.v_max_absolute if o.v <= lim.v_max_absolute else math.inf
        reach = capped_reach(abs(o.v), tb, a_max, cap)
        return self._disc_within_reach(i, o, k, ta, tb, a_max, reach, math.hypot(o.length, o.width) / 2, None,
                                       margin)

    def _pedestrian(self, i, o, k, ta, tb, margin) -> Rows:
        p = self.p
        vmax = p.pedestrian_v_max if abs(o.v) <= p.pedestrian_v_max else math.inf
        a_max = max(p.pedestrian_a_max, abs(o.a))
        body = max(p.pedestrian_radius, 0.5 * math.hypot(o.length, o.width))
        reach = pedestrian_reach(o.v, tb, a_max, vmax)
        return self._disc_within_reach(i, o, k, ta, tb, a_max, reach, body, np.array([body]), margin)

    def _disc_within_reach(self, i, o, k, ta, tb, a_max, reach, body, disc_body, margin) -> Rows:
        """M1 intersected with the disc of all positions within ``reach`` (+ body) of the start."""
        self._require_in_band(o, float(reach[-1]) if len(reach) else 0.0)
        b = [q[0] for q in self._disc_boxes([o], ta[None], tb[None], np.array([a_max]), limit_width=math.inf,
                                            body=disc_body)]
        s0, d0, ok = self.ref.to_curvilinear(o.x, o.y)
        if ok[0]:
            b[0] = np.maximum(b[0], s0[0] - reach - body)
            b[1] = np.minimum(b[1], s0[0] + reach + body)
            b[2] = np.maximum(b[2], d0[0] - reach - body)
            b[3] = np.minimum(b[3], d0[0] + reach + body)
        return self._rows(i, k, b, margin, a_max)

    def _static(self, i, o, k, margin) -> Rows:
        c, s_ = math.cos(o.yaw), math.sin(o.yaw)
        hl, hw = 0.5 * o.length, 0.5 * o.width
        # footprint corners plus edge midpoints (curved frames bend straight edges slightly)
        u = np.array([1, 1, -1, -1, 1, -1, 0, 0, 0])
        w = np.array([1, -1, 1, -1, 0, 0, 1, -1, 0])
        xs = o.x + c * hl * u - s_ * hw * w
        ys = o.y + s_ * hl * u + c * hw * w
        s, d, ok = self.ref.to_curvilinear(xs, ys)
        K = len(k)
        if not np.all(ok):
            b = [np.full(K, np.inf), np.full(K, -np.inf), np.full(K, np.inf), np.full(K, -np.inf)]
        else:
            b = [np.full(K, s.min()), np.full(K, s.max()), np.full(K, d.min()), np.full(K, d.max())]
        return self._rows(i, k, b, margin, 0.0)

    def _rows(self, i, k, b, margin, a_brake) -> Rows:
        """Rows of one obstacle's boxes, grown by ``margin`` = (along s, along d)."""
        s_lo, s_hi, d_lo, d_hi = b
        ms, md = margin
        keep = np.isfinite(s_lo) & np.isfinite(s_hi) & np.isfinite(d_lo) & np.isfinite(d_hi) & (s_lo <= s_hi)
        n = int(np.sum(keep))
        return Rows(step=k[keep], obs=np.full(n, i), s_lo=s_lo[keep] - ms, s_hi=s_hi[keep] + ms, d_lo=d_lo[keep] - md,
                    d_hi=d_hi[keep] + md, s_stop=s_lo[keep] - ms, a_brake=np.full(n, a_brake),
                    follow=np.zeros(n, dtype=bool), cut_in=np.zeros(n, dtype=bool), v_hi=np.full(n, np.inf))
