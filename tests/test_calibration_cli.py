"""Tests of calibrate-bolt (calibration.cli): outputs, population section, errors."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from calibration_cases import bare_config

from estimator.model.config import load_config


@pytest.fixture(scope="module")
def base_config():
    return bare_config()


FAST_SECTION = {"free_parameters": {"c4": None, "cbar_u": None, "d_e": None},
                "multistart": 2, "seed": 3}


@pytest.fixture(scope="module")
def population_data(base_config):
    from calibration.synthetic import PopulationWorld, population_training_data

    return population_training_data(base_config, PopulationWorld(),
                                    np.random.default_rng(11), n_bolts=3, n_levels=8,
                                    n_modes=2)


@pytest.fixture()
def cli_setup(tmp_path, base_config, population_data):
    """A config (3 free parameters, fast) and its training CSV (3 bolts, 2 modes)."""
    config, data = base_config, population_data
    cfg = config.to_dict()
    cfg["calibration"] = dict(FAST_SECTION, training_data="train.csv")
    path = tmp_path / "bolt.yaml"
    path.write_text(yaml.safe_dump(cfg))
    df = data.to_pandas()
    with open(tmp_path / "train.csv", "w") as fh:
        fh.write("# SYNTHETIC test data\n")
        df[["tension_kN", "frequency_hz", "damping_ratio", "frequency_2_hz", "test"]].to_csv(
            fh, index=False)
    return path


class TestCli:
    def test_default_output_loads(self, cli_setup, capsys):
        from calibration.cli import main
        from estimator import load_bolt

        before = cli_setup.read_text()
        assert main([str(cli_setup), "--quiet"]) == 0
        out = cli_setup.with_name("bolt.calibrated.yaml")
        assert cli_setup.read_text() == before  # input untouched
        model = load_bolt(out)
        cfg = model.config
        assert cfg.synthetic and cfg.provenance["data_sha256"]
        assert cfg.calibration["training_data"] == "train.csv"
        assert cfg.posterior["samples_file"] == "bolt.calibrated.posterior.npz"
        pop = cfg.population
        assert pop.n_bolts == 3 and pop.modes == (1, 2) and not pop.default_between_bolt
        assert pop.observables == ("ln_f1", "ln_f2", "ln_zeta1")
        assert cfg.provenance["n_bolts"] == 3 and cfg.provenance["outliers"] == []
        out_text = capsys.readouterr().out
        assert "between bolts" in out_text and "correlation" in out_text
        assert np.isfinite(model.frequency_hz(10e3))
        with np.load(out.with_name("bolt.calibrated.posterior.npz")) as post:
            assert list(post["names"]) == ["c4", "cbar_u", "d_e"]
            assert post["samples"].shape == (4000, 3)

    def test_refuses_to_overwrite_input(self, cli_setup, capsys):
        from calibration.cli import main

        before = cli_setup.read_text()
        assert main([str(cli_setup), "--out", str(cli_setup)]) == 1
        assert "refusing to overwrite" in capsys.readouterr().err
        assert cli_setup.read_text() == before

    @pytest.mark.slow
    def test_in_place_and_plots(self, cli_setup, tmp_path):
        from calibration.cli import main

        assert main([str(cli_setup), "--in-place", "--quiet", "--plot",
                     str(tmp_path / "plots")]) == 0
        assert load_config(cli_setup).provenance is not None
        assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
            "M12x260_correlation.png", "M12x260_damping.png", "M12x260_frequency.png",
            "M12x260_residuals.png"]

    @pytest.mark.slow
    def test_cross_validate_flag(self, cli_setup, capsys):
        from calibration.cli import main

        assert main([str(cli_setup), "--quiet", "--cross-validate"]) == 0
        cv = load_config(cli_setup.with_name("bolt.calibrated.yaml")).provenance[
            "cross_validation"]
        assert cv["folds"] == 3 and cv["modes"] == [1, 2] and sum(cv["rows"]) == 24
        assert len(cv["z2_all_modes"]) == len(cv["band_edges_kN"]) - 1 == 5
        assert "leave-bolts-out cross-validation (3 folds" in capsys.readouterr().out

    def test_cross_validate_needs_three_bolts_before_any_output(self, cli_setup, tmp_path,
                                                                 capsys):
        import pandas as pd

        from calibration.cli import main

        df = pd.read_csv(cli_setup.with_name("train.csv"), comment="#")
        two = tmp_path / "two.csv"
        df[df["test"].astype(str).isin(sorted(df["test"].astype(str).unique())[:2])].to_csv(
            two, index=False)
        out = tmp_path / "out.yaml"
        assert main([str(cli_setup), "--data", str(two), "--out", str(out),
                     "--cross-validate"]) == 1
        err = capsys.readouterr().err
        assert "cross-validation needs at least 3 bolts" in err and str(two) in err
        assert "Traceback" not in err
        assert not out.exists() and not out.with_name("out.posterior.npz").exists()

    def test_cross_validation_is_the_default_with_three_bolts(self, cli_setup, tmp_path,
                                                               capsys):
        import pandas as pd

        from calibration.cli import main

        # 3 bolts, 2 modes: cross-validated without being asked; --no-cross-validate skips.
        assert main([str(cli_setup), "--quiet", "--out", str(tmp_path / "a.yaml")]) == 0
        assert load_config(tmp_path / "a.yaml").provenance["cross_validation"]["folds"] == 3
        assert main([str(cli_setup), "--quiet", "--no-cross-validate",
                     "--out", str(tmp_path / "b.yaml")]) == 0
        skipped = load_config(tmp_path / "b.yaml")
        assert "cross_validation" not in skipped.provenance
        assert skipped.population.higher_modes_from_kN is None
        # Two bolts: the default skips it and says why (not an error).
        df = pd.read_csv(cli_setup.with_name("train.csv"), comment="#")
        two = tmp_path / "two.csv"
        df[df["test"].astype(str).isin(sorted(df["test"].astype(str).unique())[:2])].to_csv(
            two, index=False)
        capsys.readouterr()
        assert main([str(cli_setup), "--data", str(two), "--out", str(tmp_path / "c.yaml")]) == 0
        assert "cross-validation skipped: 2 bolt(s)" in capsys.readouterr().err
        assert "cross_validation" not in load_config(tmp_path / "c.yaml").provenance
        assert main([str(cli_setup), "--cross-validate", "--no-cross-validate"]) == 2

    def test_a_failed_default_cross_validation_keeps_the_calibration(self, cli_setup,
                                                                    tmp_path, capsys,
                                                                    monkeypatch):
        import calibration.cross_validation as cvmod
        from calibration.cli import main
        from estimator.exceptions import CalibrationError

        def fail(*args, **kwargs):
            raise CalibrationError("cross-validation: no held-out row could be inverted")

        monkeypatch.setattr(cvmod, "cross_validate", fail)
        out = tmp_path / "a.yaml"
        assert main([str(cli_setup), "--out", str(out)]) == 0
        assert "cross-validation skipped: cross-validation: no held-out row" in (
            capsys.readouterr().err)
        assert "cross_validation" not in load_config(out).provenance
        # asked for explicitly, the failure is the run's (one line, exit 1)
        assert main([str(cli_setup), "--cross-validate", "--out", str(tmp_path / "b.yaml")]) == 1
        assert "no held-out row" in capsys.readouterr().err

    def test_errors(self, cli_setup, tmp_path, capsys):
        from calibration.cli import main

        assert main([str(cli_setup), "--data", str(tmp_path / "none.csv")]) == 1
        assert "not found" in capsys.readouterr().err
        assert main([str(cli_setup), "--bogus"]) == 2

    @pytest.mark.slow
    def test_keep_outliers_flag(self, cli_setup, tmp_path, capsys):
        from calibration.cli import main

        text = (tmp_path / "train.csv").read_text().splitlines()
        cells = text[5].split(",")
        cells[2] = f"{float(cells[2]) * 200:.5e}"  # damping 200x
        text[5] = ",".join(cells)
        (tmp_path / "train.csv").write_text("\n".join(text) + "\n")
        out = tmp_path / "kept.yaml"
        assert main([str(cli_setup), "--keep-outliers", "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert "row 6: column 'damping_ratio'" in printed and "kept" in printed
        prov = load_config(out).provenance
        assert prov["keep_outliers"] is True
        assert prov["outliers"][0]["row"] == 6 and not prov["outliers"][0]["excluded"]
