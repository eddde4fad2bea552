"""A plain (non-editable) install resolves shipped bolt names from any directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # builds and installs the wheel
def test_wheel_install_ships_configs_and_resolves_names(tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--target", str(target), str(ROOT)],
                   check=True, capture_output=True, timeout=300)
    assert (target / "estimator" / "_configs" / "M12x260.yaml").is_file()
    code = ("import estimator, sys; b = estimator.load_bolt('M12x140'); "
            "print(estimator.__file__); print(round(b.frequency_hz(20e3), 6))")
    env = dict(os.environ, PYTHONPATH=str(target), BOLT_TENSION_CACHE="off")
    run = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    module_file, freq = run.stdout.split()
    assert module_file.startswith(str(target))
    import estimator

    assert float(freq) == round(estimator.load_bolt("M12x140").frequency_hz(20e3), 6)
