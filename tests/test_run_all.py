"""benchmarks/run_all.py: discovery, robustness to a failing bench, results.json and the
generated docs/benchmarks.md (on stand-in benches; nothing is timed here)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from script_modules import load_script

ROOT = Path(__file__).resolve().parents[1]


def _run_all():
    return load_script("benchmarks/run_all.py")


BENCHES = {
    "bench_alpha": '''"""Alpha: a bench that works."""
import numpy as np
def main():
    return {"solve_ms": 1.234567, "count": np.int64(3), "passed": True,
            "arr": np.arange(3), "bad": float("nan"),
            "methods": {"esprit": {"f_rms": 1.0, "z_rms": 2.0}, "pencil": {"f_rms": 3.0}},
            "deep": {"a": {"b": [1, 2]}, "c": "x|y"}}
''',
    "bench_broken": '''"""Broken: raises."""
def main():
    raise RuntimeError("bench blew up")
''',
    "bench_exits": '''"""Exits: calls sys.exit like a script would."""
import sys
def main():
    sys.exit(2)
''',
    "bench_list": '''"""List: returns the wrong type."""
def main():
    return [1, 2]
''',
    "bench_runner": '''"""Runner: uses run() instead of main()."""
def run():
    return {"throughput_per_s": 12.5}
''',
}


@pytest.fixture
def bench_dir(tmp_path, monkeypatch):
    folder = tmp_path / "benchmarks"
    folder.mkdir()
    for name, code in BENCHES.items():
        (folder / f"{name}.py").write_text(code)
    (folder / "helper.py").write_text("raise RuntimeError('not a bench')\n")
    module = _run_all()
    monkeypatch.setattr(module, "HERE", folder)
    monkeypatch.setattr(module, "RESULTS", folder / "results.json")
    monkeypatch.setattr(module, "DOCS", tmp_path / "docs" / "benchmarks.md")
    return module, folder, tmp_path / "docs" / "benchmarks.md"


class TestDiscover:
    def test_finds_bench_files_sorted(self, bench_dir):
        module, folder, _ = bench_dir
        assert module.discover() == sorted(BENCHES)

    def test_the_real_benches_follow_the_convention(self):
        module = _run_all()
        names = module.discover()
        assert "bench_forward" in names
        for name in names:
            text = (ROOT / "benchmarks" / f"{name}.py").read_text()
            assert "def main(" in text or "def run(" in text, name


class TestRunBench:
    def test_ok(self, bench_dir):
        module, folder, _ = bench_dir
        entry = module.run_bench("bench_alpha")
        assert entry["status"] == "ok"
        assert entry["summary"] == "Alpha: a bench that works."
        figs = entry["figures"]
        assert figs["count"] == 3 and type(figs["count"]) is int
        assert figs["arr"] == [0, 1, 2]
        assert figs["bad"] is None  # NaN is not JSON
        json.dumps(figs, allow_nan=False)

    @pytest.mark.parametrize("name, error", [("bench_broken", "RuntimeError: bench blew up"),
                                             ("bench_exits", "SystemExit: 2"),
                                             ("bench_list", "returned list, not a dict")])
    def test_failures_are_reported_not_raised(self, bench_dir, name, error):
        module, folder, _ = bench_dir
        entry = module.run_bench(name)
        assert entry["status"] == "failed"
        assert error in entry["error"]
        assert "figures" not in entry

    def test_run_entry_point(self, bench_dir):
        module, folder, _ = bench_dir
        assert module.run_bench("bench_runner")["figures"] == {"throughput_per_s": 12.5}


class TestMain:
    def test_one_failure_does_not_stop_the_rest(self, bench_dir, capsys):
        module, folder, docs = bench_dir
        assert module.main([]) == 1
        out = capsys.readouterr().out
        assert "[1/5] bench_alpha" in out and "[5/5] bench_runner" in out
        assert "bench_broken FAILED" in out
        saved = json.loads((folder / "results.json").read_text())["benches"]
        assert set(saved) == set(BENCHES)
        assert saved["bench_runner"]["status"] == "ok"
        text = docs.read_text()
        for name in BENCHES:
            assert f"## {name}" in text
        assert "**Failed:** `RuntimeError: bench blew up`" in text

    def test_subset_keeps_other_figures(self, bench_dir):
        module, folder, docs = bench_dir
        assert module.main(["alpha"]) == 0
        assert module.main(["bench_runner.py"]) == 0
        saved = json.loads((folder / "results.json").read_text())["benches"]
        assert set(saved) == {"bench_alpha", "bench_runner"}
        text = docs.read_text()
        assert "| solve_ms | 1.235 |" in text
        assert "## bench_broken\n\nNot measured yet" in text

    def test_failure_keeps_last_good_figures_marked(self, bench_dir):
        module, folder, docs = bench_dir
        module.main(["alpha"])
        (folder / "bench_alpha.py").write_text("def main():\n    raise ValueError('now broken')\n")
        assert module.main(["alpha"]) == 1
        entry = json.loads((folder / "results.json").read_text())["benches"]["bench_alpha"]
        assert entry["status"] == "failed" and entry["figures"]["solve_ms"] == 1.234567
        assert "Last successful figures" in docs.read_text()

    def test_unknown_bench(self, bench_dir):
        module, _, _ = bench_dir
        with pytest.raises(SystemExit, match="no benchmarks/bench_nope.py"):
            module.main(["nope"])

    def test_list(self, bench_dir, capsys):
        module, _, _ = bench_dir
        assert module.main(["--list"]) == 0
        assert capsys.readouterr().out.split() == sorted(BENCHES)

    def test_docs_only_runs_nothing(self, bench_dir):
        module, folder, docs = bench_dir
        assert module.main(["--docs-only"]) == 0
        assert "Not measured yet" in docs.read_text()
        assert json.loads((folder / "results.json").read_text()) == {"benches": {}}

    def test_corrupt_results_file_starts_afresh(self, bench_dir):
        module, folder, _ = bench_dir
        (folder / "results.json").write_text("{not json")
        assert module.main(["runner"]) == 0
        saved = json.loads((folder / "results.json").read_text())["benches"]
        assert list(saved) == ["bench_runner"]


class TestMarkdown:
    def test_tables(self, bench_dir):
        module, _, _ = bench_dir
        entry = module.run_bench("bench_alpha")
        text = module.render_markdown({"benches": {"bench_alpha": entry}}, ["bench_alpha"])
        assert "| passed | yes |" in text
        assert "| arr | 0, 1, 2 |" in text
        assert "| bad | – |" in text
        # A dict of dicts of numbers is one matrix table: rows methods, columns figures.
        assert "| | f_rms | z_rms |" in text
        assert "| esprit | 1 | 2 |" in text and "| pencil | 3 |  |" in text
        # Deeper nesting is flattened to dotted keys; '|' in a value is escaped.
        assert "| a.b | 1, 2 |" in text and "| c | x\\|y |" in text

    def test_long_lists_are_cut(self):
        module = _run_all()
        cell = module._cell(list(range(20)))
        assert cell.endswith("… (20 values)") and cell.startswith("0, 1, 2")

    def test_number_format(self):
        module = _run_all()
        assert module._cell(math.pi * 1e-6) == "3.142e-06"
        assert module._cell(12345.678) == "1.235e+04"
        assert module._cell(np.float64(0.5).item()) == "0.5"
