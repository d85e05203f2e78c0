"""The time-to-react search (Sec. III, Fig. 7): the latest state of the intended trajectory from which a
fail-safe trajectory exists. Bisection, as feasibility is monotone in practice: the full plan at the last
state; else the latest braking start on the cheap closed-form test, a later evasive start above it, and the
full plan there, stepping back a bounded number of times. Anytime: when the budget runs out, the latest
start found so far."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from .budget import BudgetExhausted, ComputeBudget
from .failsafe import FailSafePlanner, FailSafeStart, PlanningContext
from .model import FailSafeTrajectory
from .params import FailSafeParams

Plan = tuple[FailSafeTrajectory | None, str]          # a fail-safe trajectory, or None and why not


@dataclass(frozen=True)
class Found:
    """The search's outcome: the fail-safe from intended state k_star, or None and why."""

    best: FailSafeTrajectory | None
    k_star: int
    why: str
    attempts: int
    exhausted: bool        # the budget ran out: the latest start found so far


@dataclass(eq=False)
class Attempts:
    """Fail-safe plans per (start index, evasive only), each planned once and counted."""

    planner: FailSafePlanner
    ctx: PlanningContext
    start: Callable[[int], FailSafeStart]
    cache: dict[tuple[int, bool], Plan] = field(default_factory=dict)
    count: int = 0

    def __call__(self, k: int, evasive_only: bool = False) -> Plan:
        key = (k, evasive_only)
        if key not in self.cache:
            if self.ctx.budget.remaining() <= 0:
                raise BudgetExhausted("compute budget exhausted in the time-to-react search")
            self.count += 1
            self.cache[key] = self.planner.plan(self.ctx, self.start(k), evasive_only)
        return self.cache[key]


class TimeToReactSearch:
    """The search over one verifier's cycles: it keeps the last braking boundary as the next one's guess."""

    def __init__(self, planner: FailSafePlanner, params: FailSafeParams) -> None:
        self.planner = planner
        self.p = params
        self.brake_hint: int | None = None      # last braking boundary (start index)

    def run(self, ctx: PlanningContext, start: Callable[[int], FailSafeStart], k_min: int, k_max: int) -> Found:
        """The latest start in [k_min, k_max] with a fail-safe trajectory; when the budget runs out, the
        latest one found so far."""
        attempt = Attempts(planner=self.planner, ctx=ctx, start=start)
        try:
            best, k_star, why = self.search(ctx, start, attempt, attempt.cache, k_min, k_max)
            return Found(best=best, k_star=k_star, why=why, attempts=attempt.count, exhausted=False)
        except BudgetExhausted as exc:
            found = [(k, fs) for (k, _), (fs, _) in attempt.cache.items() if fs is not None]
            k_star, best = max(found, key=lambda kf: kf[0]) if found else (-1, None)
            return Found(best=best, k_star=k_star, why=str(exc), attempts=attempt.count, exhausted=True)

    def search(self, ctx: PlanningContext, start, attempt, cache, k_min: int, k_max: int):
        """(fail-safe, k*, reason) with the latest start index k* in [k_min, k_max] from which a fail-safe
        trajectory was found, or (None, -1, reason)."""
        best, why = attempt(k_max)
        if best is not None:
            return best, k_max, why
        k_brake = self._latest_braking_start(ctx, start, k_min, k_max)
        k_eva = self._latest_evasive_start(attempt, k_brake, k_min, k_max)
        # 3. the full plan at the chosen start (comfort QPs); step back if it still fails
        candidates = [k_eva] if k_eva > k_brake else []
        # (the braking test is only sufficient: with no start passing it, the full plan at the earliest one)
        candidates += list(range(max(k_brake, k_min), k_min - 1, -1))
        for k in candidates[:self.p.max_step_back + 1]:
            fs, why_k = cache[(k, True)] if k == k_eva else attempt(k)
            if fs is not None:
                return fs, k, ""
            why = why_k
        return None, -1, why

    def _latest_braking_start(self, ctx: PlanningContext, start, k_min: int, k_max: int) -> int:
        """1. The latest braking start by bisection on the cheap closed-form test (no QP); k_min - 1 if none.
        Online, the time-to-react changes little from cycle to cycle: a galloping search from last cycle's
        boundary brackets it first (two tests when it has not moved), then the bisection narrows the bracket.
        The same boundary as a plain bisection whenever feasibility is monotone in the start."""
        budget = ctx.budget
        feasible = lambda k: self.planner.brake_feasible(ctx, start(k))     # noqa: E731
        g, self.brake_hint = self.brake_hint, None
        # invariant: brake feasible at lo (or lo < k_min), not at hi
        lo, hi = gallop(feasible, g, k_min, k_max, budget) if g is not None and k_min <= g < k_max else \
            (k_min - 1, k_max)
        if lo >= k_min or (hi > k_min and feasible(k_min)):
            lo = max(lo, k_min)
            while hi - lo > 1:
                _check_budget(budget)
                mid = (lo + hi) // 2
                if feasible(mid):
                    lo = mid
                else:
                    hi = mid
        if lo >= k_min:
            self.brake_hint = lo
        return lo

    def _latest_evasive_start(self, attempt, k_brake: int, k_min: int, k_max: int) -> int:
        """2. Evasion may start later than braking (Sec. VI-B): bisection above the braking start; -1 if no
        later evasive start was found within the probes."""
        e_lo, e_hi = max(k_brake, k_min - 1), k_max
        k_eva, probes = -1, 0
        while e_hi - e_lo > 1 and probes < self.p.max_evasive_probes:
            probes += 1
            mid = (e_lo + e_hi) // 2
            if attempt(mid, evasive_only=True)[0] is not None:
                e_lo, k_eva = mid, mid
            else:
                e_hi = mid
        return k_eva


def _check_budget(budget: ComputeBudget) -> None:
    if budget.remaining() <= 0:
        raise BudgetExhausted("compute budget exhausted in the braking search")


def gallop(feasible: Callable[[int], bool], g: int, k_min: int, k_max: int, budget: ComputeBudget) -> tuple[int, int]:
    """A bracket (lo, hi) of the braking boundary found from the guess ``g`` in steps doubling away from it:
    feasible at lo (or lo < k_min), not at hi."""
    lo, hi, step = k_min - 1, k_max, 1
    if feasible(g):
        lo = g
        while lo + step < hi:
            _check_budget(budget)
            if feasible(lo + step):
                lo, step = lo + step, 2 * step
            else:
                hi = lo + step
                break
    else:
        hi = g
        while hi - step >= k_min:
            _check_budget(budget)
            if feasible(hi - step):
                lo = hi - step
                break
            hi, step = hi - step, 2 * step
    return lo, hi
