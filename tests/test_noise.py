"""Tests of estimator.signal.noise: mains hum, in-band level of coloured noise, whitening."""

import numpy as np
import pytest

from estimator.exceptions import SignalError
from estimator.signal.hits import noise_flatness
from estimator.signal.noise import (
    HUM_MIN_HARMONICS,
    MainsHum,
    find_mains_hum,
    in_band_noise_std,
    whitening_filter,
)
from estimator.sim.hostile import mains_hum, pink_in_band_std, pink_noise

FS = 48_000.0
MAINS_TOL_HZ = 0.01       # mains frequency found, Hz
AMPLITUDE_RTOL = 0.05     # line amplitudes found
OFF_NOMINAL_TOL_HZ = 0.005  # an off-nominal mains frequency found by the coarse search
WHITE_STD_RTOL = 0.1      # in-band std of white noise vs its std
PINK_STD_RTOL = 0.1       # in-band std of 1 s of pink noise vs the generator's expected level


class TestFindMainsHum:
    @pytest.mark.parametrize(("mains", "n"), [(50.0, 20), (60.0, 16)])
    def test_hum_in_noise(self, mains, n):
        rng = np.random.default_rng(0)
        x = rng.normal(0.0, 1e-3, int(FS)) + mains_hum(int(FS), FS, amplitude=0.03,
                                                          mains_hz=mains, n_harmonics=n,
                                                          rng=rng)
        hum = find_mains_hum(x, FS)
        assert isinstance(hum, MainsHum)
        assert hum.fundamental_hz == pytest.approx(mains, abs=MAINS_TOL_HZ)
        assert list(hum.harmonics) == list(range(1, n + 1))
        np.testing.assert_allclose(hum.amplitudes, 0.03 / hum.harmonics, rtol=AMPLITUDE_RTOL)
        resid = x - hum.waveform(x.size, FS)
        assert np.std(resid) == pytest.approx(1e-3, rel=0.05)
        assert "mains hum at" in hum.describe()

    def test_off_nominal_mains(self):
        rng = np.random.default_rng(1)
        t = np.arange(int(FS)) / FS
        x = rng.normal(0.0, 1e-3, t.size)
        for k in range(1, 8):
            x += 0.02 / k * np.cos(2 * np.pi * k * 50.07 * t + k)
        assert find_mains_hum(x, FS).fundamental_hz == pytest.approx(50.07, abs=MAINS_TOL_HZ)

    @pytest.mark.parametrize(("mains", "n", "duration_s"), [
        (50.17, 20, 2.0), (59.8, 16, 2.0),
        # The record of the report (a 12 s record's lines are 0.08 Hz wide: 50.17 Hz was
        # found at 50.00 Hz with a tenth of its amplitude). 12 s of refinement: slow.
        pytest.param(50.17, 20, 12.0, marks=pytest.mark.slow)])
    def test_off_nominal_within_tolerance_is_found_and_removed(self, mains, n, duration_s):
        # Before the coarse search over +-0.5 Hz: 50.139 Hz (2 s) and 49.985 Hz (12 s).
        rng = np.random.default_rng(3)
        m = int(duration_s * FS)
        x = rng.normal(0.0, 1e-3, m) + mains_hum(m, FS, amplitude=0.03, mains_hz=mains,
                                                   n_harmonics=n, rng=rng)
        hum = find_mains_hum(x, FS)
        assert hum.fundamental_hz == pytest.approx(mains, abs=OFF_NOMINAL_TOL_HZ)
        assert list(hum.harmonics) == list(range(1, n + 1))
        np.testing.assert_allclose(hum.amplitudes, 0.03 / hum.harmonics, rtol=AMPLITUDE_RTOL)
        assert np.std(x - hum.waveform(x.size, FS)) == pytest.approx(1e-3, rel=0.05)

    def test_white_noise_and_a_mode_on_a_harmonic_are_no_hum(self):
        rng = np.random.default_rng(2)
        x = rng.normal(0.0, 1e-3, int(FS))
        assert find_mains_hum(x, FS) is None
        t = np.arange(x.size) / FS
        x[2400:] += 0.5 * np.exp(-2 * np.pi * 800 * 1.8e-3 * t[:-2400]) * np.cos(
            2 * np.pi * 800 * t[:-2400])  # 800 Hz = 16 x 50 Hz: one line is not a hum
        assert find_mains_hum(x, FS) is None
        assert HUM_MIN_HARMONICS >= 2

    def test_too_short(self):
        assert find_mains_hum(np.zeros(100), FS) is None


class TestInBandNoiseStd:
    def test_white(self):
        x = np.random.default_rng(0).normal(0.0, 2e-3, 4800)
        assert in_band_noise_std(x, FS, 800.0, 50.0) == pytest.approx(2e-3, rel=WHITE_STD_RTOL)

    def test_pink(self):
        x = pink_noise(int(FS), std=5e-3, rng=np.random.default_rng(0))
        for f in (800.0, 3000.0):
            truth = pink_in_band_std(x.size, FS, f, std=5e-3)
            assert in_band_noise_std(x, FS, f, 50.0) == pytest.approx(truth, rel=PINK_STD_RTOL)
        # Low frequencies carry more of 1/f noise: the in-band level falls with frequency.
        assert pink_in_band_std(x.size, FS, 800.0, std=1.0) > 1.5

    def test_pieces(self):
        x = np.random.default_rng(1).normal(0.0, 1e-3, 192 * 20)
        assert in_band_noise_std(x, FS, 3000.0, segment=192) == pytest.approx(
            1e-3, rel=2 * WHITE_STD_RTOL)


class TestWhiteningFilter:
    def test_pink_becomes_white(self):
        x = pink_noise(int(FS), std=1.0, rng=np.random.default_rng(0))
        assert noise_flatness(x[:2400], FS) < 0.75
        from scipy import signal as sps

        a = whitening_filter([x[:2400]])
        assert a[0] == 1.0 and a.size == 13
        assert noise_flatness(sps.lfilter(a, [1.0], x)[2400:4800], FS) > 0.85

    def test_white_is_left_alone(self):
        x = np.random.default_rng(0).normal(size=4800)
        a = whitening_filter([x[:2400], x[2400:]], order=4)
        assert np.max(np.abs(a[1:])) < 0.1

    def test_too_short(self):
        with pytest.raises(SignalError, match="noise pieces too short for the AR order"):
            whitening_filter([np.zeros(5)], order=12)
        with pytest.raises(ValueError, match="too short"):   # SignalError is a ValueError
            whitening_filter([np.zeros(12), np.zeros(3)], order=12)
