"""Set-based prediction of all legal behaviours (SPOT-style; T-RO 2021 Sec. II Def. 2).

Occupancies are over-approximated per time interval [t_k, t_k+1] by axis-aligned boxes in the
curvilinear frame of the ego's reference path: lane-following occupancy M2 along every lane reachable by
legal lane changes, intersected with the acceleration-based occupancy M1; pedestrians by an
acceleration- and speed-bounded disc; static obstacles by their footprint. Boxes are raw (not yet
enlarged by the ego's circles: ``OccupancySet.enlarged``) and include the frame and tracking margins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .frame import CurvilinearFrame, FrameSet
from .model import ObjClass, Obstacle
from .params import ClassLimits, PredictionParams
from .road import RoadMap
from .unseen import Phantom

SLAB = 1.0   # arc-length resolution of the lane tables [m]


# ----------------------------------------------------------------------------- 1-D reach formulas
def closest_distance(v0, t, a_max, backward=False):
    """ξ_closest(t): least distance travelled along the lane by full braking, no backward driving."""
    v0 = np.asarray(v0, dtype=float)
    t = np.asarray(t, dtype=float)
    if backward:
        return v0 * t - 0.5 * a_max * t * t
    v = np.maximum(v0, 0.0)
    t1 = np.minimum(t, v / a_max)
    return v * t1 - 0.5 * a_max * t1 * t1


def furthest_distance(v0, t, a_max, v_switch, v_max):
    """ξ_furthest(t): full acceleration up to v_s, then a_max*v_s/v up to v_max, then constant v_max."""
    # per-obstacle terms stay in their own (smaller) shapes; only the t-dependent ones broadcast
    v0, t, a_max, v_switch, v_max = (np.asarray(q, dtype=float) for q in (v0, t, a_max, v_switch, v_max))
    v0 = np.maximum(v0, 0.0)
    vm = np.maximum(v_max, v0)                      # a faster observation already dropped the cap
    v1 = np.minimum(np.maximum(v0, np.minimum(v_switch, vm)), vm)
    t1 = (v1 - v0) / a_max
    with np.errstate(invalid="ignore", divide="ignore"):
        av = a_max * v_switch
        t2 = np.where(np.isfinite(vm), t1 + (vm * vm - v1 * v1) / (2 * av), np.inf)
        t2 = np.where(v1 >= vm, t1, t2)
        ta = np.minimum(t, t1)
        out = v0 * ta + 0.5 * a_max * ta * ta
        tb = np.clip(t - t1, 0.0, np.maximum(t2 - t1, 0.0))
        vb = np.sqrt(v1 * v1 + 2 * av * tb)
        phase2 = np.where(np.isfinite(av) & (tb > 0), (vb ** 3 - v1 ** 3) / (3 * av), 0.0)
        out = out + phase2
        v_end2 = np.where(tb > 0, vb, v1)
        tc = np.maximum(t - np.maximum(t2, t1), 0.0)
        out = out + np.where(tc > 0, v_end2 * tc, 0.0)
    return out


def pedestrian_reach(v0, t, a_max, v_max):
    """Radius bound of a pedestrian's reachable disc around its start: speed capped at v_max."""
    v0 = abs(float(v0))
    t = np.asarray(t, dtype=float)
    if not math.isfinite(v_max) or v0 >= v_max:
        return v0 * t + 0.5 * a_max * t * t if not math.isfinite(v_max) else v0 * t
    t1 = (v_max - v0) / a_max
    ta = np.minimum(t, t1)
    return v0 * ta + 0.5 * a_max * ta * ta + v_max * np.maximum(t - t1, 0.0)


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True, eq=False)
class OccupancySet:
    """Boxes [s_lo, s_hi] x [d_lo, d_hi] per time interval k, sorted by k (``offsets`` is CSR).

    ``s_stop``: a lower bound on s_b + v_b^2 / (2 |a_b|) of the obstacle (its earliest possible stop),
    used by the safe-distance terminal constraint (eq. 4, 26). ``same_dir``: the box comes from a lane
    running along the reference path. ``follow``: the row comes from lane-following along the reference
    direction, so its obstacle can be a legal follower (Sec. V-C: rear traffic keeps its distance); never a
    cut-in row.
    ``cut_in``: the row is a vehicle's possible position in one of the ego's lanes that it can only reach by
    changing into that lane ahead of the ego (a vehicle from another lane, or one behind the ego in its
    lane overtaking and coming back): legal only where rule 2 of the assumptions allows (verifier.cut_in).
    ``v_hi``: an upper bound on the obstacle's speed at the end of the row's interval (inf: none known).
    """

    t0: float
    dt: float
    steps: int
    step: np.ndarray
    obs: np.ndarray
    s_lo: np.ndarray
    s_hi: np.ndarray
    d_lo: np.ndarray
    d_hi: np.ndarray
    s_stop: np.ndarray
    a_brake: np.ndarray
    follow: np.ndarray
    cut_in: np.ndarray
    v_hi: np.ndarray
    offsets: np.ndarray
    obstacle_ids: tuple[int, ...]

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def interval(self, k0: int, k1: int) -> slice:
        """Rows of time intervals k0 <= k < k1."""
        k0 = max(0, min(k0, self.steps))
        k1 = max(0, min(k1, self.steps))
        return slice(int(self.offsets[k0]), int(self.offsets[k1]))

    def at(self, k: int) -> np.ndarray:
        """Boxes of interval k as rows (s_lo, s_hi, d_lo, d_hi)."""
        sl = self.interval(k, k + 1)
        return np.stack([self.s_lo[sl], self.s_hi[sl], self.d_lo[sl], self.d_hi[sl]], axis=1)

    def enlarged(self, radius: float) -> np.ndarray:
        """All boxes grown by ``radius`` (Minkowski sum with a disc is inside the grown box; Sec. IV)."""
        return np.stack([self.s_lo - radius, self.s_hi + radius, self.d_lo - radius, self.d_hi + radius], axis=1)


@dataclass(frozen=True)
class EgoLanes:
    """The ego's lanes (its route's), the lanes its footprint is in at the prediction's start, and its
    extent along the reference path then."""

    lanes: frozenset[str]
    rear: float
    front: float
    occupied: frozenset[str] = frozenset()


# ----------------------------------------------------------------------------- lane tables
class _RangeTable:
    """Sparse table for O(1) range max queries over the rows of a (n, c) array (vectorised)."""

    def __init__(self, values: np.ndarray, op) -> None:
        levels = [values]
        k = 1
        while 2 * k <= len(values):
            prev = levels[-1]
            levels.append(op(prev[:-k], prev[k:]))
            k *= 2
        self.op = op
        n = len(values)
        self.stack = np.stack([np.concatenate([lv, np.repeat(lv[-1:], n - len(lv), axis=0)]) for lv in levels])
        self.flat = self.stack.reshape(len(levels) * n, *values.shape[1:])
        self.n = n
        # floor(log2(m)) for every possible range length m (1..n)
        self.log2 = np.zeros(n + 1, dtype=np.int64)
        self.log2[1:] = np.floor(np.log2(np.arange(1, n + 1))).astype(np.int64)

    def query(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """op over values[lo..hi] inclusive (lo <= hi)."""
        lvl = self.log2[hi - lo + 1]
        base = lvl * self.n
        # np.take: a row gather with fancy indexing is ~8x slower here (numpy 2.x)
        return self.op(np.take(self.flat, base + lo, axis=0),
                       np.take(self.flat, base + hi - np.left_shift(1, lvl) + 1, axis=0))


@dataclass(frozen=True, eq=False)
class _Chain:
    lanes: tuple[str, ...]
    offset: int          # index in the concatenated table of its first stored slab
    count: int           # number of slabs stored
    length: float
    same_dir: bool
    first: int = 0       # chain slab index of the first stored slab (slabs off the band at either end are
                         # not stored, but for one on each side: boxes there are empty anyway)


class LaneTables:
    """For one reference frame: every lane chain of the map cut into 1 m slabs, each slab's curvilinear box."""

    def __init__(self, road: RoadMap, ref: CurvilinearFrame, chain_length: float, margin: float,
                 shared: dict | None = None) -> None:
        """``shared``: a cache of the chains' geometry, which does not depend on the reference frame (one
        per map: Verifier passes its own to every route's tables)."""
        self.road = road
        self.ref = ref
        self.chains: dict[str, list[_Chain]] = {}
        shared = {} if shared is None else shared
        boxes = []
        offset = 0
        for lid in road.lanes:
            out = []
            key = ("chains", lid, chain_length)
            if key not in shared:
                shared[key] = [(chain, *self._chain_samples(chain, lid))
                               for chain in road.chains_from(lid, chain_length)]
            for chain, length, n, X, Y, hd, bbox in shared[key]:
                if not ref.may_contain(bbox):
                    continue       # wholly away from the reference band: every box would be empty
                s, d, ok = ref.to_curvilinear(X, Y)
                if not np.any(ok):
                    continue       # never within the reference band: every box would be empty (dropped)
                bad = ~ok
                s = np.where(bad, np.nan, s)
                d = np.where(bad, np.nan, d)
                # slab j spans samples j and j+1
                S = np.concatenate([s[:, :-1], s[:, 1:]], axis=0)
                D = np.concatenate([d[:, :-1], d[:, 1:]], axis=0)
                anybad = np.any(np.isnan(S), axis=0)
                S = np.where(anybad[None, :], 0.0, S)
                D = np.where(anybad[None, :], 0.0, D)
                box = np.stack([S.min(0) - margin, S.max(0) + margin, D.min(0) - margin, D.max(0) + margin], axis=1)
                box[anybad] = [np.inf, -np.inf, np.inf, -np.inf]   # off the reference band: irrelevant
                sm = np.where(anybad, 0.0, 0.5 * (S.min(0) + S.max(0)))
                href = ref.heading_at(sm)
                align = np.cos(hd - href)
                same_dir = bool(np.all(align[~anybad] > 0.9)) if np.any(~anybad) else False
                valid = np.flatnonzero(~anybad)
                if valid.size == 0:
                    continue       # no slab within the band: every box would be empty (dropped)
                a, b = max(int(valid[0]) - 1, 0), min(int(valid[-1]) + 1, n - 1)
                boxes.append(box[a:b + 1])
                out.append(_Chain(chain, offset, b - a + 1, length, same_dir, a))
                offset += b - a + 1
            self.chains[lid] = out
        allbox = np.vstack(boxes) if boxes else np.full((1, 4), [np.inf, -np.inf, np.inf, -np.inf])
        # one sparse table over the four bounds, lower bounds negated so that one max serves all
        self.boxes = _RangeTable(allbox * np.array([-1.0, 1.0, -1.0, 1.0]), np.maximum)
        self.d_extent = allbox[:, 2:4]
        self.slab_s_lo = allbox[:, 0]

    def _chain_samples(self, chain: tuple[str, ...], lid: str):
        """(length, slab count n, X, Y of the right edge, centre and left edge at n+1 stations, heading at
        the slab midpoints, bounding box): the chain's geometry in the map frame."""
        pts = self.road.chain_centerline(chain)
        cf = CurvilinearFrame(pts, band=max(self.road.lanes[lid].width, 4.0))
        widths = self._widths(chain, cf)
        n = max(1, int(math.ceil(cf.length / SLAB)))
        sig = np.linspace(0.0, cf.length, n + 1)
        w = np.interp(sig, widths[0], widths[1]) * 0.5
        xs, ys = [], []
        for dd in (-w, np.zeros_like(w), w):
            x, y = cf.to_cartesian(sig, dd)
            xs.append(x)
            ys.append(y)
        X, Y = np.stack(xs), np.stack(ys)
        bbox = (float(X.min()), float(Y.min()), float(X.max()), float(Y.max()))
        return cf.length, n, X, Y, cf.heading_at(0.5 * (sig[:-1] + sig[1:])), bbox

    def _widths(self, chain, cf):
        sig = [0.0]
        wid = []
        acc = 0.0
        for lid in chain:
            lane = self.road.lanes[lid]
            wid += [lane.width, lane.width]
            sig.append(acc + lane.length)
            acc += lane.length
        sx = np.repeat(np.array(sig), 2)[1:-1]
        return sx, np.array(wid)

    @staticmethod
    def slab(offset: np.ndarray, count: np.ndarray, first: np.ndarray, sig: np.ndarray) -> np.ndarray:
        """Index (in the concatenated table) of the stored slab of a chain that holds arc length sig (the
        nearest stored one beyond its stored range: off the band there, so empty)."""
        return offset + np.clip(np.floor(sig * (1.0 / SLAB)).astype(np.int64) - first, 0, count - 1)

    def query(self, offset: np.ndarray, count: np.ndarray, first: np.ndarray, sig_lo: np.ndarray,
              sig_hi: np.ndarray):
        """Curvilinear box of the union of slabs covering [sig_lo, sig_hi] of a chain (vectorised)."""
        lo = self.slab(offset, count, first, sig_lo)
        hi = self.slab(offset, count, first, sig_hi)
        np.maximum(hi, lo, out=hi)
        box = self.boxes.query(lo, hi)          # (M, 4) of (-s_lo, s_hi, -d_lo, d_hi)
        return -box[:, 0], box[:, 1], -box[:, 2], box[:, 3]


# ----------------------------------------------------------------------------- predictor
class Predictor:
    """Computes OccupancySets on one road map for one reference frame (tables built once)."""

    def __init__(self, road: RoadMap, ref: CurvilinearFrame, params: PredictionParams,
                 chain_length: float = 600.0, shared: dict | None = None) -> None:
        """``shared``: what does not depend on the reference frame, for every Predictor of one map."""
        self.road = road
        self.ref = ref
        self.p = params
        shared = {} if shared is None else shared
        self.tables = LaneTables(road, ref, chain_length, params.frame_margin, shared)
        self.lane_ids = list(road.lanes)
        if "lane_frames" not in shared:
            shared["lane_frames"] = FrameSet([road.lanes[lid].frame for lid in self.lane_ids])
        self.lane_frames = shared["lane_frames"]
        if "neighbours" not in shared:
            shared["neighbours"] = {lid: road.same_direction_neighbours(lid) for lid in road.lanes}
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
        self.road_half_width = float(np.max(finite)) if finite.size else 0.0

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

    def _in_lane(self, j: int, s: np.ndarray, d: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Points projected to (s, d) on lane j that lie in it with a heading along it."""
        lane = self.road.lanes[self.lane_ids[j]]
        with np.errstate(invalid="ignore"):
            inside = np.isfinite(s) & (np.abs(d) <= 0.5 * lane.width) & (s >= 0) & (s <= lane.length)
        h = lane.frame.heading_at(np.where(inside, s, 0.0))
        return inside & (np.abs(np.remainder(yaw - h + math.pi, 2 * math.pi) - math.pi) <= self.p.heading_tolerance)

    def _touched(self, attrs: np.ndarray, centred: np.ndarray) -> np.ndarray:
        """(lanes, obstacles): the lanes (heading along the obstacle's) its footprint's corners are in, for the
        obstacles marked ``centred`` (lane-following ones whose centre is on a lane). A vehicle over a lane
        line is in both lanes: a lane box covers only its lane's band, and its entry into the other lane has
        happened (rule 2 is not for it)."""
        x, y, yaw, _, length, width = attrs
        out = np.zeros((len(self.lane_ids), x.size), dtype=bool)
        if not centred.any():
            return out
        c, s = np.cos(yaw), np.sin(yaw)
        u = np.array([-0.5, 0.5, 0.5, -0.5])[:, None] * length
        w = np.array([-0.5, -0.5, 0.5, 0.5])[:, None] * width
        cx, cy = (x + c * u - s * w).ravel(), (y + s * u + c * w).ravel()     # (4 * n,) corner-major
        s_all, d_all, active = self.lane_frames.project(cx, cy)
        owner = np.tile(np.arange(x.size), 4)
        for j in active.tolist():
            hit = self._in_lane(j, s_all[j], d_all[j], np.tile(yaw, 4)) & centred[owner]
            out[j, owner[hit]] = True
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
        parts: list[tuple[np.ndarray, ...]] = []
        n = len(obstacles)
        on_lane = np.zeros((len(self.lane_ids), n), dtype=bool)    # obstacle i located on lane j
        s_proj = np.full((len(self.lane_ids), n), np.nan)             # its arc length on lane j
        ok_proj = np.zeros((len(self.lane_ids), n), dtype=bool)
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
            on_lane |= self._touched(attrs, on_lane.any(axis=0) & following)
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
                                                  np.take(attrs, lf_obs[0], axis=1)))
        if phantoms:
            parts.append(self._phantom_rows(n, phantoms, t0, dt, k, margin))
        if relevant is not None:
            # boxes wholly beyond relevant[k] (the comparison is False for the NaN rows of a masked part)
            # (cut-in rows are kept: where a changer may enter depends on them, verifier.cut_in)
            parts = [part[:11] + (((part[2] <= relevant[part[0]]) | part[9]) & part[11] if len(part) > 11 else
                                  (part[2] <= relevant[part[0]]) | part[9],) for part in parts]
        ids = tuple(o.obj_id for o in obstacles) + tuple(-(i + 1) for i in range(len(phantoms)))
        return _assemble(parts, t0, dt, steps, ids)

    def _phantom_rows(self, first: int, phantoms: tuple[Phantom, ...], t0: float, dt: float, k: np.ndarray,
                      margin: tuple[float, float]):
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
            return _rows_of(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), *([np.zeros(0)] * 4), margin,
                            0.0)
        c = np.concatenate(idx)
        s_lo, s_hi, d_lo, d_hi = self.tables.query(self._chain_offset[c], self._chain_count[c],
                                                   self._chain_first[c], np.concatenate(lo), np.concatenate(hi))
        a_brake = np.array([self.p.vehicle.a_max if ph.v_max > 0 else 0.0 for ph in phantoms])
        own = np.concatenate(owner)
        return _rows_of(np.concatenate(step), own, s_lo, s_hi, d_lo, d_hi, margin, a_brake[own - first])

    # ------------------------------------------------------------------ lane following (M2 ∩ M1)
    def _pairs(self, lf_i, lf_reach, lf_loc, s_proj, ok_proj, ego: EgoLanes | None, obstacles):
        """Every (lane-following obstacle, reachable lane chain) pair on which it projects: its row among
        the lane-following obstacles, the chain index, the arc length on the lane and whether the pair is a
        cut-in (a chain from one of the ego's lanes that is not the obstacle's own, or the own lane of a
        vehicle behind the ego). In the order obstacle, reachable lane (its own lanes first), chain."""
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
        if ego is not None and lane.size:
            in_ego = np.array([lid in ego.lanes for lid in self.lane_ids], dtype=bool)
            behind = self._behind(ego, [obstacles[i] for i in lf_i])
            leads = ~behind & np.array([not ego.occupied.isdisjoint(loc) for loc in lf_loc], dtype=bool)
            cut_in = in_ego[lane] & (~own | behind[owner]) & ~leads[owner]
        s0 = s_proj[lane, obs]
        cs = self._chain_start[lane]
        nch = self._chain_start[lane + 1] - cs
        rep = np.repeat(np.arange(lane.size), nch)
        within = np.arange(rep.size) - np.repeat(np.cumsum(nch) - nch, nch)
        return owner[rep], cs[rep] + within, s0[rep], cut_in[rep]

    def _behind(self, ego: EgoLanes, obs: list[Obstacle]) -> np.ndarray:
        """Per obstacle: wholly behind the ego's rear along the reference path (its front behind it)."""
        if not obs:
            return np.zeros(0, dtype=bool)
        s, _, ok = self.ref.to_curvilinear(np.array([o.x for o in obs]), np.array([o.y for o in obs]))
        half = 0.5 * np.hypot([o.length for o in obs], [o.width for o in obs])
        return ok & (s + half < ego.rear)

    def _lane_following(self, pairs, obstacles, lf_obs, k, margin, relevant=None, attrs=None):
        """M2 along every (obstacle, reachable lane chain) pair, clipped by the obstacle's M1 box.

        The reach along the lane (closest / furthest distance) depends only on the
        obstacle, so it is computed once per obstacle and gathered for its pairs. ``relevant``: boxes
        whose least s exceeds relevant[k] are dropped before the M1 clipping (see ``predict``). ``attrs``:
        the (x, y, yaw, v, length, width) rows of the lane-following obstacles (None: from the obstacles).
        """
        # long: every step is a whole-array operation over all (pair, interval) boxes at once; the shared
        # (P, K) arrays would otherwise be passed between helpers on the prediction's hot path
        row, chain, s0, cut_in_p = pairs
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
        return (step, ob, s_lo - ms, s_hi + ms, d_lo - md, d_hi + md, s_stop - ms, ab, sameK & ~cut, cut, v_hi, keep)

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

    def _m1_only(self, i, o, k, ta, tb, lim, a_max, margin):
        """Vehicles on no lane (or wrong-way, or unknown class): M1 with a speed cap only."""
        cap = lim.v_max_absolute if o.v <= lim.v_max_absolute else math.inf
        reach = _capped_reach(abs(o.v), tb, a_max, cap)
        return self._disc_within_reach(i, o, k, ta, tb, a_max, reach, math.hypot(o.length, o.width) / 2, None,
                                       margin)

    def _pedestrian(self, i, o, k, ta, tb, margin):
        p = self.p
        vmax = p.pedestrian_v_max if abs(o.v) <= p.pedestrian_v_max else math.inf
        a_max = max(p.pedestrian_a_max, abs(o.a))
        body = max(p.pedestrian_radius, 0.5 * math.hypot(o.length, o.width))
        reach = pedestrian_reach(o.v, tb, a_max, vmax)
        return self._disc_within_reach(i, o, k, ta, tb, a_max, reach, body, np.array([body]), margin)

    def _disc_within_reach(self, i, o, k, ta, tb, a_max, reach, body, disc_body, margin):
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

    def _static(self, i, o, k, margin):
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

    def _rows(self, i, k, b, margin, a_brake):
        """Rows of one obstacle's boxes, grown by ``margin`` = (along s, along d)."""
        s_lo, s_hi, d_lo, d_hi = b
        ms, md = margin
        keep = np.isfinite(s_lo) & np.isfinite(s_hi) & np.isfinite(d_lo) & np.isfinite(d_hi) & (s_lo <= s_hi)
        n = int(np.sum(keep))
        return (k[keep], np.full(n, i), s_lo[keep] - ms, s_hi[keep] + ms, d_lo[keep] - md,
                d_hi[keep] + md, s_lo[keep] - ms, np.full(n, a_brake), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool),
                np.full(n, np.inf))



def _rows_of(step, obs, s_lo, s_hi, d_lo, d_hi, margin, a_brake):
    """A part of an OccupancySet (see _assemble) from box columns, grown by ``margin`` = (along s, along d)
    and masked to the non-empty boxes."""
    ms, md = margin
    keep = (s_lo <= s_hi) & (d_lo <= d_hi) & np.isfinite(s_lo) & np.isfinite(d_lo)
    n = step.shape[0]
    return (step, obs, s_lo - ms, s_hi + ms, d_lo - md, d_hi + md, s_lo - ms, np.broadcast_to(a_brake, (n,)),
            np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.full(n, np.inf), keep)


def _capped_reach(v0, t, a_max, cap):
    if not math.isfinite(cap):
        return v0 * t + 0.5 * a_max * t * t
    t1 = max(0.0, (cap - v0) / a_max)
    ta = np.minimum(t, t1)
    return v0 * ta + 0.5 * a_max * ta * ta + max(cap, v0) * np.maximum(t - t1, 0.0)


def _assemble(parts, t0, dt, steps, ids) -> OccupancySet:
    """The OccupancySet of the parts' rows, sorted by interval. A part is 11 columns (step, obstacle, s_lo,
    s_hi, d_lo, d_hi, s_stop, a_brake, follow, cut_in, v_hi), optionally followed by a mask of the rows to
    keep."""
    if parts:
        cols = [np.concatenate([p[j] for p in parts]) if len(parts) > 1 else parts[0][j] for j in range(11)]
        masks = [p[11] if len(p) > 11 else None for p in parts]
        if all(m is None for m in masks):
            rows = None
        else:
            rows = np.flatnonzero(np.concatenate([np.ones(len(p[0]), dtype=bool) if m is None else m
                                                  for p, m in zip(parts, masks)]))
    else:
        cols = ([np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)] + [np.zeros(0)] * 6
                + [np.zeros(0, dtype=bool), np.zeros(0, dtype=bool), np.zeros(0)])
        rows = None
    # a stable sort by interval; on 16-bit keys numpy uses a radix sort (steps < 32768 always here)
    step = cols[0] if rows is None else np.take(cols[0], rows)
    key = step.astype(np.int16) if steps < 2 ** 15 else step
    order = np.argsort(key, kind="stable")
    if rows is not None:
        order = np.take(rows, order)
    cols = [np.take(c, order) for c in cols]
    offsets = np.searchsorted(cols[0], np.arange(steps + 1), side="left")
    return OccupancySet(t0, dt, steps, cols[0].astype(np.int64), cols[1].astype(np.int64), *cols[2:8],
                        cols[8].astype(bool), cols[9].astype(bool), cols[10], offsets, ids)
