"""Tests of calibration.cross_validation: leave-bolts-out honesty of the all-mode tension.

SYNTHETIC data only (the project's beam solver and the shipped, seeded training sets)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_population import common_scale_population, config  # noqa: F401 (fixture)

from calibration.cross_validation import CrossValidation, _folds, cross_validate
from calibration.data import TrainingData, read_training_csv
from estimator.exceptions import CalibrationError

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _cv(z2_all, z2_mode1, count=(15, 15, 15)):
    n = len(z2_all)
    return CrossValidation(
        band_edges_kN=np.geomspace(0.5, 40, n + 1), count=np.array(count),
        coverage_all=np.full(n, 0.9), coverage_mode1=np.full(n, 0.9),
        z2_all=np.array(z2_all, float), z2_mode1=np.array(z2_mode1, float),
        z2_limit=np.full(n, 2.04), higher_modes_from_kN=None, folds=5, modes=[1, 2, 3],
        elapsed_s=0.0)


class TestFolds:
    def test_round_robin(self):
        assert _folds(list("abcdefg"), 5) == [["a", "f"], ["b", "g"], ["c"], ["d"], ["e"]]

    def test_fewer_bolts_than_folds(self):
        assert _folds(["1", "2", "3"], 5) == [["1"], ["2"], ["3"]]


class TestBandTest:
    def test_a_band_fails_only_beyond_both_limits(self):
        # limit = max(chi-square 99 % point per dof (2.04), mode 1's z^2)
        cv = _cv([5.0, 2.0, 1.0], [0.1, 1.5, 0.5])
        np.testing.assert_array_equal(cv.passed(), [False, True, True])
        cv = _cv([5.0, 2.1, 1.0], [0.1, 1.5, 0.5])
        np.testing.assert_array_equal(cv.passed(), [False, False, True])

    def test_a_band_where_mode_one_fails_too_is_inconclusive(self):
        cv = _cv([5.0, 6.0, 1.0], [0.1, 3.0, 0.5])  # band 2: mode 1 beyond the limit too
        np.testing.assert_array_equal(cv.inconclusive(), [False, True, False])
        np.testing.assert_array_equal(cv.passed(), [False, True, True])
        assert "inconclusive" in cv.summary()

    def test_a_band_without_rows_passes(self):
        cv = _cv([math.nan, 1.0, 1.0], [math.nan, 1.0, 1.0], count=(0, 15, 15))
        assert cv.passed().all()
        assert cv.to_dict()["z2_all_modes"][0] is None

    def test_the_gate_is_a_low_tension_cutoff(self):
        from calibration.cross_validation import _gate_kN

        edges = [0.5, 1.2, 2.9, 6.9, 16.6, 40.0]
        assert _gate_kN(edges, [False, False, True, True, True]) == 2.9
        assert _gate_kN(edges, [True, True, True, False, False]) is None  # high bands only
        assert _gate_kN(edges, [False, True, False, True, True]) == 1.2
        assert _gate_kN(edges, [False] * 5) == 40.0

    def test_table(self):
        table = _cv([5.0, 1.0, 1.0], [0.1, 1.0, 1.0]).to_pandas()
        assert list(table["passed"]) == [False, True, True]
        assert table["band_high_kN"].iloc[-1] == pytest.approx(40.0)


class TestCrossValidate:
    def test_needs_three_bolts(self, config):  # noqa: F811
        data, _ = common_scale_population(config, np.random.default_rng(1), n_bolts=2)
        with pytest.raises(CalibrationError, match="at least 3 bolts"):
            cross_validate(config, data, rng=np.random.default_rng(0))

    def test_needs_two_folds(self, config):  # noqa: F811
        data, _ = common_scale_population(config, np.random.default_rng(1), n_bolts=3)
        with pytest.raises(CalibrationError, match="max_folds"):
            cross_validate(config, data, rng=np.random.default_rng(0), max_folds=1)

    def test_mode_one_data_give_identical_sets(self, config):  # noqa: F811
        # Without higher modes both observable sets are mode 1 and damping: the same
        # posterior, so every band passes and the verdict is "no restriction".
        full, _ = common_scale_population(config, np.random.default_rng(3), n_bolts=3)
        data = TrainingData.from_arrays(full.tension_N, full.frequency_hz,
                                        full.damping_ratio, test=full.test)
        cv = cross_validate(config, data, rng=np.random.default_rng(0), n_bands=3)
        np.testing.assert_allclose(cv.z2_all, cv.z2_mode1)
        assert cv.higher_modes_from_kN is None and cv.modes == [1]
        assert cv.count.sum() == data.n_points and cv.folds == 3
        assert any("only mode 1" in n for n in cv.notes)

    def test_common_scale_world_is_honest_with_all_modes(self, config):  # noqa: F811
        # Bolts that differ by a common frequency scale only (a structure the fit holds):
        # the all-mode tension passes in every band.
        data, _ = common_scale_population(config, np.random.default_rng(4), n_bolts=4)
        cv = cross_validate(config, data, rng=np.random.default_rng(0), n_bands=3)
        assert cv.higher_modes_from_kN is None, cv.summary()
        assert np.all(cv.coverage_all >= 0.75), cv.summary()

    def test_shipped_training_set_flags_the_low_band(self):
        # The shipped M12x260 set (SYNTHETIC, 5 bolts): held-out bolts below 1.2 kN are
        # covered 75 % by modes 1-3 and 100 % by mode 1 (with the most likely spread: 56 %,
        # mean z^2 5.8). The z^2 test passes there (1.35 < 2.0); the coverage test fails it
        # (4 misses of 16: binomial p = 0.07; docs/population.md, "Session 8").
        import estimator

        data = read_training_csv(ROOT / "configs" / "training" / "M12x260.csv")
        cv = cross_validate(estimator.load_bolt("M12x260").config, data,
                            rng=np.random.default_rng(0))
        assert cv.folds == 5 and cv.count.sum() == data.n_points
        assert cv.higher_modes_from_kN == pytest.approx(1.18, abs=0.01)
        assert cv.z2_limit[0] > cv.z2_all[0] > 0.5 > 0.1 > cv.z2_mode1[0]
        assert cv.coverage_mode1[0] >= 0.9 > 0.8 >= cv.coverage_all[0]
        assert cv.short_coverage(cv.coverage_all)[0]
        assert cv.passed()[1:].all()


class TestShortCoverage:
    def _cv(self, coverage_all, coverage_mode1, count=16):
        n = len(coverage_all)
        return CrossValidation(
            band_edges_kN=np.geomspace(1, 40, n + 1), count=np.full(n, count),
            coverage_all=np.array(coverage_all, float),
            coverage_mode1=np.array(coverage_mode1, float), z2_all=np.ones(n),
            z2_mode1=np.ones(n), z2_limit=np.full(n, 2.0), higher_modes_from_kN=None,
            folds=5, modes=[1, 2, 3], elapsed_s=0.0)

    def test_binomial_limit(self):
        # 16 rows at 90 %: P(>= 4 misses) = 0.068 < 0.10 fails; P(>= 3 misses) = 0.21
        cv = self._cv([12 / 16, 13 / 16, 1.0], [1.0, 1.0, 1.0])
        np.testing.assert_array_equal(cv.short_coverage(cv.coverage_all), [True, False, False])
        np.testing.assert_array_equal(cv.passed(), [False, True, True])

    def test_mode1_short_too_passes(self):
        # both observable sets miss alike: not less honest than mode 1
        cv = self._cv([0.75], [0.75])
        assert cv.short_coverage(cv.coverage_mode1)[0] and cv.passed()[0]

    def test_empty_band_passes(self):
        cv = self._cv([np.nan], [np.nan], count=0)
        assert not cv.short_coverage(cv.coverage_all)[0] and cv.passed()[0]


class TestCalibrateHook:
    def test_each_fold_is_fitted_by_the_given_calibration(self, config):  # noqa: F811
        # The folds are fitted by the callable (an earlier version of the calibration, in
        # scripts/cross_validate_at_commit.py), each without its held-out bolts.
        from types import SimpleNamespace

        from calibration.population import calibrate_population

        data, _ = common_scale_population(config, np.random.default_rng(4), n_bolts=4)
        fit = calibrate_population(config, data, rng=np.random.default_rng(0))
        seen = []

        def calibrate(cfg, subset, *, rng, loss, keep_outliers):
            assert isinstance(rng, np.random.Generator) and loss == "soft_l1"
            seen.append(sorted(subset.tests))
            return SimpleNamespace(config=fit.config, modes=fit.modes)

        cv = cross_validate(config, data, rng=np.random.default_rng(0), n_bands=3,
                            calibrate=calibrate)
        order = list(data.tests)  # one bolt per fold, in the data's order
        assert seen == [sorted(b for b in order if b != held) for held in order]
        assert cv.folds == 4 and cv.count.sum() == data.n_points
        # One fit for every fold, so the held-out rows are in-sample: honest in every band.
        assert cv.higher_modes_from_kN is None, cv.summary()
        assert np.all(cv.coverage_all >= 0.75) and np.all(cv.z2_all < 2.0), cv.summary()
