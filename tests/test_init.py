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
        # calibration too: its entry points (calibrate, ...) load their submodule on first use.
        code = ("import sys, estimator, calibration; "
                "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numpy', "
                "'matplotlib', 'scipy') or m.startswith(('estimator.model', 'calibration.'))))")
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

    def test_every_subpackage_docstring_names_its_modules(self):
        import ast

        for pkg in sorted(p for p in (ROOT / "estimator").iterdir()
                          if (p / "__init__.py").is_file() and p.name not in ("cli",
                                                                               "service")):
            doc = ast.get_docstring(ast.parse((pkg / "__init__.py").read_text())) or ""
            for module in sorted(pkg.glob("[!_]*.py")):
                assert f"estimator.{pkg.name}.{module.stem}" in doc, (pkg.name, module.stem)

    def test_no_private_names_imported_across_modules(self):
        statement = re.compile(r"^\s*from\s+(\S+)\s+import\s+(\([^)]*\)|[^\n]*)", re.M)
        offenders = []
        for path in sorted([*(ROOT / "estimator").rglob("*.py"),
                            *(ROOT / "calibration").rglob("*.py")]):
            for module, names in statement.findall(path.read_text()):
                for item in re.sub(r"#[^\n]*", "", names).strip("()").split(","):
                    name = item.split(" as ")[0].strip()  # the imported name, not its alias
                    if name.startswith("_") and not name.startswith("__"):
                        offenders.append(f"{path.relative_to(ROOT)}: {module}.{name}")
        assert offenders == []


class TestCalibrationPackage:
    def test_entry_points_are_the_functions(self):
        import calibration
        from calibration import bayes, data, fit, population

        assert calibration.calibrate is fit.calibrate
        assert calibration.calibrate_population is population.calibrate_population
        assert calibration.load_training_data is data.load_training_data
        assert calibration.sample_posterior is bayes.sample_posterior
        assert set(calibration.__all__) <= set(dir(calibration))
