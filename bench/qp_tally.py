"""Counting a CheckedQP's solves by whose answer each was, and one verification measured with them (the
benchmarks' CPU, wall and QP columns)."""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from verifier.errors import SolverError


class QPTally:
    """Every solve of one CheckedQP, by whose answer it was ("osqp", "active-set", "admm") or "failed"."""

    def __init__(self, qp) -> None:
        self.counts: Counter = Counter()
        real = qp.solve

        def counted():
            try:
                res = real()
            except SolverError:
                self.counts["failed"] += 1
                raise
            self.counts[res.polished] += 1
            return res

        qp.solve = counted

    def total(self) -> int:
        return sum(self.counts.values())


@dataclass(frozen=True)
class Measurement:
    """One verification: its verdict, the verifying thread's CPU time, its wall window [monotonic s], and
    per QP ("lon", "lat") how many solves it ran, with whose answer each was."""

    verdict: Any
    cpu_ms: float
    wall: tuple[float, float]
    qps: dict[str, int]
    answered: Counter

    @property
    def wall_ms(self) -> float:
        return (self.wall[1] - self.wall[0]) * 1e3


class VerificationMeter:
    """Measures a verifier's ``verify`` calls (the tallies wrap its two QPs once)."""

    def __init__(self, verifier) -> None:
        self.verifier = verifier
        self.tallies = {"lon": QPTally(verifier.planner.lon.qp), "lat": QPTally(verifier.planner.lat.qp)}

    def verify(self, scene, **kwargs) -> Measurement:
        before = {k: Counter(t.counts) for k, t in self.tallies.items()}
        w0, c0 = time.monotonic(), time.thread_time()
        verdict = self.verifier.verify(scene, **kwargs)
        cpu_ms = (time.thread_time() - c0) * 1e3
        wall = (w0, time.monotonic())
        qps = {k: t.total() - sum(before[k].values()) for k, t in self.tallies.items()}
        answered = sum((t.counts - before[k] for k, t in self.tallies.items()), Counter())
        return Measurement(verdict=verdict, cpu_ms=cpu_ms, wall=wall, qps=qps, answered=answered)
