"""Tests of calibration.spread_posterior: the posterior mean of the bolt-to-bolt covariance.

Known answers: the Woodbury form against the dense Gaussian density, and the posterior mean
of a random-intercept variance against one-dimensional quadrature (the sampler recovers a
known posterior, as emcee's own tests do).
"""

import numpy as np
import pytest

from calibration.spread_posterior import (
    SpreadPosterior,
    _cholesky_factors,
    log_likelihood,
    sample_spread,
)

#: Monte Carlo tolerance of a posterior mean of sigma^2 (about 500 independent draws).
MEAN_RTOL = 0.08


def _random_intercepts(rng, n_bolts, cells, sigma, tap):
    """Sufficient statistics (A, b) of bolts with one random intercept of std ``sigma``
    over ``cells`` taps of std ``tap`` each (log units), and the residuals."""
    delta = rng.normal(0.0, sigma, n_bolts)
    r = delta[:, None] + rng.normal(0.0, tap, (n_bolts, cells))
    a = np.full((n_bolts, 1, 1), cells / tap**2)
    b = (r.sum(axis=1) / tap**2)[:, None]
    return a, b, r


def _quadrature_mean_var(a, b, prior_scale):
    """E[sigma^2 | data] of the random-intercept model with a half-normal prior, by
    quadrature on a fine grid of sigma."""
    s = np.linspace(1e-6, 6 * prior_scale, 200001)
    aa, bb = a[:, 0, 0][:, None], b[:, 0][:, None]
    m = 1.0 + s[None] ** 2 * aa
    ll = -0.5 * np.sum(np.log(m) - s[None] ** 2 * bb**2 / m, axis=0)
    lp = ll - 0.5 * (s / prior_scale) ** 2
    w = np.exp(lp - lp.max())
    return float(np.sum(w * s**2) / np.sum(w))


class TestLogLikelihood:
    def test_matches_dense_gaussian_up_to_a_constant(self):
        rng = np.random.default_rng(3)
        n_bolts, cells, q = 4, 30, 5
        z = rng.normal(size=(n_bolts, cells, q))
        d = rng.uniform(0.5, 2.0, (n_bolts, cells))
        r = rng.normal(size=(n_bolts, cells))
        a = np.einsum("bcq,bc,bcr->bqr", z, 1 / d, z)
        b = np.einsum("bcq,bc,bc->bq", z, 1 / d, r)
        sigma = rng.uniform(0.1, 1.0, (3, q))
        rho = np.array([0.3, -0.6, 0.9])
        chol = _cholesky_factors(sigma, rho, (1, 3))
        dense = []
        for w in range(3):
            cov = chol[w] @ chol[w].T
            assert cov[1, 3] == pytest.approx(rho[w] * sigma[w, 1] * sigma[w, 3])
            total = 0.0
            for k in range(n_bolts):
                v = z[k] @ cov @ z[k].T + np.diag(d[k])
                total -= 0.5 * (np.linalg.slogdet(v)[1] + r[k] @ np.linalg.solve(v, r[k]))
            dense.append(total)
        diff = log_likelihood(a, b, chol) - np.array(dense)
        assert np.ptp(diff) < 1e-8 * np.max(np.abs(dense))

    def test_zero_spread_is_the_constant(self):
        a = np.ones((2, 3, 3))
        b = np.ones((2, 3))
        assert log_likelihood(a, b, np.zeros((1, 3, 3)))[0] == pytest.approx(0.0)

    def test_bad_shapes(self):
        with pytest.raises(ValueError, match="a must have shape"):
            log_likelihood(np.ones((2, 3)), np.ones((2, 3)), np.zeros((1, 3, 3)))
        with pytest.raises(ValueError, match="b must have shape"):
            log_likelihood(np.ones((2, 3, 3)), np.ones((2, 2)), np.zeros((1, 3, 3)))
        with pytest.raises(ValueError, match="chol must have shape"):
            log_likelihood(np.ones((2, 3, 3)), np.ones((2, 3)), np.zeros((1, 2, 2)))


class TestSampleSpread:
    @pytest.mark.parametrize("n_bolts, sigma", [(5, 0.1), (5, 0.0), (40, 0.1)])
    def test_recovers_the_quadrature_posterior_mean(self, n_bolts, sigma):
        rng = np.random.default_rng(20261216 + n_bolts)
        tap, prior = 0.05, 0.3
        a, b, _ = _random_intercepts(rng, n_bolts, 16, sigma, tap)
        res = sample_spread(a, b, sigma_map=[sigma], prior_scale=[prior],
                            rng=np.random.default_rng(1), effects=("intercept",))
        expected = _quadrature_mean_var(a, b, prior)
        assert res.cov_mean[0, 0] == pytest.approx(expected, rel=MEAN_RTOL)
        assert res.acceptance > 0.2

    def test_few_bolts_spread_exceeds_the_most_likely(self):
        # Five bolts: the maximum-likelihood variance is biased low, and the posterior mean
        # of sigma^2 lies above it (the predictive of a new bolt holds Sigma's uncertainty).
        rng = np.random.default_rng(7)
        tap, sigma = 0.02, 0.1
        a, b, r = _random_intercepts(rng, 5, 16, sigma, tap)
        s = np.linspace(1e-6, 1.0, 100001)
        m = 1 + s[None] ** 2 * a[:, 0, 0][:, None]
        ll = -0.5 * np.sum(np.log(m) - s[None] ** 2 * b[:, 0][:, None] ** 2 / m, axis=0)
        s_ml = s[np.argmax(ll)]
        res = sample_spread(a, b, sigma_map=[s_ml], prior_scale=[0.3],
                            rng=np.random.default_rng(2))
        assert res.sigma_mean[0] > 1.15 * s_ml
        assert res.sigma_map[0] == pytest.approx(s_ml)

    def test_many_bolts_approach_the_truth(self):
        rng = np.random.default_rng(11)
        a, b, _ = _random_intercepts(rng, 400, 8, 0.1, 0.05)
        res = sample_spread(a, b, sigma_map=[0.1], prior_scale=[0.3],
                            rng=np.random.default_rng(3), steps=600)
        assert res.sigma_mean[0] == pytest.approx(0.1, rel=0.1)

    def test_correlated_pair_is_recovered(self):
        # Two effects with correlation -0.8 on 200 bolts, each effect seen alone in its own
        # cells: the posterior mean of the covariance holds the correlation.
        rng = np.random.default_rng(5)
        n, cells, tap = 200, 10, 0.05
        cov = np.array([[0.01, -0.008], [-0.008, 0.01]])
        delta = rng.multivariate_normal(np.zeros(2), cov, n)
        z = np.zeros((n, 2 * cells, 2))
        z[:, :cells, 0] = 1.0
        z[:, cells:, 1] = 1.0
        r = np.einsum("bcq,bq->bc", z, delta) + rng.normal(0, tap, (n, 2 * cells))
        a = np.einsum("bcq,bcr->bqr", z, z) / tap**2
        b = np.einsum("bcq,bc->bq", z, r) / tap**2
        res = sample_spread(a, b, sigma_map=[0.1, 0.1], prior_scale=[0.3, 0.3], pair=(0, 1),
                            rho_map=-0.5, rng=np.random.default_rng(4), steps=800)
        c = res.cov_mean
        assert c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]) == pytest.approx(-0.8, abs=0.07)

    def test_fixed_effects_keep_their_std(self):
        # Two independent intercepts; the second is held at 0.02: the first is sampled as
        # if alone (same posterior mean as the one-effect quadrature).
        rng = np.random.default_rng(13)
        a1, b1, _ = _random_intercepts(rng, 5, 16, 0.1, 0.05)
        a = np.zeros((5, 2, 2))
        a[:, 0, 0], a[:, 1, 1] = a1[:, 0, 0], 10.0
        b = np.zeros((5, 2))
        b[:, 0] = b1[:, 0]
        res = sample_spread(a, b, sigma_map=[0.1, 0.02], prior_scale=[0.3, 0.3],
                            fixed=[False, True], rng=np.random.default_rng(6))
        assert res.cov_mean[1, 1] == pytest.approx(0.02**2)
        assert res.cov_mean[0, 0] == pytest.approx(_quadrature_mean_var(a1, b1, 0.3),
                                                   rel=MEAN_RTOL)

    def test_same_seed_same_result(self):
        rng = np.random.default_rng(9)
        a, b, _ = _random_intercepts(rng, 5, 16, 0.1, 0.05)
        kw = dict(sigma_map=[0.1], prior_scale=[0.3], steps=100)
        one = sample_spread(a, b, rng=np.random.default_rng(8), **kw)
        two = sample_spread(a, b, rng=np.random.default_rng(8), **kw)
        np.testing.assert_array_equal(one.cov_mean, two.cov_mean)

    def test_result_tables(self):
        rng = np.random.default_rng(9)
        a, b, _ = _random_intercepts(rng, 5, 16, 0.1, 0.05)
        res = sample_spread(a, b, sigma_map=[0.1], prior_scale=[0.3], steps=100,
                            rng=np.random.default_rng(1), effects=("intercept",))
        assert isinstance(res, SpreadPosterior)
        df = res.to_pandas()
        assert list(df.columns) == ["effect", "std_most_likely", "std_posterior_mean",
                                    "prior_scale"]
        assert df.loc[0, "std_posterior_mean"] == pytest.approx(res.sigma_mean[0])
        d = res.to_dict()
        assert d["draws"] == 32 * 50 and d["effects"] == ["intercept"]

    @pytest.mark.parametrize("kwargs, match", [
        (dict(sigma_map=[0.1, 0.1]), "sigma_map must hold 1"),
        (dict(sigma_map=[-0.1]), "sigma_map must hold 1"),
        (dict(prior_scale=[0.0]), "prior_scale must hold 1"),
        (dict(walkers=3), "walkers must be at least 4"),
        (dict(steps=5), "steps must be at least 20"),
        (dict(pair=(0, 0)), "pair must be two distinct"),
        (dict(fixed=[True]), "nothing to sample"),
        (dict(fixed=[True, False]), "fixed must hold 1"),
    ])
    def test_bad_arguments(self, kwargs, match):
        a, b = np.ones((2, 1, 1)), np.ones((2, 1))
        args = dict(sigma_map=[0.1], prior_scale=[0.3], rng=np.random.default_rng(0))
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            sample_spread(a, b, **args)
