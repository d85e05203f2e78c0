"""The assumptions about other road users: the contract the prediction is sound for.

Every occupancy the verifier predicts is the set of all behaviours that keep these rules (legal behaviour
per the Vienna Convention, as in SPOT and the paper). A road user observed breaking one has that rule
dropped for it where the prediction can (``observed``); the simulator judges its traffic against exactly
these rules (``hil_sim.contract``), so that a collision is either the ego's or the other's, with the rule
it broke. ``contract_table()`` renders the table that docs/ASSUMPTIONS.md holds.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .params import ClassLimits, Params, PredictionParams, VehicleParams


class Rule(enum.Enum):
    """One assumption; the value is its name in reports."""

    ACCELERATION = "acceleration within the class's limit"
    SPEED = "speed within the lane's limit"
    NO_REVERSING = "no driving backwards"
    LANES = "lane changes into adjacent lanes of the same direction only"
    NO_SHOULDER = "other traffic stays off the shoulder"
    CUT_IN = "a lane change into the ego's lane leaves the ego its safe distance"
    BESIDE = "a vehicle partly in the ego's lane beside it goes no deeper into it"
    FOLLOWER = "a vehicle behind the ego in its lane stays behind it"
    PEDESTRIAN_SPEED = "pedestrians at most their top speed"
    PEDESTRIAN_ACCELERATION = "pedestrians' acceleration within its limit"
    STATIC = "static obstacles stay where they are"


@dataclass(frozen=True)
class Assumption:
    """A row of the contract: what the prediction assumes, by which formula, with which parameters, and
    what observation counts as breaking it (and what the prediction does then)."""

    rule: Rule
    applies_to: str
    formula: str
    parameters: str
    violation: str


CONTRACT: tuple[Assumption, ...] = (
    Assumption(Rule.ACCELERATION, "vehicles, bicycles, unknown",
               "|a| <= a_max; above v_s: a <= a_max v_s / v (engine power)",
               "prediction.vehicle / bicycle / unknown .a_max, .v_switch",
               "an observed |LonAccel| above a_max: a_max becomes that value for the road user"),
    Assumption(Rule.SPEED, "vehicles, bicycles on a lane",
               "v <= speed_limit (1 + speeding_factor), without a lane v <= v_max_absolute",
               "map speed_limit; prediction.*.speeding_factor, .v_max_absolute",
               "an observed speed above it: no speed limit for the road user"),
    Assumption(Rule.NO_REVERSING, "vehicles, bicycles", "v >= 0 along the heading", "-",
               "an observed speed below -0.1 m/s: it may move in any direction (M1 only)"),
    Assumption(Rule.LANES, "lane-following vehicles, bicycles",
               "positions only in its lanes and the lanes reachable from them by changes into adjacent lanes "
               "of the same direction (and their successors); a centre in no lane but within lane_edge_tolerance "
               "of one's edge (lanes drawn apart, the road's edge) is on that lane",
               "map left/right/successors; prediction.lane_edge_tolerance",
               "a position in no reachable lane (e.g. wrong way): M1 only"),
    Assumption(Rule.NO_SHOULDER, "every vehicle but the ego", "no change onto a lane of kind shoulder",
               "prediction.others_use_shoulder", "a vehicle on a shoulder: it follows that shoulder"),
    Assumption(Rule.CUT_IN, "vehicles changing into the ego's lane (from another lane, or from behind the ego "
               "after overtaking it)",
               "when it enters the lane its rear is at least max(0, v^2/(2 a_ego) + v t_r - v_c^2/(2 a_c)) ahead of "
               "the ego's front (v: the ego's speed, v_c: its own, eq. 4); it may brake at a_c after that; "
               "entering wholly behind the ego it is a follower (a rear-end collision is its own)",
               "prediction.cut_in_reaction_time t_r; |vehicle.a_lon_min| = a_ego; prediction.vehicle.a_max = a_c",
               "entering closer or beside the ego: an illegal cut-in; the verifier then still returns the "
               "braking reaction (best effort, not a guarantee)"),
    Assumption(Rule.BESIDE, "vehicles with their centre outside the ego's lane and part of their footprint in it, "
               "not wholly behind the ego and less than rule CUT_IN's gap ahead of its front",
               "its footprint reaches no deeper into the ego's lane than the least it reached while so, plus "
               "beside_tolerance (deeper it changes lanes, by rule CUT_IN)",
               "prediction.beside_tolerance, .beside_lateral_speed",
               "going deeper: an illegal cut-in (the collision is its own); seen moving into the lane faster than "
               "beside_lateral_speed, the rule is dropped for it: it is in the ego's lane, free to move in it"),
    Assumption(Rule.FOLLOWER, "vehicles behind the ego in the ego's lane (any lane its footprint reaches into)",
               "its front stays behind the ego's rear while any part of it is in the ego's lane (it overtakes by "
               "leaving the lane, and returns by rule CUT_IN); the verifier ignores its occupancy",
               "-", "reaching beside the ego while still in its lane (a collision is its own)"),
    Assumption(Rule.PEDESTRIAN_SPEED, "pedestrians", "|v| <= pedestrian_v_max",
               "prediction.pedestrian_v_max", "an observed speed above it: no speed limit for it"),
    Assumption(Rule.PEDESTRIAN_ACCELERATION, "pedestrians", "|a| <= pedestrian_a_max",
               "prediction.pedestrian_a_max", "an observed |LonAccel| above it: the limit becomes that value"),
    Assumption(Rule.STATIC, "static obstacles", "its footprint, for the whole horizon", "-",
               "any motion (it should be sent as another class)"),
)


def contract_table() -> str:
    """The contract as a Markdown table (docs/ASSUMPTIONS.md)."""
    rows = ["| assumption | applies to | formula | parameters | what counts as a violation |",
            "|---|---|---|---|---|"]
    rows += [f"| {a.rule.value} | {a.applies_to} | {a.formula} | {a.parameters} | {a.violation} |"
             for a in CONTRACT]
    return "\n".join(rows)


# ----------------------------------------------------------------------------- the rules as tests
def limits_for(params: PredictionParams, bicycle: bool) -> ClassLimits:
    return params.bicycle if bicycle else params.vehicle


def acceleration_ok(a: float, v: float, lim: ClassLimits, tolerance: float = 1e-6) -> bool:
    """Rule ACCELERATION for an observed acceleration a at speed v (braking: |a| <= a_max)."""
    if a < 0:
        return -a <= lim.a_max + tolerance
    top = lim.a_max if not (math.isfinite(lim.v_switch) and v > lim.v_switch) else lim.a_max * lim.v_switch / v
    return a <= top + tolerance


def speed_ok(v: float, speed_limit: float, lim: ClassLimits, tolerance: float = 1e-6) -> bool:
    """Rule SPEED (and NO_REVERSING) for an observed speed on a lane with ``speed_limit``."""
    return -0.1 <= v <= speed_limit * (1 + lim.speeding_factor) + tolerance


def safe_cut_in_gap(v_ego: float, v_changer: float, params: Params) -> float:
    """Rule CUT_IN: the least gap from the ego's front to the changer's rear when it enters the ego's lane."""
    vp: VehicleParams = params.vehicle
    pp: PredictionParams = params.prediction
    a_e, a_c = abs(vp.a_lon_min), pp.vehicle.a_max
    v = max(v_ego, 0.0)
    return max(0.0, v * v / (2 * a_e) + v * pp.cut_in_reaction_time - max(v_changer, 0.0) ** 2 / (2 * a_c))


def cut_in_legal(gap: float, behind: bool, v_ego: float, v_changer: float, params: Params) -> bool:
    """Rule CUT_IN for a vehicle entering the ego's lane: wholly behind the ego (a follower), or ahead by
    at least the safe gap."""
    return behind or gap >= safe_cut_in_gap(v_ego, v_changer, params)

