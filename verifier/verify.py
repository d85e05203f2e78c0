"""Online verification (Sec. III): time-to-react search on the intended trajectory and the verdict.

A verified trajectory is intended[0..k] followed by a fail-safe trajectory from intended state k, where
intended[0..k] is collision-free against the occupancies of all legal behaviours and the fail-safe part
ends in an invariably safe state. ``Verifier.verify`` never raises: bad input or an internal failure is a
"not verified" verdict with its reason (the caller keeps its previous verified trajectory).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .actuation import executed
from .budget import COST_PREDICTION, COST_PREDICTION_BOX, QP_MIN_S, UNLIMITED, BudgetExhausted, ComputeBudget, charge
from .consistency import check_trajectory
from .errors import FrameError, InputError, SolverError, VerifierError
from .failsafe import FailSafePlanner, FailSafeStart, LaneCorridor, PlanningContext, Prefix
from .frame import CurvilinearFrame
from .model import EgoState, FailSafeTrajectory, Failure, Scene, Trajectory, Verdict
from .params import Params
from .cut_in import CutInRule, CutIns
from .prediction import EgoLanes, OccupancySet, Predictor
from .qp import CheckedQP
from .road import RoadMap
from .unseen import Phantom, unseen_road_users

REF_BAND = 25.0
ROUTE_LENGTH = 600.0       # reference paths are lane chains of at least this length (or to the map's end)
CORRIDOR_CELL = 5.0        # lane corridors are looked up per cell of this length along a route [m]
CORRIDOR_CACHE = 4096      # cells kept (filled by prepare(); cleared when full)


@dataclass(frozen=True, eq=False)
class _Route:
    """A reference path (a lane chain) with its frame and predictor, built once per chain."""

    chain: tuple[str, ...]
    frame: CurvilinearFrame
    predictor: Predictor
    lane_spans: tuple[tuple[str, float, float], ...]     # (lane, s_start, s_end) along the frame


@dataclass(frozen=True, eq=False)
class _OnRoute:
    """The intended trajectory's prefix on its route's reference path (s, d, heading to the path)."""

    route: _Route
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
        return _rate(self.intended.a, dt), _rate(self.intended.kappa, dt)


@dataclass(frozen=True)
class _Found:
    """The time-to-react search's outcome: the fail-safe from intended state k_star, or None and why."""

    best: FailSafeTrajectory | None
    k_star: int
    why: str
    attempts: int
    exhausted: bool        # the budget ran out: the latest start found so far


@dataclass(eq=False)
class _Attempts:
    """Fail-safe plans per (start index, evasive only), each planned once and counted."""

    planner: FailSafePlanner
    ctx: PlanningContext
    start: Callable[[int], FailSafeStart]
    cache: dict[tuple[int, bool], tuple[FailSafeTrajectory | None, str]] = field(default_factory=dict)
    count: int = 0

    def __call__(self, k: int, evasive_only: bool = False) -> tuple[FailSafeTrajectory | None, str]:
        key = (k, evasive_only)
        if key not in self.cache:
            if self.ctx.budget.remaining() <= 0:
                raise BudgetExhausted("compute budget exhausted in the time-to-react search")
            self.count += 1
            self.cache[key] = self.planner.plan(self.ctx, self.start(k), evasive_only)
        return self.cache[key]


def _done(timings: dict[str, float], t_start: float, **verdict) -> Verdict:
    """The verdict with the total time of the verification."""
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    return Verdict(timings_ms=timings, **verdict)


class Verifier:
    """The verification method on one road map. Keeps only caches (frames, lane tables, QP set-ups)."""

    def __init__(self, road: RoadMap, params: Params | None = None, qp_class: type[CheckedQP] = CheckedQP) -> None:
        """``qp_class``: the checked QP the planner sets up (a seam: a subclass may inject solver faults)."""
        self.road = road
        self.params = (params or Params()).validate()
        self.planner = FailSafePlanner(self.params, qp_class)
        self._routes: dict[tuple[str, ...], _Route] = {}
        self._bounds = road.bounds(50.0)
        self._corridor_cache: dict = {}
        self._shared: dict = {}                  # what every route's predictor shares (chain geometry, lane frames)
        self._route_length = ROUTE_LENGTH
        self.last_occupancy: OccupancySet | None = None    # as used: boxes beyond the ego's reach left out
        self._last_predict: tuple | None = None
        self.last_route: _Route | None = None
        self._brake_hint: int | None = None      # last braking boundary (start index): the next search's guess
        pp, vp = self.params.prediction, self.params.vehicle
        self.cut_in_rule = CutInRule(pp.cut_in_reaction_time, abs(vp.a_lon_min), pp.vehicle.a_max)

    def prepare(self, max_length: float = ROUTE_LENGTH) -> int:
        """Build every route of the map up front (frames, lane tables): a process calls this at start-up so
        that no cycle pays for it. Returns the number of routes."""
        self._route_length = max_length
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
                self._corridors(r, cell * CORRIDOR_CELL)
        return len(self._routes)

    def full_occupancy(self) -> OccupancySet | None:
        """The last verification's occupancy with every box, also those beyond the ego's reach that it
        left out (``_reach_bound``): for independent checks and displays."""
        if self._last_predict is None or self.last_route is None:
            return None
        return self.last_route.predictor.predict(**self._last_predict)

    # ------------------------------------------------------------------ routes
    def route(self, chain: tuple[str, ...]) -> _Route:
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
            r = _Route(chain, frame, Predictor(self.road, frame, self.params.prediction, shared=self._shared),
                       tuple(spans))
            self._routes[chain] = r
        return r

    def _choose_route(self, intended: Trajectory) -> tuple[_Route, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The route to verify on, with the intended trajectory's (s, d, valid) in its frame."""
        last = self.last_route
        if last is not None:
            # online, consecutive cycles stay on one route: keep it while the whole intended trajectory lies
            # on it and the start is on one of its lanes in its direction
            proj = last.frame.to_curvilinear(intended.x, intended.y)
            s, d, ok = proj
            if np.all(ok):
                lane_id = next((lid for lid, a, b in last.lane_spans if a <= s[0] <= b), None)
                if lane_id is not None and abs(d[0]) <= 0.5 * self.road.lanes[lane_id].width and abs(
                        math.remainder(float(intended.yaw[0] - last.frame.heading_at(s[0])), 2 * math.pi)) < 0.5:
                    return last, proj
        hits = self.road.locate(float(intended.x[0]), float(intended.y[0]), float(intended.yaw[0]))
        hits = [h for h in hits if self.road.lanes[h[0]].kind == "driving"] or hits
        if not hits:
            raise InputError(f"ego at ({intended.x[0]:.1f}, {intended.y[0]:.1f}) is not on any lane of the "
                             f"map in its driving direction (ego off the road)")
        lane = hits[0][0]
        # the route length of prepare(), not the trajectory's: the chains (and so the routes, their frames
        # and lane tables) are then the prepared ones, and no cycle builds one (that took 25-300 ms)
        need = max(self._route_length,
                   float(np.sum(np.hypot(np.diff(intended.x), np.diff(intended.y)))) + 200.0)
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

    def _corridors(self, r: _Route, s0: float) -> tuple[LaneCorridor, tuple[LaneCorridor, ...], float, float]:
        """The ego lane and its same-direction neighbours as lateral bands at s0 (cached per 5 m cell)."""
        key = (r.chain, int(s0 // CORRIDOR_CELL))
        hit = self._corridor_cache.get(key)
        if hit is None:
            hit = self._corridors_at(r, CORRIDOR_CELL * (s0 // CORRIDOR_CELL) + 0.5 * CORRIDOR_CELL)
            if len(self._corridor_cache) >= CORRIDOR_CACHE:
                self._corridor_cache.clear()
            self._corridor_cache[key] = hit
        return hit

    def _corridors_at(self, r: _Route, s0: float) -> tuple[LaneCorridor, tuple[LaneCorridor, ...], float, float]:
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
        # lanes beyond the immediate neighbours widen the drivable band (transitively, same direction)
        return ego, tuple(neigh), lo, hi

    # ------------------------------------------------------------------ main entry
    def verify(self, scene: Scene, budget: ComputeBudget = UNLIMITED) -> Verdict:
        """Verify ``scene.intended`` (Sec. III). Never raises.

        ``budget``: the compute left (the caller's clock); the time-to-react search stops when it runs out
        and returns the latest fail-safe start found so far, or "not verified" (``budget_exhausted``).
        """
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        try:
            return self._verify(scene, timings, t_start, budget)
        except VerifierError as exc:
            timings["total"] = (time.perf_counter() - t_start) * 1e3
            kind = (Failure.SOLVER if isinstance(exc, SolverError) else
                    Failure.BUDGET if isinstance(exc, BudgetExhausted) else Failure.INPUT)
            return Verdict(verified=False, reason=f"{type(exc).__name__}: {exc}", timings_ms=timings, failure=kind,
                           budget_exhausted=isinstance(exc, BudgetExhausted))
        except Exception as exc:  # noqa: BLE001 - the public API must never raise (Sec. III invariant)
            timings["total"] = (time.perf_counter() - t_start) * 1e3
            return Verdict(verified=False, reason=f"internal error: {type(exc).__name__}: {exc}", timings_ms=timings,
                           failure=Failure.INTERNAL)

    def _check_start(self, intended: Trajectory, ego: EgoState) -> None:
        """The intended trajectory starts at the measured ego state (Sec. III), within the start tolerances
        of position, speed and heading. Acceleration and curvature may differ: the actuators' lags from the
        measured values are what ``actuation.executed`` models."""
        fp = self.params.failsafe
        gap = math.hypot(intended.x[0] - ego.x, intended.y[0] - ego.y)
        dv = float(intended.v[0] - ego.v)
        dyaw = math.remainder(float(intended.yaw[0] - ego.yaw), 2 * math.pi)
        off = []
        if gap > fp.start_tolerance_pos:
            off.append(f"{gap:.2f} m off (tolerance {fp.start_tolerance_pos} m)")
        if abs(dv) > fp.start_tolerance_speed:
            off.append(f"speed {dv:+.2f} m/s off (tolerance {fp.start_tolerance_speed} m/s)")
        if abs(dyaw) > fp.start_tolerance_yaw:
            off.append(f"heading {dyaw:+.3f} rad off (tolerance {fp.start_tolerance_yaw} rad)")
        if off:
            raise InputError("intended trajectory does not start at the ego state: " + "; ".join(off))

    def _verify(self, scene: Scene, timings: dict[str, float], t_start: float,
                budget: ComputeBudget) -> Verdict:
        """The method's steps in order: inputs, the route, the prediction, the intended part's check,
        the time-to-react search; each stage's time goes to ``timings``."""
        fp = self.params.failsafe
        intended = self._validated(scene)
        t = time.perf_counter()
        fit = self._on_route(intended)
        timings["frame"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        k_min = int(math.ceil(fp.min_time_to_react / fp.dt - 1e-9))
        occ = self._predict(scene, fit, k_min, budget)
        timings["prediction"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        cut_ins, prefix, k_col = self._intended_check(occ, fit)
        timings["intended_check"] = (time.perf_counter() - t) * 1e3
        k_max = min(k_col, fit.n - 1)
        if k_max < k_min:
            return _done(timings, t_start, verified=False, failure=Failure.COLLISION,
                         reason=f"intended trajectory collides within the hand-over time "
                                f"(first unsafe interval {k_col}, need {k_min})")
        if budget.remaining() < QP_MIN_S:
            return _done(timings, t_start, verified=False, reason="compute budget exhausted before the fail-safe "
                         "search", budget_exhausted=True, failure=Failure.BUDGET)
        t = time.perf_counter()
        ctx = self._context(fit, occ, cut_ins, prefix, budget)
        found = self._time_to_react(ctx, fit, k_min, k_max)
        timings["failsafe"] = (time.perf_counter() - t) * 1e3
        return self._verdict(fit, found, k_min, timings, t_start)

    def _validated(self, scene: Scene) -> Trajectory:
        """The scene's inputs checked (InputError otherwise) and the intended trajectory as executed."""
        fp, vp = self.params.failsafe, self.params.vehicle
        if not isinstance(scene, Scene):
            raise InputError("scene must be a verifier.model.Scene")
        scene.ego.validate()
        if not isinstance(scene.intended, Trajectory):
            raise InputError("intended trajectory missing")
        scene.intended.validate("intended trajectory")
        if not (scene.sensor_range > 0):               # NaN too
            raise InputError(f"sensor range must be positive (metres; inf: complete), got {scene.sensor_range!r}")
        x0m, y0m, x1m, y1m = self._bounds
        for o in scene.obstacles:
            o.validate()
            if not (x0m <= o.x <= x1m and y0m <= o.y <= y1m):
                raise InputError(f"obstacle {o.obj_id} at ({o.x:.1f}, {o.y:.1f}) is off the map")
            if o.t > scene.intended.t0 + fp.dt + 1e-9:
                raise InputError(f"obstacle {o.obj_id} measured after the trajectory start")
        intended = scene.intended.resampled(fp.dt, fp.max_intended_duration)
        if len(intended) < 2:
            raise InputError("intended trajectory shorter than one time step")
        self._check_start(intended, scene.ego)
        check_trajectory(intended, vp, fp)
        return executed(intended, scene.ego, vp)      # what the vehicle does of it: the actuators' lags

    def _on_route(self, intended: Trajectory) -> _OnRoute:
        """The route the intended trajectory follows and the prefix of it that stays on its frame."""
        route, (s, d, ok) = self._choose_route(intended)
        if not ok[0]:
            raise FrameError("intended trajectory starts off the reference path")
        n = int(np.argmin(ok)) if not np.all(ok) else len(intended)   # verify the prefix on the frame
        if n < 2:
            raise InputError("intended trajectory leaves the mapped road immediately")
        intended = intended.slice(0, n)
        s, d = s[:n], d[:n]
        psi = np.remainder(intended.yaw - route.frame.heading_at(s) + math.pi, 2 * math.pi) - math.pi
        return _OnRoute(route=route, intended=intended, s=s, d=d, psi=psi)

    def _predict(self, scene: Scene, fit: _OnRoute, k_min: int, budget: ComputeBudget) -> OccupancySet:
        """The occupancy of every legal behaviour over the intended part and a full fail-safe horizon."""
        fp, vp = self.params.failsafe, self.params.vehicle
        route, s = fit.route, fit.s
        steps = fit.n - 1 + fp.steps
        ego_lanes = EgoLanes(lanes=frozenset(lid for lid, a, b in route.lane_spans),
                             rear=float(s[0]) - vp.rear_overhang, front=float(s[0]) + vp.center_offset + vp.front_reach,
                             occupied=route.predictor.lanes_touched(*_corners(scene.ego, vp), scene.ego.yaw))
        relevant = self._reach_bound(s, fit.intended.v, fit.n, steps, k_min)
        args = dict(obstacles=tuple(scene.obstacles), t0=fit.intended.t0, dt=fp.dt, steps=steps, ego=ego_lanes,
                    phantoms=self._unseen(scene, route))
        occ = route.predictor.predict(**args, relevant=relevant)
        charge(budget, COST_PREDICTION + COST_PREDICTION_BOX * len(occ))
        self.last_occupancy, self.last_route, self._last_predict = occ, route, args
        return occ

    def _intended_check(self, occ: OccupancySet, fit: _OnRoute) -> tuple[CutIns, Prefix, int]:
        """The cut-in rule's view, the intended prefix's front and speeds, and its first unsafe interval."""
        fp, vp = self.params.failsafe, self.params.vehicle
        s, psi, intended = fit.s, fit.psi, fit.intended
        cut_ins = CutIns(occ, self.cut_in_rule)
        prefix = Prefix(s + (vp.length - vp.rear_overhang) * np.cos(psi) + 0.5 * vp.width * np.abs(np.sin(psi)),
                        np.maximum(intended.v, 0.0), intended.a)
        active = cut_ins.active(prefix.front, prefix.v, fp.dt, prefix.a_up(fit.n - 1))
        return cut_ins, prefix, self._first_collision(occ, s, fit.d, psi, fit.n, active)

    def _context(self, fit: _OnRoute, occ: OccupancySet, cut_ins: CutIns, prefix: Prefix,
                 budget: ComputeBudget) -> PlanningContext:
        fp = self.params.failsafe
        ego_lane, neigh, road_lo, road_hi = self._corridors(fit.route, float(fit.s[0]))
        return PlanningContext(fit.route.frame, occ, ego_lane, neigh, road_lo, road_hi, fit.route.lane_spans[-1][2],
                               fit.intended.t0, fp.dt, budget, cut_ins=cut_ins, prefix=prefix)

    def _time_to_react(self, ctx: PlanningContext, fit: _OnRoute, k_min: int, k_max: int) -> _Found:
        """The search (``_search``); anytime: when the budget runs out, the latest start with a fail-safe
        trajectory found so far."""
        attempt = _Attempts(planner=self.planner, ctx=ctx, start=lambda k: self._start(fit, k))
        try:
            best, k_star, why = self._search(ctx, attempt.start, attempt, attempt.cache, k_min, k_max)
            return _Found(best=best, k_star=k_star, why=why, attempts=attempt.count, exhausted=False)
        except BudgetExhausted as exc:
            found = [(k, fs) for (k, _), (fs, _) in attempt.cache.items() if fs is not None]
            k_star, best = max(found, key=lambda kf: kf[0]) if found else (-1, None)
            return _Found(best=best, k_star=k_star, why=str(exc), attempts=attempt.count, exhausted=True)

    def _start(self, fit: _OnRoute, k: int) -> FailSafeStart:
        """The fail-safe's initial state at intended state k, its rates clipped to the vehicle's limits."""
        vp = self.params.vehicle
        it = fit.intended
        jerk, kdot = fit.rates[0][k], fit.rates[1][k]
        return FailSafeStart(k, float(fit.s[k]), float(fit.d[k]), float(fit.psi[k]), float(max(it.v[k], 0.0)),
                             float(it.a[k]), min(max(float(jerk), vp.jerk_min), vp.jerk_max), float(it.kappa[k]),
                             min(max(float(kdot), -vp.kappa_dot_max), vp.kappa_dot_max))

    def _verdict(self, fit: _OnRoute, found: _Found, k_min: int, timings: dict[str, float],
                 t_start: float) -> Verdict:
        dt = self.params.failsafe.dt
        if found.best is None:
            return _done(timings, t_start, verified=False, reason=f"no fail-safe trajectory from any state of the "
                         f"intended trajectory (t_TTR >= {k_min * dt:.2f} s): {found.why}",
                         failsafe_attempts=found.attempts, budget_exhausted=found.exhausted,
                         failure=Failure.BUDGET if found.exhausted else Failure.NO_FAILSAFE)
        k_star = found.k_star
        verified = Trajectory.concatenate(fit.intended.slice(0, k_star + 1), found.best.trajectory)
        reason = "verified" if k_star == fit.n - 1 else f"intended trajectory cut at t_TTR = {k_star * dt:.2f} s"
        if found.exhausted:
            reason += " (compute budget exhausted: the search stopped early)"
        return _done(timings, t_start, verified=True, reason=reason, trajectory=verified, failsafe_start_index=k_star,
                     time_to_react=k_star * dt, failsafe=found.best, failsafe_attempts=found.attempts,
                     budget_exhausted=found.exhausted)

    def _search(self, ctx: PlanningContext, start, attempt, cache, k_min: int, k_max: int):
        """The time-to-react search (Sec. III, Fig. 7): (fail-safe, k*, reason) with the latest start index
        k* in [k_min, k_max] from which a fail-safe trajectory was found, or (None, -1, reason).

        Bisection, as feasibility is monotone in practice: the full plan at k_max;
        else the latest braking start on the cheap closed-form test, a later evasive start above it, and
        the full plan there, stepping back a bounded number of times.
        """
        best, why = attempt(k_max)
        if best is not None:
            return best, k_max, why
        k_brake = self._latest_braking_start(ctx, start, k_min, k_max)
        k_eva = self._latest_evasive_start(attempt, k_brake, k_min, k_max)
        # 3. the full plan at the chosen start (comfort QPs); step back if it still fails
        candidates = [k_eva] if k_eva > k_brake else []
        # (the braking test is only sufficient: with no start passing it, the full plan at the earliest one)
        candidates += list(range(max(k_brake, k_min), k_min - 1, -1))
        for k in candidates[:self.params.failsafe.max_step_back + 1]:
            fs, why_k = cache[(k, True)] if k == k_eva else attempt(k)
            if fs is not None:
                return fs, k, ""
            why = why_k
        return None, -1, why

    def _latest_braking_start(self, ctx: PlanningContext, start, k_min: int, k_max: int) -> int:
        """1. The latest braking start by bisection on the cheap closed-form test (no QP); k_min - 1 if none.
        Online, the time-to-react changes little from cycle to cycle: a galloping search from last cycle's
        boundary brackets it first (two tests when it has not moved), then the bisection narrows the bracket.
        The same boundary as a plain bisection whenever feasibility is monotone in the start."""
        budget = ctx.budget
        feasible = lambda k: self.planner.brake_feasible(ctx, start(k))     # noqa: E731
        g, self._brake_hint = self._brake_hint, None
        # invariant: brake feasible at lo (or lo < k_min), not at hi
        lo, hi = _gallop(feasible, g, k_min, k_max, budget) if g is not None and k_min <= g < k_max else \
            (k_min - 1, k_max)
        if lo >= k_min or (hi > k_min and feasible(k_min)):
            lo = max(lo, k_min)
            while hi - lo > 1:
                _check_budget(budget)
                mid = (lo + hi) // 2
                if feasible(mid):
                    lo = mid
                else:
                    hi = mid
        if lo >= k_min:
            self._brake_hint = lo
        return lo

    def _latest_evasive_start(self, attempt, k_brake: int, k_min: int, k_max: int) -> int:
        """2. Evasion may start later than braking (Sec. VI-B): bisection above the braking start; -1 if no
        later evasive start was found within the probes."""
        e_lo, e_hi = max(k_brake, k_min - 1), k_max
        k_eva, probes = -1, 0
        while e_hi - e_lo > 1 and probes < self.params.failsafe.max_evasive_probes:
            probes += 1
            mid = (e_lo + e_hi) // 2
            if attempt(mid, evasive_only=True)[0] is not None:
                e_lo, k_eva = mid, mid
            else:
                e_hi = mid
        return k_eva

    def _unseen(self, scene: Scene, route: _Route) -> tuple[Phantom, ...]:
        """Road users that may be beyond the sensor range (verifier.unseen); traffic on the route's lanes
        and those reachable from them by lane changes is left to the follower and cut-in rules."""
        if not math.isfinite(scene.sensor_range):
            return ()
        own = frozenset(route.predictor.reachable_lanes(list(route.chain)))
        return unseen_road_users(self.road, scene.ego.x, scene.ego.y, scene.ego.t, scene.sensor_range, own,
                                 self.params.prediction.vehicle.speeding_factor)

    def _reach_bound(self, s: np.ndarray, v: np.ndarray, n: int, steps: int, k_min: int) -> np.ndarray:
        """Per interval k, an s beyond which no box can matter to this verification (inf: any may).

        Every trajectory the verifier can return is intended[0..k0] plus a fail-safe from state k0 < n,
        whose acceleration is at most a_lon_max (QP box, eq. 10; the closed-form profiles never exceed
        it): its rear axle stays below s_k0 + v_k0 t + a_lon_max t^2 / 2. A box whose least s lies beyond
        that, plus the reach of the collision circles and the front (eq. 19), plus the braking reaction
        distance of the braking test (Prop. 4) and a margin, meets no constraint, no circle and no
        test. Intervals that can be the last of a fail-safe keep every box: there the distant leaders
        still bound the terminal safe distance (eq. 4).
        """
        vp, fp = self.params.vehicle, self.params.failsafe
        N = fp.steps
        s = np.asarray(s[:n], dtype=float)
        v0 = np.maximum(np.asarray(v[:n], dtype=float), 0.0)
        tau = fp.dt * np.arange(N + 1)
        a_up = vp.a_lon_max + fp.residual_tolerance / fp.dt
        reach = s[:, None] + v0[:, None] * tau[None, :] + 0.5 * a_up * tau[None, :] ** 2 + fp.residual_tolerance
        S = np.full(steps + 1, -np.inf)
        idx = np.arange(n)[:, None] + np.arange(N + 1)[None, :]
        ok = idx <= steps
        np.maximum.at(S, idx[ok], reach[ok])
        S = np.maximum.accumulate(S)              # (loose, simpler) nondecreasing in time
        v_up = min(float(np.max(v0, initial=0.0)) + a_up * N * fp.dt, vp.v_max + 1.0)
        extra = (max(vp.center_offset + vp.front_reach, vp.wheelbase + vp.circle_radius) + 0.05
                 + v_up * fp.delta_brake + 1.0)
        out = np.maximum(S[:-1], S[1:]) + extra
        out[max(k_min + N - 1, 0):] = np.inf
        return out

    def _first_collision(self, occ: OccupancySet, s, d, psi, n, active_cut_in: np.ndarray) -> int:
        """First interval q in which the ego's three circles (swept) may meet an occupancy, or n. Cut-in
        rows count only where a legal changer may be while the ego is there (``active_cut_in``)."""
        vp = self.params.vehicle
        r = vp.circle_radius
        if n < 2 or len(occ) == 0:
            return n
        off = np.array([0.0, 0.5 * vp.wheelbase, vp.wheelbase])
        sc = s[:, None] + off[None, :] * np.cos(psi)[:, None]
        dc = d[:, None] + off[None, :] * np.sin(psi)[:, None]
        sl = occ.interval(0, n - 1)
        rows = np.arange(sl.start, sl.stop)
        rows = rows[~occ.cut_in[rows] | active_cut_in[rows]]
        q = occ.step[rows]
        if rows.size == 0:
            return n
        sa, sb = np.take(sc, q, axis=0), np.take(sc, q + 1, axis=0)     # np.take: fast row gathers
        da, db = np.take(dc, q, axis=0), np.take(dc, q + 1, axis=0)
        s_lo = np.minimum(sa, sb) - r
        s_hi = np.maximum(sa, sb) + r
        d_lo = np.minimum(da, db) - r
        d_hi = np.maximum(da, db) + r
        hit = ((occ.s_lo[rows, None] < s_hi) & (occ.s_hi[rows, None] > s_lo)
               & (occ.d_lo[rows, None] < d_hi) & (occ.d_hi[rows, None] > d_lo))
        hit_q = q[np.any(hit, axis=1)]
        return int(hit_q.min()) if hit_q.size else n


def _rate(x: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of samples x: central differences inside, one-sided at the ends (as np.gradient); 0 for < 3."""
    n = x.shape[0]
    if n < 3:
        return np.zeros(n)
    out = np.empty(n)
    out[1:-1] = (x[2:] - x[:-2]) * (0.5 / dt)
    out[0] = (x[1] - x[0]) / dt
    out[-1] = (x[-1] - x[-2]) / dt
    return out


def _corners(ego: EgoState, vp) -> tuple[np.ndarray, np.ndarray]:
    """The corners of the ego's footprint (x, y) at its measured pose (rear axle)."""
    c, s = math.cos(ego.yaw), math.sin(ego.yaw)
    u = np.array([-vp.rear_overhang, vp.length - vp.rear_overhang])[:, None].repeat(2, 1).ravel()
    w = np.array([-0.5 * vp.width, 0.5 * vp.width] * 2)
    return ego.x + c * u - s * w, ego.y + s * u + c * w


def _check_budget(budget) -> None:
    if budget.remaining() <= 0:
        raise BudgetExhausted("compute budget exhausted in the braking search")


def _gallop(feasible, g: int, k_min: int, k_max: int, budget) -> tuple[int, int]:
    """A bracket (lo, hi) of the braking boundary found from the guess ``g`` in steps doubling away from it:
    feasible at lo (or lo < k_min), not at hi."""
    lo, hi, step = k_min - 1, k_max, 1
    if feasible(g):
        lo = g
        while lo + step < hi:
            _check_budget(budget)
            if feasible(lo + step):
                lo, step = lo + step, 2 * step
            else:
                hi = lo + step
                break
    else:
        hi = g
        while hi - step >= k_min:
            _check_budget(budget)
            if feasible(hi - step):
                lo = hi - step
                break
            hi, step = hi - step, 2 * step
    return lo, hi
