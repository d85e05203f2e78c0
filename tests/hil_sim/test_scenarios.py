"""Every library scenario closed-loop over the virtual bus, judged independently (true footprints)."""

import math

import numpy as np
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


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def _check_figure(fig, r) -> None:
    """Every panel labelled with units; a legend entry for each kind drawn and for nothing else."""
    xy, *profiles = fig.axes
    for ax in fig.axes:
        assert "[" in ax.get_xlabel() and "[" in ax.get_ylabel(), (ax.get_xlabel(), ax.get_ylabel())
    modes = set(r.trace["mode"])
    for ax in profiles:                                       # a band in the legend iff it was commanded
        assert ("FAILSAFE commanded" in _legend(ax)) == (2 in modes)
        assert ("STANDSTILL commanded" in _legend(ax)) == (0 in modes)
    labels = _legend(xy)
    assert "executed (ego rear axle)" in labels
    assert ("other road users (6 times, darker later)" in labels) == any(r.trace["agents"])
    assert ("verified, fail-safe part" in labels) == bool(r.trace["verified"])
    assert len(labels) == len(set(labels))                    # one entry per kind


def test_plots_are_written_with_labels_and_legends(tmp_path):
    import matplotlib.pyplot as plt

    from hil_sim.plots import plot_run, run_figure

    sc = load_scenario("cut-in")
    r = run_scenario(sc, record=True)
    p = plot_run(r, sc.road(), tmp_path / "cut-in.png")
    assert p.exists() and p.stat().st_size > 20_000
    assert r.trace["verified"] and r.trace["intended"]
    fig = run_figure(r, sc.road())
    _check_figure(fig, r)
    plt.close(fig)


def test_a_long_straight_run_is_stretched_across_and_says_so():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hil_sim.plots import fit_view

    fig, (long_ax, short_ax) = plt.subplots(2, 1)
    x = np.linspace(0.0, 1600.0, 400)                          # 1.6 km of straight road, one lane change
    note = fit_view(long_ax, x, np.where(x > 800, 3.5, 0.0))
    (y0, y1) = long_ax.get_ylim()
    assert "not to scale" in note and y1 - y0 < 40.0           # the lanes stay apart on the page
    assert fit_view(short_ax, x[:50] / 8, np.zeros(50)) == "" and short_ax.get_aspect() == 1.0
    plt.close(fig)
