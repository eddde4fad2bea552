"""Tests of estimator.signal.hits.segment_hits on synthetic tap records with known onsets."""

import numpy as np
import pytest

from estimator.exceptions import SignalError
from estimator.signal.crb import damped_sinusoids
from estimator.signal.hits import segment_hits

FS = 48_000.0
ONSET_TOL_SAMPLES = 2      # onset found within this many samples of the truth
NOISE_RTOL = 0.1           # pre-trigger noise std vs the true std
TAU_RTOL = 0.15            # envelope decay time constant vs the truth


def _record(onsets_s, duration_s=1.0, f=1500.0, z=2e-3, sigma=1e-3, dc=0.25, amp=1.0,
            seed=0):
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS)
    x = np.full(n, dc) + rng.normal(0.0, sigma, n)
    for k, t0 in enumerate(onsets_s):
        i0 = int(round(t0 * FS))
        x[i0:] += damped_sinusoids(n - i0, FS, f, z, amp, 0.5 + k)
    return x


class TestSegmentHits:
    def test_single_hit(self):
        x = _record([0.1])
        seg = segment_hits(x, FS)
        assert len(seg) == 1
        s = seg[0]
        assert abs(s.start_index - int(0.1 * FS)) <= ONSET_TOL_SAMPLES
        assert seg.noise_std == pytest.approx(1e-3, rel=NOISE_RTOL)
        assert seg.dc_offset == pytest.approx(0.25, abs=1e-3)
        assert abs(np.mean(seg.pre_trigger_noise)) < 1e-4
        tau = 1 / (2 * np.pi * 1500.0 * 2e-3)
        assert s.decay_time_s == pytest.approx(tau, rel=TAU_RTOL)
        assert s.samples[0] == pytest.approx(np.cos(0.5), abs=0.01)  # DC removed
        assert not s.double_hit and not s.clipped and seg.double_hits == 0
        assert s.peak_amplitude == pytest.approx(1.0, rel=0.01)
        assert s.snr_db == pytest.approx(60.0, abs=1.0)

    def test_segment_runs_past_the_noise_floor_but_stops_at_next_hit(self):
        x = _record([0.1, 0.4, 0.7])
        seg = segment_hits(x, FS)
        assert len(seg) == 3
        for s, t0 in zip(seg, [0.1, 0.4, 0.7], strict=True):
            assert abs(s.start_index - int(t0 * FS)) <= ONSET_TOL_SAMPLES
        assert seg[0].stop_index <= seg[1].start_index
        df = seg.to_pandas()
        assert list(df["double_hit"]) == [False] * 3 and len(df) == 3

    def test_double_hit_from_response(self):
        x = _record([0.1, 0.104], amp=1.0)
        seg = segment_hits(x, FS)
        assert len(seg) == 1
        assert seg[0].double_hit and seg.double_hits == 1
        # The segment starts after the rebound.
        assert abs(seg[0].start_index - int(0.104 * FS)) <= 3 * ONSET_TOL_SAMPLES
        assert any("double hit" in w for w in seg.warnings)

    def test_force_channel(self):
        n = int(0.6 * FS)
        force = np.random.default_rng(1).normal(0, 1e-3, n)
        resp = _record([], duration_s=0.6)
        pulse = np.sin(np.pi * np.arange(48) / 48)  # 1 ms half-sine
        for t0 in (0.1, 0.35):
            i0 = int(t0 * FS)
            force[i0:i0 + 48] += 100 * pulse
            resp[i0 + 24:] += damped_sinusoids(n - i0 - 24, FS, 1500.0, 2e-3, 1.0)
        seg = segment_hits(resp, FS, force=force)
        assert len(seg) == 2
        for s, t0 in zip(seg, (0.1, 0.35), strict=True):
            # Starts at the end of the pulse (within its last tenth).
            assert int(t0 * FS) + 40 <= s.start_index <= int(t0 * FS) + 50

    def test_double_hit_from_force(self):
        n = int(0.5 * FS)
        force = np.random.default_rng(2).normal(0, 1e-3, n)
        pulse = np.sin(np.pi * np.arange(48) / 48)
        i0 = int(0.1 * FS)
        force[i0:i0 + 48] += 100 * pulse
        force[i0 + 240:i0 + 288] += 30 * pulse  # rebound 5 ms later
        resp = _record([0.1], duration_s=0.5)
        seg = segment_hits(resp, FS, force=force)
        assert len(seg) == 1 and seg[0].double_hit

    def test_clipping_detected(self):
        x = np.clip(_record([0.1]), -0.6, 0.6)
        assert segment_hits(x, FS)[0].clipped
        assert segment_hits(x, FS, clipped=False)[0].clipped is False

    def test_no_hit(self):
        x = np.random.default_rng(0).normal(0, 1, 20_000)
        with pytest.raises(SignalError, match="no hit"):
            segment_hits(x, FS)

    def test_constant(self):
        with pytest.raises(SignalError, match="no hit"):
            segment_hits(np.full(20_000, 3.0), FS)

    @pytest.mark.parametrize("signal, kwargs, match", [
        (np.array([0.0, np.nan] * 5000), {}, "signal"),
        (np.zeros((2, 5000)), {}, "1-D"),
        (np.zeros(100), {}, "too short"),
        (np.zeros(20_000), {"force": np.zeros(10)}, "force"),
        (np.zeros(20_000), {"threshold_db": -1.0}, "threshold_db"),
    ])
    def test_invalid(self, signal, kwargs, match):
        with pytest.raises(SignalError, match=match):
            segment_hits(signal, FS, **kwargs)

    def test_invalid_fs(self):
        with pytest.raises(SignalError, match="fs_hz"):
            segment_hits(_record([0.1]), 0.0)


class TestNoFalseDoubleHits:
    """A single tap whose envelope keeps rising while its modes add up is one clean hit."""

    @pytest.mark.parametrize("pulse_s", [1e-4, 1e-3])
    @pytest.mark.parametrize("seed", range(4))
    def test_multi_mode_tap(self, seed, pulse_s):
        from estimator.sim.taps import tap_response

        rng = np.random.default_rng(seed)
        tap = tap_response([900.0, 2400.0, 4700.0], [1.2e-4, 1.5e-4, 4e-4], [1.0, 0.5, 0.25],
                           fs_hz=48000, duration_s=1.0, rng=rng,
                           pre_trigger_s=float(rng.uniform(0.03, 0.08)),
                           pulse_duration_s=pulse_s, snr_db=40.0)
        seg = segment_hits(tap.samples, 48000)
        assert len(seg) == 1 and seg.double_hits == 0 and not seg[0].double_hit


class TestClippedHits:
    """A tap whose first 0.4 s clip (the issue-12 case): the fit starts after the clipping."""

    F, Z = 3000.0, 1.27e-4

    def _clipped(self, clip_s=0.4, seed=0):
        from estimator.sim.hostile import clip_at, clip_level_for
        from estimator.sim.taps import tap_response

        tap = tap_response([self.F], [self.Z], [1.0], fs_hz=FS, duration_s=3.0,
                           rng=np.random.default_rng(seed), snr_db=50.0, peak_amplitude=1.0)
        level = clip_level_for(1.0, self.F, self.Z, clip_s)
        return clip_at(tap.samples, level), level

    def test_segment_starts_after_the_last_clipped_sample(self):
        x, level = self._clipped()
        seg = segment_hits(x, FS)
        s = seg[0]
        last = int(np.flatnonzero(np.abs(x) >= level)[-1])
        assert s.clipped and s.start_index == last + 1
        assert s.impact_index == pytest.approx(0.05 * FS, abs=ONSET_TOL_SAMPLES)
        # Clipped for about 0.4 s after the impact (the envelope starts 1 % above the peak).
        assert s.clipped_samples / FS == pytest.approx(0.4, abs=0.01)
        assert np.max(np.abs(s.samples)) < level
        assert any("clipped for 0.4" in w and "hit 1" in w for w in seg.warnings)

    def test_too_little_ring_left_is_an_error_naming_the_hit(self):
        # Clipped for 1.8 s: the ring left peaks 13 dB over the noise (< 20 dB).
        x, _ = self._clipped(clip_s=1.8)
        with pytest.raises(SignalError, match=r"hit 1 at 0\.05.* too little unclipped ring"):
            segment_hits(x, FS)

    def test_a_rejected_hit_leaves_the_others(self):
        x = _record([0.1], duration_s=0.9, amp=0.3, z=5e-3, dc=0.0)
        x += _record([0.5], duration_s=0.9, amp=100.0, z=5e-3, dc=0.0, sigma=0.0)
        x = np.clip(x, -1.0, 1.0)  # the second, harder tap saturates the converter
        seg = segment_hits(x, FS, min_unclipped_snr_db=70.0)
        assert len(seg) == 1 and len(seg.rejected) == 1
        assert seg[0].start_index == pytest.approx(0.1 * FS, abs=ONSET_TOL_SAMPLES)
        assert "hit 2 at 0.50" in seg.rejected[0] and "too little unclipped ring" in seg.rejected[0]


class TestNoPreTrigger:
    """A clean tap at sample 0 without noise is a hit; the noise comes from the tail."""

    def test_tap_at_sample_zero_without_noise(self):
        from estimator.sim.taps import tap_response

        # tau = 0.42 s: the 0.2 s record never decays 6 dB below its start.
        tap = tap_response([3000.0], [1.27e-4], [1.0], fs_hz=FS, duration_s=0.2,
                           rng=np.random.default_rng(0), snr_db=None, pre_trigger_s=0.0)
        seg = segment_hits(tap.samples, FS)
        assert len(seg) == 1 and seg[0].start_index == 0
        assert "tail" in seg.noise_source
        assert any("no pre-trigger" in w and "tail" in w for w in seg.warnings)

    def test_noise_from_the_tail_of_a_noisy_record(self):
        x = _record([0.0], duration_s=1.0, sigma=1e-3, z=5e-3)
        seg = segment_hits(x, FS)
        assert seg[0].start_index <= ONSET_TOL_SAMPLES
        assert seg.noise_std == pytest.approx(1e-3, rel=0.15)

    def test_silent_record_has_no_hit(self):
        x = np.random.default_rng(0).normal(0.0, 1e-3, int(FS))
        with pytest.raises(SignalError, match="no hit found"):
            segment_hits(x, FS)


class TestNoiseFlatness:
    def test_white_pink_and_hum(self):
        from estimator.signal.hits import WHITE_NOISE_FLATNESS, noise_flatness
        from estimator.sim.hostile import mains_hum, pink_noise

        rng = np.random.default_rng(0)
        assert noise_flatness(rng.normal(size=2400), FS) > 0.9
        assert noise_flatness(pink_noise(2400, std=1.0, rng=rng), FS) < WHITE_NOISE_FLATNESS
        hum = mains_hum(2400, FS, amplitude=3.0, n_harmonics=20, rng=rng)
        assert noise_flatness(hum + rng.normal(size=2400), FS) < WHITE_NOISE_FLATNESS
        assert np.isnan(noise_flatness(rng.normal(size=500), FS))

    def test_structured_noise_warns_when_left_in(self):
        from estimator.sim.hostile import hostile_case

        c = hostile_case("mains hum 50 Hz + 19 harmonics", np.random.default_rng(0))
        seg = segment_hits(c.samples, c.fs_hz, remove_hum=False)
        assert seg.noise_flatness < 0.1 and seg.hum is None
        assert any("not white" in w or "coloured" in w for w in seg.warnings)
        white = segment_hits(_record([0.1]), FS)
        assert white.noise_flatness > 0.9 and white.hum is None and white.noise_is_white
        assert not any("not white" in w or "coloured" in w for w in white.warnings)


HUM_NOISE_RTOL = 0.1      # fit noise std after the hum is removed, vs the true std
HUM_MAINS_TOL_HZ = 0.01   # mains frequency found
PINK_BAND_RTOL = 0.3      # in-band noise std of pink noise (from a 0.04 s pre-trigger: about
                          # 15 % scatter) vs the generator's expected in-band level


class TestStructuredNoise:
    """Hum and 1/f noise (issue 12): one hit, and the noise level the band fit sees."""

    @pytest.mark.parametrize(("name", "mains", "n_lines"), [
        ("mains hum 50 Hz + 19 harmonics", 50.0, 20), ("mains hum 60 Hz + 15 harmonics", 60.0, 16)])
    @pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow)])
    def test_hum_is_removed_and_the_hit_is_whole(self, name, mains, n_lines, seed):
        from estimator.sim.hostile import hostile_case

        c = hostile_case(name, np.random.default_rng(seed))
        seg = segment_hits(c.samples, c.fs_hz)
        assert len(seg) == 1 and seg.double_hits == 0
        assert abs(seg[0].start_index - int(0.05 * FS)) <= 2 * ONSET_TOL_SAMPLES  # pulse
        assert seg.hum is not None
        assert seg.hum.fundamental_hz == pytest.approx(mains, abs=HUM_MAINS_TOL_HZ)
        assert seg.hum.harmonics.size >= n_lines - 1
        sigma = 0.5 / 10 ** (50.0 / 20)
        assert seg.noise_std == pytest.approx(sigma, rel=HUM_NOISE_RTOL)
        assert seg.noise_is_white
        assert any("mains hum at" in w for w in seg.warnings)

    @pytest.mark.parametrize("seed", [3, 8])
    def test_dc_drift_is_one_hit_at_the_impact(self, seed):
        # Issue 12: a 0.2 FS drift cut one tap into three hits (each with a short segment's
        # std, 2.3x the bound); seeds 3 and 8 also met a start-up step of the drift filter.
        from estimator.sim.hostile import hostile_case

        c = hostile_case("DC drift (0.2 FS)", np.random.default_rng(seed))
        seg = segment_hits(c.samples, c.fs_hz)
        assert len(seg) == 1 and seg.double_hits == 0
        assert abs(seg[0].start_index - int(0.05 * FS)) <= 2 * ONSET_TOL_SAMPLES  # pulse
        sigma = 0.5 / 10 ** (50.0 / 20)
        assert seg.noise_std == pytest.approx(sigma, rel=HUM_NOISE_RTOL)
        assert seg.noise_is_white and "pre-trigger" in seg.noise_source
        assert any("DC drift" in w for w in seg.warnings)

    @pytest.mark.parametrize("seed", [5, 14])
    def test_pink_wander_is_no_hit_at_the_start(self, seed):
        # These seeds' 1/f wander made the record's start look louder than its quietest
        # windows: a hit at 0.5-7 ms, the noise from the tail, f off by 400-5000 bounds.
        from estimator.sim.hostile import hostile_case

        c = hostile_case("pink noise (40 dB)", np.random.default_rng(seed))
        seg = segment_hits(c.samples, c.fs_hz)
        assert len(seg) == 1
        assert abs(seg[0].start_index - int(0.05 * FS)) <= 2 * ONSET_TOL_SAMPLES
        assert "pre-trigger" in seg.noise_source and not seg.noise_is_white

    def test_a_clean_tap_is_not_a_drift(self):
        # The start of a tap leaks ~0.1 % of its peak below the drift cut: no drift warning.
        seg = segment_hits(_record([0.1]), FS)
        assert not any("DC drift" in w for w in seg.warnings)

    @pytest.mark.parametrize("seed", range(3))
    def test_pink_noise_one_hit_and_in_band_level(self, seed):
        from estimator.sim.hostile import pink_in_band_std, pink_noise
        from estimator.sim.taps import tap_response

        rng = np.random.default_rng(seed)
        tap = tap_response([800.0], [1.8e-3], [1.0], fs_hz=FS, duration_s=1.0, rng=rng,
                           snr_db=None, pre_trigger_s=0.05, peak_amplitude=0.5)
        noise = pink_noise(tap.samples.size, std=5e-3, rng=rng)
        seg = segment_hits(tap.samples + noise, FS)
        assert len(seg) == 1 and not seg.noise_is_white and seg.hum is None
        assert abs(seg[0].start_index - int(0.05 * FS)) <= 2 * ONSET_TOL_SAMPLES
        truth = pink_in_band_std(noise.size, FS, 800.0, std=5e-3)
        assert seg.band_noise_std(800.0, 50.0) == pytest.approx(truth, rel=PINK_BAND_RTOL)
        # The broadband std is not the in-band level of 1/f noise.
        assert seg.noise_std < 0.7 * truth
        assert any("coloured" in w for w in seg.warnings)


class TestRestrikeInTheResponse:
    """A second, weaker hit during a strong ring, with no force channel: the envelope alone
    took it for a doublet's beat; the response's prediction error finds it."""

    def test_the_shipped_hammer_sample_read_without_its_force(self):
        from pathlib import Path

        from estimator import load_bolt
        from estimator.signal.modal import identify
        from estimator.signal.recording import read_recording

        path = Path(__file__).parents[1] / "sample_signals" / "M12x260" / "step_06_hammer.wav"
        rec = read_recording(path, channel=0)  # SYNTHETIC: 20 kN, hits 0.35 s apart
        seg = segment_hits(rec.samples, rec.fs_hz)
        # The force channel's segmentation starts the hits at samples 1557 and 18357.
        np.testing.assert_allclose([s.start_index for s in seg.segments], [1557, 18357],
                                   atol=48)
        mode = identify(rec.samples, rec.fs_hz,
                        f_range_hz=load_bolt("M12x260").frequency_band_hz(1)).modes[0]
        # Was one 0.75 s hit: 911.64 Hz, zeta 4.65e-4 (truth 912.717431 Hz, 1.098161e-4).
        assert mode.n_hits == 2
        assert mode.frequency_hz == pytest.approx(912.717431, abs=5 * mode.frequency_std_hz)
        assert mode.damping_ratio == pytest.approx(1.098161e-4, rel=0.01)

    def test_a_clean_tap_gets_no_extra_hit(self):
        from estimator.sim.taps import tap_response

        for seed in range(3):
            tap = tap_response([900.0, 2400.0], [1e-4, 2e-4], [1.0, 0.5], fs_hz=48000.0,
                               duration_s=1.0, rng=np.random.default_rng(seed), snr_db=60.0)
            assert len(segment_hits(tap.samples, 48000.0).segments) == 1
