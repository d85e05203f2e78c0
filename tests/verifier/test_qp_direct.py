"""CheckedQP's direct polish (verifier/qp/checked.py): a solve that starts from the last certified optimum and
skips OSQP must give the same optimum as a fresh solve, and the data it held back must reach OSQP when a
later solve needs it."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verifier.test_polish import N, mpc
from verifier.qp import ReducedPolisher
from verifier.errors import SolverError
from verifier.qp import CheckedQP


def checked(P, q, A, l, u, polish_after: int = 20) -> CheckedQP:
    return CheckedQP(P, q, A, l, u, name="test QP", polisher=ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N)),
                     polish_after=polish_after, eps_abs=1e-5, eps_rel=1e-5, max_iter=20000, polishing=False)


def fresh(P, q, A, l, u):
    return checked(P, q, A, l, u).solve()


def test_direct_solve_skips_osqp_and_equals_a_fresh_solve():
    P, q, A, l, u = mpc(np.random.default_rng(11))
    qp = checked(P, q, A, l, u)
    first = qp.solve()
    assert first.polished == "active-set" and first.iterations > 0
    q2 = q * 1.01                                         # a nearby problem: the same active set
    qp.update(q=q2)
    second = qp.solve()
    assert second.polished == "active-set" and second.iterations == 0     # no ADMM iteration ran
    ref = fresh(P, q2, A, l, u)
    assert np.max(np.abs(second.x - ref.x)) < 1e-6
    assert second.objective == pytest.approx(ref.objective, rel=1e-9, abs=1e-9)


def test_held_back_updates_reach_osqp_when_the_direct_try_fails(monkeypatch):
    P, q, A, l, u = mpc(np.random.default_rng(12))
    qp = checked(P, q, A, l, u, polish_after=0)          # OSQP runs to convergence when the polish fails
    qp.solve()
    q2 = q * 1.2
    qp.update(q=q2)
    assert qp.solve().iterations == 0                    # direct: q2 not yet given to OSQP
    l3, u3 = l.copy(), u.copy()
    u3[2 * N: 4 * N: 2] = np.minimum(u[2 * N: 4 * N: 2], 0.5 * u[2 * N])   # a nearer wall: other active rows
    qp.update(l=l3, u=u3)
    tries = []

    def polish(self, *a, max_iter=None, **kw):
        # every polish fails (the direct try and the one after ADMM): the answer is OSQP's alone, so it
        # shows which data OSQP had
        tries.append(max_iter)
        return None

    ref = fresh(P, q2, A, l3, u3)
    stale = fresh(P, q, A, l3, u3)
    monkeypatch.setattr(ReducedPolisher, "polish", polish)
    third = qp.solve()
    assert tries[0] is not None and third.polished != "active-set" and third.iterations > 0
    err = np.max(np.abs(third.x - ref.x))
    assert err < 1e-2 and np.max(np.abs(stale.x - ref.x)) > 10 * err     # OSQP solved q2 and the new bounds
    # after a failed try the next solve goes to OSQP first (no direct try)
    n = len(tries)
    qp.update(q=q2 * 1.001)
    qp.solve()
    assert tries[n:] and all(t is None for t in tries[n:])   # only the polish after ADMM


def test_failed_direct_tries_back_off(monkeypatch):
    """Where the active set keeps changing, direct tries become rarer (2, 4, ... solves apart)."""
    P, q, A, l, u = mpc(np.random.default_rng(13))
    qp = checked(P, q, A, l, u)
    qp.solve()
    real = ReducedPolisher.polish
    direct = []

    def polish(self, *a, max_iter=None, **kw):
        if max_iter is not None:                          # every direct try fails; the usual polish works
            direct.append(max_iter)
            return None
        return real(self, *a, **kw)

    monkeypatch.setattr(ReducedPolisher, "polish", polish)
    for k in range(10):
        qp.update(q=q * (1.0 + 0.01 * (k + 1)))
        assert qp.solve().polished == "active-set"
    assert direct.count(qp.direct_iter) == 3             # solves 1, 4 and 9 of the 10 try


def test_guess_from_a_neighbouring_problem_skips_osqp():
    """A guess (the optimum of the same QP from another initial state, as one cycle earlier) certifies
    this problem's optimum from its multipliers' pattern alone, with no ADMM iteration."""
    P, q, A, l, u = mpc(np.random.default_rng(25))
    qp = checked(P, q, A, l, u)
    first = qp.solve()
    assert np.count_nonzero(np.abs(first.y[2 * N:]) > 1e-9) >= 4     # several bounds are active
    l2, u2 = l.copy(), u.copy()
    l2[:2] *= 1.02                                                   # another initial speed
    u2[:2] = l2[:2]
    far = u2.copy()
    far[2 * N:4 * N] = 1e3                                           # the last problem solved: no wall,
    other = checked(P, q, A, l2, far)                                # no active bound (another start's)
    other.solve()
    other.update(l=l2, u=u2)
    other.guess(first.x, first.y)
    second = other.solve()
    assert second.polished == "active-set" and second.iterations == 0
    ref = fresh(P, q, A, l2, u2)
    assert np.max(np.abs(second.x - ref.x)) < 1e-6
    assert second.objective == pytest.approx(ref.objective, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("bad", ["signs", "shape", "nan"])
def test_a_wrong_guess_still_gives_the_optimum(bad):
    """The guess only picks a starting active set: a wrong one costs a polish, never a wrong answer."""
    P, q, A, l, u = mpc(np.random.default_rng(22))
    qp = checked(P, q, A, l, u)
    qp.update(q=q * 1.5)
    qp.solve()
    qp.update(q=q)
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=qp.n), rng.normal(size=qp.m) * 10.0
    if bad == "shape":
        y = y[:-1]
    elif bad == "nan":
        x[3] = np.nan
    qp.guess(x, y)
    got = qp.solve()
    ref = fresh(P, q, A, l, u)
    assert np.max(np.abs(got.x - ref.x)) < 1e-4


def test_residual_tolerance_per_row():
    """A solution is accepted only when every row's violation is within that row's tolerance (rows have
    their own units: a curvature row must not get the metres' tolerance)."""
    P, q, A, l, u = mpc(np.random.default_rng(25))
    kw = dict(name="loose QP", eps_abs=1e-2, eps_rel=1e-2, max_iter=20000, polishing=False)
    loose = CheckedQP(P, q, A, l, u, residual_tolerance=0.05, **kw).solve()   # ADMM's answer, no polish
    Ax = A @ loose.x
    viol = np.maximum(0.0, np.maximum(l - Ax, Ax - u))
    worst = int(np.argmax(viol))
    assert 1e-6 < viol[worst] < 0.05 and loose.polished != "active-set"
    tol = np.full(A.shape[0], 0.05)
    tol[worst] = 0.5 * viol[worst]                   # that row's unit is finer
    with pytest.raises(SolverError, match="residual"):
        CheckedQP(P, q, A, l, u, residual_tolerance=tol, **kw).solve()
    tol[worst] = 2 * viol[worst]
    assert CheckedQP(P, q, A, l, u, residual_tolerance=tol, **kw).solve().polished != "active-set"
    with pytest.raises(SolverError):
        CheckedQP(P, q, A, l, u, residual_tolerance=tol[:-1], **kw)
    with pytest.raises(SolverError):
        CheckedQP(P, q, A, l, u, residual_tolerance=0.0, **kw)


def test_lateral_rows_get_their_units_tolerance():
    from verifier import Params
    from verifier.lateral import LateralQP

    p = Params()
    fp = p.failsafe
    lat = LateralQP(p)
    tol = lat.qp._row_tol
    state = tol[lat.r_state:lat.r_u].reshape(lat.N, 3)          # ψ, κ, κ̇ bounds
    assert np.all(state[:, 0] == fp.residual_tolerance_heading)
    assert np.all(state[:, 1:] == fp.residual_tolerance_curvature)
    assert np.all(tol[lat.r_circ:lat.r_state] == fp.residual_tolerance)        # circles: metres
    assert np.all(tol[lat.r_u:] == fp.residual_tolerance_curvature)             # κ̈


def test_admm_goes_on_in_doubling_steps_with_a_polish_after_each(monkeypatch):
    """polish_after = k: without a certificate after k ADMM iterations, ADMM goes on for 2k, then 4k more,
    with a polish after each; the answer is the first certified polish (here the third), and the next
    solve starts with k iterations again."""
    P, q, A, l, u = mpc(np.random.default_rng(13))
    qp = CheckedQP(P, q, A, l, u, name="test QP", polisher=ReducedPolisher(A, np.arange(2 * N), np.arange(2 * N)),
                   polish_after=10, max_iter=20000, polishing=False, eps_abs=1e-14, eps_rel=1e-14)
    real = ReducedPolisher.polish
    calls = []

    def polish(self, *a, **kw):
        calls.append(kw.get("max_iter"))
        return None if len(calls) < 3 else real(self, *a, **kw)

    monkeypatch.setattr(ReducedPolisher, "polish", polish)
    steps = []
    update = qp.solver.update_settings

    def record(**kw):
        steps.append(kw.get("max_iter"))
        return update(**kw)

    qp.solver.update_settings = record
    res = qp.solve()
    assert len(calls) == 3 and res.polished == "active-set"
    assert steps == [20, 40, 10]                          # 10 (set up), then 20 and 40 more, then back to 10
    assert 30 < res.iterations <= 10 + 20 + 40
    ref = fresh(P, q, A, l, u)
    assert res.objective == pytest.approx(ref.objective, rel=1e-9, abs=1e-9)
