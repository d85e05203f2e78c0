"""Every library scenario closed-loop over the virtual bus, judged independently (true footprints)."""

import math

import pytest

from hil_sim.scenario import unmet_expectations
from hil_sim.runner import run_scenario
from hil_sim.scenario import library, load_scenario


@pytest.mark.parametrize("name", library())
def test_library_scenario(name):
    sc = load_scenario(name)
    r = run_scenario(sc)
    assert r.assumptions_kept, r.violations
    assert not r.collision, r.collided_with
    assert unmet_expectations(sc, r) == []
    assert r.min_distance > 0.0
    assert r.inconsistent == 0          # the independent check never refused a verified trajectory


def test_paper_outcomes_in_closed_loop():
    a = run_scenario(load_scenario("static-obstacle"))
    front = a.final["x"] + math.cos(a.final["yaw"]) * (4.5 - 0.75)
    assert a.final["v"] < 0.05 and front < 58.0 and a.final["lane"] == "east_in"      # stops before it
    b = run_scenario(load_scenario("cut-in"))
    assert b.failsafe_lanes[-1] == "shoulder" and b.interventions >= 1                # swerves to the shoulder
    c = run_scenario(load_scenario("pedestrian"))
    assert c.failsafe_lanes[-1] == "left" and c.final["x"] > 70.0                     # swerves left, passes
    assert c.max_lat_acc <= 8.0 + 0.2                                                 # within the friction limit


def test_plots_are_written(tmp_path):
    from hil_sim.plots import plot_run

    sc = load_scenario("cut-in")
    r = run_scenario(sc, record=True)
    p = plot_run(r, sc.road(), tmp_path / "cut-in.png")
    assert p.exists() and p.stat().st_size > 20_000
    assert r.trace["verified"] and r.trace["intended"]
