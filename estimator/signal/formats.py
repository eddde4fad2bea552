"""Audio files that phones and recorders write (FLAC, OGG, MP3), read through libsndfile.

:mod:`soundfile` (libsndfile) decodes FLAC, OGG (Vorbis, Opus) and MP3 to samples normalised to
full scale, the same unit (``"FS"``) as :func:`estimator.signal.recording.read_wav`. It also
reads long WAV files block by block for :mod:`estimator.signal.stream`.

Lossy codecs (Vorbis, Opus, MP3) remove what a psychoacoustic model says the ear does not hear:
quiet tails next to loud peaks, and energy above a cut-off. That keeps a frequency but can
shorten or lengthen the apparent decay, so a lossy recording carries a quality flag that warns
that the damping estimate may be shifted.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimator.exceptions import SignalError

__all__ = ["AUDIO_EXTENSIONS", "LOSSY_SUBTYPES", "AudioInfo", "audio_info", "open_audio",
           "pcm_bits_of", "read_audio"]

logger = logging.getLogger(__name__)

#: File extensions read through libsndfile (beside .wav, which has its own reader).
AUDIO_EXTENSIONS = (".flac", ".ogg", ".oga", ".opus", ".mp3")

#: libsndfile subtypes of lossy codecs.
LOSSY_SUBTYPES = frozenset({"VORBIS", "OPUS", "MPEG_LAYER_I", "MPEG_LAYER_II",
                            "MPEG_LAYER_III"})

_PCM_SUBTYPE_BITS = {"PCM_S8": 8, "PCM_U8": 8, "PCM_16": 16, "PCM_24": 24, "PCM_32": 32}


@dataclass(frozen=True)
class AudioInfo:
    """What the header of an audio file says.

    Attributes
    ----------
    fs_hz : float
        Sampling rate, Hz.
    n_frames : int
        Number of frames (samples per channel).
    n_channels : int
        Number of channels.
    format, subtype : str
        libsndfile container and encoding (e.g. ``"FLAC"``, ``"PCM_24"``).
    """

    fs_hz: float
    n_frames: int
    n_channels: int
    format: str
    subtype: str

    @property
    def duration_s(self) -> float:
        """Length of the record, s."""
        return self.n_frames / self.fs_hz

    @property
    def lossy(self) -> bool:
        """True for a lossy codec (Vorbis, Opus, MP3)."""
        return self.subtype in LOSSY_SUBTYPES


def open_audio(path):
    """Open an audio file with :class:`soundfile.SoundFile`.

    Parameters
    ----------
    path : str or os.PathLike
        Audio file.

    Returns
    -------
    soundfile.SoundFile
        Open for reading (use as a context manager).

    Raises
    ------
    SignalError
        Missing, empty, or not a file libsndfile can decode (the message starts with the path).
    """
    import soundfile as sf

    path = Path(path)
    if not path.exists():
        raise SignalError(f"{path}: file not found")
    if path.is_dir():
        raise SignalError(f"{path}: is a directory, not a recording file")
    if path.stat().st_size == 0:
        raise SignalError(f"{path}: file is empty")
    try:
        return sf.SoundFile(str(path))
    except (sf.LibsndfileError, RuntimeError, TypeError) as exc:
        raise SignalError(f"{path}: not a readable {path.suffix.lstrip('.').upper() or 'audio'} "
                          f"file ({exc})") from None


def audio_info(path) -> AudioInfo:
    """Read the header of an audio file.

    Parameters
    ----------
    path : str or os.PathLike
        Audio file (FLAC, OGG, MP3, WAV...).

    Returns
    -------
    AudioInfo

    Raises
    ------
    SignalError
        The file cannot be opened or decoded.
    """
    with open_audio(path) as f:
        return AudioInfo(fs_hz=float(f.samplerate), n_frames=int(f.frames),
                         n_channels=int(f.channels), format=str(f.format),
                         subtype=str(f.subtype))


def pcm_bits_of(info: AudioInfo) -> int | None:
    """Bits per sample of a PCM encoding, None for float and compressed encodings.

    Parameters
    ----------
    info : AudioInfo
        The file's header (:func:`audio_info`).

    Returns
    -------
    int or None
        8, 16, 24 or 32 for PCM; None otherwise.
    """
    return _PCM_SUBTYPE_BITS.get(info.subtype)


def quality_flags_of(info: AudioInfo) -> tuple[str, ...]:
    """Quality flags a file's encoding deserves (a lossy codec warns about the damping).

    Parameters
    ----------
    info : AudioInfo
        The file's header, as for :func:`pcm_bits_of`.

    Returns
    -------
    tuple of str
        One flag for a lossy encoding (OGG, MP3), none otherwise.
    """
    if not info.lossy:
        return ()
    return (f"lossy {info.format} ({info.subtype}) encoding: compression can shift the damping "
            "estimate; record WAV or FLAC for damping",)


def read_audio(path, *, channel=None, force_channel=None, fs_hz=None):
    """Read a whole FLAC, OGG or MP3 recording (or any file libsndfile decodes).

    Parameters
    ----------
    path : str or os.PathLike
        Audio file.
    channel : int, optional
        Index of the response channel (default 0; negative counts from the end).
    force_channel : int, optional
        Index of the hammer (force) channel, returned as ``Recording.force``.
    fs_hz : float, optional
        Expected sampling rate, Hz; a mismatch with the header is an error.

    Returns
    -------
    Recording
        Samples in ``"FS"`` (fraction of full scale); a lossy file has a quality flag.

    Raises
    ------
    SignalError
        Unreadable file, bad channel, sampling-rate mismatch, or unusable samples.
    """
    from estimator.signal.recording import channel_pair, check_fs_agrees, make_recording

    path = Path(path)
    with open_audio(path) as f:
        info = AudioInfo(fs_hz=float(f.samplerate), n_frames=int(f.frames),
                         n_channels=int(f.channels), format=str(f.format),
                         subtype=str(f.subtype))
        # Channels the caller named are checked before reading; otherwise the samples tell.
        named = channel is not None or force_channel is not None
        pair = channel_pair(path, channel, force_channel, info.n_channels) if named else None
        try:
            data = f.read(dtype="float64", always_2d=True)
        except RuntimeError as exc:
            raise SignalError(f"{path}: corrupt or truncated {info.format} file ({exc})") from None
    ch, fch = pair or channel_pair(path, channel, force_channel, info.n_channels, frames=data)
    check_fs_agrees(path, info.fs_hz, fs_hz, f"in the {info.format} header")
    flags = quality_flags_of(info)
    for flag in flags:
        logger.warning("%s: %s", path, flag)
    return make_recording(path, np.ascontiguousarray(data[:, ch]), info.fs_hz, unit="FS",
                          channel=ch,
                          force=None if fch is None else np.ascontiguousarray(data[:, fch]),
                          full_scale=1.0, pcm_bits=pcm_bits_of(info), flags=flags)
