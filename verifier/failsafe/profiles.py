"""Closed-form longitudinal profiles and checks of the fail-safe (Sec. V-C, Prop. 4): full braking, the
least-position and coasting profiles, the braking test of the search, the evasive acceleration, and the
lateral pre-check along a profile."""

from __future__ import annotations

import math

import numpy as np

from ..budget import COST_BRAKE_TEST, charge
from ..longitudinal import LonSolution
from ..model import Maneuver
from ..safe_distance import ego_braking_distance
from .context import MIN_BRAKING, FailSafeStart, LaneCorridor, PlanningContext


class Profiles:
    """The closed-form part of ``FailSafePlanner`` (its parameters ``p``, horizon ``N``, times ``_t``)."""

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
        body = self._body(Maneuver.BRAKE, x0)
        s_min_b, s_max_b, _, rhs_b = self.longitudinal_bounds(ctx, x0, lo_b, hi_b, False, None, body)
        a_min = self.braking_limit(ctx, x0)
        if a_min > -MIN_BRAKING or self._lon_precheck(x0, a_min, s_max_b, rhs_b):
            return False
        lon = self.emergency_braking(x0, a_min)
        fol_ego = self._followers(ctx, x0, lo_b, hi_b)
        dmin, dmax = self.lateral_bounds(ctx, x0, lon, ego.center, fol_ego, (lo_b, hi_b),
                                         self.active_cut_ins(ctx, x0, lon), body)
        held = x0.d + self.lat.offsets * x0.psi
        if (dmin > held[None, :] + 1e-9).any() or (dmax < held[None, :] - 1e-9).any():
            return False
        return not self.terminal_postcheck(ctx, x0, lon, held, a_min, body)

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
