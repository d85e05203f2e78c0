"""Rule BESIDE (verifier/assumptions.py): a car in the next lane whose side is over the lane line beside the
ego goes no deeper into the ego's lane, so it is no leader the ego must stay behind; its occupancy still
holds it where it is (checked against its footprint geometrically, not by the verifier's reasoning), and
one seen moving into the ego's lane is a leader again."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely import intersects

from verifier import ObjClass, Obstacle, Scene, Verifier
from tests.scenes import ego_from, lane_trajectory, road
from tests.verifier.independent import footprint

WIDTH = 1.8
V = 15.0
EDGE = 1.75          # the line between the ego's (right) lane and the left one


def beside(over: float, x: float, yaw: float = 0.0) -> Obstacle:
    """A car in the left lane whose right side is ``over`` metres past the line, at the ego's speed."""
    return Obstacle(obj_id=7, obj_class=ObjClass.CAR, t=0.0, x=x, y=EDGE - over + 0.5 * WIDTH, yaw=yaw, v=V,
                    length=4.5, width=WIDTH)


def scene(over: float, yaw: float = 0.0):
    m = road("straight_2lane_shoulder")
    plan = lane_trajectory(m.lanes["right"], 40.0, V, 0.0)
    return m, Scene(ego_from(plan), (beside(over, float(plan.x[0]) + 2.0, yaw),), plan)


@pytest.mark.parametrize("over", [0.1, 0.3])
def test_a_car_over_the_line_beside_the_ego_is_not_a_leader(over):
    m, sc = scene(over)
    verdict = Verifier(m).verify(sc)
    assert verdict.verified, verdict.reason
    inside_its_lane = Verifier(m).verify(scene(-0.5)[1])
    assert verdict.time_to_react == pytest.approx(inside_its_lane.time_to_react), verdict.reason


def test_a_car_seen_moving_into_the_ego_lane_beside_it_is_a_leader():
    """0.1 m over the line, heading into the ego's lane at 15 m/s (1.5 m/s across): the rule is dropped."""
    m, sc = scene(0.1, yaw=-0.1)
    assert V * math.sin(0.1) > Verifier(m).params.prediction.beside_lateral_speed
    moving = Verifier(m).verify(sc)
    held = Verifier(m).verify(scene(0.1)[1])
    assert not moving.verified or moving.time_to_react < held.time_to_react


@pytest.mark.parametrize("over", [0.1, 0.3])
def test_the_occupancy_holds_the_car_at_its_depth(over):
    """Every corner of its footprint, keeping its depth plus the rule's tolerance, lies in one of its boxes
    at both ends of every step."""
    m, sc = scene(over)
    ver = Verifier(m)
    assert ver.verify(sc).verified
    occ, frame = ver.full_occupancy(), ver.last_route.frame
    deepest = over + ver.params.prediction.beside_tolerance - 1e-3
    car, dt = sc.obstacles[0], ver.params.failsafe.dt
    mine = occ.obs == list(occ.obstacle_ids).index(car.obj_id)
    for k in range(int(round(2.0 / dt))):
        rows = np.flatnonzero(mine & (occ.step == k))
        assert rows.size, f"no box at step {k}"
        for t in (k * dt, (k + 1) * dt):
            xs = car.x + V * t + 0.5 * car.length * np.array([-1, 1, 1, -1])
            ys = EDGE - deepest + np.array([0.0, 0.0, WIDTH, WIDTH])
            s, d, _ = frame.to_curvilinear(xs, ys)
            inside = ((occ.s_lo[rows, None] <= s) & (s <= occ.s_hi[rows, None])
                      & (occ.d_lo[rows, None] <= d) & (d <= occ.d_hi[rows, None]))
            assert inside.any(axis=0).all(), f"t = {t:.2f} s: a corner outside every box"


@pytest.mark.parametrize("over", [0.1, 0.3])
def test_the_verified_motion_keeps_clear_of_the_car_at_its_depth(over):
    m, sc = scene(over)
    ver = Verifier(m)
    verdict = ver.verify(sc)
    assert verdict.verified, verdict.reason
    deepest = over + ver.params.prediction.beside_tolerance - 1e-3
    car, vp, tr = sc.obstacles[0], ver.params.vehicle, verdict.trajectory
    for k in range(len(tr.x)):
        t = k * tr.dt
        other = footprint(car.x + V * t, EDGE - deepest + 0.5 * WIDTH, 0.0, car.length, WIDTH, 0.5 * car.length)
        ego = footprint(float(tr.x[k]), float(tr.y[k]), float(tr.yaw[k]), vp.length, vp.width, vp.rear_overhang)
        assert not intersects(ego, other), f"t = {t:.1f} s"


def test_an_ego_standing_beside_a_held_car_is_not_held_behind_it():
    """The horizon's end, the ego standing where the car beside may stop (its least stop position lies
    between the ego's rear and front circles): only the circles whose sections reach that position must
    clear the car's band, since it never comes back (no reversing); one of those inside the band is refused."""
    from verifier.failsafe.body import body_at
    from verifier.failsafe.context import FailSafeStart, PlanningContext

    m, sc = scene(0.3)
    ver = Verifier(m)
    assert ver.verify(sc).verified
    occ, route = ver.last_occupancy, ver.last_route
    planner, N = ver.planner, ver.planner.N
    car = list(occ.obstacle_ids).index(sc.obstacles[0].obj_id)
    last = (occ.obs == car) & (occ.step == N - 1) & (occ.d_lo > 0.5)         # its own lane's row
    assert last.sum() == 1
    s_stop, d_lo = float(occ.s_stop[last][0]), float(occ.d_lo[last][0])
    ego_lane, neigh, road_lo, road_hi = ver.routes.corridors(route, float(route.frame.to_curvilinear(
        np.array([sc.ego.x]), np.array([sc.ego.y]))[0][0]))
    ctx = PlanningContext(route.frame, occ, ego_lane, neigh, road_lo, road_hi, route.lane_spans[-1][2], 0.0, 0.1)
    probe = FailSafeStart(k0=0, s=0.0, d=0.0, psi=0.0, v=V, a=0.0, j=0.0, kappa=0.0, kappa_dot=0.0)
    travel = float(planner.emergency_braking(probe).s[-1])
    x0 = FailSafeStart(k0=0, s=s_stop - 1.0 - travel, d=0.0, psi=0.0, v=V, a=0.0, j=0.0, kappa=0.0, kappa_dot=0.0)
    lon = planner.emergency_braking(x0)
    assert lon.v[-1] == 0.0
    h = ver.params.vehicle.section_half_length
    circles = lon.s[-1] + planner.lat.offsets
    assert circles[0] + h < s_stop <= circles[1] + h                      # the rear section stops short of it
    body = body_at(ver.params.vehicle, planner.lat.offsets, 0.05)
    into = d_lo - body.across + 0.2                                       # a circle reaching 0.2 m into its band
    clear = d_lo - body.across - 0.2
    assert planner.terminal_postcheck(ctx, x0, lon, np.array([into, clear, clear]), -8.0, body) == ""
    assert "invariably safe set" in planner.terminal_postcheck(ctx, x0, lon, np.array([clear, into, clear]), -8.0,
                                                               body)
