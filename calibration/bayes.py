"""Bayesian calibration with emcee, and the posterior predictive spread of f(N), zeta(N).

The posterior is over the log of the coefficients the least-squares fit could estimate
(the ones it found unconstrained stay fixed at their initial values; sampling a direction
the data do not see would only wander to the prior bounds) and over ln sigma_f and
ln sigma_zeta, the frequency and damping discrepancy:

    ln f_i    ~ N(ln f(N_i; c),    sigma_f^2)
    ln zeta_i ~ N(ln zeta(N_i; c), sigma_zeta^2)

with flat priors on every log-parameter inside its bounds (sigma_f in [1e-6, 0.5],
sigma_zeta in [1e-3, 3]). Walkers start in a small ball around the least-squares optimum.

Convergence (emcee's autocorrelation guide): the chain is extended in chunks until it is
longer than ``TAU_FACTOR`` (50) integrated autocorrelation times tau of every parameter and
the tau estimate changed by less than 5 % since the previous check, or until ``max_steps``.
The mean acceptance fraction should be 0.2-0.5. The result says plainly when either check
failed; the samples are still returned (and saved) so that a user can judge.

Which model this samples, and why (``calibrate-bolt --bayes``)
-------------------------------------------------------------
This is the **pooled mode-1 least-squares model** above (one curve for the type, independent
scatter, mode-1 frequency and damping only), NOT the population model of
:mod:`calibration.population` (mean coefficients theta, bolt-to-bolt stds Sigma over the
random effects, tap stds s, modes 1-3). The population section written by ``calibrate-bolt``
always comes from the hierarchical marginal-likelihood fit, whose own parameter uncertainty
(``mean_cov``) is its Laplace approximation (inverse Fisher information plus the weak prior).
Sampling the hierarchy with emcee is possible in principle, but each evaluation of its
marginal likelihood costs about 20 ms (every bolt's Z Sigma Z^T + diag(s^2) factorised over
its cells) against about 0.1 ms here, and its ~20 dimensions need several thousand steps of
50+ walkers: hours, not minutes, for a posterior whose mode the random effects being
percent-level make close to Gaussian. ``--bayes`` is therefore the legacy single-curve
posterior (its ``<stem>.predictive.npz`` is read by ``BoltModel.model_uncertainty`` for
consumers without a population section); ``calibrate-bolt`` says so in its output and in the
config's provenance.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from estimator.exceptions import CalibrationError
from estimator.model.bolt import normal_stiffness

from .evaluator import DirectEvaluator, ModalTable, modal_quantities

__all__ = ["BayesResult", "sample_posterior", "posterior_predictive", "save_samples",
           "save_predictive", "TAU_FACTOR"]

logger = logging.getLogger(__name__)

TAU_FACTOR = 50  # run at least this many autocorrelation times
TAU_RTOL = 0.05  # tau estimate must be stable to this fraction between checks
ACCEPTANCE_RANGE = (0.2, 0.5)
SIGMA_F_BOUNDS = (1e-6, 0.5)
SIGMA_ZETA_BOUNDS = (1e-3, 3.0)


@dataclass
class BayesResult:
    """Posterior samples of a bolt calibration.

    Attributes
    ----------
    names : list of str
        Sampled quantities: coefficient names, then ``sigma_f`` and ``sigma_zeta``.
    samples : ndarray, shape (n_samples, len(names))
        Posterior draws after burn-in and thinning, natural (not log) units.
    log_prob : ndarray, shape (n_samples,)
    tau : ndarray
        Integrated autocorrelation time of each log-quantity, steps.
    n_steps, n_walkers, burn_in, thin : int
    acceptance : float
        Mean acceptance fraction.
    converged : bool
        n_steps >= 50 max(tau), tau stable, and acceptance in 0.2-0.5.
    messages : list of str
        Plain statements of what failed, if anything.
    fixed : dict
        Coefficients held fixed (the unconstrained ones and any not free), by name.
    elapsed_s : float
    """

    names: list[str]
    samples: np.ndarray
    log_prob: np.ndarray
    tau: np.ndarray
    n_steps: int
    n_walkers: int
    burn_in: int
    thin: int
    acceptance: float
    converged: bool
    messages: list[str]
    fixed: dict
    elapsed_s: float
    chain_log: np.ndarray = field(default=None, repr=False)

    @property
    def n_samples(self) -> int:
        """Number of posterior samples kept (after burn-in and thinning)."""
        return int(self.samples.shape[0])

    def to_pandas(self):
        """One row per posterior sample.

        Returns
        -------
        pandas.DataFrame
            One column per sampled coefficient (nondimensional, Eq. 6 scaling).
        """
        import pandas as pd

        return pd.DataFrame(self.samples, columns=self.names)

    def summary_table(self):
        """Median and 5-95 % interval of every sampled quantity.

        Returns
        -------
        pandas.DataFrame
            ``name, median, p05, p95`` and the autocorrelation time ``tau_steps`` (steps).
        """
        import pandas as pd

        q = np.percentile(self.samples, [5, 50, 95], axis=0)
        return pd.DataFrame({"name": self.names, "median": q[1], "p05": q[0], "p95": q[2],
                             "tau_steps": self.tau})

    def to_dict(self) -> dict:
        """The sampler's settings, diagnostics and medians as JSON-ready data.

        Returns
        -------
        dict
            ``names, n_samples, n_steps, n_walkers, burn_in, thin, tau_steps, acceptance,
            converged, messages, elapsed_s`` (s) and ``median`` by name.
        """
        return {"names": list(self.names), "n_samples": self.n_samples,
                "n_steps": int(self.n_steps), "n_walkers": int(self.n_walkers),
                "burn_in": int(self.burn_in), "thin": int(self.thin),
                "tau_steps": [float(t) for t in self.tau],
                "acceptance": float(self.acceptance), "converged": bool(self.converged),
                "messages": list(self.messages), "elapsed_s": float(self.elapsed_s),
                "median": dict(zip(self.names, np.median(self.samples, axis=0).tolist(),
                                   strict=True))}


def _log_prob_factory(problem, names, values, bounds):
    """The vectorised log posterior of the sampled coefficients (flat prior in ``bounds``)."""
    k = len(names)
    n = problem.data.n_points
    lo, hi = bounds
    prob = problem.with_values(values)

    def log_prob(X):
        X = np.atleast_2d(X)
        out = np.full(X.shape[0], -np.inf)
        ok = np.all((X >= lo) & (X <= hi), axis=1)
        if not ok.any():
            return out
        Xo = X[ok]
        lf, lz = prob.predict_log(prob.parameters(Xo[:, :k], names))
        ls_f, ls_z = Xo[:, k], Xo[:, k + 1]
        rf = lf - problem.log_f_obs
        rz = lz - problem.log_z_obs
        lp = (-n * ls_f - 0.5 * np.sum(rf**2, axis=1) * np.exp(-2 * ls_f)
              - n * ls_z - 0.5 * np.sum(rz**2, axis=1) * np.exp(-2 * ls_z))
        out[ok] = np.where(np.isfinite(lp), lp, -np.inf)
        return out

    return log_prob


def sample_posterior(result, *, rng=None, n_walkers: int | None = None,
                     max_steps: int | None = None, min_steps: int = 2000,
                     check_every: int = 500, progress=None) -> BayesResult:
    """Sample the calibration posterior with emcee, starting from a least-squares result.

    Parameters
    ----------
    result : calibration.fit.CalibrationResult
        The least-squares calibration (its identified parameters are sampled).
    rng : numpy.random.Generator, optional
        Seeds the walkers' start and emcee's random state (default seeded from the
        config's ``calibration.seed`` or 0).
    n_walkers : int, optional
        Walkers (default ``calibration.bayes.walkers`` or max(32, 4 x ndim)).
    max_steps : int, optional
        Maximum steps per walker (default ``calibration.bayes.steps`` or 20000).
    min_steps : int
        Steps before the first convergence check.
    check_every : int
        Steps between convergence checks.
    progress : callable, optional
        ``progress(steps_done, max_steps, message)`` called after every chunk.

    Returns
    -------
    BayesResult
    """
    import emcee

    t0 = time.perf_counter()
    settings = ((result.initial_config.calibration or {}).get("bayes") or {})
    if rng is None:
        seed = settings.get("seed", (result.initial_config.calibration or {}).get("seed", 0))
        rng = np.random.default_rng(seed)
    problem = result.problem
    names = list(result.corr_names)
    if not names:
        raise CalibrationError("no identified parameter to sample")
    free_map = {f.name: f for f in result.free}
    if problem.slow:
        logger.warning("c_u or c_theta is free: every posterior evaluation solves the beam "
                    "directly; sampling will be very slow")
    k = len(names)
    ndim = k + 2
    n_walkers = int(n_walkers or settings.get("walkers", max(32, 4 * ndim)))
    max_steps = int(max_steps or settings.get("steps", 20000))
    if n_walkers < 2 * ndim:
        raise CalibrationError(f"need at least {2 * ndim} walkers for {ndim} dimensions, "
                               f"got {n_walkers}")
    lo = np.array([free_map[n].log_bounds[0] for n in names]
                  + [math.log(SIGMA_F_BOUNDS[0]), math.log(SIGMA_ZETA_BOUNDS[0])])
    hi = np.array([free_map[n].log_bounds[1] for n in names]
                  + [math.log(SIGMA_F_BOUNDS[1]), math.log(SIGMA_ZETA_BOUNDS[1])])
    values = dict(result.values)
    log_prob = _log_prob_factory(problem, names, values, (lo, hi))
    x_ls = np.array([math.log(values[n]) for n in names]
                    + [math.log(result.sigma_f), math.log(result.sigma_zeta)])
    std = np.array([result.log_std[n] for n in names] + [0.1, 0.1])
    std = np.where(np.isfinite(std) & (std > 0), std, 0.01)
    p0 = x_ls + 0.05 * std * rng.standard_normal((n_walkers, ndim))
    p0 = np.clip(p0, lo + 1e-9, hi - 1e-9)
    # Differential-evolution moves mix the curved c1-c2-c3 ridge of Eq. (20) faster than
    # the default stretch move (tau ~3x shorter on the shipped sets). The DE step is emcee's
    # default 2.38/sqrt(2 ndim), times 0.75 above 6 dimensions: that keeps the acceptance
    # in 0.2-0.5 on the shipped sets (0.18 and 0.51 without the adjustment).
    gamma0 = (0.75 if ndim > 6 else 1.0) * 2.38 / math.sqrt(2 * ndim)
    moves = [(emcee.moves.DEMove(gamma0=gamma0), 0.8), (emcee.moves.DESnookerMove(), 0.2)]
    sampler = emcee.EnsembleSampler(n_walkers, ndim, log_prob, vectorize=True, moves=moves)
    # emcee draws from a legacy RandomState; seed it from our Generator for reproducibility.
    legacy = np.random.RandomState(int(rng.integers(2**31)))  # noqa: NPY002
    sampler.random_state = legacy.get_state()
    state = p0
    tau_prev, tau = None, np.full(ndim, np.nan)
    messages: list[str] = []
    converged_tau = False
    steps = 0
    while steps < max_steps:
        chunk = min(max(check_every, min_steps - steps), max_steps - steps)
        state = sampler.run_mcmc(state, chunk, progress=False)
        steps += chunk
        tau = sampler.get_autocorr_time(tol=0)
        stable = tau_prev is not None and np.all(np.abs(tau - tau_prev) < TAU_RTOL * tau)
        long_enough = steps >= TAU_FACTOR * np.max(tau)
        if progress is not None:
            progress(steps, max_steps, f"tau max {np.max(tau):.0f} steps")
        logger.info("emcee: %d steps, tau max %.1f, acceptance %.2f", steps, np.max(tau),
                 np.mean(sampler.acceptance_fraction))
        if long_enough and stable:
            converged_tau = True
            break
        tau_prev = tau
    acceptance = float(np.mean(sampler.acceptance_fraction))
    tau_max = float(np.max(tau))
    if not converged_tau:
        messages.append(f"NOT CONVERGED: {steps} steps is less than {TAU_FACTOR} "
                        f"autocorrelation times (tau max {tau_max:.0f} steps) or tau is "
                        "not yet stable; run longer (calibration.bayes.steps)")
    acc_ok = ACCEPTANCE_RANGE[0] <= acceptance <= ACCEPTANCE_RANGE[1]
    if not acc_ok:
        messages.append(f"acceptance fraction {acceptance:.2f} is outside "
                        f"{ACCEPTANCE_RANGE[0]}-{ACCEPTANCE_RANGE[1]}")
    burn = int(min(max(2 * tau_max, 0), steps // 2)) if np.isfinite(tau_max) else steps // 2
    thin = max(1, int(0.5 * np.min(tau))) if np.all(np.isfinite(tau)) else 1
    chain = sampler.get_chain(discard=burn, thin=thin, flat=True)
    lp = sampler.get_log_prob(discard=burn, thin=thin, flat=True)
    samples = np.exp(chain)
    fixed = {n: v for n, v in problem.fixed.items() if n not in names}
    fixed.update({n: values[n] for n in values if n not in names})
    out = BayesResult(names=names + ["sigma_f", "sigma_zeta"], samples=samples, log_prob=lp,
                      tau=tau, n_steps=steps, n_walkers=n_walkers, burn_in=burn, thin=thin,
                      acceptance=acceptance, converged=bool(converged_tau and acc_ok),
                      messages=messages, fixed=fixed, elapsed_s=time.perf_counter() - t0,
                      chain_log=chain)
    for msg in messages:
        logger.warning("emcee: %s", msg)
    return out


def _parameter_rows(problem, names, samples, values):
    """Every coefficient per sample: the sampled ones from ``samples``, the rest fixed."""
    rows = {n: np.full(samples.shape[0], v) for n, v in {**problem.fixed, **values}.items()}
    for i, n in enumerate(names):
        rows[n] = samples[:, i]
    return rows


def posterior_predictive(problem, names, samples, values, tension_N, n_modes):
    """f (Hz) and zeta of modes 1..n_modes at ``tension_N`` for each parameter sample.

    Parameters
    ----------
    problem : calibration.fit.CalibrationProblem
    names : list of str
        Names of the columns of ``samples`` (coefficients; extra columns are ignored).
    samples : ndarray, shape (m, >= len(names))
        Coefficient draws, natural units.
    values : dict
        Values of the coefficients not sampled.
    tension_N : ndarray, shape (n,)
        Tensions (N), > 0.
    n_modes : int

    Returns
    -------
    frequency_hz, damping_ratio : ndarray, shape (m, n, n_modes)
    """
    tension_N = np.asarray(tension_N, float)
    p = problem.model.p(tension_N)
    rows = _parameter_rows(problem, names, samples, values)
    kn = normal_stiffness(p[None, :], rows["c1"][:, None], rows["c2"][:, None],
                          rows["c3"][:, None], rows["c4"][:, None])  # Eq. (20)
    if problem.slow:
        ev = DirectEvaluator(p, n_modes)
    else:
        ev = ModalTable(p, problem.fixed["c_u"], problem.fixed["c_theta"],
                        k_range=(kn.min(axis=0), kn.max(axis=0)), n_modes=n_modes, step=0.05)
    omega, zeta = modal_quantities(rows, p, ev)
    return omega * problem.freq_scale, zeta


def predictive_grid(config, n: int = 40) -> np.ndarray:
    """Tension grid (N) over the config's range: geometric from max(low, 1 % of high).

    Parameters
    ----------
    config : BoltConfig
        Its ``tension_range_N`` (low, high), N, bounds the grid.
    n : int, optional
        Number of tensions.

    Returns
    -------
    ndarray, shape (n,)
        Tensions, N, increasing.
    """
    lo, hi = config.tension_range_N
    return np.geomspace(max(lo, 0.01 * hi), hi, n)


def predictive_spread(problem, names, samples, values, config, rng, n_draws: int = 300):
    """Std of f/median(f) and of ln zeta over ``n_draws`` posterior draws on a tension grid.

    Returns a dict with ``tension_N`` (m,), ``frequency_rel_std`` and ``damping_log_std``
    (n_modes, m), the layout :meth:`estimator.model.bolt.BoltModel.model_uncertainty` reads.

    Parameters
    ----------
    problem : calibration.fit.CalibrationProblem
    names : list of str
        Names of the columns of ``samples``.
    samples : ndarray, shape (n_samples, >= len(names))
        Posterior draws, natural units.
    values : dict
        Values of the coefficients not sampled.
    config : BoltConfig
        Gives the tension grid (:func:`predictive_grid`, N) and the number of modes.
    rng : numpy.random.Generator
        Picks the draws (without replacement).
    n_draws : int, optional
        Number of draws, at most ``n_samples``.

    Returns
    -------
    dict
        ``tension_N`` (N); ``frequency_rel_std`` (std of f/median(f), dimensionless) and
        ``damping_log_std`` (std of ln zeta, dimensionless).
    """
    idx = rng.choice(samples.shape[0], size=min(n_draws, samples.shape[0]), replace=False)
    grid = predictive_grid(config)
    f, z = posterior_predictive(problem, names, samples[idx], values, grid, config.n_modes)
    f_rel = np.std(f / np.median(f, axis=0), axis=0).T
    z_log = np.std(np.log(z), axis=0).T
    return {"tension_N": grid, "frequency_rel_std": f_rel, "damping_log_std": z_log}


def save_samples(bayes: BayesResult, path) -> None:
    """Write the posterior samples to ``path`` (npz, atomic): names, samples, log_prob, tau.

    Parameters
    ----------
    bayes : BayesResult
        The posterior; also written: the fixed coefficients, acceptance, steps, convergence.
    path : str or os.PathLike
        Output ``.npz`` file (its folder is created if needed).
    """
    import io

    from estimator.atomic import write_bytes_atomic

    buf = io.BytesIO()
    np.savez_compressed(buf, names=np.array(bayes.names), samples=bayes.samples,
                        log_prob=bayes.log_prob, tau=bayes.tau,
                        fixed_names=np.array(list(bayes.fixed)),
                        fixed_values=np.array(list(bayes.fixed.values()), dtype=float),
                        acceptance=bayes.acceptance, n_steps=bayes.n_steps,
                        converged=bayes.converged)
    write_bytes_atomic(path, buf.getvalue())


def save_predictive(spread: dict, path) -> None:
    """Write the posterior predictive spread (npz, atomic) for ``BoltModel.model_uncertainty``.

    Parameters
    ----------
    spread : dict
        As :func:`predictive_spread` returns it (``tension_N`` in N).
    path : str or os.PathLike
        Output ``.npz`` file (its folder is created if needed).
    """
    import io

    from estimator.atomic import write_bytes_atomic

    buf = io.BytesIO()
    np.savez_compressed(buf, **spread)
    write_bytes_atomic(path, buf.getvalue())
