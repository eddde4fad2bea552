"""Leave-bolts-out cross-validation of a population calibration: is the all-mode tension honest?

Why
---
A population fitted on a few bolts describes those bolts better than the next one: the
random-effect stds and the type's curves adapt to the sample. In-sample checks then look
honest where a new bolt is not. Measured on the shipped M12x260 training set
(docs/population.md, "Session 6"):

- new physical bolts at 1 kN hold 7.6x the predicted variance per observable;
- the training bolts, each against the fit of the other four, only 1.5x;
- yet the TENSION of those held-out bolts from modes 1-3 is covered 56 % of the time below
  1.2 kN, against 94 % from mode 1 alone.

So the tension itself is the sensitive check.

What it does
------------
The bolts (``test`` labels) are split into at most ``max_folds`` folds. For each fold the type
is recalibrated on the other bolts (:func:`calibration.population.calibrate_population`, same
loss and outlier setting), and every held-out row is inverted on its own
(:func:`estimator.inference.inversion.grid_posterior`) twice: with every mode the row has and
the fold's calibration covers, and with mode 1 alone (both with the mode-1 damping). In tension
bands of the training range the result gives, for each observable set:

- the 90 % coverage;
- the mean z^2 of the posterior median, ``((median - N) / std)^2`` (1 when honest).

A band **fails** when its all-mode z^2 exceeds the larger of two values: mode 1's, and the
99 % point of a chi-square per degree of freedom for the band's count; or when its all-mode
90 % intervals miss more held-out rows than a binomial(rows, 0.1) allows at the 10 % level
(``BAND_COVERAGE_P``) while mode 1's do not. The higher modes are
**validated from** the upper edge of the run of failing bands that starts at the lowest band
(``None`` when the lowest band passes): a low-tension cutoff, where the known mechanism acts
(the boundary, nonlinear and weakly identified by few bolts). Failing bands above a passing
one are reported, not gated: folds of one bolt fewer can be pessimistic. In the
``higher_mode_offsets`` world the 4-bolt folds covered the all-mode tension 60-70 % above
6.9 kN where the 5-bolt fit covers 99 %, and gating there cost 3.4x the RMSE
(benchmarks/bench_worlds.py --cross-validate). A band where mode 1 itself exceeds that limit is
*inconclusive* and does not fail: the fits without a fold are then poor for every observable
set (on one M12x140 training draw a fold's fit gave mode-1 z^2 2.9-3.9 above 6.9 kN, and
gating there would have cost the tracked RMSE 1.6 -> 6.4 kN); the report says so.

The figures are conservative for the full calibration: each fold's fit has fewer bolts.

``calibrate-bolt --cross-validate`` stores the verdict as the population's
``higher_modes_from_kN``. The signal pipeline (:func:`estimator.app.pipeline.estimate_signal`)
then leaves the higher modes out unless the mode-1 posterior's 90 % interval lies above it
(:func:`estimator.inference.likelihood.higher_modes_join`), and the result carries the
flag ``modes_not_validated``. Forced higher modes (``EstimateOptions(force_higher_modes=True)``)
still join.

What it cannot see: a direction in which the training bolts happen to agree more than the
population does. The shipped M12x260 set, recalibrated, passes the 2.85-6.88 kN band (held-out
bolts 100 % covered), while new bolts at 5 kN are covered 73-80 % (docs/population.md).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from estimator.constants import N_PER_KN
from estimator.exceptions import CalibrationError

__all__ = ["CrossValidation", "cross_validate", "check_bolts", "MAX_FOLDS", "N_BANDS",
           "BAND_QUANTILE", "BAND_COVERAGE_P"]

logger = logging.getLogger(__name__)

#: Folds of the bolts (each bolt in one; fewer when there are fewer bolts).
MAX_FOLDS = 5
#: Geometric tension bands over the training range.
N_BANDS = 5
#: Identification std given to a held-out training cell (Hz; relative for the damping). The
#: calibration's tap std holds the cells' scatter; this only keeps the measurement valid.
FREQUENCY_STD_HZ, DAMPING_REL_STD = 0.05, 0.05
#: Upper tail probability of the band test (chi-square per degree of freedom).
BAND_QUANTILE = 0.99
#: Level of the band's coverage test: the all-mode 90 % intervals miss more held-out rows
#: than a binomial(rows, 0.1) gives with this probability, while mode 1's do not.
BAND_COVERAGE_P = 0.10


@dataclass
class CrossValidation:
    """Leave-bolts-out honesty of the all-mode and mode-1 tension (see the module docstring).

    Attributes
    ----------
    band_edges_kN : ndarray, shape (n_bands + 1,)
        Tension band edges, kN.
    count : ndarray of int, shape (n_bands,)
        Held-out rows per band.
    coverage_all, coverage_mode1 : ndarray, shape (n_bands,)
        90 % coverage of the all-mode and mode-1 tension per band (fraction; NaN: no rows).
    z2_all, z2_mode1 : ndarray, shape (n_bands,)
        Mean squared standardized error of the posterior median per band (dimensionless).
    z2_limit : ndarray, shape (n_bands,)
        The band test's limit: the ``BAND_QUANTILE`` point of chi-square(n) / n.
    higher_modes_from_kN : float or None
        The low-tension cutoff (kN): the upper edge of the run of failing bands that starts
        at the lowest band; None when the lowest band passes.
    folds : int
        Number of folds (recalibrations).
    modes : list of int
        Modes of the full calibration.
    elapsed_s : float
        Wall time, s.
    notes : list of str
        Plain-language findings.
    rows : pandas.DataFrame or None
        One line per held-out row: ``tension_kN``, ``fold``, ``z_all_modes``, ``z_mode1``
        (standardized error of the posterior median; NaN where not inverted) and
        ``std_all_modes_kN``, ``std_mode1_kN`` (posterior stds, kN).
    """

    band_edges_kN: np.ndarray
    count: np.ndarray
    coverage_all: np.ndarray
    coverage_mode1: np.ndarray
    z2_all: np.ndarray
    z2_mode1: np.ndarray
    z2_limit: np.ndarray
    higher_modes_from_kN: float | None
    folds: int
    modes: list
    elapsed_s: float
    notes: list = field(default_factory=list)
    rows: object = None

    def inconclusive(self) -> np.ndarray:
        """Bands where mode 1 itself fails the chi-square limit (bool array): the fold fits
        are then poor for every observable set, and the band cannot judge the higher
        modes."""
        return np.nan_to_num(self.z2_mode1, nan=0.0) > self.z2_limit

    def short_coverage(self, coverage) -> np.ndarray:
        """Bands where the 90 % intervals of ``coverage`` (fractions per band) miss more rows
        than binomial(rows, 0.1) gives with probability ``BAND_COVERAGE_P`` (bool array)."""
        misses = np.rint((1.0 - np.nan_to_num(coverage, nan=1.0)) * self.count)
        p = stats.binom.sf(misses - 1, np.maximum(self.count, 1), 0.1)
        return (self.count > 0) & (p < BAND_COVERAGE_P)

    def passed(self) -> np.ndarray:
        """Whether the all-mode tension passes the band test in each band (bool array).

        A band fails when mode 1 passes the chi-square limit and the all-mode tension is
        less honest than mode 1's by either measure: its mean z^2 exceeds both the limit
        and mode 1's, or its 90 % intervals miss too many rows (``short_coverage``) where
        mode 1's do not. Why the second: z^2 is dominated by a few large errors, coverage
        counts every miss. With the posterior-mean spread the shipped M12x260 set's lowest
        band held z^2 1.35 against a limit of 2.0, while the all-mode intervals missed 4 of
        16 held-out rows (75 %; mode 1 none) and new physical bolts at 1.3 kN were covered
        63-70 % by modes 1-3 against 87-100 % by mode 1 (docs/population.md, "Session 8")."""
        limit = np.maximum(self.z2_limit, np.nan_to_num(self.z2_mode1, nan=0.0))
        worse = (self.z2_all > limit) | (self.short_coverage(self.coverage_all)
                                         & ~self.short_coverage(self.coverage_mode1))
        return ~worse | self.inconclusive()  # NaN bands (no rows) pass

    def to_pandas(self):
        """One row per band.

        Returns
        -------
        pandas.DataFrame
            ``band_low_kN``, ``band_high_kN``, ``rows``, ``coverage90_all_modes``,
            ``coverage90_mode1``, ``z2_all_modes``, ``z2_mode1``, ``z2_limit``, ``passed``.
        """
        import pandas as pd

        return pd.DataFrame({
            "band_low_kN": self.band_edges_kN[:-1], "band_high_kN": self.band_edges_kN[1:],
            "rows": self.count, "coverage90_all_modes": self.coverage_all,
            "coverage90_mode1": self.coverage_mode1, "z2_all_modes": self.z2_all,
            "z2_mode1": self.z2_mode1, "z2_limit": self.z2_limit, "passed": self.passed()})

    def to_dict(self) -> dict:
        """Plain data for JSON and the config's provenance (kN, fractions, z^2)."""
        def f(a):
            return [None if not math.isfinite(v) else round(float(v), 4) for v in a]

        return {"folds": int(self.folds), "modes": list(self.modes),
                "band_edges_kN": f(self.band_edges_kN), "rows": [int(c) for c in self.count],
                "coverage90_all_modes": f(self.coverage_all),
                "coverage90_mode1": f(self.coverage_mode1),
                "z2_all_modes": f(self.z2_all), "z2_mode1": f(self.z2_mode1),
                "z2_limit": f(self.z2_limit),
                "higher_modes_from_kN": (None if self.higher_modes_from_kN is None
                                         else round(float(self.higher_modes_from_kN), 4)),
                "elapsed_s": round(float(self.elapsed_s), 2)}

    def apply(self, config):
        """``config`` with this verdict as its population's ``higher_modes_from_kN``.

        Parameters
        ----------
        config : BoltConfig
            A calibrated config (with a ``population`` section).

        Returns
        -------
        BoltConfig
        """
        import dataclasses

        return dataclasses.replace(config, population=dataclasses.replace(
            config.population, higher_modes_from_kN=self.higher_modes_from_kN))

    def summary(self) -> str:
        """Readable table of the bands and the verdict."""
        lines = [f"  leave-bolts-out cross-validation ({self.folds} folds; each held-out "
                 "row's tension from its own fold's fit):",
                 "    band kN        rows  90% cov. all modes / mode 1   mean z^2 all modes / "
                 "mode 1 (limit)"]
        for i, ok in enumerate(self.passed()):
            lo, hi = self.band_edges_kN[i], self.band_edges_kN[i + 1]
            lines.append(
                f"    {lo:6.2f}-{hi:6.2f}  {self.count[i]:4d}  {_pct(self.coverage_all[i]):>6s}"
                f" / {_pct(self.coverage_mode1[i]):>6s}              {self.z2_all[i]:6.2f} / "
                f"{self.z2_mode1[i]:5.2f} ({self.z2_limit[i]:.2f})"
                + ("" if ok else "   <- all modes less honest than mode 1")
                + ("   (mode 1 fails too: inconclusive)" if self.inconclusive()[i] else ""))
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _gate_kN(edges_kN, passed) -> float | None:
    """The low-tension cutoff: the upper edge (kN) of the run of failing bands that starts
    at the lowest band; None when the lowest band passes."""
    run = 0
    while run < len(passed) and not passed[run]:
        run += 1
    return float(edges_kN[run]) if run else None


def _bands_text(edges_kN, bands) -> str:
    """``"lo-hi, lo-hi"`` (kN) of the band indices ``bands``."""
    return ", ".join(f"{edges_kN[b]:.3g}-{edges_kN[b + 1]:.3g}" for b in bands)


def _pct(v) -> str:
    return "-" if not math.isfinite(v) else f"{100 * v:.0f} %"


def check_bolts(data) -> None:
    """Raise CalibrationError unless ``data`` holds at least 3 bolts (``test`` labels): each
    fold's fit needs 2.

    Parameters
    ----------
    data : TrainingData
    """
    n = len(data.tests)
    if n < 3:
        raise CalibrationError(f"{data.where()}: cross-validation needs at least 3 bolts "
                               f"(column test); the training data have {n}")


def _folds(bolts: list[str], max_folds: int) -> list[list[str]]:
    """Bolts dealt round-robin into at most ``max_folds`` folds (in their order)."""
    k = min(len(bolts), max_folds)
    return [bolts[i::k] for i in range(k)]


def _row_measurements(data, i: int, modes) -> list:
    """The identified modes of training row ``i`` as measurements (Hz), mode 1 first."""
    from estimator.inference.likelihood import ModalMeasurement

    out = []
    for k in modes:
        f = float(data.frequency(k)[i])
        if not math.isfinite(f):
            continue
        zeta = float(data.damping(1)[i]) if k == 1 else None
        out.append(ModalMeasurement(
            frequency_hz=f, frequency_std_hz=FREQUENCY_STD_HZ, mode=k,
            damping_ratio=zeta if zeta is not None and math.isfinite(zeta) else None,
            damping_ratio_std=(DAMPING_REL_STD * zeta
                               if zeta is not None and math.isfinite(zeta) else None)))
    return out


def cross_validate(config, data, *, rng, loss: str = "soft_l1", keep_outliers: bool = False,
                   max_folds: int = MAX_FOLDS, n_bands: int = N_BANDS,
                   progress=None, calibrate=None) -> CrossValidation:
    """Leave-bolts-out cross-validation of the all-mode and mode-1 tension.

    Parameters
    ----------
    config : BoltConfig
        The bolt type as given to :func:`calibration.population.calibrate_population`.
    data : TrainingData
        Frequencies (Hz) and mode-1 damping at known tensions (N), one ``test`` per bolt.
    rng : numpy.random.Generator
        Seeds each fold's least-squares multistart.
    loss : str
        As for the calibration.
    keep_outliers : bool
        As for the calibration.
    max_folds : int
        Most folds (recalibrations).
    n_bands : int
        Tension bands.
    progress : callable, optional
        ``progress(done, total, message)`` after each fold.
    calibrate : callable, optional
        Fits one fold: ``calibrate(config, data, rng=, loss=, keep_outliers=)`` returning an
        object with ``config`` (the fitted BoltConfig) and ``modes``; default
        :func:`calibration.population.calibrate_population`. A config made by an earlier
        version of the calibration is judged with that version's fits
        (``scripts/cross_validate_at_commit.py``): the verdict belongs to the method and
        data that made the config.

    Returns
    -------
    CrossValidation

    Raises
    ------
    CalibrationError
        Fewer than 3 bolts (a fold's fit needs 2), or bad settings.
    """
    import pandas as pd

    from estimator.inference.inversion import grid_posterior
    from estimator.model.bolt import BoltModel

    if calibrate is None:
        from .population import calibrate_population as calibrate

    t0 = time.perf_counter()
    check_bolts(data)
    bolts = list(data.tests)
    if int(max_folds) < 2 or int(n_bands) < 1:
        raise CalibrationError("max_folds must be >= 2 and n_bands >= 1")
    folds = _folds(bolts, int(max_folds))
    tension = np.asarray(data.tension_N, float)
    z_all = np.full(tension.size, np.nan)
    z_one = np.full(tension.size, np.nan)
    hit_all = np.full(tension.size, np.nan)
    hit_one = np.full(tension.size, np.nan)
    sd_all = np.full(tension.size, np.nan)
    sd_one = np.full(tension.size, np.nan)
    modes: list[int] = [1]
    fold_of = np.full(tension.size, -1)
    for j, fold in enumerate(folds):
        held = np.isin(data.test, fold)
        fold_of[held] = j
        cal = calibrate(config, data.subset(~held),
                        rng=np.random.default_rng(int(rng.integers(2**32))),
                        loss=loss, keep_outliers=keep_outliers)
        bolt = BoltModel(cal.config)
        modes = sorted(set(modes) | set(cal.modes))
        for i in np.flatnonzero(held & (tension > 0)):
            meas = _row_measurements(data, int(i), cal.modes)
            if not meas or meas[0].mode != 1:
                continue
            for sub, z, hit, sd in ((meas, z_all, hit_all, sd_all),
                                    (meas[:1], z_one, hit_one, sd_one)):
                post = grid_posterior(bolt, sub)
                low, high = post.ci90_N
                z[i] = (post.median_N - tension[i]) / post.std_N
                sd[i] = post.std_N
                hit[i] = float(low <= tension[i] <= high)
        if progress is not None:
            progress(j + 1, len(folds), f"fold {j + 1}/{len(folds)} ({', '.join(fold)})")
    ok = np.isfinite(z_all) & np.isfinite(z_one)
    if not np.any(ok):
        raise CalibrationError("cross-validation: no held-out row could be inverted")
    edges = np.geomspace(tension[ok].min(), tension[ok].max(), int(n_bands) + 1)
    band = np.clip(np.searchsorted(edges, tension, side="right") - 1, 0, int(n_bands) - 1)
    count = np.array([int(np.sum(ok & (band == b))) for b in range(int(n_bands))])

    def per_band(v):
        return np.array([np.mean(v[ok & (band == b)]) if count[b] else np.nan
                         for b in range(int(n_bands))])

    z2_all, z2_one = per_band(z_all**2), per_band(z_one**2)
    limit = np.array([stats.chi2.ppf(BAND_QUANTILE, c) / c if c else np.nan for c in count])
    result = CrossValidation(
        band_edges_kN=edges / N_PER_KN, count=count, coverage_all=per_band(hit_all),
        coverage_mode1=per_band(hit_one), z2_all=z2_all, z2_mode1=z2_one, z2_limit=limit,
        higher_modes_from_kN=None, folds=len(folds), modes=modes,
        elapsed_s=time.perf_counter() - t0,
        rows=pd.DataFrame({"tension_kN": tension / N_PER_KN, "fold": fold_of,
                           "z_all_modes": z_all, "z_mode1": z_one,
                           "std_all_modes_kN": sd_all / N_PER_KN,
                           "std_mode1_kN": sd_one / N_PER_KN}))
    passed = result.passed()
    result.higher_modes_from_kN = _gate_kN(result.band_edges_kN, passed)
    if result.higher_modes_from_kN is not None:
        result.notes.append(
            f"modes {', '.join(map(str, modes))} together are less honest than mode 1 alone "
            f"below {result.higher_modes_from_kN:.3g} kN in leave-bolts-out cross-validation; "
            "with this verdict in the config (calibrate-bolt --cross-validate: "
            "population.higher_modes_from_kN) the signal pipeline uses mode 1 alone there")
    above = [b for b in np.flatnonzero(~passed)
             if result.higher_modes_from_kN is None
             or result.band_edges_kN[b] >= result.higher_modes_from_kN]
    if above:
        result.notes.append(
            f"modes {', '.join(map(str, modes))} together are also less honest than mode 1 "
            f"at {_bands_text(result.band_edges_kN, above)} kN in cross-validation, above "
            "bands that pass: not gated (the gate is a low-tension cutoff, and folds of "
            "fewer bolts can be pessimistic there: in the higher_mode_offsets world such a "
            "verdict cost 3.4x the RMSE while the full fit covered 99 %); "
            "--lowest-mode-only is the conservative choice")
    weak = np.flatnonzero(result.inconclusive())
    if weak.size:
        result.notes.append(
            f"held-out bolts are overconfident from mode 1 alone too at "
            f"{_bands_text(result.band_edges_kN, weak)} kN (mean "
            "z^2 beyond the chi-square limit): the fits without a fold are poor there, so "
            "the cross-validation cannot judge the higher modes in those bands; more "
            "training bolts would tell")
    if len(modes) < 2:
        result.notes.append("only mode 1 is calibrated: both observable sets are mode 1")
    logger.info("cross-validation: %d folds in %.1f s", len(folds), result.elapsed_s)
    return result
