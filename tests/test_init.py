"""The estimator package itself: its documented architecture, API and import hygiene."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import estimator

ROOT = Path(__file__).resolve().parents[1]


class TestPackage:
    def test_pydoc_shows_the_stages_in_data_flow_order(self):
        out = subprocess.run([sys.executable, "-m", "pydoc", "estimator"], capture_output=True,
                             text=True, check=True).stdout
        flow = out.index("model  ->  signal  ->  inference  ->  app")
        stages = [out.index(f":mod:`estimator.{s}`", flow)
                  for s in ("model", "signal", "inference", "app")]
        assert stages == sorted(stages)
        apart = out.index("Apart from the pipeline")
        assert out.index("estimator.contact", apart) > apart
        assert out.index("estimator.sim", apart) > apart

    def test_import_has_no_side_effects(self):
        code = ("import sys, estimator; "
                "print(sorted(m for m in ('numpy', 'matplotlib', 'scipy', 'estimator.model') "
                "if m in sys.modules))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        assert out.stdout.strip() == "[]"
        assert out.stderr == ""

    def test_version_matches_pyproject(self):
        text = (ROOT / "pyproject.toml").read_text()
        assert re.search(r'^version = "([^"]+)"', text, re.M).group(1) == estimator.__version__

    def test_public_api(self):
        assert estimator.__all__ == ["load_bolt", "__version__"]
        beam = importlib.import_module("estimator.beam")
        modal = importlib.import_module("estimator.modal")
        assert beam is importlib.import_module("estimator.model.beam")
        assert modal is importlib.import_module("estimator.signal.modal")
        assert callable(beam.solve_modes) and callable(modal.identify)

    def test_load_bolt(self):
        bolt = estimator.load_bolt("M12x260")
        assert bolt.name == "M12x260"
        assert bolt.tension_range_N == (0.0, 45e3)
