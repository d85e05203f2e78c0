"""fsgw verifier: the fail-safe online verification method of Pek & Althoff (T-RO 2021) as a pure library.

numpy + osqp only (osqp's scipy sparse matrices as its input format); no I/O, no clocks: time is an
argument. Entry point: ``Verifier(road_map, params).verify(scene) -> Verdict``.
"""

from .budget import UNLIMITED, ComputeBudget
from .errors import FrameError, InputError, ParameterError, RoadMapError, SolverError, VerifierError
from .frame import CurvilinearFrame
from .model import (EgoState, FailSafeTrajectory, Failure, Maneuver, ObjClass, Obstacle, Scene, Terminal, Trajectory,
                    Verdict)
from .params import FailSafeParams, Params, PredictionParams, VehicleParams
from .road import Lane, MapRef, RoadMap, load_road_map, parse_road_map, sample_map_path
from .verify import Verifier

__all__ = [
    "ComputeBudget", "CurvilinearFrame", "EgoState", "FailSafeParams", "FailSafeTrajectory", "Failure", "FrameError",
    "InputError", "Lane",
    "Maneuver", "ObjClass", "Obstacle", "ParameterError", "Params", "PredictionParams", "RoadMap", "RoadMapError",
    "Scene", "SolverError", "Terminal", "Trajectory", "UNLIMITED", "VehicleParams", "Verdict", "Verifier",
    "VerifierError",
    "MapRef", "load_road_map", "parse_road_map", "sample_map_path",
]
