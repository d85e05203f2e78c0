"""Online verification (Sec. III): the method's steps in order on one scene (inputs, the route, the
prediction, the intended part's check, the time-to-react search of ``search.py``) and the verdict.

A verified trajectory is intended[0..k] followed by a fail-safe trajectory from intended state k, where
intended[0..k] is collision-free against the occupancies of all legal behaviours and the fail-safe part
ends in an invariably safe state. ``Verifier.verify`` never raises: bad input or an internal failure is a
"not verified" verdict with its reason (the caller keeps its previous verified trajectory).
"""

from __future__ import annotations

import math
import time

import numpy as np

from .actuation import executed
from .budget import COST_PREDICTION, COST_PREDICTION_BOX, QP_MIN_S, UNLIMITED, BudgetExhausted, ComputeBudget, charge
from .consistency import check_trajectory
from .errors import FrameError, InputError, SolverError, VerifierError
from .failsafe import FailSafePlanner, FailSafeStart, PlanningContext, Prefix
from .failsafe.body import along_the_arc
from .frame import CurvilinearFrame
from .model import EgoState, Failure, Scene, Trajectory, Verdict
from .params import Params
from .cut_in import CutInRule, CutIns
from .prediction import EgoLanes, OccupancySet
from .qp import CheckedQP
from .road import RoadMap
from .routes import ROUTE_LENGTH, OnRoute, Route, Routes
from .search import Found, TimeToReactSearch
from .unseen import Phantom, unseen_road_users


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
        self.routes = Routes(road, self.params.prediction)
        self.ttr_search = TimeToReactSearch(self.planner, self.params.failsafe)
        self._bounds = road.bounds(50.0)
        self.last_occupancy: OccupancySet | None = None    # as used: boxes beyond the ego's reach left out
        self._last_predict: tuple | None = None
        self.last_route: Route | None = None
        pp, vp = self.params.prediction, self.params.vehicle
        self.cut_in_rule = CutInRule(pp.cut_in_reaction_time, abs(vp.a_lon_min), pp.vehicle.a_max)

    def prepare(self, max_length: float = ROUTE_LENGTH, budget: ComputeBudget = UNLIMITED) -> int:
        """The map-wide tables, then routes (frames, lane tables) while ``budget`` lasts, up to the routes'
        capacity: a process calls this at start-up so that no cycle pays for them. The number of routes
        built; the others are built on first use, or ahead of it by ``prebuild``."""
        return self.routes.prepare(max_length, budget)

    def prebuild(self, x: float, y: float, yaw: float, budget: ComputeBudget) -> int:
        """Between cycles: build, while ``budget`` lasts, the routes the ego at (x, y, yaw) may verify on
        next (so that no cycle builds one); the number built."""
        return self.routes.prebuild(x, y, yaw, budget, self.last_route)

    def full_occupancy(self) -> OccupancySet | None:
        """The last verification's occupancy with every box, also those beyond the ego's reach that it
        left out (``_reach_bound``): for independent checks and displays."""
        if self._last_predict is None or self.last_route is None:
            return None
        return self.last_route.predictor.predict(**self._last_predict)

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

    def _on_route(self, intended: Trajectory) -> OnRoute:
        """The route the intended trajectory follows and the prefix of it that stays on its frame."""
        route, (s, d, ok) = self.routes.choose(intended, self.last_route)
        if not ok[0]:
            raise FrameError("intended trajectory starts off the reference path")
        n = int(np.argmin(ok)) if not np.all(ok) else len(intended)   # verify the prefix on the frame
        if n < 2:
            raise InputError("intended trajectory leaves the mapped road immediately")
        intended = intended.slice(0, n)
        s, d = s[:n], d[:n]
        psi = np.remainder(intended.yaw - route.frame.heading_at(s) + math.pi, 2 * math.pi) - math.pi
        return OnRoute(route=route, intended=intended, s=s, d=d, psi=psi)

    def _predict(self, scene: Scene, fit: OnRoute, k_min: int, budget: ComputeBudget) -> OccupancySet:
        """The occupancy of every legal behaviour over the intended part and a full fail-safe horizon."""
        fp, vp = self.params.failsafe, self.params.vehicle
        route, s = fit.route, fit.s
        steps = fit.n - 1 + fp.steps
        ego_lanes = EgoLanes(lanes=frozenset(lid for lid, a, b in route.lane_spans),
                             rear=float(s[0]) - vp.rear_overhang, front=float(s[0]) + vp.center_offset + vp.front_reach,
                             occupied=route.predictor.lanes_touched(*_corners(scene.ego, vp), scene.ego.yaw),
                             stopping=float(self.cut_in_rule.stopping(np.array(max(scene.ego.v, 0.0)))))
        relevant = self._reach_bound(s, fit.intended.v, fit.n, steps, k_min)
        args = dict(obstacles=tuple(scene.obstacles), t0=fit.intended.t0, dt=fp.dt, steps=steps, ego=ego_lanes,
                    phantoms=self._unseen(scene, route))
        occ = route.predictor.predict(**args, relevant=relevant)
        charge(budget, COST_PREDICTION + COST_PREDICTION_BOX * len(occ))
        self.last_occupancy, self.last_route, self._last_predict = occ, route, args
        return occ

    def _intended_check(self, occ: OccupancySet, fit: OnRoute) -> tuple[CutIns, Prefix, int]:
        """The cut-in rule's view, the intended prefix's front and speeds, and its first unsafe interval."""
        fp, vp = self.params.failsafe, self.params.vehicle
        s, psi, intended = fit.s, fit.psi, fit.intended
        cut_ins = CutIns(occ, self.cut_in_rule)
        prefix = Prefix(s + (vp.length - vp.rear_overhang) * np.cos(psi) + 0.5 * vp.width * np.abs(np.sin(psi)),
                        np.maximum(intended.v, 0.0), intended.a)
        active = cut_ins.active(prefix.front, prefix.v, fp.dt, prefix.a_up(fit.n - 1))
        return cut_ins, prefix, self._first_collision(occ, fit.route.frame, s, fit.d, psi, fit.n, active)

    def _context(self, fit: OnRoute, occ: OccupancySet, cut_ins: CutIns, prefix: Prefix,
                 budget: ComputeBudget) -> PlanningContext:
        fp = self.params.failsafe
        ego_lane, neigh, road_lo, road_hi = self.routes.corridors(fit.route, float(fit.s[0]))
        return PlanningContext(fit.route.frame, occ, ego_lane, neigh, road_lo, road_hi, fit.route.lane_spans[-1][2],
                               fit.intended.t0, fp.dt, budget, cut_ins=cut_ins, prefix=prefix)

    def _time_to_react(self, ctx: PlanningContext, fit: OnRoute, k_min: int, k_max: int) -> Found:
        return self.ttr_search.run(ctx, lambda k: self._start(fit, k), k_min, k_max)

    def _start(self, fit: OnRoute, k: int) -> FailSafeStart:
        """The fail-safe's initial state at intended state k, its rates clipped to the vehicle's limits."""
        vp = self.params.vehicle
        it = fit.intended
        jerk, kdot = fit.rates[0][k], fit.rates[1][k]
        return FailSafeStart(k, float(fit.s[k]), float(fit.d[k]), float(fit.psi[k]), float(max(it.v[k], 0.0)),
                             float(it.a[k]), min(max(float(jerk), vp.jerk_min), vp.jerk_max), float(it.kappa[k]),
                             min(max(float(kdot), -vp.kappa_dot_max), vp.kappa_dot_max))

    def _verdict(self, fit: OnRoute, found: Found, k_min: int, timings: dict[str, float],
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

    def _unseen(self, scene: Scene, route: Route) -> tuple[Phantom, ...]:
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

    def _first_collision(self, occ: OccupancySet, frame: CurvilinearFrame, s, d, psi, n,
                         active_cut_in: np.ndarray) -> int:
        """First interval q in which the ego's footprint (swept) may meet an occupancy, or n. Cut-in rows
        count only where a legal changer may be while the ego is there (``active_cut_in``). The footprint is
        the three circles' sections, each bounded along and across the path by its box at the known heading
        (never more than the circle)."""
        vp = self.params.vehicle
        r, h, hw = vp.circle_radius, vp.section_half_length, 0.5 * vp.width
        if n < 2 or len(occ) == 0:
            return n
        off = self.planner.lat.offsets
        cos, sin = np.cos(psi), np.abs(np.sin(psi))
        dc = d[:, None] + off[None, :] * np.sin(psi)[:, None] + frame.drift(s[:, None], off[None, :])
        ext_s = np.minimum(h * np.abs(cos) + hw * sin, r)[:, None]       # (n, 1) each section's half box
        ext_d = np.minimum(hw * np.abs(cos) + h * sin, r)[:, None]
        # along the arc beside a curved path (body.along_the_arc): the curvature over the body's length
        kappa = np.maximum(np.abs(frame.curvature_at(s)), np.abs(frame.curvature_at(s + off[-1] + r)))
        kd = (kappa * (np.abs(d) + off[-1] * sin + r))[:, None]
        centre = off[None, :] * cos[:, None]                            # never beyond the circles
        back = s[:, None] + np.maximum(along_the_arc(centre - ext_s, kd, upper=False), centre - r)
        fore = s[:, None] + np.minimum(along_the_arc(centre + ext_s, kd, upper=True), centre + r)
        sl = occ.interval(0, n - 1)
        rows = np.arange(sl.start, sl.stop)
        rows = rows[~occ.cut_in[rows] | active_cut_in[rows]]
        q = occ.step[rows]
        if rows.size == 0:
            return n
        da, db = np.take(dc, q, axis=0), np.take(dc, q + 1, axis=0)     # np.take: fast row gathers
        ed_a, ed_b = np.take(ext_d, q, axis=0), np.take(ext_d, q + 1, axis=0)
        s_lo = np.minimum(np.take(back, q, axis=0), np.take(back, q + 1, axis=0))
        s_hi = np.maximum(np.take(fore, q, axis=0), np.take(fore, q + 1, axis=0))
        d_lo = np.minimum(da - ed_a, db - ed_b)
        d_hi = np.maximum(da + ed_a, db + ed_b)
        hit = ((occ.s_lo[rows, None] < s_hi) & (occ.s_hi[rows, None] > s_lo)
               & (occ.d_lo[rows, None] < d_hi) & (occ.d_hi[rows, None] > d_lo))
        hit_q = q[np.any(hit, axis=1)]
        return int(hit_q.min()) if hit_q.size else n


def _corners(ego: EgoState, vp) -> tuple[np.ndarray, np.ndarray]:
    """The corners of the ego's footprint (x, y) at its measured pose (rear axle)."""
    c, s = math.cos(ego.yaw), math.sin(ego.yaw)
    u = np.array([-vp.rear_overhang, vp.length - vp.rear_overhang])[:, None].repeat(2, 1).ravel()
    w = np.array([-0.5 * vp.width, 0.5 * vp.width] * 2)
    return ego.x + c * u - s * w, ego.y + s * u + c * w
