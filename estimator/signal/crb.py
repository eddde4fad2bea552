"""Exact Cramér–Rao bound for exponentially damped sinusoids in white Gaussian noise.

The model of a real record sampled at ``fs_hz`` (``t_n = n / fs_hz``, ``n = 0..N-1``) is

    x[n] = sum_k A_k exp(-zeta_k w_k t_n) cos(w_k sqrt(1 - zeta_k^2) t_n + phi_k) + e[n]

with ``w_k = 2 pi f_k`` the undamped angular frequency, so that the pole of component ``k`` is
``lambda_k = -zeta_k w_k + i w_k sqrt(1 - zeta_k^2)`` (paper Eq. (12)), and ``e`` white Gaussian
noise of standard deviation ``noise_std``. The parameters are, per component,
``(A_k, phi_k, f_k, zeta_k)``. The Fisher information is ``J^T J / noise_std^2`` with ``J`` the
exact Jacobian of the noise-free model; the bound is its inverse. Nothing is asymptotic, so the
bound is valid for short records, heavy damping and close doublets alike.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from estimator.exceptions import ArgumentError, IdentificationError
from estimator.validation import as_finite_array, as_positive, as_positive_int

__all__ = [
    "CramerRaoBound",
    "damped_sinusoids",
    "damped_sinusoids_jacobian",
    "cramer_rao_bound",
    "bound_from_jacobian",
    "line_basis",
    "undamped_frequency_crb_hz",
]


@dataclass(frozen=True)
class CramerRaoBound:
    """Standard-deviation bounds of the parameters of each component.

    Attributes
    ----------
    frequency_std_hz : ndarray
        Bound on the std of each undamped natural frequency, Hz.
    damping_ratio_std : ndarray
        Bound on the std of each damping ratio (dimensionless).
    amplitude_std : ndarray
        Bound on the std of each initial amplitude (signal units).
    phase_std_rad : ndarray
        Bound on the std of each phase, rad.
    covariance : ndarray
        Full bound (inverse Fisher information), shape ``(4K, 4K)``, parameter order
        ``(A_1, phi_1, f_1, zeta_1, A_2, ...)``.
    """

    frequency_std_hz: np.ndarray
    damping_ratio_std: np.ndarray
    amplitude_std: np.ndarray
    phase_std_rad: np.ndarray
    covariance: np.ndarray

    def to_dict(self) -> dict:
        """Return the bounds as plain lists (JSON-ready).

        Returns
        -------
        dict
            The attributes by name, each a (nested) list of float: ``frequency_std_hz`` in
            Hz, ``damping_ratio_std`` dimensionless, ``amplitude_std`` in signal units,
            ``phase_std_rad`` in rad, ``covariance`` in the products of those units.
        """
        return {k: np.asarray(v).tolist() for k, v in asdict(self).items()}

    def to_pandas(self):
        """Return one row per component.

        Returns
        -------
        pandas.DataFrame
            Columns ``frequency_std_hz`` (Hz), ``damping_ratio_std`` (dimensionless),
            ``amplitude_std`` (signal units) and ``phase_std_rad`` (rad).
        """
        import pandas as pd

        return pd.DataFrame({
            "frequency_std_hz": self.frequency_std_hz,
            "damping_ratio_std": self.damping_ratio_std,
            "amplitude_std": self.amplitude_std,
            "phase_std_rad": self.phase_std_rad,
        })


def _components(frequency_hz, damping_ratio, amplitude, phase_rad):
    """Validated, broadcast 1-D arrays of the components' f, zeta, amplitude and phase."""
    f = np.atleast_1d(as_finite_array(frequency_hz, "frequency_hz"))
    z = np.atleast_1d(as_finite_array(damping_ratio, "damping_ratio", nonnegative=True))
    a = np.atleast_1d(as_finite_array(amplitude, "amplitude"))
    p = np.atleast_1d(as_finite_array(phase_rad, "phase_rad"))
    try:
        f, z, a, p = np.broadcast_arrays(f, z, a, p)
    except ValueError:
        raise ArgumentError("frequency_hz, damping_ratio, amplitude and phase_rad must have "
                            "matching lengths") from None
    if f.ndim != 1:
        raise ArgumentError("frequency_hz must be a scalar or a 1-D array")
    if np.any(f <= 0):
        raise ArgumentError("frequency_hz must be > 0")
    if np.any(z >= 1):
        raise ArgumentError("damping_ratio must be < 1 (underdamped)")
    return f.astype(float), z.astype(float), a.astype(float), p.astype(float)


def damped_sinusoids(n_samples, fs_hz, frequency_hz, damping_ratio, amplitude, phase_rad=0.0):
    """Noise-free sum of damped sinusoids (the model above).

    Parameters
    ----------
    n_samples : int
        Number of samples N.
    fs_hz : float
        Sampling rate, Hz.
    frequency_hz, damping_ratio, amplitude, phase_rad : float or array_like
        Per component: undamped natural frequency (Hz), damping ratio (-), initial amplitude
        (signal units) and phase (rad).

    Returns
    -------
    ndarray
        Shape ``(n_samples,)``.
    """
    n = as_positive_int(n_samples, "n_samples")
    fs = as_positive(fs_hz, "fs_hz")
    f, z, a, p = _components(frequency_hz, damping_ratio, amplitude, phase_rad)
    t = np.arange(n) / fs
    w = 2 * np.pi * f[:, None]
    env = a[:, None] * np.exp(-z[:, None] * w * t)
    return np.sum(env * np.cos(w * np.sqrt(1 - z[:, None] ** 2) * t + p[:, None]), axis=0)


def damped_sinusoids_jacobian(n_samples, fs_hz, frequency_hz, damping_ratio, amplitude,
                              phase_rad=0.0):
    """Exact Jacobian of :func:`damped_sinusoids`, shape ``(N, 4K)``.

    Parameters
    ----------
    n_samples : int
        Number of samples N.
    fs_hz : float
        Sampling rate, Hz.
    frequency_hz, damping_ratio, amplitude, phase_rad : float or array_like
        Per component: undamped natural frequency (Hz), damping ratio (-), initial amplitude
        (signal units) and phase (rad), as in :func:`damped_sinusoids`.

    Returns
    -------
    ndarray
        Shape ``(N, 4K)``, columns ordered ``(A_k, phi_k, f_k, zeta_k)`` per component:
        derivatives of the model (signal units) per unit of A, rad, Hz and damping ratio.

    Raises
    ------
    ArgumentError
        If an argument is invalid (lengths that do not match, f <= 0, zeta >= 1).
    """
    n = as_positive_int(n_samples, "n_samples")
    fs = as_positive(fs_hz, "fs_hz")
    f, z, a, p = _components(frequency_hz, damping_ratio, amplitude, phase_rad)
    t = np.arange(n) / fs
    cols = []
    for fk, zk, ak, pk in zip(f, z, a, p, strict=True):
        w = 2 * np.pi * fk
        root = np.sqrt(1 - zk**2)
        e = np.exp(-zk * w * t)
        arg = w * root * t + pk
        c, s = e * np.cos(arg), e * np.sin(arg)
        # x = A e^{-a t} cos(wd t + phi), a = zeta w, wd = w sqrt(1 - zeta^2)
        dx_da = -t * ak * c
        dx_dwd = -t * ak * s
        cols += [
            c,
            -ak * s,
            2 * np.pi * (zk * dx_da + root * dx_dwd),
            w * dx_da - w * zk / root * dx_dwd,
        ]
    return np.stack(cols, axis=1)


def cramer_rao_bound(n_samples, fs_hz, frequency_hz, damping_ratio, amplitude, noise_std,
                     phase_rad=0.0, *, nuisance_frequencies_hz=()) -> CramerRaoBound:
    """Exact Cramér–Rao bound of a real sum of damped sinusoids in white Gaussian noise.

    Parameters
    ----------
    n_samples : int
        Number of samples N in the record (the free decay, starting at the impact).
    fs_hz : float
        Sampling rate, Hz.
    frequency_hz : float or array_like
        Undamped natural frequency of each component, Hz.
    damping_ratio : float or array_like
        Damping ratio of each component (dimensionless, 0 <= zeta < 1).
    amplitude : float or array_like
        Initial amplitude of each component, signal units.
    noise_std : float
        Standard deviation of the white Gaussian noise, signal units.
    phase_rad : float or array_like, optional
        Phase of each component at t = 0, rad.
    nuisance_frequencies_hz : sequence of float, optional
        Undamped sinusoids of known frequency and unknown amplitude and phase fitted beside
        the components (mains-hum lines in the band), Hz. Their columns are projected out of
        the Jacobian (the bound of the parameters of interest with the nuisance unknown).

    Returns
    -------
    CramerRaoBound
        Std bounds per component (no bias assumed).

    Raises
    ------
    ArgumentError
        If an argument is invalid.
    IdentificationError
        If the Fisher information is singular (e.g. two identical components).
    """
    sigma = as_positive(noise_std, "noise_std")
    jac = damped_sinusoids_jacobian(n_samples, fs_hz, frequency_hz, damping_ratio, amplitude,
                                    phase_rad)
    lines = np.atleast_1d(np.asarray(nuisance_frequencies_hz, dtype=float))
    if lines.size:
        jac = jac - _project_onto(line_basis(jac.shape[0], fs_hz, lines), jac)
    return bound_from_jacobian(jac, sigma)


def bound_from_jacobian(jacobian, noise_std) -> CramerRaoBound:
    """Bound from a real Jacobian (rows: observations in white noise of std ``noise_std``).

    Parameters
    ----------
    jacobian : ndarray
        Shape ``(N, 4K)``, columns ``(A_k, phi_k, f_k, zeta_k)`` per component, per unit of
        signal, rad, Hz and damping ratio; nuisance directions already projected out.
    noise_std : float
        Std of the white noise of each observation, signal units.

    Returns
    -------
    CramerRaoBound
        Std bounds per component (Hz, dimensionless, signal units, rad) and the covariance.

    Raises
    ------
    IdentificationError
        If the Fisher information is singular.
    """
    jac = np.asarray(jacobian, float)
    fisher = jac.T @ jac / float(noise_std) ** 2
    # Scale to unit diagonal before inverting: f (Hz) and zeta differ by many decades.
    d = np.sqrt(np.diag(fisher))
    if np.any(d == 0) or not np.all(np.isfinite(d)):
        raise IdentificationError("Fisher information is singular (zero amplitude?)")
    scaled = fisher / np.outer(d, d)
    if np.linalg.cond(scaled) > 1e14:
        raise IdentificationError("Fisher information is singular (components not "
                                  "identifiable)")
    cov = np.linalg.inv(scaled) / np.outer(d, d)
    std = np.sqrt(np.diag(cov)).reshape(-1, 4)
    return CramerRaoBound(
        frequency_std_hz=std[:, 2].copy(),
        damping_ratio_std=std[:, 3].copy(),
        amplitude_std=std[:, 0].copy(),
        phase_std_rad=std[:, 1].copy(),
        covariance=cov,
    )


def line_basis(n_samples, fs_hz, frequencies_hz) -> np.ndarray:
    """Orthonormal basis of cosines and sines at given frequencies.

    Parameters
    ----------
    n_samples : int
        Number of samples N.
    fs_hz : float
        Sampling rate, Hz.
    frequencies_hz : float or array_like
        The L line frequencies, Hz.

    Returns
    -------
    ndarray
        Shape ``(N, 2L)``, orthonormal columns spanning the cosines and sines (dimensionless);
        shape ``(N, 0)`` for no line.
    """
    t = np.arange(int(n_samples)) / float(fs_hz)
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    if f.size == 0:
        return np.zeros((t.size, 0))
    arg = 2 * np.pi * np.outer(t, f)
    q, _ = np.linalg.qr(np.hstack([np.cos(arg), np.sin(arg)]))
    return q


def _project_onto(q, v):
    """Projection of the columns of ``v`` onto the span of orthonormal ``q``."""
    return q @ (q.T @ v)


def undamped_frequency_crb_hz(n_samples, fs_hz, amplitude, noise_std) -> float:
    """Large-N closed-form frequency bound of one real undamped sinusoid, Hz.

    ``var(f) = 24 sigma^2 fs^2 / ((2 pi)^2 A^2 N (N^2 - 1))``: the Rife–Boorstyn bound
    ``var(omega) = 12 / (SNR N (N^2 - 1))`` (rad/sample) with the per-sample SNR of a real
    sinusoid ``A^2 / (2 sigma^2)``. Valid away from 0 and Nyquist.

    Parameters
    ----------
    n_samples : int
        Number of samples N.
    fs_hz : float
        Sampling rate, Hz.
    amplitude : float
        Sinusoid amplitude A, signal units.
    noise_std : float
        White-noise std sigma, signal units.

    Returns
    -------
    float
        Bound on the std of the frequency, Hz.
    """
    n = as_positive_int(n_samples, "n_samples")
    fs = as_positive(fs_hz, "fs_hz")
    a = as_positive(amplitude, "amplitude")
    s = as_positive(noise_std, "noise_std")
    return float(np.sqrt(24 * s**2 * fs**2 / ((2 * np.pi) ** 2 * a**2 * n * (n**2 - 1))))
