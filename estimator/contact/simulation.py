"""Time integration of the contact chains, Eq. (24): free response, energy, spectrum (Fig. 7a).

The system starts at its preloaded static equilibrium and is driven by the impulse
``f0 δ(t)`` of Eq. (26), applied as the initial velocity ``f0/m`` of the struck mass
(momentum jump; positions are continuous). Eq. (26) puts the impulse on mass 1, the caption
of Fig. 7 says "impact at m3"; we strike mass 3 of chain 1 (:data:`DEFAULT_IMPACT_MASS`),
and ``impact_mass=0`` gives Eq. (26)'s choice (docs/assumptions.md#impact-mass).

:func:`simulate_oscillator` integrates a single oscillator whose correction force of
Eq. (27) is known exactly: the ground truth on which the reduction of
:mod:`estimator.contact.reduction` is checked.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from estimator.contact.integrator import PolynomialOscillator, integrate_oscillators
from estimator.contact.model import (
    ChainParameters,
    ChainSystem,
    as_mass_index,
    chain_system,
    linear_modes,
    static_equilibrium,
)
from estimator.exceptions import ModelError
from estimator.validation import as_float, as_nonnegative, as_positive

logger = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_RTOL",
    "DEFAULT_ATOL",
    "DEFAULT_DURATION_S",
    "DEFAULT_SAMPLE_INTERVAL_S",
    "DEFAULT_IMPACT_MASS",
    "ChainResponse",
    "ChainRun",
    "simulate_chain",
    "simulate_chains",
    "simulate_oscillator",
    "simulate_oscillators",
    "mechanical_energy",
    "response_spectrum",
]

#: Default integration tolerances: halving them changes no reported digit (tested).
DEFAULT_RTOL = 1e-8
DEFAULT_ATOL = 1e-10
#: Record length (s) and output sampling interval (s) of the simulations.
DEFAULT_DURATION_S = 60.0
DEFAULT_SAMPLE_INTERVAL_S = 0.01
#: Struck mass (0-based): mass 3 of chain 1, as in the caption of Fig. 7 ("impact at m3").
DEFAULT_IMPACT_MASS = 2


@dataclass(frozen=True)
class ChainResponse:
    """Free response of Eq. (24) after the impulse.

    ``displacement_m`` (m) and ``velocity_m_s`` (m/s) have shape ``(n_dof, n_samples)`` and
    are absolute (the static equilibrium ``equilibrium_m`` included); ``time_s`` (s) is
    uniform; ``impact_mass`` is 0-based, ``impulse_N_s`` is f0 (N s); ``linearised`` marks
    the linearised control system; ``n_rhs_evaluations`` counts the evaluations of the
    right-hand side of the batch the run was integrated in (:func:`simulate_chains`; 0 for
    a linearised run).
    """

    system: ChainSystem
    time_s: np.ndarray
    displacement_m: np.ndarray
    velocity_m_s: np.ndarray
    equilibrium_m: np.ndarray
    impact_mass: int
    impulse_N_s: float
    n_rhs_evaluations: int
    linearised: bool = False

    @property
    def sample_interval_s(self) -> float:
        """Output sampling interval (s)."""
        return float(self.time_s[1] - self.time_s[0])

    def dynamic_displacement_m(self, mass_index: int) -> np.ndarray:
        """Displacement of one mass about the static equilibrium.

        Parameters
        ----------
        mass_index : int
            0-based mass index.

        Returns
        -------
        ndarray, shape (n_samples,)
            Displacement (m).
        """
        return self.displacement_m[mass_index] - self.equilibrium_m[mass_index]


def _sample_times(duration_s: float, sample_interval_s: float) -> np.ndarray:
    """Uniform output times (s): N samples spanning N dt = duration_s, so that halving dt
    keeps the FFT bins."""
    return np.arange(int(round(duration_s / sample_interval_s))) * sample_interval_s


def _step_linearised(system: ChainSystem, x_static: np.ndarray, y0: np.ndarray,
                     n_samples: int, dt: float) -> np.ndarray:
    """States ``[x, ẋ]`` (m, m/s) of Eq. (24) linearised about ``x_static``, stepped exactly."""
    from scipy.linalg import expm

    # Linearised about x_s ((Kc + K) x_s + K̄ x_s³ = F̄), Eq. (24) has constant coefficients:
    # the state-transition matrix expm(A dt) steps it exactly.
    n = system.n_dof
    m = system.mass[0, 0]
    state = np.zeros((2 * n, 2 * n))
    state[:n, n:] = np.eye(n)
    state[n:, :n] = -system.tangent_stiffness(x_static) / m
    state[n:, n:] = -system.damping / m
    transition = expm(state * dt)
    y = np.empty((2 * n, n_samples))
    y[:, 0] = y0 - np.concatenate((x_static, np.zeros(n)))
    for i in range(1, n_samples):
        y[:, i] = transition @ y[:, i - 1]
    y[:n] += x_static[:, None]
    return y


def _oscillator(system: ChainSystem) -> PolynomialOscillator:
    """Eq. (24) as the integrator's ``m ẍ + c ẋ + K x + g x³ = F`` (no quadratic term)."""
    return PolynomialOscillator(mass_kg=float(system.mass[0, 0]),
                                stiffness_N_per_m=system.linear_stiffness,
                                damping_N_s_per_m=np.diag(system.damping).copy(),
                                quadratic_N_per_m2=np.zeros(system.n_dof),
                                cubic_N_per_m3=system.cubic, load_N=system.load)


@dataclass(frozen=True)
class ChainRun:
    """One simulation of Eq. (24) in a batch (:func:`simulate_chains`).

    The arguments of :func:`simulate_chain` that may differ between the runs of a batch:
    ``n_chains``, ``parameters`` (SI; None: the Fig. 7 caption), the 0-based
    ``impact_mass``, the impulse ``impulse_N_s`` f0 (N s; None: the parameters'),
    ``first_mode_velocity`` (m kg^1/2 / s; None: the impulse) and ``linearised``.
    """

    n_chains: int
    parameters: ChainParameters | None = None
    impact_mass: int = DEFAULT_IMPACT_MASS
    impulse_N_s: float | None = None
    first_mode_velocity: float | None = None
    linearised: bool = False


def _prepare(run: ChainRun, dt: float):
    """Matrices, equilibrium, initial state and impulse of one run (validated)."""
    p = run.parameters if run.parameters is not None else ChainParameters()
    system = chain_system(run.n_chains, p)
    impact_mass = as_mass_index(run.impact_mass, system.n_dof, "impact_mass")
    f0 = p.impulse_for(system.n_chains) if run.impulse_N_s is None else \
        as_nonnegative(run.impulse_N_s, "impulse_N_s", error=ModelError)
    x_static = static_equilibrium(system)
    omega, modes = linear_modes(system, x_static)
    if omega[-1] * dt > math.pi:
        raise ModelError(f"sample_interval_s={dt} does not resolve the highest mode "
                         f"({omega[-1]:.3g} rad/s); use < {math.pi / omega[-1]:.3g} s")
    n = system.n_dof
    y0 = np.concatenate((x_static, np.zeros(n)))
    if run.first_mode_velocity is None:
        y0[n + impact_mass] = f0 / p.mass_kg
    else:
        b = as_float(run.first_mode_velocity, "first_mode_velocity", error=ModelError)
        if b == 0.0 or not math.isfinite(b):
            raise ModelError(f"first_mode_velocity must be finite and nonzero, got {b!r}")
        y0[n:] = b * modes[:, 0]
        f0 = 0.0
    return system, x_static, y0, impact_mass, f0


def simulate_chains(runs: Sequence[ChainRun], *, duration_s: float = DEFAULT_DURATION_S,
                    sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                    rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL
                    ) -> list[ChainResponse]:
    """:func:`simulate_chain` for several runs on one time grid, integrated together.

    The nonlinear runs are integrated as one batch
    (:func:`estimator.contact.integrator.integrate_oscillators`): they share the steps, and
    each meets ``rtol``/``atol`` as it would alone, so a batch is at least as accurate as
    its runs one by one and costs about what its most demanding run costs alone. The
    linearised runs are stepped exactly.

    Parameters
    ----------
    runs : sequence of ChainRun
        What to simulate (at least one).
    duration_s, sample_interval_s : float
        Simulated time and output sampling interval (s), shared by the runs.
    rtol, atol : float
        Integrator tolerances (relative; absolute in m and m/s).

    Returns
    -------
    list of ChainResponse
        One per run, in order.

    Raises
    ------
    ModelError
        No run, an invalid argument, a sampling interval that does not resolve a run's
        highest mode, or a failed integration.
    """
    runs = list(runs)
    if not runs:
        raise ModelError("simulate_chains needs at least one run")
    duration = as_positive(duration_s, "duration_s", error=ModelError)
    dt = as_positive(sample_interval_s, "sample_interval_s", error=ModelError)
    if dt * 8 > duration:
        raise ModelError("sample_interval_s must be much smaller than duration_s")
    rtol = as_positive(rtol, "rtol", error=ModelError)
    atol = as_positive(atol, "atol", error=ModelError)
    prepared = [_prepare(run, dt) for run in runs]
    time = _sample_times(duration, dt)
    states: list = [None] * len(runs)
    nonlinear = [i for i, run in enumerate(runs) if not run.linearised]
    nfev = 0
    if nonlinear:
        ys, nfev = integrate_oscillators([_oscillator(prepared[i][0]) for i in nonlinear],
                                         [prepared[i][2] for i in nonlinear], time,
                                         rtol=rtol, atol=atol)
        for i, y in zip(nonlinear, ys, strict=True):
            states[i] = y
    for i, run in enumerate(runs):
        if run.linearised:
            system, x_static, y0 = prepared[i][:3]
            states[i] = _step_linearised(system, x_static, y0, time.size, dt)
    logger.debug("%d chain run(s) on %d samples: %d RHS evaluations", len(runs), time.size,
                 nfev)
    responses = []
    for run, (system, x_static, _, impact_mass, f0), y in zip(runs, prepared, states,
                                                              strict=True):
        n = system.n_dof
        responses.append(ChainResponse(
            system=system, time_s=time, displacement_m=y[:n], velocity_m_s=y[n:],
            equilibrium_m=x_static, impact_mass=int(impact_mass), impulse_N_s=float(f0),
            n_rhs_evaluations=0 if run.linearised else nfev,
            linearised=bool(run.linearised)))
    return responses


def simulate_chain(n_chains: int, parameters: ChainParameters | None = None, *,
                   duration_s: float = DEFAULT_DURATION_S,
                   sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S,
                   impact_mass: int = DEFAULT_IMPACT_MASS, impulse_N_s: float | None = None,
                   first_mode_velocity: float | None = None, linearised: bool = False,
                   rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL) -> ChainResponse:
    """Integrate Eq. (24) from the preloaded equilibrium after the impulse f0 δ(t).

    The Dirac impulse on a mass at rest is the initial velocity ``f0/m`` of that mass.
    Integration: the DOP853 method of scipy's ``solve_ivp`` (its tableau, step control and
    dense output, :mod:`estimator.contact.integrator`) on the first-order state
    ``[x, ẋ]``, output on a uniform grid. Several runs at once: :func:`simulate_chains`.

    Parameters
    ----------
    n_chains : int
        Number of chains.
    parameters : ChainParameters, optional
        Physical parameters (SI); default: Fig. 7 caption.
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
        Integrator tolerances (relative, dimensionless; absolute in m and m/s).

    Returns
    -------
    ChainResponse

    Raises
    ------
    ModelError
        Invalid argument, a sampling interval that does not resolve the highest mode, or a
        failed integration.
    """
    run = ChainRun(n_chains=n_chains, parameters=parameters, impact_mass=impact_mass,
                   impulse_N_s=impulse_N_s, first_mode_velocity=first_mode_velocity,
                   linearised=linearised)
    return simulate_chains([run], duration_s=duration_s, sample_interval_s=sample_interval_s,
                           rtol=rtol, atol=atol)[0]


def simulate_oscillator(velocity_m_s: float, parameters: ChainParameters | None = None, *,
                        linear_N_per_m: float, quadratic_N_per_m2: float = 0.0,
                        cubic_N_per_m3: float = 0.0, duration_s: float = DEFAULT_DURATION_S,
                        sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S
                        ) -> ChainResponse:
    """Free response of the reduced system of Eq. (27) with a known correction force.

    ``m ẍ + c ẋ + k_c x + F_cor(x) = 0`` with ``F_cor = k1 x + k2 x² + k3 x³`` (Eq. (30)),
    started at x = 0 with velocity ``velocity_m_s``. Integrated tightly (DOP853, rtol 1e-11,
    atol 1e-13, :mod:`estimator.contact.integrator`) and returned as a one-mass
    :class:`ChainResponse` whose coupling holds k1, so that
    :func:`estimator.contact.reduction.correction_force` applies unchanged. Several at
    once: :func:`simulate_oscillators`.

    Parameters
    ----------
    velocity_m_s : float
        Initial velocity (m/s).
    parameters : ChainParameters, optional
        m (kg), c (N s/m) and k_c (N/m) of the reduced model; default: the captions'.
    linear_N_per_m : float
        k1 (N/m).
    quadratic_N_per_m2 : float
        k2 (N/m²).
    cubic_N_per_m3 : float
        k3 (N/m³).
    duration_s : float
        Record length (s).
    sample_interval_s : float
        Output sampling interval (s).

    Returns
    -------
    ChainResponse
        One degree of freedom, equilibrium at 0 (the quadratic term's static shift is part
        of the response).
    """
    return simulate_oscillators([velocity_m_s], parameters, linear_N_per_m=linear_N_per_m,
                                quadratic_N_per_m2=quadratic_N_per_m2,
                                cubic_N_per_m3=cubic_N_per_m3, duration_s=duration_s,
                                sample_interval_s=sample_interval_s)[0]


def simulate_oscillators(velocities_m_s, parameters: ChainParameters | None = None, *,
                         linear_N_per_m, quadratic_N_per_m2=0.0, cubic_N_per_m3=0.0,
                         duration_s: float = DEFAULT_DURATION_S,
                         sample_interval_s: float = DEFAULT_SAMPLE_INTERVAL_S
                         ) -> list[ChainResponse]:
    """:func:`simulate_oscillator` for several cases, integrated as one batch.

    Parameters
    ----------
    velocities_m_s : array_like
        Initial velocity of each case (m/s).
    parameters : ChainParameters, optional
        m (kg), c (N s/m) and k_c (N/m), shared; default: the captions'.
    linear_N_per_m, quadratic_N_per_m2, cubic_N_per_m3 : float or array_like
        k1 (N/m), k2 (N/m²) and k3 (N/m³), broadcast against ``velocities_m_s``.
    duration_s, sample_interval_s : float
        Record length and output sampling interval (s).

    Returns
    -------
    list of ChainResponse
        One per case, in order (see :func:`simulate_oscillator`).

    Raises
    ------
    ModelError
        Non-positive duration or sampling interval, or arguments that do not broadcast.
    """
    p = parameters if parameters is not None else ChainParameters()
    m, c, kc = p.mass_kg, p.damping_N_s_per_m, p.contact_stiffness_N_per_m
    try:
        v0, k1, k2, k3 = (np.ravel(a).astype(float) for a in np.broadcast_arrays(
            velocities_m_s, linear_N_per_m, quadratic_N_per_m2, cubic_N_per_m3))
    except ValueError as exc:
        raise ModelError(f"simulate_oscillators: the cases do not broadcast ({exc})") from None
    time = _sample_times(as_positive(duration_s, "duration_s", error=ModelError),
                         as_positive(sample_interval_s, "sample_interval_s", error=ModelError))
    one = np.ones((1, 1))
    # m ẍ + c ẋ + (k_c + k1) x + k2 x² + k3 x³ = 0   Eq. (27) with Eq. (30)
    oscillators = [PolynomialOscillator(mass_kg=m, stiffness_N_per_m=(kc + k1[i]) * one,
                                        damping_N_s_per_m=np.array([c]),
                                        quadratic_N_per_m2=k2[i:i + 1],
                                        cubic_N_per_m3=k3[i:i + 1], load_N=np.zeros(1))
                   for i in range(v0.size)]
    states, nfev = integrate_oscillators(oscillators, [np.array([0.0, v]) for v in v0], time,
                                         rtol=1e-11, atol=1e-13)
    responses = []
    for i, y in enumerate(states):
        system = ChainSystem(n_chains=1, mass=m * one, damping=c * one, contact=kc * one,
                             coupling=k1[i] * one, cubic=np.zeros(1), load=np.zeros(1),
                             base_index=np.array([0]), preload_index=np.array([0]))
        responses.append(ChainResponse(
            system=system, time_s=time, displacement_m=y[:1], velocity_m_s=y[1:],
            equilibrium_m=np.zeros(1), impact_mass=0, impulse_N_s=m * float(v0[i]),
            n_rhs_evaluations=nfev))
    return responses


def mechanical_energy(response: ChainResponse) -> np.ndarray:
    """Total mechanical energy at every sample, including the preloads' potential.

    ``E = ½ ẋᵀ M ẋ + ½ xᵀ (Kc + K) x + ¼ Σ k̄ x⁴ - F̄ᵀ x``; by Eq. (24)
    ``dE/dt = -ẋᵀ C ẋ <= 0``, so E never increases when c >= 0.

    Parameters
    ----------
    response : ChainResponse
        Simulated response.

    Returns
    -------
    ndarray, shape (n_samples,)
        Energy (J).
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
        Simulated response.
    mass_index : int
        0-based mass index (0 = mass 1).

    Returns
    -------
    angular_frequency_rad_s : ndarray
        FFT bins (rad/s).
    amplitude_m : ndarray
        ``|FFT| * 2 / N`` of the displacement about equilibrium (m).
    """
    x = response.dynamic_displacement_m(mass_index)
    spectrum = np.abs(np.fft.rfft(x)) * 2.0 / x.size
    omega = 2.0 * np.pi * np.fft.rfftfreq(x.size, response.sample_interval_s)
    return omega, spectrum
