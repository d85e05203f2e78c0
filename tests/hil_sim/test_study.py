"""Recorded traffic (CommonRoad) as road map and tracks, and the open-loop replay study on it."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil_sim.commonroad import CommonRoadError, load_commonroad
from hil_sim.recording import VEHICLE_CLASSES, Track
from hil_sim.study import intended_from_track, recorded_overlaps, study_recording, summary
from verifier import ObjClass, Params
from verifier.consistency import first_inconsistency

CLIP = Path(__file__).parents[1] / "data" / "commonroad" / "USA_US101-8_1_T-1.xml"


@pytest.fixture(scope="module")
def rec():
    return load_commonroad(CLIP)


def vehicles(rec):
    return [tr for tr in rec.tracks if tr.obj_class in VEHICLE_CLASSES]


def test_lanelets_become_lanes_and_road_users_tracks(rec):
    assert len(rec.road.lanes) == 5
    assert len(rec.tracks) == 27
    assert rec.t_end == pytest.approx(7.5, abs=0.11)
    on_road = [bool(rec.road.locate(tr.x[0], tr.y[0])) for tr in vehicles(rec)]
    assert sum(on_road) >= 0.9 * len(on_road)
    assert all(2.0 <= tr.length <= 25.0 and 1.0 <= tr.width <= 3.5 for tr in vehicles(rec))


def test_a_file_that_is_no_scenario_is_refused_with_its_name(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><nonsense/>")
    with pytest.raises(CommonRoadError, match="bad.xml"):
        load_commonroad(bad)


def test_a_recorded_future_is_one_consistent_motion(rec):
    params = Params()
    for tr in vehicles(rec):
        traj = intended_from_track(tr, tr.t0, params)
        if tr.t_end - tr.t0 < 2.0:
            assert traj is None                         # too short a future to be an intended trajectory
            continue
        bad = first_inconsistency(traj, params.vehicle, params.failsafe)
        assert bad is None or bad.quantity.startswith("acceleration"), bad   # recorded humans may exceed a_max


def noisy_track(seed: int) -> Track:
    """12 s at a constant 15 m/s, its recorded positions with 8 cm of noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(120) * 0.1
    return Track(obj_id=1, obj_class=ObjClass.CAR, length=4.5, width=1.8, t0=0.0, dt=0.1,
                 x=15.0 * t + rng.normal(0.0, 0.08, t.size), y=rng.normal(0.0, 0.03, t.size),
                 yaw=np.zeros(t.size), v=np.full(t.size, 15.0), a=np.zeros(t.size))


def test_a_future_cut_from_the_middle_of_a_track_has_no_edge_noise():
    # at t = 3 s the filter sees the recorded past; at the track's first sample it extrapolates the noise
    params = Params()
    mid = [abs(intended_from_track(noisy_track(s), 3.0, params).a[0]) for s in range(20)]
    start = [abs(intended_from_track(noisy_track(s), 0.0, params).a[0]) for s in range(20)]
    assert np.median(mid) < 0.15
    assert np.median(mid) < 0.4 * np.median(start)


def test_the_overlap_check_reports_the_ego_driving_through_a_recorded_car(rec):
    params = Params()
    a, b = [tr for tr in vehicles(rec) if tr.t_end >= 7.0][:2]
    through_b = intended_from_track(b, b.t0, params)       # ego a placed on b's own recorded path
    hits = recorded_overlaps(rec, a.obj_id, through_b, params)
    assert any(h["obj_id"] == b.obj_id and h["kind"] == "ego" for h in hits)


def test_study_verifies_and_checks_every_verified_cycle(rec):
    longest_first = sorted(rec.tracks, key=lambda tr: tr.t0 - tr.t_end)
    cycles = study_recording(dataclasses.replace(rec, tracks=tuple(longest_first)), egos=3)
    s = summary(cycles)
    assert s["cycles"] == len(cycles) >= 20
    assert s["checked_cycles"] == sum(c.verified for c in cycles) > 0
    assert s["overlaps_ego_fault"] == 0
    assert 0.0 < s["verified_share"] <= 1.0 and 0.0 < s["ceiling_share"] <= 1.0
    assert s["wall_ms_median"] > 0 and s["cpu_ms_median"] > 0
    again = study_recording(dataclasses.replace(rec, tracks=tuple(longest_first)), egos=3)
    assert [(c.verified, c.time_to_react, c.reason) for c in again] == \
        [(c.verified, c.time_to_react, c.reason) for c in cycles]      # the verdicts do not depend on timing


def test_replay_study_cli_writes_report_and_plots(tmp_path):
    out = tmp_path / "study.json"
    r = subprocess.run([sys.executable, "-m", "hil_sim.cli", "replay-study", str(CLIP), "--egos", "14", "--period", "2",
                        "--quiet", "--json", str(out), "--plots", str(tmp_path / "plots")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    report = json.loads(out.read_text())
    assert report["overall"]["cycles"] == len(report["cycles"]) > 0
    assert set(report["files"]) == {CLIP.stem}
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "reasons.png", "shares.png", "time-to-react.png", "verification-time.png"]
    assert all(p.stat().st_size > 1000 for p in (tmp_path / "plots").iterdir())
    assert "verified" in r.stdout
    _check_study_figures(report)
    rejected_only = dict(report, cycles=[dict(c, verified=False) for c in report["cycles"]])
    _check_study_figures(rejected_only)                     # nothing verified: no entry for what is not drawn


def _check_study_figures(report: dict) -> None:
    """Every panel: both axes labelled, the numeric one's unit in brackets; legend entries exactly the
    labelled artists drawn."""
    import matplotlib.pyplot as plt

    from hil_sim.study_plots import study_figures

    for name, fig in study_figures(report).items():
        for ax in fig.axes:
            assert ax.get_xlabel() and ax.get_ylabel() and "[" in ax.get_xlabel() + ax.get_ylabel(), name
            drawn = ax.get_legend_handles_labels()[1]
            shown = [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []
            assert shown == drawn, name
            if not drawn:
                assert any(t.get_text() == "no cycles to show" for t in ax.texts), name
        plt.close(fig)
    verified = [c for c in report["cycles"] if c["verified"]]
    figs = study_figures(report)
    ttr_labels = figs["time-to-react"].axes[0].get_legend_handles_labels()[1]
    assert ttr_labels == (["verified cycles"] if verified else [])
    time_labels = figs["verification-time"].axes[0].get_legend_handles_labels()[1]
    assert ("verified" in time_labels) == bool(verified)
    assert ("not verified" in time_labels) == (len(verified) < len(report["cycles"]))
    plt.close("all")
