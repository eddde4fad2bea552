"""Tests of estimator.sim.worlds: SYNTHETIC validation worlds the likelihood does not assume.

Fixed seeds throughout. The fast tests check the worlds themselves and the model check on
the shipped bolt; the slow ones score the estimator against the world-optimal estimators
(the benchmark benchmarks/bench_worlds.py runs bigger samples and writes the table).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator.inference.inversion import grid_posterior
from estimator.model.config import load_config
from estimator.sim.coverage import synthetic_measurement
from estimator.sim.worlds import (
    TENSION_GRID_KN,
    WORLDS,
    calibrate_on,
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


@pytest.fixture(scope="module")
def pinned_bolt():
    """The shipped type without its population, with a fixed discrepancy (0.1 % in f, 0.1
    in ln zeta): these tests must not move when the shipped calibration does. Module scope:
    its surrogate is built once."""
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

    def test_damping_five_times_the_model_is_inconsistent(self, pinned_bolt):
        bolt = pinned_bolt
        rng = np.random.default_rng(4)
        for n in (3e3, 15e3, 30e3, 42e3):
            m = synthetic_measurement(bolt, n, rng)
            m5 = type(m)(mode=1, frequency_hz=m.frequency_hz, frequency_std_hz=m.frequency_std_hz,
                         damping_ratio=5 * m.damping_ratio,
                         damping_ratio_std=5 * m.damping_ratio_std)
            check = grid_posterior(bolt, m5, n_samples=200).model_check
            assert check["status"] == "inconsistent", (n, check)
            assert "damping_ratio" in check["message"]

    def test_false_alarms_on_valid_taps(self, pinned_bolt):
        bolt = pinned_bolt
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


@pytest.fixture(scope="module")
def common_optimum(base):
    """World-optimal Gaussian of the common-mode world (100 Monte Carlo bolts), shared."""
    return world_gaussian(WORLDS["common_mode"], base, rng=np.random.default_rng(70),
                          n_bolts=100)


@pytest.mark.slow
class TestEstimatorInWorlds:
    """Scores against the world optima (32 taps: loose but failing bounds; the benchmark
    benchmarks/bench_worlds.py runs 144 taps per world and every world)."""

    def test_oracle_population_reaches_the_optimum(self, base, common_optimum):
        res = evaluate_world(WORLDS["common_mode"], base, rng=np.random.default_rng(7),
                             n_test=8, taps_per_bolt=4, oracle=True,
                             optimum=common_optimum).summary()
        assert res["method"] == "oracle"
        assert res["ratio_opt_all"] <= 1.3, res
        assert res["ratio_own_mode1"] <= 1.0, res
        assert 0.75 <= res["coverage90"] <= 1.0, res
        assert res["false_alarms"] <= 0.05, res
        assert res["damping5_flagged"] >= 0.95, res

    def test_five_training_bolts_calibrated_by_the_population_fit(self, base,
                                                                   common_optimum):
        # calibrate_population itself (as the shipped configs), on 5 SYNTHETIC bolts x 10
        # levels x 3 modes; a one-start least-squares start keeps the test short.
        cfg = dataclasses.replace(base, calibration={**base.calibration, "multistart": 1})
        res = evaluate_world(WORLDS["common_mode"], cfg, rng=np.random.default_rng(8),
                             n_test=8, taps_per_bolt=4, optimum=common_optimum,
                             levels_kN=np.geomspace(0.5, 40.0, 10))
        s = res.summary()
        assert s["method"] == "calibrate_population"
        assert res.calibration.n_bolts == 5 and res.calibration.modes == [1, 2, 3]
        # The common scale is what the fit finds: the rms of the 5 training bolts' own
        # ln f offsets (-ln(rho) / 2; the same training stream evaluate_world draws).
        _, train_rng, _ = np.random.default_rng(8).spawn(3)
        bolts = draw_bolts(WORLDS["common_mode"], base, 5, train_rng)
        rho0 = base.material.density_kg_m3
        offsets = [-0.5 * np.log(c.material.density_kg_m3 / rho0) for c in bolts.configs]
        found = res.calibration.random_effects["ln_w0_scale"]
        assert found == pytest.approx(np.sqrt(np.mean(np.square(offsets))), rel=0.3)
        assert s["ratio_opt_all"] <= 1.3, s
        assert s["ratio_opt_mode1"] <= 0.6, s
        assert s["ratio_own_mode1"] <= 1.0, s
        assert 0.8 <= s["coverage90"] <= 1.0, s
        assert s["false_alarms"] <= 0.05, s
        assert s["damping5_flagged"] >= 0.95, s

    def test_parameters_world_five_bolts_within_the_rmse_goal(self, base):
        # E, rho, l, d and the boundary vary per bolt: E, l and d move w0 and the tension
        # scale together (correlation about -0.8 here). Without the fitted correlation of
        # the pair this seed gave 1.35x the optimum (12 x 6 taps; 1.74x on the benchmark's
        # seed), with it 1.07x (1.13x). Seeds 2 and 3: 1.28x, 1.44x (were 1.47x, 2.32x).
        world = WORLDS["parameters_small"]
        optimum = world_gaussian(world, base, rng=np.random.default_rng(71), n_bolts=100)
        cfg = dataclasses.replace(base, calibration={**base.calibration, "multistart": 1})
        res = evaluate_world(world, cfg, rng=np.random.default_rng(1), n_test=8,
                             taps_per_bolt=4, optimum=optimum)
        s = res.summary()
        cal = res.calibration
        # the fit's (most likely) Sigma; the config holds its posterior mean
        i, j = (cal.extras["effects"].index(k) for k in ("ln_w0_scale", "ln_tension_scale"))
        c = cal.extras["random_effects_cov"]
        assert c[i, j] / np.sqrt(c[i, i] * c[j, j]) < -0.5, cal.random_effects
        assert s["ratio_opt_all"] <= 1.3, s
        assert 0.8 <= s["coverage90"] <= 1.0, s
        assert s["false_alarms"] <= 0.05, s

    def test_no_boundary_spread_where_the_bolts_have_none(self, base):
        # The common-mode world varies only rho (and damping). On this training draw the fit
        # used to give sigma(ln c1) 1.07 and sigma(ln c3) 1.21 with every bolt's mode alike
        # (+1.06, +1.2): c3 was held below 7.6 by a range about the mode-1 start (1.03)
        # while the bolts had 25.7, and the bolts' effects carried the shift. RMSE 2.64x the
        # optimum then; 0.97x with the config bounds and the modes' mean moved into theta.
        world = WORLDS["common_mode"]
        _, train_rng, _ = np.random.default_rng(1).spawn(3)
        bolts = draw_bolts(world, base, 5, train_rng)
        _, _, cal = calibrate_on(world, base, bolts, train_rng)
        for e in ("ln_kn_scale", "ln_kn_onset", "ln_kn_softening", "ln_kn_recovery"):
            assert cal.random_effects[e] < 0.05, cal.random_effects
        assert cal.config.parameters()["c3"] == pytest.approx(base.parameters()["c3"], rel=0.5)
        assert np.all(np.abs(cal.bolt_effects.mean(axis=0)) < 0.05), cal.bolt_effects
