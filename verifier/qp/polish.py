"""Active-set polishing of an approximate QP solution: the exact optimum from ADMM's active-set guess.

OSQP stops at a tolerance, and its own polishing fails on part of the fail-safe QPs (when the active set it
guesses from the iterate is slightly wrong); that leaves objectives ~1e-3 off and, near a time limit, no
answer at all. Here the guess is refined as in a primal-dual active-set method: solve the KKT system of the
working set, add the violated constraints, drop the ones with a wrong-signed multiplier, repeat.

The fail-safe QPs are optimal-control problems: equality rows x_k - A_k x_{k-1} - B_k u_k = e_k fix the
states given the inputs. The KKT systems are solved in the inputs only (states eliminated through the
unit lower-triangular, banded dynamics: one LAPACK banded solve), so each is a small dense system. Comfort
slacks (longitudinal.py, eq. 11) are eliminated too: a slack s >= 0 with a coupling row a + s >= a_lim sits
at whichever of its two rows is active, so the working set fixes it as an affine function of the inputs
("hinges"; without that, each slack and its active row would add two rows and columns to the system). A
result comes only with a KKT certificate (primal feasible, multipliers of the right sign, stationary by
construction): it is the QP's optimum up to rounding, whatever iterate it started from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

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


@dataclass(eq=False)
class _Reduced:
    """The QP in the inputs w: x = M w + c (states eliminated, slacks at 0), cost 0.5 w'H0 w + g0'w, the
    inequality rows G0 w within [lo, hi]; ``pd``: P's diagonal if P is diagonal; ``data``: A's entries."""

    data: np.ndarray
    k: int
    M: np.ndarray
    c: np.ndarray
    pd: np.ndarray | None
    H0: np.ndarray
    g0: np.ndarray
    AI: sp.csr_matrix
    G0: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


@dataclass(frozen=True, eq=False)
class _Hinges:
    """The comfort slacks in the reduced QP: each slack's own and coupling rows (``rows``, (2, n) indices
    among the inequality rows) coef s + Gh w >= lh, its costs p_s s^2 / 2 + q_s s."""

    n: int
    rows: np.ndarray = field(default_factory=lambda: np.zeros((2, 0), dtype=np.int64))
    coef: np.ndarray = field(default_factory=lambda: np.zeros((2, 0)))
    lh: np.ndarray = field(default_factory=lambda: np.zeros((2, 0)))
    Gh: np.ndarray = field(default_factory=lambda: np.zeros((2, 0, 0)))
    q_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_coef: np.ndarray = field(default_factory=lambda: np.zeros(0))
    quad: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    p_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 1)))


_NO_HINGES = _Hinges(n=0)


@dataclass(eq=False)
class _SlackFix:
    """The slacks as affine functions of the inputs under the current fixing rows (s = Ms w + cs; ``cf``
    their coefficients, ``fixing`` the mask of those rows) and the reduced gradient ``g`` with them."""

    g: np.ndarray
    Ms: np.ndarray | None = None
    cs: np.ndarray | None = None
    cf: np.ndarray | None = None
    fixing: np.ndarray | None = None


@dataclass(eq=False)
class _Factor:
    """H's Cholesky factor and the quadratic slacks' fixing rows it was made for."""

    L: np.ndarray | None = None
    key: bytes | None = None


@dataclass(eq=False)
class _Step:
    """A working set's solution judged: the inequality multipliers, the rows to add (violated) and to drop
    (wrong-signed multipliers), and the slacks whose fixing row switches (None: no slacks)."""

    yI: np.ndarray
    viol_lo: np.ndarray
    viol_hi: np.ndarray
    bad_lo: np.ndarray
    bad_hi: np.ndarray
    switch: np.ndarray | None = None

    @property
    def optimal(self) -> bool:
        return (not (self.viol_lo | self.viol_hi | self.bad_lo | self.bad_hi).any()
                and (self.switch is None or not self.switch.any()))


def _next_working_set(step: _Step, lower: np.ndarray, upper: np.ndarray, on1: np.ndarray, hinge: _Hinges,
                      duals_only: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Add the violated rows, drop the wrong-signed ones, switch the slacks' fixing rows."""
    bad_lo, bad_hi, switch = step.bad_lo, step.bad_hi, step.switch
    if duals_only and not (step.viol_lo | step.viol_hi).any() and np.count_nonzero(bad_lo | bad_hi) > 1:
        # from another problem's multipliers and primal feasible: drop only the most wrong-signed row
        # (dropping them all at once sent a shifted optimum's working set off at its last steps;
        # from an ADMM iterate of this problem, dropping all at once certifies more)
        worst = np.argmax(np.where(bad_lo, step.yI, 0.0) - np.where(bad_hi, step.yI, 0.0))
        only = np.arange(bad_lo.size) == worst
        bad_lo, bad_hi = bad_lo & only, bad_hi & only
        if switch is not None:
            switch = np.zeros_like(switch)
    lower = (lower & ~bad_lo) | step.viol_lo
    upper = (upper & ~bad_hi) | step.viol_hi
    if switch is not None and switch.any():
        new_fix = np.where(on1, hinge.rows[0], hinge.rows[1])[switch]
        lower[new_fix] = False          # the row that now fixes the slack leaves the working set
        upper[new_fix] = False
        on1 = on1 ^ switch
    return lower, upper, on1


class ReducedPolisher:
    """Polishing for a QP whose equality rows ``eq_rows`` determine the variables ``dep_cols`` (states).

    The block A[eq_rows, dep_cols] must be unit lower-triangular in the given orders (each state row
    depends on earlier states only), as the discretised dynamics of lateral.py and longitudinal.py are.
    ``hinges``: rows (slack column, its own bound row, its coupling row) of slacks that appear in those two
    lower-bounded rows only and are eliminated with the states (longitudinal.py's comfort slacks, eq. 11;
    P must then be diagonal).
    """

    def __init__(self, A: sp.csc_matrix, eq_rows: np.ndarray, dep_cols: np.ndarray, max_iter: int = 8,
                 hinges: np.ndarray | None = None) -> None:
        # long: one pass over A's fixed pattern, as every position map below indexes the same sorted A.data
        n, m = A.shape[1], A.shape[0]
        self.eq_rows = np.asarray(eq_rows)
        self.dep = np.asarray(dep_cols)
        if self.eq_rows.size != self.dep.size:
            raise ValueError("one equality row per dependent variable")
        hinges = np.zeros((0, 3), dtype=np.int64) if hinges is None else np.asarray(hinges, dtype=np.int64)
        if hinges.ndim != 2 or hinges.shape[1] != 3:
            raise ValueError("hinges: rows of (slack column, its own bound row, its coupling row)")
        self.slack = hinges[:, 0]
        self.ind = np.setdiff1d(np.setdiff1d(np.arange(n), self.dep), self.slack)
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
        self._hinges(A, hinges, row_i, rows, cols, col_d)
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
        self._potrf, self._potrs = sla.get_lapack_funcs(("potrf", "potrs"), (self._ab,))
        self._AIT = AI.T                     # built once: it shares AI.data, which is refreshed per call
        self._AIT_shared = bool(np.shares_memory(self._AIT.data, AI.data))
        # right-hand sides [l_E, -Eu] of the state elimination, and the map M: z = M w + c
        self._rhs = np.zeros((nd, 1 + self.ind.size), order="F")
        self._M = np.zeros((n, self.ind.size))
        self._M[self.ind] = np.eye(self.ind.size)
        self._c = np.zeros(n)
        self._p_obj = None                   # the last P seen, and its diagonal when P is diagonal
        self._p_diag = None

    def _hinges(self, A, hinges, row_i, rows, cols, col_d) -> None:
        """Check the hinge layout and keep where each slack's two coefficients are in A.data: a slack column
        has entries in its two inequality rows only, and neither row holds another slack."""
        H = hinges.shape[0]
        n = A.shape[1]
        is_slack = np.zeros(n, dtype=bool)
        is_slack[self.slack] = True
        if H and (np.unique(self.slack).size != H or (col_d[self.slack] >= 0).any()
                  or np.unique(hinges[:, 1:]).size != 2 * H or (row_i[hinges[:, 1:]] < 0).any()):
            raise ValueError("hinges: distinct slack columns (not states) and distinct inequality rows")
        self._h_i = row_i[hinges[:, 1:]].T if H else np.zeros((2, 0), dtype=np.int64)   # (2, H): AI rows
        self._row_slack = np.full(self.ineq.size, -1)      # the slack of each hinge row (-1: none)
        self._row_slack[self._h_i[0]] = np.arange(H)
        self._row_slack[self._h_i[1]] = np.arange(H)
        self._h_pos = np.zeros((2, H), dtype=np.int64)                                   # A.data positions
        for j, (col, r0, r1) in enumerate(hinges):
            at = np.arange(A.indptr[col], A.indptr[col + 1])
            if set(rows[at]) != {r0, r1}:
                raise ValueError(f"hinges: slack column {col} must have entries in rows {r0} and {r1} only")
            self._h_pos[0, j] = at[rows[at] == r0][0]
            self._h_pos[1, j] = at[rows[at] == r1][0]
            for r in (r0, r1):
                if np.count_nonzero(is_slack[cols[rows == r]]) != 1:
                    raise ValueError(f"hinges: row {r} holds more than one slack")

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
               duals_only: bool = False, deadline: float | None = None) -> Polished | None:
        """The exact solution near (x, y) of min 0.5 z'Pz + q'z s.t. l <= Az <= u, or None.

        ``P``: the full symmetric matrix; ``y`` in OSQP's sign convention (y < 0 at an active lower
        bound, y > 0 at an active upper bound). ``max_iter``: working-set updates tried (default: the
        polisher's own bound). ``duals_only``: the first working set is the rows where y is nonzero, x
        is not used (for y taken from another problem: there x, replayed from this problem's initial
        state, can miss the bounds by metres, while the multipliers' pattern still fits). ``deadline``
        (time.perf_counter() seconds): no working-set update starts after it (a real-time solve's budget).
        """
        red = self._reduced(P, q, A, l, u)
        if red is None:
            return None
        hinge = self._hinge_rows(red, q) if self.slack.size else _NO_HINGES
        if hinge is None:
            return None
        lower, upper, on1 = self._first_working_set(red, hinge, x, y, duals_only)
        return self._iterate(red, hinge, P, q, A, l, u, lower, upper, on1,
                             self.max_iter if max_iter is None else max_iter, duals_only, deadline)

    def _reduced(self, P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, l: np.ndarray,
                 u: np.ndarray) -> _Reduced | None:
        """The QP in the inputs w: the states eliminated through the dynamics (x[dep] = T w + t, one banded
        solve of Ex [t T] = [l_E -Eu]), every slack at 0; None if A is not of the polisher's pattern."""
        E, dep, ind = self.eq_rows, self.dep, self.ind
        lE = l[E]
        if A.shape != self.shape or A.nnz != self.nnz or not (lE == u[E]).all():
            return None
        data = A.data
        if not (data[self._diag] == 1.0).all():
            return None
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
        if self.slack.size:
            M[self.slack] = 0.0
            c[self.slack] = 0.0
        diag = self._diagonal(P)
        if diag is not None:           # both fail-safe QPs: H = T' P_dd T + P_ii, g = T'(P_dd t + q_d) + q_i
            pd, pd_dep, pd_ind = diag
            H0 = T.T @ (T * pd_dep[:, None])
            Hd = H0.ravel()[::k + 1]   # a view of the diagonal
            Hd += pd_ind
            g0 = T.T @ (pd_dep * t + q[dep]) + q[ind]
        else:
            pd = None
            H0 = M.T @ (P @ M)
            g0 = M.T @ (P @ c + q)
        AI = self._AI
        AI.data[:] = data[self._ai_pos]
        G0 = AI @ M                    # the rows' dependence on the inputs with every slack at 0
        h0 = AI @ c
        I = self.ineq
        return _Reduced(data=data, k=k, M=M, c=c, pd=pd, H0=H0, g0=g0, AI=AI, G0=G0, lo=l[I] - h0, hi=u[I] - h0)

    def _hinge_rows(self, red: _Reduced, q: np.ndarray) -> _Hinges | None:
        """The comfort slacks' two rows each, in the reduced QP: coef s + G0 w >= lh (None: the layout does
        not allow the elimination: hinges need a diagonal P and lower-bound rows s >= 0, a + s >= a_lim)."""
        hi_, S = self._h_i, self.slack
        if red.pd is None or not (np.isinf(red.hi[hi_]).all() and np.isfinite(red.lo[hi_]).all()):
            return None
        coef = red.data[self._h_pos]   # (2, nh): the slack's coefficient in its own row and its coupling row
        if not (coef != 0.0).all():
            return None
        row_coef = np.zeros(self.ineq.size)                  # each hinge row's slack coefficient
        row_coef[hi_[0]] = coef[0]
        row_coef[hi_[1]] = coef[1]
        p_s = red.pd[S]
        quad = p_s > 0.0                                     # slacks with a quadratic cost (eq. 12's w_slack2)
        return _Hinges(n=S.size, rows=hi_, coef=coef, lh=red.lo[hi_], Gh=red.G0[hi_], q_s=q[S], p_s=p_s,
                       row_coef=row_coef, quad=quad, p_q=p_s[quad][:, None])

    def _first_working_set(self, red: _Reduced, hinge: _Hinges, x: np.ndarray, y: np.ndarray,
                           duals_only: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows at their lower bound, rows at their upper bound, slacks fixed by their coupling row): from
        the multipliers' signs alone (``duals_only``) or OSQP's guess from the iterate."""
        yI = y[self.ineq]
        nh, hi_ = hinge.n, hinge.rows
        if duals_only:
            tol = GUESS_TOL * max(float(np.abs(yI).max(initial=0.0)), 1e-12)
            lower = yI < -tol
            upper = yI > tol
        else:                          # OSQP's guess of the active set
            zI = red.G0 @ x[self.ind]
            if nh:
                zI[hi_] += hinge.coef * x[self.slack]
            lower = zI - red.lo < -yI
            upper = ~lower & (red.hi - zI < yI)
        on1 = np.zeros(nh, dtype=bool)
        if nh:
            # which row fixes each slack: its coupling row where only that is active, else its own bound
            # (both active: the coupling row stays an ordinary working row)
            act0, act1 = lower[hi_[0]], lower[hi_[1]]
            on1 = act1 & ~act0
            if not duals_only:
                # neither active in the guess: the row the iterate is nearer to
                gap = zI[hi_] - hinge.lh
                on1 |= ~act0 & ~act1 & (gap[1] < gap[0])
            lower[hi_[0]] = False
            lower[hi_[1]] &= ~on1
            upper[hi_] = False
        return lower, upper, on1

    def _certificate(self, red: _Reduced, A: sp.spmatrix, P: sp.spmatrix, q: np.ndarray, l: np.ndarray,
                     u: np.ndarray, w: np.ndarray, yI: np.ndarray, it: int) -> Polished | None:
        """The full solution of an optimal working set: x from the inputs, primal feasibility checked on
        every row, the dynamics' multipliers from stationarity on the states (Ex' yE = -(Px + q + AI'yI)[dep])."""
        xs = red.M @ w + red.c
        zf = A @ xs
        if (zf < l - PRIMAL_TOL).any() or (zf > u + PRIMAL_TOL).any():
            return None
        Px = red.pd * xs if red.pd is not None else P @ xs
        r = (Px + q + (self._AIT if self._AIT_shared else red.AI.T) @ yI)[self.dep]
        yE, info = self._tbtrs(self._ab, -r, uplo="L", trans="T", diag="U")
        if info != 0:
            return None
        ys = np.zeros(A.shape[0])
        ys[self.ineq] = yI
        ys[self.eq_rows] = yE
        return Polished(xs, ys, it)

    def _iterate(self, red: _Reduced, hinge: _Hinges, P, q, A, l, u, lower: np.ndarray, upper: np.ndarray,
                 on1: np.ndarray, max_iter: int, duals_only: bool, deadline: float | None) -> Polished | None:
        """The working-set iteration: solve the KKT system of the working set, certify, or add the violated
        rows and drop the wrong-signed ones (and switch the slacks' fixing rows), up to ``max_iter`` times."""
        factor = _Factor()
        for it in range(1, max_iter + 1):
            if deadline is not None and it > 1 and time.perf_counter() > deadline:
                return None
            fix = self._fix_slacks(red, hinge, on1)
            W = np.flatnonzero(lower | upper)
            if W.size > red.k:
                # more active rows than inputs: a degenerate vertex or a guess from a poor iterate; no
                # certificate is tried (it also bounds each KKT solve to a 2k x 2k system)
                return None
            sol = self._solve_kkt(red, hinge, fix, factor, W, lower, on1)
            if sol is None:
                return None
            step = self._judge(red, hinge, fix, sol, W, lower, upper, on1)
            if step.optimal:
                if hinge.n:
                    red.M[self.slack] = fix.Ms
                    red.c[self.slack] = fix.cs
                return self._certificate(red, A, P, q, l, u, sol[0], step.yI, it)
            lower, upper, on1 = _next_working_set(step, lower, upper, on1, hinge, duals_only)
        return None

    def _fix_slacks(self, red: _Reduced, hinge: _Hinges, on1: np.ndarray) -> _SlackFix:
        """Each slack from its fixing row (the coupling row where ``on1``, else its own): s = (lh - Gh w) /
        coef, i.e. s = Ms w + cs; the reduced gradient with them."""
        if not hinge.n:
            return _SlackFix(g=red.g0)
        cf = np.where(on1, hinge.coef[1], hinge.coef[0])
        Ms = -np.where(on1[:, None], hinge.Gh[1], hinge.Gh[0]) / cf[:, None]
        cs = np.where(on1, hinge.lh[1], hinge.lh[0]) / cf
        fixing = np.zeros(self.ineq.size, dtype=bool)
        fixing[np.where(on1, hinge.rows[1], hinge.rows[0])] = True
        return _SlackFix(g=red.g0 + Ms.T @ (hinge.p_s * cs + hinge.q_s), Ms=Ms, cs=cs, cf=cf, fixing=fixing)

    def _solve_kkt(self, red: _Reduced, hinge: _Hinges, fix: _SlackFix, factor: _Factor, W: np.ndarray,
                   lower: np.ndarray, on1: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(w, yW) of the KKT system [H GW'; GW -REG] [w; yW] = [-g; bW], by its Schur complement: H is
        positive definite and changes only with the quadratic slacks' fixing rows, so its factor is reused."""
        GW = red.G0[W]
        bW = np.where(lower[W], red.lo[W], red.hi[W])
        if hinge.n:
            js = self._row_slack[W]
            on = js >= 0
            if on.any():
                cw = hinge.row_coef[W[on]]
                GW[on] += cw[:, None] * fix.Ms[js[on]]
                bW[on] -= cw * fix.cs[js[on]]
        L = self._factor(red, hinge, fix, factor, on1)
        if L is None:
            return None
        Hg, _ = self._potrs(L, fix.g, lower=1)
        if W.size:
            HG, _ = self._potrs(L, GW.T, lower=1)
            S_ = GW @ HG
            S_.ravel()[::W.size + 1] += REG
            try:
                yW = -np.linalg.solve(S_, bW + GW @ Hg)
            except np.linalg.LinAlgError:
                return None
            w = -Hg - HG @ yW
        else:
            yW = np.zeros(0)
            w = -Hg
        if not (np.isfinite(w).all() and np.isfinite(yW).all()):
            return None
        return w, yW

    def _factor(self, red: _Reduced, hinge: _Hinges, fix: _SlackFix, factor: _Factor,
                on1: np.ndarray) -> np.ndarray | None:
        """The Cholesky factor of H (H0, plus the quadratic slacks' terms), kept while their fixing rows
        stay; None if H is not positive definite."""
        key = None if not hinge.n else on1[hinge.quad].tobytes()
        if key != factor.key or factor.L is None:
            H = red.H0
            if hinge.n and (on1 & hinge.quad).any():
                Mq = fix.Ms[hinge.quad]
                H = red.H0 + Mq.T @ (Mq * hinge.p_q)
            L, info = self._potrf(H, lower=1, clean=0)
            factor.L, factor.key = (L, key) if info == 0 else (None, None)
        return factor.L

    def _judge(self, red: _Reduced, hinge: _Hinges, fix: _SlackFix, sol: tuple[np.ndarray, np.ndarray],
               W: np.ndarray, lower: np.ndarray, upper: np.ndarray, on1: np.ndarray) -> _Step:
        """The working set's solution judged: rows it violates, multipliers of the wrong sign, and the
        slacks whose fixing row should switch."""
        w, yW = sol
        z = red.G0 @ w
        s_val = None
        if hinge.n:
            s_val = fix.Ms @ w + fix.cs
            z[hinge.rows[0]] += hinge.coef[0] * s_val
            z[hinge.rows[1]] += hinge.coef[1] * s_val
        yI = np.zeros(self.ineq.size)
        yI[W] = yW
        free = ~(lower | upper)
        if hinge.n:
            free &= ~fix.fixing
        scale = max(1.0, float(np.abs(yW).max())) if W.size else 1.0
        step = _Step(yI=yI, viol_lo=free & (z < red.lo - PRIMAL_TOL), viol_hi=free & (z > red.hi + PRIMAL_TOL),
                     bad_lo=lower & (yI > DUAL_TOL * scale), bad_hi=upper & (yI < -DUAL_TOL * scale))
        if hinge.n:
            # the fixing row's multiplier from the slack's stationarity: p s + q + c0 y0 + c1 y1 = 0
            other = np.where(on1, hinge.rows[0], hinge.rows[1])
            c_other = np.where(on1, hinge.coef[0], hinge.coef[1])
            y_fix = -(hinge.p_s * s_val + hinge.q_s + c_other * yI[other]) / fix.cf
            yI[np.where(on1, hinge.rows[1], hinge.rows[0])] = y_fix
            scale = max(scale, float(np.abs(y_fix).max()))
            # a violated other row joins the working set like any row (both rows active: the slack at 0
            # at a_k = a_lim, the kink of eq. 11's penalty); a fixing row whose multiplier has the wrong
            # sign (lower bounds) leaves, and the other row fixes the slack instead
            step.switch = y_fix > DUAL_TOL * scale
        return step
