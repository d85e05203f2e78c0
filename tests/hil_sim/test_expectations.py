"""Scenario expectations (hil_sim.scenario.unmet_expectations) judged on hand-made results, and their key check."""

import pytest

from hil_sim.scenario import unmet_expectations
from hil_sim.runner import RunResult
from hil_sim.scenario import ScenarioError, load_scenario, parse_scenario


def _result(final_lane: str, failsafe_lanes: list[str]) -> RunResult:
    return RunResult("x", True, False, True, [], len(failsafe_lanes), 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, None, None, 0,
                     {"x": 0.0, "y": 0.0, "v": 5.0, "yaw": 0.0, "lane": final_lane}, [], failsafe_lanes)


def test_failsafe_lane_is_where_the_last_manoeuvre_ended():
    sc = load_scenario("cut-in")
    assert sc.expect["failsafe_lane"] == "shoulder"
    assert unmet_expectations(sc, _result("right", ["shoulder"])) == []          # drifted back afterwards: fine
    assert unmet_expectations(sc, _result("shoulder", ["shoulder", "right"])) != []
    assert any("no fail-safe manoeuvre" in m for m in unmet_expectations(sc, _result("shoulder", [])))


def test_unknown_expect_key_is_an_error():
    d = {"map": "straight_2lane_shoulder", "ego": {"lane": "right", "s": 0, "v": 1}, "planner": {},
         "expect": {"final_lane": "right", "fianl_mode": "standstill"}}
    with pytest.raises(ScenarioError, match="fianl_mode"):
        parse_scenario(d)
    del d["expect"]["fianl_mode"]
    assert parse_scenario(d).expect == {"final_lane": "right"}
