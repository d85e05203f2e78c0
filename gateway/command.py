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


def sample_command(active: ActiveTrajectory | None, now: float, ego=None, hold_accel: float = -3.0,
                   brake_accel: float = -8.0, lookahead: float = 0.15, lookahead_kappa: float | None = None,
                   tracking_limits: tuple[float, float, float] = TRACKING_LIMITS) -> Command:
    """The command at ``now``.

    Feed-forward from the trajectory ``lookahead`` seconds ahead for the acceleration and
    ``lookahead_kappa`` (default: the same) for the curvature (the actuators' lags plus half the command
    period: a command is held until the next cycle's), plus, given the
    measured ``ego`` (x, y, yaw, v), feedback on the speed and along-track error and on the lateral and
    heading error (gains scaled with speed: a critically damped lateral error at ~1 rad/s).
    Past the end of the trajectory: hold if it ended at standstill, otherwise brake at ``brake_accel`` along
    its last curvature (the control law of the invariably safe set S1).
    If the ego is further from the trajectory than ``tracking_limits`` (a localisation jump, a vehicle that
    does not follow), the trajectory no longer describes the vehicle: no feedback towards it (which could
    swerve), brake at ``brake_accel`` along its curvature until a new one is verified from the real state.
    """
    if active is None:
        # nothing verified yet: hold; a vehicle that is still moving brakes fully (the base case of the
        # method is standstill, so this only happens when the gateway starts on a moving vehicle)
        moving = ego is not None and math.isfinite(ego[3]) and ego[3] > 0.3
        return Command(Mode.STANDSTILL, brake_accel if moving else hold_accel, 0.0, 0)
    tr = active.traj
    u = (now - tr.t0) / tr.dt
    if u > len(tr) - 1:
        if tr.v[-1] < 0.1 or (ego is not None and ego[3] < 0.1):
            return Command(Mode.STANDSTILL, hold_accel, 0.0, active.traj_id)
        return Command(Mode.FAILSAFE, brake_accel, float(tr.kappa[-1]), active.traj_id)
    st = tr.sample(now)
    ff = tr.sample(now + lookahead)
    mode = Mode.NOMINAL if u < active.failsafe_start else Mode.FAILSAFE
    accel = ff["a"]
    kappa = ff["kappa"] if lookahead_kappa is None else tr.value_at("kappa", now + lookahead_kappa)
    if ego is not None and all(math.isfinite(q) for q in ego):
        ex, ey = ego[0] - st["x"], ego[1] - st["y"]
        c, s_ = math.cos(st["yaw"]), math.sin(st["yaw"])
        e_s = -(ex * c + ey * s_)                 # > 0: the ego is behind the reference
        e_d = -ex * s_ + ey * c                   # > 0: the ego is left of the reference
        e_psi = math.remainder(ego[2] - st["yaw"], 2 * math.pi)
        if abs(e_s) > tracking_limits[0] or abs(e_d) > tracking_limits[1] or abs(e_psi) > tracking_limits[2]:
            if ego[3] < 0.1:
                return Command(Mode.STANDSTILL, hold_accel, 0.0, active.traj_id)
            return Command(Mode.FAILSAFE, brake_accel, float(min(max(ff["kappa"], -0.29), 0.29)), active.traj_id)
        accel += 1.0 * (st["v"] - ego[3]) + 0.5 * e_s
        v = max(ego[3], 2.0)
        omega = 1.0
        kappa += -(omega / v) ** 2 * e_d - (2 * 0.8 * omega / v) * e_psi
    if st["v"] < 0.05 and ff["v"] < 0.05 and accel <= 0.1:
        return Command(Mode.STANDSTILL if mode == Mode.FAILSAFE else mode, hold_accel, 0.0, active.traj_id)
    return Command(mode, float(min(max(accel, -10.0), 10.0)), float(min(max(kappa, -0.29), 0.29)),
                   active.traj_id)
