"""RowBuilder (verifier/qp/builder.py): the dynamics chain both QPs share, row by row."""

from __future__ import annotations

import numpy as np

from verifier.longitudinal import discretisation
from verifier.qp.builder import RowBuilder


def test_the_dynamics_rows_are_x_next_minus_a_x_minus_b_u_with_x0_left_to_the_bounds():
    N, dt = 3, 0.1
    Ad, Bd = discretisation(dt)
    ix = lambda k, c: 4 * (k - 1) + c           # noqa: E731
    iu = lambda k: 4 * N + k                    # noqa: E731
    b = RowBuilder(5 * N)
    b.dynamics(N, Ad, Bd, ix, iu, tag=True)
    A = b.matrix().toarray()
    assert A.shape == (4 * N, 5 * N) and b.m == 4 * N
    # a state sequence with its inputs satisfies every row but the first step's (x0 sits in the bounds)
    rng = np.random.default_rng(3)
    x = [rng.normal(size=4)]
    u = rng.normal(size=N)
    for k in range(N):
        x.append(Ad @ x[-1] + Bd * u[k])
    z = np.r_[np.concatenate(x[1:]), u]
    r = A @ z
    assert np.allclose(r[:4], Ad @ x[0]) and np.allclose(r[4:], 0.0)
    # tags: every B entry and the off-diagonal A entries from step 1 on, with their positions
    tags = {(t, k) for _, _, t, k in b.tagged}
    assert (("B", 0, 0), 0) in tags and (("A", 0, 1), 1) in tags
    assert not any(t[0] == "A" and t[1] == t[2] for t, _ in tags)
    assert all(A[r_, c] == (-Bd[t[1]] if t[0] == "B" else -Ad[t[1], t[2]]) for r_, c, t, _ in b.tagged)


def test_rows_are_numbered_in_order():
    b = RowBuilder(3)
    assert b.row([(0, 1.0)]) == 0 and b.row([(1, 2.0), (2, 3.0)]) == 1
    assert b.matrix().toarray().tolist() == [[1.0, 0.0, 0.0], [0.0, 2.0, 3.0]]
