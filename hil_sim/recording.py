"""Recorded traffic: a road map and the recorded motion of every road user on it.

``Recording`` is the format-free model the replay study and the closed loop use; ``hil_sim.commonroad``
reads CommonRoad scenarios into it. Positions are box centres (as the CAN contract's objects).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from verifier import ObjClass, Obstacle, RoadMap

VEHICLE_CLASSES = (ObjClass.CAR, ObjClass.TRUCK, ObjClass.MOTORCYCLE)


@dataclass(frozen=True, eq=False)
class Track:
    """One road user's recorded motion: its box centre, heading, speed and acceleration every ``dt`` from
    ``t0`` (seconds of the recording)."""

    obj_id: int
    obj_class: ObjClass
    length: float
    width: float
    t0: float
    dt: float
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    a: np.ndarray
    standing: bool = False      # a static obstacle: there from t0 on, for good

    @property
    def t_end(self) -> float:
        return math.inf if self.standing else self.t0 + self.dt * (len(self.x) - 1)

    def covers(self, t: float) -> bool:
        return self.t0 - 1e-9 <= t <= self.t_end + 1e-9

    def state(self, t: float) -> tuple[float, float, float, float, float]:
        """(x, y, yaw, v, a) at t, interpolated linearly (clamped to the recorded span)."""
        u = min(max((t - self.t0) / self.dt, 0.0), len(self.x) - 1.0)
        i = min(int(math.floor(u)), len(self.x) - 2) if len(self.x) > 1 else 0
        w = u - i
        if len(self.x) == 1:
            return float(self.x[0]), float(self.y[0]), float(self.yaw[0]), float(self.v[0]), float(self.a[0])
        dyaw = math.remainder(float(self.yaw[i + 1] - self.yaw[i]), 2 * math.pi)
        lerp = lambda arr: float(arr[i] + w * (arr[i + 1] - arr[i]))      # noqa: E731
        return lerp(self.x), lerp(self.y), float(self.yaw[i] + w * dyaw), lerp(self.v), lerp(self.a)

    def obstacle(self, t: float) -> Obstacle:
        x, y, yaw, v, a = self.state(t)
        return Obstacle(obj_id=self.obj_id, obj_class=self.obj_class, t=t, x=x, y=y, yaw=yaw, v=v,
                        length=self.length, width=self.width, a=a)


@dataclass(frozen=True, eq=False)
class Recording:
    """A road map and the tracks recorded on it."""

    name: str
    road: RoadMap
    dt: float
    tracks: tuple[Track, ...]
    road_document: dict | None = None      # the road as a fsgw-road-map document (for the gateway's map file)

    @property
    def t_end(self) -> float:
        """The end of the last moving road user's record."""
        return max((tr.t_end for tr in self.tracks if not tr.standing), default=0.0)

    def track(self, obj_id: int) -> Track:
        for tr in self.tracks:
            if tr.obj_id == obj_id:
                return tr
        raise KeyError(f"{self.name}: no recorded road user {obj_id}")

    def obstacles_at(self, t: float, without: int | None = None) -> tuple[Obstacle, ...]:
        """Every road user present at t (but ``without``), as measured then."""
        return tuple(tr.obstacle(t) for tr in self.tracks if tr.obj_id != without and tr.covers(t))
