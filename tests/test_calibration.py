"""Tests of the calibration package: fast evaluator, training data, least squares,
identifiability, emcee posterior and the calibrate-bolt command."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from calibration.bayes import posterior_predictive, predictive_spread, sample_posterior
from calibration.data import TrainingData, load_training_data, read_training_csv
from calibration.evaluator import ModalTable, modal_quantities
from calibration.fit import CalibrationProblem, calibrate, free_parameters
from estimator.exceptions import CalibrationError
from estimator.model.beam import solve_modes_many
from estimator.model.bolt import BoltModel
from estimator.model.config import load_config

# Generating coefficients of the recovery tests: NOT the shipped (caption) ones.
TRUE = {"c1": 5.0e4, "c2": 0.6, "c3": 8.0, "c4": 1.2, "cbar_u": 2.0e-3, "cbar_theta": 0.8e-3,
        "d_e": 3.0e-3}
SIGMA_F, SIGMA_Z = 1e-3, 0.10  # true scatter: relative, lognormal
F_TOL, Z_TOL = 1e-3, 0.05  # recovery: f within 0.1 %, zeta within 5 %
SIGMA_TOL = 0.30  # estimated sigmas within 30 % of the truth
EVAL_TOL = 1e-6  # fast evaluator vs direct solve, relative error in f


def _synthetic(config, params, rng, n_tests=3, n_levels=20):
    model = BoltModel(config.replace_parameters(**params))
    t, f, z, test = [], [], [], []
    for k in range(n_tests):
        levels = np.geomspace(0.5e3, 40e3, n_levels) * (1 + 0.02 * k)
        modes = model.modes(levels, n_modes=1)
        t.append(levels)
        f.append(modes.frequency_hz[0] * np.exp(rng.normal(0, SIGMA_F, n_levels)))
        z.append(modes.damping_ratio[0] * np.exp(rng.normal(0, SIGMA_Z, n_levels)))
        test += [str(k + 1)] * n_levels
    return TrainingData.from_arrays(np.concatenate(t), np.concatenate(f), np.concatenate(z),
                                    test=test)


@pytest.fixture(scope="module")
def base_config():
    # The shipped geometry without its own calibration record, so that the starting values
    # are the config's coefficients.
    import dataclasses

    return dataclasses.replace(load_config("M12x260"), calibration=None, posterior=None,
                               provenance=None)


@pytest.fixture(scope="module")
def recovery(base_config):
    data = _synthetic(base_config, TRUE, np.random.default_rng(12345))
    result = calibrate(base_config, data, multistart=4, rng=np.random.default_rng(1))
    return base_config, data, result


def _curves(config, tension):
    m = BoltModel(config).modes(tension, n_modes=1)
    return m.frequency_hz[0], m.damping_ratio[0]


class TestModalTable:
    def test_matches_direct_solve(self):
        p = np.array([0.05, 0.4, 3.0, 12.0])
        tab = ModalTable(p, 1.0, 1.0, k_range=(np.full(4, 1e-2), np.full(4, 1e8)))
        rng = np.random.default_rng(0)
        k = np.exp(rng.uniform(np.log(1e-2), np.log(1e8), (30, p.size)))
        q = tab.evaluate_kn(k)
        d = solve_modes_many(np.broadcast_to(p, k.shape).ravel(), k.ravel(), k.ravel(),
                             n_modes=1)
        err = np.abs(q["omega"][..., 0].ravel() / d["omega"][:, 0] - 1)
        assert err.max() <= EVAL_TOL
        assert np.allclose(q["boundary_u"][..., 0].ravel(), d["boundary_u"][:, 0], rtol=1e-5)

    def test_damping_matches_eq19(self, base_config):
        model = BoltModel(base_config)
        tension = np.array([700.0, 5e3, 30e3])
        p = model.p(tension)
        tab = ModalTable(p, 1.0, 1.0)
        omega, zeta = modal_quantities(base_config.parameters(), p, tab)
        direct = model.modes(tension, n_modes=1)
        f = omega[0, :, 0] * model.section.omega0_rad_s / (2 * np.pi)
        assert np.allclose(f, direct.frequency_hz[0], rtol=EVAL_TOL)
        assert np.allclose(zeta[0, :, 0], direct.damping_ratio[0], rtol=1e-5)

    def test_rejects_zero_tension(self):
        with pytest.raises(ValueError, match="p must be > 0"):
            ModalTable([0.0, 1.0], 1.0, 1.0)


def _write(tmp_path, text, name="train.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD = ("# comment line\ntension_kN,frequency_hz,damping_ratio,test\n"
        "1.0,800,2e-3,1\n5.0,860,3e-4,1\n20,910,1.2e-4,2\n")


class TestReadTrainingCsv:
    def test_basic(self, tmp_path):
        data = read_training_csv(_write(tmp_path, GOOD))
        assert data.n_points == 3
        assert np.allclose(data.tension_N, [1e3, 5e3, 20e3])
        assert data.tests == ["1", "2"]
        assert len(data.sha256) == 64
        assert list(data.to_pandas().columns)[:3] == ["tension_kN", "frequency_hz",
                                                      "damping_ratio"]

    def test_shipped_sets(self):
        for name in ("M12x260", "M12x140"):
            cfg = load_config(name)
            data = read_training_csv(cfg.resolve(f"training/{name}.csv"))
            assert data.n_points >= 30 and len(data.tests) == 2
            assert data.tension_N.min() <= 0.6e3 and data.tension_N.max() >= 39e3

    def test_missing_column(self, tmp_path):
        path = _write(tmp_path, "tension_kN,frequency_hz\n1,800\n")
        with pytest.raises(CalibrationError, match=r"train\.csv: row 1: missing column "
                                                   "'damping_ratio'"):
            read_training_csv(path)

    def test_non_numeric(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("860", "abc"))
        with pytest.raises(CalibrationError, match=r"train\.csv: row 4: column 'frequency_hz'"
                                                   ": 'abc' is not a number"):
            read_training_csv(path)

    def test_negative_tension(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("20,910", "-20,910"))
        with pytest.raises(CalibrationError, match=r"row 5: column 'tension_kN'.*negative"):
            read_training_csv(path)

    def test_nonpositive_damping(self, tmp_path):
        path = _write(tmp_path, GOOD.replace("3e-4", "0"))
        with pytest.raises(CalibrationError, match=r"row 4: column 'damping_ratio'"):
            read_training_csv(path)

    def test_same_tension(self, tmp_path):
        path = _write(tmp_path, "tension_kN,frequency_hz,damping_ratio\n5,800,1e-3\n"
                                "5,801,1e-3\n")
        with pytest.raises(CalibrationError, match=r"train\.csv: column 'tension_kN': every "
                                                   "tension is the same"):
            read_training_csv(path)

    def test_too_few_points(self, tmp_path, base_config):
        data = read_training_csv(_write(tmp_path, GOOD))
        with pytest.raises(CalibrationError, match=r"train\.csv: 3 data rows but 7 free"):
            calibrate(base_config, data)

    def test_zero_tension_in_fit(self, tmp_path, base_config):
        text = GOOD + "0,700,3e-3,2\n" + "".join(f"{t},900,1e-4,2\n" for t in range(21, 27))
        data = read_training_csv(_write(tmp_path, text))
        with pytest.raises(CalibrationError, match=r"row 6: column 'tension_kN': tension 0"):
            CalibrationProblem(base_config, data, free_parameters(base_config))

    def test_missing_file(self, tmp_path):
        with pytest.raises(CalibrationError, match="not found"):
            load_training_data(tmp_path / "nope.csv")

    def test_folder_without_manifest(self, tmp_path, base_config):
        with pytest.raises(CalibrationError, match="manifest.csv"):
            load_training_data(tmp_path, BoltModel(base_config))


class TestCalibrate:
    def test_recovers_generating_curves(self, recovery):
        config, data, result = recovery
        grid = np.geomspace(0.5e3, 40e3, 25)
        f_true, z_true = _curves(config.replace_parameters(**TRUE), grid)
        f_fit, z_fit = _curves(result.config, grid)
        assert np.max(np.abs(f_fit / f_true - 1)) <= F_TOL
        assert np.max(np.abs(z_fit / z_true - 1)) <= Z_TOL

    def test_recovers_scatter(self, recovery):
        _, _, result = recovery
        assert abs(result.sigma_f / SIGMA_F - 1) <= SIGMA_TOL
        assert abs(result.sigma_zeta / SIGMA_Z - 1) <= SIGMA_TOL
        assert result.config.discrepancy.frequency_rel_std == result.sigma_f
        assert result.config.discrepancy.damping_log_std == result.sigma_zeta

    def test_report(self, recovery):
        _, _, result = recovery
        table = result.to_pandas()
        assert list(table["name"]) == [f.name for f in result.free]
        d = result.to_dict()
        assert d["n_points"] == 60 and set(d["parameters"]) == set(result.values)
        text = result.summary()
        assert "sigma_f" in text and "c1" in text
        c = result.correlation
        assert np.allclose(np.diag(c), 1.0) and np.allclose(c, c.T)

    def test_perturbed_starts_converge(self, base_config, recovery):
        _, data, result = recovery
        perturbed = base_config.replace_parameters(c1=3e5, c2=0.2, c3=30.0, c4=0.5,
                                                   cbar_u=5e-4, cbar_theta=3e-3, d_e=1e-2)
        res2 = calibrate(perturbed, data, free=["c1", "c2", "c3", "c4", "cbar_u", "d_e"],
                         multistart=4, rng=np.random.default_rng(7))
        grid = np.geomspace(0.5e3, 40e3, 15)
        f_true, z_true = _curves(base_config.replace_parameters(**TRUE), grid)
        f2, z2 = _curves(res2.config, grid)
        assert np.max(np.abs(f2 / f_true - 1)) <= F_TOL
        assert np.max(np.abs(z2 / z_true - 1)) <= Z_TOL
        assert res2.stages["frequency"].n_converged >= 1

    def test_unidentified_parameter_is_fixed(self, base_config):
        # Only clamped-like tensions: the ends are stiff, so c1..c3 barely matter.
        rng = np.random.default_rng(3)
        model = BoltModel(base_config)
        t = np.geomspace(20e3, 40e3, 12)
        m = model.modes(t, n_modes=1)
        data = TrainingData.from_arrays(t, m.frequency_hz[0] * np.exp(rng.normal(0, 1e-3, 12)),
                                        m.damping_ratio[0] * np.exp(rng.normal(0, 0.1, 12)))
        res = calibrate(base_config, data, free=["c1", "c2", "c4", "cbar_u", "d_e"],
                        multistart=2, rng=rng)
        assert not all(res.identified.values())
        assert any("not constrained" in n for n in res.notes)
        for name, ok in res.identified.items():
            if not ok:
                assert res.values[name] == base_config.parameters()[name]
                assert np.isnan(res.log_std[name])

    def test_robust_loss_resists_outlier(self, base_config, recovery):
        _, data, _ = recovery
        f = data.frequency_hz.copy()
        f[5] *= 1.05  # a 5 % outlier (50 sigma)
        bad = TrainingData.from_arrays(data.tension_N, f, data.damping_ratio, test=data.test)
        res = calibrate(base_config, bad, free=["c1", "c2", "c3", "c4", "cbar_u", "d_e"],
                        loss="soft_l1", multistart=2, rng=np.random.default_rng(2))
        grid = np.geomspace(0.5e3, 40e3, 15)
        f_true, _ = _curves(base_config.replace_parameters(**TRUE), grid)
        f_fit, _ = _curves(res.config, grid)
        assert np.max(np.abs(f_fit / f_true - 1)) <= 2 * F_TOL

    def test_bad_loss(self, base_config, recovery):
        with pytest.raises(CalibrationError, match="loss"):
            calibrate(base_config, recovery[1], loss="l3")

    def test_unknown_free_parameter(self, base_config, recovery):
        with pytest.raises(CalibrationError, match="unknown free parameter"):
            calibrate(base_config, recovery[1], free=["c9"])


class TestBayes:
    def test_posterior_contains_generating_predictions(self, recovery, tmp_path):
        config, _, result = recovery
        b = sample_posterior(result, rng=np.random.default_rng(5), max_steps=1500,
                             min_steps=1500)
        assert b.samples.shape[1] == len(b.names) and b.names[-2:] == ["sigma_f", "sigma_zeta"]
        assert not b.converged  # 1500 steps cannot be 50 tau here: said plainly
        assert any("NOT CONVERGED" in m for m in b.messages)
        grid = np.array([0.8e3, 3e3, 10e3, 35e3])
        f_true, z_true = _curves(config.replace_parameters(**TRUE), grid)
        rng = np.random.default_rng(0)
        idx = rng.choice(b.n_samples, 300, replace=False)
        f, z = posterior_predictive(result.problem, b.names[:-2], b.samples[idx],
                                    result.values, grid, 1)
        for pred, true in ((f[..., 0], f_true), (z[..., 0], z_true)):
            lo, hi = np.percentile(pred, [0.5, 99.5], axis=0)
            assert np.all((lo <= true) & (true <= hi))
        sf = b.samples[:, -2]
        assert np.percentile(sf, 1) < SIGMA_F < np.percentile(sf, 99)
        spread = predictive_spread(result.problem, b.names, b.samples, result.values,
                                   result.config, rng, n_draws=100)
        assert spread["frequency_rel_std"].shape == (config.n_modes, spread["tension_N"].size)
        assert np.all(spread["frequency_rel_std"][0] < 5e-3)


FAST_SECTION = {"free_parameters": {"c4": None, "cbar_u": None, "d_e": None},
                "multistart": 2, "seed": 3}


@pytest.fixture()
def cli_setup(tmp_path, recovery):
    """A config (3 free parameters, fast) and its training CSV in a tmp folder."""
    config, data, _ = recovery
    cfg = config.to_dict()
    cfg["calibration"] = dict(FAST_SECTION, training_data="train.csv")
    path = tmp_path / "bolt.yaml"
    path.write_text(yaml.safe_dump(cfg))
    df = data.to_pandas()
    with open(tmp_path / "train.csv", "w") as fh:
        fh.write("# SYNTHETIC test data\n")
        df[["tension_kN", "frequency_hz", "damping_ratio", "test"]].to_csv(fh, index=False)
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
        assert cfg.posterior is None
        assert "sigma_f" in capsys.readouterr().out
        assert np.isfinite(model.frequency_hz(10e3))

    def test_refuses_to_overwrite_input(self, cli_setup, capsys):
        from calibration.cli import main

        before = cli_setup.read_text()
        assert main([str(cli_setup), "--out", str(cli_setup)]) == 1
        assert "refusing to overwrite" in capsys.readouterr().err
        assert cli_setup.read_text() == before

    def test_in_place_and_plots(self, cli_setup, tmp_path):
        from calibration.cli import main

        assert main([str(cli_setup), "--in-place", "--quiet", "--plot",
                     str(tmp_path / "plots")]) == 0
        assert load_config(cli_setup).provenance is not None
        assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
            "M12x260_damping.png", "M12x260_frequency.png", "M12x260_residuals.png"]

    def test_errors(self, cli_setup, tmp_path, capsys):
        from calibration.cli import main

        assert main([str(cli_setup), "--data", str(tmp_path / "none.csv")]) == 1
        assert "not found" in capsys.readouterr().err
        assert main([str(cli_setup), "--bogus"]) == 2


class TestJointAndFolder:
    def test_joint_fit_recovers_generating_curves(self, base_config, recovery):
        _, data, _ = recovery
        res = calibrate(base_config, data, joint=True, multistart=2,
                        rng=np.random.default_rng(5))
        grid = np.geomspace(0.5e3, 40e3, 25)
        f_true, z_true = _curves(base_config.replace_parameters(**TRUE), grid)
        f_fit, z_fit = _curves(res.config, grid)
        assert np.max(np.abs(f_fit / f_true - 1)) <= F_TOL
        assert np.max(np.abs(z_fit / z_true - 1)) <= Z_TOL

    def test_folder_of_recordings_through_the_signal_pipeline(self, tmp_path):
        # SYNTHETIC taps of a known bolt at known tensions, written as WAV files with a
        # manifest, are read back through identification to the training data.
        from calibration.data import read_training_folder
        from estimator.signal.recording import write_wav
        from estimator.sim.taps import bolt_tap

        model = BoltModel(load_config("M12x260"))
        rng = np.random.default_rng(8)
        tensions_kn = [1.0, 4.0, 9.0, 16.0, 25.0, 36.0]
        lines = ["file,tension_kN"]
        for i, t in enumerate(tensions_kn):
            tap = bolt_tap(model, t * 1e3, rng=rng)
            write_wav(tmp_path / f"t{i}.wav", tap.samples, tap.fs_hz, sample_format="int24")
            lines.append(f"t{i}.wav,{t}")
        (tmp_path / "manifest.csv").write_text("\n".join(lines) + "\n")
        data = read_training_folder(tmp_path, model)
        np.testing.assert_allclose(data.tension_N, np.array(tensions_kn) * 1e3)
        truth = model.modes(data.tension_N, 1)
        np.testing.assert_allclose(data.frequency_hz, truth.frequency_hz[0], rtol=1e-5)
        np.testing.assert_allclose(data.damping_ratio, truth.damping_ratio[0], rtol=0.02)

    def test_folder_without_manifest(self, tmp_path):
        from calibration.data import read_training_folder

        with pytest.raises(CalibrationError, match="manifest"):
            read_training_folder(tmp_path, BoltModel(load_config("M12x260")))
