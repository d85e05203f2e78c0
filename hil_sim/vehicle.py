"""Ego vehicle model: kinematic single-track (rear-axle reference) with first-order actuator lag on the
longitudinal acceleration and the curvature."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class VehicleModel:
    x: float
    y: float
    yaw: float
    v: float
    a: float = 0.0
    kappa: float = 0.0
    tau_a: float = 0.15          # s, acceleration actuator lag
    tau_k: float = 0.10          # s, steering lag
    a_min: float = -9.0
    a_max: float = 4.0

    def step(self, accel_req: float, kappa_req: float, dt: float, substeps: int = 5) -> None:
        h = dt / substeps
        for _ in range(substeps):
            self.a += (min(max(accel_req, self.a_min), self.a_max) - self.a) * min(1.0, h / self.tau_a)
            self.kappa += (kappa_req - self.kappa) * min(1.0, h / self.tau_k)
            v_new = max(self.v + self.a * h, 0.0)
            ds = 0.5 * (self.v + v_new) * h
            ym = self.yaw + 0.5 * self.kappa * ds
            self.x += ds * math.cos(ym)
            self.y += ds * math.sin(ym)
            self.yaw += self.kappa * ds
            self.v = v_new
            if self.v == 0.0 and self.a < 0:
                self.a = 0.0 if accel_req <= 0 else self.a
