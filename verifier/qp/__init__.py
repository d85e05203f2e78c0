"""The QPs' construction and solving: ``builder.py`` (RowBuilder: the constraint rows, with the dynamics chain
both QPs share), ``checked.py`` (CheckedQP: OSQP set up once, checked data updates, the solve strategy
of warm starts, the active-set polish and ADMM's continuation, every answer checked against the rows) and
``polish.py`` (the active-set polish with a KKT certificate, in the inputs only) and ``interior.py`` (PIQP,
the fallback for problems ADMM leaves unanswered)."""

from __future__ import annotations

from .checked import CheckedQP, QPResult, csc_positions
from .interior import InteriorAnswer, InteriorPoint
from .polish import Polished, ReducedPolisher

__all__ = ["CheckedQP", "InteriorAnswer", "InteriorPoint", "Polished", "QPResult", "ReducedPolisher", "csc_positions"]
