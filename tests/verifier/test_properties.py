"""Property tests over random scenes (hypothesis).

For every verified verdict: the fail-safe part satisfies its dynamics and bounds, starts at the
time-to-react state, ends at standstill or in the invariably safe set, and the whole verified trajectory
is collision-free against the occupancies by the INDEPENDENT polygon check. An intended trajectory that
the independent check finds collision-free and that ends at standstill is verified in full.
"""

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from verifier import ObjClass, Obstacle, Scene, Verifier
from verifier.actuation import executed
from verifier.safe_distance import ego_braking_distance

from .independent import collisions, violation
from tests.scenes import ego_from, lane_trajectory, road

MAPS = {"straight_2lane_shoulder": ("right", "left"), "curved_3lane": ("lane0", "lane1", "lane2")}
_VERIFIERS = {}


def verifier(name):
    if name not in _VERIFIERS:
        _VERIFIERS[name] = Verifier(road(name))
    return _VERIFIERS[name]


@st.composite
def scenes(draw, stopping=False):
    name = draw(st.sampled_from(sorted(MAPS)))
    m = verifier(name).road
    lanes = MAPS[name]
    ego_lane = m.lanes[draw(st.sampled_from(lanes))]
    s0 = draw(st.floats(10.0, 60.0))
    v0 = draw(st.floats(0.0, 16.0))
    if stopping:
        accel = -draw(st.floats(2.5, 5.0))
    else:
        accel = draw(st.floats(-3.0, 3.0))
    intended = lane_trajectory(ego_lane, s0, v0, accel, duration=draw(st.sampled_from([3.0, 5.0])),
                               v_max=ego_lane.speed_limit)
    obstacles = []
    for i in range(draw(st.integers(0, 5))):
        kind = draw(st.sampled_from(["car", "car", "static", "pedestrian"]))
        lane = m.lanes[draw(st.sampled_from(lanes))]
        s = min(s0 + draw(st.floats(12.0, 160.0)), lane.length - 5.0)
        d = draw(st.floats(-0.5, 0.5))
        x, y = lane.frame.to_cartesian(s, d)
        yaw = float(lane.frame.heading_at(s))
        if kind == "car":
            obstacles.append(Obstacle(i, ObjClass.CAR, 0.0, float(x), float(y), yaw + draw(st.floats(-0.1, 0.1)),
                                      draw(st.floats(0.0, lane.speed_limit)), 4.5, 1.9))
        elif kind == "static":
            obstacles.append(Obstacle(i, ObjClass.STATIC, 0.0, float(x), float(y), yaw, 0.0, 4.0, 1.8))
        else:
            side = draw(st.sampled_from([-1.0, 1.0]))
            px, py = lane.frame.to_cartesian(s, side * (0.5 * lane.width + 1.5))
            obstacles.append(Obstacle(i, ObjClass.PEDESTRIAN, 0.0, float(px), float(py),
                                      yaw - side * math.pi / 2, draw(st.floats(0.0, 1.5)), 0.5, 0.5))
    return name, Scene(ego_from(intended), tuple(obstacles), intended)


def check_failsafe(v: Verifier, verdict, scene):
    vp, fp = v.params.vehicle, v.params.failsafe
    tol = 2 * fp.residual_tolerance
    fs = verdict.failsafe
    tr = fs.trajectory
    k = verdict.failsafe_start_index
    # starts at the time-to-react state of the intended trajectory as the vehicle executes it (a creep
    # slower than the vehicle's rest threshold is held still)
    intended = executed(scene.intended.resampled(fp.dt), scene.ego, vp)
    assert tr.t0 == pytest.approx(intended.t0 + k * fp.dt)
    for key in ("x", "y", "v"):
        assert getattr(tr, key)[0] == pytest.approx(getattr(intended, key)[k], abs=1e-6)
    assert verdict.trajectory.x[k] == pytest.approx(tr.x[0])
    # bounds
    assert np.all(tr.v >= -tol) and np.all(tr.v <= vp.v_max + tol)
    assert np.all(tr.a >= vp.a_lon_min - tol) and np.all(tr.a <= vp.a_lon_max + tol)
    assert np.all(np.abs(tr.kappa) <= vp.kappa_max + 1e-3)
    lat = np.abs(tr.v ** 2 * tr.kappa)
    assert np.all(np.hypot(np.minimum(tr.a, 0), lat) <= vp.a_max + 0.1)     # friction circle (eq. 17)
    # dynamics: each step's change lies between the rates at its ends (continuous, monotone within a step)
    ds, dv = np.diff(fs.s), np.diff(tr.v)
    lo_v, hi_v = np.minimum(tr.v[:-1], tr.v[1:]) * fp.dt, np.maximum(tr.v[:-1], tr.v[1:]) * fp.dt
    assert np.all(ds >= lo_v - tol) and np.all(ds <= hi_v + tol)
    lo_a, hi_a = np.minimum(tr.a[:-1], tr.a[1:]) * fp.dt, np.maximum(tr.a[:-1], tr.a[1:]) * fp.dt
    assert np.all(dv >= lo_a - tol) and np.all(dv <= hi_a + tol)
    if fs.qp_optimal:
        assert np.all(np.abs(np.diff(tr.a)) <= vp.jerk_max * fp.dt + tol)
    # the path: consecutive points a step's travel apart
    step = np.hypot(np.diff(tr.x), np.diff(tr.y))
    assert np.all(np.abs(step - ds) <= 0.05 + 0.05 * ds)
    # ends at standstill or inside the invariably safe set (exact safe distance to every box ahead that
    # touches the final footprint's lateral extent, at the last interval)
    if tr.v[-1] > 0.05:
        occ = v.full_occupancy()
        kN = k + fp.steps - 1
        sl = occ.interval(kN, kN + 1)
        psi = tr.yaw[-1] - v.last_route.frame.heading_at(fs.s[-1])
        circles = fs.d[-1] + np.array([0.0, 0.5, 1.0]) * vp.wheelbase * psi
        r = vp.circle_radius
        # the footprint's front corner at its final heading to the path
        front = fs.s[-1] + (vp.length - vp.rear_overhang) * math.cos(psi) + 0.5 * vp.width * abs(math.sin(psi))
        touch = (occ.d_lo[sl] - r < circles.max()) & (occ.d_hi[sl] + r > circles.min())
        ahead = occ.s_hi[sl] >= fs.s[-1] - r
        rows = np.nonzero(touch & ahead & ~occ.follow[sl])[0]
        bound = min([v.last_route.lane_spans[-1][2]] + [float(occ.s_stop[sl][j]) for j in rows])
        D = float(ego_braking_distance(tr.v[-1], abs(vp.a_lon_min), fp.delta_brake))
        assert front + D <= bound + tol


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_verified_trajectories_are_safe(case):
    name, scene = case
    v = verifier(name)
    verdict = v.verify(scene)
    if not verdict.verified:
        assert verdict.trajectory is None and verdict.reason
        return
    check_failsafe(v, verdict, scene)
    found = violation(v, verdict, scene)
    assert found is None, f"{name}: {found.describe()} ({verdict.failsafe.maneuver})"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scenes(stopping=True))
def test_safe_stopping_intended_trajectory_is_verified_in_full(case):
    name, scene = case
    v = verifier(name)
    intended = scene.intended
    assume(intended.v[-1] < 0.05)                       # ends at standstill: invariably safe
    verdict = v.verify(scene)
    occ = v.full_occupancy()
    assume(occ is not None)
    # collision-free by the independent check, for the footprint that the verifier's three circles cover
    # (the circles stick out 0.55 m ahead and behind and 0.3 m aside: a stop closer than that to an
    # obstacle is rightly cut, the method being conservative)
    vp = v.params.vehicle
    cover = replace(vp, length=vp.wheelbase + 2 * vp.circle_radius, width=2 * vp.circle_radius)
    assert cover.center_offset == pytest.approx(vp.center_offset)
    hits = collisions(intended, occ, v.last_route.frame, cover, occ.t0, occ.dt)
    assume(hits == [])
    # the standstill must also stay clear until the end of the prediction (nothing may reach it), by the
    # margin the verifier keeps from every box under full braking (failsafe.precheck_margin: a stop that
    # close is rightly cut; hypothesis found one 0.3 m short of the pedestrian's reach at the last step)
    last = intended.slice(len(intended) - 2, len(intended))
    still = type(last)(last.t0, occ.dt * (occ.steps - len(intended) + 1), last.x, last.y, last.yaw,
                       np.zeros(2), np.zeros(2), np.zeros(2))
    clear = replace(cover, length=cover.length + 2 * v.params.failsafe.precheck_margin)
    assume(collisions(still, occ, v.last_route.frame, clear, occ.t0, occ.dt, substeps=20) == [])
    assert verdict.verified, verdict.reason
    assert verdict.failsafe_start_index == len(intended) - 1
