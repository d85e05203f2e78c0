"""Share of time in FAILSAFE and the reasons verifications fail, closed loop (lock-step, virtual bus).

    python bench/failsafe_share.py [--seeds 20] [--json PATH]

Runs every scenario of the library and seeds 0..N-1 of the random-malicious family through the gateway
and prints, per run and in total: the time the vehicle spent executing a fail-safe part, the collisions,
and the most frequent reasons a cycle's verification failed (first clause of the verdict's reason).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil_sim.runner import run_scenario  # noqa: E402
from hil_sim.scenario import family, library, load_scenario  # noqa: E402


def _reason_key(reason: str) -> str:
    """The kind of a verdict's reason without its numbers (so that reasons of one kind count together)."""
    head = reason.split(";")[0]
    return re.sub(r"-?\d+(\.\d+)?", "#", head)[:110]


def measure(sc) -> dict:
    reasons: Counter = Counter()
    check: list[tuple[float, float, float]] = []      # independent check wall, CPU; the verification's total

    def on_cycle(gw, t, cmd) -> None:
        rec = gw.last_record
        if rec is not None and rec.verdict != "VERIFIED" and rec.reason:
            reasons[_reason_key(rec.reason)] += 1
        if rec is not None and "independent_check" in rec.stages_ms:
            check.append((rec.stages_ms["independent_check"], rec.stages_ms["independent_check_cpu"],
                          rec.stages_ms.get("total", float("nan"))))

    r = run_scenario(sc, on_cycle=on_cycle)
    return {"name": sc.name, "duration_s": sc.duration, "failsafe_s": r.time_failsafe_s,
            "failsafe_share": r.time_failsafe_s / sc.duration, "collision": r.collision,
            "interventions": r.interventions, "inconsistent": r.inconsistent, "reasons": dict(reasons),
            "independent_check_ms": check}


def check_summary(chk: np.ndarray) -> dict:
    """The independent check's cost per verified trajectory (wall, CPU) beside its verification's."""
    if not len(chk):
        return {"checked": 0}
    return {"checked": len(chk), "wall_ms_median": float(np.median(chk[:, 0])),
            "wall_ms_p99": float(np.percentile(chk[:, 0], 99)), "cpu_ms_median": float(np.median(chk[:, 1])),
            "cpu_ms_p99": float(np.percentile(chk[:, 1], 99)),
            "verification_wall_ms_median": float(np.nanmedian(chk[:, 2]))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    warnings.filterwarnings("ignore")
    scenes = [load_scenario(n) for n in library()] + [family("random-malicious", s) for s in range(a.seeds)]
    rows = []
    for sc in scenes:
        row = measure(sc)
        rows.append(row)
        print(f"{row['name']:24s} failsafe {row['failsafe_s']:5.2f} s of {row['duration_s']:4.1f} s "
              f"({100 * row['failsafe_share']:4.1f} %)  collision {row['collision']}  refused by the independent "
              f"check {row['inconsistent']}", flush=True)
    total = sum(r["duration_s"] for r in rows)
    fs = sum(r["failsafe_s"] for r in rows)
    reasons = Counter()
    for r in rows:
        reasons.update(r["reasons"])
    print(f"\ntotal: FAILSAFE {fs:.1f} s of {total:.0f} s ({100 * fs / total:.1f} %), "
          f"collisions {sum(r['collision'] for r in rows)} of {len(rows)} runs, "
          f"refused by the independent check {sum(r['inconsistent'] for r in rows)}")
    chk = np.array([c for r in rows for c in r.pop("independent_check_ms")]).reshape(-1, 3)
    check = check_summary(chk)
    if len(chk):
        print(f"independent check on {len(chk)} verified trajectories: wall median {np.median(chk[:, 0]):.2f} ms, "
              f"p99 {np.percentile(chk[:, 0], 99):.2f} ms; CPU median {np.median(chk[:, 1]):.2f} ms, "
              f"p99 {np.percentile(chk[:, 1], 99):.2f} ms; its verification's median {np.nanmedian(chk[:, 2]):.2f} ms")
    print("most frequent reasons a verification failed (cycles):")
    for k, n in reasons.most_common(10):
        print(f"  {n:5d}  {k}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"runs": rows, "failsafe_s": fs, "duration_s": total,
                                      "failsafe_share": fs / total, "reasons": dict(reasons),
                                      "independent_check": check}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
