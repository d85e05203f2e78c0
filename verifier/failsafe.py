"""Fail-safe trajectory generation (Sec. V-C, Fig. 7): constraints, braking check, evasive
acceleration, longitudinal QP, lateral QP along it, and the fallback when lateral motion is infeasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .backoff import Backoff
from .cut_in import CutIns
from .budget import (COST_BRAKE_TEST, COST_PLAN_ATTEMPT, UNLIMITED, BudgetExhausted, ComputeBudget,
                     charge, qp_cost, qp_limits)
from .errors import SolverError
from .frame import CurvilinearFrame
from .lateral import LateralQP
from .longitudinal import LongitudinalQP, LonSolution
from .qp import CheckedQP
from .memory import StartMemory
from .model import FailSafeTrajectory, Maneuver, Terminal, Trajectory
from .params import Params
from .prediction import OccupancySet
from .safe_distance import ego_braking_distance, evasive_time
from .safe_set import LeaderBound, evasive_rhs



FOLLOWER_SLACK = 0.5    # [m] a follower's box is centred within this of the band of the ego's lateral positions
MIN_BRAKING = 0.5       # [m/s^2] a manoeuvre whose friction share leaves less braking than this is not tried


class _Rejected(Exception):
    """A manoeuvre ruled out by a check (not a solver failure); the message says why."""


@dataclass(frozen=True)
class LaneCorridor:
    """A lane as a lateral band [d_lo, d_hi] of the reference frame near the fail-safe's start."""

    lane_id: str
    d_lo: float
    d_hi: float
    kind: str = "driving"

    @property
    def center(self) -> float:
        return 0.5 * (self.d_lo + self.d_hi)


@dataclass(frozen=True, eq=False)
class PlanningContext:
    """Everything the fail-safe planner needs about the scene, computed once per verification."""

    ref: CurvilinearFrame
    occ: OccupancySet
    ego_lane: LaneCorridor
    neighbours: tuple[LaneCorridor, ...]     # same-direction adjacent lanes (incl. shoulder)
    road_lo: float
    road_hi: float
    s_end: float                               # end of the mapped road along the reference path
    t0: float
    dt: float
    budget: ComputeBudget = UNLIMITED          # compute left for this verification (checked before QPs)
    cut_ins: CutIns | None = None              # the occupancy's cut-in rows (rule 2) ...
    prefix: Prefix | None = None               # ... judged on the intended part before the start and the
                                               # fail-safe after it
    memo: dict = field(default_factory=dict, repr=False)   # constraint extractions of this verification:
                                               # the search asks for the same ones several times


@dataclass(frozen=True, eq=False)
class Prefix:
    """The intended part at the occupancy's steps: the foremost point of the ego's footprint along the path
    (rule 2 is judged on the real front: where a changer can be ahead of the ego), speed and acceleration."""

    front: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def a_up(self, k: int) -> float:
        """The highest acceleration up to step k (at least 0)."""
        return max(float(np.max(self.a[:k + 1], initial=0.0)), 0.0)


def _memo(ctx: PlanningContext, key, compute):
    """ctx.memo[key], computed once per verification (the search asks for the same extractions often)."""
    hit = ctx.memo.get(key)
    if hit is None:
        hit = ctx.memo[key] = compute()
    return hit


@dataclass(frozen=True)
class FailSafeStart:
    """Initial state of the fail-safe at step k0 of the grid, curvilinear (rear axle)."""

    k0: int
    s: float
    d: float
    psi: float
    v: float
    a: float
    j: float
    kappa: float
    kappa_dot: float


class FailSafePlanner:
    """Holds the two QPs (set up once) and runs Fig. 7 for a given start state."""

    def __init__(self, params: Params, qp_class: type[CheckedQP] = CheckedQP) -> None:
        self.p = params
        self.lon = LongitudinalQP(params, qp_class)
        self.lat = LateralQP(params, qp_class)
        self.N = params.failsafe.steps
        self._lon_last = StartMemory(1, self.N)   # (manoeuvre, lane) -> its last longitudinal solution
        # (manoeuvre, lane, closed-form lon) -> lateral optima of the search's starts of the last cycle or two
        self._lat_last = StartMemory(4, self.N)
        self._lon_backoff: dict = {}      # (manoeuvre, lane) -> Backoff of its full QP time limit
        self._profiles: dict = {}       # min_position_profile results: the search asks for each several times
        self._t = params.failsafe.dt * np.arange(1, self.N + 1)      # times of states 1..N
        self._t.setflags(write=False)
        self._unit = np.linspace(0.0, 1.0, 40)                        # road curvature samples ahead

    # ------------------------------------------------------------------ constraint extraction
    def _followers(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float) -> np.ndarray:
        """Obstacles that are legal followers in the band [lo, hi] of the ego's lateral positions in a lane:
        lane-following in that lane (their box centred in the band, never a cut-in row) along the reference
        direction, with their least position behind the ego's centre when first in the band (Sec. V-C, eq. 20):
        a vehicle in another lane is never one. A boolean mask over the obstacle indices of the occupancy
        set (read-only, memoised per context)."""
        return _memo(ctx, ("followers", x0, lo, hi), lambda: self._followers_of(ctx, x0, lo, hi))

    def _grown(self, ctx: PlanningContext, r: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """d_lo - r and d_hi + r of every box (r: the circle radius unless given), once per verification."""
        r = self.p.vehicle.circle_radius if r is None else r
        return _memo(ctx, ("grown", r), lambda: (ctx.occ.d_lo - r, ctx.occ.d_hi + r))

    def _body(self, man: Maneuver, x0: FailSafeStart) -> tuple[float, float | None]:
        """The footprint's reach across the path beside each circle centre, and the heading bound of the
        lateral QP that makes it hold (None: the QP's own): braking keeps a small heading, so its footprint
        is nearly as narrow as the vehicle; the evasive manoeuvres turn up to the QP's limit."""
        from .lateral import PSI_MAX
        if man != Maneuver.BRAKE:
            return self.p.vehicle.lateral_extent(PSI_MAX), None
        psi_cap = min(max(self.p.failsafe.brake_heading_limit, abs(x0.psi) + 0.02), PSI_MAX)
        return self.p.vehicle.lateral_extent(psi_cap), psi_cap

    def _followers_of(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float) -> np.ndarray:
        occ = ctx.occ
        sl = occ.interval(x0.k0, x0.k0 + self.N)
        centre = x0.s + self.p.vehicle.center_offset
        mid = 0.5 * (occ.d_lo[sl] + occ.d_hi[sl])
        rows = np.flatnonzero(occ.follow[sl] & (mid > lo - FOLLOWER_SLACK) & (mid < hi + FOLLOWER_SLACK)) + sl.start
        obs, step = occ.obs[rows], occ.step[rows]
        first = np.full(len(occ.obstacle_ids) + 1, np.iinfo(np.int64).max)
        np.minimum.at(first, obs, step)
        # judged where it is first in the band: at the start, or later when it comes along its lane from
        # behind the route's first lane (its boxes there are clipped to the route's start, behind the ego)
        m = (step == first[obs]) & (occ.s_lo[rows] < centre)
        mask = np.zeros(len(occ.obstacle_ids) + 1, dtype=bool)
        mask[obs[m]] = True
        mask.setflags(write=False)
        return mask

    def longitudinal_bounds(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float,
                            with_followers: bool, pass_speed: float | None = None):
        """s_max (eq. 19) and s_min (eq. 20) for states 1..N, the terminal leader, on the rear axle.

        ``pass_speed``: boxes that the ego, at this constant speed, would already have passed completely
        are left to the lateral QP (which checks every box along the planned s(t), so an unpassable one
        still makes the manoeuvre infeasible); None: stay behind every box ahead (eq. 19).
        Memoised per context (read-only arrays).
        """
        return _memo(ctx, ("lon", x0, lo, hi, with_followers, pass_speed),
                     lambda: self._longitudinal_bounds(ctx, x0, lo, hi, with_followers, pass_speed))

    def _longitudinal_bounds(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float,
                             with_followers: bool, pass_speed: float | None):
        vp = self.p.vehicle
        occ, N, k0 = ctx.occ, self.N, x0.k0
        r = vp.circle_radius
        front = vp.center_offset + vp.front_reach      # rear axle -> front of the collision model
        sl = occ.interval(k0, k0 + N)
        d_lo_r, d_hi_r = self._grown(ctx)
        d_lo_r, d_hi_r = d_lo_r[sl], d_hi_r[sl]
        # a box that leaves room for the circles beside it inside [lo, hi] is left to the lateral QP
        # (it checks every box along s(t)); only boxes spanning the whole band force "stay behind"
        blocking = (d_lo_r < lo) & (d_hi_r > hi) & ~occ.cut_in[sl]    # cut-ins: rule 2, judged on the profile
        fol = self._followers(ctx, x0, lo, hi)
        is_fol = fol[occ.obs[sl]] & occ.follow[sl]
        lead_rows = np.flatnonzero(blocking & ~is_fol) + sl.start
        m = occ.step[lead_rows] - k0                    # interval index 0..N-1 touches states m and m+1
        if pass_speed is not None:
            rear = x0.s + pass_speed * ((m + 1) * self.p.failsafe.dt) - vp.circle_radius
            passed = occ.s_hi[lead_rows] >= rear
            lead_rows, m = lead_rows[passed], m[passed]
        s_max = np.full(N + 1, ctx.s_end - front)
        bound = occ.s_lo[lead_rows] - front
        np.minimum.at(s_max, m + 1, bound)
        np.minimum.at(s_max, np.maximum(m, 1), bound)
        s_min = np.full(N + 1, -np.inf)
        if with_followers:
            band = (d_lo_r < hi) & (d_hi_r > lo)
            fol_rows = np.flatnonzero(band & is_fol) + sl.start
            mf = occ.step[fol_rows] - k0
            np.maximum.at(s_min, mf + 1, occ.s_hi[fol_rows] + r)
            np.maximum.at(s_min, np.maximum(mf, 1), occ.s_hi[fol_rows] + r)
        last = lead_rows[m == N - 1]
        if last.size:
            stops = occ.s_stop[last]
            j = last[stops.argmin()]
            s_stop_j = float(occ.s_stop[j])          # the least stop position
            ab = float(occ.a_brake[j]) if occ.a_brake[j] > 0 else self.p.failsafe.a_brake_obstacle
            vmin = math.sqrt(max(0.0, 2 * ab * (s_stop_j - float(occ.s_lo[j]))))
            lead = LeaderBound(float(occ.s_lo[last].min()), s_stop_j, vmin, ab)
        else:
            lead = LeaderBound(math.inf, math.inf, 0.0, self.p.failsafe.a_brake_obstacle)
        s1_rhs = min(lead.s_stop, ctx.s_end) - front
        s_min, s_max = s_min[1:], s_max[1:]
        s_min.setflags(write=False)
        s_max.setflags(write=False)
        return s_min, s_max, lead, s1_rhs

    def braking_possible(self, x0: FailSafeStart, s_max: np.ndarray) -> bool:
        """ITSC 2018 Prop. 1 (Prop. 4 here): s0 + v0 (τ + δ_brake) - |a| τ^2 / 2 <= s_max(t), τ = min(t, v0/|a|)."""
        vp, fp = self.p.vehicle, self.p.failsafe
        t = self._t
        a = abs(vp.a_lon_min)
        v0 = max(x0.v, 0.0)
        tau = np.minimum(t, v0 / a)
        return bool(np.all(x0.s + v0 * (tau + fp.delta_brake) - 0.5 * a * tau ** 2 <= s_max + 1e-6))

    def min_position_profile(self, x0: FailSafeStart, a_min: float) -> tuple[np.ndarray, np.ndarray]:
        """Pointwise least s(t) and v(t) over all admissible inputs (closed form): jerk at its limit down
        to a_min, then a_min until standstill. Any feasible trajectory is at or ahead of it at every step.
        Memoised per (start, a_min) (read-only arrays): the precheck, the QP-clearance test and the braking
        fallback of one start all need it."""
        key = (x0, a_min)
        hit = self._profiles.get(key)
        if hit is None:
            if len(self._profiles) >= 256:
                self._profiles.clear()
            hit = self._profiles[key] = self._min_position_profile(x0, a_min)
        return hit

    def _min_position_profile(self, x0: FailSafeStart, a_min: float) -> tuple[np.ndarray, np.ndarray]:
        vp = self.p.vehicle
        t = self._t
        j = vp.jerk_min
        a0 = min(max(x0.a, a_min), vp.a_lon_max)
        v0 = max(x0.v, 0.0)
        t1 = (a_min - a0) / j                                   # end of the jerk phase
        t_stop = (-a0 - math.sqrt(a0 * a0 - 2 * j * v0)) / j    # standstill if it happened in phase 1
        if t_stop > t1:
            v1 = v0 + a0 * t1 + 0.5 * j * t1 * t1
            t_stop = t1 + v1 / -a_min if a_min < 0.0 else math.inf      # no braking left: never stands

        def state(tt):
            tp = np.minimum(tt, t1)
            s = v0 * tp + 0.5 * a0 * tp ** 2 + j * tp ** 3 / 6
            v = v0 + a0 * tp + 0.5 * j * tp ** 2
            tq = np.maximum(tt - t1, 0.0)
            return s + v * tq + 0.5 * a_min * tq ** 2, v + a_min * tq

        s, v = state(np.minimum(t, t_stop))      # at t >= t_stop: the standstill position state(t_stop)
        s = x0.s + s
        v = np.where(t >= t_stop, 0.0, np.maximum(v, 0.0))
        s.setflags(write=False)
        v.setflags(write=False)
        return s, v

    def coasting_profile(self, x0: FailSafeStart) -> tuple[np.ndarray, np.ndarray]:
        """s(t), v(t) when the acceleration is brought to zero at the jerk limit and the speed then held."""
        vp = self.p.vehicle
        t = self._t
        a0 = min(max(x0.a, vp.a_lon_min), vp.a_lon_max)
        j = vp.jerk_min if a0 > 0 else vp.jerk_max
        t1 = -a0 / j if a0 != 0 else 0.0
        tp = np.minimum(t, t1)
        v = x0.v + a0 * tp + 0.5 * j * tp ** 2
        s = x0.v * tp + 0.5 * a0 * tp ** 2 + j * tp ** 3 / 6 + v * np.maximum(t - t1, 0.0)
        return x0.s + s, np.maximum(v, 0.0)

    def profile_solution(self, x0: FailSafeStart, s: np.ndarray, v: np.ndarray) -> LonSolution:
        """A closed-form profile (states 1..N) as a longitudinal solution (objective NaN: not a QP optimum)."""
        vp, fp = self.p.vehicle, self.p.failsafe
        s = np.concatenate(((x0.s,), s))
        v = np.concatenate(((max(x0.v, 0.0),), v))
        a = np.concatenate(((min(max(x0.a, vp.a_lon_min), vp.a_lon_max),), np.diff(v) / fp.dt))
        j = np.concatenate(((x0.j,), np.diff(a) / fp.dt))
        return LonSolution(s, v, a, np.clip(j, vp.jerk_min, vp.jerk_max), np.zeros(self.N), float("nan"), 0.0, 0)

    def emergency_braking(self, x0: FailSafeStart, a_min: float | None = None) -> LonSolution:
        """The full-braking profile (min_position_profile) as a longitudinal solution. Memoised like the
        profile (read-only arrays): the braking test and the plan at one start share it, and so do the
        lateral bounds along it."""
        a_min = self.p.vehicle.a_lon_min if a_min is None else a_min
        key = ("braking", x0, a_min)
        hit = self._profiles.get(key)
        if hit is None:
            if len(self._profiles) >= 256:
                self._profiles.clear()
            hit = self.profile_solution(x0, *self.min_position_profile(x0, a_min))
            for arr in (hit.s, hit.v, hit.a, hit.j, hit.u):
                arr.setflags(write=False)
            self._profiles[key] = hit
        return hit

    def profile_ok(self, s: np.ndarray, v: np.ndarray, a_min: float, s_min: np.ndarray, s_max: np.ndarray,
                   s1_rhs: float) -> bool:
        """Does a closed-form profile meet every hard longitudinal constraint, with the precheck margin?"""
        fp = self.p.failsafe
        m = fp.precheck_margin
        D = ego_braking_distance(v[-1], a_min, fp.delta_brake)
        return bool(np.all(s <= s_max - m) and np.all(s >= s_min + m) and s[-1] + D <= s1_rhs - m)

    def _lon_precheck(self, x0: FailSafeStart, a_min: float, s_max: np.ndarray, s1_rhs: float) -> str:
        """Exact-enough necessary condition for the longitudinal QP with upper bounds only (cheap)."""
        fp = self.p.failsafe
        s, v = self.min_position_profile(x0, a_min)
        tol = -fp.precheck_margin       # borderline problems are rejected: slow for OSQP and barely safe
        bad = np.nonzero(s > s_max + tol)[0]
        if bad.size:
            return f"cannot stay behind the obstacle at t = {(bad[0] + 1) * fp.dt:.1f} s even braking fully"
        D = ego_braking_distance(v[-1], a_min, fp.delta_brake)
        if s[-1] + D > s1_rhs + tol:
            return "cannot reach the invariably safe set (safe distance, eq. 4) by the horizon"
        return ""

    def brake_clearance(self, x0: FailSafeStart, a_min: float, s_max: np.ndarray, s1_rhs: float) -> float:
        """How far the full-braking profile stays inside its upper bounds and the terminal safe distance
        (eq. 4) [m]: the width of the braking QP's feasible set along s."""
        s, v = self.min_position_profile(x0, a_min)
        D = ego_braking_distance(v[-1], a_min, self.p.failsafe.delta_brake)
        return float(min(np.min(s_max - s), s1_rhs - (s[-1] + D)))

    def evasive_acceleration(self, x0: FailSafeStart, s_max_lane: np.ndarray, target: LaneCorridor,
                             ) -> float:
        """ITSC 2018 Prop. 2 (Prop. 5 here): lateral acceleration to reach the target lane before the GTTC."""
        vp, fp = self.p.vehicle, self.p.failsafe
        t = self._t
        hit = np.nonzero(x0.s + x0.v * t > s_max_lane)[0]
        gttc = float(t[hit[0]]) if hit.size else float(t[-1])
        d_eva = max(0.0, abs(target.center - x0.d) - max(0.0, 0.5 * (target.d_hi - target.d_lo) - 0.5 * vp.width))
        side = math.copysign(1.0, target.center - x0.d)
        v_lat = side * x0.v * math.sin(x0.psi)
        span = gttc - fp.delta_steer
        if span <= 0:
            return math.inf
        return max(0.0, 2 * (d_eva - v_lat * span) / span ** 2)

    def lateral_bounds(self, ctx: PlanningContext, x0: FailSafeStart, s: np.ndarray, d_target: float,
                       ignore: np.ndarray, ignore_band: tuple[float, float], active: np.ndarray,
                       reach: float | None = None):
        """d_i,min / d_i,max for the three circles along the planned s(t) (steps 1..N), and road bounds;
        ``ignore``: mask of the obstacles (legal followers) whose rows in ``ignore_band`` are left out;
        ``active``: the cut-in rows that count along this s(t) (``active_cut_ins``); ``reach``: the footprint's
        reach across the path beside a circle centre (``_body``; None: the circle radius). Memoised per context
        on the identity of ``s``, ``ignore`` and ``active`` (kept in the memo, so never reused)."""
        reach = self.p.vehicle.circle_radius if reach is None else reach
        key = ("lat", x0, id(s), d_target, id(ignore), ignore_band, id(active), reach)
        hit = ctx.memo.get(key)
        if hit is None or hit[0] is not s or hit[1] is not ignore or hit[2] is not active:
            hit = ctx.memo[key] = (s, ignore, active,
                                   self._lateral_bounds(ctx, x0, s, d_target, ignore, ignore_band, active, reach))
        return hit[3]

    def _lateral_bounds(self, ctx: PlanningContext, x0: FailSafeStart, s: np.ndarray, d_target: float,
                        ignore: np.ndarray, ignore_band: tuple[float, float], active: np.ndarray, reach: float):
        vp = self.p.vehicle
        occ, N, k0 = ctx.occ, self.N, x0.k0
        r = vp.circle_radius
        off = self.lat.offsets
        sl = occ.interval(k0, k0 + N)
        rows = np.arange(sl.start, sl.stop)
        d_lo_r, d_hi_r = self._grown(ctx)
        skip = (ignore[occ.obs[sl]] & occ.follow[sl] & (d_lo_r[sl] < ignore_band[1])
                & (d_hi_r[sl] > ignore_band[0]))
        skip |= occ.cut_in[sl] & ~active[sl]
        rows = rows[~skip]
        m = occ.step[rows] - k0
        sc = s[:, None] + off[None, :]                  # circle arc positions (N+1, 3)
        lo_i = np.minimum(sc[:-1], sc[1:]) - r + 1e-2   # swept over each interval (N, 3)
        hi_i = np.maximum(sc[:-1], sc[1:]) + r - 1e-2
        ov = (occ.s_lo[rows, None] < np.take(hi_i, m, axis=0)) & (occ.s_hi[rows, None] > np.take(lo_i, m, axis=0))
        half_w = 0.5 * vp.width
        dmin = np.full((N + 1, 3), ctx.road_lo + half_w)
        dmax = np.full((N + 1, 3), ctx.road_hi - half_w)
        # the start may already sit outside (e.g. parked askew): never demand more than it has
        d0c = x0.d + off * x0.psi
        dmin = np.minimum(dmin, d0c[None, :])
        dmax = np.maximum(dmax, d0c[None, :])
        centre = 0.5 * (occ.d_lo[rows] + occ.d_hi[rows])
        below = centre < d_target                      # obstacle right of the target: pass on its left
        r_all, c_all = np.nonzero(ov)
        b = below[r_all]
        rr, cc = r_all[b], c_all[b]
        dmin_f, dmax_f = dmin.ravel(), dmax.ravel()         # views: 1-D ufunc.at is ~8x faster than 2-D
        for st in (m[rr], m[rr] + 1):
            np.maximum.at(dmin_f, st * 3 + cc, occ.d_hi[rows[rr]] + reach)
        rr, cc = r_all[~b], c_all[~b]
        for st in (m[rr], m[rr] + 1):
            np.minimum.at(dmax_f, st * 3 + cc, occ.d_lo[rows[rr]] - reach)
        dmin, dmax = dmin[1:], dmax[1:]
        dmin.setflags(write=False)
        dmax.setflags(write=False)
        return dmin, dmax

    # ------------------------------------------------------------------ Fig. 7
    def _road_lateral(self, ctx: PlanningContext, x0: FailSafeStart) -> float:
        """Lateral acceleration that following the road's curvature needs at the current speed."""
        def compute() -> float:
            reach = x0.v * self.p.failsafe.horizon + 10.0
            return x0.v ** 2 * float(np.max(np.abs(ctx.ref.curvature_at(x0.s + reach * self._unit))))

        return _memo(ctx, ("road_lateral", x0.s, x0.v), compute)

    def braking_limit(self, ctx: PlanningContext, x0: FailSafeStart) -> float:
        """a_min for braking along the road: the friction circle (eq. 17) minus the road's lateral
        acceleration at the current speed (the speed only drops while braking)."""
        vp = self.p.vehicle
        a_lat = self._road_lateral(ctx, x0)
        return -min(abs(vp.a_lon_min), math.sqrt(max(vp.a_max ** 2 - a_lat ** 2, 0.0)))

    def brake_feasible(self, ctx: PlanningContext, x0: FailSafeStart) -> bool:
        """Cheap test used by the time-to-react search: does a braking fail-safe exist from x0?

        True means the full-braking profile meets every longitudinal constraint and the invariably safe
        terminal set while the ego holds its lateral position, which is a fail-safe trajectory in itself
        (plan() then computes the comfortable one). False is not a proof of infeasibility.
        """
        charge(ctx.budget, COST_BRAKE_TEST)
        if abs(x0.psi) > 0.03 or abs(x0.kappa - float(ctx.ref.curvature_at(x0.s))) > 0.005:
            return False
        ego = ctx.ego_lane
        lo_b, hi_b = self._ego_band(ctx, x0)
        s_min_b, s_max_b, _, rhs_b = self.longitudinal_bounds(ctx, x0, lo_b, hi_b, with_followers=False)
        a_min = self.braking_limit(ctx, x0)
        if a_min > -MIN_BRAKING or self._lon_precheck(x0, a_min, s_max_b, rhs_b):
            return False
        lon = self.emergency_braking(x0, a_min)
        fol_ego = self._followers(ctx, x0, lo_b, hi_b)
        reach, _ = self._body(Maneuver.BRAKE, x0)
        dmin, dmax = self.lateral_bounds(ctx, x0, lon.s, ego.center, fol_ego, (lo_b, hi_b),
                                         self.active_cut_ins(ctx, x0, lon), reach)
        held = x0.d + self.lat.offsets * x0.psi
        if (dmin > held[None, :] + 1e-9).any() or (dmax < held[None, :] - 1e-9).any():
            return False
        return not self.terminal_postcheck(ctx, x0, lon, float(held.min()), float(held.max()), a_min, reach)

    def plan(self, ctx: PlanningContext, x0: FailSafeStart, evasive_only: bool = False
             ) -> tuple[FailSafeTrajectory | None, str]:
        """A fail-safe trajectory from x0, or None and the reason (Fig. 7 steps 1-9): the manoeuvres in
        turn, the first that passes every check wins."""
        charge(ctx.budget, COST_PLAN_ATTEMPT)
        band = self._ego_band(ctx, x0)
        bounds = self.longitudinal_bounds(ctx, x0, *band, with_followers=False)
        reasons: list[str] = []
        for man, lane in self._order(ctx, x0, bounds[1], evasive_only):
            if ctx.budget.remaining() <= 0:
                raise BudgetExhausted(f"compute budget exhausted before {man.value}")
            notes: list[str] = []
            try:
                return self._attempt(ctx, x0, man, lane, band, bounds, notes), ""
            except (_Rejected, SolverError) as exc:
                reasons += [f"{man.value}: {n}" for n in notes] + [f"{man.value}: {exc}"]
        return None, "; ".join(reasons) if reasons else "no manoeuvre"

    def _ego_band(self, ctx: PlanningContext, x0: FailSafeStart) -> tuple[float, float]:
        """The centre positions across the ego's lane that keep the body inside it (or where it is now)."""
        hw = 0.5 * self.p.vehicle.width
        return min(x0.d, ctx.ego_lane.d_lo + hw), max(x0.d, ctx.ego_lane.d_hi - hw)

    def _order(self, ctx: PlanningContext, x0: FailSafeStart, s_max_b: np.ndarray, evasive_only: bool
               ) -> list[tuple[Maneuver, LaneCorridor]]:
        """Braking first where full braking stays behind everything, else the evasive manoeuvres first."""
        ego = ctx.ego_lane
        evasions = [(Maneuver.EVADE_LEFT if nb.center > ego.center else Maneuver.EVADE_RIGHT, nb)
                    for nb in ctx.neighbours]
        if evasive_only:
            return evasions
        if self.braking_possible(x0, s_max_b):
            return [(Maneuver.BRAKE, ego)] + evasions
        return evasions + [(Maneuver.BRAKE, ego)]

    def _attempt(self, ctx: PlanningContext, x0: FailSafeStart, man: Maneuver, lane: LaneCorridor,
                 band: tuple[float, float], bounds: tuple, notes: list[str]) -> FailSafeTrajectory:
        """One manoeuvre: its longitudinal profile, the lateral QP, the terminal check; raises _Rejected
        or SolverError with the reason. ``notes``: fallbacks taken on the way (said if it fails)."""
        if man == Maneuver.BRAKE:
            lon, a_after = self._brake_profile(ctx, x0, band, bounds, notes)
        else:
            lon, a_after = self._evasive_profile(ctx, x0, man, lane, bounds[1], notes)
        traj, d, lat_objective = self._lateral(ctx, x0, lon, man, lane, self._followers(ctx, x0, *band), band)
        dN = d[-1] + self.lat.offsets * float(traj.yaw[-1] - ctx.ref.heading_at(lon.s[-1]))
        why = self.terminal_postcheck(ctx, x0, lon, float(dN.min()), float(dN.max()), a_after,
                                      self._body(man, x0)[0])
        if why:
            raise _Rejected(why)
        terminal = Terminal.STANDSTILL if lon.v[-1] < 0.05 else Terminal.SAFE_DISTANCE
        return FailSafeTrajectory(traj, man, lane.lane_id, lon.s, d, terminal, lon.objective, lat_objective)

    def _brake_profile(self, ctx: PlanningContext, x0: FailSafeStart, band: tuple[float, float],
                       bounds: tuple, notes: list[str]) -> tuple[LonSolution, float]:
        """Braking in the ego's lane: the comfort QP, or full braking where that is the safe answer."""
        s_max_b, rhs_b = bounds[1], bounds[3]
        a_min = self.braking_limit(ctx, x0)
        if a_min > -MIN_BRAKING:
            raise _Rejected("the road's curvature ahead leaves no friction for braking")
        why = self._lon_precheck(x0, a_min, s_max_b, rhs_b)
        if why:
            raise _Rejected(why)
        if self._cut_in_ahead(ctx, x0, self.emergency_braking(x0, a_min), *band):
            # full braking is the least progress from here: no braking keeps clear (rule 2)
            raise _Rejected("cannot keep the safe distance a legal cut-in leaves")
        lon = self._brake_qp(ctx, x0, a_min, bounds, notes)
        if math.isfinite(lon.objective) and self._cut_in_ahead(ctx, x0, lon, *band):
            # comfort braking may close in on a legal cut-in that full braking keeps clear of
            lon = self.emergency_braking(x0, a_min)
            notes.append("the comfort profile meets a legal cut-in; using full braking")
        return lon, a_min

    def _brake_qp(self, ctx: PlanningContext, x0: FailSafeStart, a_min: float, bounds: tuple,
                  notes: list[str]) -> LonSolution:
        """The comfort-optimal braking QP; where it does not converge within its budget, the full-braking
        profile, which satisfies every hard constraint (checked by the precheck with a margin)."""
        s_min_b, s_max_b, _, rhs_b = bounds
        ego = ctx.ego_lane
        clearance = self.brake_clearance(x0, a_min, s_max_b, rhs_b)
        try:
            if clearance < self.p.failsafe.brake_qp_min_clearance:
                raise SolverError(f"clearance {clearance:.1f} m: comfort QP skipped")
            self._warm(Maneuver.BRAKE, ego, ctx, x0)
            lim = qp_limits(ctx.budget, self.p.failsafe.osqp_time_limit_brake)
            lon = self._charged(ctx, self.lon.qp, self.lon.solve, np.array([x0.s, x0.v, x0.a, x0.j]),
                                s_min_b, s_max_b, a_min, s1_rhs=rhs_b, time_limit=lim.time_limit,
                                max_iter=lim.max_iter)
            self._remember(Maneuver.BRAKE, ego, ctx, x0, lon)
            return lon
        except SolverError as exc:
            notes.append(f"{exc}; using the full-braking profile")
            return self.emergency_braking(x0, a_min)

    def _evasive_profile(self, ctx: PlanningContext, x0: FailSafeStart, man: Maneuver, lane: LaneCorridor,
                         s_max_b: np.ndarray, notes: list[str]) -> tuple[LonSolution, float]:
        """The longitudinal part of an evasive manoeuvre into ``lane``, braking within the friction left."""
        hw = 0.5 * self.p.vehicle.width
        a_brake = self._evasive_braking(ctx, x0, s_max_b, lane)
        # pass what can be passed (the lateral QP checks those boxes along s(t)). Staying behind every
        # box instead bounds s by a superset of boxes (tighter s_max and leader), so it cannot pass the
        # precheck when this fails
        s_min_t, s_max_t, lead_t, rhs_t = self.longitudinal_bounds(ctx, x0, lane.d_lo + hw, lane.d_hi - hw, True,
                                                                   x0.v)
        why = self._lon_precheck(x0, -a_brake, s_max_t, rhs_t)
        if why:
            raise _Rejected(why)
        eva_rhs, t_eva = self._evasive_terminal(ctx, lane, lead_t)
        lon = self._evasive_qp(ctx, x0, man, lane, a_brake, (s_min_t, s_max_t, rhs_t), (eva_rhs, t_eva), notes)
        return lon, -a_brake

    def _evasive_braking(self, ctx: PlanningContext, x0: FailSafeStart, s_max_b: np.ndarray,
                         lane: LaneCorridor) -> float:
        """The braking the friction circle (eq. 17) leaves beside the lane change and the road's curve."""
        vp = self.p.vehicle
        a_eva = self.evasive_acceleration(x0, s_max_b, lane)
        if not a_eva < vp.a_max:
            raise _Rejected(f"evasive acceleration {a_eva:.1f} exceeds a_max")
        a_lat = a_eva + self._road_lateral(ctx, x0)
        if not a_lat < vp.a_max:
            raise _Rejected("evasive plus road lateral acceleration exceeds a_max")
        a_brake = min(abs(vp.a_lon_min), math.sqrt(vp.a_max ** 2 - a_lat ** 2))
        if a_brake < MIN_BRAKING:
            raise _Rejected("evasive plus road lateral acceleration leaves no braking")
        return a_brake

    def _evasive_terminal(self, ctx: PlanningContext, lane: LaneCorridor, lead_t: LeaderBound
                          ) -> tuple[float, float]:
        """The evasive-distance terminal bound (eq. 24) on the front, and t_eva; inf when not used."""
        fp, vp = self.p.failsafe, self.p.vehicle
        if not fp.terminal_evasive:
            return np.inf, 1.0
        t_eva = evasive_time(abs(lane.center - ctx.ego_lane.center), fp.a_lat_evasive, fp.delta_steer)
        return evasive_rhs(lead_t, t_eva) - vp.center_offset - vp.front_reach, t_eva

    def _evasive_qp(self, ctx: PlanningContext, x0: FailSafeStart, man: Maneuver, lane: LaneCorridor,
                    a_brake: float, bounds_t: tuple, terminal: tuple[float, float], notes: list[str]
                    ) -> LonSolution:
        """The comfort QP of an evasive manoeuvre (paused by its back-off after failures), else a
        closed-form profile that meets every hard constraint; SolverError when neither exists."""
        fp = self.p.failsafe
        s_min_t, s_max_t, rhs_t = bounds_t
        eva_rhs, t_eva = terminal
        # a sliver of a feasible set: ADMM crawls there, and the closed-form profile is the answer
        clearance = self.brake_clearance(x0, -a_brake, s_max_t, rhs_t)
        skip = clearance < fp.evasive_qp_min_clearance
        backoff = self._lon_backoff.get((man, lane.lane_id))
        if backoff is None:          # after a failure at the full limit: the short one (or no QP) for a while
            backoff = self._lon_backoff[(man, lane.lane_id)] = Backoff(fp.lon_fail_memory, 3)
        full = not skip and backoff.ready()
        limit = fp.osqp_time_limit if full else fp.osqp_time_limit_after_fail
        try:
            if skip:
                raise SolverError(f"clearance {clearance:.1f} m: comfort QP skipped")
            if not limit > 0.0:
                raise SolverError("comfort QP paused after failing at its full time limit")
            self._warm(man, lane, ctx, x0)
            lim = qp_limits(ctx.budget, limit)
            lon = self._charged(ctx, self.lon.qp, self.lon.solve, np.array([x0.s, x0.v, x0.a, x0.j]),
                                s_min_t, s_max_t, -a_brake, s1_rhs=rhs_t, eva_rhs=eva_rhs, t_eva=t_eva,
                                time_limit=lim.time_limit, max_iter=lim.max_iter)
            self._remember(man, lane, ctx, x0, lon)
            backoff.succeeded()
            return lon
        except SolverError as exc:
            if full:                 # 1, 2, 4, 8 x lon_fail_memory solves at the short limit (none when 0)
                backoff.failed()
            # keep speed to pass, or brake within the friction share
            for prof in (self.coasting_profile(x0), self.min_position_profile(x0, -a_brake)):
                if self.profile_ok(*prof, -a_brake, s_min_t, s_max_t, rhs_t) and np.isinf(eva_rhs):
                    notes.append(f"{exc}; using a closed-form profile")
                    return self.profile_solution(x0, *prof)
            raise

    def active_cut_ins(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution) -> np.ndarray:
        """Mask over the occupancy's rows: the cut-in rows a legal changer may occupy along the intended
        part up to x0 followed by ``lon`` and, after the horizon, braking with the reaction time of S1
        (rule 2, verifier.cut_in). Memoised per context on the identity of ``lon``."""
        key = ("cut-in", x0.k0, id(lon))
        hit = ctx.memo.get(key)
        if hit is None or hit[0] is not lon:
            hit = ctx.memo[key] = (lon, self._active_cut_ins(ctx, x0, lon))
        return hit[1]

    def _active_cut_ins(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution) -> np.ndarray:
        cuts, pre = ctx.cut_ins, ctx.prefix
        if cuts is None or pre is None or cuts.rows.size == 0:
            return np.zeros(len(ctx.occ), dtype=bool)
        vp, k0 = self.p.vehicle, x0.k0
        _, psi_b = self.lateral_reach(x0, lon.v, lon.a)          # the heading to the path stays within
        lean = 0.5 * vp.width * np.sin(np.minimum(np.r_[abs(x0.psi), psi_b], 0.5 * math.pi))
        front = np.r_[pre.front[:k0], lon.s + vp.length - vp.rear_overhang + lean]
        v = np.r_[pre.v[:k0], lon.v]
        a_up = max(pre.a_up(k0), float(np.max(lon.a)), 0.0)
        v_end = max(float(lon.v[-1]), 0.0)
        tail = ego_braking_distance(v_end, vp.a_lon_min, self.p.failsafe.delta_brake)
        return cuts.active(front, v, ctx.dt, a_up, tail)

    @staticmethod
    def _charged(ctx: PlanningContext, qp: CheckedQP, solve, *args, **kwargs):
        """solve(*args, **kwargs), with its work charged to a modelled budget (failed solves too)."""
        try:
            return solve(*args, **kwargs)
        finally:
            charge(ctx.budget, qp_cost(*qp.work))

    def lateral_reach(self, x0: FailSafeStart, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Upper bounds on |d(t) - d0 - v0 ψ0 t| and |ψ(t)| for states 1..N given the speed profile:
        curvature ramps at most at κ̇_max up to the eq. 17 limit (a necessary condition for eq. 13-17)."""
        vp, dt = self.p.vehicle, self.p.failsafe.dt
        from .lateral import PSI_MAX, curvature_limit
        t = self._t
        klim = curvature_limit(v[1:], a[1:], vp.a_max, vp.kappa_max)
        kb = np.minimum(np.maximum(klim, abs(x0.kappa)), abs(x0.kappa) + vp.kappa_dot_max * t)
        psi_b = np.minimum(abs(x0.psi) + np.cumsum(v[1:] * kb * dt), PSI_MAX)
        d_b = np.cumsum(v[1:] * psi_b * dt)
        return d_b, psi_b

    def _warm(self, man: Maneuver, lane: LaneCorridor, ctx: PlanningContext, x0: FailSafeStart) -> None:
        """Warm-start the longitudinal QP from the last solution of the same manoeuvre, shifted to this start
        time (consecutive cycles and neighbouring time-to-react candidates differ by a few steps)."""
        prev = self._lon_last.recall((man, lane.lane_id), ctx.t0 + x0.k0 * ctx.dt, ctx.dt)
        if prev is not None:
            self.lon.warm_start(*prev)

    @staticmethod
    def _lat_key(man: Maneuver, lane: LaneCorridor, lon: LonSolution) -> tuple:
        """Lateral problems alike enough to start from each other's optimum: the same manoeuvre and lane,
        and the same kind of speed profile (a QP optimum or a closed-form profile, which differ by metres)."""
        return man, lane.lane_id, not math.isfinite(lon.objective)

    def _lat_start(self, man: Maneuver, lane: LaneCorridor, lon: LonSolution, t_start: float, dt: float):
        """The lateral optimum of the same manoeuvre whose start lies the fewest steps (>= 0) before
        ``t_start``, as LateralQP.solve's start_from: the search tries a few starts per cycle, and each is
        the last cycle's neighbour shifted by a step, while the QP's own last answer may be another's."""
        prev = self._lat_last.recall(self._lat_key(man, lane, lon), t_start, dt)
        return None if prev is None else (*prev[0], prev[1])

    def _remember(self, man, lane, ctx, x0, lon: LonSolution) -> None:
        self._lon_last.remember((man, lane.lane_id), ctx.t0 + x0.k0 * ctx.dt, lon)

    def _lateral_precheck(self, x0: FailSafeStart, lon: LonSolution, dmin, dmax) -> str:
        d_b, psi_b = self.lateral_reach(x0, lon.v, lon.a)
        off = self.lat.offsets
        d0c = x0.d + off * x0.psi
        reach = d_b[:, None] + off[None, :] * (psi_b[:, None] + abs(x0.psi)) + 0.05
        need_up = dmin - d0c[None, :]
        need_dn = d0c[None, :] - dmax
        bad = np.nonzero(np.any((need_up > reach) | (need_dn > reach), axis=1))[0]
        if bad.size:
            return f"lateral motion cannot clear the obstacles by t = {(bad[0] + 1) * self.p.failsafe.dt:.1f} s"
        return ""

    def terminal_postcheck(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, lo: float,
                           hi: float, a_brake: float, reach: float | None = None) -> str:
        """Soundness beyond the horizon, independent of which boxes the QP was given: every box of the last
        interval that touches the lane band and is not behind the ego must satisfy S1 (eq. 4, exact); cut-in
        rows only where a legal changer may be (rule 2, judged through the braking after the horizon).
        ``reach``: the footprint's reach across the path beside the circle centres [lo, hi] (None: the
        circle radius)."""
        vp, fp = self.p.vehicle, self.p.failsafe
        occ, N, k0 = ctx.occ, self.N, x0.k0
        r = vp.circle_radius
        sl = occ.interval(k0 + N - 1, k0 + N)
        d_lo_r, d_hi_r = self._grown(ctx, reach)
        band = (d_lo_r[sl] < hi) & (d_hi_r[sl] > lo) & (~occ.cut_in[sl] | self.active_cut_ins(ctx, x0, lon)[sl])
        fol = self._followers(ctx, x0, lo, hi)[occ.obs[sl]] & occ.follow[sl]
        rear = lon.s[-1] - r
        front = lon.s[-1] + vp.center_offset + vp.front_reach
        keep = band & ~fol & (occ.s_hi[sl] >= rear)
        if not keep.any():
            need = ctx.s_end
        else:
            need = min(float(occ.s_stop[sl][keep].min()), ctx.s_end)
        D = ego_braking_distance(lon.v[-1], a_brake, fp.delta_brake)
        if front + D > need + fp.residual_tolerance:
            return f"ends outside the invariably safe set (needs {front + D - need:.2f} m more, eq. 4)"
        return ""

    def _cut_in_ahead(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, lo: float,
                      hi: float) -> bool:
        """Does a cut-in row a legal changer may occupy along ``lon`` lie in the band [lo, hi]?"""
        occ = ctx.occ
        sl = occ.interval(x0.k0, x0.k0 + self.N)
        d_lo_r, d_hi_r = self._grown(ctx)
        act = self.active_cut_ins(ctx, x0, lon)[sl]
        return bool(np.any(act & (d_lo_r[sl] < hi) & (d_hi_r[sl] > lo)))

    def _lateral(self, ctx, x0, lon: LonSolution, man, lane: LaneCorridor, fol_ego, band):
        vp = self.p.vehicle
        reach, psi_cap = self._body(man, x0)
        dmin, dmax = self.lateral_bounds(ctx, x0, lon.s, lane.center, fol_ego, band,
                                         self.active_cut_ins(ctx, x0, lon), reach)
        why = self._lateral_precheck(x0, lon, dmin, dmax)
        if why:
            raise SolverError(why)
        kref = ctx.ref.curvature_at(lon.s)
        moving = lon.v[-1] > 0.1
        terminal = (lane.d_lo + 0.5 * vp.width, lane.d_hi - 0.5 * vp.width) if moving else None
        if terminal is not None and terminal[0] > terminal[1]:
            terminal = (lane.center, lane.center)
        t_start = ctx.t0 + x0.k0 * ctx.dt
        lim = qp_limits(ctx.budget, self.p.failsafe.osqp_time_limit)
        start = self._lat_start(man, lane, lon, t_start, ctx.dt)
        lat = self._charged(ctx, self.lat.qp, self.lat.solve, np.array([x0.d, x0.psi, x0.kappa, x0.kappa_dot]),
                            lon.v, lon.a, kref, lane.center, dmin, dmax, terminal, time_limit=lim.time_limit,
                            max_iter=lim.max_iter, start_from=start, psi_max=psi_cap)
        if lat.optimum is not None:
            self._lat_last.remember(self._lat_key(man, lane, lon), t_start, lat.optimum)
        x, y = ctx.ref.to_cartesian(lon.s, lat.d)
        yaw = ctx.ref.heading_at(lon.s) + lat.psi
        traj = Trajectory(t_start, ctx.dt, x, y, yaw, lon.v, lon.a, lat.kappa)
        return traj, lat.d, lat.objective
