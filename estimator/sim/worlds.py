"""Validation worlds: SYNTHETIC bolt populations made under structures the estimator does
not assume, with the project's own beam solver, and their world-optimal estimators.

Everything here is SYNTHETIC and seeded by the caller's ``rng``.

A :class:`World` draws bolts of one type: each bolt is a variant of the base config
(:class:`~estimator.model.config.BoltConfig`) whose E, rho, l, d, c1..c4 and damping
coefficients are multiplied by lognormal factors (Student-t in the log for heavy tails), plus,
optionally, structures the physics does not make (an extra per-bolt offset of ln f_2, ln f_3)
and tap-to-tap jitter. The bolts' observables ``(ln f_1, ln f_2, ln f_3, ln zeta_1)`` come
from :meth:`estimator.model.bolt.BoltModel.modes` (the beam solver itself, no surrogate).

World-optimal estimator (docs/assumptions.md#population-validation): Monte Carlo over many
bolts of the world (400 in the benchmark). At each tension of a grid, the mean and covariance
of the observables over the bolts, plus the tap jitter and the identification noise, give a
Gaussian; the grid posterior under it, with all observables or with mode 1's (ln f_1,
ln zeta_1) only, is the all-mode or mode-1 optimum (:class:`WorldGaussian`).

The estimator under test is calibrated on a few (5) training bolts of the world, 16 levels
and 3 modes each (:func:`calibrate_on`: ``calibration.calibrate_population``, the
hierarchical fit the shipped configs use; the labelled stand-in :func:`standin_population`
on request), then estimates new bolts (:func:`evaluate_world`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from estimator.constants import MAD_TO_STD, N_PER_KN

__all__ = [
    "World",
    "WORLDS",
    "WorldBolts",
    "WorldGaussian",
    "WorldResult",
    "draw_bolts",
    "world_gaussian",
    "standin_population",
    "oracle_population",
    "calibrate_on",
    "measurements_of",
    "evaluate_world",
    "OBSERVABLES",
    "TENSION_GRID_KN",
    "TRAINING_LEVELS_KN",
]

logger = logging.getLogger(__name__)

#: Observables of a world bolt, in this order (log units).
OBSERVABLES = ("ln_f1", "ln_f2", "ln_f3", "ln_zeta1")
#: Tension grid of the Monte Carlo and of the populations, kN (denser where f1 is steep).
TENSION_GRID_KN = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0, 12.5, 15.0, 18.0,
                   21.0, 24.0, 27.0, 30.0, 33.0, 36.0, 39.0, 42.0, 45.0)
#: Training levels, kN: those of the shipped training sets (16 levels, 0.5-40 kN, geometric).
TRAINING_LEVELS_KN = tuple(float(v) for v in np.geomspace(0.5, 40.0, 16).round(4))
_BASE_SD = {"youngs_modulus_pa": 0.01, "density_kg_m3": 0.01, "length_m": 0.005,
            "diameter_m": 0.003, "c1": 0.10, "c2": 0.10, "c3": 0.10, "c4": 0.05,
            "cbar_u": 0.10, "cbar_theta": 0.10, "d_e": 0.10}


@dataclass(frozen=True)
class World:
    """A SYNTHETIC bolt-to-bolt structure.

    Attributes
    ----------
    name, description : str
    log_sd : dict of str to float
        Per-bolt std of ln(parameter) for the config's E, rho, l, d (``youngs_modulus_pa``,
        ``density_kg_m3``, ``length_m``, ``diameter_m``) and boundary/damping coefficients.
    tail_dof : dict of str to float
        Parameters whose log factor is Student-t with this many dof (scaled to ``log_sd``).
    mode_offset_sd : (float, float, float)
        Extra per-bolt std of ln f_1, ln f_2, ln f_3 that no parameter explains.
    tap_std : (float, float)
        Tap-to-tap std of ln f and ln zeta.
    frequency_std_hz, damping_rel_std : float
        Identification stds of the synthetic measurements (Hz; relative).
    common_mode : bool
        True when most of the spread is common to all modes (the 0.6 x mode-1 goal applies).
    training_outliers : bool
        The training data get outliers (one damping ratio x 200, one f_2 x 1.05).
    """

    name: str
    description: str
    log_sd: dict = field(default_factory=dict)
    tail_dof: dict = field(default_factory=dict)
    mode_offset_sd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tap_std: tuple[float, float] = (2e-4, 0.05)
    frequency_std_hz: float = 0.05
    damping_rel_std: float = 0.05
    common_mode: bool = False
    training_outliers: bool = False


def _scaled(factor, **extra):
    """The base parameter spread times ``factor``, with overrides."""
    out = {k: factor * v for k, v in _BASE_SD.items()}
    out.update(extra)
    return out


#: The validation worlds (none of them is the likelihood's own structure).
WORLDS = {
    "common_mode": World(
        "common_mode", "density varies 2 % per bolt: every frequency scales by the same "
        "factor (1 %); damping 10 %", log_sd={"density_kg_m3": 0.02, "cbar_u": 0.1,
                                              "d_e": 0.1}, common_mode=True),
    "parameters_small": World(
        "parameters_small", "E, rho 1 %, l 0.5 %, d 0.3 %, c1..c3 10 %, c4 5 %, damping 10 %",
        log_sd=_scaled(1.0), common_mode=True),
    "parameters_large": World(
        "parameters_large", "the same parameters, three times the spread",
        log_sd=_scaled(3.0), common_mode=True),
    "boundary": World(
        "boundary", "boundary-dominated: c1..c4 40 %, E, rho 0.3 %",
        log_sd={"youngs_modulus_pa": 0.003, "density_kg_m3": 0.003, "c1": 0.4, "c2": 0.4,
                "c3": 0.4, "c4": 0.4, "cbar_u": 0.1, "d_e": 0.1}),
    "higher_mode_offsets": World(
        "higher_mode_offsets", "parameters_small plus per-bolt offsets of ln f2 (0.3 %) and "
        "ln f3 (0.6 %) that no parameter explains", log_sd=_scaled(1.0),
        mode_offset_sd=(0.0, 0.003, 0.006)),
    "heavy_damping": World(
        "heavy_damping", "parameters_small with Student-t(2) damping coefficients (scale "
        "30 %)", log_sd=_scaled(1.0, cbar_u=0.3, cbar_theta=0.3, d_e=0.3),
        tail_dof={"cbar_u": 2.0, "cbar_theta": 2.0, "d_e": 2.0}, common_mode=True),
    "training_outliers": World(
        "training_outliers", "parameters_small; the training data hold a damping ratio x 200 "
        "and an f2 x 1.05", log_sd=_scaled(1.0), common_mode=True, training_outliers=True),
}


@dataclass
class WorldBolts:
    """Bolts drawn from a world.

    Attributes
    ----------
    configs : list of BoltConfig
        One variant of the base config per bolt.
    mode_offsets : numpy.ndarray, shape (n_bolts, 3)
        Extra ln f offsets of each bolt (the non-physical structure).
    """

    configs: list
    mode_offsets: np.ndarray

    def __len__(self) -> int:
        """Number of bolts drawn."""
        return len(self.configs)

    def observables(self, i: int, tension_N) -> np.ndarray:
        """True observables of one bolt at the given tensions, from the beam solver.

        Parameters
        ----------
        i : int
            Index of the bolt (0 .. len - 1).
        tension_N : float or array_like
            Tensions (N).

        Returns
        -------
        numpy.ndarray, shape (n, 4)
            ``(ln f1, ln f2, ln f3, ln zeta1)`` per tension, f in Hz (with the bolt's
            ``mode_offsets`` added), zeta dimensionless.
        """
        from estimator.model.bolt import BoltModel

        t = np.atleast_1d(np.asarray(tension_N, dtype=float))
        modes = BoltModel(self.configs[i]).modes(t, 3)
        out = np.empty((t.size, 4))
        out[:, :3] = np.log(modes.frequency_hz.T) + self.mode_offsets[i]
        out[:, 3] = np.log(modes.damping_ratio[0])
        return out


def draw_bolts(world: World, base, n: int, rng) -> WorldBolts:
    """Draw ``n`` SYNTHETIC bolts of ``world`` about the base config.

    Parameters
    ----------
    world : World
    base : BoltConfig
        The bolt type's nominal config.
    n : int
        Number of bolts.
    rng : numpy.random.Generator

    Returns
    -------
    WorldBolts
    """
    configs = []
    for _ in range(n):
        factor = {}
        for name, sd in world.log_sd.items():
            dof = world.tail_dof.get(name)
            e = rng.standard_t(dof) if dof else rng.standard_normal()
            factor[name] = math.exp(sd * e)
        configs.append(base.scaled(factor))
    offsets = rng.standard_normal((n, 3)) * np.asarray(world.mode_offset_sd)
    return WorldBolts(configs, offsets)


def _nominal(base, tension_N) -> np.ndarray:
    """Observables of the base config (the type's nominal curve), shape (n, 4)."""
    return WorldBolts([base], np.zeros((1, 3))).observables(0, tension_N)


@dataclass
class WorldGaussian:
    """The world-optimal Gaussian over the observables at each tension (Monte Carlo).

    Attributes
    ----------
    tension_N : numpy.ndarray
        Tension grid, N.
    mean_offset : numpy.ndarray, shape (m, 4)
        Mean of the bolts' observables minus the nominal curve at each grid tension.
    cov : numpy.ndarray, shape (m, 4, 4)
        Covariance of the bolts' observables at each grid tension, plus the tap jitter.
    base : BoltConfig
    n_bolts : int
    """

    tension_N: np.ndarray
    mean_offset: np.ndarray
    cov: np.ndarray
    base: object
    n_bolts: int
    _grid: tuple = field(default=None, repr=False)

    def _on_grid(self, n_grid: int = 1201):
        """Mean and covariance interpolated to a dense posterior grid (cached)."""
        if self._grid is None or self._grid[0].size != n_grid:
            lo, hi = self.base.tension_range_N
            t = np.linspace(lo, hi, n_grid)
            t[0] = max(t[0], 1e-3 * hi)
            from estimator.model.bolt import BoltModel

            sur = BoltModel(self.base).surrogate()
            f, z = sur.evaluate(t)
            nominal = np.column_stack([np.log(np.asarray(f)[:3].T), np.log(np.asarray(z)[0])])
            mean = nominal + np.column_stack([np.interp(t, self.tension_N, self.mean_offset[:, j])
                                              for j in range(4)])
            cov = np.stack([np.interp(t, self.tension_N, self.cov[:, i, j])
                            for i in range(4) for j in range(4)], axis=1).reshape(-1, 4, 4)
            self._grid = (t, mean, cov)
        return self._grid

    def posterior(self, z, meas_var, axes=(0, 1, 2, 3)) -> tuple[float, float, float]:
        """World-optimal grid posterior of one tap.

        Parameters
        ----------
        z : array_like, shape (4,)
            Measured observables (log units).
        meas_var : array_like, shape (4,)
            Identification variances (log units squared).
        axes : sequence of int
            Observables used (``(0, 3)``: mode 1 only).

        Returns
        -------
        (median_N, ci90_low_N, ci90_high_N)
        """
        t, mean, cov = self._on_grid()
        ax = np.asarray(axes)
        e = np.asarray(z, dtype=float)[ax][None] - mean[:, ax]
        s = cov[:, ax][:, :, ax] + np.diag(np.asarray(meas_var, dtype=float)[ax])[None]
        prec = np.linalg.inv(s)
        logdet = np.linalg.slogdet(s)[1]
        lp = -0.5 * (np.einsum("ni,nij,nj->n", e, prec, e) + logdet)
        w = np.exp(lp - lp.max())
        cdf = np.cumsum(w)
        cdf /= cdf[-1]
        med, lo, hi = np.interp([0.5, 0.05, 0.95], cdf, t)
        return float(med), float(lo), float(hi)


def world_gaussian(world: World, base, *, rng, n_bolts: int = 400, progress=None
                   ) -> WorldGaussian:
    """Monte Carlo of the world's bolts: the world-optimal Gaussian at each grid tension.

    Parameters
    ----------
    world : World
    base : BoltConfig
    rng : numpy.random.Generator
    n_bolts : int
        Bolts in the Monte Carlo (400 in the benchmark).
    progress : callable, optional
        ``progress(iterable, total)`` wrapper.

    Returns
    -------
    WorldGaussian
    """
    t = np.asarray(TENSION_GRID_KN) * N_PER_KN
    bolts = draw_bolts(world, base, n_bolts, rng)
    items = range(n_bolts) if progress is None else progress(range(n_bolts), n_bolts)
    obs = np.stack([bolts.observables(i, t) for i in items])  # (n_bolts, m, 4)
    nominal = _nominal(base, t)
    offset = obs.mean(axis=0) - nominal
    dev = obs - obs.mean(axis=0)
    cov = np.einsum("bmi,bmj->mij", dev, dev) / (n_bolts - 1)
    tap = np.array([world.tap_std[0]] * 3 + [world.tap_std[1]]) ** 2
    return WorldGaussian(t, offset, cov + np.diag(tap)[None], base, n_bolts)


def measurements_of(world: World, z_true, rng, *, damping_factor: float = 1.0):
    """SYNTHETIC identified modes of one tap with true observables ``z_true``.

    Parameters
    ----------
    world : World
    z_true : array_like, shape (4,)
        The bolt's observables at the tap's tension (log units).
    rng : numpy.random.Generator
    damping_factor : float
        Multiplies the measured damping ratio (5: a recording no tension explains).

    Returns
    -------
    measurements : list of ModalMeasurement
        Modes 1, 2, 3 (damping on mode 1).
    z : numpy.ndarray, shape (4,)
        The measured observables (log units).
    meas_var : numpy.ndarray, shape (4,)
        Their identification variances (log units squared).
    """
    from estimator.inference.likelihood import ModalMeasurement

    z_true = np.asarray(z_true, dtype=float)
    jitter = rng.standard_normal(4) * np.array([world.tap_std[0]] * 3 + [world.tap_std[1]])
    f = np.exp(z_true[:3] + jitter[:3]) + world.frequency_std_hz * rng.standard_normal(3)
    zeta = (math.exp(z_true[3] + jitter[3] + world.damping_rel_std * rng.standard_normal())
            * damping_factor)
    meas = [ModalMeasurement(mode=k + 1, frequency_hz=float(f[k]),
                             frequency_std_hz=world.frequency_std_hz,
                             damping_ratio=zeta if k == 0 else None,
                             damping_ratio_std=world.damping_rel_std * zeta if k == 0 else None)
            for k in range(3)]
    z = np.append(np.log(f), math.log(zeta))
    var = np.append((world.frequency_std_hz / f) ** 2, world.damping_rel_std ** 2)
    return meas, z, var


def _training_taps(world: World, bolts: WorldBolts, rng, levels_kN):
    """SYNTHETIC training taps: every bolt at every level; observables (n_b, n_l, 4)."""
    t = np.asarray(levels_kN, dtype=float) * N_PER_KN
    out = np.empty((len(bolts), t.size, 4))
    for i in range(len(bolts)):
        true = bolts.observables(i, t)
        for j in range(t.size):
            out[i, j] = measurements_of(world, true[j], rng)[1]
    if world.training_outliers:
        out[0, t.size // 2, 3] += math.log(200.0)  # a damping ratio x 200
        out[1, t.size // 3, 1] += math.log(1.05)  # an f2 x 1.05
    return t, out


def standin_population(base, tension_N, taps):
    """STAND-IN population from a few training bolts (before ``calibrate_population``).

    The second moment of the bolts' observables about the nominal curve at each training
    level, after dropping cells beyond 5 robust sigma (MAD about the level's median),
    inflated by n / (n - d + 1) (small-sample predictive); ``mean_cov`` = between /
    n_bolts. Labelled ``method = "STAND-IN ..."``.

    Parameters
    ----------
    base : BoltConfig
        The type's nominal config (its model is the mean curve).
    tension_N : array_like, shape (m,)
        Training levels, N (ascending, m >= 8).
    taps : array_like, shape (n_bolts, m, 4)
        Measured observables (log units).

    Returns
    -------
    Population
    """
    from estimator.model.config import Population

    t = np.asarray(tension_N, dtype=float)
    r = np.asarray(taps, dtype=float) - _nominal(base, t)[None]
    med = np.median(r, axis=0, keepdims=True)
    scale = MAD_TO_STD * np.median(np.abs(r - med), axis=(0, 1), keepdims=True)
    r = np.where(np.abs(r - med) > 5.0 * np.maximum(scale, 1e-12), np.nan, r)
    n = r.shape[0]
    between = np.empty((t.size, 4, 4))
    for m in range(t.size):
        x = r[:, m]
        ok = np.isfinite(x)
        xx = np.where(ok, x, 0.0)
        counts = ok.T.astype(float) @ ok.astype(float)
        between[m] = (xx.T @ xx) / np.maximum(counts, 1.0)
    # Make it positive semi-definite (pairwise-complete moments need not be).
    w, v = np.linalg.eigh(between)
    between = np.einsum("mij,mj,mkj->mik", v, np.maximum(w, 0.0), v)
    # A few bolts underestimate the small directions of the covariance, the very ones mode
    # ratios rely on: inflate by the inverse-Wishart predictive factor n / (n - d + 1).
    d = between.shape[1]
    between = between * (n / max(n - d + 1, 1))
    return Population(n_bolts=n, modes=(1, 2, 3), observables=OBSERVABLES,
                      tension_kN=t / N_PER_KN, between_bolt_cov=between,
                      mean_cov=between / n, tap_std=np.full(4, 1e-4), method=(
                          f"STAND-IN: second moment of {n} SYNTHETIC training bolts about the "
                          "nominal curve, robust 5-sigma cell filter, x n/(n-d+1)"))


def oracle_population(optimum: WorldGaussian, world: World):
    """Population of the world-optimal Gaussian itself (Monte Carlo, the oracle reference).

    The between-bolt covariance is the Monte Carlo covariance without the tap jitter, plus
    the outer product of the Monte Carlo mean's offset from the nominal curve (the
    estimator's mean curve is the nominal model); ``mean_cov`` is zero.

    Parameters
    ----------
    optimum : WorldGaussian
    world : World

    Returns
    -------
    Population
    """
    from estimator.model.config import Population

    tap = np.array([world.tap_std[0]] * 3 + [world.tap_std[1]])
    off = optimum.mean_offset
    between = optimum.cov - np.diag(tap ** 2)[None] + np.einsum("mi,mj->mij", off, off)
    return Population(n_bolts=optimum.n_bolts, modes=(1, 2, 3), observables=OBSERVABLES,
                      tension_kN=optimum.tension_N / N_PER_KN, between_bolt_cov=between,
                      mean_cov=np.zeros_like(between), tap_std=tap,
                      method=f"ORACLE: Monte Carlo of {optimum.n_bolts} SYNTHETIC world bolts")


def calibrate_on(world: World, base, bolts: WorldBolts, rng, *, levels_kN=TRAINING_LEVELS_KN,
                 use_calibration: bool = True, cross_validate: bool = False):
    """Calibrate the estimator on the world's training bolts.

    Parameters
    ----------
    world : World
    base : BoltConfig
        Nominal config (with its ``calibration`` section for ``calibrate_population``).
    bolts : WorldBolts
        The training bolts (5 in the validation).
    rng : numpy.random.Generator
    levels_kN : sequence of float
        Training tension levels, kN (default: the shipped training sets' 16 levels).
    use_calibration : bool
        ``calibration.calibrate_population`` (the hierarchical fit the shipped configs use)
        on modes 1-3 and mode-1 damping; False: the labelled :func:`standin_population`.
    cross_validate : bool
        Also cross-validate the calibration (``calibrate-bolt --cross-validate``: its
        ``higher_modes_from_kN`` gate goes into the population; a fixed seed of its own, so
        that the training stream is the same with or without it).

    Returns
    -------
    (BoltModel, str, object)
        The calibrated bolt (carrying its population), the method used
        (``"calibrate_population"`` or ``"stand-in"``) and the
        :class:`~calibration.population.PopulationCalibration` (None for the stand-in).
    """
    from estimator.model.bolt import BoltModel

    t, taps = _training_taps(world, bolts, rng, levels_kN)
    if use_calibration:
        from calibration.data import TrainingData
        from calibration.population import calibrate_population

        n_b, n_l, _ = taps.shape
        data = TrainingData.from_arrays(
            np.tile(t, n_b), np.exp(taps[:, :, :3].reshape(-1, 3)),
            np.column_stack([np.exp(taps[:, :, 3].ravel()), np.full((n_b * n_l, 2), np.nan)]),
            test=np.repeat([f"bolt{i}" for i in range(n_b)], n_l))
        cal = calibrate_population(base, data, rng=rng)
        config = cal.config
        if cross_validate:
            from calibration.cross_validation import cross_validate as run_cv

            config = run_cv(base, data, rng=np.random.default_rng(1)).apply(config)
        return BoltModel(config), "calibrate_population", cal
    pop = standin_population(base, t, taps)
    return BoltModel(base, population=pop), "stand-in", None


@dataclass
class WorldResult:
    """Scores of the estimator in one world (tensions in N).

    Attributes
    ----------
    truth_N : numpy.ndarray
    ours, ours_mode1, optimum, optimum_mode1 : numpy.ndarray, shape (n, 3)
        (median, ci90 low, ci90 high) of the estimator (default, all calibrated modes), the
        estimator on mode 1 only (``--lowest-mode-only``), and the two world optima.
    inconsistent : numpy.ndarray of bool
        Model check status of the default estimate on valid taps.
    flagged_damping5 : numpy.ndarray of bool
        Model check of the same taps with the damping ratio x 5.
    method : str
        How the estimator was calibrated.
    bolt : numpy.ndarray of int
        Test bolt of each tap (taps of one bolt share its offset: the coverage's standard
        error is clustered by bolt).
    calibration : object
        The :class:`~calibration.population.PopulationCalibration`, when one was made.
    world_optimum : WorldGaussian
        The world-optimal Gaussian used (reusable through ``evaluate_world(optimum=...)``).
    """

    world: str
    truth_N: np.ndarray
    ours: np.ndarray
    ours_mode1: np.ndarray
    optimum: np.ndarray
    optimum_mode1: np.ndarray
    inconsistent: np.ndarray
    flagged_damping5: np.ndarray
    method: str
    common_mode: bool = False
    bolt: np.ndarray = None
    calibration: object = field(default=None, repr=False)
    world_optimum: object = field(default=None, repr=False)

    @staticmethod
    def _rmse(est, truth):
        """Root-mean-square error (N) of the medians ``est[:, 0]`` against ``truth`` (N)."""
        return float(np.sqrt(np.mean((est[:, 0] - truth) ** 2)))

    def _cluster_se(self, hit) -> float:
        """Standard error of a mean over taps, clustered by test bolt (taps of one bolt are
        not independent: they share its offset); the binomial SE without bolt labels."""
        hit = np.asarray(hit, dtype=float)
        if self.bolt is None:
            return float(np.sqrt(hit.mean() * (1 - hit.mean()) / hit.size))
        ids = np.unique(self.bolt)
        if ids.size < 2:
            return math.nan
        dev = np.array([np.sum(hit[self.bolt == b] - hit.mean()) for b in ids])
        # Cluster-robust (sandwich) variance of the mean, small-sample factor G / (G - 1).
        return float(np.sqrt(ids.size / (ids.size - 1) * np.sum(dev ** 2)) / hit.size)

    def summary(self) -> dict:
        """Coverage, RMSE and ratios of the estimator against the world optima.

        Returns
        -------
        dict
            ``world``, ``taps``, ``method``; ``coverage90`` (share of taps whose 90 %
            interval holds the truth), its clustered standard error ``coverage90_se``,
            ``coverage90_opt``, ``coverage90_mode1``; ``rmse_kN``, ``rmse_mode1_kN``,
            ``rmse_opt_all_kN``, ``rmse_opt_mode1_kN`` (kN); the dimensionless ratios
            ``ratio_opt_all``, ``ratio_opt_mode1``, ``ratio_own_mode1``,
            ``width_ratio_opt_all``; ``false_alarms`` and ``damping5_flagged`` (shares of
            taps) and ``common_mode``.
        """
        t = self.truth_N
        cover = float(np.mean((self.ours[:, 1] <= t) & (t <= self.ours[:, 2])))
        cover1 = float(np.mean((self.ours_mode1[:, 1] <= t) & (t <= self.ours_mode1[:, 2])))
        r, r1 = self._rmse(self.ours, t), self._rmse(self.ours_mode1, t)
        ro, ro1 = self._rmse(self.optimum, t), self._rmse(self.optimum_mode1, t)
        width = float(np.mean(self.ours[:, 2] - self.ours[:, 1]))
        width_opt = float(np.mean(self.optimum[:, 2] - self.optimum[:, 1]))
        inside = (self.ours[:, 1] <= t) & (t <= self.ours[:, 2])
        inside_opt = (self.optimum[:, 1] <= t) & (t <= self.optimum[:, 2])
        return {"world": self.world, "taps": int(t.size), "method": self.method,
                "coverage90": cover, "coverage90_se": self._cluster_se(inside),
                "coverage90_opt": float(np.mean(inside_opt)),
                "coverage90_mode1": cover1,
                "rmse_kN": r / N_PER_KN, "rmse_mode1_kN": r1 / N_PER_KN,
                "rmse_opt_all_kN": ro / N_PER_KN, "rmse_opt_mode1_kN": ro1 / N_PER_KN,
                "ratio_opt_all": r / ro, "ratio_opt_mode1": r / ro1,
                "ratio_own_mode1": r / r1, "width_ratio_opt_all": width / width_opt,
                "false_alarms": float(np.mean(self.inconsistent)),
                "damping5_flagged": float(np.mean(self.flagged_damping5)),
                "common_mode": self.common_mode}


def evaluate_world(world: World, base, *, rng, n_mc: int = 400, n_train: int = 5,
                   n_test: int = 12, taps_per_bolt: int = 6, tension_kN=(2.0, 43.0),
                   use_calibration: bool = True, oracle: bool = False, optimum=None,
                   levels_kN=TRAINING_LEVELS_KN, progress=None,
                   cross_validate: bool = False) -> WorldResult:
    """Calibrate on ``n_train`` bolts of the world and score estimates on new bolts.

    ``rng`` is split into three streams (Monte Carlo, training, test): for one ``rng`` seed
    the calibrated and the oracle estimator see the same test bolts and taps (paired).

    Parameters
    ----------
    world : World
    base : BoltConfig
        The bolt type's nominal config.
    rng : numpy.random.Generator
    n_mc : int
        Monte Carlo bolts of the world-optimal Gaussian.
    n_train, n_test : int
        Training bolts, and new bolts to estimate.
    taps_per_bolt : int
        Taps of each new bolt, at tensions uniform on ``tension_kN``.
    tension_kN : (float, float)
        Range of the test tensions, kN.
    use_calibration : bool
        See :func:`calibrate_on`.
    oracle : bool
        Give the estimator the world's own Monte Carlo population instead
        (:func:`oracle_population`): the likelihood's efficiency alone.
    optimum : WorldGaussian, optional
        The world-optimal Gaussian of an earlier call with the same ``rng`` seed and
        ``n_mc`` (``WorldResult.world_optimum``): skips the Monte Carlo.
    levels_kN : sequence of float
        Training levels, kN (see :func:`calibrate_on`).
    progress : callable, optional
        ``progress(iterable, total)`` wrapper over the test bolts.
    cross_validate : bool
        Cross-validate the calibration and score the default through its higher-mode gate,
        as the signal pipeline applies it (:func:`calibrate_on`,
        :func:`estimator.sim.bolt_sequences.gated_measurements`).

    Returns
    -------
    WorldResult
    """
    from estimator.inference.inversion import grid_posterior
    from estimator.sim.bolt_sequences import gated_measurements

    mc_rng, train_rng, test_rng = rng.spawn(3)
    if optimum is None:
        optimum = world_gaussian(world, base, rng=mc_rng, n_bolts=n_mc)
    cal = None
    if oracle:
        from estimator.model.bolt import BoltModel

        bolt, method = BoltModel(base, population=oracle_population(optimum, world)), "oracle"
    else:
        bolt, method, cal = calibrate_on(world, base, draw_bolts(world, base, n_train,
                                                                 train_rng),
                                         train_rng, levels_kN=levels_kN,
                                         use_calibration=use_calibration,
                                         cross_validate=cross_validate)
    rng = test_rng
    test = draw_bolts(world, base, n_test, rng)
    rows = {k: [] for k in ("truth", "ours", "one", "opt", "opt1", "bad", "d5", "bolt")}
    items = range(n_test) if progress is None else progress(range(n_test), n_test)

    def summary(p):
        """(median, ci90 low, ci90 high) of a posterior, N."""
        return (p.median_N, p.ci90_N[0], p.ci90_N[1])

    for i in items:
        truth = rng.uniform(*tension_kN, taps_per_bolt) * N_PER_KN
        z_true = test.observables(i, truth)
        for j in range(taps_per_bolt):
            meas, z, var = measurements_of(world, z_true[j], rng)
            used = gated_measurements(bolt, meas) if cross_validate else meas
            post = grid_posterior(bolt, used, n_samples=200)
            rows["truth"].append(truth[j])
            rows["bolt"].append(i)
            rows["ours"].append(summary(post))
            rows["one"].append(summary(grid_posterior(bolt, meas[:1], n_samples=200)))
            rows["opt"].append(optimum.posterior(z, var))
            rows["opt1"].append(optimum.posterior(z, var, axes=(0, 3)))
            rows["bad"].append(post.model_check["status"] != "ok")
            meas5, _, _ = measurements_of(world, z_true[j], rng, damping_factor=5.0)
            if cross_validate:
                meas5 = gated_measurements(bolt, meas5)
            check5 = grid_posterior(bolt, meas5, n_samples=200).model_check
            rows["d5"].append(check5["status"] != "ok")
    arr = {k: np.asarray(v) for k, v in rows.items()}
    out = WorldResult(world.name, arr["truth"], arr["ours"], arr["one"], arr["opt"],
                      arr["opt1"], arr["bad"], arr["d5"], method, world.common_mode,
                      bolt=arr["bolt"], calibration=cal)
    out.world_optimum = optimum
    return out
