"""``fsgw top``: the dashboard's essentials in the terminal, refreshing live (one row per vehicle)."""

from __future__ import annotations

import sys
import time

from .store import FleetStore


def _f(x, d: int = 1) -> str:
    return "-" if x is None else f"{x:.{d}f}"


def render(snap: dict, width: int = 132) -> str:
    """The fleet as a text table (pure: snapshot in, text out)."""
    head = (f"{'VEHICLE':14s} {'STATE':7s} {'MODE':10s} {'VERDICT':12s} {'CYCLE':>8s} {'MED ms':>7s} "
            f"{'P99 ms':>7s} {'BUDGET':>6s} {'INTERV':>6s}  FAULTS / LAST INTERVENTION")
    lines = [f"fsgw top - {time.strftime('%H:%M:%S')} - {len(snap['vehicles'])} vehicle(s)", head]
    for v in snap["vehicles"]:
        last = v.get("last") or {}
        cm = v.get("cycle_ms") or {}
        tail = ",".join(v.get("faults") or []) or "-"
        if v.get("interventions"):
            iv = v["interventions"][-1]
            tail += f" / t={_f(iv.get('t'), 1)} s TTR {_f(iv.get('time_to_react'), 2)} s {iv.get('reason', '')}"
        lines.append(f"{v['vid'][:14]:14s} {v['state']:7s} {last.get('mode', '-'):10s} {last.get('verdict', '-'):12s} "
                     f"{str(last.get('cycle', '-')):>8s} {_f(cm.get('median')):>7s} {_f(cm.get('p99')):>7s} "
                     f"{_f(v.get('budget_ms'), 0):>6s} {v.get('interventions_total', 0):>6d}  {tail}"[:width])
    c = snap.get("counters", {})
    lines.append(f"samples {c.get('received', 0)}, malformed {c.get('malformed', 0)}, "
                 f"oversized {c.get('oversized', 0)}, unknown keys {c.get('unknown_key', 0)}")
    return "\n".join(lines)


def run_top(store: FleetStore, interval: float = 0.5, iterations: int | None = None, out=sys.stdout) -> None:
    tty = out.isatty()
    n = 0
    while iterations is None or n < iterations:
        text = render(store.snapshot(detail=False))
        out.write(("\x1b[H\x1b[2J" if tty else "") + text + "\n" + ("" if tty else "\n"))
        out.flush()
        n += 1
        if iterations is None or n < iterations:
            time.sleep(interval)
