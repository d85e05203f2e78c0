"""The fail-safe QPs of verifier/longitudinal.py and verifier/lateral.py written in CVXPY, as references.

(i)  ``*_rebuilt``: the problem is built from scratch on every call and solved with ECOS, as the paper's
     CVXPY + ECOS tool chain does;
(ii) ``*_dpp``: built once with ``cp.Parameter``s (DPP) and re-solved with Clarabel.
Both state exactly the same problem as our OSQP formulation (same variables, constraints and cost), so
objectives are comparable.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from verifier.lateral import PSI_MAX, curvature_limit
from verifier.longitudinal import U_MAX, discretisation
from verifier.params import Params
from verifier.safe_distance import secants


def _solve(prob: cp.Problem, solver) -> float:
    """Objective, or NaN when the solver fails or does not report an optimal solution."""
    try:
        prob.solve(solver=solver)
    except cp.error.SolverError:
        return float("nan")
    return float(prob.value) if prob.status == "optimal" else float("nan")


# ------------------------------------------------------------------------------------- longitudinal
def _lon_problem(p: Params, x0, s_min, s_max, a_min, s1_rhs, alpha, beta, eva_rhs, t_eva):
    fp, vp = p.failsafe, p.vehicle
    N = fp.steps
    A, B = discretisation(fp.dt)
    X = cp.Variable((N, 4))
    U = cp.Variable(N)
    S1 = cp.Variable(N)
    S2 = cp.Variable(N)
    prev = [x0] + [X[k] for k in range(N - 1)]
    cons = [X[k] == A @ prev[k] + B * U[k] for k in range(N)]
    cons += [X[:, 0] >= s_min, X[:, 0] <= s_max, X[:, 1] >= 0, X[:, 1] <= vp.v_max,
             X[:, 2] >= a_min, X[:, 2] <= vp.a_lon_max, X[:, 3] >= vp.jerk_min, X[:, 3] <= vp.jerk_max,
             X[:, 2] + S1 >= fp.a_lim1, X[:, 2] + S2 >= fp.a_lim2, S1 >= 0, S2 >= 0, U >= -U_MAX, U <= U_MAX,
             X[N - 1, 0] + cp.multiply(alpha, X[N - 1, 1]) <= s1_rhs - beta,
             X[N - 1, 0] + t_eva * X[N - 1, 1] <= eva_rhs]           # eq. 24 (slack when no evasive rhs)
    cost = (fp.w_a * cp.sum_squares(X[:, 2]) + fp.w_j * cp.sum_squares(X[:, 3])
            + (fp.w_v + 5e-7) * cp.sum_squares(X[:, 1]) + 5e-7 * cp.sum_squares(X[:, 0]) + 1e-3 * cp.sum_squares(U)
            + fp.w_slack1 * cp.sum(S1) + fp.w_slack2 * cp.sum_squares(S2))
    return cp.Problem(cp.Minimize(cost), cons), X


def _lon_args(p: Params, call):
    (x0, s_min, s_max, a_min), kw = call
    fp, vp = p.failsafe, p.vehicle
    x0 = np.asarray(x0, dtype=float).copy()
    s0 = x0[0]
    x0[0] = 0.0
    x0[1] = max(x0[1], 0.0)
    x0[2] = float(np.clip(x0[2], min(a_min, vp.a_lon_min), vp.a_lon_max))
    x0[3] = float(np.clip(x0[3], vp.jerk_min, vp.jerk_max))
    alpha, beta = secants(a_min, fp.delta_brake, vp.v_max, fp.secant_count)
    big = 1e6
    rhs = kw.get("s1_rhs", np.inf) - s0
    eva = kw.get("eva_rhs", np.inf) - s0
    return (x0, np.maximum(np.asarray(s_min) - s0, -big), np.minimum(np.asarray(s_max) - s0, big), a_min,
            min(rhs, big), alpha, beta, min(eva, big), float(kw.get("t_eva", 1.0)))


def lon_rebuilt(p: Params, call) -> float:
    """Objective of the longitudinal QP built from scratch and solved with ECOS (reference (i))."""
    prob, _ = _lon_problem(p, *_lon_args(p, call))
    return _solve(prob, cp.ECOS)


class LonDPP:
    """Reference (ii): parameters, built once, re-solved with Clarabel."""

    def __init__(self, p: Params) -> None:
        N = p.failsafe.steps
        self.p = p
        self.x0 = cp.Parameter(4)
        self.smin = cp.Parameter(N)
        self.smax = cp.Parameter(N)
        self.amin = cp.Parameter()
        self.rhs = cp.Parameter(p.failsafe.secant_count)
        self.alpha = cp.Parameter(p.failsafe.secant_count)
        self.eva = cp.Parameter()
        self.teva = cp.Parameter(nonneg=True)
        fp, vp = p.failsafe, p.vehicle
        A, B = discretisation(fp.dt)
        X = cp.Variable((N, 4))
        U = cp.Variable(N)
        S1 = cp.Variable(N)
        S2 = cp.Variable(N)
        prev = [self.x0] + [X[k] for k in range(N - 1)]
        cons = [X[k] == A @ prev[k] + B * U[k] for k in range(N)]
        # alpha * v_N is parameter x variable: DPP allows it (the product is parameter-affine)
        cons += [X[:, 0] >= self.smin, X[:, 0] <= self.smax, X[:, 1] >= 0, X[:, 1] <= vp.v_max,
                 X[:, 2] >= self.amin, X[:, 2] <= vp.a_lon_max, X[:, 3] >= vp.jerk_min, X[:, 3] <= vp.jerk_max,
                 X[:, 2] + S1 >= fp.a_lim1, X[:, 2] + S2 >= fp.a_lim2, S1 >= 0, S2 >= 0, U >= -U_MAX,
                 U <= U_MAX, X[N - 1, 0] + cp.multiply(self.alpha, X[N - 1, 1]) <= self.rhs,
                 X[N - 1, 0] + self.teva * X[N - 1, 1] <= self.eva]
        cost = (fp.w_a * cp.sum_squares(X[:, 2]) + fp.w_j * cp.sum_squares(X[:, 3])
                + (fp.w_v + 5e-7) * cp.sum_squares(X[:, 1]) + 5e-7 * cp.sum_squares(X[:, 0])
                + 1e-3 * cp.sum_squares(U) + fp.w_slack1 * cp.sum(S1) + fp.w_slack2 * cp.sum_squares(S2))
        self.prob = cp.Problem(cp.Minimize(cost), cons)
        assert self.prob.is_dpp()

    def solve(self, call) -> float:
        x0, smin, smax, amin, rhs, alpha, beta, eva, teva = _lon_args(self.p, call)
        self.x0.value, self.smin.value, self.smax.value = x0, smin, smax
        self.amin.value, self.rhs.value, self.alpha.value = amin, rhs - beta, alpha
        self.eva.value, self.teva.value = eva, teva
        return _solve(self.prob, cp.CLARABEL)


# ------------------------------------------------------------------------------------------ lateral
def _lat_data(p: Params, call):
    (x0, v, a, kref, d_target, d_min, d_max, terminal), _ = call
    fp, vp = p.failsafe, p.vehicle
    N, dt = fp.steps, fp.dt
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    kref = np.asarray(kref, dtype=float)
    d_min = np.array(d_min, dtype=float)
    d_max = np.array(d_max, dtype=float)
    if terminal is not None:
        d_min[-1] = np.maximum(d_min[-1], terminal[0])
        d_max[-1] = np.minimum(d_max[-1], terminal[1])
    klim = np.maximum(curvature_limit(v[1:], np.asarray(a)[1:], vp.a_max, vp.kappa_max), np.abs(kref[1:]) + 1e-3)
    relax = np.abs(x0[2]) - vp.kappa_dot_max * dt * np.arange(1, N + 1)
    klo, khi = np.minimum(-klim, -relax), np.maximum(klim, relax)
    plo = np.full(N, -PSI_MAX)
    phi = np.full(N, PSI_MAX)
    kdlo = np.full(N, -vp.kappa_dot_max)
    kdhi = np.full(N, vp.kappa_dot_max)
    if terminal is not None:
        plo[-1], phi[-1] = -0.02, 0.02
        klo[-1], khi[-1] = max(klo[-1], kref[-1] - 0.003), min(khi[-1], kref[-1] + 0.003)
        kdlo[-1], kdhi[-1] = -0.01, 0.01
    return x0, v, kref, d_target, d_min, d_max, klo, khi, plo, phi, kdlo, kdhi


def _lat_cost(fp, X, U, d_target, kref):
    return (fp.w_d * cp.sum_squares(X[:, 0] - d_target) + fp.w_theta * cp.sum_squares(X[:, 1])
            + fp.w_kappa * cp.sum_squares(X[:, 2] - kref[1:]) + fp.w_kappa_dot * cp.sum_squares(X[:, 3])
            + fp.w_kappa_ddot * cp.sum_squares(U))


def lat_rebuilt(p: Params, call) -> float:
    """Objective of the lateral QP built from scratch and solved with ECOS (reference (i))."""
    fp, vp = p.failsafe, p.vehicle
    N, dt = fp.steps, fp.dt
    x0, v, kref, d_target, d_min, d_max, klo, khi, plo, phi, kdlo, kdhi = _lat_data(p, call)
    X = cp.Variable((N, 4))
    U = cp.Variable(N)
    cons = []
    prev = [x0] + [X[k] for k in range(N - 1)]
    for k in range(N):
        vk = v[k]
        A = np.array([[1, dt * vk, dt ** 2 * vk * vk / 2, dt ** 3 * vk * vk / 6], [0, 1, dt * vk, dt ** 2 * vk / 2],
                      [0, 0, 1, dt], [0, 0, 0, 1]])
        B = np.array([dt ** 4 * vk * vk / 24, dt ** 3 * vk / 6, dt ** 2 / 2, dt])
        e = np.array([-dt ** 2 * vk * vk / 2 * kref[k], -dt * vk * kref[k], 0, 0])
        cons.append(X[k] == A @ prev[k] + B * U[k] + e)
    off = [0.0, 0.5 * vp.wheelbase, vp.wheelbase]
    for i in range(3):
        cons += [X[:, 0] + off[i] * X[:, 1] >= d_min[:, i], X[:, 0] + off[i] * X[:, 1] <= d_max[:, i]]
    cons += [X[:, 1] >= plo, X[:, 1] <= phi, X[:, 2] >= klo, X[:, 2] <= khi, X[:, 3] >= kdlo, X[:, 3] <= kdhi,
             U >= -vp.kappa_ddot_max, U <= vp.kappa_ddot_max]
    prob = cp.Problem(cp.Minimize(_lat_cost(fp, X, U, d_target, kref)), cons)
    return _solve(prob, cp.ECOS)


class LatDPP:
    """Reference (ii) for the lateral QP. The speed-dependent dynamics enter as parameters through the
    products v_k * x (DPP needs parameter-affine data: each A(v)/B(v) entry is its own parameter)."""

    def __init__(self, p: Params) -> None:
        fp, vp = p.failsafe, p.vehicle
        N, dt = fp.steps, fp.dt
        self.p = p
        self.x0 = cp.Parameter(4)
        self.c1 = cp.Parameter(N)        # dt v
        self.c2 = cp.Parameter(N)        # dt^2 v^2 / 2
        self.c3 = cp.Parameter(N)        # dt^3 v^2 / 6
        self.c4 = cp.Parameter(N)        # dt^2 v / 2
        self.b0 = cp.Parameter(N)        # dt^4 v^2 / 24
        self.b1 = cp.Parameter(N)        # dt^3 v / 6
        self.e0 = cp.Parameter(N)
        self.e1 = cp.Parameter(N)
        self.kref = cp.Parameter(N)
        self.dt_ = cp.Parameter()
        names = ("dmin", "dmax")
        self.dmin = cp.Parameter((N, 3))
        self.dmax = cp.Parameter((N, 3))
        self.klo, self.khi = cp.Parameter(N), cp.Parameter(N)
        self.plo, self.phi = cp.Parameter(N), cp.Parameter(N)
        self.kdlo, self.kdhi = cp.Parameter(N), cp.Parameter(N)
        self.dT = cp.Parameter()
        del names
        X = cp.Variable((N, 4))
        U = cp.Variable(N)
        X0 = cp.Variable(4)               # pinned to the parameter: keeps every product parameter x variable
        cons = [X0 == self.x0]
        for k in range(N):
            p_ = X0 if k == 0 else X[k - 1]
            d, psi, kap, kd = p_[0], p_[1], p_[2], p_[3]
            cons += [X[k, 0] == d + self.c1[k] * psi + self.c2[k] * kap + self.c3[k] * kd + self.b0[k] * U[k]
                     + self.e0[k],
                     X[k, 1] == psi + self.c1[k] * kap + self.c4[k] * kd + self.b1[k] * U[k] + self.e1[k],
                     X[k, 2] == kap + dt * kd + dt ** 2 / 2 * U[k],
                     X[k, 3] == kd + dt * U[k]]
        off = [0.0, 0.5 * vp.wheelbase, vp.wheelbase]
        for i in range(3):
            cons += [X[:, 0] + off[i] * X[:, 1] >= self.dmin[:, i], X[:, 0] + off[i] * X[:, 1] <= self.dmax[:, i]]
        cons += [X[:, 1] >= self.plo, X[:, 1] <= self.phi, X[:, 2] >= self.klo, X[:, 2] <= self.khi,
                 X[:, 3] >= self.kdlo, X[:, 3] <= self.kdhi, U >= -vp.kappa_ddot_max, U <= vp.kappa_ddot_max]
        cost = (fp.w_d * cp.sum_squares(X[:, 0] - self.dT) + fp.w_theta * cp.sum_squares(X[:, 1])
                + fp.w_kappa * cp.sum_squares(X[:, 2] - self.kref) + fp.w_kappa_dot * cp.sum_squares(X[:, 3])
                + fp.w_kappa_ddot * cp.sum_squares(U))
        self.prob = cp.Problem(cp.Minimize(cost), cons)
        assert self.prob.is_dpp()

    def solve(self, call) -> float:
        p = self.p
        fp = p.failsafe
        dt = fp.dt
        x0, v, kref, d_target, d_min, d_max, klo, khi, plo, phi, kdlo, kdhi = _lat_data(p, call)
        vk = v[:-1]
        self.x0.value = np.asarray(x0, dtype=float)
        self.c1.value = dt * vk
        self.c2.value = dt ** 2 * vk ** 2 / 2
        self.c3.value = dt ** 3 * vk ** 2 / 6
        self.c4.value = dt ** 2 * vk / 2
        self.b0.value = dt ** 4 * vk ** 2 / 24
        self.b1.value = dt ** 3 * vk / 6
        self.e0.value = -dt ** 2 * vk ** 2 / 2 * kref[:-1]
        self.e1.value = -dt * vk * kref[:-1]
        self.kref.value = kref[1:]
        self.dmin.value, self.dmax.value = d_min, d_max
        self.klo.value, self.khi.value, self.plo.value, self.phi.value = klo, khi, plo, phi
        self.kdlo.value, self.kdhi.value = kdlo, kdhi
        self.dT.value = d_target
        return _solve(self.prob, cp.CLARABEL)
