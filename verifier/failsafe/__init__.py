"""Fail-safe trajectory generation (Sec. V-C, Fig. 7): the planner (``planner.py``) over its inputs
(``context.py``), constraints (``constraints.py``) on the footprint (``body.py``), closed-form profiles
(``profiles.py``) and QP warm starts (``warm.py``)."""

from __future__ import annotations

from .context import FailSafeStart, LaneCorridor, PlanningContext, Prefix
from .planner import FailSafePlanner

__all__ = ["FailSafePlanner", "FailSafeStart", "LaneCorridor", "PlanningContext", "Prefix"]
