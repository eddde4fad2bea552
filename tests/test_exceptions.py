"""estimator.exceptions: every project error is a BoltTensionError and a builtin error."""

from __future__ import annotations

import numpy as np
import pytest

import estimator.exceptions as exc_module
from estimator.exceptions import BoltTensionError

ERRORS = [getattr(exc_module, name) for name in exc_module.__all__]


class TestHierarchy:
    def test_all_lists_every_class(self):
        classes = {name for name, obj in vars(exc_module).items()
                   if isinstance(obj, type) and issubclass(obj, Exception)}
        assert classes == set(exc_module.__all__)

    @pytest.mark.parametrize("error", [e for e in ERRORS if e is not BoltTensionError],
                             ids=lambda e: e.__name__)
    def test_project_error_and_value_error(self, error):
        assert issubclass(error, BoltTensionError)
        assert issubclass(error, ValueError)  # callers may catch the builtin
        with pytest.raises(ValueError, match="field 'x'"):
            raise error("field 'x' is bad")

    @pytest.mark.parametrize("error", ERRORS, ids=lambda e: e.__name__)
    def test_documented_in_module_docstring(self, error):
        assert error.__name__ in exc_module.__doc__


class TestUserErrorsAreProjectErrors:
    """Bad arguments at public entry points raise project errors, not bare ValueError."""

    def test_beam_arguments(self):
        from estimator.exceptions import ModelError
        from estimator.model.beam import solve_modes, solve_modes_many

        with pytest.raises(ModelError, match="k_u"):
            solve_modes(1.0, -1.0, 1.0)
        with pytest.raises(ModelError, match="do not broadcast"):
            solve_modes_many([1.0, 2.0], [1.0, 2.0, 3.0], 1.0)
        with pytest.raises(ModelError, match="k_theta must be numeric"):
            solve_modes_many([1.0], [1.0], ["stiff"])
        with pytest.raises(ModelError, match="mode must be in 1..2"):
            solve_modes(1.0, 1.0, 1.0, n_modes=2).shape(0.5, mode=3)

    def test_validation_default(self):
        from estimator.exceptions import ArgumentError
        from estimator.validation import as_positive

        with pytest.raises(ArgumentError, match="fs_hz"):
            as_positive(-1, "fs_hz")

    def test_synthetic_tap_arguments(self):
        from estimator.exceptions import ArgumentError
        from estimator.sim.taps import tap_response

        with pytest.raises(ArgumentError, match="rng must be a numpy.random.Generator"):
            tap_response([1000.0], [0.01], [1.0], fs_hz=8000.0, duration_s=0.1, rng=42)
        with pytest.raises(ArgumentError, match="damping_ratios"):
            tap_response([1000.0], [1.5], [1.0], fs_hz=8000.0, duration_s=0.1,
                         rng=np.random.default_rng(0))

    def test_hostile_case_name(self):
        from estimator.exceptions import ArgumentError
        from estimator.sim.hostile import hostile_case

        with pytest.raises(ArgumentError, match="unknown hostile case 'nope'"):
            hostile_case("nope", rng=np.random.default_rng(0))

    def test_command_line_usage(self):
        from estimator.cli.common import ArgumentParser, UsageError

        assert issubclass(UsageError, BoltTensionError)
        with pytest.raises(UsageError, match="unrecognized arguments"):
            ArgumentParser(prog="x").parse_args(["--nope"])
