"""Tests of estimator.signal.restrike: impacts as the innovations of a linear predictor, on
SYNTHETIC records with known hit times."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator.exceptions import ArgumentError
from estimator.signal.restrike import impulse_onsets, prediction_error
from estimator.sim.hostile import mains_hum, two_mode_doublet
from estimator.sim.taps import tap_response

FS = 48000.0
MODES = dict(frequencies_hz=[900.0, 2400.0, 4500.0], damping_ratios=[1e-4, 2e-4, 3e-4],
             amplitudes=[1.0, 0.5, 0.25])
ONSET_TOL = 48  # samples (1 ms): a spike's first sample against the pulse's start
HAMMER = Path(__file__).parents[1] / "sample_signals" / "M12x260" / "step_06_hammer.wav"


def tap(seed, snr_db, hits=(0.05,), amps=None):
    return tap_response(**MODES, fs_hz=FS, duration_s=1.0, rng=np.random.default_rng(seed),
                        snr_db=snr_db, hit_times_s=list(hits), hit_amplitudes=amps)


class TestPredictionError:
    def test_a_noise_free_ring_is_predicted(self):
        t = np.arange(20000) / FS
        x = np.exp(-2e-3 * 2 * np.pi * 900 * t) * np.sin(2 * np.pi * 900 * t)
        e = prediction_error(x, order=8)
        assert np.max(np.abs(e[100:])) < 1e-4 * np.max(np.abs(x))

    def test_white_noise_stays_white(self):
        x = np.random.default_rng(0).standard_normal(20000)
        e = prediction_error(x)
        assert np.std(e) == pytest.approx(1.0, rel=0.02)

    @pytest.mark.parametrize("order, x, match", [
        (0, np.ones(100), "order must be a positive integer"),
        (True, np.ones(100), "order must be a positive integer"),
        (32, np.ones(64), "more than 64 samples"),
        (4, np.full(100, 3.0), "constant"),
        (4, np.ones((10, 10)), "1-D"),
    ])
    def test_bad_input(self, order, x, match):
        with pytest.raises(ArgumentError, match=match):
            prediction_error(x, order=order)


class TestImpulseOnsets:
    def test_single_tap_has_one_impact(self):
        for seed in range(4):
            onsets = impulse_onsets(tap(seed, 50).samples, FS)
            assert onsets.size == 1 and abs(onsets[0] - 0.05 * FS) <= ONSET_TOL, onsets

    def test_a_weak_restrike_during_the_ring_is_found(self):
        # 0.3 of the first hit, 0.35 s later, at 60 dB: found within 1 ms.
        onsets = impulse_onsets(tap(2, 60, hits=(0.05, 0.4), amps=[1.0, 0.3]).samples, FS)
        np.testing.assert_allclose(onsets, [0.05 * FS, 0.4 * FS], atol=ONSET_TOL)

    @pytest.mark.parametrize("split", [0.01, 0.002, 0.0005])
    @pytest.mark.parametrize("zeta", [1.27e-4, 1e-3])
    def test_a_doublets_beats_are_not_impacts(self, split, zeta):
        x = two_mode_doublet(FS, 1.0, 3000.0, split, zeta, 50.0,
                             rng=np.random.default_rng(1))[0]
        onsets = impulse_onsets(np.asarray(x), FS)
        np.testing.assert_allclose(onsets, [0.05 * FS], atol=ONSET_TOL)

    def test_hum_is_predicted_too(self):
        rng = np.random.default_rng(3)
        x = tap(3, 50).samples + mains_hum(48000, FS, amplitude=0.02, rng=rng)
        assert impulse_onsets(x, FS).size == 1

    def test_low_snr_finds_nothing_rather_than_a_beat(self):
        assert impulse_onsets(tap(4, 20, hits=(0.05, 0.4), amps=[1.0, 0.3]).samples,
                              FS).size == 0

    def test_the_shipped_hammer_samples_two_hits_without_the_force(self):
        from estimator.signal.recording import read_recording

        rec = read_recording(HAMMER, channel=0)  # the response alone
        onsets = impulse_onsets(rec.samples, rec.fs_hz)
        # The force channel's segmentation starts the hits at samples 1557 and 18357.
        np.testing.assert_allclose(onsets, [1557, 18357], atol=ONSET_TOL)

    def test_excluded_samples_do_not_count(self):
        x = tap(5, 60).samples.copy()
        x[30000:30010] += 0.5  # a glitch: an innovation like an impact
        assert impulse_onsets(x, FS).size == 2
        mask = np.zeros(x.size, bool)
        mask[29990:30030] = True
        assert impulse_onsets(x, FS, exclude=mask).size == 1
        with pytest.raises(ArgumentError, match="exclude must have"):
            impulse_onsets(x, FS, exclude=mask[:-1])
