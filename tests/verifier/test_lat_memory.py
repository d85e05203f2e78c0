"""The lateral QP starts from the same manoeuvre's optimum of the last cycle, shifted to its start
(FailSafePlanner._lat_start): the same verdicts and trajectories as without, with no ADMM iteration on
most solves of consecutive cycles."""

from __future__ import annotations

import numpy as np
import pytest

from bench.verifier_bench import episode
from verifier import Verifier
from tests.scenes import road

from tests.timing import unhurried


class Forgetful(Verifier):
    """The same verifier with no lateral memory (the QP starts from whatever it solved last)."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.planner._lat_start = lambda *args: None


def counting(v: Verifier) -> list[int]:
    iters: list[int] = []
    solve = v.planner.lat.solve

    def wrapped(*a, **kw):
        out = solve(*a, **kw)
        iters.append(out.iterations)
        return out

    v.planner.lat.solve = wrapped
    return iters


def mixed_scenes(m):
    """An episode of traffic beside and behind (12 cars) in which the search solves the lateral QP at more
    than one start per cycle now and then, so that the QP's own last answer is another start's."""
    return episode(m, 12, np.random.default_rng(1), 12, "mixed")


@pytest.mark.parametrize("family", ["behind", "mixed"])
def test_same_verdicts_fewer_iterations(family):
    m = road("curved_3lane")
    scenes = mixed_scenes(m) if family == "mixed" else episode(m, 32, np.random.default_rng(3), 12, "behind")
    a, b = Verifier(m, unhurried()), Forgetful(m, unhurried())     # the same QPs converge in both
    ia, ib = counting(a), counting(b)
    lat_runs = 0
    for sc in scenes:
        ra, rb = a.verify(sc), b.verify(sc)
        assert (ra.verified, ra.reason) == (rb.verified, rb.reason)
        if ra.verified:
            assert ra.failsafe_start_index == rb.failsafe_start_index
            ta, tb = ra.trajectory, rb.trajectory
            assert np.max(np.hypot(ta.x - tb.x, ta.y - tb.y)) < 1e-3
            lat_runs += 1
    assert lat_runs >= 6 and len(ia) >= 6                   # the scenes exercise the lateral QP
    assert sum(i == 0 for i in ia) >= len(ia) // 3          # many start from the shifted optimum
    if family == "mixed":                                  # without the memory: ADMM on more solves
        assert sum(i == 0 for i in ia) > sum(i == 0 for i in ib)


def test_start_memory_recalls_the_nearest_earlier_start():
    from verifier.memory import StartMemory

    mem = StartMemory(capacity=2, horizon=5)
    assert mem.recall("k", 1.0, 0.1) is None
    mem.remember("k", 0.5, "a")
    mem.remember("k", 0.7, "b")
    assert mem.recall("k", 0.8, 0.1) == ("b", 1)          # fewest steps before
    assert mem.recall("k", 0.6, 0.1) == ("a", 1)          # a later start never serves an earlier one
    assert mem.recall("k", 1.3, 0.1) is None              # 6 steps: beyond the horizon
    assert mem.recall("other", 0.8, 0.1) is None
    mem.remember("k", 0.7, "b2")                          # same start: replaced
    mem.remember("k", 0.9, "c")                           # capacity 2: "a" goes
    assert mem.recall("k", 0.7, 0.1) == ("b2", 0) and mem.recall("k", 0.6, 0.1) is None
