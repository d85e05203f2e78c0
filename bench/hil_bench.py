"""HIL benchmark: lock-step batch throughput (simulated seconds per wall second) and the gateway's cycle
statistics during the batch.

    python bench/hil_bench.py [--seeds 20] [--family random-malicious] [--json PATH]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the gateway runs (gateway/__init__.py)

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import write_json  # noqa: E402

from hil_sim.runner import run_scenario  # noqa: E402
from hil_sim.scenario import family  # noqa: E402


def main(argv=None) -> int:
    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--family", default="random-malicious")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    sim_s, cyc_med, cyc_p99, misses, walls = 0.0, [], [], 0, []
    t0 = time.perf_counter()
    for seed in range(a.seeds):
        sc = family(a.family, seed)
        t = time.perf_counter()
        r = run_scenario(sc)
        walls.append(time.perf_counter() - t)
        sim_s += sc.duration
        if r.cycle_ms_median is not None:
            cyc_med.append(r.cycle_ms_median)
            cyc_p99.append(r.cycle_ms_p99)
        misses += r.deadline_misses
    wall = time.perf_counter() - t0
    res = {"runs": a.seeds, "simulated_s": sim_s, "wall_s": wall, "sim_s_per_wall_s": sim_s / wall,
           "cycle_ms": {"median_of_medians": float(np.median(cyc_med)), "max_p99": float(np.max(cyc_p99)),
                        "median_p99": float(np.median(cyc_p99))},
           "deadline_misses": misses, "cycles": int(sim_s / 0.05)}
    print(f"{a.seeds} runs of {a.family}: {sim_s:.0f} s simulated in {wall:.1f} s wall "
          f"-> {res['sim_s_per_wall_s']:.2f} simulated s per wall s (one process, lock-step)")
    print(f"gateway cycle time: median of run medians {res['cycle_ms']['median_of_medians']:.2f} ms, median p99 "
          f"{res['cycle_ms']['median_p99']:.2f} ms, worst p99 {res['cycle_ms']['max_p99']:.2f} ms; "
          f"deadline misses {misses} of {res['cycles']} cycles")
    if a.json:
        write_json(a.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
