"""Beyond the sensor range (Scene.sensor_range) the road may hold a standing vehicle in every lane and, in
lanes coming towards the ego, one entering at the legal top speed: no verified trajectory reaches there."""

import math

import numpy as np
import pytest

from verifier import Scene, Verifier
from tests.scenes import ego_from, lane_trajectory, road
from verifier.unseen import unseen_road_users


@pytest.mark.parametrize("range_m", [40.0, 60.0, 100.0, 150.0])
def test_no_verified_trajectory_reaches_past_the_sensor_range(range_m):
    m = road("straight_2lane_shoulder")
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["right"], 40.0, 16.0, 0.0)
    verdict = v.verify(Scene(ego_from(plan), (), plan, sensor_range=range_m))
    assert verdict.verified, verdict.reason
    tr = verdict.trajectory
    front = tr.x + np.cos(tr.yaw) * (v.params.vehicle.length - v.params.vehicle.rear_overhang)
    assert front.max() < plan.x[0] + range_m
    # and it ends where braking (the safe set's control law) still stops before the limit (eq. 4)
    fp = v.params.failsafe
    assert front[-1] + tr.v[-1] ** 2 / (2 * abs(v.params.vehicle.a_lon_min)) + tr.v[-1] * fp.delta_brake \
        < plan.x[0] + range_m
    unlimited = v.verify(Scene(ego_from(plan), (), plan))
    assert unlimited.trajectory.x.max() > plan.x[0] + min(range_m, 100.0)    # without it: on at speed


def test_phantoms_stand_where_lanes_leave_the_range_and_come_in_where_they_enter():
    m = road("urban_crossing")
    lane = m.lanes["east_in"]
    x, y = (float(c) for c in lane.frame.to_cartesian(50.0, 0.0))
    own = frozenset({"east_in", "east_mid", "east_out"})
    ph = unseen_road_users(m, x, y, 0.0, 40.0, own, 0.2)
    standing = {p.lane_id for p in ph if p.v_max == 0.0}
    entering = {p.lane_id: p for p in ph if p.v_max > 0.0}
    assert "east_in" in standing or "east_mid" in standing          # the ego's own lane goes on beyond 40 m
    assert not own & set(entering)                                  # traffic on its own lanes: follower rules
    assert entering, "the oncoming lanes enter the circle"
    for p in entering.values():
        f = m.lanes[p.lane_id].frame
        px, py = (float(c) for c in f.to_cartesian(p.s, 0.0))
        assert math.hypot(px - x, py - y) == pytest.approx(40.0, abs=1e-3)
        assert p.v_max == pytest.approx(1.2 * m.lanes[p.lane_id].speed_limit)
    assert unseen_road_users(m, x, y, 0.0, math.inf, own, 0.2) == ()


def test_an_oncoming_phantom_blocks_a_left_turn_across_its_lane():
    """At the crossing, traffic on the crossing road beyond a short range may come in at its top speed: the
    verified trajectory does not enter the crossing lanes where such a vehicle could be."""
    m = road("urban_crossing")
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["east_in"], 60.0, 10.0, 0.0)
    short = v.verify(Scene(ego_from(plan), (), plan, sensor_range=35.0))
    full = v.verify(Scene(ego_from(plan), (), plan))
    assert full.verified
    assert short.verified
    assert short.failsafe_start_index < full.failsafe_start_index or short.trajectory.x.max() < full.trajectory.x.max()
