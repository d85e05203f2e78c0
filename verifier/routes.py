"""Routes: the reference paths the verification runs on (lane chains, each with its curvilinear frame and
predictor, built once), the choice of the route an intended trajectory follows, and the lane corridors
(the ego lane and its same-direction neighbours as lateral bands) along a route."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .failsafe import LaneCorridor
from .frame import CurvilinearFrame
from .model import Trajectory
from .params import PredictionParams
from .prediction import Predictor
from .road import RoadMap

REF_BAND = 25.0
ROUTE_LENGTH = 600.0       # reference paths are lane chains of at least this length (or to the map's end)
CORRIDOR_CELL = 5.0        # lane corridors are looked up per cell of this length along a route [m]
CORRIDOR_CACHE = 4096      # cells kept (filled by prepare(); cleared when full)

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
    """Every route of one map, built on first use (or all at once by ``prepare``), and their corridors."""

    def __init__(self, road: RoadMap, params: PredictionParams) -> None:
        self.road = road
        self.params = params
        self._routes: dict[tuple[str, ...], Route] = {}
        self._corridor_cache: dict = {}
        self._shared: dict = {}                  # what every route's predictor shares (chain geometry, lane frames)
        self.length = ROUTE_LENGTH

    def __len__(self) -> int:
        return len(self._routes)

    def prepare(self, max_length: float = ROUTE_LENGTH) -> int:
        """Build every route of the map up front (frames, lane tables, corridors); the number of routes."""
        self.length = max_length
        for lane in self.road.lanes.values():
            lane.frame.warm()                    # projection hashes (obstacles onto lanes, locate)
        for lid, lane in self.road.lanes.items():
            if lane.kind != "driving":
                continue
            for chain in self.road.chains_from(lid, max_length):
                self.route(chain).frame.warm()
        # the lane corridors along every route (5 m cells), as far as the cache holds them
        for r in self._routes.values():
            for cell in range(int(r.lane_spans[-1][2] // CORRIDOR_CELL) + 1):
                if len(self._corridor_cache) >= CORRIDOR_CACHE:
                    break
                self.corridors(r, cell * CORRIDOR_CELL)
        return len(self._routes)

    def route(self, chain: tuple[str, ...]) -> Route:
        r = self._routes.get(chain)
        if r is None:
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
        return r

    def choose(self, intended: Trajectory, last: Route | None) -> tuple[Route, Projection]:
        """The route to verify on, with the intended trajectory's (s, d, valid) in its frame; ``last``: the
        route of the last verification (kept while the trajectory stays on it)."""
        if last is not None:
            kept = self._kept(intended, last)
            if kept is not None:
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
