"""estimator.validation: the input converters, one test class each."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.exceptions import ArgumentError, BoltTensionError, ModelError
from estimator.validation import (
    as_finite_array,
    as_float,
    as_nonnegative,
    as_positive,
    as_positive_int,
    as_range,
)


class TestAsFloat:
    @pytest.mark.parametrize("value, expected", [
        (3, 3.0), (2.5, 2.5), ("1e3", 1000.0), (np.float32(0.25), 0.25), (np.int64(-7), -7.0),
        (np.array(4.0), 4.0), (-0.0, 0.0),
    ])
    def test_basic(self, value, expected):
        out = as_float(value, "x")
        assert isinstance(out, float) and out == expected

    def test_infinity_passes(self):
        assert as_float(math.inf, "x") == math.inf
        assert as_float("-inf", "x") == -math.inf

    @pytest.mark.parametrize("value", [None, "stiff", [1.0], 1 + 2j, np.array([1.0, 2.0])])
    def test_not_a_number(self, value):
        with pytest.raises(ArgumentError, match=r"^tension_N must be a number, got"):
            as_float(value, "tension_N")

    def test_nan(self):
        with pytest.raises(ArgumentError, match="fs_hz must not be NaN"):
            as_float(float("nan"), "fs_hz")

    def test_custom_error(self):
        with pytest.raises(ModelError, match="p must not be NaN"):
            as_float(np.nan, "p", error=ModelError)

    def test_error_is_value_error_and_project_error(self):
        with pytest.raises(ValueError):
            as_float("x", "x")
        with pytest.raises(BoltTensionError):
            as_float("x", "x")


class TestAsNonnegative:
    def test_basic(self):
        assert as_nonnegative(0, "k") == 0.0
        assert as_nonnegative(12.5, "k") == 12.5

    def test_infinity_only_when_allowed(self):
        assert as_nonnegative(np.inf, "k_u", allow_inf=True) == math.inf
        with pytest.raises(ArgumentError, match="k_u must be finite, got inf"):
            as_nonnegative(np.inf, "k_u")

    @pytest.mark.parametrize("value", [-1e-300, -1, -np.inf])
    def test_negative(self, value):
        with pytest.raises(ArgumentError, match="d_e must be >= 0"):
            as_nonnegative(value, "d_e", allow_inf=True)

    def test_nan_and_junk(self):
        with pytest.raises(ArgumentError, match="d_i must not be NaN"):
            as_nonnegative(np.nan, "d_i")
        with pytest.raises(ArgumentError, match="d_i must be a number"):
            as_nonnegative("none", "d_i")

    def test_custom_error(self):
        with pytest.raises(ModelError, match="k_theta must be >= 0"):
            as_nonnegative(-2, "k_theta", error=ModelError)


class TestAsPositive:
    def test_basic(self):
        assert as_positive(48000, "fs_hz") == 48000.0
        assert as_positive(5e-324, "fs_hz") == 5e-324  # smallest subnormal is > 0

    @pytest.mark.parametrize("value", [0, -0.0, -3, np.inf, -np.inf])
    def test_not_positive_finite(self, value):
        with pytest.raises(ArgumentError, match="duration_s must be a finite number > 0"):
            as_positive(value, "duration_s")

    def test_nan(self):
        with pytest.raises(ArgumentError, match="duration_s must not be NaN"):
            as_positive(np.nan, "duration_s")

    def test_custom_error(self):
        with pytest.raises(ModelError, match="mass_kg"):
            as_positive(0, "mass_kg", error=ModelError)


class TestAsPositiveInt:
    @pytest.mark.parametrize("value", [1, 3, np.int32(7), np.uint8(2), 10**20])
    def test_basic(self, value):
        out = as_positive_int(value, "n_modes")
        assert type(out) is int and out == int(value)

    @pytest.mark.parametrize("value", [0, -1, np.int64(0)])
    def test_below_one(self, value):
        with pytest.raises(ArgumentError, match="n_modes must be >= 1"):
            as_positive_int(value, "n_modes")

    @pytest.mark.parametrize("value", [True, False, 2.0, 2.5, "3", None, np.float64(3)])
    def test_not_an_integer(self, value):
        # bool is an int subclass, and 2.0 is integral: both are refused, not converted.
        with pytest.raises(ArgumentError, match="n_trials must be a positive integer"):
            as_positive_int(value, "n_trials")

    def test_custom_error(self):
        with pytest.raises(ModelError, match="chains"):
            as_positive_int(0, "chains", error=ModelError)


class TestAsFiniteArray:
    def test_basic(self):
        out = as_finite_array([1, 2, 3], "f")
        assert out.dtype == np.float64
        np.testing.assert_array_equal(out, [1.0, 2.0, 3.0])

    def test_scalar_and_empty(self):
        assert as_finite_array(2, "f").shape == ()
        assert as_finite_array([], "f").shape == (0,)

    def test_keeps_shape(self):
        assert as_finite_array(np.zeros((2, 3), dtype=np.int16), "f").shape == (2, 3)

    @pytest.mark.parametrize("value", [[1.0, np.nan], [np.inf], [[1.0], [-np.inf]]])
    def test_non_finite(self, value):
        with pytest.raises(ArgumentError, match="samples must contain only finite values"):
            as_finite_array(value, "samples")

    @pytest.mark.parametrize("value", ["abc", [1, "x"], [[1, 2], [3]], None, {"a": 1}])
    def test_not_numeric(self, value):
        with pytest.raises(ArgumentError, match="samples must be numeric"):
            as_finite_array(value, "samples")

    @pytest.mark.parametrize("value", [[1 + 2j], np.array([1 + 0j])])
    def test_complex_is_refused(self, value):
        # float() would drop the imaginary part of a complex array with only a warning.
        with pytest.raises(ArgumentError, match="tension_N must be real"):
            as_finite_array(value, "tension_N")

    def test_nonnegative(self):
        np.testing.assert_array_equal(as_finite_array([0.0, 1.0], "t", nonnegative=True),
                                      [0.0, 1.0])
        with pytest.raises(ArgumentError, match="tension_N must be >= 0"):
            as_finite_array([1.0, -1e-9], "tension_N", nonnegative=True)

    def test_custom_error(self):
        with pytest.raises(ModelError, match="x_m"):
            as_finite_array([np.nan], "x_m", error=ModelError)


class TestAsRange:
    @pytest.mark.parametrize("value", [(20, 2000), [20.0, 2000.0], np.array([20, 2000]),
                                       (v for v in (20, 2000)), ("20", "2e3")])
    def test_basic(self, value):
        assert as_range(value, "band_hz") == (20.0, 2000.0)

    def test_negative_values_allowed(self):
        assert as_range((-5, -1), "offset") == (-5.0, -1.0)

    @pytest.mark.parametrize("value", [(2000, 20), (5, 5)])
    def test_not_increasing(self, value):
        with pytest.raises(ArgumentError, match="band_hz must satisfy low < high"):
            as_range(value, "band_hz")

    @pytest.mark.parametrize("value", [(0, np.inf), (np.nan, 1), (-np.inf, 0)])
    def test_not_finite(self, value):
        with pytest.raises(ArgumentError, match="band_hz must satisfy low < high with finite"):
            as_range(value, "band_hz")

    @pytest.mark.parametrize("value", [(1,), (1, 2, 3), 5, None, ("a", "b"), "ab"])
    def test_not_a_pair(self, value):
        with pytest.raises(ArgumentError, match=r"band_hz must be a pair \(low, high\)"):
            as_range(value, "band_hz")

    def test_custom_error(self):
        with pytest.raises(ModelError, match="k_range_N_per_m"):
            as_range((2, 1), "k_range_N_per_m", error=ModelError)
