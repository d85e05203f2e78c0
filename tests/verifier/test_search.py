"""The time-to-react search's braking bisection with a hint from the previous cycle (verifier/search.py)."""

from __future__ import annotations

import dataclasses

import pytest

from verifier import Params, Verifier, load_road_map, sample_map_path
from verifier.budget import UNLIMITED


@dataclasses.dataclass
class Ctx:
    budget: object = UNLIMITED
    t0: float = 0.0
    dt: float = 0.1


def searcher(boundary: int):
    """A verifier whose braking test holds exactly for starts <= boundary (monotone), and whose full plan
    succeeds wherever braking does; evasion never helps. Counts the braking tests."""
    v = Verifier(load_road_map(sample_map_path("straight_2lane_shoulder")),
                 dataclasses.replace(Params(), failsafe=dataclasses.replace(Params().failsafe, max_evasive_probes=0)))
    calls = []

    def brake_feasible(ctx, k):
        calls.append(k)
        return k <= boundary

    v.planner.brake_feasible = brake_feasible
    cache = {}

    def attempt(k, evasive_only=False):
        out = (("fs", k), "") if (k <= boundary and not evasive_only) else (None, "no")
        cache[(k, evasive_only)] = out
        return out

    return v, calls, cache, attempt


@pytest.mark.parametrize("boundary", [1, 2, 7, 19, 30, 48])
@pytest.mark.parametrize("hint", [None, 1, 5, 7, 8, 25, 49])
def test_hinted_search_finds_the_bisection_boundary(boundary, hint):
    k_min, k_max = 1, 50
    v, calls, cache, attempt = searcher(boundary)
    v.ttr_search.brake_hint = hint
    fs, k, _ = v.ttr_search.search(Ctx(), lambda k: k, attempt, cache, k_min, k_max)
    assert (fs, k) == (("fs", boundary), boundary)
    assert v.ttr_search.brake_hint == boundary                   # the next cycle's guess
    if hint == boundary:
        assert len(calls) == 2                         # unchanged boundary: two braking tests
    if hint is None:
        assert len(calls) <= 7                         # plain bisection over 50 starts


def test_no_braking_start_at_all():
    v, calls, cache, attempt = searcher(0)             # infeasible from k_min on
    v.ttr_search.brake_hint = 12
    fs, k, _ = v.ttr_search.search(Ctx(), lambda k: k, attempt, cache, 1, 50)
    assert fs is None and k == -1
    assert v.ttr_search.brake_hint is None
