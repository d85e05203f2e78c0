"""The contract monitor (hil_sim/contract.py) on hand-made motions: every rule of verifier.assumptions it
judges, broken and kept."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from hil_sim.contract import CAR, ContractMonitor
from verifier import Params
from verifier.assumptions import CONTRACT, Rule, contract_table, safe_cut_in_gap
from tests.scenes import road

DT = 0.1
EGO_V = 12.0


def run(path_of_other, seconds: float = 6.0) -> ContractMonitor:
    """The ego at EGO_V in the right lane from x = 50; the other car at path_of_other(t) = (x, y, v)."""
    mon = ContractMonitor(road("straight_2lane_shoulder"), Params())
    for i in range(int(seconds / DT) + 1):
        t = i * DT
        ego = SimpleNamespace(x=50.0 + EGO_V * t, y=0.0, yaw=0.0, v=EGO_V)
        x, y, v = path_of_other(t)
        other = SimpleNamespace(obj_id=7, cls=CAR, x=x, y=y, yaw=0.0, v=v, a=0.0, length=4.5, width=1.8)
        mon.observe(t, ego, [other])
    return mon


def change(t: float, t0: float, y0: float, y1: float, duration: float = 2.0) -> float:
    """A lateral move from y0 to y1 starting at t0."""
    u = min(max((t - t0) / duration, 0.0), 1.0)
    return y0 + (y1 - y0) * u


def rules(mon: ContractMonitor) -> set[Rule]:
    return {b.rule for b in mon.broken(7)}


def test_a_follower_that_drives_into_the_ego_breaks_the_follower_rule():
    mon = run(lambda t: (30.0 + 18.0 * t, 0.0, 18.0))          # 20 m behind, 6 m/s faster, same lane
    assert rules(mon) == {Rule.FOLLOWER}


def test_a_follower_whose_footprint_touches_the_ego_breaks_the_follower_rule_at_that_moment():
    # 20 m behind, 6 m/s faster: at t = 2.4 its front is still short of the ego's rear along the lane
    mon = run(lambda t: (30.0 + 18.0 * t, 0.0, 18.0), seconds=2.4)
    assert rules(mon) == set()
    mon.collided(2.4, 7)                 # the footprints met (the judge's polygons) before the extents did
    assert rules(mon) == {Rule.FOLLOWER}


def test_a_collision_with_a_car_that_is_no_follower_is_not_blamed_on_it():
    mon = run(lambda t: (50.0 + EGO_V * t, 3.5, EGO_V), seconds=1.0)      # beside the ego, other lane
    mon.collided(1.0, 7)
    assert rules(mon) == set()


def test_a_follower_that_overtakes_by_the_other_lane_and_returns_far_ahead_keeps_the_contract():
    def path(t):               # changes left at once, passes, returns 3 s later well ahead (> safe gap)
        y = change(t, 0.0, 0.0, 3.5, 1.0) if t < 8.0 else change(t, 8.0, 3.5, 0.0, 1.0)
        return 30.0 + 19.0 * t, y, 19.0
    mon = run(path, seconds=10.0)
    assert rules(mon) == set()


def test_a_close_cut_in_from_the_other_lane_breaks_rule_2():
    mon = run(lambda t: (58.0 + EGO_V * t, change(t, 1.0, 3.5, 0.0), EGO_V))   # its rear 2 m ahead of the front
    assert rules(mon) == {Rule.CUT_IN}
    assert safe_cut_in_gap(EGO_V, EGO_V, Params()) > 5.0


def test_a_cut_in_that_leaves_the_safe_distance_keeps_the_contract():
    gap = safe_cut_in_gap(EGO_V, EGO_V, Params())
    lead = 50.0 + 3.75 + gap + 2.25 + 3.0                       # its rear 3 m beyond the safe gap
    mon = run(lambda t: (lead + EGO_V * t, change(t, 0.0, 3.5, 0.0), EGO_V))
    assert rules(mon) == set()


def test_a_cut_in_beside_the_ego_is_illegal():
    mon = run(lambda t: (52.0 + EGO_V * t, change(t, 0.5, 3.5, 0.0), EGO_V))
    assert rules(mon) == {Rule.CUT_IN}


@pytest.mark.parametrize("v, rule", [(45.0, Rule.SPEED), (-1.0, Rule.NO_REVERSING)])
def test_speed_rules(v, rule):
    mon = run(lambda t: (200.0 + v * t, 3.5, v), seconds=0.5)
    assert rule in rules(mon)


def test_every_rule_is_in_the_written_contract():
    table = contract_table()
    assert {a.rule for a in CONTRACT} == set(Rule)
    assert all(r.value in table for r in Rule)
    doc = Path(__file__).resolve().parents[2] / "docs" / "ASSUMPTIONS.md"
    assert table in doc.read_text(), "docs/ASSUMPTIONS.md is not the contract: regenerate its table"


@pytest.mark.parametrize("deeper, broken", [(0.03, set()), (0.2, {Rule.BESIDE})])
def test_a_car_partly_in_the_ego_lane_beside_it_goes_no_deeper(deeper, broken):
    """Beside the ego, its right side 0.2 m over the lane line (y = 1.75), it drifts ``deeper`` and back:
    within the rule's tolerance it keeps rule BESIDE; further it breaks it."""
    assert (deeper <= Params().prediction.beside_tolerance) == (not broken)
    centre = 1.75 - 0.2 + 0.9
    mon = run(lambda t: (50.0 + EGO_V * t, change(t, 1.0, centre, centre - deeper, 1.0) if t < 3.0
                         else change(t, 3.0, centre - deeper, centre, 1.0), EGO_V))
    assert rules(mon) == broken


def _lanelets():
    """One straight lane drawn as two lanelets, a (x 0-100) and its successor b (x 100-300)."""
    from verifier.road import parse_road_map

    line = lambda x0, x1: [[float(x), 0.0] for x in range(x0, x1 + 1, 5)]      # noqa: E731
    return parse_road_map({"format": "fsgw-road-map", "version": 1, "name": "lanelets", "lanes": [
        {"id": "a", "centerline": line(0, 100), "width": 3.5, "speed_limit": 30.0, "successors": ["b"]},
        {"id": "b", "centerline": line(100, 300), "width": 3.5, "speed_limit": 30.0}]})


@pytest.mark.parametrize("follower_v, blamed", [(10.0, True), (2.0, False)])
def test_a_follower_stays_one_when_the_ego_passes_into_the_next_lanelet(follower_v, blamed):
    """The ego crosses from lanelet a into b at 2 m/s; a faster car behind it, still in a, reaches its rear
    (the footprints meet): it ran into the ego from behind, though the ego's lanelet changed meanwhile."""
    mon = ContractMonitor(_lanelets(), Params())
    p = Params().vehicle
    for i in range(16):
        t = i * DT
        ego = SimpleNamespace(x=99.0 + 2.0 * t, y=0.0, yaw=0.0, v=2.0)
        other = SimpleNamespace(obj_id=7, cls=CAR, x=91.4 + follower_v * t, y=0.0, yaw=0.0, v=follower_v, a=0.0,
                                length=4.5, width=1.8)
        mon.observe(t, ego, [other])
        if other.x + 2.25 >= ego.x - p.rear_overhang:       # the footprints meet
            assert other.x + 2.25 < 100.0                      # the car is still wholly in lanelet a
            mon.collided(t, 7)
            break
    assert (rules(mon) == {Rule.FOLLOWER}) == blamed


def run_with_ego(ego_y, path_of_other, seconds: float) -> ContractMonitor:
    """As ``run``, the ego's lateral position ego_y(t) (its left side over the lane line above y = 0.75)."""
    mon = ContractMonitor(road("straight_2lane_shoulder"), Params())
    for i in range(int(seconds / DT) + 1):
        t = i * DT
        ego = SimpleNamespace(x=50.0 + EGO_V * t, y=ego_y(t), yaw=0.0, v=EGO_V)
        x, y, v = path_of_other(t)
        mon.observe(t, ego, [SimpleNamespace(obj_id=7, cls=CAR, x=x, y=y, yaw=0.0, v=v, a=0.0, length=4.5,
                                             width=1.8)])
    return mon


@pytest.mark.parametrize("ego_y, broken", [(0.9, {Rule.FOLLOWER}), (0.0, set())])
def test_a_car_behind_in_the_lane_the_ego_reaches_into_is_its_follower_there(ego_y, broken):
    """The ego's footprint 0.15 m over the line into the left lane (ego_y 0.9): a faster car 20 m behind in
    that lane that passes it there has left its place behind the ego in a lane the ego is in; with the ego
    wholly in its own lane the same pass keeps the contract."""
    mon = run_with_ego(lambda t: ego_y, lambda t: (30.0 + 18.0 * t, 3.5, 18.0), seconds=6.0)
    assert rules(mon) == broken


def test_a_car_beside_when_the_ego_reaches_into_its_lane_is_not_blamed_for_a_collision():
    """The ego drifts 0.15 m over the line beside a car in the left lane: that car was there first (a
    leader in that lane, not a changer nor a follower), a collision with it is the ego's."""
    mon = run_with_ego(lambda t: change(t, 0.5, 0.0, 0.9, 1.0), lambda t: (50.0 + EGO_V * t, 2.7, EGO_V),
                       seconds=2.0)
    mon.collided(2.0, 7)
    assert rules(mon) == set()
