"""estimator.app.plots: a recording's spectrum and a tension track, as PNGs.

The fast tests draw stand-ins with known content (a synthetic decaying tone, a fixed track);
the slow one draws the real estimate of a shipped SYNTHETIC sample.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from pngcheck import assert_png, colour_pixels

from estimator.app.plots import SPECTRUM_FLOOR_DB, plot_spectrum, plot_track, spectrum_view
from estimator.exceptions import ArgumentError

FIGSIZE_IN, DPI = (7, 4), 110  # the writers' figure size and resolution
MIN_MARK_PIXELS = 20  # a marker of 8 pt at 110 dpi covers ~100 px
MIN_LINE_PIXELS = 100
SAMPLE = Path(__file__).resolve().parents[1] / "sample_signals" / "M12x260" / "step_05.wav"


def _mode(f_hz, zeta):
    return SimpleNamespace(frequency_hz=f_hz, damping_ratio=zeta)


def _posterior(median_N, half_width_N):
    return SimpleNamespace(median_N=median_N,
                           ci90_N=(median_N - half_width_N, median_N + half_width_N))


def fake_estimate(f_hz=1200.0, zeta=2e-3, fs_hz=48_000.0, duration_s=0.5, seed=3):
    """A successful estimate of a decaying tone at ``f_hz`` (SYNTHETIC, seeded)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(fs_hz * duration_s)) / fs_hz
    w = 2 * np.pi * f_hz
    x = np.exp(-zeta * w * t) * np.sin(w * t) + 1e-4 * rng.standard_normal(t.size)
    mode = _mode(f_hz, zeta)
    return SimpleNamespace(ok=True, file="synthetic.wav",
                           recording=SimpleNamespace(samples=x, fs_hz=fs_hz),
                           band_hz=(0.8 * f_hz, 1.2 * f_hz), identification=[mode, _mode(
                               3.1 * f_hz, 1e-3)], mode=mode,
                           posterior=_posterior(20e3, 1.5e3))


def fake_sequence(n=6, tracked=True, failed_step=None):
    steps = list(range(1, n + 1))
    estimates = [SimpleNamespace(ok=s != failed_step, step=s,
                                 posterior=_posterior(5e3 * s, 800.0)) for s in steps]
    track = None
    if tracked:
        mean = 5e3 * np.array(steps, dtype=float)
        std = np.full(n, 600.0)
        track = SimpleNamespace(filtered_mean_N=mean, filtered_std_N=std,
                                smoothed_mean_N=mean + 200.0, smoothed_std_N=std / 2)
    return SimpleNamespace(estimates=estimates, track=track,
                           track_steps=steps if tracked else [],
                           sequence=SimpleNamespace(name="bolt-A"))


class TestSpectrumView:
    def test_peak_at_the_tone(self):
        est = fake_estimate(f_hz=1200.0, fs_hz=48_000.0)
        view = spectrum_view(est.recording.samples, 48_000.0, est.band_hz, [1200.0, 3720.0])
        assert view.top_hz == pytest.approx(1.3 * 3720.0)
        assert view.frequency_hz[-1] <= view.top_hz
        peak = view.frequency_hz[np.argmax(view.level_db)]
        # 0.5 s padded 4x to 2^17 points: bins of 0.37 Hz, reduced in groups of ~2.
        assert abs(peak - 1200.0) < 1.0
        assert view.level_db.max() == pytest.approx(0.0, abs=0.5)
        assert view.level_db.min() >= SPECTRUM_FLOOR_DB

    def test_reduction_keeps_the_peak(self):
        est = fake_estimate(f_hz=1200.0)
        full = spectrum_view(est.recording.samples, 48_000.0, est.band_hz, max_points=10**7)
        small = spectrum_view(est.recording.samples, 48_000.0, est.band_hz, max_points=300)
        assert 300 <= small.frequency_hz.size < 600
        assert small.level_db.max() == full.level_db.max()  # the group maximum is kept

    def test_top_is_capped_at_nyquist(self):
        x = fake_estimate(f_hz=9_000.0, fs_hz=20_000.0).recording.samples
        assert spectrum_view(x, 20_000.0, (8000.0, 9500.0)).top_hz == 10_000.0

    def test_silent_record_is_flat_not_nan(self):
        view = spectrum_view(np.zeros(1000), 1000.0, (10.0, 100.0))
        assert np.all(np.isfinite(view.level_db))

    @pytest.mark.parametrize("kwargs, match", [
        (dict(samples=[]), "samples must not be empty"),
        (dict(samples=[1.0, np.nan]), "samples must contain only finite"),
        (dict(fs_hz=0.0), "fs_hz"),
        (dict(band_hz=(100.0, 10.0)), "band_hz"),
        (dict(padding=0), "padding"),
    ])
    def test_bad_arguments(self, kwargs, match):
        args = dict(samples=np.ones(64), fs_hz=1000.0, band_hz=(10.0, 100.0)) | kwargs
        with pytest.raises(ArgumentError, match=match):
            spectrum_view(args.pop("samples"), args.pop("fs_hz"), args.pop("band_hz"), **args)


class TestPlotSpectrum:
    def test_png_with_peak_marker(self, tmp_path):
        path = plot_spectrum(fake_estimate(), tmp_path / "spectrum.png")
        assert path == tmp_path / "spectrum.png"
        img = assert_png(path, FIGSIZE_IN, DPI)
        assert colour_pixels(img, "tab:red") > MIN_MARK_PIXELS  # mode-1 marker
        assert colour_pixels(img, "0.3") > MIN_LINE_PIXELS  # the spectrum curve

    def test_mode_near_nyquist(self, tmp_path):
        # 1.3x the mode would pass fs/2: the axis stops at the Nyquist frequency.
        est = fake_estimate(f_hz=9_000.0, fs_hz=20_000.0)
        assert_png(plot_spectrum(est, tmp_path / "s.png"), FIGSIZE_IN, DPI)

    def test_failed_estimate_is_refused(self, tmp_path):
        est = SimpleNamespace(ok=False, file="broken.wav", recording=None)
        with pytest.raises(ArgumentError, match="broken.wav"):
            plot_spectrum(est, tmp_path / "s.png")
        assert list(tmp_path.iterdir()) == []

    @pytest.mark.slow
    def test_real_estimate_of_a_shipped_sample(self, tmp_path):
        from estimator import load_bolt
        from estimator.app.pipeline import EstimateOptions, estimate_file

        est = estimate_file(SAMPLE, load_bolt("M12x260"), rng=np.random.default_rng(0),
                            options=EstimateOptions(inversion="grid"))
        img = assert_png(plot_spectrum(est, tmp_path / "s.png"), FIGSIZE_IN, DPI)
        assert colour_pixels(img, "tab:red") > MIN_MARK_PIXELS


class TestPlotTrack:
    def test_tracked_sequence(self, tmp_path):
        img = assert_png(plot_track(fake_sequence(), tmp_path / "t.png"), FIGSIZE_IN, DPI)
        for colour in ("tab:blue", "tab:orange", "tab:green"):  # steps, filtered, smoothed
            assert colour_pixels(img, colour) > MIN_LINE_PIXELS, colour

    def test_untracked_with_a_failed_step(self, tmp_path):
        seq = fake_sequence(tracked=False, failed_step=3)
        img = assert_png(plot_track(seq, tmp_path / "t.png"), FIGSIZE_IN, DPI)
        assert colour_pixels(img, "tab:blue") > MIN_MARK_PIXELS
        assert colour_pixels(img, "tab:orange") == 0

    def test_truth_crosses(self, tmp_path):
        seq = fake_sequence(tracked=False)
        truth = [5.0 * s for s in range(1, 7)]
        assert_png(plot_track(seq, tmp_path / "t.png", truth_kN=truth), FIGSIZE_IN, DPI)

    def test_no_successful_step(self, tmp_path):
        seq = fake_sequence(n=2, tracked=False)
        for e in seq.estimates:
            e.ok = False
        path = plot_track(seq, tmp_path / "t.png")
        img = assert_png(path, FIGSIZE_IN, DPI)  # empty axes and the title, still a figure
        assert colour_pixels(img, "tab:blue") == 0

    def test_truth_length_must_match(self, tmp_path):
        with pytest.raises(ArgumentError, match="truth_kN"):
            plot_track(fake_sequence(), tmp_path / "t.png", truth_kN=[1.0, 2.0])
