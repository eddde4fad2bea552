"""Tests of calibration.plots: every figure writer writes a PNG of the expected size with
drawn content (SYNTHETIC population, fixed seed)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from calibration_cases import bare_config
from pngcheck import assert_png

from calibration import plots
from calibration.population import calibrate_population
from calibration.synthetic import PopulationWorld, population_training_data

DPI = 120  # estimator.plotting.save_png default


@pytest.fixture(scope="module")
def result():
    cfg = dataclasses.replace(bare_config(), calibration={
        "free_parameters": {"c4": None, "cbar_u": None, "d_e": None}, "multistart": 1})
    data = population_training_data(cfg, PopulationWorld(), np.random.default_rng(3),
                                    n_bolts=3, n_levels=8, n_modes=2)
    return calibrate_population(cfg, data, rng=np.random.default_rng(0))


@pytest.mark.parametrize("writer, figsize", [
    (plots.plot_frequency, (8.4, 4.0)),  # one panel per mode (2 modes)
    (plots.plot_damping, (6.4, 4.4)),
    (plots.plot_residuals, (6.4, 1.9 * 3 + 0.8)),  # ln f1, ln f2, ln zeta1
    (plots.plot_correlation, (6.4, 4.0)),
])
@pytest.mark.slow
def test_writer_draws_a_png(result, tmp_path, writer, figsize):
    path = writer(result, tmp_path / "fig.png")
    assert path == tmp_path / "fig.png"
    assert_png(path, figsize, DPI)


@pytest.mark.slow
def test_write_plots_names(result, tmp_path):
    paths = plots.write_plots(result, tmp_path / "out")
    assert [p.name for p in paths] == ["M12x260_frequency.png", "M12x260_damping.png",
                                       "M12x260_residuals.png", "M12x260_correlation.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
