"""Pictures for the main job: a signal's spectrum with its identified peak, and the tension
track of a tightening sequence with credible bands."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator.plotting import pyplot, save_png

__all__ = ["plot_spectrum", "plot_track"]


def plot_spectrum(estimate, path) -> Path:
    """Amplitude spectrum of the recording with the bolt's band and the identified modes.

    Parameters
    ----------
    estimate : SignalEstimate
        A successful estimate that still holds its recording.
    path : path
        PNG to write (atomically).
    """
    plt = pyplot()
    rec = estimate.recording
    x = np.asarray(rec.samples, dtype=float)
    x = x - np.mean(x[: max(16, x.size // 50)])
    n = int(2 ** np.ceil(np.log2(4 * x.size)))
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size), n))
    freq = np.fft.rfftfreq(n, 1.0 / rec.fs_hz)
    db = 20 * np.log10(spec / spec.max() + 1e-12)
    lo, hi = estimate.band_hz
    top = max(hi, max((m.frequency_hz for m in estimate.identification), default=hi)) * 1.3
    top = min(top, rec.fs_hz / 2)
    # Peak-preserving reduction to ~3000 points: a lightly damped mode is a few bins wide,
    # and drawing 10^5 points lets the renderer shave it off.
    keep = freq <= top
    freq, db = freq[keep], db[keep]
    step = max(1, freq.size // 3000)
    m = freq.size // step * step
    freq = freq[:m].reshape(-1, step)[:, 0]
    db = db[:m].reshape(-1, step).max(axis=1)
    fig, ax = plt.subplots(figsize=(7, 4))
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
    ax.set_title(f"{estimate.file}: tension {p.median_N / 1e3:.2f} kN "
                 f"[{p.ci90_N[0] / 1e3:.2f}, {p.ci90_N[1] / 1e3:.2f}] (90 %)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    return save_png(fig, path, dpi=110)


def plot_track(result, path, truth_kN=None) -> Path:
    """Tension against step: per-step medians with 90 % intervals, filtered and smoothed
    track with +-2 std bands.

    Parameters
    ----------
    result : SequenceResult
        One tracked sequence.
    path : path
        PNG to write (atomically).
    truth_kN : sequence of float, optional
        Known tensions per estimate (synthetic data), drawn as crosses.
    """
    plt = pyplot()
    ests = [e for e in result.estimates if e.ok]
    fig, ax = plt.subplots(figsize=(7, 4))
    if ests:
        steps = np.array([e.step for e in ests], dtype=float)
        med = np.array([e.posterior.median_N for e in ests]) / 1e3
        lo = np.array([e.posterior.ci90_N[0] for e in ests]) / 1e3
        hi = np.array([e.posterior.ci90_N[1] for e in ests]) / 1e3
        ax.errorbar(steps, med, yerr=[med - lo, hi - med], fmt="o", ms=4, capsize=3,
                    color="tab:blue", label="per-step median, 90 % interval")
    if result.track is not None:
        t = result.track
        s = np.array(result.track_steps, dtype=float)
        for mean, std, colour, label in (
                (t.filtered_mean_N, t.filtered_std_N, "tab:orange", "filtered (UKF)"),
                (t.smoothed_mean_N, t.smoothed_std_N, "tab:green", "smoothed (RTS)")):
            ax.plot(s, mean / 1e3, "-", color=colour, label=f"{label} +-2 std")
            ax.fill_between(s, (mean - 2 * std) / 1e3, (mean + 2 * std) / 1e3, color=colour,
                            alpha=0.15)
    if truth_kN is not None and ests:
        ax.plot([e.step for e in ests], truth_kN, "x", color="k", label="true (synthetic)")
    ax.set_xlabel("tightening step")
    ax.set_ylabel("tension (kN)")
    ax.set_title(f"{result.sequence.name}: tension track", fontsize=10)
    ax.legend(fontsize=8)
    return save_png(fig, path, dpi=110)
