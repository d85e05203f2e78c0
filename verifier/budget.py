"""The compute budget of one verification, seen through ``remaining()`` only.

The verifier reads no clock: the caller (the gateway) passes an object that says how many seconds of
compute are left. The fail-safe search (Fig. 7) checks it before every QP and clips each QP's time limit
to it, so a verification ends within its budget with the best result found so far (an anytime search)
instead of overrunning the cycle.
"""

from __future__ import annotations

import math
from typing import Protocol

from .errors import VerifierError

QP_MIN_S = 0.0005          # no QP is started with less than this left
POST_QP_S = 0.001          # kept back after a QP for its checks and the trajectory assembly


class ComputeBudget(Protocol):
    """Seconds of compute left for the current verification (negative: already over)."""

    def remaining(self) -> float: ...


class Unlimited:
    """No budget: the search runs to its end (tests, offline use)."""

    def remaining(self) -> float:
        return math.inf


UNLIMITED = Unlimited()


class BudgetExhausted(VerifierError):
    """The compute budget ran out before the search finished (never leaves the verifier)."""


def qp_time_limit(budget: ComputeBudget, limit: float) -> float:
    """``limit`` clipped to what the budget leaves for one QP; BudgetExhausted if that is too little."""
    left = budget.remaining() - POST_QP_S
    if left < QP_MIN_S:
        raise BudgetExhausted(f"compute budget exhausted ({budget.remaining() * 1e3:.1f} ms left)")
    return min(limit, left)
