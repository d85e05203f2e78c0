"""The cycle scheduler (gateway/schedule.py): fixed period, phase locked to the object lists."""

import math

import pytest

from gateway.schedule import CycleScheduler

P = 0.05


def run(sched: CycleScheduler, lists, cycles: int, compute: float = 0.005):
    """Drive the scheduler as the loop does; ``lists(t0, t1)`` yields completion times in [t0, t1)."""
    starts = [sched.next_t]
    for _ in range(cycles):
        t = starts[-1]
        nxt = sched.advance(t + compute)
        for c in lists(t, nxt):
            sched.object_list_complete(c)
        starts.append(nxt)
    return starts


def every(period: float, phase: float):
    return lambda t0, t1: [phase + k * period for k in range(math.ceil((t0 - phase) / period),
                                                             math.ceil((t1 - phase) / period))]


@pytest.mark.parametrize("phase", [0.003, 0.017, 0.031, 0.049])
def test_locks_to_object_lists_at_the_cycle_rate(phase):
    s = CycleScheduler(P, 100.0, offset=0.001, max_step=0.002)
    starts = run(s, every(P, 100.0 + phase), 60)
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    assert all(abs(g - P) <= 0.002 + 1e-12 for g in gaps)             # the period moves by <= max_step
    # locked: each start is 1 ms after a list
    for t in starts[-10:]:
        assert math.remainder(t - (100.0 + phase) - 0.001, P) == pytest.approx(0.0, abs=1e-9)


def test_other_rates_or_no_lists_keep_the_phase():
    for lists in (every(0.1, 100.013), every(0.033, 100.013), lambda t0, t1: []):
        s = CycleScheduler(P, 100.0)
        starts = run(s, lists, 40)
        assert all(b - a == pytest.approx(P, abs=1e-12) for a, b in zip(starts, starts[1:]))


def test_disabled_alignment_is_a_plain_fixed_period():
    s = CycleScheduler(P, 100.0, align=False)
    starts = run(s, every(P, 100.02), 40)
    assert all(b - a == pytest.approx(P, abs=1e-12) for a, b in zip(starts, starts[1:]))


def test_irregular_lists_do_not_move_the_phase():
    times = iter([100.0, 100.05, 100.07, 100.15, 100.2, 100.31, 100.33, 100.4, 100.5, 100.52])
    s = CycleScheduler(P, 100.0)
    for t in times:
        s.object_list_complete(t)
    assert s.phase_error() == 0.0


def test_a_loop_that_fell_behind_restarts_from_now():
    s = CycleScheduler(P, 100.0)
    assert s.advance(100.3) == pytest.approx(100.3)
