"""Followers (Sec. V-C): a vehicle behind the ego in its lane keeps its distance, also one that is still on
the lane before the ego's route begins and comes along its lane into the ego's, and one behind the ego in
the next lane while the ego's footprint reaches into that lane."""

from __future__ import annotations

import numpy as np
import pytest

from verifier import ObjClass, Obstacle, Scene, Verifier
from gateway.independent import IndependentCheck
from tests.scenes import ego_from, lane_trajectory, road
from verifier.road import parse_road_map


def lanes_in_series(split: float = 100.0, end: float = 500.0):
    """One straight lane drawn as two lanes in a row: ``up`` (x in [0, split]) continued by ``down``."""
    def line(x0, x1):
        return [[x, -1.75] for x in np.linspace(x0, x1, 30).tolist()]

    lanes = [{"id": "up", "centerline": line(0.0, split), "width": 3.5, "speed_limit": 25.0, "successors": ["down"]},
             {"id": "down", "centerline": line(split, end), "width": 3.5, "speed_limit": 25.0, "successors": []}]
    return parse_road_map({"format": "fsgw-road-map", "version": 1, "name": "series", "lanes": lanes},
                          source="lanes_in_series")


def car(obj_id: int, x: float, v: float = 0.0, cls: ObjClass = ObjClass.STATIC) -> Obstacle:
    """A car on the lane's centre line heading along it."""
    return Obstacle(obj_id=obj_id, obj_class=cls, t=0.0, x=x, y=-1.75, yaw=0.0, v=v, length=4.5, width=1.8)


@pytest.mark.parametrize("gap", [30.0, 50.0, 70.0, 90.0])
def test_a_vehicle_coming_from_the_lane_before_the_route_is_a_follower(gap):
    """It enters the route's first lane only after the ego has to brake for a stopped car ahead: braking
    from the early starts must not treat its boxes at the route's start (behind the ego) as a leader's."""
    m = lanes_in_series()
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["down"], 10.0, 15.0, 0.0)
    ego = ego_from(plan)
    stopped = car(8, 150.0)
    behind = car(7, float(plan.x[0]) - gap, v=15.0, cls=ObjClass.CAR)
    assert behind.x < 100.0                      # still on the lane before the ego's route
    alone = v.verify(Scene(ego, (stopped,), plan))
    assert alone.verified and alone.time_to_react < 2.0, alone.reason
    verdict = v.verify(Scene(ego, (behind, stopped), plan))
    assert verdict.verified, verdict.reason
    assert verdict.time_to_react == pytest.approx(alone.time_to_react)


def test_a_vehicle_on_the_lane_before_the_route_still_counts_once_ahead():
    """The same lane layout with the ego behind the split: the vehicle ahead of it on the next lane is a
    leader, and braking to stay behind it bounds the verified trajectory."""
    m = lanes_in_series()
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["up"], 40.0, 15.0, 0.0)
    ego = ego_from(plan)
    ahead = car(8, 140.0)
    verdict = v.verify(Scene(ego, (ahead,), plan))
    assert verdict.verified, verdict.reason
    front = verdict.trajectory.x + v.params.vehicle.length - v.params.vehicle.rear_overhang
    assert front.max() < ahead.x - 0.5 * ahead.length


@pytest.mark.parametrize("gap", [10.0, 20.0])
def test_a_faster_car_behind_in_the_lane_the_ego_reaches_into_is_a_follower_there(gap):
    """The ego 0.9 m left of its lane's centre (its side 0.15 m over the line into the left lane); a car
    ``gap`` behind in that lane, 5 m/s faster. In a lane the ego is in, that car is behind it: it may only be
    ahead of the ego by rule 2, like the same car when the ego keeps to its lane's centre, so the verdict is
    the same; the gateway's independent check (its own reading of the rules) accepts the trajectory."""
    m = road("straight_2lane_shoulder")
    v = Verifier(m)
    verdicts = {}
    for offset in (0.0, 0.9):
        plan = lane_trajectory(m.lanes["right"], 40.0, 11.0, 0.0, offset=offset)
        scene = Scene(ego_from(plan), (Obstacle(obj_id=7, obj_class=ObjClass.CAR, t=0.0, x=float(plan.x[0]) - gap,
                                                y=3.5, yaw=0.0, v=16.0, length=4.5, width=1.8),), plan)
        verdicts[offset] = verdict = v.verify(scene)
        assert verdict.verified, verdict.reason
        occ = v.full_occupancy()
        left = occ.cut_in & (occ.d_hi > 3.0)             # its boxes in the left lane: a changer's there
        assert left.any() == (offset > 0)
        assert IndependentCheck(m, v.params).check(verdict.trajectory, occ, v.last_route.frame, scene) is None
    assert verdicts[0.9].time_to_react == pytest.approx(verdicts[0.0].time_to_react)


def test_a_car_beside_the_ego_in_its_lane_is_no_follower():
    """Two cars side by side in one lane (as recorded traffic has them): the other's centre 2 m behind the
    ego's rear axle, its front beside the ego. It is not wholly behind the ego, so it is a leader (rule
    FOLLOWER: a follower is first seen wholly behind): none of its rows is a follower's, wherever its least
    position lies; 10 m further back it is behind, and its rows in the ego's lane are rule 2's."""
    m = road("straight_2lane_shoulder")
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["right"], 40.0, 15.5, 0.0, offset=0.9)
    for back, follower in ((2.0, False), (12.0, True)):
        other = Obstacle(obj_id=7, obj_class=ObjClass.CAR, t=0.0, x=float(plan.x[0]) - back, y=-0.95, yaw=0.0,
                         v=17.2, length=5.2, width=1.65)
        v.verify(Scene(ego_from(plan), (other,), plan))
        occ = v.full_occupancy()
        mine = occ.obs == 0
        in_lane = mine & (occ.d_hi > -1.0) & (occ.d_hi < 2.5)          # its boxes in the ego's lane
        assert in_lane.any()
        assert occ.follow[mine].any() == follower                     # beside: not even in the shoulder
        assert occ.cut_in[in_lane].all() == follower
