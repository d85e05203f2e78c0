"""Bad input never raises out of the public API and never yields a verified trajectory."""

import math
from dataclasses import replace

import numpy as np
import pytest

from verifier import EgoState, ObjClass, Obstacle, Scene, Trajectory, Verifier

from tests.scenes import ego_from, lane_trajectory, road


@pytest.fixture(scope="module")
def setup():
    m = road("straight_2lane_shoulder")
    intended = lane_trajectory(m.lanes["right"], 40.0, 10.0, 0.0)
    return m, Verifier(m), intended


def traj(n, x0=40.0, v=10.0):
    t = 0.1 * np.arange(n)
    return Trajectory(0.0, 0.1, x0 + v * t, np.zeros(n), np.zeros(n), np.full(n, v), np.zeros(n), np.zeros(n))


def car(**kw):
    base = dict(obj_id=1, obj_class=ObjClass.CAR, t=0.0, x=90.0, y=0.0, yaw=0.0, v=5.0, length=4.5, width=2.0)
    base.update(kw)
    return Obstacle(**base)


def cases(intended):
    ego = ego_from(intended)
    nan_traj = Trajectory(0.0, 0.1, intended.x, intended.y, intended.yaw, np.r_[np.nan, intended.v[1:]],
                          intended.a, intended.kappa)
    return {
        "nan ego": Scene(EgoState(0.0, math.nan, 0.0, 0.0, 10.0), (), intended),
        "inf ego speed": Scene(EgoState(0.0, 40.0, 0.0, 0.0, math.inf), (), intended),
        "nan obstacle": Scene(ego, (car(v=math.nan),), intended),
        "negative size": Scene(ego, (car(length=-4.5),), intended),
        "zero width": Scene(ego, (car(width=0.0),), intended),
        "nan in trajectory": Scene(ego, (), nan_traj),
        "empty trajectory": Scene(ego, (), traj(0)),
        "one-point trajectory": Scene(ego, (), traj(1)),
        "unequal arrays": Scene(ego, (), Trajectory(0.0, 0.1, np.zeros(5), np.zeros(4), np.zeros(5), np.zeros(5),
                                                    np.zeros(5), np.zeros(5))),
        "negative dt": Scene(ego, (), Trajectory(0.0, -0.1, intended.x, intended.y, intended.yaw, intended.v,
                                                 intended.a, intended.kappa)),
        "backward trajectory": Scene(ego, (), traj(20, v=-3.0)),
        "obstacle off the map": Scene(ego, (car(x=5000.0, y=5000.0),), intended),
        "ego off the road": Scene(EgoState(0.0, 40.0, 30.0, 0.0, 10.0), (),
                                  Trajectory(0.0, 0.1, 40 + np.arange(20.0), np.full(20, 30.0), np.zeros(20),
                                             np.full(20, 10.0), np.zeros(20), np.zeros(20))),
        "ego wrong way": Scene(EgoState(0.0, 100.0, 0.0, math.pi, 10.0), (),
                               Trajectory(0.0, 0.1, 100 - np.arange(20.0), np.zeros(20), np.full(20, math.pi),
                                          np.full(20, 10.0), np.zeros(20), np.zeros(20))),
        "trajectory not at ego": Scene(EgoState(0.0, 10.0, 0.0, 0.0, 10.0), (), intended),
        "obstacle from the future": Scene(ego, (car(t=5.0),), intended),
        "not a scene": "scene",
        "no trajectory": Scene(ego, (), None),
    }


@pytest.mark.parametrize("name", list(cases(traj(2)).keys()))
def test_bad_input_is_not_verified_with_a_reason(setup, name):
    _, verifier, intended = setup
    scene = cases(intended)[name]
    verdict = verifier.verify(scene)            # must not raise
    assert not verdict.verified
    assert verdict.trajectory is None
    assert isinstance(verdict.reason, str) and len(verdict.reason) > 10


def test_good_input_still_verified_after_bad(setup):
    _, verifier, intended = setup
    for scene in cases(intended).values():
        verifier.verify(scene)
    ok = verifier.verify(Scene(ego_from(intended), (), intended))
    assert ok.verified and ok.failsafe_start_index == len(intended) - 1


@pytest.mark.parametrize("field, delta, word", [("x", 0.8, "m off"), ("v", -0.8, "speed"),
                                                ("yaw", 0.08, "heading")])
def test_intended_trajectory_must_start_at_the_measured_ego_state(setup, field, delta, word):
    """Sec. III: the intended trajectory is executed from the ego's real state. Off by more than a start
    tolerance (position, speed, heading) it is refused with the reason; within the tolerance it is verified."""
    _, verifier, intended = setup
    fp = verifier.params.failsafe
    tol = {"x": fp.start_tolerance_pos, "v": fp.start_tolerance_speed, "yaw": fp.start_tolerance_yaw}[field]
    assert abs(delta) > tol
    base = ego_from(intended)
    off = Scene(replace(base, **{field: getattr(base, field) - delta}), (), intended)
    v = verifier.verify(off)
    assert not v.verified and "does not start at the ego state" in v.reason and word in v.reason
    near = Scene(replace(base, **{field: getattr(base, field) - math.copysign(0.8 * tol, delta)}), (), intended)
    assert verifier.verify(near).verified
