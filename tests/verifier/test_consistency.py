"""An intended trajectory is verified only if all its fields describe one motion within the vehicle's limits:
the fields the vehicle is commanded from (acceleration, curvature) cannot differ from the positions that
are checked against the occupancies."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from verifier import Params, Scene, Trajectory, Verifier
from verifier.consistency import first_inconsistency
from tests.scenes import ego_from, lane_trajectory, road


@pytest.fixture(scope="module")
def straight():
    m = road("straight_2lane_shoulder")
    return m, Verifier(m)


def _with(tr: Trajectory, **fields) -> Trajectory:
    arrays = {k: getattr(tr, k).copy() for k in ("x", "y", "yaw", "v", "a", "kappa")}
    arrays.update(fields)
    return Trajectory(tr.t0, tr.dt, **arrays)


def test_forged_fields_of_the_issue_are_refused_naming_the_point(straight):
    """Positions braking at -2 m/s^2, fields saying +8 m/s^2 and 0.2 1/m: not verified."""
    m, v = straight
    tr = lane_trajectory(m.lanes["right"], 40.0, 10.0, -2.0)
    forged = _with(tr, a=np.full(len(tr), 8.0), kappa=np.full(len(tr), 0.2))
    verdict = v.verify(Scene(ego_from(tr), (), forged))
    assert not verdict.verified and verdict.trajectory is None
    assert "acceleration implied by the speeds over the step from point 0 to 1" in verdict.reason
    assert v.verify(Scene(ego_from(tr), (), tr)).verified


def test_a_braking_command_on_a_plan_still_moving_is_refused(straight):
    """Creeping at a constant 0.3 m/s with -3.3 m/s^2 in the acceleration field is not at rest: refused
    (the vehicle would be commanded to brake along positions that do not). Braking to a stop and holding
    the brake at rest are consistent."""
    m, v = straight
    n = 51
    x = 40.0 + 0.3 * 0.1 * np.arange(n)
    creep = Trajectory(0.0, 0.1, x, np.full(n, -1.75), np.zeros(n), np.full(n, 0.3), np.full(n, -3.3), np.zeros(n))
    bad = first_inconsistency(creep, Params().vehicle, Params().failsafe)
    assert bad is not None and bad.quantity == "acceleration implied by the speeds" and bad.index == 0
    speed = np.maximum(2.0 - 3.0 * 0.1 * np.arange(n), 0.0)
    pos = 40.0 + np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * 0.1)]
    stop = Trajectory(0.0, 0.1, pos, np.full(n, -1.75), np.zeros(n), speed, np.full(n, -3.0), np.zeros(n))
    assert first_inconsistency(stop, Params().vehicle, Params().failsafe) is None


@pytest.mark.parametrize("field, index, delta, quantity", [
    ("a", 20, 1.5, "acceleration implied by the speeds over the step from point 20 to 21"),
    ("kappa", 30, 0.02, "heading change implied by the curvature over the step from point 30 to 31"),
    ("v", 12, 1.0, "acceleration implied by the speeds over the step from point 11 to 12"),
    ("yaw", 25, 0.05, "over the step from point 24 to 25"),
])
def test_one_inconsistent_point_is_named(straight, field, index, delta, quantity):
    m, v = straight
    tr = lane_trajectory(m.lanes["right"], 40.0, 12.0, -1.0)
    arr = getattr(tr, field).copy()
    arr[index:] += delta                      # from this point on the field disagrees with the others
    bad = _with(tr, **{field: arr})
    verdict = v.verify(Scene(ego_from(tr), (), bad))
    assert not verdict.verified
    assert quantity in verdict.reason, verdict.reason


def test_beyond_the_friction_circle_is_refused(straight):
    m, v = straight
    n = 51
    t = 0.1 * np.arange(n)
    speed, kappa = 15.0, 0.05                 # 11.25 m/s^2 of lateral acceleration
    yaw = kappa * speed * t
    x = 40.0 + np.r_[0.0, np.cumsum(speed * 0.1 * np.cos(0.5 * (yaw[1:] + yaw[:-1])))]
    y = np.r_[0.0, np.cumsum(speed * 0.1 * np.sin(0.5 * (yaw[1:] + yaw[:-1])))]
    tr = Trajectory(0.0, 0.1, x, y, yaw, np.full(n, speed), np.zeros(n), np.full(n, kappa))
    verdict = v.verify(Scene(ego_from(tr), (), tr))
    assert not verdict.verified and "friction circle" in verdict.reason


def _quantised(tr: Trajectory) -> Trajectory:
    """As the CAN signals carry it (IntendedTrajPoint resolutions)."""
    q = lambda a, r: np.round(np.asarray(a) / r) * r          # noqa: E731
    return Trajectory(tr.t0, tr.dt, q(tr.x, 1e-3), q(tr.y, 1e-3), q(tr.yaw, 1e-4), q(tr.v, 0.01), q(tr.a, 1e-3),
                      q(tr.kappa, 1e-5))


@st.composite
def planned(draw):
    """A kinematic-model trajectory from piecewise-constant acceleration and curvature (any convention of
    which sample holds the step's input), within the vehicle's limits."""
    n = 51
    v0 = draw(st.floats(0.0, 25.0))
    pieces = draw(st.lists(st.tuples(st.floats(-7.0, 2.5), st.floats(-0.03, 0.03)), min_size=1, max_size=5))
    forward = draw(st.booleans())
    x = y = yaw = 0.0
    v = v0
    rows = []
    for i in range(n):
        a_cmd, k_cmd = pieces[min(i * len(pieces) // n, len(pieces) - 1)]
        if v <= 0.0 and a_cmd < 0:
            a_cmd = 0.0
        lat_max = math.sqrt(max(7.5 ** 2 - a_cmd ** 2, 0.0))        # inside the friction circle
        if v * v * abs(k_cmd) > lat_max:
            k_cmd = math.copysign(lat_max / max(v * v, 1e-6), k_cmd)
        rows.append([x, y, yaw, v, a_cmd, k_cmd])
        v_new = max(v + a_cmd * 0.1, 0.0)
        ds = 0.5 * (v + v_new) * 0.1
        x += ds * math.cos(yaw + 0.5 * k_cmd * ds)
        y += ds * math.sin(yaw + 0.5 * k_cmd * ds)
        yaw += k_cmd * ds
        v = v_new
    r = np.array(rows)
    a, k = r[:, 4], r[:, 5]
    if not forward:                           # the step's input stored at its end instead
        a, k = np.r_[a[:1], a[:-1]], np.r_[k[:1], k[:-1]]
    return Trajectory(0.0, 0.1, r[:, 0], r[:, 1], r[:, 2], r[:, 3], a, k)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(planned(), st.floats(0.0, 0.099))
def test_consistent_trajectories_pass_after_can_rounding_and_resampling(tr, offset):
    from gateway.snapshot import from_time

    p = Params()
    assert first_inconsistency(tr, p.vehicle, p.failsafe) is None
    shifted = from_time(_quantised(tr), tr.t0 + offset, 0.1)
    assert first_inconsistency(shifted, p.vehicle, p.failsafe) is None


def test_a_stop_and_start_within_one_resampled_step_is_consistent():
    """Braking at 5.5 m/s^2 to a stop and starting again at 1 m/s^2 at once: resampled 62.5 ms later, one step
    holds the stop and the start, its commands interpolating the two; it is the same motion, accepted. Held
    at a creep with the same braking command it is refused (the braking test above)."""
    from gateway.snapshot import from_time

    n = 51
    v = np.r_[np.maximum(1.2 - 5.5 * 0.1 * np.arange(4), 0.0), 0.1 * np.arange(1, n - 3)]
    a = np.r_[np.full(4, -5.5), np.full(n - 4, 1.0)]
    x = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * 0.1)]
    tr = Trajectory(0.0, 0.1, x, np.zeros(n), np.zeros(n), v, a, np.zeros(n))
    p = Params()
    assert first_inconsistency(tr, p.vehicle, p.failsafe) is None
    shifted = from_time(_quantised(tr), 0.0625, 0.1)
    assert first_inconsistency(shifted, p.vehicle, p.failsafe) is None
