"""Tests of estimator.sim.worlds: SYNTHETIC validation worlds the likelihood does not assume.

Fixed seeds throughout. The fast tests check the worlds themselves and the model check on
the shipped bolt; the slow ones score the estimator against the world-optimal estimators
(the benchmark benchmarks/bench_worlds.py runs bigger samples and writes the table).
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator.inference.inversion import grid_posterior
from estimator.model.config import load_config
from estimator.sim.coverage import synthetic_measurement
from estimator.sim.worlds import (
    TENSION_GRID_KN,
    WORLDS,
    draw_bolts,
    evaluate_world,
    measurements_of,
    oracle_population,
    standin_population,
    world_gaussian,
)


@pytest.fixture(scope="module")
def base():
    return load_config("M12x260")


def pinned_bolt():
    """The shipped type without its population, with a fixed discrepancy (0.1 % in f, 0.1
    in ln zeta): these tests must not move when the shipped calibration does."""
    import dataclasses

    from estimator.model.bolt import BoltModel
    from estimator.model.config import Discrepancy

    cfg = load_config("M12x260")
    return BoltModel(dataclasses.replace(cfg, population=None,
                                         discrepancy=Discrepancy(1e-3, 0.1)))


class TestWorlds:
    def test_common_mode_world_scales_every_frequency_alike(self, base):
        bolts = draw_bolts(WORLDS["common_mode"], base, 12, np.random.default_rng(1))
        obs = np.stack([bolts.observables(i, [5e3, 30e3]) for i in range(len(bolts))])
        nominal = draw_bolts(WORLDS["common_mode"], base, 1, np.random.default_rng(1))
        offsets = obs[:, :, :3] - obs[:, :, :3].mean(axis=0)
        # density 2 % -> every ln f moves by -0.5 ln(rho): the same offset for all modes.
        np.testing.assert_allclose(offsets[:, :, 1], offsets[:, :, 0], atol=1e-9)
        np.testing.assert_allclose(offsets[:, :, 2], offsets[:, :, 0], atol=1e-9)
        assert 0.005 < np.std(offsets[:, 0, 0]) < 0.02
        assert len(nominal) == 1

    def test_higher_mode_offsets_are_not_common(self, base):
        bolts = draw_bolts(WORLDS["higher_mode_offsets"], base, 200, np.random.default_rng(2))
        assert np.std(bolts.mode_offsets[:, 0]) == 0.0
        assert np.std(bolts.mode_offsets[:, 2]) == pytest.approx(0.006, rel=0.15)

    def test_world_gaussian_and_populations(self, base):
        world = WORLDS["parameters_small"]
        rng = np.random.default_rng(3)
        opt = world_gaussian(world, base, rng=rng, n_bolts=30)
        m = len(TENSION_GRID_KN)
        assert opt.cov.shape == (m, 4, 4) and opt.mean_offset.shape == (m, 4)
        assert np.all(np.linalg.eigvalsh(opt.cov) > 0)
        pop = oracle_population(opt, world)
        assert pop.observables == ("ln_f1", "ln_f2", "ln_f3", "ln_zeta1")
        # ln f1 and ln f2 of a bolt move together (mostly common-mode): correlation > 0.5.
        c = pop.between_bolt_cov[m // 2]
        assert c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]) > 0.5
        taps = np.stack([draw_bolts(world, base, 5, rng).observables(i, opt.tension_N)
                         for i in range(5)])
        taps[0, 3, 3] += np.log(200.0)  # a training outlier must not inflate sigma_zeta
        standin = standin_population(base, opt.tension_N, taps)
        assert standin.method.startswith("STAND-IN")
        assert np.sqrt(standin.between_bolt_cov[3, 3, 3]) < 1.0

    def test_damping_five_times_the_model_is_inconsistent(self):
        bolt = pinned_bolt()
        rng = np.random.default_rng(4)
        for n in (3e3, 15e3, 30e3, 42e3):
            m = synthetic_measurement(bolt, n, rng)
            m5 = type(m)(mode=1, frequency_hz=m.frequency_hz, frequency_std_hz=m.frequency_std_hz,
                         damping_ratio=5 * m.damping_ratio,
                         damping_ratio_std=5 * m.damping_ratio_std)
            check = grid_posterior(bolt, m5, n_samples=200).model_check
            assert check["status"] == "inconsistent", (n, check)
            assert "damping_ratio" in check["message"]

    def test_false_alarms_on_valid_taps(self):
        bolt = pinned_bolt()
        rng = np.random.default_rng(5)
        flags = [grid_posterior(bolt, synthetic_measurement(bolt, n, rng),
                                n_samples=200).model_check["status"] != "ok"
                 for n in rng.uniform(1e3, 44e3, 40)]
        assert np.mean(flags) <= 0.05

    def test_measurements_of(self, base):
        world = WORLDS["common_mode"]
        z_true = np.log([800.0, 1900.0, 3500.0, 1e-3])
        meas, z, var = measurements_of(world, z_true, np.random.default_rng(6),
                                       damping_factor=5.0)
        assert [m.mode for m in meas] == [1, 2, 3]
        assert meas[0].damping_ratio == pytest.approx(5e-3, rel=0.3)
        assert meas[1].damping_ratio is None
        np.testing.assert_allclose(z[:3], z_true[:3], atol=1e-3)
        assert var.shape == (4,)


@pytest.mark.slow
class TestEstimatorInWorlds:
    """Scores against the world optima (small samples: loose but failing bounds)."""

    @pytest.mark.parametrize("name", ["common_mode", "parameters_small"])
    def test_oracle_population_reaches_the_optimum(self, base, name):
        res = evaluate_world(WORLDS[name], base, rng=np.random.default_rng(7), n_mc=120,
                             n_test=8, taps_per_bolt=4, oracle=True).summary()
        assert res["ratio_opt_all"] <= 1.3, res
        assert res["ratio_own_mode1"] <= 1.0, res
        assert 0.75 <= res["coverage90"] <= 1.0, res
        assert res["false_alarms"] <= 0.05, res
        assert res["damping5_flagged"] >= 0.95, res

    def test_five_training_bolts_common_mode(self, base):
        res = evaluate_world(WORLDS["common_mode"], base, rng=np.random.default_rng(8),
                             n_mc=120, n_test=8, taps_per_bolt=4,
                             use_calibration=False).summary()
        assert res["method"] == "stand-in"
        assert res["ratio_opt_mode1"] <= 0.6, res
        assert res["ratio_own_mode1"] <= 1.0, res
        assert 0.8 <= res["coverage90"] <= 1.0, res
        assert res["false_alarms"] <= 0.05, res
        assert res["damping5_flagged"] >= 0.95, res
