"""Rule 2 of the assumptions: a vehicle may change into the ego's lane only if it leaves the ego its safe
distance when it enters (eq. 4 with the ego's reaction time and braking and the changer's braking:
D(v, v_c) = v^2 / (2 a_ego) + v delta - v_c^2 / (2 a_c)); after that it may brake fully.

So a changer entering at time e is never closer to the ego's front F than
    F(e) + D(v(e), v_c) + xi(v_c, t - e),    xi: the distance it covers braking fully,
which over all its possible speeds v_c is least for v* = sqrt(2 a_c B(v(e))), B(v) = v^2 / (2 a_ego) + v delta
(a changer at gap 0 that still stays ahead of the ego braking after its reaction time):
    H(v(e), t - e) = v* (t - e) - a_c (t - e)^2 / 2 until it stands, then B(v(e)).
A trajectory of the ego keeps clear of every legal cut-in iff F(t) - F(e) <= H(v(e), t - e) for every entry
time e at which the changer can be in the ego's lane ahead of the ego, and every t >= e. This depends on
the ego's own motion, so it is evaluated on each trajectory under test (``violations``): on a grid of
entry times and times, rounded so that it holds between the grid points too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUBSTEPS = 2        # grid points per time step of the trajectory
MARGIN = 0.05       # [m] the grid's rounding (see ``violations``)


@dataclass(frozen=True)
class CutInRule:
    """The safe distance a lane change into the ego's lane must leave (eq. 4)."""

    reaction: float     # the ego's reaction time delta [s]
    a_ego: float        # |a| the ego brakes with [m/s^2]
    a_other: float      # |a| the changer may brake with [m/s^2]

    def stopping(self, v: np.ndarray) -> np.ndarray:
        """B(v): the ego's distance to standstill reacting after delta, braking at a_ego."""
        v = np.maximum(v, 0.0)
        return v * v / (2 * self.a_ego) + v * self.reaction

    def closest(self, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """H(v, tau): the least distance ahead of the ego's front at entry that a legal changer is at, tau
        after entering."""
        vs = np.sqrt(2 * self.a_other * self.stopping(v))
        t = np.minimum(tau, vs / self.a_other)
        return vs * t - 0.5 * self.a_other * t * t

    def safe_delay(self, v: np.ndarray, a_up: float) -> np.ndarray:
        """How long after an entry the ego, accelerating at most a_up, cannot reach the closest changer:
        v t + a_up t^2 / 2 <= v* t - a_c t^2 / 2 for t <= 2 (v* - v) / (a_up + a_c)."""
        vs = np.sqrt(2 * self.a_other * self.stopping(v))
        return 2.0 * np.maximum(vs - v, 0.0) / (max(a_up, 0.0) + self.a_other)


def violations(rule: CutInRule, front: np.ndarray, v: np.ndarray, dt: float, tail: float | None,
               a_up: float) -> np.ndarray:
    """For a trajectory with the ego's front position ``front`` and speed ``v`` at times k dt (k = 0..K)
    and ``tail`` metres more of front travel after the last one (its braking to standstill; None: not
    judged): per entry grid point the first interval k in which a changer entering then may be hit (K:
    only in the tail after the horizon; K + 1: never).

    The grid has SUBSTEPS points per step, the front interpolated linearly between the trajectory's
    points. Between grid points the front and H change smoothly (accelerations of at most ~10 m/s^2: less
    than 0.01 m off their chords over a grid cell), which MARGIN covers."""
    K = len(front) - 1
    P = K * SUBSTEPS
    g = np.arange(P + 1) / SUBSTEPS
    F = np.interp(g, np.arange(K + 1), front)
    V = np.maximum(np.interp(g, np.arange(K + 1), v), 0.0)
    h = dt / SUBSTEPS
    vs = np.sqrt(2 * rule.a_other * rule.stopping(V))
    B = rule.stopping(V)
    m_sat = np.ceil(vs / rule.a_other / h).astype(np.int64)        # from here on H(tau) = B
    m_safe = rule.safe_delay(V, a_up) / h                           # until here no changer can be reached
    M = int(min(m_sat.max(initial=0), P)) + 1
    m = np.arange(M)[None, :]
    j = np.minimum(np.arange(P + 1)[:, None] + m, P)
    tau = m * h
    t = np.minimum(tau, (vs / rule.a_other)[:, None])
    H = vs[:, None] * t - 0.5 * rule.a_other * t * t
    bad = ((F[j] - F[:, None] > H + MARGIN) & (m > m_safe[:, None]) & (m < m_sat[:, None])
           & (np.arange(P + 1)[:, None] + m <= P))
    first_j = np.where(bad.any(axis=1), np.argmax(bad, axis=1) + np.arange(P + 1), P + 1)
    # once H has reached B, the first violation is where the front passes F(e) + B (the front never goes back)
    beyond = np.maximum(np.arange(P + 1) + m_sat, np.searchsorted(F, F + B + MARGIN, side="right"))
    first_j = np.minimum(first_j, np.where(beyond <= P, beyond, P + 1))
    first = np.where(first_j <= P, np.minimum(np.maximum(first_j - 1, 0) // SUBSTEPS, K - 1), K + 1)
    if tail is not None:      # after the horizon the front ends at front[-1] + tail: B(v) after every entry
        late = F + B + MARGIN < front[-1] + tail
        first[late & (first > K)] = K
    return first[:-1]


def first_hit(first: np.ndarray, entry_from: np.ndarray) -> np.ndarray:
    """Per changer, the first interval in which it may be hit, given the first grid point from which it
    can enter (``entry_from``, grid index; beyond the grid: never): every later entry counts too."""
    suffix_min = np.minimum.accumulate(first[::-1])[::-1]
    out = np.full(len(entry_from), np.iinfo(np.int64).max, dtype=np.int64)
    can = entry_from < len(first)
    out[can] = suffix_min[entry_from[can]]
    return out


class CutIns:
    """The cut-in rows of an occupancy (``OccupancySet.cut_in``) judged against one trajectory at a time."""

    def __init__(self, occ, rule: CutInRule) -> None:
        self.rule = rule
        self.size = len(occ)
        self.rows = np.flatnonzero(occ.cut_in)
        self.step = occ.step[self.rows]
        self.obs = occ.obs[self.rows]
        self.s_hi = occ.s_hi[self.rows]
        self.changers = int(self.obs.max()) + 1 if self.rows.size else 0

    def active(self, front: np.ndarray, v: np.ndarray, dt: float, a_up: float,
               tail: float | None = None) -> np.ndarray:
        """Mask over the occupancy's rows: the cut-in rows that a legal changer may occupy where this
        trajectory (front and speed at the occupancy's steps 0..K, ``tail`` as in ``violations``) is. The
        other cut-in rows are positions a changer cannot legally be in while the ego is there."""
        out = np.zeros(self.size, dtype=bool)
        K = len(front) - 1
        within = self.step < K
        if K < 1 or not within.any():
            return out
        rows, step, obs = self.rows[within], self.step[within], self.obs[within]
        can = self.s_hi[within] >= front[step]               # it can be in the lane ahead of the ego then
        entry = np.full(self.changers, np.iinfo(np.int64).max, dtype=np.int64)
        np.minimum.at(entry, obs[can], step[can] * SUBSTEPS)
        hit = first_hit(violations(self.rule, front, v, dt, tail, a_up), entry)
        last = step == K - 1                                 # the tail is judged with the last interval
        out[rows] = (step >= hit[obs]) | (last & (hit[obs] == K))
        return out
