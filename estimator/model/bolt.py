"""The dimensional bolt: nondimensionalisation (Eq. 6), boundary laws (Eqs. 20, 21, 23).

Pure functions convert between the physical bolt (tension in N, frequency in Hz) and the
nondimensional beam of :mod:`estimator.model.beam`; :class:`BoltModel` bundles them with a
validated config and a cached :class:`~estimator.model.surrogate.BoltSurrogate`.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import ModelError
from estimator.model.beam import BeamModes, solve_modes, solve_modes_many
from estimator.model.config import BoltConfig, load_config
from estimator.validation import as_finite_array, as_positive_int

__all__ = [
    "SectionProperties",
    "section_properties",
    "nondimensional_tension",
    "normal_stiffness",
    "boundary_coefficients",
    "BoltModes",
    "BoltModel",
    "load_bolt",
]



@dataclass(frozen=True)
class SectionProperties:
    """Beam section of the bolt shank.

    Attributes
    ----------
    bending_stiffness_nm2 : float
        EI in N m^2.
    mass_per_length_kg_m : float
        rho A in kg/m.
    length_m : float
        Effective length l in m.
    omega0_rad_s : float
        Characteristic frequency w0 = sqrt(EI / (rho A l^4)) in rad/s (Eq. 6).
    """

    bending_stiffness_nm2: float
    mass_per_length_kg_m: float
    length_m: float
    omega0_rad_s: float


def section_properties(length_m: float, diameter_m: float, youngs_modulus_pa: float,
                       density_kg_m3: float) -> SectionProperties:
    """Section properties of a solid round shank.

    Parameters
    ----------
    length_m : float
        Effective bolt length l (m).
    diameter_m : float
        Shank diameter d (m); docs/assumptions.md#geometry: the nominal 12 mm,
        I = pi d^4/64, A = pi d^2/4.
    youngs_modulus_pa : float
        Young's modulus E (Pa).
    density_kg_m3 : float
        Density rho (kg/m^3).

    Returns
    -------
    SectionProperties
        Bending stiffness EI (N m^2), mass per length rho A (kg/m), the length (m) and the
        frequency scale w0 = sqrt(EI / (rho A l^4)) of Eq. (6) (rad/s).
    """
    inertia = math.pi * diameter_m**4 / 64.0
    area = math.pi * diameter_m**2 / 4.0
    ei = youngs_modulus_pa * inertia
    rho_a = density_kg_m3 * area
    omega0 = math.sqrt(ei / (rho_a * length_m**4))  # Eq. (6): w0 = sqrt(EI / (rho A l^4))
    return SectionProperties(ei, rho_a, length_m, omega0)


def nondimensional_tension(tension_N, length_m: float, bending_stiffness_nm2: float):
    """p = N l^2 / EI (Eq. 6).

    Parameters
    ----------
    tension_N : float or array_like
        Axial tension N (N).
    length_m : float
        Effective length l (m).
    bending_stiffness_nm2 : float
        EI (N m^2).

    Returns
    -------
    ndarray
        p, dimensionless, of the shape of ``tension_N``.
    """
    return np.asarray(tension_N, dtype=float) * length_m**2 / bending_stiffness_nm2  # Eq. (6)


def normal_stiffness(p, c1: float, c2: float, c3: float, c4: float):
    """Nondimensional normal boundary stiffness k_n(p), Eq. (20).

    k_n = c1 tanh(c2 p) / (1 + c3 exp(-c4 p)); all arguments nondimensional
    (docs/assumptions.md#eq-20: c1..c4 act on the nondimensional p).

    Parameters
    ----------
    p : array_like
        Nondimensional tension p = N l^2 / EI (Eq. 6), dimensionless (:meth:`BoltModel.p`).
    c1, c2, c3, c4 : float or array_like
        Stiffness coefficients of Eq. (20), dimensionless; broadcast against ``p``.

    Returns
    -------
    ndarray
        k_n, dimensionless, of the broadcast shape of the arguments.
    """
    p = np.asarray(p, dtype=float)
    return c1 * np.tanh(c2 * p) / (1.0 + c3 * np.exp(-c4 * p))  # Eq. (20)


@dataclass(frozen=True)
class BoundaryCoefficients:
    """Nondimensional k_u, k_theta (Eq. 21) and d_u, d_theta (Eq. 23) at a tension p."""

    k_u: np.ndarray
    k_theta: np.ndarray
    d_u: np.ndarray
    d_theta: np.ndarray


def boundary_coefficients(p, c1, c2, c3, c4, c_u=1.0, c_theta=1.0, cbar_u=0.0,
                          cbar_theta=0.0) -> BoundaryCoefficients:
    """End springs and dampers from the tension, Eqs. (20), (21) and (23).

    Parameters
    ----------
    p : float or array_like
        Nondimensional tension (Eq. 6).
    c1, c2, c3, c4 : float
        Coefficients of Eq. (20), nondimensional.
    c_u, c_theta : float
        Eq. (21): k_u = c_u k_n, k_theta = c_theta k_n (default 1, docs/assumptions.md#eq-21).
    cbar_u, cbar_theta : float
        Eq. (23): d_u = cbar_u k_u, d_theta = cbar_theta k_theta.

    Returns
    -------
    BoundaryCoefficients
        k_u, k_theta, d_u and d_theta, dimensionless, of the shape of ``p``.
    """
    kn = normal_stiffness(p, c1, c2, c3, c4)
    k_u = c_u * kn  # Eq. (21)
    k_t = c_theta * kn
    return BoundaryCoefficients(k_u, k_t, cbar_u * k_u, cbar_theta * k_t)  # Eq. (23)


@dataclass(frozen=True)
class BoltModes:
    """Modal predictions of a bolt at a set of tensions.

    Attributes
    ----------
    tension_N : ndarray, shape (n,)
        Tensions (N).
    frequency_hz : ndarray, shape (n_modes, n)
        Natural frequencies f = w0 w / (2 pi) (Hz).
    damping_ratio : ndarray, shape (n_modes, n)
        Damping ratios from Eq. (19), dimensionless.
    beam : dict of ndarray
        The nondimensional solutions (fields of :class:`~estimator.model.beam.BeamModes`), each
        of shape (n, n_modes).
    """

    tension_N: np.ndarray
    frequency_hz: np.ndarray
    damping_ratio: np.ndarray
    beam: dict

    def to_pandas(self):
        """Long table: one row per tension and mode, tension in kN.

        Returns
        -------
        pandas.DataFrame
            Columns ``tension_kN`` (kN), ``mode``, ``frequency_hz`` (Hz) and
            ``damping_ratio`` (dimensionless).
        """
        import pandas as pd

        n_modes, n = self.frequency_hz.shape
        return pd.DataFrame({
            "tension_kN": np.tile(self.tension_N / N_PER_KN, n_modes),
            "mode": np.repeat(np.arange(1, n_modes + 1), n),
            "frequency_hz": self.frequency_hz.ravel(),
            "damping_ratio": self.damping_ratio.ravel(),
        })


class BoltModel:
    """A bolt type: config plus the forward model, in SI units.

    Use :func:`load_bolt` to make one. Direct methods solve the beam at every tension
    (about a millisecond each); :meth:`surrogate` gives a cached tabulation for
    inversion and tracking.

    Parameters
    ----------
    config : BoltConfig
        The validated bolt-type config.
    population : Population, optional
        The type as a population (interface 1); default: the config's ``population``
        section. Lets synthetic worlds attach one without writing a config file.
    """

    def __init__(self, config: BoltConfig, population=None):
        self.config = config
        self._population = population
        g, m = config.geometry, config.material
        self.section = section_properties(g.length_m, g.diameter_m, m.youngs_modulus_pa,
                                          m.density_kg_m3)
        self._surrogates: dict[int, object] = {}
        self._predictive = None

    def __repr__(self) -> str:
        return f"BoltModel({self.config.name!r})"

    @property
    def name(self) -> str:
        """The bolt type's name (``"M12x260"``)."""
        return self.config.name

    @property
    def population(self):
        """The bolt type's :class:`~estimator.model.config.Population`, or None."""
        if self._population is not None:
            return self._population
        return getattr(self.config, "population", None)

    @property
    def tension_range_N(self) -> tuple[float, float]:
        """The config's calibrated tension range (N)."""
        return self.config.tension_range_N

    # -- nondimensional helpers -------------------------------------------------
    def p(self, tension_N):
        """Nondimensional tension p = N l^2/EI (Eq. 6).

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension in newtons (any shape).

        Returns
        -------
        ndarray
            p, dimensionless, of the shape of ``tension_N``.
        """
        return nondimensional_tension(tension_N, self.section.length_m,
                                      self.section.bending_stiffness_nm2)

    def boundary(self, tension_N) -> BoundaryCoefficients:
        """End springs and dampers at a tension, Eqs. (20), (21), (23).

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N; the coefficients follow its shape.

        Returns
        -------
        BoundaryCoefficients
            k_u, k_theta, d_u, d_theta, dimensionless (Eq. 6 scaling).
        """
        b, d = self.config.boundary, self.config.damping
        return boundary_coefficients(self.p(tension_N), b.c1, b.c2, b.c3, b.c4, b.c_u,
                                     b.c_theta, d.cbar_u, d.cbar_theta)

    def solve(self, tension_N: float, n_modes: int | None = None) -> BeamModes:
        """The nondimensional beam solution at one tension.

        Parameters
        ----------
        tension_N : float
            Axial tension, N.
        n_modes : int, optional
            Number of modes (default: the config's ``n_modes``).

        Returns
        -------
        estimator.model.beam.BeamModes
            Nondimensional frequencies w (Eq. 6 scaling), damping ratios (Eq. 19) and mode
            shapes.
        """
        n_modes = self.config.n_modes if n_modes is None else n_modes
        bc = self.boundary(tension_N)
        d = self.config.damping
        return solve_modes(float(self.p(tension_N)), float(bc.k_u), float(bc.k_theta),
                           float(bc.d_u), float(bc.d_theta), d.d_e, d.d_i, n_modes)

    # -- direct predictions -------------------------------------------------------
    def modes(self, tension_N, n_modes: int | None = None) -> BoltModes:
        """Frequencies (Hz) and damping ratios of the lowest ``n_modes`` at each tension.

        Parameters
        ----------
        tension_N : float or array_like
            Tension (N), >= 0.
        n_modes : int, optional
            Number of modes (default: the config's ``n_modes``).

        Returns
        -------
        BoltModes
            Frequencies (Hz) and damping ratios (dimensionless), shape (n_modes, n).

        Raises
        ------
        ArgumentError
            For a negative or non-finite tension or a bad ``n_modes``.
        """
        t = as_finite_array(tension_N, "tension_N", nonnegative=True).ravel()
        n_modes = as_positive_int(self.config.n_modes if n_modes is None else n_modes,
                                  "n_modes")
        bc = self.boundary(t)
        d = self.config.damping
        sols = solve_modes_many(self.p(t), bc.k_u, bc.k_theta, bc.d_u, bc.d_theta, d.d_e,
                                d.d_i, n_modes)
        scale = self.section.omega0_rad_s / (2 * math.pi)  # f = w0 w / 2 pi
        return BoltModes(t, sols["omega"].T * scale, sols["zeta"].T, sols)

    def _per_mode(self, tension_N, mode: int, attr: str):
        """One mode's ``attr`` of :meth:`modes`, shaped like ``tension_N`` (N)."""
        mode = as_positive_int(mode, "mode")
        arr = np.asarray(tension_N, dtype=float)
        out = getattr(self.modes(arr.ravel(), max(mode, 1)), attr)[mode - 1]
        return out.reshape(arr.shape) if arr.ndim else float(out[0])

    def frequency_hz(self, tension_N, mode: int = 1):
        """Natural frequency of one mode, by a direct solve of the beam.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N, >= 0.
        mode : int
            Mode number, 1 for the lowest bending mode.

        Returns
        -------
        float or ndarray
            Frequency, Hz; a float for a scalar tension.
        """
        return self._per_mode(tension_N, mode, "frequency_hz")

    def damping_ratio(self, tension_N, mode: int = 1):
        """Damping ratio (Eq. 19) of one mode, by a direct solve of the beam.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension (N, >= 0), as in :meth:`frequency_hz`.
        mode : int
            Mode number (1-based), as in :meth:`frequency_hz`.

        Returns
        -------
        float or ndarray
            Damping ratio, dimensionless; a float for a scalar tension.
        """
        return self._per_mode(tension_N, mode, "damping_ratio")

    # -- surrogate and uncertainty -------------------------------------------------
    def surrogate(self, n_modes: int | None = None, *, cache: bool = True):
        """The tabulated f(N), zeta(N) of the lowest modes, cached in memory and on disk.

        Parameters
        ----------
        n_modes : int, optional
            Number of modes tabulated (default: the config's ``n_modes``).
        cache : bool
            Read and write the on-disk cache of tables.

        Returns
        -------
        estimator.model.surrogate.BoltSurrogate
            Frequencies (Hz) and damping ratios against tension (N).
        """
        from estimator.model.surrogate import build_surrogate

        n_modes = self.config.n_modes if n_modes is None else int(n_modes)
        if n_modes not in self._surrogates:
            self._surrogates[n_modes] = build_surrogate(self, n_modes, disk_cache=cache)
        return self._surrogates[n_modes]

    def frequency_band_hz(self, mode: int = 1, margin: float = 0.1) -> tuple[float, float]:
        """Predicted frequency band of one mode over the config's tension range.

        Tension 0 itself is excluded (the free-free limit).

        Parameters
        ----------
        mode : int
            Mode number, 1 for the lowest bending mode.
        margin : float
            Widening on both sides, a fraction of the band edge (0.1 = 10 %).

        Returns
        -------
        (float, float)
            Low and high edge, Hz.
        """
        s = self.surrogate(max(mode, self.config.n_modes))
        lo, hi = self.tension_range_N
        grid = np.linspace(max(lo, 1e-3 * hi), hi, 512)
        f = s.frequency_hz(grid, mode)
        return float(f.min() * (1 - margin)), float(f.max() * (1 + margin))

    def model_uncertainty(self, tension_N, mode: int = 1):
        """Model-side uncertainty of one mode's frequency and damping at a tension.

        The config's discrepancy terms, plus, when the config has calibration posterior
        predictive spreads, the calibration-parameter uncertainty in quadrature.

        Parameters
        ----------
        tension_N : float or array_like
            Axial tension, N.
        mode : int
            Mode number, 1 for the lowest bending mode.

        Returns
        -------
        (ndarray, ndarray)
            sigma_f / f (relative, dimensionless) and the std of ln zeta, each of the shape
            of ``tension_N``.

        Raises
        ------
        ModelError
            If the config's predictive-spread file cannot be read.
        """
        t = np.asarray(tension_N, dtype=float)
        disc = self.config.discrepancy
        f_rel = np.full(t.shape, disc.frequency_rel_std)
        z_log = np.full(t.shape, disc.damping_log_std)
        pred = self._posterior_predictive()
        if pred is not None and mode - 1 < pred["frequency_rel_std"].shape[0]:
            tn = pred["tension_N"]
            f_rel = np.hypot(f_rel, np.interp(t, tn, pred["frequency_rel_std"][mode - 1]))
            z_log = np.hypot(z_log, np.interp(t, tn, pred["damping_log_std"][mode - 1]))
        return f_rel, z_log

    def _posterior_predictive(self):
        """The calibration's predictive spreads (dict of arrays, tension in N), or None."""
        if self._predictive is None:
            post = self.config.posterior or {}
            name = post.get("predictive_file")
            self._predictive = False
            if name:
                path = self.config.resolve(name)
                try:
                    with np.load(path) as data:
                        self._predictive = {k: np.asarray(data[k]) for k in
                                            ("tension_N", "frequency_rel_std",
                                             "damping_log_std")}
                except (OSError, KeyError, ValueError) as exc:
                    raise ModelError(f"{path}: cannot read the calibration predictive "
                                     f"spread ({exc})") from None
        return self._predictive or None


@functools.lru_cache(maxsize=16)
def _load_cached(key: str) -> BoltModel:
    """A shipped bolt by name, cached per process."""
    return BoltModel(load_config(key))


def load_bolt(name_or_path: str | os.PathLike | BoltConfig) -> BoltModel:
    """Load a bolt model by shipped name (``"M12x260"``), YAML path, or :class:`BoltConfig`.

    Models loaded by name or path are cached per process, so their surrogates are built
    once.

    Parameters
    ----------
    name_or_path : str, os.PathLike or BoltConfig
        A shipped bolt name, the path of a YAML config (an edited file, new modification time
        or size, is loaded again), or a config (never cached).

    Returns
    -------
    BoltModel

    Raises
    ------
    ConfigError
        Unknown bolt name, or a YAML config that is unreadable or invalid
        (:func:`estimator.model.config.load_config`).
    """
    if isinstance(name_or_path, BoltConfig):
        return BoltModel(name_or_path)
    key = os.fspath(name_or_path)
    if os.path.exists(key):
        key = os.path.abspath(key)
        stat = os.stat(key)
        return _load_cached_path(key, stat.st_mtime_ns, stat.st_size)
    return _load_cached(key)


@functools.lru_cache(maxsize=16)
def _load_cached_path(path: str, mtime_ns: int, size: int) -> BoltModel:
    """A bolt from a config file, cached on (path, mtime, size): an edited file reloads."""
    return BoltModel(load_config(path))
