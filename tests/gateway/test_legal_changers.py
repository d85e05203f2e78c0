"""The independent check's rule-2 table: its interpolated bound lies below the least position a legal
changer can have (computed here from the definition over its speeds), and mostly close to it."""

from __future__ import annotations

import numpy as np

from gateway.legal_changers import ChangerBound

REACTION, A_EGO, A_OTHER = 0.3, 8.0, 8.0


def least_by_definition(v_e: float, tau: float, top: float) -> float:
    """min over changer speeds v_c <= top of max(D(v_e, v_c), 0) + its distance braking fully for tau: a
    fine grid of speeds and the one that enters with no gap left (where D = 0)."""
    stop = v_e * v_e / (2 * A_EGO) + v_e * REACTION
    vc = np.append(np.linspace(0.0, top, 4001), min(top, np.sqrt(2 * A_OTHER * stop)))
    gap = np.maximum(stop - vc * vc / (2 * A_OTHER), 0.0)
    t = np.minimum(tau, vc / A_OTHER)
    return float(np.min(gap + vc * t - 0.5 * A_OTHER * t * t))


def test_the_bound_is_below_the_least_legal_position_and_close_to_it():
    bound = ChangerBound(REACTION, A_EGO, A_OTHER)
    rng = np.random.default_rng(7)
    v_e, tau, top = rng.uniform(0, 45, 400), rng.uniform(0, 8, 400), rng.uniform(0, 45, 400)
    got = bound.least_gain(v_e, tau, top)
    want = np.array([least_by_definition(*x) for x in zip(v_e, tau, top)])
    assert np.all(got <= want + 1e-6)                         # never ahead of where a legal changer can be
    assert np.percentile(want - got, 90) < 0.1                 # mostly close (the top speed is rounded up)


def test_rows_broadcast_as_elements():
    bound = ChangerBound(REACTION, A_EGO, A_OTHER)
    v_e, top = np.array([[3.0], [20.0]]), np.array([[25.0], [10.0]])
    tau = np.array([[0.0, 0.7, 2.5], [0.1, 1.3, 6.0]])
    full = bound.least_gain(np.broadcast_to(v_e, tau.shape), tau, np.broadcast_to(top, tau.shape))
    assert np.array_equal(bound.least_gain(v_e, tau, top), full)
