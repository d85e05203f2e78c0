"""Map-size benchmark: start-up time and memory, route building and verification time on synthetic grid
towns of growing size (tests.scenes.grid_town: 4 n (n - 1) lanes).

    python bench/map_bench.py [--sizes 4,6,10] [--json PATH]

Each size runs in a fresh process (so the memory figures are that map's). Start-up is the gateway's
(gateway.ahead.prepare: the map-wide tables, then routes for at most ahead.STARTUP_S). Then the ego drives
to 40 random lanes of the town; at each, 32 cars on random lanes and, as in the gateway, a verification
("cold": its route may not be built yet, so it may build it), the routes near the ego built ahead
(``prebuild``, between cycles), and 5 more verifications ("warm"). Memory: the process's peak RSS over the
map's start-up and the whole drive (the routes kept are bounded by verifier.routes.ROUTE_CAPACITY). CPU
time (process) beside wall time; one run on this machine (noisy).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PLACES = 40


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _scene(m, lane, rng, v):
    from verifier import ObjClass, Obstacle, Scene
    from tests.scenes import ego_from, lane_trajectory
    ids = sorted(m.lanes)
    intended = lane_trajectory(lane, 5.0, 10.0, 0.0, v_max=lane.speed_limit)
    cars = []
    for i in range(32):
        ln = m.lanes[ids[int(rng.integers(len(ids)))]]
        s = float(rng.uniform(5.0, ln.length - 5.0))
        x, y = ln.frame.to_cartesian(s, 0.0)
        cars.append(Obstacle(i, ObjClass.CAR, 0.0, float(x), float(y), float(ln.frame.heading_at(s)),
                             float(rng.uniform(0.0, ln.speed_limit)), 4.5, 1.9))
    return Scene(ego_from(intended), tuple(cars), intended)


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def one(n: int) -> dict:
    from gateway.ahead import STARTUP_S, prepare
    from gateway.worker import DeadlineBudget
    from verifier import Verifier
    from tests.scenes import grid_town
    rss0 = _rss_mb()
    m = grid_town(n)
    v = Verifier(m)
    (routes, start_ms, start_cpu) = _timed(lambda: prepare(v))
    start_mb = _rss_mb() - rss0
    rng = np.random.default_rng(n)
    driving = sorted(k for k, ln in m.lanes.items() if ln.kind == "driving")
    cold, cold_cpu, warm, built, ahead_ms = [], [], [], 0, []
    for _ in range(PLACES):
        scene = _scene(m, m.lanes[driving[int(rng.integers(len(driving)))]], rng, v)
        _, w, c = _timed(lambda sc=scene: v.verify(sc))
        cold.append(w)
        cold_cpu.append(c)
        k, w, _ = _timed(lambda e=scene.ego: v.prebuild(e.x, e.y, e.yaw, DeadlineBudget(time.perf_counter() + 10.0)))
        built += k
        ahead_ms.append(w)
        warm += [v.verify(scene).timings_ms["total"] for _ in range(5)]
    return {"grid": n, "lanes": len(m.lanes), "startup_s": start_ms / 1e3, "startup_cpu_s": start_cpu / 1e3,
            "startup_budget_s": STARTUP_S, "routes_at_start": routes, "startup_memory_mb": start_mb,
            "peak_memory_mb": _rss_mb() - rss0, "routes_kept": len(v.routes), "routes_built_ahead": built,
            "places": PLACES, "cold_verify_median_ms": float(np.median(cold)),
            "cold_verify_max_ms": float(np.max(cold)), "cold_verify_cpu_median_ms": float(np.median(cold_cpu)),
            "prebuild_median_ms": float(np.median(ahead_ms)), "prebuild_max_ms": float(np.max(ahead_ms)),
            "verify_median_ms": float(np.median(warm)), "verify_p99_ms": float(np.percentile(warm, 99))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="4,6,10", help="grid sizes n (comma-separated)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return 0
    rows = []
    print(f"{'lanes':>6} {'start s':>8} {'cpu s':>6} {'routes':>6} {'start MB':>9} {'peak MB':>8} {'kept':>5} "
          f"{'cold ms med/max':>16} {'ahead ms med/max':>17} {'warm ms med/p99':>16}")
    for n in (int(s) for s in args.sizes.split(",")):
        out = subprocess.run([sys.executable, __file__, "--one", str(n)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{r['lanes']:>6} {r['startup_s']:>8.2f} {r['startup_cpu_s']:>6.2f} {r['routes_at_start']:>6} "
              f"{r['startup_memory_mb']:>9.0f} {r['peak_memory_mb']:>8.0f} {r['routes_kept']:>5} "
              f"{r['cold_verify_median_ms']:>7.1f}/{r['cold_verify_max_ms']:<8.1f} "
              f"{r['prebuild_median_ms']:>7.1f}/{r['prebuild_max_ms']:<9.1f} "
              f"{r['verify_median_ms']:>7.2f}/{r['verify_p99_ms']:<8.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"maps": rows}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
