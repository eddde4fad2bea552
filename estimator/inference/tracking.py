"""Tracking the tension of one bolt across tightening steps: filterpy UKF + RTS smoother.

This goes beyond the paper (which inverts each tap on its own); nothing here is from it.

State (``state=``)
    ``"log_tension"`` (default): x = ln(N / 1 N). The lowest mode's f(N) is very steep at low
    tension (a spring-supported, rigid-like mode: f -> 0 as N -> 0) and flattens above a few
    kN; in ln N it is close to linear over the range, so the unscented transform linearises it
    well, and no sigma point can fall at a negative tension. ``"tension"``: x = N, kept for
    the linear-Gaussian check (the UKF then equals a plain Kalman filter). Sigma points outside
    the calibrated range are evaluated with the model extended linearly in N from the range
    edge (f and ln zeta), so the filter keeps a sensitivity there; the estimate is never
    clamped.

Process model (monotone tightening prior)
    ``N_k = N_{k-1} + D_k`` with the increment ``D_k >= 0`` half-normal of scale s
    (``increment_scale_N``), moment-matched to a Gaussian of mean ``d = s*sqrt(2/pi)`` and
    variance ``q = s**2 * (1 - 2/pi)`` (:func:`process_model`). The monotonicity enters through
    the positive mean increment, not as a hard constraint. With ``monotone=False``: d = 0,
    q = s**2 (random walk).

    - tension state: ``x' = x + d``, ``Q = q``.
    - log-tension state: ``x' = ln(exp(x) + d)`` (monotone, exact for the mean increment) and a
      state-dependent ``Q_k = q / (N_k + d)**2`` (the delta-method variance of ln(N_k + D)),
      with N_k = exp of the filtered log-mean (the filtered median), set before each predict
      and handed step by step to the RTS smoother.

Measurement
    ``z = [f_1, ln zeta_1, f_2, ...]`` through the bolt's surrogate, for the modes identified
    at that step (ln zeta only with ``use_damping`` and an identified damping ratio). The noise
    is the inversion's (:mod:`estimator.inference.inversion`):
    ``frequency_std_hz**2 + (sigma_f_rel * f)**2`` and
    ``(damping_ratio_std / zeta)**2 + sigma_lnzeta**2``, with the model sigmas from
    ``bolt.model_uncertainty`` at the predicted tension and ``f`` the measured frequency. A step
    whose measurement is ``None`` is predicted only.

Update (iterated posterior linearisation)
    filterpy's UKF update linearises h about the *prior* (statistical linear regression over
    the predicted sigma points). When the prior is much wider than the likelihood and h is
    curved over it, that update is poor. With ``n_iterations > 1`` the update is repeated as
    an iterated posterior linearisation filter (Garcia-Fernandez et al., IEEE TSP 63(19),
    2015): regress h over sigma points of the *current posterior* (slope A, offset b, residual
    variance Omega), then redo the Kalman update of the same prior with ``z = A x + b + e``,
    ``cov(e) = R + Omega``, until the mean moves by less than 1e-6 std. Iteration 1 is
    filterpy's update itself; for a linear h every iteration returns the same, exact result.

Start
    With ``initial_mean_N`` / ``initial_std_N`` the prior applies at step 0 (Gaussian in N for
    the tension state; the lognormal of that mean and std for the log state). Without them the
    state before the first measured step is the moments of the uniform range prior (predicted
    forward), and the first measured step takes the moments (of N, or of ln N) of the grid
    posterior of :func:`estimator.inference.inversion.grid_posterior` (uniform prior): an update
    from a prior as wide as the whole range would linearise f(N) poorly.

Smoothing
    :meth:`filterpy.kalman.UnscentedKalmanFilter.rts_smoother`. filterpy 2.0 ignores its
    ``Qs`` argument and always uses ``self.Q`` (rlabbe/filterpy#287), so each backward step
    is one call on the pair (filtered k, smoothed k+1) with ``Q`` set to that step's Q_k.

Reported tension
    Tension state: the Gaussian mean and std. Log state: the lognormal moments of the
    Gaussian in ln N, ``mean = exp(m + v/2)``, ``std = mean * sqrt(exp(v) - 1)``; the state
    itself (m, sqrt(v)) is in ``*_state_mean`` / ``*_state_std``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from estimator.exceptions import InversionError
from estimator.inference.inversion import grid_posterior
from estimator.inference.likelihood import ModalMeasurement, as_measurements, surrogate_of
from estimator.validation import (
    as_finite_array,
    as_float,
    as_nonnegative,
    as_positive,
    as_positive_int,
)

__all__ = ["TrackResult", "track_tension", "process_model", "increment_scale_from_estimates",
           "STATES"]

logger = logging.getLogger(__name__)

_KN = 1e-3
STATES = ("log_tension", "tension")
_ITER_TOL = 1e-6  # iterated update stops when the mean moves by less than this many std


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
        The filter's Gaussian state: ln(N / 1 N) (dimensionless) for the log state, N for the
        tension state.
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

    def to_pandas(self):
        """Per-step table (index ``step``), tensions in kN."""
        import pandas as pd

        return pd.DataFrame({
            "measured": self.measured,
            "filtered_tension_kN": self.filtered_mean_N * _KN,
            "filtered_tension_kN_std": self.filtered_std_N * _KN,
            "tracked_tension_kN": self.smoothed_mean_N * _KN,
            "tracked_tension_kN_std": self.smoothed_std_N * _KN,
        }, index=pd.Index(self.step, name="step"))

    def to_dict(self) -> dict:
        """JSON-ready dict; per-step tensions in kN (``tracked`` = smoothed)."""
        return {
            "steps": [
                {"step": int(k), "measured": bool(m),
                 "filtered_tension_kN": {"mean": fm * _KN, "std": fs * _KN},
                 "tracked_tension_kN": {"mean": sm * _KN, "std": ss * _KN}}
                for k, m, fm, fs, sm, ss in zip(
                    self.step, self.measured, self.filtered_mean_N.tolist(),
                    self.filtered_std_N.tolist(), self.smoothed_mean_N.tolist(),
                    self.smoothed_std_N.tolist(), strict=True)
            ],
            "state": self.state,
            "increment_scale_kN": self.increment_scale_N * _KN,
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


class _ExtendedModel:
    """Surrogate f and ln zeta, extended linearly in N beyond the calibrated range."""

    def __init__(self, surrogate, tension_range_N):
        self.surrogate = surrogate
        self.low, self.high = tension_range_N
        h = 1e-3 * (self.high - self.low)
        f, z = surrogate.evaluate(np.array([self.low, self.low + h, self.high - h, self.high]))
        f, lnz = np.asarray(f, dtype=float), _safe_log(z)
        self.n_modes = f.shape[0]
        self.edge_f = f[:, [0, 3]]
        self.edge_lnz = lnz[:, [0, 3]]
        self.slope_f = np.stack([(f[:, 1] - f[:, 0]) / h, (f[:, 3] - f[:, 2]) / h], axis=1)
        self.slope_lnz = np.stack([(lnz[:, 1] - lnz[:, 0]) / h, (lnz[:, 3] - lnz[:, 2]) / h],
                                  axis=1)

    def __call__(self, tension_N):
        """(f, ln zeta), each (n_modes, n), for tensions in N (any real value)."""
        n = np.atleast_1d(np.asarray(tension_N, dtype=float))
        inside = np.clip(n, self.low, self.high)
        f, z = self.surrogate.evaluate(inside)
        f, lnz = np.array(f, dtype=float), _safe_log(z)
        below, above = n < self.low, n > self.high
        if np.any(below):
            d = n[below] - self.low
            f[:, below] = self.edge_f[:, [0]] + self.slope_f[:, [0]] * d
            lnz[:, below] = self.edge_lnz[:, [0]] + self.slope_lnz[:, [0]] * d
        if np.any(above):
            d = n[above] - self.high
            f[:, above] = self.edge_f[:, [1]] + self.slope_f[:, [1]] * d
            lnz[:, above] = self.edge_lnz[:, [1]] + self.slope_lnz[:, [1]] * d
        return f, lnz


def _safe_log(z):
    """ln z, NaN where the model's damping ratio is not positive."""
    z = np.asarray(z, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(z > 0, np.log(np.where(z > 0, z, 1.0)), np.nan)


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


def track_tension(bolt, steps: Sequence, *, increment_scale_N=None, monotone=True,
                  use_damping=True, initial_mean_N=None, initial_std_N=None,
                  state="log_tension", n_iterations=10, alpha=1.0, beta=2.0,
                  kappa=2.0) -> TrackResult:
    """Filter and smooth the tension of one bolt over its tightening steps.

    Parameters
    ----------
    bolt : BoltModel
        The forward model (surrogate, ``model_uncertainty``, ``tension_range_N``).
    steps : sequence
        One item per step, in tightening order: a :class:`ModalMeasurement`, a sequence of
        them (several modes), or ``None`` for a step without a measurement (predict only).
    increment_scale_N : float, optional
        Scale s of the between-step increment prior, N (see :func:`process_model`). Default:
        15 % of the calibrated range width (mean increment 12 %); a sequence's own scale is
        better, see :func:`increment_scale_from_estimates`.
    monotone : bool
        Use the half-normal (tightening-only) increment prior.
    use_damping : bool
        Include ln zeta in the measurement where a damping ratio was identified.
    initial_mean_N, initial_std_N : float, optional
        Mean and standard deviation of the tension at step 0, N. Give both or neither (see
        module doc). For the log state the mean must be > 0.
    state : {"log_tension", "tension"}
        The filter state (see module doc).
    n_iterations : int
        Maximum iterations of the measurement update (1: plain UKF update).
    alpha, beta, kappa : float
        :class:`filterpy.kalman.MerweScaledSigmaPoints` parameters (dimensionless). The
        defaults (1, 2, 3 - n) put the sigma points at +-sqrt(3) std.

    Returns
    -------
    TrackResult
    """
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    surrogate, tension_range_N = surrogate_of(bolt)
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
    n_iterations = as_positive_int(n_iterations, "n_iterations", error=InversionError)
    alpha = as_positive(alpha, "alpha", error=InversionError)
    beta = as_nonnegative(beta, "beta", error=InversionError)
    kappa = as_float(kappa, "kappa", error=InversionError)
    if (initial_mean_N is None) != (initial_std_N is None):
        raise InversionError("initial_mean_N and initial_std_N must be given together")
    measured_steps = [k for k, it in enumerate(items) if it is not None]
    if initial_mean_N is None and not measured_steps:
        raise InversionError("steps: no step has a measurement and no initial prior is given")

    # ln N needs N > 0: tensions below 1e-6 of the range width count as that floor.
    space = _Space(state, max(low, 1e-6 * (high - low)))
    model = _ExtendedModel(surrogate, tension_range_N)
    flags: list[tuple[str, str]] = []

    if space.log:
        def fx(x, dt):
            return np.log(np.exp(x) + drift)

        def q_of(x):
            # Delta-method variance of ln(N + D) about the filtered median N = exp(x).
            return q_var / (math.exp(float(x[0])) + drift) ** 2
    else:
        def fx(x, dt):
            return x + drift

        def q_of(x):
            return q_var

    def make_hx(rows, damped):
        def hx(x):
            f, lnz = model(space.to_N(x[0]))
            out = []
            for r, d in zip(rows, damped, strict=True):
                out.append(f[r, 0])
                if d:
                    out.append(lnz[r, 0])
            return np.array(out)
        return hx

    points = MerweScaledSigmaPoints(1, alpha=alpha, beta=beta, kappa=kappa)
    ukf = UnscentedKalmanFilter(dim_x=1, dim_z=1, dt=1.0, hx=make_hx([0], [False]), fx=fx,
                                points=points)

    if initial_mean_N is not None:
        mean0 = as_float(initial_mean_N, "initial_mean_N", error=InversionError)
        if not math.isfinite(mean0) or (space.log and mean0 <= 0):
            raise InversionError(f"initial_mean_N must be finite{' and > 0' if space.log else ''}"
                                 f", got {mean0!r}")
        std0 = as_positive(initial_std_N, "initial_std_N", error=InversionError)
        start = None
    else:
        mean0, std0 = 0.5 * (low + high), (high - low) / math.sqrt(12.0)
        start = measured_steps[0]
        if start > 0:
            flags.append(("no_initial_data",
                          f"steps 0-{start - 1} precede the first measurement: their filtered "
                          "tension is the range prior, informed only by the smoother"))
    x0, p0 = space.from_moments(mean0, std0)
    ukf.x = np.array([x0])
    ukf.P = np.array([[p0]])

    n = len(items)
    xs, ps = np.zeros((n, 1)), np.zeros((n, 1, 1))
    qs = np.zeros((n, 1, 1))  # qs[k]: process noise of the transition k -> k+1
    ignored = set()
    bad_damping: list[int] = []
    not_converged: list[int] = []
    for k, item in enumerate(items):
        if k > 0:
            ukf.Q = np.array([[q_of(ukf.x)]])
            qs[k - 1] = ukf.Q
            ukf.predict()
        else:
            # filterpy's update() reuses the sigma points of predict(); step 0 has none yet.
            ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        if item is not None:
            if k == start:
                post = grid_posterior(bolt, item, use_damping=use_damping)
                if space.log:
                    xk, pk = space.from_samples(post.samples_N)
                else:
                    xk, pk = post.mean_N, post.std_N ** 2
                ukf.x = np.array([xk])
                ukf.P = np.array([[pk]])
            else:
                used = [m for m in item if m.mode <= model.n_modes]
                ignored.update(m.mode for m in item if m.mode > model.n_modes)
                if used:
                    damping_ok = use_damping
                    if use_damping:
                        # The model's zeta must be valid at every sigma point to use ln zeta.
                        _, lnz = model(space.to_N(ukf.sigmas_f[:, 0]))
                        rows = [m.mode - 1 for m in used if m.damping_ratio is not None]
                        if not np.all(np.isfinite(lnz[rows])):
                            damping_ok = False
                            bad_damping.append(k)
                    z, r_diag = _measurement(bolt, used, damping_ok,
                                             float(space.to_N(ukf.x[0])), (low, high))
                    damped = [damping_ok and m.damping_ratio is not None for m in used]
                    hx = make_hx([m.mode - 1 for m in used], damped)
                    if not _iterated_update(ukf, points, z, np.diag(r_diag), hx, n_iterations):
                        not_converged.append(k)
        xs[k], ps[k] = ukf.x, ukf.P
    if bad_damping:
        flags.append(("damping_model_invalid",
                      f"steps {bad_damping}: the model's damping ratio is not positive near the "
                      "predicted tension; only the frequencies were used at these steps"))
    if ignored:
        flags.append(("mode_ignored", f"modes {sorted(ignored)} are not covered by the bolt "
                                      f"model ({model.n_modes} modes) and were ignored"))
    if not_converged:
        flags.append(("update_not_converged",
                      f"steps {not_converged}: the iterated measurement update did not converge "
                      f"in {n_iterations} iterations; the last iterate is used"))

    # filterpy 2.0's rts_smoother ignores Qs (rlabbe/filterpy#287): one call per backward step
    # on the pair (filtered k, smoothed k+1), with Q set to that transition's Q_k.
    xs_s, ps_s = xs.copy(), ps.copy()
    for k in range(n - 2, -1, -1):
        ukf.Q = qs[k]
        pair_x, pair_p, _ = ukf.rts_smoother(np.stack([xs[k], xs_s[k + 1]]),
                                             np.stack([ps[k], ps_s[k + 1]]))
        xs_s[k], ps_s[k] = pair_x[0], pair_p[0]
    for code, message in flags:
        logger.warning("tracking flag %s: %s", code, message)
    f_mean, f_std = space.report(xs[:, 0], ps[:, 0, 0])
    s_mean, s_std = space.report(xs_s[:, 0], ps_s[:, 0, 0])
    return TrackResult(
        step=np.arange(n), measured=np.array([it is not None for it in items]),
        filtered_mean_N=f_mean, filtered_std_N=f_std,
        smoothed_mean_N=s_mean, smoothed_std_N=s_std,
        increment_scale_N=float(increment_scale_N), monotone=bool(monotone),
        flags=tuple(c for c, _ in flags), warnings=tuple(m for _, m in flags), state=state,
        filtered_state_mean=xs[:, 0].copy(), filtered_state_std=np.sqrt(ps[:, 0, 0]),
        smoothed_state_mean=xs_s[:, 0].copy(), smoothed_state_std=np.sqrt(ps_s[:, 0, 0]))


def _iterated_update(ukf, points, z, r, hx, n_iterations) -> bool:
    """UKF update, then iterated posterior linearisation (see module doc); True if converged."""
    x_prior, p_prior = ukf.x.copy(), ukf.P.copy()
    ukf.update(z, R=r, hx=hx)  # iteration 1: statistical linearisation about the prior
    if n_iterations == 1:
        return True
    x, p = ukf.x.copy(), ukf.P.copy()
    for _ in range(n_iterations - 1):
        sigmas = points.sigma_points(x, p)
        h = np.array([hx(s) for s in sigmas])
        if not np.all(np.isfinite(h)):
            break
        z_mean = ukf.Wm @ h
        dh, dx = h - z_mean, sigmas - x
        p_zz = (ukf.Wc[:, None] * dh).T @ dh
        p_xz = (ukf.Wc[:, None] * dx).T @ dh  # (1, m)
        a = p_xz.T / p[0, 0]  # (m, 1) regression slope of h on x
        b = z_mean - a @ x
        omega = p_zz - a @ p @ a.T  # spread of h about the line over the posterior
        # Information form of the Kalman update (1-D state): stable when the prior is much
        # wider than the measurement (the covariance form then cancels catastrophically).
        w = np.linalg.solve(r + omega, np.column_stack([a, z - b]))  # (R + Omega)^-1 [A, z-b]
        p_new = np.array([[1.0 / (1.0 / p_prior[0, 0] + float(a[:, 0] @ w[:, 0]))]])
        x_new = p_new[0] * (x_prior / p_prior[0, 0] + float(a[:, 0] @ w[:, 1]))
        moved = abs(float(x_new[0] - x[0]))
        x, p = x_new, p_new
        if moved < _ITER_TOL * math.sqrt(p[0, 0]):
            ukf.x, ukf.P = x, p
            return True
    ukf.x, ukf.P = x, p
    return False


def _measurement(bolt, used, use_damping, predicted_N, tension_range_N):
    """Measurement vector and the diagonal of its noise covariance (inversion's variances)."""
    at = np.clip(predicted_N, *tension_range_N)
    z, r = [], []
    for m in used:
        rel, lnstd = (float(np.asarray(v, dtype=float).ravel()[0])
                      for v in bolt.model_uncertainty(np.array([at]), mode=m.mode))
        z.append(m.frequency_hz)
        r.append(m.frequency_std_hz ** 2 + (rel * m.frequency_hz) ** 2)
        if use_damping and m.damping_ratio is not None:
            z.append(math.log(m.damping_ratio))
            r.append(((m.damping_ratio_std or 0.0) / m.damping_ratio) ** 2 + lnstd ** 2)
    return np.array(z), np.array(r)
