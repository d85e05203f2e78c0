"""Rule 2 of the assumptions: a vehicle may change into the ego's lane only if it leaves the ego its safe
distance when it enters (eq. 4 with the ego's reaction time and braking and the changer's braking:
D(v, v_c) = v^2 / (2 a_ego) + v delta - v_c^2 / (2 a_c)); after that it may brake fully.

So a changer entering at time e with speed v_c is never closer to the ego's front F than
    F(e) + max(D(v(e), v_c), 0) + xi(v_c, t - e),    xi: the distance it covers braking fully.
Over the speeds it can have then (at most c, its top speed by then), this is least for v_c = min(c, v*),
v* = sqrt(2 a_c B(v(e))), B(v) = v^2 / (2 a_ego) + v delta (at v* a changer at gap 0 still stays ahead of the
ego braking after its reaction time):
    H(v(e), t - e) = max(B - v_c^2 / (2 a_c), 0) + xi(v_c, t - e),   reaching B once it stands.
It can enter then only if it can be that far ahead: its furthest position reaches F(e) + max(D(v(e), c), 0).
A trajectory of the ego keeps clear of every legal cut-in iff F(t) - F(e) <= H(v(e), t - e) for every such
entry time e and every t >= e. This depends on the ego's own motion, so it is evaluated on each trajectory
under test (``violations``), on a grid of entry times and times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .safe_distance import ego_braking_distance

SUBSTEPS = 2        # grid points per time step of the trajectory
MARGIN = 0.01       # [m] the grid's rounding of H, taken off the envelope (see ``violations``)


@dataclass(frozen=True)
class CutInRule:
    """The safe distance a lane change into the ego's lane must leave (eq. 4)."""

    reaction: float     # the ego's reaction time delta [s]
    a_ego: float        # |a| the ego brakes with [m/s^2]
    a_other: float      # |a| the changer may brake with [m/s^2]

    def stopping(self, v: np.ndarray) -> np.ndarray:
        """B(v): the ego's distance to standstill reacting after delta, braking at a_ego."""
        return ego_braking_distance(np.maximum(v, 0.0), self.a_ego, self.reaction)

    def worst_speed(self, v: np.ndarray, cap: np.ndarray | float = np.inf) -> np.ndarray:
        """The changer's speed that lets it be closest: min(its top speed, v*)."""
        return np.minimum(np.sqrt(2 * self.a_other * self.stopping(v)), cap)

    def gap(self, v: np.ndarray, v_c: np.ndarray) -> np.ndarray:
        """max(D(v, v_c), 0): the least distance ahead of the ego's front it enters at."""
        return np.maximum(self.stopping(v) - np.maximum(v_c, 0.0) ** 2 / (2 * self.a_other), 0.0)

    def closest(self, v: np.ndarray, tau: np.ndarray, cap: np.ndarray | float = np.inf) -> np.ndarray:
        """H(v, tau): the least distance ahead of the ego's front at entry that a legal changer with top speed
        ``cap`` is at, tau after entering."""
        vc = self.worst_speed(v, cap)
        t = np.minimum(tau, vc / self.a_other)
        return self.gap(v, vc) + vc * t - 0.5 * self.a_other * t * t

    def safe_delay(self, v: np.ndarray, a_up: float, cap: np.ndarray | float = np.inf) -> np.ndarray:
        """How long after an entry the ego, accelerating at most a_up, cannot reach the closest changer:
        v t + a_up t^2 / 2 <= v_c t - a_c t^2 / 2 for t <= 2 (v_c - v) / (a_up + a_c) (its gap only adds)."""
        vc = self.worst_speed(v, cap)
        return 2.0 * np.maximum(vc - v, 0.0) / (max(a_up, 0.0) + self.a_other)


@dataclass(frozen=True)
class Breaches:
    """Where a trajectory leaves the envelope of legal cut-ins: ``after[e, j]`` is True when some changer
    entering at grid point e or later (up to j) may be behind the ego's front at grid point j (its least
    legal position F(e) + H(v(e), t_j - t_e) is passed); ``late[e]``: entering at e or later, it may be passed
    in the tail after the horizon. ``front``: the front at the grid points, ``end``: where it ends after the
    tail (-inf: the tail is not judged)."""

    after: np.ndarray       # (P + 1, P + 1) bool
    late: np.ndarray        # (P + 1,) bool
    front: np.ndarray       # (P + 1,)
    end: float


def violations(rule: CutInRule, front: np.ndarray, v: np.ndarray, dt: float, tail: float | None,
               a_up: float, cap: np.ndarray | None = None) -> Breaches:
    """For a trajectory with the ego's front position ``front`` and speed ``v`` at times k dt (k = 0..K)
    and ``tail`` metres more of front travel after the last one (its braking to standstill; None: not
    judged): where a legal changer may be hit (``Breaches``). ``cap``: the changer's top speed at each grid
    point (None: any).

    The grid has SUBSTEPS points per step, the front interpolated linearly between the trajectory's
    points. Between grid points the front and H change smoothly (accelerations of at most ~10 m/s^2: less
    than 0.01 m off their chords over a grid cell), so the envelope is taken MARGIN closer (never closer
    than the front at the entry: a front that has not moved meets no changer, H >= 0). Where H has reached
    B, the changer stands at F(e) + B in closed form: a front that stops there touches it, which is no
    collision."""
    K = len(front) - 1
    P = K * SUBSTEPS
    idx = np.arange(P + 1)
    F = np.interp(idx / SUBSTEPS, np.arange(K + 1), front)
    V = np.maximum(np.interp(idx / SUBSTEPS, np.arange(K + 1), v), 0.0)
    c = np.full(P + 1, np.inf) if cap is None else cap
    h = dt / SUBSTEPS
    vc = rule.worst_speed(V, c)
    g = rule.gap(V, vc)
    B = rule.stopping(V)
    m_sat = np.ceil(vc / rule.a_other / h).astype(np.int64)           # from here on H(tau) = B
    m_safe = rule.safe_delay(V, a_up, c) / h                         # until here no changer can be reached
    M = int(min(m_sat.max(initial=0), P)) + 1
    m = np.arange(M)[None, :]
    t = np.minimum(m * h, (vc / rule.a_other)[:, None])
    H = g[:, None] + vc[:, None] * t - 0.5 * rule.a_other * t * t
    j = idx[:, None] + m
    inside = j <= P
    bad = ((F[np.minimum(j, P)] - F[:, None] > np.maximum(H - MARGIN, 0.0)) & (m > m_safe[:, None])
           & (m < m_sat[:, None]) & inside)
    after = np.zeros((P + 1, P + 1), dtype=bool)
    e_idx, m_idx = np.nonzero(bad)
    after[e_idx, e_idx + m_idx] = True
    # once H has reached B, the front is past F(e) + B from there on (the front never goes back)
    stop = F + B                                                    # the least stop of every changer
    beyond = np.maximum(idx + m_sat, np.searchsorted(F, stop, side="right"))
    after |= idx[None, :] >= beyond[:, None]
    after = np.logical_or.accumulate(after[::-1], axis=0)[::-1]      # entering at e or any later point
    end = -np.inf if tail is None else float(front[-1] + tail)
    late = np.logical_or.accumulate((stop < end)[::-1])[::-1]
    return Breaches(after=after, late=late, front=F, end=end)


class CutIns:
    """The cut-in rows of an occupancy (``OccupancySet.cut_in``) judged against one trajectory at a time."""

    def __init__(self, occ, rule: CutInRule) -> None:
        self.rule = rule
        self.size = len(occ)
        self.rows = np.flatnonzero(occ.cut_in)
        self.step = occ.step[self.rows]
        self.obs = occ.obs[self.rows]
        self.s_lo = occ.s_lo[self.rows]
        self.s_hi = occ.s_hi[self.rows]
        self.v_hi = occ.v_hi[self.rows]

    def active(self, front: np.ndarray, v: np.ndarray, dt: float, a_up: float,
               tail: float | None = None) -> np.ndarray:
        """Mask over the occupancy's rows: the cut-in rows in which a legal changer may be where this
        trajectory (front and speed at the occupancy's steps 0..K, ``tail`` as in ``violations``) is: in
        its interval the ego's front passes both the changer's least legal position (rule 2, from the first
        step it can enter at) and the row's least s (where it can physically be). The other cut-in rows are
        positions a changer cannot legally be in while the ego is there."""
        out = np.zeros(self.size, dtype=bool)
        K = len(front) - 1
        within = self.step < K
        if K < 1 or not within.any():
            return out
        rows, step, obs = self.rows[within], self.step[within], self.obs[within]
        s_lo, v_hi = self.s_lo[within], self.v_hi[within]
        # it can enter at a step if its furthest position is the safe gap (at its top speed) ahead of the front
        can = self.s_hi[within] >= front[step] + self.rule.gap(v[step], v_hi)
        changers = np.unique(obs[can])
        if changers.size == 0:
            return out
        mine = np.isin(obs, changers)                   # every row of a changer that can enter somewhere
        rows, step, s_lo, v_hi, can = rows[mine], step[mine], s_lo[mine], v_hi[mine], can[mine]
        who = np.searchsorted(changers, obs[mine])      # per row: its changer's index
        entry = np.full(changers.size, np.iinfo(np.int64).max)
        np.minimum.at(entry, who[can], step[can])       # the first step each can enter at
        caps = self._caps(who, step, v_hi, changers.size, K)
        grid = np.arange(K * SUBSTEPS + 1) / SUBSTEPS
        free = np.all(caps >= self.rule.worst_speed(np.interp(grid, np.arange(K + 1), v))[None, :], axis=1)
        if free.any():                                  # one envelope for all whose top speed does not bind
            br = violations(self.rule, front, v, dt, tail, a_up)
            sel = free[who]
            out[rows[sel]] = _met(br, entry[who[sel]] * SUBSTEPS, step[sel], s_lo[sel], K)
        for i in np.flatnonzero(~free).tolist():
            br = violations(self.rule, front, v, dt, tail, a_up, caps[i])
            sel = who == i
            out[rows[sel]] = _met(br, entry[i] * SUBSTEPS, step[sel], s_lo[sel], K)
        return out

    @staticmethod
    def _caps(who: np.ndarray, step: np.ndarray, v_hi: np.ndarray, count: int, K: int) -> np.ndarray:
        """(changers, grid points): each changer's top speed at every grid point: the bound at the end of the
        point's interval, or where it has no row then, the highest it reaches at all (its bound only grows)."""
        top = np.full(count, -np.inf)
        np.maximum.at(top, who, v_hi)
        per_step = np.repeat(top[:, None], K + 1, axis=1)
        np.minimum.at(per_step, (who, np.minimum(step, K)), v_hi)    # one row per step and chain: the same bound
        return np.repeat(per_step, SUBSTEPS, axis=1)[:, : K * SUBSTEPS + 1]


def _met(br: Breaches, entry: np.ndarray | int, step: np.ndarray, s_lo: np.ndarray, K: int) -> np.ndarray:
    """Per row (interval ``step``, least s ``s_lo``) of a changer that can enter from grid point ``entry``
    (per row, or one for all): does the front, somewhere in the row's interval, pass both its least legal
    position and s_lo? The last interval also holds the tail after the horizon."""
    entry = np.broadcast_to(entry, step.shape)
    valid = entry < br.late.size
    e = np.minimum(entry, br.late.size - 1)
    cells = step[:, None] * SUBSTEPS + np.arange(SUBSTEPS + 1)[None, :]      # the row's grid points
    passed = br.after[e[:, None], cells]                                     # the legal envelope passed
    hit = (passed & (br.front[cells] >= s_lo[:, None])).any(axis=1)
    tail = (step == K - 1) & br.late[e] & (br.end >= s_lo)
    return (hit | tail) & valid
