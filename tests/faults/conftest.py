"""The fault matrix collects one row per case; at the end of the session it writes the table
(artifacts/fault-matrix.md and .json) that RELIABILITY.md quotes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ROWS: list = []
FULL = os.environ.get("FSGW_FULL") == "1"


@pytest.fixture(scope="session")
def matrix_rows():
    yield ROWS
    if not ROWS:
        return
    from hil_sim.fault_matrix import markdown

    out = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    rows = sorted(ROWS, key=lambda r: r.name)
    (out / "fault-matrix.md").write_text(markdown(rows))
    (out / "fault-matrix.json").write_text(json.dumps([r.__dict__ for r in rows], indent=1, default=str))
    print(f"\nfault matrix ({len(rows)} cases): {out / 'fault-matrix.md'}\n" + markdown(rows))
