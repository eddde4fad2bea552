"""Long records, block by block: find the hits of a file without holding it in memory.

A 10 min, 48 kHz record with one tap is 29 million samples (230 MB as float64) of which a few
seconds matter. :func:`scan_hits` reads the file once in blocks of ``read_block_s`` and keeps
only one number per ``envelope_block_s`` block (the block's standard deviation, so a DC offset
or a slow drift does not count as signal). The noise level is the median of the quietest 5 %
of those blocks (as in :mod:`estimator.signal.hits`); a hit is a run of blocks more than
``threshold_db`` above it. Each hit's window runs from ``pre_trigger_s`` before its first loud
block to twice the ring's audible length after its last (the identification fits about 8 decay
time constants, and the ring meets the threshold after 3 to 6), capped at ``max_window_s``.

:func:`read_condensed` then reads only those windows and returns them, back to back, as one
:class:`~estimator.signal.recording.Recording` whose ``kept_ranges`` say where each piece came
from. Every window starts and ends in noise, so hit segmentation and identification run on it
unchanged. Memory is bounded by the envelope (8 bytes per 4 ms block: 7 MB for an hour), one
read block and the windows, not by the file.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.exceptions import SignalError
from estimator.signal.formats import AudioInfo, open_audio, pcm_bits_of, quality_flags_of
from estimator.validation import as_nonnegative, as_positive

__all__ = ["STREAM_MIN_DURATION_S", "HitWindow", "StreamScan", "identify_file",
           "read_condensed", "scan_hits"]

logger = logging.getLogger(__name__)

#: Records at least this long are read block by block (:func:`read_condensed`), s.
STREAM_MIN_DURATION_S = 60.0

_QUIET_FRACTION = 20  # the quietest 1/20 of the blocks measure the noise
# libsndfile subtype -> (dtype read, its full scale): see _envelope.
_READ_AS = {"PCM_16": ("int16", 2.0**-15), "PCM_24": ("int32", 2.0**-31),
            "PCM_32": ("int32", 2.0**-31)}


@dataclass(frozen=True)
class HitWindow:
    """Frames ``[start, stop)`` of the file around one hit (or several close ones)."""

    start: int
    stop: int


@dataclass(frozen=True)
class StreamScan:
    """Result of one pass over a file.

    Attributes
    ----------
    info : AudioInfo
        The file's header.
    windows : tuple of HitWindow
        Frame ranges to read, ascending, not overlapping.
    noise_std : float
        Noise std of the response channel (quietest blocks), fraction of full scale.
    envelope_block : int
        Frames per envelope block.
    """

    info: AudioInfo
    windows: tuple[HitWindow, ...]
    noise_std: float
    envelope_block: int

    @property
    def kept_frames(self) -> int:
        """Frames inside the windows."""
        return sum(w.stop - w.start for w in self.windows)


def scan_hits(path, *, channel: int = 0, threshold_db: float = 6.0,
              envelope_block_s: float = 4e-3, read_block_s: float = 1.0,
              pre_trigger_s: float = 0.25, merge_gap_s: float = 0.5,
              max_window_s: float = 30.0, min_tail_s: float = 0.5,
              progress=None) -> StreamScan:
    """Find the hits of an audio file in one block-by-block pass.

    Parameters
    ----------
    path : str or os.PathLike
        WAV, FLAC, OGG or MP3 file.
    channel : int
        Response channel index.
    threshold_db : float
        A block whose std exceeds the noise std by this much is loud, dB.
    envelope_block_s : float
        Envelope resolution, s (4 ms spans a period of modes above 250 Hz).
    read_block_s : float
        Samples read per step, s; memory scales with it.
    pre_trigger_s : float
        Noise kept before each hit, s.
    merge_gap_s : float
        Loud runs closer than this are one hit window (a decay that wobbles at the threshold,
        or a rebound), s.
    max_window_s : float
        Longest window kept per hit, s.
    min_tail_s : float
        Shortest record kept after a hit's last loud block, s.
    progress : callable, optional
        Called as ``progress(done_frames, total_frames)`` after each read block.

    Returns
    -------
    StreamScan

    Raises
    ------
    SignalError
        Unreadable file, bad channel, silent file, or no hit.
    """
    path = Path(path)
    thr = 10 ** (as_nonnegative(threshold_db, "threshold_db", error=SignalError) / 20)
    with open_audio(path) as f:
        info = AudioInfo(fs_hz=float(f.samplerate), n_frames=int(f.frames),
                         n_channels=int(f.channels), format=str(f.format),
                         subtype=str(f.subtype))
        from estimator.signal.recording import channel_index

        ch = channel_index(path, channel, info.n_channels, "channel")
        fs = info.fs_hz
        eb = max(8, int(round(as_positive(envelope_block_s, "envelope_block_s",
                                          error=SignalError) * fs)))
        per_read = eb * max(1, int(round(as_positive(read_block_s, "read_block_s",
                                                     error=SignalError) * fs / eb)))
        env = _envelope(f, ch, eb, per_read, info.n_frames, progress)
    if env.size == 0:
        raise SignalError(f"{path}: no samples in file")
    quiet = np.sort(env)[: max(3, env.size // _QUIET_FRACTION)]
    noise = float(np.median(quiet))
    if not np.any(env > 0):
        raise SignalError(f"{path}: samples are all zeros or constant (no signal)")
    if noise == 0.0:
        noise = float(np.max(env)) * 1e-9
    loud = np.flatnonzero(env > thr * noise)
    if loud.size == 0:
        raise SignalError(f"{path}: no hit found in {info.duration_s:.1f} s: the envelope never "
                          f"exceeds {threshold_db:g} dB over the noise")
    windows = _windows(loud, eb, fs, info.n_frames, pre_trigger_s, merge_gap_s, max_window_s,
                       min_tail_s)
    return StreamScan(info=info, windows=windows, noise_std=noise, envelope_block=eb)


def _envelope(f, ch: int, eb: int, per_read: int, n_frames: int, progress) -> np.ndarray:
    """One std per ``eb`` frames of channel ``ch`` (fraction of full scale), read in steps."""
    # Integer PCM is read as integers: decoding to float in libsndfile is 6x slower.
    dtype, scale = _READ_AS.get(str(f.subtype), ("float32", 1.0))
    out = []
    done = 0
    for block in f.blocks(blocksize=per_read, dtype=dtype, always_2d=True):
        x = block[:, ch]
        nb = x.size // eb
        if nb:
            y = x[: nb * eb].reshape(nb, eb).astype(np.float32)
            y -= y.mean(axis=1, keepdims=True)
            out.append(np.sqrt(np.einsum("ij,ij->i", y, y) / eb, dtype=np.float64) * scale)
        if x.size > nb * eb:  # only the file's last read is partial
            out.append(np.array([np.std(x[nb * eb:], dtype=np.float64) * scale]))
        done += x.size
        if progress is not None:
            progress(done, n_frames)
    return np.concatenate(out) if out else np.zeros(0)


def _windows(loud, eb, fs, n_frames, pre_s, gap_s, max_s, min_tail_s) -> tuple[HitWindow, ...]:
    """Frame windows around runs of loud blocks."""
    gap = max(1, int(round(gap_s * fs / eb)))
    breaks = np.flatnonzero(np.diff(loud) > gap)
    firsts = np.r_[loud[0], loud[breaks + 1]]
    lasts = np.r_[loud[breaks], loud[-1]]
    pre = int(round(pre_s * fs))
    out: list[HitWindow] = []
    for b0, b1 in zip(firsts, lasts, strict=True):
        audible = (b1 + 1 - b0) * eb
        start = max(0, int(b0) * eb - pre)
        stop = (int(b1) + 1) * eb + max(int(min_tail_s * fs), 2 * audible)
        stop = int(min(n_frames, stop, start + int(max_s * fs)))
        if out and start <= out[-1].stop:
            start = out[-1].start
            stop = int(min(n_frames, max(stop, out[-1].stop), start + int(max_s * fs) * 2))
            out[-1] = HitWindow(start, stop)
        else:
            out.append(HitWindow(start, stop))
    return tuple(out)


def read_condensed(path, *, channel=None, force_channel=None, fs_hz=None, progress=None,
                   **scan_kwargs):
    """Read only the hit windows of a long record, as one condensed Recording.

    Parameters
    ----------
    path : str or os.PathLike
        WAV, FLAC, OGG or MP3 file.
    channel : int, optional
        Response channel index (default 0).
    force_channel : int, optional
        Hammer (force) channel index.
    fs_hz : float, optional
        Expected sampling rate, Hz; a mismatch with the header is an error.
    progress : callable, optional
        ``progress(done_frames, total_frames)`` during the scan.
    **scan_kwargs
        Passed to :func:`scan_hits`.

    Returns
    -------
    Recording
        The windows back to back; ``kept_ranges`` holds their frame ranges in the file and
        ``source_n_samples`` the file's length.

    Raises
    ------
    SignalError
        As :func:`scan_hits`, and for a bad force channel or sampling-rate mismatch.
    """
    from estimator.signal.recording import channel_pair, check_fs_agrees, make_recording

    path = Path(path)
    ch = 0 if channel is None else channel
    scan = scan_hits(path, channel=ch, progress=progress, **scan_kwargs)
    info = scan.info
    ch, fch = channel_pair(path, channel, force_channel, info.n_channels)
    check_fs_agrees(path, info.fs_hz, fs_hz, f"in the {info.format} header")
    resp, force = [], []
    with open_audio(path) as f:
        for w in scan.windows:
            f.seek(w.start)
            data = f.read(w.stop - w.start, dtype="float64", always_2d=True)
            resp.append(data[:, ch])
            if fch is not None:
                force.append(data[:, fch])
    kept = scan.kept_frames
    flags = list(quality_flags_of(info))
    if len(resp) > 1:
        # The windows come from different times: a mains hum's phase jumps at each join, so
        # one harmonic series cannot describe the condensed record (an off-nominal 50.17 Hz
        # hum was found at 50.00 Hz with a tenth of its amplitude, and posed as a drift and as
        # coloured noise). Each window's hum is found and removed on its own.
        resp, removed = _without_hum_per_window(resp, info.fs_hz)
        if removed:
            flags.append(f"mains hum removed in {removed} of the {len(resp)} hit windows "
                         "(each on its own: the hum's phase jumps between them)")
    for flag in flags:
        logger.warning("%s: %s", path, flag)
    # Informational, not a quality flag (the pipeline turns every flag into a warning).
    logger.info("%s: long record (%.0f s) read block by block: %d hit window(s), %.1f s kept",
                path, info.duration_s, len(scan.windows), kept / info.fs_hz)
    rec = make_recording(path, np.concatenate(resp), info.fs_hz, unit="FS", channel=ch,
                         force=np.concatenate(force) if force else None, full_scale=1.0,
                         pcm_bits=pcm_bits_of(info), flags=flags,
                         kept_ranges=tuple((w.start, w.stop) for w in scan.windows),
                         source_n_samples=info.n_frames)
    return rec


def _without_hum_per_window(pieces, fs_hz: float):
    """Each piece less its own mains hum (:func:`estimator.signal.noise.find_mains_hum`).

    Returns the pieces and how many had a hum.
    """
    from estimator.signal.noise import find_mains_hum

    out, removed = [], 0
    for x in pieces:
        hum = find_mains_hum(x, fs_hz)
        if hum is not None:
            x = x - hum.waveform(x.size, fs_hz)
            removed += 1
        out.append(x)
    return out, removed


def identify_file(path, f_range_hz=None, method: str = "auto", *, channel=None,
                  force_channel=None, fs_hz=None, progress=None, stream_min_duration_s=None,
                  **identify_kwargs):
    """Read a recording of any length and identify its modes.

    Long files (:data:`STREAM_MIN_DURATION_S` or more) are scanned block by block and only their
    hit windows are read (:func:`read_condensed`); shorter ones are read whole.

    Parameters
    ----------
    path : str or os.PathLike
        Recording (any format :func:`estimator.signal.recording.read_recording` reads).
    f_range_hz : (float, float), optional
        Band in which modes are returned, Hz.
    method : str
        Identification method (:data:`estimator.signal.modal.METHODS`).
    channel, force_channel : int or str, optional
        Response and hammer channels.
    fs_hz : float, optional
        Sampling rate, Hz (CSV without one; otherwise checked against the file).
    progress : callable, optional
        ``progress(done_frames, total_frames)`` while a long file is scanned.
    stream_min_duration_s : float, optional
        Files at least this long are streamed, s (default :data:`STREAM_MIN_DURATION_S`).
    **identify_kwargs
        Passed to :func:`estimator.signal.modal.identify`.

    Returns
    -------
    (Recording, Identification)

    Raises
    ------
    SignalError, IdentificationError
        As the reader and :func:`estimator.signal.modal.identify`.
    """
    from estimator.signal.modal import identify
    from estimator.signal.recording import read_recording

    rec = read_recording(path, channel=channel, force_channel=force_channel, fs_hz=fs_hz,
                         progress=progress, stream_min_duration_s=stream_min_duration_s)
    ident = identify(rec.samples, rec.fs_hz, f_range_hz, method, force=rec.force,
                     **identify_kwargs)
    return rec, ident


def is_long(info: AudioInfo, min_duration_s: float = STREAM_MIN_DURATION_S) -> bool:
    """True when a file is long enough to be read block by block.

    Parameters
    ----------
    info : AudioInfo
        The file's header.
    min_duration_s : float
        Shortest record (s) read block by block.

    Returns
    -------
    bool
        Whether the file's duration (s) reaches ``min_duration_s``.
    """
    return math.isfinite(info.duration_s) and info.duration_s >= min_duration_s
