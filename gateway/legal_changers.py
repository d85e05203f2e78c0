"""The independent check's own reading of rule 2 (a lane change into the ego's lane leaves the ego its safe
distance): written apart from ``verifier.cut_in``, by simulating changers instead of solving for the
closest one. A changer entering the ego's lane at time e with speed v_c has its rear at least
max(D(v_e, v_c), 0) ahead of the ego's front (D of eq. 4), and then at worst brakes fully; the least such
position over every speed, tabulated once, bounds where a legal changer can be.
"""

from __future__ import annotations

import numpy as np

V_STEP = 0.25       # [m/s] grid of the ego's speed
VC_STEP = 0.1       # [m/s] grid of the changer's speed (the least over it is within VC_STEP * tau of the exact)
T_STEP = 0.05       # [s] grid of the time since the entry
V_TOP = 60.0        # [m/s] the fastest ego and changer tabulated
T_TOP = 12.0        # [s] the longest time after an entry tabulated (the horizon is shorter)


class ChangerBound:
    """least_gain(v_e, tau): the least distance ahead of the ego's front at the entry that a legal changer
    is at, tau after entering, while the ego drove v_e then (the least over speeds is concave in tau: each
    changer's braking distance is)."""

    def __init__(self, reaction: float, a_ego: float, a_other: float) -> None:
        v_e = np.arange(0.0, V_TOP + V_STEP, V_STEP)
        v_c = np.arange(0.0, V_TOP + VC_STEP, VC_STEP)
        tau = np.arange(0.0, T_TOP + T_STEP, T_STEP)
        tb = np.minimum(tau[:, None], (v_c / a_other)[None, :])
        moved = v_c[None, :] * tb - 0.5 * a_other * tb * tb                         # (tau, changer)
        self.excess = V_STEP ** 2 / (8 * a_ego)
        self.table = np.empty((v_e.size, tau.size))
        for i, v in enumerate(v_e):                                                 # row by row: memory
            gap = np.maximum(v * v / (2 * a_ego) + v * reaction - v_c ** 2 / (2 * a_other), 0.0)
            self.table[i] = np.min(gap[None, :] + moved, axis=1)

    def least_gain(self, v_e: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Interpolated, from below: linear between the time grid's points (the bound is concave in the
        time: the chord lies below) and between the speed grid's points less the chord's largest excess
        (along the ego's speed no curvature above 1 / a_ego: at most V_STEP^2 / (8 a_ego) above)."""
        u = np.clip(np.maximum(tau, 0.0) / T_STEP, 0.0, self.table.shape[1] - 1.0)
        j = np.minimum(np.floor(u).astype(int), self.table.shape[1] - 2)
        wt = u - j
        q = np.clip(np.maximum(v_e, 0.0) / V_STEP, 0.0, self.table.shape[0] - 1.0)
        i = np.minimum(np.floor(q).astype(int), self.table.shape[0] - 2)
        wv = q - i
        t = self.table
        row_lo = t[i, j] * (1.0 - wt) + t[i, j + 1] * wt
        row_hi = t[i + 1, j] * (1.0 - wt) + t[i + 1, j + 1] * wt
        return row_lo * (1.0 - wv) + row_hi * wv - self.excess
