"""The fail-safe planner's inputs: the scene as it needs it once per verification (PlanningContext, the
lane corridors, the intended prefix) and a fail-safe's start state."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..budget import UNLIMITED, ComputeBudget
from ..cut_in import CutIns
from ..frame import CurvilinearFrame
from ..prediction import OccupancySet

FOLLOWER_SLACK = 0.5    # [m] a follower's box is centred within this of the band of the ego's lateral positions
MIN_BRAKING = 0.5       # [m/s^2] a manoeuvre whose friction share leaves less braking than this is not tried


class Rejected(Exception):
    """A manoeuvre ruled out by a check (not a solver failure); the message says why."""


@dataclass(frozen=True)
class LaneCorridor:
    """A lane as a lateral band [d_lo, d_hi] of the reference frame near the fail-safe's start."""

    lane_id: str
    d_lo: float
    d_hi: float
    kind: str = "driving"

    @property
    def center(self) -> float:
        return 0.5 * (self.d_lo + self.d_hi)


@dataclass(frozen=True, eq=False)
class PlanningContext:
    """Everything the fail-safe planner needs about the scene, computed once per verification."""

    ref: CurvilinearFrame
    occ: OccupancySet
    ego_lane: LaneCorridor
    neighbours: tuple[LaneCorridor, ...]     # same-direction adjacent lanes (incl. shoulder)
    road_lo: float
    road_hi: float
    s_end: float                               # end of the mapped road along the reference path
    t0: float
    dt: float
    budget: ComputeBudget = UNLIMITED          # compute left for this verification (checked before QPs)
    cut_ins: CutIns | None = None              # the occupancy's cut-in rows (rule 2) ...
    prefix: Prefix | None = None               # ... judged on the intended part before the start and the
                                               # fail-safe after it
    memo: dict = field(default_factory=dict, repr=False)   # constraint extractions of this verification:
                                               # the search asks for the same ones several times


@dataclass(frozen=True, eq=False)
class Prefix:
    """The intended part at the occupancy's steps: the foremost point of the ego's footprint along the path
    (rule 2 is judged on the real front: where a changer can be ahead of the ego), speed and acceleration."""

    front: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def a_up(self, k: int) -> float:
        """The highest acceleration up to step k (at least 0)."""
        return max(float(np.max(self.a[:k + 1], initial=0.0)), 0.0)


def memo(ctx: PlanningContext, key, compute):
    """ctx.memo[key], computed once per verification (the search asks for the same extractions often)."""
    hit = ctx.memo.get(key)
    if hit is None:
        hit = ctx.memo[key] = compute()
    return hit


@dataclass(frozen=True)
class FailSafeStart:
    """Initial state of the fail-safe at step k0 of the grid, curvilinear (rear axle)."""

    k0: int
    s: float
    d: float
    psi: float
    v: float
    a: float
    j: float
    kappa: float
    kappa_dot: float
