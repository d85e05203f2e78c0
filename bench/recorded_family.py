"""The "recorded-us101" family of bench/verifier_bench.py: real recorded scenes (CommonRoad files), each
recorded vehicle in turn the ego with its recorded future as the intended trajectory, every 0.5 s, all other
recorded road users as obstacles (the cycles of ``hil-sim replay-study``). One verifier per file, prepared
first, verifies the cycles in order (warm starts carry as in the study) with the work model's budget, so
the verdicts are the study's on any load; the times are this machine's.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

from bench.qp_tally import VerificationMeter
from hil_sim.commonroad import load_commonroad
from hil_sim.study import recorded_scene, study_times
from verifier import Params, Verifier
from verifier.budget import ModelledBudget

PERIOD = 0.5        # [s] between the cycles of one vehicle, as the study's default


def recorded_family(paths: list[Path], limit: int) -> dict:
    """The family's row: CPU and wall time per verification (median, p99), verified share, obstacle counts and
    QPs per verification over at most ``limit`` cycles, shared evenly between the files."""
    acc = {"cpu": [], "wall": [], "obstacles": [], "lon": [], "lat": [], "verified": 0, "answered": Counter()}
    for path in paths:
        _measure_file(path, max(1, limit // len(paths)), acc)
    cpu, wall = np.array(acc["cpu"]), np.array(acc["wall"])
    return {"name": "recorded-us101", "files": [p.name for p in paths], "runs": int(cpu.size),
            "obstacles": float(np.median(acc["obstacles"])), "obstacles_max": int(max(acc["obstacles"])),
            "cpu_median_ms": float(np.median(cpu)), "cpu_p99_ms": float(np.percentile(cpu, 99)),
            "wall_median_ms": float(np.median(wall)), "wall_p99_ms": float(np.percentile(wall, 99)),
            "verified": acc["verified"], "lon_qps_per_verification": float(np.mean(acc["lon"])),
            "lat_qps_per_verification": float(np.mean(acc["lat"])), "qps_answered_by": dict(acc["answered"])}


def _measure_file(path: Path, limit: int, acc: dict) -> None:
    rec = load_commonroad(path)
    params = Params()
    verifier = Verifier(rec.road, params)
    verifier.prepare()
    meter = VerificationMeter(verifier)
    done = 0
    for track, t in study_times(rec, PERIOD):
        scene = recorded_scene(rec, track, t, params)
        if scene is None:
            continue
        m = meter.verify(scene, budget=ModelledBudget(math.inf))
        acc["cpu"].append(m.cpu_ms)
        acc["wall"].append(m.wall_ms)
        acc["obstacles"].append(len(scene.obstacles))
        acc["verified"] += m.verdict.verified
        for k, n in m.qps.items():
            acc[k].append(n)
        acc["answered"].update(m.answered)
        done += 1
        if done >= limit:
            return
