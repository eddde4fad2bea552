"""Hit segmentation: find each tap in a recording and cut out its free decay.

A hit is detected where the smoothed envelope of the response (or of the ``force`` channel,
when one is given) rises above ``threshold_db`` over the noise measured before the first
trigger. That pre-trigger noise is kept: its mean is the DC offset removed from every segment
and its standard deviation is the noise level the identification's uncertainties use.

Each segment starts at the impact (the first sample clearly above the noise, or the end of the
force pulse) and runs for ``decay_time_constants`` decay time constants, estimated from the
envelope, or until the next hit or the end of the record. Stopping where the envelope meets the
noise floor would throw away much of the information at low SNR (the frequency information is
weighted by t^2), so the segment deliberately runs past it.

A *double hit* (a rebound of the hammer within ``double_hit_window_s`` of the impact) shows as a
second force pulse or as a re-growth of the envelope by ``regrowth_db``. It is flagged and the
segment starts after the rebound, where the response is again a free decay.

Structured noise (:mod:`estimator.signal.noise`): a mains hum (50/60 Hz and harmonics) is
estimated over the whole record and subtracted first, so that its beats do not pose as hits;
the fit's noise std is then measured on the pre-trigger with every hum line projected out.
Coloured noise (spectral flatness under :data:`WHITE_NOISE_FLATNESS`, e.g. 1/f) is whitened for
the hit detector only (AR model fitted to the quiet pieces), so that its slow wander does not
pose as many short hits, and :meth:`HitSegmentation.band_noise_std` gives the in-band level.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from estimator.constants import BAND_FLOOR_HZ, BAND_TOP_FRACTION_OF_FS, CLIP_COUNT, MAD_TO_STD
from estimator.exceptions import SignalError
from estimator.signal.noise import MainsHum, find_mains_hum, in_band_noise_std, whitening_filter
from estimator.validation import as_finite_array, as_float, as_nonnegative, as_positive

__all__ = ["WHITE_NOISE_FLATNESS", "HitSegment", "HitSegmentation", "noise_flatness",
           "segment_hits"]

logger = logging.getLogger(__name__)

_MIN_SEGMENT_SAMPLES = 32
_MIN_PRE_TRIGGER_SAMPLES = 64

#: A clipped hit whose ring after its last clipped sample peaks less than this over the noise
#: std is rejected, dB: the identification's stds stop being honest near 10 dB of peak SNR
#: (docs/frontend.md, low-SNR Monte Carlo).
MIN_UNCLIPPED_SNR_DB = 20.0

#: Noise whose spectral flatness (:func:`noise_flatness`) is below this is not white: a warning
#: says so (white noise scores >= 0.85 on 768 samples in 200 seeded trials, pink noise
#: <= 0.62, a hum 30x the noise 0.03).
WHITE_NOISE_FLATNESS = 0.75


@dataclass(frozen=True)
class HitSegment:
    """One tap's free decay.

    Attributes
    ----------
    start_index, stop_index : int
        Sample range ``[start, stop)`` of the free decay in the original record.
    samples : ndarray
        The decay with the DC offset removed, signal units.
    fs_hz : float
        Sampling rate, Hz.
    noise_std : float
        Noise standard deviation (from the pre-trigger), signal units.
    peak_amplitude : float
        Largest absolute sample of the decay, signal units.
    decay_time_s : float
        Envelope decay time constant estimated during segmentation (rough), s.
    double_hit : bool
        True when a rebound was detected (the segment then starts after it).
    clipped : bool
        True when ``CLIP_COUNT`` or more samples of the record sit at a rail (its largest or
        smallest value) and some lie in this hit, or the caller said so.
    impact_index : int
        Sample of the impact; ``start_index`` is later when the start of the ring is clipped.
    clipped_samples : int
        Samples skipped from the impact to just after the last clipped sample (0: none).
    """

    start_index: int
    stop_index: int
    samples: np.ndarray
    fs_hz: float
    noise_std: float
    peak_amplitude: float
    decay_time_s: float
    double_hit: bool = False
    clipped: bool = False
    impact_index: int = -1
    clipped_samples: int = 0

    @property
    def duration_s(self) -> float:
        """Length of the segment, s."""
        return (self.stop_index - self.start_index) / self.fs_hz

    @property
    def snr_db(self) -> float:
        """Peak amplitude over noise std, dB."""
        return float(20 * np.log10(self.peak_amplitude / self.noise_std))


@dataclass(frozen=True)
class HitSegmentation:
    """All hits of one recording.

    Attributes
    ----------
    segments : tuple of HitSegment
        The hits in time order.
    noise_std : float
        Noise std of the pre-trigger, signal units.
    dc_offset : float
        DC offset removed from the segments (pre-trigger mean), signal units.
    pre_trigger_noise : ndarray
        The pre-trigger samples (DC removed) the noise level was measured on.
    double_hits : int
        Number of hits flagged as double hits.
    fs_hz : float
        Sampling rate, Hz.
    warnings : tuple of str
        Quality notes (short pre-trigger, clipping, double hits, rejected hits).
    rejected : tuple of str
        One message per hit that could not be used (names the hit and why).
    noise_source : str
        Where the noise level was measured (the pre-trigger, or the record's tail).
    noise_flatness : float
        Spectral flatness of that noise (1 = white; NaN when too short to judge).
    hum : MainsHum or None
        The mains hum subtracted from the record before segmentation (None: none found).
    noise_is_white : bool
        False when the noise was found coloured: the band fits then use
        :meth:`band_noise_std`, the in-band level, instead of ``noise_std``.
    noise_segment : int or None
        Welch segment length for ``pre_trigger_noise`` when it is quiet pieces back to back.
    """

    segments: tuple[HitSegment, ...]
    noise_std: float
    dc_offset: float
    pre_trigger_noise: np.ndarray
    double_hits: int
    fs_hz: float
    warnings: tuple[str, ...] = field(default_factory=tuple)
    rejected: tuple[str, ...] = field(default_factory=tuple)
    noise_source: str = "pre-trigger"
    noise_flatness: float = math.nan
    hum: MainsHum | None = None
    noise_is_white: bool = True
    noise_segment: int | None = None

    def band_noise_std(self, frequency_hz: float, half_band_hz: float = 0.0) -> float:
        """Std of the white noise that has the record's noise PSD around ``frequency_hz``.

        Parameters
        ----------
        frequency_hz : float
            Centre of the band, Hz.
        half_band_hz : float
            Half-width over which the PSD is averaged, Hz.

        Returns
        -------
        float
            ``noise_std`` when the noise is white; otherwise the in-band level
            (:func:`estimator.signal.noise.in_band_noise_std`), signal units.
        """
        if self.noise_is_white or self.pre_trigger_noise.size < 256:
            return self.noise_std
        return in_band_noise_std(self.pre_trigger_noise, self.fs_hz, frequency_hz,
                                 half_band_hz, segment=self.noise_segment)

    def __len__(self) -> int:
        """Number of hits kept."""
        return len(self.segments)

    def __iter__(self):
        """The hit segments in time order."""
        return iter(self.segments)

    def __getitem__(self, i):
        """Hit segment ``i``."""
        return self.segments[i]

    def to_pandas(self):
        """Return one row per hit (start/stop in samples and seconds, SNR, flags).

        Returns
        -------
        pandas.DataFrame
            Columns ``start_index``, ``stop_index`` (samples), ``start_s``, ``duration_s``,
            ``decay_time_s`` (s), ``peak_amplitude``, ``noise_std`` (signal units),
            ``snr_db`` (dB), ``double_hit``, ``clipped`` (bool) and ``clipped_samples``.
        """
        import pandas as pd

        return pd.DataFrame([{
            "start_index": s.start_index,
            "stop_index": s.stop_index,
            "start_s": s.start_index / s.fs_hz,
            "duration_s": s.duration_s,
            "peak_amplitude": s.peak_amplitude,
            "noise_std": s.noise_std,
            "snr_db": s.snr_db,
            "decay_time_s": s.decay_time_s,
            "double_hit": s.double_hit,
            "clipped": s.clipped,
            "clipped_samples": s.clipped_samples,
        } for s in self.segments])


def _envelopes(x: np.ndarray, block: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Causal moving RMS and causal running max of |x| over ``window``, one per block.

    Causal, so nothing rises before the impact (a Hilbert envelope would ring ahead of it);
    the window should span a period of the lowest mode so the max does not ripple.
    """
    c = np.concatenate([[0.0], np.cumsum(x * x)])
    ends = np.arange(block, x.size + 1, block)
    begins = np.maximum(0, ends - window)
    rms = np.sqrt(np.maximum(c[ends] - c[begins], 0.0) / (ends - begins))
    nb = ends.size
    bmax = np.max(np.abs(x[: nb * block]).reshape(nb, block), axis=1)
    k = max(1, window // block)
    pad = np.concatenate([np.zeros(k - 1), bmax])
    runmax = np.lib.stride_tricks.sliding_window_view(pad, k).max(axis=1)
    return rms, runmax


#: A slow baseline whose peak-to-peak exceeds this many noise stds is a drift and is removed
#: before the hits are found.
DRIFT_NOISE_RATIO = 10.0
#: ... and this fraction of the record's peak.
DRIFT_PEAK_FRACTION = 0.03
#: Cut of the drift (a slow baseline: AC-coupling recovery, temperature), Hz. A tap's own
#: start leaks ~ (cut / f) of its peak below it: 0.1 % for a 1 Hz cut and an 800 Hz mode,
#: 5 % with 10 Hz, which posed as a drift.
DRIFT_CUTOFF_HZ = 1.0
_DRIFT_BLOCK_S = 0.005


@lru_cache(maxsize=8)
def _drift_sos(fs: float) -> np.ndarray:
    """Second-order Butterworth low-pass at DRIFT_CUTOFF_HZ (read-only)."""
    from scipy import signal as sps

    sos = sps.butter(2, DRIFT_CUTOFF_HZ, btype="lowpass", fs=fs, output="sos")
    sos.setflags(write=False)
    return sos


def _zero_phase_lowpass(sos: np.ndarray, y: np.ndarray, fs: float) -> np.ndarray:
    """Forward-backward ``sos`` low-pass of ``y``, each end extended by odd reflection.

    The reflection is about the end's least-squares line over 10 ms, not about the end
    sample (scipy's odd padding): a noisy first sample otherwise offsets the first tenth of
    a second by its noise, which rose like a hit at sample 0.
    """
    from scipy import signal as sps

    pad = min(y.size - 1, int(2 * fs / DRIFT_CUTOFF_HZ))   # two time constants and more
    w = int(min(y.size, max(8, 0.01 * fs)))
    u = np.arange(w, dtype=float)
    a0 = float(np.polyfit(u, y[:w], 1)[1])                  # line at the first sample
    a1 = float(np.polyval(np.polyfit(u, y[-w:], 1), w - 1))  # line at the last sample
    ext = np.concatenate([2 * a0 - y[pad:0:-1], y, 2 * a1 - y[-2:-pad - 2:-1]])
    return sps.sosfiltfilt(sos, ext, padtype=None)[pad:pad + y.size]


def _drift(x: np.ndarray, fs: float) -> np.ndarray | None:
    """The slow drift of ``x`` (its part below ``DRIFT_CUTOFF_HZ``, DC excluded), or None.

    None unless its peak-to-peak exceeds :data:`DRIFT_NOISE_RATIO` times the noise std
    (robust estimate from first differences) and :data:`DRIFT_PEAK_FRACTION` of the record's
    peak, so that ordinary records are left as they are. Worked out on 5 ms block means
    (a 1 Hz low-pass needs no more) and interpolated back: memory and time stay small for
    records read whole.
    """
    if x.size < 64:
        return None
    med = float(np.median(x))
    blk = max(1, int(round(_DRIFT_BLOCK_S * fs)))
    nb = x.size // blk
    if nb < 16:
        return None
    means = x[:nb * blk].reshape(nb, blk).mean(axis=1) - med
    fs_b = fs / blk
    sos = np.array(_drift_sos(float(fs_b)))
    slow_b = _zero_phase_lowpass(sos, means, fs_b)
    # Twicing (Tukey): the low-pass of the residual too, so that the drift's curvature, which
    # the 1 Hz low-pass leaves at ~2 % (a ramp of 10 noise stds over the 1 s drift case), is
    # removed to ~0.04 %.
    slow_b += _zero_phase_lowpass(sos, means - slow_b, fs_b)
    head = x[:min(x.size, 1 << 22)]
    d = np.diff(head)
    sigma = float(np.median(np.abs(d - np.median(d)))) * MAD_TO_STD / math.sqrt(2.0)
    peak = max(float(np.max(x)) - med, med - float(np.min(x)))
    # A tap's own start leaks a little of its peak below the cut: that is no drift.
    if sigma <= 0 or np.ptp(slow_b) <= max(DRIFT_NOISE_RATIO * sigma, DRIFT_PEAK_FRACTION * peak):
        return None
    centres = (np.arange(nb) + 0.5) * blk - 0.5
    return np.interp(np.arange(x.size, dtype=float), centres, slow_b)


def _moving_std(x: np.ndarray, block: int, window: int) -> np.ndarray:
    """Causal moving std (each window's mean removed) over ``window``, one per block."""
    c2 = np.concatenate([[0.0], np.cumsum(x * x)])
    c1 = np.concatenate([[0.0], np.cumsum(x)])
    ends = np.arange(block, x.size + 1, block)
    begins = np.maximum(0, ends - window)
    n = ends - begins
    mean = (c1[ends] - c1[begins]) / n
    return np.sqrt(np.maximum((c2[ends] - c2[begins]) / n - mean * mean, 0.0))


def _aic_pick(x: np.ndarray) -> int:
    """Onset by the AIC picker: the split that best separates two variances."""
    n = x.size
    if n < 8:
        return 0
    c1 = np.cumsum(x * x)
    k = np.arange(1, n - 1)
    v1 = c1[k - 1] / k
    v2 = (c1[-1] - c1[k - 1]) / (n - k)
    aic = k * np.log(v1 + 1e-300) + (n - k) * np.log(v2 + 1e-300)
    return int(k[np.argmin(aic)])


#: Look-back for a doublet's previous beat peak, s: beats faster than 10 Hz (those that can
#: grow the running max by ``regrowth_db`` within the 4 ms envelope window).
_BEAT_LOOKBACK_S = 0.1


def _onsets(rms: np.ndarray, runmax: np.ndarray, threshold: float, regrowth: float,
            settle: int, beat_blocks: int = 0) -> list[tuple[int, bool]]:
    """Blocks where a new impact starts: (block, is_regrowth).

    An impact is an upward crossing of ``threshold`` by the moving RMS, or -- while above it --
    a re-growth of the running max by the factor ``regrowth`` over its minimum of the last
    ``settle`` blocks (counted ``settle`` blocks after the last impact). A re-growth whose
    peak stays at or under the highest running max of the ``beat_blocks`` blocks before it
    (since the last impact) is the beat of a doublet, not an impact: a beat's peaks decay,
    while an impact adds to the ring (0: no such test).
    """
    out: list[tuple[int, bool]] = []
    last = 0  # block of the last impact
    above = False
    armed_at = None  # first block after the impact's own rise
    flat = 0  # consecutive blocks without a rise of the running max
    # Plain lists: this loop reads single elements, where numpy scalars are ~10x slower.
    # Running min of the last ``settle`` blocks before each block (the usual regrowth base).
    rmin = np.full(runmax.size, np.inf)
    if settle >= 1 and runmax.size > settle:
        rmin[settle:] = np.lib.stride_tricks.sliding_window_view(runmax, settle)[:-1].min(axis=1)
    rms, runmax, rmin = rms.tolist(), runmax.tolist(), rmin.tolist()
    for i in range(len(rms)):
        if not above:
            if rms[i] > threshold:
                out.append((i, False))
                above, armed_at, flat, last = True, None, 0, i
            continue
        if rms[i] < threshold / 2:
            # Hysteresis: re-arm only near the noise, not while a decay wobbles at threshold.
            above = False
            continue
        if armed_at is None:
            # The envelope still rises through the hammer pulse and while the modes add up:
            # that is the same impact. Regrowth counts only once the running max has stopped
            # rising for half a window.
            flat = flat + 1 if runmax[i] <= runmax[i - 1] else 0
            if flat >= max(2, settle // 2):
                armed_at = i
            continue
        lo = max(armed_at, i - settle)
        if i - lo < 1:
            continue
        # A sharp rise (within ``settle`` blocks) after the rise of the impact: a new impact,
        # not the slow beat of a doublet.
        base = rmin[i] if lo == i - settle else min(runmax[lo:i])
        if runmax[i] > regrowth * base and rms[i] > 2 * threshold:
            if beat_blocks and _is_beat(runmax, i, max(last, i - beat_blocks)):
                armed_at, flat = None, 0  # re-arm after this beat's rise
                continue
            out.append((i, True))
            armed_at, flat, last = None, 0, i
    return out


def _is_beat(runmax: list, i: int, since: int) -> bool:
    """True when the rise of the running max at block ``i`` peaks no higher than before it.

    The peaks of two beating modes of one impact fall with their decay (a 1 % split of a
    3 kHz, zeta 1.27e-4 mode beats every 33 ms between 1.6 and 0.4: each rise out of a trough
    grew the running max by 4.8 dB within 4 ms and cut the decay into 26 hits of 62 ms).
    """
    j = i
    while j + 1 < len(runmax) and runmax[j + 1] >= runmax[j]:
        j += 1  # the peak of this rise
    return runmax[j] <= max(runmax[since:i])


def segment_hits(signal, fs_hz, *, force=None, threshold_db: float = 6.0,
                 min_separation_s: float = 0.05, double_hit_window_s: float = 0.02,
                 regrowth_db: float = 3.0, decay_time_constants: float = 8.0,
                 envelope_window_s: float = 4e-3, clipped: bool | None = None,
                 min_unclipped_snr_db: float = MIN_UNCLIPPED_SNR_DB,
                 remove_hum: bool = True, hum: MainsHum | None = None) -> HitSegmentation:
    """Find the hits in a tap-test recording and return their DC-free decays.

    Parameters
    ----------
    signal : array_like
        Response samples (acceleration, sound pressure...), signal units, 1-D.
    fs_hz : float
        Sampling rate, Hz.
    force : array_like, optional
        Hammer force channel, same length as ``signal`` (any unit). When given, hits and
        rebounds are found from its pulses and each segment starts at the end of the pulse.
    threshold_db : float
        Trigger level of the moving-RMS envelope over the pre-trigger noise RMS, dB.
    min_separation_s : float
        Minimum time between two separate hits, s. A re-growth of the envelope within
        ``double_hit_window_s`` of an impact is a rebound (double hit); one between that and
        ``min_separation_s`` is ignored; a later one starts a new hit.
    double_hit_window_s : float
        A second impact within this time of the first is a double hit, s.
    regrowth_db : float
        Re-growth of the running-max envelope over its minimum that counts as an impact, dB.
    decay_time_constants : float
        Segment length in envelope decay time constants (capped by the next hit and the end of
        the record), dimensionless.
    envelope_window_s : float
        Window of the causal envelopes, s; should span one period of the lowest mode
        (4 ms covers modes above 250 Hz).
    clipped : bool, optional
        Clipping flag from the reader. None: detect it (``CLIP_COUNT`` or more samples at the
        record's largest or smallest value, the converter's rails). False: never treat a hit
        as clipped.
    min_unclipped_snr_db : float
        A clipped hit whose ring after the last clipped sample peaks less than this over the
        noise std is rejected (listed in ``HitSegmentation.rejected``), dB.
    remove_hum : bool
        Look for a mains hum (:func:`estimator.signal.noise.find_mains_hum`) and subtract it
        before segmentation (the segments are then hum-free).
    hum : MainsHum, optional
        A hum already estimated (e.g. on the record with its identified modes subtracted,
        see :func:`estimator.signal.modal.identify`), used instead of searching for one.

    Returns
    -------
    HitSegmentation
        A clipped hit's segment starts after its last clipped sample
        (``HitSegment.impact_index`` keeps the impact).

    Raises
    ------
    SignalError
        If the signal is not a finite 1-D array, is too short, holds no hit, or every hit
        was rejected (the message names each hit and why).
    """
    p = _settings(signal, fs_hz, force, threshold_db, min_separation_s, double_hit_window_s,
                  regrowth_db, decay_time_constants, envelope_window_s, min_unclipped_snr_db)
    notes: list[str] = []
    rails = _rails(p.x) if clipped is not False else None  # on the record as recorded
    p, hum = _without_hum_and_drift(p, hum, remove_hum, notes)
    p, hum, level, flat0 = _noise_and_colour(p, hum, notes)
    segment = level.piece
    hits = _hit_onsets(p, level, rails)
    segments, rejected, n_double = _cut_segments(hits, p, level, rails, clipped, notes)
    flatness = flat0 if np.isfinite(flat0) else _pieces_flatness(level, p)
    if flatness < WHITE_NOISE_FLATNESS and hum is None and p.detector is None:
        notes.append(f"the noise is not white (spectral flatness {flatness:.2f} < "
                     f"{WHITE_NOISE_FLATNESS:g}: mains hum, 1/f noise or another structure): "
                     "hits may be split and the stds, which assume white noise, may be far "
                     "too small")
    for note in notes:
        logger.warning(note)
    if not segments:
        raise SignalError("; ".join(rejected))
    return HitSegmentation(segments=tuple(segments), noise_std=level.noise_std,
                           dc_offset=level.dc, pre_trigger_noise=level.pre,
                           double_hits=int(n_double), fs_hz=p.fs, warnings=tuple(notes),
                           rejected=tuple(rejected), noise_source=level.source,
                           noise_flatness=flatness, hum=hum,
                           noise_is_white=p.detector is None, noise_segment=segment)


def _trigger(p: _Settings) -> np.ndarray:
    """The channel the hits are found on: the force channel when given, else the response."""
    return p.x if p.force is None else p.force


def _without_hum_and_drift(p: _Settings, hum, remove_hum: bool, notes: list[str]):
    """Subtract the mains hum (given, or searched for) and a slow DC drift: (settings, hum)."""
    if hum is None:
        hum = find_mains_hum(p.x, p.fs) if remove_hum else None
    if hum is not None:
        p = replace(p, x=p.x - hum.waveform(p.x.size, p.fs), raw=p.x)
        notes.append(f"{hum.describe()}: subtracted before the hits are found; the lines "
                     "inside a mode's band are fitted with it")
    drift = _drift(p.x, p.fs)
    if drift is not None:
        # A DC drift grows the envelope as a new impact would (one tap was cut into three
        # hits, each with a short segment's std) and poses as coloured noise: it is removed
        # (its zero-phase low-pass, the DC offset kept).
        p = replace(p, x=p.x - drift)
        notes.append(f"a DC drift of {np.ptp(drift):.3g} over the record: removed (its part "
                     f"below {DRIFT_CUTOFF_HZ:g} Hz) before the hits are found")
    return p, hum


def _level_without_lines(level: _NoiseLevel, hum: MainsHum, fs: float) -> _NoiseLevel:
    """The noise level with the hum's lines projected out of the pre-trigger."""
    lines = hum.all_lines_hz(hum.frequencies_hz.max() + 1.0)
    return replace(level, noise_std=_std_without_lines(level.pre, fs, lines),
                   pre=_without_lines(level.pre, fs, lines))


def _hum_aware_level(p: _Settings, hum):
    """Noise level, with the hum's lines checked on and removed from the pre-trigger.

    Returns (settings, hum, level, notes of the level pass).
    """
    first_notes: list[str] = []
    level = _noise_level(p.x, _trigger(p), p, first_notes)
    if hum is not None and level.piece is None:
        # A bolt mode on a harmonic leaks into the whole-record estimate of that line: check
        # each line on the pre-trigger (no mode there) and take that estimate where they differ.
        fixed = _hum_checked_on_pretrigger(p.raw, hum, level.pre.size, p.fs)
        if fixed is not hum:
            hum = fixed
            p = replace(p, x=p.raw - hum.waveform(p.raw.size, p.fs))
            first_notes = []
            level = _noise_level(p.x, _trigger(p), p, first_notes)
    if hum is not None and level.piece is None:
        level = _level_without_lines(level, hum, p.fs)
    return p, hum, level, first_notes


def _noise_and_colour(p: _Settings, hum, notes: list[str]):
    """Noise level and spectral flatness; whitened detector for coloured noise.

    Returns (settings, hum, level, flatness); ``settings.detector`` is set when the noise
    is coloured.
    """
    p, hum, level, first_notes = _hum_aware_level(p, hum)
    # The noise's colour: from the pre-trigger, or (too short, or none) from the record's
    # quietest windows, each with its own mean removed (a drift is not colour).
    colour_from = level if level.piece is None else None
    flat0 = noise_flatness(level.pre, p.fs) if colour_from is not None else math.nan
    if not np.isfinite(flat0) and level.piece is None:
        # (Not for a record that starts with its hit: its quietest windows may be the ring.)
        colour_from = _quiet_level(p.x, p)
        flat0 = _pieces_flatness(colour_from, p)
    if p.force is None and flat0 < WHITE_NOISE_FLATNESS:
        # Coloured noise: find the hits on the record whitened by an AR model of its quiet
        # pieces (the 1/f wander would pose as many short hits); cut and fit the record itself.
        p, level = _whitened(p, hum, level, colour_from, notes)
        notes.append(f"the noise is coloured (spectral flatness {flat0:.2f}): hits found on "
                     "the whitened record, each band's noise level measured in the band")
    else:
        notes.extend(first_notes)
    return p, hum, level, flat0


def _whitened(p: _Settings, hum, level: _NoiseLevel, colour_from, notes: list[str]):
    """Settings with the whitened detector, and the noise level measured on it."""
    a = whitening_filter(_noise_pieces(colour_from))
    from scipy import signal as sps

    p = replace(p, detector=sps.lfilter(a, [1.0], p.x - level.dc))
    hum_std = level.noise_std
    level = _noise_level(p.x, p.detector, p, notes)
    if hum is not None and level.piece is None:
        level = _level_without_lines(level, hum, p.fs)
    elif hum is not None:
        level = replace(level, noise_std=hum_std)
    return p, level


def _hit_onsets(p: _Settings, level: _NoiseLevel, rails) -> list[list[int]]:
    """The impacts' onset blocks, grouped into hits (SignalError when there is none)."""
    rms, runmax = _envelopes(level.trig_d, p.block, p.window)
    onsets = _onsets(rms, runmax, p.thr * level.trig_noise, p.regrow,
                     settle=max(1, p.window // p.block),
                     # A hammer's pulses do not beat: the test is for the response only.
                     beat_blocks=(0 if p.force is not None
                                  else int(round(_BEAT_LOOKBACK_S * p.fs / p.block))))
    if onsets and p.force is None and p.detector is None:
        onsets = _with_restrikes(onsets, p.x, p, rails)
    if not onsets and level.starts_at_zero:
        onsets = [(0, False)]
    if not onsets:
        raise SignalError(f"no hit found: the envelope never exceeds {p.threshold_db:g} dB "
                          "over the pre-trigger noise")
    return _group_onsets(onsets, int(np.ceil(p.dh_win * p.fs / p.block)),
                         max(1, int(round(p.min_sep * p.fs / p.block))))


def _cut_segments(hits, p: _Settings, level: _NoiseLevel, rails, clipped, notes: list[str]):
    """Cut every hit's decay: (segments, rejection messages, number of double hits)."""
    segments, rejected = [], []
    n_double = 0
    for k, group in enumerate(hits):
        next_onset = hits[k + 1][0] if k + 1 < len(hits) else None
        seg, problem = _cut_segment(k, group, next_onset, p, level, rails, clipped, notes)
        n_double += len(group) > 1
        if problem:
            rejected.append(problem)
            notes.append(problem)
        else:
            segments.append(seg)
    return segments, rejected, n_double


def _noise_pieces(level) -> list[np.ndarray]:
    """The noise samples as contiguous pieces (one pre-trigger, or the tail's blocks)."""
    if level.piece is None:
        return [level.pre]
    k = level.piece
    return [level.pre[i:i + k] for i in range(0, level.pre.size - k + 1, k)]


def _pieces_flatness(level, p) -> float:
    """Spectral flatness of the noise (pre-trigger, or averaged over the tail's blocks)."""
    if level.piece is None:
        return noise_flatness(level.pre, p.fs)
    pieces = _noise_pieces(level)
    if len(pieces) < 4:
        return math.nan
    # Periodograms (Hann, linear detrend) of the equal pieces in one vectorised pass; the
    # flatness is a ratio, so their scale does not matter.
    segs = np.stack(pieces)
    q, w = _detrend_window(segs.shape[1])
    spec = np.fft.rfft((segs - (segs @ q) @ q.T) * w, axis=1)
    psd = np.mean(spec.real**2 + spec.imag**2, axis=0)
    freqs = np.fft.rfftfreq(level.piece, 1 / p.fs)
    sel = (freqs >= BAND_FLOOR_HZ) & (freqs <= BAND_TOP_FRACTION_OF_FS * p.fs)
    psd = psd[sel]
    if psd.size < 4 or not np.all(psd > 0):
        return math.nan
    return float(np.exp(np.mean(np.log(psd))) / np.mean(psd))


#: A hum line whose pre-trigger estimate differs from the whole-record one by more than this
#: many of its standard errors takes the pre-trigger estimate.
_HUM_LEAK_SIGMAS = 5.0


def _hum_checked_on_pretrigger(raw: np.ndarray, hum: MainsHum, n_pre: int,
                               fs: float) -> MainsHum:
    """The hum with lines re-estimated on the pre-trigger where the record's estimate leaked."""
    from estimator.signal.crb import line_basis  # noqa: F401  (same basis convention)

    f = hum.frequencies_hz
    n_cols = 2 * f.size + 2
    if n_pre < 4 * n_cols or n_pre < 1.5 * fs / hum.fundamental_hz:
        return hum
    t = np.arange(n_pre) / fs
    arg = 2 * np.pi * np.outer(t, f)
    X = np.hstack([np.cos(arg), -np.sin(arg), np.ones((n_pre, 1)), t[:, None]])
    y = raw[:n_pre]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ coef
    s2 = float(r @ r) / max(1, n_pre - n_cols)
    cov = s2 * np.linalg.pinv(X.T @ X)
    se = np.sqrt(np.diag(cov)[:f.size] + np.diag(cov)[f.size:2 * f.size])
    c_pre = coef[:f.size] + 1j * coef[f.size:2 * f.size]
    c_rec = hum.amplitudes * np.exp(1j * hum.phases_rad)
    leak = np.abs(c_pre - c_rec) > _HUM_LEAK_SIGMAS * se
    if not np.any(leak):
        return hum
    logger.info("hum lines re-estimated on the pre-trigger (leak of a mode): %s Hz",
                np.round(f[leak], 1).tolist())
    c = np.where(leak, c_pre, c_rec)
    return replace(hum, amplitudes=np.abs(c), phases_rad=np.angle(c))


def _quiet_level(x, p):
    """A stand-in noise level made of the record's quietest envelope windows (pieces)."""
    # Local std (each window's own mean removed): a drift does not make a window look loud.
    xc = x - np.median(x)
    c1, c2 = np.concatenate([[0.0], np.cumsum(xc)]), np.concatenate([[0.0], np.cumsum(xc * xc)])
    ends = np.arange(p.window, x.size + 1, p.block)
    m1 = (c1[ends] - c1[ends - p.window]) / p.window
    rms0 = np.sqrt(np.maximum((c2[ends] - c2[ends - p.window]) / p.window - m1 * m1, 0.0))
    quiet_n = max(3, rms0.size // 20)
    # Windows that do not overlap: every (window // block)-th of the quietest blocks.
    quiet = np.sort(np.argsort(rms0)[:quiet_n])
    keep, last = [], -10**9
    for i in quiet:
        if (i - last) * p.block >= p.window:
            keep.append(i)
            last = i
    pre = np.concatenate([x[i * p.block:i * p.block + p.window] for i in keep]
                         ) if keep else x[:0]
    return _NoiseLevel(dc=0.0, pre=pre - np.median(x), noise_std=0.0, trig_d=x, trig_noise=0.0,
                       source="quiet windows", starts_at_zero=False, piece=p.window)


def _without_lines(pre: np.ndarray, fs: float, lines_hz) -> np.ndarray:
    """A pre-trigger with a constant and the hum's lines projected out."""
    from estimator.signal.crb import line_basis

    lines = np.asarray(lines_hz, float)
    if pre.size < 4 * (2 * lines.size + 1):
        return pre
    q = np.hstack([np.full((pre.size, 1), 1 / math.sqrt(pre.size)),
                   line_basis(pre.size, fs, lines)])
    q, _ = np.linalg.qr(q)
    return pre - q @ (q.T @ pre)


def _std_without_lines(pre: np.ndarray, fs: float, lines_hz) -> float:
    """Noise std of a pre-trigger with the hum's lines projected out (dof-corrected).

    What the whole-record hum fit leaves under a bolt mode sitting on a harmonic is not noise
    the band fit sees (it fits those lines), so it must not inflate the noise std.
    """
    from estimator.signal.crb import line_basis

    lines = np.asarray(lines_hz, float)
    n_cols = 2 * lines.size + 1
    if pre.size < 4 * n_cols:
        return float(np.std(pre))
    q = np.hstack([np.full((pre.size, 1), 1 / math.sqrt(pre.size)),
                   line_basis(pre.size, fs, lines)])
    q, _ = np.linalg.qr(q)
    r = pre - q @ (q.T @ pre)
    return float(np.sqrt(r @ r / (pre.size - q.shape[1])))


@dataclass(frozen=True)
class _Settings:
    """Validated arguments of :func:`segment_hits`."""

    x: np.ndarray
    force: np.ndarray | None
    fs: float
    thr: float
    threshold_db: float
    min_sep: float
    dh_win: float
    regrow: float
    n_tau: float
    window: int
    block: int
    min_unclipped: float
    detector: np.ndarray | None = None
    raw: np.ndarray | None = None


@lru_cache(maxsize=8)
def _detrend_window(nper: int) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal (constant, ramp) basis and Hann window of ``nper`` samples (read-only)."""
    q, _ = np.linalg.qr(np.stack([np.ones(nper), np.arange(nper, dtype=float)], axis=1))
    w = np.hanning(nper + 1)[:-1]   # periodic Hann, as scipy.signal.welch
    q.setflags(write=False)
    w.setflags(write=False)
    return q, w


def _welch_linear_detrend(v: np.ndarray, fs: float, nper: int):
    """Welch PSD shape (Hann, half overlap, linear detrend per segment), unnormalised.

    Proportional to ``scipy.signal.welch(v, fs, nperseg=nper, detrend="linear")`` away from
    0 Hz and Nyquist, in one vectorised pass (scipy detrends segment by segment).
    """
    segs = np.lib.stride_tricks.sliding_window_view(v, nper)[::nper // 2]
    q, w = _detrend_window(nper)
    segs = segs - (segs @ q) @ q.T
    spec = np.fft.rfft(segs * w, axis=1)
    return np.fft.rfftfreq(nper, 1 / fs), np.mean(spec.real**2 + spec.imag**2, axis=0)


def noise_flatness(noise, fs_hz: float) -> float:
    """Spectral flatness of noise samples: 1 for white noise, near 0 for hum or 1/f noise.

    Parameters
    ----------
    noise : array_like
        Noise samples (a pre-trigger or a quiet tail), signal units.
    fs_hz : float
        Sampling rate, Hz.

    Returns
    -------
    float
        Geometric over arithmetic mean of the Welch PSD (256-sample segments, each
        detrended: a slow drift is not structure the fit suffers from) between
        ``BAND_FLOOR_HZ`` and ``BAND_TOP_FRACTION_OF_FS * fs_hz``, dimensionless; NaN for fewer
        than 768 samples (too few segments to tell).
    """
    v = np.asarray(noise, dtype=np.float64)
    if v.size < 768:
        return math.nan
    freqs, psd = _welch_linear_detrend(v, fs_hz, 256)
    sel = (freqs >= BAND_FLOOR_HZ) & (freqs <= BAND_TOP_FRACTION_OF_FS * fs_hz)
    psd = psd[sel]
    if psd.size < 4 or not np.all(psd > 0):
        return math.nan
    return float(np.exp(np.mean(np.log(psd))) / np.mean(psd))


def _settings(signal, fs_hz, force, threshold_db, min_separation_s, double_hit_window_s,
              regrowth_db, decay_time_constants, envelope_window_s, min_unclipped_snr_db
              ) -> _Settings:
    """Validate the arguments of :func:`segment_hits` (SignalError naming the argument)."""
    x = as_finite_array(signal, "signal", error=SignalError)
    if x.ndim != 1:
        raise SignalError(f"signal must be 1-D, got shape {x.shape}")
    fs = as_positive(fs_hz, "fs_hz", error=SignalError)
    thr_db = as_nonnegative(threshold_db, "threshold_db", error=SignalError)
    window = max(2, int(round(as_positive(envelope_window_s, "envelope_window_s",
                                          error=SignalError) * fs)))
    if x.size < 2 * window or x.size < 2 * _MIN_SEGMENT_SAMPLES:
        raise SignalError(f"signal is too short ({x.size} samples) to segment")
    f_chan = None
    if force is not None:
        f_chan = as_finite_array(force, "force", error=SignalError)
        if f_chan.shape != x.shape:
            raise SignalError(f"force must have the shape of signal {x.shape}, "
                              f"got {f_chan.shape}")
    return _Settings(
        x=x, force=f_chan, fs=fs, thr=10 ** (thr_db / 20), threshold_db=thr_db,
        min_sep=as_positive(min_separation_s, "min_separation_s", error=SignalError),
        dh_win=as_nonnegative(double_hit_window_s, "double_hit_window_s", error=SignalError),
        regrow=10 ** (as_positive(regrowth_db, "regrowth_db", error=SignalError) / 20),
        n_tau=as_positive(decay_time_constants, "decay_time_constants", error=SignalError),
        window=window, block=max(1, window // 8),
        min_unclipped=10 ** (as_float(min_unclipped_snr_db, "min_unclipped_snr_db",
                                      error=SignalError) / 20))


@dataclass(frozen=True)
class _NoiseLevel:
    """DC offset and noise level of a record, and where they were measured."""

    dc: float
    pre: np.ndarray
    noise_std: float
    trig_d: np.ndarray
    trig_noise: float
    source: str
    starts_at_zero: bool
    piece: int | None = None


def _noise_level(x, trig, p: _Settings, notes: list[str]) -> _NoiseLevel:
    """DC and noise std from the pre-trigger, or from the record's quiet tail without one."""
    block, window = p.block, p.window
    # First pass: the noise of the quietest blocks locates the first trigger.
    # Each window's own mean removed: the slow wander of 1/f noise (and a drift) made the
    # record's start look louder than its quietest windows, and a hit was found there.
    rms0 = _moving_std(trig - np.median(trig), block, window)
    quiet_n = max(3, rms0.size // 20)
    # After a hum subtraction, what the fit left under a mode sitting on a harmonic beats with
    # its tail: a few blocks there are quieter than the noise. A wider quiet share ignores them.
    noise0 = float(np.median(np.sort(rms0)[:quiet_n * (10 if p.raw is not None else 1)]))
    if noise0 == 0.0:
        noise0 = float(np.max(rms0)) * 1e-9
    if noise0 == 0.0:
        raise SignalError("no hit found: the signal is constant")
    first = np.flatnonzero(rms0 > p.thr * noise0)
    if first.size == 0 and p.raw is None:
        # A lightly damped mode rings through the whole record, so the quietest 5 % (50 ms of
        # a 1 s record) can reach past a short pre-trigger into the ring and hide the hit:
        # look again with the quietest 1 %.
        noise0 = float(np.median(np.sort(rms0)[:max(3, rms0.size // 100)])) or noise0
        first = np.flatnonzero(rms0 > p.thr * noise0)
    # A record that is loudest in its first envelope window starts with a hit (no
    # pre-trigger), even when its slow decay never falls threshold_db below its start.
    starts_at_zero = bool(int(np.argmax(rms0)) <= max(1, window // block) + 1)
    if first.size == 0 and not starts_at_zero:
        raise SignalError(f"no hit found: the envelope never exceeds {p.threshold_db:g} dB "
                          "over the noise, and the record does not start with a hit")
    first_block = int(first[0]) if first.size else 0
    # Second pass: DC and noise from the pre-trigger proper (ends a window before the trigger).
    pre_stop = max(0, (first_block + 1) * block - 2 * window)
    f_chan = p.force if p.force is not None else p.detector
    piece = None
    if pre_stop >= _MIN_PRE_TRIGGER_SAMPLES:
        source = f"pre-trigger (first {pre_stop / p.fs:.3g} s)"
        dc = float(np.mean(x[:pre_stop]))
        pre = x[:pre_stop] - dc
        trig_dc = float(np.mean(trig[:pre_stop]))
        trig_pre = trig[:pre_stop] - trig_dc
    else:
        # The quietest blocks of a record that starts with its hit are its tail.
        quiet = np.sort(np.argsort(rms0)[:quiet_n])
        t_from = (int(quiet[0]) + 1) * block / p.fs
        source = f"record's tail (quietest {quiet_n * block / p.fs:.3g} s, from {t_from:.3g} s)"
        notes.append(f"no pre-trigger (the first hit is at {first_block * block / p.fs:.4f} s): "
                     f"noise level and DC taken from the {source}; if the tail still rings, "
                     "the noise and the stds are overestimated")
        dc = float(np.median(x))
        pieces = [slice(max(0, (i + 1) * block - window), (i + 1) * block) for i in quiet]
        pre = np.concatenate([x[s] for s in pieces]) - dc
        piece = window
        trig_dc = float(np.median(trig))
        trig_pre = pre if f_chan is None else np.concatenate([trig[s] for s in pieces]) - trig_dc
    noise_std = float(np.std(pre))
    if noise_std == 0.0:
        noise_std = float(np.max(np.abs(x - dc))) * 1e-9 or 1e-300
        notes.append("pre-trigger noise is exactly zero")
    trig_d = x - dc if f_chan is None else trig - trig_dc
    trig_noise = noise_std if f_chan is None else (
        float(np.std(trig_pre)) or float(np.max(np.abs(trig_d))) * 1e-9)
    return _NoiseLevel(dc=dc, pre=pre, noise_std=noise_std, trig_d=trig_d,
                       trig_noise=trig_noise, source=source,
                       starts_at_zero=starts_at_zero and pre_stop < _MIN_PRE_TRIGGER_SAMPLES,
                       piece=piece)


def _with_restrikes(onsets, x, p: _Settings, rails):
    """The envelope's onsets plus the impacts it missed: spikes of the record's prediction
    error (:func:`estimator.signal.restrike.impulse_onsets`) after the first onset and at
    least ``min_separation_s`` from every onset. A weaker restrike during a strong ring can
    leave the running max under its earlier peak, where the envelope takes it for a doublet's
    beat (the shipped two-hit hammer sample read without its force channel was one 0.75 s
    hit, a phase jump inside, zeta 4x too high); the predictor tells them apart, as a beat
    is predicted and an impact is not. Response trigger on white noise only."""
    from estimator.signal.restrike import PREDICTOR_ORDER, impulse_onsets

    if x.size <= 4 * PREDICTOR_ORDER:
        return onsets
    # Clipped samples are no linear recursion: their error must not count.
    exclude = _at_rails(p.raw if p.raw is not None else x, rails)
    have = [b for b, _ in onsets]
    gap = max(1, int(round(p.min_sep * p.fs / p.block)))
    found = []
    for i in impulse_onsets(x, p.fs, exclude=exclude):
        b = int(i) // p.block
        if b > have[0] and all(abs(b - h) >= gap for h in have + found):
            found.append(b)
    if not found:
        return onsets
    # Each is identified as a hit of its own, as the envelope's are: information, no warning.
    logger.info("hit(s) at %s found as impacts in the response's prediction error (the "
                "envelope took them for a doublet's beat)",
                ", ".join(f"{b * p.block / p.fs:.3f} s" for b in found))
    return sorted(onsets + [(b, True) for b in found])


def _group_onsets(onsets, dh_blocks: int, min_gap: int) -> list[list[int]]:
    """Group onset blocks into hits: rebounds join their impact, near repeats are dropped."""
    hits: list[list[int]] = []
    for b, _regrowth in onsets:
        if hits and b - hits[-1][0] <= dh_blocks:
            hits[-1].append(b)
        elif hits and b - hits[-1][0] < min_gap:
            continue
        else:
            hits.append([b])
    return hits


def _impact_index(group, p: _Settings, level: _NoiseLevel) -> int:
    """Sample where the free decay of a hit starts (AIC pick, or end of the force pulse)."""
    block, window, n = p.block, p.window, p.x.size
    ob = group[-1]
    # The causal RMS crosses within one window after the impact: pick it in there.
    lo = max(0, (ob + 1) * block - window - 2 * block)
    if len(group) > 1:
        lo = max(lo, (group[-2] + 1) * block)
    hi = min(n, (ob + 2) * block + window // 2)
    if ob == 0 and len(group) == 1 and level.starts_at_zero:
        return 0
    if p.force is None:
        return lo + _aic_pick(level.trig_d[lo:hi])
    seg_f = np.abs(level.trig_d[lo:min(n, hi + int(0.01 * p.fs))])
    ipk = int(np.argmax(seg_f))
    # End of the force pulse: back under a tenth of its peak.
    below = np.flatnonzero(seg_f[ipk:] < max(0.1 * seg_f[ipk], 4 * level.trig_noise))
    return lo + ipk + (int(below[0]) if below.size else 0)


def _decay_time(xd, p: _Settings, noise_std: float) -> float:
    """Envelope decay time constant of a decay (log-envelope slope to the noise floor), s."""
    block, window = p.block, p.window
    eb, _ = _envelopes(xd, block, window) if xd.size >= block else (np.zeros(0), None)
    eb = eb[max(0, window // block - 1):]  # skip the filling window
    if eb.size < 3:
        return math.inf
    ipk = int(np.argmax(eb[: max(1, min(eb.size, 8))]))
    below = np.flatnonzero(eb[ipk:] < 2.0 * noise_std)
    n_use = int(below[0]) if below.size else eb.size - ipk
    if n_use < 3:
        # Under the noise from the start (a weak hit): the decay time is unknown, so the
        # segment runs to the next hit or the record's end, which keeps what information
        # there is (a 32 ms segment cost a 6 dB tap an order of magnitude in precision).
        return math.inf
    tt = np.arange(n_use) * block / p.fs
    slope = np.polyfit(tt, np.log(np.maximum(eb[ipk:ipk + n_use], 1e-300)), 1)[0]
    return -1.0 / slope if slope < 0 else math.inf


def _rails(x: np.ndarray) -> tuple[float | None, float | None]:
    """The converter's rails: the record's max and min when CLIP_COUNT samples sit there."""
    hi, lo = float(np.max(x)), float(np.min(x))
    tol = 1e-9 * max(hi - lo, 1e-300)
    top = hi if np.count_nonzero(x >= hi - tol) >= CLIP_COUNT else None
    bottom = lo if np.count_nonzero(x <= lo + tol) >= CLIP_COUNT else None
    return top, bottom


def _at_rails(raw: np.ndarray, rails) -> np.ndarray | None:
    """Mask of the samples of ``raw`` at a rail, or None without rails."""
    if rails is None or all(r is None for r in rails):
        return None
    top, bottom = rails
    at = np.zeros(raw.size, bool)
    tol = 1e-9 * max(abs(top or 0.0), abs(bottom or 0.0), 1e-300)
    if top is not None:
        at |= raw >= top - tol
    if bottom is not None:
        at |= raw <= bottom + tol
    return at


def _last_clipped(raw: np.ndarray, rails) -> int:
    """Index after the last sample of ``raw`` at a rail (0 when none is)."""
    at = _at_rails(raw, rails)
    idx = np.flatnonzero(at) if at is not None else np.array([], int)
    return int(idx[-1]) + 1 if idx.size else 0


def _cut_segment(k, group, next_onset, p: _Settings, level: _NoiseLevel, rails, clipped,
                 notes) -> tuple[HitSegment | None, str | None]:
    """Cut hit ``k``'s free decay: (segment, None), or (None, why it is rejected)."""
    block, window, fs, n = p.block, p.window, p.fs, p.x.size
    impact = _impact_index(group, p, level)
    next_start = (next_onset + 1) * block - window - 2 * block if next_onset is not None else n
    next_start = max(next_start, impact + 1)
    # Fit only the ring inside the converter's range: start after the last clipped sample.
    n_clip = _last_clipped((p.x if p.raw is None else p.raw)[impact:next_start], rails)
    start = impact + n_clip
    is_clipped = bool(clipped) if clipped is not None else n_clip > 0
    name = f"hit {k + 1} at {impact / fs:.4f} s"
    if start >= next_start - _MIN_SEGMENT_SAMPLES:
        return None, (f"{name} is clipped to its end ({n_clip} samples at full scale): "
                      "no unclipped ring left to fit")
    xd = p.x[start:next_start] - level.dc
    # The floor the envelope meets is the noise as recorded (hum residue included).
    tau = _decay_time(xd, p, max(level.noise_std, float(np.std(level.pre))))
    stop = next_start if not np.isfinite(tau) else min(
        next_start, start + max(_MIN_SEGMENT_SAMPLES, int(np.ceil(p.n_tau * tau * fs))))
    stop = min(stop, n)
    if stop - start < _MIN_SEGMENT_SAMPLES:
        raise SignalError(f"{name} is too short to analyse ({stop - start} samples)")
    seg = xd[: stop - start].copy()
    peak = float(np.max(np.abs(seg)))
    if n_clip:
        snr = 20 * np.log10(max(peak, 1e-300) / level.noise_std)
        if peak < p.min_unclipped * level.noise_std:
            return None, (f"{name} is clipped for {n_clip / fs:.3g} s and the ring left after "
                          f"it peaks {snr:.1f} dB over the noise (< "
                          f"{20 * np.log10(p.min_unclipped):.0f} dB): too little unclipped "
                          "ring to fit")
        notes.append(f"{name} is clipped for {n_clip / fs:.3g} s: the fit starts after the "
                     f"last clipped sample ({start / fs:.4f} s), and its stds count only the "
                     "unclipped ring")
    elif is_clipped:
        notes.append(f"{name} is clipped")
    if len(group) > 1:
        notes.append(f"{name} is a double hit; the segment starts after the rebound")
    return HitSegment(start_index=int(start), stop_index=int(stop), samples=seg, fs_hz=fs,
                      noise_std=level.noise_std, peak_amplitude=peak, decay_time_s=float(tau),
                      double_hit=len(group) > 1, clipped=is_clipped,
                      impact_index=int(impact), clipped_samples=int(n_clip)), None
