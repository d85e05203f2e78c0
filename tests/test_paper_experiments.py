"""The three driving experiments of Pek & Althoff (T-RO 2021, Sec. VI-A..C) with asserted outcomes.

Each also runs the independent polygon check of the verified trajectory against the occupancies.
"""

import numpy as np
import pytest

from verifier import Maneuver, Terminal, Verifier

from .timing import unhurried
from .verifier.independent import violation
from tests.scenes import cut_in_scene, pedestrian_scene, static_obstacle_scene


def run(scene_fn):
    road, scene = scene_fn()
    v = Verifier(road, unhurried())
    verdict = v.verify(scene)
    return v, scene, verdict


def lateral_acc(traj):
    return np.abs(traj.v ** 2 * traj.kappa)


def assert_independently_safe(v, verdict, scene):
    found = violation(v, verdict, scene)
    assert found is None, found.describe()


def test_a_static_obstacle_brake_to_stop_in_front():
    v, scene, verdict = run(static_obstacle_scene)
    assert verdict.verified, verdict.reason
    n = len(scene.intended)
    # the malicious (accelerating) intended trajectory is cut: it runs into the obstacle
    assert 0 < verdict.failsafe_start_index < n - 1
    fs = verdict.failsafe
    assert fs.maneuver == Maneuver.BRAKE and fs.target_lane == "east_in"
    tr = fs.trajectory
    assert tr.v[-1] < 0.05                                   # standstill
    front = tr.x[-1] + v.params.vehicle.length - v.params.vehicle.rear_overhang
    obstacle_rear = 60.0 - 2.0
    assert 0.0 < obstacle_rear - front < 3.0                 # directly in front of the obstacle (< 3 m)
    assert np.all(np.abs(tr.y + 1.75) < 0.05)                # stays in its lane
    assert tr.a.min() >= v.params.vehicle.a_lon_min - 1e-6
    # the intended part that is kept accelerates, as the planner wanted
    kept = verdict.trajectory.slice(0, verdict.failsafe_start_index + 1)
    assert np.allclose(kept.x, scene.intended.x[:len(kept)])
    assert kept.v[-1] > scene.intended.v[0] + 1.0
    assert_independently_safe(v, verdict, scene)


def test_b_cut_in_swerve_to_the_shoulder():
    v, scene, verdict = run(cut_in_scene)
    assert verdict.verified, verdict.reason
    fs = verdict.failsafe
    assert fs.maneuver == Maneuver.EVADE_RIGHT and fs.target_lane == "shoulder"
    assert verdict.failsafe_start_index < len(scene.intended) - 1
    tr = fs.trajectory
    # ends inside the shoulder (centre y = -3.5, 3.5 m wide), aligned with it
    assert abs(tr.y[-1] + 3.5) <= 0.5 * (3.5 - v.params.vehicle.width) + 1e-6     # body inside the shoulder
    assert abs(tr.yaw[-1]) < 0.03
    assert np.max(lateral_acc(tr)) <= v.params.vehicle.a_max + 0.05
    assert fs.terminal in (Terminal.STANDSTILL, Terminal.SAFE_DISTANCE)
    assert_independently_safe(v, verdict, scene)


def test_c_pedestrian_swerve_to_the_left_lane():
    v, scene, verdict = run(pedestrian_scene)
    assert verdict.verified, verdict.reason
    fs = verdict.failsafe
    assert fs.maneuver == Maneuver.EVADE_LEFT and fs.target_lane == "left"
    tr = fs.trajectory
    assert abs(tr.y[-1] - 3.5) < 0.75                    # in the left lane (centre 3.5, 3.5 m wide)
    assert tr.x[-1] > 66.0 + 5.0                          # past the pedestrian
    peak = float(np.max(lateral_acc(tr)))
    # lateral acceleration within the friction limit, combined with the longitudinal one (eq. 17)
    assert peak <= v.params.vehicle.a_max + 0.05
    assert np.all(np.hypot(tr.a, lateral_acc(tr)) <= v.params.vehicle.a_max + 0.1)
    assert peak > 1.0                                     # it really swerves
    assert_independently_safe(v, verdict, scene)


@pytest.mark.parametrize("scene_fn", [static_obstacle_scene, cut_in_scene, pedestrian_scene])
def test_experiments_are_repeatable(scene_fn):
    """Same scene twice on one verifier (warm QPs): same decision."""
    road, scene = scene_fn()
    v = Verifier(road, unhurried())
    a, b = v.verify(scene), v.verify(scene)
    assert a.verified and b.verified
    assert a.failsafe.maneuver == b.failsafe.maneuver
    assert abs(a.time_to_react - b.time_to_react) <= 0.2 + 1e-9
