"""What the vehicle will execute of an intended trajectory: its actuators' first-order lags from the measured
state (``VehicleParams.accel_lag``, ``curvature_lag``).

The vehicle's acceleration cannot jump to the plan's: with a lag tau it approaches it as
a(t) = a_plan(t) + (a_measured - a_plan(0)) exp(-t / tau), and likewise the curvature. The verifier checks
this executed motion, not the plan: a plan that starts braking now is verified as the vehicle will brake
(later, so further), instead of being refused or trusted. The difference to the plan is integrated along
the plan's own path (speed offset, arc-length offset, heading and lateral offset from the curvature lag),
so the result stays on the plan's geometry where the lags have no effect.
"""

from __future__ import annotations

import numpy as np

from .model import EgoState, Trajectory
from .params import VehicleParams

AT_REST = 0.005         # [m/s] a plan at or below this speed (and not accelerating) holds the vehicle still
MIN_STOP_DECEL = 1.0    # [m/s^2] at least this deceleration brings a late vehicle to rest behind a stopped plan


def executed(plan: Trajectory, ego: EgoState, vehicle: VehicleParams) -> Trajectory:
    """The motion the vehicle performs when commanded ``plan`` from the measured ``ego`` state."""
    t = plan.dt * np.arange(len(plan))
    decay_a = _decay(t, vehicle.accel_lag)
    da0 = float(ego.a) - float(plan.a[0])
    a = plan.a + da0 * decay_a
    v = plan.v + da0 * _integral_of_decay(t, vehicle.accel_lag)
    v, a = _come_to_rest(plan, t, v, a)
    dk0 = float(ego.kappa) - float(plan.kappa[0])
    kappa = plan.kappa + dk0 * _decay(t, vehicle.curvature_lag)
    # heading offset: the curvature difference's exact integral per step, times the step's mean speed
    dpsi = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(dk0 * _integral_of_decay(t, vehicle.curvature_lag)))]
    dd = _cumtrapz(v * np.sin(dpsi), plan.dt)
    arc = np.maximum.accumulate(_arc_length(plan) + _cumtrapz(v - np.maximum(plan.v, 0.0), plan.dt))
    x, y, yaw = _along_path(plan, arc)
    return Trajectory(plan.t0, plan.dt, x - dd * np.sin(yaw), y + dd * np.cos(yaw), yaw + dpsi, v, a, kappa)


def _decay(t: np.ndarray, tau: float) -> np.ndarray:
    if tau <= 0.0:
        return (t <= 0.0).astype(float)
    return np.exp(-t / tau)


def _integral_of_decay(t: np.ndarray, tau: float) -> np.ndarray:
    """int_0^t exp(-u / tau) du."""
    if tau <= 0.0:
        return np.zeros_like(t)
    return tau * (1.0 - np.exp(-t / tau))


def _come_to_rest(plan: Trajectory, t: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speeds never below 0; a vehicle still moving where the plan has come to rest brakes to rest at the
    plan's last deceleration (at least MIN_STOP_DECEL), and never speeds up there."""
    v, a = v.copy(), a.copy()
    moving = (plan.v > AT_REST) | (plan.a > 0.05)
    rest = len(plan) if moving[-1] else int(np.flatnonzero(moving)[-1]) + 1 if moving.any() else 0
    if rest < len(plan) and v[rest] > plan.v[rest] + 1e-9:
        decel = max(-float(np.min(a[max(rest - 1, 0):rest + 1])), MIN_STOP_DECEL)
        left = v[rest] - decel * (t[rest:] - t[rest])
        v[rest:] = np.maximum(left, 0.0)
        a[rest:] = np.where(left > 0.0, -decel, 0.0)
    # a brake held at rest moves nobody: the lag of its onset does not speed the vehicle up
    v[rest:] = np.minimum.accumulate(v[rest:]) if rest < len(plan) else v[rest:]
    stopped = v <= 0.0
    v[stopped] = 0.0
    a[stopped & (a < 0.0)] = 0.0
    return v, a


def _cumtrapz(y: np.ndarray, dt: float) -> np.ndarray:
    out = np.zeros_like(y, dtype=float)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * dt)
    return out


def _arc_length(plan: Trajectory) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.hypot(np.diff(plan.x), np.diff(plan.y)))]


def _along_path(plan: Trajectory, arc: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position and heading at arc lengths along the plan's polyline (past its end: straight on)."""
    s = _arc_length(plan)
    keep = np.r_[True, np.diff(s) > 1e-9]          # one sample per standstill plateau
    s, x, y, yaw = s[keep], plan.x[keep], plan.y[keep], np.unwrap(plan.yaw)[keep]
    if s.size == 1:
        return (np.full(arc.shape, x[0]) + (arc - s[0]) * np.cos(yaw[0]),
                np.full(arc.shape, y[0]) + (arc - s[0]) * np.sin(yaw[0]), np.full(arc.shape, yaw[0]))
    beyond = np.maximum(arc - s[-1], 0.0)
    xi = np.interp(arc, s, x) + beyond * np.cos(yaw[-1])
    yi = np.interp(arc, s, y) + beyond * np.sin(yaw[-1])
    return xi, yi, np.interp(arc, s, yaw)
