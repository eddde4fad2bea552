"""Tests of estimator.signal.recording: readers, writer and input checks, on files written here."""

from __future__ import annotations

import logging
import re
import struct

import numpy as np
import pytest
import scipy.io.wavfile

from estimator.exceptions import SignalError
from estimator.signal.recording import (
    PCM_FORMATS,
    SAMPLE_FORMATS,
    Recording,
    read_csv,
    read_recording,
    read_uff,
    read_wav,
    to_pcm_codes,
    write_wav,
)

FS = 48000
N = 4800  # 0.1 s
# Half a code of each PCM format: the largest rounding error of a round trip.
HALF_LSB = {fmt: 2.0 ** -bits for fmt, bits in PCM_FORMATS.items()}
FLOAT32_REL = 2.0 ** -24  # float32 rounding, relative


def decay(n=N, fs=FS, f=1234.5, zeta=2e-3, amp=0.6, seed=0):
    """A damped sinusoid plus a little noise, |x| < 1."""
    t = np.arange(n) / fs
    rng = np.random.default_rng(seed)
    return amp * np.exp(-zeta * 2 * np.pi * f * t) * np.sin(2 * np.pi * f * t) \
        + 1e-3 * rng.standard_normal(n)


def in_path(path):
    """A regex that matches a message starting with ``path``."""
    return "^" + re.escape(str(path))


def wav_bytes(payload: bytes, *, tag=1, nch=1, fs=FS, bits=16, declared=None):
    """Hand-made WAV file bytes (for malformed-header cases)."""
    width = bits // 8
    fmt = struct.pack("<HHIIHH", tag, nch, fs, fs * nch * width, nch * width, bits)
    size = len(payload) if declared is None else declared
    body = b"fmt " + struct.pack("<I", 16) + fmt + b"data" + struct.pack("<I", size) + payload
    return b"RIFF" + struct.pack("<I", 4 + len(body)) + b"WAVE" + body


# --------------------------------------------------------------------------- WAV


class TestReadWav:
    @pytest.mark.parametrize("fmt", SAMPLE_FORMATS)
    def test_round_trip_every_format(self, tmp_path, fmt):
        x = decay()
        path = write_wav(tmp_path / f"x_{fmt}.wav", x, FS, sample_format=fmt)
        rec = read_wav(path)
        assert rec.fs_hz == FS
        assert rec.unit == "FS"
        assert rec.full_scale == 1.0
        assert rec.samples.dtype == np.float64
        assert rec.samples.shape == (N,)
        assert rec.source == path
        assert rec.channel == 0
        assert rec.force is None
        assert not rec.clipped
        err = np.max(np.abs(rec.samples - x))
        if fmt in HALF_LSB:
            assert err <= HALF_LSB[fmt] * (1 + 1e-9)
        elif fmt == "float32":
            assert err <= FLOAT32_REL * np.max(np.abs(x))
        else:
            assert err == 0.0

    @pytest.mark.parametrize(("fmt", "dtype", "scale"), [
        ("uint8", np.uint8, None), ("int16", np.int16, 2.0**15), ("int32", np.int32, 2.0**31),
        ("float32", np.float32, 1.0), ("float64", np.float64, 1.0)])
    def test_reads_files_written_by_scipy(self, tmp_path, fmt, dtype, scale):
        x = decay()
        if fmt == "uint8":
            data = np.clip(np.rint(x * 128 + 128), 0, 255).astype(np.uint8)
            expected = (data.astype(float) - 128) / 128
        elif scale == 1.0:
            data = x.astype(dtype)
            expected = data.astype(float)
        else:
            data = np.rint(x * scale).astype(dtype)
            expected = data / scale
        path = tmp_path / "scipy.wav"
        scipy.io.wavfile.write(path, FS, data)
        rec = read_wav(path)
        np.testing.assert_array_equal(rec.samples, expected)

    def test_int24_agrees_with_scipy_reader(self, tmp_path):
        # scipy reads 24-bit PCM as int32 codes shifted left by 8 bits.
        x = decay()
        path = write_wav(tmp_path / "x24.wav", x, FS, sample_format="int24")
        fs, data = scipy.io.wavfile.read(path)
        assert fs == FS and data.dtype == np.int32
        np.testing.assert_array_equal(read_wav(path).samples, data / 2.0**31)
        np.testing.assert_array_equal(data >> 8, to_pcm_codes(x, "int24"))

    def test_int24_extremes_and_odd_length(self, tmp_path):
        codes = np.array([0, 1, -1, 2**23 - 1, -(2**23), 12345, -54321] * 11)  # 77: odd bytes
        x = codes / 2.0**23
        path = write_wav(tmp_path / "ext.wav", x, 4800, sample_format="int24")
        assert path.stat().st_size % 2 == 0  # word-aligned chunk with pad byte
        rec = read_wav(path)
        np.testing.assert_array_equal(rec.samples * 2**23, codes)

    def test_multichannel_channel_and_force(self, tmp_path):
        resp = decay()
        force = np.zeros(N)
        force[100:105] = np.sin(np.pi * np.arange(5) / 4) * 0.8
        other = decay(f=400.0, amp=0.3, seed=2)
        path = write_wav(tmp_path / "three.wav", np.column_stack([force, resp, other]), FS,
                         sample_format="int16")
        rec = read_wav(path, channel=1, force_channel=0)
        assert rec.channel == 1
        np.testing.assert_allclose(rec.samples, resp, atol=HALF_LSB["int16"])
        np.testing.assert_allclose(rec.force, force, atol=HALF_LSB["int16"])
        last = read_wav(path, channel=-1)
        assert last.channel == 2
        np.testing.assert_allclose(last.samples, other, atol=HALF_LSB["int16"])

    def test_extensible_format_header(self, tmp_path):
        codes = to_pcm_codes(decay(), "int24")
        payload = (codes & 0xFFFFFF).astype("<u4").view(np.uint8).reshape(-1, 4)[:, :3].tobytes()
        fmt = struct.pack("<HHIIHH", 0xFFFE, 1, FS, FS * 3, 3, 24)
        fmt += struct.pack("<HHI", 22, 24, 4) + struct.pack("<H", 1) + b"\x00" * 14
        body = b"fmt " + struct.pack("<I", len(fmt)) + fmt
        body += b"LIST" + struct.pack("<I", 4) + b"INFO"  # an unrelated chunk is skipped
        body += b"data" + struct.pack("<I", len(payload)) + payload
        path = tmp_path / "ext.wav"
        path.write_bytes(b"RIFF" + struct.pack("<I", 4 + len(body)) + b"WAVE" + body)
        np.testing.assert_array_equal(read_wav(path).samples * 2**23, codes)

    @pytest.mark.parametrize(("kw", "msg"), [
        ({"channel": 2}, r"channel=2 out of range: the file has 2"),
        ({"channel": -3}, r"channel=-3 out of range"),
        ({"force_channel": 5}, r"force_channel=5 out of range"),
        ({"channel": 1, "force_channel": 1}, r"force_channel and channel are both 1"),
        ({"channel": "left"}, r"channel must be an integer index"),
        ({"fs_hz": 44100}, r"fs_hz=44100 disagrees with the sampling rate 48000"),
    ])
    def test_bad_channel_or_fs(self, tmp_path, kw, msg):
        path = write_wav(tmp_path / "two.wav", np.column_stack([decay(), decay(seed=1)]), FS)
        with pytest.raises(SignalError, match=in_path(path) + ".*" + msg):
            read_wav(path, **kw)

    def test_missing_file(self, tmp_path):
        path = tmp_path / "nope.wav"
        with pytest.raises(SignalError, match=in_path(path) + ": file not found"):
            read_wav(path)

    def test_directory(self, tmp_path):
        with pytest.raises(SignalError, match=in_path(tmp_path) + ": is a directory"):
            read_wav(tmp_path)

    def test_empty_file(self, tmp_path):
        path = tmp_path / "empty.wav"
        path.write_bytes(b"")
        with pytest.raises(SignalError, match=in_path(path) + ": file is empty"):
            read_wav(path)

    def test_truncated_data(self, tmp_path):
        path = write_wav(tmp_path / "t.wav", decay(), FS)
        path.write_bytes(path.read_bytes()[:-1000])
        with pytest.raises(SignalError, match=in_path(path) + ": truncated WAV: header "
                           r"declares 9600 data bytes, file holds 8600"):
            read_wav(path)

    def test_truncated_header(self, tmp_path):
        path = write_wav(tmp_path / "t.wav", decay(), FS)
        path.write_bytes(path.read_bytes()[:30])
        with pytest.raises(SignalError, match=in_path(path) + ": corrupt or truncated WAV"):
            read_wav(path)

    def test_tiny_file(self, tmp_path):
        path = tmp_path / "t.wav"
        path.write_bytes(b"RIFF")
        with pytest.raises(SignalError, match=in_path(path) + ": truncated or not a WAV"):
            read_wav(path)

    def test_not_a_wav(self, tmp_path):
        path = tmp_path / "text.wav"
        path.write_text("time,accel\n0,1\n" * 20)
        with pytest.raises(SignalError, match=in_path(path) + ": not a WAV file"):
            read_wav(path)

    @pytest.mark.parametrize(("tag", "bits", "width"), [(1, 12, 2), (6, 8, 1), (3, 16, 2)])
    def test_unsupported_encoding(self, tmp_path, tag, bits, width):
        path = tmp_path / "odd.wav"
        path.write_bytes(wav_bytes(b"\x01\x02" * 200, tag=tag, bits=bits))
        with pytest.raises(SignalError, match=in_path(path) + ": unsupported WAV encoding"):
            read_wav(path)

    def test_nan_samples(self, tmp_path):
        x = decay()
        x[1000] = np.nan
        path = tmp_path / "nan.wav"
        path.write_bytes(wav_bytes(x.astype("<f4").tobytes(), tag=3, bits=32))
        with pytest.raises(SignalError, match=in_path(path) + r": 1 non-finite samples "
                           r"\(NaN or inf\); first is NaN at index 1000"):
            read_wav(path)

    def test_inf_samples(self, tmp_path):
        x = decay()
        x[7] = -np.inf
        path = tmp_path / "inf.wav"
        path.write_bytes(wav_bytes(x.astype("<f8").tobytes(), tag=3, bits=64))
        with pytest.raises(SignalError, match=in_path(path) + ".*first is inf at index 7"):
            read_wav(path)

    def test_all_zeros(self, tmp_path):
        path = write_wav(tmp_path / "z.wav", np.zeros(N), FS)
        with pytest.raises(SignalError, match=in_path(path) + ": samples are all zeros"):
            read_wav(path)

    def test_dc_only(self, tmp_path):
        path = write_wav(tmp_path / "dc.wav", np.full(N, 0.25), FS, sample_format="int24")
        with pytest.raises(SignalError, match=in_path(path) + r": samples are constant "
                           r"\(0.25\): only DC"):
            read_wav(path)

    @pytest.mark.parametrize(("n", "fs"), [(63, FS), (400, FS)])  # < 64 samples; 8.3 ms
    def test_too_short(self, tmp_path, n, fs):
        path = write_wav(tmp_path / "short.wav", decay(n=n), fs)
        with pytest.raises(SignalError, match=in_path(path) + ": recording too short"):
            read_wav(path)

    def test_minimum_length_accepted(self, tmp_path):
        n = int(0.010 * FS)  # exactly 10 ms, 480 samples
        assert read_wav(write_wav(tmp_path / "ok.wav", decay(n=n), FS)).samples.size == n

    def test_force_channel_checked(self, tmp_path):
        path = write_wav(tmp_path / "f.wav", np.column_stack([decay(), np.zeros(N)]), FS)
        with pytest.raises(SignalError, match=in_path(path) + ": force samples are all zeros"):
            read_wav(path, force_channel=1)


class TestClipping:
    @pytest.mark.parametrize("fmt", ["uint8", "int16", "int24", "int32", "float32"])
    def test_clipped_flagged_with_warning(self, tmp_path, fmt, caplog):
        x = 2.5 * decay()  # peaks up to ~1.5 full scale: many samples beyond the rails
        path = write_wav(tmp_path / "clip.wav", np.clip(x, -1, 1), FS, sample_format=fmt)
        with caplog.at_level(logging.WARNING, logger="estimator.signal.recording"):
            rec = read_wav(path)
        assert rec.clipped
        assert "clipped" in rec.quality_flags
        assert any("clipped recording" in r.getMessage() and str(path) in r.getMessage()
                   for r in caplog.records)

    def test_writer_clips_beyond_full_scale(self, tmp_path, caplog):
        with caplog.at_level(logging.WARNING, logger="estimator.signal.recording"):
            path = write_wav(tmp_path / "c.wav", 2.5 * decay(), FS, sample_format="int16")
        assert any("beyond full scale clipped" in r.getMessage() for r in caplog.records)
        rec = read_wav(path)
        assert rec.clipped
        assert rec.samples.max() == 32767 / 32768 and rec.samples.min() == -1.0

    @pytest.mark.parametrize(("n_rail", "clipped"), [(2, False), (3, True)])
    def test_threshold_is_three_samples(self, tmp_path, n_rail, clipped):
        x = 0.5 * decay()
        x[200:200 + n_rail] = 1.0  # written as the top code 32767
        rec = read_wav(write_wav(tmp_path / "c.wav", x, FS, sample_format="int16"))
        assert rec.clipped is clipped
        assert ("clipped" in rec.quality_flags) is clipped

    def test_negative_rail_counts(self, tmp_path):
        x = 0.5 * decay()
        x[[10, 500, 900]] = -1.0
        assert read_wav(write_wav(tmp_path / "c.wav", x, FS, sample_format="int24")).clipped

    def test_near_full_scale_not_clipped(self, tmp_path):
        x = decay()
        x *= 0.999 / np.max(np.abs(x))
        assert not read_wav(write_wav(tmp_path / "c.wav", x, FS, sample_format="int16")).clipped

    def test_csv_repeated_maximum_is_clipping(self, tmp_path):
        x = np.round(decay(), 6)
        x[[50, 51, 52]] = 0.75  # an amplifier saturating at 0.75 V
        x = np.clip(x, -0.75, 0.75)
        path = tmp_path / "sat.csv"
        path.write_text("# fs_hz = 48000\n" + "\n".join(f"{v:.6f}" for v in x))
        rec = read_csv(path)
        assert rec.clipped and "clipped" in rec.quality_flags
        path.write_text("# fs_hz = 48000\n" + "\n".join(f"{v:.6f}" for v in decay()))
        assert not read_csv(path).clipped


class TestWriteWav:
    def test_leaves_no_temporary_file(self, tmp_path):
        write_wav(tmp_path / "a.wav", decay(), FS, sample_format="int24")
        assert [p.name for p in tmp_path.iterdir()] == ["a.wav"]

    def test_int24_size(self, tmp_path):
        path = write_wav(tmp_path / "a.wav", decay(n=48000), FS, sample_format="int24")
        assert path.stat().st_size == 44 + 3 * 48000

    def test_deterministic_bytes(self, tmp_path):
        a = write_wav(tmp_path / "a.wav", decay(), FS, sample_format="float32").read_bytes()
        b = write_wav(tmp_path / "b.wav", decay(), FS, sample_format="float32").read_bytes()
        assert a == b

    @pytest.mark.parametrize(("kw", "msg"), [
        ({"sample_format": "int12"}, "sample_format"),
        ({"fs_hz": 44100.5}, "fs_hz must be a whole number"),
        ({"fs_hz": -1}, "fs_hz"),
        ({"samples": np.zeros((2, 2, 2))}, "samples must have shape"),
        ({"samples": np.array([0.0, np.nan])}, "finite"),
        ({"samples": np.zeros(0)}, "samples must have shape"),
    ])
    def test_bad_arguments(self, tmp_path, kw, msg):
        args = {"samples": decay(), "fs_hz": FS, **kw}
        fmt = args.pop("sample_format", "int16")
        with pytest.raises(SignalError, match=msg):
            write_wav(tmp_path / "x.wav", args["samples"], args["fs_hz"], sample_format=fmt)

    def test_to_pcm_codes_bad_format(self):
        with pytest.raises(ValueError, match="sample_format"):
            to_pcm_codes([0.0], "float32")


# --------------------------------------------------------------------------- CSV


def write_csv(path, text):
    path.write_text(text)
    return path


class TestReadCsv:
    def test_time_column_with_header_and_unit(self, tmp_path):
        fs = 25600
        x = decay(n=2560, fs=fs) * 100  # m/s^2
        t = np.arange(x.size) / fs
        lines = ["# SYNTHETIC test file", "# unit = m/s^2", "time_s,accel"]
        lines += [f"{ti:.7f},{xi:.9g}" for ti, xi in zip(t, x, strict=True)]
        rec = read_csv(write_csv(tmp_path / "a.csv", "\n".join(lines) + "\n"))
        # Time stamps printed to 1e-7 s (0.26 % of a step) still give fs to 1e-6.
        assert rec.fs_hz == pytest.approx(fs, rel=1e-6)
        assert rec.unit == "m/s^2"
        assert rec.channel == "accel"
        np.testing.assert_allclose(rec.samples, x, rtol=1e-8, atol=1e-12)

    def test_unnamed_time_column(self, tmp_path):
        fs = 10000
        x = decay(n=1000, fs=fs)
        t = 0.5 + np.arange(x.size) / fs  # time need not start at 0
        rec = read_csv(write_csv(tmp_path / "a.txt", "\n".join(
            f"{ti:.6f}\t{xi:.8f}" for ti, xi in zip(t, x, strict=True))))
        assert rec.fs_hz == pytest.approx(fs, rel=1e-9)
        np.testing.assert_allclose(rec.samples, x, atol=5e-9)

    @pytest.mark.parametrize("header", ["# fs_hz = 51200", "% fs: 51200 Hz",
                                        "# sample_rate = 51200", "# Sampling rate = 51200"])
    def test_single_column_with_fs_header(self, tmp_path, header):
        x = decay(n=1000)
        rec = read_csv(write_csv(tmp_path / "a.csv", header + "\nacc\n"
                                 + "\n".join(f"{v:.8e}" for v in x)))
        assert rec.fs_hz == 51200
        np.testing.assert_allclose(rec.samples, x, rtol=1e-8)

    def test_single_column_with_fs_argument(self, tmp_path):
        x = decay(n=1000)
        path = write_csv(tmp_path / "a.csv", "\n".join(f"{v:.8e}" for v in x))
        assert read_csv(path, fs_hz=25600).fs_hz == 25600
        assert read_recording(path, fs_hz=25600).duration_s == pytest.approx(1000 / 25600)

    def test_fs_argument_overrides_header(self, tmp_path):
        path = write_csv(tmp_path / "a.csv", "# fs_hz = 51200\n"
                         + "\n".join(f"{v:.8e}" for v in decay(n=1000)))
        assert read_csv(path, fs_hz=48000).fs_hz == 48000

    def test_without_fs(self, tmp_path):
        path = write_csv(tmp_path / "a.csv", "acc\n" + "\n".join(f"{v}" for v in decay(n=500)))
        with pytest.raises(SignalError, match=in_path(path) + ": no sampling rate.*pass fs_hz"):
            read_csv(path)

    def test_fs_argument_disagrees_with_time(self, tmp_path):
        t = np.arange(1000) / 10000
        path = write_csv(tmp_path / "a.csv", "\n".join(
            f"{ti:.6f},{xi:.6f}" for ti, xi in zip(t, decay(n=1000), strict=True)))
        with pytest.raises(SignalError, match=in_path(path) + r": fs_hz=20000 disagrees"):
            read_csv(path, fs_hz=20000)

    def test_non_uniform_sampling(self, tmp_path):
        t = np.arange(1000) / 10000
        t[500:] += 1e-4  # one dropped sample
        path = write_csv(tmp_path / "a.csv", "t,x\n" + "\n".join(
            f"{ti:.6f},{xi:.6f}" for ti, xi in zip(t, decay(n=1000), strict=True)))
        with pytest.raises(SignalError, match=in_path(path) + r": non-uniform sampling.*row 501"):
            read_csv(path)

    def test_time_not_increasing(self, tmp_path):
        t = np.arange(1000) / 10000
        t[300] = t[299]
        path = write_csv(tmp_path / "a.csv", "time,x\n" + "\n".join(
            f"{ti:.6f},{xi:.6f}" for ti, xi in zip(t, decay(n=1000), strict=True)))
        with pytest.raises(SignalError, match=in_path(path) + ": time column is not strictly"):
            read_csv(path)

    @pytest.mark.parametrize("delim", [";", "\t", " "])
    def test_delimiters(self, tmp_path, delim):
        x = decay(n=800)
        y = decay(n=800, f=300, seed=3)
        t = np.arange(800) / 8000
        path = write_csv(tmp_path / "a.csv", f"time{delim}a{delim}b\n" + "\n".join(
            f"{ti:.6f}{delim}{xi:.8f}{delim}{yi:.8f}" for ti, xi, yi in zip(t, x, y, strict=True)))
        rec = read_csv(path, channel="b", force_channel="A")
        assert rec.fs_hz == pytest.approx(8000, rel=1e-9)
        assert rec.channel == "b"
        np.testing.assert_allclose(rec.samples, y, atol=5e-9)
        np.testing.assert_allclose(rec.force, x, atol=5e-9)

    def test_decimal_comma(self, tmp_path):
        x = decay(n=800)
        t = np.arange(800) / 8000
        rows = [f"{ti:.6f};{xi:.8f}".replace(".", ",") for ti, xi in zip(t, x, strict=True)]
        rec = read_csv(write_csv(tmp_path / "eu.csv", "Zeit [s];Beschl\n" + "\n".join(rows)))
        assert rec.fs_hz == pytest.approx(8000, rel=1e-9)
        np.testing.assert_allclose(rec.samples, x, atol=5e-9)

    def test_channel_by_index(self, tmp_path):
        x, y = decay(n=800), decay(n=800, f=300, seed=3)
        path = write_csv(tmp_path / "a.csv", "# fs_hz=8000\n" + "\n".join(
            f"{xi:.8f},{yi:.8f}" for xi, yi in zip(x, y, strict=True)))
        rec = read_csv(path, channel=1, force_channel=0)
        assert rec.channel == 1
        np.testing.assert_allclose(rec.samples, y, atol=5e-9)
        np.testing.assert_allclose(rec.force, x, atol=5e-9)

    @pytest.mark.parametrize(("kw", "msg"), [
        ({"channel": "c"}, r"no column named 'c' for channel; data columns are \['a', 'b'\]"),
        ({"channel": 2}, r"channel=2 out of range"),
        ({"force_channel": "a"}, r"force_channel and channel are the same column"),
        ({"channel": 1.5}, r"channel must be an integer index"),
    ])
    def test_bad_channel(self, tmp_path, kw, msg):
        t = np.arange(800) / 8000
        path = write_csv(tmp_path / "a.csv", "time,a,b\n" + "\n".join(
            f"{ti:.6f},{xi:.8f},{xi:.8f}" for ti, xi in zip(t, decay(n=800), strict=True)))
        with pytest.raises(SignalError, match=in_path(path) + ": " + msg):
            read_csv(path, **kw)

    def test_name_without_header(self, tmp_path):
        path = write_csv(tmp_path / "a.csv", "# fs_hz=8000\n"
                         + "\n".join(f"{v:.6f}" for v in decay(n=800)))
        with pytest.raises(SignalError, match=in_path(path) + ": channel='acc' given but"):
            read_csv(path, channel="acc")

    def test_nan_value(self, tmp_path):
        vals = [f"{v:.6f}" for v in decay(n=800)]
        vals[123] = "nan"
        path = write_csv(tmp_path / "a.csv", "# fs_hz=8000\n" + "\n".join(vals))
        with pytest.raises(SignalError, match=in_path(path) + ": 1 non-finite samples.*index 123"):
            read_csv(path)

    def test_empty_cell(self, tmp_path):
        t = np.arange(800) / 8000
        rows = [f"{ti:.6f},{xi:.6f}" for ti, xi in zip(t, decay(n=800), strict=True)]
        rows[40] = f"{t[40]:.6f},"
        path = write_csv(tmp_path / "a.csv", "\n".join(rows))
        with pytest.raises(SignalError, match=in_path(path) + ": 1 non-finite samples"):
            read_csv(path)

    def test_text_in_data(self, tmp_path):
        vals = [f"{v:.6f}" for v in decay(n=800)]
        vals[10] = "overload"
        path = write_csv(tmp_path / "a.csv", "# fs_hz=8000\n" + "\n".join(vals))
        with pytest.raises(SignalError, match=in_path(path) + r": line 12: 'overload' is not a "
                           "number"):
            read_csv(path)

    def test_truncated_last_row(self, tmp_path):
        t = np.arange(800) / 8000
        text = "time,a,b\n" + "\n".join(
            f"{ti:.6f},{xi:.6f},{xi:.6f}" for ti, xi in zip(t, decay(n=800), strict=True))
        path = write_csv(tmp_path / "a.csv", text[:-12])
        with pytest.raises(SignalError, match=in_path(path) + r": line 801: 2 columns, expected 3 "
                           r"\(truncated"):
            read_csv(path)

    def test_binary_content(self, tmp_path):
        path = write_wav(tmp_path / "x.wav", decay(), FS).rename(tmp_path / "x.csv")
        with pytest.raises(SignalError, match=in_path(path) + ": not a text CSV file"):
            read_csv(path)

    @pytest.mark.parametrize("text", ["", "# only comments\n# fs_hz = 100\n", "time,acc\n"])
    def test_no_data(self, tmp_path, text):
        path = write_csv(tmp_path / "a.csv", text)
        with pytest.raises(SignalError, match=in_path(path) + ": (file is empty|no .*data rows)"):
            read_csv(path)

    def test_dc_only_and_short(self, tmp_path):
        path = write_csv(tmp_path / "a.csv", "# fs_hz=8000\n" + "\n".join(["0.1"] * 800))
        with pytest.raises(SignalError, match=in_path(path) + ": samples are constant"):
            read_csv(path)
        path = write_csv(tmp_path / "b.csv", "# fs_hz=8000\n" + "\n".join(["0.1", "0.2"] * 20))
        with pytest.raises(SignalError, match=in_path(path) + ": recording too short: 40"):
            read_csv(path)

    def test_bad_fs_header(self, tmp_path):
        path = write_csv(tmp_path / "a.csv", "# fs_hz = -5\n"
                         + "\n".join(f"{v:.6f}" for v in decay(n=800)))
        with pytest.raises(SignalError, match=in_path(path) + ": fs_hz must be a finite number"):
            read_csv(path)


# --------------------------------------------------------------------------- UFF 58


def write_uff58(path, records, *, binary):
    """Write dataset-58 time records with pyuff's own writer.

    records: list of (id1, data, fs_hz, unit, spacing, func_type)
    """
    import pyuff

    sets = []
    for id1, data, fs, unit, spacing, func_type in records:
        x = np.arange(data.size) / fs
        sets.append(pyuff.prepare_58(
            binary=binary, func_type=func_type, rsp_node=1, rsp_dir=3, ref_node=1, ref_dir=3,
            data=data, x=x, id1=id1, rsp_ent_name="bolt", ref_ent_name="bolt",
            abscissa_spacing=spacing, abscissa_spec_data_type=17, ordinate_spec_data_type=12,
            orddenom_spec_data_type=0, abscissa_axis_units_lab="s",
            ordinate_axis_units_lab=unit))
    pyuff.UFF(str(path)).write_sets(sets, "add")
    return path


class TestReadUff:
    @pytest.mark.parametrize("binary", [0, 1])
    def test_round_trip(self, tmp_path, binary):
        x = decay(n=2400) * 50
        path = write_uff58(tmp_path / f"r{binary}.uff",
                           [("response", x, 48000, "m/s^2", 1, 1)], binary=binary)
        rec = read_uff(path)
        # The increment is stored as 2.08333e-05: 48000.08 Hz, snapped to whole Hz.
        assert rec.fs_hz == 48000
        assert rec.unit == "m/s^2"
        assert rec.channel == 0
        assert rec.source == path
        # ASCII stores 12 significant digits (E20.11); binary stores doubles.
        np.testing.assert_allclose(rec.samples, x, rtol=1e-10 if binary == 0 else 0,
                                   atol=1e-12 if binary == 0 else 0)

    def test_non_integer_rate_kept(self, tmp_path):
        fs = 12345.678
        path = write_uff58(tmp_path / "r.uff", [("r", decay(n=2000, fs=fs), fs, "V", 1, 1)],
                           binary=1)
        assert read_uff(path).fs_hz == pytest.approx(fs, rel=5e-6)

    def test_uneven_abscissa(self, tmp_path):
        fs = 25600
        path = write_uff58(tmp_path / "u.unv", [("r", decay(n=2560, fs=fs), fs, "NONE", 0, 1)],
                           binary=0)
        rec = read_recording(path)
        assert rec.fs_hz == pytest.approx(fs, rel=1e-6)
        assert rec.unit == "unknown"

    def test_force_and_channel_by_name(self, tmp_path):
        resp = decay(n=2400)
        force = np.zeros(2400)
        force[100:106] = 200 * np.sin(np.pi * np.arange(6) / 5)
        other = decay(n=2400, f=200, seed=5)
        path = write_uff58(tmp_path / "two.uff", [
            ("hammer", force, FS, "N", 1, 1), ("response", resp, FS, "m/s^2", 1, 1),
            ("spare", other, FS, "m/s^2", 1, 1)], binary=1)
        rec = read_recording(path, channel="Response", force_channel="hammer")
        assert rec.channel == "response"
        np.testing.assert_array_equal(rec.samples, resp)
        np.testing.assert_array_equal(rec.force, force)
        np.testing.assert_array_equal(read_uff(path, channel=2).samples, other)
        with pytest.raises(SignalError, match=in_path(path) + ": no time record named 'acc'"):
            read_uff(path, channel="acc")
        with pytest.raises(SignalError, match=in_path(path) + ": channel=3 out of range"):
            read_uff(path, channel=3)
        with pytest.raises(SignalError, match=in_path(path) + ": force_channel and channel"):
            read_uff(path, channel=1, force_channel="response")

    def test_frf_is_not_a_recording(self, tmp_path):
        path = write_uff58(tmp_path / "frf.uff", [("frf", decay(n=500), FS, "NONE", 1, 4)],
                           binary=0)
        with pytest.raises(SignalError, match=in_path(path) + ": the dataset-58 records are not "
                           "time responses"):
            read_uff(path)

    def test_no_dataset_58(self, tmp_path):
        import pyuff

        path = tmp_path / "nodes.uff"
        pyuff.UFF(str(path)).write_sets(pyuff.prepare_15(
            node_nums=[1, 2], def_cs=[0, 0], disp_cs=[0, 0], color=[1, 1],
            x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0]), "add")
        with pytest.raises(SignalError, match=in_path(path) + r": no UFF dataset 58 .*\[15\]"):
            read_uff(path)

    @pytest.mark.parametrize("binary", [0, 1])
    def test_truncated(self, tmp_path, binary):
        path = write_uff58(tmp_path / "t.uff", [("r", decay(n=2400), FS, "V", 1, 1)],
                           binary=binary)
        path.write_bytes(path.read_bytes()[:-3000])
        with pytest.raises(SignalError, match=in_path(path) + ": not a UFF file, or truncated"):
            read_uff(path)

    def test_junk(self, tmp_path):
        path = tmp_path / "j.uff"
        path.write_text("hello\nthis is not a universal file\n")
        with pytest.raises(SignalError, match=in_path(path) + ": not a UFF file"):
            read_uff(path)

    def test_missing_and_empty(self, tmp_path):
        with pytest.raises(SignalError, match=in_path(tmp_path / "m.uff") + ": file not found"):
            read_uff(tmp_path / "m.uff")
        (tmp_path / "e.uff").write_bytes(b"")
        with pytest.raises(SignalError, match=in_path(tmp_path / "e.uff") + ": file is empty"):
            read_uff(tmp_path / "e.uff")

    def test_all_zero_record(self, tmp_path):
        path = write_uff58(tmp_path / "z.uff", [("r", np.zeros(1000), FS, "V", 1, 1)], binary=1)
        with pytest.raises(SignalError, match=in_path(path) + ": samples are all zeros"):
            read_uff(path)

    def test_fs_mismatch(self, tmp_path):
        path = write_uff58(tmp_path / "r.uff", [("r", decay(n=2400), FS, "V", 1, 1)], binary=1)
        with pytest.raises(SignalError, match=in_path(path) + ": fs_hz=51200 disagrees"):
            read_uff(path, fs_hz=51200)


# --------------------------------------------------------------------------- dispatch


class TestReadRecording:
    def test_dispatch(self, tmp_path):
        x = decay()
        wav = write_wav(tmp_path / "A.WAV", x, FS, sample_format="float64")
        np.testing.assert_array_equal(read_recording(wav).samples, x)
        csv = write_csv(tmp_path / "a.csv", "# fs_hz=48000\n" + "\n".join(f"{v:.17g}" for v in x))
        np.testing.assert_array_equal(read_recording(csv).samples, x)
        uff = write_uff58(tmp_path / "a.uff", [("r", x, FS, "V", 1, 1)], binary=1)
        np.testing.assert_array_equal(read_recording(uff).samples, x)

    def test_unknown_extension(self, tmp_path):
        path = tmp_path / "a.aiff"
        path.write_bytes(b"FORM")
        with pytest.raises(SignalError, match=in_path(path) + ": unsupported file extension "
                           "'.aiff'"):
            read_recording(path)

    def test_garbage_mp3_names_file_and_format(self, tmp_path):
        path = tmp_path / "a.mp3"
        path.write_bytes(b"ID3" + bytes(40))
        with pytest.raises(SignalError, match=in_path(path) + ": not a readable MP3 file"):
            read_recording(path)

    def test_wrong_content_for_extension(self, tmp_path):
        path = write_wav(tmp_path / "a.wav", decay(), FS).rename(tmp_path / "a.uff")
        with pytest.raises(SignalError, match=in_path(path) + ": not a UFF file"):
            read_recording(path)

    def test_signal_error_is_value_error(self, tmp_path):
        with pytest.raises(ValueError, match="file not found"):
            read_recording(tmp_path / "x.wav")


class TestRecording:
    def test_properties_and_pandas(self):
        x = decay(n=480)
        rec = Recording(samples=x, fs_hz=4800, unit="V", force=np.ones(480))
        assert rec.duration_s == pytest.approx(0.1)
        assert rec.n_samples == 480
        df = rec.to_pandas()
        assert list(df.columns) == ["time_s", "samples", "force"]
        assert df["time_s"].iloc[-1] == pytest.approx(479 / 4800)
        np.testing.assert_array_equal(df["samples"].to_numpy(), x)
        d = rec.to_dict()
        assert d["fs_hz"] == 4800 and d["has_force"] and d["n_samples"] == 480

    def test_immutable(self):
        rec = Recording(samples=decay(n=480), fs_hz=4800)
        with pytest.raises(ValueError, match="read-only"):
            rec.samples[0] = 1.0
        with pytest.raises(AttributeError):
            rec.fs_hz = 1.0


class TestImpulsiveChannel:
    """A multichannel file read with no channel named: a hammer channel is recognised."""

    @staticmethod
    def hammer_and_response(n=36000, fs=FS, hits=(1500, 18000), pulse_s=1e-4, zeta=1e-4,
                            seed=1):
        """Half-sine hammer pulses and the ringing response they excite, with noise."""
        rng = np.random.default_rng(seed)
        t = np.arange(n) / fs
        force = 1e-3 * rng.standard_normal(n)
        resp = 1e-3 * rng.standard_normal(n)
        width = max(int(round(pulse_s * fs)), 1)
        for k, i0 in enumerate(hits):
            amp = 0.8 / (k + 1)
            force[i0:i0 + width] += amp * np.sin(np.pi * np.arange(width) / width)
            tt = t[i0:] - t[i0]
            resp[i0:] += 0.3 * amp * np.exp(-zeta * 2 * np.pi * 900 * tt) \
                * np.sin(2 * np.pi * 900 * tt)
        return force, resp

    def test_peak_share_of_a_pulse_is_its_length(self):
        from estimator.signal.recording import peak_share

        x = 1e-3 * np.random.default_rng(0).standard_normal(10000)  # noise 60 dB down
        x[100:110] += 1.0
        assert peak_share(x) == pytest.approx(10 / 10000)
        x[200] = -0.2  # 14 dB under the peak: counted
        assert peak_share(x) == pytest.approx(11 / 10000)
        assert peak_share(np.zeros(50)) == 1.0
        assert peak_share(np.ones(50)) == 1.0  # no excursion from the median

    def test_the_hammer_channel_is_found_in_either_position(self):
        from estimator.signal.recording import impulsive_channel

        force, resp = self.hammer_and_response()
        assert impulsive_channel(np.column_stack([resp, force])) == 1
        assert impulsive_channel(np.column_stack([force, resp])) == 0

    def test_two_ringing_channels_have_no_hammer(self):
        from estimator.signal.recording import impulsive_channel

        _, a = self.hammer_and_response(seed=1)
        _, b = self.hammer_and_response(seed=2, zeta=3e-4)
        assert impulsive_channel(np.column_stack([a, b])) is None

    def test_a_long_quiet_record_of_one_tap_still_tells_them_apart(self):
        # 20 s with one tap at zeta 1e-3: the response is within 20 dB of its peak for 0.4 s,
        # 1.7 % of the record, under IMPULSIVE_SHARE; the contrast with the pulse decides.
        from estimator.signal.recording import impulsive_channel, peak_share

        force, resp = self.hammer_and_response(n=20 * FS, hits=(FS,), zeta=1e-3)
        assert 0.01 < peak_share(resp) < 0.02
        assert peak_share(force) < 1e-5
        assert impulsive_channel(np.column_stack([resp, force])) == 1

    def test_read_wav_takes_the_hammer_as_force(self, tmp_path, caplog):
        force, resp = self.hammer_and_response()
        path = tmp_path / "tap.wav"
        scipy.io.wavfile.write(path, FS, np.column_stack([force, resp]).astype(np.float32))
        with caplog.at_level(logging.INFO, logger="estimator"):
            rec = read_wav(path)
        assert rec.channel == 1 and rec.force is not None
        np.testing.assert_allclose(rec.force, force.astype(np.float32), rtol=0, atol=0)
        assert "channel 0 looks like a hammer force" in caplog.text
        # A channel named by the caller is taken as given, with no guess.
        assert read_wav(path, channel=0).force is None

    def test_no_hammer_warns_that_channel_0_is_the_response(self, tmp_path, caplog):
        _, a = self.hammer_and_response(seed=1)
        _, b = self.hammer_and_response(seed=2, zeta=3e-4)
        path = tmp_path / "two.wav"
        scipy.io.wavfile.write(path, FS, np.column_stack([a, b]).astype(np.float32))
        with caplog.at_level(logging.WARNING, logger="estimator"):
            rec = read_wav(path)
        assert rec.channel == 0 and rec.force is None
        assert re.search(r"two\.wav: 2 channels: channel 0 taken as the response", caplog.text)

    def test_the_shipped_hammer_sample_needs_no_channel_options(self):
        # sample_signals/*/step_06_hammer.wav (SYNTHETIC): two hits 0.35 s apart; read as
        # channel 0 without its force, the second hit went unseen and zeta came out 4x high.
        from pathlib import Path

        from estimator import load_bolt
        from estimator.signal.modal import identify

        path = Path(__file__).parents[1] / "sample_signals" / "M12x260" / "step_06_hammer.wav"
        auto = read_recording(path)
        given = read_recording(path, channel=0, force_channel=1)
        assert auto.channel == 0 and auto.force is not None
        np.testing.assert_array_equal(auto.force, given.force)
        band = load_bolt("M12x260").frequency_band_hz(1)
        mode = identify(auto.samples, auto.fs_hz, f_range_hz=band, force=auto.force).modes[0]
        assert mode.frequency_hz == pytest.approx(912.717431, rel=2e-6)  # the manifest's truth
        assert mode.damping_ratio == pytest.approx(1.098161e-04, rel=0.02)
