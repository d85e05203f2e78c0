"""Counting a CheckedQP's solves by whose answer each was (for the benchmarks' QP columns)."""

from __future__ import annotations

from collections import Counter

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
