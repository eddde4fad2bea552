"""estimator.sim.hostile: the SYNTHETIC field-like records, checked against their definitions.

Fixed seeds; analytic truths (rails, envelopes, line amplitudes, the pink spectrum's level).
The estimators' behaviour on these records is tested in test_hits, test_modal and test_noise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.exceptions import ArgumentError
from estimator.sim.hostile import (
    HOSTILE_CASES,
    clip_at,
    clip_level_for,
    dc_drift,
    hostile_case,
    mains_hum,
    pink_in_band_std,
    pink_noise,
)

FS = 48_000.0


def test_clip_at_rails():
    x = clip_at([-2.0, -0.5, 0.0, 0.7, 3.0], 1.0)
    np.testing.assert_array_equal(x, [-1.0, -0.5, 0.0, 0.7, 1.0])
    with pytest.raises(ArgumentError, match="level"):
        clip_at([1.0], 0.0)


def test_clip_level_is_the_envelope_after_clip_s():
    level = clip_level_for(1.0, 3000.0, 1.27e-4, 0.4)
    assert level == pytest.approx(math.exp(-1.27e-4 * 2 * math.pi * 3000.0 * 0.4), rel=1e-15)
    assert clip_level_for(0.5, 800.0, 1e-3, 0.0) == 0.5


def test_mains_hum_lines_fall_as_one_over_k_and_stop_below_nyquist():
    n = 48_000  # 1 s: every line on an FFT bin
    x = mains_hum(n, FS, amplitude=0.2, mains_hz=50.0, n_harmonics=5,
                  rng=np.random.default_rng(0))
    amp = 2 * np.abs(np.fft.rfft(x)) / n
    np.testing.assert_allclose(amp[[50, 100, 150, 200, 250]], 0.2 / np.arange(1, 6), rtol=1e-9)
    assert amp[300] < 1e-12
    high = mains_hum(1000, 1000.0, amplitude=1.0, mains_hz=60.0, n_harmonics=20,
                     rng=np.random.default_rng(0))
    spec = np.abs(np.fft.rfft(high))
    assert spec[480] > 0.1 * spec.max()  # 8 x 60 = 480 Hz < 500 Hz is there
    assert spec[481:].max() < 1e-9 * spec.max()  # 540 Hz and above are left out


def test_pink_noise_std_and_slope():
    x = pink_noise(2**16, std=0.01, rng=np.random.default_rng(1))
    assert np.std(x) == pytest.approx(0.01, rel=1e-12)
    psd = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size)
    low = psd[(f > 0.001) & (f < 0.002)].mean()
    high = psd[(f > 0.1) & (f < 0.2)].mean()
    assert low / high == pytest.approx(100.0, rel=0.25)  # 1/f over a 100x frequency step


def test_pink_in_band_level_matches_the_generated_noise():
    n, f0, std = 2**16, 1000.0, 0.01
    level = pink_in_band_std(n, FS, f0, std=std)
    powers = []
    for seed in range(20):
        x = pink_noise(n, std=std, rng=np.random.default_rng(seed))
        spec = np.fft.rfft(x)
        f = np.fft.rfftfreq(n, 1 / FS)
        band = (f > 0.95 * f0) & (f < 1.05 * f0)
        powers.append(np.mean(np.abs(spec[band]) ** 2) * 2 / n ** 2 * n / 2)
    # White noise of std s has a per-bin mean |X|^2 = n s^2: the band's mean gives s^2.
    assert math.sqrt(np.mean(powers)) == pytest.approx(level, rel=0.05)


def test_dc_drift_is_a_quarter_sine():
    d = dc_drift(4001, 1000.0, span=0.2, period_s=16.0)  # 4 s = a quarter of 16 s
    assert d[0] == 0.0 and d[-1] == pytest.approx(0.2, rel=1e-12)
    assert np.all(np.diff(d) > 0)


class TestHostileCases:
    @pytest.mark.parametrize("name", HOSTILE_CASES)
    def test_every_case_is_a_finite_record_with_its_truth_and_bound(self, name):
        case = hostile_case(name, np.random.default_rng(7))
        assert case.name == name and case.fs_hz == FS
        assert np.all(np.isfinite(case.samples)) and np.std(case.samples) > 0
        lo, hi = case.band_hz
        assert lo < case.frequency_hz < hi
        assert case.crb_frequency_std_hz > 0 and case.crb_damping_std > 0
        assert (case.force is not None) == name.startswith("low SNR")

    def test_the_same_seed_gives_the_same_record(self):
        a = hostile_case(HOSTILE_CASES[2], np.random.default_rng(3))
        b = hostile_case(HOSTILE_CASES[2], np.random.default_rng(3))
        np.testing.assert_array_equal(a.samples, b.samples)

    def test_clipped_case_is_clipped_at_its_rail(self):
        case = hostile_case("clipped first 0.4 s", np.random.default_rng(0))
        rail = np.max(np.abs(case.samples))
        assert np.count_nonzero(np.abs(case.samples) == rail) > 100
