"""The documents describe the product as it is: no line of README.md, RELIABILITY.md or docs/ tells of past
rounds of work (history is CHANGELOG.md's), every figure's `artifacts/` file is in the repository or
written by a test on every run, and no source file
cites a document that is not in the repository."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "RELIABILITY.md", *sorted((ROOT / "docs").glob("*.md"))]
DIARY = re.compile(r"\bround(s)? ?(#|no\.? ?)?\d|\b20\d\d-\d\d-\d\d\b"
                   r"|\b(this|last|previous|next) (round|session|stop)\b"
                   r"|\bwe (added|fixed|changed|found|removed)\b|\bused to be\b|\bno longer\b|\bbefore the fix\b", re.I)
OUTSIDE = re.compile(r"design note|verification-method\.md|library-facts|can-contract\.md")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_no_line_tells_of_past_work(doc):
    bad = [f"{doc.name}:{i}: {line.strip()[:100]}" for i, line in enumerate(doc.read_text().splitlines(), 1)
           if DIARY.search(line)]
    assert not bad


def written_by_a_test(name: str) -> bool:
    """Per-run records (the soak's, the restart's): a test writes them on every run of the suite."""
    base = Path(name).name
    return any(base in p.read_text() for p in (ROOT / "tests").rglob("*.py") if p.name != "test_docs.py")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_artifact_named_exists(doc):
    names = set(re.findall(r"artifacts/[\w./-]+\.(?:json|png|log|html|csv|md)", doc.read_text()))
    assert not sorted(n for n in names if not (ROOT / n).exists() and not written_by_a_test(n))


def test_no_source_cites_a_document_outside_the_repository():
    files = [p for d in ("verifier", "gateway", "hil_sim", "scripts", "bench") for p in (ROOT / d).rglob("*.py")]
    bad = [str(p.relative_to(ROOT)) for p in files if OUTSIDE.search(p.read_text())]
    assert files and not bad


def test_the_diary_pattern_catches_what_it_is_for():
    for line in ("Round 3 fixed the follower rule", "measured on 2026-12-17", "in this session we added X",
                 "the bound used to be 3 m"):
        assert DIARY.search(line), line
    assert not DIARY.search("a plan that brakes now is verified as it will be executed")
