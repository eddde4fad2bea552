"""Tests of scripts/cross_validate_at_commit.py: a config judged by the fits of the
calibration code that made it. SYNTHETIC data only (the shipped, seeded training sets)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml
from script_modules import load_script

ROOT = Path(__file__).resolve().parents[1]
#: The commit whose calibration code made the shipped M12x260 (docs/population.md).
SHIPPED_M12X260_CODE = "cca92de"


def _script():
    return load_script("scripts/cross_validate_at_commit.py")


def _has_commit(commit: str) -> bool:
    run = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                         capture_output=True)
    return run.returncode == 0


class TestInputForOldCode:
    def test_drops_what_the_cross_validation_added(self, tmp_path):
        src = tmp_path / "a.yaml"
        src.write_text(yaml.safe_dump({
            "name": "X", "population": {"n_bolts": 5, "higher_modes_from_kN": 2.85},
            "provenance": {"tool": "t", "cross_validation": {"folds": 5}}}))
        out = yaml.safe_load(_script()._input_for_old_code(src, tmp_path / "b.yaml")
                             .read_text())
        assert out == {"name": "X", "population": {"n_bolts": 5},
                       "provenance": {"tool": "t"}}


class TestMain:
    def test_unknown_commit_is_a_one_line_error(self, tmp_path, capsys):
        code = _script().main(["0000000deadbeef", str(ROOT / "configs" / "M12x260.yaml"),
                               "--data", str(ROOT / "configs" / "training" / "M12x260.csv")])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2
        assert err[-1].startswith("cross_validate_at_commit: error: commit '0000000deadbeef'")
        assert not any("Traceback" in line for line in err)

    def test_never_writes_over_an_input(self, capsys):
        config = ROOT / "configs" / "M12x260.yaml"
        code = _script().main([SHIPPED_M12X260_CODE, str(config), "--data",
                               str(ROOT / "configs" / "training" / "M12x260.csv"),
                               "--out", str(config)])
        assert code == 2
        assert "error" in capsys.readouterr().err

    @pytest.mark.skipif(not _has_commit(SHIPPED_M12X260_CODE),
                        reason="needs the repository's history (the commit's code)")
    def test_reproduces_the_shipped_gate(self, tmp_path, capsys):
        # The shipped M12x260 was made by the code at cca92de; its cross-validation with
        # that code's fold fits gives the shipped gate (2.85 kN: held-out bolts below it are
        # covered 38-64 % by modes 1-3 against 79-81 % by mode 1).
        from estimator.model.config import load_config

        shipped = ROOT / "configs" / "M12x260.yaml"
        out = tmp_path / "M12x260.yaml"
        code = _script().main([SHIPPED_M12X260_CODE, str(shipped), "--data",
                               str(ROOT / "configs" / "training" / "M12x260.csv"),
                               "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 0, err
        assert "reproduces" in err
        made, ship = load_config(out), load_config(shipped)
        assert made.population.higher_modes_from_kN == pytest.approx(
            ship.population.higher_modes_from_kN, rel=1e-6)
        assert made.population.higher_modes_from_kN == pytest.approx(2.85, abs=0.01)
        cv = made.provenance["cross_validation"]
        assert cv["calibration_code"] == SHIPPED_M12X260_CODE
        assert cv["z2_all_modes"][0] > 10 * cv["z2_mode1"][0]
        assert cv["coverage90_all_modes"][1] < 0.7 < cv["coverage90_mode1"][1]
