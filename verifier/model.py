"""Typed inputs and results of the verifier (frozen dataclasses, SI units, map frame ENU).

Times are seconds on one clock chosen by the caller (the gateway uses its monotonic clock).
The ego reference point is the centre of the rear axle (Sec. V-A); obstacle positions are the
centre of their bounding box.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from .errors import InputError


class ObjClass(enum.IntEnum):
    """Object classes of the CAN contract (``ObjectData.ObjClass``)."""

    UNKNOWN = 0
    CAR = 1
    TRUCK = 2
    MOTORCYCLE = 3
    BICYCLE = 4
    PEDESTRIAN = 5
    STATIC = 6


@dataclass(frozen=True)
class EgoState:
    """Ego state at time ``t`` (rear axle)."""

    t: float
    x: float
    y: float
    yaw: float
    v: float
    a: float = 0.0
    kappa: float = 0.0

    def validate(self) -> None:
        _finite("ego", t=self.t, x=self.x, y=self.y, yaw=self.yaw, v=self.v, a=self.a, kappa=self.kappa)
        if self.v < -0.5:
            raise InputError(f"ego: negative speed {self.v}")


@dataclass(frozen=True)
class Obstacle:
    """One tracked object, measured at time ``t``."""

    obj_id: int
    obj_class: ObjClass
    t: float
    x: float
    y: float
    yaw: float
    v: float
    length: float
    width: float
    a: float = 0.0

    def validate(self) -> None:
        isf = math.isfinite
        try:      # fast path (an object list is validated every cycle); _finite names the bad field
            ok = (isf(self.t) and isf(self.x) and isf(self.y) and isf(self.yaw) and isf(self.v) and isf(self.a)
                  and isf(self.length) and isf(self.width))
        except TypeError:
            ok = False
        if not ok:
            _finite(f"obstacle {self.obj_id}", t=self.t, x=self.x, y=self.y, yaw=self.yaw, v=self.v,
                    a=self.a, length=self.length, width=self.width)
        if not (0.0 < self.length <= 50.0 and 0.0 < self.width <= 10.0):
            raise InputError(f"obstacle {self.obj_id}: size {self.length} x {self.width} out of (0, 50] x (0, 10]")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """States sampled every ``dt`` from ``t0``: rear-axle position, yaw, speed, acceleration, curvature."""

    t0: float
    dt: float
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    kappa: np.ndarray

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw", "v", "a", "kappa"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float).reshape(-1))

    def __len__(self) -> int:
        return int(self.x.shape[0])

    @property
    def times(self) -> np.ndarray:
        return self.t0 + self.dt * np.arange(len(self))

    @property
    def duration(self) -> float:
        return self.dt * (len(self) - 1)

    def validate(self, name: str = "trajectory") -> None:
        n = len(self)
        if any(getattr(self, k).shape != (n,) for k in ("y", "yaw", "v", "a", "kappa")):
            raise InputError(f"{name}: arrays of unequal length")
        if n < 2:
            raise InputError(f"{name}: needs at least 2 points, got {n}")
        _finite(name, t0=self.t0, dt=self.dt)
        if not (self.dt > 0):
            raise InputError(f"{name}: dt must be positive, got {self.dt}")
        for key in ("x", "y", "yaw", "v", "a", "kappa"):
            if not np.all(np.isfinite(getattr(self, key))):
                raise InputError(f"{name}: non-finite values in {key}")
        if np.any(self.v < -0.5):
            raise InputError(f"{name}: negative speed (backward driving is not verified)")

    def _segment(self, t: float) -> tuple[int, float]:
        """Sample index i and weight w in [0, 1] of time t between samples i and i + 1 (clamped)."""
        u = (t - self.t0) / self.dt
        i = min(max(math.floor(u), 0), len(self) - 2)
        return i, min(max(u - i, 0.0), 1.0)

    def value_at(self, key: str, t: float) -> float:
        """One of x, y, v, a, kappa at time t, as ``sample`` interpolates it (without the other fields)."""
        i, w = self._segment(t)
        arr = getattr(self, key)
        return float(arr[i] + w * (arr[i + 1] - arr[i]))

    def sample(self, t: float) -> dict[str, float]:
        """State at time t by linear interpolation (clamped to the ends)."""
        i, w = self._segment(t)
        out = {}
        for key in ("x", "y", "v", "a", "kappa"):
            arr = getattr(self, key)
            out[key] = float(arr[i] + w * (arr[i + 1] - arr[i]))
        dyaw = math.remainder(float(self.yaw[i + 1] - self.yaw[i]), 2 * math.pi)
        out["yaw"] = float(self.yaw[i] + w * dyaw)
        return out

    def slice(self, start: int, stop: int) -> "Trajectory":
        return Trajectory(self.t0 + start * self.dt, self.dt, self.x[start:stop], self.y[start:stop],
                          self.yaw[start:stop], self.v[start:stop], self.a[start:stop], self.kappa[start:stop])

    def resampled(self, dt: float, duration: float | None = None) -> "Trajectory":
        """The same motion sampled every ``dt`` (linear interpolation; yaw unwrapped)."""
        total = self.duration if duration is None else min(duration, self.duration)
        n = int(math.floor(total / dt + 1e-9)) + 1
        if abs(dt - self.dt) < 1e-12 and n <= len(self):
            return self.slice(0, n)
        ts = self.t0 + dt * np.arange(n)
        src = self.times
        yaw = np.unwrap(self.yaw)
        return Trajectory(self.t0, dt, np.interp(ts, src, self.x), np.interp(ts, src, self.y),
                          np.interp(ts, src, yaw), np.interp(ts, src, self.v), np.interp(ts, src, self.a),
                          np.interp(ts, src, self.kappa))

    @staticmethod
    def concatenate(a: "Trajectory", b: "Trajectory") -> "Trajectory":
        """``a`` followed by ``b`` (b's first point must be a's last point: it is dropped)."""
        return Trajectory(a.t0, a.dt, *(np.concatenate((getattr(a, k), getattr(b, k)[1:]))
                                        for k in ("x", "y", "yaw", "v", "a", "kappa")))


@dataclass(frozen=True, eq=False)
class Scene:
    """What one verification looks at. The intended trajectory's point 0 is the ego state.

    ``sensor_range``: the distance from the ego's position within which ``obstacles`` is complete [m];
    beyond it the road may hold any legal road user (verifier.unseen). inf: complete everywhere."""

    ego: EgoState
    obstacles: tuple[Obstacle, ...]
    intended: Trajectory
    sensor_range: float = math.inf


class Maneuver(enum.Enum):
    """How a fail-safe trajectory reaches the invariably safe set."""

    BRAKE = "brake"
    EVADE_LEFT = "evade_left"
    EVADE_RIGHT = "evade_right"
    STANDSTILL = "standstill"


class Terminal(enum.Enum):
    """The invariably safe state a fail-safe trajectory ends in (Sec. IV)."""

    STANDSTILL = "standstill"
    SAFE_DISTANCE = "safe_distance"        # eq. 4 to every leader, or the evasive distance (eq. 24)


@dataclass(frozen=True, eq=False)
class FailSafeTrajectory:
    """A fail-safe trajectory (Sec. V) with its curvilinear profiles and the lane it ends in."""

    trajectory: Trajectory
    maneuver: Maneuver
    target_lane: str
    s: np.ndarray
    d: np.ndarray
    terminal: Terminal
    lon_objective: float
    lat_objective: float

    @property
    def qp_optimal(self) -> bool:
        """False when the longitudinal part is a closed-form fallback profile (QP not converged in budget)."""
        return bool(np.isfinite(self.lon_objective))


class Failure(enum.Enum):
    """Why a verification did not verify (``Verdict.failure``)."""

    INPUT = "input"                      # the scene, trajectory or map was invalid (InputError and kin)
    SOLVER = "solver"                    # a QP could not be set up or solved (SolverError out of the search)
    INTERNAL = "internal"                # an unexpected exception: a bug, caught to keep the API total
    COLLISION = "collision"              # the intended trajectory may collide within the hand-over time
    BUDGET = "budget"                    # the compute budget ran out before a fail-safe was found
    NO_FAILSAFE = "no_failsafe"          # no fail-safe trajectory from any state of the intended one


@dataclass(frozen=True, eq=False)
class Verdict:
    """The outcome of one verification (Sec. III).

    ``verified``: ``trajectory`` is intended[0..failsafe_start_index] followed by the fail-safe part.
    Otherwise the caller keeps executing the previous verified trajectory; ``reason`` says why.
    """

    verified: bool
    reason: str
    trajectory: Trajectory | None = None
    failsafe_start_index: int = -1
    time_to_react: float = float("nan")
    failsafe: FailSafeTrajectory | None = None
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    failsafe_attempts: int = 0
    budget_exhausted: bool = False      # the search stopped early on the caller's compute budget
    failure: Failure | None = None      # why not verified (None when verified)

    @property
    def failsafe_part(self) -> Trajectory | None:
        if self.trajectory is None:
            return None
        return self.trajectory.slice(self.failsafe_start_index, len(self.trajectory))


def _finite(name: str, **values: float) -> None:
    for key, value in values.items():
        try:
            ok = math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"{name}: {key} is not a finite number ({value!r})")
