"""Bolt-type configs: one YAML file per bolt type, validated on load.

Schema (all SI unless the key says otherwise)::

    name: M12x260                         # bolt type; shipped configs resolve by name
    description: free text                # optional
    synthetic: true                       # optional: the coefficients come from synthetic data
    geometry: {length_m: 0.2535, diameter_m: 0.012}           # effective length l, shank d
    material: {youngs_modulus_pa: 207.0e9, density_kg_m3: 7850.0}
    boundary: {c1: 2.0e5, c2: 0.35, c3: 20.0, c4: 0.8, c_u: 1.0, c_theta: 1.0}  # Eqs. (20)-(21)
    damping: {cbar_u: 1.2e-3, cbar_theta: 1.2e-3, d_e: 5.0e-3, d_i: 0.0}       # Eqs. (19), (23)
    tension_range_kN: [0.0, 45.0]         # calibrated range; the inversion's default prior
    n_modes: 3                            # optional: bending modes the model covers
    discrepancy:                          # optional: model discrepancy used by the inversion
      frequency_rel_std: 1.0e-3           #   sigma_f / f (dimensionless)
      damping_log_std: 0.10               #   sigma of ln(zeta)
    calibration: {...}                    # optional: see CALIBRATION_KEYS
    posterior: {samples_file: ..., predictive_file: ...}   # optional: written by calibrate-bolt
    population:                           # optional, written by calibrate-bolt: a NEW bolt's
      n_bolts: 5                          #   spread about the type's mean curves (Population)
      modes: [1, 2, 3]
      observables: [ln_f1, ln_f2, ln_f3, ln_zeta1]
      tension_kN: [0.45, ..., 45.0]       #   ascending, >= 8 points
      between_bolt_cov: [...]             #   (len(tension_kN), d, d), log units squared
      mean_cov: [...]                     #   same shape: the mean curves' own uncertainty
      tap_std: [...]                      #   d values, log units
      default_between_bolt: false         #   true: one bolt only, default from tolerances
      method: "..."
      random_effects: [ln_w0_scale, ...]  #   optional, the factor form (q names):
      random_effects_design: [...]        #   Z(N), (len(tension_kN), d, q): d obs / d delta
      random_effects_cov: [...]           #   Sigma (q, q): between_bolt_cov = Z Sigma Z^T
      mean_parameters: [c1, ...]          #   optional (k names):
      mean_design: [...]                  #   J(N), (len(tension_kN), d, k): d obs / d ln c
      mean_parameter_cov: [...]           #   C (k, k): mean_cov = J C J^T
      tap_persistent_share: [...]         #   optional, d values in [0, 1]: the share of
                                          #   tap_std^2 that is the bolt's smooth misfit
      higher_modes_from_kN: 2.85          #   optional: below it the pipeline uses mode 1
                                          #   (calibrate-bolt's cross-validation)
    provenance: {...}                     # optional, free-form: written by calibrate-bolt

Every coefficient is nondimensional as in Eq. (6) (docs/assumptions.md#eq-20: c1..c4 act on
p = N l^2/EI).
A missing, negative, non-numeric or unknown field raises :class:`ConfigError` naming the
field and the file.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from estimator.atomic import write_text_atomic
from estimator.constants import LOSS_NAMES, N_PER_KN
from estimator.exceptions import ConfigError

__all__ = [
    "Geometry",
    "Material",
    "Boundary",
    "Damping",
    "Discrepancy",
    "Population",
    "BoltConfig",
    "load_config",
    "parse_config",
    "dump_config",
    "shipped_bolts",
    "shipped_config_path",
    "PARAMETER_NAMES",
    "POPULATION_KEYS",
    "MISFIT_CORRELATION_LENGTH",
    "parse_population",
    "population_observables",
]


@dataclass(frozen=True)
class Geometry:
    """Effective bolt length ``length_m`` (m) and shank diameter ``diameter_m`` (m)."""

    length_m: float
    diameter_m: float


@dataclass(frozen=True)
class Material:
    """Young's modulus ``youngs_modulus_pa`` (Pa) and density ``density_kg_m3`` (kg/m^3)."""

    youngs_modulus_pa: float
    density_kg_m3: float


@dataclass(frozen=True)
class Boundary:
    """Boundary-stiffness law, Eqs. (20)-(21); all nondimensional."""

    c1: float
    c2: float
    c3: float
    c4: float
    c_u: float = 1.0  # docs/assumptions.md#eq-21: c_u = c_theta = 1
    c_theta: float = 1.0


@dataclass(frozen=True)
class Damping:
    """Damping: Eq. (23) proportionality ``cbar_u``, ``cbar_theta``; ``d_e``, ``d_i`` (Eq. 6)."""

    cbar_u: float
    cbar_theta: float
    d_e: float
    d_i: float = 0.0


@dataclass(frozen=True)
class Discrepancy:
    """Model discrepancy: ``frequency_rel_std`` (sigma_f/f), ``damping_log_std`` (sigma ln zeta)."""

    frequency_rel_std: float = 1.0e-3
    damping_log_std: float = 0.10


#: Keys of the ``population`` section (interface 1 of the population issue).
POPULATION_KEYS = ("n_bolts", "modes", "observables", "tension_kN", "between_bolt_cov",
                   "mean_cov", "tap_std", "default_between_bolt", "method",
                   "random_effects", "random_effects_design", "random_effects_cov",
                   "mean_parameters", "mean_design", "mean_parameter_cov",
                   "tap_persistent_share", "higher_modes_from_kN")
#: Correlation length (in ln N) of the part of a bolt's misfit that the random effects do not
#: explain: smooth in tension, so it persists over neighbouring steps of the bolt's sequence.
MISFIT_CORRELATION_LENGTH = 1.5
#: Optional factor form of the two covariances: (names, design, cov) keys of each.
POPULATION_FACTORS = (("random_effects", "random_effects_design", "random_effects_cov",
                       "between_bolt_cov"),
                      ("mean_parameters", "mean_design", "mean_parameter_cov", "mean_cov"))
#: The factor form must reproduce its covariance to this fraction of the largest variance
#: at each tension (the YAML keeps 10 significant digits).
_FACTOR_RTOL = 1e-6
#: Fewest tension points of the population grid.
POPULATION_MIN_GRID = 8
_PSD_RTOL = 1e-9  # eigenvalues down to -1e-9 x the largest count as zero (rounding)


def population_observables(modes, has_damping: bool) -> tuple[str, ...]:
    """Names of the covariance axes: ``ln_f<k>`` of each mode, then ``ln_zeta1``.

    Parameters
    ----------
    modes : sequence of int
        Bending modes (1-based) the training data held.
    has_damping : bool
        Whether the mode-1 damping ratio is an observable.

    Returns
    -------
    tuple of str
        ``("ln_f1", ..., "ln_zeta1")``: logs of frequencies (Hz) and of the damping ratio.
    """
    return tuple(f"ln_f{k}" for k in modes) + (("ln_zeta1",) if has_damping else ())


@dataclass(frozen=True, eq=False)
class Population:
    """A bolt type as a population: the spread of a NEW bolt about the type's mean curves.

    The mean curves are the calibrated forward model itself (``BoltModel.frequency_hz(N,
    mode=k)``, ``damping_ratio(N)``); this holds the covariances about them, on the axes
    ``observables`` (ln f of each mode in Hz, then ln zeta of mode 1), at the tensions
    ``tension_kN``.

    Attributes
    ----------
    n_bolts : int
        Distinct bolts (``test`` values) in the training data.
    modes : tuple of int
        Bending modes the training data held (ascending, starting at 1).
    observables : tuple of str
        Order of the covariance axes (see :func:`population_observables`).
    tension_kN : ndarray, shape (m,)
        Ascending tension grid (kN), m >= 8.
    between_bolt_cov : ndarray, shape (m, d, d)
        Covariance of the observables of a new bolt about the type's mean curves (log units
        squared): the bolt-to-bolt random effect projected to the observables.
    mean_cov : ndarray, shape (m, d, d)
        The calibration's own uncertainty of the mean curves, same axes (log units squared).
    tap_std : ndarray, shape (d,)
        Tap-to-tap repeatability std of each observable (log units).
    default_between_bolt : bool
        True when the training data held one bolt: ``between_bolt_cov`` is the documented
        conservative default from tolerances, not fitted.
    method : str
        One line: how it was estimated.
    random_effects : tuple of str
        Names of the bolt's random effects delta_b (q of them; empty without the factor form).
    random_effects_design : ndarray, shape (m, d, q), or None
        Z(N): d observables / d delta at each grid tension (log units per log unit), so that
        ``between_bolt_cov = Z Sigma Z^T``. A bolt's offset at two tensions is then correlated
        as ``Z(N1) Sigma Z(N2)^T`` (what the tracker needs; the covariance alone cannot say).
    random_effects_cov : ndarray, shape (q, q), or None
        Sigma, the covariance of delta_b (log units squared).
    mean_parameters : tuple of str
        The type's coefficients whose uncertainty makes ``mean_cov`` (k of them).
    mean_design : ndarray, shape (m, d, k), or None
        J(N): d observables / d ln(coefficient), so that ``mean_cov = J C J^T``.
    mean_parameter_cov : ndarray, shape (k, k), or None
        C, the covariance of the ln coefficients (log units squared).
    tap_persistent_share : ndarray, shape (d,), or None
        Share (0..1) of each ``tap_std**2`` that is not tap-to-tap scatter but the bolt's own
        misfit beyond the random effects, smooth in tension (correlation
        ``exp(-|d ln N| / MISFIT_CORRELATION_LENGTH)``), from the lag-1 autocorrelation of the
        calibration's within-bolt residuals. None: unknown.
    higher_modes_from_kN : float or None
        Tension (kN) below which the calibration's leave-bolts-out cross-validation found
        the all-mode tension less honest than mode 1's
        (:mod:`calibration.cross_validation`): there the signal pipeline leaves the higher
        modes out by default. None: no restriction (or not cross-validated).
    """

    n_bolts: int
    modes: tuple[int, ...]
    observables: tuple[str, ...]
    tension_kN: np.ndarray
    between_bolt_cov: np.ndarray
    mean_cov: np.ndarray
    tap_std: np.ndarray
    default_between_bolt: bool = False
    method: str = ""
    random_effects: tuple[str, ...] = ()
    random_effects_design: np.ndarray | None = None
    random_effects_cov: np.ndarray | None = None
    mean_parameters: tuple[str, ...] = ()
    mean_design: np.ndarray | None = None
    mean_parameter_cov: np.ndarray | None = None
    tap_persistent_share: np.ndarray | None = None
    higher_modes_from_kN: float | None = None

    def __post_init__(self):
        for name in ("tension_kN", "between_bolt_cov", "mean_cov", "tap_std") + _FACTOR_ARRAYS:
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.array(value, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "modes", tuple(int(m) for m in self.modes))
        object.__setattr__(self, "observables", tuple(str(o) for o in self.observables))
        for name in ("random_effects", "mean_parameters"):
            object.__setattr__(self, name, tuple(str(v) for v in getattr(self, name)))

    def __eq__(self, other):
        if not isinstance(other, Population):
            return NotImplemented
        return (self.n_bolts == other.n_bolts and self.modes == other.modes
                and self.observables == other.observables
                and self.default_between_bolt == other.default_between_bolt
                and self.method == other.method
                and self.random_effects == other.random_effects
                and self.mean_parameters == other.mean_parameters
                and self.higher_modes_from_kN == other.higher_modes_from_kN
                and all(_same_array(getattr(self, k), getattr(other, k))
                        for k in ("tension_kN", "between_bolt_cov", "mean_cov", "tap_std")
                        + _FACTOR_ARRAYS))

    __hash__ = None

    @property
    def tension_N(self) -> np.ndarray:
        """The tension grid in newtons."""
        return self.tension_kN * N_PER_KN

    @property
    def observable_modes(self) -> tuple[int, ...]:
        """The bending modes whose ln f are covariance axes (1-based)."""
        return tuple(int(o[4:]) for o in self.observables if o.startswith("ln_f"))

    @property
    def has_damping(self) -> bool:
        """Whether ln zeta of mode 1 is an axis (the damping was calibrated)."""
        return "ln_zeta1" in self.observables

    @property
    def has_factors(self) -> bool:
        """Whether both covariances are stored in factor form (design and parameter cov)."""
        return self.random_effects_design is not None and self.mean_design is not None

    def persistent_factors(self, tension_N):
        """The persistent offset of a bolt in factor form: ``A(N) x`` with ``x ~ N(0, B)``.

        ``A = [Z(N) | J(N)]`` (the random effects, then the mean curves' coefficients),
        interpolated linearly in tension elementwise and clamped at the ends of the grid (as
        :meth:`covariance_at`); ``B = blockdiag(Sigma, C)``. ``A B A^T`` is
        ``between_bolt_cov + mean_cov`` at the grid tensions, and ``A(N1) B A(N2)^T`` is the
        covariance of the bolt's offsets at two tensions.

        Parameters
        ----------
        tension_N : array_like
            Tensions (N).

        Returns
        -------
        design : ndarray, shape (n, d, q + k)
            Log units per log unit.
        cov : ndarray, shape (q + k, q + k)
            Log units squared.

        Raises
        ------
        ConfigError
            The section has no factor form (:attr:`has_factors` is False).
        """
        if not self.has_factors:
            raise ConfigError("population: no factor form (random_effects_design, "
                              "mean_design); recalibrate the bolt type with calibrate-bolt")
        t = np.atleast_1d(np.asarray(tension_N, dtype=float)).ravel()
        full = np.concatenate([self.random_effects_design, self.mean_design], axis=2)
        m, d, p = full.shape
        flat = full.reshape(m, d * p)
        vals = np.stack([np.interp(t, self.tension_N, flat[:, j]) for j in range(d * p)],
                        axis=-1).reshape(t.size, d, p)
        q = self.random_effects_cov.shape[0]
        cov = np.zeros((p, p))
        cov[:q, :q] = self.random_effects_cov
        cov[q:, q:] = self.mean_parameter_cov
        return vals, cov

    @property
    def tap_cov(self) -> np.ndarray:
        """Diagonal tap-to-tap covariance (d, d), log units squared."""
        return np.diag(self.tap_std**2)

    def covariance_at(self, tension_N):
        """Between-bolt and mean-curve covariances at ``tension_N``.

        Linear interpolation in tension, elementwise on the matrices, then symmetrised;
        clamped at the ends of the grid.

        Parameters
        ----------
        tension_N : float or array_like
            Tension (N).

        Returns
        -------
        between, mean : ndarray, shape (d, d), or (n, d, d) for an array of n tensions
            Log units squared.
        """
        t = np.asarray(tension_N, dtype=float)
        grid = self.tension_N
        out = []
        for cov in (self.between_bolt_cov, self.mean_cov):
            flat = cov.reshape(cov.shape[0], -1)
            vals = np.stack([np.interp(t.ravel(), grid, flat[:, j])
                             for j in range(flat.shape[1])], axis=-1)
            d = cov.shape[1]
            vals = vals.reshape(t.shape + (d, d))
            out.append(0.5 * (vals + np.swapaxes(vals, -1, -2)))
        return out[0], out[1]

    def to_dict(self) -> dict[str, Any]:
        """YAML-ready plain data (lists and floats).

        Returns
        -------
        dict
            The ``population`` section in the YAML schema (tensions in kN, covariances of
            the log observables, dimensionless).
        """
        return {"n_bolts": int(self.n_bolts), "modes": list(self.modes),
                "observables": list(self.observables),
                "tension_kN": [float(v) for v in self.tension_kN],
                "between_bolt_cov": self.between_bolt_cov.tolist(),
                "mean_cov": self.mean_cov.tolist(),
                "tap_std": [float(v) for v in self.tap_std],
                "default_between_bolt": bool(self.default_between_bolt),
                "method": str(self.method),
                **({"random_effects": list(self.random_effects),
                    "random_effects_design": self.random_effects_design.tolist(),
                    "random_effects_cov": self.random_effects_cov.tolist()}
                   if self.random_effects_design is not None else {}),
                **({"mean_parameters": list(self.mean_parameters),
                    "mean_design": self.mean_design.tolist(),
                    "mean_parameter_cov": self.mean_parameter_cov.tolist()}
                   if self.mean_design is not None else {}),
                **({"tap_persistent_share": [float(v) for v in self.tap_persistent_share]}
                   if self.tap_persistent_share is not None else {}),
                **({"higher_modes_from_kN": float(self.higher_modes_from_kN)}
                   if self.higher_modes_from_kN is not None else {})}


_FACTOR_ARRAYS = ("random_effects_design", "random_effects_cov", "mean_design",
                  "mean_parameter_cov", "tap_persistent_share")


def _same_array(a, b) -> bool:
    """Two optional arrays are both None or equal element by element."""
    if a is None or b is None:
        return a is None and b is None
    return np.array_equal(a, b)


def _population_error(source, key, problem):
    """The ConfigError naming the file and the field ``population.<key>``."""
    return ConfigError(f"{_where(source)}: field 'population.{key}' {problem}")


def _float_array(value, key, source, ndim):
    """``value`` as a finite float array of ``ndim`` dimensions, or a ConfigError."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _population_error(source, key, "must hold numbers only") from None
    if arr.ndim != ndim:
        raise _population_error(source, key, f"must be a {ndim}-D array, got {arr.ndim}-D")
    if not np.all(np.isfinite(arr)):
        raise _population_error(source, key, "must be finite")
    return arr


def _positive_int(value, key, source, low=1):
    """``value`` as an int >= ``low`` (bool refused), or a ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise _population_error(source, key, f"must be an integer >= {low}, got {value!r}")
    return value


def parse_population(raw, source=None, n_modes: int = 10) -> Population | None:
    """Validate a ``population`` section (parsed YAML) and return a :class:`Population`.

    Parameters
    ----------
    raw : mapping or None
        The section; None gives None.
    source : path, optional
        The config file, for error messages.
    n_modes : int
        The config's ``n_modes``: every listed mode must be <= it.

    Returns
    -------
    Population or None
        The validated section (tensions in kN and N, covariances of the log observables).

    Raises
    ------
    ConfigError
        Naming the field (``population.<key>``) and the file.
    """
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ConfigError(f"{_where(source)}: field 'population' must be a mapping")
    _reject_unknown(raw, POPULATION_KEYS, "population.", source)
    for key in POPULATION_KEYS[:7]:
        if key not in raw:
            raise ConfigError(f"{_where(source)}: missing field 'population.{key}'")
    n_bolts = _positive_int(raw["n_bolts"], "n_bolts", source)
    modes = raw["modes"]
    if (not isinstance(modes, list) or not modes
            or any(isinstance(m, bool) or not isinstance(m, int) for m in modes)):
        raise _population_error(source, "modes", f"must be a list of mode numbers, got "
                                f"{modes!r}")
    if modes[0] != 1 or any(np.diff(modes) <= 0) or modes[-1] > n_modes:
        raise _population_error(source, "modes", f"must ascend from 1 and stay <= n_modes "
                                f"({n_modes}), got {modes!r}")
    obs = raw["observables"]
    if not isinstance(obs, list) or not all(isinstance(o, str) for o in obs):
        raise _population_error(source, "observables", "must be a list of names")
    allowed = [list(population_observables(modes, d)) for d in (True, False)]
    if obs not in allowed:
        raise _population_error(source, "observables", f"must be {allowed[0]} or "
                                f"{allowed[1]} for modes {modes}, got {obs!r}")
    d = len(obs)
    grid = _float_array(raw["tension_kN"], "tension_kN", source, 1)
    if grid.size < POPULATION_MIN_GRID:
        raise _population_error(source, "tension_kN", f"needs >= {POPULATION_MIN_GRID} "
                                f"points, got {grid.size}")
    if grid[0] < 0 or np.any(np.diff(grid) <= 0):
        raise _population_error(source, "tension_kN", "must be >= 0 and strictly ascending")
    covs = {}
    for key in ("between_bolt_cov", "mean_cov"):
        cov = _float_array(raw[key], key, source, 3)
        if cov.shape != (grid.size, d, d):
            raise _population_error(source, key, f"must have shape ({grid.size}, {d}, {d}) "
                                    f"(tension_kN x observables x observables), got "
                                    f"{cov.shape}")
        if not np.allclose(cov, np.swapaxes(cov, 1, 2), rtol=1e-8, atol=0.0):
            raise _population_error(source, key, "must be symmetric")
        eig = np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
        if np.any(eig[:, 0] < -_PSD_RTOL * np.maximum(eig[:, -1], 1e-300)):
            i = int(np.argmin(eig[:, 0]))
            raise _population_error(source, key, f"is not positive semi-definite at "
                                    f"{grid[i]:g} kN (eigenvalue {eig[i, 0]:.3g})")
        covs[key] = cov
    tap = _float_array(raw["tap_std"], "tap_std", source, 1)
    if tap.size != d or np.any(tap <= 0):
        raise _population_error(source, "tap_std", f"must hold {d} values > 0, got "
                                f"{tap.tolist()}")
    default = raw.get("default_between_bolt", False)
    if not isinstance(default, bool):
        raise _population_error(source, "default_between_bolt", "must be true or false")
    method = raw.get("method", "")
    if not isinstance(method, str):
        raise _population_error(source, "method", "must be a string")
    factors = {}
    for names_key, design_key, cov_key, target in POPULATION_FACTORS:
        factors.update(_parse_factor(raw, names_key, design_key, cov_key, covs[target],
                                     target, source))
    if "tap_persistent_share" in raw:
        share = _float_array(raw["tap_persistent_share"], "tap_persistent_share", source, 1)
        if share.size != d or np.any((share < 0) | (share > 1)):
            raise _population_error(source, "tap_persistent_share", f"must hold {d} values "
                                    f"in [0, 1], got {share.tolist()}")
        factors["tap_persistent_share"] = share
    if raw.get("higher_modes_from_kN") is not None:
        gate = raw["higher_modes_from_kN"]
        if (isinstance(gate, bool) or not isinstance(gate, int | float)
                or not math.isfinite(gate) or gate < 0):
            raise _population_error(source, "higher_modes_from_kN", f"must be a tension "
                                    f"in kN >= 0, got {gate!r}")
        factors["higher_modes_from_kN"] = float(gate)
    return Population(n_bolts=n_bolts, modes=tuple(modes), observables=tuple(obs),
                      tension_kN=grid, between_bolt_cov=covs["between_bolt_cov"],
                      mean_cov=covs["mean_cov"], tap_std=tap, default_between_bolt=default,
                      method=method, **factors)


def _parse_factor(raw, names_key, design_key, cov_key, target, target_key, source) -> dict:
    """Validate one optional factor form (names, design, cov) against its covariance."""
    present = [k for k in (names_key, design_key, cov_key) if k in raw]
    if not present:
        return {}
    missing = [k for k in (names_key, design_key, cov_key) if k not in raw]
    if missing:
        raise _population_error(source, missing[0], f"is missing (needed with "
                                f"'population.{present[0]}')")
    names = raw[names_key]
    if (not isinstance(names, list) or not names
            or not all(isinstance(n, str) for n in names) or len(set(names)) != len(names)):
        raise _population_error(source, names_key, "must be a list of distinct names")
    m, d, _ = target.shape
    q = len(names)
    design = _float_array(raw[design_key], design_key, source, 3)
    if design.shape != (m, d, q):
        raise _population_error(source, design_key, f"must have shape ({m}, {d}, {q}) "
                                f"(tension_kN x observables x {names_key}), got "
                                f"{design.shape}")
    cov = _float_array(raw[cov_key], cov_key, source, 2)
    if cov.shape != (q, q):
        raise _population_error(source, cov_key, f"must have shape ({q}, {q}), got "
                                f"{cov.shape}")
    if not np.allclose(cov, cov.T, rtol=1e-8, atol=0.0):
        raise _population_error(source, cov_key, "must be symmetric")
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    if eig[0] < -_PSD_RTOL * max(eig[-1], 1e-300):
        raise _population_error(source, cov_key, f"is not positive semi-definite "
                                f"(eigenvalue {eig[0]:.3g})")
    implied = np.einsum("nia,ab,njb->nij", design, cov, design)
    scale = np.max(np.abs(np.einsum("nii->ni", target)), axis=1)[:, None, None]
    err = np.abs(implied - target) / np.maximum(scale, 1e-300)
    if np.any(err > _FACTOR_RTOL):
        i = int(np.argmax(np.max(err, axis=(1, 2))))
        raise _population_error(source, design_key, f"and '{cov_key}' do not reproduce "
                                f"'{target_key}' at {raw['tension_kN'][i]} kN (relative "
                                f"error {float(np.max(err[i])):.2g})")
    return {names_key: tuple(names), design_key: design, cov_key: cov}


_SECTIONS: dict[str, tuple[type, tuple[str, ...], dict[str, str]]] = {
    # section: (class, required keys, {key: constraint}) with constraint ">0" or ">=0"
    "geometry": (Geometry, ("length_m", "diameter_m"), {"length_m": ">0", "diameter_m": ">0"}),
    "material": (Material, ("youngs_modulus_pa", "density_kg_m3"),
                 {"youngs_modulus_pa": ">0", "density_kg_m3": ">0"}),
    "boundary": (Boundary, ("c1", "c2", "c3", "c4"),
                 {"c1": ">0", "c2": ">0", "c3": ">=0", "c4": ">=0", "c_u": ">=0",
                  "c_theta": ">=0"}),
    "damping": (Damping, ("cbar_u", "cbar_theta", "d_e"),
                {"cbar_u": ">=0", "cbar_theta": ">=0", "d_e": ">=0", "d_i": ">=0"}),
    "discrepancy": (Discrepancy, (), {"frequency_rel_std": ">0", "damping_log_std": ">0"}),
}

#: Names of the model coefficients that calibration may free, and the section of each.
PARAMETER_NAMES: dict[str, str] = {
    "c1": "boundary", "c2": "boundary", "c3": "boundary", "c4": "boundary",
    "c_u": "boundary", "c_theta": "boundary",
    "cbar_u": "damping", "cbar_theta": "damping", "d_e": "damping", "d_i": "damping",
}

#: Keys allowed in the ``calibration`` section.
CALIBRATION_KEYS = {
    "training_data": "path of the training CSV or folder, relative to the config file",
    "free_parameters": "mapping name -> {initial: x, bounds: [lo, hi]}; names from "
                       "PARAMETER_NAMES",
    "loss": "least-squares loss: " + ", ".join(LOSS_NAMES),
    "multistart": "number of least-squares starts (int >= 1)",
    "noise_model": "mapping {frequency: relative, damping: lognormal}",
    "joint": "fit frequency and damping jointly (bool)",
    "bayes": "mapping of emcee settings {walkers, steps, seed, ...}",
    "seed": "random seed (int) for multistart and sampling",
    "boundary_effects": "the Eq. (20) coefficients that get a per-bolt random effect in the "
                        "population fit: a list from ln_kn_scale, ln_kn_onset, "
                        "ln_kn_softening, ln_kn_recovery (default: all four)",
}

#: Per-bolt random effects of the boundary coefficients of Eq. (20) (calibration.population):
#: ln c1 (``ln_kn_scale``), ln c2 (``ln_kn_onset``), ln c3 (``ln_kn_softening``), ln c4
#: (``ln_kn_recovery``).
BOUNDARY_EFFECT_NAMES = ("ln_kn_scale", "ln_kn_onset", "ln_kn_softening", "ln_kn_recovery")

_TOP_KEYS = {"name", "description", "synthetic", "geometry", "material", "boundary",
             "damping", "tension_range_kN", "n_modes", "discrepancy", "calibration",
             "posterior", "population", "provenance"}
_POSTERIOR_KEYS = {"samples_file", "predictive_file", "n_samples", "converged"}


@dataclass(frozen=True)
class BoltConfig:
    """A validated bolt-type config. See the module docstring for the schema."""

    name: str
    geometry: Geometry
    material: Material
    boundary: Boundary
    damping: Damping
    tension_range_kN: tuple[float, float]
    n_modes: int = 3
    discrepancy: Discrepancy = field(default_factory=Discrepancy)
    description: str = ""
    synthetic: bool = False
    calibration: dict | None = None
    posterior: dict | None = None
    provenance: dict | None = None
    population: Population | None = None
    source: Path | None = field(default=None, compare=False)

    @property
    def tension_range_N(self) -> tuple[float, float]:
        """The calibrated tension range in newtons."""
        lo, hi = self.tension_range_kN
        return lo * N_PER_KN, hi * N_PER_KN

    def parameters(self) -> dict[str, float]:
        """All model coefficients by name (see :data:`PARAMETER_NAMES`).

        Returns
        -------
        dict of str to float
            c1..c4, c_u, c_theta, cbar_u, cbar_theta, d_e, d_i: nondimensional (Eq. 6).
        """
        return {k: getattr(getattr(self, sec), k) for k, sec in PARAMETER_NAMES.items()}

    def replace_parameters(self, **values: float) -> BoltConfig:
        """Return a copy with boundary/damping coefficients replaced (validated).

        Parameters
        ----------
        **values : float
            New values by name (:data:`PARAMETER_NAMES`), nondimensional.

        Returns
        -------
        BoltConfig
            The copy.

        Raises
        ------
        ConfigError
            An unknown name, or a value out of its field's range.
        """
        sections: dict[str, dict[str, float]] = {}
        for key, val in values.items():
            if key not in PARAMETER_NAMES:
                raise ConfigError(f"unknown model parameter {key!r}; expected one of "
                                  f"{sorted(PARAMETER_NAMES)}")
            sec = PARAMETER_NAMES[key]
            sections.setdefault(sec, {})[key] = _number(val, f"{sec}.{key}",
                                                        _SECTIONS[sec][2][key], self.source)
        changes = {sec: dataclasses.replace(getattr(self, sec), **kv)
                   for sec, kv in sections.items()}
        return dataclasses.replace(self, **changes)

    def scaled(self, factors: dict) -> BoltConfig:
        """Return a variant with properties multiplied by factors (one bolt of a type).

        The one place where a bolt of a type's population is made from the type's config:
        :func:`estimator.sim.worlds.draw_bolts` and :func:`calibration.synthetic.draw_bolt`
        draw the factors each their own way.

        Parameters
        ----------
        factors : dict of str to float
            Multipliers (dimensionless) by name: ``length_m``, ``diameter_m`` (geometry),
            ``youngs_modulus_pa``, ``density_kg_m3`` (material) and any coefficient of
            :data:`PARAMETER_NAMES`. A coefficient whose value is 0 stays 0.

        Returns
        -------
        BoltConfig
            The copy (coefficients validated as in :meth:`replace_parameters`).
        """
        geometry = dataclasses.replace(self.geometry, **{
            k: getattr(self.geometry, k) * f for k, f in factors.items()
            if k in ("length_m", "diameter_m")})
        material = dataclasses.replace(self.material, **{
            k: getattr(self.material, k) * f for k, f in factors.items()
            if k in ("youngs_modulus_pa", "density_kg_m3")})
        params = self.parameters()
        coeffs = {k: float(params[k] * f) for k, f in factors.items()
                  if k in params and params[k] > 0}
        out = dataclasses.replace(self, geometry=geometry, material=material)
        return out.replace_parameters(**coeffs) if coeffs else out

    def resolve(self, relative: str | os.PathLike) -> Path:
        """Resolve a path written in the config relative to the config's folder.

        Parameters
        ----------
        relative : str or os.PathLike
            A path from the config (e.g. ``posterior.predictive_file``).

        Returns
        -------
        pathlib.Path
            Absolute paths and configs without a file unchanged.
        """
        rel = Path(relative)
        if rel.is_absolute() or self.source is None:
            return rel
        return self.source.parent / rel

    def to_dict(self) -> dict[str, Any]:
        """The config as plain YAML-ready data (no ``source``).

        Returns
        -------
        dict
            The YAML schema's fields (lengths m, modulus Pa, density kg/m^3, tensions kN).
        """
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        out["synthetic"] = bool(self.synthetic)
        for sec in ("geometry", "material", "boundary", "damping"):
            out[sec] = {k: float(v) for k, v in dataclasses.asdict(getattr(self, sec)).items()}
        out["tension_range_kN"] = [float(v) for v in self.tension_range_kN]
        out["n_modes"] = int(self.n_modes)
        out["discrepancy"] = {k: float(v) for k, v in
                              dataclasses.asdict(self.discrepancy).items()}
        for key in ("calibration", "posterior"):
            val = getattr(self, key)
            if val is not None:
                out[key] = val
        if self.population is not None:
            out["population"] = self.population.to_dict()
        if self.provenance is not None:
            out["provenance"] = self.provenance
        return out


def _where(source: Path | str | None) -> str:
    """The config's file name for messages, ``<config>`` without one."""
    return str(source) if source is not None else "<config>"


def _number(value, field_name: str, constraint: str, source) -> float:
    """A config number (numeric text accepted) checked against ``constraint``, or a ConfigError."""
    if isinstance(value, str):
        # PyYAML (YAML 1.1) reads 207.0e9 (no exponent sign) as a string; accept numeric text.
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{_where(source)}: field '{field_name}' must be a number, "
                          f"got {value!r}")
    val = float(value)
    if not math.isfinite(val):
        raise ConfigError(f"{_where(source)}: field '{field_name}' must be finite, got {val!r}")
    if constraint == ">0" and val <= 0:
        raise ConfigError(f"{_where(source)}: field '{field_name}' must be > 0, got {val!r}")
    if constraint == ">=0" and val < 0:
        raise ConfigError(f"{_where(source)}: field '{field_name}' must be >= 0 "
                          f"(negative values are not physical), got {val!r}")
    return val


def _reject_unknown(raw: dict, allowed, prefix: str, source) -> None:
    """ConfigError naming the first key of ``raw`` that is not in ``allowed``."""
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        raise ConfigError(f"{_where(source)}: unknown field '{prefix}{unknown[0]}' "
                          f"(allowed: {', '.join(sorted(allowed))})")


def _section(data: dict, name: str, source, required: bool = True):
    """Validate one numeric section (geometry, material, ...) into its dataclass."""
    cls, req, constraints = _SECTIONS[name]
    raw = data.get(name)
    if raw is None:
        if required:
            raise ConfigError(f"{_where(source)}: missing field '{name}'")
        return cls()
    if not isinstance(raw, dict):
        raise ConfigError(f"{_where(source)}: field '{name}' must be a mapping, got {raw!r}")
    _reject_unknown(raw, constraints, f"{name}.", source)
    for key in req:
        if key not in raw:
            raise ConfigError(f"{_where(source)}: missing field '{name}.{key}'")
    kwargs = {k: _number(v, f"{name}.{k}", constraints[k], source) for k, v in raw.items()}
    return cls(**kwargs)


def _validate_calibration(raw, source) -> dict | None:
    """Validate the optional ``calibration`` section (free parameters, loss, multistart)."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ConfigError(f"{_where(source)}: field 'calibration' must be a mapping")
    _reject_unknown(raw, CALIBRATION_KEYS, "calibration.", source)
    free = raw.get("free_parameters")
    if free is not None:
        if not isinstance(free, dict):
            raise ConfigError(f"{_where(source)}: field 'calibration.free_parameters' must be "
                              "a mapping of parameter names")
        for pname, spec in free.items():
            where = f"calibration.free_parameters.{pname}"
            if pname not in PARAMETER_NAMES:
                raise ConfigError(f"{_where(source)}: unknown field '{where}' (allowed: "
                                  f"{', '.join(sorted(PARAMETER_NAMES))})")
            if spec is None:
                continue
            if not isinstance(spec, dict) or set(spec) - {"initial", "bounds"}:
                raise ConfigError(f"{_where(source)}: field '{where}' must be a mapping with "
                                  "'initial' and/or 'bounds'")
            if "initial" in spec:
                _number(spec["initial"], f"{where}.initial", ">=0", source)
            if "bounds" in spec:
                b = spec["bounds"]
                if not isinstance(b, (list, tuple)) or len(b) != 2:
                    raise ConfigError(f"{_where(source)}: field '{where}.bounds' must be "
                                      "[low, high]")
                lo = _number(b[0], f"{where}.bounds[0]", ">=0", source)
                hi = _number(b[1], f"{where}.bounds[1]", ">0", source)
                if not lo < hi:
                    raise ConfigError(f"{_where(source)}: field '{where}.bounds' must have "
                                      f"low < high, got {b!r}")
    if "loss" in raw and raw["loss"] not in LOSS_NAMES:
        raise ConfigError(f"{_where(source)}: field 'calibration.loss' must be one of "
                          f"{', '.join(LOSS_NAMES)}; got {raw['loss']!r}")
    for key in ("multistart", "seed"):
        if key in raw and (isinstance(raw[key], bool) or not isinstance(raw[key], int)
                           or raw[key] < (1 if key == "multistart" else 0)):
            raise ConfigError(f"{_where(source)}: field 'calibration.{key}' must be a "
                              f"non-negative integer, got {raw[key]!r}")
    if "training_data" in raw and not isinstance(raw["training_data"], str):
        raise ConfigError(f"{_where(source)}: field 'calibration.training_data' must be a path")
    if "boundary_effects" in raw:
        b = raw["boundary_effects"]
        if (not isinstance(b, (list, tuple)) or len(set(b)) != len(b)
                or any(e not in BOUNDARY_EFFECT_NAMES for e in b)):
            raise ConfigError(f"{_where(source)}: field 'calibration.boundary_effects' must "
                              "be a list of distinct names from "
                              f"{', '.join(BOUNDARY_EFFECT_NAMES)}; got {b!r}")
    return dict(raw)


def parse_config(data: Any, source: str | os.PathLike | None = None) -> BoltConfig:
    """Validate already-parsed YAML ``data`` and return a :class:`BoltConfig`.

    Parameters
    ----------
    data : mapping
        The parsed YAML document.
    source : path, optional
        Where it came from; used in error messages and to resolve relative paths.

    Returns
    -------
    BoltConfig
        The validated config (SI units; tensions in kN as in the YAML).

    Raises
    ------
    ConfigError
        Naming the first invalid field and the file.
    """
    src = Path(source) if source is not None else None
    if not isinstance(data, dict):
        raise ConfigError(f"{_where(src)}: a bolt config must be a YAML mapping, "
                          f"got {type(data).__name__}")
    _reject_unknown(data, _TOP_KEYS, "", src)
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{_where(src)}: field 'name' must be a non-empty string")
    rng = data.get("tension_range_kN")
    if rng is None:
        raise ConfigError(f"{_where(src)}: missing field 'tension_range_kN'")
    if not isinstance(rng, (list, tuple)) or len(rng) != 2:
        raise ConfigError(f"{_where(src)}: field 'tension_range_kN' must be [low, high]")
    lo = _number(rng[0], "tension_range_kN[0]", ">=0", src)
    hi = _number(rng[1], "tension_range_kN[1]", ">0", src)
    if not lo < hi:
        raise ConfigError(f"{_where(src)}: field 'tension_range_kN' must have low < high")
    n_modes = data.get("n_modes", 3)
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or not 1 <= n_modes <= 10:
        raise ConfigError(f"{_where(src)}: field 'n_modes' must be an integer in 1..10, "
                          f"got {n_modes!r}")
    for key in ("description",):
        if key in data and not isinstance(data[key], str):
            raise ConfigError(f"{_where(src)}: field '{key}' must be a string")
    if "synthetic" in data and not isinstance(data["synthetic"], bool):
        raise ConfigError(f"{_where(src)}: field 'synthetic' must be true or false")
    posterior = data.get("posterior")
    if posterior is not None:
        if not isinstance(posterior, dict) or set(posterior) - _POSTERIOR_KEYS:
            bad = sorted(set(posterior) - _POSTERIOR_KEYS) if isinstance(posterior, dict) else []
            raise ConfigError(f"{_where(src)}: field 'posterior"
                              f"{'.' + bad[0] if bad else ''}' is not valid (allowed keys: "
                              f"{', '.join(sorted(_POSTERIOR_KEYS))})")
    provenance = data.get("provenance")
    if provenance is not None and not isinstance(provenance, dict):
        raise ConfigError(f"{_where(src)}: field 'provenance' must be a mapping")
    return BoltConfig(
        name=name.strip(),
        geometry=_section(data, "geometry", src),
        material=_section(data, "material", src),
        boundary=_section(data, "boundary", src),
        damping=_section(data, "damping", src),
        tension_range_kN=(lo, hi),
        n_modes=n_modes,
        discrepancy=_section(data, "discrepancy", src, required=False),
        description=data.get("description", ""),
        synthetic=bool(data.get("synthetic", False)),
        calibration=_validate_calibration(data.get("calibration"), src),
        posterior=dict(posterior) if posterior is not None else None,
        provenance=dict(provenance) if provenance is not None else None,
        population=parse_population(data.get("population"), src, n_modes),
        source=src,
    )


def _shipped_dir():
    """The shipped configs: package data ``estimator._configs`` when installed from a wheel,
    else (editable install or a plain checkout) the checkout's top-level ``configs/``."""
    try:
        return resources.files("estimator._configs")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / "configs"


def shipped_bolts() -> list[str]:
    """Names of the bolt configs shipped with the package.

    Returns
    -------
    list of str
        Sorted bolt names (``["M12x140", "M12x260"]``).
    """
    return sorted(p.name[:-5] for p in _shipped_dir().iterdir()
                  if p.name.endswith(".yaml") and not p.name.startswith("."))


def shipped_config_path(name: str) -> Path:
    """Filesystem path of a shipped config by bolt name (``"M12x260"``).

    Parameters
    ----------
    name : str
        Shipped bolt name, e.g. ``"M12x260"`` (see :func:`shipped_bolts`).

    Returns
    -------
    Path
        The packaged ``<name>.yaml``.

    Raises
    ------
    ConfigError
        ``name`` is not a shipped bolt.
    """
    candidate = _shipped_dir() / f"{name}.yaml"
    if not candidate.is_file():
        raise ConfigError(f"unknown bolt {name!r}: shipped bolts are "
                          f"{', '.join(shipped_bolts())}; or give a path to a YAML config")
    return Path(str(candidate))


def load_config(name_or_path: str | os.PathLike | BoltConfig) -> BoltConfig:
    """Load and validate a bolt config by shipped name or by YAML path.

    Parameters
    ----------
    name_or_path : str, path or BoltConfig
        A shipped bolt name (see :func:`shipped_bolts`), or the path of a YAML file.

    Returns
    -------
    BoltConfig
        The validated config; a BoltConfig passed in is returned as is.

    Raises
    ------
    ConfigError
        Unknown name, missing or unreadable file, invalid YAML or an invalid field.
    """
    if isinstance(name_or_path, BoltConfig):
        return name_or_path
    text_name = os.fspath(name_or_path)
    path = Path(text_name)
    looks_like_path = path.suffix.lower() in (".yaml", ".yml") or os.sep in text_name
    if not looks_like_path:
        path = shipped_config_path(text_name)
    if not path.exists():
        raise ConfigError(f"{path}: config file not found")
    if not path.is_file():
        raise ConfigError(f"{path}: not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read config ({exc})") from None
    try:
        # libyaml's C loader when PyYAML has it: the same safe result, ~7x faster on the
        # 36 kB population configs (0.16 -> 0.02 s of every cold start).
        data = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: invalid YAML{where}") from None
    return parse_config(data, path)


def dump_config(config: BoltConfig, path: str | os.PathLike, *, header: str = "") -> Path:
    """Write ``config`` as YAML to ``path`` atomically; ``header`` lines become comments.

    Parameters
    ----------
    config : BoltConfig
        The config to write (:meth:`BoltConfig.to_dict`, units as in the YAML schema).
    path : str or os.PathLike
        Output file (its folder is created if needed).
    header : str, optional
        Text written first, each line as a ``# `` comment; none when empty.

    Returns
    -------
    Path
        The file written.
    """
    body = yaml.safe_dump(config.to_dict(), sort_keys=False, default_flow_style=None)
    comment = "".join(f"# {line}\n" for line in header.splitlines()) if header else ""
    return write_text_atomic(path, comment + body)
