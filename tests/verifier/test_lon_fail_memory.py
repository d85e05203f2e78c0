"""The longitudinal QP's failure memory (failsafe.osqp_time_limit_after_fail, lon_fail_memory): after an
evasive manoeuvre's QP failed, its next solves get the short time limit, a success restores the full one,
and the verdicts stay safe (the closed-form profile is the fallback either way)."""

from __future__ import annotations

import dataclasses

import pytest

from verifier import Params, Verifier
from verifier.budget import UNLIMITED, qp_limits
from verifier.errors import SolverError
from verifier.examples import cut_in_scene

from .independent import collisions


def evasive_limits(v: Verifier, fail: bool) -> tuple[list[float], object]:
    """Verify once; the limits of the evasive longitudinal QPs (those with an evasive terminal rhs) as the
    ADMM iterations the work model gave them (no budget: modelled), every one of them made to fail when
    ``fail``, else given all the iterations it needs."""
    lon = v.planner.lon
    real = type(lon).solve
    limits = []

    def solve(*a, **k):
        if "eva_rhs" in k:
            limits.append(k["max_iter"])
            if fail:
                raise SolverError("longitudinal QP: made to fail (test)")
            k = dict(k, max_iter=None)
        return real(lon, *a, **k)

    lon.solve = solve
    try:
        return limits, v.verify(cut_in_scene()[1])
    finally:
        del lon.solve


@pytest.mark.parametrize("short", [0.0, 0.001])
def test_a_failed_evasive_qp_gets_the_short_limit_until_memory_runs_out_or_it_succeeds(short):
    """short = 0 (the default): no QP at all while backing off; > 0: that time limit."""
    road, scene = cut_in_scene()
    base = Params()
    v = Verifier(road, dataclasses.replace(base, failsafe=dataclasses.replace(base.failsafe,
                                                                               osqp_time_limit_after_fail=short)))
    fp = v.params.failsafe
    full = qp_limits(UNLIMITED, fp.osqp_time_limit).max_iter
    short = qp_limits(UNLIMITED, short).max_iter if short > 0 else 0
    seen = []
    for _ in range(3 * fp.lon_fail_memory + 3):
        limits, verdict = evasive_limits(v, fail=True)
        seen.append(limits)
        if verdict.verified:                            # a closed-form profile saved it: still safe
            occ = v.full_occupancy()
            assert collisions(verdict.trajectory, occ, v.last_route.frame, v.params.vehicle, occ.t0, occ.dt) == []
    # the scene has one evasive manoeuvre (to the shoulder): a failure at the full limit buys
    # lon_fail_memory solves at the short one (or none), then the full limit is tried again; each further
    # failure there doubles the short stretch
    m = fp.lon_fail_memory
    paused = [[short]] if short > 0 else [[]]
    assert seen == [[full]] + paused * m + [[full]] + paused * (2 * m) + [[full]]
    if short == 0:      # no QP, no success to learn from: the pause (4 m after the third failure) runs out
        for _ in range(4 * m):
            limits, verdict = evasive_limits(v, fail=False)
            assert limits == [] and verdict.verified and not verdict.failsafe.qp_optimal
    # a success restores the full limit at once
    ok, verdict = evasive_limits(v, fail=False)
    assert ok == [short if short > 0 else full] and verdict.verified     # in the pause, or after it
    after, _ = evasive_limits(v, fail=False)
    assert after == [full]


def test_evasive_qp_skipped_on_a_sliver_and_the_closed_form_profile_used():
    """Below failsafe.evasive_qp_min_clearance (the full-braking profile's room to its bounds) the evasive
    longitudinal QP is not run; a closed-form profile is the fail-safe's, and it is still safe."""
    import dataclasses

    from verifier import Params

    road, scene = cut_in_scene()
    base = Params()
    for clearance, expect_qp in ((0.0, True), (1e9, False)):
        p = dataclasses.replace(base, failsafe=dataclasses.replace(base.failsafe, evasive_qp_min_clearance=clearance))
        v = Verifier(road, p)
        limits, verdict = evasive_limits(v, fail=False)
        assert bool(limits) == expect_qp
        if not expect_qp:
            assert verdict.verified, verdict.reason           # coasting / braking profile, checked
            assert not verdict.failsafe.qp_optimal
            occ = v.full_occupancy()
            assert collisions(verdict.trajectory, occ, v.last_route.frame, v.params.vehicle, occ.t0, occ.dt) == []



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
    occ = v.full_occupancy()
    assert collisions(verdict.trajectory, occ, v.last_route.frame, p.vehicle, occ.t0, occ.dt) == []
