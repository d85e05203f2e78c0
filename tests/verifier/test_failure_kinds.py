"""Verdict.failure names why a verification did not verify, as a type the gateway acts on (a solver or
internal failure raises SOLVER_FAILURE; a refused input does not)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from verifier import Failure, ObjClass, Obstacle, Scene, Verifier
from tests.scenes import ego_from, lane_trajectory, road

from .test_budget import CallBudget


def scene_with(*obstacles, v0: float = 15.0):
    m = road("straight_2lane_shoulder")
    plan = lane_trajectory(m.lanes["right"], 40.0, v0, 0.0)
    return m, Scene(ego_from(plan), tuple(obstacles), plan)


def stopped_car(x: float, y: float = -1.75) -> Obstacle:
    return Obstacle(obj_id=1, obj_class=ObjClass.STATIC, t=0.0, x=x, y=y, yaw=0.0, v=0.0, length=4.5, width=1.8)


def test_each_way_of_not_verifying_has_its_kind():
    m, clear = scene_with()
    v = Verifier(m)
    assert v.verify(clear).failure is None
    x0 = float(clear.intended.x[0])
    assert v.verify(scene_with(stopped_car(x0 + 6.0))[1]).failure is Failure.COLLISION
    # centred in the lane 7.5 m ahead of the front: no stop in time, no room beside it
    assert v.verify(scene_with(stopped_car(x0 + 14.0, y=0.0))[1]).failure is Failure.NO_FAILSAFE
    off = replace(clear, ego=replace(clear.ego, x=clear.ego.x + 5.0))
    assert v.verify(off).failure is Failure.INPUT
    bad = replace(clear, intended=replace(clear.intended, v=np.full(len(clear.intended), np.nan)))
    assert v.verify(bad).failure is Failure.INPUT
    assert v.verify(replace(clear, obstacles=None)).failure is Failure.INTERNAL
    assert v.verify(clear, budget=CallBudget(0)).failure is Failure.BUDGET
