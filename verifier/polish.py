"""Active-set polishing of an approximate QP solution: the exact optimum from ADMM's active-set guess.

OSQP stops at a tolerance, and its own polishing fails on part of the fail-safe QPs (when the active set it
guesses from the iterate is slightly wrong); that leaves objectives ~1e-3 off and, near a time limit, no
answer at all. Here the guess is refined as in a primal-dual active-set method: solve the KKT system of the
working set, add the violated constraints, drop the ones with a wrong-signed multiplier, repeat.

The fail-safe QPs are optimal-control problems: equality rows x_k - A_k x_{k-1} - B_k u_k = e_k fix the
states given the inputs. The KKT systems are solved in the inputs only (states eliminated through the
unit lower-triangular, banded dynamics: one LAPACK banded solve), so each is a small dense system. A
result comes only with a KKT certificate (primal feasible, multipliers of the right sign, stationary by
construction): it is the QP's optimum up to rounding, whatever iterate it started from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

PRIMAL_TOL = 1e-7      # accepted constraint violation of the certificate (each row in its own units)
DUAL_TOL = 1e-7        # accepted wrong-signed multiplier, relative to the largest one
REG = 1e-11            # regularisation of the working-set block (redundant active rows)
GUESS_TOL = 1e-6       # a row of a dual guess counts as active beyond this share of the largest multiplier


@dataclass(frozen=True, eq=False)
class Polished:
    x: np.ndarray
    y: np.ndarray
    iterations: int


class ReducedPolisher:
    """Polishing for a QP whose equality rows ``eq_rows`` determine the variables ``dep_cols`` (states).

    The block A[eq_rows, dep_cols] must be unit lower-triangular in the given orders (each state row
    depends on earlier states only), as the discretised dynamics of lateral.py and longitudinal.py are.
    """

    def __init__(self, A: sp.csc_matrix, eq_rows: np.ndarray, dep_cols: np.ndarray, max_iter: int = 8) -> None:
        n, m = A.shape[1], A.shape[0]
        self.eq_rows = np.asarray(eq_rows)
        self.dep = np.asarray(dep_cols)
        if self.eq_rows.size != self.dep.size:
            raise ValueError("one equality row per dependent variable")
        self.ind = np.setdiff1d(np.arange(n), self.dep)
        self.ineq = np.setdiff1d(np.arange(m), self.eq_rows)
        self.max_iter = max_iter
        # where each entry of A's (fixed) pattern goes: Ex, Eu (dense) or the inequality rows (CSR)
        A = sp.csc_matrix(A)
        A.sort_indices()
        self.shape = A.shape
        self.nnz = A.nnz
        rows = A.indices
        cols = np.repeat(np.arange(n), np.diff(A.indptr))
        row_e = np.full(m, -1)
        row_e[self.eq_rows] = np.arange(self.eq_rows.size)
        col_d = np.full(n, -1)
        col_d[self.dep] = np.arange(self.dep.size)
        col_i = np.full(n, -1)
        col_i[self.ind] = np.arange(self.ind.size)
        in_e = row_e[rows] >= 0
        ex = in_e & (col_d[cols] >= 0)
        eu = in_e & (col_i[cols] >= 0)
        self._ex = (np.flatnonzero(ex), row_e[rows[ex]], col_d[cols[ex]])
        self._eu = (np.flatnonzero(eu), row_e[rows[eu]], col_i[cols[eu]])
        row_i = np.full(m, -1)
        row_i[self.ineq] = np.arange(self.ineq.size)
        ii = np.flatnonzero(~in_e)
        AI = sp.csr_matrix((ii.astype(float) + 1.0, (row_i[rows[ii]], cols[ii])), shape=(self.ineq.size, n))
        AI.sort_indices()
        self._ai_pos = AI.data.astype(np.int64) - 1        # A.data index of each AI entry, in CSR order
        self._AI = AI
        strict_upper = ex.copy()
        strict_upper[ex] = col_d[cols[ex]] > row_e[rows[ex]]
        self._diag = ex & (col_d[cols] == row_e[rows])
        if np.any(strict_upper) or np.count_nonzero(self._diag) != self.dep.size:
            raise ValueError("A[eq_rows, dep_cols] must be lower-triangular with a full diagonal")
        # Ex is banded (each state depends on the previous step's states only): LAPACK banded storage
        # (lower, bandwidth bw), filled per call at fixed positions
        pos, r_, c_ = self._ex
        self.bw = int(np.max(r_ - c_, initial=0))
        nd = self.dep.size
        self._ab = np.zeros((self.bw + 1, nd))
        self._ab_at = (r_ - c_, c_)
        self._tbtrs = sla.get_lapack_funcs("tbtrs", (self._ab,))     # triangular banded solve
        self._AIT = AI.T                     # built once: it shares AI.data, which is refreshed per call
        self._AIT_shared = bool(np.shares_memory(self._AIT.data, AI.data))
        # right-hand sides [l_E, -Eu] of the state elimination, and the map M: z = M w + c
        self._rhs = np.zeros((nd, 1 + self.ind.size), order="F")
        self._M = np.zeros((n, self.ind.size))
        self._M[self.ind] = np.eye(self.ind.size)
        self._c = np.zeros(n)
        self._p_obj = None                   # the last P seen, and its diagonal when P is diagonal
        self._p_diag = None

    def _diagonal(self, P: sp.spmatrix) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(diagonal, its dependent part, its independent part) if P is diagonal, else None (checked once
        per P object: CheckedQP replaces P on an update, never changes it in place)."""
        if P is not self._p_obj:
            C = sp.csr_matrix(P)
            rows = np.repeat(np.arange(C.shape[0]), np.diff(C.indptr))
            self._p_diag = None
            if np.all(C.indices == rows):
                pd = np.zeros(C.shape[0])
                pd[rows] = C.data
                self._p_diag = (pd, pd[self.dep], pd[self.ind])
            self._p_obj = P
        return self._p_diag

    def polish(self, P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, l: np.ndarray, u: np.ndarray,
               x: np.ndarray, y: np.ndarray, max_iter: int | None = None,
               duals_only: bool = False) -> Polished | None:
        """The exact solution near (x, y) of min 0.5 z'Pz + q'z s.t. l <= Az <= u, or None.

        ``P``: the full symmetric matrix; ``y`` in OSQP's sign convention (y < 0 at an active lower
        bound, y > 0 at an active upper bound). ``max_iter``: working-set updates tried (default: the
        polisher's own bound). ``duals_only``: the first working set is the rows where y is nonzero, x
        is not used (for y taken from another problem: there x, replayed from this problem's initial
        state, can miss the bounds by metres, while the multipliers' pattern still fits).
        """
        E, I, dep, ind = self.eq_rows, self.ineq, self.dep, self.ind
        lE = l[E]
        if A.shape != self.shape or A.nnz != self.nnz or not (lE == u[E]).all():
            return None
        data = A.data
        if not (data[self._diag] == 1.0).all():
            return None
        # x[dep] = T w + t with w = x[ind]: one banded solve of Ex [t T] = [l_E -Eu]
        ab = self._ab
        ab[self._ab_at] = data[self._ex[0]]
        rhs = self._rhs
        rhs[:, 0] = lE
        pos, r_, c_ = self._eu
        rhs[r_, c_ + 1] = -data[pos]
        Tt, info = self._tbtrs(ab, rhs, uplo="L", diag="U")
        if info != 0:
            return None
        t, T = Tt[:, 0], Tt[:, 1:]
        k = ind.size
        M = self._M
        M[dep] = T
        c = self._c
        c[dep] = t
        diag = self._diagonal(P)
        if diag is not None:           # both fail-safe QPs: H = T' P_dd T + P_ii, g = T'(P_dd t + q_d) + q_i
            pd, pd_dep, pd_ind = diag
            H = T.T @ (T * pd_dep[:, None])
            Hd = H.ravel()[::k + 1]    # a view of the diagonal
            Hd += pd_ind
            g = T.T @ (pd_dep * t + q[dep]) + q[ind]
        else:
            pd = None
            H = M.T @ (P @ M)
            g = M.T @ (P @ c + q)
        AI = self._AI
        AI.data[:] = data[self._ai_pos]
        G = AI @ M
        h = AI @ c
        lo, hi = l[I] - h, u[I] - h
        yI = y[I]
        if duals_only:
            tol = GUESS_TOL * max(float(np.abs(yI).max(initial=0.0)), 1e-12)
            lower = yI < -tol
            upper = yI > tol
        else:                          # OSQP's guess of the active set
            zI = G @ x[ind]
            lower = zI - lo < -yI
            upper = ~lower & (hi - zI < yI)
        for it in range(1, (self.max_iter if max_iter is None else max_iter) + 1):
            act = lower | upper
            W = np.flatnonzero(act)
            nw = W.size
            if nw > k:
                # more active rows than inputs: a degenerate vertex or a guess from a poor iterate; no
                # certificate is tried (it also bounds each KKT solve to a 2k x 2k system)
                return None
            GW = G[W]
            K = np.empty((k + nw, k + nw))
            K[:k, :k] = H
            K[:k, k:] = GW.T
            K[k:, :k] = GW
            K[k:, k:] = 0.0
            K.ravel()[k * (k + nw + 1)::k + nw + 1] = -REG      # the working-set block's diagonal
            rhs = np.concatenate((-g, np.where(lower[W], lo[W], hi[W])))
            try:
                sol = np.linalg.solve(K, rhs)
            except np.linalg.LinAlgError:
                return None
            if not np.isfinite(sol).all():
                return None
            w, yW = sol[:k], sol[k:]
            z = G @ w
            yI = np.zeros(I.size)
            yI[W] = yW
            free = ~act
            viol_lo = free & (z < lo - PRIMAL_TOL)
            viol_hi = free & (z > hi + PRIMAL_TOL)
            scale = max(1.0, float(np.abs(yW).max())) if nw else 1.0
            bad_lo = lower & (yI > DUAL_TOL * scale)
            bad_hi = upper & (yI < -DUAL_TOL * scale)
            if not (viol_lo | viol_hi | bad_lo | bad_hi).any():
                xs = M @ w + c
                zf = A @ xs
                if (zf < l - PRIMAL_TOL).any() or (zf > u + PRIMAL_TOL).any():
                    return None
                # multipliers of the dynamics from stationarity on the states: Ex' yE = -(Px + q + AI'yI)[dep]
                Px = pd * xs if pd is not None else P @ xs
                r = (Px + q + (self._AIT if self._AIT_shared else AI.T) @ yI)[dep]
                yE, info = self._tbtrs(ab, -r, uplo="L", trans="T", diag="U")
                if info != 0:
                    return None
                ys = np.zeros(A.shape[0])
                ys[I] = yI
                ys[E] = yE
                return Polished(xs, ys, it)
            lower = (lower & ~bad_lo) | viol_lo
            upper = (upper & ~bad_hi) | viol_hi
        return None
