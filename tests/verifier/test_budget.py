"""The compute budget (verifier/budget.py): the time-to-react search stops when the caller's budget runs
out and returns the latest fail-safe start found so far, which must still be safe; or "not verified".

The budgets here count calls instead of reading a clock, and the QP time limits are far above any solve
(tests/timing.py), so the tests are deterministic.
"""

from __future__ import annotations

import math

import pytest

from verifier import Verifier
from tests.scenes import cut_in_scene, pedestrian_scene, static_obstacle_scene

from tests.timing import unhurried

from .independent import violation


class CallBudget:
    """Plenty of time for the first ``calls`` questions, none after."""

    def __init__(self, calls: int) -> None:
        self.calls = calls
        self.asked = 0

    def remaining(self) -> float:
        self.asked += 1
        return 1.0 if self.asked <= self.calls else -1.0


SCENES = [static_obstacle_scene, cut_in_scene, pedestrian_scene]


def independently_safe(v: Verifier, verdict, scene) -> bool:
    return violation(v, verdict, scene) is None


def test_no_budget_is_not_verified_and_never_raises():
    road, scene = cut_in_scene()
    verdict = Verifier(road, unhurried()).verify(scene, budget=CallBudget(0))
    assert not verdict.verified
    assert verdict.budget_exhausted
    assert "budget" in verdict.reason


@pytest.mark.parametrize("scene_fn", SCENES)
def test_unlimited_budget_is_the_full_search(scene_fn):
    road, scene = scene_fn()
    a = Verifier(road, unhurried()).verify(scene)
    b = Verifier(road, unhurried()).verify(scene, budget=CallBudget(10 ** 6))
    assert a.verified and b.verified
    assert not a.budget_exhausted and not b.budget_exhausted
    assert a.failsafe_start_index == b.failsafe_start_index


@pytest.mark.parametrize("scene_fn", SCENES)
def test_every_truncation_is_safe_and_no_later_than_the_full_search(scene_fn):
    """Cut the search after 1, 2, ... budget checks: each result is either not verified or a verified
    trajectory that the independent polygon check finds collision-free, with t_TTR no later than the
    full search's; and some truncation does stop the search early."""
    road, scene = scene_fn()
    full = Verifier(road, unhurried()).verify(scene)
    assert full.verified
    early = 0
    for calls in range(0, 40):
        v = Verifier(road, unhurried())
        verdict = v.verify(scene, budget=CallBudget(calls))
        early += verdict.budget_exhausted
        if verdict.verified:
            assert verdict.failsafe_start_index <= full.failsafe_start_index
            assert independently_safe(v, verdict, scene), (calls, verdict.reason)
            assert verdict.trajectory.v.min() >= -1e-6
        else:
            assert verdict.budget_exhausted, verdict.reason
        if not verdict.budget_exhausted:
            assert verdict.failsafe_start_index == full.failsafe_start_index
            break
    assert early >= 1


def test_qp_limits_are_clipped_to_the_budget():
    """A wall-clock budget gives QPs time limits; a modelled one iteration limits from its work model."""
    from verifier.budget import (COST_ADMM_ITERATION, COST_POLISH, COST_QP_SOLVE, POST_QP_S, QP_MIN_S,
                                 BudgetExhausted, ModelledBudget, qp_limits)

    class Fixed:
        def __init__(self, s):
            self.s = s

        def remaining(self):
            return self.s

    assert qp_limits(Fixed(math.inf), 0.005).time_limit == 0.005
    assert qp_limits(Fixed(0.003), 0.005).time_limit == pytest.approx(0.003 - POST_QP_S)
    assert qp_limits(Fixed(0.003), 0.005).max_iter is None
    with pytest.raises(BudgetExhausted):
        qp_limits(Fixed(QP_MIN_S + POST_QP_S - 1e-6), 0.005)
    m = qp_limits(ModelledBudget(0.003), 0.005)
    assert m.time_limit == 0.0
    assert m.max_iter == int((0.003 - POST_QP_S - COST_QP_SOLVE - COST_POLISH) / COST_ADMM_ITERATION)
    with pytest.raises(BudgetExhausted):
        qp_limits(ModelledBudget(QP_MIN_S + POST_QP_S - 1e-6), 0.005)


def test_a_modelled_budget_gives_the_same_verdict_under_any_load():
    """The same scene with the same modelled budget: the same verdict and the same work charged, whatever
    the wall clock does (here: a busy-waiting thread beside the verifier)."""
    import threading

    from verifier.budget import ModelledBudget

    road, scene = cut_in_scene()
    results = []
    stop = threading.Event()

    def hog():
        while not stop.is_set():
            sum(range(2000))

    for loaded in (False, True):
        th = threading.Thread(target=hog) if loaded else None
        if th:
            th.start()
        try:
            budget = ModelledBudget(0.02)
            v = Verifier(road)
            verdict = v.verify(scene, budget=budget)
            results.append((verdict.verified, verdict.failsafe_start_index, verdict.reason,
                            round(budget.remaining(), 12), verdict.failsafe_attempts))
        finally:
            stop.set()
            if th:
                th.join()
    assert results[0] == results[1]
    assert results[0][3] < 0.02            # the work was charged


def test_budget_out_after_a_success_keeps_that_fail_safe_start():
    """Anytime: the budget runs out after the search has found a fail-safe start (the cut-in scene with
    one more evasive probe than the default, so a probe follows the first success): the verdict is that
    start, marked budget_exhausted, and independently safe."""
    from dataclasses import replace

    from verifier import Params

    road, scene = cut_in_scene()
    params = unhurried(Params(failsafe=replace(Params().failsafe, max_evasive_probes=5)))
    v = Verifier(road, params)
    found = []
    plan = v.planner.plan

    def recording_plan(ctx, x0, evasive_only=False):
        result = plan(ctx, x0, evasive_only)
        if result[0] is not None:
            found.append(x0.k0)
        return result

    v.planner.plan = recording_plan

    class UntilFirstSuccess:
        def remaining(self) -> float:
            return -1.0 if found else 1.0

    verdict = v.verify(scene, budget=UntilFirstSuccess())
    assert verdict.budget_exhausted and verdict.verified, verdict.reason
    assert verdict.failsafe_start_index == found[0]
    assert "budget" in verdict.reason
    assert independently_safe(v, verdict, scene)
