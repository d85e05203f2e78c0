"""Lateral fail-safe QP (Sec. V-B): state (d, ψ, κ, κ̇) with ψ = θ - θ_Γ, input κ̈ (eq. 13).

Linear time-varying in v(t) of the planned longitudinal motion. Per step the exact discretisation of
d' = vψ, ψ' = v(κ - κ_Γ), κ'' = u with v, κ_Γ constant over the step. Constraints: three circles
d_i = d + (i-1)/2 l ψ within [d_i,min, d_i,max] (eq. 14-16), curvature within the friction circle and the
steering limit (eq. 17), κ̇ limit, terminal state aligned with the target lane. Cost eq. 18.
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

PSI_MAX = 0.35   # keeps the small-angle model of eq. 14 valid


def discretisation(dt: float, v: float, kappa_ref: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, e) of one step at speed v on a path of curvature kappa_ref."""
    A = np.array([[1, dt * v, dt ** 2 * v * v / 2, dt ** 3 * v * v / 6],
                  [0, 1, dt * v, dt ** 2 * v / 2],
                  [0, 0, 1, dt],
                  [0, 0, 0, 1]])
    B = np.array([dt ** 4 * v * v / 24, dt ** 3 * v / 6, dt ** 2 / 2, dt])
    e = np.array([-dt ** 2 * v * v / 2 * kappa_ref, -dt * v * kappa_ref, 0.0, 0.0])
    return A, B, e


def curvature_limit(v: np.ndarray, a: np.ndarray, a_max: float, kappa_max: float) -> np.ndarray:
    """Eq. 17: |κ| <= min(sqrt(a_max^2 - a^2) / v^2, κ_max) (v floored at 0.5 m/s)."""
    lat = np.sqrt(np.maximum(a_max ** 2 - np.asarray(a) ** 2, 0.0))
    return np.minimum(lat / np.maximum(np.asarray(v), 0.5) ** 2, kappa_max)


@dataclass(frozen=True, eq=False)
class LatSolution:
    d: np.ndarray        # (N+1,)
    psi: np.ndarray
    kappa: np.ndarray
    kappa_dot: np.ndarray
    u: np.ndarray
    objective: float
    solve_ms: float
    iterations: int
    optimum: tuple[np.ndarray, np.ndarray] | None = None   # the QP's (x, y): start_from of a later solve


class LateralQP:
    """Set up once for N; each call updates the speed-dependent matrix values and the bounds."""

    def __init__(self, params: Params, qp_class: type[CheckedQP] = CheckedQP) -> None:
        fp, vp, sv = params.failsafe, params.vehicle, params.solver
        self.params = params
        N = fp.steps
        self.N = N
        self.dt = fp.dt
        self.n = 5 * N
        self.ix = lambda k, c: 4 * (k - 1) + c      # z's index of state c at step k (1..N)
        self.offsets = np.array([0.0, 0.5 * vp.wheelbase, vp.wheelbase])
        A = self._constraints()
        self.A0 = A
        self._ix_d = np.array([self.ix(k, 0) for k in range(1, N + 1)])          # d_k and kappa_k in z
        self._ix_kappa = np.array([self.ix(k, 2) for k in range(1, N + 1)])
        self.pdiag = self._cost_diagonal()
        self._st_l = np.tile([-PSI_MAX, 0.0, -vp.kappa_dot_max], (N, 1))     # psi and kappa_dot bounds
        self._st_u = np.tile([PSI_MAX, 0.0, vp.kappa_dot_max], (N, 1))
        l = np.full(self.m, -1e3)
        u = np.full(self.m, 1e3)
        l[:4 * N] = u[:4 * N] = 0.0
        col = np.r_[np.tile([1.0, 0.1, 0.01, 0.01], N), np.full(N, 0.1)]
        self.qp = qp_class(sp.diags(self.pdiag, format="csc"), np.zeros(self.n), A, l, u, col_scale=col, rho=1.0,
                            residual_tolerance=self._row_tolerances(), name='lateral QP', eps_abs=sv.osqp_eps_abs,
                            eps_rel=sv.osqp_eps_rel, max_iter=sv.osqp_max_iter, time_limit=sv.osqp_time_limit,
                            adaptive_rho=True, adaptive_rho_interval=25,
                            # A changes on every call (v-dependent dynamics) and col_scale evens out the
                            # variables already: one equilibration pass per update is enough
                            scaling=1,
                            # qp/polish.py's certified polish runs anyway; OSQP's own fails on most of these QPs
                            check_termination=10, polishing=False,
                            polisher=ReducedPolisher(A, np.arange(4 * N), np.arange(4 * N)),
                            polish_after=sv.polish_after, interior=InteriorPoint())

    def _constraints(self) -> sp.csc_matrix:
        """A at unit speed and zero reference curvature: dynamics rows (4 per step), circle rows (3 per step),
        state rows (psi, kappa, kappa_dot per step), input rows; the row offsets r_circ, r_state, r_u, m and
        where each speed-dependent dynamics entry sits in A.data (``_dyn_*``)."""
        N, ix = self.N, self.ix
        iu = lambda k: 4 * N + k               # noqa: E731
        b = RowBuilder(self.n)
        A1, B1, _ = discretisation(self.dt, 1.0, 0.0)
        b.dynamics(N, A1, B1, ix, iu, tag=True)
        self.r_circ = b.m
        for k in range(1, N + 1):
            for i in range(3):
                b.row([(ix(k, 0), 1.0)] + ([(ix(k, 1), self.offsets[i])] if self.offsets[i] != 0 else []))
        self.r_state = b.m                      # psi, kappa, kappa_dot rows
        for k in range(1, N + 1):
            for c in (1, 2, 3):
                b.row([(ix(k, c), 1.0)])
        self.r_u = b.m
        for k in range(N):
            b.row([(iu(k), 1.0)])
        self.m = b.m
        A = b.matrix()
        self._speed_entries(A, b.tagged)
        return A

    def _speed_entries(self, A: sp.csc_matrix, dyn_entries: list) -> None:
        """Each v-dependent entry of A is -coef * v_k ** power (see discretisation): its coef, power, step
        and position in A.data."""
        dt = self.dt
        self._dyn = dyn_entries
        coef = {("A", 0, 1): (dt, 1), ("A", 0, 2): (dt ** 2 / 2, 2), ("A", 0, 3): (dt ** 3 / 6, 2),
                ("A", 1, 2): (dt, 1), ("A", 1, 3): (dt ** 2 / 2, 1), ("A", 2, 3): (dt, 0),
                ("B", 0, 0): (dt ** 4 / 24, 2), ("B", 1, 0): (dt ** 3 / 6, 1), ("B", 2, 0): (dt ** 2 / 2, 0),
                ("B", 3, 0): (dt, 0)}
        self._dyn_coef = np.array([coef[e[2]][0] for e in dyn_entries])
        self._dyn_pow = np.array([coef[e[2]][1] for e in dyn_entries])
        self._dyn_k = np.array([e[3] for e in dyn_entries])
        self._dyn_pos = csc_positions(A, np.array([e[0] for e in dyn_entries]),
                                      np.array([e[1] for e in dyn_entries]))

    def _cost_diagonal(self) -> np.ndarray:
        """P's diagonal: eq. 18's weights on d, theta, kappa, kappa_dot and the input kappa_ddot."""
        fp, N, ix = self.params.failsafe, self.N, self.ix
        pdiag = np.zeros(self.n)
        pdiag[self._ix_d] = 2 * fp.w_d
        pdiag[[ix(k, 1) for k in range(1, N + 1)]] = 2 * fp.w_theta
        pdiag[self._ix_kappa] = 2 * fp.w_kappa
        pdiag[[ix(k, 3) for k in range(1, N + 1)]] = 2 * fp.w_kappa_dot
        pdiag[4 * N:] = 2 * fp.w_kappa_ddot
        return pdiag

    def _row_tolerances(self) -> np.ndarray:
        """The accepted violation per row in its units: dynamics (d, psi, kappa, kappa_dot), circles (d),
        states (psi, kappa, kappa_dot), kappa_ddot."""
        fp, N = self.params.failsafe, self.N
        tm, th, tk = fp.residual_tolerance, fp.residual_tolerance_heading, fp.residual_tolerance_curvature
        return np.concatenate((np.tile([tm, th, tk, tk], N), np.full(3 * N, tm), np.tile([th, tk, tk], N),
                               np.full(N, tk)))

    def solve(self, x0: np.ndarray, v: np.ndarray, a: np.ndarray, kappa_ref: np.ndarray, d_target: float,
              d_min: np.ndarray, d_max: np.ndarray, terminal: tuple[float, float] | None = None,
              time_limit: float | None = None, max_iter: int | None = None, fallback_iter: int = 0,
              start_from: tuple[np.ndarray, np.ndarray, int] | None = None,
              psi_max: float | None = None) -> LatSolution:
        """x0 = (d, ψ, κ, κ̇); v, a, kappa_ref of steps 0..N (N+1 values); circle bounds (N, 3) for steps
        1..N; ``terminal`` = (lo, hi) for every circle at step N (inside the target lane); ``time_limit``
        [s] for OSQP (None: the configured one), ``max_iter`` its iterations, ``fallback_iter`` the interior-point
        fallback's (CheckedQP); ``start_from`` = (x, y, shift): the optimum of an earlier
        solve (LatSolution.optimum) whose start lies ``shift`` steps before this one, to start from;
        ``psi_max``: a tighter bound on |ψ| than PSI_MAX (the footprint's lateral reach depends on it)."""
        fp, vp, sv = self.params.failsafe, self.params.vehicle, self.params.solver
        N = self.N
        x0, v, kref, d_min, d_max = self._checked(x0, v, kappa_ref, d_min, d_max, terminal)
        Ax, rhs = self._dynamics(x0, v, kref)
        st_l, st_u = self._state_bounds(x0, v, np.asarray(a, dtype=float), kref, terminal, psi_max)
        l = np.empty(self.m)
        u = np.empty(self.m)
        l[:4 * N] = u[:4 * N] = rhs.ravel()
        l[self.r_circ:self.r_state] = d_min.ravel()
        u[self.r_circ:self.r_state] = d_max.ravel()
        l[self.r_state:self.r_u] = st_l.ravel()
        u[self.r_state:self.r_u] = st_u.ravel()
        l[self.r_u:] = -vp.kappa_ddot_max
        u[self.r_u:] = vp.kappa_ddot_max
        q = np.zeros(self.n)
        q[self._ix_d] = -2 * fp.w_d * d_target
        q[self._ix_kappa] = -2 * fp.w_kappa * kref[1:]
        self.qp.update(q=q, l=l, u=u, Ax=Ax)
        self.qp.set_limits(QPLimits(sv.osqp_time_limit if time_limit is None else time_limit, max_iter, fallback_iter))
        if start_from is not None and start_from[0].shape == (self.n,) and start_from[1].shape == (self.m,):
            self.qp.guess(*self.shifted(*start_from))
        res = self.qp.solve()
        X = res.x[:4 * N].reshape(N, 4)
        const = fp.w_d * d_target ** 2 * N + fp.w_kappa * float(np.sum(kref[1:] ** 2))
        Xf = np.concatenate((x0[None, :], X))
        return LatSolution(Xf[:, 0], Xf[:, 1], Xf[:, 2], Xf[:, 3], res.x[4 * N:], res.objective + const, res.solve_ms,
                           res.iterations, (res.x, res.y))

    def _checked(self, x0, v, kappa_ref, d_min, d_max, terminal):
        """The inputs as arrays of the right shapes, the terminal bounds applied to the last circles;
        SolverError if a shape is wrong or a step has no free corridor."""
        N = self.N
        x0 = np.asarray(x0, dtype=float)
        v = np.maximum(np.asarray(v, dtype=float), 0.0)
        kref = np.asarray(kappa_ref, dtype=float)
        if x0.shape != (4,) or v.shape != (N + 1,) or kref.shape != (N + 1,):
            raise SolverError("lateral: x0 must have 4 values, v and kappa_ref N+1")
        d_min = np.array(d_min, dtype=float)
        d_max = np.array(d_max, dtype=float)
        if d_min.shape != (N, 3) or d_max.shape != (N, 3):
            raise SolverError("lateral: circle bounds must be (N, 3)")
        if terminal is not None:
            d_min[-1] = np.maximum(d_min[-1], terminal[0])
            d_max[-1] = np.minimum(d_max[-1], terminal[1])
        if np.any(d_min > d_max):
            k = int(np.argwhere(np.any(d_min > d_max, axis=1))[0][0]) + 1
            raise SolverError(f"lateral motion infeasible: no free corridor at step {k} (eq. 16)")
        return x0, v, kref, d_min, d_max

    def _dynamics(self, x0: np.ndarray, v: np.ndarray, kref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A's values with the speed-dependent dynamics, and the dynamics rows' right-hand sides (N, 4)."""
        N, dt = self.N, self.dt
        Ax = self.A0.data.copy()
        Ax[self._dyn_pos] = -self._dyn_coef * v[self._dyn_k] ** self._dyn_pow
        A0, B0, e0 = discretisation(dt, v[0], kref[0])
        rhs = np.zeros((N, 4))
        rhs[:, 0] = -dt ** 2 * v[:N] ** 2 / 2 * kref[:N]
        rhs[:, 1] = -dt * v[:N] * kref[:N]
        rhs[0] = A0 @ x0 + e0
        return Ax, rhs

    def _state_bounds(self, x0: np.ndarray, v: np.ndarray, a: np.ndarray, kref: np.ndarray,
                      terminal: tuple[float, float] | None, psi_max: float | None) -> tuple[np.ndarray, np.ndarray]:
        """(psi, kappa, kappa_dot) bounds per step 1..N: the curvature limit at each speed, a tighter |psi|,
        the terminal state's, and the initial curvature relaxing at the kappa_dot rate."""
        vp, N, dt = self.params.vehicle, self.N, self.dt
        klim = curvature_limit(v[1:], a[1:], vp.a_max, vp.kappa_max)
        klim = np.maximum(klim, np.abs(kref[1:]) + 1e-3)   # the road itself must stay drivable
        st_l = self._st_l.copy()
        st_u = self._st_u.copy()
        st_l[:, 1] = -klim
        st_u[:, 1] = klim
        if psi_max is not None:
            st_l[:, 0] = -min(psi_max, PSI_MAX)
            st_u[:, 0] = min(psi_max, PSI_MAX)
        if terminal is not None:
            st_l[-1] = [-0.02, kref[-1] - 0.003, -0.01]
            st_u[-1] = [0.02, kref[-1] + 0.003, 0.01]
        # the initial curvature may exceed a limit that tightened: let it relax at the kappa_dot rate
        relax = np.abs(x0[2]) - vp.kappa_dot_max * dt * np.arange(1, N + 1)
        st_l[:, 1] = np.minimum(st_l[:, 1], -relax)
        st_u[:, 1] = np.maximum(st_u[:, 1], relax)
        return st_l, st_u

    def shifted(self, x: np.ndarray, y: np.ndarray, shift: int) -> tuple[np.ndarray, np.ndarray]:
        """A solution (x, y) of this QP moved ``shift`` steps earlier, its last step repeated: every block
        of variables (states, inputs) and of rows (dynamics, circles, states, inputs) is step-major."""
        N = self.N
        return shifted_steps(x, N, (4, 1), shift), shifted_steps(y, N, (4, 3, 3, 1), shift)
