"""The posterior of a bolt type's bolt-to-bolt spread Sigma, and its mean for a new bolt.

Why
---
The marginal-likelihood fit of :mod:`calibration.population` gives the most likely Sigma.
From a few bolts that point is biased low, and stds of effects the bolts happen to share
collapse to zero: the 5-bolt fit of the shipped M12x260 training set gave ``ln_kn_scale``
0.001 and ``ln_kn_onset`` 0.0006 where the bolts' population has 0.15 (docs/population.md,
"Session 7"). A NEW bolt's offset ``delta ~ N(0, Sigma)`` has, given the training bolts, the
covariance ``E[Sigma | data]`` (law of total covariance), not the most likely Sigma. The
population tables therefore use the posterior mean, and the prediction of a new bolt carries
the uncertainty of the spread itself, not only of the type's mean curves.

Measured on physical-population bolts (300 taps, three test sets, docs/population.md,
"Session 8"): the 5-bolt M12x260 fit, gated, covered the all-mode tension 84 / 84 / 83 %
with the most likely Sigma and 91 / 90 / 91 % with its posterior mean, at a lower RMSE.

Model
-----
The bolts' marginal likelihood of :mod:`calibration.population` with the type's mean curves,
the tap stds, the robust weights and each bolt's linearisation held at the fit: every bolt is
a linear-Gaussian random-effect model ``r_b ~ N(0, Z_b Sigma Z_b^T + D_b)`` over its cells
(residuals r_b, design Z_b, diagonal tap variances D_b). Its sufficient statistics
``A_b = Z_b^T D_b^-1 Z_b`` and ``b_b = Z_b^T D_b^-1 r_b`` (q x q and q) give, with
``Sigma = L L^T`` and ``M_b = I + L^T A_b L`` (Sylvester and Woodbury)::

    -2 ln p(r_b | Sigma) = const + ln det M_b - (L^T b_b)^T M_b^-1 (L^T b_b)

so one evaluation costs a few q x q factorisations, for every walker at once.

Priors: each std ``sigma_q`` half-normal with the scale of the one-bolt default
(``calibration.population.DEFAULT_SIGMA``, from tolerances): with one bolt the posterior is
that documented default; with many bolts the data dominate and ``E[Sigma]`` tends to the
most likely Sigma. The geometric pair's correlation is uniform on (-1, 1). Sampled with emcee
(affine-invariant ensemble) in ``ln sigma`` and ``atanh rho``, Jacobians included.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

__all__ = ["SpreadPosterior", "sample_spread", "log_likelihood", "WALKERS", "STEPS"]

logger = logging.getLogger(__name__)

#: Ensemble size (at least 2 x dimensions + 2) and steps; the first half is burn-in. The
#: integrated autocorrelation time is about 50-60 steps for 10 effects (5 bolts), so the
#: kept half holds about 400 independent draws of Sigma: its mean is known to a few %.
WALKERS, STEPS = 32, 1500
#: Bounds of ln sigma (an effect's std in log units stays within [1e-8, 3]).
_LN_SIGMA_BOUNDS = (math.log(1e-8), math.log(3.0))
#: |rho| of the geometric pair stays below this (as the fit's own bound).
_RHO_BOUND = 0.995


@dataclass
class SpreadPosterior:
    """The posterior of the random-effect covariance Sigma (see the module docstring).

    Attributes
    ----------
    effects : tuple of str
        Random-effect names, the axes of Sigma.
    cov_mean : ndarray, shape (q, q)
        Posterior mean of Sigma, log units squared.
    sigma_map : ndarray, shape (q,)
        The most likely stds (the fit's), log units.
    prior_scale : ndarray, shape (q,)
        Half-normal prior scale of each std, log units.
    draws : int
        Kept draws of Sigma (walkers x kept steps).
    autocorr_steps : float
        Largest integrated autocorrelation time of the chain, steps (NaN: not estimated).
    acceptance : float
        Mean acceptance fraction of the walkers.
    elapsed_s : float
        Wall time, s.
    """

    effects: tuple
    cov_mean: np.ndarray
    sigma_map: np.ndarray
    prior_scale: np.ndarray
    draws: int
    autocorr_steps: float
    acceptance: float
    elapsed_s: float

    @property
    def sigma_mean(self) -> np.ndarray:
        """``sqrt(diag E[Sigma])`` (q,), log units: the std a new bolt's effect has."""
        return np.sqrt(np.maximum(np.diag(self.cov_mean), 0.0))

    def to_pandas(self):
        """One row per effect.

        Returns
        -------
        pandas.DataFrame
            ``effect``, ``std_most_likely``, ``std_posterior_mean``, ``prior_scale`` (log
            units).
        """
        import pandas as pd

        return pd.DataFrame({"effect": list(self.effects), "std_most_likely": self.sigma_map,
                             "std_posterior_mean": self.sigma_mean,
                             "prior_scale": self.prior_scale})

    def to_dict(self) -> dict:
        """Plain data for JSON (log units, steps, s)."""
        return {"effects": list(self.effects),
                "std_most_likely": [float(v) for v in self.sigma_map],
                "std_posterior_mean": [float(v) for v in self.sigma_mean],
                "prior_scale": [float(v) for v in self.prior_scale],
                "draws": int(self.draws),
                "autocorr_steps": (None if not math.isfinite(self.autocorr_steps)
                                   else round(float(self.autocorr_steps), 1)),
                "acceptance": round(float(self.acceptance), 3),
                "elapsed_s": round(float(self.elapsed_s), 2)}


def _as_stats(a, b):
    """Validated sufficient statistics: A (n_bolts, q, q) and b (n_bolts, q)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 3 or a.shape[1] != a.shape[2] or a.shape[0] < 1:
        raise ValueError(f"a must have shape (n_bolts, q, q); got {a.shape}")
    if b.shape != a.shape[:2]:
        raise ValueError(f"b must have shape {a.shape[:2]} (n_bolts, q); got {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("a and b must be finite")
    return a, b


def _cholesky_factors(sigma, rho, pair):
    """L (w, q, q) with ``L L^T = Sigma``: ``diag(sigma) L_R``, L_R the Cholesky factor of
    the correlation (identity except the geometric pair)."""
    w, q = sigma.shape
    lr = np.broadcast_to(np.eye(q), (w, q, q)).copy()
    if pair is not None:
        i, j = sorted(pair)
        lr[:, j, i] = rho
        lr[:, j, j] = np.sqrt(1.0 - rho**2)
    return sigma[:, :, None] * lr


def log_likelihood(a, b, chol) -> np.ndarray:
    """ln p(residuals | Sigma) of linear-Gaussian random-effect bolts, up to a constant.

    Parameters
    ----------
    a : array_like, shape (n_bolts, q, q)
        ``Z_b^T D_b^-1 Z_b`` of each bolt (design in log units per log unit, D the tap
        variances, log units squared).
    b : array_like, shape (n_bolts, q)
        ``Z_b^T D_b^-1 r_b`` (r the residuals, log units).
    chol : array_like, shape (w, q, q)
        Factors L of w covariances ``Sigma = L L^T`` (log units).

    Returns
    -------
    ndarray, shape (w,)
        ``-1/2 sum_b [ln det M_b - c_b^T M_b^-1 c_b]`` with ``M_b = I + L^T A_b L`` and
        ``c_b = L^T b_b`` (the terms of ``ln p`` that depend on Sigma).
    """
    a, b = _as_stats(a, b)
    chol = np.asarray(chol, dtype=float)
    if chol.ndim != 3 or chol.shape[1:] != a.shape[1:]:
        raise ValueError(f"chol must have shape (w, {a.shape[1]}, {a.shape[1]}); got "
                         f"{chol.shape}")
    return _log_likelihood(a, b, chol)


def _log_likelihood(a, b, chol) -> np.ndarray:
    """:func:`log_likelihood` without the checks (the sampler's inner loop)."""
    q = a.shape[1]
    lt = np.swapaxes(chol, 1, 2)  # (w, q, q)
    m = np.eye(q) + (lt[:, None] @ a[None]) @ chol[:, None]  # (w, n_bolts, q, q)
    c = np.einsum("wqi,bi->wbq", lt, b)
    lm = np.linalg.cholesky(m)  # M >= I: always positive definite
    logdet = 2.0 * np.sum(np.log(np.einsum("wbii->wbi", lm)), axis=-1)
    quad = np.einsum("wbq,wbq->wb", c, np.linalg.solve(m, c[..., None])[..., 0])
    return -0.5 * np.sum(logdet - quad, axis=1)


def sample_spread(a, b, *, sigma_map, prior_scale, rng, effects=(), pair=None,
                  rho_map: float = 0.0, fixed=None, walkers: int = WALKERS,
                  steps: int = STEPS) -> SpreadPosterior:
    """Sample the posterior of Sigma and return its mean (see the module docstring).

    Parameters
    ----------
    a, b : array_like
        Sufficient statistics of the bolts, shapes (n_bolts, q, q) and (n_bolts, q) (see
        :func:`log_likelihood`).
    sigma_map : array_like, shape (q,)
        The most likely stds, log units: the chain starts about them (a collapsed std from
        a twentieth of its prior scale).
    prior_scale : array_like, shape (q,)
        Half-normal prior scale of each std, log units (> 0).
    rng : numpy.random.Generator
        Seeds the walkers' start and the sampler.
    effects : sequence of str, optional
        Names of the q effects (for the result).
    pair : tuple of int, optional
        Indices of the correlated pair (the geometric pair); None: Sigma is diagonal.
    rho_map : float
        The pair's most likely correlation (dimensionless), where its walkers start.
    fixed : array_like of bool, shape (q,), optional
        Effects held at ``sigma_map`` (not sampled; not members of ``pair``).
    walkers, steps : int
        Ensemble size and steps (the first half is burn-in).

    Returns
    -------
    SpreadPosterior

    Raises
    ------
    ValueError
        Inconsistent shapes, a non-positive prior scale or too few walkers or steps.
    """
    from estimator.inference.inversion import ensemble_sampler_class

    t0 = time.perf_counter()
    a, b = _as_stats(a, b)
    q = a.shape[1]
    s_map = np.asarray(sigma_map, dtype=float).ravel()
    s0 = np.asarray(prior_scale, dtype=float).ravel()
    if s_map.shape != (q,) or not np.all(np.isfinite(s_map)) or np.any(s_map < 0):
        raise ValueError(f"sigma_map must hold {q} finite stds >= 0; got {s_map.tolist()}")
    if s0.shape != (q,) or not np.all(np.isfinite(s0)) or np.any(s0 <= 0):
        raise ValueError(f"prior_scale must hold {q} finite stds > 0; got {s0.tolist()}")
    if pair is not None and (len(pair) != 2 or pair[0] == pair[1]
                             or not all(0 <= int(i) < q for i in pair)):
        raise ValueError(f"pair must be two distinct indices below {q}; got {pair}")
    held = np.zeros(q, bool) if fixed is None else np.asarray(fixed, dtype=bool).ravel()
    if held.shape != (q,):
        raise ValueError(f"fixed must hold {q} flags; got {held.shape}")
    if pair is not None and held[list(pair)].any():
        raise ValueError("fixed must not hold a member of pair")
    free = np.flatnonzero(~held)
    nf = free.size
    ndim = nf + (pair is not None)
    if ndim < 1:
        raise ValueError("fixed holds every effect: nothing to sample")
    if int(walkers) < 2 * ndim + 2:
        raise ValueError(f"walkers must be at least {2 * ndim + 2} for {ndim} dimensions; "
                         f"got {walkers}")
    if int(steps) < 20:
        raise ValueError(f"steps must be at least 20; got {steps}")
    lo, hi = _LN_SIGMA_BOUNDS
    v_max = math.atanh(_RHO_BOUND)

    def unpack(p):
        sigma = np.broadcast_to(s_map, (p.shape[0], q)).copy()
        sigma[:, free] = np.exp(p[:, :nf])
        rho = np.tanh(p[:, nf]) if pair is not None else None
        return sigma, rho

    def log_prob(p):
        p = np.atleast_2d(p)
        out = np.full(p.shape[0], -np.inf)
        ok = np.all((p[:, :nf] >= lo) & (p[:, :nf] <= hi), axis=1)
        if pair is not None:
            ok &= np.abs(p[:, nf]) <= v_max
        if not np.any(ok):
            return out
        sigma, rho = unpack(p[ok])
        ll = _log_likelihood(a, b, _cholesky_factors(sigma, rho, pair))
        # Half-normal on sigma; in u = ln sigma the Jacobian adds u.
        lp = np.sum(-0.5 * (sigma[:, free] / s0[free]) ** 2 + p[ok][:, :nf], axis=1)
        if pair is not None:  # uniform rho; in v = atanh rho the Jacobian is 1 - rho^2
            lp += np.log1p(-rho**2)
        out[ok] = ll + lp
        return out

    start_u = np.log(np.clip(np.maximum(s_map, 0.05 * s0), math.exp(lo), math.exp(hi)))[free]
    centre = start_u if pair is None else np.append(
        start_u, math.atanh(float(np.clip(rho_map, -0.9, 0.9))))
    p0 = centre + 0.1 * rng.normal(size=(int(walkers), ndim))
    # The tension sampler's emcee class: the same chain, without copying the generator's
    # state at every step.
    sampler = ensemble_sampler_class()(int(walkers), ndim, log_prob, vectorize=True)
    # emcee draws from a legacy RandomState of its own; seed it from our Generator.
    legacy = np.random.RandomState(int(rng.integers(2**31)))  # noqa: NPY002
    sampler.random_state = legacy.get_state()
    sampler.run_mcmc(p0, int(steps), progress=False)
    burn = int(steps) // 2
    chain = sampler.get_chain(discard=burn, flat=True)
    sigma, rho = unpack(chain)
    chol = _cholesky_factors(sigma, rho, pair)
    cov_mean = np.einsum("wij,wkj->ik", chol, chol) / chain.shape[0]
    try:
        tau = float(np.max(sampler.get_autocorr_time(discard=burn, tol=0)))
    except Exception:  # noqa: BLE001 - too short a chain for an estimate: reported as NaN
        tau = math.nan
    if math.isfinite(tau) and (int(steps) - burn) < 10 * tau:
        logger.warning("spread posterior: %d kept steps for an autocorrelation time of %.0f",
                       int(steps) - burn, tau)
    result = SpreadPosterior(
        effects=tuple(effects), cov_mean=0.5 * (cov_mean + cov_mean.T), sigma_map=s_map,
        prior_scale=s0, draws=int(chain.shape[0]), autocorr_steps=tau,
        acceptance=float(np.mean(sampler.acceptance_fraction)),
        elapsed_s=time.perf_counter() - t0)
    logger.info("spread posterior: %d draws in %.1f s (autocorrelation %.0f steps)",
                result.draws, result.elapsed_s, tau)
    return result
