"""Reduction of the chains to one degree of freedom, Eqs. (27)-(30): correction force and fit.

The response of one mass of Eq. (24) is reduced to the single-degree-of-freedom system of
Eq. (27) (paper Fig. 6b)::

    m ẍ + c ẋ + k_c x + F_cor(x) = 0

The correction force comes from the frequency domain around the first mode, Eq. (28), with
the damping term that the paper's text omits (docs/assumptions.md#eq-28)::

    F̄cor(ω) = -(-m ω² + k_c + i ω c) x̄(ω)

and is fitted by least squares with ``k1 x + k3 x³`` (Eq. 29) or ``k1 x + k2 x² + k3 x³``
(Eq. 30).

Choices where the paper is silent (docs/assumptions.md#section-5; their effect is measured in
``docs/section5.md``):

* the observed mass is the one the first mode moves most
  (:func:`estimator.contact.model.first_mode_mass`);
* the record is tapered at its end and extended oddly through t = 0, and the band
  ``[ω1/2, min((ω1+ω2)/2, 1.75 ω1)]`` has raised-cosine flanks (:func:`correction_force`);
  the cap keeps the second harmonic 2 ω1, for which Eq. (29) has no term, out of the band;
* the *consistent* fit passes x² and x³ through the same band filter as the force and adds a
  nuisance damping term ``c_cor ẋ`` (:func:`fit_correction_force`); the *plain* fit
  regresses on the powers of the band-limited x;
* x² lives at 0 and 2 ω1, outside the band, so k2 of Eq. (30) is reported as NaN when the
  band passes too little of it (:func:`quadratic_in_band_fraction`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from estimator.contact.model import (
    ChainParameters,
    ChainSystem,
    as_mass_index,
    first_mode_mass,
    linear_modes,
)
from estimator.contact.simulation import ChainResponse
from estimator.exceptions import ModelError
from estimator.validation import as_finite_array, as_nonnegative, as_range

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_TAPER_FRACTION",
    "DEFAULT_EDGE_FRACTION",
    "BAND_HIGH_CAP",
    "DEFAULT_SKIP_PERIODS",
    "FIT_METHODS",
    "DEFAULT_FIT_METHOD",
    "K2_MIN_IN_BAND_FRACTION",
    "CorrectionForce",
    "as_fit_method",
    "first_mode_band",
    "end_taper",
    "band_window",
    "correction_force",
    "fit_correction",
    "fit_correction_force",
    "quadratic_in_band_fraction",
]

#: Fraction of the record tapered at its end before the FFT of Eq. (28).
DEFAULT_TAPER_FRACTION = 0.1
#: Raised-cosine flank of the first-mode band, as a fraction of the band width.
DEFAULT_EDGE_FRACTION = 0.25
#: Upper edge of the first-mode band at most this many ω1: 2 ω1 stays outside it.
BAND_HIGH_CAP = 1.75
#: First-mode periods dropped at the start of the fit window (band-pass transient).
DEFAULT_SKIP_PERIODS = 3.0
#: Fits of F_cor(x) (:func:`fit_correction_force`): "consistent" passes x², x³ through the
#: band filter of the force and adds a damping nuisance c_cor ẋ (default); "plain" regresses
#: on the powers of the band-limited x, which attenuates k3.
FIT_METHODS = ("consistent", "plain")
DEFAULT_FIT_METHOD = "consistent"
#: Below this in-band share of x² (:func:`quadratic_in_band_fraction`) k2 of Eq. (30) is
#: not identifiable from the first-mode band and is reported as NaN (consistent fit).
K2_MIN_IN_BAND_FRACTION = 0.1


@dataclass(frozen=True)
class CorrectionForce:
    """Band-limited displacement and correction force of Eq. (28), over the fit window.

    ``time_s`` (s), ``x_m`` (m, about equilibrium), ``force_N`` (N) and ``envelope_m`` (m,
    modulus of the analytic band-limited displacement) are restricted to the samples used
    by the fits; ``band_rad_s`` and ``first_mode_rad_s`` are in rad/s; ``mass_index`` is the
    0-based observed mass. The band-filtered regressors of the consistent fit
    (:func:`fit_correction`) are ``velocity_m_s`` (ẋ of the band-limited x, m/s),
    ``square_m2`` and ``cube_m3`` (the band-limited x squared and cubed, then passed through
    the same band filter as the force; m², m³).
    """

    time_s: np.ndarray
    x_m: np.ndarray
    force_N: np.ndarray
    envelope_m: np.ndarray
    band_rad_s: tuple[float, float]
    first_mode_rad_s: float
    mass_index: int
    velocity_m_s: np.ndarray
    square_m2: np.ndarray
    cube_m3: np.ndarray

    @property
    def amplitude_m(self) -> float:
        """Largest envelope over the fit window (m): independent of the sampling grid."""
        return float(np.max(self.envelope_m))


def first_mode_band(system: ChainSystem, x_static_m: np.ndarray) -> tuple[float, float, float]:
    """The first linearised mode and the band kept around it for Eq. (28).

    The band is ``[ω1/2, min((ω1 + ω2)/2, BAND_HIGH_CAP ω1)]`` (``ω2`` omitted for one
    degree of freedom). The cap keeps the second harmonic 2 ω1, flank included, out of the
    band: Eq. (29) has no term for it.

    Parameters
    ----------
    system : ChainSystem
        Matrices of Eqs. (24)-(26).
    x_static_m : ndarray, shape (n_dof,)
        Static equilibrium (m).

    Returns
    -------
    omega1_rad_s, low_rad_s, high_rad_s : float
        ω1 and the band edges (rad/s).
    """
    omega, _ = linear_modes(system, x_static_m)
    w1 = float(omega[0])
    high = BAND_HIGH_CAP * w1
    if omega.size > 1:
        high = min(high, 0.5 * (w1 + float(omega[1])))
    return w1, 0.5 * w1, high


def _as_fraction(value, name: str) -> float:
    """``value`` as a fraction in [0, 0.5]; ModelError naming ``name``."""
    frac = as_nonnegative(value, name, error=ModelError)
    if frac > 0.5:
        raise ModelError(f"{name} must be <= 0.5, got {frac!r}")
    return frac


def end_taper(n_samples: int, taper_fraction: float = DEFAULT_TAPER_FRACTION) -> np.ndarray:
    """Window that is 1, then falls to 0 as a half Hann over the end of the record.

    Parameters
    ----------
    n_samples : int
        Window length (samples).
    taper_fraction : float
        Tapered fraction of the window at its end (dimensionless, 0 to 0.5).

    Returns
    -------
    ndarray, shape (n_samples,)
        Gain (dimensionless).

    Raises
    ------
    ModelError
        ``taper_fraction`` outside [0, 0.5].
    """
    frac = _as_fraction(taper_fraction, "taper_fraction")
    window = np.ones(int(n_samples))
    n_taper = int(round(frac * n_samples))
    if n_taper > 0:
        phase = np.arange(1, n_taper + 1) / n_taper
        window[-n_taper:] = 0.5 * (1.0 + np.cos(np.pi * phase))
    return window


def band_window(omega_rad_s: np.ndarray, low_rad_s: float, high_rad_s: float,
                edge_fraction: float = DEFAULT_EDGE_FRACTION) -> np.ndarray:
    """Smooth band-pass gain: 0 outside ``[low, high]``, 1 in its middle, raised-cosine flanks.

    A brick-wall band rings for the whole record; the flanks make the filter's impulse
    response short, so its transient can be discarded.

    Parameters
    ----------
    omega_rad_s : array_like
        Angular frequencies (rad/s).
    low_rad_s, high_rad_s : float
        Band edges (rad/s).
    edge_fraction : float
        Width of each flank as a fraction of the band (dimensionless, 0 to 0.5).

    Returns
    -------
    ndarray
        Gain (dimensionless, 0 to 1), same shape as ``omega_rad_s``.

    Raises
    ------
    ModelError
        ``edge_fraction`` outside [0, 0.5].
    """
    frac = _as_fraction(edge_fraction, "edge_fraction")
    w = np.asarray(omega_rad_s, dtype=float)
    edge = frac * (high_rad_s - low_rad_s)
    gain = ((w >= low_rad_s) & (w <= high_rad_s)).astype(float)
    if edge > 0:
        rise = (w >= low_rad_s) & (w < low_rad_s + edge)
        gain[rise] = 0.5 * (1.0 - np.cos(np.pi * (w[rise] - low_rad_s) / edge))
        fall = (w > high_rad_s - edge) & (w <= high_rad_s)
        gain[fall] = 0.5 * (1.0 - np.cos(np.pi * (high_rad_s - w[fall]) / edge))
    return gain


def correction_force(response: ChainResponse, parameters: ChainParameters | None = None, *,
                     mass_index: int | None = None,
                     band_rad_s: tuple[float, float] | None = None,
                     taper_fraction: float = DEFAULT_TAPER_FRACTION,
                     edge_fraction: float = DEFAULT_EDGE_FRACTION,
                     skip_periods: float = DEFAULT_SKIP_PERIODS) -> CorrectionForce:
    """Band-limited x(t) and F_cor(t) of one mass by Eq. (28) and an inverse FFT.

    ``F̄cor(ω) = -(-m ω² + k_c + i ω c) x̄(ω)`` (Eq. (28) with the damping the paper's text
    omits, docs/assumptions.md#eq-28), kept only in the band around the first mode.

    Method:

    1. The record of the observed mass is tapered at its end (:func:`end_taper`) and
       extended *oddly* to negative time, ``x(-t) = -x(t)``. The response starts at
       equilibrium (x = 0) with a velocity jump; zero-padding it leaves a kink whose spectrum
       (∝ ω⁻²) leaks into every band. The odd extension is smooth through t = 0 (x, ẋ, ẍ
       continuous when the observed mass has no damper, as for mass 3), so that leakage falls
       to ∝ ω⁻⁵, and it doubles the frequency resolution.
    2. The band of :func:`first_mode_band` is applied with raised-cosine flanks
       (:func:`band_window`), not as a brick wall.
    3. The analytic (one-sided) inverse FFT gives x, F_cor and the envelope |x + i H x|.
    4. The first ``skip_periods`` periods 2π/ω1 and the tapered end are dropped from the
       fit window (filter transients).
    5. The regressors of the consistent fit are formed over the whole extended record:
       ẋ, and x² and x³ of the band-limited x passed through the same band
       (:func:`fit_correction_force`).

    Parameters
    ----------
    response : ChainResponse
        Simulated response of Eq. (24).
    parameters : ChainParameters, optional
        m (kg), c (N s/m), k_c (N/m) of the reduced model; default: the captions'.
    mass_index : int, optional
        Observed mass (0-based); default :func:`~estimator.contact.model.first_mode_mass`.
    band_rad_s : (float, float), optional
        Angular-frequency band (rad/s); default :func:`first_mode_band`.
    taper_fraction : float
        Fraction of the record, at its end, tapered to zero (0 to 0.5, dimensionless).
    edge_fraction : float
        Width of each raised-cosine flank of the band, as a fraction of the band
        (0 to 0.5, dimensionless).
    skip_periods : float
        Number of first-mode periods discarded at the start (dimensionless, >= 0).

    Returns
    -------
    CorrectionForce

    Raises
    ------
    ModelError
        Invalid argument, a band with fewer than 3 FFT bins, or no samples left to fit.
    """
    p = parameters if parameters is not None else ChainParameters()
    system = response.system
    if mass_index is None:
        mass_index = first_mode_mass(system, response.equilibrium_m)
    mass_index = as_mass_index(mass_index, system.n_dof, "mass_index")
    skip = as_nonnegative(skip_periods, "skip_periods", error=ModelError)
    w1, low, high = first_mode_band(system, response.equilibrium_m)
    if band_rad_s is not None:
        low, high = as_range(band_rad_s, "band_rad_s", error=ModelError)
    n = response.time_s.size
    dt = response.sample_interval_s
    x = response.dynamic_displacement_m(int(mass_index)) * end_taper(n, taper_fraction)
    extended = np.concatenate((x, [0.0], -x[:0:-1]))   # odd about t = 0, period 2 n dt
    x_hat = np.fft.fft(extended)
    omega = 2.0 * np.pi * np.fft.fftfreq(extended.size, dt)
    gain = band_window(omega, low, high, edge_fraction)   # zero at negative frequencies
    if np.count_nonzero(gain) < 3:
        raise ModelError(f"band_rad_s=({low:.3g}, {high:.3g}) holds fewer than 3 FFT bins; "
                         "use a longer duration_s or a wider band")
    m, c, kc = p.mass_kg, p.damping_N_s_per_m, p.contact_stiffness_N_per_m
    f_hat = -(-m * omega**2 + kc + 1j * omega * c) * x_hat      # Eq. (28) with c

    def band(spectrum):
        """Analytic band-limited signal of ``spectrum`` over the whole extended period."""
        # One-sided spectrum times 2: the real part is the band-limited signal, the modulus
        # its envelope.
        return 2.0 * np.fft.ifft(gain * spectrum)

    x_analytic = band(x_hat)
    x_band = x_analytic.real
    time = response.time_s
    keep = (time >= skip * 2.0 * np.pi / w1) & (time <= (1.0 - taper_fraction) * time[-1])
    if np.count_nonzero(keep) < 8:
        raise ModelError("skip_periods/taper_fraction leave no samples to fit; use a longer "
                         "duration_s")
    window = np.flatnonzero(keep)
    return CorrectionForce(
        time_s=time[window], x_m=x_band[window], force_N=band(f_hat).real[window],
        envelope_m=np.abs(x_analytic[window]), band_rad_s=(float(low), float(high)),
        first_mode_rad_s=w1, mass_index=int(mass_index),
        # Regressors of the consistent Eq. (29)/(30) fit: ẋ, and B[x²], B[x³] with the
        # force's band filter B (fit_correction_force).
        velocity_m_s=band(1j * omega * x_hat).real[window],
        square_m2=band(np.fft.fft(x_band**2)).real[window],
        cube_m3=band(np.fft.fft(x_band**3)).real[window])


def as_fit_method(value) -> str:
    """Check a fit method name.

    Parameters
    ----------
    value : str
        One of :data:`FIT_METHODS`.

    Returns
    -------
    str
        ``value``.

    Raises
    ------
    ModelError
        Any other value, naming ``fit_method``.
    """
    if value not in FIT_METHODS:
        raise ModelError(f"fit_method must be one of {FIT_METHODS}, got {value!r}")
    return value


def fit_correction(x_m, force_N, equation: int = 29, *, square_m2=None, cube_m3=None,
                   velocity_m_s=None) -> tuple[np.ndarray, float]:
    """Least-squares fit of Eq. (29) ``k1 x + k3 x³`` or Eq. (30) ``k1 x + k2 x² + k3 x³``.

    By default the regressors are the powers of ``x_m`` itself (the *plain* fit). The
    *consistent* fit of band-limited data (the default of
    :func:`estimator.contact.table.analyse_chain`) passes the powers through the same band
    filter as the force (``square_m2``, ``cube_m3`` from :class:`CorrectionForce`): the
    band-limited force cannot contain the 3ω part of x³, so regressing it on the plain x³
    attenuates k3. ``velocity_m_s`` adds a nuisance term ``c_cor ẋ``: the first mode's own
    damping differs from the reduced model's c, and that mismatch is in F̄cor of Eq. (28).

    Parameters
    ----------
    x_m : array_like
        Displacement samples (m).
    force_N : array_like
        Correction-force samples (N), same length.
    equation : {29, 30}
        Which model.
    square_m2, cube_m3 : array_like, optional
        Regressors used in place of x² (m²) and x³ (m³); same length.
    velocity_m_s : array_like, optional
        Velocity samples (m/s) for the nuisance damping term; same length.

    Returns
    -------
    coefficients : ndarray
        ``[k1, k3]`` (N/m, N/m³) for Eq. (29), ``[k1, k2, k3]`` (N/m, N/m², N/m³) for (30),
        followed by ``c_cor`` (N s/m) when ``velocity_m_s`` is given.
    rms_residual_N : float
        Root-mean-square fit residual (N).

    Raises
    ------
    ModelError
        Non-finite or mismatched inputs, an unknown equation, an identically zero regressor
        or linearly dependent regressors.
    """
    x = as_finite_array(x_m, "x_m", error=ModelError).ravel()
    f = as_finite_array(force_N, "force_N", error=ModelError).ravel()
    if x.size != f.size or x.size < 4:
        raise ModelError("x_m and force_N must have the same length >= 4")
    powers = {29: (1, 3), 30: (1, 2, 3)}.get(equation)
    if powers is None:
        raise ModelError(f"equation must be 29 or 30, got {equation!r}")
    given = {2: square_m2, 3: cube_m3}
    columns = []
    for q in powers:
        column = x**q if q == 1 or given[q] is None else \
            as_finite_array(given[q], "square_m2" if q == 2 else "cube_m3",
                            error=ModelError).ravel()
        columns.append(column)
    if velocity_m_s is not None:
        columns.append(as_finite_array(velocity_m_s, "velocity_m_s", error=ModelError).ravel())
    if any(c.size != x.size for c in columns):
        raise ModelError("regressors must have the same length as x_m")
    # Fit in scaled columns for conditioning, then undo the scaling.
    scales = np.array([float(np.max(np.abs(c))) for c in columns])
    if np.any(scales == 0.0):
        raise ModelError("a regressor of the fit is identically zero (no response in the "
                         "band?); nothing to fit")
    design = np.column_stack(columns) / scales
    coef, _, rank, _ = np.linalg.lstsq(design, f, rcond=None)
    if rank < design.shape[1]:
        raise ModelError(f"the fit's regressors are linearly dependent (rank {rank} of "
                         f"{design.shape[1]}); the coefficients are not identifiable")
    rms = float(np.sqrt(np.mean((design @ coef - f) ** 2)))
    return coef / scales, rms


def fit_correction_force(cf: CorrectionForce, equation: int = 29,
                         method: str = DEFAULT_FIT_METHOD) -> tuple[np.ndarray, float, float]:
    """Fit Eq. (29) or (30) to a :class:`CorrectionForce` by ``method`` (:data:`FIT_METHODS`).

    Parameters
    ----------
    cf : CorrectionForce
        Band-limited x (m), F_cor (N) and the consistent fit's regressors.
    equation : {29, 30}
        Which model.
    method : {"consistent", "plain"}
        Regressors (:func:`fit_correction`).

    Returns
    -------
    coefficients : ndarray
        ``[k1, k3]`` or ``[k1, k2, k3]`` (N/m, N/m², N/m³). For the consistent Eq. (30) fit,
        k2 is NaN when the band passes almost none of x² (:func:`quadratic_in_band_fraction`
        below :data:`K2_MIN_IN_BAND_FRACTION`); k1 and k3 then come from the fit without x².
    damping_correction_N_s_per_m : float
        c_cor of the nuisance term (N s/m); NaN for the plain fit.
    rms_residual_N : float
        Root-mean-square residual (N).

    Raises
    ------
    ModelError
        Unknown ``method`` or a failed fit (:func:`fit_correction`).
    """
    if as_fit_method(method) == "plain":
        coef, rms = fit_correction(cf.x_m, cf.force_N, equation)
        return coef, math.nan, rms
    if equation == 30 and quadratic_in_band_fraction(cf) < K2_MIN_IN_BAND_FRACTION:
        # x² lives at 0 and 2 ω1, outside the band: nothing in the band-limited force can
        # tell k2 (a fit with it returns noise of either sign and moves k3).
        (k1, k3, damping), rms = fit_correction(cf.x_m, cf.force_N, 29, cube_m3=cf.cube_m3,
                                                velocity_m_s=cf.velocity_m_s)
        return np.array([k1, math.nan, k3]), float(damping), rms
    coef, rms = fit_correction(cf.x_m, cf.force_N, equation, square_m2=cf.square_m2,
                               cube_m3=cf.cube_m3, velocity_m_s=cf.velocity_m_s)
    return coef[:-1], float(coef[-1]), rms


def quadratic_in_band_fraction(cf: CorrectionForce) -> float:
    """Share of x² (ratio of standard deviations) that the first-mode band passes.

    x² of the first mode lives at 0 and 2 ω1, both outside the band of
    :func:`first_mode_band`, so this is small; it is large only with a band widened past
    2 ω1 (``band_rad_s``). k2 of Eq. (30) is reported only above
    :data:`K2_MIN_IN_BAND_FRACTION`.

    Parameters
    ----------
    cf : CorrectionForce
        Band-limited x (m) and the band-filtered x² (m²).

    Returns
    -------
    float
        Dimensionless, >= 0.
    """
    spread = float(np.std(cf.x_m**2))
    return float(np.std(cf.square_m2)) / spread if spread > 0 else 0.0
