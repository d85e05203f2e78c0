"""Routes built on first use or ahead of it: the verdict is the same whenever a route is built, the routes
kept stay within the capacity (the one in use kept), start-up and prebuilding stay within their budgets."""

from __future__ import annotations

import numpy as np

from verifier import ObjClass, Obstacle, Scene, Verifier
from verifier.budget import ModelledBudget
from tests.scenes import ego_from, grid_town, lane_trajectory

NONE_LEFT = ModelledBudget(0.0)


def _scene(m, lane_id: str, s0: float = 10.0) -> Scene:
    lane = m.lanes[lane_id]
    plan = lane_trajectory(lane, s0, 10.0, 0.0, v_max=lane.speed_limit)
    cross = m.lanes["v1_0_n"]
    x, y = cross.frame.to_cartesian(70.0, 0.0)
    car = Obstacle(1, ObjClass.CAR, 0.0, float(x), float(y), float(cross.frame.heading_at(70.0)), 10.0, 4.5, 1.9)
    return Scene(ego_from(plan), (car,), plan)


def _same(a, b) -> None:
    assert (a.verified, a.failsafe_start_index, a.reason) == (b.verified, b.failsafe_start_index, b.reason)
    if a.trajectory is not None:
        assert np.array_equal(a.trajectory.x, b.trajectory.x) and np.array_equal(a.trajectory.v, b.trajectory.v)


def test_a_route_built_on_first_use_gives_the_verdict_of_one_built_at_start_up():
    m = grid_town(4)
    eager, lazy = Verifier(m), Verifier(m)
    assert eager.prepare() >= len(m.lanes)
    assert lazy.prepare(budget=NONE_LEFT) == 0 and len(lazy.routes) == 0
    for lane_id in ("h1_0_e", "v2_1_n", "h2_2_w"):
        scene = _scene(m, lane_id)
        _same(eager.verify(scene), lazy.verify(scene))
    assert 1 <= len(lazy.routes) <= 6                    # only the routes the trajectories took


def test_the_routes_kept_stay_within_the_capacity_and_the_one_in_use_is_kept():
    m = grid_town(4)
    v = Verifier(m)
    v.routes.capacity = 3
    v.prepare()
    assert len(v.routes) == 3                            # start-up stops at the capacity
    scene = _scene(m, "h1_0_e")
    first = v.verify(scene)
    in_use = v.last_route.chain
    for lane_id in ("v2_1_n", "h2_2_w", "v0_1_s", "h0_1_e"):
        v.prebuild(*_xyyaw(m, lane_id), budget=ModelledBudget(1.0))    # builds (and evicts) freely
        v.routes.choose(scene.intended, v.last_route)                   # the route in use, touched by a cycle
        assert len(v.routes) <= 3
        assert v.routes.built(in_use)
    _same(first, v.verify(scene))


def _xyyaw(m, lane_id: str) -> tuple[float, float, float]:
    f = m.lanes[lane_id].frame
    x, y = f.to_cartesian(20.0, 0.0)
    return float(x), float(y), float(f.heading_at(20.0))


def test_prebuild_builds_the_routes_near_the_ego_so_that_its_next_verifications_build_none():
    m = grid_town(5)
    v = Verifier(m)
    v.prepare(budget=NONE_LEFT)
    assert v.prebuild(*_xyyaw(m, "h1_0_e"), budget=NONE_LEFT) == 0           # no budget: nothing built
    n = v.prebuild(*_xyyaw(m, "h1_0_e"), budget=ModelledBudget(1.0))
    assert n >= 2                                                          # its lane's and the neighbour's
    assert v.routes.built(m.chains_from("h1_0_e", v.routes.length)[0])
    before = len(v.routes)
    for lane_id, s0 in (("h1_0_e", 10.0), ("h1_0_e", 40.0)):
        v.verify(_scene(m, lane_id, s0))
    assert len(v.routes) == before                                         # no verification built a route
    assert v.prebuild(*_xyyaw(m, "h1_0_e"), budget=ModelledBudget(1.0)) == 0     # all built already
