"""Tracking the tension of one bolt across tightening steps: filterpy UKF + RTS smoother.

This goes beyond the paper (which inverts each tap on its own); nothing here is from it.

State
    ``x = (s, w_1, ..., w_r)``. ``s`` is the tension: ``"log_tension"`` (default): s = ln(N /
    1 N), where the lowest mode's f(N) is close to linear, so the unscented transform
    linearises it well and no sigma point falls at a negative tension; ``"tension"``: s = N.
    ``w`` is the bolt's own offset from its type, standardized (prior ``N(0, I)``): a bolt's
    deviation from the type's mean curves persists through its whole sequence
    (docs/population.md, section Tracking). It reaches the observables as ``F(N) w``:

    - with the population's factor form (config ``population.random_effects_design`` ...,
      :meth:`~estimator.model.config.Population.persistent_factors`): the calibration's
      random effects and mean-curve coefficients, ``A(N) x`` with ``x ~ N(0, B)``,
      ``A = [Z | J]``, ``B = blockdiag(Sigma (n + 1)/n, C)`` (a new bolt's predictive, as in
      the likelihood). So the offsets at two tensions are correlated as
      ``A(N1) B A(N2)^T``: the boundary random effects that dominate at 1 kN are the same
      bolt's at 40 kN, and nothing decorrelates. ``F = A B^1/2 V`` on the principal
      components V of ``A B^1/2`` (over the population's tension grid, in tap-std units) that
      the sequence's observables see; components under :data:`PCA_DROP_RMS` tap std are left
      out and their variance added to R. These components are constant over the steps. The
      share ``tap_persistent_share`` of the calibration's tap variance that is the bolt's own
      smooth misfit (not tap scatter) is one more component per observable, AR(1) in ln N
      (correlation ``exp(-|d ln N| / 1.5)``), taken out of R. The same AR(1) state carries
      the type's mean-curve discrepancy (Eq. D1): the calibration's mean-curve variance
      ``diag(J C J^T)(N)`` (``mean_cov``) once more, so that the component of observable i
      has the std ``a_i(N) = sqrt(s_i t_i^2 + [J C J^T]_ii(N))`` (t_i: tap std, s_i:
      tap_persistent_share). Why: ``J dtheta`` lets the mean curves err only
      along the k coefficient directions of the linearised fit, while a type calibrated on
      a few bolts of a nonlinear population has mean curves that are off by about their
      own uncertainty in shapes J does not span (M12x140 against 300 bolts of its physical
      world: ln f1 off by 3x its J C J^T std from 1 to 40 kN, ln zeta1 by 2x). The
      discrepancy is carried whatever the share: the training bolts' residuals cannot show
      an error of the mean curves, which is common to all of them
      (:data:`MEAN_DISCREPANCY_SHARE`);
    - without it (older configs), and on axes the population does not cover: ``F = L(N)``,
      the Cholesky factor of the persistent covariance (between-bolt + mean curve,
      :meth:`~estimator.inference.likelihood.TensionLikelihood.persistent_covariance`), AR(1)
      in ln N with correlation ``exp(-|d ln N| / 1.5)`` (:data:`OFFSET_CORRELATION_LENGTH`).

    Repeated steps therefore do not average a persistent bias away: they learn it, once.

Process model (monotone tightening prior)
    ``N_k = N_{k-1} + D_k`` with the increment ``D_k >= 0`` half-normal of scale s
    (``increment_scale_N``), moment-matched to a Gaussian of mean ``d = s*sqrt(2/pi)`` and
    variance ``q = s**2 * (1 - 2/pi)`` (:func:`process_model`). With ``monotone=False``:
    d = 0, q = s**2 (random walk). Tension state: ``x' = x + d``, ``Q = q``; log state:
    ``x' = ln(exp(x) + d)`` with ``Q_k = q / (N_k + d)**2`` (delta method) at the filtered
    median. The offset: constant (the population's factor components), or AR(1)
    ``u' = rho u + e``, ``cov(e) = (1 - rho**2) I`` (the misfit share, and the Cholesky-factor
    offset of configs without the factor form).

Measurement (the shared likelihood, :mod:`estimator.inference.likelihood`)
    ``z = (ln f_k of the step's modes, ln zeta_1)``, mean ``mu(N) + F(N) w``; the noise R holds
    only the tap-to-tap part and the step's identification variances. The observables and
    their gating (higher modes only where the calibration covers them) are the inversion's.
    Sigma points beyond the calibrated range use the model extended linearly in N.

Update (iterated posterior linearisation)
    Iteration 1 is filterpy's UKF update (statistical linearisation about the prior); with
    ``n_iterations > 1`` it is repeated as an iterated posterior linearisation filter
    (Garcia-Fernandez et al., IEEE TSP 63(19), 2015) in information form, until the mean moves
    by less than 1e-5 std (every state component).

Start
    With ``initial_mean_N`` / ``initial_std_N`` the prior applies at step 0. Without them the
    first measured step's posterior (its likelihood under the range prior) starts a Gaussian
    sum: bins of :data:`START_COMPONENT_WIDTH` in ln N, each weighted by its posterior mass,
    s from the bin's moments and w from the Gaussian conditional ``w | N, z``. Each component
    is a UKF; the components are weighted by their innovation likelihoods as the steps come
    in (one whose weight falls under :data:`PRUNE_WEIGHT` of the likeliest is dropped), and
    the reported filtered and smoothed states are the mixture's moments. A low-tension first
    tap that looks like a high tension (a bolt whose boundary is its own) is thus recovered
    by the later steps instead of being tracked many std away.

Innovation check (NIS, interface 3)
    At every measured step, ``NIS = y^T S^-1 y`` of the innovation y against the one-step
    prediction; with several components, the NIS whose chi-square tail is the mixture's
    (the weighted sum of the components' tails). The first measured step without a prior has
    no prediction: its statistic is the profile ``min_N e^T S^-1 e`` (offset at its prior),
    with one degree of freedom fewer, not the type's prediction at a tension taken from the
    same data. A step whose NIS exceeds the chi-square 99.9 % point for its degrees of
    freedom is ``inconsistent``; when more than half of the steps checked against a
    prediction (every measured step but a first one without a prior) are, the files do not
    look like one bolt being tightened. Under the monotone model such a step is left out of
    the track (a validation gate, per start component: the component keeps its prediction,
    and the
    step's innovation likelihood still weighs it): a tap of another bolt in a declared
    sequence no longer drags the track, so the bolt's own later steps are judged against
    its own track (before, the step after a slack bolt's tap inside a 22-36 kN sequence had
    NIS 140 and was flagged too; now 0.6). A random walk has no drift that would bring a
    rejected prediction back to the data, so there the step is flagged but used. A step whose
    update fails (a singular innovation covariance) is not used and is flagged, and a step
    whose filtered or smoothed tension leaves the range by more than half its width is
    flagged ``track_diverged``.

Smoothing
    The unscented RTS smoother of :meth:`filterpy.kalman.UnscentedKalmanFilter.rts_smoother`
    (its formulas, in :func:`_rts_step`), one backward step at a time with that step's Q_k
    (filterpy 2.0 ignores its ``Qs`` argument, rlabbe/filterpy#287).

Cost
    11-14 ms CPU per step on a 10-step M12x260 sequence (16-18 ms on M12x140), from 24 /
    31-35 ms (``benchmarks/bench_tracking.py``; CPU time, load adds to it): the steps'
    observables are read without building each step's likelihood tables, the union's mean
    table is interpolated for all observables at once, sigma points, fx and the smoother step
    act on all sigma points at once, and the small solves go to LAPACK directly (same results
    to 1e-9). Re-measured on 2026-12-21 (the same bench, alternating runs, load 9-12):
    2.9-3.4 ms (M12x260) and 4.1-4.3 ms (M12x140) before the mean-curve discrepancy, the
    gate and the positive-definite floor, 3.1-3.6 and 4.1-4.6 ms after.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import InversionError
from estimator.inference.inversion import grid_posterior
from estimator.inference.likelihood import (
    ModalMeasurement,
    TensionLikelihood,
    as_measurements,
    surrogate_of,
)
from estimator.validation import (
    as_finite_array,
    as_float,
    as_nonnegative,
    as_positive,
    as_positive_int,
)

__all__ = ["TrackResult", "track_tension", "process_model", "increment_scale_from_estimates",
           "STATES", "NIS_PROBABILITY"]

logger = logging.getLogger(__name__)

STATES = ("log_tension", "tension")
#: A step is inconsistent when its NIS exceeds this chi-square quantile.
NIS_PROBABILITY = 0.999
#: Correlation length (in ln N) of a bolt's offset from its type: the offset is the same at
#: taps of one tension and decorrelates as exp(-|d ln N| / l) (the boundary dominates at low
#: tension, the common frequency scale at high tension).
OFFSET_CORRELATION_LENGTH = 1.5
_ITER_TOL = 1e-3  # iterated update stops when the mean moves by less than this many std
# (a thousandth of a std changes no reported digit; tighter, the iteration can cycle at the
# 1e-4 std level on a sharply curved f(N) and would be flagged as not converged)
_CHOL_JITTER = 1e-14  # added to the persistent covariance before its Cholesky factor
#: Principal components of the population's persistent offset whose RMS over the tension
#: grid is under this many tap stds are left out of the state (their variance goes to R).
PCA_DROP_RMS = 0.05
#: Multiplier of the type's mean-curve variance (population ``mean_cov``, diag J C J^T)
#: that the tracker carries a second time as a smooth discrepancy of the mean curves outside
#: the span of J (AR(1) in ln N, Eq. D1 of the module doc); dimensionless. 0 gives the
#: tracker of commit 80a85d7 back. Not gated by the persistent share since 2026-12-21
#: (third session): the mean curves' error is the sampling error of the type's mean over n
#: bolts, common to every training bolt and absorbed by theta, so their residuals cannot show
#: it. M12x260 recalibrated on 4 fresh training draws (share 0 in every frequency), modes
#: 1-3, 300 steps each: flags 31, 22, 20, 20 -> 9, 5, 12, 10; worst per-step NEES 139, 23,
#: 21, 45 -> 4.8, 4.6, 8.8, 27 (benchmarks/bench_recalibration.py).
MEAN_DISCREPANCY_SHARE = 1.0
#: Width in ln N of the Gaussian components of the state after the first measured step,
#: the lowest tension they cover (fraction of the range's top) and the smallest weight kept
#: (see _start_from_posterior).
START_COMPONENT_WIDTH = 0.6
START_LOW_FRACTION = 0.01
START_MIN_WEIGHT = 1e-6
#: A component whose weight falls under this fraction of the likeliest one's is dropped.
PRUNE_WEIGHT = 1e-6
_START_POINTS = 1200  # grid points of the first step's posterior (twice: range, bulk)
_STEP_DT = 1.0  # filterpy's dt of one step (the process model fx does not use it)
#: Largest variance of one step's transition in ln N: that of a tension uniform in ln N over
#: the two decades [START_LOW_FRACTION, 1] x the range's top, the widest a step can be
#: unsure of where the tension went.
LOG_STEP_VAR_MAX = math.log(1.0 / START_LOW_FRACTION) ** 2 / 12.0


def _solve(a, b):
    """``numpy.linalg.solve(a, b)`` for one small system (b 2-D): LAPACK gesv, the routine
    numpy calls, without numpy's per-call overhead (4 of these per update iteration)."""
    from scipy.linalg.lapack import dgesv

    _, _, x, info = dgesv(a, b)
    if info != 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return x


def _inv(a):
    """``numpy.linalg.inv(a)`` of one small matrix (gesv against the identity, as numpy)."""
    return _solve(a, np.eye(a.shape[0]))


def _cholesky(a):
    """``numpy.linalg.cholesky(a)`` (lower factor) of one small matrix: LAPACK potrf."""
    from scipy.linalg.lapack import dpotrf

    c, info = dpotrf(a, lower=1, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError("Matrix is not positive definite")
    return c


@dataclass(frozen=True)
class TrackResult:
    """Filtered and smoothed tension at every step of one tightening sequence.

    Attributes
    ----------
    step : numpy.ndarray of int
        Step index 0..n-1, in the order given.
    measured : numpy.ndarray of bool
        True where the step had a measurement (False: predicted only).
    filtered_mean_N, filtered_std_N : numpy.ndarray
        Filtered mean and standard deviation of the tension after each step, N.
    smoothed_mean_N, smoothed_std_N : numpy.ndarray
        RTS-smoothed mean and standard deviation (all steps' data), N.
    increment_scale_N : float
        Scale s of the between-step increment prior, N.
    monotone : bool
        Whether the half-normal (tightening) increment prior was used.
    flags, warnings : tuple of str
        Short codes and clear messages about the run.
    state : str
        ``"log_tension"`` or ``"tension"``.
    filtered_state_mean, filtered_state_std, smoothed_state_mean, smoothed_state_std :
        numpy.ndarray
        The filter's tension state: ln(N / 1 N) (dimensionless) for the log state, N for the
        tension state.
    nis : numpy.ndarray
        Normalized innovation squared of each step (NaN without a measurement).
    nis_dof : numpy.ndarray of int
        Observables of each step (0 without a measurement).
    nis_threshold : numpy.ndarray
        Chi-square :data:`NIS_PROBABILITY` point for that dof (NaN without a measurement).
    step_status : tuple of str
        ``"ok"``, ``"inconsistent"`` (nis > threshold) or ``""`` (no data), per step.
    observables : tuple of str
        The sequence's observables (axes of the offset state).
    offset_mean, offset_std : numpy.ndarray or None
        Smoothed persistent offset of the bolt, ``F(N) w`` at the last step (the mixture of
        the start components), per observable (log units).
    """

    step: np.ndarray
    measured: np.ndarray
    filtered_mean_N: np.ndarray
    filtered_std_N: np.ndarray
    smoothed_mean_N: np.ndarray
    smoothed_std_N: np.ndarray
    increment_scale_N: float
    monotone: bool
    flags: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    state: str = "log_tension"
    filtered_state_mean: np.ndarray | None = None
    filtered_state_std: np.ndarray | None = None
    smoothed_state_mean: np.ndarray | None = None
    smoothed_state_std: np.ndarray | None = None
    nis: np.ndarray | None = None
    nis_dof: np.ndarray | None = None
    nis_threshold: np.ndarray | None = None
    step_status: tuple[str, ...] = ()
    observables: tuple[str, ...] = ()
    offset_mean: np.ndarray | None = None
    offset_std: np.ndarray | None = None

    def to_pandas(self):
        """Per-step table with the NIS check.

        Returns
        -------
        pandas.DataFrame
            Indexed by ``step``; columns ``measured`` (bool), ``filtered_tension_kN``,
            ``filtered_tension_kN_std``, ``tracked_tension_kN`` and ``tracked_tension_kN_std``
            (smoothed; all kN), ``nis`` (dimensionless, NaN without a measurement) and
            ``tracking`` (the step status).
        """
        import pandas as pd

        return pd.DataFrame({
            "measured": self.measured,
            "filtered_tension_kN": self.filtered_mean_N / N_PER_KN,
            "filtered_tension_kN_std": self.filtered_std_N / N_PER_KN,
            "tracked_tension_kN": self.smoothed_mean_N / N_PER_KN,
            "tracked_tension_kN_std": self.smoothed_std_N / N_PER_KN,
            "nis": self.nis,
            "tracking": list(self.step_status),
        }, index=pd.Index(self.step, name="step"))

    def to_dict(self) -> dict:
        """JSON-ready dict of the track.

        Returns
        -------
        dict
            ``steps``: per step ``step``, ``measured`` and the ``filtered_tension_kN`` and
            ``tracked_tension_kN`` (smoothed) ``{"mean", "std"}``, kN; ``tracking``:
            ``{"status": [...], "nis": [...]}`` (NIS dimensionless, ``None`` without a
            measurement); ``state``; ``increment_scale_kN`` (kN); ``monotone``; ``flags``
            and ``warnings`` (lists of str).
        """
        nis = [None if not math.isfinite(v) else float(v) for v in self.nis]
        return {
            "steps": [
                {"step": int(k), "measured": bool(m),
                 "filtered_tension_kN": {"mean": fm / N_PER_KN, "std": fs / N_PER_KN},
                 "tracked_tension_kN": {"mean": sm / N_PER_KN, "std": ss / N_PER_KN}}
                for k, m, fm, fs, sm, ss in zip(
                    self.step, self.measured, self.filtered_mean_N.tolist(),
                    self.filtered_std_N.tolist(), self.smoothed_mean_N.tolist(),
                    self.smoothed_std_N.tolist(), strict=True)
            ],
            "tracking": {"status": list(self.step_status), "nis": nis},
            "state": self.state,
            "increment_scale_kN": self.increment_scale_N / N_PER_KN,
            "monotone": bool(self.monotone),
            "flags": list(self.flags),
            "warnings": list(self.warnings),
        }


def process_model(increment_scale_N, monotone=True) -> tuple[float, float]:
    """Drift and variance of the Gaussian between-step increment used by the UKF.

    Parameters
    ----------
    increment_scale_N : float
        Scale s of the increment prior, N (> 0).
    monotone : bool
        True: half-normal increment (tightening only), moment-matched to
        mean ``s*sqrt(2/pi)`` and variance ``s**2 * (1 - 2/pi)``. False: zero-mean random
        walk of std s.

    Returns
    -------
    drift_N : float
        Mean increment per step, N.
    variance_N2 : float
        Increment variance (the process noise Q of the tension state), N**2.
    """
    s = as_positive(increment_scale_N, "increment_scale_N", error=InversionError)
    if monotone:
        return s * math.sqrt(2.0 / math.pi), s * s * (1.0 - 2.0 / math.pi)
    return 0.0, s * s


def increment_scale_from_estimates(medians_N, stds_N, tension_range_N, steps=None) -> float:
    """Half-normal increment scale s (N) for :func:`track_tension`, from per-step estimates.

    The estimates are used twice (here, then by the filter), but only through one summary
    (the total rise): a seeded Monte Carlo (``tests/test_tracking.py``,
    ``test_reusing_the_medians_is_harmless``) finds the tracked 90 % coverage and RMSE with
    this scale within 6 points and 10 % of those with the true scale of the prior.

    The half-normal mean ``s*sqrt(2/pi)`` is set to the sequence's average rise per step
    (range of the per-step medians over the number of steps between them), floored by the
    typical (median) per-step posterior std and by 1 % of the range width. A seeded Monte
    Carlo on the real bolts (``benchmarks/bench_inversion.py``) found the half-normal
    maximum-likelihood scale ``sqrt(mean(increment**2))`` no better (RMSE within 0.5 %).

    Parameters
    ----------
    medians_N : array_like
        Per-step tension estimates (posterior medians), N, in step order.
    stds_N : array_like
        Their posterior standard deviations, N (same length).
    tension_range_N : (float, float)
        The bolt's calibrated range, N.
    steps : array_like, optional
        Step numbers of the estimates (default 0, 1, 2, ...): with gaps, the rise per step
        is over the span of step numbers.

    Returns
    -------
    float
        The increment scale s, N.
    """
    med = as_finite_array(medians_N, "medians_N", error=InversionError).ravel()
    std = as_finite_array(stds_N, "stds_N", error=InversionError).ravel()
    if med.shape != std.shape:
        raise InversionError(f"stds_N must have the length of medians_N ({med.size}), got "
                             f"{std.size}")
    low, high = (as_float(v, "tension_range_N", error=InversionError) for v in tension_range_N)
    width = high - low
    if not width > 0:
        raise InversionError(f"tension_range_N must be increasing, got {(low, high)}")
    if med.size < 2:
        return 0.15 * width
    step_no = (np.arange(med.size) if steps is None
               else as_finite_array(steps, "steps", error=InversionError).ravel())
    if step_no.shape != med.shape:
        raise InversionError(f"steps must have the length of medians_N ({med.size})")
    rise = (med.max() - med.min()) / max(float(step_no.max() - step_no.min()), 1.0)
    return max(rise * math.sqrt(math.pi / 2.0), float(np.median(std)), 0.01 * width)


def _as_step(item, k) -> tuple[ModalMeasurement, ...] | None:
    """One step: None or an empty sequence (predict only), else validated measurements."""
    if item is None:
        return None
    items = as_measurements(item, name=f"steps[{k}]", allow_empty=True)
    return items or None


class _Space:
    """Map between the filter state and the tension N."""

    def __init__(self, state, floor_N):
        self.log = state == "log_tension"
        self.floor_N = floor_N

    def to_N(self, x):
        """Tension, N, of state values ``x`` (ln(N / 1 N) or N)."""
        return np.exp(x) if self.log else x

    def from_moments(self, mean_N, std_N):
        """Gaussian state (mean, var) with the given tension mean and std (lognormal if log)."""
        if not self.log:
            return mean_N, std_N ** 2
        var = math.log1p((std_N / mean_N) ** 2)
        return math.log(mean_N) - 0.5 * var, var

    def from_samples(self, samples_N):
        """Gaussian state (mean, var) moment-matched to tension samples."""
        s = np.asarray(samples_N, dtype=float)
        if self.log:
            s = np.log(np.maximum(s, self.floor_N))
        return float(np.mean(s)), float(np.var(s))

    def report(self, mean, var):
        """Tension mean and std, N, of the state Gaussian(s)."""
        if not self.log:
            return mean.copy(), np.sqrt(var)
        mean_N = np.exp(mean + 0.5 * var)
        return mean_N, mean_N * np.sqrt(np.expm1(var))




@dataclass
class _Sequence:
    """The validated inputs of one tracking run."""

    items: list
    measured_steps: list
    drift: float
    q_var: float
    space: _Space
    union: TensionLikelihood
    use_damping: bool
    force_higher_modes: bool
    tension_range_N: tuple[float, float]
    flags: list
    tables: _Tables | None = None
    rho: list = dataclasses.field(default_factory=lambda: [np.ones(1)])


def _validate(bolt, steps, increment_scale_N, monotone, state, use_damping,
              force_higher_modes) -> _Sequence:
    """Check the arguments and build the sequence's shared likelihood (the offset axes)."""
    _, tension_range_N = surrogate_of(bolt)
    low, high = tension_range_N
    if state not in STATES:
        raise InversionError(f"state must be one of {STATES}, got {state!r}")
    try:
        items = [_as_step(item, k) for k, item in enumerate(steps)]
    except TypeError:
        raise InversionError(f"steps must be a sequence, got {type(steps).__name__}") from None
    if not items:
        raise InversionError("steps must hold at least one step")
    if increment_scale_N is None:
        increment_scale_N = 0.15 * (high - low)
    drift, q_var = process_model(increment_scale_N, monotone)
    measured_steps = [k for k, it in enumerate(items) if it is not None]
    union = _union_likelihood(bolt, items, use_damping, force_higher_modes)
    # ln N needs N > 0: tensions below 1e-6 of the range width count as that floor.
    space = _Space(state, max(low, 1e-6 * (high - low)))
    return _Sequence(items, measured_steps, drift, q_var, space, union, bool(use_damping),
                     bool(force_higher_modes), tension_range_N, [],
                     None if union is None else _Tables(union))


def _union_likelihood(bolt, items, use_damping, force_higher_modes):
    """Likelihood over every observable the sequence holds (one measurement per mode)."""
    by_mode: dict[int, ModalMeasurement] = {}
    for item in items:
        for m in item or ():
            best = by_mode.get(m.mode)
            if best is None or (best.damping_ratio is None and m.damping_ratio is not None):
                by_mode[m.mode] = m
    if not by_mode:
        return None
    return TensionLikelihood(bolt, list(by_mode.values()), use_damping=use_damping,
                             force_higher_modes=force_higher_modes)


class _Tables:
    """Fast h(x) ingredients over the union axes: the likelihood's tabulated mean, extended
    linearly in N beyond the range, and the factor F(N) of the persistent offset (``F w``,
    ``w ~ N(0, I)``), interpolated elementwise from its nodes (both smooth in N).

    With the population's factor form (:meth:`~estimator.model.config.Population.
    persistent_factors`) F is ``A(N) B^1/2 V`` on the population axes: the bolt's random
    effects and the mean curves' coefficients, projected on the principal components V
    that the sequence's observables can see (the rest, under :data:`PCA_DROP_RMS` tap std,
    goes to R as ``dropped_var``), fully persistent (``ar`` False). Otherwise, and on the
    axes the population does not cover, F is the Cholesky factor L(N) of the persistent
    covariance and the offset is AR(1) in ln N (``ar`` True)."""

    def __init__(self, union: TensionLikelihood):
        self.union = union
        self.low, self.high = union.tension_range_N
        h = 1e-3 * (self.high - self.low)
        edge = union.mean(np.array([self.low, self.low + h, self.high - h, self.high]))
        self.edge = edge[:, [0, 3]]
        self.slope = np.stack([(edge[:, 1] - edge[:, 0]) / h, (edge[:, 3] - edge[:, 2]) / h],
                              axis=1)
        d = len(union.names)
        self.nodes_N = union.nodes_N
        self.d = d
        pop = union.population
        ip = [i for i, j in enumerate(union.pop_index) if j >= 0]
        self.tap_var = np.array(union.tap_var, dtype=float)
        if pop is not None and ip and getattr(pop, "has_factors", False):
            factor, ar, dropped = self._structured(union, pop, ip)
        else:
            pers = union.persistent_table + _CHOL_JITTER * np.eye(d)[None]
            factor, ar, dropped = np.linalg.cholesky(pers), np.ones(d, bool), np.zeros(d)
        self.structured = not bool(np.all(ar))
        self.r = factor.shape[2]
        self.factor = factor.reshape(self.nodes_N.size, d * self.r)
        self.ar = ar
        self.dropped_var = dropped
        # The union's mean table (TensionLikelihood.mean: np.interp of each row of
        # mean_table in u = sqrt(N / u_scale) at u_nodes), interpolated for all rows at once;
        # np.interp per row was a quarter of a track's CPU time. Same values; the union's own
        # mean() if it has no table.
        table = getattr(union, "mean_table", None)
        self._u = None
        if table is not None and hasattr(union, "u_nodes") and hasattr(union, "u_scale"):
            self._u = np.asarray(union.u_nodes, dtype=float)
            self._u_scale = float(union.u_scale)
            self._mu_table = np.asarray(table, dtype=float).T.copy()  # (n_u, d)
            with np.errstate(invalid="ignore"):
                self._mu_slope = (np.diff(self._mu_table, axis=0)
                                  / np.diff(self._u)[:, None])
            self._mu_nan = bool(np.isnan(self._mu_table).any())

    def _union_mean(self, inside):
        """``union.mean(inside)`` (d, n): np.interp's formula and its NaN and end rules."""
        if self._u is None:
            return self.union.mean(inside)
        u_nodes = self._u
        u = np.sqrt(np.maximum(inside, 0.0) / self._u_scale)
        j = np.minimum(np.maximum(np.searchsorted(u_nodes, u, side="right") - 1, 0),
                       u_nodes.size - 2)
        if self._mu_nan:
            with np.errstate(invalid="ignore"):
                out = self._mu_slope[j] * (u - u_nodes[j])[:, None] + self._mu_table[j]
            # np.interp returns the node's value at a node (its NaN rules)
            exact = u == u_nodes[j]
            if exact.any():
                out[exact] = self._mu_table[j[exact]]
        else:
            out = self._mu_slope[j] * (u - u_nodes[j])[:, None] + self._mu_table[j]
        if u.min() <= u_nodes[0]:
            low = u <= u_nodes[0]
            out[low] = self._mu_table[0]
        if u.max() >= u_nodes[-1]:
            high = u >= u_nodes[-1]
            out[high] = self._mu_table[-1]
        return out.T

    def _structured(self, union, pop, ip):
        """(F at the nodes (n, d, r), AR flags (r,), dropped variance (d,)) from the
        population's factor form on the axes ``ip``; the other axes keep L(N) and AR(1)."""
        d = len(union.names)
        jp = [union.pop_index[i] for i in ip]
        nodes = self.nodes_N
        design, cov = pop.persistent_factors(nodes)  # (n, d_pop, p), (p, p)
        # A NEW bolt's random effects: the likelihood's predictive scale (n + 1) / n of a
        # between-bolt covariance estimated from n bolts (population_predictive). Not the
        # Student-t's covariance (dof / (dof - 2) more, 2.4 for 5 bolts): tried on the shipped
        # types and on 6 recalibrated ones, it moved the NEES both ways (mode 1 of M12x260 draw
        # 3: 2.26 -> 2.03, of M12x140 draw 1: 1.49 -> 1.62) and cost up to 8 % in RMSE.
        q = pop.random_effects_cov.shape[0]
        cov[:q, :q] *= getattr(getattr(union, "predictive", None), "between_scale", 1.0)
        lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
        half = vec * np.sqrt(np.clip(lam, 0.0, None))  # B^1/2
        rows = design[:, jp, :] @ half  # (n, m, p)
        # Principal components in tap-std units over the population grid inside the range.
        grid = pop.tension_N[(pop.tension_N >= self.low) & (pop.tension_N <= self.high)]
        g_design, _ = pop.persistent_factors(grid if grid.size else nodes)
        white = 1.0 / np.sqrt(union.tap_var[ip] + 1e-300)
        m_stack = (g_design[:, jp, :] @ half) * white[None, :, None]
        _, sv, vt = np.linalg.svd(m_stack.reshape(-1, half.shape[1]), full_matrices=False)
        rms = sv / math.sqrt(m_stack.shape[0])
        keep = rms > PCA_DROP_RMS
        v_keep, v_drop = vt[keep].T, vt[~keep].T
        other = [i for i in range(d) if i not in ip]
        # The share of the calibration's "tap" variance that is the bolt's own smooth misfit
        # beyond the random effects (unknown: all of it, the safe side): AR(1) in ln N.
        share = (np.ones(len(ip)) if pop.tap_persistent_share is None
                 else np.asarray(pop.tap_persistent_share, dtype=float)[jp])
        # The type's mean-curve discrepancy (Eq. D1 of the module doc): the mean curves'
        # error has the size the calibration measured (diag J C J^T, mean_cov) but not
        # necessarily the shape of the k coefficient directions J: the same variance once
        # more, as a smooth function of N in the same AR(1) state as the misfit share.
        disc = (MEAN_DISCREPANCY_SHARE
                * np.clip(np.einsum("nii->ni", pop.covariance_at(nodes)[1])[:, jp], 0.0,
                          None))  # (n, m), log units squared
        misfit = [(i, sh, disc[:, c]) for c, (i, sh) in enumerate(zip(ip, share, strict=True))
                  if sh > 0 or np.any(disc[:, c] > 0)]
        n_pc = int(keep.sum())
        r = n_pc + len(misfit) + len(other)
        factor = np.zeros((nodes.size, d, r))
        factor[:, ip, :n_pc] = rows @ v_keep
        dropped = np.zeros(d)
        dropped[ip] = np.max(np.sum((rows @ v_drop) ** 2, axis=2), axis=0)
        for c, (i, sh, var_disc) in enumerate(misfit, start=n_pc):
            factor[:, i, c] = np.sqrt(sh * union.tap_var[i] + var_disc)
            self.tap_var[i] = (1.0 - sh) * union.tap_var[i]
        for c, i in enumerate(other, start=n_pc + len(misfit)):
            factor[:, i, c] = np.sqrt(np.clip(union.persistent_table[:, i, i], 0.0, None))
        ar = np.zeros(r, bool)
        ar[n_pc:] = True
        return factor, ar, dropped

    def mean(self, tension_N):
        """mu (d, n) at tensions in N (any real value; linear in N beyond the range)."""
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        return self._mean(t, np.minimum(np.maximum(t, self.low), self.high))

    def _mean(self, t, inside):
        """mu (d, n) at tensions ``t`` (N), given ``t`` clipped to the range (``inside``)."""
        mu = self._union_mean(inside)
        if t.min() < self.low:
            below = t < self.low
            mu[:, below] = self.edge[:, [0]] + self.slope[:, [0]] * (t[below] - self.low)
        if t.max() > self.high:
            above = t > self.high
            mu[:, above] = self.edge[:, [1]] + self.slope[:, [1]] * (t[above] - self.high)
        return mu

    def mean_and_factor(self, tension_N):
        """(mu (d, n), L (n, d, d)) at tensions in N (any real value)."""
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        inside = np.minimum(np.maximum(t, self.low), self.high)
        mu = self._mean(t, inside)
        # Linear interpolation of every column at once (np.interp per column is the cost).
        nodes = self.nodes_N
        idx = np.minimum(np.maximum(np.searchsorted(nodes, inside, side="right") - 1, 0),
                         nodes.size - 2)
        frac = ((inside - nodes[idx]) / (nodes[idx + 1] - nodes[idx]))[:, None]
        factor = self.factor[idx] * (1.0 - frac) + self.factor[idx + 1] * frac
        return mu, factor.reshape(-1, self.d, self.r)


def _step_axes(seq: _Sequence, item) -> TensionLikelihood:
    """The observables of one step (``names``, ``z``, ``meas_var``) without the likelihood's
    tables: :meth:`TensionLikelihood.observables_like` the sequence's union likelihood (same
    bolt, population and options). Building each step's mean and covariance tables was a
    fifth of a track's CPU time, and the filter never reads them (h(x) comes from the
    union's :class:`_Tables`)."""
    return TensionLikelihood.observables_like(seq.union, item, use_damping=seq.use_damping,
                                              force_higher_modes=seq.force_higher_modes)


class _StepModel:
    """Measurement model of one step: z, R and h(x) = mu(N)[sel] + (L(N) u)[sel]."""

    def __init__(self, seq: _Sequence, bolt, item, full=True):
        lik = (TensionLikelihood(bolt, item, use_damping=seq.use_damping,
                                 force_higher_modes=seq.force_higher_modes) if full
               else _step_axes(seq, item))
        self.likelihood = lik
        names = list(seq.union.names)
        self.sel = np.array([names.index(n) for n in lik.names])
        self.names = lik.names
        self.z = lik.z.copy()
        self.r = np.diag(lik.meas_var + seq.tables.tap_var[self.sel]
                         + seq.tables.dropped_var[self.sel])
        self.seq = seq

    def drop_damping(self):
        """Leave ln zeta out of this step (the model's zeta is invalid near the prediction)."""
        keep = np.array([n != "damping_ratio" for n in self.names])
        self.sel, self.z = self.sel[keep], self.z[keep]
        self.r = self.r[np.ix_(keep, keep)]
        self.names = tuple(n for n, k in zip(self.names, keep, strict=True) if k)

    def mean_and_factor(self, tension_N):
        """Model observables over all union axes (d, n) and F(N) (n, d, r)."""
        return self.seq.tables.mean_and_factor(tension_N)

    def hx(self, x):
        """h of one state vector."""
        return self.hx_many(np.asarray(x)[None])[0]

    def hx_many(self, xs):
        """h of many state vectors (rows), shape (n, m)."""
        mu, chol = self.mean_and_factor(self.seq.space.to_N(xs[:, 0]))
        out = mu.T + np.einsum("nij,nj->ni", chol, xs[:, 1:])
        return out[:, self.sel]

    def damping_valid(self, tensions_N) -> bool:
        """Whether the model's ln zeta is finite at all these tensions."""
        if "damping_ratio" not in self.names:
            return True
        return bool(np.all(np.isfinite(self.seq.tables.mean(tensions_N)[-1])))


def _start_from_posterior(seq: _Sequence, bolt, step_model: _StepModel, item):
    """Gaussian components (x, P, weight) of the state after the first measured step, and
    its profile NIS.

    The first step's posterior (its likelihood under the range prior, uniform in N) is
    evaluated on a dense grid in s (over 1 %-100 % of the range, refined where the grid
    posterior's samples lie) and split into bins of equal width in s
    (:data:`START_COMPONENT_WIDTH` in ln N, or 1/10 of the range for the tension state),
    each a Gaussian component weighted by its mass (bins under :data:`START_MIN_WEIGHT`
    dropped): a wide or multimodal first posterior (a low-tension tap of a bolt whose
    boundary is its own) becomes a Gaussian sum whose unlikely parts later steps can revive,
    not one Gaussian that puts the truth many std away. In each bin: s from its weighted
    moments; w from the Gaussian conditional w | N, z (``E = F^T S^-1 e``,
    ``Cov = I - F^T S^-1 F`` with ``S = F F^T + R`` on the step's observables),
    moment-matched over the bin.

    The first step has no prediction to disagree with: its innovation check is the profile
    statistic ``min_N e(N)^T S(N)^-1 e(N)`` (offset at its prior), chi-square with one
    degree of freedom fewer (the tension is fitted), instead of evaluating the type's
    prediction at a tension taken from the same data.
    """
    low, high = seq.tension_range_N
    post = grid_posterior(bolt, item, use_damping=seq.use_damping, n_samples=200,
                          force_higher_modes=seq.force_higher_modes)
    lo_s, hi_s = np.quantile(post.samples_N, [0.0, 1.0])
    if seq.space.log:
        s_lo = math.log(max(low, seq.space.floor_N, START_LOW_FRACTION * high))
        grid = np.concatenate([np.linspace(s_lo, math.log(high), _START_POINTS),
                               np.linspace(math.log(max(lo_s, seq.space.floor_N)),
                                           math.log(max(hi_s, seq.space.floor_N)),
                                           _START_POINTS)])
        grid = np.unique(np.clip(grid, s_lo, math.log(high)))
        tensions = np.exp(grid)
        log_prior = grid  # uniform in N: dN = N ds
        width = START_COMPONENT_WIDTH
    else:
        grid = np.unique(np.concatenate([np.linspace(low, high, _START_POINTS),
                                         np.linspace(lo_s, hi_s, _START_POINTS)]))
        tensions, log_prior = grid, np.zeros_like(grid)
        width = 0.1 * (high - low)
    log_post = step_model.likelihood.log_likelihood(tensions) + log_prior
    spacing = np.gradient(grid) if grid.size > 1 else np.ones(1)
    weight = np.exp(log_post - np.max(log_post)) * spacing
    weight /= weight.sum()
    mu, factor = step_model.mean_and_factor(tensions)
    sel = step_model.sel
    r = factor.shape[2]
    fsel = factor[:, sel, :]  # (n, m, r)
    s_mat = fsel @ np.swapaxes(fsel, 1, 2) + step_model.r[None]
    e = step_model.z[None] - mu[sel].T  # (n, m)
    e = np.where(np.isfinite(e), e, 0.0)
    gain = np.swapaxes(fsel, 1, 2) @ np.linalg.inv(s_mat)  # (n, r, m)
    u_mean = np.einsum("ndm,nm->nd", gain, e)
    u_cov = np.eye(r)[None] - gain @ fsel
    states = np.column_stack([grid, u_mean])
    q = np.einsum("ni,ni->n", e, np.linalg.solve(s_mat, e[..., None])[..., 0])
    n_bins = max(1, math.ceil((grid[-1] - grid[0]) / width))
    edges = np.linspace(grid[0], grid[-1], n_bins + 1)
    which = np.clip(np.searchsorted(edges, grid, side="right") - 1, 0, n_bins - 1)
    components = []
    for b in range(n_bins):
        rows = which == b
        mass = float(weight[rows].sum())
        if mass < START_MIN_WEIGHT:
            continue
        w = weight[rows] / mass
        x = w @ states[rows]
        dev = states[rows] - x
        p = (w[:, None] * dev).T @ dev
        p[1:, 1:] += np.einsum("n,nij->ij", w, u_cov[rows])
        p[0, 0] = max(p[0, 0], 1e-12)
        components.append((x, p, mass))
    total = sum(c[2] for c in components)
    components = [(x, p, m / total) for x, p, m in components]
    return components, float(np.min(q))


def _iterated_update(ukf, points, z, r, step, n_iterations):
    """UKF update, then iterated posterior linearisation (see module doc).

    Returns (converged, innovation y and its covariance S against the one-step
    prediction)."""
    x_prior, p_prior = ukf.x.copy(), ukf.P.copy()
    # Iteration 1: the unscented update of filterpy's UnscentedKalmanFilter.update
    # (statistical linearisation about the prior), with h of all sigma points at once.
    h = step.hx_many(ukf.sigmas_f)
    z_pred = ukf.Wm @ h
    dz, dx0 = h - z_pred, ukf.sigmas_f - x_prior
    s_mat = _innovation_cov((ukf.Wc[:, None] * dz).T @ dz + r, r)
    gain = _solve(s_mat, ((ukf.Wc[:, None] * dx0).T @ dz).T).T
    y = z - z_pred
    ukf.x = x_prior + gain @ y
    ukf.P = p_prior - gain @ s_mat @ gain.T
    ukf.y, ukf.S = y, s_mat
    nis = (y.copy(), s_mat.copy())
    if n_iterations == 1:
        ukf.P = _positive_definite(ukf.P)
        return True, nis
    p_prior_inv = _inv(p_prior)
    info_x_prior = p_prior_inv @ x_prior
    wc = ukf.Wc[:, None]
    x, p = ukf.x.copy(), ukf.P.copy()
    for _ in range(n_iterations - 1):
        try:
            x_new, p_new = _linearised_step(ukf, points, step, z, r, x, p, p_prior_inv,
                                            info_x_prior, wc)
        except np.linalg.LinAlgError:
            # An iterate whose covariance lost positive definiteness (a sharply curved h
            # far from the data): keep the last good iterate, flagged as not converged.
            break
        if x_new is None:
            break
        moved = (np.abs(x_new - x) / np.sqrt(p_new.diagonal())).max()
        x, p = x_new, p_new
        if moved < _ITER_TOL:
            ukf.x, ukf.P = x, p
            return True, nis
    ukf.x, ukf.P = x, _positive_definite(p)
    return False, nis


def _innovation_cov(s_mat, r):
    """The innovation covariance S itself when it has a Cholesky factor; else R plus the
    positive part of S - R. The unscented weights can be negative, and where h is sharply
    curved over the sigma points (a slack bolt tracked without the monotone prior) S came out
    indefinite (eigenvalues -65 ... 3.8e17), its log-determinant -inf and the step's
    likelihood +inf; the spread of the predicted measurement cannot be negative, so only that
    part is dropped. Units of the observables squared."""
    try:
        _cholesky(s_mat)
        return s_mat
    except np.linalg.LinAlgError:
        d = s_mat - r
        lam, vec = np.linalg.eigh(0.5 * (d + d.T))
        return (vec * np.maximum(lam, 0.0)) @ vec.T + r


def _positive_definite(p):
    """``p`` itself when it has a Cholesky factor; else its symmetric part with the
    eigenvalues floored at 1e-12 of the largest (the unscented update's ``P - K S K^T`` can
    lose definiteness by rounding when a step pins the state; the next predict needs the
    factor). Units of ``p``."""
    try:
        _cholesky(p)
        return p
    except np.linalg.LinAlgError:
        lam, vec = np.linalg.eigh(0.5 * (p + p.T))
        floor = 1e-12 * max(float(lam.max()), 1e-300)
        return (vec * np.maximum(lam, floor)) @ vec.T


def _linearised_step(ukf, points, step, z, r, x, p, p_prior_inv, info_x_prior, wc):
    """One posterior-linearisation iterate (x, P) about (x, p); (None, None) when h is not
    finite at a sigma point."""
    sigmas = points.sigma_points(x, p)
    h = step.hx_many(sigmas)
    if not np.isfinite(h).all():
        return None, None
    z_mean = ukf.Wm @ h
    dh, dx = h - z_mean, sigmas - x
    p_zz = (wc * dh).T @ dh
    p_xz = (wc * dx).T @ dh  # (n, m)
    a = _solve(p, p_xz).T  # (m, n) regression slope of h on x
    b = z_mean - a @ x
    omega = p_zz - a @ p @ a.T  # spread of h about the line over the posterior
    # Information form: stable when the prior is much wider than the measurement.
    w = _solve(r + omega, np.concatenate([a, (z - b)[:, None]], axis=1))
    info = p_prior_inv + a.T @ w[:, :-1]
    p_new = _inv(0.5 * (info + info.T))
    return p_new @ (info_x_prior + a.T @ w[:, -1]), p_new


def _make_filter(seq: _Sequence, dim_x: int, alpha, beta, kappa):
    """filterpy UKF with the monotone process model on the tension component and the AR(1)
    offset (``seq.rho[0]``: its correlation over the coming step, set before each step)."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    drift = seq.drift
    rho = seq.rho
    if seq.space.log:
        def fx(x, dt):
            out = x * rho[0]
            out[..., 0] = np.log(np.exp(x[..., 0]) + drift)
            return out
    else:
        def fx(x, dt):
            out = x * rho[0]
            out[..., 0] = x[..., 0] + drift
            return out
    if kappa is None:
        kappa = max(3.0 - dim_x, 0.0)
    class _Points(MerweScaledSigmaPoints):
        # filterpy's sigma points, without its per-row loop and scipy's checks (the same
        # Cholesky factor): the predict, update and smoother all call it.
        def sigma_points(self, x, P):
            n = self.n
            x = np.asarray(x, dtype=float).reshape(n)
            lambda_ = self.alpha ** 2 * (n + self.kappa) - n
            u = _cholesky((lambda_ + n) * np.asarray(P, dtype=float)).T
            return np.concatenate([x[None], x + u, x - u])

    points = _Points(dim_x, alpha=alpha, beta=beta, kappa=kappa)
    class _Filter(UnscentedKalmanFilter):
        # fx of all sigma points at once (filterpy calls it once per point)
        def compute_process_sigmas(self, dt, fx=None, **fx_args):
            self.sigmas_f = (self.fx if fx is None else fx)(
                self.points_fn.sigma_points(self.x, self.P), dt, **fx_args)

    ukf = _Filter(dim_x=dim_x, dim_z=1, dt=_STEP_DT, hx=lambda x: x[:1], fx=fx, points=points)
    return ukf, points


def _process_noise(seq: _Sequence, x, dim_x) -> tuple[np.ndarray, np.ndarray]:
    """Q of the next transition and the state's multipliers over it (1 for s).

    The population's random effects and mean-curve coefficients are the bolt's for its
    whole sequence: multiplier 1, no noise. A Cholesky-factor offset (no factor form) is
    AR(1) in ln N, ``u' = rho u + w``, ``rho = exp(-|d ln N| / l)`` with
    l = :data:`OFFSET_CORRELATION_LENGTH` and ``cov(w) = (1 - rho**2) I``: stationary
    N(0, I), fully persistent between taps at the same tension."""
    q = np.zeros((dim_x, dim_x))
    n_now = math.exp(float(x[0])) if seq.space.log else max(float(x[0]), seq.space.floor_N)
    if seq.space.log:
        # Delta-method variance of ln(N + D) about the filtered median N = exp(x), at most
        # LOG_STEP_VAR_MAX: from a slack state a random walk's (D = 0) ratio reached 34 (a
        # std of 5.8 in ln N), its sigma points e^+-10 times the tension, and the track ran
        # off to 1e40 kN.
        q[0, 0] = min(seq.q_var / (n_now + seq.drift) ** 2, LOG_STEP_VAR_MAX)
    else:
        q[0, 0] = seq.q_var
    step = math.log((n_now + seq.drift) / n_now) if seq.drift > 0 else 0.0
    rho = math.exp(-abs(step) / OFFSET_CORRELATION_LENGTH)
    mult = np.ones(dim_x)
    ar = np.flatnonzero(seq.tables.ar) + 1 if seq.tables is not None else np.array([], int)
    mult[ar] = rho
    q[ar, ar] = 1.0 - rho * rho
    return q, mult


def _initial_prior(seq, initial_mean_N, initial_std_N, dim_x):
    """(x0, P0, start step) from the user's prior, or the range prior until the first data."""
    low, high = seq.tension_range_N
    if initial_mean_N is not None:
        mean0 = as_float(initial_mean_N, "initial_mean_N", error=InversionError)
        if not math.isfinite(mean0) or (seq.space.log and mean0 <= 0):
            raise InversionError(f"initial_mean_N must be finite"
                                 f"{' and > 0' if seq.space.log else ''}, got {mean0!r}")
        std0 = as_positive(initial_std_N, "initial_std_N", error=InversionError)
        start = None
    else:
        mean0, std0 = 0.5 * (low + high), (high - low) / math.sqrt(12.0)
        start = seq.measured_steps[0]
        if start > 0:
            seq.flags.append(("no_initial_data",
                              f"steps 0-{start - 1} precede the first measurement: their "
                              "filtered tension is the range prior, informed only by the "
                              "smoother"))
    x0, p0 = seq.space.from_moments(mean0, std0)
    x = np.zeros(dim_x)
    x[0] = x0
    p = np.eye(dim_x)
    p[0, 0] = p0
    return x, p, start


@dataclass
class _Run:
    """One Gaussian component's forward and backward pass."""

    xs: np.ndarray
    ps: np.ndarray
    qs: np.ndarray
    rhos: np.ndarray
    innovations: list  # per step: (y, S) or None
    log_lik: np.ndarray  # ln N(y; 0, S) per step (0 without an update)
    flags: list
    xs_s: np.ndarray | None = None
    ps_s: np.ndarray | None = None


@functools.lru_cache(maxsize=16)
def _gate_threshold(dof) -> float:
    """Chi-square :data:`NIS_PROBABILITY` point for ``dof`` observables (dimensionless): a
    component's update whose innovation NIS exceeds it is not applied (module doc)."""
    from scipy import stats

    return float(stats.chi2.ppf(NIS_PROBABILITY, dof))


def _gated_update(seq, ukf, points, step, n_iterations):
    """One step's measurement update of ``ukf`` in place, behind the validation gate:
    ((y, S), log-likelihood, converged), or None when it failed (the state is then the
    prediction)."""
    x_pred, p_pred = ukf.x.copy(), ukf.P.copy()
    try:
        converged, (y, s_mat) = _iterated_update(ukf, points, step.z, step.r, step,
                                                 n_iterations)
    except np.linalg.LinAlgError:
        # The unscented S is singular: sigma points far outside the range (a random walk's
        # wide prediction) where h is not a tension's. The step is not used; its NIS is
        # infinite (flagged inconsistent).
        ukf.x, ukf.P = x_pred, p_pred
        return None
    _, logdet = np.linalg.slogdet(2 * math.pi * s_mat)
    q_k = float(y @ np.linalg.solve(s_mat, y))
    # The validation gate (module doc), under the monotone model only: without a drift the
    # prediction never moves toward data it rejected, so a random walk that gated one real
    # jump (0.6 -> 9.4 kN) rejected every later step and ran off the range; its outlying
    # steps are flagged, not left out.
    if seq.drift > 0 and q_k > _gate_threshold(y.size):
        ukf.x, ukf.P = x_pred, p_pred
    ukf.P = _positive_definite(ukf.P)  # the next predict needs its factor
    return (y, s_mat), -0.5 * (q_k + logdet), converged


def _run_filter(seq, step_models, ukf, points, start, n_iterations, run, start_state=None):
    """Forward pass of one component (a generator: it yields after each step, so that the
    components advance together and an unlikely one can be dropped): filtered states,
    transition Qs and the innovations, into ``run``."""
    dim_x = ukf.x.size
    xs, ps, qs, rhos = run.xs, run.ps, run.qs, run.rhos
    innovations, log_lik = run.innovations, run.log_lik
    bad_damping, not_converged, failed = [], [], []
    for k, item in enumerate(seq.items):
        if k > 0:
            ukf.Q, seq.rho[0] = _process_noise(seq, ukf.x, dim_x)
            qs[k - 1], rhos[k - 1] = ukf.Q, seq.rho[0]
            ukf.predict()
        else:
            # filterpy's update() reuses the sigma points of predict(); step 0 has none yet.
            ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        if item is not None:
            if k == start:
                ukf.x, ukf.P = start_state[0].copy(), start_state[1].copy()
            else:
                step = copy.copy(step_models[k])  # drop_damping rebinds, never mutates
                if seq.use_damping and not step.damping_valid(
                        seq.space.to_N(ukf.sigmas_f[:, 0])):
                    step.drop_damping()
                    bad_damping.append(k)
                update = _gated_update(seq, ukf, points, step, n_iterations)
                if update is None:
                    failed.append(k)
                else:
                    innovations[k], log_lik[k], converged = update
                    if not converged:
                        not_converged.append(k)
        xs[k], ps[k] = ukf.x, ukf.P
        if k < len(seq.items) - 1:
            yield k
    flags = run.flags
    if bad_damping:
        flags.append(("damping_model_invalid",
                      f"steps {bad_damping}: the model's damping ratio is not positive near "
                      "the predicted tension; only the frequencies were used at these steps"))
    if failed:
        flags.append(("update_failed",
                      f"steps {failed}: the measurement update failed (a singular innovation "
                      "covariance: the predicted tension spread far outside the range); these "
                      "taps were not used"))
    if not_converged:
        flags.append(("update_not_converged",
                      f"steps {not_converged}: the iterated measurement update did not "
                      f"converge in {n_iterations} iterations; the last iterate is used"))
    yield len(seq.items) - 1


def _run_components(seq, bolt, components, start, make_filter, x0, p0, n_iterations):
    """Filter every start component in step, dropping one whose posterior weight falls under
    :data:`PRUNE_WEIGHT` of the likeliest; smooth the survivors."""
    n, dim_x = len(seq.items), x0.size
    runs, gens, filters = [], [], []
    step_models = {k: _StepModel(seq, bolt, item, full=False)
                   for k, item in enumerate(seq.items)
                   if item is not None and k != start}
    for x_start, p_start, _ in components:
        ukf, points = make_filter()
        ukf.x, ukf.P = x0.copy(), p0.copy()
        run = _Run(np.zeros((n, dim_x)), np.zeros((n, dim_x, dim_x)),
                   np.zeros((n, dim_x, dim_x)), np.ones((n, dim_x)), [None] * n, np.zeros(n),
                   [], np.zeros((n, dim_x)), np.zeros((n, dim_x, dim_x)))
        runs.append(run)
        filters.append(ukf)
        gens.append(_run_filter(seq, step_models, ukf, points, start, n_iterations, run,
                                (x_start, p_start)))
    log_w0 = np.log([c[2] for c in components])
    alive = list(range(len(runs)))
    for k in range(n):
        for i in alive:
            next(gens[i])
        lw = np.array([log_w0[i] + runs[i].log_lik[:k + 1].sum() for i in alive])
        lw = np.where(np.isnan(lw), -np.inf, lw)  # a component whose likelihood broke down
        keep = (lw >= lw.max() + math.log(PRUNE_WEIGHT) if np.isfinite(lw.max())
                else np.ones(lw.size, bool))  # none is likelier: keep them all
        for i, kept in zip(list(alive), keep, strict=True):
            if not kept:
                runs[i].log_lik[k + 1:] = -np.inf
                runs[i].log_lik[k] = -np.inf
                gens[i].close()
        alive = [i for i, kept in zip(alive, keep, strict=True) if kept]
    for i in alive:
        run = runs[i]
        run.xs_s, run.ps_s = _smooth(seq, filters[i], run.xs, run.ps, run.qs, run.rhos)
    return runs


def _mixture(weights, means, covs):
    """Moments of a Gaussian mixture: weights (c,), means (c, n), covs (c, n, n)."""
    mean = np.einsum("c,cn->n", weights, means)
    dev = means - mean
    cov = np.einsum("c,cij->ij", weights, covs) + np.einsum("c,ci,cj->ij", weights, dev, dev)
    return mean, cov


def _combine(seq, runs, weights0, start, nis0):
    """Mixture over the components: filtered (weights up to each step) and smoothed (final
    weights) states, and the NIS of each step against the mixture's predictive."""
    from scipy import stats

    n = len(seq.items)
    lw = np.log(np.asarray(weights0))[:, None] + np.cumsum(
        np.stack([r.log_lik for r in runs]), axis=1)  # (c, n)
    w_after = np.exp(lw - lw.max(axis=0))
    w_after /= w_after.sum(axis=0)
    dim_x = runs[0].xs.shape[1]
    xs, ps = np.zeros((n, dim_x)), np.zeros((n, dim_x, dim_x))
    xs_s, ps_s = np.zeros((n, dim_x)), np.zeros((n, dim_x, dim_x))
    final = w_after[:, -1]
    nis, dof = np.full(n, np.nan), np.zeros(n, dtype=int)
    for k in range(n):
        xs[k], ps[k] = _mixture(w_after[:, k], np.stack([r.xs[k] for r in runs]),
                                np.stack([r.ps[k] for r in runs]))
        xs_s[k], ps_s[k] = _mixture(final, np.stack([r.xs_s[k] for r in runs]),
                                    np.stack([r.ps_s[k] for r in runs]))
        if k == start:
            nis[k], dof[k] = nis0
            continue
        if seq.items[k] is None:
            continue
        w_before = (w_after[:, k - 1] if k > 0 else np.asarray(weights0))
        pairs = [(w, r.innovations[k]) for w, r in zip(w_before, runs, strict=True)
                 if w > 0 and r.innovations[k] is not None]
        if not pairs:  # every component's update failed at this step (update_failed)
            nis[k], dof[k] = np.inf, 1
            continue
        # The predictive is a Gaussian sum: its tail probability is the weighted sum of the
        # components' chi-square tails; NIS is the single-Gaussian value of that tail.
        dof[k] = max(y.size for _, (y, _) in pairs)
        w_k = np.array([w for w, _ in pairs])
        q_k = np.array([float(y @ np.linalg.solve(sm, y)) for _, (y, sm) in pairs])
        tails = stats.chi2.sf(q_k, np.array([y.size for _, (y, _) in pairs]))
        tail = sum(float(t) * w for w, t in zip(w_k, tails, strict=True)) / sum(w_k)
        nis[k] = float(stats.chi2.isf(max(tail, 1e-300), dof[k]))
    best = runs[int(np.argmax(final))]
    seq.flags.extend(best.flags)
    return xs, ps, xs_s, ps_s, nis, dof, final


def _smooth(seq, ukf, xs, ps, qs, rhos):
    """RTS smoother, one backward step at a time with that transition's Q and offset
    correlation (filterpy 2.0 ignores its Qs argument, rlabbe/filterpy#287)."""
    xs_s, ps_s = xs.copy(), ps.copy()
    for k in range(len(xs) - 2, -1, -1):
        ukf.Q = qs[k]
        seq.rho[0] = rhos[k]
        xs_s[k], ps_s[k] = _rts_step(ukf, xs[k], ps[k], xs_s[k + 1], ps_s[k + 1])
    return xs_s, ps_s


def _rts_step(ukf, x, p, x_next, p_next):
    """One backward step of :meth:`filterpy.kalman.UnscentedKalmanFilter.rts_smoother`
    (its formulas, with fx of all sigma points at once): the smoothed (x, P) at step k from
    the filtered (x, p) there and the smoothed state of step k + 1."""
    sigmas = ukf.points_fn.sigma_points(x, p)
    sigmas_f = ukf.fx(sigmas, _STEP_DT)  # the dt the filter was built with (_make_filter)
    xb = ukf.Wm @ sigmas_f
    dev_f = sigmas_f - xb
    pb = dev_f.T @ (ukf.Wc[:, None] * dev_f) + ukf.Q
    pxb = (sigmas - x).T @ (ukf.Wc[:, None] * dev_f)
    gain = pxb @ _inv(pb)
    return x + gain @ (x_next - xb), p + gain @ (p_next - pb) @ gain.T


def _nis_check(seq, nis, dof, start=None):
    """Per-step status and warnings of the innovation check (interface 3). ``start``: the
    first measured step when it has no prediction (its profile check cannot say whether the
    taps are one bolt, so the "not one bolt" count leaves it out)."""
    from scipy import stats

    threshold = np.where(dof > 0, stats.chi2.ppf(NIS_PROBABILITY, np.maximum(dof, 1)), np.nan)
    status = []
    bad = []
    for k in range(nis.size):
        if seq.items[k] is None:
            status.append("")
        elif dof[k] == 0 or not nis[k] > threshold[k]:
            status.append("ok")  # a first step with one observable has nothing to check
        else:
            status.append("inconsistent")
            bad.append(k)
            seq.flags.append(("inconsistent_step",
                              f"step {k}: innovation NIS {nis[k]:.1f} > {threshold[k]:.1f} "
                              f"({100 * NIS_PROBABILITY:.1f} %): this tap disagrees with the "
                              "track (another bolt, a loosened bolt, or a bad identification?)"))
    # Steps checked against the track's prediction. Flagged steps are left out of the track
    # (the validation gate), so in a sequence that alternates between two bolts only one
    # bolt's taps disagree: "more than half" counts the predicted steps only.
    checked = [k for k, item in enumerate(seq.items) if item is not None and k != start]
    n_bad = sum(k in bad for k in checked)
    if checked and n_bad > 0.5 * len(checked):
        seq.flags.append(("not_one_bolt",
                          f"{len(bad)} of {len(checked) + (start is not None)} measured "
                          "steps disagree with the track: these files do not look like one "
                          "bolt being tightened"))
    return threshold, tuple(status)


#: A filtered or smoothed tension this far outside the type's range (a share of the range's
#: width) is a track that diverged, not a tension.
DIVERGED_RANGE_SHARE = 0.5


def _range_check(seq, status, f_mean, s_mean):
    """Steps whose filtered or smoothed tension left the type's range by more than
    :data:`DIVERGED_RANGE_SHARE` of its width, or is not finite: flagged ``track_diverged``
    and ``inconsistent``. (A random walk from a slack start, whose unscented update spread its
    sigma points over e^+-10 times the tension, once reported 1.7e40 kN as an ``ok`` step.)
    Tensions in N; returns the per-step status."""
    low, high = seq.tension_range_N
    margin = DIVERGED_RANGE_SHARE * (high - low)
    out = list(status)
    bad = []
    for k, (f, sm) in enumerate(zip(f_mean, s_mean, strict=True)):
        if seq.items[k] is None and not out[k]:
            continue
        if not all(math.isfinite(v) and low - margin <= v <= high + margin for v in (f, sm)):
            out[k] = "inconsistent"
            bad.append(k)
    if bad:
        seq.flags.append(("track_diverged",
                          f"steps {bad}: the track left the tension range "
                          f"({low / 1e3:.0f}-{high / 1e3:.0f} kN; filtered up to "
                          f"{np.nanmax(np.abs(f_mean[bad])) / 1e3:.3g} kN): its tensions at "
                          "these steps are not usable; try the monotone model or a smaller "
                          "increment scale"))
    return tuple(out)


def track_tension(bolt, steps: Sequence, *, increment_scale_N=None, monotone=True,
                  use_damping=True, initial_mean_N=None, initial_std_N=None,
                  state="log_tension", n_iterations=30, alpha=1.0, beta=2.0,
                  kappa=None, force_higher_modes=False) -> TrackResult:
    """Filter and smooth the tension of one bolt over its tightening steps.

    Parameters
    ----------
    bolt : BoltModel
        The forward model (surrogate, ``model_uncertainty``, ``tension_range_N``, and its
        population when it has one).
    steps : sequence
        One item per step, in tightening order: a :class:`ModalMeasurement`, a sequence of
        them (several modes), or ``None`` for a step without a measurement (predict only).
    increment_scale_N : float, optional
        Scale s of the between-step increment prior, N (see :func:`process_model`). Default:
        15 % of the calibrated range width; a sequence's own scale is better, see
        :func:`increment_scale_from_estimates`.
    monotone : bool
        Use the half-normal (tightening-only) increment prior.
    use_damping : bool
        Include ln zeta of mode 1 where a damping ratio was identified.
    initial_mean_N, initial_std_N : float, optional
        Mean and standard deviation of the tension at step 0, N. Give both or neither. For
        the log state the mean must be > 0.
    state : {"log_tension", "tension"}
        The tension component of the filter state (see module doc).
    n_iterations : int
        Maximum iterations of the measurement update (1: plain UKF update).
    alpha, beta, kappa : float
        :class:`filterpy.kalman.MerweScaledSigmaPoints` parameters (dimensionless); kappa
        defaults to max(3 - n, 0) for a state of dimension n.
    force_higher_modes : bool
        As in the inversion: add higher modes the calibration does not cover, wide.

    Returns
    -------
    TrackResult

    Raises
    ------
    InversionError
        Bad steps, state, prior or filter settings.
    """
    n_iterations = as_positive_int(n_iterations, "n_iterations", error=InversionError)
    alpha = as_positive(alpha, "alpha", error=InversionError)
    beta = as_nonnegative(beta, "beta", error=InversionError)
    if kappa is not None:
        kappa = as_float(kappa, "kappa", error=InversionError)
    if (initial_mean_N is None) != (initial_std_N is None):
        raise InversionError("initial_mean_N and initial_std_N must be given together")
    seq = _validate(bolt, steps, increment_scale_N, monotone, state, use_damping,
                    force_higher_modes)
    if increment_scale_N is None:
        increment_scale_N = 0.15 * (seq.tension_range_N[1] - seq.tension_range_N[0])
    if initial_mean_N is None and not seq.measured_steps:
        raise InversionError("steps: no step has a measurement and no initial prior is given")
    if seq.union is not None:
        seq.flags.extend(seq.union.flags)
    d = 0 if seq.union is None else seq.tables.r
    dim_x = 1 + d
    seq.rho[0] = np.ones(dim_x)
    x0, p0, start = _initial_prior(seq, initial_mean_N, initial_std_N, dim_x)
    if start is None:
        components, nis0 = [(None, None, 1.0)], None
    else:
        step0 = _StepModel(seq, bolt, seq.items[start])
        components, profile = _start_from_posterior(seq, bolt, step0, seq.items[start])
        nis0 = (profile, step0.z.size - 1)  # the profile statistic: the tension is fitted
    runs = _run_components(seq, bolt, components, start,
                           lambda: _make_filter(seq, dim_x, alpha, beta, kappa), x0, p0,
                           n_iterations)
    xs, ps, xs_s, ps_s, nis, dof, final_weights = _combine(
        seq, runs, [c[2] for c in components], start, nis0)
    threshold, status = _nis_check(seq, nis, dof, start)
    space = seq.space
    f_mean, f_std = space.report(xs[:, 0], ps[:, 0, 0])
    s_mean, s_std = space.report(xs_s[:, 0], ps_s[:, 0, 0])
    status = _range_check(seq, status, f_mean, s_mean)
    for code, message in seq.flags:
        logger.warning("tracking flag %s: %s", code, message)
    offset_mean = offset_std = None
    if d:
        # The mixture of each component's offset F(N_last) w at the last step.
        parts = []
        for run in runs:
            last = seq.tables.mean_and_factor(space.to_N(run.xs_s[-1:, 0]))[1][0]
            parts.append((last @ run.xs_s[-1, 1:], last @ run.ps_s[-1, 1:, 1:] @ last.T))
        offset_mean, offset_cov = _mixture(final_weights, np.stack([m for m, _ in parts]),
                                           np.stack([c for _, c in parts]))
        offset_std = np.sqrt(np.diag(offset_cov))
    return TrackResult(
        step=np.arange(len(seq.items)), measured=np.array([it is not None for it in seq.items]),
        filtered_mean_N=f_mean, filtered_std_N=f_std,
        smoothed_mean_N=s_mean, smoothed_std_N=s_std,
        increment_scale_N=float(increment_scale_N), monotone=bool(monotone),
        flags=tuple(c for c, _ in seq.flags), warnings=tuple(m for _, m in seq.flags),
        state=state, filtered_state_mean=xs[:, 0].copy(), filtered_state_std=np.sqrt(ps[:, 0, 0]),
        smoothed_state_mean=xs_s[:, 0].copy(), smoothed_state_std=np.sqrt(ps_s[:, 0, 0]),
        nis=nis, nis_dof=dof, nis_threshold=threshold, step_status=status,
        observables=() if seq.union is None else seq.union.names,
        offset_mean=offset_mean, offset_std=offset_std)
