"""The active-set polish (verifier/qp/polish.py): certified answers only, equal to a high-accuracy solve."""

from __future__ import annotations

import dataclasses

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from verifier import Params
from verifier.errors import SolverError
from verifier.lateral import LateralQP
from verifier.longitudinal import LongitudinalQP
from verifier.qp import ReducedPolisher

N = 12


def mpc(rng: np.random.Generator, infeasible: bool = False):
    """A double-integrator MPC in the fail-safe QPs' layout: states x_1..x_N (2 each), then inputs."""
    dt = 0.2
    Ad = np.array([[1.0, dt], [0.0, 1.0]])
    Bd = np.array([dt * dt / 2, dt])
    nx, n = 2 * N, 3 * N
    rows, cols, vals = [], [], []
    for k in range(N):
        for i in range(2):
            rows.append(2 * k + i), cols.append(2 * k + i), vals.append(1.0)
            if k > 0:
                for c in range(2):
                    if Ad[i, c] != 0:
                        rows.append(2 * k + i), cols.append(2 * (k - 1) + c), vals.append(-Ad[i, c])
            rows.append(2 * k + i), cols.append(nx + k), vals.append(-Bd[i])
    r = nx
    for j in range(n):                                   # box on every variable
        rows.append(r), cols.append(j), vals.append(1.0)
        r += 1
    A = sp.csc_matrix((vals, (rows, cols)), shape=(r, n))
    A.sort_indices()
    x0 = np.array([0.0, rng.uniform(5, 15)])
    rhs = np.zeros(nx)
    rhs[:2] = Ad @ x0
    pos_max = x0[1] ** 2 / 16 + rng.uniform(1, 20) if not infeasible else 0.5    # a wall ahead (8 m/s^2 stop)
    lo = np.r_[np.tile([-1e3, 0.0], N), np.full(N, -8.0)]
    hi = np.r_[np.tile([pos_max, 30.0], N), np.full(N, 3.0)]
    if infeasible:
        lo[nx:] = -1.0                                   # cannot brake in time
    l = np.r_[rhs, lo]
    u = np.r_[rhs, hi]
    pdiag = np.r_[np.tile([1e-3, rng.uniform(0.1, 2.0)], N), np.full(N, rng.uniform(0.5, 2.0))]
    P = sp.diags(pdiag, format="csc")
    q = np.r_[np.tile([0.0, -2 * rng.uniform(0.1, 2.0) * 10.0], N), np.zeros(N)]
    return P, q, A, l, u


def osqp_solve(P, q, A, l, u, **settings):
    s = osqp.OSQP()
    s.setup(sp.triu(P, format="csc"), q, A, l, u, verbose=False, **settings)
    return s.solve(raise_error=False)


def kkt_violation(P, q, A, l, u, x, y) -> float:
    """Independent check of the optimality conditions (OSQP's sign convention)."""
    z = A @ x
    stat = np.max(np.abs(P @ x + q + A.T @ y))
    prim = np.max(np.maximum(0, np.maximum(l - z, z - u)))
    # complementarity: a negative multiplier only at the lower bound, a positive one only at the upper
    gap = np.where(y < 0, z - l, np.where(y > 0, u - z, 0.0))       # inf: a multiplier on an absent bound
    comp = np.max(np.abs(np.where(y != 0, y * gap, 0.0)))
    return float(max(stat, prim, comp))


def test_polish_of_rough_iterates_is_the_optimum():
    rng = np.random.default_rng(3)
    done = 0
    for _ in range(40):
        P, q, A, l, u = mpc(rng)
        rough = osqp_solve(P, q, A, l, u, eps_abs=1e-2, eps_rel=1e-2, max_iter=25, polishing=False)
        exact = osqp_solve(P, q, A, l, u, eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
        assert exact.info.status_val == 1
        pol = ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N)).polish(P, q, A, l, u, rough.x, rough.y)
        if pol is None:
            continue
        done += 1
        assert kkt_violation(P, q, A, l, u, pol.x, pol.y) < 1e-6
        obj = 0.5 * pol.x @ (P @ pol.x) + q @ pol.x
        assert obj == pytest.approx(exact.info.obj_val, rel=1e-7, abs=1e-7)
    assert done >= 30                                    # it does its job from 25 ADMM iterations


def test_no_certificate_for_an_infeasible_problem():
    rng = np.random.default_rng(4)
    for _ in range(10):
        P, q, A, l, u = mpc(rng, infeasible=True)
        it = osqp_solve(P, q, A, l, u, max_iter=50, polishing=False)
        assert ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N)).polish(P, q, A, l, u, it.x, it.y) is None


def test_needs_states_determined_by_the_dynamics():
    P, q, A, l, u = mpc(np.random.default_rng(5))
    with pytest.raises(ValueError):
        ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N) + 1)      # not a triangular block


def lateral_problem(p: Params):
    """A lane change to the left at 18 m/s while braking (the kind of QP whose ADMM tail is long)."""
    N = p.failsafe.steps
    v = np.maximum(18.0 - 4.0 * p.failsafe.dt * np.arange(N + 1), 0.0)
    a = np.full(N + 1, -4.0)
    kref = np.full(N + 1, 0.005)
    return (np.zeros(4), v, a, kref, 3.5, np.full((N, 3), -1.75 + 1.0), np.full((N, 3), 5.25 - 1.0)), dict(
        terminal=(3.5 - 0.75, 3.5 + 0.75), time_limit=1.0)


def test_lateral_qp_polished_equals_a_tight_admm_solve():
    base = Params()
    fast = dataclasses.replace(base, solver=dataclasses.replace(base.solver, polish_after=20))
    tight = dataclasses.replace(base, solver=dataclasses.replace(
        base.solver, polish_after=0, osqp_eps_abs=1e-8, osqp_eps_rel=1e-8, osqp_max_iter=200000))
    args, kw = lateral_problem(base)
    qp = LateralQP(fast)
    sol = qp.solve(*args, **kw)
    assert qp.qp.last.polished == "active-set"
    try:
        ref = LateralQP(tight).solve(*args, **kw)
    except SolverError:                                   # OSQP cannot get there at all
        pytest.fail("the tight reference solve failed")
    assert sol.objective == pytest.approx(ref.objective, rel=1e-5)
    assert np.max(np.abs(sol.d - ref.d)) < 1e-3
    assert sol.d[-1] == pytest.approx(3.5, abs=0.75)


def test_no_polish_from_a_guess_with_more_active_rows_than_inputs(monkeypatch):
    """A garbage iterate (every bound marked active) is not refined: such a working set is degenerate, and
    its KKT systems would be large (the polish must stay a small, bounded step: the soak once met 120 ms
    polishes from such guesses)."""
    P, q, A, l, u = mpc(np.random.default_rng(6))
    y = np.where(np.arange(A.shape[0]) % 2 == 0, 1e6, -1e6)
    x = np.zeros(A.shape[1])
    sizes = []
    solve = np.linalg.solve

    def counting_solve(K, b):
        sizes.append(K.shape[0])
        return solve(K, b)

    monkeypatch.setattr(np.linalg, "solve", counting_solve)
    assert ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N)).polish(P, q, A, l, u, x, y) is None
    assert all(s <= 2 * N for s in sizes)              # N inputs: no system beyond 2N unknowns


def test_lateral_solve_from_a_shifted_optimum_of_another_start():
    """start_from: the optimum of the same manoeuvre planned one step earlier, shifted (LateralQP.shifted),
    certifies the optimum from a start that left that plan (the intended trajectory's κ̇, not the
    fail-safe's: replaying the old inputs from there misses the corridor by metres), with no ADMM
    iteration, and equals a cold solve."""
    base = Params()
    args, kw = lateral_problem(base)
    qp = LateralQP(base)
    first = qp.solve(*args, **kw)
    x0, v, a, kref, target, dmin, dmax = args
    x1 = np.array([first.d[1], first.psi[1], first.kappa[1], first.kappa_dot[1] - 0.2])
    args1 = (x1, np.r_[v[1:], v[-1]], np.r_[a[1:], a[-1]], kref, target, dmin, dmax)
    qp.solve(*args, **{**kw, "terminal": None})                  # the QP's last answer: another problem
    got = qp.solve(*args1, **kw, start_from=(*first.optimum, 1))
    assert qp.qp.last.polished == "active-set" and got.iterations == 0
    ref = LateralQP(base).solve(*args1, **kw)
    assert got.objective == pytest.approx(ref.objective, rel=1e-6)
    assert np.max(np.abs(got.d - ref.d)) < 1e-4
    xs, ys = qp.shifted(*first.optimum, 0)
    assert np.array_equal(xs, first.optimum[0]) and np.array_equal(ys, first.optimum[1])
    xs, ys = qp.shifted(*first.optimum, 1)
    assert np.array_equal(xs[:4 * (qp.N - 1)], first.optimum[0][4:4 * qp.N])      # states one step on
    assert np.array_equal(ys[qp.r_u:qp.r_u + qp.N - 1], first.optimum[1][qp.r_u + 1:])


def braking_problems(p: Params):
    """Braking to a stop before a wall at 14-26 m/s, from comfortable to beyond the comfort limits (eq. 11):
    the comfort slacks are 0 on some steps, positive on others, and at the kink a_k = a_lim1 on some."""
    N = p.failsafe.steps
    for v0 in (14.0, 20.0, 26.0):
        for share in np.linspace(0.7, 1.6, 13):
            wall = v0 ** 2 / 10.0 * share + 2.0
            yield (np.array([0.0, v0, 0.0, 0.0]), np.full(N, -1e3), np.full(N, wall), p.vehicle.a_lon_min)


def test_longitudinal_polish_eliminates_the_comfort_slacks_exactly():
    """The hinge elimination (ReducedPolisher hinges): a certified longitudinal answer is the optimum of a
    tight ADMM solve, its slacks are exactly max(0, a_lim - a) (eq. 11), and it satisfies the QP's KKT
    conditions as checked here from the QP's own matrices, including answers where a_k sits at the kink
    a_lim1 (both hinge rows active: the case a plain switch between the two rows cycles on)."""
    base = Params()
    fp = base.failsafe
    tight = dataclasses.replace(base, solver=dataclasses.replace(
        base.solver, polish_after=0, osqp_eps_abs=1e-9, osqp_eps_rel=1e-9, osqp_max_iter=400000))
    certified = kinks = 0
    for args in braking_problems(base):
        qp = LongitudinalQP(base)
        try:
            sol = qp.solve(*args, time_limit=1.0)
        except SolverError:
            continue
        if qp.qp.last.polished != "active-set":
            continue
        certified += 1
        ref = LongitudinalQP(tight).solve(*args, time_limit=10.0)
        assert sol.objective == pytest.approx(ref.objective, rel=1e-6)
        assert np.max(np.abs(sol.s - ref.s)) < 1e-3
        x, y = qp.qp.last.x, qp.qp.last.y
        N = qp.N
        a = x[2:4 * N:4]
        assert np.allclose(x[5 * N:6 * N], np.maximum(0.0, fp.a_lim1 - a), atol=1e-7)
        assert np.allclose(x[6 * N:7 * N], np.maximum(0.0, fp.a_lim2 - a), atol=1e-7)
        c = qp.qp
        assert kkt_violation(sp.csc_matrix(c._P_full), c.q, c.A, c.l, c.u, x, y) < 1e-6
        kinks += int(np.any(np.abs(a - fp.a_lim1) < 1e-7))
    # 21 of 39 certified from the first 100 ADMM iterations, 6 at the kink (deterministic: no time limit
    # is reached); switching a slack between its rows instead of keeping both active certifies 17 and 2
    assert certified >= 19
    assert kinks >= 4


def test_hinges_must_be_two_rows_of_one_slack():
    P, q, A, l, u = mpc(np.random.default_rng(7))
    n_state = 2 * N
    with pytest.raises(ValueError):        # an input is no slack: it has entries in the dynamics rows too
        ReducedPolisher(A, np.arange(n_state), np.arange(n_state), hinges=np.array([[n_state, n_state, n_state + 1]]))
    with pytest.raises(ValueError):
        ReducedPolisher(A, np.arange(n_state), np.arange(n_state), hinges=np.array([[0, 1]]))


def test_longitudinal_solve_from_a_shifted_optimum_of_the_step_before():
    """warm_start from a solution with an optimum: the polish from its multipliers' pattern, shifted one step
    (LongitudinalQP.shifted), certifies the optimum of the problem one step on without ADMM, and equals a
    cold solve; a solution without one (a closed-form profile) only warm-starts OSQP."""
    base = Params()
    args = list(braking_problems(base))[10]
    x0, s_min, s_max, a_min = args
    qp = LongitudinalQP(base)
    first = qp.solve(*args, time_limit=1.0)
    assert first.optimum is not None
    x1 = np.array([first.s[1], first.v[1], first.a[1], first.j[1]])
    args1 = (x1, np.r_[s_min[1:], s_min[-1]], np.r_[s_max[1:], s_max[-1]], a_min)
    qp.solve(*list(braking_problems(base))[-1], time_limit=1.0)      # the QP's last answer: another problem
    qp.warm_start(first, 1)
    got = qp.solve(*args1, time_limit=1.0)
    assert qp.qp.last.polished == "active-set" and got.iterations == 0
    ref = LongitudinalQP(base).solve(*args1, time_limit=1.0)
    assert got.objective == pytest.approx(ref.objective, rel=1e-6)
    assert np.max(np.abs(got.s - ref.s)) < 1e-4
    xs, ys = qp.shifted(*first.optimum, 1)
    N = qp.N
    assert np.allclose(xs[4:4 * (N - 1)], first.optimum[0][8:4 * N] - np.tile([first.optimum[0][0], 0, 0, 0], N - 2))
    assert np.array_equal(ys[qp.r_term:], first.optimum[1][qp.r_term:])
