"""The verifier checks what the vehicle executes of a plan (its actuators' lags from the measured state), so a
plan that starts braking now is verified, as the vehicle will brake, and never refused for it."""

from dataclasses import replace

import numpy as np
import pytest

from gateway.command import ActiveTrajectory, CommandLaw, sample_command
from hil_sim.vehicle import VehicleModel
from verifier import Params, Scene, Verifier
from verifier.actuation import executed
from tests.scenes import ego_from, lane_trajectory, road


@pytest.fixture(scope="module")
def straight():
    m = road("straight_2lane_shoulder")
    return m, Verifier(m)


def _track(verified, ego, params, seconds):
    """The simulated vehicle (first-order lags of hil_sim) commanded by the gateway's command law along
    ``verified``: its positions every 0.1 s."""
    law = CommandLaw(brake_accel=params.vehicle.a_lon_min)
    veh = VehicleModel(ego.x, ego.y, ego.yaw, ego.v, a=ego.a, kappa=ego.kappa, tau_a=params.vehicle.accel_lag,
                       tau_k=params.vehicle.curvature_lag)
    act = ActiveTrajectory(verified, len(verified), 1, verified.t0)
    out = []
    t = verified.t0
    for k in range(int(round(seconds / 0.01))):
        if k % 10 == 0:
            out.append((veh.x, veh.y, veh.v))
        if k % 5 == 0:
            cmd = sample_command(act, t, (veh.x, veh.y, veh.yaw, veh.v), law)
        veh.step(cmd.accel, cmd.curvature, 0.01, substeps=2)
        t += 0.01
    return np.array(out)


def test_emergency_brake_from_a_vehicle_not_braking_is_verified_as_executed(straight):
    m, v = straight
    plan = lane_trajectory(m.lanes["right"], 40.0, 12.0, -6.0)
    ego = replace(ego_from(plan), a=0.0)            # the vehicle does not brake yet
    verdict = v.verify(Scene(ego, (), plan))
    assert verdict.verified, verdict.reason
    tr = verdict.trajectory
    tau = v.params.vehicle.accel_lag
    assert tr.a[0] == pytest.approx(0.0)                                     # from the measured acceleration
    assert tr.a[3] == pytest.approx(-6.0 * (1 - np.exp(-0.3 / tau)), abs=1e-6)
    plan_stop = plan.x[-1]
    stop = tr.x[np.argmax(tr.v <= 0.0)]
    assert stop - plan_stop == pytest.approx(6.0 * tau * (2.0 - tau), abs=0.15)   # dv = 0.9 m/s for ~2 s
    # the lagged vehicle commanded along the verified trajectory stops where the verifier said, not where
    # the plan said
    sim = _track(tr, ego, v.params, 4.0)
    assert abs(sim[-1, 0] - stop) < 0.25 < abs(sim[-1, 0] - plan_stop)
    n = min(len(sim), len(tr))
    assert np.max(np.hypot(sim[:n, 0] - tr.x[:n], sim[:n, 1] - tr.y[:n])) < 0.3


def test_without_lags_and_from_the_plans_own_state_the_executed_motion_is_the_plan(straight):
    m, v = straight
    plan = lane_trajectory(m.lanes["right"], 40.0, 12.0, -2.0)
    p = replace(Params().vehicle, accel_lag=0.0, curvature_lag=0.0)
    ex = executed(plan, replace(ego_from(plan), a=3.0, kappa=0.01), p)
    assert np.allclose(ex.x[1:], plan.x[1:]) and np.allclose(ex.a[1:], plan.a[1:])
    ex = executed(plan, ego_from(plan), Params().vehicle)
    for key in ("x", "y", "yaw", "v", "a", "kappa"):
        assert np.allclose(getattr(ex, key), getattr(plan, key), atol=1e-9), key


def test_a_curvature_step_is_executed_late(straight):
    """A plan that steers now from a vehicle driving straight: the executed curvature follows with the
    steering lag, so the vehicle turns less than planned at first (its heading lags behind the plan's)."""
    m, v = straight
    plan = lane_trajectory(m.lanes["right"], 40.0, 10.0, 0.0)
    n = len(plan)
    kappa = np.full(n, 0.01)
    yaw = np.r_[0.0, np.cumsum(0.01 * 10.0 * 0.1 * np.ones(n - 1))]
    x = 40.0 + np.r_[0.0, np.cumsum(1.0 * np.cos(0.5 * (yaw[1:] + yaw[:-1])))]
    y = np.r_[0.0, np.cumsum(1.0 * np.sin(0.5 * (yaw[1:] + yaw[:-1])))]
    turn = replace(plan, x=x, y=y, yaw=yaw, kappa=kappa)
    ex = executed(turn, replace(ego_from(turn), kappa=0.0), v.params.vehicle)
    assert ex.kappa[0] == pytest.approx(0.0) and ex.kappa[-1] == pytest.approx(0.01, abs=1e-6)
    lag_heading = 10.0 * 0.01 * v.params.vehicle.curvature_lag                 # v * dkappa * tau
    assert ex.yaw[-1] - turn.yaw[-1] == pytest.approx(-lag_heading, rel=0.05)
    assert ex.y[-1] < turn.y[-1] - 0.5 * lag_heading * 40.0


def test_a_brake_held_at_rest_does_not_move_the_vehicle():
    """A plan at rest holding -3.3 m/s^2 from a vehicle at rest measuring 0 m/s^2: the brake's lagged onset
    does not speed the vehicle up (the executed speed and position stay put)."""
    from verifier import EgoState, Trajectory

    n = 51
    plan = Trajectory(0.0, 0.1, np.full(n, 40.0), np.full(n, -1.75), np.zeros(n), np.zeros(n), np.full(n, -3.3),
                      np.zeros(n))
    ex = executed(plan, EgoState(0.0, 40.0, -1.75, 0.0, 0.0, 0.0, 0.0), Params().vehicle)
    assert np.all(ex.v == 0.0) and np.allclose(ex.x, 40.0)
