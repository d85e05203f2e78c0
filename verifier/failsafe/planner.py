"""Fail-safe trajectory generation (Sec. V-C, Fig. 7): for a start state, the manoeuvres in order
(braking in the ego lane, evasion into a neighbour), each by its closed-form profile or the longitudinal QP
then the lateral QP along it, and the fallback when lateral motion is infeasible."""

from __future__ import annotations

import math

import numpy as np

from ..backoff import Backoff
from ..budget import COST_PLAN_ATTEMPT, BudgetExhausted, charge, qp_cost, qp_limits
from ..errors import SolverError
from ..lateral import LateralQP
from ..longitudinal import LongitudinalQP, LonSolution
from ..memory import StartMemory
from ..model import FailSafeTrajectory, Maneuver, Terminal, Trajectory
from ..params import Params
from ..qp import CheckedQP
from ..safe_distance import evasive_time
from ..safe_set import LeaderBound, evasive_rhs
from .constraints import Constraints
from .context import MIN_BRAKING, FailSafeStart, LaneCorridor, PlanningContext, Rejected
from .profiles import Profiles
from .warm import WarmStarts


class FailSafePlanner(Constraints, Profiles, WarmStarts):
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
        self._bodies: dict = {}         # heading bound -> Body (_body)
        self._t = params.failsafe.dt * np.arange(1, self.N + 1)      # times of states 1..N
        self._t.setflags(write=False)
        self._unit = np.linspace(0.0, 1.0, 40)                        # road curvature samples ahead

    def plan(self, ctx: PlanningContext, x0: FailSafeStart, evasive_only: bool = False
             ) -> tuple[FailSafeTrajectory | None, str]:
        """A fail-safe trajectory from x0, or None and the reason (Fig. 7 steps 1-9): the manoeuvres in
        turn, the first that passes every check wins."""
        charge(ctx.budget, COST_PLAN_ATTEMPT)
        band = self._ego_band(ctx, x0)
        bounds = self.longitudinal_bounds(ctx, x0, *band, False, None, self._body(Maneuver.BRAKE, x0))
        reasons: list[str] = []
        for man, lane in self._order(ctx, x0, bounds[1], evasive_only):
            if ctx.budget.remaining() <= 0:
                raise BudgetExhausted(f"compute budget exhausted before {man.value}")
            notes: list[str] = []
            try:
                return self._attempt(ctx, x0, man, lane, band, bounds, notes), ""
            except (Rejected, SolverError) as exc:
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
        """One manoeuvre: its longitudinal profile, the lateral QP, the terminal check; raises Rejected
        or SolverError with the reason. ``notes``: fallbacks taken on the way (said if it fails)."""
        if man == Maneuver.BRAKE:
            lon, a_after = self._brake_profile(ctx, x0, band, bounds, notes)
        else:
            lon, a_after = self._evasive_profile(ctx, x0, man, lane, bounds[1], notes)
        traj, d, lat_objective = self._lateral(ctx, x0, lon, man, lane, self._followers(ctx, x0, *band), band)
        dN = d[-1] + self.lat.offsets * float(traj.yaw[-1] - ctx.ref.heading_at(lon.s[-1]))
        why = self.terminal_postcheck(ctx, x0, lon, dN, a_after, self._body(man, x0))
        if why:
            raise Rejected(why)
        terminal = Terminal.STANDSTILL if lon.v[-1] < 0.05 else Terminal.SAFE_DISTANCE
        return FailSafeTrajectory(traj, man, lane.lane_id, lon.s, d, terminal, lon.objective, lat_objective)

    def _brake_profile(self, ctx: PlanningContext, x0: FailSafeStart, band: tuple[float, float],
                       bounds: tuple, notes: list[str]) -> tuple[LonSolution, float]:
        """Braking in the ego's lane: the comfort QP, or full braking where that is the safe answer."""
        s_max_b, rhs_b = bounds[1], bounds[3]
        a_min = self.braking_limit(ctx, x0)
        if a_min > -MIN_BRAKING:
            raise Rejected("the road's curvature ahead leaves no friction for braking")
        why = self._lon_precheck(x0, a_min, s_max_b, rhs_b)
        if why:
            raise Rejected(why)
        if self._cut_in_ahead(ctx, x0, self.emergency_braking(x0, a_min), *band):
            # full braking is the least progress from here: no braking keeps clear (rule 2)
            raise Rejected("cannot keep the safe distance a legal cut-in leaves")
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
            if clearance < self.p.solver.brake_qp_min_clearance:
                raise SolverError(f"clearance {clearance:.1f} m: comfort QP skipped")
            self._warm(Maneuver.BRAKE, ego, ctx, x0)
            lim = qp_limits(ctx.budget, self.p.solver.osqp_time_limit_brake)
            lon = self._charged(ctx, self.lon.qp, self.lon.solve, np.array([x0.s, x0.v, x0.a, x0.j]),
                                s_min_b, s_max_b, a_min, s1_rhs=rhs_b, time_limit=lim.time_limit,
                                max_iter=lim.max_iter, fallback_iter=lim.fallback_iter)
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
                                                                   x0.v, self._body(man, x0))
        why = self._lon_precheck(x0, -a_brake, s_max_t, rhs_t)
        if why:
            raise Rejected(why)
        eva_rhs, t_eva = self._evasive_terminal(ctx, x0, man, lane, lead_t)
        lon = self._evasive_qp(ctx, x0, man, lane, a_brake, (s_min_t, s_max_t, rhs_t), (eva_rhs, t_eva), notes)
        return lon, -a_brake

    def _evasive_braking(self, ctx: PlanningContext, x0: FailSafeStart, s_max_b: np.ndarray,
                         lane: LaneCorridor) -> float:
        """The braking the friction circle (eq. 17) leaves beside the lane change and the road's curve."""
        vp = self.p.vehicle
        a_eva = self.evasive_acceleration(x0, s_max_b, lane)
        if not a_eva < vp.a_max:
            raise Rejected(f"evasive acceleration {a_eva:.1f} exceeds a_max")
        a_lat = a_eva + self._road_lateral(ctx, x0)
        if not a_lat < vp.a_max:
            raise Rejected("evasive plus road lateral acceleration exceeds a_max")
        a_brake = min(abs(vp.a_lon_min), math.sqrt(vp.a_max ** 2 - a_lat ** 2))
        if a_brake < MIN_BRAKING:
            raise Rejected("evasive plus road lateral acceleration leaves no braking")
        return a_brake

    def _evasive_terminal(self, ctx: PlanningContext, x0: FailSafeStart, man: Maneuver, lane: LaneCorridor,
                          lead_t: LeaderBound) -> tuple[float, float]:
        """The evasive-distance terminal bound (eq. 24) on the rear axle, and t_eva; inf when not used."""
        fp = self.p.failsafe
        if not fp.terminal_evasive:
            return np.inf, 1.0
        t_eva = evasive_time(abs(lane.center - ctx.ego_lane.center), fp.a_lat_evasive, fp.delta_steer)
        return evasive_rhs(lead_t, t_eva) - self._ends(ctx, x0, self._body(man, x0))[0], t_eva

    def _evasive_qp(self, ctx: PlanningContext, x0: FailSafeStart, man: Maneuver, lane: LaneCorridor,
                    a_brake: float, bounds_t: tuple, terminal: tuple[float, float], notes: list[str]
                    ) -> LonSolution:
        """The comfort QP of an evasive manoeuvre (paused by its back-off after failures), else a
        closed-form profile that meets every hard constraint; SolverError when neither exists."""
        s_min_t, s_max_t, rhs_t = bounds_t
        eva_rhs, t_eva = terminal
        # a sliver of a feasible set: ADMM crawls there, and the closed-form profile is the answer
        clearance = self.brake_clearance(x0, -a_brake, s_max_t, rhs_t)
        skip = clearance < self.p.solver.evasive_qp_min_clearance
        backoff = self._lon_backoff.get((man, lane.lane_id))
        if backoff is None:          # after a failure at the full limit: the short one (or no QP) for a while
            backoff = self._lon_backoff[(man, lane.lane_id)] = Backoff(self.p.solver.lon_fail_memory, 3)
        full = not skip and backoff.ready()
        limit = self.p.solver.osqp_time_limit if full else self.p.solver.osqp_time_limit_after_fail
        try:
            if skip:
                raise SolverError(f"clearance {clearance:.1f} m: comfort QP skipped")
            if not limit > 0.0:
                raise SolverError("comfort QP paused after failing at its full time limit")
            self._warm(man, lane, ctx, x0)
            lim = qp_limits(ctx.budget, limit)
            lon = self._charged(ctx, self.lon.qp, self.lon.solve, np.array([x0.s, x0.v, x0.a, x0.j]),
                                s_min_t, s_max_t, -a_brake, s1_rhs=rhs_t, eva_rhs=eva_rhs, t_eva=t_eva,
                                time_limit=lim.time_limit, max_iter=lim.max_iter, fallback_iter=lim.fallback_iter)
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

    @staticmethod
    def _charged(ctx: PlanningContext, qp: CheckedQP, solve, *args, **kwargs):
        """solve(*args, **kwargs), with its work charged to a modelled budget (failed solves too)."""
        try:
            return solve(*args, **kwargs)
        finally:
            charge(ctx.budget, qp_cost(*qp.work))

    def _lateral(self, ctx, x0, lon: LonSolution, man, lane: LaneCorridor, fol_ego, band):
        vp = self.p.vehicle
        body = self._body(man, x0)
        dmin, dmax = self.lateral_bounds(ctx, x0, lon, lane.center, fol_ego, band,
                                         self.active_cut_ins(ctx, x0, lon), body)
        why = self._lateral_precheck(x0, lon, dmin, dmax)
        if why:
            raise SolverError(why)
        kref = ctx.ref.curvature_at(lon.s)
        moving = lon.v[-1] > 0.1
        terminal = (lane.d_lo + 0.5 * vp.width, lane.d_hi - 0.5 * vp.width) if moving else None
        if terminal is not None and terminal[0] > terminal[1]:
            terminal = (lane.center, lane.center)
        t_start = ctx.t0 + x0.k0 * ctx.dt
        lim = qp_limits(ctx.budget, self.p.solver.osqp_time_limit)
        start = self._lat_start(man, lane, lon, t_start, ctx.dt)
        lat = self._charged(ctx, self.lat.qp, self.lat.solve, np.array([x0.d, x0.psi, x0.kappa, x0.kappa_dot]),
                            lon.v, lon.a, kref, lane.center, dmin, dmax, terminal, time_limit=lim.time_limit,
                            max_iter=lim.max_iter, fallback_iter=lim.fallback_iter, start_from=start,
                            psi_max=body.psi_cap)
        if lat.optimum is not None:
            self._lat_last.remember(self._lat_key(man, lane, lon), t_start, lat.optimum)
        x, y = ctx.ref.to_cartesian(lon.s, lat.d)
        yaw = ctx.ref.heading_at(lon.s) + lat.psi
        traj = Trajectory(t_start, ctx.dt, x, y, yaw, lon.v, lon.a, lat.kappa)
        return traj, lat.d, lat.objective
