"""Map-size benchmark: start-up (Verifier.prepare) time, memory and verification time on synthetic grid
towns of growing size (tests.scenes.grid_town: 4 n (n - 1) lanes).

    python bench/map_bench.py [--sizes 4,6,8] [--json PATH]

Each size runs in a fresh process (so the memory figure is that map's); 32 cars on random lanes, the ego
on a lane near the town's centre, 30 verifications. Times are of one run on this machine (noisy).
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


def one(n: int) -> dict:
    from verifier import ObjClass, Obstacle, Scene, Verifier
    from tests.scenes import ego_from, grid_town, lane_trajectory
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    m = grid_town(n)
    v = Verifier(m)
    t = time.perf_counter()
    routes = v.prepare()
    prepare_s = time.perf_counter() - t
    rng = np.random.default_rng(n)
    ids = sorted(m.lanes)
    lane = m.lanes[f"h{n // 2}_{max(n // 2 - 1, 0)}_e"]
    intended = lane_trajectory(lane, 5.0, 10.0, 0.0, v_max=lane.speed_limit)
    cars = []
    for i in range(32):
        ln = m.lanes[ids[int(rng.integers(len(ids)))]]
        s = float(rng.uniform(5.0, ln.length - 5.0))
        x, y = ln.frame.to_cartesian(s, 0.0)
        cars.append(Obstacle(i, ObjClass.CAR, 0.0, float(x), float(y), float(ln.frame.heading_at(s)),
                             float(rng.uniform(0.0, ln.speed_limit)), 4.5, 1.9))
    scene = Scene(ego_from(intended), tuple(cars), intended)
    ms = []
    for _ in range(30):
        ms.append(v.verify(scene).timings_ms["total"])
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"grid": n, "lanes": len(m.lanes), "routes": routes, "prepare_s": prepare_s,
            "memory_mb": (rss - rss0) / 1024.0, "verify_median_ms": float(np.median(ms)),
            "verify_p99_ms": float(np.percentile(ms, 99))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="4,6,8", help="grid sizes n (comma-separated)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one(args.one)))
        return 0
    rows = []
    print(f"{'grid':>4} {'lanes':>6} {'routes':>7} {'prepare s':>10} {'memory MB':>10} "
          f"{'verify median ms':>17} {'p99 ms':>7}")
    for n in (int(s) for s in args.sizes.split(",")):
        out = subprocess.run([sys.executable, __file__, "--one", str(n)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(f"{r['grid']:>4} {r['lanes']:>6} {r['routes']:>7} {r['prepare_s']:>10.1f} {r['memory_mb']:>10.0f} "
              f"{r['verify_median_ms']:>17.2f} {r['verify_p99_ms']:>7.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"maps": rows}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
