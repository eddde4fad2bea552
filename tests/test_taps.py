"""Tests of estimator.sim.taps: SYNTHETIC tap responses against their own ground truth."""

from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import fftconvolve
from script_modules import load_script as load_script_module

from estimator.exceptions import ArgumentError
from estimator.signal.recording import read_recording, read_wav, write_wav
from estimator.sim.taps import SyntheticTap, bolt_tap, quantize, tap_response

FS = 48000.0
F1 = 1000.0
ZETA1 = 2e-3


def single(rng=None, **kw):
    args = {"fs_hz": FS, "duration_s": 1.0, "rng": rng or np.random.default_rng(0)}
    args.update(kw)
    return tap_response([F1], [ZETA1], [1.0], **args)


def free_decay(truth, t):
    """Sum of the truth's damped sinusoids after the first hit."""
    tau = t - truth["hit_times_s"][0]
    out = np.zeros_like(t)
    for a, f, fd, z, ph in zip(truth["amplitude"], truth["frequency_hz"],
                               truth["damped_frequency_hz"], truth["damping_ratio"],
                               truth["phase_rad"], strict=True):
        out += a * np.exp(-z * 2 * np.pi * f * tau) * np.sin(2 * np.pi * fd * tau + ph)
    return out


def interpolated_peaks(x):
    """Local maxima of x, refined by a parabola through each maximum and its neighbours."""
    i = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:])) + 1
    a, b, c = x[i - 1], x[i], x[i + 1]
    return b - 0.125 * (a - c) ** 2 / (a - 2 * b + c)


class TestTapResponse:
    def test_fft_peak_at_true_frequency(self):
        f_true = 1234.56
        tap = tap_response([f_true], [1e-3], [1.0], fs_hz=FS, duration_s=1.0, snr_db=40,
                           rng=np.random.default_rng(1))
        spec = np.abs(np.fft.rfft(tap.samples - tap.samples.mean()))
        freqs = np.fft.rfftfreq(tap.samples.size, 1 / FS)
        bin_hz = FS / tap.samples.size
        assert abs(freqs[np.argmax(spec)] - f_true) <= bin_hz

    def test_log_decrement_gives_true_damping(self):
        tap = single(snr_db=None)
        t0 = tap.truth["hit_times_s"][0] + tap.truth["pulse_duration_s"]
        peaks = interpolated_peaks(tap.clean[tap.time_s > t0])
        k = 300  # cycles apart
        delta = math.log(peaks[10] / peaks[10 + k]) / k
        zeta = delta / math.sqrt(4 * math.pi**2 + delta**2)
        assert zeta == pytest.approx(ZETA1, rel=0.01)

    def test_matches_free_decay_of_truth_after_pulse(self):
        tap = tap_response([F1, 2760.0, 5400.0], [ZETA1, 3e-3, 4e-3], [1.0, -0.5, 0.25],
                           fs_hz=FS, duration_s=1.0, snr_db=None, rng=np.random.default_rng(0))
        after = tap.time_s > tap.truth["hit_times_s"][0] + tap.truth["pulse_duration_s"]
        np.testing.assert_allclose(tap.clean[after], free_decay(tap.truth, tap.time_s[after]),
                                   atol=1e-12)

    def test_closed_form_equals_numerical_convolution(self):
        # Impulse response convolved with the half-sine pulse on a 20x finer grid.
        fs = 20 * FS
        T = 1e-4
        t = np.arange(int(0.02 * fs)) / fs
        wn = 2 * np.pi * F1
        h = np.exp(-ZETA1 * wn * t) * np.sin(wn * math.sqrt(1 - ZETA1**2) * t)
        p = np.where(t <= T, np.sin(np.pi * t / T), 0.0)
        y = fftconvolve(h, p)[: t.size] / fs
        tap = tap_response([F1], [ZETA1], [1.0], fs_hz=fs, duration_s=0.02, pre_trigger_s=0.0,
                           pulse_duration_s=T, snr_db=None, peak_amplitude=1.0,
                           rng=np.random.default_rng(0))
        # Riemann-sum error of the numerical convolution is O(dt / T) ~ 1e-5.
        np.testing.assert_allclose(tap.clean, y / np.max(np.abs(y)), atol=1e-4)

    def test_pulse_filters_high_modes(self):
        # Half-sine spectrum |P(f)| ~ |cos(pi f T)| / |1 - (2 f T)^2|: zero at f = 1.5 / T.
        T = 1e-4
        tap = tap_response([1000.0, 15000.0], [1e-3, 1e-3], [1.0, 1.0], fs_hz=FS,
                           duration_s=0.2, pulse_duration_s=T, snr_db=None,
                           rng=np.random.default_rng(0))
        a_low, a_high = tap.truth["amplitude"]
        assert a_high / a_low < 1e-3  # not exactly 0: the pole is off the imaginary axis
        f = 4000.0
        tap = tap_response([1000.0, f], [1e-3, 1e-3], [1.0, 1.0], fs_hz=FS, duration_s=0.2,
                           pulse_duration_s=T, snr_db=None, rng=np.random.default_rng(0))

        def pulse_gain(freq):
            return abs(math.cos(math.pi * freq * T)) / abs(1 - (2 * freq * T) ** 2)

        ratio = tap.truth["amplitude"][1] / tap.truth["amplitude"][0]
        # Damping shifts the gain by O(zeta), i.e. 0.1 %.
        assert ratio == pytest.approx(pulse_gain(f) / pulse_gain(1000.0), rel=2e-3)

    @pytest.mark.parametrize("snr_db", [20.0, 40.0, 60.0])
    def test_snr_definition(self, snr_db):
        tap = single(snr_db=snr_db, dc_offset=0.1, rng=np.random.default_rng(3))
        noise = tap.samples - tap.clean - 0.1
        assert np.max(np.abs(tap.clean)) == pytest.approx(0.5, rel=1e-12)
        assert tap.noise_std == pytest.approx(0.5 * 10 ** (-snr_db / 20), rel=1e-12)
        # 48000 noise samples: the RMS is known to 1/sqrt(2 n) = 0.3 %; allow 4 sigma.
        measured = 20 * math.log10(np.max(np.abs(tap.clean)) / np.std(noise))
        assert measured == pytest.approx(snr_db, abs=20 * math.log10(1 + 4 / math.sqrt(2 * 48000)))

    def test_pre_trigger_and_dc(self):
        tap = single(pre_trigger_s=0.1, dc_offset=-0.02, snr_db=40,
                     rng=np.random.default_rng(4))
        pre = tap.time_s < 0.1
        assert np.all(tap.clean[pre] == 0.0)
        assert np.all(tap.force[pre] == 0.0)
        # mean of 4800 noise samples: std 0.005 / sqrt(4800) = 7e-5
        assert np.mean(tap.samples[pre]) == pytest.approx(-0.02, abs=4 * 0.005 / math.sqrt(4800))
        assert np.std(tap.samples[pre]) == pytest.approx(tap.noise_std, rel=0.05)
        assert np.abs(tap.clean[~pre][:10]).max() > 0

    def test_noise_free(self):
        tap = single(snr_db=None, dc_offset=0.01)
        assert tap.noise_std == 0.0
        np.testing.assert_array_equal(tap.samples, tap.clean + 0.01)
        assert tap.truth["snr_db"] == math.inf

    def test_deterministic_with_seed(self):
        a = single(rng=np.random.default_rng(42))
        b = single(rng=np.random.default_rng(42))
        c = single(rng=np.random.default_rng(43))
        np.testing.assert_array_equal(a.samples, b.samples)
        assert not np.array_equal(a.samples, c.samples)

    def test_force_is_half_sine_train(self):
        T = 2e-4
        tap = tap_response([F1], [ZETA1], [1.0], fs_hz=FS, duration_s=1.0,
                           hit_times_s=[0.1, 0.5], hit_amplitudes=[1.0, 0.6],
                           pulse_duration_s=T, snr_db=None, rng=np.random.default_rng(0))
        t = tap.time_s
        on1 = (t >= 0.1) & (t <= 0.1 + T)
        on2 = (t >= 0.5) & (t <= 0.5 + T)
        np.testing.assert_allclose(tap.force[on1], np.sin(np.pi * (t[on1] - 0.1) / T),
                                   atol=1e-12)
        np.testing.assert_allclose(tap.force[on2], 0.6 * np.sin(np.pi * (t[on2] - 0.5) / T),
                                   atol=1e-12)
        assert np.count_nonzero(tap.force) == np.count_nonzero(on1 | on2) - 2  # sin(0) = 0

    def test_two_hits_superpose(self):
        kw = {"fs_hz": FS, "duration_s": 1.0, "snr_db": None, "rng": np.random.default_rng(0)}
        both = tap_response([F1], [ZETA1], [1.0], hit_times_s=[0.05, 0.3],
                            hit_amplitudes=[1.0, 0.7], **kw)
        first = tap_response([F1], [ZETA1], [1.0], hit_times_s=[0.05], **kw)
        second = tap_response([F1], [ZETA1], [1.0], hit_times_s=[0.3], **kw)
        # Peak scaling is global: compare after normalising each by its first-hit amplitude.
        combo = first.clean / first.truth["amplitude"][0] \
            + 0.7 * second.clean / second.truth["amplitude"][0]
        np.testing.assert_allclose(both.clean / both.truth["amplitude"][0], combo, atol=1e-9)
        np.testing.assert_array_equal(both.truth["hit_times_s"], [0.05, 0.3])

    def test_doublet_split(self):
        split = 4.0
        # zeta = 1e-4: half-power bandwidth 0.2 Hz, well below the split.
        tap = tap_response([F1, 2760.0], [1e-4, 3e-3], [1.0, 0.5], fs_hz=FS, duration_s=4.0,
                           doublet_split_hz=split, snr_db=None, rng=np.random.default_rng(0))
        tr = tap.truth
        assert tr["kind"] == ("bending-1a", "bending-1b", "bending-2")
        np.testing.assert_allclose(tr["frequency_hz"][:2], [F1 - split / 2, F1 + split / 2])
        assert tr["mode1_frequency_hz"] == F1
        assert tr["mode1_damping_ratio"] == 1e-4
        assert tr["amplitude"][0] == pytest.approx(tr["amplitude"][1], rel=1e-4)
        # The two halves beat: the spectrum has two maxima near f1 +/- split/2.
        spec = np.abs(np.fft.rfft(tap.clean, 4 * tap.clean.size))
        freqs = np.fft.rfftfreq(4 * tap.clean.size, 1 / FS)
        band = (freqs > F1 - 10) & (freqs < F1 + 10)
        s, fb = spec[band], freqs[band]
        loc = np.flatnonzero((s[1:-1] > s[:-2]) & (s[1:-1] > s[2:])) + 1
        top2 = np.sort(fb[loc[np.argsort(s[loc])[-2:]]])
        np.testing.assert_allclose(top2, [F1 - split / 2, F1 + split / 2], atol=0.1)

    def test_foreign_peaks(self):
        tap = tap_response([F1], [ZETA1], [1.0], fs_hz=FS, duration_s=1.0, snr_db=None,
                           foreign_peaks=[(350.0, 0.01, 0.3)], rng=np.random.default_rng(0))
        assert tap.truth["kind"] == ("bending-1", "foreign")
        np.testing.assert_array_equal(tap.truth["frequency_hz"], [F1, 350.0])
        after = tap.time_s > 0.05 + 1e-4
        np.testing.assert_allclose(tap.clean[after], free_decay(tap.truth, tap.time_s[after]),
                                   atol=1e-12)

    def test_to_recording_and_pandas(self):
        tap = single()
        rec = tap.to_recording(with_force=True)
        np.testing.assert_array_equal(rec.samples, tap.samples)
        np.testing.assert_array_equal(rec.force, tap.force)
        assert rec.fs_hz == FS and rec.source is None and "synthetic" in rec.quality_flags
        assert list(tap.to_pandas().columns) == ["time_s", "samples", "force", "clean"]
        assert isinstance(tap, SyntheticTap) and tap.duration_s == 1.0

    @pytest.mark.parametrize(("kw", "err", "msg"), [
        ({"frequencies_hz": [30000.0]}, ValueError, "frequencies_hz"),
        ({"frequencies_hz": [-5.0]}, ValueError, "frequencies_hz"),
        ({"damping_ratios": [1.0]}, ValueError, "damping_ratios"),
        ({"damping_ratios": [0.0]}, ValueError, "damping_ratios"),
        ({"amplitudes": [1.0, 2.0]}, ValueError, "same length"),
        ({"amplitudes": [0.0]}, ValueError, "amplitudes must not all be zero"),
        ({"frequencies_hz": [np.nan]}, ValueError, "frequencies_hz"),
        ({"rng": 42}, ArgumentError, "rng must be a numpy.random.Generator"),
        ({"fs_hz": 0}, ValueError, "fs_hz"),
        ({"duration_s": -1}, ValueError, "duration_s"),
        ({"hit_times_s": [2.0]}, ValueError, "hit_times_s"),
        ({"hit_times_s": [0.1], "hit_amplitudes": [1, 2]}, ValueError, "hit_amplitudes"),
        ({"pre_trigger_s": -0.1}, ValueError, "pre_trigger_s"),
        ({"pulse_duration_s": 0}, ValueError, "pulse_duration_s"),
        ({"doublet_split_hz": 5000.0}, ValueError, "doublet_split_hz"),
        ({"foreign_peaks": [(100.0, 0.01)]}, ValueError, r"foreign_peaks\[0\]"),
        ({"snr_db": -math.inf}, ValueError, "snr_db"),
        ({"peak_amplitude": 0}, ValueError, "peak_amplitude"),
    ])
    def test_bad_arguments(self, kw, err, msg):
        args = {"frequencies_hz": [F1], "damping_ratios": [ZETA1], "amplitudes": [1.0],
                "fs_hz": FS, "duration_s": 1.0, "rng": np.random.default_rng(0)}
        args.update(kw)
        with pytest.raises(err, match=msg):
            tap_response(args.pop("frequencies_hz"), args.pop("damping_ratios"),
                         args.pop("amplitudes"), **args)


class TestQuantize:
    def test_int24_error_bound(self):
        x = single().samples
        q = quantize(x, "int24")
        assert np.max(np.abs(q - x)) <= 2.0**-23
        assert np.max(np.abs(q - x)) <= 2.0**-24 * (1 + 1e-12)  # half a code
        np.testing.assert_array_equal(q * 2**23, np.rint(q * 2**23))

    @pytest.mark.parametrize(("fmt", "bits"), [("uint8", 8), ("int16", 16), ("int32", 32)])
    def test_pcm_grid(self, fmt, bits):
        x = single().samples
        q = quantize(x, fmt)
        assert np.max(np.abs(q - x)) <= 2.0**-bits * (1 + 1e-12)

    def test_matches_wav_round_trip(self, tmp_path):
        x = single().samples
        for fmt in ("int16", "int24", "float32"):
            path = write_wav(tmp_path / f"{fmt}.wav", x, FS, sample_format=fmt)
            np.testing.assert_array_equal(read_wav(path).samples, quantize(x, fmt))

    def test_clips_to_rails(self):
        np.testing.assert_array_equal(quantize([1.5, -2.0, 1.0], "int16"),
                                      [32767 / 32768, -1.0, 32767 / 32768])

    def test_float_formats(self):
        x = np.array([0.1, -0.3])
        np.testing.assert_array_equal(quantize(x, "float64"), x)
        assert np.all(np.abs(quantize(x, "float32") - x) <= 2.0**-24 * np.abs(x))

    def test_bad_format(self):
        with pytest.raises(ValueError, match="sample_format"):
            quantize([0.0], "int12")


class FakeBolt:
    """Stand-in with the BoltModel.modes interface: f grows with tension."""

    name = "fake"

    def modes(self, tension_N, n_modes=3):
        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        base = np.array([800.0, 2200.0, 30000.0])[:n_modes, None]
        return SimpleNamespace(frequency_hz=base * (1 + t / 1e5),
                               damping_ratio=np.full((n_modes, t.size), 1.5e-3))


class TestBoltTap:
    def test_uses_model_modes_and_drops_above_band(self):
        tap = bolt_tap(FakeBolt(), 20e3, rng=np.random.default_rng(0), snr_db=None)
        # The 36 kHz mode is above 0.45 * fs and is left out.
        np.testing.assert_allclose(tap.truth["frequency_hz"], [960.0, 2640.0])
        np.testing.assert_allclose(tap.truth["damping_ratio"], [1.5e-3, 1.5e-3])
        assert tap.truth["tension_N"] == 20e3
        assert tap.truth["bolt"] == "fake"
        assert tap.truth["mode1_frequency_hz"] == pytest.approx(960.0)

    def test_passes_options(self):
        tap = bolt_tap(FakeBolt(), 0.0, rng=np.random.default_rng(0), n_modes=2,
                       relative_amplitudes=(1.0, 0.3), doublet_split_hz=2.0, fs_hz=25600,
                       duration_s=0.5)
        assert tap.samples.size == 12800
        assert tap.truth["kind"] == ("bending-1a", "bending-1b", "bending-2")

    @pytest.mark.parametrize(("kw", "msg"), [
        ({"n_modes": 0}, "n_modes"),
        ({"relative_amplitudes": (1.0,)}, "relative_amplitudes"),
        ({"tension_N": -1.0}, "tension_N"),
        ({"fs_hz": 1000.0}, "mode 1"),
    ])
    def test_bad_arguments(self, kw, msg):
        args = {"tension_N": 1e4, "rng": np.random.default_rng(0), **kw}
        with pytest.raises(ValueError, match=msg):
            bolt_tap(FakeBolt(), args.pop("tension_N"), **args)


# --------------------------------------------------------------------------- sample script

REPO = Path(__file__).resolve().parents[1]


def load_script():
    return load_script_module("scripts/make_sample_signals.py")


def read_manifest(path):
    lines = path.read_text().splitlines()
    return lines[0], list(csv.DictReader(lines[1:]))


class TestMakeSamples:
    """The generator script, on a stand-in bolt so the test does not depend on the model."""

    @pytest.fixture
    def script(self, monkeypatch):
        module = load_script()
        monkeypatch.setattr(module, "load_bolt", lambda name: FakeBolt())
        return module

    def test_deterministic_bytes(self, script, tmp_path):
        a = script.make_samples(tmp_path / "a", bolts=("B1",))
        b = script.make_samples(tmp_path / "b", bolts=("B1",))
        assert [p.relative_to(tmp_path / "a") for p in a] == \
            [p.relative_to(tmp_path / "b") for p in b]
        for pa, pb in zip(a, b, strict=True):
            assert hashlib.sha256(pa.read_bytes()).digest() == \
                hashlib.sha256(pb.read_bytes()).digest(), pa.name
        c = script.make_samples(tmp_path / "c", 1, bolts=("B1",))
        assert c[0].read_bytes() != a[0].read_bytes()

    def test_contents_read_back(self, script, tmp_path):
        files = script.make_samples(tmp_path, bolts=("B1",))
        names = [p.name for p in files]
        assert names[:10] == [f"step_{i:02d}.wav" for i in range(1, 11)]
        assert names[10:] == ["step_06.csv", "step_06.uff", "step_06_hammer.wav",
                              "manifest.csv"]
        for p in files[:10] + [files[12]]:
            assert p.stat().st_size <= 150_000, p.name
        first, rows = read_manifest(tmp_path / "B1" / "manifest.csv")
        assert first.startswith("# SYNTHETIC data generated by scripts/make_sample_signals.py "
                                f"(seed {script.SEED})")
        assert list(rows[0]) == ["file", "step", "tension_kN", "frequency_hz", "damping_ratio"]
        assert [float(r["tension_kN"]) for r in rows[:10]] == list(script.TENSIONS_KN)
        for row in rows:
            # the stand-in's mode 1: 800 Hz * (1 + N / 1e5), zeta 1.5e-3
            tension = float(row["tension_kN"]) * 1e3
            assert float(row["frequency_hz"]) == pytest.approx(800 * (1 + tension / 1e5),
                                                               abs=1e-6)
            assert float(row["damping_ratio"]) == pytest.approx(1.5e-3, rel=1e-6)
            rec = read_recording(tmp_path / "B1" / row["file"],
                                 force_channel=1 if "hammer" in row["file"] else None)
            assert not rec.clipped
            if row["file"].endswith(".wav"):
                assert rec.fs_hz == 48000 and rec.unit == "FS"
            else:
                assert rec.fs_hz == pytest.approx(25600, rel=1e-7) and rec.unit == "m/s^2"
            # FFT peak within a bin of the manifest's frequency (1 s at 48 kHz: 1 Hz bins)
            x = rec.samples - rec.samples.mean()
            spec = np.abs(np.fft.rfft(x))
            freqs = np.fft.rfftfreq(x.size, 1 / rec.fs_hz)
            assert abs(freqs[np.argmax(spec)] - float(row["frequency_hz"])) <= \
                rec.fs_hz / x.size
        hammer = read_recording(tmp_path / "B1" / "step_06_hammer.wav", force_channel=1)
        assert hammer.force.max() == pytest.approx(0.8, rel=0.05)
        assert hammer.force is not None and hammer.channel == 0


POPULATION_F_RTOL = 0.15  # bolt-to-bolt spread of the first bending frequency (14 % at 1 kN)
POPULATION_Z_FACTOR = 2.0  # ... and of the damping ratio (a factor, at low tension)


@pytest.mark.skipif(not (REPO / "sample_signals" / "M12x260" / "manifest.csv").exists(),
                    reason="sample_signals/ not generated yet")
class TestShippedSamples:
    """The committed sample_signals/ agree with the shipped bolt models."""

    @pytest.mark.parametrize("name", ["M12x260", "M12x140"])
    def test_manifest_matches_model(self, name):
        from estimator import load_bolt

        bolt = load_bolt(name)
        first, rows = read_manifest(REPO / "sample_signals" / name / "manifest.csv")
        assert first.startswith("# SYNTHETIC")
        assert len({r["step"] for r in rows}) >= 8
        tensions = np.array([float(r["tension_kN"]) for r in rows]) * 1e3
        assert tensions.min() <= 1e3 and tensions.max() >= 40e3
        f = np.array([float(r["frequency_hz"]) for r in rows])
        z = np.array([float(r["damping_ratio"]) for r in rows])
        # The tapped bolt is one bolt of the type's SYNTHETIC population (sample_signals/
        # README.md), not the type's mean curve: within the bolt-to-bolt spread of it.
        assert "population bolt" in first
        np.testing.assert_allclose(f, [float(bolt.frequency_hz(t)) for t in tensions],
                                   rtol=POPULATION_F_RTOL)
        z_model = np.array([float(bolt.damping_ratio(t)) for t in tensions])
        assert np.all(np.abs(np.log(z / z_model)) < np.log(POPULATION_Z_FACTOR))
        order = np.argsort(tensions, kind="stable")
        assert np.all(np.diff(f[order]) >= 0)  # the bolt stiffens as it is tightened
        for row in rows:
            path = REPO / "sample_signals" / name / row["file"]
            rec = read_recording(path)
            assert not rec.clipped
            if path.suffix == ".wav":
                assert path.stat().st_size <= 150_000
