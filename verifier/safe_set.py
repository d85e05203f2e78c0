"""Invariably safe sets (Sec. IV): the under-approximation S1 ∪ S2 and its linear terminal constraints.

Positions here are of the ego's FRONT reach (centre + front_reach) so that one number per leader
describes the set. A leader is summarised by its curvilinear box at the terminal time and ``s_stop``,
a lower bound on s_b + v_b^2/(2|a_b|) (see prediction): by eq. 4 case 2 (valid for |a_b| >= |a_ego|),
the front is safe with speed v iff front + v^2/(2|a_ego|) + v δ_brake <= s_stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .prediction import OccupancySet
from .safe_distance import ego_braking_distance, evasive_distance, leader_travel


@dataclass(frozen=True)
class LeaderBound:
    """The binding preceding obstacle of a lane at one time (inf: none)."""

    s_closest: float        # least s of its box (rear of the leader)
    s_stop: float           # lower bound of its stop position (S1, eq. 4/26)
    v_min: float            # lower bound of its speed (for eq. 6)
    a_brake: float


def lane_boxes(occ: OccupancySet, k: int, d_lo: float, d_hi: float, radius: float) -> np.ndarray:
    """Row indices of interval k whose boxes, enlarged by ``radius``, overlap the corridor [d_lo, d_hi]."""
    sl = occ.interval(k, k + 1)
    idx = np.arange(sl.start, sl.stop)
    m = (occ.d_lo[sl] - radius < d_hi) & (occ.d_hi[sl] + radius > d_lo)
    return idx[m]


def leader(occ: OccupancySet, k: int, d_lo: float, d_hi: float, radius: float, s_front: float) -> LeaderBound:
    """The leader ahead of ``s_front`` in the corridor at interval k (the S1/S2 reference of Sec. IV)."""
    rows = lane_boxes(occ, k, d_lo, d_hi, radius)
    rows = rows[occ.s_hi[rows] > s_front]
    if rows.size == 0:
        return LeaderBound(math.inf, math.inf, 0.0, 8.0)
    j = rows[np.argmin(occ.s_stop[rows])]
    s_lo = float(np.min(occ.s_lo[rows]))
    s_stop = float(np.min(occ.s_stop[rows]))
    a_b = float(occ.a_brake[j]) if occ.a_brake[j] > 0 else 8.0
    v_min = math.sqrt(max(0.0, 2 * a_b * (float(occ.s_stop[j]) - float(occ.s_lo[j]))))
    return LeaderBound(s_lo, s_stop, v_min, a_b)


def in_safe_distance_set(front: float, v: float, lead: LeaderBound, a_ego: float, delta_brake: float) -> bool:
    """Membership in S1 (Prop. 1) with the exact, not the linearised, safe distance."""
    return bool(front + ego_braking_distance(v, a_ego, delta_brake) <= lead.s_stop + 1e-9)


def in_evasive_distance_set(front: float, v: float, lead: LeaderBound, t_eva: float, adjacent_free: bool) -> bool:
    """Membership in S2 (Prop. 2): evasive distance to the leader and a free adjacent lane."""
    if not adjacent_free:
        return False
    if not math.isfinite(lead.s_closest):
        return True
    return bool(front + evasive_distance(v, lead.v_min, lead.a_brake, t_eva) <= lead.s_closest + 1e-9)


def evasive_rhs(lead: LeaderBound, t_eva: float) -> float:
    """Right-hand side of eq. 24 for the front: s_b + Δs_b, so that front + v t_eva <= rhs."""
    return lead.s_closest + leader_travel(lead.v_min, lead.a_brake, t_eva)


def safe_intervals(occ: OccupancySet, k: int, d_lo: float, d_hi: float, radius: float, v: float,
                   a_ego: float, delta_brake: float, rear_reach: float) -> list[tuple[float, float]]:
    """S1 projected on s for speed v in one lane at interval k: the front positions that are safe.

    IROS 2018 Alg. 1 in curvilinear form: sort the lane's boxes by s; in each gap between a follower f
    and a leader b the safe fronts are [f.s_hi + rear_reach, b.s_stop - D(v)]. O(n log n) per lane.
    """
    rows = lane_boxes(occ, k, d_lo, d_hi, radius)
    order = rows[np.argsort(occ.s_lo[rows])]
    D = float(ego_braking_distance(v, a_ego, delta_brake))
    out = []
    lo = -math.inf
    for j in order:
        hi = float(occ.s_stop[j]) - D
        if hi > lo:
            out.append((lo, hi))
        lo = max(lo, float(occ.s_hi[j]) + rear_reach)
    out.append((lo, math.inf))
    return [(a, b) for a, b in out if b > a]
