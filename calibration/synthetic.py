"""SYNTHETIC populations of a bolt type: many bolts, each its own E, rho, l, d, c1..c4, damping.

A bolt type is a population (docs/population.md): every physical bolt differs from the
type's nominal coefficients. This module draws such bolts and computes their modes with the
project's beam solver (:class:`estimator.model.bolt.BoltModel` on a per-bolt
:class:`~estimator.model.config.BoltConfig`), so that training sets, sample signals and tests
come from a world whose structure is NOT the calibration's random-effect model: the
calibration assumes a common log-frequency scale, a tension scale, a k_n scale and per-mode
offsets; this world varies seven physical and boundary quantities and three damping
coefficients independently, which reach the observables non-linearly through Eq. (6).

Everything made here is synthetic and must be labelled so where it is written.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass

import numpy as np

from estimator.constants import N_PER_KN
from estimator.exceptions import ConfigError
from estimator.model.bolt import BoltModel
from estimator.model.config import BoltConfig

from .data import MAX_MODES, TrainingData, damping_column, frequency_column

__all__ = ["PopulationWorld", "draw_bolt", "population_training_data", "tension_levels_kN",
           "CAPTION", "nominal_config"]

logger = logging.getLogger(__name__)


#: Caption parameters of the paper's Figs. 3 and 5 (docs/assumptions.md#eq-21, #eq-19:
#: c_u = c_theta = 1, d_i = 0): the centre of each shipped type's synthetic population.
CAPTION = {
    "M12x260": {"c1": 2.0e5, "c2": 0.35, "c3": 20.0, "c4": 0.8, "c_u": 1.0, "c_theta": 1.0,
                "cbar_u": 1.2e-3, "cbar_theta": 1.2e-3, "d_e": 5.0e-3, "d_i": 0.0},
    "M12x140": {"c1": 2.0e5, "c2": 0.3, "c3": 20.0, "c4": 0.6, "c_u": 1.0, "c_theta": 1.0,
                "cbar_u": 0.6e-3, "cbar_theta": 3.6e-3, "d_e": 8.0e-10, "d_i": 0.0},
}


def nominal_config(config: BoltConfig) -> BoltConfig:
    """The shipped type's nominal bolt: its geometry and material with the caption
    coefficients (the calibrated values of the shipped config are the *result* of the
    synthetic training sets, so they cannot be their source).

    Parameters
    ----------
    config : BoltConfig
        A shipped bolt type (its ``name`` is a key of ``CAPTION``).

    Returns
    -------
    BoltConfig
        A copy without calibration, posterior, provenance or population, with the caption
        coefficients.

    Raises
    ------
    ConfigError
        ``config.name`` has no caption coefficients.
    """
    if config.name not in CAPTION:
        raise ConfigError(f"bolt {config.name!r} has no caption coefficients; known: "
                          f"{', '.join(sorted(CAPTION))}")
    bare = dataclasses.replace(config, calibration=None, posterior=None, provenance=None,
                               population=None)
    return bare.replace_parameters(**CAPTION[config.name])


@dataclass(frozen=True)
class PopulationWorld:
    """How the bolts of one type differ (all stds relative or of the natural log).

    Attributes
    ----------
    youngs_rel_std, density_rel_std : float
        Batch spread of E and rho (relative; about 1 %, docs/assumptions.md#population-sources).
    length_rel_std : float
        Effective length l (relative): nut position, engagement, washer stack.
    diameter_rel_std : float
        Shank diameter d within its tolerance (relative).
    boundary_log_std : float
        Std of ln c1, ln c2, ln c3, ln c4, each independent (seating, thread engagement).
    damping_log_std : float
        Std of ln cbar_u, ln cbar_theta, ln d_e, each independent (friction, surface).
    frequency_tap_std : float
        Tap-to-tap repeatability of ln f of every mode.
    damping_tap_std : float
        Tap-to-tap repeatability of ln zeta.
    """

    youngs_rel_std: float = 0.01
    density_rel_std: float = 0.01
    length_rel_std: float = 0.005
    diameter_rel_std: float = 0.003
    boundary_log_std: float = 0.15
    damping_log_std: float = 0.20
    frequency_tap_std: float = 5e-4
    damping_tap_std: float = 0.10

    def to_dict(self) -> dict:
        """The settings as a plain dict (for file headers).

        Returns
        -------
        dict of str to float
            Every field: relative and log stds (dimensionless).
        """
        return dataclasses.asdict(self)


def draw_bolt(config: BoltConfig, world: PopulationWorld, rng: np.random.Generator
              ) -> BoltConfig:
    """One bolt of the type: ``config`` with E, rho, l, d, c1..c4 and damping perturbed.

    Parameters
    ----------
    config : BoltConfig
        The type's nominal config.
    world : PopulationWorld
        The spreads.
    rng : numpy.random.Generator
        Source of the draws (13 normal numbers per bolt, in a fixed order).

    Returns
    -------
    BoltConfig
        Named ``<type>-bolt`` and marked synthetic.
    """
    z = rng.standard_normal(13)
    factors = {"length_m": 1 + world.length_rel_std * z[0],
               "diameter_m": 1 + world.diameter_rel_std * z[1],
               "youngs_modulus_pa": 1 + world.youngs_rel_std * z[2],
               "density_kg_m3": 1 + world.density_rel_std * z[3]}
    factors.update({c: np.exp(world.boundary_log_std * z[4 + i])
                    for i, c in enumerate(("c1", "c2", "c3", "c4"))})
    factors.update({c: np.exp(world.damping_log_std * z[8 + i])
                    for i, c in enumerate(("cbar_u", "cbar_theta", "d_e"))})
    bolt = dataclasses.replace(config, name=f"{config.name}-bolt", synthetic=True,
                               calibration=None, posterior=None, provenance=None,
                               population=None)
    return bolt.scaled(factors)


def tension_levels_kN(n_levels: int = 16, low_kN: float = 0.5, high_kN: float = 40.0,
                      rng: np.random.Generator | None = None) -> np.ndarray:
    """Geometric tension levels (kN) of one tightening; with ``rng`` each level is moved by up
    to +/-3 % (a real tightening does not hit the same levels twice), kept <= ``high_kN``.

    Parameters
    ----------
    n_levels : int, optional
        Number of levels.
    low_kN, high_kN : float, optional
        First and last level of the geometric grid, kN.
    rng : numpy.random.Generator, optional
        Source of the jitter; none without it.

    Returns
    -------
    ndarray, shape (n_levels,)
        Tension levels, kN, rounded to 0.01 kN.
    """
    levels = np.geomspace(low_kN, high_kN, n_levels)
    if rng is not None:
        levels = np.minimum(levels * np.exp(rng.uniform(-0.03, 0.03, n_levels)), high_kN)
    return np.round(levels, 2)


def population_training_data(config: BoltConfig, world: PopulationWorld,
                             rng: np.random.Generator, *, n_bolts: int = 5, n_levels: int = 16,
                             n_modes: int = MAX_MODES, labels=None, return_bolts: bool = False):
    """SYNTHETIC training data: ``n_bolts`` bolts of the world, each tightened through levels.

    Parameters
    ----------
    config : BoltConfig
        The type's nominal config (the world's centre).
    world : PopulationWorld
        How bolts differ, and the tap scatter.
    rng : numpy.random.Generator
        Source of the bolts, the levels and the scatter.
    n_bolts : int
        Bolts (``test`` labels ``"1"``..).
    n_levels : int
        Tension levels per bolt, 0.5-40 kN.
    n_modes : int
        Modes per row (<= 3).
    labels : sequence of str, optional
        Bolt labels (default ``"1"``, ``"2"``...).
    return_bolts : bool
        Also return the drawn bolt configs.

    Returns
    -------
    TrainingData, or (TrainingData, list of BoltConfig)
    """
    labels = list(labels) if labels is not None else [str(b + 1) for b in range(n_bolts)]
    cols = {c: [] for c in ["tension_N"] + [frequency_column(k) for k in range(1, n_modes + 1)]
            + [damping_column(k) for k in range(1, n_modes + 1)]}
    tests, bolts = [], []
    for label in labels:
        bolt = draw_bolt(config, world, rng)
        bolts.append(bolt)
        t_kN = tension_levels_kN(n_levels, rng=rng)
        modes = BoltModel(bolt).modes(t_kN * N_PER_KN, n_modes=n_modes)
        cols["tension_N"].append(t_kN * N_PER_KN)
        for k in range(1, n_modes + 1):
            cols[frequency_column(k)].append(modes.frequency_hz[k - 1] * np.exp(
                rng.normal(0, world.frequency_tap_std, t_kN.size)))
            cols[damping_column(k)].append(modes.damping_ratio[k - 1] * np.exp(
                rng.normal(0, world.damping_tap_std, t_kN.size)))
        tests += [label] * t_kN.size
    arrays = {k: np.concatenate(v) for k, v in cols.items()}
    data = TrainingData.from_arrays(arrays.pop("tension_N"), arrays.pop("frequency_hz"),
                                    arrays.pop("damping_ratio"), test=tests, **arrays)
    return (data, bolts) if return_bolts else data
