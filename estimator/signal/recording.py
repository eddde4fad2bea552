"""Tap-test recordings: read WAV, CSV and UFF 58 files into one :class:`Recording`.

Every reader checks its input and raises :class:`~estimator.exceptions.SignalError`
with a message that starts with the file path and names the problem (missing,
empty, truncated or corrupt file, wrong format, NaN/inf samples, all-zero or DC-only
signal, too short, CSV without a sampling rate, bad channel). A clipped recording
is not an error: it is logged as a warning, and the returned recording has
``clipped=True`` and a ``"clipped"`` entry in ``quality_flags``.

WAV samples are normalised to full scale (a PCM code of ``2**(bits-1)`` and a float
sample of 1.0 both map to 1.0), so their unit is ``"FS"``. CSV and UFF samples keep
the unit of the file.

:func:`write_wav` writes 8/16/24/32-bit PCM and 32/64-bit float WAV files
(scipy cannot write 24-bit PCM), atomically.
"""

from __future__ import annotations

import logging
import math
import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.atomic import atomic_path
from estimator.constants import CLIP_COUNT
from estimator.exceptions import ArgumentError, SignalError
from estimator.validation import as_positive

__all__ = [
    "MIN_DURATION_S",
    "MIN_SAMPLES",
    "PCM_FORMATS",
    "SAMPLE_FORMATS",
    "Recording",
    "read_csv",
    "read_recording",
    "read_uff",
    "read_wav",
    "to_pcm_codes",
    "write_wav",
]

logger = logging.getLogger(__name__)

#: A recording shorter than this many samples is rejected.
MIN_SAMPLES = 64
#: A recording shorter than this duration (s) is rejected.
MIN_DURATION_S = 0.010
#: PCM sample formats: name -> bits per sample.
PCM_FORMATS = {"uint8": 8, "int16": 16, "int24": 24, "int32": 32}
#: Float sample formats: name -> bits per sample.
FLOAT_FORMATS = {"float32": 32, "float64": 64}
SAMPLE_FORMATS = tuple(PCM_FORMATS) + tuple(FLOAT_FORMATS)

_WAVE_FORMAT_PCM = 0x0001
_WAVE_FORMAT_IEEE_FLOAT = 0x0003
_WAVE_FORMAT_EXTENSIBLE = 0xFFFE

# A time stamp column is recognised by its name (case-insensitive).
_TIME_NAMES = re.compile(r"^\s*(t|time|times|time_s|seconds|sec|s)\s*([\[(].*[\])])?\s*$", re.I)
# "# fs_hz = 51200", "fs: 48000", "sample_rate_hz=25600", "sampling rate = 96000 Hz"
_FS_LINE = re.compile(
    r"^\s*(?:fs|fs_hz|sample[_ ]?rate(?:_hz)?|sampling[_ ]?rate(?:_hz)?|sampling[_ ]?frequency"
    r"(?:_hz)?)\s*(?:\[hz\]|\(hz\))?\s*[=:,]\s*([-+0-9.eE]+)\s*(?:hz)?\s*$",
    re.I,
)
_UNIT_LINE = re.compile(r"^\s*(?:unit|units)\s*[=:,]\s*(\S.*?)\s*$", re.I)
_COMMENT_CHARS = ("#", "%", ";", "//")


# --------------------------------------------------------------------------- Recording


@dataclass(frozen=True, eq=False)
class Recording:
    """One channel of a tap-test recording, with its metadata.

    Attributes
    ----------
    samples : numpy.ndarray
        Response channel, float64, 1-D, in ``unit``. Read-only.
    fs_hz : float
        Sampling rate in Hz.
    unit : str
        Unit of ``samples``: ``"FS"`` (fraction of full scale) for WAV files,
        otherwise the file's unit label (e.g. ``"m/s^2"``, ``"Pa"``, ``"V"``) or
        ``"unknown"``.
    source : pathlib.Path or None
        File the recording was read from (None for in-memory recordings).
    channel : int or str
        Channel index or name of the response channel in the file.
    force : numpy.ndarray or None
        Hammer (force) channel, same length as ``samples``, when one was named.
    full_scale : float or None
        Full-scale value in ``unit`` (1.0 for WAV), or None when the file does not say.
    clipped : bool
        True when ``CLIP_COUNT`` (3) or more samples sit at full scale.
    quality_flags : tuple of str
        Quality notes, e.g. ``("clipped",)``.
    kept_ranges : tuple of (int, int), optional
        For a long record read block by block (:mod:`estimator.signal.stream`): the frame
        ranges ``[start, stop)`` of the file that ``samples`` holds back to back; None when
        ``samples`` is the whole record.
    source_n_samples : int, optional
        Frames in the file when only ``kept_ranges`` were read.
    """

    samples: np.ndarray
    fs_hz: float
    unit: str = "unknown"
    source: Path | None = None
    channel: int | str = 0
    force: np.ndarray | None = None
    full_scale: float | None = None
    clipped: bool = False
    quality_flags: tuple[str, ...] = field(default_factory=tuple)
    kept_ranges: tuple[tuple[int, int], ...] | None = None
    source_n_samples: int | None = None

    def __post_init__(self):
        samples = np.array(self.samples, dtype=np.float64)
        samples.setflags(write=False)
        object.__setattr__(self, "samples", samples)
        if self.force is not None:
            force = np.array(self.force, dtype=np.float64)
            force.setflags(write=False)
            object.__setattr__(self, "force", force)
        object.__setattr__(self, "fs_hz", float(self.fs_hz))
        object.__setattr__(self, "quality_flags", tuple(self.quality_flags))

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.samples.size)

    @property
    def duration_s(self) -> float:
        """Record length in seconds (``n_samples / fs_hz``)."""
        return self.samples.size / self.fs_hz

    @property
    def time_s(self) -> np.ndarray:
        """Sample times in seconds, starting at 0."""
        return np.arange(self.samples.size) / self.fs_hz

    def to_pandas(self):
        """The samples as a table.

        Returns
        -------
        pandas.DataFrame
            Columns ``time_s`` (s), ``samples`` (in ``unit``) and ``force`` if present.
        """
        import pandas as pd

        data = {"time_s": self.time_s, "samples": self.samples}
        if self.force is not None:
            data["force"] = self.force
        return pd.DataFrame(data)

    def to_dict(self) -> dict:
        """The metadata (not the samples) as a JSON-friendly dict.

        Returns
        -------
        dict
            ``source, channel, fs_hz`` (Hz), ``unit, n_samples, duration_s`` (s),
            ``full_scale`` (in ``unit``), ``has_force``, ``clipped``, ``quality_flags`` and
            ``kept_ranges`` (file frames, or None for a whole record).
        """
        return {
            "source": None if self.source is None else str(self.source),
            "channel": self.channel,
            "fs_hz": self.fs_hz,
            "unit": self.unit,
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "full_scale": self.full_scale,
            "has_force": self.force is not None,
            "clipped": self.clipped,
            "quality_flags": list(self.quality_flags),
            "kept_ranges": None if self.kept_ranges is None else [list(r) for r in
                                                                  self.kept_ranges],
        }

    def file_index(self, index: int) -> int:
        """Frame of the file that sample ``index`` of ``samples`` came from.

        Parameters
        ----------
        index : int
            Index into ``samples``.

        Returns
        -------
        int
            The same index for a whole record; mapped through ``kept_ranges`` otherwise.

        Raises
        ------
        ArgumentError
            For an index beyond the kept samples.
        """
        if self.kept_ranges is None:
            return int(index)
        offset = 0
        for start, stop in self.kept_ranges:
            if index < offset + stop - start:
                return int(start + index - offset)
            offset += stop - start
        raise ArgumentError(f"index {index} beyond the {offset} kept samples")


# --------------------------------------------------------------------------- entry point


def read_recording(path, *, channel=None, force_channel=None, fs_hz=None, progress=None,
                   stream_min_duration_s=None) -> Recording:
    """Read a tap-test recording, choosing the reader from the file extension.

    WAV files of ``stream_min_duration_s`` or more, and FLAC, OGG and MP3 files as long, are
    read block by block: only the windows around their hits are kept
    (:func:`estimator.signal.stream.read_condensed`), so memory does not grow with the file.

    Parameters
    ----------
    path : str or os.PathLike
        ``.wav``; ``.flac``, ``.ogg``, ``.oga``, ``.opus``, ``.mp3`` (via libsndfile);
        ``.csv`` or ``.txt``; ``.uff``, ``.unv`` or ``.uf`` (UFF dataset 58/58b).
    channel : int or str, optional
        Response channel: an index (WAV, audio, CSV data columns, UFF time records) or a name
        (CSV column name, UFF ID line 1 or response entity name). Default: the first.
    force_channel : int or str, optional
        Hammer (force) channel, same conventions; returned as ``Recording.force``.
    fs_hz : float, optional
        Sampling rate in Hz. Needed for a CSV without a time column or ``fs`` header;
        for other files it must agree with the file.
    progress : callable, optional
        ``progress(done_frames, total_frames)`` while a long file is scanned.
    stream_min_duration_s : float, optional
        Records at least this long are read block by block, s; default
        :data:`estimator.signal.stream.STREAM_MIN_DURATION_S` (60 s).

    Returns
    -------
    Recording
        ``kept_ranges`` is set when only the hit windows of a long record were read.

    Raises
    ------
    SignalError
        The message starts with the path and names the problem.
    """
    from estimator.signal import formats, stream

    path = Path(path)
    ext = path.suffix.lower()
    long_s = (stream.STREAM_MIN_DURATION_S if stream_min_duration_s is None
              else as_positive(stream_min_duration_s, "stream_min_duration_s",
                               error=SignalError))
    if ext in (".wav", *formats.AUDIO_EXTENSIONS) and _is_long(path, ext, long_s):
        return stream.read_condensed(path, channel=channel, force_channel=force_channel,
                                     fs_hz=fs_hz, progress=progress)
    if ext == ".wav":
        return read_wav(path, channel=channel, force_channel=force_channel, fs_hz=fs_hz)
    if ext in formats.AUDIO_EXTENSIONS:
        return formats.read_audio(path, channel=channel, force_channel=force_channel,
                                  fs_hz=fs_hz)
    if ext in (".csv", ".txt"):
        return read_csv(path, channel=channel, force_channel=force_channel, fs_hz=fs_hz)
    if ext in (".uff", ".unv", ".uf"):
        return read_uff(path, channel=channel, force_channel=force_channel, fs_hz=fs_hz)
    raise SignalError(
        f"{path}: unsupported file extension {path.suffix!r}; expected .wav, .flac, .ogg, "
        ".mp3, .csv, .txt, .uff or .unv"
    )


def _is_long(path: Path, ext: str, min_duration_s: float) -> bool:
    """True when an audio file's header says it lasts ``min_duration_s`` or more."""
    from estimator.signal import formats

    if not path.is_file():
        return False
    # A WAV below 16-bit stereo at 48 kHz for that long cannot be long: skip opening it.
    if ext == ".wav" and path.stat().st_size < min_duration_s * 8000:
        return False
    try:
        info = formats.audio_info(path)
    except SignalError:
        return False  # the whole-file reader gives the precise message
    return info.duration_s >= min_duration_s


# --------------------------------------------------------------------------- shared checks


def _read_bytes(path: Path) -> bytes:
    """File contents, with SignalErrors for a missing, directory or empty file."""
    if not path.exists():
        raise SignalError(f"{path}: file not found")
    if path.is_dir():
        raise SignalError(f"{path}: is a directory, not a recording file")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SignalError(f"{path}: cannot read file ({exc.strerror or exc})") from None
    if not data:
        raise SignalError(f"{path}: file is empty")
    return data


def _check_fs(path: Path, fs_hz) -> float:
    """A caller's sampling rate as a positive float, Hz (SignalError naming the file)."""
    try:
        return as_positive(fs_hz, "fs_hz", error=SignalError)
    except SignalError as exc:
        raise SignalError(f"{path}: {exc}") from None


def check_fs_agrees(path: Path, file_fs: float, fs_hz, what: str) -> None:
    """Check a caller's sampling rate against the file's.

    Parameters
    ----------
    path : pathlib.Path
        File named in the message.
    file_fs : float
        Sampling rate the file states, Hz.
    fs_hz : float or None
        Rate the caller expects, Hz (None: nothing to check).
    what : str
        Where the file states it (ends the message, e.g. ``"in the WAV header"``).

    Raises
    ------
    SignalError
        ``fs_hz`` is invalid or differs from ``file_fs`` by more than 1 ppm.
    """
    if fs_hz is None:
        return
    given = _check_fs(path, fs_hz)
    if abs(given - file_fs) > 1e-6 * file_fs:
        raise SignalError(
            f"{path}: fs_hz={given:g} disagrees with the sampling rate {file_fs:g} Hz {what}"
        )


def _check_samples(path: Path, x: np.ndarray, fs: float, what: str = "samples") -> None:
    """Reject non-finite, too short, all-zero or constant (DC-only) signals."""
    n = x.size
    if n == 0:
        raise SignalError(f"{path}: no {what} in file")
    bad = ~np.isfinite(x)
    if np.any(bad):
        first = int(np.argmax(bad))
        kind = "NaN" if np.isnan(x[first]) else "inf"
        raise SignalError(
            f"{path}: {int(bad.sum())} non-finite {what} (NaN or inf); first is {kind} "
            f"at index {first}"
        )
    if n < MIN_SAMPLES or n / fs < MIN_DURATION_S:
        raise SignalError(
            f"{path}: recording too short: {n} {what} = {1e3 * n / fs:.3g} ms at {fs:g} Hz; "
            f"need at least {MIN_SAMPLES} samples and {1e3 * MIN_DURATION_S:g} ms"
        )
    peak = float(np.max(np.abs(x)))
    if peak == 0.0:
        raise SignalError(f"{path}: {what} are all zeros (no signal)")
    if float(np.ptp(x)) <= 1e-12 * peak:
        raise SignalError(f"{path}: {what} are constant ({x[0]:g}): only DC, no vibration")


def _clip_count(x: np.ndarray, full_scale: float | None, pcm_bits: int | None) -> int:
    """Number of samples at full scale.

    For PCM the rails are the integer limits; for float WAV |x| >= 1; when the full
    scale is unknown (CSV, UFF) a repeated maximum |x| is the sign of a saturated
    amplifier.
    """
    if pcm_bits is not None:
        top = (2.0 ** (pcm_bits - 1) - 1) / 2.0 ** (pcm_bits - 1)
        return int(np.count_nonzero((x >= top) | (x <= -1.0)))
    if full_scale is not None:
        return int(np.count_nonzero(np.abs(x) >= full_scale))
    peak = np.max(np.abs(x))
    return int(np.count_nonzero(np.abs(x) >= peak * (1.0 - 1e-12)))


def make_recording(path: Path, x: np.ndarray, fs: float, *, unit: str, channel, force=None,
                   full_scale=None, pcm_bits=None, flags=(), kept_ranges=None,
                   source_n_samples=None) -> Recording:
    """Check the samples read from a file and wrap them, flagging clipping.

    Parameters
    ----------
    path : pathlib.Path
        The file (named in every message).
    x : numpy.ndarray
        Response samples, ``unit``.
    fs : float
        Sampling rate, Hz.
    unit : str
        Unit of the samples.
    channel : int or str
        Response channel index or name.
    force : numpy.ndarray, optional
        Hammer channel, same length.
    full_scale : float, optional
        Full-scale value, ``unit`` (1.0 for audio files).
    pcm_bits : int, optional
        Bits per PCM sample (sets the rails for the clip count).
    flags : sequence of str
        Quality flags so far.
    kept_ranges, source_n_samples : optional
        See :class:`Recording` (a long record read block by block).

    Returns
    -------
    Recording

    Raises
    ------
    SignalError
        Non-finite, too short, all-zero or DC-only samples.
    """
    _check_samples(path, x, fs)
    if force is not None:
        _check_samples(path, force, fs, what="force samples")
    flags = list(flags)
    n_clip = _clip_count(x, full_scale, pcm_bits)
    clipped = n_clip >= CLIP_COUNT
    if clipped:
        logger.warning("%s: clipped recording: %d samples at full scale (channel %s)",
                       path, n_clip, channel)
        flags.append("clipped")
    return Recording(samples=x, fs_hz=fs, unit=unit, source=path, channel=channel, force=force,
                     full_scale=full_scale, clipped=clipped, quality_flags=tuple(flags),
                     kept_ranges=kept_ranges, source_n_samples=source_n_samples)


def channel_index(path: Path, value, n: int, name: str) -> int:
    """Validate an integer channel index (negative counts from the end).

    Parameters
    ----------
    path : pathlib.Path
        File named in the message.
    value : int
        Index given by the caller.
    n : int
        Number of channels in the file.
    name : str
        Argument name for the message (``"channel"``, ``"force_channel"``).

    Returns
    -------
    int
        Index in ``0..n-1``.

    Raises
    ------
    SignalError
        Not an integer, or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise SignalError(f"{path}: {name} must be an integer index, got {value!r}")
    if not -n <= value < n:
        raise SignalError(
            f"{path}: {name}={value} out of range: the file has {n} channel(s) (0..{n - 1})"
        )
    return int(value) % n


def channel_pair(path: Path, channel, force_channel, n: int,
                 frames: np.ndarray | None = None) -> tuple[int, int | None]:
    """Validate the response and the hammer (force) channel indices of one file.

    Parameters
    ----------
    path : pathlib.Path
        File named in the messages.
    channel : int or None
        Response channel given by the caller (None: channel 0; negative counts from the end).
    force_channel : int or None
        Hammer channel given by the caller, or None for none.
    n : int
        Number of channels in the file.
    frames : numpy.ndarray, optional
        The file's samples, shape (n_samples, n), when they are in memory. With neither
        channel given and several channels, they let a hammer channel be recognised
        (:func:`impulsive_channel`): it becomes the force channel and the first other
        channel the response, with a log line that says so. Without them, or when no channel
        is clearly a hammer's, channel 0 is the response and a multichannel file gets a
        warning that says so.

    Returns
    -------
    (int, int or None)
        The response channel in ``0..n-1`` and the force channel in ``0..n-1`` or None.

    Raises
    ------
    SignalError
        An index is not an integer or out of range, or both name the same channel.
    """
    if channel is None and force_channel is None and n > 1:
        hammer = None if frames is None else impulsive_channel(frames)
        if hammer is None:
            logger.warning("%s: %d channels: channel 0 taken as the response and no hammer "
                           "channel; give channel / force_channel (--channel, "
                           "--force-channel) to choose", path, n)
            return 0, None
        ch = 1 if hammer == 0 else 0
        logger.info("%s: channel %d looks like a hammer force (it is loud only in short "
                    "pulses): taken as the force channel, channel %d as the response; give "
                    "channel / force_channel to choose", path, hammer, ch)
        return ch, hammer
    ch = channel_index(path, 0 if channel is None else channel, n, "channel")
    fch = None
    if force_channel is not None:
        fch = channel_index(path, force_channel, n, "force_channel")
        if fch == ch:
            raise SignalError(f"{path}: force_channel and channel are both {ch}")
    return ch, fch


#: A hammer channel's loud part is its pulses (0.1-1 ms a hit): under 2 % of its samples lie
#: within 20 dB of its peak, and 20x fewer than of any other channel (a response rings for
#: 0.1-2 s above that level after each hit, so even a long, mostly quiet record of one tap has
#: 100x more such samples than the pulse that excited it). Counting samples near the peak, not
#: a share of the energy, keeps a long record's noise out of the test.
IMPULSIVE_SHARE = 0.02
IMPULSIVE_CONTRAST = 20.0
_PEAK_DB = 20.0


def peak_share(x) -> float:
    """Fraction of a channel's samples within 20 dB of its largest excursion from the median.

    Parameters
    ----------
    x : array_like
        One channel's samples (any unit).

    Returns
    -------
    float
        Between 0 and 1 (dimensionless): about (pulse length) / (record length) for a
        hammer channel, the ring's length above -20 dB over the record's for a response;
        1 for a constant channel.
    """
    x = np.asarray(x, dtype=np.float64)
    a = np.abs(x - np.median(x))
    peak = a.max(initial=0.0)
    if not peak > 0:
        return 1.0
    return float(np.count_nonzero(a >= peak * 10.0 ** (-_PEAK_DB / 20.0)) / x.size)


def impulsive_channel(frames) -> int | None:
    """The channel of a multichannel recording that is a hammer's force, if one clearly is.

    Parameters
    ----------
    frames : array_like
        Samples, shape (n_samples, n_channels), n_channels >= 2.

    Returns
    -------
    int or None
        The index of the one channel that is loud only in short pulses (under
        ``IMPULSIVE_SHARE`` of its samples within 20 dB of its peak, ``IMPULSIVE_CONTRAST``
        times fewer than every other channel; :func:`peak_share`), or None when no channel
        looks so.
    """
    frames = np.asarray(frames)
    share = np.array([peak_share(frames[:, k]) for k in range(frames.shape[1])])
    k = int(np.argmin(share))
    others = np.delete(share, k)
    if share[k] < IMPULSIVE_SHARE and np.all(others >= IMPULSIVE_CONTRAST * share[k]):
        return k
    return None


# --------------------------------------------------------------------------- WAV


def _parse_wav(path: Path, data: bytes):
    """Return (format_tag, n_channels, fs, bits, block_align, payload bytes)."""
    if len(data) < 12:
        raise SignalError(f"{path}: truncated or not a WAV file ({len(data)} bytes)")
    riff, _size, wave = struct.unpack("<4sI4s", data[:12])
    if riff != b"RIFF" or wave != b"WAVE":
        if riff in (b"RIFX", b"RF64"):
            raise SignalError(f"{path}: unsupported WAV variant {riff.decode()}")
        raise SignalError(f"{path}: not a WAV file (no RIFF/WAVE header)")
    pos = 12
    fmt = None
    payload = None
    while pos + 8 <= len(data):
        cid, csize = struct.unpack("<4sI", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + csize]
        if cid == b"fmt ":
            if len(body) < 16:
                raise SignalError(f"{path}: corrupt or truncated WAV: fmt chunk of "
                                  f"{len(body)} bytes")
            tag, nch, fs, _bps, align, bits = struct.unpack("<HHIIHH", body[:16])
            if tag == _WAVE_FORMAT_EXTENSIBLE:
                if len(body) < 26:
                    raise SignalError(f"{path}: corrupt WAV: short WAVE_FORMAT_EXTENSIBLE chunk")
                tag = struct.unpack("<H", body[24:26])[0]
            fmt = (tag, nch, fs, bits, align)
        elif cid == b"data":
            if fmt is None:
                raise SignalError(f"{path}: corrupt WAV: data chunk before fmt chunk")
            if len(body) < csize:
                raise SignalError(
                    f"{path}: truncated WAV: header declares {csize} data bytes, "
                    f"file holds {len(body)}"
                )
            payload = body
            break
        pos += 8 + csize + (csize & 1)  # chunks are word aligned
    if fmt is None:
        raise SignalError(f"{path}: corrupt or truncated WAV: no fmt chunk")
    if payload is None:
        raise SignalError(f"{path}: corrupt or truncated WAV: no data chunk")
    return (*fmt, payload)


def read_wav(path, *, channel=None, force_channel=None, fs_hz=None) -> Recording:
    """Read a WAV file: 8/16/24/32-bit PCM or 32/64-bit float, mono or multichannel.

    Samples are normalised to full scale (unit ``"FS"``): PCM codes are divided by
    ``2**(bits-1)`` (8-bit is unsigned, offset 128), float samples are kept.

    Parameters
    ----------
    path : str or os.PathLike
        WAV file.
    channel : int, optional
        Index of the response channel (default 0; negative counts from the end).
    force_channel : int, optional
        Index of the hammer (force) channel, returned as ``Recording.force``.
    fs_hz : float, optional
        Expected sampling rate in Hz; a mismatch with the header is an error.

    Returns
    -------
    Recording

    Raises
    ------
    SignalError
        Missing, empty, truncated or corrupt file, unsupported encoding, bad channel,
        non-finite, too short, all-zero or DC-only samples.
    """
    path = Path(path)
    data = _read_bytes(path)
    tag, nch, fs, bits, align, payload = _parse_wav(path, data)
    if nch < 1 or fs < 1:
        raise SignalError(f"{path}: corrupt WAV header: {nch} channels at {fs} Hz")
    if tag == _WAVE_FORMAT_PCM and bits in (8, 16, 24, 32):
        pcm_bits = bits
    elif tag == _WAVE_FORMAT_IEEE_FLOAT and bits in (32, 64):
        pcm_bits = None
    else:
        raise SignalError(
            f"{path}: unsupported WAV encoding (format tag {tag:#06x}, {bits} bits); "
            "supported: 8/16/24/32-bit PCM and 32/64-bit float"
        )
    width = bits // 8
    if align != width * nch:
        raise SignalError(
            f"{path}: corrupt WAV header: block align {align} != {nch} channels x {width} bytes"
        )
    n_frames = len(payload) // align
    if len(payload) % align:
        logger.warning("%s: %d trailing bytes after the last whole frame ignored",
                       path, len(payload) % align)
    raw = payload[:n_frames * align]
    if pcm_bits == 8:
        x = (np.frombuffer(raw, np.uint8).astype(np.float64) - 128.0) / 128.0
    elif pcm_bits == 24:
        b = np.frombuffer(raw, np.uint8).reshape(-1, 3).astype(np.int32)
        codes = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
        codes = np.where(codes >= 1 << 23, codes - (1 << 24), codes)
        x = codes / float(1 << 23)
    elif pcm_bits is not None:
        x = np.frombuffer(raw, f"<i{width}").astype(np.float64) / 2.0 ** (bits - 1)
    else:
        x = np.frombuffer(raw, f"<f{width}").astype(np.float64)
    x = x.reshape(n_frames, nch)

    ch, fch = channel_pair(path, channel, force_channel, nch, frames=x)
    force = None if fch is None else x[:, fch].copy()
    check_fs_agrees(path, float(fs), fs_hz, "in the WAV header")
    return make_recording(path, x[:, ch].copy(), float(fs), unit="FS", channel=ch, force=force,
                   full_scale=1.0, pcm_bits=pcm_bits)


def to_pcm_codes(samples, sample_format: str) -> np.ndarray:
    """Quantise full-scale samples to the integer codes of a PCM format.

    Parameters
    ----------
    samples : array_like
        Samples as a fraction of full scale (dimensionless); values outside the
        representable range are clipped to the rails.
    sample_format : {"uint8", "int16", "int24", "int32"}
        PCM format.

    Returns
    -------
    numpy.ndarray of int64
        Signed codes in ``[-2**(bits-1), 2**(bits-1) - 1]`` (uint8 included: the
        128 offset is applied when writing).

    Raises
    ------
    SignalError
        If ``sample_format`` is not a PCM format.
    """
    if sample_format not in PCM_FORMATS:
        raise SignalError(f"sample_format must be one of {tuple(PCM_FORMATS)}, "
                          f"got {sample_format!r}")
    bits = PCM_FORMATS[sample_format]
    scale = 2.0 ** (bits - 1)
    codes = np.rint(np.asarray(samples, dtype=np.float64) * scale)
    return np.clip(codes, -scale, scale - 1).astype(np.int64)


def write_wav(path, samples, fs_hz, *, sample_format: str = "int16", comment: str | None = None
              ) -> Path:
    """Write samples to a WAV file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file.
    samples : array_like
        Shape ``(n_samples,)`` for mono or ``(n_samples, n_channels)``, as a fraction
        of full scale (dimensionless). For PCM formats values beyond ±1 are clipped
        to the rails (a warning is logged).
    fs_hz : float
        Sampling rate in Hz; must be a whole number (the WAV header stores an integer).
    sample_format : {"uint8", "int16", "int24", "int32", "float32", "float64"}
        Encoding. ``int24`` is packed by hand (three little-endian bytes).
    comment : str, optional
        Stored as a ``LIST/INFO/ICMT`` chunk (how the synthetic samples label themselves
        inside the file; ASCII).

    Returns
    -------
    pathlib.Path
        The written file.
    """
    path = Path(path)
    if sample_format not in SAMPLE_FORMATS:
        raise SignalError(f"sample_format must be one of {SAMPLE_FORMATS}, got {sample_format!r}")
    fs = as_positive(fs_hz, "fs_hz", error=SignalError)
    if fs != math.floor(fs) or fs > 2**32 - 1:
        raise SignalError(f"fs_hz must be a whole number of Hz for WAV, got {fs!r}")
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] == 0 or x.shape[1] == 0:
        raise SignalError(f"samples must have shape (n_samples,) or (n_samples, n_channels), "
                          f"got {np.shape(samples)}")
    if not np.all(np.isfinite(x)):
        raise SignalError("samples must contain only finite values")
    n, nch = x.shape
    if sample_format in PCM_FORMATS:
        bits = PCM_FORMATS[sample_format]
        tag = _WAVE_FORMAT_PCM
        top = (2.0 ** (bits - 1) - 1) / 2.0 ** (bits - 1)
        n_over = int(np.count_nonzero((x > top + 0.5 / 2.0 ** (bits - 1)) | (x < -1.0)))
        if n_over:
            logger.warning("%s: %d samples beyond full scale clipped", path, n_over)
        codes = to_pcm_codes(x, sample_format).reshape(-1)  # interleaved frames
        if bits == 8:
            raw = (codes + 128).astype(np.uint8).tobytes()
        elif bits == 24:
            u = (codes & 0xFFFFFF).astype("<u4").view(np.uint8).reshape(-1, 4)[:, :3]
            raw = u.tobytes()
        else:
            raw = codes.astype(f"<i{bits // 8}").tobytes()
    else:
        bits = FLOAT_FORMATS[sample_format]
        tag = _WAVE_FORMAT_IEEE_FLOAT
        raw = x.reshape(-1).astype(f"<f{bits // 8}").tobytes()
    width = bits // 8
    fmt = struct.pack("<HHIIHH", tag, nch, int(fs), int(fs) * nch * width, nch * width, bits)
    chunks = b"fmt " + struct.pack("<I", len(fmt)) + fmt
    if tag == _WAVE_FORMAT_IEEE_FLOAT:
        # Non-PCM files carry a fact chunk with the frame count (RIFF spec).
        chunks += b"fact" + struct.pack("<II", 4, n)
    chunks += b"data" + struct.pack("<I", len(raw)) + raw
    if len(raw) & 1:
        chunks += b"\x00"
    if comment:
        text = comment.encode("ascii", "replace") + b"\x00"
        if len(text) & 1:
            text += b"\x00"
        info = b"INFO" + b"ICMT" + struct.pack("<I", len(text)) + text
        chunks += b"LIST" + struct.pack("<I", len(info)) + info
    blob = b"RIFF" + struct.pack("<I", 4 + len(chunks)) + b"WAVE" + chunks
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
    return path


# --------------------------------------------------------------------------- CSV


def _strip_comment(line: str) -> str | None:
    """Return the comment text if ``line`` is a comment, else None."""
    s = line.strip()
    for c in _COMMENT_CHARS:
        if s.startswith(c):
            return s[len(c):].strip()
    return None


def _split(line: str, delim: str | None) -> list[str]:
    """Cells of one CSV line (quotes stripped, decimal commas read as points)."""
    parts = line.split(delim) if delim else line.split()
    cells = [p.strip().strip('"').strip("'").strip() for p in parts]
    if delim != ",":
        # decimal comma: "0,123" -> "0.123" (only when the cell has no ".")
        cells = [c.replace(",", ".") if "," in c and "." not in c else c for c in cells]
    return cells


def _guess_delimiter(lines: list[str]) -> str | None:
    """The delimiter common to the first lines (None: whitespace)."""
    sample = lines[: min(len(lines), 20)]
    # ";" and tab first: with them a "," is a decimal comma (0,123;0,456).
    for d in (";", "\t", ","):
        if all(d in ln for ln in sample):
            return d
    return None  # whitespace


def _is_number(s: str) -> bool:
    """True when a cell parses as a float."""
    try:
        float(s)
    except ValueError:
        return False
    return True


def _resolve_column(path: Path, value, names: list[str] | None, n: int, what: str) -> int:
    """Index of a data column given by name or index."""
    if isinstance(value, str) and not value.strip().lstrip("-").isdigit():
        if names is None:
            raise SignalError(f"{path}: {what}={value!r} given but the CSV has no column names")
        lowered = [c.lower() for c in names]
        key = value.strip().lower()
        if key not in lowered:
            raise SignalError(f"{path}: no column named {value!r} for {what}; "
                              f"data columns are {names}")
        return lowered.index(key)
    if isinstance(value, str):
        value = int(value)
    return channel_index(path, value, n, what)


def read_csv(path, *, channel=None, force_channel=None, fs_hz=None) -> Recording:
    """Read a CSV or text recording.

    Two layouts are accepted:

    - a time column (named ``t``, ``time``, ``time_s``, ``time [s]``... or else a
      strictly increasing first column next to other columns) followed by
      one or more data columns; the sampling rate is the reciprocal of the
      least-squares slope of time against sample index, which equals the median
      spacing for uniform sampling but is immune to the rounding of printed time
      stamps. Spacings differing from the median by more than 10 % (dropped samples,
      gaps) are rejected;
    - one or more data columns and the sampling rate from ``fs_hz`` or a header
      comment such as ``# fs_hz = 51200`` (also ``fs``, ``sample_rate``,
      ``sampling rate``).

    Comment lines (``#``, ``%``, ``;``, ``//``), blank lines and a column-name line
    are tolerated; the delimiter (comma, semicolon, tab or whitespace) is detected, and
    with a semicolon or tab delimiter a decimal comma is accepted.
    A ``# unit = m/s^2`` comment sets the unit.

    Parameters
    ----------
    path : str or os.PathLike
        CSV or text file.
    channel : int or str, optional
        Response column: index among the data columns (time column excluded) or
        column name. Default: the first data column.
    force_channel : int or str, optional
        Hammer (force) column, same conventions.
    fs_hz : float, optional
        Sampling rate in Hz, for files without a time column or fs header.

    Returns
    -------
    Recording

    Raises
    ------
    SignalError
        Missing, empty or malformed file, no sampling rate, non-uniform time column,
        bad column, non-finite, too short, all-zero or DC-only samples.
    """
    path = Path(path)
    header_fs, unit, body = _csv_lines(path)
    names, values = _csv_table(path, body)
    n_cols = values.shape[1]
    time_col = _time_column(names, values)
    data_idx = [j for j in range(n_cols) if j != time_col]
    if not data_idx:
        raise SignalError(f"{path}: CSV has a time column but no data column")
    data_names = None if names is None else [names[j] for j in data_idx]
    fs = _csv_fs(path, values, time_col, header_fs, fs_hz)
    ch = _resolve_column(path, 0 if channel is None else channel, data_names, len(data_idx),
                         "channel")
    force = None
    if force_channel is not None:
        fch = _resolve_column(path, force_channel, data_names, len(data_idx), "force_channel")
        if fch == ch:
            raise SignalError(f"{path}: force_channel and channel are the same column")
        force = values[:, data_idx[fch]].copy()
    label = ch if data_names is None else data_names[ch]
    return make_recording(path, values[:, data_idx[ch]].copy(), float(fs), unit=unit,
                          channel=label, force=force)


def _csv_lines(path: Path) -> tuple[str | None, str, list[tuple[int, str]]]:
    """(fs from a header comment, unit, numbered non-comment lines) of a text file."""
    raw = _read_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise SignalError(f"{path}: not a text CSV file (binary content)") from None
    if "\x00" in text:
        raise SignalError(f"{path}: not a text CSV file (binary content)")
    header_fs = None
    unit = "unknown"
    body: list[tuple[int, str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        comment = _strip_comment(line)
        if comment is not None:
            m = _FS_LINE.match(comment)
            if m:
                header_fs = m.group(1)
            m = _UNIT_LINE.match(comment)
            if m:
                unit = m.group(1)
            continue
        body.append((lineno, line))
    if not body:
        raise SignalError(f"{path}: no data rows in CSV file")
    return header_fs, unit, body


def _csv_table(path: Path, body) -> tuple[list[str] | None, np.ndarray]:
    """Column names (None when absent) and the numeric table of a CSV body."""
    delim = _guess_delimiter([ln for _, ln in body[1:] or body])
    # Leading non-numeric lines are headers; the last of them names the columns.
    names = None
    start = 0
    while start < len(body):
        cells = _split(body[start][1], delim)
        if cells and all(_is_number(c) for c in cells if c != ""):
            break
        names = cells
        start += 1
    rows = body[start:]
    if not rows:
        raise SignalError(f"{path}: no numeric data rows in CSV file")
    n_cols = len(_split(rows[0][1], delim))
    values = np.empty((len(rows), n_cols))
    for i, (lineno, line) in enumerate(rows):
        cells = _split(line, delim)
        if len(cells) != n_cols:
            raise SignalError(f"{path}: line {lineno}: {len(cells)} columns, expected {n_cols} "
                              "(truncated or corrupt file?)")
        for j, c in enumerate(cells):
            try:
                values[i, j] = float(c) if c != "" else np.nan
            except ValueError:
                raise SignalError(
                    f"{path}: line {lineno}: {c!r} is not a number (corrupt file?)"
                ) from None
    if names is not None and len(names) != n_cols:
        names = None  # a free-text title line, not column names
    return names, values


def _time_column(names, values: np.ndarray) -> int | None:
    """Index of the time column: named like one, or an unnamed strictly increasing first one."""
    if names is not None:
        for j, name in enumerate(names):
            if _TIME_NAMES.match(name):
                return j
    if values.shape[1] >= 2 and values.shape[0] > 2:
        d = np.diff(values[:, 0])
        if np.all(np.isfinite(d)) and np.all(d > 0):
            return 0
    return None


def _csv_fs(path: Path, values: np.ndarray, time_col, header_fs, fs_hz) -> float:
    """Sampling rate from the time column, the caller or a header comment, Hz."""
    if time_col is not None:
        t = values[:, time_col]
        if not np.all(np.isfinite(t)):
            raise SignalError(f"{path}: time column contains NaN or inf")
        if t.size < 2:
            raise SignalError(f"{path}: recording too short: {t.size} samples")
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0))
            raise SignalError(f"{path}: time column is not strictly increasing "
                              f"(data row {k + 2})")
        med = float(np.median(dt))
        dev = np.abs(dt - med)
        if np.max(dev) > 0.1 * med:
            k = int(np.argmax(dev))
            raise SignalError(
                f"{path}: non-uniform sampling: time step {dt[k]:.6g} s at data row {k + 2} "
                f"differs from the median {med:.6g} s by more than 10 %"
            )
        idx = np.arange(t.size, dtype=np.float64)
        fs = 1.0 / np.polyfit(idx, t, 1)[0]
        if fs_hz is not None:
            check_fs_agrees(path, fs, fs_hz, "implied by the time column")
            fs = _check_fs(path, fs_hz)
        return fs
    if fs_hz is not None:
        return _check_fs(path, fs_hz)
    if header_fs is not None:
        return _check_fs(path, header_fs)
    raise SignalError(
        f"{path}: no sampling rate: the CSV has no time column and no '# fs_hz = ...' "
        "header line; pass fs_hz"
    )


# --------------------------------------------------------------------------- UFF 58


def _uff_fs(path: Path, rec: dict) -> float:
    """Sampling rate of a dataset-58 record (even or uneven abscissa)."""
    if int(rec.get("abscissa_spacing", 1)) == 1:
        inc = float(rec.get("abscissa_inc", 0.0))
        if not (inc > 0 and math.isfinite(inc)):
            raise SignalError(f"{path}: corrupt UFF 58 record: abscissa increment {inc!r}")
        fs = 1.0 / inc
        # The increment is stored with 6 significant digits (E13.5); snap to whole Hz
        # when within that precision (48 kHz reads back as 48000.08 Hz otherwise).
        if abs(fs - round(fs)) <= 5e-6 * fs:
            fs = float(round(fs))
        return fs
    x = np.asarray(rec.get("x"), dtype=np.float64)
    if x.size < 2 or not np.all(np.isfinite(x)) or np.any(np.diff(x) <= 0):
        raise SignalError(f"{path}: UFF 58 record has an invalid abscissa (x) column")
    dx = np.diff(x)
    med = float(np.median(dx))
    if np.max(np.abs(dx - med)) > 0.1 * med:
        raise SignalError(f"{path}: non-uniform sampling in the UFF 58 abscissa")
    return 1.0 / np.polyfit(np.arange(x.size, dtype=np.float64), x, 1)[0]


def _uff_unit(rec: dict) -> str:
    """Ordinate unit label of a UFF 58 record ("unknown" for NONE)."""
    label = str(rec.get("ordinate_axis_units_lab", "NONE")).strip()
    return label if label and label.upper() != "NONE" else "unknown"


def _uff_pick(path: Path, records: list[dict], value, what: str) -> int:
    """Index of a UFF time record given by index, ID line 1 or entity name."""
    if isinstance(value, str):
        key = value.strip().lower()
        for i, rec in enumerate(records):
            names = {str(rec.get(k, "")).strip().lower() for k in ("id1", "rsp_ent_name")}
            if key in names:
                return i
        ids = [str(r.get("id1", "")).strip() for r in records]
        raise SignalError(f"{path}: no time record named {value!r} for {what}; records: {ids}")
    return channel_index(path, value, len(records), what)


def read_uff(path, *, channel=None, force_channel=None, fs_hz=None) -> Recording:
    """Read a time record from a UFF dataset 58 (ASCII) or 58b (binary) file, via pyuff.

    Only real-valued time records (function type 1 "time response", or 0 "general")
    are considered; FRFs, spectra and other datasets in the file are skipped.

    Parameters
    ----------
    path : str or os.PathLike
        UFF file (``.uff``, ``.unv``).
    channel : int or str, optional
        Index among the file's time records, or the record's ID line 1 or response
        entity name. Default: the first time record.
    force_channel : int or str, optional
        Hammer (force) record, same conventions.
    fs_hz : float, optional
        Expected sampling rate in Hz; a mismatch with the file is an error.

    Returns
    -------
    Recording
        ``unit`` is the record's ordinate units label (``"unknown"`` when ``NONE``).

    Raises
    ------
    SignalError
        Missing, empty, corrupt or truncated file, no time record, bad channel,
        records of different length or rate, non-finite, too short, all-zero or
        DC-only samples.
    """
    import pyuff

    path = Path(path)
    _read_bytes(path)  # missing / empty checks with our messages
    try:
        uff = pyuff.UFF(os.fspath(path))
        types = list(uff.get_set_types())
    except Exception as exc:  # pyuff raises bare Exception on malformed files
        raise SignalError(f"{path}: not a readable UFF file ({exc})") from None
    if not types:
        raise SignalError(f"{path}: not a UFF file, or truncated/corrupt: no complete dataset "
                          "(delimited by -1 lines) found")
    idx58 = [i for i, t in enumerate(types) if int(t) == 58]
    if not idx58:
        found = sorted({int(t) for t in types})
        raise SignalError(f"{path}: no UFF dataset 58 (time record) in file; datasets: {found}")
    records = []
    for i in idx58:
        try:
            rec = uff.read_sets(i)
        except Exception as exc:
            raise SignalError(f"{path}: corrupt or truncated UFF dataset 58 ({exc})") from None
        if int(rec.get("func_type", 0)) not in (0, 1):
            continue
        records.append(rec)
    if not records:
        raise SignalError(f"{path}: the dataset-58 records are not time responses "
                          "(function type 1); FRFs and spectra are not recordings")

    def _data(rec):
        """Real samples of a UFF 58 record, checked against its declared length."""
        y = np.asarray(rec.get("data"))
        if np.iscomplexobj(y):
            raise SignalError(f"{path}: UFF 58 record {rec.get('id1')!r} is complex, "
                              "not a time record")
        y = y.astype(np.float64).reshape(-1)
        n_declared = int(rec.get("num_pts", y.size))
        if y.size != n_declared:
            raise SignalError(f"{path}: truncated UFF 58 record: {y.size} of "
                              f"{n_declared} declared points")
        return y

    ch = _uff_pick(path, records, 0 if channel is None else channel, "channel")
    rec = records[ch]
    y = _data(rec)
    fs = _uff_fs(path, rec)
    force = None
    if force_channel is not None:
        fch = _uff_pick(path, records, force_channel, "force_channel")
        if fch == ch:
            raise SignalError(f"{path}: force_channel and channel are the same record")
        force = _data(records[fch])
        if force.size != y.size or abs(_uff_fs(path, records[fch]) - fs) > 1e-6 * fs:
            raise SignalError(f"{path}: force record and response record differ in length "
                              "or sampling rate")
    check_fs_agrees(path, fs, fs_hz, "in the UFF record")
    label = str(rec.get("id1", "")).strip()
    channel_id = ch if channel is None or not isinstance(channel, str) else label
    return make_recording(path, y, fs, unit=_uff_unit(rec), channel=channel_id, force=force)
