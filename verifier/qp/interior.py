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


class InteriorPoint:
    """Solves min 0.5 x'Px + q'x s.t. l <= Ax <= u with PIQP: rows with l == u as equalities, the others
    two-sided (rows free on both sides left out). One thread: the answer does not depend on the machine."""

    def solve(self, P: sp.csr_matrix, q: np.ndarray, A: sp.csc_matrix, l: np.ndarray, u: np.ndarray,
              max_iter: int) -> tuple[InteriorAnswer | None, int]:
        """The optimum, or None (not solved within ``max_iter``, or infeasible); and the iterations run."""
        eq = l == u
        ineq = ~eq & (np.isfinite(l) | np.isfinite(u))
        solver = piqp.SparseSolver()
        solver.settings.verbose = False
        solver.settings.num_threads = 1
        solver.settings.max_iter = max(1, int(max_iter))
        A = sp.csr_matrix(A)
        solver.setup(sp.csc_matrix(P), q, sp.csc_matrix(A[eq]), u[eq], sp.csc_matrix(A[ineq]), l[ineq], u[ineq],
                     None, None)
        status = solver.solve()
        res = solver.result
        iters = int(res.info.iter)
        if status != piqp.Status.PIQP_SOLVED:
            return None, iters
        y = np.zeros(l.size)
        y[eq] = res.y
        y[ineq] = np.asarray(res.z_u) - np.asarray(res.z_l)
        return InteriorAnswer(x=np.array(res.x, dtype=float), y=y, iterations=iters), iters
