"""The verifier's verdicts on the paper's three experiments, on two sweeps of them (a static obstacle in the
ego's lane 8-60 m ahead; the cut-in car from ahead of the ego to beside it) and on the benchmark's scenes
(both families, 8 and 32 cars, 12 online cycles each), compared with ``tests/data/golden_verdicts.json``: a change meant
to keep behaviour (a restructuring) must leave every verdict, time-to-react and fail-safe end state as it
was. The budget is modelled (work units, not wall clock), so the verdicts do not depend on the machine.

    python -m tests.verifier.test_golden_verdicts --write      # after a change meant to alter verdicts
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from bench.verifier_bench import episode
from tests.scenes import cut_in_scene, pedestrian_scene, static_obstacle_scene
from tests.scenes import ego_from, lane_trajectory, road
from verifier import ObjClass, Obstacle, Scene, Verdict, Verifier, load_road_map, sample_map_path
from verifier.budget import ModelledBudget

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_verdicts.json"


def summary(v: Verdict) -> dict:
    """What a restructuring must keep: the outcome, the time-to-react, where the executed motion ends."""
    row = {"verified": v.verified, "failure": v.failure.name if v.failure else None,
           "failsafe_start_index": v.failsafe_start_index,
           "time_to_react": None if math.isnan(v.time_to_react) else round(v.time_to_react, 3)}
    if v.trajectory is not None:
        tr = v.trajectory
        row["end"] = [round(float(q[-1]), 2) for q in (tr.x, tr.y, tr.v)]
    return row


def verdicts() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for make in (static_obstacle_scene, cut_in_scene, pedestrian_scene):
        m, scene = make()
        out[make.__name__] = [summary(Verifier(m).verify(scene, ModelledBudget(math.inf)))]
    out.update(sweeps())
    curved = load_road_map(sample_map_path("curved_3lane"))
    for family in ("mixed", "behind"):
        for n in (8, 32):
            rng = np.random.default_rng(1000 + n)
            ver = Verifier(curved)                     # one verifier per episode: warm starts carry over
            out[f"{family}_{n}"] = [summary(ver.verify(s, ModelledBudget(math.inf)))
                                    for s in episode(curved, n, rng, 12, family=family)]
    return out


def sweeps() -> dict[str, list[dict]]:
    """Scenes from verifiable to unverifiable, so that the file holds both outcomes."""
    m = road("straight_2lane_shoulder")
    intended = lane_trajectory(m.lanes["right"], 40.0, 15.0, 0.0)
    ver = Verifier(m)
    static = [Scene(ego_from(intended), (Obstacle(1, ObjClass.STATIC, 0.0, 40.0 + gap, 0.0, 0.0, 0.0, 4.0, 2.0),),
                    intended) for gap in (8.0, 12.0, 16.0, 20.0, 30.0, 45.0, 60.0)]
    cut_in = [Scene(ego_from(intended), (Obstacle(7, ObjClass.CAR, 0.0, x, 2.6, -0.15, 4.0, 4.5, 1.9),), intended)
              for x in (84.0, 70.0, 60.0, 50.0, 45.0, 40.0)]
    return {name: [summary(ver.verify(s, ModelledBudget(math.inf))) for s in scenes]
            for name, scenes in (("static_gap", static), ("cut_in_position", cut_in))}


def test_verdicts_are_the_golden_ones():
    golden = json.loads(GOLDEN.read_text())
    now = verdicts()
    assert set(now) == set(golden)
    for name, rows in golden.items():
        for i, (want, got) in enumerate(zip(rows, now[name], strict=True)):
            assert got == want, f"{name} cycle {i}: {got} != {want}"
    assert any(r["verified"] for rows in golden.values() for r in rows)        # the file checks something
    assert not all(r["verified"] for rows in golden.values() for r in rows)


if __name__ == "__main__":
    if "--write" in sys.argv:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(verdicts(), indent=1) + "\n")
    print(json.dumps(verdicts(), indent=1))
