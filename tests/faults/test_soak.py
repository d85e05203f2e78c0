"""Soak, CI-sized: one gateway over thousands of lock-step cycles with traffic (bench/soak.py; the
20,000-cycle run and the real-time run are documented in RELIABILITY.md). Memory must not grow."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from bench.soak import soak  # noqa: E402

CYCLES = 20000 if os.environ.get("FSGW_FULL") == "1" else 2000
RECORD = {2000: "soak-2000.json", 20000: "soak-20000.json"}[CYCLES]     # the CI run's is quoted by RELIABILITY.md


def test_soak_memory_and_misses():
    res = soak(CYCLES, progress=False)
    print(json.dumps(res))
    out = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    (out / RECORD).write_text(json.dumps(res, indent=2))
    assert res["cycles"] >= CYCLES
    assert res["memory_growth_mb"] < 5.0, res
    assert res["collisions"] == 0
    # lock-step with the modelled budget: the verification is waited for, so none is late on any load
    # (the real-time soak's misses are measured by bench/soak.py --realtime)
    assert res["deadline_misses"] == 0, res


def test_stall_probe_sees_a_stall_and_matches_misses():
    """The benchmarks' stall probe: a process frozen for 150 ms records a stall of about that length, and
    the soak's summary (and the verifier bench's overlap test) count a miss as overlapping a stall only
    when their intervals meet."""
    import signal
    import time

    from bench.soak import _stall_summary
    from bench.stall_probe import StallProbe, overlaps

    probe = StallProbe().start()
    time.sleep(0.5)                       # the probe's process is up and sleeping (slow on a busy machine)
    os.kill(probe._proc.pid, signal.SIGSTOP)
    t0 = time.monotonic()
    time.sleep(0.15)
    os.kill(probe._proc.pid, signal.SIGCONT)
    time.sleep(0.1)
    stalls = probe.stop()
    # the frozen interval is one stall of about its length (a busy machine may add others of its own)
    assert any(abs(s - t0) < 0.05 and 0.1 < d < 0.5 for s, d in stalls), (t0, stalls)
    hs = _stall_summary([(10.0, 0.02)], [(10.015, 10.05), (10.03, 10.06)], 100.0)
    assert hs["misses_overlapping_a_stall"] == 1 and hs["miss_count"] == 2 and hs["over_10ms"] == 1
    assert hs["longest_stall_per_miss_ms"] == [20.0, 0.0] and 0 < hs["chance_overlap"] <= 0.001
    assert overlaps([(10.0, 0.02)], [(10.015, 10.05), (10.03, 10.06), (9.9, 10.001)]) == [True, False, True]
    assert overlaps([], [(0.0, 1.0)]) == [False]
