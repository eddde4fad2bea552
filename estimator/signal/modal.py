"""Modal identification: frequencies and damping ratios of the tapped bolt, with honest stds.

Pipeline of :func:`identify`:

1. :func:`estimator.signal.hits.segment_hits` cuts each hit's free decay and measures the noise std
   ``sigma`` before the trigger.
2. Each hit is identified separately (:func:`identify_segment`): spectral peaks give the bands;
   each band is mixed down to 0 Hz, low-pass filtered with a short *anti-causal* FIR and
   decimated, so that every output sample is an exact sum of damped exponentials with the same
   poles as the record (the filter only looks forward, never across the impact). The small
   decimated segment is fitted by

   - ``"esprit"``: TLS-ESPRIT on the signal subspace of a Hankel matrix,
   - ``"pencil"``: matrix pencil (least-squares shift invariance of the same subspace),
   - ``"prony"``: least-squares Prony / linear prediction (for the benchmark: it is biased),

   with a model order from the singular values over the noise (so that a doublet -- the two
   bending planes of a slightly asymmetric bolt -- gets two poles instead of one biased one).
   By default (``refine=True``) the subspace estimate is then polished by Gauss-Newton
   (Levenberg-Marquardt) least squares on the full-rate record, which is the maximum-likelihood
   estimate in white Gaussian noise and reaches the Cramér–Rao bound.
   ``"halfpower"`` is the FFT peak with half-power bandwidth.
3. The stds of the parametric methods are the Cramér–Rao bound at the fitted parameters and the
   measured ``sigma`` (:mod:`estimator.signal.crb`); those of ``"halfpower"`` and ``"prony"``
   come from a parametric bootstrap (the fitted model plus fresh noise of std ``sigma``),
   because these estimators do not reach the bound.
4. The hits are combined per mode by inverse-variance weighting; when their scatter exceeds what
   the per-hit stds predict (Birge ratio > 1) the std is inflated by that ratio.

Structured noise (:mod:`estimator.signal.noise`): a mains hum found by the
segmentation is subtracted, and its lines inside a band are fitted again there as undamped
nuisance sinusoids (projected out with the quadratic baseline; the std is the bound with them).
The hum fit weights the loud hits down, so it measures the mains frequency on a shorter record;
once the modes are identified the hum is fitted again on the record with them subtracted (the
impacts themselves replaced by the first hum estimate) and the hits are identified again with
that hum.
With coloured noise each band uses the in-band noise level
(:meth:`estimator.signal.hits.HitSegmentation.band_noise_std`) for its model order, SNR and
bound: the decimated band is narrow, so the noise is locally white there.

Poles are converted by paper Eq. (12): ``lambda = -zeta w + i w sqrt(1 - zeta^2)``, i.e.
``w = |lambda|``, ``zeta = -Re(lambda) / |lambda|``.

For a doublet (two poles within ``doublet_rel_tol`` of each other: the two bending planes of a
slightly asymmetric bolt) the :class:`Mode` reports the value the inversion uses -- the plain
mean of the two frequencies and of the two damping ratios, with its std from the two-mode
Cramér–Rao bound (correlation included) -- and both peaks in ``Mode.doublet``. Why the plain
mean (:data:`DOUBLET_CHOICE`): the forward model is axisymmetric, and a stiffness split
``k (1 +/- e)`` between the planes moves the two frequencies by ``+/- e/2`` to first order, so
their mean is the model's frequency; an amplitude-weighted mean would move with where the
hammer struck (the planes' shares of the tap), and the lower peak is biased low by half the split.

A mode whose peak SNR (initial amplitude over the noise std) is below :data:`LOW_SNR_WARN_DB`
is reported with a warning; below :data:`LOW_SNR_ERROR_DB`, or below
:data:`LOW_DECAY_SNR_ERROR_DB` of SNR integrated over its decay (:func:`decay_snr_db`), where
the Monte Carlo of ``benchmarks/bench_frontend.py --snr-sweep`` shows the reported std no
longer covers the scatter, it is left out of that hit (an error for the hit, named in the
warnings).

An unresolved doublet (split under the half-power width: one singular value over the noise)
is detected by a score test of the one-pole fit's residual and fitted with two poles
(:func:`_resolve_doublet`), so that the pair's mean and its two-mode bound are reported
instead of the amplitude-weighted centre with a single mode's (too small) std.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache

import numpy as np
from scipy import fft as sp_fft
from scipy import linalg
from scipy import signal as sps

from estimator.constants import BAND_FLOOR_HZ, BAND_TOP_FRACTION_OF_FS
from estimator.exceptions import IdentificationError, SignalError
from estimator.signal import band as bandfit
from estimator.signal import crb
from estimator.signal.hits import segment_hits
from estimator.signal.noise import find_mains_hum
from estimator.validation import as_finite_array, as_nonnegative, as_positive, as_range

__all__ = [
    "METHODS",
    "Mode",
    "HitIdentification",
    "Identification",
    "identify",
    "identify_segment",
    "select_bolt_mode",
    "check_band_below_nyquist",
    "LOW_SNR_WARN_DB",
    "LOW_SNR_ERROR_DB",
    "LOW_DECAY_SNR_ERROR_DB",
    "decay_snr_db",
    "DOUBLET_CHOICE",
]

logger = logging.getLogger(__name__)

METHODS = ("auto", "esprit", "pencil", "prony", "halfpower")

# Tuning constants (named so that the tests and the docs can refer to them).
_DECIMATED_SAMPLES = 240     # target length of the decimated band segment
_MAX_SUBSPACE_SAMPLES = 720  # longest band segment of the subspace start (doublets: ~660)
_TAPS_PER_DECIMATION = 12    # FIR length in units of the decimation factor
_MAX_ORDER = 4               # largest number of poles per band
_ORDER_THRESHOLD = 1.6       # singular value over the noise edge that counts as a pole
_WINDOW_TIME_CONSTANTS = 8.0  # record length used per band, in decay time constants
_PEAK_DB = 15.0              # spectral peak over the median floor that opens a band, dB
_PROMINENCE_DB = 10.0        # its prominence over the neighbouring valleys, dB
_N_BOOTSTRAP = 30
_MAX_DAMPING_RATIO = 0.1     # poles damped faster than this are not modes
_IMPACT_GUARD_S = 5e-4       # skipped after each onset: the forced part of the hammer pulse
_PASSBAND_REL = 0.03          # passband half-width of the decimated band, fraction of fc
# Unresolved doublets (_resolve_doublet): the score of the t^2 term a one-pole fit leaves
# (chi-squared 2 dof, false alarm 1e-4) that opens a two-pole fit, and the likelihood ratio
# (cost drop in in-band noise variances, 4 dof: false alarm 5e-5) the two poles must reach.
_DOUBLET_SCORE = 18.4
_DOUBLET_LR = 25.0

#: A mode whose peak SNR (initial amplitude over the noise std) is below this warns, dB.
LOW_SNR_WARN_DB = 10.0
#: Below this peak SNR the reported std no longer covers the scatter of the estimates: the
#: mode is left out of its hit, dB. Monte Carlo (``benchmarks/bench_frontend.py --snr-sweep``,
#: docs/frontend.md, 40 seeds a level): 800 Hz at zeta 1.8e-3 and 3 kHz at 1.27e-4 keep
#: reported/actual std in 0.8-1.25 down to 1 and 0.5 dB; at 0 dB a third to a half of the
#: modes fall under the noise (fitted amplitude < noise std) and the rest are a selection.
LOW_SNR_ERROR_DB = 1.0
#: Below this SNR integrated over the decay (:func:`decay_snr_db`) the std is not honest
#: either, dB: a heavily damped mode (2 kHz, zeta 1e-2, tau 8 ms) holds 20 dB less energy
#: than its peak suggests; the same Monte Carlo keeps it honest at 11 dB peak SNR (30.8 dB
#: integrated, 40 of 40), not at 10 dB (29.8: f RMSE 11x the bound, std/actual 0.18).
LOW_DECAY_SNR_ERROR_DB = 30.0
#: What the inversion gets for a doublet (Mode.frequency_hz / damping_ratio).
DOUBLET_CHOICE = "mean of the pair"


@dataclass(frozen=True)
class Mode:
    """One identified mode.

    Attributes
    ----------
    frequency_hz : float
        Undamped natural frequency, Hz; for a doublet the mean of its two peaks, the value
        the inversion uses (:data:`DOUBLET_CHOICE`).
    damping_ratio : float
        Damping ratio, dimensionless (doublet: mean of its peaks).
    frequency_std_hz, damping_ratio_std : float
        One-sigma uncertainties, Hz and dimensionless.
    amplitude : float
        Initial amplitude of the decay, signal units (doublet: sum).
    snr_db : float
        Amplitude over the noise std, dB.
    residual : float
        Relative RMS residual of the fit in the mode's band (0 = perfect), dimensionless.
    method : str
        Identification method.
    n_hits : int
        Number of hits combined.
    phase_rad : float
        Phase at the start of the segment, rad.
    frequency_scatter_hz, damping_ratio_scatter : float
        Std of the per-hit values (NaN for one hit), Hz and dimensionless.
    doublet : tuple of Mode, optional
        The two peaks of a doublet, ascending; None for a single peak.
    doublet_split_hz : float
        Distance between a doublet's peaks, Hz (NaN for a single peak).
    """

    frequency_hz: float
    damping_ratio: float
    frequency_std_hz: float
    damping_ratio_std: float
    amplitude: float
    snr_db: float
    residual: float
    method: str
    n_hits: int = 1
    phase_rad: float = 0.0
    frequency_scatter_hz: float = math.nan
    damping_ratio_scatter: float = math.nan
    doublet: tuple[Mode, Mode] | None = None
    doublet_split_hz: float = math.nan

    @property
    def is_doublet(self) -> bool:
        """True when the mode is split into two peaks."""
        return self.doublet is not None

    def to_dict(self) -> dict:
        """Return the mode as plain JSON-ready values (doublet peaks nested).

        Returns
        -------
        dict
            The attributes by name, in their units (``frequency_hz``, ``frequency_std_hz``,
            ``frequency_scatter_hz`` and ``doublet_split_hz`` in Hz, ``phase_rad`` in rad,
            ``amplitude`` in signal units, ``snr_db`` in dB, the damping ratios and
            ``residual`` dimensionless); ``doublet`` is None or the two peaks' dicts.
        """
        out = {k: v for k, v in asdict(self).items() if k != "doublet"}
        out["doublet"] = None if self.doublet is None else [m.to_dict() for m in self.doublet]
        return out


@dataclass(frozen=True)
class HitIdentification:
    """The modes of one hit.

    Attributes
    ----------
    modes : tuple of Mode
        Ascending frequency.
    start_index, stop_index : int
        Segment of the record, samples.
    noise_std : float
        Noise std used, signal units.
    warnings : tuple of str
    """

    modes: tuple[Mode, ...]
    start_index: int
    stop_index: int
    noise_std: float
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Identification(Sequence):
    """Modes identified in a recording, ascending in frequency; behaves as a sequence of Mode.

    Attributes
    ----------
    modes : tuple of Mode
        Combined over hits, ascending frequency.
    method : str
        Method actually used (``"auto"`` resolved).
    hits : tuple of HitIdentification
        Per-hit results.
    warnings : tuple of str
        Quality warnings (short record for half-power, double hits, clipping...).
    noise_std : float
        Pre-trigger noise std, signal units.
    fs_hz : float
        Sampling rate, Hz.
    """

    modes: tuple[Mode, ...]
    method: str
    hits: tuple[HitIdentification, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)
    noise_std: float = math.nan
    fs_hz: float = math.nan

    def __len__(self) -> int:
        """Number of modes."""
        return len(self.modes)

    def __getitem__(self, i):
        """Mode ``i`` (ascending frequency)."""
        return self.modes[i]

    def __iter__(self):
        """The modes in ascending frequency."""
        return iter(self.modes)

    def to_pandas(self):
        """Return one row per mode (doublet peaks summarised in an extra column).

        Returns
        -------
        pandas.DataFrame
            One row per mode, the columns of :meth:`Mode.to_dict` in their units (Hz, rad,
            signal units, dB, dimensionless) without ``doublet``, plus
            ``doublet_frequencies_hz`` (the two peaks' frequencies, Hz, or None).
        """
        import pandas as pd

        rows = []
        for m in self.modes:
            row = {k: v for k, v in asdict(m).items() if k != "doublet"}
            row["doublet_frequencies_hz"] = (None if m.doublet is None else
                                             tuple(d.frequency_hz for d in m.doublet))
            rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict:
        """Return a JSON-ready dict.

        Returns
        -------
        dict
            ``method``, ``noise_std`` (signal units), ``fs_hz`` (Hz), ``warnings`` (list of
            str), ``n_hits`` and ``modes`` (list of :meth:`Mode.to_dict`).
        """
        return {
            "method": self.method,
            "noise_std": self.noise_std,
            "fs_hz": self.fs_hz,
            "warnings": list(self.warnings),
            "n_hits": len(self.hits),
            "modes": [m.to_dict() for m in self.modes],
        }


# ---------------------------------------------------------------------------- parameters


@dataclass
class _Component:
    """Full-rate real parameters of one damped sinusoid (internal)."""

    f: float
    z: float
    a: float
    p: float


def _from_pole(lam: complex) -> tuple[float, float]:
    """(frequency_hz, damping_ratio) of a continuous pole, Eq. (12)."""
    w = abs(lam)
    return w / (2 * np.pi), -lam.real / w


# ------------------------------------------------------------------------ spectral peaks


def _spectrum(x: np.ndarray, fs: float, pad: int = 4):
    """Zero-padded power spectrum of x: (frequencies_hz, power)."""
    # A 5-smooth length (scipy.fft.next_fast_len) is ~3x faster than the next power of two.
    nfft = sp_fft.next_fast_len(max(16, x.size * pad), real=True)
    spec = sp_fft.rfft(x, nfft)
    spec = spec.real**2 + spec.imag**2
    return np.fft.rfftfreq(nfft, 1 / fs), spec


def _find_peaks(x, fs, f_range, max_peaks=6):
    """Prominent spectral peaks in ``f_range``: list of (frequency_hz, power), by frequency.

    The falling half of a Blackman-Harris window (1 at the impact, 0 at the end) tapers the
    truncation of the decay, so its sidelobes do not pose as peaks, without erasing the start
    of a fast decay as a symmetric window would; the prominence is taken in dB so that it
    means the same for strong and weak modes.
    """
    freqs, spec = _spectrum(x * _falling_window(x.size), fs, pad=2)
    lo, hi = f_range
    sel = (freqs >= lo) & (freqs <= hi)
    if not np.any(sel):
        return []
    db = 10 * np.log10(spec + 1e-300)
    floor = float(np.median(db[1:]))
    idx, _ = sps.find_peaks(db, height=floor + _PEAK_DB, prominence=_PROMINENCE_DB)
    idx = idx[sel[idx]]
    if idx.size == 0:
        # A weaker but still clear local peak (never a band edge on a neighbour's flank).
        idx, _ = sps.find_peaks(db, height=floor + _PEAK_DB / 2, prominence=_PROMINENCE_DB / 2)
        idx = idx[sel[idx]]
    idx = idx[np.argsort(spec[idx])[::-1][:max_peaks]]
    return sorted((float(freqs[i]), float(spec[i])) for i in idx)


@lru_cache(maxsize=32)
def _falling_window(n: int) -> np.ndarray:
    """Falling half of a Blackman-Harris window of 2n samples (read-only, cached)."""
    w = sps.windows.blackmanharris(2 * n)[n:]
    w.setflags(write=False)
    return w


def _halfpower_peak(x, fs, f0, window_tau_s=None, pad=8, spectrum=None):
    """Half-power estimate of the peak nearest ``f0``: (f_hz, zeta, amplitude, ok).

    ``spectrum`` is ``_spectrum(x, fs, pad)`` when the caller already has it (one per hit).
    """
    n = x.size
    if spectrum is not None and window_tau_s is None:
        freqs, spec = spectrum
    else:
        w = (np.ones(n) if window_tau_s is None
             else np.exp(-np.arange(n) / (fs * window_tau_s)))
        freqs, spec = _spectrum(x * w, fs, pad=pad)
    df = freqs[1]
    i0 = int(round(f0 / df))
    span = max(3, int(round(0.02 * f0 / df)))
    lo, hi = max(1, i0 - span), min(spec.size - 2, i0 + span)
    i = lo + int(np.argmax(spec[lo:hi + 1]))
    # Sub-bin peak: parabola through the log-power of the three top bins.
    y0, y1, y2 = np.log(spec[i - 1:i + 2] + 1e-300)
    den = y0 - 2 * y1 + y2
    delta = 0.5 * (y0 - y2) / den if den < 0 else 0.0
    f_pk = (i + delta) * df
    p_pk = math.exp(y1 - 0.25 * (y0 - y2) * delta)
    half = 0.5 * p_pk
    j = i
    while j > 0 and spec[j] > half:
        j -= 1
    k = i
    while k < spec.size - 1 and spec[k] > half:
        k += 1
    ok = j > 0 and k < spec.size - 1
    fl = freqs[j] + (half - spec[j]) / (spec[j + 1] - spec[j]) * df
    fr = freqs[k - 1] + (spec[k - 1] - half) / (spec[k - 1] - spec[k]) * df
    zeta = (fr - fl) / (2 * f_pk)
    if window_tau_s is not None:
        # The exponential window adds the decay rate 1/tau_w: subtract its damping.
        zeta -= 1.0 / (2 * np.pi * f_pk * window_tau_s)
    # Amplitude from the peak height of a Lorentzian: |X| ~ A / (2 a) * fs for decay rate a.
    a_rate = 2 * np.pi * f_pk * max(zeta, 1e-12) + (0 if window_tau_s is None
                                                     else 1 / window_tau_s)
    amp = math.sqrt(p_pk) * 2 * a_rate / fs
    return float(f_pk), float(zeta), float(amp), ok


# --------------------------------------------------------------- band-limit and decimate


def _baseband(x, fs, fc, decimation, n_taps):
    """Mix to ``fc``, low-pass with an anti-causal FIR and decimate.

    Output m is ``sum_j h[j] x[m D + j] exp(-i wc (m D + j) / fs)``: it only uses samples at or
    after ``m D``, so a free decay starting at sample 0 stays an exact sum of exponentials with
    poles ``(z exp(-i wc / fs))^D``. Returns (y, h).
    """
    b = bandfit.decimate_band(x, fs, fc, decimation, n_taps)
    return b.y, b.h


# ---------------------------------------------------------------------- subspace methods


def _hankel(y, L):
    """Hankel data matrix of y with L + 1 columns."""
    return linalg.hankel(y[:y.size - L], y[y.size - L - 1:])


def _model_order(s, noise_var, rows, cols, max_order):
    """Number of singular values above the noise edge, between 1 and max_order."""
    edge = math.sqrt(noise_var) * (math.sqrt(rows) + math.sqrt(cols))
    k = int(np.count_nonzero(s > _ORDER_THRESHOLD * edge))
    return int(min(max(k, 1), max_order))


def _subspace_poles(y, noise_var, method, order=None, max_order=_MAX_ORDER):
    """Discrete poles of the decimated segment by ESPRIT, matrix pencil or Prony."""
    m = y.size
    L = m // 3
    H = _hankel(y, L)
    if method == "prony":
        s = linalg.svdvals(H)
        k = order or _model_order(s, noise_var, *H.shape, max_order)
        # Least-squares linear prediction of order k (forward).
        A = linalg.hankel(y[:m - k], y[m - k - 1:m - 1])
        coef = linalg.lstsq(A, y[k:])[0]
        return np.roots(np.r_[1.0, -coef[::-1]])
    # Right singular vectors from the small Gram matrix (cheaper than a full SVD); the row
    # space of a Hankel matrix of exponentials has the same shift invariance as its columns.
    # Only the leading eigenpairs are needed (the order is capped at max_order): half the cost.
    ncol = H.shape[1]
    n_top = min(ncol, max(max_order, order or 0) + 1)
    w, vec = linalg.eigh(H.conj().T @ H, subset_by_index=[ncol - n_top, ncol - 1])
    w, vec = w[::-1], vec[:, ::-1]
    s = np.sqrt(np.maximum(w, 0.0))
    k = order or _model_order(s, noise_var, *H.shape, max_order)
    v = vec[:, :k].conj()
    if method == "esprit":
        # TLS-ESPRIT: total least squares on the shifted subspaces.
        c = np.hstack([v[:-1], v[1:]])
        _, _, wh = linalg.svd(c, full_matrices=False)
        e = wh.conj().T
        v12, v22 = e[:k, k:], e[k:, k:]
        return linalg.eigvals(-v12 @ linalg.inv(v22))
    # Matrix pencil (Hua & Sarkar): least-squares pencil of the right singular vectors.
    return linalg.eigvals(linalg.lstsq(v[:-1], v[1:])[0])


def _vandermonde_fit(y, poles):
    """Complex amplitudes of given discrete poles, and the fitted signal."""
    V = poles[None, :] ** np.arange(y.size)[:, None]
    c = linalg.lstsq(V, y)[0]
    return c, V @ c


# ---------------------------------------------------------------- full-rate refinement


def _params(comps):
    """Flat parameter vector (A, phi, f, zeta per component)."""
    return np.array([[c.a, c.p, c.f, c.z] for c in comps], float).ravel()


def _unpack(theta):
    """Components from a flat parameter vector."""
    return [_Component(f=t[2], z=t[3], a=t[0], p=t[1]) for t in theta.reshape(-1, 4)]


def _model(n, fs, comps):
    """Noise-free full-rate model of the components, n samples."""
    if not comps:
        return np.zeros(n)
    return crb.damped_sinusoids(n, fs, [c.f for c in comps], [c.z for c in comps],
                                [c.a for c in comps], [c.p for c in comps])


def _jacobian(n, fs, theta):
    """Jacobian of the full-rate model in the flat parameters."""
    t = theta.reshape(-1, 4)
    return crb.damped_sinusoids_jacobian(n, fs, t[:, 2], np.abs(t[:, 3]), t[:, 0], t[:, 1])


def _trend_basis(n: int) -> np.ndarray:
    """Orthonormal basis (n, 3) of a constant, a ramp and a parabola over ``n`` samples."""
    u = np.linspace(-1.0, 1.0, n)
    q, _ = np.linalg.qr(np.stack([np.ones(n), u, u * u], axis=1))
    return q


def _nuisance_basis(n: int, fs: float, lines_hz=()) -> np.ndarray:
    """Orthonormal basis of the quadratic baseline and of the hum lines ``lines_hz`` (Hz)."""
    q = _trend_basis(n)
    if len(lines_hz):
        q, _ = np.linalg.qr(np.hstack([q, crb.line_basis(n, fs, lines_hz)]))
    return q


def _refine(x, fs, comps, n_iter=8, rtol=1e-9, nuisance_hz=()):
    """Levenberg-Marquardt least squares of the real model on the full-rate record.

    A quadratic baseline is a nuisance fitted jointly (projected out of the residual and of
    the Jacobian, variable projection): a DC drift or the slow part of 1/f noise would
    otherwise leak into the damping. Three nuisance columns cost a free decay of thousands
    of samples nothing measurable in efficiency. Mains-hum lines in the band (``nuisance_hz``)
    are nuisance columns too: undamped sinusoids of known frequency, so that what the hum
    subtraction left under a mode does not bias it (a line on the mode costs ~1.2x in std).
    """
    n = x.size
    q = _nuisance_basis(n, fs, nuisance_hz)

    def project(v):
        """``v`` with the nuisance lines and baseline projected out."""
        return v - q @ (q.T @ v)

    theta = _params(comps)
    x = project(x)
    r = x - project(_model(n, fs, _unpack(theta)))
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(n_iter):
        J = project(_jacobian(n, fs, theta))
        d = np.sqrt(np.sum(J * J, axis=0)) + 1e-300
        Js = J / d
        g = Js.T @ r
        A = Js.T @ Js
        improved = False
        for _ in range(8):
            try:
                step = linalg.solve(A + lam * np.diag(np.diag(A)), g, assume_a="pos") / d
            except (linalg.LinAlgError, ValueError):
                lam *= 10
                continue
            cand = theta + step
            tq = cand.reshape(-1, 4)
            if np.any(tq[:, 2] <= 0) or np.any(np.abs(tq[:, 3]) >= 1):
                lam *= 10
                continue
            tq[:, 3] = np.abs(tq[:, 3])
            rc = x - project(_model(n, fs, _unpack(cand)))
            cc = float(rc @ rc)
            if cc <= cost:
                theta, r, improved = cand, rc, True
                rel = (cost - cc) / max(cost, 1e-300)
                cost = cc
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if not improved or rel < rtol:
            break
    comps = _unpack(theta)
    for c in comps:
        if c.a < 0:
            c.a, c.p = -c.a, c.p + np.pi
        c.p = float((c.p + np.pi) % (2 * np.pi) - np.pi)
    return comps


# -------------------------------------------------------------------- band estimation


@dataclass
class _BandFit:
    comps: list
    residual: float
    method: str
    window: int
    band: bandfit.Band | None = None   # the decimated band the fit ran on (None: full rate)


def _fit_band(x, fs, fc, tau0, f_keep, noise_std, method, refine, spread_hz=0.0,
              nuisance_hz=(), order=None):
    """Identify the poles near ``fc``; returns _BandFit on the first ``window`` samples.

    ``spread_hz`` is the largest distance of a grouped peak from ``fc``: the passband must
    hold every peak of the group, or a real mode at the group's edge is filtered away and
    the fit locks onto a weaker neighbour (seen with a sidelobe 9 % below a 3.4 kHz mode).
    """
    n_win = int(min(x.size, max(64, _WINDOW_TIME_CONSTANTS * tau0 * fs)))
    xw = x[:n_win]
    dec = max(1, int(n_win // (_DECIMATED_SAMPLES * 1.08)))
    # The passband (0.4 fs/D each side) must hold the band of interest.
    # (a doublet within _PASSBAND_REL of fc, and the mode's own Lorentzian width).
    half_band = max(_PASSBAND_REL * fc, 8 / (2 * np.pi * tau0), 1.2 * spread_hz)
    dec = max(1, min(dec, int(0.4 * fs / max(half_band, 1e-9))))
    n_taps = _TAPS_PER_DECIMATION * dec + 1 if dec > 1 else 1
    if n_win - n_taps < 16 * dec:
        dec = max(1, (n_win // 32))
        n_taps = _TAPS_PER_DECIMATION * dec + 1 if dec > 1 else 1
        if n_win - n_taps < 16:
            dec, n_taps = 1, 1
    # The subspace start needs no more than _MAX_SUBSPACE_SAMPLES band samples (a wide group
    # forces a small decimation: 1600 samples cost an eigenproblem of 534, 0.3 s); the
    # maximum-likelihood polish below uses the whole window.
    n_sub = min(n_win, _MAX_SUBSPACE_SAMPLES * dec + n_taps)
    sub = bandfit.decimate_band(xw[:n_sub], fs, fc, dec, n_taps)
    y, h = sub.y, sub.h
    noise_var = noise_std**2 * float(np.sum(h**2))
    poles = _subspace_poles(y, noise_var, method, order=order)
    fs_d = fs / dec
    comps = []
    lam = np.log(poles.astype(complex)) * fs_d + 2j * np.pi * fc
    c, yhat = _vandermonde_fit(y, poles)
    # Amplitude at the full rate: undo the filter gain at the pole and the 1/2 of cos.
    for lk, ck in zip(lam, c, strict=True):
        if not np.isfinite(lk) or lk.imag <= 0:
            continue
        f, z = _from_pole(lk)
        if not (f_keep[0] <= f <= f_keep[1]) or z <= -1e-3 or z >= 0.5:
            continue
        zf = np.exp(lk / fs) * np.exp(-2j * np.pi * fc / fs)
        gain = np.sum(h * zf ** np.arange(h.size)) if dec > 1 else 1.0
        amp = 2 * ck / gain
        comps.append(_Component(f=f, z=max(z, 1e-7), a=float(abs(amp)),
                                p=float(np.angle(amp))))
    if len(nuisance_hz) and comps:
        # A pole on a hum line that hardly decays over the window is the line (what the hum
        # subtraction left): the refinement carries it as a nuisance, not as a mode.
        t_win = n_win / fs
        lines = np.asarray(nuisance_hz, float)
        hum_like = [cp for cp in comps if np.min(np.abs(lines - cp.f)) < 2.0 / t_win
                    and cp.z * 2 * np.pi * cp.f * t_win < 1.0]
        comps = [cp for cp in comps if cp not in hum_like] or comps
    if not comps:
        return _BandFit([], math.inf, method, n_win)
    # Drop components below the noise: each must carry SNR > 0 dB at the full rate.
    comps = [cp for cp in comps if cp.a > noise_std] or [max(comps, key=lambda cp: cp.a)]
    # The maximum-likelihood polish runs on a finer decimated band of the same window (exact
    # model, white in-band noise: estimator.signal.band), or at the full rate where that
    # band's noise model fails (short windows, bands near 0 Hz).
    fb = bandfit.fit_band(xw, fs, fc, half_band)
    if refine:
        try:
            comps = _polish(xw, fs, fb, comps, nuisance_hz)
        except (linalg.LinAlgError, ValueError, FloatingPointError):
            logger.debug("refinement failed; keeping the subspace estimate")
        comps = [cp for cp in comps if f_keep[0] <= cp.f <= f_keep[1]]
    comps.sort(key=lambda cp: cp.f)
    # Band residual on the decimated data (the exact band model of the components).
    if comps:
        ym = bandfit.band_model(sub, _params(comps))
        resid = float(np.linalg.norm(y - ym) / max(np.linalg.norm(y), 1e-300))
    else:
        resid = math.inf
    return _BandFit(comps, resid, method, n_win, fb)


def _polish(xw, fs, fb, comps, nuisance_hz=(), others=()):
    """Maximum-likelihood polish of a band's components (``others``: other bands' modes)."""
    if fb is None:
        xi = xw - _model(xw.size, fs, list(others)) if others else xw
        return _refine(xi, fs, comps, nuisance_hz=nuisance_hz)
    target = fb.y - bandfit.band_model(fb, _params(others)) if others else None
    theta = bandfit.refine_band(fb, _params(comps), target, lines_hz=nuisance_hz)
    return _unpack(theta)


def _band_residual(fb, comps, target, q):
    """Stacked real residual of ``comps`` in the band ``fb`` (nuisance ``q`` projected out)."""
    y = fb.y if target is None else target
    r = bandfit._stack(y - bandfit.band_model(fb, _params(comps)))
    return r - q @ (q.T @ r) if q.shape[1] else r


def _doublet_score(fb, comp, noise_std, q, target=None):
    """Score statistic of an unresolved doublet in a one-pole band fit (chi-squared, 2 dof).

    Two poles ``lambda_c +/- d/2`` closer than the fit can resolve are, to second order in
    ``d t``, one pole at their amplitude-weighted centre ``lambda_c`` times
    ``1 + c t^2`` (the first-order term moves ``lambda_c``): the one-pole fit leaves the
    component of ``t^2 e^{mu t}`` (``mu = lambda - i wc``) orthogonal to its own Jacobian.
    The statistic is the residual's energy along that 2-D direction over the in-band noise
    variance ``noise_std^2 / (2 D)`` (Rao score test; chi-squared with 2 dof without a doublet).
    """
    theta = _params([comp])
    ym, jc = bandfit.band_model(fb, theta, jacobian=True)
    r = bandfit._stack((fb.y if target is None else target) - ym)
    jac = bandfit._stack(jc)
    w = 2 * np.pi * comp.f
    mu = -comp.z * w + 1j * w * math.sqrt(1 - comp.z**2) - 2j * np.pi * fb.fc   # Eq. (12)
    t = fb.t
    u = t * t * np.exp(mu * t)
    cols = np.stack([bandfit._stack(u), bandfit._stack(1j * u)], axis=1)
    if q.shape[1]:
        r, jac, cols = (v - q @ (q.T @ v) for v in (r, jac, cols))
    qj, _ = np.linalg.qr(jac)
    cols = cols - qj @ (qj.T @ cols)
    qu, _ = np.linalg.qr(cols)
    return float(np.sum((qu.T @ r) ** 2) / (noise_std**2 * fb.noise_scale))


def _resolve_doublet(x, fs, fit, fc, tau0, keep, noise_std, method, nuisance_hz, others,
                     rel_tol):
    """Two poles instead of one where the one-pole fit of a band hides a doublet.

    A doublet split by less than the half-power width (0.05 % at zeta 1e-3) gives one
    singular value over the noise, so the model order test sees one pole, whose frequency is
    the amplitude-weighted centre and whose damping grows by the beat; its bound is that of
    a single mode, several times smaller than the error against the pair's mean. Where
    :func:`_doublet_score` exceeds :data:`_DOUBLET_SCORE`, two poles are fitted (ESPRIT of
    order 2 and two split starts, each polished); they replace the one pole when the cost
    falls by more than :data:`_DOUBLET_LR` in-band noise variances (likelihood ratio, 4 more
    parameters) and they form a doublet (within ``rel_tol``, both over the noise).
    Returns the components (unchanged when the test fails).
    """
    fb = fit.band
    if fb is None or len(fit.comps) != 1:
        return fit.comps
    target = fb.y - bandfit.band_model(fb, _params(others)) if others else None
    q = bandfit.band_nuisance(fb, nuisance_hz)
    if _doublet_score(fb, fit.comps[0], noise_std, q, target) < _DOUBLET_SCORE:
        return fit.comps
    c = fit.comps[0]
    s2 = noise_std**2 * fb.noise_scale
    r1 = _band_residual(fb, fit.comps, target, q)
    cost1 = float(r1 @ r1)
    starts = []
    try:
        f2 = _fit_band(x, fs, fc, tau0, keep, noise_std, method, False,
                       nuisance_hz=nuisance_hz, order=2)
        if len(f2.comps) == 2:
            starts.append(f2.comps)
    except (linalg.LinAlgError, ValueError):
        pass
    split = 0.3 / (np.pi * tau0)   # 0.3 of the half-power width 2 zeta f
    for share in (0.6, 0.4):
        starts.append([_Component(f=c.f - split / 2, z=c.z, a=share * c.a, p=c.p),
                       _Component(f=c.f + split / 2, z=c.z, a=(1 - share) * c.a, p=c.p)])
    best, best_cost = None, cost1 - _DOUBLET_LR * s2
    for st in starts:
        try:
            comps = sorted(_polish(x[:fit.window], fs, fb, st, nuisance_hz, others),
                           key=lambda cp: cp.f)
        except (linalg.LinAlgError, ValueError, FloatingPointError):
            continue
        if (len(comps) != 2 or not all(keep[0] <= cp.f <= keep[1] for cp in comps)
                or comps[1].f - comps[0].f >= rel_tol * comps[0].f
                or min(cp.a for cp in comps) <= noise_std
                or max(cp.z for cp in comps) >= _MAX_DAMPING_RATIO):
            continue
        r2 = _band_residual(fb, comps, target, q)
        cost2 = float(r2 @ r2)
        if cost2 < best_cost:
            best, best_cost = comps, cost2
    if best is None:
        return fit.comps
    logger.debug("unresolved doublet at %.2f Hz: two poles %.3f / %.3f Hz (cost %.1f -> %.1f "
                 "noise variances)", c.f, best[0].f, best[1].f, cost1 / s2, best_cost / s2)
    return best


def _crb_std(comps, n, fs, noise_std, nuisance_hz=(), band=None):
    """CRB stds (frequency Hz, damping ratio) of a band's components, and the full bound.

    With ``band`` the bound is that of the decimated band the fit used (white in-band noise,
    baseline and hum lines projected out); otherwise that of the full-rate window.
    """
    try:
        if band is not None:
            b = bandfit.band_bound(band, _params(comps), noise_std, nuisance_hz)
        else:
            b = crb.cramer_rao_bound(n, fs, [c.f for c in comps], [c.z for c in comps],
                                     [c.a for c in comps], noise_std, [c.p for c in comps],
                                     nuisance_frequencies_hz=nuisance_hz)
        return b.frequency_std_hz, b.damping_ratio_std, b.covariance
    except ValueError:
        return np.full(len(comps), np.inf), np.full(len(comps), np.inf), None


# ----------------------------------------------------------------------- one segment


def _band_edges(peaks, f_range, rel=0.15):
    """Group nearby peaks; return [(fc, (lo, hi))] with keep-bands between groups."""
    groups: list[list[tuple[float, float]]] = []
    for p in peaks:
        if groups and p[0] - groups[-1][-1][0] < rel * p[0]:
            groups[-1].append(p)
        else:
            groups.append([p])
    out = []
    for gp in groups:
        g = [p[0] for p in gp]
        fc = 0.5 * (g[0] + g[-1])
        lo = max(f_range[0], g[0] * (1 - rel / 2))
        hi = min(f_range[1], g[-1] * (1 + rel / 2))
        strongest = max(gp, key=lambda p: p[1])[0]
        out.append((fc, (lo, hi), g, strongest))
    return out


def _identify_one(x, fs, noise_std, f_range, method, refine, doublet_rel_tol, rng,
                  n_bootstrap, noise_at=None, hum_lines=()):
    """Modes of one DC-free decay in f_range, and the warnings raised.

    ``noise_at(f_hz, half_band_hz)`` gives the in-band noise std of coloured noise (None:
    white, ``noise_std`` everywhere); ``hum_lines`` are mains-hum frequencies, Hz, fitted as
    nuisance lines in the bands they fall in.
    """
    warns: list[str] = []
    refine = refine and method not in ("prony", "halfpower")  # prony is shown as it is
    # Model every strong peak, report those in f_range: a strong mode outside the range would
    # otherwise leak into the full-rate fit of the modes inside it.
    full = (min(f_range[0], BAND_FLOOR_HZ), max(f_range[1], BAND_TOP_FRACTION_OF_FS * fs))
    peaks = _find_peaks(x, fs, full)
    spectrum = _spectrum(x, fs, pad=2)   # shared by the bands' half-power starts
    if not any(f_range[0] <= p[0] <= f_range[1] for p in peaks):
        peaks = sorted(peaks + _find_peaks(x, fs, f_range))
    if not peaks:
        return [], warns
    bands = _band_edges(peaks, full)
    results, fits = _fit_bands(x, fs, noise_std, f_range, method, refine, rng, n_bootstrap,
                               noise_at, hum_lines, bands, spectrum, warns)
    if refine:
        _refine_fits(x, fs, fits, doublet_rel_tol)
    band_cov: dict[int, tuple[np.ndarray, int]] = {}  # id(Mode) -> (its band's CRB, index)
    results.extend(_fits_to_modes(x, fs, fits, f_range, method, rng, n_bootstrap, band_cov))
    results = _without_spurious(results, f_range)
    return _merge_doublets(results, doublet_rel_tol, band_cov), warns


def _fit_bands(x, fs, noise_std, f_range, method, refine, rng, n_bootstrap, noise_at,
               hum_lines, bands, spectrum, warns):
    """First fit of every band: (half-power modes, list of band fits with their context)."""
    results: list[Mode] = []
    fits = []
    for fc, keep, group, strongest in bands:
        inside = keep[1] >= f_range[0] and keep[0] <= f_range[1]
        if not inside and (method == "halfpower" or not refine):
            continue
        f0, z0, _, ok = _halfpower_peak(x, fs, strongest, pad=2, spectrum=spectrum)
        tau_rec = x.size / fs
        z0 = max(z0, 1.0 / (2 * np.pi * f0 * tau_rec), 1e-6)
        tau0 = 1.0 / (2 * np.pi * f0 * z0)
        # The band's noise: the in-band level of coloured noise, and the hum lines in it.
        pad = _PASSBAND_REL * fc
        lines = tuple(f for f in hum_lines if keep[0] - pad <= f <= keep[1] + pad)
        sigma_b = noise_std if noise_at is None else float(noise_at(fc, max(pad, 2 / tau0)))
        if method == "halfpower":
            fit = _halfpower_band(x, fs, group, keep, noise_std, rng, n_bootstrap, warns)
            results.extend(fit)
            continue
        names = ("esprit", "pencil") if method == "auto" else (method,)
        best = None
        # With several bands, the maximum-likelihood polish runs once, in the second pass
        # below (each band with the others subtracted); polishing here too doubled the cost
        # for no measurable gain.
        polish_now = refine and inside and len(bands) == 1
        for name in names:
            # auto: ESPRIT, and the matrix pencil only when ESPRIT fails or finds nothing.
            try:
                best = _fit_band(x, fs, fc, tau0, keep, sigma_b, name, polish_now,
                                 spread_hz=max(abs(g - fc) for g in group),
                                 nuisance_hz=lines)
            except (linalg.LinAlgError, ValueError) as exc:
                logger.debug("%s failed in band %.1f Hz: %s", name, fc, exc)
                continue
            if best.comps:
                break
        if best is not None and best.comps:
            fits.append((best, fc, tau0, keep, inside, sigma_b, lines))
    return results, fits


def _refine_fits(x, fs, fits, doublet_rel_tol) -> None:
    """Polish each band with the others subtracted, then try a doublet in one-pole bands."""
    if len(fits) > 1:
        # Each band again with the other bands' modes subtracted (their leakage would bias it).
        for i, (fit, *_rest, inside, _sb, lines) in enumerate(fits):
            if not inside:
                continue
            others = [c for j, (g, *_r) in enumerate(fits) if j != i for c in g.comps]
            fit.comps = sorted(_polish(x[:fit.window], fs, fit.band, fit.comps, lines, others),
                               key=lambda cp: cp.f)
    for i, (fit, fc, tau0, keep, inside, sigma_b, lines) in enumerate(fits):
        if inside and len(fit.comps) == 1:
            others = [c for j, (g, *_r) in enumerate(fits) if j != i for c in g.comps]
            fit.comps = _resolve_doublet(x, fs, fit, fc, tau0, keep, sigma_b, fit.method,
                                         lines, others, doublet_rel_tol)


def _fits_to_modes(x, fs, fits, f_range, method, rng, n_bootstrap, band_cov) -> list[Mode]:
    """The in-range modes of the band fits with their stds (CRB, or bootstrap for prony).

    Fills ``band_cov`` with id(Mode) -> (its band's CRB covariance, index in it).
    """
    results: list[Mode] = []
    for best, fc, tau0, keep, inside, sigma_b, lines in fits:
        best.comps = [c for c in best.comps if f_range[0] <= c.f <= f_range[1]]
        if not inside or not best.comps:
            continue
        cov = None
        if best.method == "prony":
            fstd, zstd = _bootstrap_std(x, fs, best, sigma_b, fc, tau0, keep, "prony",
                                        rng, n_bootstrap)
        else:
            fstd, zstd, cov = _crb_std(best.comps, best.window, fs, sigma_b, lines, best.band)
        used = "auto:" + best.method if method == "auto" else best.method
        for k, (cp, fs_, zs_) in enumerate(zip(best.comps, fstd, zstd, strict=True)):
            mode = Mode(frequency_hz=float(cp.f), damping_ratio=float(cp.z),
                        frequency_std_hz=float(fs_), damping_ratio_std=float(zs_),
                        amplitude=float(cp.a), snr_db=float(20 * np.log10(cp.a / sigma_b)),
                        residual=float(best.residual), method=used, phase_rad=float(cp.p))
            results.append(mode)
            if cov is not None:
                band_cov[id(mode)] = (cov, k)
    return results


def _without_spurious(results, f_range) -> list[Mode]:
    """The modes in f_range that are structural, in ascending frequency."""
    results = [m for m in results if f_range[0] <= m.frequency_hz <= f_range[1]]
    # A pole damped faster than _MAX_DAMPING_RATIO is not a structural mode: it is the fit
    # absorbing the impact transient or a spectral sidelobe (seen at zeta ~ 0.75).
    # Likewise a pole whose initial amplitude is below the noise std (SNR < 0 dB) in a band
    # the fit cannot explain: a noise peak, not a mode.
    junk = [m for m in results if m.damping_ratio > _MAX_DAMPING_RATIO or m.snr_db < 0.0]
    if junk:
        logger.debug("dropped %d spurious poles: %s", len(junk),
                     [(round(m.frequency_hz, 1), round(m.damping_ratio, 3), round(m.snr_db, 1))
                      for m in junk])
        results = [m for m in results if m not in junk]
    results.sort(key=lambda m: m.frequency_hz)
    return results


def _bootstrap_std(x, fs, fit, noise_std, fc, tau0, keep, method, rng, n_boot):
    """Parametric-bootstrap RMS errors (f, zeta) of a band fit at the noise level."""
    n = x.size
    base = _model(n, fs, fit.comps)
    fv, zv = [], []
    for _ in range(n_boot):
        xb = base + rng.normal(0.0, noise_std, n)
        try:
            fb = _fit_band(xb, fs, fc, tau0, keep, noise_std, method, False)
        except (linalg.LinAlgError, ValueError):
            continue
        if len(fb.comps) != len(fit.comps):
            continue
        fv.append([c.f for c in fb.comps])
        zv.append([c.z for c in fb.comps])
    if len(fv) < 3:
        return np.full(len(fit.comps), np.inf), np.full(len(fit.comps), np.inf)
    fv, zv = np.array(fv), np.array(zv)
    f0 = np.array([c.f for c in fit.comps])
    z0 = np.array([c.z for c in fit.comps])
    # RMS about the fitted value: includes the estimator's bias, not only its spread.
    return np.sqrt(np.mean((fv - f0) ** 2, axis=0)), np.sqrt(np.mean((zv - z0) ** 2, axis=0))


def _halfpower_band(x, fs, group, keep, noise_std, rng, n_boot, warns):
    """Half-power modes of a band's peaks, with bootstrap stds."""
    out = []
    for fpk in group:
        f0, z0, a0, ok = _halfpower_peak(x, fs, fpk)
        if not ok or z0 <= 0:
            continue
        tau = 1.0 / (2 * np.pi * f0 * z0)
        window = None
        if x.size / fs < 4 * tau:
            msg = (f"half-power at {f0:.1f} Hz: the record ({x.size / fs:.3g} s) is shorter "
                   f"than 4 decay time constants ({4 * tau:.3g} s); the estimate is biased. "
                   "An exponential window was applied and its damping subtracted.")
            warns.append(msg)
            logger.warning(msg)
            window = x.size / fs / math.log(100.0)
            f0, z0, a0, ok = _halfpower_peak(x, fs, fpk, window_tau_s=window)
            if not ok:
                continue
        comps = [_Component(f=f0, z=max(z0, 1e-7), a=a0, p=0.0)]
        # Parametric bootstrap of the half-power estimator at the measured noise level.
        base = _model(x.size, fs, comps)
        fv, zv = [], []
        for _ in range(n_boot):
            fb, zb, _, okb = _halfpower_peak(base + rng.normal(0.0, noise_std, x.size), fs,
                                             f0, window_tau_s=window)
            if okb:
                fv.append(fb)
                zv.append(zb)
        fstd = float(np.sqrt(np.mean((np.array(fv) - f0) ** 2))) if len(fv) > 2 else math.inf
        zstd = float(np.sqrt(np.mean((np.array(zv) - z0) ** 2))) if len(zv) > 2 else math.inf
        # Half-power cannot split a doublet: both FFT peaks may land on one estimate.
        duplicate = any(abs(m.frequency_hz - f0) < 1e-9 * f0 for m in out)
        if keep[0] <= f0 <= keep[1] and not duplicate:
            out.append(Mode(frequency_hz=f0, damping_ratio=float(z0), frequency_std_hz=fstd,
                            damping_ratio_std=zstd, amplitude=a0,
                            snr_db=float(20 * np.log10(a0 / noise_std)), residual=math.nan,
                            method="halfpower"))
    return out


def _merge_doublets(modes, rel_tol, band_cov=None):
    """Pair adjacent modes closer than ``rel_tol`` into doublets (see :func:`_combine_doublet`)."""
    band_cov = band_cov or {}
    out: list[Mode] = []
    i = 0
    while i < len(modes):
        m = modes[i]
        if (i + 1 < len(modes) and
                modes[i + 1].frequency_hz - m.frequency_hz < rel_tol * m.frequency_hz):
            out.append(_combine_doublet(m, modes[i + 1], band_cov.get(id(m)),
                                        band_cov.get(id(modes[i + 1]))))
            i += 2
        else:
            out.append(m)
            i += 1
    return out


def _combine_doublet(m1: Mode, m2: Mode, cov1=None, cov2=None) -> Mode:
    """The mean of a doublet's two peaks (the value the inversion uses), see DOUBLET_CHOICE.

    With both peaks from one band fit, the stds of the means come from the two-mode
    Cramér-Rao bound including the correlation of the peaks (``cov1``/``cov2``: the band's
    covariance and each peak's index in it); otherwise the peaks are taken as independent.
    """
    fvar = 0.25 * (m1.frequency_std_hz**2 + m2.frequency_std_hz**2)
    zvar = 0.25 * (m1.damping_ratio_std**2 + m2.damping_ratio_std**2)
    if cov1 is not None and cov2 is not None and cov1[0] is cov2[0]:
        c, i, j = cov1[0], cov1[1], cov2[1]
        # Parameter order (A, phi, f, zeta) per component (estimator.signal.crb).
        fi, fj, zi, zj = 4 * i + 2, 4 * j + 2, 4 * i + 3, 4 * j + 3
        fvar = 0.25 * (c[fi, fi] + c[fj, fj] + 2 * c[fi, fj])
        zvar = 0.25 * (c[zi, zi] + c[zj, zj] + 2 * c[zi, zj])
    return replace(
        m1,
        frequency_hz=0.5 * (m1.frequency_hz + m2.frequency_hz),
        damping_ratio=0.5 * (m1.damping_ratio + m2.damping_ratio),
        frequency_std_hz=float(math.sqrt(max(fvar, 0.0))),
        damping_ratio_std=float(math.sqrt(max(zvar, 0.0))),
        amplitude=m1.amplitude + m2.amplitude,
        snr_db=float(20 * np.log10(10 ** (m1.snr_db / 20) + 10 ** (m2.snr_db / 20))),
        residual=max(m1.residual, m2.residual),
        doublet=(m1, m2),
        doublet_split_hz=m2.frequency_hz - m1.frequency_hz,
    )


# -------------------------------------------------------------------------- combining


def _combine_hits(per_hit: list[list[Mode]], rel_tol: float) -> list[Mode]:
    """Inverse-variance weighted mean per mode over the hits, Birge-ratio inflated."""
    flat = sorted((m for modes in per_hit for m in modes), key=lambda m: m.frequency_hz)
    groups: list[list[Mode]] = []
    for m in flat:
        if groups and m.frequency_hz - groups[-1][-1].frequency_hz < rel_tol * m.frequency_hz:
            groups[-1].append(m)
        else:
            groups.append([m])
    out = []
    for g in groups:
        g = _without_partial_doublets(g)
        if len(g) == 1:
            out.append(g[0])
            continue
        f, fstd, fsc = _weighted([m.frequency_hz for m in g], [m.frequency_std_hz for m in g])
        z, zstd, zsc = _weighted([m.damping_ratio for m in g],
                                 [m.damping_ratio_std for m in g])
        best = max(g, key=lambda m: m.snr_db)
        out.append(replace(
            best, frequency_hz=f, frequency_std_hz=fstd, damping_ratio=z, damping_ratio_std=zstd,
            amplitude=float(np.mean([m.amplitude for m in g])),
            snr_db=float(np.mean([m.snr_db for m in g])),
            residual=float(np.mean([m.residual for m in g])), n_hits=len(g),
            frequency_scatter_hz=fsc, damping_ratio_scatter=zsc))
    return out


def _without_partial_doublets(group: list[Mode]) -> list[Mode]:
    """A group's modes without single peaks that are one peak of another hit's doublet.

    A hit that resolves only one peak of a doublet (a weak late hit, or a beat near the noise
    taken for a hit) reports that peak, not the pair's mean: averaging it with the other hits'
    means pulled the mean by up to half the split, and the Birge ratio of the two inflated the
    std 1764-fold (1 % split at zeta 1.27e-4, 50 dB, seed [99, 0] of the doublet benchmark).
    """
    pairs = [m for m in group if m.doublet is not None]
    if not pairs or len(pairs) == len(group):
        return group
    kept = []
    for m in group:
        if m.doublet is None:
            d_peak = min(abs(m.frequency_hz - q.frequency_hz) for d in pairs for q in d.doublet)
            d_mean = min(abs(m.frequency_hz - d.frequency_hz) for d in pairs)
            if d_peak < d_mean:
                logger.debug("hit mode at %.3f Hz is one peak of a doublet: left out of the "
                             "pair's mean", m.frequency_hz)
                continue
        kept.append(m)
    return kept


def _weighted(values, stds):
    """Inverse-variance mean, its Birge-inflated std and the scatter of values."""
    v = np.asarray(values, float)
    s = np.asarray(stds, float)
    scatter = float(np.std(v, ddof=1))
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        return float(np.mean(v)), scatter / math.sqrt(v.size), scatter
    w = 1 / s**2
    mean = float(np.sum(w * v) / np.sum(w))
    std = float(1 / math.sqrt(np.sum(w)))
    birge2 = float(np.sum(w * (v - mean) ** 2) / (v.size - 1))
    # The scatter says the per-hit stds are too small: inflate (never deflate).
    return mean, std * math.sqrt(max(1.0, birge2)), scatter


# ------------------------------------------------------------------------- public API


def _check_method(method):
    """The method name, or IdentificationError."""
    if method not in METHODS:
        raise IdentificationError(f"method must be one of {METHODS}, got {method!r}")
    return method


def _check_range(f_range_hz, fs):
    """Validated search band, Hz (default BAND_FLOOR_HZ to BAND_TOP_FRACTION_OF_FS * fs)."""
    if f_range_hz is None:
        return (BAND_FLOOR_HZ, BAND_TOP_FRACTION_OF_FS * fs)
    lo, hi = as_range(f_range_hz, "f_range_hz", error=IdentificationError)
    if lo < 0:
        raise IdentificationError(f"f_range_hz must not be negative, got ({lo:g}, {hi:g})")
    if lo >= BAND_TOP_FRACTION_OF_FS * fs:
        check_band_below_nyquist((lo, hi), fs)
    if hi > fs / 2:
        raise IdentificationError(f"f_range_hz ({lo:g}, {hi:g}) Hz reaches above the Nyquist "
                                  f"frequency {fs / 2:g} Hz of a {fs:g} Hz recording")
    return lo, hi


def check_band_below_nyquist(band_hz, fs_hz) -> None:
    """Check that a record's rate can hold a band (8 and 16 kHz phone rates hold low bolts).

    Parameters
    ----------
    band_hz : (float, float)
        Band that must be observed, Hz.
    fs_hz : float
        Sampling rate, Hz.

    Raises
    ------
    IdentificationError
        When the band's low edge lies above ``BAND_TOP_FRACTION_OF_FS * fs_hz`` (where the
        converter's anti-alias filter removes it); the message names the band and the rate.
    """
    lo, hi = band_hz
    top = BAND_TOP_FRACTION_OF_FS * fs_hz
    if lo >= top:
        need = lo / BAND_TOP_FRACTION_OF_FS
        raise IdentificationError(
            f"the band {lo:.0f}-{hi:.0f} Hz lies above what a {fs_hz:g} Hz recording holds "
            f"(its anti-alias filter cuts at about {top:.0f} Hz, Nyquist {fs_hz / 2:.0f} Hz): "
            f"record at {need:.0f} Hz or more")


def identify_segment(samples, fs, noise_std, f_range_hz=None, method="auto", *,
                     refine=True, doublet_rel_tol=0.02, rng=None,
                     n_bootstrap=_N_BOOTSTRAP) -> list[Mode]:
    """Identify the modes of one DC-free free decay that starts at sample 0.

    Parameters
    ----------
    samples : array_like
        The decay, signal units, starting at the impact.
    fs : float
        Sampling rate, Hz.
    noise_std : float
        White-noise std, signal units.
    f_range_hz : (float, float), optional
        Band searched, Hz; default 20 Hz to 0.45 fs.
    method : str
        One of :data:`METHODS`.
    refine : bool
        Polish the subspace estimate by full-rate least squares (maximum likelihood).
    doublet_rel_tol : float
        Two poles closer than this fraction of their frequency form a doublet.
    rng : numpy.random.Generator, optional
        For the bootstrap of ``"halfpower"`` and ``"prony"``; default seeded 0.
    n_bootstrap : int
        Bootstrap replicas.

    Returns
    -------
    list of Mode
        Ascending frequency (may be empty).
    """
    x = as_finite_array(samples, "samples", error=SignalError)
    fs = as_positive(fs, "fs", error=SignalError)
    sigma = as_positive(noise_std, "noise_std", error=SignalError)
    modes, _ = _identify_one(x, fs, sigma, _check_range(f_range_hz, fs), _check_method(method),
                             refine, doublet_rel_tol, rng or np.random.default_rng(0),
                             n_bootstrap)
    return modes


def identify(signal, fs, f_range_hz=None, method="auto", *, force=None, refine=True,
             doublet_rel_tol=0.02, hit_match_rel_tol=0.01, rng=None,
             n_bootstrap=_N_BOOTSTRAP, segmentation_kwargs=None,
             impact_guard_s=_IMPACT_GUARD_S) -> Identification:
    """Identify the modes of a tap-test recording.

    Parameters
    ----------
    signal : array_like or Recording
        Samples (1-D), signal units; an object with a ``samples`` attribute is accepted.
    fs : float
        Sampling rate, Hz.
    f_range_hz : (float, float), optional
        Band in which modes are returned, Hz; default 20 Hz to 0.45 fs.
    method : {"auto", "esprit", "pencil", "prony", "halfpower"}
        ``"auto"`` runs ESPRIT in each band and the matrix pencil only where ESPRIT fails
        (a linear-algebra error) or finds no pole in the band.
    force : array_like, optional
        Hammer force channel used to find the hits (see :func:`estimator.signal.hits.segment_hits`).
    refine : bool
        Polish the subspace estimate by full-rate least squares (maximum likelihood).
    doublet_rel_tol : float
        Two poles closer than this fraction of their frequency are one doublet mode.
    hit_match_rel_tol : float
        Modes of different hits closer than this fraction are the same mode.
    rng : numpy.random.Generator, optional
        For the bootstraps of ``"halfpower"`` and ``"prony"``; default seeded 0.
    n_bootstrap : int
        Bootstrap replicas.
    segmentation_kwargs : dict, optional
        Extra keywords for :func:`estimator.signal.hits.segment_hits`.
    impact_guard_s : float
        Time skipped after each hit's onset before the free decay is fitted, s. The onset
        pick lands inside the hammer pulse, where the response is forced, not free; fitting
        those samples gave the lowest mode of a 3.5 kHz bolt a damping ratio 200 times too
        large in a synthetic test. The default 0.5 ms covers a steel to a plastic tip.

    Returns
    -------
    Identification
        Sequence of :class:`Mode` in ascending frequency.

    Raises
    ------
    SignalError
        If the signal is invalid or holds no hit.
    IdentificationError
        If the method or band is invalid, or no mode is found in the band.
    """
    if hasattr(signal, "samples"):
        signal = signal.samples
    fs = as_positive(fs, "fs", error=SignalError)
    method = _check_method(method)
    band = _check_range(f_range_hz, fs)
    rng = rng or np.random.default_rng(0)
    seg_kw = dict(segmentation_kwargs or {})
    seg = segment_hits(signal, fs, force=force, **seg_kw)
    guard = int(round(as_nonnegative(impact_guard_s, "impact_guard_s", error=SignalError)
                      * fs))
    args = (fs, band, method, refine, doublet_rel_tol, rng, n_bootstrap, guard)
    per_hit, hits, warns = _identify_hits(seg, *args)
    if seg.hum is not None and refine and method != "halfpower" and "hum" not in seg_kw:
        # The hum fit weights the loud hit down, so the mains frequency is measured on a
        # shorter record: 158 microhertz rms under an 800 Hz tap (47 without it), 2.5 mHz at
        # the 16th harmonic, a drifting line left under the mode (zeta 1.46x the bound,
        # 1.31x with the exact mains frequency). Again on the record with the modes
        # subtracted, where the hit no longer needs down-weighting.
        x = np.asarray(signal, dtype=np.float64)
        clean = x - _hits_model(x.size, fs, hits, guard)
        # The impact and the guard after it are not free decay (the model's residual there
        # was ~100 noise stds, a broadband spike that moved every line): the first hum there.
        first = seg.hum.waveform(x.size, fs) + float(np.median(clean))
        for h in hits:
            lo, hi = max(0, h.start_index - guard), min(x.size, h.start_index + guard)
            clean[lo:hi] = first[lo:hi]
        hum2 = find_mains_hum(clean, fs)
        # (A second estimate far from the first is not a refinement of it: keep the first.)
        if (hum2 is not None and hum2.harmonics.size
                and abs(hum2.fundamental_hz - seg.hum.fundamental_hz) < 0.05):
            try:
                seg2 = segment_hits(signal, fs, force=force, hum=hum2, **seg_kw)
            except SignalError as exc:
                logger.debug("second hum pass dropped: %s", exc)
            else:
                per_hit, hits, warns = _identify_hits(seg2, *args)
                seg = seg2
    modes = _combine_hits([m for m in per_hit if m], hit_match_rel_tol)
    if not modes:
        why = [w for w in warns if "no longer honest" in w]
        raise IdentificationError(f"no mode found in the band {band[0]:.1f}-{band[1]:.1f} Hz"
                                  + (": " + "; ".join(why) if why else ""))
    resolved = modes[0].method if method == "auto" else method
    return Identification(modes=tuple(sorted(modes, key=lambda m: m.frequency_hz)),
                          method=resolved, hits=tuple(hits), warnings=tuple(warns),
                          noise_std=seg.noise_std, fs_hz=fs)


def _identify_hits(seg, fs, band, method, refine, doublet_rel_tol, rng, n_bootstrap, guard):
    """Modes of each hit of a segmentation: (per-hit mode lists, HitIdentifications, warnings)."""
    warns = list(seg.warnings)
    per_hit, hits = [], []
    noise_at = None if seg.noise_is_white else seg.band_noise_std
    hum_lines = () if seg.hum is None else tuple(
        seg.hum.all_lines_hz(seg.hum.frequencies_hz.max() + 1.0))
    for s in seg.segments:
        samples = s.samples[guard:] if s.samples.size > 4 * guard else s.samples
        modes, w = _identify_one(samples, fs, s.noise_std, band, method, refine,
                                 doublet_rel_tol, rng, n_bootstrap, noise_at, hum_lines)
        modes = _screen_low_snr(modes, f"hit {len(hits) + 1} at {s.start_index / fs:.4f} s", w,
                                fs, samples.size / fs)
        warns.extend(w)
        per_hit.append(modes)
        hits.append(HitIdentification(modes=tuple(modes), start_index=s.start_index,
                                      stop_index=s.stop_index, noise_std=s.noise_std,
                                      warnings=tuple(w)))
    return per_hit, hits, warns


def _hits_model(n, fs, hits, guard):
    """The identified modes of every hit over a record of ``n`` samples (each from its fit's
    start, ``guard`` samples after the hit's segment start), signal units."""
    out = np.zeros(n)
    for h in hits:
        start = h.start_index + (guard if h.stop_index - h.start_index > 4 * guard else 0)
        if start >= n:
            continue
        comps = [c for m in h.modes for c in (m.doublet or (m,))]
        if comps:
            out[start:] += crb.damped_sinusoids(
                n - start, fs, [c.frequency_hz for c in comps],
                [c.damping_ratio for c in comps], [c.amplitude for c in comps],
                [c.phase_rad for c in comps])
    return out


def decay_snr_db(mode: Mode, fs_hz: float, duration_s: float = math.inf) -> float:
    """SNR of a mode integrated over its decay, dB: energy over the noise variance.

    ``sum_n (A e^{-zeta w t_n} cos(...))^2 / sigma^2 = A^2 fs tau (1 - e^{-2 T / tau}) /
    (4 sigma^2)`` for decay time ``tau = 1 / (zeta w)`` and record ``T``: the peak SNR
    (``Mode.snr_db``) plus ``10 log10(fs tau_eff / 4)``. The bound's validity depends on it,
    not on the peak SNR alone.

    Parameters
    ----------
    mode : Mode
    fs_hz : float
        Sampling rate, Hz.
    duration_s : float
        Length of the decay fitted, s.

    Returns
    -------
    float
        dB.
    """
    tau = 1.0 / (2 * np.pi * mode.frequency_hz * max(mode.damping_ratio, 1e-12))
    tau_eff = tau * -math.expm1(-2.0 * duration_s / tau) if math.isfinite(duration_s) else tau
    return float(mode.snr_db + 10 * math.log10(max(fs_hz * tau_eff / 4, 1e-300)))


def _screen_low_snr(modes: list[Mode], hit: str, warns: list[str], fs: float = math.nan,
                    duration_s: float = math.inf) -> list[Mode]:
    """Warn on modes under LOW_SNR_WARN_DB; drop (with a message) those under
    LOW_SNR_ERROR_DB peak SNR or LOW_DECAY_SNR_ERROR_DB integrated over the decay."""
    kept = []
    for m in modes:
        e_db = decay_snr_db(m, fs, duration_s) if math.isfinite(fs) else math.inf
        if m.snr_db < LOW_SNR_ERROR_DB or e_db < LOW_DECAY_SNR_ERROR_DB:
            why = (f"SNR {m.snr_db:.1f} dB, below {LOW_SNR_ERROR_DB:g} dB"
                   if m.snr_db < LOW_SNR_ERROR_DB else
                   f"SNR {e_db:.1f} dB over its decay (peak {m.snr_db:.1f} dB), below "
                   f"{LOW_DECAY_SNR_ERROR_DB:g} dB")
            msg = (f"{hit}: the mode at {m.frequency_hz:.1f} Hz has {why} where its std is "
                   "no longer honest; left out")
            warns.append(msg)
            logger.warning(msg)
            continue
        if m.snr_db < LOW_SNR_WARN_DB:
            msg = (f"{hit}: the mode at {m.frequency_hz:.1f} Hz has a low SNR "
                   f"({m.snr_db:.1f} dB < {LOW_SNR_WARN_DB:g} dB)")
            warns.append(msg)
            logger.warning(msg)
        kept.append(m)
    return kept


def select_bolt_mode(identification, band_hz) -> Mode:
    """Pick the bolt's lowest bending mode: the lowest mode inside the predicted band.

    Peaks outside ``band_hz`` (the structure, the axial mode, higher bending modes) are
    rejected. Take the band from ``BoltModel.frequency_band_hz(mode=1)``: the model's first
    bending frequency over the config's tension range, widened by a margin.

    Parameters
    ----------
    identification : Identification or sequence of Mode
        Identified modes.
    band_hz : (float, float)
        Predicted band of the first bending mode, Hz.

    Returns
    -------
    Mode
        The lowest mode in the band (a doublet's combined value when split).

    Raises
    ------
    IdentificationError
        If no identified mode lies in ``band_hz`` (the message names the band).
    """
    lo, hi = as_range(band_hz, "band_hz", error=IdentificationError)
    inside = [m for m in identification if lo <= m.frequency_hz <= hi]
    if not inside:
        found = ", ".join(f"{m.frequency_hz:.1f}" for m in identification) or "none"
        raise IdentificationError(f"no mode in the bolt's band {lo:.1f}-{hi:.1f} Hz "
                                  f"(found: {found} Hz)")
    return min(inside, key=lambda m: m.frequency_hz)


