"""Tests of calibration.bayes: the emcee posterior and its predictive spread."""

from __future__ import annotations

import numpy as np
import pytest
from calibration_cases import SIGMA_F, TRUE, bare_config, curves, least_squares_case

from calibration.bayes import posterior_predictive, predictive_spread, sample_posterior


@pytest.fixture(scope="module")
def base_config():
    return bare_config()


@pytest.fixture(scope="module")
def recovery(base_config):
    return least_squares_case(base_config)


class TestBayes:
    @pytest.mark.slow
    def test_posterior_contains_generating_predictions(self, recovery, tmp_path):
        config, _, result = recovery
        # 600 steps (about 10 tau): enough for the 0.5-99.5 % predictive band to hold the
        # generating curves (seeds 5-7 all do), far from converged (said plainly, asserted).
        b = sample_posterior(result, rng=np.random.default_rng(5), max_steps=600,
                             min_steps=600)
        assert b.samples.shape[1] == len(b.names) and b.names[-2:] == ["sigma_f", "sigma_zeta"]
        assert not b.converged  # 600 steps cannot be 50 tau here: said plainly
        assert any("NOT CONVERGED" in m for m in b.messages)
        grid = np.array([0.8e3, 3e3, 10e3, 35e3])
        f_true, z_true = curves(config.replace_parameters(**TRUE), grid)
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
