"""``hil-sim replay-study FILES...``: the replay study over recordings, in parallel per file, with a
progress bar, a JSON report (per file and overall) and plots."""

from __future__ import annotations

import json
import multiprocessing as mp
import sys
from pathlib import Path

from .study import Cycle, as_rows, summary


def _one(job):
    path, speed_limit, period, egos, queue = job
    import warnings

    warnings.filterwarnings("ignore")
    from .commonroad import load_commonroad
    from .study import study_recording

    rec = load_commonroad(path, default_speed_limit=speed_limit)
    cycles = study_recording(rec, period=period, progress=(lambda: queue.put(1)) if queue is not None else None,
                             egos=egos)
    return path, as_rows(cycles)


def run_study(files: list[str], speed_limit: float, period: float, jobs: int, progress: bool = True,
              egos: int | None = None) -> dict:
    """Every file's cycles and the summaries (per file and overall)."""
    from tqdm import tqdm

    manager = mp.Manager()
    queue = manager.Queue() if progress else None
    ctx = mp.get_context("fork" if sys.platform != "win32" else "spawn")
    work = [(f, speed_limit, period, egos, queue) for f in files]
    results: dict[str, list[dict]] = {}
    with ctx.Pool(max(1, min(jobs, len(files)))) as pool:
        pending = pool.map_async(_one, work)
        with tqdm(desc="replay study", unit=" cycles", disable=not progress, file=sys.stderr) as bar:
            while not pending.ready():
                pending.wait(0.2)
                while queue is not None and not queue.empty():
                    bar.update(queue.get())
        for path, rows in pending.get():
            results[path] = rows
    per_file = {Path(p).stem: summary([Cycle(**r) for r in rows]) for p, rows in results.items()}
    every = [Cycle(**r) for rows in results.values() for r in rows]
    return {"files": per_file, "overall": summary(every), "period_s": period,
            "default_speed_limit_m_s": speed_limit, "cycles": [r for rows in results.values() for r in rows]}


def write_report(report: dict, json_path: Path | None, plots: Path | None) -> None:
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(report, indent=1, default=str))
    if plots is not None:
        from .study_plots import plot_study

        plot_study(report, plots)


def print_report(report: dict) -> None:
    print(f"{'file':28s} {'cycles':>6s} {'verified':>9s} {'in full':>8s} {'ceiling':>8s} {'median ms':>9s} "
          f"{'p99 ms':>7s} {'checked':>7s} {'ego-fault overlaps':>18s}")
    for name, s in list(report["files"].items()) + [("overall", report["overall"])]:
        if not s.get("cycles"):
            print(f"{name:28s} {0:6d}")
            continue
        print(f"{name:28s} {s['cycles']:6d} {100 * s['verified_share']:8.1f}% "
              f"{100 * s['verified_in_full_share']:7.1f}% "
              f"{100 * s['ceiling_share']:7.1f}% {s['wall_ms_median']:9.2f} {s['wall_ms_p99']:7.2f} "
              f"{s['checked_cycles']:7d} {s['overlaps_ego_fault']:18d}")
    reasons = report["overall"].get("reasons", {})
    if reasons:
        print("\nmost frequent reasons a cycle was not verified:")
        for k, n in list(reasons.items())[:10]:
            print(f"  {n:6d}  {k}")
