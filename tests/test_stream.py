"""Tests of estimator.signal.stream: long records read block by block, on SYNTHETIC files."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from estimator.exceptions import ArgumentError, SignalError
from estimator.signal.recording import read_recording
from estimator.signal.stream import identify_file, read_condensed, scan_hits
from estimator.sim.hostile import write_long_wav

FS = 48_000.0
F0, Z0 = 3000.0, 1e-3
DURATION_S, HITS_S = 12.0, (3.0, 8.0)
LONG_S = 5.0  # files at least this long are streamed in these tests
HIT_TOL_S = 0.01  # a window starts pre_trigger_s before its hit, to within an envelope block


@pytest.fixture(scope="module")
def long_wav(tmp_path_factory):
    path = tmp_path_factory.mktemp("long") / "taps.wav"
    return write_long_wav(path, DURATION_S, hit_times_s=HITS_S, frequency_hz=F0,
                          damping_ratio=Z0, snr_db=50.0, rng=np.random.default_rng(3))


class TestScanHits:
    def test_windows_around_each_tap(self, long_wav):
        scan = scan_hits(long_wav, pre_trigger_s=0.25)
        assert len(scan.windows) == 2
        tau = 1 / (2 * np.pi * F0 * Z0)
        for w, t in zip(scan.windows, HITS_S, strict=True):
            assert w.start / FS == pytest.approx(t - 0.25, abs=HIT_TOL_S)
            assert w.stop > w.start + int((0.25 + 8 * tau) * FS)  # 8 decay time constants
        assert scan.noise_std == pytest.approx(0.5 / 10 ** 2.5, rel=0.2)
        assert scan.kept_frames < 0.5 * scan.info.n_frames

    def test_progress(self, long_wav):
        seen = []
        scan_hits(long_wav, progress=lambda done, total: seen.append((done, total)))
        assert seen[-1][0] == seen[-1][1] == int(DURATION_S * FS) and len(seen) >= DURATION_S

    def test_silent_file(self, tmp_path):
        path = tmp_path / "silent.wav"
        sf.write(str(path), np.random.default_rng(0).normal(0, 1e-3, int(6 * FS)), int(FS),
                 subtype="PCM_16")
        with pytest.raises(SignalError, match=r"silent.wav: no hit found in 6.0 s"):
            scan_hits(path)

    def test_zeros(self, tmp_path):
        path = tmp_path / "zeros.flac"
        sf.write(str(path), np.zeros(int(2 * FS)), int(FS), format="FLAC")
        with pytest.raises(SignalError, match="zeros.flac: samples are all zeros"):
            scan_hits(path)


class TestReadCondensed:
    def test_kept_ranges_and_file_index(self, long_wav):
        rec = read_condensed(long_wav)
        assert rec.kept_ranges is not None and len(rec.kept_ranges) == 2
        assert rec.source_n_samples == int(DURATION_S * FS)
        assert rec.n_samples == sum(b - a for a, b in rec.kept_ranges)
        full = sf.read(str(long_wav))[0]
        a, b = rec.kept_ranges[1]
        offset = rec.kept_ranges[0][1] - rec.kept_ranges[0][0]
        np.testing.assert_array_equal(rec.samples[offset:offset + b - a], full[a:b])
        assert rec.file_index(offset + 10) == a + 10
        with pytest.raises(ArgumentError, match="beyond the"):
            rec.file_index(rec.n_samples)
        assert not rec.quality_flags  # a 16-bit WAV: nothing to flag

    def test_read_recording_streams_long_files_only(self, long_wav):
        assert read_recording(long_wav, stream_min_duration_s=LONG_S).kept_ranges is not None
        assert read_recording(long_wav).kept_ranges is None  # 12 s < 60 s default

    def test_identify_file_finds_both_taps(self, long_wav):
        rec, ident = identify_file(long_wav, (2500.0, 3500.0), stream_min_duration_s=LONG_S)
        m = ident[0]
        assert m.n_hits == 2
        assert m.frequency_hz == pytest.approx(F0, abs=5 * m.frequency_std_hz + 1e-3)
        assert m.damping_ratio == pytest.approx(Z0, abs=5 * m.damping_ratio_std + 1e-7)
        starts = [rec.file_index(h.start_index) / FS for h in ident.hits]
        assert starts == pytest.approx(list(HITS_S), abs=1e-3)

    def test_force_channel_and_rate_check(self, tmp_path):
        x = np.random.default_rng(0).normal(0, 1e-3, int(8 * FS))
        x[int(3 * FS):int(3 * FS) + 5000] += 0.5 * np.exp(-np.arange(5000) / 800.0) * np.sin(
            2 * np.pi * 3000 * np.arange(5000) / FS)
        force = np.zeros_like(x)
        force[int(3 * FS):int(3 * FS) + 5] = 0.8
        path = tmp_path / "two.wav"
        sf.write(str(path), np.stack([x, force], axis=1), int(FS), subtype="PCM_24")
        rec = read_recording(path, force_channel=1, stream_min_duration_s=LONG_S)
        assert rec.kept_ranges is not None and rec.force is not None
        assert rec.force.max() == pytest.approx(0.8, abs=1e-6)
        with pytest.raises(SignalError, match="fs_hz=44100 disagrees"):
            read_recording(path, fs_hz=44100, stream_min_duration_s=LONG_S)
