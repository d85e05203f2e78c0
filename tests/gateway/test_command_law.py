"""GatewayCommand is derived from the verified trajectory, whose fields describe its positions: whatever
fields a planner sends, no command requests an acceleration or curvature that differs from the verified
states at the look-ahead by more than the command law's feedback bounds (property test through CAN)."""

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from verifier import Trajectory

from .harness import Loop

N = 51


def _kinematic(x, y, yaw, v, pieces) -> Trajectory:
    """A consistent plan from (x, y, yaw, v): piecewise-constant acceleration and curvature."""
    rows = []
    for i in range(N):
        a_cmd, k_cmd = pieces[min(i * len(pieces) // N, len(pieces) - 1)]
        if v <= 0.0 and a_cmd < 0:
            a_cmd = 0.0
        rows.append([x, y, yaw, v, a_cmd, k_cmd])
        v_new = max(v + a_cmd * 0.1, 0.0)
        ds = 0.5 * (v + v_new) * 0.1
        x += ds * math.cos(yaw + 0.5 * k_cmd * ds)
        y += ds * math.sin(yaw + 0.5 * k_cmd * ds)
        yaw += k_cmd * ds
        v = v_new
    r = np.array(rows)
    return Trajectory(0.0, 0.1, *(r[:, j] for j in range(6)))


def _forged(tr: Trajectory, forgeries) -> Trajectory:
    a, k = tr.a.copy(), tr.kappa.copy()
    for index, da, dk in forgeries:
        a[index:] = np.clip(a[index:] + da, -20.0, 20.0)
        k[index:] = np.clip(k[index:] + dk, -0.3, 0.3)
    return Trajectory(tr.t0, tr.dt, tr.x, tr.y, tr.yaw, tr.v, a, k)


def _fields_describe_positions(tr: Trajectory, window: int = 10) -> None:
    """Independently of the verifier's checks: over every 1 s window of the intended part (the fields a
    planner sent; the fail-safe part is the QPs' own motion) the speed change the positions show equals the
    integral of the acceleration field, and the heading change the integral of the curvature field over
    the distance (within the CAN resolution and the stated kinematic tolerances)."""
    dx, dy = np.diff(tr.x), np.diff(tr.y)
    ds = np.hypot(dx, dy)
    speed = ds / tr.dt                                       # mean speed of each step
    heading = np.unwrap(np.arctan2(dy, dx))
    a_int = np.r_[0.0, np.cumsum(0.5 * (tr.a[1:] + tr.a[:-1]) * tr.dt)]
    k_int = np.r_[0.0, np.cumsum(0.5 * (tr.kappa[1:] + tr.kappa[:-1]) * ds)]
    for i in range(0, len(ds) - window):
        j = i + window
        assert abs((speed[j] - speed[i]) - (a_int[j] - a_int[i])) <= 1.2 + 0.3 * window * tr.dt, (i, "accel")
        if ds[i] > 0.5 and ds[j] > 0.5:
            assert abs((heading[j] - heading[i]) - (k_int[j] - k_int[i])) <= 0.06, (i, "curvature")


@settings(max_examples=16, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(4.0, 14.0),
       st.lists(st.tuples(st.floats(-4.0, 2.0), st.floats(-0.01, 0.01)), min_size=1, max_size=3),
       st.lists(st.tuples(st.integers(0, N - 1), st.floats(-10.0, 10.0), st.floats(-0.2, 0.2)), max_size=2),
       st.sampled_from([("straight_2lane_shoulder", "right"), ("urban_crossing", "east_in")]))
def test_no_command_differs_from_the_verified_states(v0, pieces, forgeries, where):
    def planner(loop):
        veh = loop.vehicle
        tr = _kinematic(veh.x, veh.y, veh.yaw, veh.v, pieces)
        return _forged(tr, forgeries)

    lp = Loop(v0=v0, planner=planner, map_name=where[0], lane=where[1])
    law = lp.gw.law
    checked = 0
    try:
        for _ in range(16):
            t = lp.t
            c = lp.cycle()
            act = lp.gw.active
            if act is None or int(c["Mode"]) == 0 or t > act.end_time():
                continue
            a_ref = act.traj.value_at("a", t + law.accel_lookahead)
            at_rest = act.traj.value_at("v", t + law.accel_lookahead) < 0.05
            if at_rest and abs(c["AccelRequest"] - law.hold_accel) < 2e-3:
                continue                                  # verified at rest: the law's brake hold (command.py)
            k_ref = act.traj.value_at("kappa", t + law.curvature_lookahead)
            assert abs(c["AccelRequest"] - a_ref) <= law.feedback_accel_max + 2e-3
            assert abs(c["CurvatureRequest"] - k_ref) <= law.feedback_curvature_max + 2e-5
            _fields_describe_positions(act.traj.slice(0, act.failsafe_start + 1))
            checked += 1
        if not forgeries:
            assert checked > 0, "a consistent plan within the limits is verified and commanded"
    finally:
        lp.close()
