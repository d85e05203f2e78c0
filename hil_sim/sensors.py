"""Sensor model: field-of-view range, optional position noise and dropped detections."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Sensor:
    range_m: float = 120.0
    noise_m: float = 0.0
    drop_prob: float = 0.0
    seed: int = 0
    declared_range_m: float | None = None    # the SensorRange sent (None: range_m; a larger one lies)

    @property
    def declared_range(self) -> float:
        return self.range_m if self.declared_range_m is None else self.declared_range_m

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed + 7919)

    def detect(self, ego, agents) -> list[dict]:
        """Every agent with any part within the range of the ego's reference point (the contract of
        ObjectListHeader.SensorRange; the bounding circle of its box decides)."""
        out = []
        for a in agents:
            if math.hypot(a.x - ego.x, a.y - ego.y) - 0.5 * math.hypot(a.length, a.width) > self.range_m:
                continue
            if self.drop_prob and self.rng.random() < self.drop_prob:
                continue
            sig = a.signals()
            if self.noise_m:
                sig["PosX"] += float(self.rng.normal(0, self.noise_m))
                sig["PosY"] += float(self.rng.normal(0, self.noise_m))
            out.append(sig)
        return out
