"""Maps as they come from real data: the loader accepts only maps the verifier can use, repairing sharp
corners and joints (and saying so); the verification band is a local property of the road, neither of
how densely the centerline was drawn nor of the sharpest turn elsewhere on the route."""

import math

import numpy as np

from verifier import CurvilinearFrame, Scene, Verifier, parse_road_map
from tests.scenes import ego_from, lane_trajectory


def _doc(*lanes):
    return {"format": "fsgw-road-map", "version": 1, "name": "m",
            "lanes": [dict({"width": 3.5, "speed_limit": 15.0}, **ln) for ln in lanes]}


def joint_map(degrees: float):
    a = [[float(x), 0.0] for x in np.arange(0, 101, 2.0)]
    th = math.radians(degrees)
    b = [[100 + r * math.cos(th), r * math.sin(th)] for r in np.arange(0, 101, 2.0)]
    return parse_road_map(_doc({"id": "a", "centerline": a, "successors": ["b"]}, {"id": "b", "centerline": b}))


def test_a_sharp_joint_between_lanes_is_rounded_and_reported():
    m = joint_map(38.0)
    assert any("'a' -> 'b'" in r and "38 degrees" in r for r in m.repairs)
    v = Verifier(m)
    assert v.prepare() >= 1                                  # no route fails to build
    plan = lane_trajectory(m.lanes["a"], 60.0, 10.0, 0.0)
    verdict = v.verify(Scene(ego_from(plan), (), plan))
    assert verdict.verified, verdict.reason
    frame = v.routes.route(("a", "b")).frame
    assert np.abs(frame.kappa_vertex).max() < 0.1            # rounded to a drivable radius (~15 m)


def test_a_sharp_corner_within_a_lane_is_rounded():
    pts = [[float(x), 0.0] for x in range(0, 51, 5)] + [[50.0 + 5 * k, 5.0 * k] for k in range(1, 11)]
    m = parse_road_map(_doc({"id": "a", "centerline": pts}))
    assert any("corner" in r for r in m.repairs)
    assert m.lanes["a"].frame.rounded_corners == 1


def test_the_band_does_not_depend_on_the_point_spacing():
    coarse = CurvilinearFrame(np.c_[np.arange(0, 200, 1.0), np.zeros(200)])
    fine = CurvilinearFrame(np.c_[np.arange(0, 200, 0.002), np.zeros(100000)])
    assert coarse.band == fine.band == 25.0
    s, d, ok = fine.to_curvilinear(np.array([100.0]), np.array([10.0]))
    assert ok[0] and abs(d[0] - 10.0) < 1e-9


def test_the_band_is_local_to_the_roads_geometry():
    """A tight turn at the far end narrows the band there, not at the start."""
    straight = [[float(x), 0.0] for x in range(0, 301, 2)]
    arc = [[300 + 10 * math.sin(t), 10 - 10 * math.cos(t)] for t in np.linspace(0.05, math.pi / 2, 20)]
    f = CurvilinearFrame(np.array(straight + arc))
    assert f.seg_band[0] == 25.0 and f.seg_band[-1] < 6.0
    s, d, ok = f.to_curvilinear(np.array([50.0]), np.array([12.0]))
    assert ok[0] and abs(d[0] - 12.0) < 1e-6


def test_no_braking_left_on_a_tight_curve_is_a_reason_not_an_internal_error():
    """At speed before a tight curve the friction circle leaves no braking along the road: the braking
    fail-safe is not tried (once a ZeroDivisionError in its precheck, 'internal error')."""
    pts = [[float(x), 0.0] for x in range(0, 101, 2)]
    pts += [[100 + 12 * math.sin(t), 12 - 12 * math.cos(t)] for t in np.linspace(0.1, math.pi, 30)]
    m = parse_road_map(_doc({"id": "a", "centerline": pts}))
    plan = lane_trajectory(m.lanes["a"], 20.0, 14.0, 0.0, duration=3.0)
    verdict = Verifier(m).verify(Scene(ego_from(plan), (), plan))
    assert "internal error" not in verdict.reason
