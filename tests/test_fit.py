"""Tests of calibration.fit: least squares, identifiability, robust loss, joint fit."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_cases import (
    F_TOL,
    SIGMA_F,
    SIGMA_TOL,
    SIGMA_Z,
    TRUE,
    Z_TOL,
    bare_config,
    curves,
    least_squares_case,
)

from calibration.data import TrainingData
from calibration.fit import calibrate
from estimator.exceptions import CalibrationError
from estimator.model.bolt import BoltModel


@pytest.fixture(scope="module")
def base_config():
    return bare_config()


@pytest.fixture(scope="module")
def recovery(base_config):
    return least_squares_case(base_config)


class TestCalibrate:
    def test_recovers_generating_curves(self, recovery):
        config, data, result = recovery
        grid = np.geomspace(0.5e3, 40e3, 25)
        f_true, z_true = curves(config.replace_parameters(**TRUE), grid)
        f_fit, z_fit = curves(result.config, grid)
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

    @pytest.mark.slow
    def test_perturbed_starts_converge(self, base_config, recovery):
        _, data, result = recovery
        perturbed = base_config.replace_parameters(c1=3e5, c2=0.2, c3=30.0, c4=0.5,
                                                   cbar_u=5e-4, cbar_theta=3e-3, d_e=1e-2)
        res2 = calibrate(perturbed, data, free=["c1", "c2", "c3", "c4", "cbar_u", "d_e"],
                         multistart=4, rng=np.random.default_rng(7))
        grid = np.geomspace(0.5e3, 40e3, 15)
        f_true, z_true = curves(base_config.replace_parameters(**TRUE), grid)
        f2, z2 = curves(res2.config, grid)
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

    @pytest.mark.slow
    def test_robust_loss_resists_outlier(self, base_config, recovery):
        _, data, _ = recovery
        f = data.frequency_hz.copy()
        f[5] *= 1.05  # a 5 % outlier (50 sigma)
        bad = TrainingData.from_arrays(data.tension_N, f, data.damping_ratio, test=data.test)
        res = calibrate(base_config, bad, free=["c1", "c2", "c3", "c4", "cbar_u", "d_e"],
                        loss="soft_l1", multistart=2, rng=np.random.default_rng(2))
        grid = np.geomspace(0.5e3, 40e3, 15)
        f_true, _ = curves(base_config.replace_parameters(**TRUE), grid)
        f_fit, _ = curves(res.config, grid)
        assert np.max(np.abs(f_fit / f_true - 1)) <= 2 * F_TOL

    def test_bad_loss(self, base_config, recovery):
        with pytest.raises(CalibrationError, match="loss"):
            calibrate(base_config, recovery[1], loss="l3")

    def test_unknown_free_parameter(self, base_config, recovery):
        with pytest.raises(CalibrationError, match="unknown free parameter"):
            calibrate(base_config, recovery[1], free=["c9"])


class TestJointFit:
    @pytest.mark.slow
    def test_joint_fit_recovers_generating_curves(self, base_config, recovery):
        _, data, _ = recovery
        res = calibrate(base_config, data, joint=True, multistart=2,
                        rng=np.random.default_rng(5))
        grid = np.geomspace(0.5e3, 40e3, 25)
        f_true, z_true = curves(base_config.replace_parameters(**TRUE), grid)
        f_fit, z_fit = curves(res.config, grid)
        assert np.max(np.abs(f_fit / f_true - 1)) <= F_TOL
        assert np.max(np.abs(z_fit / z_true - 1)) <= Z_TOL
