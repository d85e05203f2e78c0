"""Soak: one gateway for N cycles at 20 Hz with traffic, closed loop with the HIL simulator.

    python bench/soak.py --cycles 20000 --json out/soak.json            # lock-step (as fast as it goes)
    python bench/soak.py --cycles 72000 --realtime --json out/soak.json  # one hour on the wall clock

The same Gateway object (as in the service: one process, one bus) runs scenario after scenario of the
randomized family back to back (the simulator restarts the world, the gateway keeps running). Prints and
writes {"cycles", "memory_growth_mb", "deadline_misses", "cycle_ms": {"median", "p99"}, ...}. Memory growth
is the RSS (after gc and malloc_trim) at the end minus after the warm-up (medians of the first and last
three scenario runs), so one-off caches and the allocator's first growth do not count.

A stall probe runs beside the gateway in a process of its own (sleeping 1 ms at a time and recording
every wake-up more than 5 ms late on the system-wide monotonic clock): a deadline miss that overlaps a
probe stall happened while the machine, not only our process, stood still ("host_stalls" in the JSON).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the gateway runs (gateway/__init__.py)

import argparse
import gc
import json
import sys
import time
import warnings
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import write_json  # noqa: E402
from bench.stall_probe import StallProbe, stall_counts  # noqa: E402

from gateway.app import Gateway  # noqa: E402
from gateway.runtime import realtime_tuning  # noqa: E402
from gateway.config import BudgetMode, Config, ZenohConfig  # noqa: E402
from hil_sim.frames import signing_codecs  # noqa: E402
from hil_sim.runner import run_scenario  # noqa: E402
from hil_sim.scenario import family  # noqa: E402


def rss_mb() -> float:
    """Resident set size after a GC and malloc_trim (so freed heap is not counted as held)."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def soak(cycles: int, fam: str = "random-malicious", realtime: bool = False, progress: bool = True) -> dict:
    sc0 = family(fam, 0)
    mode = BudgetMode.WALL_CLOCK if realtime else BudgetMode.MODELLED    # lock-step: the same on any load
    cfg = Config(map_path=f"sample:{sc0.map}", zenoh=ZenohConfig(enabled=False), budget_mode=mode)
    gw_bus = can.Bus(interface="virtual", channel="fsgw-soak", receive_own_messages=False, ignore_config=True)
    sim_bus = can.Bus(interface="virtual", channel="fsgw-soak", receive_own_messages=False, ignore_config=True)
    t = 100.0
    gw = Gateway(gw_bus, cfg, codec=signing_codecs()[0], clock=lambda: t)   # the runs sign (SecOC)
    gc_was_on = gc.isenabled()
    realtime_tuning()                                  # as the service does after start-up
    cycle_ms: list[float] = []
    rss: list[tuple[int, float]] = []
    runs = collisions = 0
    rss_warm = None
    wall0 = time.perf_counter()

    miss_windows: list[tuple[float, float]] = []     # monotonic [start, end] of each cycle with a miss
    misses_seen = [0]

    def on_cycle(g, now, cmd) -> None:
        cycle_ms.append(g.last_record.cycle_ms)
        if g.stats.deadline_misses != misses_seen[0]:
            misses_seen[0] = g.stats.deadline_misses
            end = time.monotonic()
            miss_windows.append((end - g.last_record.cycle_ms / 1e3 - 0.005, end))

    probe = StallProbe().start()
    seed = 0
    while gw.stats.cycles < cycles:
        sc = family(fam, seed)
        if sc.map != sc0.map:
            seed += 1
            continue
        r = run_scenario(sc, config=cfg, bus_pair=(gw_bus, sim_bus), gw=gw, t_base=t, on_cycle=on_cycle,
                         realtime=realtime)
        runs += 1
        collisions += int(r.collision)
        t += sc.duration + 2.0          # the next run's vehicle is elsewhere: a restart of the ego stream
        seed += 1
        m = rss_mb()
        if rss_warm is None:
            rss_warm = m
        rss.append((gw.stats.cycles, m))
        if progress and runs % 5 == 0:
            el = time.perf_counter() - wall0
            print(f"  {gw.stats.cycles}/{cycles} cycles, {el:.0f} s, RSS {rss[-1][1]:.1f} MB, "
                  f"misses {gw.stats.deadline_misses}", file=sys.stderr, flush=True)
    stalls = probe.stop()
    gw.close()
    gw_bus.shutdown()
    sim_bus.shutdown()
    if gc_was_on:                                      # a library call (tests): leave the process as found
        gc.enable()
        gc.unfreeze()
    arr = np.array(cycle_ms)
    growth = rss[-1][1] - rss_warm if len(rss) < 6 else \
        float(np.median([m for _, m in rss[-3:]]) - np.median([m for _, m in rss[:3]]))
    # the trend over the second half, per 10k cycles: a leak shows as a steady slope, not a one-off step
    half = [(c, m) for c, m in rss if c >= rss[len(rss) // 2][0]]
    slope = float(np.polyfit([c for c, _ in half], [m for _, m in half], 1)[0] * 1e4) if len(half) >= 3 else None
    return {"cycles": int(gw.stats.cycles), "memory_growth_mb": round(growth, 2),
            "deadline_misses": int(gw.stats.deadline_misses),
            # on time, but the search stopped early on the budget (conservative: fewer or earlier cuts)
            "budget_exhausted": int(gw.stats.budget_exhausted),
            "cycle_ms": {"median": float(np.median(arr)), "p99": float(np.percentile(arr, 99)),
                         "max": float(arr.max())},
            "rss_mb": {"after_warmup": round(rss_warm, 1), "end": round(rss[-1][1], 1)},
            "rss_slope_mb_per_10k_cycles_second_half": None if slope is None else round(slope, 3),
            "host_stalls": _stall_summary(stalls, miss_windows, time.perf_counter() - wall0),
            # each discarded late verification: its wall time against the CPU time its thread got
            "late_verifications": [{"cycle": lv.cycle, "wall_ms": round(lv.wall_ms, 1),
                                    "thread_cpu_ms": round(lv.thread_cpu_ms, 1), "stages_ms": lv.stages_ms}
                                   for lv in gw.worker.late],
            "scenario_runs": runs, "collisions": collisions, "realtime": realtime,
            "verified": int(gw.stats.verified), "verifications": int(gw.stats.verifications),
            "wall_s": round(time.perf_counter() - wall0, 1)}


def _stall_summary(stalls: list[tuple[float, float]], misses: list[tuple[float, float]],
                   wall_s: float | None = None) -> dict:
    """The probe's stalls, how many deadline misses overlap one (and the longest stall each overlaps), and
    the chance that a window as long as a miss's cycle overlaps a stall at random (their union's share
    of the run: the baseline to compare "misses overlapping a stall" with)."""
    longest = [max((d for s0, d in stalls if s0 < m1 and s0 + d > m0), default=0.0) for m0, m1 in misses]
    out = dict(stall_counts(stalls), misses_overlapping_a_stall=int(sum(d > 0 for d in longest)),
               miss_count=len(misses), longest_stall_per_miss_ms=[round(d * 1e3, 1) for d in longest])
    if wall_s and misses:
        w = float(np.mean([m1 - m0 for m0, m1 in misses]))
        out["chance_overlap"] = round(min(1.0, sum(d + w for _, d in stalls) / wall_s), 4)
    return out


def main(argv=None) -> int:
    warnings.filterwarnings("ignore")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--family", default="random-malicious")
    ap.add_argument("--realtime", action="store_true", help="pace by the wall clock (20 Hz for real)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    res = soak(a.cycles, a.family, a.realtime)
    print(json.dumps(res, indent=2))
    ok_mem = res["memory_growth_mb"] < 5.0
    print(f"memory growth {res['memory_growth_mb']:.2f} MB (target < 5: {'met' if ok_mem else 'NOT met'}); "
          f"deadline misses {res['deadline_misses']} (target 0: {'met' if not res['deadline_misses'] else 'NOT met'}); "
          f"verifications stopped early on the budget {res['budget_exhausted']} of {res['verifications']}")
    for lv in res["late_verifications"]:
        print(f"late verification in cycle {lv['cycle']}: {lv['wall_ms']} ms wall, its thread got "
              f"{lv['thread_cpu_ms']} ms of CPU; stages {lv['stages_ms']}")
    hs = res["host_stalls"]
    print(f"stall probe (another process): {hs['count']} wake-ups > 5 ms late, {hs['over_20ms']} > 20 ms, max "
          f"{hs['max_ms']} ms; misses during a probe stall {hs['misses_overlapping_a_stall']} of {hs['miss_count']} "
          f"(longest stall each {hs['longest_stall_per_miss_ms']} ms; chance of an overlap at random "
          f"{hs.get('chance_overlap', 0):.1%})")
    if a.json:
        write_json(a.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
