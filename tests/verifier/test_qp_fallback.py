"""CheckedQP's interior-point fallback (verifier/qp/interior.py): a problem ADMM leaves unanswered within its
iterations is answered by PIQP within the limits' fallback iterations, with the optimum of a fresh exact
solve, and charged to the work model; a certificate of infeasibility is final."""

from __future__ import annotations

import numpy as np
import pytest

from tests.verifier.test_polish import mpc
from verifier.budget import COST_IPM_ITERATION, COST_IPM_SETUP, QPLimits, qp_cost
from verifier.errors import SolverError
from verifier.qp import CheckedQP, InteriorPoint

SETTINGS = dict(name="test QP", eps_abs=1e-9, eps_rel=1e-9, polishing=False)


def starved(P, q, A, l, u, interior: bool = True) -> CheckedQP:
    """ADMM with 5 iterations and no polish: it cannot answer these problems itself."""
    return CheckedQP(P, q, A, l, u, max_iter=5, interior=InteriorPoint() if interior else None, **SETTINGS)


@pytest.mark.parametrize("seed", [31, 32, 33])
def test_the_fallback_answers_what_admm_leaves(seed):
    P, q, A, l, u = mpc(np.random.default_rng(seed))
    ref = CheckedQP(P, q, A, l, u, max_iter=200000, **SETTINGS).solve()
    qp = starved(P, q, A, l, u)
    qp.set_limits(QPLimits(0.0, None, 0))
    with pytest.raises(SolverError, match="maximum iterations"):
        qp.solve()                                        # no fallback iterations: OSQP's failure stands
    qp.set_limits(QPLimits(0.0, None, 60))
    got = qp.solve()
    assert got.polished == "piqp"
    assert np.max(np.abs(got.x - ref.x)) < 1e-4
    assert got.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-8)
    admm, polishes, interior = qp.work
    assert admm == 5 and 0 < interior <= 60
    assert qp_cost(*qp.work) == pytest.approx(qp_cost(admm, polishes) + COST_IPM_SETUP + COST_IPM_ITERATION * interior)


def test_too_few_fallback_iterations_fail_like_admm():
    P, q, A, l, u = mpc(np.random.default_rng(34))
    qp = starved(P, q, A, l, u)
    qp.set_limits(QPLimits(0.0, None, 1))
    with pytest.raises(SolverError):
        qp.solve()
    assert qp.work[2] == 1


def test_a_certificate_of_infeasibility_is_final(monkeypatch):
    P, q, A, l, u = mpc(np.random.default_rng(35), infeasible=True)     # a wall closer than braking can stop
    qp = CheckedQP(P, q, A, l, u, max_iter=20000, interior=InteriorPoint(), **SETTINGS)
    qp.set_limits(QPLimits(0.0, None, 60))
    calls = []
    real = InteriorPoint.solve
    monkeypatch.setattr(InteriorPoint, "solve", lambda self, *a: calls.append(1) or real(self, *a))
    with pytest.raises(SolverError, match="'primal infeasible' after"):
        qp.solve()
    assert not calls and qp.work[2] == 0                   # OSQP's certificate: PIQP is not asked


def test_one_fallback_solves_each_problem_as_a_fresh_one():
    """The row split and PIQP's set-up carry from one problem to the next (an update); the answers do not."""
    problems = [mpc(np.random.default_rng(seed)) for seed in (41, 42, 43)]
    shared = InteriorPoint()
    for P, q, A, l, u in problems:
        A = A.tocsc()
        A.sort_indices()
        got, n = shared.solve(P, q, A, l, u, 60)
        ref, n_ref = InteriorPoint().solve(P, q, A, l, u, 60)
        assert got is not None and ref is not None and n == n_ref
        assert np.max(np.abs(got.x - ref.x)) < 1e-9 and np.max(np.abs(got.y - ref.y)) < 1e-7
