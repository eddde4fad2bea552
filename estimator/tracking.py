"""Tracking the tension of one bolt across tightening steps: filterpy UKF + RTS smoother.

State
    The tension N itself, in newtons (1-D). Chosen over log-tension because tightening
    proceeds in roughly equal *additive* increments (torque or tension steps), the config's
    range starts at 0 N (which log-tension cannot represent), and the filter's Gaussian then
    sits directly on the quantity reported. Sigma points that fall outside the calibrated
    range are evaluated with the model extended linearly from the range edge (f and ln zeta),
    so the filter keeps a sensitivity there; the estimate itself is never clamped.

Process model (monotone tightening prior)
    ``N_k = N_{k-1} + D_k`` with the increment ``D_k >= 0`` half-normal of scale
    ``increment_scale_N`` (s). The UKF needs Gaussian noise, so the increment is moment-matched:
    ``fx(N) = N + s*sqrt(2/pi)`` and ``Q = s**2 * (1 - 2/pi)``. The scale s therefore sets how
    much the tension may change between steps (mean increment 0.80 s, std 0.60 s); the
    monotonicity enters through the positive mean increment, not as a hard constraint. With
    ``monotone=False`` the process is a zero-mean random walk, ``fx(N) = N``, ``Q = s**2``.

Measurement
    ``z = [f_1, ln zeta_1, f_2, ...]`` through the bolt's surrogate, for the modes identified
    at that step (ln zeta only with ``use_damping`` and an identified damping ratio). The
    noise is the inversion's (:mod:`estimator.inversion`): ``frequency_std_hz**2 +
    (sigma_f_rel * f)**2`` and ``(damping_ratio_std / zeta)**2 + sigma_lnzeta**2``, with the
    model sigmas from ``bolt.model_uncertainty`` at the predicted tension and ``f`` the measured
    frequency. A step whose measurement is ``None`` is predicted only.

Start
    With ``initial_mean_N`` / ``initial_std_N`` the Gaussian prior applies at step 0. Without
    them the state before the first measured step is the moments of the uniform range prior
    (predicted forward), and the first measured step takes the moments of the grid posterior
    of :func:`estimator.inversion.grid_posterior` (uniform prior): a UKF update from a prior
    as wide as the whole range would linearise a strongly nonlinear f(N) poorly.

Smoothing
    :meth:`filterpy.kalman.UnscentedKalmanFilter.rts_smoother` over the whole sequence.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .exceptions import InversionError
from .inversion import ModalMeasurement, _surrogate_of, grid_posterior
from .validation import as_float, as_nonnegative, as_positive

__all__ = ["TrackResult", "track_tension", "process_model"]

logger = logging.getLogger(__name__)

_KN = 1e-3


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
        UKF posterior mean and standard deviation of the tension after each step, N.
    smoothed_mean_N, smoothed_std_N : numpy.ndarray
        RTS-smoothed mean and standard deviation (all steps' data), N.
    increment_scale_N : float
        Scale s of the between-step increment prior, N.
    monotone : bool
        Whether the half-normal (tightening) increment prior was used.
    flags, warnings : tuple of str
        Short codes and clear messages about the run.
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
        Increment variance (the process noise Q), N**2.
    """
    s = as_positive(increment_scale_N, "increment_scale_N", error=InversionError)
    if monotone:
        return s * math.sqrt(2.0 / math.pi), s * s * (1.0 - 2.0 / math.pi)
    return 0.0, s * s


class _ExtendedModel:
    """Surrogate f and ln zeta, extended linearly beyond the calibrated range."""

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
    if item is None:
        return None
    if isinstance(item, ModalMeasurement):
        return (item,)
    try:
        items = tuple(item)
    except TypeError:
        raise InversionError(
            f"steps[{k}] must be None, a ModalMeasurement or a sequence of them, got "
            f"{type(item).__name__}") from None
    if not items:
        return None
    for m in items:
        if not isinstance(m, ModalMeasurement):
            raise InversionError(
                f"steps[{k}] must hold ModalMeasurement objects, got {type(m).__name__}")
    modes = [m.mode for m in items]
    if len(set(modes)) != len(modes):
        raise InversionError(f"steps[{k}] has a repeated mode number: {modes}")
    return items


def track_tension(bolt, steps: Sequence, *, increment_scale_N=None, monotone=True,
                  use_damping=True, initial_mean_N=None, initial_std_N=None,
                  alpha=1.0, beta=2.0, kappa=2.0) -> TrackResult:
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
        15 % of the calibrated range width (mean increment 12 %).
    monotone : bool
        Use the half-normal (tightening-only) increment prior.
    use_damping : bool
        Include ln zeta in the measurement where a damping ratio was identified.
    initial_mean_N, initial_std_N : float, optional
        Gaussian prior of the tension at step 0, N. Give both or neither (see module doc).
    alpha, beta, kappa : float
        :class:`filterpy.kalman.MerweScaledSigmaPoints` parameters (dimensionless). The
        defaults (1, 2, 3 - n) put the sigma points at +-sqrt(3) std.

    Returns
    -------
    TrackResult
    """
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    surrogate, tension_range_N = _surrogate_of(bolt)
    low, high = tension_range_N
    try:
        items = [_as_step(item, k) for k, item in enumerate(steps)]
    except TypeError:
        raise InversionError(f"steps must be a sequence, got {type(steps).__name__}") from None
    if not items:
        raise InversionError("steps must hold at least one step")
    if increment_scale_N is None:
        increment_scale_N = 0.15 * (high - low)
    drift, q_var = process_model(increment_scale_N, monotone)
    alpha = as_positive(alpha, "alpha", error=InversionError)
    beta = as_nonnegative(beta, "beta", error=InversionError)
    kappa = as_float(kappa, "kappa", error=InversionError)
    if (initial_mean_N is None) != (initial_std_N is None):
        raise InversionError("initial_mean_N and initial_std_N must be given together")
    measured_steps = [k for k, it in enumerate(items) if it is not None]
    if initial_mean_N is None and not measured_steps:
        raise InversionError("steps: no step has a measurement and no initial prior is given")

    model = _ExtendedModel(surrogate, tension_range_N)
    flags: list[tuple[str, str]] = []

    def fx(x, dt):
        return x + drift

    def make_hx(rows, damped):
        def hx(x):
            f, lnz = model(x[0])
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
    ukf.Q = np.array([[q_var]])

    if initial_mean_N is not None:
        mean0 = as_float(initial_mean_N, "initial_mean_N", error=InversionError)
        if not math.isfinite(mean0):
            raise InversionError(f"initial_mean_N must be finite, got {mean0!r}")
        std0 = as_positive(initial_std_N, "initial_std_N", error=InversionError)
        start = None
    else:
        mean0, std0 = 0.5 * (low + high), (high - low) / math.sqrt(12.0)
        start = measured_steps[0]
        if start > 0:
            flags.append(("no_initial_data",
                          f"steps 0-{start - 1} precede the first measurement: their filtered "
                          "tension is the range prior, informed only by the smoother"))
    ukf.x = np.array([mean0])
    ukf.P = np.array([[std0 ** 2]])

    n = len(items)
    xs, ps = np.zeros((n, 1)), np.zeros((n, 1, 1))
    ignored = set()
    bad_damping: list[int] = []
    for k, item in enumerate(items):
        if k > 0:
            ukf.predict()
        else:
            # filterpy's update() reuses the sigma points of predict(); step 0 has none yet.
            ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)
        if item is not None:
            if k == start:
                post = grid_posterior(bolt, item, use_damping=use_damping)
                ukf.x = np.array([post.mean_N])
                ukf.P = np.array([[post.std_N ** 2]])
            else:
                used = [m for m in item if m.mode <= model.n_modes]
                ignored.update(m.mode for m in item if m.mode > model.n_modes)
                if used:
                    damping_ok = use_damping
                    if use_damping:
                        # The model's zeta must be valid at every sigma point to use ln zeta.
                        _, lnz = model(ukf.sigmas_f[:, 0])
                        rows = [m.mode - 1 for m in used if m.damping_ratio is not None]
                        if not np.all(np.isfinite(lnz[rows])):
                            damping_ok = False
                            bad_damping.append(k)
                    z, r_diag = _measurement(bolt, used, damping_ok, float(ukf.x[0]),
                                             (low, high))
                    damped = [damping_ok and m.damping_ratio is not None for m in used]
                    ukf.update(z, R=np.diag(r_diag),
                               hx=make_hx([m.mode - 1 for m in used], damped))
        xs[k], ps[k] = ukf.x, ukf.P
    if bad_damping:
        flags.append(("damping_model_invalid",
                      f"steps {bad_damping}: the model's damping ratio is not positive near the "
                      "predicted tension; only the frequencies were used at these steps"))
    if ignored:
        flags.append(("mode_ignored", f"modes {sorted(ignored)} are not covered by the bolt "
                                      f"model ({model.n_modes} modes) and were ignored"))

    xs_s, ps_s, _ = ukf.rts_smoother(xs, ps)
    for code, message in flags:
        logger.warning("tracking flag %s: %s", code, message)
    return TrackResult(
        step=np.arange(n), measured=np.array([it is not None for it in items]),
        filtered_mean_N=xs[:, 0].copy(), filtered_std_N=np.sqrt(ps[:, 0, 0]),
        smoothed_mean_N=xs_s[:, 0].copy(), smoothed_std_N=np.sqrt(ps_s[:, 0, 0]),
        increment_scale_N=float(increment_scale_N), monotone=bool(monotone),
        flags=tuple(c for c, _ in flags), warnings=tuple(m for _, m in flags))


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
