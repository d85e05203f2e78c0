"""Lock-step runs are reproducible: the compute budget is the verifier's work model, not the wall clock, so
a seed gives the same run on an idle machine and on one whose cores are busy with other work."""

import json
import multiprocessing as mp

import pytest

from hil_sim.cli import run_batch

WALL_CLOCK_FIELDS = {"cycle_ms_median", "cycle_ms_p99"}
SEEDS = (9, 13, 14)                      # seeds with interventions (bench/failsafe_share.py)


def _spin(stop) -> None:
    while not stop.is_set():
        sum(range(10000))


@pytest.fixture
def busy_cores():
    """Two processes that keep both cores of the machine busy while the test runs."""
    ctx = mp.get_context("fork")
    stop = ctx.Event()
    procs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(2)]
    for p in procs:
        p.start()
    yield
    stop.set()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()


def _rows(results):
    return [json.loads(json.dumps({k: v for k, v in r.row().items() if k not in WALL_CLOCK_FIELDS}, default=str))
            for r in results]


@pytest.fixture(scope="module")
def idle_rows():
    return _rows(run_batch("random-malicious", SEEDS, jobs=2, progress=False))


def test_a_seeded_batch_is_the_same_with_both_cores_busy(idle_rows, busy_cores):
    loaded = _rows(run_batch("random-malicious", SEEDS, jobs=2, progress=False))
    assert loaded == idle_rows
    assert any(r["interventions"] > 0 for r in idle_rows)       # the runs do exercise the verifier's verdicts
