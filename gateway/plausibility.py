"""Plausibility of the ego state: a new EgoState must be a motion the vehicle can have made since the last
accepted one (by their sender timestamps), within margins for sensor noise. Otherwise it is rejected and
flagged (EGO_IMPLAUSIBLE), and nothing is verified on it.

Bounds over the time dt between the two states, from the last accepted state (x, y, yaw, v):
- speed:    |v' - v| <= a_bound dt + speed_noise
- position: |p' - (p + v dt u(yaw))| <= a_bound dt^2 / 2 + v dt |yaw' - yaw| + position_noise
- heading:  |yaw' - yaw| <= max(yaw_rate_bound, kappa_max (|v| + a_bound dt)) dt + heading_noise
They grow with dt, so after a real relocalisation jump the stream is accepted again once the vehicle could
have got there (and in between the gateway keeps executing the last verified trajectory, EGO_STALE). After
``reanchor_after`` seconds without any accepted EgoState the next one is taken as it comes (a restart).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping


@dataclass(frozen=True)
class EgoPlausibility:
    """The bounds (``[plausibility]`` in the configuration)."""

    a_bound: float = 12.0           # [m/s^2] no road vehicle accelerates or brakes harder (tyres' friction)
    yaw_rate_bound: float = 1.5     # [rad/s]
    kappa_max: float = 0.25         # [1/m] the tightest turn of a road vehicle
    position_noise: float = 0.5     # [m] the localisation's noise between two states
    speed_noise: float = 0.5        # [m/s]
    heading_noise: float = 0.05     # [rad]
    reanchor_after: float = 1.0     # [s] without an accepted state: the last one no longer bounds the next

    def implausible_frame(self, prev: Mapping[str, float], new: Mapping[str, float]) -> str | None:
        """``implausible`` for two EgoState frames' signals, dt from their TimestampMs (32-bit, wrapping)."""
        dt = ((int(new["TimestampMs"]) - int(prev["TimestampMs"])) % 2 ** 32) / 1000.0
        state = lambda m: (m["PosX"], m["PosY"], m["Yaw"], m["Speed"])     # noqa: E731
        return self.implausible(state(prev), state(new), dt)

    def implausible(self, prev: tuple[float, float, float, float], new: tuple[float, float, float, float],
                    dt: float) -> str | None:
        """Why ``new`` (x, y, yaw, v) cannot follow ``prev`` after dt seconds, or None if it can."""
        x, y, yaw, v = prev
        x2, y2, yaw2, v2 = new
        dt = max(dt, 0.0)
        dv = abs(v2 - v)
        if dv > self.a_bound * dt + self.speed_noise:
            return f"speed changed by {dv:.2f} m/s in {dt * 1e3:.0f} ms"
        dyaw = abs(math.remainder(yaw2 - yaw, 2 * math.pi))
        turn = max(self.yaw_rate_bound, self.kappa_max * (abs(v) + self.a_bound * dt)) * dt + self.heading_noise
        if dyaw > turn:
            return f"heading changed by {dyaw:.3f} rad in {dt * 1e3:.0f} ms"
        ex, ey = x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw)
        off = math.hypot(x2 - ex, y2 - ey)
        reach = 0.5 * self.a_bound * dt * dt + abs(v) * dt * dyaw + self.position_noise
        if off > reach:
            return f"position {off:.2f} m off where it could be after {dt * 1e3:.0f} ms"
        return None
