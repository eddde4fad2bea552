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
- ``"emcee"``: :class:`emcee.EnsembleSampler` (``vectorize=True``: one call per half-ensemble
  update) over the log posterior tabulated on the refined grid (linear interpolation; exact
  outside). The walkers start at a stratified draw from the grid posterior, i.e. in the
  stationary distribution, so no burn-in is discarded. The run length comes from the
  integrated autocorrelation time tau (:func:`integrated_time`, emcee's estimator): a first
  run of 50 x a typical tau, then top-ups until the chain is at least 50 tau long, as in
  emcee's autocorrelation guide.

For this 1-D problem emcee's default stretch move accepts most proposals and mixes slowly;
the default move here is :class:`emcee.moves.DEMove` with ``gamma0=2.0``, whose acceptance
lies inside the 0.2-0.5 target. Its measured acceptance, autocorrelation time and chain
length are in ``docs/benchmarks.md`` (``make bench``, ``benchmarks/bench_inversion.py``).

Flags (never a silent clamp): posterior piled at a range edge, a frequency outside the model's
reach, multimodal or flat posterior, and a sampler run that has not converged.
"""

from __future__ import annotations

import functools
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
    "integrated_time",
    "ensemble_sampler_class",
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
    "modes_not_validated": "the calibration's cross-validation did not validate its higher "
                           "modes at this tension (population.higher_modes_from_kN): mode 1 "
                           "alone",
    "damping_model_invalid": "the model's damping ratio is invalid where the posterior lies",
    "modes_disagree": "the joint 90 % interval missed mode 1's: the intervals were widened to "
                      "hold both (estimator.app.pipeline.reconcile_with_mode1)",
}

_UNREACHABLE_SIGMA = 4.0  # measured f this many sigma outside [min f, max f] is unreachable
_EDGE_BAND = 0.005  # fraction of the range width counted as "at the edge"
_EDGE_MASS = 0.05  # posterior mass inside the edge band that raises the edge flag
_FLAT_RATIO = 0.5  # posterior std / prior std above which the posterior is "flat"
_MODE_MASS = 0.05  # minimum mass of each mode for the multimodal flag
_VALLEY_RATIO = 0.5  # valley / lower peak density below which two peaks are separated
_ACCEPTANCE_RANGE = (0.2, 0.5)
_N_UNCERTAINTY_NODES = 513  # nodes of the tabulated model_uncertainty (smooth in N)
_MAP_SUBGRID = 65  # points of the sub-grid that polishes the MAP between two grid cells
# Typical integrated autocorrelation time (steps) of DEMove(gamma0=2.0) on a 1-D posterior
# (4.3 measured on a Gaussian); the first run is tau_factor times a little less than this, and
# the measured tau decides how many steps follow.
_TAU_FIRST_GUESS = 3.0
_TOP_UP_MARGIN = 1.05  # a top-up run aims this much past tau_factor * tau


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
        """User-facing JSON-ready dict; tensions in kN under ``"tension_kN"``.

        Returns
        -------
        dict
            ``tension_kN: {median, mean, std, ci90, ci68, map}`` (kN), the sampler
            diagnostics (``method, converged, tau, acceptance, chain_length, n_walkers,
            n_samples``), ``flags``, ``warnings``, ``observables`` and ``model_check``.
        """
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
        """One-row summary as a :class:`pandas.Series`, tensions in kN.

        Returns
        -------
        pandas.Series
            Median, mean, std, 90 % interval and MAP (kN), method and convergence.
        """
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
    """``n_grid`` as an int >= 101, or an InversionError."""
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
        # reach() depends on the measurements only, and both the reach flags and the model
        # check ask for it: compute it once (a pure function of this likelihood).
        self.likelihood.reach = functools.lru_cache(maxsize=1)(self.likelihood.reach)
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
        """Tension (N) at cumulative probability ``q`` by linear interpolation of the CDF."""
        return np.interp(q, self.cdf, self.tension_N)


def integrated_time(chain: np.ndarray, c: float = 5.0) -> float:
    """Integrated autocorrelation time of an ensemble's 1-D chain, in steps.

    The estimator of emcee's autocorrelation guide (:func:`emcee.autocorr.integrated_time`):
    the normalised autocorrelation function of each walker, averaged over the walkers, summed
    with Sokal's automatic window (the smallest M >= c tau(M)); here one batched FFT over all
    walkers instead of one per walker.

    Parameters
    ----------
    chain : numpy.ndarray
        Shape (n_steps, n_walkers).
    c : float
        Window constant (5 as in emcee).

    Returns
    -------
    float
        tau in steps; NaN when a walker never moved.
    """
    from emcee.autocorr import auto_window

    x = np.asarray(chain, dtype=float)
    n = x.shape[0]
    size = 1 << (2 * n - 1).bit_length()
    x = x - x.mean(axis=0)
    spec = np.fft.rfft(x, n=size, axis=0)
    acf = np.fft.irfft(spec * np.conj(spec), n=size, axis=0)[:n]
    with np.errstate(invalid="ignore", divide="ignore"):
        acf = acf / acf[0]
    rho = acf.mean(axis=1)
    if not np.all(np.isfinite(rho)):
        return math.nan
    taus = 2.0 * np.cumsum(rho) - 1.0
    return float(taus[auto_window(taus, c)])


@functools.cache
def ensemble_sampler_class():
    """:class:`emcee.EnsembleSampler` without the copy of its generator state at every step.

    emcee stores ``RandomState.get_state()`` in the State after each step (about 0.3 ms, 40 %
    of a step here) only so that a State handed back to ``run_mcmc`` can restore it; handed
    back to the same sampler, the generator already is in that state, and emcee documents that
    a state it cannot set "lets the generator stay in its current state". The stream, and so
    the chain for a given seed, is the same.
    """
    import emcee

    class Sampler(emcee.EnsembleSampler):
        @property
        def random_state(self):
            return None

        @random_state.setter
        def random_state(self, state):
            if state is not None:
                self._random.set_state(state)

    return Sampler


def _trapezoid_cumulative(y, x):
    """Cumulative trapezoid integral of ``y`` over ``x``, starting at 0 (same length)."""
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))
    return out


def _polish_map(problem: _Problem, nodes: np.ndarray, lp: np.ndarray) -> float:
    """MAP between the grid nodes: the log posterior on a finer sub-grid of the two cells
    around the grid maximum, then the vertex of the parabola through the best three points
    (it lies between them since the middle one is the largest): one vectorised call instead
    of a scalar optimiser's dozen single-point calls."""
    i = int(np.argmax(lp))
    a, b = nodes[max(i - 1, 0)], nodes[min(i + 1, nodes.size - 1)]
    best_n, best_lp = float(nodes[i]), float(lp[i])
    if not b > a:
        return best_n
    sub = np.linspace(a, b, _MAP_SUBGRID)
    lp_sub = problem.log_posterior(sub)
    j = int(np.argmax(lp_sub))
    if lp_sub[j] > best_lp:
        best_n, best_lp = float(sub[j]), float(lp_sub[j])
    if 0 < j < sub.size - 1 and np.all(np.isfinite(lp_sub[j - 1:j + 2])):
        y0, y1, y2 = lp_sub[j - 1:j + 2]
        curv = y0 - 2.0 * y1 + y2
        if curv < 0:
            h = sub[1] - sub[0]
            best_n = float(sub[j] + 0.5 * h * (y0 - y2) / curv)
    return best_n


def _grid(problem: _Problem, n_grid: int) -> _Grid:
    """The normalised posterior on a grid (N), refined over the region holding its mass."""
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

    map_N = _polish_map(problem, fine, lp)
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
    """Standard deviation (N) of the prior over the tension range (uniform or given)."""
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


def _walker_start(problem: _Problem, grid: _Grid, rng, n_walkers: int) -> np.ndarray:
    """Walker start tensions (N) in the stationary distribution: a stratified draw from the
    grid posterior, one walker per 1/n_walkers of its mass. A chain started there needs no
    burn-in, so every step is kept (emcee's guide: burn-in only removes the memory of a poor
    start)."""
    low, high = problem.tension_range_N
    u = (rng.permutation(n_walkers) + rng.random(n_walkers)) / n_walkers
    start = np.clip(grid.quantile(u), low, high)
    ok = np.isfinite(problem.log_posterior(start))
    start[~ok] = grid.map_N
    return start


def _tabulated_log_prob(problem: _Problem, grid: _Grid) -> Callable:
    """The walkers' vectorised log posterior: tabulated on the refined grid (n_grid nodes
    over the region holding the mass, where it is smooth: linear interpolation), exact
    outside it. Per call this costs microseconds instead of a millisecond of small-array
    work, which keeps one signal within the 0.3 s budget."""
    nodes, table = grid.tension_N, grid.log_post

    def log_prob(theta):
        n = theta[:, 0]
        inside = (n >= nodes[0]) & (n <= nodes[-1])
        out = np.interp(n, nodes, table)
        if not np.all(inside):
            out[~inside] = problem.log_posterior(n[~inside])
        return out

    return log_prob


def _run_until_converged(sampler, state, chunk_steps: int, max_steps: int,
                         tau_factor: float) -> tuple[int, float, bool]:
    """Run the sampler until the chain is ``tau_factor`` autocorrelation times long.

    emcee's guide: the chain must be at least tau_factor = 50 integrated autocorrelation
    times long for tau, and the posterior summaries, to be trusted. A first run of
    tau_factor times a typical tau, then top-ups to what the measured tau asks for,
    re-measured after each, up to ``max_steps``. Returns (steps run, tau in steps,
    converged); a NaN tau (a walker that never moved) is not converged.
    """
    tau, converged = math.nan, False
    n_steps = 0
    steps = min(max(chunk_steps, int(math.ceil(tau_factor * _TAU_FIRST_GUESS))), max_steps)
    while steps > 0:
        state = sampler.run_mcmc(state, steps, progress=False)
        n_steps += steps
        tau = integrated_time(sampler.get_chain()[:, :, 0])
        if math.isfinite(tau) and n_steps >= tau_factor * tau:
            converged = True
            break
        want = (int(math.ceil(_TOP_UP_MARGIN * tau_factor * tau)) - n_steps
                if math.isfinite(tau) else chunk_steps)
        steps = min(max(want, chunk_steps), max_steps - n_steps)
    return n_steps, tau, converged


def estimate_tension(bolt, measurements, *, rng=None, prior=None, method="emcee",
                     use_damping=True, n_walkers=32, moves=None, chunk_steps=16,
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
        Least number of steps of a run between two autocorrelation checks (the first run is
        at least ``tau_factor`` x 3 steps; each later one what the measured tau still asks).
    max_steps : int
        Cap on the steps per walker; a run that reaches it unconverged is flagged.
    n_grid : int
        Points of the refined grid: its posterior gives the start, the tabulated log
        posterior the walkers move on, the MAP and the flags.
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
    start = _walker_start(problem, grid, rng, n_walkers)
    if moves is None:
        moves = emcee.moves.DEMove(gamma0=2.0)
    sampler = ensemble_sampler_class()(n_walkers, 1, _tabulated_log_prob(problem, grid),
                                       vectorize=True, moves=moves)
    state = emcee.State(start[:, None],
                        random_state=np.random.RandomState(
                            int(rng.integers(2**32 - 1))).get_state())
    n_steps, tau, converged = _run_until_converged(sampler, state, chunk_steps, max_steps,
                                                   tau_factor)
    chain = sampler.get_chain()[:, :, 0]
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
    logger.debug("emcee: %d steps, tau %.2f, acceptance %.3f", n_steps, tau, acceptance)
    return _summary(problem, grid, samples, "emcee", np.median(samples), np.mean(samples),
                    np.std(samples, ddof=1), np.quantile(samples, [0.16, 0.84]),
                    np.quantile(samples, [0.05, 0.95]), grid.map_N, converged=converged,
                    tau=tau, acceptance=acceptance, chain_length=int(chain.shape[0]),
                    n_walkers=n_walkers)
