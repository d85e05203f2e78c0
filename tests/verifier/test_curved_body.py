"""On a curved road a straight body leaves the flat model of its position across the road (d + x sin psi):
its points x ahead of the rear axle lie another CurvilinearFrame.drift(s, x) across (-kappa x^2 / 2 on an arc,
4.8 cm at the front corner on a 150 m radius). The verifier's lateral bounds take it in; the fail-safe
trajectory is judged by the gateway's independent check (footprint polygons against the occupancy)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from verifier import ObjClass, Obstacle, Scene, Trajectory, Verifier
from verifier.frame import CurvilinearFrame
from tests.scenes import ego_from, road
from tests.verifier.independent import violation


def arc(radius: float, length: float = 200.0) -> CurvilinearFrame:
    phi = np.linspace(0.0, length / radius, 400)
    return CurvilinearFrame(np.c_[radius * np.sin(phi), radius * (1.0 - np.cos(phi))])


@pytest.mark.parametrize("radius", [50.0, 150.0, -150.0])
def test_drift_is_where_a_point_along_the_tangent_lies_across_the_path(radius):
    frame = arc(abs(radius)) if radius > 0 else CurvilinearFrame(arc(-radius).points * [1.0, -1.0])
    s0, x = 60.0, np.array([-0.75, 0.0, 1.5, 3.75])
    px, py = frame.to_cartesian(np.array([s0]), np.array([0.0]))
    th = float(frame.heading_at(np.array([s0]))[0])
    _, d, _ = frame.to_curvilinear(px + x * math.cos(th), py + x * math.sin(th))
    assert np.allclose(frame.drift(s0, x), d, atol=2e-3)              # the frame's own projection
    assert np.allclose(frame.drift(s0, x), -x * x / (2 * radius), atol=2e-3)


def creeping_towards_a_standing_car(d0: float, psi0: float):
    """A planner that drives straight on from a standstill in the middle lane of a 147 m left curve, ``d0``
    off the lane's centre, its heading ``psi0`` right of the lane's, a car standing in the right lane 6 m
    ahead."""
    m = road("curved_3lane")
    mid, right = m.lanes["lane1"].frame, m.lanes["lane0"].frame
    s0 = 126.0
    x0, y0 = mid.to_cartesian(np.array([s0]), np.array([d0]))
    yaw = float(mid.heading_at(np.array([s0]))[0]) - psi0
    t = np.arange(50) * 0.1
    v = 0.15 + 2.9 * t
    u = 0.15 * t + 1.45 * t * t
    plan = Trajectory(t0=0.0, dt=0.1, x=x0[0] + u * math.cos(yaw), y=y0[0] + u * math.sin(yaw),
                      yaw=np.full(t.size, yaw), v=v, a=np.full(t.size, 2.9), kappa=np.zeros(t.size))
    sr, _, _ = right.to_curvilinear(x0, y0)
    cx, cy = right.to_cartesian(sr + 6.3, np.array([0.0]))
    car = Obstacle(obj_id=4, obj_class=ObjClass.CAR, t=0.0, x=float(cx[0]), y=float(cy[0]),
                   yaw=float(right.heading_at(sr + 6.3)[0]), v=0.0, length=4.5, width=1.9)
    ego = replace(ego_from(plan), v=0.0, a=0.1)
    return m, Scene(ego, (car,), plan)


def test_the_braking_body_on_a_curve_keeps_clear_of_a_car_beside():
    """Over starts nearer the right lane and turned further towards it: whatever is verified keeps clear."""
    verified = 0
    for d0 in (-0.1, -0.2, -0.3):
        for psi0 in (0.02, 0.05, 0.08):
            m, sc = creeping_towards_a_standing_car(d0, psi0)
            ver = Verifier(m)
            verdict = ver.verify(sc)
            if verdict.verified:
                verified += 1
                assert violation(ver, verdict, sc) is None, (d0, psi0)
    assert verified >= 6


@pytest.mark.parametrize("radius", [50.0, 150.0, -150.0])
@pytest.mark.parametrize("d", [-3.0, 0.0, 3.0])
def test_a_tangential_offset_beside_a_curve_lands_within_its_arc_bounds(radius, d):
    """body.along_the_arc: a point d beside the path moved x along the path's tangent lands between the lower
    and upper arc bounds for kappa d (the footprint's spans along a curved path), the inner side further."""
    from verifier.failsafe.body import along_the_arc

    frame = arc(abs(radius)) if radius > 0 else CurvilinearFrame(arc(-radius).points * [1.0, -1.0])
    s0, x = 60.0, np.array([-1.0, -0.75, 0.75, 2.25, 3.88])
    px, py = frame.to_cartesian(np.array([s0]), np.array([d]))
    th = float(frame.heading_at(np.array([s0]))[0])
    s, _, _ = frame.to_curvilinear(px + x * math.cos(th), py + x * math.sin(th))
    kd = abs(d / radius)
    lo, hi = along_the_arc(x, kd, upper=False), along_the_arc(x, kd, upper=True)
    assert np.all(s - s0 >= lo - 0.01) and np.all(s - s0 <= hi + 0.01)      # third order: under 1 cm here
    if d * radius > 0:                                        # the inner side: longer than the tangent
        assert np.all(np.abs(s - s0) > np.abs(x) * (1.0 + 0.5 * kd))
