"""Structured noise of a tap record: mains hum and coloured (1/f) noise.

Two field problems break the white-noise assumption of the hit segmentation and of the band
fit:

- **Mains hum** -- narrow, stationary lines at 50 or 60 Hz and their harmonics. Their beats pose
  as hits in the envelope, and a line inside a mode's band biases its fit. :func:`find_mains_hum`
  estimates the harmonic series by weighted least squares over the whole record (the loud part
  of a hit is down-weighted by its envelope, so the decay of a bolt mode -- which a
  constant-amplitude line does not have -- does not pose as hum), with the mains frequency
  refined on a grid. The segmentation subtracts it; the lines that fall inside a band are also
  carried by the band fit as undamped nuisance sinusoids (their amplitude is re-estimated there,
  so what the subtraction got wrong under a mode does not bias the mode).
- **Coloured noise** -- the in-band noise level that the fit and its Cramér-Rao bound see is the
  noise PSD at the mode's frequency, not the broadband variance. The band fit works in a narrow
  decimated band, where 1/f noise is locally white, so :func:`in_band_noise_std` gives the std of
  the white noise with the measured PSD around ``f_hz`` (``sigma^2 = PSD(f) fs / 2`` for a
  one-sided PSD), which is the level of the bound for locally white noise.
  :func:`whitening_filter` fits an AR model to noise pieces so that the hit detector sees white
  noise (the 1/f wander otherwise poses as many short hits).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft
from scipy import linalg
from scipy import signal as sps

from estimator.constants import BAND_TOP_FRACTION_OF_FS, MAD_TO_STD
from estimator.exceptions import SignalError

__all__ = ["MAINS_HZ", "HUM_MIN_HARMONICS", "HUM_LINE_SNR", "MainsHum", "find_mains_hum",
           "in_band_noise_std", "whitening_filter"]

logger = logging.getLogger(__name__)

#: Mains frequencies looked for, Hz.
MAINS_HZ = (50.0, 60.0)
#: A hum needs at least this many significant harmonics (one bolt mode sitting on a harmonic
#: is not a hum).
HUM_MIN_HARMONICS = 3
#: A harmonic is significant when its amplitude exceeds this many times the RMS of the same
#: estimate at six off-harmonic frequencies around it (Rayleigh false-alarm ~ exp(-x^2)).
HUM_LINE_SNR = 4.5
_MAX_HARMONICS = 40
_ENVELOPE_S = 0.1           # weights window, s: 5 and 6 mains periods (no ripple from the hum)
_OFF_HARMONIC = (-0.5, -0.375, -0.25, 0.25, 0.375, 0.5)
#: Mains frequency tolerance searched around the nominal, Hz (grids hold +-0.2 Hz, +-0.5 Hz
#: in island and emergency operation; EN 50160 allows 50 Hz +-1 % for 99.5 % of a year).
MAINS_TOLERANCE_HZ = 0.5
_COARSE_STEP_BINS = 0.25    # coarse grid step: the top harmonic moves this many FFT bins


@dataclass(frozen=True)
class MainsHum:
    """A mains hum: fundamental and the significant harmonics' amplitudes and phases.

    Attributes
    ----------
    fundamental_hz : float
        Mains frequency (refined), Hz.
    harmonics : ndarray of int
        Orders of the significant harmonics (1 = fundamental).
    amplitudes : ndarray
        Amplitude of each, signal units.
    phases_rad : ndarray
        Phase of each at sample 0, rad.
    """

    fundamental_hz: float
    harmonics: np.ndarray
    amplitudes: np.ndarray
    phases_rad: np.ndarray

    @property
    def frequencies_hz(self) -> np.ndarray:
        """Frequencies of the significant lines, Hz."""
        return self.fundamental_hz * self.harmonics

    def all_lines_hz(self, top_hz: float) -> np.ndarray:
        """Every harmonic of the fundamental below ``top_hz`` (significant or not).

        Parameters
        ----------
        top_hz : float
            Highest frequency included, Hz.

        Returns
        -------
        ndarray
            ``k * fundamental_hz`` for ``k = 1 .. floor(top_hz / fundamental_hz)``, Hz.
        """
        k = np.arange(1, int(top_hz // self.fundamental_hz) + 1)
        return self.fundamental_hz * k

    def waveform(self, n: int, fs_hz: float) -> np.ndarray:
        """The hum's waveform from sample 0.

        Parameters
        ----------
        n : int
            Number of samples.
        fs_hz : float
            Sampling rate, Hz.

        Returns
        -------
        ndarray
            Shape ``(n,)``, the sum of the significant lines, signal units.
        """
        t = np.arange(int(n)) / fs_hz
        cs = self.amplitudes * np.exp(1j * self.phases_rad)
        return _lines(t, self.fundamental_hz, self.harmonics, cs)

    def describe(self) -> str:
        """One line for the warnings.

        Returns
        -------
        str
            Mains frequency (Hz), number of harmonics, highest line (Hz) and the
            fundamental's amplitude (signal units; 0 when the fundamental is not significant).
        """
        return (f"mains hum at {self.fundamental_hz:.2f} Hz ({self.harmonics.size} "
                f"harmonics up to {self.frequencies_hz.max():.0f} Hz, fundamental "
                f"{self.amplitudes[0] if self.harmonics[0] == 1 else 0.0:.3g})")


def _weights(x: np.ndarray, fs: float) -> np.ndarray:
    """1 / local power (floored at the quiet level): the loud part of a hit counts little."""
    win = max(8, int(_ENVELOPE_S * fs))
    n, half = x.size, win // 2
    c = np.empty(n + 1)
    c[0] = 0.0
    np.cumsum(x * x, out=c[1:])
    # Centred window of 2 half + 1 samples, cut at the ends (slices, not index arrays).
    power = np.empty(n)
    if n > 2 * half + 1:
        power[half:n - half] = (c[2 * half + 1:] - c[:n - 2 * half]) / (2 * half + 1)
    ends = np.r_[0:min(half, n), max(half, n - half):n]
    lo, hi = np.maximum(0, ends - half), np.minimum(n, ends + half + 1)
    power[ends] = (c[hi] - c[lo]) / (hi - lo)
    floor = (float(np.partition(power, int(0.2 * (n - 1)))[int(0.2 * (n - 1))])
             or float(np.max(power)) * 1e-12 or 1.0)
    return 1.0 / np.maximum(power, floor)


def _harmonic_coefficients(xw: np.ndarray, wsum: float, fs: float, f0: float, k_max: int,
                           offsets=()) -> np.ndarray:
    """Complex amplitudes ``2 sum(w x e^{-i w t}) / sum(w)`` at ``(k + offset) f0``.

    Shape ``(k_max, 1 + len(offsets))``: column 0 the harmonics, the others the same estimate
    at off-harmonic frequencies (its noise floor). Powers of ``e^{-i w0 t}`` by recurrence (one
    complex exponential per offset instead of one per line).
    """
    t = np.arange(xw.size) / fs
    z1 = np.exp(-2j * math.pi * f0 * t)
    shifts = [np.ones(xw.size, complex)] + [xw * np.exp(-2j * math.pi * d * f0 * t)
                                             for d in offsets]
    shifts[0] = xw.astype(complex)
    z = np.ones(xw.size, complex)
    out = np.empty((k_max, len(shifts)), complex)
    for k in range(k_max):
        z *= z1
        for j, s in enumerate(shifts):
            out[k, j] = np.dot(s, z)
    return 2.0 * out / wsum


def _median(v: np.ndarray) -> float:
    """``np.median`` of a small 1-D array, bit for bit, without its per-call overhead (this
    runs on every record, hum or not, for each harmonic window)."""
    n = v.size
    h = n // 2
    if n % 2:
        return float(np.partition(v, h)[h])
    p = np.partition(v, (h - 1, h))
    return float((p[h - 1] + p[h]) / 2)


def _coarse_fundamental(spec, df, nominal, k_max, tol_hz=MAINS_TOLERANCE_HZ) -> float:
    """Mains frequency within ``nominal +- tol_hz`` by a normalised harmonic-sum periodogram.

    The local refinement (:func:`_refine_fundamental`) only converges from within a fraction
    of the record's resolution of the k-th line, ``1 / (k T)``: a 50.17 Hz hum over 12 s was
    found at 50.00 Hz with a tenth of its amplitude. Here every fundamental on a grid fine
    enough that the top harmonic moves a quarter bin per step is scored by
    ``sum_k |S(k f0)|^2 / max_k``, each harmonic's power over its largest in its search window
    ``k (nominal +- tol_hz)``: each line counts at most 1, so a strong mode sitting in one
    window cannot outvote the aligned series. Nearest bins of one zero-padded FFT ``spec``
    (bin width ``df``, Hz): no new transform.
    """
    mag = np.abs(spec)
    k = np.arange(1, k_max + 1)
    lo = np.floor(k * (nominal - tol_hz) / df).astype(int)
    hi = np.minimum(np.ceil(k * (nominal + tol_hz) / df).astype(int) + 1, mag.size)
    windows = [mag[a:b] for a, b in zip(lo, hi, strict=True)]
    top = np.array([float(np.max(v)) for v in windows]) ** 2
    med = np.array([_median(v) for v in windows]) ** 2
    # Only windows that hold a line vote: noise-only harmonics would add a random score.
    line = top > HUM_LINE_SNR**2 * med
    if not np.any(line):
        return float(nominal)
    k, top = k[line], top[line]
    step = _COARSE_STEP_BINS * df / k_max
    grid = np.arange(nominal - tol_hz, nominal + tol_hz + step / 2, step)
    # |S| between bins by linear interpolation (the zero-padded main lobe spans 4 bins), so
    # that the score is continuous in f0 and its peak is found to a fraction of a step.
    pos = np.minimum(np.outer(grid, k) / df, mag.size - 2.0)
    i0 = pos.astype(int)
    frac = pos - i0
    score = (((1.0 - frac) * mag[i0] + frac * mag[i0 + 1]) ** 2 / top).sum(axis=1)
    j = int(np.argmax(score))
    if 0 < j < grid.size - 1:  # vertex of the parabola through the peak and its neighbours
        a, b, c = score[j - 1], score[j], score[j + 1]
        den = a - 2.0 * b + c
        if den < 0:
            return float(grid[j] + 0.5 * step * (a - c) / den)
    return float(grid[j])


def _refine_fundamental(x, w, fs, f0, ks, cs):
    """Mains frequency and line amplitudes by weighted Gauss-Newton on the whole series.

    The harmonic series ``sum_k Re(c_k exp(2 pi i k f0 t))`` is fitted jointly (one frequency,
    the amplitudes by Gauss-Seidel sweeps), so the lines' sidelobes do not bias each other as
    they do when each line is peaked on its own. Returns ``(f0_hz, cs)``.
    """
    t = np.arange(x.size) / fs
    wsum = float(np.sum(w))
    # Frequency derivative about the weighted centre time: the part ``t_c`` of ``t`` is a
    # phase change the amplitudes absorb; without it, the step was a fraction of the error
    # (a 50.17 Hz hum with a mode near its 16th line stopped 8e-4 Hz short).
    tc = float(np.dot(w, t)) / wsum
    tcen = t - tc
    e = _harmonic_rows(t, f0, ks)
    for _ in range(4):
        r = x - np.real(cs @ e)
        # Per harmonic: its Gauss-Newton step; a line a bolt mode leaks into disagrees with
        # the others and is left out (median and MAD), the rest are pooled.
        jk = np.real(e * ((2j * math.pi) * ks * cs)[:, None]) * tcen
        num, den = jk @ (w * r), (jk * jk) @ w
        ok = den > 0
        if not np.any(ok):
            break
        steps = num[ok] / den[ok]
        med = float(np.median(steps))
        mad = float(np.median(np.abs(steps - med))) * MAD_TO_STD or abs(med) or 1e-12
        keep = np.abs(steps - med) <= 3 * mad
        step = float(np.sum(num[ok][keep]) / np.sum(den[ok][keep]))
        step = float(np.clip(step, -0.05, 0.05))
        f0 += step
        cs = cs * np.exp(-2j * math.pi * ks * step * tc)  # same phase at the centre time
        e = _harmonic_rows(t, f0, ks)
        for _ in range(2):
            # Gauss-Seidel sweep: each line's amplitude from the residual of all of them
            # (the residual is real: conj(e) @ r = conj(e @ r), without a conjugated copy).
            resid = w * (x - np.real(cs @ e))
            cs = cs + 2.0 * np.conj(e @ resid) / wsum
        if abs(step) < 1e-7:
            break
    return f0, cs


def _significant(x, w, fs, f0, k_max):
    """(orders, complex amplitudes) of the harmonics that stand out of their noise floor."""
    wsum = float(np.sum(w))
    c = _harmonic_coefficients(w * x, wsum, fs, f0, k_max, _OFF_HARMONIC)
    floor = np.sqrt(np.mean(np.abs(c[:, 1:]) ** 2, axis=1))
    sig = np.abs(c[:, 0]) > HUM_LINE_SNR * floor
    return np.arange(1, k_max + 1)[sig], c[sig, 0], floor[sig]


def _harmonic_powers(t, f0, ks) -> np.ndarray:
    """``exp(2 pi i k f0 t)`` for each order in ``ks``, shape ``(t.size, len(ks))``.

    Powers of one complex exponential by recurrence (one ``exp`` instead of one per line; the
    rounding grows like k eps, 1e-14 at the 40th harmonic).
    """
    ks = np.asarray(ks, int)
    if ks.size == 0:
        return np.zeros((t.size, 0), complex)
    return _harmonic_rows(t, f0, ks).T


def _harmonic_rows(t, f0, ks) -> np.ndarray:
    """:func:`_harmonic_powers` transposed, ``(len(ks), t.size)`` (rows are contiguous)."""
    ks = np.asarray(ks, int)
    z1 = np.exp(2j * math.pi * f0 * t)
    k_max = int(ks.max())
    e = np.empty((k_max, t.size), complex)
    e[0] = z1
    for k in range(1, k_max):
        np.multiply(e[k - 1], z1, out=e[k])
    return e[ks - 1]


def _lines(t, f0, ks, cs):
    """Real waveform of lines ``k f0`` with complex amplitudes ``cs`` at times ``t``."""
    if len(ks) == 0:
        return np.zeros(t.size)
    return np.real(np.asarray(cs, complex) @ _harmonic_rows(t, f0, ks))


def find_mains_hum(samples, fs_hz: float, *, mains_hz=MAINS_HZ,
                   max_harmonics: int = _MAX_HARMONICS,
                   min_harmonics: int = HUM_MIN_HARMONICS) -> MainsHum | None:
    """Detect and estimate a mains hum (50 or 60 Hz and harmonics) in a record.

    Parameters
    ----------
    samples : array_like
        The record (DC need not be removed), signal units, 1-D.
    fs_hz : float
        Sampling rate, Hz.
    mains_hz : sequence of float
        Nominal mains frequencies tried, Hz.
    max_harmonics : int
        Highest harmonic order looked at (also capped below ``BAND_TOP_FRACTION_OF_FS * fs``).
    min_harmonics : int
        Fewer significant harmonics than this is no hum (None is returned).

    Returns
    -------
    MainsHum or None
        The hum of the mains with the most significant harmonics, or None when there is
        none. Amplitudes are iteratively reweighted least squares over the whole record,
        weights ``1 / local power`` of the record without the hum (floored at its quiet
        level), so that a hit's decay counts little; the mains frequency is refined by
        Gauss-Newton on the whole series.
    """
    x = np.asarray(samples, dtype=np.float64)
    x = x - np.median(x)
    fs = float(fs_hz)
    if x.size < int(0.1 * fs):
        return None  # under 5 periods of the mains: nothing to tell a line from a mode by
    t = np.arange(x.size) / fs
    w0 = _weights(x, fs)
    nfft = sp_fft.next_fast_len(2 * x.size, real=True)
    spec = sp_fft.rfft(w0 * x, nfft)
    df = fs / nfft
    screened = []
    for nominal in mains_hz:
        k_max = int(min(max_harmonics, BAND_TOP_FRACTION_OF_FS * fs // nominal))
        if k_max < min_harmonics:
            continue
        # The mains frequency within its tolerance, then a quick screen on the same FFT
        # (nearest bins): most records have no hum.
        f_c = _coarse_fundamental(spec, df, nominal, k_max)
        k = np.arange(1, k_max + 1)
        on = np.abs(spec[np.rint(k * f_c / df).astype(int)])
        off = np.abs(spec[np.rint((k[:, None] + np.array(_OFF_HARMONIC)) * f_c
                                  / df).astype(int)])
        n_sig = int(np.count_nonzero(on > HUM_LINE_SNR * np.sqrt(np.mean(off**2, axis=1))))
        if n_sig >= min_harmonics:
            screened.append((n_sig, f_c, k_max))
    if not screened:
        return None
    # 50 and 60 Hz share every 300 Hz: the one with more lines is the mains.
    _, f0, k_max = max(screened)
    w = w0
    ks, cs, floor = _significant(x, w, fs, f0, k_max)
    if ks.size < min_harmonics:
        return None
    for _ in range(2):
        # Reweight on the record without the hum: the floor is then the noise, and the
        # decay of a mode sitting on a harmonic is down-weighted to the noise level.
        w = _weights(x - _lines(t, f0, ks, cs), fs)
        f0, cs = _refine_fundamental(x, w, fs, f0, ks, cs)
    ks, cs, _ = _significant(x, w, fs, f0, k_max)
    if ks.size < min_harmonics:
        return None
    wsum = float(np.sum(w))
    for _ in range(2):
        # Each line again with the others subtracted (the weights break orthogonality).
        resid = w * (x - _lines(t, f0, ks, cs))
        cs = cs + _harmonic_coefficients(resid, wsum, fs, f0, int(ks.max()))[ks - 1, 0]
    best = MainsHum(fundamental_hz=float(f0), harmonics=ks.astype(int),
                    amplitudes=np.abs(cs), phases_rad=np.angle(cs))
    if best is not None:
        logger.info("found %s", best.describe())
    return best


def _autocorrelation(pieces, order: int) -> np.ndarray:
    """Biased autocorrelation (lags 0..order) averaged over noise pieces (no gaps spanned)."""
    r = np.zeros(order + 1)
    count = 0
    for p in pieces:
        p = np.asarray(p, float) - np.mean(p)
        if p.size <= order:
            continue
        r += np.array([np.dot(p[: p.size - j], p[j:]) for j in range(order + 1)])
        count += p.size
    if count == 0:
        raise SignalError("noise pieces too short for the AR order")
    return r / count


def whitening_filter(pieces, order: int = 12) -> np.ndarray:
    """FIR ``a`` (``a[0] = 1``) of an AR(``order``) model of the noise: ``lfilter(a, 1, x)``
    whitens it.

    Parameters
    ----------
    pieces : sequence of array_like
        Noise-only pieces (pre-trigger, quiet tail blocks), signal units.
    order : int
        AR order (Yule-Walker, which gives a stable, minimum-phase filter).

    Returns
    -------
    ndarray
        Prediction-error filter, shape ``(order + 1,)``, dimensionless.

    Raises
    ------
    SignalError
        If no piece is longer than ``order`` samples.
    """
    r = _autocorrelation(pieces, order)
    if r[0] <= 0:
        return np.ones(1)
    r = r.copy()
    r[0] *= 1.0 + 1e-9  # a touch of white noise keeps the Toeplitz system well posed
    a = linalg.solve_toeplitz(r[:-1], -r[1:])
    return np.r_[1.0, a]


def in_band_noise_std(noise, fs_hz: float, f_hz: float, half_band_hz: float = 0.0, *,
                      segment: int | None = None) -> float:
    """Std of the white noise with the measured noise PSD around ``f_hz``, signal units.

    Parameters
    ----------
    noise : array_like
        Noise-only samples (pre-trigger, or quiet pieces back to back), signal units.
    fs_hz : float
        Sampling rate, Hz.
    f_hz : float
        Frequency of the mode, Hz.
    half_band_hz : float
        PSD averaged over ``f_hz +/- max(half_band_hz, 2 bins)``, Hz.
    segment : int, optional
        Welch segment length, samples; give the piece length when ``noise`` is pieces back to
        back (no segment then spans a seam). Default: up to 1024 (4 segments at least).

    Returns
    -------
    float
        ``sqrt(mean PSD * fs / 2)`` (one-sided Welch PSD, Hann, linear detrend per segment).
    """
    v = np.asarray(noise, dtype=np.float64)
    fs = float(fs_hz)
    nper = segment or int(min(1024, max(64, 2 ** math.floor(math.log2(max(v.size // 2, 64))))))
    nper = min(nper, v.size)
    noverlap = 0 if segment else nper // 2
    freqs, psd = sps.welch(v, fs, nperseg=nper, noverlap=noverlap, detrend="linear")
    half = max(half_band_hz, 2.0 * fs / nper)
    sel = np.abs(freqs - f_hz) <= half
    if not np.any(sel):
        return float(np.sqrt(np.interp(f_hz, freqs, psd) * fs / 2))
    return float(np.sqrt(np.mean(psd[sel]) * fs / 2))
