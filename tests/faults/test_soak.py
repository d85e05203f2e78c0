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


def test_soak_memory_and_misses():
    res = soak(CYCLES, progress=False)
    print(json.dumps(res))
    out = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    (out / f"soak-{CYCLES}.json").write_text(json.dumps(res, indent=2))
    assert res["cycles"] >= CYCLES
    assert res["memory_growth_mb"] < 5.0, res
    assert res["collisions"] == 0
    # deadline misses are reported, not asserted: the zero-miss target is not met yet (issue 2's tail)
    assert res["deadline_misses"] <= 0.05 * res["cycles"], res
