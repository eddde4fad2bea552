"""The contact-chain model of paper Section 5: why the boundary behaves linearly.

``n`` chains of three unit masses model the asperities between the bolt head/nut and the
structure (paper Fig. 6a). Masses 1, 4, 7, ... sit on a common base through a linear contact
spring ``k_c``, a damper ``c`` and a cubic (hardening) spring ``k̄``; masses 3, 6, 9, ... carry
the static preloads ``P_i``; neighbouring masses are coupled by linear springs ``k``. The
multi-degree-of-freedom system, Eq. (24)::

    M ẍ + C ẋ + Kc x + K x + K̄ x³ = F̄

is driven from its preloaded static equilibrium by an impulse ``f0 δ(t)``. The response of
the mass the first mode moves most (mass 3) is then reduced to the single-degree-of-freedom
system of Eq. (27) (paper Fig. 6b)::

    m ẍ + c ẋ + k_c x + F_cor(x) = 0

with the correction force found in the frequency domain around the first mode, Eq. (28)
(with the damping term the paper's text omits, paper-notes), and fitted by least squares with
``k1 x + k3 x³`` (Eq. 29) and ``k1 x + k2 x² + k3 x³`` (Eq. 30). As chains are added the fitted
nonlinear coefficient falls: the collective of nonlinear asperities acts linearly.

Modelling choices the paper leaves open (each documented where it is made):

* **Impulse and observed mass (the method fix).** A previous version struck and observed
  mass 1 with k = 100 N/m; mass 1 has a 0.2 % share of the first mode there, the first-mode
  band was filled by leakage from other modes and from the kink at t = 0, and a *linear*
  system (k̄ = 0) got the same k3 as the cubic one (normalised 0.0187 vs 0.0189). Now: the
  impulse f0 δ(t) hits mass 3 of chain 1 (``DEFAULT_IMPACT_MASS``, the caption of Fig. 7,
  "impact at m3"; Eq. (26) puts it on mass 1, ``impact_mass=0`` does that), applied as the
  initial velocity f0/m; the observed mass is the one with the largest share of the first
  linearised mode (:func:`first_mode_mass`: mass 3 of chain 1 for every case here; Eq. (28)
  allows "any mass"); the record is extended oddly through t = 0 (smooth, no kink), the band
  ``[ω1/2, min((ω1+ω2)/2, 1.75 ω1)]`` has raised-cosine flanks, and the first 3 periods and
  the tapered end are left out of the fit (:func:`correction_force`). Effect, measured at
  the default k, one chain: k̄ = 0 gives |k3| = 0.0021 N/m³ against 141 N/m³ with k̄ = 1000
  (1.5e-5 of it); the linearised control run (below) gives |k3| <= 0.0026 N/m³ for 1-4
  chains (< 1e-4 of the system's k3). Observing and striking mass 1 with this pipeline
  still gives erratic k3 (1319, 763, -193, -835 N/m³ for 1-4 chains at k = 1000 N/m,
  against 10.8, 11.1, 15.6, 5.9 when mass 3 is struck and observed).
* **Least-squares fit (the second method fix).** F_cor(t) is band-limited, so it cannot
  hold the 3ω part of x³; regressing it on the cube of the band-limited x (the *plain* fit,
  ``fit_method="plain"``) attenuates k3: on a Duffing oscillator of known k3 = 100 N/m³ the
  plain fit returns 67.8-69.8 N/m³ at amplitudes of 0.2-0.8 m. The default *consistent*
  fit (:func:`fit_correction_force`) passes x² and x³ through the same band filter as the
  force, so that both sides of ``F_cor = k1 x + k3 x³`` are band-limited alike, and adds a
  nuisance ``c_cor ẋ``: the first mode's damping differs from the reduced model's c and the
  mismatch is in F̄cor. It returns 97.8-100.4 N/m³ on that oscillator, -51.6 for
  k3 = -50, and the effective ``k3 - 10 k2²/(9 k)`` within 8 % when a quadratic term is
  added (all tested). Its k3 are 1.2-1.6x the plain ones for the chains.
* **Band (the third method fix).** The first-mode band is ``[ω1/2, (ω1+ω2)/2]`` capped at
  ``BAND_HIGH_CAP`` = 1.75 ω1 (:func:`first_mode_band`). Without the cap its raised-cosine
  flank passed the second harmonic 2 ω1, which Eq. (29) has no term for, and biased k3 of
  one chain by +4 % at a first-mode amplitude of 0.11 m, growing to +39 % at 0.02 m.
  x² lives at 0 and 2 ω1, so k2 of Eq. (30) is not identifiable from this band: the
  consistent fit reports it as NaN (null in JSON), and Eq. (30)'s k1 and k3 are then
  Eq. (29)'s. With a band widened
  past 2 ω1 (``band_rad_s``) k2 is identified (305 against 300 N/m² on a quadratic Duffing
  oscillator, tested) but k3 then is not the bare cubic, because the band still excludes the
  static shift that x² also drives. The plain fit gives Eq. (30) as the paper shows it, with
  k2 near 0 (0.3-3 N/m²) only because x² is orthogonal to the band.
* **Linear control.** ``chain_table(control=True)`` (the CLI default) also runs the system
  linearised at its static equilibrium (exact state-transition stepping) through the
  identical pipeline and reports its k3 next to the real one; it is ~0, so the reported k3
  is the system's nonlinearity, not the method's. We report it, we do not subtract it.
* **Coupling stiffness k.** Not given by the paper. Default ``k = 2500 N/m`` (2.5 k_c), the
  middle of the interval where the strict fall holds for both captions and both fits. With
  the first-mode mass observed, the first mode only feels k̄ through the base masses, so k
  must be comparable to k_c: for k <= 300 N/m the first mode is linear to the method's
  resolution (|k3| < 0.1 N/m³ with or without k̄). Sweep at the captions' impulses
  (:func:`coupling_sweep`, ``SWEEP_COUPLINGS_N_PER_M``, ``bolt-model chains --sweep``; raw
  |k3| of Eq. (29) for 1, 2, 3, 4 chains; "yes" = strictly falling):

  ======  ===============================  ===============================
  k N/m   Fig. 7 preset                    Fig. 8 preset
  ======  ===============================  ===============================
  1000    10.8, 11.1, 15.6, 5.90    no     10.7, 11.5, 16.9, 8.11    no
  1500    26.9, 26.7, 20.0, 21.5    no     27.7, 27.9, 22.9, 23.5    no
  2000    50.1, 43.1, 35.4, 24.5    yes    51.9, 43.9, 36.6, 26.1    yes
  2250    83.3, 57.6, 32.9, 24.9    yes    86.6, 58.8, 38.2, 26.6    yes
  2500    141, 87.6, 50.5, 33.0     yes    142, 94.9, 57.1, 33.4     yes
  2750    271, 113, 66.2, 47.6      yes    280, 117, 73.3, 50.9      yes
  3000    209, 128, 125, 39.7       yes    216, 138, 143, 45.4       no
  3500    185, 158, 162, 84.7       no     189, 157, 180, 111        no
  4000    187, 144, 162, 114        no     195, 151, 174, 123        no
  5000    195, 172, 144, 120        yes    202, 181, 161, 136        yes
  6000    208, 176, 149, 115        yes    216, 183, 165, 124        yes
  7000    222, 182, 150, 111        yes    230, 191, 166, 129        yes
  10000   248, 213, 146, 152        no     257, 225, 163, 174        no
  ======  ===============================  ===============================

  (Eq. (30) gives the same k3, its k2 being unidentifiable; see "Band".) So the strict
  trend holds at every sampled k in 2000-2750 N/m and 5000-7000 N/m for both captions
  (also at 3000 N/m for Fig. 7). Where it fails (k <= 1500, 3500-4000 and 10000 N/m, and
  3000 N/m for Fig. 8), one or two chain counts break it, by 1-47 %, and the weaker
  statement |k3(4 chains)| < |k3(1 chain)| holds at every k >= 1000 N/m. The fall is
  4.3x at the default k, nowhere as steep as the paper's 30x (0.0158 -> 0.0005).
* **Amplitude.** The captions' impulses, read as momentum f0 on a 1 kg mass (50-200 m/s),
  drive mass 3 through 1-2 m, beyond the base masses' static deflections (0.05-0.49 m): the
  table above measures a strongly nonlinear response. The paper's conclusion is about small
  amplitudes; :mod:`estimator.contact.backbone` gives that limit exactly (k3 = 85.3, 31.8,
  -18.6, -39.2 N/m³ at the default k, Fig. 7 preset: preload-induced softening of the highly
  loaded chains cancels chain 1's hardening, so k3 changes sign and |k3| is smallest at 3
  chains). This pipeline reaches that limit when only the first mode rings
  (``first_mode_velocity=6``, amplitudes 0.10-0.23 m: 84.3, 33.3, -19.5, -38.3 N/m³, that
  is 1.1, 4.7, 5.1 and 2.5 % off; at 0.07-0.15 m up to 12 % off, for 3 chains; tested).
  Scaling the impulses down instead (``impulse_scale``, ``--impulse-scale``) does not: the
  impact also rings every higher mode, which modulates the first mode through the same
  nonlinear terms, so the fitted k3 is not the first mode's own (scale 0.1, amplitudes
  ~0.13 m: 119, 75.8, 11.3, -14.4 N/m³). Below A ~ 0.1 m the method's own error grows
  too (for 3 chains it doubles from 0.10 to 0.07 m; the linear part's residuals grow as
  1/A², as the control run's k3 shows).
* **Normalisation / Table 1's digits.** The paper does not say how F_cor and x were scaled,
  and its k is unknown, so Table 1's digits (|k1| = 0.0649 ... 0.0460, |k3| = 0.0158 ...
  0.0005) are *not* matched. We report raw SI coefficients and ``k1/k_c``, ``k2 A/k_c``,
  ``k3 A²/k_c`` (A = peak envelope of the band-limited displacement): at the default k,
  |k1/k_c| = 0.718, 0.680, 0.648, 0.619 (paper 0.065 ... 0.046) and k3 A²/k_c = 0.206,
  0.145, 0.119, 0.111 (paper 0.0158 ... 0.0005). Same sign of k1 (< 0, softer than k_c) and
  same direction of both trends; magnitudes differ by 10-100x.
* **Fig. 7a.** The spectrum of mass 3 does *not* reduce to a single peak for 4 chains in our
  model (the paper's Fig. 7a claim): the impulses of the captions give mass 3 amplitudes of
  ~1-2 m, far beyond the static base deflections (0.05-0.49 m), and many combination peaks.
  At small impulses the spectrum approaches the linear one, which still has a peak for
  each of the up to 3n modes the struck mass excites; a single component is only what the
  first-mode band of Eq. (28) keeps. Measured (``ChainFit.first_mode_share``, the share of
  mass 3's spectral energy inside that band): 0.90, 0.79, 0.65, 0.61 for 1-4 chains at the
  captions' impulses, 0.97, 0.91, 0.75, 0.59 at 1 % of them: the response spreads over more
  modes as chains are added, the opposite of the paper's reading of Fig. 7a.
* **Record and digits.** 60 s sampled every 0.01 s, the last 10 % tapered. Reported digits:
  3 significant for k1, k3 of both fits (``REPORTED_DIGITS``), 1 for the near-zero k2 of
  Eq. (30) (``REPORTED_K2_DIGITS``); halving the integrator tolerances or the sampling
  interval changes none of them (tested). Record length is a method parameter: 40 s instead
  of 60 s moves k3 by ~3 %, 80 s by < 1 %.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimator.exceptions import ModelError
from estimator.validation import (
    as_finite_array,
    as_float,
    as_nonnegative,
    as_positive,
    as_positive_int,
    as_range,
)

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_COUPLING_N_PER_M",
    "DEFAULT_IMPACT_MASS",
    "MASSES_PER_CHAIN",
    "REPORTED_DIGITS",
    "REPORTED_K2_DIGITS",
    "SWEEP_COUPLINGS_N_PER_M",
    "CorrectionForce",
    "DEFAULT_FIT_METHOD",
    "FIT_METHODS",
    "fit_correction_force",
    "quadratic_in_band_fraction",
    "K2_MIN_IN_BAND_FRACTION",
    "as_mass_index",
    "band_window",
    "first_mode_mass",
    "first_mode_band",
    "end_taper",
    "ChainParameters",
    "ChainSystem",
    "ChainResponse",
    "ChainFit",
    "ChainTable",
    "CouplingSweep",
    "coupling_matrix",
    "chain_system",
    "static_equilibrium",
    "equation_24_residual",
    "linear_modes",
    "simulate_chain",
    "mechanical_energy",
    "response_spectrum",
    "correction_force",
    "fit_correction",
    "analyse_chain",
    "chain_table",
    "coupling_sweep",
    "write_chain_figures",
]

MASSES_PER_CHAIN = 3
#: Default coupling stiffness k (N/m); the paper does not give it (see module docstring).
DEFAULT_COUPLING_N_PER_M = 2500.0
#: Default integration tolerances: halving them changes no reported digit (tested).
DEFAULT_RTOL = 1e-8
DEFAULT_ATOL = 1e-10
#: Fraction of the record tapered at its end before the FFT of Eq. (28).
DEFAULT_TAPER_FRACTION = 0.1
#: Raised-cosine flank of the first-mode band, as a fraction of the band width.
DEFAULT_EDGE_FRACTION = 0.25
#: Upper edge of the first-mode band at most this many ω1: 2 ω1 stays outside it.
BAND_HIGH_CAP = 1.75
#: First-mode periods dropped at the start of the fit window (band-pass transient).
DEFAULT_SKIP_PERIODS = 3.0
#: Record length (s) and output sampling interval (s) of the simulations.
DEFAULT_DURATION_S = 60.0
DEFAULT_SAMPLE_INTERVAL_S = 0.01
#: Struck mass (0-based): mass 3 of chain 1, as in the caption of Fig. 7 ("impact at m3").
DEFAULT_IMPACT_MASS = 2
#: Significant digits printed/compared for the fitted coefficients: halving the integrator
#: tolerances or the output sampling interval changes none of them (tested).
REPORTED_DIGITS = 3
#: Significant digits of the near-zero k2 of the plain Eq. (30) fit (the consistent fit
#: reports NaN): its third digit moves when the sampling interval is halved (tested).
REPORTED_K2_DIGITS = 1
#: Fits of F_cor(x) (:func:`fit_correction_force`): "consistent" passes x², x³ through the
#: band filter of the force and adds a damping nuisance c_cor ẋ (default); "plain" regresses
#: on the powers of the band-limited x (attenuates k3 by ~30 % on a Duffing oscillator).
FIT_METHODS = ("consistent", "plain")
DEFAULT_FIT_METHOD = "consistent"
#: Below this in-band share of x² (:func:`quadratic_in_band_fraction`) k2 of Eq. (30) is
#: not identifiable from the first-mode band and is reported as NaN (consistent fit).
K2_MIN_IN_BAND_FRACTION = 0.1
#: Couplings (N/m) of the documented sweep (module docstring, benchmark).
SWEEP_COUPLINGS_N_PER_M = (1000.0, 1500.0, 2000.0, 2250.0, 2500.0, 2750.0, 3000.0, 3500.0,
                           4000.0, 5000.0, 6000.0, 7000.0, 10000.0)

# Preloads and impulses of the captions of Figs. 7 and 8 (N=1..4 chains).
_PRESETS = {
    "fig7": {"preloads_N": (100.0, 400.0, 750.0, 950.0),
             "impulses_N_s": (50.0, 100.0, 140.0, 200.0)},
    "fig8": {"preloads_N": (50.0, 400.0, 700.0, 900.0),
             "impulses_N_s": (50.0, 100.0, 140.0, 200.0)},
}


@dataclass(frozen=True)
class ChainParameters:
    """Parameters of Eq. (24); defaults are the caption of Fig. 7.

    The paper's values are dimensionless; we read them as SI units.

    Parameters
    ----------
    mass_kg : float
        Mass m of every mass (kg). Captions: 1.
    damping_N_s_per_m : float
        Damper c between each base mass and the base (N s/m). Captions: 0.5.
    contact_stiffness_N_per_m : float
        Linear contact spring k_c to the base (N/m). Captions: 1000.
    cubic_stiffness_N_per_m3 : float
        Cubic spring k̄ to the base, force k̄ x³ (N/m³). Captions: 1000.
    coupling_stiffness_N_per_m : float
        Coupling spring k between neighbouring masses, Eq. (25) (N/m). Not in the paper.
    preloads_N : tuple of float
        Static preload P_i on mass 3 of chain i (N); one entry per chain, at least as many as
        the largest chain count analysed.
    impulses_N_s : tuple of float
        Impulse f0 of f0 δ(t) (N s) for 1, 2, 3, ... chains (entry ``n-1`` is used for n
        chains).
    """

    mass_kg: float = 1.0
    damping_N_s_per_m: float = 0.5
    contact_stiffness_N_per_m: float = 1000.0
    cubic_stiffness_N_per_m3: float = 1000.0
    coupling_stiffness_N_per_m: float = DEFAULT_COUPLING_N_PER_M
    preloads_N: tuple[float, ...] = _PRESETS["fig7"]["preloads_N"]
    impulses_N_s: tuple[float, ...] = _PRESETS["fig7"]["impulses_N_s"]

    def __post_init__(self):
        as_positive(self.mass_kg, "mass_kg", error=ModelError)
        as_nonnegative(self.damping_N_s_per_m, "damping_N_s_per_m", error=ModelError)
        as_nonnegative(self.contact_stiffness_N_per_m, "contact_stiffness_N_per_m",
                       error=ModelError)
        as_nonnegative(self.cubic_stiffness_N_per_m3, "cubic_stiffness_N_per_m3",
                       error=ModelError)
        as_nonnegative(self.coupling_stiffness_N_per_m, "coupling_stiffness_N_per_m",
                       error=ModelError)
        for name in ("preloads_N", "impulses_N_s"):
            values = tuple(float(v) for v in getattr(self, name))
            if not values or not all(math.isfinite(v) for v in values):
                raise ModelError(f"{name} must be a non-empty sequence of finite numbers")
            object.__setattr__(self, name, values)

    @classmethod
    def preset(cls, name: str = "fig7", **overrides) -> ChainParameters:
        """Parameters of the caption of Fig. 7 (``"fig7"``) or Fig. 8 (``"fig8"``).

        Parameters
        ----------
        name : {"fig7", "fig8"}
            Which caption's preloads P and impulses f0 to use.
        **overrides
            Any field of :class:`ChainParameters` (SI units as documented there).
        """
        if name not in _PRESETS:
            raise ModelError(f"preset must be one of {sorted(_PRESETS)}, got {name!r}")
        return cls(**{**_PRESETS[name], **overrides})

    def with_coupling(self, coupling_stiffness_N_per_m: float) -> ChainParameters:
        """Copy with the coupling stiffness k replaced (N/m, >= 0; validated)."""
        return dataclasses.replace(self, coupling_stiffness_N_per_m=float(
            as_nonnegative(coupling_stiffness_N_per_m, "k", error=ModelError)))

    def with_impulse_scale(self, scale: float) -> ChainParameters:
        """Copy with every impulse f0 multiplied by ``scale`` (dimensionless, > 0).

        Scale 0.1 turns the captions' 50-200 N s into 5-20 N s: mass-3 amplitudes of about
        0.1 m instead of 1-2 m (module docstring, "Amplitude").
        """
        if isinstance(scale, (bool, str)):
            raise ModelError(f"impulse_scale must be a number, got {scale!r}")
        factor = as_positive(scale, "impulse_scale", error=ModelError)
        if not math.isfinite(factor):
            raise ModelError(f"impulse_scale must be finite, got {scale!r}")
        return dataclasses.replace(
            self, impulses_N_s=tuple(factor * f0 for f0 in self.impulses_N_s))

    def impulse_for(self, n_chains: int) -> float:
        """Impulse f0 (N s) for ``n_chains`` chains."""
        n = as_positive_int(n_chains, "n_chains", error=ModelError)
        if n > len(self.impulses_N_s):
            raise ModelError(f"n_chains={n}: impulses_N_s gives only "
                             f"{len(self.impulses_N_s)} values")
        return self.impulses_N_s[n - 1]


@dataclass(frozen=True)
class ChainSystem:
    """Matrices of Eqs. (24)-(26) for ``n_chains`` chains (``3 n`` degrees of freedom).

    ``mass``, ``damping``, ``contact``, ``coupling`` are the matrices M, C, Kc, K (SI);
    ``cubic`` is the diagonal of K̄ (N/m³); ``load`` is the static part of F̄ (the preloads,
    N); ``base_index`` / ``preload_index`` are the 0-based indices of masses 1, 4, ... and
    3, 6, ...
    """

    n_chains: int
    mass: np.ndarray
    damping: np.ndarray
    contact: np.ndarray
    coupling: np.ndarray
    cubic: np.ndarray
    load: np.ndarray
    base_index: np.ndarray
    preload_index: np.ndarray

    @property
    def n_dof(self) -> int:
        """Number of masses."""
        return self.mass.shape[0]

    @property
    def linear_stiffness(self) -> np.ndarray:
        """Kc + K (N/m)."""
        return self.contact + self.coupling

    def restoring_force(self, x_m: np.ndarray) -> np.ndarray:
        """Static restoring force (Kc + K) x + K̄ x³ (N) at displacements ``x_m`` (m)."""
        return self.linear_stiffness @ x_m + self.cubic * x_m**3

    def tangent_stiffness(self, x_m: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`restoring_force`, Kc + K + 3 K̄ diag(x²) (N/m)."""
        return self.linear_stiffness + np.diag(3.0 * self.cubic * x_m**2)


@dataclass(frozen=True)
class ChainResponse:
    """Free response of Eq. (24) after the impulse.

    ``displacement_m`` and ``velocity_m_s`` have shape ``(n_dof, n_samples)`` and are
    absolute (the static equilibrium ``equilibrium_m`` included); ``time_s`` is uniform.
    """

    system: ChainSystem
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    equilibrium_m: np.ndarray
    impact_mass: int
    impulse_N_s: float
    n_rhs_evaluations: int

    @property
    def sample_interval_s(self) -> float:
        """Output sampling interval (s)."""
        return float(self.time_s[1] - self.time_s[0])

    def dynamic_displacement_m(self, mass_index: int) -> np.ndarray:
        """Displacement of one mass about the static equilibrium (m)."""
        return self.displacement_m[mass_index] - self.equilibrium_m[mass_index]


@dataclass(frozen=True)
class ChainFit:
    """Eq. (29) and Eq. (30) fits of F_cor(x) for one chain count.

    Raw coefficients are SI: ``k1`` (N/m), ``k2`` (N/m²), ``k3`` (N/m³). The ``*_norm``
    fields are the dimensionless fit of ``F_cor/(k_c A)`` against ``x/A``:
    ``k1/k_c``, ``k2 A/k_c``, ``k3 A²/k_c`` with ``A = amplitude_m`` (peak envelope of the
    band-limited displacement, m). ``observed_mass``/``impact_mass`` are 0-based indices;
    ``linearised`` marks a fit of the linearised control system; ``fit_method`` is
    "consistent" or "plain" (:func:`fit_correction_force`), ``damping_correction_N_s_per_m``
    the c_cor of the consistent Eq. (29) fit (N s/m; NaN for plain); ``correction_force_N``
    holds the band-limited F_cor minus that c_cor ẋ; ``k3_eq29_control`` and
    ``k3_eq30_control`` (N/m³) are the k3 of that control run through the identical pipeline
    (NaN unless computed, see :func:`chain_table`); ``first_mode_share`` is the share of the
    observed mass's spectral energy inside the first-mode band (dimensionless, Fig. 7a).
    """

    n_chains: int
    k1_eq29: float
    k3_eq29: float
    k1_eq30: float
    k2_eq30: float
    k3_eq30: float
    amplitude_m: float
    first_mode_rad_s: float
    band_rad_s: tuple[float, float]
    contact_stiffness_N_per_m: float
    rms_residual_eq29_N: float
    rms_residual_eq30_N: float
    observed_mass: int = 2
    impact_mass: int = DEFAULT_IMPACT_MASS
    linearised: bool = False
    fit_method: str = DEFAULT_FIT_METHOD
    damping_correction_N_s_per_m: float = math.nan
    k3_eq29_control: float = math.nan
    k3_eq30_control: float = math.nan
    x_m: np.ndarray = field(repr=False, compare=False, default_factory=lambda: np.zeros(0))
    correction_force_N: np.ndarray = field(repr=False, compare=False,
                                           default_factory=lambda: np.zeros(0))
    spectrum_rad_s: np.ndarray = field(repr=False, compare=False,
                                       default_factory=lambda: np.zeros(0))
    spectrum_m: np.ndarray = field(repr=False, compare=False,
                                   default_factory=lambda: np.zeros(0))
    highest_mode_rad_s: float = math.nan
    first_mode_share: float = math.nan

    def _scale(self, power: int) -> float:
        kc = self.contact_stiffness_N_per_m
        return self.amplitude_m ** (power - 1) / kc if kc > 0 else math.nan

    @property
    def k1_eq29_norm(self) -> float:
        """k1/k_c of Eq. (29) (dimensionless)."""
        return self.k1_eq29 * self._scale(1)

    @property
    def k3_eq29_norm(self) -> float:
        """k3 A²/k_c of Eq. (29) (dimensionless)."""
        return self.k3_eq29 * self._scale(3)

    @property
    def k1_eq30_norm(self) -> float:
        """k1/k_c of Eq. (30) (dimensionless)."""
        return self.k1_eq30 * self._scale(1)

    @property
    def k2_eq30_norm(self) -> float:
        """k2 A/k_c of Eq. (30) (dimensionless)."""
        return self.k2_eq30 * self._scale(2)

    @property
    def k3_eq30_norm(self) -> float:
        """k3 A²/k_c of Eq. (30) (dimensionless)."""
        return self.k3_eq30 * self._scale(3)

    def to_dict(self) -> dict:
        """JSON-ready dict ``{"chains", "eq29": {k1, k3}, "eq30": {k1, k2, k3}, ...}``."""
        return {
            "chains": self.n_chains,
            "eq29": {"k1": self.k1_eq29, "k3": self.k3_eq29},
            "eq30": {"k1": self.k1_eq30, "k2": _json_float(self.k2_eq30),
                     "k3": self.k3_eq30},
            "eq29_normalised": {"k1": self.k1_eq29_norm, "k3": self.k3_eq29_norm},
            "eq30_normalised": {"k1": self.k1_eq30_norm,
                                "k2": _json_float(self.k2_eq30_norm),
                                "k3": self.k3_eq30_norm},
            "amplitude_m": self.amplitude_m,
            "first_mode_rad_s": self.first_mode_rad_s,
            "band_rad_s": list(self.band_rad_s),
            "observed_mass": self.observed_mass + 1,
            "impact_mass": self.impact_mass + 1,
            "fit_method": self.fit_method,
            "damping_correction_N_s_per_m": _json_float(self.damping_correction_N_s_per_m),
            "first_mode_share": _json_float(self.first_mode_share),
            "control_k3": {"eq29": _json_float(self.k3_eq29_control),
                           "eq30": _json_float(self.k3_eq30_control)},
        }


def _json_float(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


@dataclass(frozen=True)
class ChainTable:
    """Table 1 (and its Eq. (30) companion) for several chain counts."""

    fits: tuple[ChainFit, ...]
    parameters: ChainParameters
    preset: str | None = None

    def __iter__(self):
        return iter(self.fits)

    def __len__(self) -> int:
        return len(self.fits)

    def to_dict(self) -> list[dict]:
        """List of :meth:`ChainFit.to_dict`, one per chain count (the CLI's ``--json``)."""
        return [f.to_dict() for f in self.fits]

    def to_pandas(self):
        """DataFrame indexed by chain count with raw and normalised coefficients."""
        import pandas as pd

        rows = []
        for f in self.fits:
            rows.append({
                "chains": f.n_chains,
                "k1_eq29": f.k1_eq29, "k3_eq29": f.k3_eq29,
                "k1_eq30": f.k1_eq30, "k2_eq30": f.k2_eq30, "k3_eq30": f.k3_eq30,
                "k1_eq29_norm": f.k1_eq29_norm, "k3_eq29_norm": f.k3_eq29_norm,
                "k1_eq30_norm": f.k1_eq30_norm, "k2_eq30_norm": f.k2_eq30_norm,
                "k3_eq30_norm": f.k3_eq30_norm,
                "amplitude_m": f.amplitude_m, "first_mode_rad_s": f.first_mode_rad_s,
                "first_mode_share": f.first_mode_share,
                "k3_eq29_control": f.k3_eq29_control, "k3_eq30_control": f.k3_eq30_control,
            })
        return pd.DataFrame(rows).set_index("chains")


@dataclass(frozen=True)
class CouplingSweep:
    """|k3| of Eq. (29) and Eq. (30) against coupling k and chain count."""

    coupling_N_per_m: np.ndarray
    chains: tuple[int, ...]
    tables: tuple[ChainTable, ...]

    def monotone(self, which: str = "k3_eq29") -> np.ndarray:
        """Per k, whether |``which``| falls strictly with every added chain."""
        out = []
        for table in self.tables:
            fits = sorted(table.fits, key=lambda f: f.n_chains)
            values = np.abs([getattr(f, which) for f in fits])
            out.append(bool(np.all(np.diff(values) < 0)))
        return np.array(out)

    def to_pandas(self):
        """Long DataFrame: one row per (k, chains) with raw and normalised coefficients."""
        import pandas as pd

        frames = []
        for k, table in zip(self.coupling_N_per_m, self.tables, strict=True):
            df = table.to_pandas().reset_index()
            df.insert(0, "coupling_N_per_m", k)
            frames.append(df)
        return pd.concat(frames, ignore_index=True)


def as_mass_index(value, n_dof: int, name: str) -> int:
    """Return ``value`` as a 0-based mass index in ``[0, n_dof)``; ModelError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not 0 <= value < n_dof:
        raise ModelError(f"{name} must be an index in [0, {n_dof}), got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------
# Matrices, Eqs. (25)-(26)
# ---------------------------------------------------------------------------------------

def coupling_matrix(n_chains: int, coupling_stiffness_N_per_m: float) -> np.ndarray:
    """K of Eq. (25): k times the graph Laplacian of the 3 x n grid of masses.

    Mass j of chain i (0-based index ``3 i + j``) is coupled to masses j±1 of its chain and to
    mass j of chains i±1 (paper-notes: Eq. (25)). For one chain
    ``K = k [[1, -1, 0], [-1, 2, -1], [0, -1, 1]]``.

    Parameters
    ----------
    n_chains : int
        Number of chains n >= 1.
    coupling_stiffness_N_per_m : float
        Coupling spring k (N/m).

    Returns
    -------
    ndarray, shape (3 n, 3 n)
        Stiffness matrix (N/m).
    """
    n = as_positive_int(n_chains, "n_chains", error=ModelError)
    k = as_nonnegative(coupling_stiffness_N_per_m, "coupling_stiffness_N_per_m",
                       error=ModelError)
    size = MASSES_PER_CHAIN * n
    stiffness = np.zeros((size, size))
    for i in range(n):
        for j in range(MASSES_PER_CHAIN):
            a = MASSES_PER_CHAIN * i + j
            neighbours = []
            if j + 1 < MASSES_PER_CHAIN:
                neighbours.append(a + 1)  # next mass of the same chain
            if i + 1 < n:
                neighbours.append(a + MASSES_PER_CHAIN)  # same mass of the next chain
            for b in neighbours:
                stiffness[a, a] += k
                stiffness[b, b] += k
                stiffness[a, b] -= k
                stiffness[b, a] -= k
    return stiffness


def chain_system(n_chains: int, parameters: ChainParameters | None = None) -> ChainSystem:
    """Build M, C, Kc, K, K̄ and the static load of Eqs. (24)-(26).

    Parameters
    ----------
    n_chains : int
        Number of chains n >= 1 (needs ``len(parameters.preloads_N) >= n``).
    parameters : ChainParameters, optional
        Physical parameters (SI); default: caption of Fig. 7 with the default k.

    Returns
    -------
    ChainSystem
    """
    p = parameters if parameters is not None else ChainParameters()
    n = as_positive_int(n_chains, "n_chains", error=ModelError)
    if n > len(p.preloads_N):
        raise ModelError(f"n_chains={n}: preloads_N gives only {len(p.preloads_N)} values")
    size = MASSES_PER_CHAIN * n
    base = np.arange(0, size, MASSES_PER_CHAIN)          # masses 1, 4, 7, ...   Eq. (26)
    loaded = np.arange(2, size, MASSES_PER_CHAIN)        # masses 3, 6, 9, ...   Eq. (26)
    on_base = np.zeros(size)
    on_base[base] = 1.0
    load = np.zeros(size)
    load[loaded] = p.preloads_N[:n]                      # F̄ = {f(t) 0 P1 0 0 P2 ...}
    return ChainSystem(
        n_chains=n,
        mass=p.mass_kg * np.eye(size),                   # M = m I
        damping=np.diag(p.damping_N_s_per_m * on_base),  # C = diag(c 0 0 c 0 0 ...)
        contact=np.diag(p.contact_stiffness_N_per_m * on_base),  # Kc
        coupling=coupling_matrix(n, p.coupling_stiffness_N_per_m),  # K, Eq. (25)
        cubic=p.cubic_stiffness_N_per_m3 * on_base,      # K̄ = diag(k̄ 0 0 k̄ 0 0 ...)
        load=load,
        base_index=base,
        preload_index=loaded,
    )


# ---------------------------------------------------------------------------------------
# Static equilibrium and linearised modes
# ---------------------------------------------------------------------------------------

def equation_24_residual(system: ChainSystem, x_m, v_m_s=None, a_m_s2=None) -> np.ndarray:
    """Residual of Eq. (24) without the impulse, M a + C v + (Kc + K) x + K̄ x³ - F̄ (N).

    Parameters
    ----------
    system : ChainSystem
    x_m : array_like, shape (n_dof,)
        Displacements (m).
    v_m_s, a_m_s2 : array_like, optional
        Velocities (m/s) and accelerations (m/s²); zero if omitted (static check).
    """
    x = np.asarray(x_m, dtype=float)
    v = np.zeros_like(x) if v_m_s is None else np.asarray(v_m_s, dtype=float)
    a = np.zeros_like(x) if a_m_s2 is None else np.asarray(a_m_s2, dtype=float)
    return system.mass @ a + system.damping @ v + system.restoring_force(x) - system.load


def static_equilibrium(system: ChainSystem, *, tol_N: float = 1e-12,
                       max_iter: int = 100) -> np.ndarray:
    """Preloaded static equilibrium: solve (Kc + K) x + K̄ x³ = F̄ (Eq. (24) at rest).

    Newton's method from the linear solution. The restoring force is the gradient of a
    strictly convex energy when every chain touches the base (k_c > 0 or k̄ > 0, k > 0 or one
    chain), so the solution is unique.

    Parameters
    ----------
    system : ChainSystem
    tol_N : float
        Stop when max |residual| <= ``tol_N`` times max(1, max |P|) (N).
    max_iter : int
        Newton iterations before giving up.

    Returns
    -------
    ndarray, shape (n_dof,)
        Static displacements (m).
    """
    scale = max(1.0, float(np.max(np.abs(system.load))))
    # Linear start; a tiny stiffness keeps the start defined when k_c = 0.
    start = system.linear_stiffness + 1e-9 * scale * np.eye(system.n_dof)
    x = np.linalg.solve(start, system.load)
    for _ in range(max_iter):
        residual = system.restoring_force(x) - system.load
        if np.max(np.abs(residual)) <= tol_N * scale:
            return x
        try:
            step = np.linalg.solve(system.tangent_stiffness(x), residual)
        except np.linalg.LinAlgError:
            raise ModelError("no static equilibrium: a chain is not held to the base "
                             "(coupling_stiffness_N_per_m = 0 with several masses?)") from None
        # Damped Newton: halve the step until the residual decreases (cubic overshoot).
        norm = np.linalg.norm(residual)
        alpha = 1.0
        while alpha > 1e-6:
            trial = x - alpha * step
            if np.linalg.norm(system.restoring_force(trial) - system.load) < norm:
                break
            alpha *= 0.5
        x = trial
    raise ModelError("static_equilibrium did not converge; check the stiffness parameters")


def linear_modes(system: ChainSystem, x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Natural angular frequencies (rad/s) and mass-normalised modes of Eq. (24) linearised at
    ``x_m`` (m), sorted by frequency."""
    m = system.mass[0, 0]
    w2, modes = np.linalg.eigh(system.tangent_stiffness(np.asarray(x_m, float)) / m)
    return np.sqrt(np.clip(w2, 0.0, None)), modes / math.sqrt(m)


# ---------------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------------

def simulate_chain(n_chains: int, parameters: ChainParameters | None = None, *,
                   duration_s: float = DEFAULT_DURATION_S,
                   sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                   impact_mass: int = DEFAULT_IMPACT_MASS, impulse_N_s: float | None = None,
                   first_mode_velocity: float | None = None, linearised: bool = False,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> ChainResponse:
    """Integrate Eq. (24) from the preloaded equilibrium after the impulse f0 δ(t).

    The Dirac impulse on a mass at rest is the initial velocity ``f0/m`` of that mass
    (momentum jump; positions are continuous). Integration: scipy ``solve_ivp`` (DOP853) on
    the first-order state ``[x, ẋ]``, output on a uniform grid.

    Parameters
    ----------
    n_chains : int
        Number of chains.
    parameters : ChainParameters, optional
        Physical parameters; default: Fig. 7 caption.
    duration_s : float
        Simulated time (s).
    sample_interval_s : float
        Output sampling interval (s); must resolve the highest mode (Nyquist).
    impact_mass : int
        0-based index of the struck mass: 2 = mass 3 of chain 1 (caption of Fig. 7, default),
        0 = mass 1 (Eq. (26)).
    impulse_N_s : float, optional
        f0 (N s); default ``parameters.impulse_for(n_chains)``.
    first_mode_velocity : float, optional
        Instead of the impulse, start with the velocities ``b Φ_1`` of the first linearised
        mode (mass-normalised, so b is a modal velocity in m kg^1/2 / s): only the first mode
        rings, the reference case for the small-amplitude limit
        (:mod:`estimator.contact.backbone`). ``impact_mass``/``impulse_N_s`` are then unused.
    linearised : bool
        Integrate the system linearised about the static equilibrium instead (cubic springs
        replaced by their tangent ``3 k̄ x_s²``): the linear control run whose k3 measures
        what the identification pipeline itself contributes. It is stepped exactly with the
        state-transition matrix ``expm(A dt)`` (``rtol``/``atol`` unused).
    rtol, atol : float
        ``solve_ivp`` tolerances (relative; absolute in m and m/s).

    Returns
    -------
    ChainResponse
    """
    from scipy.integrate import solve_ivp

    p = parameters if parameters is not None else ChainParameters()
    system = chain_system(n_chains, p)
    duration = as_positive(duration_s, "duration_s", error=ModelError)
    dt = as_positive(sample_interval_s, "sample_interval_s", error=ModelError)
    if dt * 8 > duration:
        raise ModelError("sample_interval_s must be much smaller than duration_s")
    impact_mass = as_mass_index(impact_mass, system.n_dof, "impact_mass")
    f0 = p.impulse_for(system.n_chains) if impulse_N_s is None else \
        as_nonnegative(impulse_N_s, "impulse_N_s", error=ModelError)
    rtol = as_positive(rtol, "rtol", error=ModelError)
    atol = as_positive(atol, "atol", error=ModelError)

    x_static = static_equilibrium(system)
    omega, _ = linear_modes(system, x_static)
    if omega[-1] * dt > math.pi:
        raise ModelError(f"sample_interval_s={dt} does not resolve the highest mode "
                         f"({omega[-1]:.3g} rad/s); use < {math.pi / omega[-1]:.3g} s")

    n = system.n_dof
    m = p.mass_kg
    stiffness = system.linear_stiffness
    cubic = system.cubic
    damping = np.diag(system.damping)
    load = system.load

    def rhs(_t, y):
        x = y[:n]
        v = y[n:]
        # Eq. (24) solved for the acceleration; the impulse is in the initial state.
        return np.concatenate((v, (load - stiffness @ x - cubic * x**3 - damping * v) / m))

    y0 = np.concatenate((x_static, np.zeros(n)))
    if first_mode_velocity is None:
        y0[n + impact_mass] = f0 / m
    else:
        b = as_float(first_mode_velocity, "first_mode_velocity", error=ModelError)
        if b == 0.0 or not math.isfinite(b):
            raise ModelError(f"first_mode_velocity must be finite and nonzero, got {b!r}")
        y0[n:] = b * linear_modes(system, x_static)[1][:, 0]
        f0 = 0.0
    # N samples spanning N dt = duration_s exactly, so that halving dt keeps the FFT bins.
    n_samples = int(round(duration / dt))
    time = np.arange(n_samples) * dt
    if linearised:
        # Eq. (24) linearised about x_s ((Kc + K) x_s + K̄ x_s³ = F̄) is linear with constant
        # coefficients: step it exactly with the state-transition matrix expm(A dt).
        from scipy.linalg import expm

        state = np.zeros((2 * n, 2 * n))
        state[:n, n:] = np.eye(n)
        state[n:, :n] = -system.tangent_stiffness(x_static) / m
        state[n:, n:] = -np.diag(damping) / m
        transition = expm(state * dt)
        y = np.empty((2 * n, n_samples))
        y[:, 0] = y0 - np.concatenate((x_static, np.zeros(n)))
        for i in range(1, n_samples):
            y[:, i] = transition @ y[:, i - 1]
        y[:n] += x_static[:, None]
        nfev = 0
    else:
        sol = solve_ivp(rhs, (0.0, time[-1]), y0, method="DOP853", t_eval=time,
                        rtol=rtol, atol=atol)
        if not sol.success:  # runaway amplitudes only (impulses far beyond the captions')
            raise ModelError(f"integration failed: {sol.message}")
        y, nfev = sol.y, int(sol.nfev)
    logger.debug("chains=%d: %d RHS evaluations", n_chains, nfev)
    return ChainResponse(system=system, time_s=time, displacement_m=y[:n],
                         velocity_m_s=y[n:], equilibrium_m=x_static,
                         impact_mass=int(impact_mass), impulse_N_s=float(f0),
                         n_rhs_evaluations=nfev)


def mechanical_energy(response: ChainResponse) -> np.ndarray:
    """Total mechanical energy (J) at every sample, including the preloads' potential.

    ``E = ½ ẋᵀ M ẋ + ½ xᵀ (Kc + K) x + ¼ Σ k̄ x⁴ - F̄ᵀ x``; by Eq. (24)
    ``dE/dt = -ẋᵀ C ẋ <= 0``, so E never increases when c >= 0.
    """
    s = response.system
    x = response.displacement_m
    v = response.velocity_m_s
    kinetic = 0.5 * np.einsum("it,ij,jt->t", v, s.mass, v)
    elastic = 0.5 * np.einsum("it,ij,jt->t", x, s.linear_stiffness, x)
    cubic = 0.25 * np.sum(s.cubic[:, None] * x**4, axis=0)
    return kinetic + elastic + cubic - s.load @ x


def response_spectrum(response: ChainResponse, mass_index: int = 0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum of one mass's dynamic displacement (Fig. 7a).

    Parameters
    ----------
    response : ChainResponse
    mass_index : int
        0-based mass index (0 = mass 1).

    Returns
    -------
    angular_frequency_rad_s, amplitude_m : ndarray
        ``|FFT| * 2 / N`` of the displacement about equilibrium (m).
    """
    x = response.dynamic_displacement_m(mass_index)
    spectrum = np.abs(np.fft.rfft(x)) * 2.0 / x.size
    omega = 2.0 * np.pi * np.fft.rfftfreq(x.size, response.sample_interval_s)
    return omega, spectrum


# ---------------------------------------------------------------------------------------
# Reduced system, Eqs. (27)-(30)
# ---------------------------------------------------------------------------------------

def first_mode_band(system: ChainSystem, x_static_m: np.ndarray) -> tuple[float, float, float]:
    """``(ω1, low, high)`` (rad/s): the first linearised mode and the band kept around it,
    ``[ω1/2, min((ω1 + ω2)/2, BAND_HIGH_CAP ω1)]`` (``ω2`` omitted for one degree of freedom).

    The cap keeps the second harmonic 2 ω1, flank included, out of the band: Eq. (29) has no
    term for it, and letting its raised-cosine flank pass it biased k3 by +4 % at a
    first-mode amplitude of 0.11 m, +39 % at 0.02 m (one chain, default k).
    """
    omega, _ = linear_modes(system, x_static_m)
    w1 = float(omega[0])
    high = BAND_HIGH_CAP * w1
    if omega.size > 1:
        high = min(high, 0.5 * (w1 + float(omega[1])))
    return w1, 0.5 * w1, high


def first_mode_mass(system: ChainSystem, x_static_m: np.ndarray) -> int:
    """0-based index of the mass with the largest share of the first linearised mode.

    For the caption parameters and every k tried this is mass 3 of chain 1 (index 2), the
    struck preloaded end. Observing a mass the first mode hardly moves (mass 1 for k << k_c)
    fills the first-mode band with leakage from other modes (the defect this replaces).
    """
    _, modes = linear_modes(system, x_static_m)
    return int(np.argmax(np.abs(modes[:, 0])))


def end_taper(n_samples: int, taper_fraction: float = DEFAULT_TAPER_FRACTION) -> np.ndarray:
    """Window that is 1, then falls to 0 as a half Hann over the last ``taper_fraction``
    of ``n_samples`` samples (dimensionless)."""
    frac = as_nonnegative(taper_fraction, "taper_fraction", error=ModelError)
    if frac > 0.5:
        raise ModelError(f"taper_fraction must be <= 0.5, got {frac!r}")
    window = np.ones(int(n_samples))
    n_taper = int(round(frac * n_samples))
    if n_taper > 0:
        phase = np.arange(1, n_taper + 1) / n_taper
        window[-n_taper:] = 0.5 * (1.0 + np.cos(np.pi * phase))
    return window


def band_window(omega_rad_s: np.ndarray, low_rad_s: float, high_rad_s: float,
                edge_fraction: float = DEFAULT_EDGE_FRACTION) -> np.ndarray:
    """Smooth band-pass gain (dimensionless): 0 outside ``[low, high]`` (rad/s), 1 in its
    middle, raised-cosine flanks each ``edge_fraction`` of the band wide.

    A brick-wall band (the previous method) rings for the whole record; the flanks make the
    filter's impulse response short, so its transient can be discarded.
    """
    frac = as_nonnegative(edge_fraction, "edge_fraction", error=ModelError)
    if frac > 0.5:
        raise ModelError(f"edge_fraction must be <= 0.5, got {frac!r}")
    w = np.asarray(omega_rad_s, dtype=float)
    edge = frac * (high_rad_s - low_rad_s)
    gain = ((w >= low_rad_s) & (w <= high_rad_s)).astype(float)
    if edge > 0:
        rise = (w >= low_rad_s) & (w < low_rad_s + edge)
        gain[rise] = 0.5 * (1.0 - np.cos(np.pi * (w[rise] - low_rad_s) / edge))
        fall = (w > high_rad_s - edge) & (w <= high_rad_s)
        gain[fall] = 0.5 * (1.0 - np.cos(np.pi * (high_rad_s - w[fall]) / edge))
    return gain


@dataclass(frozen=True)
class CorrectionForce:
    """Band-limited displacement and correction force of Eq. (28), over the fit window.

    ``time_s`` (s), ``x_m`` (m, about equilibrium), ``force_N`` (N) and ``envelope_m`` (m,
    modulus of the analytic band-limited displacement) are restricted to the samples used
    by the fits; ``band_rad_s`` and ``first_mode_rad_s`` are in rad/s. The band-filtered
    regressors of the consistent fit (:func:`fit_correction`) are ``velocity_m_s`` (ẋ of the
    band-limited x, m/s), ``square_m2`` and ``cube_m3`` (the band-limited x squared and
    cubed, then passed through the same band filter as the force; m², m³).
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


def correction_force(response: ChainResponse, parameters: ChainParameters | None = None, *,
                     mass_index: int | None = None,
                     band_rad_s: tuple[float, float] | None = None,
                     taper_fraction: float = DEFAULT_TAPER_FRACTION,
                     edge_fraction: float = DEFAULT_EDGE_FRACTION,
                     skip_periods: float = DEFAULT_SKIP_PERIODS) -> CorrectionForce:
    """Band-limited x(t) and F_cor(t) of one mass by Eq. (28) and an inverse FFT.

    ``F̄cor(ω) = -(-m ω² + k_c + i ω c) x̄(ω)`` (Eq. (28) with the damping the paper's text
    omits, paper-notes), kept only in the band around the first mode.

    Method (each step removes an artefact that, in the previous version, gave a linear
    system almost the same k3 as the cubic one):

    1. The record of the observed mass is tapered at its end (:func:`end_taper`) and
       extended *oddly* to negative time, ``x(-t) = -x(t)``. The response starts at
       equilibrium (x = 0) with a velocity jump; zero-padding it leaves a kink whose spectrum
       (∝ ω⁻²) leaks into every band. The odd extension is smooth through t = 0 (x, ẋ, ẍ
       continuous when the observed mass has no damper, as for mass 3), so that leakage falls
       to ∝ ω⁻⁵, and it doubles the frequency resolution.
    2. The band ``[ω1/2, min((ω1+ω2)/2, 1.75 ω1)]`` (:func:`first_mode_band`) is applied
       with raised-cosine flanks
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
    parameters : ChainParameters, optional
        m (kg), c (N s/m), k_c (N/m) of the reduced model; default: the module defaults.
    mass_index : int, optional
        Observed mass (0-based); default :func:`first_mode_mass` (mass 3 of chain 1 here).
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
        # One-sided spectrum times 2: the real part is the band-limited signal, the modulus
        # its envelope (analytic signal). Over the whole extended period.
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


def fit_correction(x_m, force_N, equation: int = 29, *, square_m2=None, cube_m3=None,
                   velocity_m_s=None) -> tuple[np.ndarray, float]:
    """Least-squares fit of Eq. (29) ``k1 x + k3 x³`` or Eq. (30) ``k1 x + k2 x² + k3 x³``.

    By default the regressors are the powers of ``x_m`` itself (the *plain* fit). The
    *consistent* fit of band-limited data (the default of :func:`analyse_chain`) passes the
    powers through the same band filter as the force (``square_m2``, ``cube_m3`` from
    :class:`CorrectionForce`): the band-limited force cannot contain the 3ω part of x³, so
    regressing it on the plain x³ attenuates k3 (by 30 % on a Duffing oscillator of known
    k3, tested). ``velocity_m_s`` adds a nuisance term ``c_cor ẋ``: the first mode's own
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
    """
    if method == "plain":
        coef, rms = fit_correction(cf.x_m, cf.force_N, equation)
        return coef, math.nan, rms
    if method != "consistent":
        raise ModelError(f"fit_method must be one of {FIT_METHODS}, got {method!r}")
    if equation == 30 and quadratic_in_band_fraction(cf) < K2_MIN_IN_BAND_FRACTION:
        # x² lives at 0 and 2 ω1, outside the band: nothing in the band-limited force can
        # tell k2 (a fit with it returns noise of either sign, 1e2-1e4 N/m², and moves k3).
        (k1, k3, damping), rms = fit_correction(cf.x_m, cf.force_N, 29, cube_m3=cf.cube_m3,
                                                velocity_m_s=cf.velocity_m_s)
        return np.array([k1, math.nan, k3]), float(damping), rms
    coef, rms = fit_correction(cf.x_m, cf.force_N, equation, square_m2=cf.square_m2,
                               cube_m3=cf.cube_m3, velocity_m_s=cf.velocity_m_s)
    return coef[:-1], float(coef[-1]), rms


def quadratic_in_band_fraction(cf: CorrectionForce) -> float:
    """Share of x² (ratio of standard deviations) that the first-mode band passes.

    x² of the first mode lives at 0 and 2 ω1, both outside the band of
    :func:`first_mode_band`, so this is small (below 0.04 for the chains here); it is large
    (0.2-0.6) only with a band widened past 2 ω1 (``band_rad_s``). k2 of Eq. (30) is
    reported only above :data:`K2_MIN_IN_BAND_FRACTION`.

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


def analyse_chain(n_chains: int, parameters: ChainParameters | None = None, *,
                  duration_s: float = DEFAULT_DURATION_S,
                  sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                  impact_mass: int = DEFAULT_IMPACT_MASS, observed_mass: int | None = None,
                  band_rad_s: tuple[float, float] | None = None,
                  taper_fraction: float = DEFAULT_TAPER_FRACTION,
                  edge_fraction: float = DEFAULT_EDGE_FRACTION,
                  skip_periods: float = DEFAULT_SKIP_PERIODS,
                  linearised: bool = False, first_mode_velocity: float | None = None,
                  fit_method: str = DEFAULT_FIT_METHOD,
                  rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> ChainFit:
    """Simulate Eq. (24) and fit Eqs. (29) and (30) for one chain count.

    Parameters are those of :func:`simulate_chain` (``linearised`` and
    ``first_mode_velocity`` included), :func:`correction_force` (``observed_mass`` is the
    latter's ``mass_index``; default the mass with the largest first-mode share) and
    :func:`fit_correction_force` (``fit_method``, "consistent" or "plain").

    Returns
    -------
    ChainFit
    """
    p = parameters if parameters is not None else ChainParameters()
    if fit_method not in FIT_METHODS:
        raise ModelError(f"fit_method must be one of {FIT_METHODS}, got {fit_method!r}")
    response = simulate_chain(n_chains, p, duration_s=duration_s,
                              sample_interval_s=sample_interval_s, impact_mass=impact_mass,
                              first_mode_velocity=first_mode_velocity,
                              linearised=linearised, rtol=rtol, atol=atol)
    if observed_mass is not None:
        observed_mass = as_mass_index(observed_mass, response.system.n_dof, "observed_mass")
    cf = correction_force(response, p, mass_index=observed_mass, band_rad_s=band_rad_s,
                          taper_fraction=taper_fraction, edge_fraction=edge_fraction,
                          skip_periods=skip_periods)
    omega, amplitude = response_spectrum(response, cf.mass_index)   # for Fig. 7a
    energy = amplitude[1:] ** 2
    in_band = (omega[1:] >= cf.band_rad_s[0]) & (omega[1:] <= cf.band_rad_s[1])
    share = float(energy[in_band].sum() / energy.sum()) if energy.sum() > 0 else math.nan
    (k1, k3), damping29, rms29 = fit_correction_force(cf, 29, fit_method)
    (c1, c2, c3), _, rms30 = fit_correction_force(cf, 30, fit_method)
    # Points for Figs. 7b/8: the part of the band-limited F_cor that x explains.
    force = cf.force_N if math.isnan(damping29) else cf.force_N - damping29 * cf.velocity_m_s
    return ChainFit(n_chains=response.system.n_chains, k1_eq29=float(k1), k3_eq29=float(k3),
                    k1_eq30=float(c1), k2_eq30=float(c2), k3_eq30=float(c3),
                    amplitude_m=cf.amplitude_m, first_mode_rad_s=cf.first_mode_rad_s,
                    band_rad_s=cf.band_rad_s,
                    contact_stiffness_N_per_m=p.contact_stiffness_N_per_m,
                    rms_residual_eq29_N=rms29, rms_residual_eq30_N=rms30,
                    observed_mass=cf.mass_index, impact_mass=int(impact_mass),
                    linearised=bool(linearised), fit_method=fit_method,
                    damping_correction_N_s_per_m=damping29,
                    x_m=cf.x_m, correction_force_N=force,
                    spectrum_rad_s=omega, spectrum_m=amplitude,
                    highest_mode_rad_s=float(
                        linear_modes(response.system, response.equilibrium_m)[0][-1]),
                    first_mode_share=share)


def chain_table(chains: Iterable[int] = (1, 2, 3, 4), k: float | None = None,
                preset: str = "fig7", parameters: ChainParameters | None = None,
                control: bool = False, impulse_scale: float = 1.0,
                **options) -> ChainTable:
    """Table 1 of the paper (Eq. (29)) with the Eq. (30) coefficients, per chain count.

    Parameters
    ----------
    chains : iterable of int
        Chain counts (each >= 1 and <= the number of preloads, 4 for the presets).
    k : float, optional
        Coupling stiffness (N/m); default :data:`DEFAULT_COUPLING_N_PER_M` (or the one in
        ``parameters``).
    preset : {"fig7", "fig8"}
        Caption whose P and f0 are used (ignored when ``parameters`` is given).
    parameters : ChainParameters, optional
        Full parameter set; ``k`` still overrides its coupling if given.
    control : bool
        Also run the linearised control system (:func:`simulate_chain` ``linearised=True``)
        through the identical pipeline and store its k3 in ``k3_eq29_control`` /
        ``k3_eq30_control``. Doubles the run time.
    impulse_scale : float
        Factor on every impulse f0 (dimensionless, > 0;
        :meth:`ChainParameters.with_impulse_scale`); 1 = the captions.
    **options
        Passed to :func:`analyse_chain` (``duration_s``, ``rtol``, ``impact_mass``, ...).

    Returns
    -------
    ChainTable

    Notes
    -----
    Table 1's digits are not matched: the paper does not give k nor how F_cor and x were
    normalised. The raw coefficients here are SI; the ``*_norm`` ones are dimensionless. The
    reproducible result is the trend, |k3| falling as chains are added (4.3x from 1 to 4
    chains at the default k, paper ~30x), and it holds only for some k (module docstring).
    """
    counts = tuple(chains)
    if not counts:
        raise ModelError("chains must list at least one chain count")
    counts = tuple(as_positive_int(n, "chains", error=ModelError) for n in counts)
    if parameters is None:
        parameters = ChainParameters.preset(preset)
        used_preset = preset
    else:
        used_preset = None
    if k is not None:
        parameters = parameters.with_coupling(k)
    if impulse_scale != 1.0:
        parameters = parameters.with_impulse_scale(impulse_scale)
    limit = min(len(parameters.preloads_N), len(parameters.impulses_N_s))
    for n in counts:
        if n > limit:
            raise ModelError(f"chains: {n} exceeds the {limit} chains the parameters define")
    fits = []
    for n in counts:
        logger.info("contact chains: simulating %d chain(s), k = %g N/m", n,
                    parameters.coupling_stiffness_N_per_m)
        fit = analyse_chain(n, parameters, **options)
        if control:
            base = analyse_chain(n, parameters, linearised=True, **options)
            fit = dataclasses.replace(fit, k3_eq29_control=base.k3_eq29,
                                      k3_eq30_control=base.k3_eq30)
        fits.append(fit)
    return ChainTable(fits=tuple(fits), parameters=parameters, preset=used_preset)


def coupling_sweep(k_values: Sequence[float] = SWEEP_COUPLINGS_N_PER_M,
                   chains: Iterable[int] = (1, 2, 3, 4), preset: str = "fig7",
                   iterate=None, **options) -> CouplingSweep:
    """Recompute the table for several coupling stiffnesses k (N/m).

    Parameters
    ----------
    k_values : sequence of float
        Coupling stiffnesses (N/m).
    chains : iterable of int
        Chain counts.
    preset : {"fig7", "fig8"}
        Caption parameters.
    iterate : callable, optional
        Wraps the k values while they are computed, e.g. the CLI's progress bar
        (:func:`estimator.cli.common.progress`).
    **options
        Passed to :func:`chain_table` (``impulse_scale``, ``control``) and
        :func:`analyse_chain`.

    Returns
    -------
    CouplingSweep
        ``.monotone()`` tells, per k, whether |k3| falls strictly with each added chain.
    """
    ks = np.array([as_nonnegative(k, "k_values", error=ModelError) for k in k_values])
    if ks.size == 0:
        raise ModelError("k_values must not be empty")
    counts = tuple(chains)
    tables = [chain_table(counts, k=float(k), preset=preset, **options)
              for k in (iterate(list(ks)) if iterate is not None else ks)]
    return CouplingSweep(coupling_N_per_m=ks, chains=counts, tables=tuple(tables))


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------

def write_chain_figures(out_dir, chains: Iterable[int] = (1, 2, 3, 4), k: float | None = None,
                        *, table_fig7: ChainTable | None = None,
                        table_fig8: ChainTable | None = None, **options) -> list[Path]:
    """Write Fig. 7a (spectra), Fig. 7b (Eq. (29) fits) and Fig. 8 (Eq. (30) fits) as PNG.

    Parameters
    ----------
    out_dir : path
        Output folder (created if needed).
    chains : iterable of int
        Chain counts to plot.
    k : float, optional
        Coupling stiffness (N/m).
    table_fig7, table_fig8 : ChainTable, optional
        Precomputed tables (Fig. 7 and Fig. 8 presets) to avoid recomputing the fits.
    **options
        Passed to :func:`analyse_chain` / :func:`simulate_chain` (``duration_s``, ...).

    Returns
    -------
    list of Path
        ``fig7a_spectra.png``, ``fig7b_eq29.png``, ``fig8_eq30.png``.
    """
    from estimator.plotting import pyplot, save_png

    plt = pyplot()
    out = Path(out_dir)
    counts = tuple(chains)
    t7 = table_fig7 if table_fig7 is not None else chain_table(counts, k=k, preset="fig7",
                                                                **options)
    t8 = table_fig8 if table_fig8 is not None else chain_table(counts, k=k, preset="fig8",
                                                                **options)
    paths = []

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    top = 0.0
    for f in t7.fits:
        line, = ax.semilogy(f.spectrum_rad_s, f.spectrum_m,
                            label=f"{f.n_chains} chain{'s' if f.n_chains > 1 else ''}: "
                                  f"{100 * f.first_mode_share:.0f} % in first-mode band")
        ax.axvline(f.first_mode_rad_s, color=line.get_color(), ls=":", lw=0.8)
        top = max(top, f.highest_mode_rad_s)
    ax.set_xlim(0, 1.1 * top)
    ax.set_xlabel("angular frequency ω (rad/s)  (dotted: linearised first mode ω1)")
    observed = t7.fits[0].observed_mass
    ax.set_ylabel(f"|x̄{observed + 1}(ω)| (m)")
    ax.set_title(f"Fig. 7a: spectrum of mass {observed + 1} (chain 1), impact at mass "
                 f"{t7.fits[0].impact_mass + 1}, k = "
                 f"{t7.parameters.coupling_stiffness_N_per_m:g} N/m")
    ax.legend()
    paths.append(save_png(fig, out / "fig7a_spectra.png"))

    for table, eq, name in ((t7, 29, "fig7b_eq29.png"), (t8, 30, "fig8_eq30.png")):
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for f in table.fits:
            a = f.amplitude_m
            xs = f.x_m / a
            fs = f.correction_force_N / (f.contact_stiffness_N_per_m * a)
            line, = ax.plot(xs[::4], fs[::4], ".", ms=1, alpha=0.3)
            grid = np.linspace(-1, 1, 201)
            if eq == 29:
                model = f.k1_eq29_norm * grid + f.k3_eq29_norm * grid**3
                label = f"{f.n_chains}: k1={f.k1_eq29_norm:.4f}, k3={f.k3_eq29_norm:.4f}"
            else:
                k2 = f.k2_eq30_norm
                k2_known = not math.isnan(k2)
                model = (f.k1_eq30_norm * grid + (k2 if k2_known else 0.0) * grid**2
                         + f.k3_eq30_norm * grid**3)
                k2_text = f"{k2:.4f}" if k2_known else "n/a"
                label = (f"{f.n_chains}: k1={f.k1_eq30_norm:.4f}, k2={k2_text}, "
                         f"k3={f.k3_eq30_norm:.4f}")
            ax.plot(grid, model, color=line.get_color(), label=label)
        ax.set_xlabel(f"x / A (band-limited displacement of mass "
                      f"{table.fits[0].observed_mass + 1} over its peak envelope)")
        ax.set_ylabel("F_cor / (k_c A)")
        if table.fits and table.fits[0].fit_method == "consistent":
            # The curve is F_cor(x); the points are its band-limited image, which lacks
            # the 3ω part of x³, so they bend less than the curve at the extremes.
            ax.text(0.02, 0.02, "points: band-limited F_cor − c_cor ẋ; curves: fitted F_cor(x)",
                    transform=ax.transAxes, fontsize=7)
        eq_text = "k1 x + k3 x³" if eq == 29 else "k1 x + k2 x² + k3 x³"
        fig_name = "Fig. 7b" if eq == 29 else "Fig. 8"
        ax.set_title(f"{fig_name}: F_cor = {eq_text}, Eq. ({eq}), {table.preset} parameters")
        ax.legend(fontsize=7, title="chains (normalised)", title_fontsize=7)
        paths.append(save_png(fig, out / name))
    return paths
