"""Set-based prediction of all legal behaviours (SPOT-style; T-RO 2021 Sec. II Def. 2).

Occupancies are over-approximated per time interval [t_k, t_k+1] by axis-aligned boxes in the
curvilinear frame of the ego's reference path: lane-following occupancy M2 along every lane reachable by
legal lane changes, intersected with the acceleration-based occupancy M1; pedestrians by an
acceleration- and speed-bounded disc; static obstacles by their footprint. Boxes are raw (not yet
enlarged by the ego's circles: ``OccupancySet.enlarged``) and include the frame and tracking margins.
"""

from __future__ import annotations

from .lanes import SLAB, LaneTables
from .occupancy import OccupancySet, Rows
from .predictor import EgoLanes, Predictor
from .reach import closest_distance, furthest_distance, pedestrian_reach

__all__ = ["SLAB", "EgoLanes", "LaneTables", "OccupancySet", "Predictor", "Rows", "closest_distance",
           "furthest_distance", "pedestrian_reach"]
