"""Tests of estimator.inference.likelihood: observables, full covariance, Student-t, gating,
model check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fakes import FakeBolt
from scipy import stats

from estimator.exceptions import InversionError
from estimator.inference.inversion import grid_posterior
from estimator.inference.likelihood import (
    DEFAULT_DOF,
    DISCREPANCY_TAP_SHARE,
    ModalMeasurement,
    TensionLikelihood,
    as_measurements,
    population_predictive,
    t_scale2,
)
from estimator.model.config import Population

F_STD_HZ = 0.05


def population(cov, names=None, tap=1e-6, modes=None):
    """A Population with the same between-bolt covariance at every tension (log units)."""
    d = cov.shape[0]
    names = names or tuple(f"ln_f{k}" for k in range(1, d + 1))
    grid = np.linspace(0.0, 45.0, 9)
    n_f = sum(n.startswith("ln_f") for n in names)
    return Population(n_bolts=10, modes=modes or tuple(range(1, n_f + 1)), observables=names,
                      tension_kN=grid, between_bolt_cov=np.repeat(cov[None], grid.size, 0),
                      mean_cov=np.zeros((grid.size, d, d)), tap_std=np.full(d, tap),
                      method="test")


class PopulationBolt(FakeBolt):
    def __init__(self, pop, **kwargs):
        super().__init__(**kwargs)
        self.population = pop


def measure(bolt, tension_N, modes=(1,), *, scale=1.0, damping_factor=1.0):
    out = []
    for k in modes:
        zeta = float(bolt.damping_ratio(tension_N, k)) * damping_factor
        out.append(ModalMeasurement(mode=k, frequency_hz=scale * float(bolt.frequency_hz(
            tension_N, k)), frequency_std_hz=F_STD_HZ,
            damping_ratio=zeta if k == 1 else None,
            damping_ratio_std=0.05 * zeta if k == 1 else None))
    return out


class TestTScale:
    def test_ninety_percent_matches_gaussian(self):
        c = math.sqrt(t_scale2(5.0))
        assert c * stats.t.ppf(0.95, 5.0) == pytest.approx(stats.norm.ppf(0.95), rel=1e-12)
        assert t_scale2(1e6) == pytest.approx(1.0, rel=1e-5)


class TestTensionLikelihood:
    def test_one_frequency_is_a_scaled_student_t(self):
        bolt = FakeBolt()
        m = measure(bolt, 20e3)[0]
        lik = TensionLikelihood(bolt, m, use_damping=False)
        assert lik.names == ("frequency_1",)
        n = np.array([20e3, 21e3, 23e3])
        s2 = (F_STD_HZ / m.frequency_hz) ** 2 + bolt.rel ** 2
        e = math.log(m.frequency_hz) - np.log(bolt.frequency_hz(n))
        c2 = t_scale2(DEFAULT_DOF)
        expected = stats.t.logpdf(e / math.sqrt(c2 * s2), DEFAULT_DOF) - 0.5 * math.log(c2 * s2)
        np.testing.assert_allclose(lik.log_likelihood(n), expected, rtol=1e-6)

    def test_log_units_make_model_and_measured_scaling_agree(self):
        # The old inversion scaled sigma_f by f_model, the tracker by f_measured; in ln f the
        # variance is the same for both.
        bolt = FakeBolt(rel=0.01)
        lik = TensionLikelihood(bolt, measure(bolt, 10e3), use_damping=False)
        cov = lik.covariance(np.array([0.0, 45e3]))
        np.testing.assert_allclose(cov[:, 0, 0], cov[0, 0, 0])

    def test_common_mode_covariance_cancels_in_the_ratio(self):
        # A 1 % common offset of every frequency: standardized residuals under the full
        # covariance stay small; with an independent covariance of the same variances they
        # are +-6 or so.
        bolt = FakeBolt()
        s = 0.01
        full = PopulationBolt(population(np.full((3, 3), s * s) + 1e-10 * np.eye(3)))
        diag = PopulationBolt(population(np.eye(3) * s * s))
        meas = measure(bolt, 25e3, (1, 2, 3), scale=1.01)
        r_full = TensionLikelihood(full, meas, use_damping=False).standardized_residuals(25e3)
        r_diag = TensionLikelihood(diag, meas, use_damping=False).standardized_residuals(25e3)
        assert max(abs(v) for v in r_full.values()) < 0.1
        assert all(abs(v) > 0.5 for v in r_diag.values())

    def test_one_observable_cannot_pin_the_tension(self):
        # Damping 5x the model with three modes: the leave-one-out mixture drops it, the
        # frequencies keep the tension where they put it.
        bolt = PopulationBolt(population(np.diag([1e-6, 1e-6, 1e-6, 0.01]),
                                         names=("ln_f1", "ln_f2", "ln_f3", "ln_zeta1")))
        freq_only = grid_posterior(bolt, measure(bolt, 20e3, (1, 2, 3)), use_damping=False)
        bad = grid_posterior(bolt, measure(bolt, 20e3, (1, 2, 3), damping_factor=5.0))
        assert abs(bad.median_N - freq_only.median_N) < 0.2 * freq_only.std_N
        assert bad.model_check["status"] == "inconsistent"
        assert bad.model_check["residuals"]["damping_ratio"] > 4
        assert "damping_ratio" in bad.model_check["message"]

    def test_modes_join_only_where_calibrated(self):
        bolt = PopulationBolt(population(np.eye(2) * 1e-6, modes=(1, 2)))
        lik = TensionLikelihood(bolt, measure(bolt, 20e3, (1, 2, 3)), use_damping=False)
        assert lik.names == ("frequency_1", "frequency_2")
        assert [c for c, _ in lik.flags] == ["mode_not_calibrated"]
        forced = TensionLikelihood(bolt, measure(bolt, 20e3, (1, 2, 3)), use_damping=False,
                                   force_higher_modes=True)
        assert forced.names == ("frequency_1", "frequency_2", "frequency_3")
        assert forced.model_covariance(np.array([20e3]))[0, 2, 2] > 0.05 ** 2

    def test_no_population_uses_mode_one_discrepancy(self):
        bolt = FakeBolt(rel=2e-3, lnstd=0.2)
        lik = TensionLikelihood(bolt, measure(bolt, 20e3, (1, 2)))
        assert lik.names == ("frequency_1", "damping_ratio")
        cov = lik.model_covariance(np.array([20e3]))[0]
        np.testing.assert_allclose(np.diag(cov), [2e-3 ** 2, 0.2 ** 2])
        assert cov[0, 1] == 0.0
        # Persistent + tap = the single-signal model covariance.
        pers = lik.persistent_covariance(np.array([20e3]))[0]
        np.testing.assert_allclose(pers + np.diag(lik.tap_var), cov)
        assert lik.tap_var[0] == pytest.approx(DISCREPANCY_TAP_SHARE * 2e-3 ** 2)

    def test_population_mean_cov_and_tap_add(self):
        grid = np.linspace(0.0, 45.0, 9)
        between = np.repeat((np.eye(1) * 4e-6)[None], 9, 0)
        pop = Population(n_bolts=5, modes=(1,), observables=("ln_f1",), tension_kN=grid,
                         between_bolt_cov=between, mean_cov=between / 4,
                         tap_std=np.array([1e-3]), method="test")
        bolt = PopulationBolt(pop)
        lik = TensionLikelihood(bolt, measure(bolt, 20e3), use_damping=False)
        # Between-bolt x (n + 1) / n for a new bolt of a 5-bolt population, + mean + tap.
        assert lik.model_covariance(np.array([10e3]))[0, 0, 0] == pytest.approx(
            4e-6 * 6 / 5 + 1e-6 + 1e-6)

    def test_model_check_ok_on_exact_data(self):
        bolt = FakeBolt()
        post = grid_posterior(bolt, measure(bolt, 20e3))
        check = post.model_check
        assert check["status"] == "ok" and check["message"] == ""
        assert set(check["residuals"]) == {"frequency_1", "damping_ratio"}
        assert check["p_value"] > 0.1

    def test_model_check_flags_unreachable_frequency(self):
        bolt = FakeBolt()
        m = ModalMeasurement(frequency_hz=380.0, frequency_std_hz=0.2)
        check = grid_posterior(bolt, m, use_damping=False).model_check
        assert check["status"] == "inconsistent"
        assert "below what the model reaches" in check["message"]

    def test_bad_arguments(self):
        bolt = FakeBolt()
        m = measure(bolt, 20e3)
        with pytest.raises(InversionError, match="dof"):
            TensionLikelihood(bolt, m, dof=2.0)
        bad = PopulationBolt(population(np.eye(1), names=("ln_g1",)))
        with pytest.raises(InversionError, match="unknown observable"):
            TensionLikelihood(bad, m)
        with pytest.raises(InversionError, match="BoltModel"):
            TensionLikelihood(object(), m)


class TestPublicTables:
    """The documented names the tracker reads instead of the likelihood's private state."""

    def test_mean_is_the_table_interpolated_in_u(self):
        bolt = FakeBolt()
        lik = TensionLikelihood(bolt, measure(bolt, 20e3))
        assert lik.names == ("frequency_1", "damping_ratio") and lik.u_scale == 45e3
        u = lik.u_nodes
        assert u[0] == 0.0 and u[-1] == 1.0 and np.all(np.diff(u) > 0)
        # Table rows: ln f1 (f1 in Hz) and ln zeta1 of the analytic bolt at N = u^2 u_scale.
        n = u * u * lik.u_scale
        np.testing.assert_allclose(lik.mean_table, np.log(
            [bolt.frequency_hz(n, 1), bolt.damping_ratio(n, 1)]), rtol=1e-14, atol=0.0)
        t = np.array([0.0, 1234.5, 20e3, 44999.0, 45e3])
        expected = [np.interp(np.sqrt(t / 45e3), u, row) for row in lik.mean_table]
        np.testing.assert_array_equal(lik.mean(t), expected)

    def test_tables_are_read_only(self):
        bolt = FakeBolt()
        lik = TensionLikelihood(bolt, measure(bolt, 20e3))
        with pytest.raises(ValueError, match="read-only"):
            lik.mean_table[0, 0] = 0.0
        with pytest.raises(ValueError, match="read-only"):
            lik.u_nodes[0] = 1.0
        with pytest.raises(AttributeError):
            lik.u_scale = 1.0
        assert lik.mean(np.array([20e3]))[0, 0] == pytest.approx(math.log(float(
            bolt.frequency_hz(20e3))), abs=1e-8)  # linear interpolation of the table

    def test_observables_like_chooses_the_same_axes(self):
        bolt = PopulationBolt(population(np.eye(2) * 1e-6, modes=(1, 2)))
        template = TensionLikelihood(bolt, measure(bolt, 10e3), use_damping=False)
        meas = measure(bolt, 30e3, (1, 2, 3))
        full = TensionLikelihood(bolt, meas, use_damping=False)
        light = TensionLikelihood.observables_like(template, meas, use_damping=False)
        assert light.names == full.names == ("frequency_1", "frequency_2")
        np.testing.assert_array_equal(light.z, full.z)
        np.testing.assert_array_equal(light.meas_var, full.meas_var)
        assert light.pop_index == full.pop_index and light.flags == full.flags
        assert [c for c, _ in light.flags] == ["mode_not_calibrated"]
        forced = TensionLikelihood.observables_like(template, meas, use_damping=False,
                                                    force_higher_modes=True)
        assert forced.names == ("frequency_1", "frequency_2", "frequency_3")
        assert [c for c, _ in forced.flags] == ["forced_mode"]
        with pytest.raises(InversionError, match="no mode is covered by the bolt model"):
            TensionLikelihood.observables_like(template, [ModalMeasurement(
                mode=9, frequency_hz=3e4, frequency_std_hz=1.0)])


def one_mode_population(n_bolts, between=4e-6, default=False):
    grid = np.linspace(0.0, 45.0, 9)
    return Population(n_bolts=n_bolts, modes=(1,), observables=("ln_f1",), tension_kN=grid,
                      between_bolt_cov=np.full((9, 1, 1), between),
                      mean_cov=np.zeros((9, 1, 1)), tap_std=np.array([1e-6]),
                      default_between_bolt=default, method="test")


class TestPopulationPredictive:
    def test_few_bolts_give_a_wider_heavier_t(self):
        pred = population_predictive(one_mode_population(5))
        assert pred.dof == 4.0 and pred.between_scale == pytest.approx(1.2)
        # The likelihood is then exactly t_4 with scale Sigma (n+1)/n (+ tap, measurement):
        # its 90 % interval is t_4's, 1.30 x the Gaussian's for the same Sigma.
        bolt = PopulationBolt(one_mode_population(5))
        m = measure(bolt, 20e3)[0]
        lik = TensionLikelihood(bolt, m, use_damping=False)
        assert lik.dof == 4.0 and lik.c2 == pytest.approx(1.0)
        s2 = 4e-6 * 1.2 + 1e-12 + (F_STD_HZ / m.frequency_hz) ** 2
        n = np.array([19e3, 20e3, 22e3])
        e = math.log(m.frequency_hz) - np.log(bolt.frequency_hz(n))
        expected = stats.t.logpdf(e / math.sqrt(s2), 4.0) - 0.5 * math.log(s2)
        np.testing.assert_allclose(lik.log_likelihood(n), expected, rtol=1e-6)

    def test_many_bolts_keep_the_gaussian_interval(self):
        pred = population_predictive(one_mode_population(400))
        assert pred.between_scale == pytest.approx(401 / 400)
        bolt = PopulationBolt(one_mode_population(400))
        lik = TensionLikelihood(bolt, measure(bolt, 20e3), use_damping=False)
        assert lik.dof == DEFAULT_DOF
        half = math.sqrt(lik.c2) * stats.t.ppf(0.95, lik.dof)
        assert half == pytest.approx(stats.t.ppf(0.95, 399), rel=1e-9)
        assert half == pytest.approx(stats.norm.ppf(0.95), rel=0.01)

    def test_edge_cases(self):
        assert population_predictive(None).dof == math.inf
        one = population_predictive(one_mode_population(1))
        assert one.dof == math.inf and one.between_scale == 1.0
        default = population_predictive(one_mode_population(3, default=True))
        assert default.dof == math.inf  # the tolerance default is taken as it is
        two = population_predictive(one_mode_population(2))
        assert two.dof == 2.0 and two.between_scale == 1.5  # t_1 floored at t_2


class TestAsMeasurements:
    def test_single_and_sequence(self):
        m = ModalMeasurement(frequency_hz=500.0, frequency_std_hz=0.1)
        assert as_measurements(m) == (m,)
        assert as_measurements([m]) == (m,)
        assert as_measurements([], allow_empty=True) == ()

    def test_errors(self):
        m = ModalMeasurement(frequency_hz=500.0, frequency_std_hz=0.1)
        with pytest.raises(InversionError, match="at least one"):
            as_measurements([])
        with pytest.raises(InversionError, match="repeated mode"):
            as_measurements([m, m])
        with pytest.raises(InversionError, match="ModalMeasurement"):
            as_measurements([1.0])
        with pytest.raises(InversionError, match="sequence"):
            as_measurements(3.0)
