"""The fail-safe's constraints from the occupancy (Sec. V-C): legal followers, the longitudinal bounds of
each manoeuvre, the lateral bounds along a longitudinal solution, the cut-ins active on it, and the
terminal post-check (eq. 4)."""

from __future__ import annotations

import math

import numpy as np

from ..lateral import PSI_MAX, curvature_limit
from ..longitudinal import LonSolution
from ..model import Maneuver
from ..safe_distance import ego_braking_distance
from ..safe_set import LeaderBound
from .body import Body, along_the_arc, body_at
from .context import FOLLOWER_SLACK, FailSafeStart, PlanningContext, memo

STANDING = 1e-3     # [m/s] the ego stands at the horizon's end (eq. 4's distance is then 0)
ALONG_SLACK = 0.01   # [m] the footprint's ends kept clear of a box beyond the QP's residual tolerance


class Constraints:
    """The constraint extraction of ``FailSafePlanner`` (its parameters ``p``, horizon ``N``, times ``_t``)."""

    def _followers(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float) -> np.ndarray:
        """Obstacles that are legal followers in the band [lo, hi] of the ego's lateral positions in a lane:
        lane-following in that lane (their box centred in the band, never a cut-in row) along the reference
        direction, with their least position behind the ego's centre when first in the band (Sec. V-C, eq. 20):
        a vehicle in another lane is never one, nor one beside the ego at the start (its rows are no
        ``follow`` rows: the predictor marks only those wholly behind the ego or coming from off the frame).
        A boolean mask over the obstacle indices of the occupancy set (read-only, memoised per context)."""
        return memo(ctx, ("followers", x0, lo, hi), lambda: self._followers_of(ctx, x0, lo, hi))

    def _grown(self, ctx: PlanningContext, r: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """d_lo - r and d_hi + r of every box (r: the circle radius unless given), once per verification."""
        r = self.p.vehicle.circle_radius if r is None else r
        return memo(ctx, ("grown", r), lambda: (ctx.occ.d_lo - r, ctx.occ.d_hi + r))

    def _drift(self, ctx: PlanningContext, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(len(s), 3): what the three circles' lower and upper lateral bounds move by so that the flat model
        d + off psi holds on a curved path: the frame's drift (``CurvilinearFrame.drift``) over each circle's
        section, its least taken off the lower bound's room and its largest off the upper one's."""
        h = self.p.vehicle.section_half_length
        off = self.lat.offsets
        x = np.stack([off - h, off, off + h, np.clip(0.0, off - h, off + h)])         # (4, 3): the section's
        b = ctx.ref.drift(s[:, None, None], x[None, :, :])                              # extremes on an arc
        return -b.min(axis=1), -b.max(axis=1)

    def _body(self, man: Maneuver, x0: FailSafeStart) -> Body:
        """The footprint at the heading bound of the manoeuvre's lateral QP: braking keeps a small heading, so
        its footprint is nearly as narrow and short as the vehicle (it fits beside traffic in the lanes next
        to it and behind a leader); the evasive manoeuvres turn up to the QP's limit."""
        cap = PSI_MAX
        if man == Maneuver.BRAKE:
            cap = min(max(self.p.failsafe.brake_heading_limit, abs(x0.psi) + 0.02), PSI_MAX)
        hit = self._bodies.get(cap)
        if hit is None:
            if len(self._bodies) >= 256:
                self._bodies.clear()
            hit = self._bodies[cap] = body_at(self.p.vehicle, self.lat.offsets, cap)
        return hit

    def _spans(self, ctx: PlanningContext, x0: FailSafeStart, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """The body's parts' (behind, ahead) in arc length along the path near x0: stretched by the path's
        sharpest curvature within the horizon's reach times the furthest a body point can be from it, never
        beyond the circles."""
        def compute() -> tuple[np.ndarray, np.ndarray]:
            kappa = self._curvature_ahead(ctx, x0)
            r = self.p.vehicle.circle_radius
            far = max(abs(ctx.road_lo), abs(ctx.road_hi)) + r
            off = self.lat.offsets          # never beyond the circles (their model is flat)
            return (np.maximum(along_the_arc(body.behind, kappa * far, upper=False), off - r),
                    np.minimum(along_the_arc(body.ahead, kappa * far, upper=True), off + r))

        return memo(ctx, ("spans", x0.s, x0.v, body.psi_cap), compute)

    def _kept_clear(self, ctx: PlanningContext, x0: FailSafeStart, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """``_spans`` grown by what a QP answer may exceed its bounds by (``residual_tolerance``) and
        ALONG_SLACK: a profile within its tolerance keeps the footprint's ends clear of the boxes it stays
        behind or ahead of."""
        behind, ahead = self._spans(ctx, x0, body)
        grow = self.p.failsafe.residual_tolerance + ALONG_SLACK
        return behind - grow, ahead + grow

    def _ends(self, ctx: PlanningContext, x0: FailSafeStart, body: Body) -> tuple[float, float]:
        """Rear axle -> the footprint's front and back along the path, kept clear (``_kept_clear``)."""
        behind, ahead = self._kept_clear(ctx, x0, body)
        return float(ahead[-1]), -float(behind[0])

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
                            with_followers: bool, pass_speed: float | None, body: Body):
        """s_max (eq. 19) and s_min (eq. 20) for states 1..N, the terminal leader, on the rear axle.

        ``pass_speed``: boxes that the ego, at this constant speed, would already have passed completely
        are left to the lateral QP (which checks every box along the planned s(t), so an unpassable one
        still makes the manoeuvre infeasible); None: stay behind every box ahead (eq. 19). ``body``: the
        footprint the manoeuvre keeps (``_body``). Memoised per context (read-only arrays).
        """
        return memo(ctx, ("lon", x0, lo, hi, with_followers, pass_speed, body.psi_cap),
                     lambda: self._longitudinal_bounds(ctx, x0, lo, hi, with_followers, pass_speed, body))

    def _longitudinal_bounds(self, ctx: PlanningContext, x0: FailSafeStart, lo: float, hi: float,
                             with_followers: bool, pass_speed: float | None, body: Body):
        vp = self.p.vehicle
        occ, N, k0 = ctx.occ, self.N, x0.k0
        front, back = self._ends(ctx, x0, body)
        sl = occ.interval(k0, k0 + N)
        d_lo_r, d_hi_r = self._grown(ctx)
        d_lo_r, d_hi_r = d_lo_r[sl], d_hi_r[sl]
        # a box that leaves room for the circles beside it inside [lo, hi] is left to the lateral QP
        # (it checks every box along s(t)); only boxes spanning the whole band force "stay behind"
        blocking = (d_lo_r < lo) & (d_hi_r > hi) & ~occ.cut_in[sl]    # cut-ins: rule 2, judged on the profile
        fol = self._followers(ctx, x0, lo, hi)
        is_fol = fol[occ.obs[sl]] & occ.follow[sl]
        behind_start = occ.s_hi[sl] < x0.s - back       # the ego never goes back: it cannot run into these
        lead_rows = np.flatnonzero(blocking & ~is_fol & ~behind_start) + sl.start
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
            np.maximum.at(s_min, mf + 1, occ.s_hi[fol_rows] + back)
            np.maximum.at(s_min, np.maximum(mf, 1), occ.s_hi[fol_rows] + back)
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

    def lateral_bounds(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, d_target: float,
                       ignore: np.ndarray, ignore_band: tuple[float, float], active: np.ndarray, body: Body):
        """d_i,min / d_i,max for the three circles along the planned profile (steps 1..N), and road bounds;
        ``ignore``: mask of the obstacles (legal followers) whose rows in ``ignore_band`` are left out;
        ``active``: the cut-in rows that count along this profile (``active_cut_ins``); ``body``: the
        footprint's parts around the circle centres (``_body``). Memoised per context on the identity of
        ``lon``, ``ignore`` and ``active`` (kept in the memo, so never reused)."""
        key = ("lat", x0, id(lon), d_target, id(ignore), ignore_band, id(active), body.psi_cap)
        hit = ctx.memo.get(key)
        if hit is None or hit[0] is not lon or hit[1] is not ignore or hit[2] is not active:
            hit = ctx.memo[key] = (lon, ignore, active,
                                   self._lateral_bounds(ctx, x0, lon, d_target, ignore, ignore_band, active, body))
        return hit[3]

    def _lateral_bounds(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, d_target: float,
                        ignore: np.ndarray, ignore_band: tuple[float, float], active: np.ndarray, body: Body):
        s = lon.s
        vp = self.p.vehicle
        occ, N, k0 = ctx.occ, self.N, x0.k0
        reach = body.across
        sl = occ.interval(k0, k0 + N)
        rows = np.arange(sl.start, sl.stop)
        d_lo_r, d_hi_r = self._grown(ctx)
        skip = (ignore[occ.obs[sl]] & occ.follow[sl] & (d_lo_r[sl] < ignore_band[1])
                & (d_hi_r[sl] > ignore_band[0]))
        skip |= occ.cut_in[sl] & ~active[sl]
        rows = rows[~skip]
        m = occ.step[rows] - k0
        behind, ahead = self._spans(ctx, x0, body)
        lo_i = np.minimum(s[:-1], s[1:])[:, None] + behind[None, :]     # each part swept over each interval
        hi_i = np.maximum(s[:-1], s[1:])[:, None] + ahead[None, :]      # (N, 3)
        ov = (occ.s_lo[rows, None] < np.take(hi_i, m, axis=0)) & (occ.s_hi[rows, None] > np.take(lo_i, m, axis=0))
        half_w = 0.5 * vp.width
        lift, drop = self._drift(ctx, s)
        dmin = ctx.road_lo + half_w + lift
        dmax = ctx.road_hi - half_w + drop
        # the start may already sit outside (e.g. parked askew): never demand more than it has
        d0c = x0.d + self.lat.offsets * x0.psi
        dmin = np.minimum(dmin, d0c[None, :])
        dmax = np.maximum(dmax, d0c[None, :])
        centre = 0.5 * (occ.d_lo[rows] + occ.d_hi[rows])
        below = centre < d_target                      # obstacle right of the target: pass on its left
        r_all, c_all = np.nonzero(ov)
        b = below[r_all]
        rr, cc = r_all[b], c_all[b]
        dmin_f, dmax_f = dmin.ravel(), dmax.ravel()         # views: 1-D ufunc.at is ~8x faster than 2-D
        lift_f, drop_f = lift.ravel(), drop.ravel()
        for st in (m[rr], m[rr] + 1):
            np.maximum.at(dmin_f, st * 3 + cc, occ.d_hi[rows[rr]] + reach + lift_f[st * 3 + cc])
        rr, cc = r_all[~b], c_all[~b]
        for st in (m[rr], m[rr] + 1):
            np.minimum.at(dmax_f, st * 3 + cc, occ.d_lo[rows[rr]] - reach + drop_f[st * 3 + cc])
        dmin, dmax = dmin[1:], dmax[1:]
        dmin.setflags(write=False)
        dmax.setflags(write=False)
        return dmin, dmax

    def _curvature_ahead(self, ctx: PlanningContext, x0: FailSafeStart) -> float:
        """The road's sharpest |curvature| within the horizon's reach of x0 (and 10 m)."""
        def compute() -> float:
            reach = x0.v * self.p.failsafe.horizon + 10.0
            return float(np.max(np.abs(ctx.ref.curvature_at(x0.s + reach * self._unit))))

        return memo(ctx, ("curvature ahead", x0.s, x0.v), compute)

    def _road_lateral(self, ctx: PlanningContext, x0: FailSafeStart) -> float:
        """Lateral acceleration that following the road's curvature needs at the current speed."""
        return x0.v ** 2 * self._curvature_ahead(ctx, x0)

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

    def lateral_reach(self, x0: FailSafeStart, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Upper bounds on |d(t) - d0 - v0 ψ0 t| and |ψ(t)| for states 1..N given the speed profile:
        curvature ramps at most at κ̇_max up to the eq. 17 limit (a necessary condition for eq. 13-17)."""
        vp, dt = self.p.vehicle, self.p.failsafe.dt
        t = self._t
        klim = curvature_limit(v[1:], a[1:], vp.a_max, vp.kappa_max)
        kb = np.minimum(np.maximum(klim, abs(x0.kappa)), abs(x0.kappa) + vp.kappa_dot_max * t)
        psi_b = np.minimum(abs(x0.psi) + np.cumsum(v[1:] * kb * dt), PSI_MAX)
        d_b = np.cumsum(v[1:] * psi_b * dt)
        return d_b, psi_b

    def terminal_postcheck(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, dN: np.ndarray,
                           a_brake: float, body: Body | None = None) -> str:
        """Soundness beyond the horizon, independent of which boxes the QP was given: every box of the last
        interval that touches the lane band and is not behind the ego must satisfy S1 (eq. 4, exact); cut-in
        rows only where a legal changer may be (rule 2, judged through the braking after the horizon).
        ``dN``: the circle centres' lateral positions at the end; ``body``: the footprint around them
        (``_body``; None: the circles). An ego standing at the end is not held behind a box it stands beside
        clear of (``_beside_at_rest``)."""
        vp, fp = self.p.vehicle, self.p.failsafe
        occ, N, k0 = ctx.occ, self.N, x0.k0
        r = vp.circle_radius
        reach = r if body is None else body.across
        ahead = self.lat.offsets + r if body is None else self._kept_clear(ctx, x0, body)[1]
        front = lon.s[-1] + float(ahead[-1])
        lift, drop = self._drift(ctx, lon.s[-1:])
        low, high = dN - lift[0], dN - drop[0]                     # the body on the curved path
        sl = occ.interval(k0 + N - 1, k0 + N)
        d_lo_r, d_hi_r = self._grown(ctx, reach)
        band = ((d_lo_r[sl] < float(high.max())) & (d_hi_r[sl] > float(low.min()))
                & (~occ.cut_in[sl] | self.active_cut_ins(ctx, x0, lon)[sl]))
        fol = self._followers(ctx, x0, float(low.min()), float(high.max()))[occ.obs[sl]] & occ.follow[sl]
        keep = band & ~fol & (occ.s_hi[sl] >= lon.s[-1] - r)
        D = ego_braking_distance(lon.v[-1], a_brake, fp.delta_brake)
        if keep.any() and lon.v[-1] <= STANDING:
            keep &= ~self._beside_at_rest(occ, sl, lon.s[-1] + ahead, (low, high), reach)
        need = min(float(occ.s_stop[sl][keep].min()), ctx.s_end) if keep.any() else ctx.s_end
        if front + D > need + fp.residual_tolerance:
            return f"ends outside the invariably safe set (needs {front + D - need:.2f} m more, eq. 4)"
        return ""

    def _beside_at_rest(self, occ, sl: slice, ahead: np.ndarray, dN: tuple[np.ndarray, np.ndarray],
                        reach: float) -> np.ndarray:
        """Per row of the last interval: the standing ego is clear of where its road user can ever be, at or
        beyond its least stop position (no reversing) across the row's band: every part of the footprint
        that reaches that far (``ahead``: each part's furthest point along the path) lies beside the band
        (within the lateral QP's residual tolerance, as its bounds). ``dN``: the circle centres' lowest and
        highest lateral positions on the curved path."""
        tol = self.p.failsafe.residual_tolerance
        reaches = ahead[None, :] >= occ.s_stop[sl][:, None]
        low, high = dN
        apart = ((high[None, :] + reach <= occ.d_lo[sl][:, None] + tol)
                 | (low[None, :] - reach >= occ.d_hi[sl][:, None] - tol))
        return np.all(~reaches | apart, axis=1)

    def _cut_in_ahead(self, ctx: PlanningContext, x0: FailSafeStart, lon: LonSolution, lo: float,
                      hi: float) -> bool:
        """Does a cut-in row a legal changer may occupy along ``lon`` lie in the band [lo, hi]?"""
        occ = ctx.occ
        sl = occ.interval(x0.k0, x0.k0 + self.N)
        d_lo_r, d_hi_r = self._grown(ctx)
        act = self.active_cut_ins(ctx, x0, lon)[sl]
        return bool(np.any(act & (d_lo_r[sl] < hi) & (d_hi_r[sl] > lo)))
