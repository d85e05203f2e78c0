"""Routes: the reference paths the verification runs on (lane chains, each with its curvilinear frame and
predictor, built once), the choice of the route an intended trajectory follows, and the lane corridors
(the ego lane and its same-direction neighbours as lateral bands) along a route."""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .budget import UNLIMITED, ComputeBudget
from .errors import InputError
from .failsafe import LaneCorridor
from .frame import CurvilinearFrame
from .model import Trajectory
from .params import PredictionParams
from .prediction import Predictor
from .prediction.predictor import map_tables
from .road import RoadMap

REF_BAND = 25.0
ROUTE_LENGTH = 600.0       # reference paths are lane chains of at least this length (or to the map's end)
CORRIDOR_CELL = 5.0        # lane corridors are looked up per cell of this length along a route [m]
CORRIDOR_CACHE = 4096      # cells kept (cleared when full)
ROUTE_CAPACITY = 64        # routes kept built: memory bounded on a map of any size
BUILD_COST_DECAY = 0.9     # a build not started for want of budget lowers the expected cost by this factor
PREBUILD_DEPTH = 3         # prebuild the routes from this many lanes along each chain of the vehicle's lane

Corridors = tuple[LaneCorridor, tuple[LaneCorridor, ...], float, float]   # ego lane, neighbours, road band
Projection = tuple[np.ndarray, np.ndarray, np.ndarray]                  # s, d, on the frame


@dataclass(frozen=True, eq=False)
class Route:
    """A reference path (a lane chain) with its frame and predictor, built once per chain."""

    chain: tuple[str, ...]
    frame: CurvilinearFrame
    predictor: Predictor
    lane_spans: tuple[tuple[str, float, float], ...]     # (lane, s_start, s_end) along the frame


@dataclass(frozen=True, eq=False)
class OnRoute:
    """The intended trajectory's prefix on its route's reference path (s, d, heading to the path)."""

    route: Route
    intended: Trajectory
    s: np.ndarray
    d: np.ndarray
    psi: np.ndarray

    @property
    def n(self) -> int:
        return len(self.intended)

    @functools.cached_property
    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """Jerk and curvature rate along the prefix (the fail-safe starts' initial rates)."""
        dt = self.intended.dt
        return rate(self.intended.a, dt), rate(self.intended.kappa, dt)


class Routes:
    """The routes of one map, each built on first use (or ahead of it: ``prepare``, ``prebuild``) and kept
    while recently used (at most ``capacity``), and their corridors."""

    def __init__(self, road: RoadMap, params: PredictionParams, capacity: int = ROUTE_CAPACITY) -> None:
        self.road = road
        self.params = params
        self.capacity = capacity
        self._routes: OrderedDict[tuple[str, ...], Route] = OrderedDict()   # least recently used first
        self._corridor_cache: dict = {}
        self._shared: dict = {}                  # what every route's predictor shares (chain geometry, lane frames)
        self.length = ROUTE_LENGTH
        self._nearby: dict[tuple[str, ...], list[tuple[str, ...]]] = {}
        self._build_cost = 0.0       # the last route build's time seen through a budget [s]

    def __len__(self) -> int:
        return len(self._routes)

    def built(self, chain: tuple[str, ...]) -> bool:
        return chain in self._routes

    def prepare(self, max_length: float = ROUTE_LENGTH, budget: ComputeBudget = UNLIMITED) -> int:
        """The map-wide tables (every lane's projection hash and chain outlines), then routes in map order
        while ``budget`` lasts, up to ``capacity``; the number of routes built."""
        self.length = max_length
        for lane in self.road.lanes.values():
            lane.frame.warm()                    # projection hashes (obstacles onto lanes, locate)
        map_tables(self.road, self._shared)
        chains = [c for lid, lane in self.road.lanes.items() if lane.kind == "driving"
                  for c in self.road.chains_from(lid, max_length)]
        return self._build(chains, budget)

    def prebuild(self, x: float, y: float, yaw: float, budget: ComputeBudget, last: Route | None = None) -> int:
        """Build, while ``budget`` lasts, the routes a vehicle at (x, y, yaw) may verify on next: those from
        its lanes, their neighbours and the lanes after them (``last``: the route it is on, if known, which
        spares locating it on the map); the number built."""
        lanes = self._lanes_at(x, y, yaw, last)
        key = tuple(lanes)
        chains = self._nearby.get(key)
        if chains is None:
            if len(self._nearby) >= CORRIDOR_CACHE:
                self._nearby.clear()
            chains = self._nearby[key] = self.nearby(lanes)
        return self._build(chains, budget, evict=True)

    def _lanes_at(self, x: float, y: float, yaw: float, last: Route | None) -> list[str]:
        if last is not None:
            s, d, ok = last.frame.to_curvilinear(x, y)
            lane_id = next((lid for lid, a, b in last.lane_spans if a <= s[0] <= b), None) if ok[0] else None
            if lane_id is not None and abs(d[0]) <= 0.5 * self.road.lanes[lane_id].width:
                return [lane_id]
        return [h[0] for h in self.road.locate(x, y, yaw) if self.road.lanes[h[0]].kind == "driving"]

    def nearby(self, lanes: list[str]) -> list[tuple[str, ...]]:
        """The chains a vehicle in ``lanes`` may take as its route soon, nearest first (at most half the
        capacity, so that prebuilding them never evicts the one in use)."""
        near: list[str] = []
        for lid in lanes:
            for chain in self.road.chains_from(lid, self.length):
                for step in chain[:PREBUILD_DEPTH]:
                    near += [step] + self.road.same_direction_neighbours(step)
        chains = [c for lid in dict.fromkeys(near) for c in self.road.chains_from(lid, self.length)]
        return list(dict.fromkeys(chains))[:max(1, self.capacity // 2)]

    def _build(self, chains: list[tuple[str, ...]], budget: ComputeBudget, evict: bool = False) -> int:
        """Build the chains' routes not built yet while the budget leaves more than a build is expected to
        take (``evict``: also when that drops the least recently used routes)."""
        n = 0
        for chain in chains:
            if chain in self._routes:
                continue
            if not evict and len(self._routes) >= self.capacity:
                break
            left = budget.remaining()
            if left <= self._build_cost:
                self._build_cost *= BUILD_COST_DECAY     # retried later: one slow build must not stop them all
                break
            self.route(chain).frame.warm()
            if math.isfinite(left):
                self._build_cost = left - budget.remaining()
            n += 1
        return n

    def route(self, chain: tuple[str, ...]) -> Route:
        r = self._routes.get(chain)
        if r is not None:
            self._routes.move_to_end(chain)
            return r
        pts = self.road.chain_centerline(chain)
        frame = CurvilinearFrame(pts, band=REF_BAND)
        spans = []
        acc = 0.0
        for lid in chain:
            ln = self.road.lanes[lid].length
            spans.append((lid, acc, acc + ln))
            acc += ln
        r = Route(chain, frame, Predictor(self.road, frame, self.params, shared=self._shared), tuple(spans))
        self._routes[chain] = r
        while len(self._routes) > self.capacity:
            self._routes.popitem(last=False)     # the least recently used (a verification holds its own)
        return r

    def choose(self, intended: Trajectory, last: Route | None) -> tuple[Route, Projection]:
        """The route to verify on, with the intended trajectory's (s, d, valid) in its frame; ``last``: the
        route of the last verification (kept while the trajectory stays on it)."""
        if last is not None:
            kept = self._kept(intended, last)
            if kept is not None:
                if last.chain in self._routes:
                    self._routes.move_to_end(last.chain)     # in use: the last to be dropped
                return last, kept
        hits = self.road.locate(float(intended.x[0]), float(intended.y[0]), float(intended.yaw[0]))
        hits = [h for h in hits if self.road.lanes[h[0]].kind == "driving"] or hits
        if not hits:
            raise InputError(f"ego at ({intended.x[0]:.1f}, {intended.y[0]:.1f}) is not on any lane of the "
                             f"map in its driving direction (ego off the road)")
        lane = hits[0][0]
        # the route length of prepare(), not the trajectory's: the chains (and so the routes, their frames
        # and lane tables) are then the prepared ones, and no cycle builds one (that took 25-300 ms)
        need = max(self.length, float(np.sum(np.hypot(np.diff(intended.x), np.diff(intended.y)))) + 200.0)
        best, best_score = None, -1
        for chain in self.road.chains_from(lane, need):
            r = self.route(chain)
            proj = r.frame.to_curvilinear(intended.x, intended.y)
            score = int(np.sum(proj[2]))
            if score > best_score:
                best, best_score = (r, proj), score
        if best is None:
            raise InputError(f"no lane chain starts at lane {lane}")
        return best

    def _kept(self, intended: Trajectory, last: Route) -> Projection | None:
        """The trajectory's projection on ``last`` if it stays there: online, consecutive cycles keep one
        route while the whole intended trajectory lies on it and starts on one of its lanes in its direction."""
        proj = last.frame.to_curvilinear(intended.x, intended.y)
        s, d, ok = proj
        if not np.all(ok):
            return None
        lane_id = next((lid for lid, a, b in last.lane_spans if a <= s[0] <= b), None)
        if lane_id is None or abs(d[0]) > 0.5 * self.road.lanes[lane_id].width:
            return None
        heading = abs(math.remainder(float(intended.yaw[0] - last.frame.heading_at(s[0])), 2 * math.pi))
        return proj if heading < 0.5 else None

    def corridors(self, r: Route, s0: float) -> Corridors:
        """The ego lane and its same-direction neighbours as lateral bands at s0 (cached per 5 m cell)."""
        key = (r.chain, int(s0 // CORRIDOR_CELL))
        hit = self._corridor_cache.get(key)
        if hit is None:
            hit = self._corridors_at(r, CORRIDOR_CELL * (s0 // CORRIDOR_CELL) + 0.5 * CORRIDOR_CELL)
            if len(self._corridor_cache) >= CORRIDOR_CACHE:
                self._corridor_cache.clear()
            self._corridor_cache[key] = hit
        return hit

    def _corridors_at(self, r: Route, s0: float) -> Corridors:
        lane_id = next((lid for lid, a, b in r.lane_spans if a <= s0 <= b), r.chain[-1])

        def band(lid: str) -> LaneCorridor | None:
            lane = self.road.lanes[lid]
            s_l, _, ok = lane.frame.to_curvilinear(*r.frame.to_cartesian(s0, 0.0))
            if not ok[0]:
                return None
            x, y = lane.frame.to_cartesian(s_l[0], 0.0)
            _, d, ok = r.frame.to_curvilinear(x, y)
            if not ok[0]:
                return None
            return LaneCorridor(lid, float(d[0]) - 0.5 * lane.width, float(d[0]) + 0.5 * lane.width, lane.kind)

        ego = band(lane_id)
        if ego is None:
            ego = LaneCorridor(lane_id, -0.5 * self.road.lanes[lane_id].width,
                               0.5 * self.road.lanes[lane_id].width)
        neigh = []
        for nid in self.road.same_direction_neighbours(lane_id):
            c = band(nid)
            if c is not None:
                neigh.append(c)
        lo = min([ego.d_lo] + [c.d_lo for c in neigh])
        hi = max([ego.d_hi] + [c.d_hi for c in neigh])
        return ego, tuple(neigh), lo, hi


def rate(x: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of samples x: central differences inside, one-sided at the ends (as np.gradient); 0 for < 3."""
    n = x.shape[0]
    if n < 3:
        return np.zeros(n)
    out = np.empty(n)
    out[1:-1] = (x[2:] - x[:-2]) * (0.5 / dt)
    out[0] = (x[1] - x[0]) / dt
    out[-1] = (x[-1] - x[-2]) / dt
    return out
