"""Warm starts of the fail-safe QPs: each manoeuvre's last solutions, shifted to this start."""

from __future__ import annotations

import math

from ..longitudinal import LonSolution
from ..model import Maneuver
from .context import FailSafeStart, LaneCorridor, PlanningContext


class WarmStarts:
    """The QP warm-start memory of ``FailSafePlanner`` (``_lon_last``, ``_lat_last``)."""

    def _warm(self, man: Maneuver, lane: LaneCorridor, ctx: PlanningContext, x0: FailSafeStart) -> None:
        """Warm-start the longitudinal QP from the last solution of the same manoeuvre, shifted to this start
        time (consecutive cycles and neighbouring time-to-react candidates differ by a few steps)."""
        prev = self._lon_last.recall((man, lane.lane_id), ctx.t0 + x0.k0 * ctx.dt, ctx.dt)
        if prev is not None:
            self.lon.warm_start(*prev)

    @staticmethod
    def _lat_key(man: Maneuver, lane: LaneCorridor, lon: LonSolution) -> tuple:
        """Lateral problems alike enough to start from each other's optimum: the same manoeuvre and lane,
        and the same kind of speed profile (a QP optimum or a closed-form profile, which differ by metres)."""
        return man, lane.lane_id, not math.isfinite(lon.objective)

    def _lat_start(self, man: Maneuver, lane: LaneCorridor, lon: LonSolution, t_start: float, dt: float):
        """The lateral optimum of the same manoeuvre whose start lies the fewest steps (>= 0) before
        ``t_start``, as LateralQP.solve's start_from: the search tries a few starts per cycle, and each is
        the last cycle's neighbour shifted by a step, while the QP's own last answer may be another's."""
        prev = self._lat_last.recall(self._lat_key(man, lane, lon), t_start, dt)
        return None if prev is None else (*prev[0], prev[1])

    def _remember(self, man, lane, ctx, x0, lon: LonSolution) -> None:
        self._lon_last.remember((man, lane.lane_id), ctx.t0 + x0.k0 * ctx.dt, lon)
