"""No function in gateway/ or verifier/ over 60 lines without a comment saying why (a ``# long:`` line in
its first lines), so that a long function is a decision, not an accident."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 60


def long_functions_without_a_reason(package: Path) -> list[str]:
    out = []
    for f in sorted(package.rglob("*.py")):
        lines = f.read_text().splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                head = lines[node.lineno - 1:node.lineno + 20]
                if length > LIMIT and not any(line.strip().startswith("# long:") for line in head):
                    out.append(f"{f.name}:{node.lineno} {node.name} ({length} lines)")
    return out


def test_long_functions_say_why():
    found = long_functions_without_a_reason(ROOT / "gateway") + long_functions_without_a_reason(ROOT / "verifier")
    assert not found, found


def test_the_check_finds_a_long_function_without_a_reason(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(LIMIT + 1))
    (tmp_path / "m.py").write_text(f"def f():\n{body}\n")
    assert len(long_functions_without_a_reason(tmp_path)) == 1
    (tmp_path / "m.py").write_text(f"def f():\n    # long: a reason\n{body}\n")
    assert long_functions_without_a_reason(tmp_path) == []
