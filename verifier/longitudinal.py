"""Longitudinal fail-safe QP (Sec. V-A): state (s, v, a, j), input u = d^4 s/dt^4 (eq. 8).

Sparse formulation with the states as variables (better conditioned than a condensed one), positions
relative to s0. Constraints: exact discretisation of eq. 8, collision bounds s_min <= s <= s_max
(eq. 9, 19, 20), box limits (eq. 10), comfort slacks (eq. 11), terminal invariably-safe-set constraints
(secant safe distance eq. 25-26 and evasive distance eq. 24). Cost eq. 12. An answer is OSQP's or the
active-set polish of qp/polish.py (the comfort slacks eliminated as hinges), tried first from the same
manoeuvre's optimum of the last start, shifted (warm_start).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import SolverError
from .params import Params
from .memory import shifted_steps
from .budget import QPLimits
from .qp import CheckedQP, InteriorPoint, ReducedPolisher, csc_positions
from .qp.builder import RowBuilder
from .safe_distance import secants

POLISH_ITER = 16    # working-set updates per active-set polish (PDAS on the hinge slacks needs more than lateral)
U_MAX = 200.0   # |d^4 s / dt^4| bound: only conditions the problem, never binding for a real vehicle


def discretisation(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of the quadruple integrator."""
    A = np.array([[1, dt, dt ** 2 / 2, dt ** 3 / 6], [0, 1, dt, dt ** 2 / 2], [0, 0, 1, dt], [0, 0, 0, 1]])
    B = np.array([dt ** 4 / 24, dt ** 3 / 6, dt ** 2 / 2, dt])
    return A, B


@dataclass(frozen=True, eq=False)
class LonSolution:
    s: np.ndarray        # (N+1,) absolute, including the initial state
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    u: np.ndarray        # (N,)
    objective: float
    solve_ms: float
    iterations: int
    optimum: tuple[np.ndarray, np.ndarray] | None = None   # the QP's (x, y): the guess of a later solve


class LongitudinalQP:
    """Set up once for N = params.failsafe.steps; each call only updates vectors (and secant slopes)."""

    def __init__(self, params: Params, qp_class: type[CheckedQP] = CheckedQP) -> None:
        fp, vp, sv = params.failsafe, params.vehicle, params.solver
        self.params = params
        N = fp.steps
        self.N = N
        self.h = fp.secant_count
        self.Ad, self.Bd = discretisation(fp.dt)
        self.n = 7 * N
        self.ix = lambda k, c: 4 * (k - 1) + c      # state c of x_k, k = 1..N
        self.iu = lambda k: 4 * N + k               # u_k, k = 0..N-1
        alpha, _ = secants(vp.a_lon_min, fp.delta_brake, vp.v_max, self.h)
        A = self._constraints(alpha)
        self.q0 = np.zeros(self.n)
        self.q0[5 * N:6 * N] = fp.w_slack1
        l, u = self._bounds(np.zeros(4), np.full(N, -1e3), np.full(N, 1e3), vp.a_lon_min, np.inf, np.inf,
                            alpha, 1.0)
        # each comfort slack (eq. 11) with its own bound row and its coupling row a_k + s_k >= a_lim
        ks = np.arange(N)
        hinges = np.r_[np.c_[5 * N + ks, self.r_pos + ks, self.r_slack + ks],
                       np.c_[6 * N + ks, self.r_pos + N + ks, self.r_slack + N + ks]]
        self.qp = qp_class(sp.diags(self._cost_diagonal(), format="csc"), self.q0, A, l, u,
                            residual_tolerance=fp.residual_tolerance, name='longitudinal QP', eps_abs=sv.osqp_eps_abs,
                            eps_rel=sv.osqp_eps_rel, max_iter=sv.osqp_max_iter, time_limit=sv.osqp_time_limit,
                            adaptive_rho=True, adaptive_rho_interval=25, scaling=10,
                            check_termination=10, polishing=True,
                            polisher=ReducedPolisher(A, np.arange(4 * N), np.arange(4 * N), hinges=hinges,
                                                     max_iter=POLISH_ITER),
                            polish_after=sv.polish_after, interior=InteriorPoint())
        self._alpha = alpha
        self._teva = 1.0

    def _constraints(self, alpha: np.ndarray) -> sp.csc_matrix:
        """A: dynamics rows (4 per step), state box rows, the slack coupling rows (a_k + s_k), the slacks'
        own rows, input rows, the terminal secant rows (eq. 25-26) and the evasive one (eq. 24); the offsets
        (r_box, r_slack, r_pos, r_u, r_term, r_eva, m) and where the terminal rows' speed entries sit."""
        N, ix, iu = self.N, self.ix, self.iu
        is1 = lambda k: 5 * N + k - 1               # noqa: E731
        is2 = lambda k: 6 * N + k - 1               # noqa: E731
        b = RowBuilder(self.n)
        b.dynamics(N, self.Ad, self.Bd, ix, iu)     # x_{k+1} - A x_k - B u_k = (A x0 if k == 0)
        self.r_box = b.m
        for k in range(1, N + 1):
            for c in range(4):
                b.row([(ix(k, c), 1.0)])
        self.r_slack = b.m
        for slack in (is1, is2):
            for k in range(1, N + 1):
                b.row([(ix(k, 2), 1.0), (slack(k), 1.0)])
        self.r_pos = b.m
        for slack in (is1, is2):
            for k in range(1, N + 1):
                b.row([(slack(k), 1.0)])
        self.r_u = b.m
        for k in range(N):
            b.row([(iu(k), 1.0)])
        self.r_term = b.m
        for i in range(self.h):
            b.row([(ix(N, 0), 1.0), (ix(N, 1), float(alpha[i]))])
        self.r_eva = b.row([(ix(N, 0), 1.0), (ix(N, 1), 1.0)])
        self.m = b.m
        A = b.matrix()
        self._pos_alpha = csc_positions(A, np.arange(self.r_term, self.r_term + self.h),
                                        np.full(self.h, ix(N, 1)))
        self._pos_teva = csc_positions(A, np.array([self.r_eva]), np.array([ix(N, 1)]))
        self.Ax0 = A.copy()
        return A

    def _cost_diagonal(self) -> np.ndarray:
        """P's diagonal: eq. 12's weights on a, j and v (small ones on s and u keep P positive definite) and
        the quadratic comfort slacks."""
        fp, N, ix = self.params.failsafe, self.N, self.ix
        pdiag = np.zeros(self.n)
        pdiag[[ix(k, 2) for k in range(1, N + 1)]] = 2 * fp.w_a
        pdiag[[ix(k, 3) for k in range(1, N + 1)]] = 2 * fp.w_j
        pdiag[[ix(k, 1) for k in range(1, N + 1)]] = 2 * fp.w_v + 1e-6
        pdiag[[ix(k, 0) for k in range(1, N + 1)]] = 1e-6
        pdiag[4 * N:5 * N] = 2e-3
        pdiag[6 * N:7 * N] = 2 * fp.w_slack2
        return pdiag

    def _bounds(self, x0, s_min, s_max, a_min, s1_rhs, eva_rhs, alpha, t_eva):
        fp, vp = self.params.failsafe, self.params.vehicle
        N, h = self.N, self.h
        l = np.empty(self.m)
        u = np.empty(self.m)
        ax0 = self.Ad @ x0
        l[:4 * N] = 0.0
        u[:4 * N] = 0.0
        l[:4] = ax0
        u[:4] = ax0
        box_l = np.stack([s_min, np.zeros(N), np.full(N, a_min), np.full(N, vp.jerk_min)], axis=1).ravel()
        box_u = np.stack([s_max, np.full(N, vp.v_max), np.full(N, vp.a_lon_max), np.full(N, vp.jerk_max)],
                         axis=1).ravel()
        l[self.r_box:self.r_slack] = box_l
        u[self.r_box:self.r_slack] = box_u
        l[self.r_slack:self.r_slack + N] = fp.a_lim1
        l[self.r_slack + N:self.r_pos] = fp.a_lim2
        u[self.r_slack:self.r_pos] = np.inf
        l[self.r_pos:self.r_u] = 0.0
        u[self.r_pos:self.r_u] = np.inf
        l[self.r_u:self.r_term] = -U_MAX
        u[self.r_u:self.r_term] = U_MAX
        _, beta = secants(a_min, fp.delta_brake, vp.v_max, h)
        l[self.r_term:self.r_eva] = -np.inf
        u[self.r_term:self.r_eva] = s1_rhs - beta if np.isfinite(s1_rhs) else np.inf
        l[self.r_eva] = -np.inf
        u[self.r_eva] = eva_rhs if np.isfinite(eva_rhs) else np.inf
        return l, u

    def warm_start(self, prev: LonSolution, shift: int) -> None:
        """Start the next solve from a previous solution shifted by ``shift`` steps (its tail repeated): from
        its optimum (x, y) when it has one (the polish tries its multipliers' pattern first, CheckedQP.guess),
        else OSQP from its states and inputs."""
        N = self.N
        if shift < 0 or shift >= N:
            return
        if prev.optimum is not None:
            self.qp.guess(*self.shifted(*prev.optimum, shift))
            return
        idx = np.minimum(np.arange(1, N + 1) + shift, N)
        s = prev.s[idx] - prev.s[shift]
        X = np.stack([s, prev.v[idx], prev.a[idx], prev.j[idx]], axis=1).ravel()
        u = prev.u[np.minimum(np.arange(N) + shift, N - 1)]
        a = prev.a[idx]
        fp = self.params.failsafe
        self.qp.warm_start(np.r_[X, u, np.maximum(fp.a_lim1 - a, 0.0), np.maximum(fp.a_lim2 - a, 0.0)])

    def shifted(self, x: np.ndarray, y: np.ndarray, shift: int) -> tuple[np.ndarray, np.ndarray]:
        """A solution (x, y) of this QP moved ``shift`` steps earlier, its last step repeated, positions
        re-based to the new start: variables (states, inputs, both slacks) and rows (dynamics, boxes, slack,
        slack-bound and input rows) are step-major; the terminal rows keep their multipliers."""
        N, shift = self.N, max(int(shift), 0)
        xs = shifted_steps(x, N, (4, 1, 1, 1), shift)
        if shift:
            xs[0:4 * N:4] -= x[4 * (min(shift, N) - 1)]
        return xs, shifted_steps(y, N, (4, 4, 1, 1, 1, 1, 1), shift)

    def solve(self, x0: np.ndarray, s_min: np.ndarray, s_max: np.ndarray, a_min: float,
              s1_rhs: float = np.inf, eva_rhs: float = np.inf, t_eva: float = 1.0,
              time_limit: float | None = None, max_iter: int | None = None, fallback_iter: int = 0) -> LonSolution:
        """x0 = (s, v, a, j) absolute; bounds for steps 1..N on the reference point (rear axle).

        ``s1_rhs``: s_N + g_i(v_N) <= s1_rhs for every secant (eq. 26); ``eva_rhs``: s_N + t_eva v_N <=
        eva_rhs (eq. 24); the limits as ``LateralQP.solve``'s. Raises SolverError when infeasible or inaccurate.
        """
        fp, vp = self.params.failsafe, self.params.vehicle
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (4,) or not np.all(np.isfinite(x0)):
            raise SolverError("longitudinal x0 must be 4 finite numbers")
        s0 = x0[0]
        rel = x0.copy()
        rel[0] = 0.0
        # clamp the initial state into the box so that a tiny violation is not "infeasible"
        rel[1] = max(rel[1], 0.0)
        rel[2] = float(np.clip(rel[2], min(a_min, vp.a_lon_min), vp.a_lon_max))
        rel[3] = float(np.clip(rel[3], vp.jerk_min, vp.jerk_max))
        alpha, _ = secants(a_min, fp.delta_brake, vp.v_max, self.h)
        Ax = None
        if not np.array_equal(alpha, self._alpha) or t_eva != self._teva:
            Ax = self.Ax0.data.copy()
            Ax[self._pos_alpha] = alpha
            Ax[self._pos_teva] = t_eva
        l, u = self._bounds(rel, np.asarray(s_min, dtype=float) - s0, np.asarray(s_max, dtype=float) - s0,
                            a_min, s1_rhs - s0, eva_rhs - s0, alpha, t_eva)
        self.qp.update(l=l, u=u, Ax=Ax)
        self.qp.set_limits(QPLimits(self.params.solver.osqp_time_limit if time_limit is None else time_limit,
                                    max_iter, fallback_iter))
        if Ax is not None:
            self._alpha, self._teva = alpha, t_eva
        res = self.qp.solve()
        X = res.x[:4 * self.N].reshape(self.N, 4)
        s = np.r_[0.0, X[:, 0]] + s0
        return LonSolution(s, np.r_[rel[1], X[:, 1]], np.r_[rel[2], X[:, 2]], np.r_[rel[3], X[:, 3]],
                           res.x[4 * self.N:5 * self.N], res.objective, res.solve_ms, res.iterations,
                           (res.x, res.y))
