"""Small-amplitude limit of the reduced contact-chain system (paper Section 5, Eqs. 24-29).

The paper's closing argument is about *small-amplitude* vibration: "for small amplitude
vibrations, and for an increased number of asperities in contact, a linear dependency of the
contact force ... can be adopted". This module gives the limit A -> 0 of the reduced
system's k1 and k3 of Eq. (29) exactly, from the equations of motion, without the FFT
pipeline of :mod:`estimator.contact.reduction`.

Theory (second-order multiple scales / normal form of one mode, e.g. Nayfeh & Mook,
*Nonlinear Oscillations*, 1979, Sec. 4.1). About the preloaded equilibrium x_s the cubic base
spring of Eq. (24) expands exactly as ``k̄ (x_s + u)³ - k̄ x_s³ = 3 k̄ x_s² u + 3 k̄ x_s u² + k̄ u³``:
the preload makes a *quadratic* term (the paper's remark under Eq. (26)). With the mass-
normalised linear modes Φ (ω_p) of the tangent system, mode 1 with fundamental amplitude a obeys

    q̈_p + ω_p² q_p + Σ_j Φ_jp (α_j u_j² + γ_j u_j³) = 0,   u = Φ q,
    α_j = 3 k̄_j x_s,j  (N/m²),   γ_j = k̄_j  (N/m³),

and its backbone is ``ω² = ω1² + ¾ Γ a²`` with

    Γ = h - (4/3) Σ_p g_p² [1/ω_p² + 1/(2 (ω_p² - 4 ω1²))],
    h = Σ_j γ_j Φ_j1⁴,   g_p = Σ_j α_j Φ_jp Φ_j1²,

(the sum over p includes p = 1: the static shift and the second harmonic that the quadratic
term drives, fed back through the same term). For one degree of freedom this is the classical
``γ - 10 α²/(9 ω²)`` (tested). The reduced model of Eq. (27) observes one mass o with
``A = Φ_o1 a``; matching its fundamental balance ``m ω² = k_c + k1 + ¾ k3 A²`` gives

    k1 = m ω1² - k_c,          k3 = m Γ / Φ_o1²     (the A -> 0 limits of Eq. (29)).

Validity: no 2:1 internal resonance (ω_p ≠ 2 ω1; :attr:`SmallAmplitudeLimit.detuning_2to1`
reports min |ω_p/(2 ω1) - 1|, and k3 is NaN below :data:`MIN_DETUNING_2TO1`) and light
damping (c enters only at higher order). :func:`backbone_k3` checks the formula against the
undamped Eq. (24) started on mode 1, with no perturbation theory (:func:`backbone_k3_many`
for several cases at once). What the limit shows for
the captions' preloads is in ``docs/section5.md``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from estimator.contact.integrator import PolynomialOscillator, integrate_oscillators
from estimator.contact.model import (
    ChainParameters,
    as_mass_index,
    chain_system,
    first_mode_mass,
    linear_modes,
    static_equilibrium,
)
from estimator.exceptions import ModelError
from estimator.validation import as_finite_array, as_positive, as_positive_int

logger = logging.getLogger(__name__)

__all__ = [
    "MIN_DETUNING_2TO1",
    "SmallAmplitudeLimit",
    "effective_cubic",
    "small_amplitude_limit",
    "small_amplitude_table",
    "backbone_k3",
    "backbone_k3_many",
]


#: Below this detuning min |ω_p/(2 ω1) - 1| a mode is near 2:1 internal resonance with the
#: first and the single-mode limit is not valid: k3 is reported as NaN.
MIN_DETUNING_2TO1 = 0.02


@dataclass(frozen=True)
class SmallAmplitudeLimit:
    """A -> 0 limit of the reduced system of Eq. (27) for one chain count.

    ``k1`` (N/m) and ``k3`` (N/m³) are the limits of the Eq. (29) coefficients;
    ``k3_cubic_only`` (N/m³) is the part of k3 from the cubic term k̄ u³ alone (no preload
    softening); ``first_mode_rad_s`` is ω1 (rad/s); ``observed_mass`` is 0-based;
    ``detuning_2to1`` = min over modes of |ω_p/(2 ω1) - 1| (dimensionless); below
    :data:`MIN_DETUNING_2TO1` the system is near 2:1 internal resonance, ``resonant`` is
    true and ``k3`` is NaN (``k3_cubic_only`` is still given).
    """

    n_chains: int
    k1: float
    k3: float
    k3_cubic_only: float
    first_mode_rad_s: float
    observed_mass: int
    detuning_2to1: float

    @property
    def resonant(self) -> bool:
        """Whether a mode is within :data:`MIN_DETUNING_2TO1` of twice the first."""
        return self.detuning_2to1 < MIN_DETUNING_2TO1

    def to_dict(self) -> dict:
        """JSON-ready dict of the limit.

        Returns
        -------
        dict
            ``k1`` (N/m), ``k3`` and ``k3_cubic_only`` (N/m³; None for NaN),
            ``first_mode_rad_s`` (rad/s), ``observed_mass`` (1-based), ``detuning_2to1``
            (dimensionless) and ``resonant``.
        """
        return {"k1": self.k1, "k3": None if math.isnan(self.k3) else self.k3,
                "k3_cubic_only": self.k3_cubic_only,
                "first_mode_rad_s": self.first_mode_rad_s,
                "observed_mass": self.observed_mass + 1,
                "detuning_2to1": self.detuning_2to1, "resonant": self.resonant}


def effective_cubic(omega_rad_s, modes, quadratic_N_per_m2, cubic_N_per_m3) -> tuple[float, float]:
    """Backbone coefficient Γ of mode 1 for diagonal quadratic and cubic restoring terms.

    The nonlinear force on degree of freedom j is ``α_j u_j² + γ_j u_j³``; the backbone of
    mode 1 is ``ω² = ω1² + ¾ Γ a²`` for modal amplitude a (module docstring).

    Parameters
    ----------
    omega_rad_s : array_like, shape (n,)
        Linear natural angular frequencies (rad/s), mode 1 first.
    modes : array_like, shape (n, n)
        Mass-normalised mode shapes in columns (kg^-1/2), ``Φᵀ M Φ = I``.
    quadratic_N_per_m2 : array_like, shape (n,)
        α_j (N/m²).
    cubic_N_per_m3 : array_like, shape (n,)
        γ_j (N/m³).

    Returns
    -------
    gamma, gamma_cubic_only : float
        Γ and its cubic part h (1/(kg m² s²), i.e. N/m³ per kg²).

    Raises
    ------
    ModelError
        Non-finite or mismatched inputs, a rigid first mode, or a mode exactly at 2 ω1.
    """
    w = as_finite_array(omega_rad_s, "omega_rad_s", nonnegative=True, error=ModelError).ravel()
    phi = as_finite_array(modes, "modes", error=ModelError)
    alpha = as_finite_array(quadratic_N_per_m2, "quadratic_N_per_m2", error=ModelError).ravel()
    gamma = as_finite_array(cubic_N_per_m3, "cubic_N_per_m3", error=ModelError).ravel()
    n = w.size
    if n == 0 or phi.shape != (n, n) or alpha.size != n or gamma.size != n:
        raise ModelError("modes must be (n, n) and quadratic/cubic coefficients length n "
                         f"for n = {n} frequencies")
    if w[0] <= 0:
        raise ModelError("omega_rad_s[0] must be > 0 (mode 1 must be elastic)")
    phi1 = phi[:, 0]
    h = float(np.sum(gamma * phi1**4))
    g = phi.T @ (alpha * phi1**2)                          # g_p = Σ_j α_j Φ_jp Φ_j1²
    denominator = w**2 - 4.0 * w[0] ** 2
    if np.any(np.abs(denominator) <= 1e-12 * w[0] ** 2):
        raise ModelError("a mode sits exactly at twice the first frequency (2:1 internal "
                         "resonance); the single-mode limit does not exist")
    correction = np.sum(g**2 * (1.0 / w**2 + 0.5 / denominator))
    # Γ = h - (4/3) Σ_p g_p² [1/ω_p² + 1/(2 (ω_p² - 4 ω1²))]   (module docstring)
    return h - 4.0 / 3.0 * float(correction), h


def small_amplitude_limit(n_chains: int, parameters: ChainParameters | None = None, *,
                          observed_mass: int | None = None) -> SmallAmplitudeLimit:
    """k1 and k3 of Eq. (29) in the limit of small first-mode amplitude (module docstring).

    Parameters
    ----------
    n_chains : int
        Number of chains.
    parameters : ChainParameters, optional
        Physical parameters (SI); default the Fig. 7 caption with the default k.
    observed_mass : int, optional
        0-based observed mass; default the one with the largest first-mode share, as in
        :func:`estimator.contact.reduction.correction_force`.

    Returns
    -------
    SmallAmplitudeLimit

    Raises
    ------
    ModelError
        Invalid chain count or observed mass, or an observed mass the first mode does not
        move.
    """
    p = parameters if parameters is not None else ChainParameters()
    system = chain_system(n_chains, p)
    x_static = static_equilibrium(system)
    omega, modes = linear_modes(system, x_static)
    if observed_mass is None:
        observed_mass = first_mode_mass(system, x_static)
    observed_mass = as_mass_index(observed_mass, system.n_dof, "observed_mass")
    share = modes[observed_mass, 0]
    if abs(share) < 1e-9 * np.max(np.abs(modes[:, 0])):
        raise ModelError(f"observed_mass={observed_mass} does not move in the first mode")
    # k̄ (x_s + u)³ - k̄ x_s³ - 3 k̄ x_s² u = 3 k̄ x_s u² + k̄ u³   (expansion of Eq. 24)
    gamma, gamma_cubic = effective_cubic(omega, modes, 3.0 * system.cubic * x_static,
                                         system.cubic)
    m = p.mass_kg
    detuning = float(np.min(np.abs(omega / (2.0 * omega[0]) - 1.0)))
    k3 = m * gamma / share**2                                     # k3 = m Γ / Φ_o1²
    return SmallAmplitudeLimit(
        n_chains=system.n_chains,
        k1=float(m * omega[0] ** 2 - p.contact_stiffness_N_per_m),   # k1 = m ω1² - k_c
        k3=float(k3) if detuning >= MIN_DETUNING_2TO1 else math.nan,
        k3_cubic_only=float(m * gamma_cubic / share**2),
        first_mode_rad_s=float(omega[0]), observed_mass=int(observed_mass),
        detuning_2to1=detuning)


def small_amplitude_table(chains: Iterable[int] = (1, 2, 3, 4),
                          parameters: ChainParameters | None = None
                          ) -> tuple[SmallAmplitudeLimit, ...]:
    """:func:`small_amplitude_limit` for several chain counts.

    Parameters
    ----------
    chains : iterable of int
        Chain counts (each >= 1 and <= the number of preloads).
    parameters : ChainParameters, optional
        Physical parameters (SI); default the Fig. 7 caption with the default k.

    Returns
    -------
    tuple of SmallAmplitudeLimit

    Raises
    ------
    ModelError
        No chain count or an invalid one.
    """
    counts = tuple(as_positive_int(n, "chains", error=ModelError) for n in chains)
    if not counts:
        raise ModelError("chains must list at least one chain count")
    return tuple(small_amplitude_limit(n, parameters) for n in counts)


def backbone_k3(n_chains: int, parameters: ChainParameters | None = None, *,
                modal_amplitude: float = 0.004, periods: int = 80,
                samples_per_period: int = 400) -> float:
    """k3 (N/m³) measured from the free, undamped Eq. (24) started on mode 1.

    The check of :func:`small_amplitude_limit` that uses no perturbation theory: integrate
    Eq. (24) about the static equilibrium (exact polynomial form, DOP853, rtol 1e-11) with
    c = 0 from ``u(0) = a Φ_1``, ``u̇(0) = 0``; take the frequency ω of the modal coordinate
    from the slope of its upward zero-crossing times over ``periods`` periods, and return
    ``m (4/3) (ω² - ω1²) / (a Φ_o1)²``. Several cases at once: :func:`backbone_k3_many`.

    Parameters
    ----------
    n_chains : int
        Number of chains.
    parameters : ChainParameters, optional
        Physical parameters (the damping is ignored).
    modal_amplitude : float
        a (m kg^1/2), the mass-normalised modal amplitude at t = 0.
    periods : int
        Linear periods simulated.
    samples_per_period : int
        Output samples per linear period.

    Returns
    -------
    float
        k3 of the reduced system (N/m³), seen from the mass with the largest first-mode share.

    Raises
    ------
    ModelError
        Invalid argument, or too few periods to time.
    """
    return backbone_k3_many([(n_chains, parameters)], modal_amplitude=modal_amplitude,
                            periods=periods, samples_per_period=samples_per_period)[0]


def backbone_k3_many(cases: Iterable[tuple[int, ChainParameters | None]], *,
                     modal_amplitude: float = 0.004, periods: int = 80,
                     samples_per_period: int = 400) -> tuple[float, ...]:
    """:func:`backbone_k3` for several (chain count, parameters) cases, integrated together.

    Each case is integrated in its own time unit, τ = ω1 t (``m ω1² u'' + ... = 0``), so
    that all share one grid of ``periods`` linear periods and one batch of steps
    (:func:`estimator.contact.integrator.integrate_oscillators`), each within rtol 1e-11.

    Parameters
    ----------
    cases : iterable of (int, ChainParameters or None)
        Chain count and physical parameters (SI; the damping is ignored) of each case.
    modal_amplitude : float
        a (m kg^1/2), the mass-normalised modal amplitude at t = 0.
    periods : int
        Linear periods simulated.
    samples_per_period : int
        Output samples per linear period.

    Returns
    -------
    tuple of float
        k3 (N/m³) per case, in order.

    Raises
    ------
    ModelError
        No case, an invalid argument, or too few periods to time.
    """
    a = as_positive(modal_amplitude, "modal_amplitude", error=ModelError)
    n_periods = as_positive_int(periods, "periods", error=ModelError)
    per = as_positive_int(samples_per_period, "samples_per_period", error=ModelError)
    setups, oscillators, starts = [], [], []
    for n_chains, parameters in cases:
        p = parameters if parameters is not None else ChainParameters()
        system = chain_system(n_chains, p)
        x_static = static_equilibrium(system)
        omega, modes = linear_modes(system, x_static)
        w1 = float(omega[0])
        m = p.mass_kg
        # Eq. (24) about x_s, c = 0, in τ = ω1 t:
        # m ω1² u'' + (Kc + K + 3 K̄ x_s²) u + 3 K̄ x_s u² + K̄ u³ = 0
        oscillators.append(PolynomialOscillator(
            mass_kg=m * w1**2, stiffness_N_per_m=system.tangent_stiffness(x_static),
            damping_N_s_per_m=np.zeros(system.n_dof),
            quadratic_N_per_m2=3.0 * system.cubic * x_static, cubic_N_per_m3=system.cubic,
            load_N=np.zeros(system.n_dof)))
        starts.append(np.concatenate((a * modes[:, 0], np.zeros(system.n_dof))))
        setups.append((system, x_static, modes, w1, m))
    if not setups:
        raise ModelError("backbone_k3_many needs at least one case")
    tau = np.linspace(0.0, n_periods * 2.0 * math.pi, n_periods * per + 1)
    states, _ = integrate_oscillators(oscillators, starts, tau, rtol=1e-11,
                                      atol=1e-14 * max(a, 1.0))
    out = []
    for (system, x_static, modes, w1, m), y in zip(setups, states, strict=True):
        q = m * modes[:, 0] @ y[:system.n_dof]           # modal coordinate, Φᵀ M u
        z = q - q.mean()
        up = np.flatnonzero((z[:-1] < 0) & (z[1:] >= 0))
        if up.size < 3:
            raise ModelError("backbone_k3: too few periods; raise periods")
        crossings = tau[up] - z[up] * (tau[up + 1] - tau[up]) / (z[up + 1] - z[up])
        # Period = slope of crossing time against crossing number: the start u = a Φ_1 is
        # not on the nonlinear mode, so the other modes ring at O(a²) and jitter single
        # crossings.
        period = np.polyfit(np.arange(crossings.size), crossings, 1)[0]
        w_nl = 2.0 * math.pi * w1 / period                # τ = ω1 t
        observed = first_mode_mass(system, x_static)
        out.append(float(m * 4.0 / 3.0 * (w_nl**2 - w1**2) / (a * modes[observed, 0]) ** 2))
    return tuple(out)
