"""Posterior of the bolt tension N given identified modal frequencies and damping ratios.

The paper (Section 4) fits the tension by matching the lowest bending frequency; here the
same forward model (:mod:`estimator.model.bolt`, evaluated through its tabulated surrogate) is
inverted in a Bayesian way, with every source of uncertainty in the likelihood:

- likelihood: :class:`estimator.inference.likelihood.TensionLikelihood`, the one shared with
  the tracker: observables ``(ln f_1, ..., ln f_m, ln zeta_1)``, full covariance
  (identification + between-bolt population + calibration uncertainty; the config's
  discrepancy on mode 1 when the config has no population), multivariate Student-t with a
  leave-one-out outlier mixture. Higher modes join only where the calibration covers them;
- prior: uniform over the config's tension range, or one the user gives, truncated to it.

Every posterior carries a model check (``model_check``: standardized residuals, a
posterior-predictive p-value, ``ok``/``inconsistent``).

Two methods share this posterior:

- ``"grid"``: deterministic, a dense grid refined over the region holding the mass;
- ``"emcee"``: :class:`emcee.EnsembleSampler` (``vectorize=True``) started in a small ball
  around the grid MAP (polished with :func:`scipy.optimize.minimize_scalar`), over the log
  posterior tabulated on the refined grid (linear interpolation; exact outside), run in chunks
  until the kept chain is at least 50 integrated autocorrelation times long, as in emcee's
  autocorrelation guide.

For this 1-D problem the default stretch move accepts ~80 % of proposals (tau ~ 27 steps);
the default move here is :class:`emcee.moves.DEMove` with ``gamma0=2.0``, which lands at an
acceptance of ~0.38 with tau ~ 4-8 steps, inside the 0.2-0.5 target.

Flags (never a silent clamp): posterior piled at a range edge, a frequency outside the model's
reach, multimodal or flat posterior, and a sampler run that has not converged.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import InversionError
from estimator.inference.likelihood import ModalMeasurement, TensionLikelihood
from estimator.validation import as_float, as_positive, as_positive_int

__all__ = [
    "ModalMeasurement",
    "TensionPosterior",
    "estimate_tension",
    "grid_posterior",
    "log_posterior_function",
]

logger = logging.getLogger(__name__)

#: Flag codes a :class:`TensionPosterior` may carry, with the meaning of each.
FLAG_CODES = {
    "edge": "posterior mass piled at an edge of the calibrated tension range",
    "outside_range": "a measured frequency lies outside the model's frequencies over the range",
    "unreachable": "a measured frequency is > 4 sigma outside what the model can reach",
    "multimodal": "the posterior has separated modes with significant mass",
    "flat": "the posterior is about as wide as the prior (uninformative measurement)",
    "not_converged": "the MCMC chain did not reach 50 autocorrelation times",
    "acceptance": "the MCMC acceptance fraction is outside 0.2-0.5",
    "mode_ignored": "a measured mode is not covered by the model and was ignored",
    "mode_not_calibrated": "an identified higher mode is not covered by the calibration: left out",
    "forced_mode": "a higher mode the calibration does not cover was forced in, wide uncertainty",
    "damping_model_invalid": "the model's damping ratio is invalid where the posterior lies",
}

_UNREACHABLE_SIGMA = 4.0  # measured f this many sigma outside [min f, max f] is unreachable
_EDGE_BAND = 0.005  # fraction of the range width counted as "at the edge"
_EDGE_MASS = 0.05  # posterior mass inside the edge band that raises the edge flag
_FLAT_RATIO = 0.5  # posterior std / prior std above which the posterior is "flat"
_MODE_MASS = 0.05  # minimum mass of each mode for the multimodal flag
_VALLEY_RATIO = 0.5  # valley / lower peak density below which two peaks are separated
_ACCEPTANCE_RANGE = (0.2, 0.5)
_N_UNCERTAINTY_NODES = 513  # nodes of the tabulated model_uncertainty (smooth in N)


@dataclass(frozen=True)
class TensionPosterior:
    """Summary of the posterior of the tension N.

    All tensions are in newtons; :meth:`to_dict` and :meth:`to_pandas` convert to kN.

    Attributes
    ----------
    median_N, mean_N, std_N, map_N : float
        Posterior median, mean, standard deviation and maximum a posteriori, N.
    ci68_N, ci90_N : tuple of float
        Central 68 % and 90 % credible intervals (low, high), N.
    samples_N : numpy.ndarray
        Posterior samples, N. For ``method="grid"`` these are the deterministic quantiles at
        probabilities (i + 0.5) / n (a stratified sample of the grid posterior).
    method : str
        ``"emcee"`` or ``"grid"``.
    converged : bool
        For emcee: chain >= 50 tau and acceptance in 0.2-0.5. Always True for the grid.
    tau : float
        Integrated autocorrelation time of the chain, steps (NaN for the grid).
    acceptance : float
        Mean acceptance fraction of the walkers (NaN for the grid).
    chain_length : int
        Steps per walker kept after burn-in (0 for the grid).
    n_walkers : int
        Number of walkers (0 for the grid).
    flags : tuple of str
        Short codes, see :data:`FLAG_CODES`.
    warnings : tuple of str
        One clear message per flag, same order.
    tension_range_N : tuple of float
        The calibrated range the prior was truncated to, N.
    model_check : dict or None
        :meth:`estimator.inference.likelihood.ModelCheck.to_dict` of this signal.
    observables : tuple of str
        Observables in the likelihood (``frequency_<k>``, ``damping_ratio``).
    """

    median_N: float
    mean_N: float
    std_N: float
    ci68_N: tuple[float, float]
    ci90_N: tuple[float, float]
    map_N: float
    samples_N: np.ndarray = field(repr=False)
    method: str
    converged: bool
    tau: float = math.nan
    acceptance: float = math.nan
    chain_length: int = 0
    n_walkers: int = 0
    flags: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    tension_range_N: tuple[float, float] = (math.nan, math.nan)
    model_check: dict | None = None
    observables: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """User-facing JSON-ready dict; tensions in kN under ``"tension_kN"``."""
        return {
            "tension_kN": {
                "median": self.median_N / N_PER_KN,
                "mean": self.mean_N / N_PER_KN,
                "std": self.std_N / N_PER_KN,
                "ci90": [self.ci90_N[0] / N_PER_KN, self.ci90_N[1] / N_PER_KN],
                "ci68": [self.ci68_N[0] / N_PER_KN, self.ci68_N[1] / N_PER_KN],
                "map": self.map_N / N_PER_KN,
            },
            "method": self.method,
            "converged": bool(self.converged),
            "tau": None if math.isnan(self.tau) else float(self.tau),
            "acceptance": None if math.isnan(self.acceptance) else float(self.acceptance),
            "chain_length": int(self.chain_length),
            "n_walkers": int(self.n_walkers),
            "n_samples": int(self.samples_N.size),
            "flags": list(self.flags),
            "warnings": list(self.warnings),
            "observables": list(self.observables),
            "model_check": self.model_check,
        }

    def to_pandas(self):
        """One-row summary as a :class:`pandas.Series`, tensions in kN."""
        import pandas as pd

        return pd.Series({
            "tension_kN_median": self.median_N / N_PER_KN,
            "tension_kN_mean": self.mean_N / N_PER_KN,
            "tension_kN_std": self.std_N / N_PER_KN,
            "tension_kN_ci68_low": self.ci68_N[0] / N_PER_KN,
            "tension_kN_ci68_high": self.ci68_N[1] / N_PER_KN,
            "tension_kN_ci90_low": self.ci90_N[0] / N_PER_KN,
            "tension_kN_ci90_high": self.ci90_N[1] / N_PER_KN,
            "tension_kN_map": self.map_N / N_PER_KN,
            "method": self.method,
            "converged": bool(self.converged),
            "tau": self.tau,
            "acceptance": self.acceptance,
            "chain_length": self.chain_length,
            "flags": ";".join(self.flags),
            "warnings": " | ".join(self.warnings),
            "model_check": None if self.model_check is None else self.model_check["status"],
        })


# --------------------------------------------------------------------------- helpers


def _as_n_grid(n_grid) -> int:
    n_grid = as_positive_int(n_grid, "n_grid", error=InversionError)
    if n_grid < 101:
        raise InversionError(f"n_grid must be >= 101, got {n_grid}")
    return n_grid


def _as_prior(prior, tension_range_N) -> Callable[[np.ndarray], np.ndarray] | None:
    """Return a vectorised log-pdf (None for uniform); truncation is applied by the caller."""
    if prior is None:
        return None
    if callable(prior):
        def log_prior(tension_N):
            out = np.asarray(prior(tension_N), dtype=float)
            if out.shape != np.shape(tension_N):
                out = np.array([float(prior(v)) for v in np.ravel(tension_N)])
                out = out.reshape(np.shape(tension_N))
            return np.where(np.isnan(out), -np.inf, out)

        probe = log_prior(np.linspace(*tension_range_N, 5))
        if not np.any(np.isfinite(probe)):
            raise InversionError("prior log-pdf is -inf (or NaN) everywhere in the tension range")
        return log_prior
    try:
        mean, std = prior
    except (TypeError, ValueError):
        raise InversionError(
            "prior must be None, a callable log-pdf of tension_N, or a (mean_N, std_N) pair, got "
            f"{prior!r}") from None
    mean = as_float(mean, "prior mean_N", error=InversionError)
    std = as_positive(std, "prior std_N", error=InversionError)
    if not math.isfinite(mean):
        raise InversionError(f"prior mean_N must be finite, got {mean!r}")

    def gaussian(tension_N):
        return -0.5 * ((np.asarray(tension_N, dtype=float) - mean) / std) ** 2

    return gaussian


class _Problem:
    """The vectorised log posterior of N for one set of measurements (likelihood x prior)."""

    def __init__(self, bolt, measurements, prior, use_damping, force_higher_modes=False):
        self.likelihood = TensionLikelihood(bolt, measurements, use_damping=use_damping,
                                            force_higher_modes=force_higher_modes)
        self.tension_range_N = self.likelihood.tension_range_N
        self.measurements = self.likelihood.measurements
        self.log_prior_fn = _as_prior(prior, self.tension_range_N)
        self.flags: list[tuple[str, str]] = list(self.likelihood.flags)

    def _flag(self, code, message):
        """Record a flag (code, message)."""
        self.flags.append((code, message))

    def log_likelihood(self, tension_N):
        """Log likelihood at tensions inside the range, shape (n,)."""
        return self.likelihood.log_likelihood(tension_N)

    def damping_invalid(self, tension_N):
        """True where the model's mode-1 damping ratio is not a positive finite number."""
        if not self.likelihood.has_damping:
            return np.zeros(np.shape(tension_N), dtype=bool)
        return ~np.isfinite(self.likelihood.mean(tension_N)[-1])

    def log_prior(self, tension_N):
        """Log prior (0 for uniform) at tensions inside the range."""
        if self.log_prior_fn is None:
            return np.zeros_like(tension_N)
        return self.log_prior_fn(tension_N)

    def log_posterior(self, tension_N):
        """Vectorised unnormalised log posterior; -inf outside the range (truncation)."""
        tension_N = np.asarray(tension_N, dtype=float)
        low, high = self.tension_range_N
        out = np.full(tension_N.shape, -np.inf)
        inside = (tension_N >= low) & (tension_N <= high)
        if np.any(inside):
            n_in = tension_N[inside]
            out[inside] = self.log_likelihood(n_in) + self.log_prior(n_in)
        return np.where(np.isnan(out), -np.inf, out)


@dataclass
class _Grid:
    tension_N: np.ndarray
    density: np.ndarray  # normalised, 1/N
    cdf: np.ndarray
    log_post: np.ndarray
    map_N: float
    mean_N: float
    std_N: float

    def quantile(self, q):
        return np.interp(q, self.cdf, self.tension_N)


def _trapezoid_cumulative(y, x):
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))
    return out


def _grid(problem: _Problem, n_grid: int) -> _Grid:
    from scipy.optimize import minimize_scalar

    low, high = problem.tension_range_N
    coarse = np.linspace(low, high, 2 * n_grid + 1)
    lp = problem.log_posterior(coarse)
    if not np.any(np.isfinite(lp)):
        raise InversionError("the posterior is zero everywhere in the tension range "
                             "(check the prior and the measurements)")
    # Refine over the region holding the mass (log density within 50 of its maximum).
    keep = np.flatnonzero(lp > np.max(lp) - 50.0)
    i0, i1 = max(keep[0] - 1, 0), min(keep[-1] + 1, coarse.size - 1)
    fine = np.linspace(coarse[i0], coarse[i1], n_grid)
    lp = problem.log_posterior(fine)
    dens = np.exp(lp - np.max(lp))
    cdf = _trapezoid_cumulative(dens, fine)
    total = cdf[-1]
    dens, cdf = dens / total, cdf / total
    mean = float(np.trapezoid(dens * fine, fine))
    std = float(math.sqrt(max(np.trapezoid(dens * (fine - mean) ** 2, fine), 0.0)))

    i = int(np.argmax(lp))
    a, b = fine[max(i - 1, 0)], fine[min(i + 1, fine.size - 1)]
    map_N = float(fine[i])
    if b > a:
        res = minimize_scalar(lambda n: -problem.log_posterior(np.array([n]))[0],
                              bounds=(a, b), method="bounded",
                              options={"xatol": 1e-6 * (b - a) + 1e-9})
        if res.success and -res.fun >= lp[i]:
            map_N = float(res.x)
    return _Grid(fine, dens, cdf, lp, map_N, mean, std)


def _modes_of(grid: _Grid) -> list[tuple[float, float]]:
    """Separated modes of the grid density as (location_N, mass) pairs."""
    p = grid.density
    peak_floor = 1e-3 * p.max()
    interior = np.flatnonzero((p[1:-1] > p[:-2]) & (p[1:-1] >= p[2:])) + 1
    peaks = list(interior)
    if p[0] > p[1]:
        peaks.insert(0, 0)
    if p[-1] > p[-2]:
        peaks.append(p.size - 1)
    peaks = [i for i in peaks if p[i] > peak_floor]
    if len(peaks) < 2:
        return [(float(grid.tension_N[int(np.argmax(p))]), 1.0)]
    # Merge neighbours whose valley is not deep enough; keep the higher peak.
    merged = [peaks[0]]
    for i in peaks[1:]:
        j = merged[-1]
        valley = p[j:i + 1].min()
        if valley > _VALLEY_RATIO * min(p[i], p[j]):
            if p[i] > p[j]:
                merged[-1] = i
        else:
            merged.append(i)
    if len(merged) < 2:
        return [(float(grid.tension_N[merged[0]]), 1.0)]
    cuts = [0] + [j + int(np.argmin(p[j:i + 1])) for j, i in zip(merged[:-1], merged[1:],
                                                                   strict=True)]
    cuts.append(p.size - 1)
    out = []
    for k, i in enumerate(merged):
        mass = grid.cdf[cuts[k + 1]] - grid.cdf[cuts[k]]
        out.append((float(grid.tension_N[i]), float(mass)))
    return out


def _prior_std(problem: _Problem) -> float:
    low, high = problem.tension_range_N
    if problem.log_prior_fn is None:
        return (high - low) / math.sqrt(12.0)
    n = np.linspace(low, high, 4001)
    lp = problem.log_prior(n)
    w = np.exp(lp - np.max(lp))
    w /= np.trapezoid(w, n)
    m = np.trapezoid(w * n, n)
    return float(math.sqrt(np.trapezoid(w * (n - m) ** 2, n)))


def _check_reach(problem: _Problem):
    """Flag measured frequencies outside (or far outside) the model's reach over the range."""
    low, high = problem.tension_range_N
    for item in problem.likelihood.reach():
        if item["kind"] != "f":
            continue
        f, side, n_sigma = item["value"], item["side"], item["n_sigma"]
        span = (f"[{item['low']:.2f}, {item['high']:.2f}] Hz over {low / N_PER_KN:.1f}-"
                f"{high / N_PER_KN:.1f} kN")
        if n_sigma > _UNREACHABLE_SIGMA:
            problem._flag("unreachable",
                          f"mode {item['mode']}: measured f = {f:.2f} Hz is {n_sigma:.1f} sigma "
                          f"{side} what the model can reach {span}; the tension estimate is "
                          "bounded by the range, not by the data (wrong bolt type or wrong mode?)")
        else:
            problem._flag("outside_range",
                          f"mode {item['mode']}: measured f = {f:.2f} Hz is {side} the model's "
                          f"frequencies {span} ({n_sigma:.1f} sigma)")


def _posterior_flags(problem: _Problem, grid: _Grid, std):
    """Flags from the grid posterior: invalid damping, edge, multimodal, flat."""
    low, high = problem.tension_range_N
    bad = problem.damping_invalid(grid.tension_N)
    if np.any(bad & (grid.density > 1e-6 * grid.density.max())):
        where = grid.tension_N[bad]
        problem._flag("damping_model_invalid",
                      "the model's damping ratio is not positive between "
                      f"{where.min() / N_PER_KN:.2f} and {where.max() / N_PER_KN:.2f} kN, "
                      "inside the posterior's support: the damping carries no information there")
    band = _EDGE_BAND * (high - low)
    mass_low = float(np.interp(low + band, grid.tension_N, grid.cdf, left=0.0, right=1.0))
    mass_high = 1.0 - float(np.interp(high - band, grid.tension_N, grid.cdf, left=0.0, right=1.0))
    for mass, name, edge in ((mass_low, "lower", low), (mass_high, "upper", high)):
        if mass > _EDGE_MASS:
            problem._flag("edge",
                          f"{100 * mass:.0f} % of the posterior lies within "
                          f"{band / N_PER_KN:.2f} kN of the {name} edge of the calibrated range "
                          f"({edge / N_PER_KN:.1f} kN): the tension may be outside the range; "
                          "the estimate is bounded by the prior, not by the data")
    modes = _modes_of(grid)
    significant = [(loc, m) for loc, m in modes if m >= _MODE_MASS]
    if len(significant) >= 2:
        desc = ", ".join(f"{loc / N_PER_KN:.2f} kN ({100 * m:.0f} %)" for loc, m in significant)
        problem._flag("multimodal",
                      f"the posterior is multimodal with modes at {desc}: the measurement is "
                      "explained by distinct tensions; median and intervals span the modes")
    prior_std = _prior_std(problem)
    # A separated bimodal posterior is wide too, but it is reported as multimodal, not flat.
    if std > _FLAT_RATIO * prior_std and len(significant) < 2:
        problem._flag("flat",
                      f"the posterior is nearly flat (std {std / N_PER_KN:.2f} kN vs prior std "
                      f"{prior_std / N_PER_KN:.2f} kN): the measurement hardly constrains the "
                      "tension")


def _summary(problem, grid, samples, method, median, mean, std, ci68, ci90, map_N, **extra):
    """Flags, model check and the TensionPosterior."""
    _posterior_flags(problem, grid, std)
    check = problem.likelihood.model_check(float(median), samples)
    if check.status != "ok":
        logger.warning("%s", check.message)
    for code, message in problem.flags:
        logger.warning("inversion flag %s: %s", code, message)
    return TensionPosterior(
        median_N=float(median), mean_N=float(mean), std_N=float(std),
        ci68_N=(float(ci68[0]), float(ci68[1])), ci90_N=(float(ci90[0]), float(ci90[1])),
        map_N=float(map_N), samples_N=np.asarray(samples, dtype=float), method=method,
        flags=tuple(c for c, _ in problem.flags), warnings=tuple(m for _, m in problem.flags),
        tension_range_N=problem.tension_range_N, model_check=check.to_dict(),
        observables=problem.likelihood.names, **extra)


# --------------------------------------------------------------------------- public API


def log_posterior_function(bolt, measurements, *, prior=None, use_damping=True,
                           force_higher_modes=False):
    """Return the vectorised unnormalised log posterior of the tension.

    Parameters
    ----------
    bolt : BoltModel
        The forward model (its surrogate and ``model_uncertainty`` are used).
    measurements : ModalMeasurement or sequence of ModalMeasurement
        Identified modes (frequencies in Hz, damping ratios dimensionless).
    prior : None, callable or (float, float), optional
        None: uniform over ``bolt.tension_range_N``. A callable: log-pdf of the tension in N
        (vectorised preferred). A pair: Gaussian (mean_N, std_N) in N. Always truncated to
        the range.
    use_damping : bool
        Include the damping ratio in the likelihood.
    force_higher_modes : bool
        Let identified higher modes that the calibration does not cover join the likelihood,
        with a wide, flagged uncertainty (``forced_mode``); by default they are left out.

    Returns
    -------
    callable
        ``log_post(tension_N) -> ndarray`` (tension in N; -inf outside the range).
    """
    return _Problem(bolt, measurements, prior, use_damping, force_higher_modes).log_posterior


def grid_posterior(bolt, measurements, *, prior=None, use_damping=True, n_grid=2001,
                   n_samples=2000, force_higher_modes=False) -> TensionPosterior:
    """Deterministic grid posterior of the tension (the cross-check of the sampler).

    The posterior is evaluated on ``2 * n_grid + 1`` points over the range, then on
    ``n_grid`` points over the region where the log density is within 50 of its maximum.

    Parameters
    ----------
    bolt : BoltModel
        The forward model.
    measurements : ModalMeasurement or sequence of ModalMeasurement
        Identified modes (Hz, dimensionless damping).
    prior : None, callable or (float, float), optional
        See :func:`log_posterior_function`; tensions in N.
    use_damping : bool
        Include the damping ratio in the likelihood.
    n_grid : int
        Points of the refined grid (>= 101).
    n_samples : int
        Number of stratified quantile samples returned in ``samples_N``.
    force_higher_modes : bool
        Let identified higher modes that the calibration does not cover join the likelihood,
        with a wide, flagged uncertainty (``forced_mode``); by default they are left out.

    Returns
    -------
    TensionPosterior
        With ``method="grid"``.
    """
    n_grid = _as_n_grid(n_grid)
    n_samples = as_positive_int(n_samples, "n_samples", error=InversionError)
    problem = _Problem(bolt, measurements, prior, use_damping, force_higher_modes)
    _check_reach(problem)
    grid = _grid(problem, n_grid)
    samples = grid.quantile((np.arange(n_samples) + 0.5) / n_samples)
    return _summary(problem, grid, samples, "grid", grid.quantile(0.5), grid.mean_N, grid.std_N,
                    grid.quantile([0.16, 0.84]), grid.quantile([0.05, 0.95]), grid.map_N,
                    converged=True)


def estimate_tension(bolt, measurements, *, rng=None, prior=None, method="emcee",
                     use_damping=True, n_walkers=32, moves=None, chunk_steps=50,
                     max_steps=5000, n_grid=2001, tau_factor=50.0,
                     force_higher_modes=False) -> TensionPosterior:
    """Posterior of the bolt tension from identified modes.

    Parameters
    ----------
    bolt : BoltModel
        The forward model (``estimator.load_bolt(...)``).
    measurements : ModalMeasurement or sequence of ModalMeasurement
        Identified modes: frequency in Hz, damping ratio dimensionless. Modes above those the
        model covers are ignored with a ``mode_ignored`` flag.
    rng : numpy.random.Generator
        Random source of the sampler (required for ``method="emcee"``; unused by the grid).
    prior : None, callable or (float, float), optional
        None: uniform over ``bolt.tension_range_N``; a callable log-pdf of the tension in N;
        or a Gaussian (mean_N, std_N) in N. Always truncated to the range.
    method : {"emcee", "grid"}
        Sampler, or the deterministic grid posterior (:func:`grid_posterior`).
    use_damping : bool
        Include the damping ratio in the likelihood.
    n_walkers : int
        Number of emcee walkers (>= 4, even).
    moves : emcee move or list of (move, weight), optional
        Default ``emcee.moves.DEMove(gamma0=2.0)`` (acceptance ~0.38 for this 1-D problem).
    chunk_steps : int
        Steps run between convergence checks.
    max_steps : int
        Cap on the steps per walker; a run that reaches it unconverged is flagged.
    n_grid : int
        Points of the grid used to find the MAP start and the flags.
    tau_factor : float
        Required kept chain length in autocorrelation times (50 per emcee's guide).
    force_higher_modes : bool
        Let identified higher modes that the calibration does not cover join the likelihood,
        with a wide, flagged uncertainty (``forced_mode``); by default they are left out.

    Returns
    -------
    TensionPosterior
    """
    if method not in ("emcee", "grid"):
        raise InversionError(f"method must be 'emcee' or 'grid', got {method!r}")
    if method == "grid":
        return grid_posterior(bolt, measurements, prior=prior, use_damping=use_damping,
                              n_grid=n_grid, force_higher_modes=force_higher_modes)
    if not isinstance(rng, np.random.Generator):
        raise InversionError(
            f"rng must be a numpy.random.Generator for method='emcee', got {type(rng).__name__}")
    n_walkers = as_positive_int(n_walkers, "n_walkers", error=InversionError)
    if n_walkers < 4 or n_walkers % 2:
        raise InversionError(f"n_walkers must be an even number >= 4, got {n_walkers}")
    chunk_steps = as_positive_int(chunk_steps, "chunk_steps", error=InversionError)
    max_steps = as_positive_int(max_steps, "max_steps", error=InversionError)
    n_grid = _as_n_grid(n_grid)
    tau_factor = as_positive(tau_factor, "tau_factor", error=InversionError)

    import emcee

    problem = _Problem(bolt, measurements, prior, use_damping, force_higher_modes)
    _check_reach(problem)
    grid = _grid(problem, n_grid)
    low, high = problem.tension_range_N

    # Small ball around the MAP, clipped inside the prior range.
    radius = max(0.1 * grid.std_N, 1e-6 * (high - low))
    start = grid.map_N + radius * rng.standard_normal(n_walkers)
    start = np.clip(start, low + 1e-9 * (high - low), high - 1e-9 * (high - low))
    ok = np.isfinite(problem.log_posterior(start))
    start[~ok] = grid.map_N

    if moves is None:
        moves = emcee.moves.DEMove(gamma0=2.0)

    # The walkers sample the log posterior tabulated on the refined grid (n_grid nodes over
    # the region holding the mass, where it is smooth: linear interpolation), and the exact
    # function outside it. Per call this costs microseconds instead of a millisecond of
    # small-array work, which keeps one signal within the 0.3 s budget.
    nodes, table = grid.tension_N, grid.log_post

    def log_prob(theta):
        n = theta[:, 0]
        inside = (n >= nodes[0]) & (n <= nodes[-1])
        out = np.interp(n, nodes, table)
        if not np.all(inside):
            out[~inside] = problem.log_posterior(n[~inside])
        return out

    sampler = emcee.EnsembleSampler(n_walkers, 1, log_prob, vectorize=True, moves=moves)
    state = emcee.State(start[:, None],
                        random_state=np.random.RandomState(
                            int(rng.integers(2**32 - 1))).get_state())
    tau, discard, converged = math.nan, 0, False
    n_steps = 0
    while n_steps < max_steps:
        steps = min(chunk_steps, max_steps - n_steps)
        state = sampler.run_mcmc(state, steps, progress=False)
        n_steps += steps
        with np.errstate(invalid="ignore", divide="ignore"):
            # Burn-in: the ensemble expands from the ball within a few tau; drop 5 tau.
            tau_all = float(sampler.get_autocorr_time(tol=0)[0])
            if not math.isfinite(tau_all):
                continue
            discard = min(int(math.ceil(5 * tau_all)), n_steps // 2)
            try:
                tau = float(sampler.get_autocorr_time(discard=discard, tol=tau_factor)[0])
            except emcee.autocorr.AutocorrError as err:
                tau = float(np.atleast_1d(err.tau)[0])
                continue
        # emcee's check passes for a NaN tau (a constant chain): require a finite one too.
        if math.isfinite(tau) and n_steps - discard >= tau_factor * tau:
            converged = True
            break
    chain = sampler.get_chain(discard=discard)[:, :, 0]
    samples = chain.ravel()
    acceptance = float(np.mean(sampler.acceptance_fraction))
    if not converged:
        problem._flag("not_converged",
                      f"the MCMC chain is {chain.shape[0]} steps, shorter than {tau_factor:g} "
                      f"autocorrelation times (tau = {tau:.1f} steps) after {n_steps} steps; "
                      "use the grid result or a longer run")
    lo_acc, hi_acc = _ACCEPTANCE_RANGE
    if not lo_acc <= acceptance <= hi_acc:
        converged = False
        problem._flag("acceptance",
                      f"MCMC acceptance fraction {acceptance:.2f} is outside "
                      f"{lo_acc}-{hi_acc}; choose another move")
    logger.debug("emcee: %d steps, discard %d, tau %.2f, acceptance %.3f",
                 n_steps, discard, tau, acceptance)
    return _summary(problem, grid, samples, "emcee", np.median(samples), np.mean(samples),
                    np.std(samples, ddof=1), np.quantile(samples, [0.16, 0.84]),
                    np.quantile(samples, [0.05, 0.95]), grid.map_N, converged=converged,
                    tau=tau, acceptance=acceptance, chain_length=int(chain.shape[0]),
                    n_walkers=n_walkers)
