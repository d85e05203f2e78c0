"""The compute budget of one verification, seen through ``remaining()`` (and ``charge()``) only.

The verifier reads no clock: the caller passes an object that says how many seconds of compute are left.
The fail-safe search (Fig. 7) checks it before every planning attempt and QP and bounds each QP by it, so
a verification ends within its budget with the best result found so far (an anytime search) instead of
overrunning the cycle.

Two kinds: a wall-clock budget (the gateway in real time: its ``remaining()`` reads the caller's clock,
QPs get time limits) and a modelled one (``ModelledBudget``, lock-step runs): the verifier charges it the
modelled cost of the work it does (per prediction box, planning attempt, braking test, ADMM iteration and
polish) and QPs get iteration limits instead of time limits, so that the same inputs give the same
verdict on any machine under any load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from .errors import VerifierError

# the reserves of the budget, outermost first: what a cycle's compute budget keeps back from the
# verification, what the search keeps back after each QP, the least a QP starts with, and what a QP's ADMM
# leaves for the polish of its iterate (a first guess: a QP then follows what its polishes cost)
HANDOVER_RESERVE_S = 0.005  # the verdict hand-over and the overrun of the step in progress at the deadline
POST_QP_S = 0.001           # a QP's checks and the trajectory assembly after it
QP_MIN_S = 0.0005           # no QP is started with less than this left
POLISH_RESERVE_S = 0.0005   # at most POLISH_SHARE of a QP's time limit
POLISH_SHARE = 0.4          # one polish caught in a stall of the machine must not starve the next ADMM

# the work model of a ModelledBudget [s]: rough costs of the verifier's steps on a 2-core vehicle PC
COST_PREDICTION = 5e-4          # a prediction, plus per box
COST_PREDICTION_BOX = 1e-6
COST_BRAKE_TEST = 5e-5          # one closed-form braking test of the time-to-react search
COST_PLAN_ATTEMPT = 2e-4        # one planning attempt's constraint extraction and checks (besides its QPs)
COST_QP_SOLVE = 1e-4            # one QP solve's data update and checks, plus
COST_ADMM_ITERATION = 5e-6      # per ADMM iteration
COST_POLISH = 3e-4              # per active-set polish
COST_IPM_SETUP = 1e-3           # the interior-point fallback's data and set-up update, plus per iteration (a fit
COST_IPM_ITERATION = 8e-5       # of CPU time over 52 recorded US-101 QPs on a loaded machine: 0.47 + 0.083 ms)
FALLBACK_S = 0.005              # the most a QP's interior-point fallback may take, beyond the QP's own limit


class ComputeBudget(Protocol):
    """Seconds of compute left for the current verification (negative: already over)."""

    def remaining(self) -> float: ...


class Unlimited:
    """No budget: the search runs to its end (tests, offline use). QPs get the iteration limits of the work
    model, not time limits, so that offline results do not depend on the machine's load either."""

    modelled = True

    def remaining(self) -> float:
        return math.inf

    def charge(self, seconds: float) -> None:
        pass


UNLIMITED = Unlimited()


class ModelledBudget:
    """A budget of ``seconds`` that only the work model spends (deterministic: lock-step runs)."""

    modelled = True

    def __init__(self, seconds: float) -> None:
        self._left = float(seconds)

    def remaining(self) -> float:
        return self._left

    def charge(self, seconds: float) -> None:
        self._left -= seconds


def is_modelled(budget: ComputeBudget) -> bool:
    return bool(getattr(budget, "modelled", False))


def charge(budget: ComputeBudget, seconds: float) -> None:
    """Charge the modelled cost of work done (wall-clock budgets see the time pass by themselves)."""
    if is_modelled(budget):
        budget.charge(seconds)


class BudgetExhausted(VerifierError):
    """The compute budget ran out before the search finished (never leaves the verifier)."""


@dataclass(frozen=True)
class QPLimits:
    """Bounds of one QP solve: wall-clock seconds (0: none), ADMM iterations (None: the QP's own) and the
    interior-point fallback's iterations (0: no fallback)."""

    time_limit: float = 0.0
    max_iter: int | None = None
    fallback_iter: int = 0


def verification_seconds(cycle_budget_s: float) -> float:
    """The part of a cycle's compute budget [s] that the verification may spend."""
    return cycle_budget_s - HANDOVER_RESERVE_S


def qp_limits(budget: ComputeBudget, limit: float) -> QPLimits:
    """A QP's limit of ``limit`` seconds clipped to what the budget leaves for it: a time limit, or under a
    modelled budget the ADMM iterations that the work model fits in it; BudgetExhausted if too little."""
    left = budget.remaining() - POST_QP_S
    if left < QP_MIN_S:
        raise BudgetExhausted(f"compute budget exhausted ({budget.remaining() * 1e3:.1f} ms left)")
    seconds = min(limit, left)
    # the fallback's iterations by the work model under either budget (PIQP has no time limit)
    fallback = max(0, int((min(FALLBACK_S, left - seconds) - COST_IPM_SETUP) / COST_IPM_ITERATION))
    if is_modelled(budget):
        return QPLimits(0.0, max(1, int((seconds - COST_QP_SOLVE - COST_POLISH) / COST_ADMM_ITERATION)), fallback)
    return QPLimits(seconds, None, fallback)


def qp_cost(iterations: int, polishes: int, interior: int = 0) -> float:
    """The work model's cost of one QP solve: its ADMM iterations, polishes and interior-point iterations."""
    ipm = COST_IPM_SETUP + COST_IPM_ITERATION * interior if interior else 0.0
    return COST_QP_SOLVE + COST_ADMM_ITERATION * iterations + COST_POLISH * polishes + ipm
