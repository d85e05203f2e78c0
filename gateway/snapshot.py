"""The verifier's Scene at the cycle start from the latest valid inputs: the ego state dead-reckoned to
``now``, the object list at its measurement time, the intended trajectory from ``now`` on, and the sensor
range around the ego's position now."""

from __future__ import annotations

import math

import numpy as np

from verifier import EgoState, ObjClass, Obstacle, Scene, Trajectory

from .assembly import Assembled
from .config import Config
from .faults import Fault
from .inputs import Inputs

STALE_REASONS = ((Fault.EGO_STALE, "ego state stale or invalid"), (Fault.OBJECTS_STALE, "object list stale or invalid"),
                 (Fault.TRAJ_STALE, "intended trajectory stale or invalid"))


class SceneBuilder:
    """Scenes from an ``Inputs``; the intended trajectory's arrays are built once per received trajectory."""

    def __init__(self, config: Config) -> None:
        self.cfg = config
        self._traj_cache: tuple[Assembled, Trajectory] | None = None

    def scene(self, inputs: Inputs, now: float, faults: Fault) -> Scene | str:
        """A Scene at ``now``, or the reason why there is none (``faults``: this cycle's)."""
        for f, why in STALE_REASONS:
            if faults & f:
                return why
        ego = dead_reckoned(inputs.ego.signals, now - inputs.ego.arrival, now)
        t_obs = inputs.objects.header.arrival - self.cfg.sensor_latency_s
        obstacles = tuple(_obstacle(it.signals, t_obs) for it in inputs.objects.items)
        intended = from_time(self._intended(inputs.intended), now, self.cfg.params.failsafe.dt)
        if intended is None:
            return "intended trajectory ends before now"
        sensor_range = self._sensor_range(float(inputs.objects.header.signals["SensorRange"]), now - t_obs, ego.v)
        return Scene(ego=ego, obstacles=obstacles, intended=intended, sensor_range=sensor_range)

    def _sensor_range(self, declared: float, age: float, v: float) -> float:
        """The list's SensorRange around the ego's position now: shrunk by how far the ego can have driven
        since the list was taken (the circle around it then holds the one around it now)."""
        age = max(age, 0.0)
        travel = (abs(v) + 0.5 * abs(self.cfg.params.vehicle.a_lon_min) * age) * age
        return max(declared - travel, 1e-3)

    def _intended(self, asm: Assembled) -> Trajectory:
        if self._traj_cache is None or self._traj_cache[0] is not asm:
            h = asm.header.signals
            arr = {k: np.array([p.signals[k] for p in asm.items]) for k in ("PosX", "PosY", "Yaw", "Speed",
                                                                         "LonAccel", "Curvature")}
            traj = Trajectory(t0=asm.header.arrival, dt=h["DtMs"] / 1e3, x=arr["PosX"], y=arr["PosY"],
                              yaw=arr["Yaw"], v=arr["Speed"], a=arr["LonAccel"], kappa=arr["Curvature"])
            self._traj_cache = (asm, traj)
        return self._traj_cache[1]


def dead_reckoned(e: dict, dt: float, now: float) -> EgoState:
    """The EgoState signals ``e`` carried ``dt`` seconds forward at their acceleration and yaw rate."""
    dt = max(0.0, dt)
    v = max(e["Speed"] + e["LonAccel"] * dt, 0.0) if e["Speed"] >= 0 else e["Speed"]
    dist = 0.5 * (e["Speed"] + v) * dt
    ym = e["Yaw"] + 0.5 * e["YawRate"] * dt
    return EgoState(t=now, x=e["PosX"] + dist * math.cos(ym), y=e["PosY"] + dist * math.sin(ym),
                    yaw=e["Yaw"] + e["YawRate"] * dt, v=v, a=e["LonAccel"], kappa=e["Curvature"])


def _obstacle(s: dict, t_obs: float) -> Obstacle:
    cls = int(s["ObjClass"])
    return Obstacle(obj_id=int(s["ObjId"]), obj_class=ObjClass(cls) if 0 <= cls <= 6 else ObjClass.UNKNOWN,
                    t=t_obs, x=s["PosX"], y=s["PosY"], yaw=s["Yaw"], v=s["Speed"], length=s["Length"],
                    width=s["Width"], a=s["LonAccel"])


def from_time(traj: Trajectory, now: float, dt: float) -> Trajectory | None:
    """The part of ``traj`` from ``now`` on, resampled every dt (None if it ends before now + dt)."""
    end = traj.t0 + traj.duration
    if end < now + dt:
        return None
    n = int(math.floor((end - now) / dt + 1e-9)) + 1
    ts = now + dt * np.arange(n)
    src = traj.times
    yaw = np.unwrap(traj.yaw)
    t_clip = np.clip(ts, src[0], src[-1])
    return Trajectory(t0=now, dt=dt, x=np.interp(t_clip, src, traj.x), y=np.interp(t_clip, src, traj.y),
                      yaw=np.interp(t_clip, src, yaw), v=np.interp(t_clip, src, traj.v),
                      a=np.interp(t_clip, src, traj.a), kappa=np.interp(t_clip, src, traj.kappa))
