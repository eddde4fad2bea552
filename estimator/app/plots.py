"""Pictures for the main job: a recording's spectrum with its identified peak, and the
tension track of a tightening sequence with credible bands.

Both are drawn with the one plotting helper, :mod:`estimator.plotting`, and written as PNGs
of 7 x 4 in at 110 dpi (about 770 x 440 px).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import ArgumentError
from estimator.plotting import pyplot, save_png
from estimator.validation import as_finite_array, as_positive, as_positive_int, as_range

__all__ = ["SpectrumView", "spectrum_view", "plot_spectrum", "plot_track",
           "SPECTRUM_MAX_POINTS", "SPECTRUM_FLOOR_DB"]

#: The drawn spectrum is reduced to about this many points, keeping each group's maximum.
SPECTRUM_MAX_POINTS = 3000
#: Lowest level shown, dB re the maximum (below it is rounding noise of the FFT).
SPECTRUM_FLOOR_DB = -120.0
_FIGSIZE_IN = (7, 4)
_DPI = 110
_TOP_MARGIN = 1.3  # the view extends 30 % above the highest identified mode or band edge
_PRE_TRIGGER_FRACTION = 50  # the first 1/50 of the record (>= 16 samples) sets its offset


@dataclass(frozen=True)
class SpectrumView:
    """A recording's amplitude spectrum as drawn: ``frequency_hz`` (Hz), ``level_db`` (dB re
    its maximum) and the top of the view ``top_hz`` (Hz)."""

    frequency_hz: np.ndarray
    level_db: np.ndarray
    top_hz: float


def spectrum_view(samples, fs_hz: float, band_hz, mode_frequencies_hz=(), *,
                  max_points: int = SPECTRUM_MAX_POINTS, padding: int = 4,
                  floor_db: float = SPECTRUM_FLOOR_DB) -> SpectrumView:
    """The spectrum of a tap for display: the one computation behind every spectrum view.

    The record's pre-trigger mean is removed, it is Hann-windowed and zero padded, and its
    FFT magnitude is taken in dB re its maximum, from 0 Hz up to 1.3x the higher of the
    band's top and the highest identified mode (at most the Nyquist frequency). It is then
    reduced to about ``max_points`` points keeping each group's maximum: a lightly damped
    mode is a few bins wide, and drawing 10^5 points lets a renderer shave it off.

    Parameters
    ----------
    samples : array_like
        The response record (any unit; the level is relative).
    fs_hz : float
        Sampling rate, Hz.
    band_hz : (float, float)
        The model's band for mode 1, Hz.
    mode_frequencies_hz : sequence of float
        Identified mode frequencies, Hz.
    max_points : int
        About this many points are kept.
    padding : int
        Zero-padding factor of the FFT (>= 1).
    floor_db : float
        Levels below this (dB re max) are raised to it.

    Returns
    -------
    SpectrumView

    Raises
    ------
    ArgumentError
        If the samples are empty or not finite, or a number is out of range.
    """
    x = as_finite_array(samples, "samples").ravel()
    if x.size == 0:
        raise ArgumentError("samples must not be empty")
    fs_hz = as_positive(fs_hz, "fs_hz")
    max_points = as_positive_int(max_points, "max_points")
    padding = as_positive_int(padding, "padding")
    lo, hi = as_range(band_hz, "band_hz")
    x = x - np.mean(x[: max(16, x.size // _PRE_TRIGGER_FRACTION)])
    n = int(2 ** np.ceil(np.log2(padding * x.size)))
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size), n))
    peak = max(spec.max(), 1e-300)
    top = max([hi, *(float(f) for f in mode_frequencies_hz)]) * _TOP_MARGIN
    top = min(top, fs_hz / 2)
    df = fs_hz / n
    size = min(int(np.floor(top / df * (1 + 1e-12))) + 1, spec.size)  # bins with f <= top
    step = max(1, size // max_points)
    m = size // step * step
    freq = np.arange(0, m, step) * df
    # Group maxima of the magnitude, then dB of those only (the log is monotone).
    mag = spec[:m].reshape(-1, step).max(axis=1)
    db = np.maximum(20 * np.log10(mag / peak + 1e-12), floor_db)  # an all-zero record: flat
    return SpectrumView(freq, db, float(top))


def plot_spectrum(estimate, path: str | os.PathLike) -> Path:
    """Amplitude spectrum of the recording with the bolt's band and the identified modes.

    The spectrum is :func:`spectrum_view` of the recording: Hann-windowed, zero padded 4x, in
    dB relative to its maximum, up to 1.3x the highest identified mode or the band's top (at
    most the Nyquist frequency).

    Parameters
    ----------
    estimate : SignalEstimate
        A successful estimate that still holds its recording (``estimate.recording``,
        ``band_hz`` in Hz, ``identification``, ``mode`` and ``posterior`` in N).
    path : str or os.PathLike
        PNG to write (atomically).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ArgumentError
        If the estimate failed or holds no recording.
    OSError
        If the file cannot be written.
    """
    if not getattr(estimate, "ok", False) or estimate.recording is None:
        raise ArgumentError(f"{getattr(estimate, 'file', estimate)}: no spectrum to plot "
                            "(the estimate failed or holds no recording)")
    rec = estimate.recording
    lo, hi = estimate.band_hz
    view = spectrum_view(rec.samples, rec.fs_hz, (lo, hi),
                         [m.frequency_hz for m in estimate.identification])
    freq, db, top = view.frequency_hz, view.level_db, view.top_hz
    plt = pyplot()
    fig, ax = plt.subplots(figsize=_FIGSIZE_IN)
    ax.plot(freq, db, lw=0.7, color="0.3", zorder=3)
    ax.axvspan(lo, hi, color="tab:blue", alpha=0.08, label="model band, mode 1")
    for mode in estimate.identification:
        ax.axvline(mode.frequency_hz, color="0.6", lw=0.6, ls=":")
    m1 = estimate.mode
    ax.plot([m1.frequency_hz], [2.0], "v", color="tab:red", ms=8, zorder=4,
            label=f"mode 1: {m1.frequency_hz:.2f} Hz, zeta {m1.damping_ratio:.2e}")
    ax.set_xlim(0, top)
    ax.set_ylim(max(db.min(), -100), 5)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("amplitude (dB re max)")
    p = estimate.posterior
    ax.set_title(f"{estimate.file}: tension {p.median_N / N_PER_KN:.2f} kN "
                 f"[{p.ci90_N[0] / N_PER_KN:.2f}, {p.ci90_N[1] / N_PER_KN:.2f}] (90 %)",
                 fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    return save_png(fig, path, dpi=_DPI)


def plot_track(result, path: str | os.PathLike, truth_kN=None) -> Path:
    """Tension against step: per-step medians with 90 % intervals, filtered and smoothed
    track with +-2 std bands.

    Parameters
    ----------
    result : SequenceResult
        One sequence (``estimates`` with ``step`` and ``posterior`` in N; ``track`` with
        ``filtered_mean_N``, ``filtered_std_N``, ``smoothed_mean_N``, ``smoothed_std_N``
        and ``track_steps``, or ``track=None`` for an untracked sequence).
    path : str or os.PathLike
        PNG to write (atomically).
    truth_kN : sequence of float, optional
        Known tensions (kN) per successful estimate (synthetic data), drawn as crosses.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ArgumentError
        If ``truth_kN`` does not hold one value per successful estimate.
    OSError
        If the file cannot be written.
    """
    ests = [e for e in result.estimates if e.ok]
    if truth_kN is not None and len(truth_kN) != len(ests):
        raise ArgumentError(f"truth_kN must hold one tension per successful estimate "
                            f"({len(ests)}), got {len(truth_kN)}")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=_FIGSIZE_IN)
    if ests:
        steps = np.array([e.step for e in ests], dtype=float)
        med = np.array([e.posterior.median_N for e in ests]) / N_PER_KN
        lo = np.array([e.posterior.ci90_N[0] for e in ests]) / N_PER_KN
        hi = np.array([e.posterior.ci90_N[1] for e in ests]) / N_PER_KN
        ax.errorbar(steps, med, yerr=[med - lo, hi - med], fmt="o", ms=4, capsize=3,
                    color="tab:blue", label="per-step median, 90 % interval")
    if result.track is not None:
        t = result.track
        s = np.array(result.track_steps, dtype=float)
        for mean, std, colour, label in (
                (t.filtered_mean_N, t.filtered_std_N, "tab:orange", "filtered (UKF)"),
                (t.smoothed_mean_N, t.smoothed_std_N, "tab:green", "smoothed (RTS)")):
            ax.plot(s, mean / N_PER_KN, "-", color=colour, label=f"{label} +-2 std")
            ax.fill_between(s, (mean - 2 * std) / N_PER_KN, (mean + 2 * std) / N_PER_KN,
                            color=colour, alpha=0.15)
    if truth_kN is not None and ests:
        ax.plot([e.step for e in ests], truth_kN, "x", color="k", label="true (synthetic)")
    ax.set_xlabel("tightening step")
    ax.set_ylabel("tension (kN)")
    ax.set_title(f"{result.sequence.name}: tension track", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return save_png(fig, path, dpi=_DPI)
