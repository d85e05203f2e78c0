"""Fault injection, closed loop with the HIL simulator and the real gateway (in-process virtual bus): each
fault's safe reaction is asserted and measured (hil_sim/fault_matrix.py says what each case checks).
CI runs the cases marked ``ci``; FSGW_FULL=1 (scripts/test --full) runs every case."""

from __future__ import annotations

import pytest

from hil_sim.fault_matrix import cases, run_case

from .conftest import FULL

CASES = [c for c in cases() if FULL or c.ci]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_fault_reaction(case, matrix_rows):
    row = run_case(case)
    matrix_rows.append(row)
    print(row.md())
    assert row.ok, row.problems
    if case.flag:
        assert row.flag_raised and row.time_to_safe_ms is not None
    if case.flag and case.invalidates:
        assert row.adopted_during < row.cycles_during        # the fault did stop adoption for a while
    assert row.injected > 0 or not case.faults


def test_a_broken_reaction_is_caught_by_the_matrix():
    """The evaluation itself can fail: records where a trajectory is adopted on stale input, the flag
    never comes and nothing recovers are reported as such."""
    from hil_sim.fault_matrix import T_OFF, T_ON, Case, evaluate

    recs = [(t * 0.05, "NOMINAL", True, {"EGO_STALE"} if T_ON <= t * 0.05 < T_OFF else set(), t, 1.0)
            for t in range(0, 140)]
    recs = [(t, m, a if t < T_ON else False, f, i, c) for t, m, a, f, i, c in recs]
    recs[90] = (recs[90][0], "NOMINAL", True, {"EGO_STALE"}, 999, 1.0)     # adopted while stale
    row = evaluate(Case("broken", flag="E2E_ERROR"), recs, collision=True, injected=1, misses=0)
    assert not row.ok
    assert any("E2E_ERROR not raised" in p for p in row.problems)
    assert any("stale" in p for p in row.problems)
    assert any("recover" in p for p in row.problems) and "collision" in row.problems
