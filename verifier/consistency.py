"""Kinematic consistency and physical limits of an intended trajectory (what the vehicle is told to do).

The verifier checks a trajectory by its positions over time, but the vehicle is commanded from its
acceleration and curvature fields. So every field must describe the same motion, within stated
tolerances, before any of it is verified: over each step of dt

- position from speed and heading: the step length over dt lies within the speeds at its two ends, and the
  step's direction within the headings at its two ends;
- speed from acceleration: (v[i+1] - v[i]) / dt lies within the accelerations at the two ends;
- heading from curvature and speed: the heading change lies within the curvatures at the two ends times
  the step length.

"Within the two ends" holds for any integration convention (forward, backward, trapezoidal) and for
linear resampling, so planners need not share ours. The limits: acceleration in [a_lon_min, a_lon_max],
|curvature| <= kappa_max, lateral acceleration v^2 |kappa| and the friction circle |(a, v^2 kappa)| <= a_max.
Jerk and curvature rate are not limits of the intended trajectory: the actuators' first-order lags
(``verifier.actuation``) decide how fast the vehicle's acceleration and curvature follow a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .model import Trajectory
from .params import FailSafeParams, VehicleParams

MIN_STEP_FOR_DIRECTION = 0.05   # [m] shorter steps have no meaningful direction (standstill, creeping)
REST_SPEED = 0.05              # [m/s] standstill, within resampling and the CAN signal's rounding
POSITION_SLACK = 0.002          # [m] both ends of a step rounded to the CAN signals' 1 mm


@dataclass(frozen=True)
class Inconsistency:
    """The first point of a trajectory whose fields disagree (or exceed a limit), and by how much."""

    index: int                      # the point, or the first point of the step
    quantity: str
    value: float
    allowed: tuple[float, float]
    unit: str
    step: bool = True               # a relation between points index and index + 1, not a limit at one point

    def describe(self, name: str, dt: float) -> str:
        lo, hi = self.allowed
        where = (f"over the step from point {self.index} to {self.index + 1}" if self.step
                 else f"at point {self.index}")
        return (f"{name}: {self.quantity} {where} (t = {self.index * dt:.2f} s) is {self.value:.4g} {self.unit}, "
                f"allowed [{lo:.4g}, {hi:.4g}]")


def check_trajectory(traj: Trajectory, vehicle: VehicleParams, fp: FailSafeParams,
                     name: str = "intended trajectory") -> None:
    """Raise InputError naming the first inconsistent point and quantity; return if all agree."""
    bad = first_inconsistency(traj, vehicle, fp)
    if bad is not None:
        raise InputError(bad.describe(name, traj.dt))


def first_inconsistency(traj: Trajectory, vehicle: VehicleParams, fp: FailSafeParams) -> Inconsistency | None:
    """The earliest violation of kinematic consistency or of a limit (ties: the listed order), or None."""
    found = [f for f in (_speed_from_positions(traj, fp), _direction_from_yaw(traj, fp),
                         _speed_from_accel(traj, vehicle, fp), _yaw_from_curvature(traj, fp),
                         _limits(traj, vehicle, fp)) if f is not None]
    return min(found, key=lambda f: f.index) if found else None


def _between(value: np.ndarray, a: np.ndarray, b: np.ndarray, tol: float | np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    lo = np.minimum(a, b) - tol
    hi = np.maximum(a, b) + tol
    return (value < lo) | (value > hi), lo, hi


def _first(mask: np.ndarray, quantity: str, value: np.ndarray, lo, hi, unit: str,
           step: bool = True) -> Inconsistency | None:
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return None
    i = int(idx[0])
    lo_i = float(lo[i]) if np.ndim(lo) else float(lo)
    hi_i = float(hi[i]) if np.ndim(hi) else float(hi)
    return Inconsistency(i, quantity, float(value[i]), (lo_i, hi_i), unit, step)


def _steps(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dx, dy = np.diff(traj.x), np.diff(traj.y)
    return dx, dy, np.hypot(dx, dy)


def _speed_from_positions(traj: Trajectory, fp: FailSafeParams) -> Inconsistency | None:
    _, _, ds = _steps(traj)
    v = np.maximum(traj.v, 0.0)
    speed = ds / traj.dt
    bad, lo, hi = _between(speed, v[:-1], v[1:], fp.kinematic_tolerance_speed)
    return _first(bad, "speed implied by the positions", speed, lo, hi, "m/s")


def _direction_from_yaw(traj: Trajectory, fp: FailSafeParams) -> Inconsistency | None:
    dx, dy, ds = _steps(traj)
    yaw0 = traj.yaw[:-1]
    dyaw = np.remainder(traj.yaw[1:] - yaw0 + math.pi, 2 * math.pi) - math.pi
    heading = yaw0 + np.remainder(np.arctan2(dy, dx) - yaw0 + math.pi, 2 * math.pi) - math.pi
    tol = fp.kinematic_tolerance_heading + POSITION_SLACK / np.maximum(ds, MIN_STEP_FOR_DIRECTION)
    bad, lo, hi = _between(heading, yaw0, yaw0 + dyaw, tol)
    bad &= ds >= MIN_STEP_FOR_DIRECTION
    return _first(bad, "heading implied by the positions", heading, lo, hi, "rad")


def _speed_from_accel(traj: Trajectory, vp: VehicleParams, fp: FailSafeParams) -> Inconsistency | None:
    accel = np.diff(traj.v) / traj.dt
    a = traj.a
    bad, lo, hi = _between(accel, a[:-1], a[1:], fp.kinematic_tolerance_accel)
    # a step that can end at standstill brakes less than its command (the speed cannot go below 0; linear
    # resampling of the stop too, however little the step then slows), and a plan at rest may hold a braking
    # command; a step that does not slow down and is not at rest must follow its command
    reach_rest = traj.v[1:] <= np.maximum(-np.minimum(a[:-1], a[1:]), 0.0) * traj.dt + REST_SPEED
    slowing = (accel < 0.0) | ((traj.v[:-1] <= REST_SPEED) & (traj.v[1:] <= REST_SPEED))
    bad &= ~(reach_rest & slowing & (accel >= lo) & (accel <= np.maximum(hi, 0.0) + fp.kinematic_tolerance_accel))
    # a step that stops and starts again (resampled across the stop: its commands interpolate the braking
    # and the start): its start brakes to rest within it, its end is no faster than a start from rest
    brake = np.maximum(-np.minimum(a[:-1], a[1:]), 0.0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t_stop = np.where(brake > 0, np.maximum(traj.v[:-1], 0.0) / brake, np.inf)
    restart = np.maximum(traj.dt - t_stop, 0.0)
    bad &= ~((t_stop <= traj.dt) & (traj.v[1:] <= vp.a_lon_max * restart + REST_SPEED) & (accel >= lo))
    return _first(bad, "acceleration implied by the speeds", accel, lo, hi, "m/s^2")


def _yaw_from_curvature(traj: Trajectory, fp: FailSafeParams) -> Inconsistency | None:
    _, _, ds = _steps(traj)
    dyaw = np.remainder(np.diff(traj.yaw) + math.pi, 2 * math.pi) - math.pi
    k = traj.kappa
    bad, lo, hi = _between(dyaw, k[:-1] * ds, k[1:] * ds, fp.kinematic_tolerance_heading)
    return _first(bad, "heading change implied by the curvature", dyaw, lo, hi, "rad")


def _limits(traj: Trajectory, vp: VehicleParams, fp: FailSafeParams) -> Inconsistency | None:
    tol = fp.kinematic_tolerance_accel
    a, k = traj.a, traj.kappa
    lat = np.maximum(traj.v, 0.0) ** 2 * np.abs(k)
    checks = [
        (a < vp.a_lon_min - tol, "acceleration", a, vp.a_lon_min - tol, vp.a_lon_max + tol, "m/s^2"),
        (a > vp.a_lon_max + tol, "acceleration", a, vp.a_lon_min - tol, vp.a_lon_max + tol, "m/s^2"),
        (np.abs(k) > vp.kappa_max + 1e-4, "curvature", k, -vp.kappa_max, vp.kappa_max, "1/m"),
        (np.hypot(a, lat) > vp.a_max + tol, "friction circle |(a, v^2 kappa)|", np.hypot(a, lat), 0.0,
         vp.a_max + tol, "m/s^2"),
    ]
    found = [_first(m, q, val, lo, hi, u, step=False) for m, q, val, lo, hi, u in checks]
    found = [f for f in found if f is not None]
    return min(found, key=lambda f: f.index) if found else None
