"""Braking beside traffic in narrow lanes: with a small heading the footprint beside each circle centre is
nearly as narrow as the vehicle (VehicleParams.lateral_extent), so an ego off its lane's centre, but inside
the lane, still brakes in it while cars may be anywhere in the lanes on both sides."""

from __future__ import annotations

import math

import numpy as np
import pytest

from verifier import ObjClass, Obstacle, Params, Scene, Verifier
from verifier.failsafe.body import body_at
from tests.scenes import ego_from, lane_trajectory
from verifier.road import parse_road_map

WIDTH = 3.4         # [m] lanes as narrow as on recorded freeways


def three_lanes():
    def lane(lid, y, left, right):
        return {"id": lid, "centerline": [[x, y] for x in np.linspace(0.0, 600.0, 40).tolist()], "width": WIDTH,
                "speed_limit": 30.0, "left": left, "right": right, "successors": []}

    lanes = [lane("r", -WIDTH, "m", None), lane("m", 0.0, "l", "r"), lane("l", WIDTH, None, "m")]
    return parse_road_map({"format": "fsgw-road-map", "version": 1, "name": "three", "lanes": lanes},
                          source="three_lanes")


def test_the_footprint_beside_a_circle_is_the_vehicle_at_small_headings():
    vp = Params().vehicle
    assert vp.lateral_extent(0.0) == pytest.approx(0.5 * vp.width)
    assert vp.lateral_extent(0.12) == pytest.approx(0.5 * vp.width + vp.section_half_length * math.sin(0.12))
    assert vp.lateral_extent(math.pi) == vp.circle_radius       # never wider than the circle
    # the footprint's corners at heading psi lie within the extent beside the circle centres
    for psi in (0.0, 0.05, 0.12, 0.3):
        u = np.array([-vp.rear_overhang, vp.length - vp.rear_overhang])
        w = np.array([-0.5, 0.5]) * vp.width
        lat = (u[:, None] * math.sin(psi) + w[None, :] * math.cos(psi)).ravel()
        centres = np.array([0.0, 0.5 * vp.wheelbase, vp.wheelbase]) * math.sin(psi)
        nearest = np.min(np.abs(lat[:, None] - centres[None, :]), axis=1)
        assert np.all(nearest <= vp.lateral_extent(psi) + 1e-9)


@pytest.mark.parametrize("cap", [0.0, 0.12, 0.35, 0.5 * math.pi])
def test_each_part_of_the_footprint_lies_within_its_span_along_the_path(cap):
    """Body.behind / Body.ahead: every point of each circle's part at every heading up to the cap lies within
    them, the extremes are reached (tight), and no part reaches beyond its circle."""
    vp = Params().vehicle
    off = np.array([0.0, 0.5 * vp.wheelbase, vp.wheelbase])
    body = body_at(vp, off, cap)
    h, hw = vp.section_half_length, 0.5 * vp.width
    u = np.linspace(-h, h, 21)[:, None] + np.zeros((1, 2))          # a part's edge points (along, across)
    w = np.zeros((21, 1)) + np.array([-hw, hw])[None, :]
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for psi in np.linspace(-cap, cap, 201):
        for i, o in enumerate(off):
            along = (o + u) * math.cos(psi) - w * math.sin(psi)
            lo[i], hi[i] = min(lo[i], along.min()), max(hi[i], along.max())
    assert np.all(body.behind <= lo + 1e-9) and np.all(body.ahead >= hi - 1e-9)
    circles = np.minimum(off + vp.circle_radius, body.ahead)
    assert np.allclose(body.ahead, np.minimum(hi, circles), atol=2e-3)
    assert body.ahead[-1] == pytest.approx(min(hi[-1], vp.wheelbase + vp.circle_radius), abs=2e-3)


def test_a_car_beside_the_body_is_not_a_collision_of_the_circles():
    """The intended part is checked with the footprint's parts at their known headings: a car 0.2 m beside
    the body (inside the circles' 0.3 m overreach) does not cut the intended trajectory."""
    m = three_lanes()
    plan = lane_trajectory(m.lanes["m"], 100.0, 20.0, 0.0, offset=0.7)
    beside = (Obstacle(obj_id=1, obj_class=ObjClass.CAR, t=0.0, x=float(plan.x[0]) + 1.0, y=0.7 + 1.0 + 0.2 + 0.9,
                       yaw=0.0, v=20.0, length=4.5, width=1.8),)
    verdict = Verifier(m).verify(Scene(ego_from(plan), beside, plan))
    assert verdict.failure is None or verdict.failure.name != "COLLISION", verdict.reason


@pytest.mark.parametrize("offset", [-0.55, 0.45, 0.55])
def test_braking_off_centre_between_cars_in_both_neighbouring_lanes(offset):
    m = three_lanes()
    v = Verifier(m)
    plan = lane_trajectory(m.lanes["m"], 100.0, 20.0, 0.0, offset=offset)
    ego = ego_from(plan)
    beside = tuple(Obstacle(obj_id=i, obj_class=ObjClass.CAR, t=0.0, x=float(plan.x[0]) + dx, y=y, yaw=0.0, v=20.0,
                            length=4.5, width=1.8)
                   for i, (dx, y) in enumerate(((2.0, WIDTH), (-1.0, -WIDTH), (25.0, WIDTH), (30.0, -WIDTH))))
    verdict = v.verify(Scene(ego, beside, plan))
    assert verdict.verified, verdict.reason
    # independent of the circles: the executed footprint stays inside the middle lane (cars beside may
    # be anywhere in theirs)
    vp = v.params.vehicle
    tr = verdict.trajectory
    u = np.array([-vp.rear_overhang, vp.length - vp.rear_overhang])
    w = np.array([-0.5, 0.5]) * vp.width
    ys = (tr.y[:, None, None] + u[None, :, None] * np.sin(tr.yaw)[:, None, None]
          + w[None, None, :] * np.cos(tr.yaw)[:, None, None])
    assert np.all(np.abs(ys) < 0.5 * WIDTH - v.params.prediction.frame_margin)
