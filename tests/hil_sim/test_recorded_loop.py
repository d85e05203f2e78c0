"""Closed loop on recorded traffic: the recorded road users replayed, one recorded car replaced by the ego
and driven by the nominal planner through the gateway over CAN."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil_sim.commonroad import load_commonroad
from hil_sim.recorded_loop import RecordingError, recorded_scenario
from hil_sim.runner import run_scenario

CLIP = Path(__file__).parents[1] / "data" / "commonroad" / "USA_US101-8_1_T-1.xml"


@pytest.fixture(scope="module")
def rec():
    return load_commonroad(CLIP)


def test_recorded_car_replaced_by_the_ego(rec, tmp_path):
    sc = recorded_scenario(rec, 35, tmp_path)
    r = run_scenario(sc, record=True)
    assert not r.ego_fault, r.collided_with
    assert r.inconsistent == 0
    assert r.nominal_share > 0.5                     # the gateway verified most of the drive
    t_end = r.trace["t"][-1] + sc.agents[0]["t_offset"]
    others = [tr for tr in rec.tracks if tr.obj_id != 35 and tr.covers(t_end)]
    last = r.trace["agents"][-1]                     # the replayed road users where their records put them
    assert len(last) == len(others) > 5
    for tr in others:
        x, y = tr.state(t_end)[:2]
        assert min((ax - x) ** 2 + (ay - y) ** 2 for ax, ay, *_ in last) < 0.05 ** 2


def test_a_vehicle_with_too_short_a_record_cannot_be_the_ego(rec, tmp_path):
    short = next(tr for tr in rec.tracks if tr.t_end - tr.t0 < 1.0 or tr.t_end < 1.5)
    with pytest.raises(RecordingError, match=str(short.obj_id)):
        recorded_scenario(rec, short.obj_id, tmp_path, t_start=short.t_end - 0.5)


def test_run_recording_cli(tmp_path):
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "hil_sim.cli", "run-recording", str(CLIP), "--ego", "60",
                        "--json", str(out)], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout + p.stderr
    row = json.loads(out.read_text())
    assert row["name"].endswith(":60") and row["ego_fault"] is False
