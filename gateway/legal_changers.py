"""The independent check's own reading of rule 2 (a lane change into the ego's lane leaves the ego its safe
distance): written apart from ``verifier.cut_in``, by simulating changers instead of solving for the
closest one. A changer entering the ego's lane at time e with speed v_c has its rear at least
max(D(v_e, v_c), 0) ahead of the ego's front (D of eq. 4), and then at worst brakes fully; the least such
position over every speed it can have, tabulated once, bounds where a legal changer can be.
"""

from __future__ import annotations

import numpy as np

V_STEP = 0.25       # [m/s] grid of the ego's and the changers' speeds
T_STEP = 0.05       # [s] grid of the time since the entry
V_TOP = 50.0        # [m/s] the fastest ego and changer tabulated (an ego faster: as at V_TOP, a lower bound;
                    # a changer faster: as at V_TOP, exact while the ego's gap-zero speed is below it)
T_TOP = 12.0        # [s] the longest time after an entry tabulated (the horizon is shorter)


class ChangerBound:
    """least_gain(v_e, tau, top): the least distance ahead of the ego's front at the entry that a legal
    changer whose speed is at most ``top`` is at, tau after entering, while the ego drove v_e then.

    Tabulated by simulating changers at every speed of the grid and, for each ego speed, at the speed that
    enters with no gap left (sqrt(2 a_other B(v_e))): the least position over the speeds up to a top speed
    lies at the top speed or there (below it a faster changer is closer, above it a slower one), so the
    table's nodes are exact (rounded down to float32)."""

    def __init__(self, reaction: float, a_ego: float, a_other: float) -> None:
        self.a_ego, self.reaction, self.a_other = a_ego, reaction, a_other
        v = np.arange(0.0, V_TOP + V_STEP, V_STEP)
        tau = np.arange(0.0, T_TOP + T_STEP, T_STEP)
        self.table = np.empty((v.size, tau.size, v.size), dtype=np.float32)
        for i, ve in enumerate(v):                                                   # row by row: memory
            self.table[i] = _down32(self._least_over_speeds(ve, v, tau))
        self._flat = self.table.reshape(-1)

    def _least_over_speeds(self, ve: float, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(tau, top speed): the least position over changer speeds in [0, top], ego speed ve."""
        def moved(vc: np.ndarray) -> np.ndarray:                   # braking fully for tau, (tau, speeds)
            tb = np.minimum(tau[:, None], (vc / self.a_other)[None, :])
            return vc[None, :] * tb - 0.5 * self.a_other * tb * tb

        B = self.stopping(ve)
        gap = np.maximum(B - v ** 2 / (2 * self.a_other), 0.0)
        least = np.minimum.accumulate(gap[None, :] + moved(v), axis=1)
        v_zero = np.array([np.sqrt(2 * self.a_other * B)])          # enters with no gap: gap 0 there
        reached = v >= v_zero[0]
        least[:, reached] = np.minimum(least[:, reached], moved(v_zero))
        return least

    def stopping(self, v_e: np.ndarray | float) -> np.ndarray | float:
        """B(v_e): the ego's distance to standstill after its reaction time."""
        return v_e * v_e / (2 * self.a_ego) + v_e * self.reaction

    def entry_gap(self, v_e: np.ndarray, top: np.ndarray) -> np.ndarray:
        """The least gap a changer at most ``top`` fast can enter at: max(D(v_e, top), 0)."""
        return np.maximum(self.stopping(v_e) - top * top / (2 * self.a_other), 0.0)

    def least_gain(self, v_e: np.ndarray, tau: np.ndarray, top: np.ndarray) -> np.ndarray:
        """A lower bound from the table. In the time: the chord between the grid's points (the least
        position is concave in the time, a minimum of concave functions). In the ego's speed, between the
        grid's speeds v_i <= v_e <= v_i+1: the chord less V_STEP^2 / (8 a_ego) (its curvature is at most
        B'' = 1 / a_ego), except in the cell where the top speed stops binding (B = top^2 / (2 a_other):
        a convex kink), where it is max(at v_i, at v_i+1 - (B(v_i+1) - B(v_e))) (it grows with v_e, at most
        as fast as B). The changer's top speed rounded up (the least over more speeds). The arguments
        broadcast together (an ego speed and top speed per row, a time per element)."""
        t = self.table
        u = np.clip(np.maximum(tau, 0.0) / T_STEP, 0.0, t.shape[1] - 1.0)
        j = np.minimum(np.floor(u).astype(int), t.shape[1] - 2)
        wt = u - j
        ve = np.clip(v_e, 0.0, (t.shape[0] - 1) * V_STEP)          # faster: as the fastest (a lower bound)
        i = np.minimum(np.floor(ve / V_STEP).astype(int), t.shape[0] - 2)
        wv = ve / V_STEP - i
        c = np.clip(np.ceil(np.maximum(top, 0.0) / V_STEP - 1e-9).astype(int), 0, t.shape[2] - 1)
        T, C = t.shape[1], t.shape[2]
        at = (i * T + j) * C + c                       # flat indices: np.take is several times a fancy index
        flat = self._flat
        lo = np.take(flat, at) * (1.0 - wt) + np.take(flat, at + C) * wt
        hi = np.take(flat, at + T * C) * (1.0 - wt) + np.take(flat, at + (T + 1) * C) * wt
        B_hi = self.stopping((i + 1) * V_STEP)
        kink = (self.stopping(i * V_STEP) < (c * V_STEP) ** 2 / (2 * self.a_other) + 1e-9) & (
            (c * V_STEP) ** 2 / (2 * self.a_other) < B_hi + 1e-9)
        smooth = lo * (1.0 - wv) + hi * wv - V_STEP ** 2 / (8 * self.a_ego)
        return np.where(kink, np.maximum(lo, hi - (B_hi - self.stopping(ve))), smooth)


def _down32(x: np.ndarray) -> np.ndarray:
    """x as float32, each value rounded down (the table holds lower bounds)."""
    y = x.astype(np.float32)
    up = y.astype(np.float64) > x
    y[up] = np.nextafter(y[up], np.float32(-np.inf))
    return y
