"""The trajectory in execution and the command sampled from it (GatewayCommand)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from verifier import Trajectory


class Mode(enum.IntEnum):
    STANDSTILL = 0
    NOMINAL = 1
    FAILSAFE = 2


@dataclass(frozen=True, eq=False)
class ActiveTrajectory:
    """A verified trajectory on the gateway's clock: intended part up to ``failsafe_start``, then fail-safe."""

    traj: Trajectory
    failsafe_start: int
    traj_id: int
    adopted_at: float

    def end_time(self) -> float:
        return self.traj.t0 + self.traj.duration


@dataclass(frozen=True)
class Command:
    mode: Mode
    accel: float
    curvature: float
    traj_id: int


TRACKING_LIMITS = (5.0, 1.5, 0.6)      # along-track [m], lateral [m], heading [rad] error


@dataclass(frozen=True)
class CommandLaw:
    """How GatewayCommand is derived from the trajectory in execution.

    Feed-forward: the trajectory's acceleration ``accel_lookahead`` seconds ahead and its curvature
    ``curvature_lookahead`` ahead (the actuators' lags plus half the command period: a command is held until
    the next cycle's). Feedback towards the trajectory is clipped to ``feedback_accel_max`` and
    ``feedback_curvature_max``, so a request never differs from the verified states at the look-ahead by
    more than that. Past ``tracking_limits`` (along-track, lateral, heading error) the trajectory no longer
    describes the vehicle.
    """

    hold_accel: float = -3.0            # AccelRequest while STANDSTILL
    brake_accel: float = -8.0           # full braking (the invariably safe set's control law, S1)
    accel_lookahead: float = 0.175
    curvature_lookahead: float = 0.125
    feedback_accel_max: float = 1.5     # [m/s^2]
    feedback_curvature_max: float = 0.02    # [1/m]
    tracking_limits: tuple[float, float, float] = TRACKING_LIMITS


def sample_command(active: ActiveTrajectory | None, now: float, ego=None, law: CommandLaw = CommandLaw()) -> Command:
    """The command at ``now``, given the measured ``ego`` (x, y, yaw, v) or None.

    Nothing verified yet: hold (full braking if still moving: the method's base case is standstill). Past
    the end of the trajectory: hold if it ended at standstill, otherwise full braking along its last
    curvature (the control law of the invariably safe set S1, in which every verified trajectory ends).
    Beyond the tracking limits (a localisation jump, a vehicle that does not follow): no feedback towards
    the trajectory (which could swerve), full braking along its curvature until a new one is verified from
    the real state. Otherwise feed-forward from the trajectory plus clipped feedback (``CommandLaw``).
    """
    if active is None:
        moving = ego is not None and math.isfinite(ego[3]) and ego[3] > 0.3
        return Command(Mode.STANDSTILL, law.brake_accel if moving else law.hold_accel, 0.0, 0)
    tr = active.traj
    u = (now - tr.t0) / tr.dt
    if u > len(tr) - 1:
        if tr.v[-1] < 0.1 or (ego is not None and ego[3] < 0.1):
            return Command(Mode.STANDSTILL, law.hold_accel, 0.0, active.traj_id)
        return Command(Mode.FAILSAFE, law.brake_accel, float(tr.kappa[-1]), active.traj_id)
    st = tr.sample(now)
    mode = Mode.NOMINAL if u < active.failsafe_start else Mode.FAILSAFE
    accel = tr.value_at("a", now + law.accel_lookahead)
    kappa = tr.value_at("kappa", now + law.curvature_lookahead)
    if ego is not None and all(math.isfinite(q) for q in ego):
        errors = _tracking_errors(st, ego)
        if any(abs(e) > lim for e, lim in zip(errors, law.tracking_limits)):
            if ego[3] < 0.1:
                return Command(Mode.STANDSTILL, law.hold_accel, 0.0, active.traj_id)
            return Command(Mode.FAILSAFE, law.brake_accel, _clip(kappa, 0.29), active.traj_id)
        fb_a, fb_k = _feedback(st, ego, errors)
        accel += _clip(fb_a, law.feedback_accel_max)
        kappa += _clip(fb_k, law.feedback_curvature_max)
    if st["v"] < 0.05 and tr.value_at("v", now + law.accel_lookahead) < 0.05 and accel <= 0.1:
        return Command(Mode.STANDSTILL if mode == Mode.FAILSAFE else mode, law.hold_accel, 0.0, active.traj_id)
    return Command(mode, _clip(accel, 10.0), _clip(kappa, 0.29), active.traj_id)


def _tracking_errors(st: dict, ego) -> tuple[float, float, float]:
    """Along-track (> 0: the ego is behind), lateral (> 0: left of the reference) and heading error."""
    ex, ey = ego[0] - st["x"], ego[1] - st["y"]
    c, s_ = math.cos(st["yaw"]), math.sin(st["yaw"])
    return -(ex * c + ey * s_), -ex * s_ + ey * c, math.remainder(ego[2] - st["yaw"], 2 * math.pi)


def _feedback(st: dict, ego, errors: tuple[float, float, float]) -> tuple[float, float]:
    """Speed and along-track feedback; lateral and heading feedback with gains scaled with speed (a
    critically damped lateral error at ~1 rad/s)."""
    e_s, e_d, e_psi = errors
    v = max(ego[3], 2.0)
    omega = 1.0
    return 1.0 * (st["v"] - ego[3]) + 0.5 * e_s, -(omega / v) ** 2 * e_d - (2 * 0.8 * omega / v) * e_psi


def _clip(x: float, limit: float) -> float:
    return float(min(max(x, -limit), limit))
