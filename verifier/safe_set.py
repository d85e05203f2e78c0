"""Invariably safe sets (Sec. IV): the under-approximation S1 ∪ S2 and its linear terminal constraints.

Positions here are of the ego's FRONT reach (centre + front_reach) so that one number per leader
describes the set. A leader is summarised by its curvilinear box at the terminal time and ``s_stop``,
a lower bound on s_b + v_b^2/(2|a_b|) (see prediction): by eq. 4 case 2 (valid for |a_b| >= |a_ego|),
the front is safe with speed v iff front + v^2/(2|a_ego|) + v δ_brake <= s_stop.
"""

from __future__ import annotations

from dataclasses import dataclass

from .safe_distance import leader_travel


@dataclass(frozen=True)
class LeaderBound:
    """The binding preceding obstacle of a lane at one time (inf: none)."""

    s_closest: float        # least s of its box (rear of the leader)
    s_stop: float           # lower bound of its stop position (S1, eq. 4/26)
    v_min: float            # lower bound of its speed (for eq. 6)
    a_brake: float


def evasive_rhs(lead: LeaderBound, t_eva: float) -> float:
    """Right-hand side of eq. 24 for the front: s_b + Δs_b, so that front + v t_eva <= rhs."""
    return lead.s_closest + leader_travel(lead.v_min, lead.a_brake, t_eva)
