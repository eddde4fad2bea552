"""The decimated complex band of a free decay: exact model, least-squares fit and its bound.

A band of a real record ``x`` (``fs`` Hz) around ``fc`` Hz is mixed to 0 Hz, low-pass
filtered by a short *anti-causal* FIR ``h`` (Kaiser-windowed, cutoff ``0.4 fs / D``) and
decimated by ``D``:

    y[m] = sum_j h[j] x[m D + j] exp(-i wc (m D + j) / fs),     wc = 2 pi fc.

For one damped sinusoid ``x = A e^{-zeta w t} cos(w_d t + phi) = (A/2)(e^{i phi} e^{lambda t} +
e^{-i phi} e^{conj(lambda) t})`` with the pole of paper Eq. (12), ``lambda = -zeta w + i w
sqrt(1 - zeta^2)``, every output is *exactly*

    y[m] = (A/2) e^{i phi} G(mu+) e^{mu+ t_m} + (A/2) e^{-i phi} G(mu-) e^{mu- t_m},
    mu+ = lambda - i wc,  mu- = conj(lambda) - i wc,  t_m = m D / fs,
    G(mu) = sum_j h[j] e^{mu j / fs}

(the filter only looks forward, so a decay that starts at sample 0 stays a sum of
exponentials). The model and its Jacobian therefore cost ``O(M K)`` for ``M ~ 240`` outputs
instead of ``O(N K)`` for the ``N`` full-rate samples (48 000 for a 1 s record at 48 kHz).

Noise: white noise of std ``sigma`` at the full rate becomes, in the band, circular complex
noise whose spectrum at the mode is ``sigma^2 / D`` per output (the filter's gain is 1 in the
passband and the aliases fall in its stopband). Where a mode carries its information the
band noise is therefore white with variance ``sigma^2 / (2 D)`` in each of the real and
imaginary parts: the least-squares fit of the stacked real and imaginary parts is the
maximum-likelihood estimate, and ``J^T J 2 D / sigma^2`` is the Fisher information (the bound
then equals the full-rate bound up to the few filter lengths at the end of the window, whose
information the last outputs only partly hold).

Nuisance terms: mains-hum lines of known frequency in the band are decimated the same way,
analytically, and projected out with real coefficients (variable projection); the quadratic
baseline is removed from the full-rate window before the band is cut (:func:`fit_band`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy import linalg
from scipy import signal as sps

from estimator.signal import crb

__all__ = ["Band", "fir_taps", "fit_band", "noncircularity", "passband_gain", "decimate_band",
           "band_model",
           "band_nuisance", "refine_band", "band_bound"]

# Smallest decimation for which the band noise is circular and white at the mode (below it
# the full-rate fit is cheap anyway).
MIN_DECIMATION = 4


# The fit's band: a short filter (the first and last half-length of the window's samples are
# only partly seen by the outputs, which costs the bound ~ half-length / decay time) whose
# stopband (~30 dB) still makes the noise aliased onto the mode negligible; ~1000 outputs.
# A Monte Carlo (300 seeds, 866/2343/4515 Hz, 1-8 decay times) gave the same RMSE over the
# full-rate bound (0.98-1.03) for 2000 outputs with 4 D taps, 1000 with 3 D and 1000 with
# 2 D; the band's own bound is 0.4-1.3 % above the full-rate one.
FIT_TAPS_PER_DECIMATION = 3
FIT_KAISER_BETA = 3.0
FIT_OUTPUTS = 1000
_MAX_NONCIRCULARITY = 1e-2
_MIN_PASSBAND_POWER = 0.98


@lru_cache(maxsize=256)
def fir_taps(n_taps: int, decimation: int, beta: float = 6.0) -> np.ndarray:
    """Read-only low-pass taps of the band filter (cutoff 0.4 fs / decimation), DC gain 1.

    Parameters
    ----------
    n_taps : int
        Filter length, samples.
    decimation : int
        Decimation factor D (1 or less: the single tap 1).
    beta : float
        Kaiser window shape parameter, dimensionless.

    Returns
    -------
    ndarray
        Real taps, shape ``(n_taps,)`` (``(1,)`` without decimation), dimensionless.
    """
    if decimation <= 1:
        h = np.ones(1)
    else:
        h = sps.firwin(n_taps, 0.8 / decimation, window=("kaiser", beta))
    h.setflags(write=False)
    return h


def noncircularity(h, fc_over_fs: float) -> float:
    """|E[n^2]| / E[|n|^2] of the band noise: 0 when the image at -fc is filtered away.

    Parameters
    ----------
    h : ndarray
        Filter taps, dimensionless.
    fc_over_fs : float
        Mixing frequency over the full sampling rate, dimensionless.

    Returns
    -------
    float
        Non-circularity of white noise after mixing and filtering, dimensionless (0 to 1).
    """
    j = np.arange(h.size)
    return float(abs(np.sum(h * h * np.exp(-4j * np.pi * fc_over_fs * j))) / np.sum(h * h))


def passband_gain(h, offset_over_fs: float) -> float:
    """|H| of the taps at ``offset_over_fs`` (frequency over the full rate) from the centre.

    Parameters
    ----------
    h : ndarray
        Filter taps, dimensionless.
    offset_over_fs : float
        Frequency offset from the band centre over the full sampling rate, dimensionless.

    Returns
    -------
    float
        Magnitude of the filter's response there, dimensionless (1 at DC).
    """
    j = np.arange(h.size)
    return float(abs(np.sum(h * np.exp(-2j * np.pi * offset_over_fs * j))))


def fit_band(x, fs, fc, half_band_hz):
    """The band the least-squares fit runs on, or None where its noise model fails.

    The decimation gives about :data:`FIT_OUTPUTS` outputs (at least
    :data:`MIN_DECIMATION`), fewer where the passband must be wider: the filter's gain must be
    flat (within 1 % in power) out to ``half_band_hz`` from ``fc``, where the modes and their
    Lorentzians lie, because the in-band noise is white only where the gain is 1. The band
    noise must also be circular (the image of the mode at ``-fc`` outside the filter).

    Parameters
    ----------
    x : array_like
        Full-rate free decay, signal units (its quadratic baseline is removed first).
    fs : float
        Sampling rate, Hz.
    fc : float
        Band centre (mixing frequency), Hz.
    half_band_hz : float
        Half-width over which the passband must be flat, Hz.

    Returns
    -------
    Band or None
        The decimated band, or None when no decimation gives a flat, circular band with at
        least 16 outputs.
    """
    x = detrend_quadratic(np.asarray(x, float))
    off = float(half_band_hz) / fs

    def taps(d):
        """(length, taps) of the fit's filter for decimation ``d``."""
        n_taps = FIT_TAPS_PER_DECIMATION * d + 1
        return n_taps, fir_taps(n_taps, d, FIT_KAISER_BETA)

    def flat(d):
        """True when the filter for decimation ``d`` is flat out to ``half_band_hz``."""
        return passband_gain(taps(d)[1], off) ** 2 >= _MIN_PASSBAND_POWER

    d = max(MIN_DECIMATION, x.size // FIT_OUTPUTS)
    while d > MIN_DECIMATION and not flat(d):
        d = max(MIN_DECIMATION, min(d - 1, int(d * 0.8)))
    while flat(d):
        n_taps, h = taps(d)
        if x.size - n_taps < 16 * d:
            return None
        if noncircularity(h, fc / fs) < _MAX_NONCIRCULARITY:
            return decimate_band(x, fs, fc, d, n_taps, beta=FIT_KAISER_BETA)
        d = max(d + 1, int(d * 1.25))
    return None


@dataclass(frozen=True)
class Band:
    """A decimated complex band of a record.

    Attributes
    ----------
    y : ndarray of complex
        Band outputs, signal units.
    h : ndarray
        Filter taps (real).
    fs : float
        Full sampling rate, Hz.
    fc : float
        Mixing frequency, Hz.
    decimation : int
        Decimation factor D.
    n : int
        Full-rate samples the band was cut from.
    """

    y: np.ndarray
    h: np.ndarray
    fs: float
    fc: float
    decimation: int
    n: int
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def t(self) -> np.ndarray:
        """Time of each output's first sample, s."""
        return np.arange(self.y.size) * (self.decimation / self.fs)

    @property
    def noise_scale(self) -> float:
        """In-band noise variance per real component over the full-rate variance, 1/(2 D)."""
        return 1.0 / (2 * self.decimation)


def decimate_band(x, fs, fc, decimation, n_taps, beta: float = 6.0) -> Band:
    """Mix ``x`` to ``fc`` Hz, filter with the anti-causal FIR and decimate (polyphase).

    Equal to ``convolve(x e^{-i wc n}, h[::-1], "valid")[::D]`` at a fraction of the cost:
    the mixing goes into complex taps, and only every D-th output is formed.

    Parameters
    ----------
    x : array_like
        Full-rate record, signal units.
    fs : float
        Sampling rate, Hz.
    fc : float
        Mixing frequency, Hz.
    decimation : int
        Decimation factor D.
    n_taps : int
        Filter length, samples.
    beta : float
        Kaiser window shape parameter, dimensionless.

    Returns
    -------
    Band
        The ``(N - n_taps) // D + 1`` complex outputs (signal units) with their filter.
    """
    x = np.asarray(x, float)
    d = int(decimation)
    h = fir_taps(int(n_taps), d, beta)
    wc = 2 * np.pi * fc / fs
    n = x.size
    if d <= 1:
        return Band(x * np.exp(-1j * wc * np.arange(n)), h, fs, fc, 1, n)
    m = (n - h.size) // d + 1
    q = -(-h.size // d)
    hc = np.zeros(q * d, complex)
    hc[:h.size] = h * np.exp(-1j * wc * np.arange(h.size))
    need = (m + q - 1) * d
    xp = x[:need] if n >= need else np.concatenate([x, np.zeros(need - n)])
    hq = hc.reshape(q, d)
    z = xp.reshape(m + q - 1, d) @ np.concatenate([hq.real.T, hq.imag.T], axis=1)
    zc = z[:, :q] + 1j * z[:, q:]
    y = zc[:m, 0].copy()
    for k in range(1, q):
        y += zc[k:k + m, k]
    y *= np.exp(-1j * wc * d * np.arange(m))
    return Band(y, h, fs, fc, d, n)


def _gains(band: Band, mus: np.ndarray):
    """G(mu) and dG/dmu of the filter at continuous exponents ``mus`` (1/s)."""
    tj = np.arange(band.h.size) / band.fs
    e = np.exp(np.outer(mus, tj))
    return e @ band.h, e @ (band.h * tj)


def _exponentials(band: Band, mus: np.ndarray) -> np.ndarray:
    """``exp(mu t_m)`` at the outputs, shape (M, len(mus)), by recurrence (3x faster than
    ``exp``; the rounding grows like m eps, ~1e-12 relative at 1000 outputs)."""
    w = np.exp(mus * (band.decimation / band.fs))
    e = np.empty((band.y.size, mus.size), complex)
    e[0] = 1.0
    e[1:] = w
    return np.cumprod(e, axis=0, out=e)


def band_model(band: Band, theta, jacobian: bool = False):
    """Exact band outputs of the components ``theta`` (A, phi, f_hz, zeta per component).

    Parameters
    ----------
    band : Band
        The band (its filter, centre and decimation).
    theta : array_like
        Per component: amplitude (signal units), phase (rad), undamped frequency (Hz) and
        damping ratio (dimensionless), flattened, length 4K.
    jacobian : bool
        Also return the Jacobian.

    Returns
    -------
    ndarray or (ndarray, ndarray)
        The model, shape ``(M,)`` complex, signal units; with ``jacobian``, also its Jacobian
        ``(M, 4K)`` complex in the parameter order of :mod:`estimator.signal.crb` (per unit
        of signal, rad, Hz and damping ratio).
    """
    th = np.asarray(theta, float).reshape(-1, 4)
    a, p, f, z = th[:, 0], th[:, 1], th[:, 2], np.abs(th[:, 3])
    k = a.size
    w = 2 * np.pi * f
    root = np.sqrt(1 - z * z)
    lam = -z * w + 1j * w * root                                   # Eq. (12)
    wc = 2j * np.pi * band.fc
    mus = np.concatenate([lam - wc, np.conj(lam) - wc])
    g, gp = _gains(band, mus)
    t = band.t
    e = _exponentials(band, mus)                                   # (M, 2K)
    half = 0.5 * np.exp(1j * np.concatenate([p, -p]))              # e^{+-i phi} / 2
    amp = np.concatenate([a, a])
    terms = e * (amp * half * g)
    y = terms[:, :k].sum(axis=1) + terms[:, k:].sum(axis=1)
    if not jacobian:
        return y
    d_a = e * (half * g)
    d_a = d_a[:, :k] + d_a[:, k:]
    d_p = 1j * (terms[:, :k] - terms[:, k:])
    d_mu = e * (amp * half) * (gp + g * t[:, None])                # d term / d exponent
    lam_f = 2 * np.pi * (-z + 1j * root)
    lam_z = w * (-1 - 1j * z / root)
    d_f = d_mu[:, :k] * lam_f + d_mu[:, k:] * np.conj(lam_f)
    d_z = d_mu[:, :k] * lam_z + d_mu[:, k:] * np.conj(lam_z)
    jac = np.stack([d_a, d_p, d_f, d_z], axis=2).reshape(t.size, 4 * k)
    return y, jac


def _stack(v: np.ndarray) -> np.ndarray:
    """Real and imaginary parts stacked along the first axis."""
    return np.concatenate([v.real, v.imag], axis=0)


def band_nuisance(band: Band, lines_hz=()) -> np.ndarray:
    """Orthonormal real basis (2M, 2L) of the decimated hum lines ``lines_hz`` (Hz).

    A line ``cos``/``sin(w_l t)`` is decimated exactly from the filter's gain at ``+-i w_l``.
    Columns are stacked real/imaginary parts, fitted with real coefficients. The quadratic
    baseline is not a band nuisance: it is fitted on the full-rate window before the band is
    cut (:func:`fit_band`), because the band only sees its stopband leak, whose *direction*
    can alias onto the mode (fc D / fs an integer) while its size is negligible.

    Parameters
    ----------
    band : Band
        The band the lines are decimated into.
    lines_hz : sequence of float
        Hum line frequencies, Hz.

    Returns
    -------
    ndarray
        Orthonormal columns, shape ``(2M, 2L)`` (``(2M, 0)`` for no line), dimensionless.
    """
    key = ("nuisance", tuple(np.atleast_1d(np.asarray(lines_hz, float)).tolist()))
    if key not in band._cache:
        band._cache[key] = _nuisance(band, lines_hz)
    return band._cache[key]


def _nuisance(band: Band, lines_hz) -> np.ndarray:
    """Uncached :func:`band_nuisance`."""
    lines = np.atleast_1d(np.asarray(lines_hz, float))
    if lines.size == 0:
        return np.zeros((2 * band.y.size, 0))
    wl = 2j * np.pi * lines
    mus = np.concatenate([wl, -wl]) - 2j * np.pi * band.fc
    g, _ = _gains(band, mus)
    e = _exponentials(band, mus) * g
    nl = lines.size
    plus, minus = e[:, :nl], e[:, nl:]
    cols = np.concatenate([0.5 * (plus + minus), -0.5j * (plus - minus)], axis=1)
    q, _ = np.linalg.qr(_stack(cols))
    return q


@lru_cache(maxsize=16)
def _trend_basis(n: int) -> np.ndarray:
    """Orthonormal basis (n, 3) of a constant, a ramp and a parabola (read-only, cached)."""
    u = np.linspace(-1.0, 1.0, n)
    q, _ = np.linalg.qr(np.stack([np.ones(n), u, u * u], axis=1))
    q.setflags(write=False)
    return q


def detrend_quadratic(x: np.ndarray) -> np.ndarray:
    """``x`` less its least-squares quadratic baseline (a DC drift, the slow part of 1/f).

    Parameters
    ----------
    x : ndarray
        Samples, signal units, 1-D.

    Returns
    -------
    ndarray
        The residual of the fit of a constant, a ramp and a parabola, signal units.
    """
    q = _trend_basis(x.size)
    return x - q @ (q.T @ x)


def refine_band(band: Band, theta, target=None, lines_hz=(), n_iter: int = 12,
                rtol: float = 1e-10, step_tol: float = 1e-2):
    """Levenberg-Marquardt least squares of the exact band model (variable projection).

    Parameters
    ----------
    band : Band
        The band to fit.
    theta : array_like
        Start (A, phi, f_hz, zeta per component).
    target : ndarray of complex, optional
        Outputs to fit (default ``band.y``; the other bands' modes subtracted by the caller).
    lines_hz : sequence of float
        Hum lines fitted as nuisance beside the baseline, Hz.
    n_iter : int
        Largest number of Gauss-Newton steps.
    rtol : float
        Stop when the cost falls by less than this fraction.
    step_tol : float
        Stop when every step is below this fraction of the parameter's bound (noise-free
        units: the bound scales out).

    Returns
    -------
    ndarray
        Refined parameters (amplitudes positive, phases in [-pi, pi)).
    """
    q = band_nuisance(band, lines_hz)

    def project(v):
        """``v`` with the nuisance lines projected out."""
        return v - q @ (q.T @ v) if q.shape[1] else v

    yt = _stack(band.y if target is None else target)
    yt = project(yt)
    theta = np.asarray(theta, float).copy()
    # Model and Jacobian in one pass, at every accepted point.
    ym, jc = band_model(band, theta, jacobian=True)
    r = yt - project(_stack(ym))
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(n_iter):
        jac = project(_stack(jc))
        dn = np.sqrt(np.sum(jac * jac, axis=0)) + 1e-300
        js = jac / dn
        g = js.T @ r
        a = js.T @ js
        improved = False
        for _ in range(8):
            try:
                step_s = linalg.solve(a + lam * np.diag(np.diag(a)), g, assume_a="pos")
            except (linalg.LinAlgError, ValueError):
                lam *= 10
                continue
            cand = theta + step_s / dn
            tq = cand.reshape(-1, 4)
            if np.any(tq[:, 2] <= 0) or np.any(np.abs(tq[:, 3]) >= 1):
                lam *= 10
                continue
            tq[:, 3] = np.abs(tq[:, 3])
            ymc, jcc = band_model(band, cand, jacobian=True)
            rc = yt - project(_stack(ymc))
            cc = float(rc @ rc)
            if cc <= cost:
                rel = (cost - cc) / max(cost, 1e-300)
                theta, r, cost, jc, improved = cand, rc, cc, jcc, True
                lam = max(lam / 10, 1e-9)
                break
            lam *= 10
        if not improved or rel < rtol:
            break
        # Step against the bound: sqrt(diag(inv(J^T J))) in the same (noise-free) units,
        # with the residual's own scale standing in for the noise.
        try:
            cov_s = linalg.inv(a)
        except (linalg.LinAlgError, ValueError):
            continue
        s2 = cost / max(r.size - theta.size, 1)
        if np.all(np.abs(step_s) <= step_tol * np.sqrt(np.abs(np.diag(cov_s)) * s2) + 1e-300):
            break
    th = theta.reshape(-1, 4)
    # The Jacobian at the optimum serves the bound (band_bound) when nothing moves it.
    band._cache["jacobian"] = (theta.copy(), jc)
    neg = th[:, 0] < 0
    th[neg, 0] *= -1
    th[neg, 1] += np.pi
    th[:, 1] = (th[:, 1] + np.pi) % (2 * np.pi) - np.pi
    return theta


def band_bound(band: Band, theta, noise_std: float, lines_hz=()) -> crb.CramerRaoBound:
    """Cramér-Rao bound of the components from the band (white in-band noise, see module doc).

    Parameters
    ----------
    band : Band
        The band the components were fitted in.
    theta : array_like
        Parameters (A, phi, f_hz, zeta per component).
    noise_std : float
        Full-rate white-noise std (the in-band level for coloured noise), signal units.
    lines_hz : sequence of float
        Nuisance hum lines, Hz.

    Returns
    -------
    CramerRaoBound
        Std bounds per component (Hz, dimensionless, signal units, rad) and the covariance.

    Raises
    ------
    IdentificationError
        If the Fisher information is singular (a ``ValueError``).
    """
    q = band_nuisance(band, lines_hz)
    theta = np.asarray(theta, float)
    last = band._cache.get("jacobian")
    if last is not None and last[0].shape == theta.shape and np.array_equal(
            np.abs(last[0][2::4]), np.abs(theta[2::4])) and np.array_equal(
            np.abs(last[0][3::4]), np.abs(theta[3::4])) and np.array_equal(
            np.abs(last[0][0::4]), np.abs(theta[0::4])):
        jc = last[1]
        # The sign/phase normalisation flips A and shifts phi by pi: J's A and phi columns
        # change sign with A's sign, the f and zeta columns do not depend on it.
        flip = np.sign(last[0][0::4]) != np.sign(theta[0::4])
        if np.any(flip):
            jc = jc.copy()
            for k in np.flatnonzero(flip):
                jc[:, 4 * k + 0] *= -1
    else:
        _, jc = band_model(band, theta, jacobian=True)
    jac = _stack(jc)
    if q.shape[1]:
        jac = jac - q @ (q.T @ jac)
    return crb.bound_from_jacobian(jac, noise_std * math.sqrt(band.noise_scale))
