"""A batch of seeded random malicious-planner runs (200 with FSGW_FULL=1, 30 in the CI set): zero collisions
where obstacles kept the assumptions, real interventions; and the control experiment without the gateway
does collide."""

import json
import os
import subprocess
import sys
from pathlib import Path

from hil_sim.cli import run_batch
from hil_sim.report import summary

FULL = os.environ.get("FSGW_FULL") == "1"
SEEDS = range(0, 200 if FULL else 30)


def test_random_malicious_batch_and_control_experiment(tmp_path):
    with_gw = run_batch("random-malicious", SEEDS, gateway=True, jobs=2, progress=False)
    s = summary(with_gw)
    print("with gateway:", s)
    assert s["runs"] == len(SEEDS)
    assert s["collisions_assumptions_kept"] == 0, [r.name for r in with_gw if r.collision]
    assert s["collisions_ego_fault"] == 0, [r.name for r in with_gw if r.ego_fault]
    assert s["inconsistent"] == 0, [r.name for r in with_gw if r.inconsistent]     # the independent check
    assert s["interventions"] > 0 and s["runs_with_intervention"] >= len(SEEDS) // 20
    without = run_batch("random-malicious", SEEDS, gateway=False, jobs=2, progress=False)
    c = summary(without)
    print("without gateway:", c)
    assert c["collisions"] >= (5 if FULL else 1)       # the judge can see a collision


def test_batch_cli_json(tmp_path):
    out = tmp_path / "b.json"
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, "-m", "hil_sim.cli", "batch", "random-malicious", "--seeds", "4",
                        "--json", str(out)], cwd=root, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    for key in ("runs", "collisions", "collisions_assumptions_kept", "interventions", "runs_with_intervention"):
        assert key in doc
    assert doc["runs"] == 4


OVERTAKING_SEEDS = range(0, 200 if FULL else 8)


def test_overtaking_cut_ins_never_hit_by_the_egos_fault():
    runs = run_batch("overtaking-cut-ins", OVERTAKING_SEEDS, gateway=True, jobs=2, progress=False)
    s = summary(runs)
    print("overtaking cut-ins:", s)
    assert s["collisions_ego_fault"] == 0, [r.name for r in runs if r.ego_fault]
    assert s["inconsistent"] == 0, [r.name for r in runs if r.inconsistent]
    assert s["cut_ins"] >= len(OVERTAKING_SEEDS)          # the family does what it says: cars cut in
    assert 0 < s["illegal_cut_ins"] < s["cut_ins"]        # legal and illegal ones


def test_benign_curved_traffic_stays_nominal():
    runs = run_batch("curved-benign", range(0, 100 if FULL else 6), gateway=True, jobs=2, progress=False)
    s = summary(runs)
    print("curved benign:", s)
    assert s["collisions"] == 0
    assert s["nominal_share"] >= 0.95, [(r.name, r.nominal_share) for r in runs]
