"""The packages' dependencies point one way: hil_sim -> gateway -> verifier. Checked on every import
statement of the source (top-level and inside functions), so a lazy import cannot hide a backward one."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"verifier": {"gateway", "hil_sim", "tests", "bench"}, "gateway": {"hil_sim", "tests", "bench"},
             "hil_sim": {"tests", "bench"}}


def imported_packages(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_backward_import(package):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files
    bad = {str(f.relative_to(ROOT)): sorted(imported_packages(f) & FORBIDDEN[package]) for f in files}
    assert not {f: p for f, p in bad.items() if p}


def test_the_checker_sees_a_lazy_backward_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from hil_sim.cli import main\n    import gateway.app\n")
    assert imported_packages(f) == {"hil_sim", "gateway"}
