"""The contact-chain system of paper Section 5: parameters, matrices, equilibrium, linear modes.

``n`` chains of three unit masses model the asperities between the bolt head/nut and the
structure (paper Fig. 6a). The multi-degree-of-freedom system is Eq. (24)::

    M ẍ + C ẋ + Kc x + K x + K̄ x³ = F̄

with K of Eq. (25), k times the graph Laplacian of the 3 x n grid of masses
(docs/assumptions.md#eq-25: mass j of chain i is coupled to masses j±1 of its chain and to
mass j of chains i±1), and the diagonal C, Kc, M = m I, K̄ and the load F̄ of Eq. (26):
masses 1, 4, 7, ... sit on the base through ``k_c``, ``c`` and the cubic spring ``k̄``;
masses 3, 6, 9, ... carry the preloads ``P_i``.

Choices where the paper is silent (docs/assumptions.md#section-5; findings in ``docs/section5.md``):
the captions' dimensionless values are read as SI units, and the coupling stiffness k, which
the paper does not give, defaults to :data:`DEFAULT_COUPLING_N_PER_M`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from estimator.exceptions import ModelError
from estimator.validation import as_nonnegative, as_positive, as_positive_int

logger = logging.getLogger(__name__)

__all__ = [
    "MASSES_PER_CHAIN",
    "DEFAULT_COUPLING_N_PER_M",
    "PRESETS",
    "ChainParameters",
    "ChainSystem",
    "as_mass_index",
    "coupling_matrix",
    "chain_system",
    "equation_24_residual",
    "static_equilibrium",
    "linear_modes",
    "first_mode_mass",
]

MASSES_PER_CHAIN = 3
#: Default coupling stiffness k (N/m). The paper does not give it; 2.5 k_c lies inside the
#: range of k where the trend of Table 1 holds for both captions (docs/section5.md).
DEFAULT_COUPLING_N_PER_M = 2500.0

#: Preloads P_i (N) and impulses f0 (N s, for 1..4 chains) of the captions of Figs. 7 and 8.
PRESETS = {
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

    Raises
    ------
    ModelError
        A negative stiffness or damping, a non-positive mass, or empty/non-finite preloads
        or impulses.
    """

    mass_kg: float = 1.0
    damping_N_s_per_m: float = 0.5
    contact_stiffness_N_per_m: float = 1000.0
    cubic_stiffness_N_per_m3: float = 1000.0
    coupling_stiffness_N_per_m: float = DEFAULT_COUPLING_N_PER_M
    preloads_N: tuple[float, ...] = PRESETS["fig7"]["preloads_N"]
    impulses_N_s: tuple[float, ...] = PRESETS["fig7"]["impulses_N_s"]

    def __post_init__(self):
        """Validate the fields; store preloads and impulses as tuples of float."""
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
            Which caption's preloads P (N) and impulses f0 (N s) to use.
        **overrides
            Any field of :class:`ChainParameters` (SI units as documented there).

        Returns
        -------
        ChainParameters

        Raises
        ------
        ModelError
            Unknown preset name.
        """
        if name not in PRESETS:
            raise ModelError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
        return cls(**{**PRESETS[name], **overrides})

    def with_coupling(self, coupling_stiffness_N_per_m: float) -> ChainParameters:
        """Copy with the coupling stiffness k replaced.

        Parameters
        ----------
        coupling_stiffness_N_per_m : float
            New k (N/m, >= 0).

        Returns
        -------
        ChainParameters

        Raises
        ------
        ModelError
            A negative or non-finite k.
        """
        return dataclasses.replace(self, coupling_stiffness_N_per_m=float(
            as_nonnegative(coupling_stiffness_N_per_m, "k", error=ModelError)))

    def with_impulse_scale(self, scale: float) -> ChainParameters:
        """Copy with every impulse f0 multiplied by ``scale``.

        Parameters
        ----------
        scale : float
            Factor on every f0 (dimensionless, finite, > 0).

        Returns
        -------
        ChainParameters

        Raises
        ------
        ModelError
            ``scale`` is not a finite positive number.
        """
        if isinstance(scale, (bool, str)):
            raise ModelError(f"impulse_scale must be a number, got {scale!r}")
        factor = as_positive(scale, "impulse_scale", error=ModelError)
        if not math.isfinite(factor):
            raise ModelError(f"impulse_scale must be finite, got {scale!r}")
        return dataclasses.replace(
            self, impulses_N_s=tuple(factor * f0 for f0 in self.impulses_N_s))

    def impulse_for(self, n_chains: int) -> float:
        """Impulse f0 for ``n_chains`` chains.

        Parameters
        ----------
        n_chains : int
            Number of chains (>= 1).

        Returns
        -------
        float
            f0 (N s).

        Raises
        ------
        ModelError
            ``n_chains`` < 1 or more chains than impulses.
        """
        n = as_positive_int(n_chains, "n_chains", error=ModelError)
        if n > len(self.impulses_N_s):
            raise ModelError(f"n_chains={n}: impulses_N_s gives only "
                             f"{len(self.impulses_N_s)} values")
        return self.impulses_N_s[n - 1]


@dataclass(frozen=True)
class ChainSystem:
    """Matrices of Eqs. (24)-(26) for ``n_chains`` chains (``3 n`` degrees of freedom).

    ``mass``, ``damping``, ``contact``, ``coupling`` are the matrices M (kg), C (N s/m),
    Kc and K (N/m); ``cubic`` is the diagonal of K̄ (N/m³); ``load`` is the static part of
    F̄ (the preloads, N); ``base_index`` / ``preload_index`` are the 0-based indices of
    masses 1, 4, ... and 3, 6, ...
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
        """Static restoring force (Kc + K) x + K̄ x³ of Eq. (24).

        Parameters
        ----------
        x_m : ndarray, shape (n_dof,)
            Displacements (m).

        Returns
        -------
        ndarray, shape (n_dof,)
            Force (N).
        """
        return self.linear_stiffness @ x_m + self.cubic * x_m**3

    def tangent_stiffness(self, x_m: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`restoring_force`, Kc + K + 3 K̄ diag(x²).

        Parameters
        ----------
        x_m : ndarray, shape (n_dof,)
            Displacements (m) at which the stiffness is taken.

        Returns
        -------
        ndarray, shape (n_dof, n_dof)
            Tangent stiffness (N/m).
        """
        return self.linear_stiffness + np.diag(3.0 * self.cubic * x_m**2)


def as_mass_index(value, n_dof: int, name: str) -> int:
    """Return ``value`` as a 0-based mass index in ``[0, n_dof)``.

    Parameters
    ----------
    value : int
        Candidate index (0-based).
    n_dof : int
        Number of masses.
    name : str
        Argument name for the error message.

    Returns
    -------
    int

    Raises
    ------
    ModelError
        ``value`` is not an integer in range (booleans are refused).
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not 0 <= value < n_dof:
        raise ModelError(f"{name} must be an index in [0, {n_dof}), got {value!r}")
    return int(value)


def coupling_matrix(n_chains: int, coupling_stiffness_N_per_m: float) -> np.ndarray:
    """K of Eq. (25): k times the graph Laplacian of the 3 x n grid of masses.

    Mass j of chain i (0-based index ``3 i + j``) is coupled to masses j±1 of its chain and to
    mass j of chains i±1 (docs/assumptions.md#eq-25). For one chain
    ``K = k [[1, -1, 0], [-1, 2, -1], [0, -1, 1]]``.

    Parameters
    ----------
    n_chains : int
        Number of chains n >= 1.
    coupling_stiffness_N_per_m : float
        Coupling spring k (N/m, >= 0).

    Returns
    -------
    ndarray, shape (3 n, 3 n)
        Stiffness matrix (N/m).

    Raises
    ------
    ModelError
        ``n_chains`` < 1 or a negative k.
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

    Raises
    ------
    ModelError
        ``n_chains`` < 1 or more chains than preloads.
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


def equation_24_residual(system: ChainSystem, x_m, v_m_s=None, a_m_s2=None) -> np.ndarray:
    """Residual of Eq. (24) without the impulse, M a + C v + (Kc + K) x + K̄ x³ - F̄.

    Parameters
    ----------
    system : ChainSystem
        Matrices of Eqs. (24)-(26).
    x_m : array_like, shape (n_dof,)
        Displacements (m).
    v_m_s, a_m_s2 : array_like, optional
        Velocities (m/s) and accelerations (m/s²); zero if omitted (static check).

    Returns
    -------
    ndarray, shape (n_dof,)
        Residual force (N).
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
        Matrices of Eqs. (24)-(26).
    tol_N : float
        Stop when max |residual| <= ``tol_N`` times max(1, max |P|) (N).
    max_iter : int
        Newton iterations before giving up.

    Returns
    -------
    ndarray, shape (n_dof,)
        Static displacements (m).

    Raises
    ------
    ModelError
        A chain is not held to the base, or Newton's method does not converge.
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
    """Natural frequencies and modes of Eq. (24) linearised at ``x_m``, sorted by frequency.

    Parameters
    ----------
    system : ChainSystem
        Matrices of Eqs. (24)-(26).
    x_m : ndarray, shape (n_dof,)
        Displacements about which the restoring force is linearised (m).

    Returns
    -------
    omega_rad_s : ndarray, shape (n_dof,)
        Natural angular frequencies (rad/s).
    modes : ndarray, shape (n_dof, n_dof)
        Mass-normalised mode shapes in columns (kg^-1/2), ``Φᵀ M Φ = I``.
    """
    m = system.mass[0, 0]
    w2, modes = np.linalg.eigh(system.tangent_stiffness(np.asarray(x_m, float)) / m)
    return np.sqrt(np.clip(w2, 0.0, None)), modes / math.sqrt(m)


def first_mode_mass(system: ChainSystem, x_static_m: np.ndarray) -> int:
    """0-based index of the mass with the largest share of the first linearised mode.

    Eq. (28) allows "any mass"; observing one the first mode hardly moves fills the
    first-mode band with leakage from the other modes, so the reduction observes this one.

    Parameters
    ----------
    system : ChainSystem
        Matrices of Eqs. (24)-(26).
    x_static_m : ndarray, shape (n_dof,)
        Static equilibrium (m).

    Returns
    -------
    int
    """
    _, modes = linear_modes(system, x_static_m)
    return int(np.argmax(np.abs(modes[:, 0])))
