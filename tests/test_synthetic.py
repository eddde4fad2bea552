"""calibration.synthetic: SYNTHETIC bolts of a population and their training data (seeded)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calibration.synthetic import (
    CAPTION,
    PopulationWorld,
    draw_bolt,
    nominal_config,
    population_training_data,
    tension_levels_kN,
)
from estimator.exceptions import ConfigError
from estimator.model.bolt import BoltModel
from estimator.model.config import load_config


@pytest.fixture(scope="module")
def nominal():
    return nominal_config(load_config("M12x260"))


class TestNominal:
    def test_caption_coefficients_and_nothing_calibrated(self, nominal):
        assert nominal.parameters()["c1"] == CAPTION["M12x260"]["c1"]
        assert nominal.calibration is None and nominal.population is None
        assert nominal.posterior is None and nominal.provenance is None

    def test_unknown_type(self):
        cfg = dataclasses.replace(load_config("M12x260"), name="M99x1")
        with pytest.raises(ConfigError, match="'M99x1' has no caption coefficients"):
            nominal_config(cfg)


class TestDrawBolt:
    def test_a_bolt_is_the_type_with_its_own_coefficients(self, nominal):
        world = PopulationWorld()
        a = draw_bolt(nominal, world, np.random.default_rng(5))
        b = draw_bolt(nominal, world, np.random.default_rng(5))
        assert a == b and a.name == "M12x260-bolt" and a.synthetic
        ratio = a.geometry.length_m / nominal.geometry.length_m - 1
        assert 0 < abs(ratio) < 5 * world.length_rel_std
        assert a.parameters()["c1"] != nominal.parameters()["c1"]
        assert a.parameters()["d_i"] == nominal.parameters()["d_i"]  # not drawn

    def test_no_spread_gives_the_nominal_bolt(self, nominal):
        still = PopulationWorld(youngs_rel_std=0.0, density_rel_std=0.0, length_rel_std=0.0,
                                diameter_rel_std=0.0, boundary_log_std=0.0,
                                damping_log_std=0.0)
        bolt = draw_bolt(nominal, still, np.random.default_rng(0))
        assert bolt.geometry == nominal.geometry and bolt.material == nominal.material
        assert bolt.parameters() == pytest.approx(nominal.parameters(), rel=1e-15)


def test_tension_levels_kN():
    np.testing.assert_allclose(tension_levels_kN(3), [0.5, 4.47, 40.0])
    jittered = tension_levels_kN(16, rng=np.random.default_rng(1))
    plain = tension_levels_kN(16)
    assert jittered.max() <= 40.0 and np.all(np.abs(jittered / plain - 1) <= 0.031)


class TestTrainingData:
    def test_rows_labels_and_exact_modes_without_scatter(self, nominal):
        world = PopulationWorld(frequency_tap_std=0.0, damping_tap_std=0.0)
        data, bolts = population_training_data(nominal, world, np.random.default_rng(2),
                                                n_bolts=2, n_levels=4, n_modes=2,
                                                return_bolts=True)
        assert data.n_points == 8 and data.tests == ["1", "2"] and len(bolts) == 2
        first = data.test == "1"
        modes = BoltModel(bolts[0]).modes(data.tension_N[first], n_modes=2)
        np.testing.assert_allclose(data.frequency(1)[first], modes.frequency_hz[0], rtol=1e-12)
        np.testing.assert_allclose(data.frequency(2)[first], modes.frequency_hz[1], rtol=1e-12)
        np.testing.assert_allclose(data.damping(1)[first], modes.damping_ratio[0], rtol=1e-12)
        assert np.all(np.isnan(data.frequency(3)))  # two modes asked for
