"""The longitudinal QP's failure memory (solver.osqp_time_limit_after_fail, lon_fail_memory): after an
evasive manoeuvre's QP failed, its next solves get the short time limit, a success restores the full one,
and the verdicts stay safe (the closed-form profile is the fallback either way)."""

from __future__ import annotations

import dataclasses

import pytest

from verifier import Maneuver, Params, Verifier
from verifier.backoff import Backoff
from verifier.budget import UNLIMITED, qp_limits
from verifier.errors import SolverError
from tests.scenes import cut_in_scene

from .independent import violation


def evasive_limits(v: Verifier, fail: bool, lane: str = "shoulder") -> tuple[list[float], object]:
    """Verify once; the limits of the evasive longitudinal QPs (those with an evasive terminal rhs) towards
    ``lane`` as the ADMM iterations the work model gave them (no budget: modelled), every evasive one made
    to fail when ``fail``, else given all the iterations it needs."""
    lon, planner = v.planner.lon, v.planner
    real, warm = type(lon).solve, type(planner)._warm
    limits, current = [], [None]

    def noting(man, target, ctx, x0):
        current[0] = target.lane_id
        return warm(planner, man, target, ctx, x0)

    def solve(*a, **k):
        if "eva_rhs" in k:
            if current[0] == lane:
                limits.append(k["max_iter"])
            if fail:
                raise SolverError("longitudinal QP: made to fail (test)")
            k = dict(k, max_iter=None)
        return real(lon, *a, **k)

    lon.solve, planner._warm = solve, noting
    try:
        return limits, v.verify(cut_in_scene()[1])
    finally:
        del lon.solve, planner._warm


@pytest.mark.parametrize("short", [0.0, 0.001])
def test_a_failed_evasive_qp_gets_the_short_limit_until_memory_runs_out_or_it_succeeds(short):
    """short = 0 (the default): no QP at all while backing off; > 0: that time limit. Per solve of the
    evasive manoeuvre to the shoulder (the search may solve it at several starts in one verification)."""
    road, scene = cut_in_scene()
    base = Params()
    v = Verifier(road, dataclasses.replace(base, solver=dataclasses.replace(base.solver,
                                                                             osqp_time_limit_after_fail=short)))
    fp = v.params.solver
    full = qp_limits(UNLIMITED, fp.osqp_time_limit).max_iter
    short = qp_limits(UNLIMITED, short).max_iter if short > 0 else 0
    m = fp.lon_fail_memory
    limits, asks = [], []
    evasive_limits(v, fail=False)                         # the manoeuvre's memory exists from here on

    class Recording(Backoff):
        recording = True

        def ready(self) -> bool:
            out = super().ready()
            if self.recording:
                asks.append(out)
            return out

    memory = v.planner._lon_backoff[(Maneuver.EVADE_RIGHT, "shoulder")] = Recording(fp.lon_fail_memory, 3)
    while len(asks) < 3 * m + 3:
        got, verdict = evasive_limits(v, fail=True)
        limits += got
        if verdict.verified:                            # a closed-form profile saved it: still safe
            assert violation(v, verdict, scene) is None
    # a failure at the full limit buys m solves at the short one (or none), then the full limit is tried
    # again; each further failure there doubles the short stretch
    assert asks[:3 * m + 3] == [True] + [False] * m + [True] + [False] * (2 * m) + [True]
    expect = [full if a else short for a in asks if a or short]
    assert limits[:len(expect)] == expect
    # a success restores the full limit at once
    memory.recording = False
    while not memory.ready():                            # the pause (4 m after the third failure) runs out
        pass
    ok, verdict = evasive_limits(v, fail=False)
    assert ok and ok[0] == full and verdict.verified
    after, _ = evasive_limits(v, fail=False)
    assert after and all(x == full for x in after)


def test_evasive_qp_skipped_on_a_sliver_and_the_closed_form_profile_used():
    """Below solver.evasive_qp_min_clearance (the full-braking profile's room to its bounds) the evasive
    longitudinal QP is not run; a closed-form profile is the fail-safe's, and it is still safe."""
    import dataclasses

    from verifier import Params

    road, scene = cut_in_scene()
    base = Params()
    for clearance, expect_qp in ((0.0, True), (1e9, False)):
        p = dataclasses.replace(base, solver=dataclasses.replace(base.solver, evasive_qp_min_clearance=clearance))
        v = Verifier(road, p)
        limits, verdict = evasive_limits(v, fail=False)
        assert bool(limits) == expect_qp
        if not expect_qp:
            assert verdict.verified, verdict.reason           # coasting / braking profile, checked
            assert not verdict.failsafe.qp_optimal
            assert violation(v, verdict, cut_in_scene()[1]) is None



def test_terminal_evasive_row_gets_the_evasive_time_of_its_rhs():
    """With failsafe.terminal_evasive, the evasive QP's terminal row s_N + t_eva v_N <= rhs (eq. 24) gets the
    t_eva (eq. 5) of the swerve, the one its rhs is computed with: it once got the default 1 s while the rhs
    used the real t_eva, a weaker row for t_eva > 1 s (here the 3.5 m swerve to the shoulder: 1.38 s)."""
    from verifier.safe_distance import evasive_time

    from ..timing import unhurried

    p = unhurried()
    p = dataclasses.replace(p, failsafe=dataclasses.replace(p.failsafe, terminal_evasive=True))
    road, scene = cut_in_scene()
    v = Verifier(road, p)
    lon = v.planner.lon
    real = type(lon).solve
    got = []

    def solve(*a, **k):
        if "eva_rhs" in k:
            got.append(k.get("t_eva"))
        return real(lon, *a, **k)

    lon.solve = solve
    verdict = v.verify(scene)
    assert verdict.verified and verdict.failsafe.target_lane == "shoulder", verdict.reason
    want = evasive_time(3.5, p.failsafe.a_lat_evasive, p.failsafe.delta_steer)
    assert want > 1.0
    assert got and all(t == pytest.approx(want) for t in got)
    assert violation(v, verdict, scene) is None
