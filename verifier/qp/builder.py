"""The sparse constraint matrix of a fail-safe QP, assembled row by row: the dynamics chain
x_{k+1} - A x_k - B u_k = 0 that both QPs share (Sec. V-A and V-B), then each QP's own rows. Entries can be
tagged, so that a QP that rewrites them on every call (the lateral one's speed-dependent dynamics) finds
them in A.data."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp


@dataclass
class RowBuilder:
    """Rows of a constraint matrix with ``n`` columns; ``m`` rows so far."""

    n: int
    m: int = 0
    rows: list[int] = field(default_factory=list)
    cols: list[int] = field(default_factory=list)
    vals: list[float] = field(default_factory=list)
    tagged: list[tuple[int, int, tuple, int]] = field(default_factory=list)    # (row, col, tag, step)

    def add(self, r: int, c: int, v: float, tag: tuple | None = None, k: int = 0) -> None:
        """Entry (r, c) = v; a tagged one is listed in ``tagged`` with its step k."""
        self.rows.append(r)
        self.cols.append(c)
        self.vals.append(v)
        if tag is not None:
            self.tagged.append((r, c, tag, k))

    def row(self, entries: list[tuple[int, float]]) -> int:
        """One new row with these (column, value) entries; its index."""
        r = self.m
        for c, v in entries:
            self.add(r, c, v)
        self.m += 1
        return r

    def dynamics(self, N: int, Ad: np.ndarray, Bd: np.ndarray, ix: Callable[[int, int], int],
                 iu: Callable[[int], int], tag: bool = False) -> None:
        """4 rows per step k = 0..N-1: x_{k+1} - Ad x_k - Bd u_k (x_0 is not a variable: its part goes to
        the bounds). With ``tag``, the off-diagonal Ad and all Bd entries are tagged ("A", i, c) and
        ("B", i, 0) with their step."""
        r = self.m
        for k in range(N):
            for i in range(4):
                self.add(r + i, ix(k + 1, i), 1.0)
                if k > 0:
                    for c in range(4):
                        if Ad[i, c] != 0:
                            self.add(r + i, ix(k, c), -Ad[i, c], ("A", i, c) if tag and i != c else None, k)
                self.add(r + i, iu(k), -Bd[i], ("B", i, 0) if tag else None, k)
            r += 4
        self.m = r

    def matrix(self) -> sp.csc_matrix:
        """The rows so far as a CSC matrix with sorted indices."""
        A = sp.csc_matrix((self.vals, (self.rows, self.cols)), shape=(self.m, self.n))
        A.sort_indices()
        return A
