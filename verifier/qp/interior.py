"""The interior-point fallback of CheckedQP: PIQP (a proximal interior-point QP solver), cold, on the data of a
problem OSQP's ADMM and the active-set polish left unanswered (out of iterations, out of time, or inaccurate).
Interior-point iterations converge in a few tens whatever the conditioning, where ADMM's tail is slow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import piqp
import scipy.sparse as sp


@dataclass(frozen=True)
class InteriorAnswer:
    """PIQP's optimum (x, y in OSQP's convention: y > 0 at an active upper bound) and its iterations."""

    x: np.ndarray
    y: np.ndarray
    iterations: int


@dataclass(frozen=True, eq=False)
class _Split:
    """The rows of A as PIQP takes them: equalities (l == u) and two-sided inequalities (rows free on both
    sides left out), each with the positions of its matrix's entries in A.data (the pattern is fixed)."""

    eq: np.ndarray
    ineq: np.ndarray
    A_eq: sp.csc_matrix
    G: sp.csc_matrix
    eq_pos: np.ndarray
    g_pos: np.ndarray

    @classmethod
    def of(cls, A: sp.csc_matrix, eq: np.ndarray, ineq: np.ndarray) -> "_Split":
        # each entry's position + 1 as its value (+ 1: no position is a zero that a conversion could drop)
        where = sp.csc_matrix((np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=A.shape).tocsr()
        A_eq, G = sp.csc_matrix(where[eq]), sp.csc_matrix(where[ineq])
        for m in (A_eq, G):
            m.sort_indices()
        return cls(eq, ineq, A_eq, G, A_eq.data.astype(np.int64) - 1, G.data.astype(np.int64) - 1)

    def matrices(self, A: sp.csc_matrix) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        take = lambda m, pos: sp.csc_matrix((A.data[pos], m.indices, m.indptr), shape=m.shape)  # noqa: E731
        return take(self.A_eq, self.eq_pos), take(self.G, self.g_pos)


class InteriorPoint:
    """Solves min 0.5 x'Px + q'x s.t. l <= Ax <= u with PIQP (A in CSC with sorted indices and a fixed
    pattern): rows with l == u as equalities, the others two-sided. One thread and no state carried from one
    problem to the next but the row split and the solver's symbolic set-up: the answer depends on the problem
    alone."""

    def __init__(self) -> None:
        self._split: _Split | None = None
        self._solver = None

    def solve(self, P: sp.spmatrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray,
              max_iter: int) -> tuple[InteriorAnswer | None, int]:
        """The optimum, or None (not solved within ``max_iter``, or infeasible); and the iterations run."""
        eq = l == u
        ineq = ~eq & (np.isfinite(l) | np.isfinite(u))
        split = self._split
        if split is None or not (np.array_equal(eq, split.eq) and np.array_equal(ineq, split.ineq)):
            split = self._split = _Split.of(A, eq, ineq)
            self._solver = None
        A_eq, G = split.matrices(A)
        solver = self._solver
        if solver is None:
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            solver.settings.num_threads = 1
            solver.settings.preconditioner_reuse_on_update = False    # an update solves like a fresh set-up
            solver.setup(sp.csc_matrix(P), q, A_eq, u[eq], G, l[ineq], u[ineq], None, None)
            self._solver = solver
        else:
            solver.update(P=sp.csc_matrix(P), c=q, A=A_eq, b=u[eq], G=G, h_l=l[ineq], h_u=u[ineq])
        solver.settings.max_iter = max(1, int(max_iter))
        status = solver.solve()
        res = solver.result
        iters = int(res.info.iter)
        if status != piqp.Status.PIQP_SOLVED:
            return None, iters
        y = np.zeros(l.size)
        y[eq] = res.y
        y[ineq] = np.asarray(res.z_u) - np.asarray(res.z_l)
        return InteriorAnswer(x=np.array(res.x, dtype=float), y=y, iterations=iters), iters
