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
V_TOP = 50.0        # [m/s] the fastest ego and changer tabulated (faster: the table's last entries)
T_TOP = 12.0        # [s] the longest time after an entry tabulated (the horizon is shorter)


class ChangerBound:
    """least_gain(v_e, tau, top): the least distance ahead of the ego's front at the entry that a legal
    changer whose speed is at most ``top`` is at, tau after entering, while the ego drove v_e then."""

    def __init__(self, reaction: float, a_ego: float, a_other: float) -> None:
        self.a_ego, self.reaction, self.a_other = a_ego, reaction, a_other
        v = np.arange(0.0, V_TOP + V_STEP, V_STEP)
        tau = np.arange(0.0, T_TOP + T_STEP, T_STEP)
        tb = np.minimum(tau[:, None], (v / a_other)[None, :])
        moved = v[None, :] * tb - 0.5 * a_other * tb * tb                           # (tau, changer speed)
        self.excess = V_STEP ** 2 / (8 * a_ego)
        self.table = np.empty((v.size, tau.size, v.size), dtype=np.float32)
        for i, ve in enumerate(v):                                                   # row by row: memory
            gap = np.maximum(ve * ve / (2 * a_ego) + ve * reaction - v ** 2 / (2 * a_other), 0.0)
            self.table[i] = np.minimum.accumulate(gap[None, :] + moved, axis=1)      # least over [0, top]
        self._flat = self.table.reshape(-1)

    def entry_gap(self, v_e: np.ndarray, top: np.ndarray) -> np.ndarray:
        """The least gap a changer at most ``top`` fast can enter at: max(D(v_e, top), 0)."""
        return np.maximum(v_e * v_e / (2 * self.a_ego) + v_e * self.reaction - top * top / (2 * self.a_other), 0.0)

    def least_gain(self, v_e: np.ndarray, tau: np.ndarray, top: np.ndarray) -> np.ndarray:
        """Interpolated, from below: linear between the time grid's points (the bound is concave in the
        time: the chord lies below), between the ego-speed grid's points less the chord's largest excess
        (along the ego's speed no curvature above 1 / a_ego: at most V_STEP^2 / (8 a_ego) above), and the
        changer's top speed rounded up (the least over more speeds). The arguments broadcast together (an
        ego speed and top speed per row, a time per element: the row-wise work is done once per row)."""
        t = self.table
        u = np.clip(np.maximum(tau, 0.0) / T_STEP, 0.0, t.shape[1] - 1.0)
        j = np.minimum(np.floor(u).astype(int), t.shape[1] - 2)
        wt = u - j
        q = np.clip(np.maximum(v_e, 0.0) / V_STEP, 0.0, t.shape[0] - 1.0)
        i = np.minimum(np.floor(q).astype(int), t.shape[0] - 2)
        wv = q - i
        c = np.clip(np.ceil(np.maximum(top, 0.0) / V_STEP - 1e-9).astype(int), 0, t.shape[2] - 1)
        T, C = t.shape[1], t.shape[2]
        at = (i * T + j) * C + c                       # flat indices: np.take is several times a fancy index
        flat = self._flat
        lo = np.take(flat, at) * (1.0 - wt) + np.take(flat, at + C) * wt
        hi = np.take(flat, at + T * C) * (1.0 - wt) + np.take(flat, at + (T + 1) * C) * wt
        return lo * (1.0 - wv) + hi * wv - self.excess
