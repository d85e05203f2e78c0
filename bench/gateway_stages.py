"""Gateway CPU per cycle by stage, lock-step: the closed loop (hil_sim) with 32 IDM cars in platoons ahead
of the ego on the curved 3-lane map (episodes of 10 s, the platoons' speeds drawn per episode), every frame
signed (SecOC), the gateway stepped at its period on the simulation clock with the modelled budget (so the
verdicts are those of any machine), each stage's CPU time on the gateway's thread measured around it.

    python bench/gateway_stages.py [--cycles 2000] [--objects 32] [--json PATH]

Stages: ``receive`` (drain and check the frames: CRC, SecOC, decode, assembly), ``command`` (sample and
send GatewayCommand), ``snapshot`` (the Scene from the inputs), ``verification`` (Verifier.verify),
``adoption`` (the independent check), ``send`` (VerifiedTrajectory and status frames), ``ahead`` (routes
built between cycles) and ``other`` (the rest of the cycle: records, diagnostics, garbage collection).
"Outside the verification" is the cycle's CPU less the verification's. Median and p99 over the cycles,
CPU time beside the cycle's wall time; one run on this machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import write_json  # noqa: E402

STAGES = ("receive", "command", "snapshot", "verification", "adoption", "send", "ahead")


class StageMeter:
    """Thread CPU time per stage within the current cycle (wrapping the gateway's methods)."""

    def __init__(self) -> None:
        self.now: dict[str, float] = defaultdict(float)
        self.cycles: list[dict[str, float]] = []

    def wrap(self, owner, name: str, stage: str) -> None:
        fn = getattr(owner, name)

        def timed(*args, **kwargs):
            c = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                self.now[stage] += (time.thread_time() - c) * 1e3

        setattr(owner, name, timed)


EPISODE_S = 10.0    # each episode's length: the map's 350 m lanes hold the traffic this long
SKIP = 10           # each episode's first cycles (start-up transient) are left out


def scenario(n: int, seed: int):
    """n IDM cars in platoons on the three lanes ahead of the ego (speeds drawn per episode)."""
    from hil_sim.scenario import parse_scenario
    rng = np.random.default_rng(seed)
    lanes = ("lane0", "lane1", "lane2")
    speeds = {ln: float(rng.uniform(8.0, 12.0)) for ln in lanes}
    agents = []
    for i in range(n):
        lane = lanes[i % 3]
        s = 60.0 + 16.0 * (i // 3) + (8.0 if lane == "lane1" else 0.0)
        agents.append({"type": "idm", "lane": lane, "s": s, "v": speeds[lane], "v_des": speeds[lane] + 1.0})
    return parse_scenario({"name": f"stages-{n}-{seed}", "map": "curved_3lane", "duration": EPISODE_S,
                           "ego": {"lane": "lane1", "s": 40.0, "v": min(speeds["lane1"], 10.0)},
                           "planner": {"kind": "nominal"}, "agents": agents}, "stages")


def instrument(meter: StageMeter):
    import gateway.app as app
    from gateway.adoption import AdoptionCheck
    from gateway.ahead import RoutesAhead
    from gateway.worker import VerifyWorker
    meter.wrap(app.Gateway, "_read", "receive")
    meter.wrap(app.Gateway, "_command", "command")
    meter.wrap(app.Gateway, "snapshot", "snapshot")
    meter.wrap(VerifyWorker, "verify", "verification")
    meter.wrap(AdoptionCheck, "refusal", "adoption")
    meter.wrap(app, "send_verified", "send")
    meter.wrap(app, "send_status", "send")
    meter.wrap(RoutesAhead, "after_cycle", "ahead")
    step = app.Gateway.step

    def cycle(self, now=None):
        meter.now.clear()
        c, w = time.thread_time(), time.perf_counter()
        try:
            return step(self, now)
        finally:
            row = dict(meter.now)
            row["cycle"] = (time.thread_time() - c) * 1e3
            row["wall"] = (time.perf_counter() - w) * 1e3
            meter.cycles.append(row)

    app.Gateway.step = cycle


def summary(rows: list[dict]) -> dict:
    def st(xs):
        xs = np.asarray(xs, dtype=float)
        return {"median": float(np.median(xs)), "p99": float(np.percentile(xs, 99)), "mean": float(np.mean(xs))}

    out = {k: st([r.get(k, 0.0) for r in rows]) for k in STAGES}
    out["other"] = st([r["cycle"] - sum(r.get(k, 0.0) for k in STAGES) for r in rows])
    out["outside_verification"] = st([r["cycle"] - r.get("verification", 0.0) for r in rows])
    out["cycle_cpu"] = st([r["cycle"] for r in rows])
    out["cycle_wall"] = st([r["wall"] for r in rows])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--objects", type=int, default=32)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    from hil_sim.runner import run_scenario
    meter = StageMeter()
    instrument(meter)
    rows, runs = [], []
    per = int(round(EPISODE_S / 0.05))
    for seed in range(max(1, -(-args.cycles // per))):
        meter.cycles.clear()
        runs.append(run_scenario(scenario(args.objects, seed)))
        rows += meter.cycles[SKIP:]
    s = summary(rows)
    misses = sum(r.deadline_misses for r in runs)
    collisions = sum(r.collision for r in runs)
    nominal = float(np.mean([r.nominal_share for r in runs]))
    refused = sum(r.inconsistent for r in runs)
    print(f"{len(rows)} cycles in {len(runs)} episodes, {args.objects} cars, NOMINAL {100 * nominal:.1f} % of the "
          f"time, deadline misses {misses}, refused by the independent check {refused}, collisions {collisions}")
    print(f"{'stage':>22} {'CPU median ms':>14} {'p99 ms':>8} {'mean ms':>8}")
    for k in (*STAGES, "other", "outside_verification", "cycle_cpu", "cycle_wall"):
        print(f"{k:>22} {s[k]['median']:>14.2f} {s[k]['p99']:>8.2f} {s[k]['mean']:>8.2f}")
    if args.json:
        write_json(args.json, {"cycles": len(rows), "episodes": len(runs), "objects": args.objects,
                               "deadline_misses": misses, "refused": refused, "collisions": collisions,
                               "nominal_share": nominal, "stages_cpu_ms": s})
    return 0


if __name__ == "__main__":
    sys.exit(main())
