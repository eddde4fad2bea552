"""Tests of estimator.inference.inversion: grid and emcee posteriors, flags, coverage."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from fakes import RANGE_N, FakeBolt
from scipy import stats

from estimator.exceptions import InversionError
from estimator.inference.inversion import (
    ModalMeasurement,
    TensionPosterior,
    estimate_tension,
    grid_posterior,
    log_posterior_function,
)
from estimator.inference.likelihood import DEFAULT_DOF, t_scale2
from estimator.model.config import Population

F_STD_HZ = 0.2  # identification std of the synthetic frequencies
ZETA_REL_STD = 0.05  # identification std of zeta, relative


class BimodalBolt(FakeBolt):
    """f(N) with a minimum at mid-range: two tensions give the same frequency."""

    def frequency_hz(self, tension_N, mode=1):
        n = np.asarray(tension_N, dtype=float)
        return self.f0 * mode ** 2 * (1 + ((n - 22.5e3) / 30e3) ** 2)


def exact_measurement(bolt, tension_N, mode=1, *, f_std=F_STD_HZ, damping=True, scale=1.0):
    zeta = float(bolt.damping_ratio(tension_N, mode))
    return ModalMeasurement(
        frequency_hz=scale * float(bolt.frequency_hz(tension_N, mode)), frequency_std_hz=f_std,
        damping_ratio=zeta if damping else None,
        damping_ratio_std=ZETA_REL_STD * zeta if damping else None, mode=mode)


def synthetic_measurement(bolt, tension_N, rng, mode=1):
    """Draw f and zeta with the model discrepancy equal to the calibration scatter."""
    e = rng.standard_normal(4)
    f_model = float(bolt.frequency_hz(tension_N, mode))
    f = f_model * (1 + bolt.rel * e[0]) + F_STD_HZ * e[1]
    zeta = float(bolt.damping_ratio(tension_N, mode))
    zeta_meas = zeta * math.exp(bolt.lnstd * e[2] + ZETA_REL_STD * e[3])
    return ModalMeasurement(frequency_hz=f, frequency_std_hz=F_STD_HZ, damping_ratio=zeta_meas,
                            damping_ratio_std=ZETA_REL_STD * zeta_meas, mode=mode)


def population_from_cov(cov, names=None, tap=1e-6):
    """A Population with the same between-bolt covariance (log units) at every tension."""
    d = cov.shape[0]
    grid = np.linspace(0.0, 45.0, 9)
    return Population(n_bolts=10, modes=tuple(range(1, d + 1)),
                      observables=names or tuple(f"ln_f{k}" for k in range(1, d + 1)),
                      tension_kN=grid, between_bolt_cov=np.repeat(cov[None], grid.size, 0),
                      mean_cov=np.zeros((grid.size, d, d)), tap_std=np.full(d, tap),
                      method="test")


def diagonal_population(stds):
    return population_from_cov(np.diag(np.square(stds)))


class PopulationBolt(FakeBolt):
    """FakeBolt whose type carries a population section."""

    def __init__(self, population, **kwargs):
        super().__init__(**kwargs)
        self.population = population


@pytest.fixture()
def bolt():
    return FakeBolt()


class TestModalMeasurement:
    def test_fields(self):
        m = ModalMeasurement(frequency_hz=500, frequency_std_hz=0.1, mode=2)
        assert (m.frequency_hz, m.frequency_std_hz, m.damping_ratio, m.mode) == (500.0, 0.1,
                                                                                   None, 2)
        assert m.to_dict()["frequency_hz"] == 500.0

    @pytest.mark.parametrize("kwargs, name", [
        ({"frequency_hz": -1.0, "frequency_std_hz": 0.1}, "frequency_hz"),
        ({"frequency_hz": math.nan, "frequency_std_hz": 0.1}, "frequency_hz"),
        ({"frequency_hz": 400.0, "frequency_std_hz": -0.1}, "frequency_std_hz"),
        ({"frequency_hz": 400.0, "frequency_std_hz": 0.1, "damping_ratio": 0.0}, "damping_ratio"),
        ({"frequency_hz": 400.0, "frequency_std_hz": 0.1, "damping_ratio": 0.01,
          "damping_ratio_std": -1.0}, "damping_ratio_std"),
        ({"frequency_hz": 400.0, "frequency_std_hz": 0.1, "mode": 0}, "mode"),
        ({"frequency_hz": 400.0, "frequency_std_hz": 0.1, "mode": 1.5}, "mode"),
    ])
    def test_bad_values(self, kwargs, name):
        with pytest.raises(InversionError, match=name):
            ModalMeasurement(**kwargs)


class TestGridPosterior:
    def test_linearised_std(self, bolt):
        # Frequency only, small noise: the likelihood is a Student-t in N of scale
        # c sigma (c^2 = t_scale2(dof)), sigma = sigma_f / |df/dN|: its 90 % interval is the
        # Gaussian's +-1.645 sigma, its std sigma sqrt(c^2 dof / (dof - 2)).
        n_true = 20e3
        m = exact_measurement(bolt, n_true, damping=False)
        post = grid_posterior(bolt, m, use_damping=False)
        f = float(bolt.frequency_hz(n_true))
        sigma = math.hypot(F_STD_HZ, bolt.rel * f) / float(bolt.dfrequency_dtension(n_true))
        assert post.method == "grid" and post.converged
        assert post.map_N == pytest.approx(n_true, abs=1e-3 * sigma)
        assert post.median_N == pytest.approx(n_true, abs=0.02 * sigma)
        c2, nu = t_scale2(DEFAULT_DOF), DEFAULT_DOF
        t_std = sigma * math.sqrt(c2 * nu / (nu - 2))
        assert post.std_N == pytest.approx(t_std, rel=0.02)
        assert post.ci90_N[0] == pytest.approx(n_true - 1.6449 * sigma, abs=0.03 * sigma)
        assert post.ci90_N[1] == pytest.approx(n_true + 1.6449 * sigma, abs=0.03 * sigma)
        half68 = math.sqrt(c2) * stats.t.ppf(0.84, nu) * sigma
        assert post.ci68_N[1] - post.ci68_N[0] == pytest.approx(2 * half68, rel=0.02)
        assert post.flags == ()
        assert post.samples_N.size == 2000
        assert np.std(post.samples_N) == pytest.approx(t_std, rel=0.03)

    def test_damping_narrows(self):
        bolt = FakeBolt(lnstd=0.01)  # an informative damping curve
        m = exact_measurement(bolt, 10e3)
        with_d = grid_posterior(bolt, m, use_damping=True)
        without = grid_posterior(bolt, m, use_damping=False)
        assert with_d.std_N < without.std_N

    def test_higher_mode_left_out_without_population(self, bolt):
        m1 = exact_measurement(bolt, 25e3, 1, damping=False)
        m2 = exact_measurement(bolt, 25e3, 2, damping=False)
        one = grid_posterior(bolt, [m1], use_damping=False)
        both = grid_posterior(bolt, [m1, m2], use_damping=False)
        assert "mode_not_calibrated" in both.flags and both.observables == ("frequency_1",)
        assert both.median_N == pytest.approx(one.median_N, rel=1e-12)

    def test_forced_higher_mode_is_wide_and_marked(self, bolt):
        m1 = exact_measurement(bolt, 25e3, 1, damping=False)
        m2 = exact_measurement(bolt, 25e3, 2, damping=False)
        one = grid_posterior(bolt, [m1], use_damping=False)
        forced = grid_posterior(bolt, [m1, m2], use_damping=False, force_higher_modes=True)
        assert "forced_mode" in forced.flags
        assert forced.observables == ("frequency_1", "frequency_2")
        # 5 % on ln f2 (sigma_N ~ 26 kN) against 0.11 % on ln f1: mode 2 carries almost no
        # information. (A second observable that fits exactly still narrows a multivariate t
        # by its extra degree of freedom, sqrt(dof / (dof + 1)) ~ 0.91, hence 0.8.)
        width = np.diff(one.ci90_N)[0]
        assert 0.8 * width < np.diff(forced.ci90_N)[0] <= 1.02 * width

    def test_higher_mode_joint_likelihood_with_population(self, bolt):
        # An independent (diagonal) population: the precisions of the two modes add.
        m1 = exact_measurement(bolt, 25e3, 1, damping=False)
        m2 = exact_measurement(bolt, 25e3, 2, damping=False)
        pop = diagonal_population([bolt.rel, bolt.rel])
        pbolt = PopulationBolt(pop)
        one = grid_posterior(pbolt, [m1], use_damping=False)
        both = grid_posterior(pbolt, [m1, m2], use_damping=False)
        two = grid_posterior(pbolt, [m2], use_damping=False)
        assert both.observables == ("frequency_1", "frequency_2")
        w1, w2, w12 = (np.diff(p.ci90_N)[0] for p in (one, two, both))
        # Gaussian: precisions add. The 2-D t of exact data is ~9 % narrower (one more dof).
        assert w12 == pytest.approx((w1 ** -2 + w2 ** -2) ** -0.5, rel=0.15)
        assert w12 < min(w1, w2)
        assert both.median_N == pytest.approx(25e3, abs=0.05 * both.std_N)

    def test_common_mode_population_uses_the_ratio(self, bolt):
        # Fully common-mode spread of 1 % in ln f: mode 1 alone is 1 % uncertain, but a
        # common offset cancels in f2 / f1. Truth at 25 kN, this bolt 1 % stiffer.
        s = 0.01
        pop = population_from_cov(np.full((2, 2), s * s) + np.diag([1e-10, 1e-10]))
        pbolt = PopulationBolt(pop)
        m1 = exact_measurement(bolt, 25e3, 1, damping=False, scale=1.01)
        m2 = exact_measurement(bolt, 25e3, 2, damping=False, scale=1.01)
        one = grid_posterior(pbolt, [m1], use_damping=False)
        both = grid_posterior(pbolt, [m1, m2], use_damping=False)
        assert both.std_N < 0.5 * one.std_N
        assert both.ci90_N[0] < 25e3 < both.ci90_N[1]
        assert abs(both.median_N - 25e3) < abs(one.median_N - 25e3)

    def test_uncovered_mode_flagged(self, bolt):
        m1 = exact_measurement(bolt, 25e3, 1)
        m4 = ModalMeasurement(frequency_hz=7000.0, frequency_std_hz=1.0, mode=4)
        post = grid_posterior(bolt, [m1, m4])
        assert "mode_ignored" in post.flags
        assert "mode 4" in post.warnings[post.flags.index("mode_ignored")]
        assert post.median_N == pytest.approx(grid_posterior(bolt, m1).median_N, rel=1e-9)

    def test_gaussian_prior_with_flat_likelihood(self, bolt):
        # A useless measurement: the posterior is the (truncated) prior itself.
        m = ModalMeasurement(frequency_hz=450.0, frequency_std_hz=1e5)
        post = grid_posterior(bolt, m, prior=(20e3, 3e3), use_damping=False)
        assert post.mean_N == pytest.approx(20e3, rel=1e-3)
        assert post.std_N == pytest.approx(3e3, rel=1e-3)
        assert "flat" in post.flags  # the data add nothing to the prior

    def test_callable_prior_equals_tuple_prior(self, bolt):
        m = exact_measurement(bolt, 12e3)
        a = grid_posterior(bolt, m, prior=(15e3, 4e3))
        b = grid_posterior(bolt, m, prior=lambda n: -0.5 * ((n - 15e3) / 4e3) ** 2)
        assert a.median_N == pytest.approx(b.median_N, rel=1e-12)
        assert a.std_N == pytest.approx(b.std_N, rel=1e-12)

    def test_edge_flag(self, bolt):
        post = grid_posterior(bolt, exact_measurement(bolt, 44.9e3))
        assert "edge" in post.flags
        assert "upper edge" in post.warnings[post.flags.index("edge")]
        assert post.ci90_N[1] <= RANGE_N[1]

    def test_unreachable_frequency_flag(self, bolt):
        m = ModalMeasurement(frequency_hz=380.0, frequency_std_hz=0.2)  # model min is 400 Hz
        post = grid_posterior(bolt, m, use_damping=False)
        assert "unreachable" in post.flags and "edge" in post.flags
        msg = post.warnings[post.flags.index("unreachable")]
        assert "380.00 Hz" in msg and "below" in msg

    def test_outside_range_but_reachable(self, bolt):
        # 0.5 Hz below the model's minimum: within 4 sigma, flagged but not unreachable.
        m = ModalMeasurement(frequency_hz=399.5, frequency_std_hz=0.2)
        post = grid_posterior(bolt, m, use_damping=False)
        assert "outside_range" in post.flags and "unreachable" not in post.flags

    def test_flat_flag(self, bolt):
        m = ModalMeasurement(frequency_hz=460.0, frequency_std_hz=200.0)
        post = grid_posterior(bolt, m, use_damping=False)
        assert "flat" in post.flags
        assert post.std_N > 0.5 * (RANGE_N[1] - RANGE_N[0]) / math.sqrt(12)

    def test_multimodal_flag(self):
        bolt = BimodalBolt()
        m = ModalMeasurement(frequency_hz=float(bolt.frequency_hz(10e3)), frequency_std_hz=0.2)
        post = grid_posterior(bolt, m, use_damping=False)
        assert "multimodal" in post.flags and "flat" not in post.flags
        msg = post.warnings[post.flags.index("multimodal")]
        locs = [float(x) for x in re.findall(r"([0-9.]+) kN \(", msg)]
        assert locs == pytest.approx([10.0, 35.0], abs=0.03)

    def test_unimodal_not_multimodal(self, bolt):
        for n in (5e3, 20e3, 40e3):
            assert "multimodal" not in grid_posterior(bolt, exact_measurement(bolt, n)).flags

    def test_bad_arguments(self, bolt):
        m = exact_measurement(bolt, 20e3)
        with pytest.raises(InversionError, match="measurements"):
            grid_posterior(bolt, [])
        with pytest.raises(InversionError, match="measurements"):
            grid_posterior(bolt, [m, "x"])
        with pytest.raises(InversionError, match="repeated mode"):
            grid_posterior(bolt, [m, m])
        with pytest.raises(InversionError, match="n_grid"):
            grid_posterior(bolt, m, n_grid=10)
        with pytest.raises(InversionError, match="prior"):
            grid_posterior(bolt, m, prior="uniform")
        with pytest.raises(InversionError, match="prior std_N"):
            grid_posterior(bolt, m, prior=(1e3, -1.0))
        with pytest.raises(InversionError, match="prior"):
            grid_posterior(bolt, m, prior=lambda n: np.full(np.shape(n), -np.inf))
        with pytest.raises(InversionError, match="bolt"):
            grid_posterior(object(), m)
        with pytest.raises(InversionError, match="no mode is covered"):
            grid_posterior(bolt, ModalMeasurement(frequency_hz=1e4, frequency_std_hz=1, mode=5))
        assert issubclass(InversionError, ValueError)

    def test_log_posterior_function(self, bolt):
        lp = log_posterior_function(bolt, exact_measurement(bolt, 20e3))
        vals = lp(np.array([-1.0, 20e3, 30e3, 46e3]))
        assert vals[0] == -np.inf and vals[3] == -np.inf
        assert vals[1] > vals[2]


class TestEstimateTension:
    @pytest.mark.parametrize("n_true", [1.5e3, 20e3])
    def test_emcee_agrees_with_grid(self, bolt, n_true):
        m = exact_measurement(bolt, n_true)
        grid = estimate_tension(bolt, m, method="grid")
        mc = estimate_tension(bolt, m, rng=np.random.default_rng(42))
        assert mc.method == "emcee" and mc.converged and mc.flags == ()
        assert mc.chain_length >= 50 * mc.tau
        assert 0.2 <= mc.acceptance <= 0.5
        ess = mc.n_walkers * mc.chain_length / mc.tau
        s = grid.std_N
        k = 4.0  # Monte Carlo standard errors allowed
        assert abs(mc.mean_N - grid.mean_N) < k * s / math.sqrt(ess)
        assert abs(mc.median_N - grid.median_N) < k * 1.2533 * s / math.sqrt(ess)
        # The Student-t posterior has heavy tails: its sample std converges slowly (the
        # Gaussian standard error s / sqrt(2 ess) does not apply); 15 % is allowed.
        assert abs(mc.std_N - grid.std_N) < 0.15 * s
        for lo_hi in (0, 1):
            # quantile s.e. sqrt(p(1-p)/ess)/pdf(q); 2.11 s/sqrt(ess) for p = 0.05 (Gaussian)
            assert abs(mc.ci90_N[lo_hi] - grid.ci90_N[lo_hi]) < k * 2.11 * s / math.sqrt(ess)
        assert mc.map_N == grid.map_N

    def test_reproducible_with_seed(self, bolt):
        m = exact_measurement(bolt, 20e3)
        a = estimate_tension(bolt, m, rng=np.random.default_rng(7))
        b = estimate_tension(bolt, m, rng=np.random.default_rng(7))
        np.testing.assert_array_equal(a.samples_N, b.samples_N)

    def test_not_converged_is_flagged(self, bolt):
        m = exact_measurement(bolt, 20e3)
        post = estimate_tension(bolt, m, rng=np.random.default_rng(1), chunk_steps=10,
                                max_steps=20)
        assert not post.converged
        assert "not_converged" in post.flags
        assert "autocorrelation" in post.warnings[post.flags.index("not_converged")]

    def test_acceptance_outside_range_is_flagged(self, bolt):
        import emcee

        m = exact_measurement(bolt, 20e3)
        # The default stretch move accepts ~80 % of proposals on this 1-D posterior.
        # 200 steps measure the acceptance well (6400 proposals); the run need not converge.
        post = estimate_tension(bolt, m, rng=np.random.default_rng(1),
                                moves=emcee.moves.StretchMove(), max_steps=200)
        assert post.acceptance > 0.5
        assert "acceptance" in post.flags and not post.converged

    def test_emcee_flags_match_grid(self, bolt):
        m = ModalMeasurement(frequency_hz=380.0, frequency_std_hz=0.2)
        post = estimate_tension(bolt, m, rng=np.random.default_rng(3), use_damping=False)
        assert {"unreachable", "edge"} <= set(post.flags)

    def test_bad_arguments(self, bolt):
        m = exact_measurement(bolt, 20e3)
        rng = np.random.default_rng(0)
        with pytest.raises(InversionError, match="method"):
            estimate_tension(bolt, m, rng=rng, method="mcmc")
        with pytest.raises(InversionError, match="rng"):
            estimate_tension(bolt, m, rng=None)
        with pytest.raises(InversionError, match="rng"):
            estimate_tension(bolt, m, rng=42)
        with pytest.raises(InversionError, match="n_walkers"):
            estimate_tension(bolt, m, rng=rng, n_walkers=3)
        with pytest.raises(InversionError, match="n_walkers"):
            estimate_tension(bolt, m, rng=rng, n_walkers=7)
        with pytest.raises(InversionError, match="max_steps"):
            estimate_tension(bolt, m, rng=rng, max_steps=0)
        with pytest.raises(InversionError, match="tau_factor"):
            estimate_tension(bolt, m, rng=rng, tau_factor=-1)


class TestTensionPosteriorOutput:
    def test_to_dict_in_kN(self, bolt):
        post = grid_posterior(bolt, exact_measurement(bolt, 20e3))
        d = post.to_dict()
        t = d["tension_kN"]
        assert set(t) == {"median", "mean", "std", "ci90", "ci68", "map"}
        assert t["median"] == pytest.approx(post.median_N / 1e3)
        assert t["ci90"] == pytest.approx([post.ci90_N[0] / 1e3, post.ci90_N[1] / 1e3])
        assert d["method"] == "grid" and d["flags"] == [] and d["tau"] is None
        import json

        json.dumps(d)

    def test_to_pandas(self, bolt):
        post = grid_posterior(bolt, exact_measurement(bolt, 20e3))
        s = post.to_pandas()
        assert s["tension_kN_median"] == pytest.approx(post.median_N / 1e3)
        assert s["tension_kN_ci90_high"] == pytest.approx(post.ci90_N[1] / 1e3)
        assert isinstance(post, TensionPosterior)


@pytest.mark.slow  # Monte Carlo over hundreds of synthetic measurements
class TestCoverage:
    """Simulation-based calibration: truths from the prior, data from the generative model."""

    N_TRIALS = 400

    def test_grid_coverage(self, bolt):
        rng = np.random.default_rng(20240501)
        truths = rng.uniform(*RANGE_N, self.N_TRIALS)
        in90 = in68 = 0
        err2, var = [], []
        for n_true in truths:
            # 401 nodes over the mass put the 5 % and 95 % quantiles within ~1e-3 posterior
            # std of the 2001-node grid: far below what 400 trials resolve in coverage.
            post = grid_posterior(bolt, synthetic_measurement(bolt, n_true, rng), n_samples=10,
                                  n_grid=401)
            in90 += post.ci90_N[0] <= n_true <= post.ci90_N[1]
            in68 += post.ci68_N[0] <= n_true <= post.ci68_N[1]
            err2.append((post.median_N - n_true) ** 2)
            var.append(post.std_N ** 2)
        cov90, cov68 = in90 / self.N_TRIALS, in68 / self.N_TRIALS
        assert 0.85 <= cov90 <= 0.95, cov90
        assert 0.62 <= cov68 <= 0.74, cov68
        # Honest uncertainty: the RMSE matches the typical posterior std.
        rmse = math.sqrt(np.mean(err2))
        assert rmse == pytest.approx(math.sqrt(np.mean(var)), rel=0.15)

    def test_emcee_coverage_small(self, bolt):
        rng = np.random.default_rng(99)
        n = 40
        inside = 0
        for n_true in rng.uniform(2e3, 43e3, n):
            post = estimate_tension(bolt, synthetic_measurement(bolt, n_true, rng), rng=rng)
            inside += post.ci90_N[0] <= n_true <= post.ci90_N[1]
        # 40 trials: binomial s.d. 4.7 %; accept 75-100 %.
        assert inside / n >= 0.75


def _real_bolt():
    try:
        import estimator

        bolt = estimator.load_bolt("M12x260")
        bolt.surrogate()
        return bolt
    except ImportError as err:  # the forward model lands in stages (bolt, then surrogate)
        pytest.skip(f"real bolt model not available yet: {err}")


class TestRealBolt:
    def test_round_trip(self):
        bolt = _real_bolt()
        n_true = 20e3
        f = float(np.ravel(bolt.frequency_hz(n_true))[0])
        zeta = float(np.ravel(bolt.damping_ratio(n_true))[0])
        m = ModalMeasurement(frequency_hz=f, frequency_std_hz=0.05, damping_ratio=zeta,
                             damping_ratio_std=0.05 * zeta)
        grid = estimate_tension(bolt, m, method="grid")
        mc = estimate_tension(bolt, m, rng=np.random.default_rng(5))
        assert grid.ci90_N[0] < n_true < grid.ci90_N[1]
        assert mc.converged
        assert abs(mc.median_N - grid.median_N) < 0.1 * grid.std_N + 4 * 1.2533 * grid.std_N / (
            math.sqrt(mc.n_walkers * mc.chain_length / mc.tau))


#: 90 % coverage of the shipped types on bolts of their physical population (300 taps per type
#: and observable set, seed 20261216, measured 2026-12-21): M12x260 mode 1 98.7 %, modes 1-3
#: 95.3 %; M12x140 (recalibrated) 89.3 % and 90.7 %. By step of the tightening path (about
#: 1.3, 5, 10 ... 35 kN) modes 1-3 cover 70 % and 93 % (M12x260), 83 % and 83 % (M12x140) at
#: the first two steps, where mode 1 alone covers 100 % and 100 %, 97 % and 90 %; the
#: signal pipeline's higher-mode gate closes that gap (test_higher_mode_gate_keeps_low_
#: tension_honest). These figures are without the gate.
PHYSICAL_COVERAGE90 = (0.85, 0.99)


@pytest.mark.slow
class TestShippedTypesOnPhysicalBolts:
    """Bolts the calibration never saw, made under a structure the likelihood does not assume
    (30 bolts of the type's physical population, 10 taps each along a tightening path)."""

    @pytest.mark.parametrize("n_modes", [1, 3])
    @pytest.mark.parametrize("name", ["M12x260", "M12x140"])
    def test_coverage90(self, name, n_modes):
        import estimator
        from estimator.sim.bolt_sequences import step_coverage90

        hit, _ = step_coverage90(estimator.load_bolt(name), 30,
                                 rng=np.random.default_rng(20261216), n_modes=n_modes)
        assert hit.shape == (30, 10)
        lo, hi = PHYSICAL_COVERAGE90
        assert lo <= hit.mean() <= hi, (name, n_modes, hit.mean(), hit.mean(axis=0))

    #: name: (its gate kN, first-two-step coverage of modes 1-3 without the gate at most,
    #: with it at least), the gate applied to the mode-1 posterior's lower 90 % bound
    #: (higher_modes_join). Measured: M12x140 (gate from calibrate-bolt --cross-validate)
    #: 83.3 % -> 95.0 % (93.3 % with the gate on the mode-1 median; mode 1 alone 93.3 %);
    #: M12x260 (gate from the fold fits of the code that made it,
    #: scripts/cross_validate_at_commit.py) 81.7 % -> 98.3 % (mode 1 alone 100 %).
    GATES = {"M12x140": (6.88, 0.85, 0.93), "M12x260": (2.85, 0.85, 0.95)}

    @pytest.mark.parametrize("name", sorted(GATES))
    def test_higher_mode_gate_keeps_low_tension_honest(self, name):
        # The first two steps (about 1.3 and 5 kN) of new physical bolts: modes 1-3 are
        # overconfident there; with the pipeline's gate (mode 1 alone below it) they are as
        # honest as mode 1 alone.
        import estimator
        from estimator.sim.bolt_sequences import step_coverage90

        gate_kN, ungated_max, gated_min = self.GATES[name]
        bolt = estimator.load_bolt(name)
        assert bolt.config.population.higher_modes_from_kN == pytest.approx(gate_kN, abs=0.01)
        low = {}
        for gate in (False, True):
            hit, truth = step_coverage90(bolt, 30, rng=np.random.default_rng(20261216),
                                         n_modes=3, gate_higher_modes=gate)
            low[gate] = hit[:, :2].mean()
        assert truth[:, 0].mean() < 2e3 and truth[:, 1].mean() < 6e3
        assert low[False] <= ungated_max < gated_min <= low[True], low
