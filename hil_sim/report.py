"""Result tables (text) and batch summaries (JSON)."""

from __future__ import annotations

import numpy as np


def table(results) -> str:
    head = ("scenario", "collision", "assumptions", "interventions", "t_failsafe", "min_dist", "max_decel",
            "max_lat", "cycle_med", "cycle_p99", "misses", "final lane")
    rows = [head]
    for r in results:
        rows.append((r.name, "YES" if r.collision else "no", "kept" if r.assumptions_kept else "broken",
                     str(r.interventions), f"{r.time_failsafe_s:.1f}s",
                     f"{r.min_distance:.2f}" if r.min_distance is not None else "-", f"{r.max_decel:.1f}",
                     f"{r.max_lat_acc:.1f}", f"{r.cycle_ms_median:.1f}" if r.cycle_ms_median is not None else "-",
                     f"{r.cycle_ms_p99:.1f}" if r.cycle_ms_p99 is not None else "-", str(r.deadline_misses),
                     r.final.get("lane", "-")))
    w = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows)


def summary(results) -> dict:
    return {"runs": len(results), "collisions": sum(r.collision for r in results),
            "collisions_assumptions_kept": sum(r.collision and r.assumptions_kept for r in results),
            "collisions_ego_fault": sum(r.ego_fault for r in results),
            "cut_ins": sum(r.cut_ins for r in results),
            "illegal_cut_ins": sum(r.illegal_cut_ins for r in results),
            "inconsistent": sum(r.inconsistent for r in results),
            "interventions": sum(r.interventions for r in results),
            "runs_with_intervention": sum(r.interventions > 0 for r in results),
            "runs_assumptions_broken": sum(not r.assumptions_kept for r in results),
            "nominal_share": float(np.mean([r.nominal_share for r in results])) if results else 0.0,
            "nominal_share_min": min((r.nominal_share for r in results), default=0.0)}
