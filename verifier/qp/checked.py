"""A small checked wrapper over OSQP: set up once per problem shape, update, validate, solve.

OSQP 1.x accepts invalid updates silently and keeps the old data, so every update
is checked here first (shapes, finiteness, l <= u), l and u are always updated together, and a
solution is returned only when OSQP reports ``solved`` and our own primal residual is small.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from ..backoff import Backoff
from ..budget import POLISH_RESERVE_S, POLISH_SHARE, QPLimits
from ..errors import SolverError
from .interior import InteriorPoint
from .polish import ReducedPolisher

INF = 1e20
NO_TIME_LIMIT = 1e10       # OSQP's own default: it refuses 0
# statuses whose iterate is worth polishing: solved (when OSQP's own polish failed), solved inaccurate,
# out of iterations or time (the iterate itself is not a solution)
POLISHABLE = frozenset(int(s.value) for s in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                        osqp.SolverStatus.OSQP_MAX_ITER_REACHED, osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED))
# working-set updates tried from a guess: a guess that needs more rarely certifies, and a failed try costs
# what ADMM then lacks within the time limit (longitudinal, bench episodes: 57 of 59 certified guesses took
# at most 8, a failed 16-update try 2.3 ms of a braking QP's 2 ms)
GUESS_ITER = 8
# statuses after which ADMM goes on (warm, from where it stopped) towards the next polish
_GO_ON = frozenset(int(s.value) for s in (osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
                                          osqp.SolverStatus.OSQP_MAX_ITER_REACHED))
# statuses after which the interior-point fallback is tried: every one but a certificate of infeasibility
_CERTAIN = frozenset(int(s.value) for s in (osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE,
                                            osqp.SolverStatus.OSQP_DUAL_INFEASIBLE))


@dataclass(frozen=True, eq=False)
class QPResult:
    x: np.ndarray
    y: np.ndarray
    objective: float
    iterations: int
    solve_ms: float
    primal_residual: float
    polished: str = "osqp"      # whose answer: "osqp" (OSQP's polish), "active-set" (ours), "admm" or "piqp"


class CheckedQP:
    """min 0.5 z'Pz + q'z  s.t.  l <= Az <= u, with a fixed sparsity pattern.

    ``col_scale`` c: OSQP works on z = c * w (variables of similar magnitude), which matters when
    states differ by orders of magnitude (d ~ 1 m, κ ~ 0.01 1/m); all inputs and outputs stay in z.

    With a ``polisher``, a solve first tries the polish from a guess given for it (``guess``: a
    neighbouring problem's optimum, e.g. the same manoeuvre a cycle earlier; its multipliers' pattern is
    the first working set) or else from the last certified optimum (the previous problem's active set,
    ``direct_iter`` working-set updates): when that is certified, OSQP is not run at all, and the data
    updates wait until a solve needs OSQP (``_flush``). A failed try costs one polish; after a failed try
    from the last optimum the next solves go to OSQP first, 2, 4, ... up to 32 of them after failures in a
    row (``Backoff``: where the active set keeps changing, the try rarely pays).

    With ``interior``, a problem that OSQP leaves unanswered without a certificate of infeasibility (out of
    iterations or time, inaccurate) is solved by the interior-point fallback within the limits'
    ``fallback_iter`` iterations (``interior.py``); its answer is checked like OSQP's.
    """

    def __init__(self, P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, l: np.ndarray, u: np.ndarray,
                 residual_tolerance: float | np.ndarray = 1e-3, name: str = "QP",
                 col_scale: np.ndarray | None = None,
                 polisher: ReducedPolisher | None = None, polish_after: int = 0, direct_iter: int = 2,
                 interior: InteriorPoint | None = None, **settings) -> None:
        self.name = name
        self.polisher = polisher
        self.interior = interior
        self._fallback_iter = 0             # of the next solves (set_limits)
        self.direct_iter = direct_iter
        self._pending: dict = {}            # data updates not yet given to OSQP (a direct polish needs none)
        self._pending_ws: tuple[np.ndarray, np.ndarray | None] | None = None
        self._guess: tuple[np.ndarray, np.ndarray] | None = None    # see guess()
        self._direct_backoff = Backoff(2, 4)
        self.polish_after = polish_after if polisher is not None else 0
        self._P_full = sp.csr_matrix(P)
        P = sp.triu(sp.csc_matrix(P), format="csc")
        A = sp.csc_matrix(A)
        P.sort_indices()
        A.sort_indices()
        self.n = P.shape[0]
        self.m = A.shape[0]
        if P.shape != (self.n, self.n) or A.shape[1] != self.n:
            raise SolverError(f"QP shapes inconsistent: P {P.shape}, A {A.shape}")
        self.P = P
        self.A = A
        self.q = np.array(q, dtype=float)
        self.l = np.array(l, dtype=float)
        self.u = np.array(u, dtype=float)
        self._check_vec(q=self.q, l=self.l, u=self.u)
        tol = np.asarray(residual_tolerance, dtype=float)
        if tol.shape not in ((), (self.m,)) or not np.all(tol > 0):
            raise SolverError(f"residual_tolerance: one positive number or {self.m} (one per row)")
        self._row_tol = np.broadcast_to(tol, (self.m,))     # per row, in the row's units
        self.residual_tolerance = float(tol.max())           # the loosest (for OSQP's own max-norm residual)
        self.settings = dict(verbose=False, warm_starting=True, polishing=False)
        self.settings.update(settings)
        c = np.ones(self.n) if col_scale is None else np.asarray(col_scale, dtype=float)
        if c.shape != (self.n,) or not np.all(c > 0):
            raise SolverError("col_scale must be n positive numbers")
        self.c = c
        self._a_scale = c[np.repeat(np.arange(self.n), np.diff(A.indptr))]
        p_cols = np.repeat(np.arange(self.n), np.diff(P.indptr))
        self._p_scale = c[P.indices] * c[p_cols]
        self.solver = osqp.OSQP()
        self.solver.setup(sp.csc_matrix((P.data * self._p_scale, P.indices, P.indptr), shape=P.shape),
                          self.q * c, sp.csc_matrix((A.data * self._a_scale, A.indices, A.indptr), shape=A.shape),
                          np.maximum(self.l, -INF), np.minimum(self.u, INF), **self.settings)
        self.last: QPResult | None = None
        self._time_limit = self.settings.get("time_limit", 0.0)
        self._max_iter_setting = int(self.settings.get("max_iter", 4000))
        self._max_iter = self._max_iter_setting          # of the next solves (set_limits)
        self.work = (0, 0, 0)   # (ADMM iterations, polishes, interior-point iterations) of the last solve
        self._polishes = 0
        self._polish_reserve = POLISH_RESERVE_S   # [s] follows what the polishes cost (_run)
        if self.polish_after:
            self.solver.update_settings(max_iter=min(self.polish_after, self._max_iter))

    # ------------------------------------------------------------------ checks
    def _check_vec(self, q=None, l=None, u=None) -> None:
        if q is not None:
            if q.shape != (self.n,) or not np.isfinite(q).all():
                raise SolverError(f"q: expected {self.n} finite values, got shape {q.shape}")
        if l is not None or u is not None:
            if l is None or u is None:
                raise SolverError("l and u must be updated together")
            if l.shape != (self.m,) or u.shape != (self.m,):
                raise SolverError(f"l/u: expected {self.m} values, got {l.shape}/{u.shape}")
            if ((l <= u) & (l < np.inf) & (u > -np.inf)).all():
                return                   # the usual case in one pass (False for NaN, l > u or infinities)
            if np.any(np.isnan(l)) or np.any(np.isnan(u)) or np.any(l == np.inf) or np.any(u == -np.inf):
                raise SolverError("l/u contain NaN or impossible infinities")
            bad = np.nonzero(l > u)[0]
            if bad.size:
                raise SolverError(f"l > u in {bad.size} rows (first row {bad[0]}: {l[bad[0]]} > {u[bad[0]]})")

    def update(self, q: np.ndarray | None = None, l: np.ndarray | None = None, u: np.ndarray | None = None,
               Px: np.ndarray | None = None, Ax: np.ndarray | None = None) -> None:
        """Checked update; raises SolverError and leaves the problem unchanged on invalid data."""
        q = None if q is None else np.asarray(q, dtype=float)
        l = None if l is None else np.asarray(l, dtype=float)
        u = None if u is None else np.asarray(u, dtype=float)
        self._check_vec(q, l, u)
        if Px is not None:
            Px = np.asarray(Px, dtype=float)
            if Px.shape != self.P.data.shape or not np.isfinite(Px).all():
                raise SolverError(f"Px: expected {self.P.data.shape[0]} finite values")
        if Ax is not None:
            Ax = np.asarray(Ax, dtype=float)
            if Ax.shape != self.A.data.shape or not np.isfinite(Ax).all():
                raise SolverError(f"Ax: expected {self.A.data.shape[0]} finite values")
        kw = {}
        if q is not None:
            kw["q"] = q * self.c
            self.q = q
        if l is not None:
            kw["l"] = np.maximum(l, -INF)
            kw["u"] = np.minimum(u, INF)
            self.l, self.u = l, u
        if Px is not None:
            kw["Px"] = Px * self._p_scale
            self.P.data[:] = Px
            self._P_full = sp.csr_matrix(self.P + sp.triu(self.P, 1).T)
        if Ax is not None:
            kw["Ax"] = Ax * self._a_scale
            self.A.data[:] = Ax
        if kw:
            self._pending.update(kw)      # every entry is a whole vector: the latest one is the data

    def _flush(self) -> None:
        """Give OSQP the data updates and the warm start that were held back (data first, so the warm
        start is scaled as the solve that uses it)."""
        if self._pending:
            kw, self._pending = self._pending, {}
            self.solver.update(**kw)
        if self._pending_ws is not None:
            (x, y), self._pending_ws = self._pending_ws, None
            if y is None:
                self.solver.warm_start(x=x)
            else:
                self.solver.warm_start(x=x, y=y)

    def warm_start(self, x: np.ndarray, y: np.ndarray | None = None) -> None:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            return
        if y is not None:
            y = np.asarray(y, dtype=float)
            if y.shape != (self.m,) or not np.all(np.isfinite(y)):
                y = None
        self._pending_ws = (x / self.c, y)

    def guess(self, x: np.ndarray, y: np.ndarray) -> None:
        """The optimum (x, y) of a neighbouring problem, e.g. the same manoeuvre a cycle earlier shifted to
        this start: the next solve tries the direct polish from it (instead of from the last problem
        solved, which may be another start's) and warm-starts OSQP with it. Ignored unless well-formed."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.shape != (self.n,) or y.shape != (self.m,) or not (np.isfinite(x).all() and np.isfinite(y).all()):
            return
        self._guess = (x, y)
        self._pending_ws = (x / self.c, y)

    def set_time_limit(self, seconds: float) -> None:
        """Bound the next solves (0: no limit)."""
        self.set_limits(QPLimits(seconds, None))

    def set_limits(self, limits: QPLimits) -> None:
        """Bound the next solves: wall-clock seconds (0: none), ADMM iterations (None: the set-up's) and the
        interior-point fallback's iterations."""
        self._fallback_iter = limits.fallback_iter
        if limits.time_limit != self._time_limit:
            self.solver.update_settings(time_limit=limits.time_limit if limits.time_limit > 0 else NO_TIME_LIMIT)
            self._time_limit = limits.time_limit
        cap = self._max_iter_setting if limits.max_iter is None else max(1, min(limits.max_iter,
                                                                               self._max_iter_setting))
        if cap != self._max_iter:
            self._max_iter = cap
            self.solver.update_settings(max_iter=min(self.polish_after, cap) if self.polish_after else cap)

    def _run(self, deadline: float | None = None):
        """One OSQP solve, then our polish of its iterate unless OSQP solved and polished it itself (the
        polish gives up at ``deadline``, perf_counter seconds)."""
        self._flush()
        res = self.solver.solve(raise_error=False)
        x = np.asarray(res.x, dtype=float) * self.c
        y = np.asarray(res.y, dtype=float)
        solved = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        source = "osqp" if res.info.status_polish == 1 else "admm"
        if (self.polisher is not None and res.info.status_val in POLISHABLE and not (solved and source == "osqp")
                and np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            t0 = time.perf_counter()
            self._polishes += 1
            done = self.polisher.polish(self._P_full, self.q, self.A, self.l, self.u, x, y, deadline=deadline)
            # what a polish costs here (decays slowly): the time ADMM leaves for the last one
            self._polish_reserve = max(time.perf_counter() - t0, 0.95 * self._polish_reserve)
            if done is not None:
                x, y, source = done.x, done.y, "active-set"
        return res, solved, x, y, source

    def solve(self) -> QPResult:
        """Solve; SolverError unless the answer is OSQP's "solved" or our KKT-certified polish of its
        iterate (polish.py), and the primal residual is within tolerance.

        With ``polish_after`` = k, ADMM runs k iterations and the iterate is polished; only when that
        gives no certificate does ADMM go on (warm, from where it stopped) for 2k, 4k, ... more, with a
        polish after each, up to ``max_iter`` and the time limit. ADMM's tail is slow on these problems;
        the polish is not, but it needs an iterate near enough to the optimum's active set.
        """
        t = time.perf_counter()
        self._polishes = 0
        self.work = (0, 0, 0)
        direct = self._direct(t)
        if direct is not None:
            self.work = (0, self._polishes, 0)
            return direct
        deadline = t + self._time_limit if self._time_limit > 0 else None
        run = self._run(deadline)
        iters = int(run[0].info.iter)
        self.work = (iters, self._polishes, 0)
        res, solved, x, y, source = run
        if self.polish_after and not solved and source != "active-set" and res.info.status_val in _GO_ON:
            run, iters = self._continued(t, deadline, run, iters)
        try:
            return self._accepted(t, run, iters)
        except SolverError:
            fallback = self._fallback(t, run[0].info.status_val, iters)
            if fallback is None:
                raise
            return fallback

    def _fallback(self, t: float, status: int, iters: int) -> QPResult | None:
        """The interior-point fallback's answer, if it has iterations left, OSQP gave no certificate of
        infeasibility, and the answer passes our residual check."""
        if self.interior is None or self._fallback_iter <= 0 or status in _CERTAIN:
            return None
        ans, n = self.interior.solve(self._P_full, self.q, self.A, self.l, self.u, self._fallback_iter)
        self.work = (iters, self._polishes, n)
        if ans is None:
            return None
        viol, within = self._violation(ans.x)
        if not within:
            return None
        out = QPResult(ans.x, ans.y, self._objective(ans.x), iters, (time.perf_counter() - t) * 1e3, viol, "piqp")
        self.last = out
        self._pending_ws = (ans.x / self.c, ans.y)
        return out

    def _continued(self, t: float, deadline: float | None, run: tuple, iters: int) -> tuple[tuple, int]:
        """ADMM on from where ``run`` stopped, 2k, 4k, ... iterations at a time with a polish after each,
        until a certificate, a status it cannot go on from, ``max_iter`` or the time limit; the last run and
        the iterations in all."""
        step = self.polish_after
        try:
            while iters < self._max_iter:
                # ADMM stops early enough for the polish of its iterate to end within the limit
                reserve = min(self._polish_reserve, POLISH_SHARE * self._time_limit)
                left = (self._time_limit - (time.perf_counter() - t) - reserve
                        if self._time_limit > 0 else 0.0)
                if self._time_limit > 0 and left <= 1e-4:
                    break
                step = min(2 * step, self._max_iter - iters)
                self.solver.update_settings(max_iter=step, **({"time_limit": left} if self._time_limit > 0 else {}))
                run = self._run(deadline)
                res, solved, _, _, source = run
                iters += int(res.info.iter)
                self.work = (iters, self._polishes, 0)
                if solved or source == "active-set" or res.info.status_val not in _GO_ON:
                    break
        finally:
            self.solver.update_settings(max_iter=min(self.polish_after, self._max_iter),
                                        **({"time_limit": self._time_limit} if self._time_limit > 0 else {}))
        return run, iters

    def _accepted(self, t: float, run: tuple, iters: int) -> QPResult:
        """The run's answer if it is certified and within tolerance, else SolverError (and no warm start
        from its iterate)."""
        res, solved, x, y, source = run
        ms = (time.perf_counter() - t) * 1e3
        try:
            if not solved and source != "active-set":
                raise SolverError(f"{self.name}: OSQP status {res.info.status!r} after {iters} iterations")
            if not np.all(np.isfinite(x)):
                raise SolverError(f"{self.name}: OSQP returned non-finite x")
            viol, within = self._violation(x)
            osqp_res = res.info.prim_res if source != "active-set" else 0.0   # ADMM's residual, not ours
            if not within or osqp_res > self.residual_tolerance:
                raise SolverError(f"{self.name}: OSQP residual too large (own check {viol:.2e}, "
                                  f"osqp {osqp_res:.2e})")
        except SolverError:
            # a failed solve leaves a garbage iterate; never warm-start the next problem from it
            if self.last is not None:
                self._pending_ws = (self.last.x / self.c, self.last.y)
            else:
                self._pending_ws = (np.zeros(self.n), np.zeros(self.m))
            raise
        obj = float(res.info.obj_val) if source != "active-set" else self._objective(x)
        out = QPResult(x, y, obj, iters, ms, viol, source)
        self.last = out
        if source == "active-set":                     # the next solve starts from the exact optimum
            self._pending_ws = (x / self.c, y)
        return out

    def _direct(self, t: float) -> QPResult | None:
        """The polish from a guess (guess()) or else from the last certified optimum, when it certifies
        this problem's optimum."""
        guess, self._guess = self._guess, None
        last = self.last
        if self.polisher is None or self.direct_iter <= 0:
            return None
        backoff = None
        if guess is None:             # the last problem's active set: backed off where it keeps failing
            backoff = self._direct_backoff
            if last is None or last.polished not in ("active-set", "piqp") or not backoff.ready():
                return None
            self._polishes += 1
            done = self.polisher.polish(self._P_full, self.q, self.A, self.l, self.u, last.x, last.y,
                                        max_iter=self.direct_iter)
        else:                         # the multipliers' pattern of the neighbouring problem
            self._polishes += 1
            done = self.polisher.polish(self._P_full, self.q, self.A, self.l, self.u, guess[0], guess[1],
                                        max_iter=GUESS_ITER, duals_only=True)
        viol, within = (np.inf, False) if done is None else self._violation(done.x)
        if not within:
            if backoff is not None:
                backoff.failed()
            return None
        if backoff is not None:
            backoff.succeeded()
        out = QPResult(done.x, done.y, self._objective(done.x), 0, (time.perf_counter() - t) * 1e3, viol,
                       "active-set")
        self.last = out
        self._pending_ws = (done.x / self.c, done.y)
        return out

    def _violation(self, x: np.ndarray) -> tuple[float, bool]:
        """Our own primal residual: the largest violation of l <= Ax <= u, and whether every row's is
        within that row's tolerance."""
        Ax = self.A @ x
        v = np.maximum(0.0, np.maximum(self.l - Ax, Ax - self.u))
        return float(np.max(v, initial=0.0)), bool(np.all(v <= self._row_tol))

    def _objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ (self._P_full @ x) + self.q @ x)


def csc_positions(A: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Index into A.data of each (row, col) entry (which must be in the sparsity pattern)."""
    A = sp.csc_matrix(A)
    A.sort_indices()
    out = np.empty(len(rows), dtype=np.int64)
    for j, (r, c) in enumerate(zip(rows, cols)):
        start, stop = A.indptr[c], A.indptr[c + 1]
        k = np.searchsorted(A.indices[start:stop], r)
        if k >= stop - start or A.indices[start + k] != r:
            raise SolverError(f"entry ({r}, {c}) not in the sparsity pattern")
        out[j] = start + k
    return out
