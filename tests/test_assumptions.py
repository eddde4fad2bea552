"""docs/assumptions.md: every citation of it in the code names an anchor that exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "assumptions.md"
CODE_DIRS = ("estimator", "calibration", "scripts", "tests", "benchmarks")
CITATION = re.compile(r"docs/assumptions\.md#([A-Za-z0-9_-]+)")


def _anchors() -> set[str]:
    return set(re.findall(r'<a id="([^"]+)"></a>', DOC.read_text(encoding="utf-8")))


def _citations() -> list[tuple[str, str]]:
    out = []
    for folder in CODE_DIRS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for anchor in CITATION.findall(path.read_text(encoding="utf-8")):
                out.append((str(path.relative_to(ROOT)), anchor))
    return out


class TestAssumptionsDoc:
    def test_anchors_are_unique_and_each_heads_a_section(self):
        text = DOC.read_text(encoding="utf-8")
        ids = re.findall(r'<a id="([^"]+)"></a>\n###? ', text)
        assert len(ids) == len(set(ids)) == len(re.findall(r"<a id=", text))
        assert {"eq-7", "eqs-8-11", "eq-6", "eq-19", "eq-21", "geometry", "tension-range",
                "lowest-mode", "synthetic-data", "impact-mass", "normalisation"} <= set(ids)

    def test_every_citation_resolves(self):
        citations = _citations()
        assert any(path.endswith("beam.py") for path, _ in citations)  # the scan sees code
        missing = [(path, a) for path, a in citations if a not in _anchors()]
        assert missing == []
