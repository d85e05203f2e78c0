"""Two ``hil-sim batch FAMILY --seeds N --json`` runs, the second with both cores busy (two busy-loop
processes beside it), compared field by field apart from the wall-clock ones. Writes a JSON summary.

    python scripts/reproducible_batch.py [--family random-malicious] [--seeds 20]
                                         [--out artifacts/batch-reproducible.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WALL_CLOCK_FIELDS = {"cycle_ms_median", "cycle_ms_p99"}
SPIN = "while True: sum(range(10000))"


def batch(family: str, seeds: int, out: Path) -> tuple[dict, float]:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hil_sim.cli", "batch", family, "--seeds", str(seeds), "--jobs", "2",
                    "--json", str(out)], check=True, stdout=subprocess.DEVNULL)
    return json.loads(out.read_text()), time.perf_counter() - t


def differences(a: dict, b: dict) -> list[str]:
    out = [f"summary.{k}" for k in a if k != "results" and a[k] != b.get(k)]
    for ra, rb in zip(a["results"], b["results"], strict=True):
        out += [f"{ra['name']}.{k}" for k in ra if k not in WALL_CLOCK_FIELDS and ra[k] != rb.get(k)]
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--family", default="random-malicious")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--out", default="artifacts/batch-reproducible.json")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    idle, t_idle = batch(a.family, a.seeds, tmp / "idle.json")
    spinners = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(2)]
    try:
        loaded, t_loaded = batch(a.family, a.seeds, tmp / "loaded.json")
    finally:
        for p in spinners:
            p.kill()
    diff = differences(idle, loaded)
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True)
    commit = head.stdout.strip() or None
    doc = {"commit": commit, "family": a.family, "seeds": a.seeds, "busy_loops_beside_the_second": 2,
           "wall_s": [t_idle, t_loaded],
           "ignored_wall_clock_fields": sorted(WALL_CLOCK_FIELDS), "differences": diff,
           "identical": not diff, "interventions": idle["interventions"],
           "cycle_ms_median": [[r["cycle_ms_median"] for r in d["results"]] for d in (idle, loaded)]}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: v for k, v in doc.items() if k != "cycle_ms_median"}))
    return 0 if not diff else 1


if __name__ == "__main__":
    sys.exit(main())
