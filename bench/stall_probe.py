"""Stall probe: a process of its own that sleeps 1 ms at a time and records every wake-up that came late.

A late wake-up while our process was busy on the other core means the machine itself stood still (this
host's VM is descheduled at times). Benchmarks run it beside what they time, to tell the machine's stalls
from our code's tail (``bench/soak.py``, ``bench/verifier_bench.py``, ``bench/gateway_bench.py``).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

PROBE_LATE_S = 0.005     # a probe wake-up this much late is a stall


def _probe(stop, ready, out) -> None:
    """Sleep 1 ms at a time; send back (start, duration) of every wake-up later than PROBE_LATE_S. Ends
    with its parent too (a killed soak must not leave it running)."""
    stalls = []
    parent = os.getppid()
    ready.set()
    t = time.monotonic()
    while not stop.is_set() and os.getppid() == parent:
        time.sleep(0.001)
        now = time.monotonic()
        if now - t - 0.001 > PROBE_LATE_S:
            stalls.append((t + 0.001, now - t - 0.001))
        t = now
    try:
        out.send(stalls)
        out.close()
    except OSError:                                  # the parent is gone: nobody to tell
        pass


class StallProbe:
    """The probe process: start(), then stop() returns its stalls as (start [monotonic s], length [s])."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self._ready = ctx.Event()
        self._rx, tx = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_probe, args=(self._stop, self._ready, tx), daemon=True)

    def start(self) -> "StallProbe":
        self._proc.start()
        self._ready.wait(60.0)
        return self

    def stop(self) -> list[tuple[float, float]]:
        self._stop.set()
        stalls = self._rx.recv() if self._rx.poll(10.0) else []
        self._proc.join(5.0)
        return stalls


def overlaps(stalls: list[tuple[float, float]], windows: list[tuple[float, float]]) -> list[bool]:
    """For each (start, end) window [monotonic s]: whether a probe stall overlaps it."""
    return [any(s0 < w1 and s0 + d > w0 for s0, d in stalls) for w0, w1 in windows]


def stall_counts(stalls: list[tuple[float, float]]) -> dict:
    """How many stalls, how many over 10 and 20 ms, and the longest [ms] (the summary every bench reports)."""
    ms = [d * 1e3 for _, d in stalls]
    return {"count": len(ms), "over_10ms": sum(m > 10 for m in ms), "over_20ms": sum(m > 20 for m in ms),
            "max_ms": round(max(ms), 1) if ms else 0.0}
