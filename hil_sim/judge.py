"""Independent judgement: the executed ego footprint against the TRUE obstacle footprints (shapely
polygons), not the verifier's occupancies; plus the metrics of a run."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import Polygon


def box(x, y, yaw, length, width, back=None) -> Polygon:
    """Rectangle of a vehicle; ``back`` = distance from (x, y) to the rear (None: centred)."""
    b = 0.5 * length if back is None else back
    f = length - b
    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(-b, -width / 2), (f, -width / 2), (f, width / 2), (-b, width / 2)]
    return Polygon([(x + c * u - s * w, y + s * u + c * w) for u, w in pts])


@dataclass
class Judge:
    length: float = 4.5
    width: float = 2.0
    rear_overhang: float = 0.75
    collision: bool = False
    collided_with: list = field(default_factory=list)
    min_distance: float = math.inf
    samples: list = field(default_factory=list)

    def check(self, t: float, ego, agents) -> None:
        fp = box(ego.x, ego.y, ego.yaw, self.length, self.width, back=self.rear_overhang)
        for a in agents:
            ob = box(a.x, a.y, a.yaw, a.length, a.width) if a.cls != 5 else \
                 box(a.x, a.y, a.yaw, max(a.length, 0.5), max(a.width, 0.5))
            dist = fp.distance(ob)
            self.min_distance = min(self.min_distance, dist)
            if dist <= 0.0 and not self.collision:
                self.collision = True
                self.collided_with.append({"t": t, "obj_id": a.obj_id})    # exact: rules broken by then count
        self.samples.append((t, ego.x, ego.y, ego.yaw, ego.v, ego.a, ego.kappa))

    def metrics(self) -> dict:
        arr = np.array(self.samples) if self.samples else np.zeros((0, 7))
        if len(arr) > 2:
            dt = np.diff(arr[:, 0])
            a = arr[:, 5]
            lat = arr[:, 4] ** 2 * arr[:, 6]
            jerk = np.abs(np.diff(a) / np.maximum(dt, 1e-6))
            peak = {"max_decel": float(-a.min()), "max_accel": float(a.max()),
                    "max_lat_acc": float(np.abs(lat).max()), "max_jerk": float(jerk.max())}
        else:
            peak = {"max_decel": 0.0, "max_accel": 0.0, "max_lat_acc": 0.0, "max_jerk": 0.0}
        return {"collision": self.collision, "collided_with": self.collided_with,
                "min_distance": float(self.min_distance) if math.isfinite(self.min_distance) else None, **peak}
