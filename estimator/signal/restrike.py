"""Impacts seen in the response alone: the innovations of a linear predictor.

A ringing bolt is a sum of damped sinusoids, and a sum of ``m`` damped sinusoids obeys a
linear recursion of order ``2 m``: each sample is predicted from the ones before it. So is a
doublet's beat (two close modes, four poles) and a mains hum (undamped lines). What no
recursion predicts is a new impact: the hammer's pulse restarts every mode with a new phase
and amplitude. The prediction error of a linear predictor fitted to the record (the
autocorrelation method of linear prediction, solved as a Toeplitz system by Levinson's
recursion) is therefore close to white noise except at the impacts, where it spikes.

This tells a second impact that the envelope hides (a weaker restrike during a strong ring,
whose envelope may even fall if the new ring is out of phase) from a doublet's beat, which
the envelope alone cannot: both make the envelope rise and fall, but only the restrike is an
innovation. It needs no force channel. It is conservative: a spike counts only beyond
``threshold`` robust standard deviations of the prediction error, so at low SNR (under about
40 dB for a restrike of 0.3 of the first hit) a restrike stays unseen rather than a beat being
taken for one.
"""

from __future__ import annotations

import logging

import numpy as np

from estimator.constants import MAD_TO_STD
from estimator.exceptions import ArgumentError

__all__ = ["prediction_error", "impulse_onsets", "PREDICTOR_ORDER", "SPIKE_THRESHOLD"]

logger = logging.getLogger(__name__)

#: Order of the linear predictor: 16 damped modes (or lines) in the record. Order 8-16 left
#: the 3-mode synthetic taps' rings in the error and hid a restrike of 0.25 at 36 dB; 32 shows
#: it at 16 robust sigma, with nothing else above 8.
PREDICTOR_ORDER = 32
#: A spike of the prediction error beyond this many robust standard deviations is an impact.
#: On doublets split 0.05-1 % at 20 and 50 dB, clean taps and taps under hum at 20-60 dB
#: (SYNTHETIC), nothing but the impacts exceeded 8.
SPIKE_THRESHOLD = 8.0
#: Samples of the error above the threshold closer than this belong to one impact, s.
_MERGE_S = 1e-3


def prediction_error(x, order: int = PREDICTOR_ORDER) -> np.ndarray:
    """Forward prediction error of the record under its own linear predictor.

    Parameters
    ----------
    x : array_like
        Samples (any unit), 1-D, longer than ``2 * order``.
    order : int
        Predictor order (number of past samples), >= 1.

    Returns
    -------
    numpy.ndarray
        ``e[n] = x[n] - sum_k a_k x[n - k]`` with the mean removed first (unit of ``x``),
        the predictor ``a`` from the record's biased autocorrelation (Yule-Walker).

    Raises
    ------
    ArgumentError
        ``order`` not a positive integer, or ``x`` too short or constant.
    """
    from scipy.linalg import solve_toeplitz

    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ArgumentError(f"order must be a positive integer, got {order!r}")
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size <= 2 * order:
        raise ArgumentError(f"x must be 1-D with more than {2 * order} samples, got shape "
                            f"{x.shape}")
    x = x - x.mean()
    n = x.size
    # The first order + 1 lags of the biased autocorrelation, as dot products (order << n:
    # cheaper than an FFT of the record).
    r = np.array([x[:n - k] @ x[k:] for k in range(order + 1)]) / n
    if not r[0] > 0:
        raise ArgumentError("x is constant: it has no prediction error")
    a = solve_toeplitz(r[:order], r[1:order + 1])
    return np.convolve(x, np.concatenate(([1.0], -a)))[:n]  # the FIR prediction-error filter


def impulse_onsets(x, fs_hz: float, *, order: int = PREDICTOR_ORDER,
                   threshold: float = SPIKE_THRESHOLD, exclude=None) -> np.ndarray:
    """Sample indices where the record's prediction error spikes: its impacts.

    Parameters
    ----------
    x : array_like
        Response samples (any unit), 1-D.
    fs_hz : float
        Sampling rate, Hz.
    order : int
        Predictor order (:data:`PREDICTOR_ORDER`).
    threshold : float
        Spike level in robust standard deviations of the error (MAD), dimensionless.
    exclude : array_like of bool, optional
        Samples whose error must not count (clipped samples: a clipped stretch is no linear
        recursion either), same length as ``x``; the ``order`` samples after each are left
        out too.

    Returns
    -------
    numpy.ndarray of int
        The first sample of each spike, ascending; spikes closer than 1 ms are one.

    Raises
    ------
    ArgumentError
        As :func:`prediction_error`, or ``exclude`` of the wrong length.
    """
    e = np.abs(prediction_error(x, order))
    if exclude is not None:
        exclude = np.asarray(exclude, dtype=bool)
        if exclude.shape != e.shape:
            raise ArgumentError(f"exclude must have {e.size} entries, got {exclude.shape}")
        # The predictor reads ``order`` past samples: an excluded sample spoils the error of
        # the ``order`` samples after it too.
        spoiled = np.convolve(exclude, np.ones(order + 1, dtype=bool))[:e.size] > 0
        e[spoiled] = 0.0
    # The error's median is ~0, so |e|'s median is its MAD (a partition, not a sort).
    half = e.size // 2
    scale = MAD_TO_STD * float(np.partition(e, half)[half])
    if not scale > 0:
        return np.array([], dtype=int)
    above = np.flatnonzero(e > threshold * scale)
    if above.size == 0:
        return above
    gap = max(int(round(_MERGE_S * fs_hz)), 1)
    starts = above[np.concatenate(([True], np.diff(above) > gap))]
    logger.debug("prediction-error spikes at samples %s (threshold %.1f x %.3g)",
                 starts.tolist(), threshold, scale)
    return starts
