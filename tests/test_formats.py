"""Tests of estimator.signal.formats (FLAC, OGG, MP3 via libsndfile) and of the WAV variants
phones and recorders write (24/32-bit integer, float, WAVE_FORMAT_EXTENSIBLE), on SYNTHETIC taps
written here."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from estimator.exceptions import IdentificationError, SignalError
from estimator.signal.formats import audio_info, read_audio
from estimator.signal.modal import check_band_below_nyquist, identify
from estimator.signal.recording import read_recording, read_wav
from estimator.sim.taps import tap_response

FS = 48_000
F0, Z0 = 2500.0, 5e-4
F_RTOL_LOSSLESS = 1e-6     # a lossless file gives the clean tap's frequency
F_RTOL_LOSSY = 1e-4        # a 128 kbit/s-class codec keeps the frequency to 0.01 %
Z_RTOL_LOSSY = 0.2         # ... and moves the damping by up to 20 % (hence the warning)


def _tap(fs=FS, f=F0, z=Z0, seed=0):
    return tap_response([f], [z], [1.0], fs_hz=fs, duration_s=1.0,
                        rng=np.random.default_rng(seed), snr_db=60.0, peak_amplitude=0.5)


def _write(path, x, fs, fmt, subtype):
    sf.write(str(path), x, fs, format=fmt, subtype=subtype)
    return path


class TestReadAudio:
    @pytest.mark.parametrize(("ext", "fmt", "subtype", "atol"), [
        ("flac", "FLAC", "PCM_16", 2**-15), ("flac", "FLAC", "PCM_24", 2**-23),
    ])
    def test_flac_is_lossless(self, tmp_path, ext, fmt, subtype, atol):
        tap = _tap()
        path = _write(tmp_path / f"a.{ext}", tap.samples, FS, fmt, subtype)
        rec = read_recording(path)
        assert rec.fs_hz == FS and rec.unit == "FS"
        np.testing.assert_allclose(rec.samples, tap.samples, atol=atol)
        assert not any("lossy" in f for f in rec.quality_flags)
        m = identify(rec.samples, rec.fs_hz, (2000.0, 3000.0))[0]
        assert m.frequency_hz == pytest.approx(F0, rel=F_RTOL_LOSSLESS)

    @pytest.mark.parametrize(("ext", "fmt", "subtype"), [
        ("ogg", "OGG", "VORBIS"), ("mp3", "MP3", "MPEG_LAYER_III"),
    ])
    def test_lossy_formats_warn_about_damping(self, tmp_path, ext, fmt, subtype, caplog):
        tap = _tap()
        path = _write(tmp_path / f"a.{ext}", tap.samples, FS, fmt, subtype)
        rec = read_recording(path)
        flags = [f for f in rec.quality_flags if "lossy" in f]
        assert flags and "damping" in flags[0]
        assert any("lossy" in r.getMessage() and str(path) in r.getMessage()
                   for r in caplog.records)
        # Codec artefacts can add heavily damped poles beside the mode: take the nearest.
        ident = identify(rec.samples, rec.fs_hz, (2000.0, 3000.0))
        m = min(ident, key=lambda q: abs(q.frequency_hz - F0))
        assert m.frequency_hz == pytest.approx(F0, rel=F_RTOL_LOSSY)
        assert m.damping_ratio == pytest.approx(Z0, rel=Z_RTOL_LOSSY)

    def test_stereo_channel_and_force(self, tmp_path):
        tap = _tap()
        data = np.stack([tap.force * 0.5, tap.samples], axis=1)
        path = _write(tmp_path / "two.flac", data, FS, "FLAC", "PCM_24")
        rec = read_audio(path, channel=1, force_channel=0)
        np.testing.assert_allclose(rec.samples, tap.samples, atol=2**-23)
        np.testing.assert_allclose(rec.force, tap.force * 0.5, atol=2**-23)
        with pytest.raises(SignalError, match="force_channel and channel are both 1"):
            read_audio(path, channel=1, force_channel=1)
        with pytest.raises(SignalError, match="channel=2 out of range"):
            read_audio(path, channel=2)

    def test_rate_mismatch_and_info(self, tmp_path):
        path = _write(tmp_path / "a.flac", _tap().samples, FS, "FLAC", "PCM_16")
        info = audio_info(path)
        assert (info.fs_hz, info.n_channels, info.subtype) == (FS, 1, "PCM_16")
        assert info.duration_s == pytest.approx(1.0) and not info.lossy
        with pytest.raises(SignalError, match="fs_hz=44100 disagrees"):
            read_recording(path, fs_hz=44100)

    @pytest.mark.parametrize("content", [b"", b"fLaC" + bytes(30)])
    def test_empty_or_corrupt(self, tmp_path, content):
        path = tmp_path / "bad.flac"
        path.write_bytes(content)
        with pytest.raises(SignalError, match="bad.flac: (file is empty|not a readable FLAC)"):
            read_recording(path)

    def test_missing(self, tmp_path):
        with pytest.raises(SignalError, match="file not found"):
            read_audio(tmp_path / "none.ogg")


class TestWavVariants:
    """WAV files as recorders write them: 24/32-bit PCM, float, WAVE_FORMAT_EXTENSIBLE."""

    @pytest.mark.parametrize(("fmt", "subtype", "atol"), [
        ("WAV", "PCM_24", 2**-23), ("WAV", "PCM_32", 2**-31), ("WAV", "FLOAT", 1e-7),
        ("WAV", "DOUBLE", 0.0), ("WAVEX", "PCM_24", 2**-23), ("WAVEX", "FLOAT", 1e-7),
        ("WAVEX", "PCM_16", 2**-15),
    ])
    def test_read_wav(self, tmp_path, fmt, subtype, atol):
        tap = _tap()
        path = _write(tmp_path / "a.wav", tap.samples, FS, fmt, subtype)
        if fmt == "WAVEX":
            # The format tag at byte 20 says WAVE_FORMAT_EXTENSIBLE (0xFFFE).
            assert path.read_bytes()[20:22] == b"\xfe\xff"
        rec = read_wav(path)
        np.testing.assert_allclose(rec.samples, tap.samples, atol=atol + 1e-12)


class TestPhoneRates:
    """8 and 16 kHz phone recordings: fine below Nyquist, an error naming band and rate above."""

    @pytest.mark.parametrize("fs", [8000, 16000])
    def test_low_bolt_mode_at_phone_rate(self, tmp_path, fs):
        tap = _tap(fs=fs, f=1800.0, z=1e-3)
        path = _write(tmp_path / "phone.flac", tap.samples, fs, "FLAC", "PCM_16")
        rec = read_recording(path)
        m = identify(rec.samples, rec.fs_hz, (1500.0, 2100.0))[0]
        assert m.frequency_hz == pytest.approx(1800.0, rel=1e-5)
        assert m.damping_ratio == pytest.approx(1e-3, rel=0.02)

    def test_band_above_nyquist_names_band_and_rate(self):
        x = _tap(fs=8000, f=1800.0, z=1e-3).samples
        with pytest.raises(IdentificationError, match=r"3700-3900 Hz .* 8000 Hz recording"):
            identify(x, 8000.0, (3700.0, 3900.0))
        with pytest.raises(IdentificationError, match=r"4200-4800 Hz .* record at 9333 Hz"):
            identify(x, 8000.0, (4200.0, 4800.0))
        with pytest.raises(IdentificationError, match=r"record at 8222 Hz or more"):
            check_band_below_nyquist((3700.0, 3900.0), 8000.0)
        check_band_below_nyquist((3700.0, 3900.0), 16000.0)  # no error


# A lossy file's mode, found by half-power (the pipeline's rule), lies within this many of its
# reported stds of the truth: 6 seeds gave |error| / std <= 2.6 (OGG) and 3.8 (MP3), against
# 24-2500 (OGG) and 3-12 (MP3) for the parametric fit, whose stds ignore the codec's error.
K_STD_LOSSY = 4.0


@pytest.fixture(scope="module")
def m12_bolt():
    import dataclasses

    from estimator.model.bolt import BoltModel, load_bolt
    from estimator.model.config import Discrepancy

    return BoltModel(dataclasses.replace(load_bolt("M12x260").config, population=None,
                                         discrepancy=Discrepancy(1e-3, 0.1)))


class TestLossyPipeline:
    """A seeded SYNTHETIC bolt tap written as OGG Vorbis and MP3, through the pipeline."""

    @pytest.mark.parametrize(("ext", "fmt", "subtype", "codec"), [
        ("ogg", "OGG", "VORBIS", "OGG Vorbis"), ("mp3", "MP3", "MPEG_LAYER_III", "MP3"),
    ])
    def test_frequency_within_std_and_no_damping(self, tmp_path, m12_bolt, ext, fmt,
                                                 subtype, codec):
        from estimator.app.pipeline import EstimateOptions, estimate_signal, lossy_codec_of
        from estimator.sim.taps import bolt_tap

        tap = bolt_tap(m12_bolt, 20e3, rng=np.random.default_rng(4), snr_db=50.0)
        f_true = tap.truth["frequency_hz"][0]
        x = tap.samples / (2.0 * np.max(np.abs(tap.samples)))
        path = _write(tmp_path / f"tap.{ext}", x, int(tap.fs_hz), fmt, subtype)
        rec = read_recording(path)
        assert lossy_codec_of(rec.quality_flags) == codec
        est = estimate_signal(rec, m12_bolt, rng=np.random.default_rng(0),
                              options=EstimateOptions(inversion="grid"))
        m = est.mode
        assert abs(m.frequency_hz - f_true) < K_STD_LOSSY * m.frequency_std_hz
        assert "damping_ratio" not in est.posterior.observables
        # Out of the measurements too: the tracking across steps cannot use it either.
        assert all(q.damping_ratio is None for q in est.measurements)
        assert est.to_dict()["warnings"] == est.warnings
        assert f"{path}: lossy format ({codec}): damping not used for the tension" \
            in est.warnings
        asked = estimate_signal(rec, m12_bolt, rng=np.random.default_rng(0),
                                options=EstimateOptions(inversion="grid",
                                                        lossy_damping=True))
        assert "damping_ratio" in asked.posterior.observables
        assert not any("damping not used" in w for w in asked.warnings)

    def test_lossless_keeps_damping(self, tmp_path, m12_bolt):
        from estimator.app.pipeline import EstimateOptions, estimate_signal, lossy_codec_of
        from estimator.sim.taps import bolt_tap

        tap = bolt_tap(m12_bolt, 20e3, rng=np.random.default_rng(4), snr_db=50.0)
        x = tap.samples / (2.0 * np.max(np.abs(tap.samples)))
        rec = read_recording(_write(tmp_path / "tap.flac", x, int(tap.fs_hz), "FLAC",
                                    "PCM_24"))
        assert lossy_codec_of(rec.quality_flags) is None
        est = estimate_signal(rec, m12_bolt, rng=np.random.default_rng(0),
                              options=EstimateOptions(inversion="grid"))
        assert "damping_ratio" in est.posterior.observables
