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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from estimator.exceptions import SignalError
from estimator.validation import as_finite_array, as_nonnegative, as_positive

__all__ = ["HitSegment", "HitSegmentation", "segment_hits"]

logger = logging.getLogger(__name__)

_MIN_SEGMENT_SAMPLES = 32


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
        True when three or more samples sit at the largest absolute value (full scale), or the
        caller said so.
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
        Quality notes (short pre-trigger, clipping, double hits).
    """

    segments: tuple[HitSegment, ...]
    noise_std: float
    dc_offset: float
    pre_trigger_noise: np.ndarray
    double_hits: int
    fs_hz: float
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return len(self.segments)

    def __iter__(self):
        return iter(self.segments)

    def __getitem__(self, i):
        return self.segments[i]

    def to_pandas(self):
        """Return one row per hit (start/stop in samples and seconds, SNR, flags)."""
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


def _onsets(rms: np.ndarray, runmax: np.ndarray, threshold: float, regrowth: float,
            settle: int) -> list[tuple[int, bool]]:
    """Blocks where a new impact starts: (block, is_regrowth).

    An impact is an upward crossing of ``threshold`` by the moving RMS, or -- while above it --
    a re-growth of the running max by the factor ``regrowth`` over its minimum of the last
    ``settle`` blocks (counted ``settle`` blocks after the last impact).
    """
    out: list[tuple[int, bool]] = []
    above = False
    armed_at = None  # first block after the impact's own rise
    flat = 0  # consecutive blocks without a rise of the running max
    # Plain lists: this loop reads single elements, where numpy scalars are ~10x slower.
    rms, runmax = rms.tolist(), runmax.tolist()
    for i in range(len(rms)):
        if not above:
            if rms[i] > threshold:
                out.append((i, False))
                above, armed_at, flat = True, None, 0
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
        if runmax[i] > regrowth * min(runmax[lo:i]) and rms[i] > 2 * threshold:
            out.append((i, True))
            armed_at, flat = None, 0
    return out


def segment_hits(signal, fs_hz, *, force=None, threshold_db: float = 6.0,
                 min_separation_s: float = 0.05, double_hit_window_s: float = 0.02,
                 regrowth_db: float = 3.0, decay_time_constants: float = 8.0,
                 envelope_window_s: float = 4e-3, clipped: bool | None = None
                 ) -> HitSegmentation:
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
        Clipping flag from the reader; when None, clipping is detected as three or more samples
        at the largest absolute value of the segment.

    Returns
    -------
    HitSegmentation

    Raises
    ------
    SignalError
        If the signal is not a finite 1-D array, is too short, or holds no hit.
    """
    x = as_finite_array(signal, "signal", error=SignalError)
    if x.ndim != 1:
        raise SignalError(f"signal must be 1-D, got shape {x.shape}")
    fs = as_positive(fs_hz, "fs_hz", error=SignalError)
    thr = 10 ** (as_nonnegative(threshold_db, "threshold_db", error=SignalError) / 20)
    min_sep = as_positive(min_separation_s, "min_separation_s", error=SignalError)
    dh_win = as_nonnegative(double_hit_window_s, "double_hit_window_s", error=SignalError)
    regrow = 10 ** (as_positive(regrowth_db, "regrowth_db", error=SignalError) / 20)
    n_tau = as_positive(decay_time_constants, "decay_time_constants", error=SignalError)
    window = max(2, int(round(as_positive(envelope_window_s, "envelope_window_s",
                                          error=SignalError) * fs)))
    block = max(1, window // 8)
    if x.size < 2 * window or x.size < 2 * _MIN_SEGMENT_SAMPLES:
        raise SignalError(f"signal is too short ({x.size} samples) to segment")
    f_chan = None
    if force is not None:
        f_chan = as_finite_array(force, "force", error=SignalError)
        if f_chan.shape != x.shape:
            raise SignalError(f"force must have the shape of signal {x.shape}, "
                              f"got {f_chan.shape}")
    notes: list[str] = []
    trig = x if f_chan is None else f_chan

    # First pass: the noise of the quietest blocks locates the first trigger.
    rms0, _ = _envelopes(trig - np.median(trig), block, window)
    noise0 = float(np.median(np.sort(rms0)[: max(3, rms0.size // 20)]))
    if noise0 == 0.0:
        noise0 = float(np.max(rms0)) * 1e-9
    if noise0 == 0.0:
        raise SignalError("no hit found: the signal is constant")
    first = np.flatnonzero(rms0 > thr * noise0)
    if first.size == 0:
        raise SignalError(f"no hit found: the envelope never exceeds {threshold_db:g} dB "
                          "over the noise")
    # Second pass: DC and noise from the pre-trigger proper (ends a window before the trigger).
    pre_stop = max(0, (int(first[0]) + 1) * block - 2 * window)
    if pre_stop >= 64:
        dc = float(np.mean(x[:pre_stop]))
        pre = x[:pre_stop] - dc
        trig_pre = trig[:pre_stop] - np.mean(trig[:pre_stop])
        trig_dc = float(np.mean(trig[:pre_stop]))
    else:
        notes.append("pre-trigger shorter than 64 samples: noise level and DC taken from the "
                     "quietest blocks of the record")
        dc = float(np.median(x))
        quiet = np.sort(np.argsort(rms0)[: max(3, rms0.size // 20)])
        pre = np.concatenate([x[max(0, (i + 1) * block - window):(i + 1) * block]
                              for i in quiet]) - dc
        trig_dc = float(np.median(trig))
        trig_pre = pre if f_chan is None else np.concatenate(
            [trig[max(0, (i + 1) * block - window):(i + 1) * block] for i in quiet]) - trig_dc
    noise_std = float(np.std(pre))
    xd = x - dc
    if noise_std == 0.0:
        noise_std = float(np.max(np.abs(xd))) * 1e-9 or 1e-300
        notes.append("pre-trigger noise is exactly zero")
    trig_d = xd if f_chan is None else trig - trig_dc
    trig_noise = noise_std if f_chan is None else (
        float(np.std(trig_pre)) or float(np.max(np.abs(trig_d))) * 1e-9)
    rms, runmax = _envelopes(trig_d, block, window)
    onsets = _onsets(rms, runmax, thr * trig_noise, regrow, settle=max(1, window // block))
    if not onsets:
        raise SignalError(f"no hit found: the envelope never exceeds {threshold_db:g} dB "
                          "over the pre-trigger noise")
    dh_blocks = int(np.ceil(dh_win * fs / block))
    min_gap = max(1, int(round(min_sep * fs / block)))
    hits: list[list[int]] = []
    for b, _regrowth in onsets:
        if hits and b - hits[-1][0] <= dh_blocks:
            hits[-1].append(b)
        elif hits and b - hits[-1][0] < min_gap:
            continue
        else:
            hits.append([b])

    segments = []
    n_double = 0
    for k, group in enumerate(hits):
        double = len(group) > 1
        n_double += double
        ob = group[-1]
        # The causal RMS crosses within one window after the impact: pick it in there.
        lo = max(0, (ob + 1) * block - window - 2 * block)
        if double:
            lo = max(lo, (group[-2] + 1) * block)
        hi = min(x.size, (ob + 2) * block + window // 2)
        if f_chan is None:
            start = lo + _aic_pick(xd[lo:hi])
        else:
            seg_f = np.abs(trig_d[lo:min(x.size, hi + int(0.01 * fs))])
            ipk = int(np.argmax(seg_f))
            # End of the force pulse: back under a tenth of its peak.
            below = np.flatnonzero(seg_f[ipk:] < max(0.1 * seg_f[ipk], 4 * trig_noise))
            start = lo + ipk + (int(below[0]) if below.size else 0)
        next_start = ((hits[k + 1][0] + 1) * block - window - 2 * block if k + 1 < len(hits)
                      else x.size)
        next_start = max(next_start, start + 1)
        # Decay time constant from the log-envelope between the peak and the noise floor.
        eb, _ = _envelopes(xd[start:next_start], block, window)
        eb = eb[max(0, window // block - 1):]  # skip the filling window
        tau = np.inf
        if eb.size >= 3:
            ipk = int(np.argmax(eb[: max(1, min(eb.size, 8))]))
            below = np.flatnonzero(eb[ipk:] < 2.0 * noise_std)
            n_use = int(below[0]) if below.size else eb.size - ipk
            if n_use >= 3:
                tt = np.arange(n_use) * block / fs
                slope = np.polyfit(tt, np.log(np.maximum(eb[ipk:ipk + n_use], 1e-300)), 1)[0]
                tau = -1.0 / slope if slope < 0 else np.inf
            else:
                tau = window / fs
        stop = next_start if not np.isfinite(tau) else min(
            next_start, start + max(_MIN_SEGMENT_SAMPLES, int(np.ceil(n_tau * tau * fs))))
        stop = min(stop, x.size)
        if stop - start < _MIN_SEGMENT_SAMPLES:
            raise SignalError(f"hit {k + 1} at sample {start} is too short to analyse "
                              f"({stop - start} samples)")
        seg = xd[start:stop].copy()
        peak = float(np.max(np.abs(seg)))
        raw = np.abs(x[start:stop])
        is_clipped = bool(clipped) if clipped is not None else bool(
            np.count_nonzero(raw >= np.max(raw) * (1 - 1e-9)) >= 3)
        if is_clipped:
            notes.append(f"hit {k + 1} at {start / fs:.4f} s is clipped")
        if double:
            notes.append(f"hit {k + 1} at {start / fs:.4f} s is a double hit; the segment "
                         "starts after the rebound")
        segments.append(HitSegment(
            start_index=int(start), stop_index=int(stop), samples=seg, fs_hz=fs,
            noise_std=noise_std, peak_amplitude=peak, decay_time_s=float(tau),
            double_hit=double, clipped=is_clipped))
    for note in notes:
        logger.warning(note)
    return HitSegmentation(segments=tuple(segments), noise_std=noise_std, dc_offset=dc,
                           pre_trigger_noise=pre, double_hits=int(n_double), fs_hz=fs,
                           warnings=tuple(notes))
