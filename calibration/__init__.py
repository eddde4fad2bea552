"""Calibrating a bolt type from training data (paper Sections 3-4, Eqs. 19-23).

- :mod:`calibration.data` -- training data (CSV with modes 1-3 and bolts, or tap recordings)
- :mod:`calibration.evaluator` -- fast tabulated modal quantities at the training tensions
- :mod:`calibration.fit` -- pooled least squares (:func:`calibrate`) with identifiability checks
- :mod:`calibration.population` -- the type as a population (:func:`calibrate_population`):
  hierarchical fit of the mean curves, the bolt-to-bolt spread across modes and the tap
  scatter; the config's ``population`` section
- :mod:`calibration.synthetic` -- SYNTHETIC populations of bolts for data sets and tests
- :mod:`calibration.bayes` -- emcee posterior and posterior predictive spread (pooled mode 1)
- :mod:`calibration.report` -- tables and text summaries
- :mod:`calibration.plots` -- figures
- :mod:`calibration.cli` -- the ``calibrate-bolt`` command

Importing the package has no side effects; submodules load on first use.
"""

from __future__ import annotations

__all__ = ["calibrate", "calibrate_population", "load_training_data", "sample_posterior"]

# The documented entry points and the submodule that defines each: imported on first use
# (PEP 562), so that ``calibration.calibrate`` is the function itself, with its docstring.
_ENTRY_POINTS = {"calibrate": "fit", "calibrate_population": "population",
                 "load_training_data": "data", "sample_posterior": "bayes"}


def __getattr__(name: str):
    """An entry point of :data:`__all__`, imported from its submodule on first use."""
    if name in _ENTRY_POINTS:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_ENTRY_POINTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names with the lazily imported entry points."""
    return sorted({*globals(), *_ENTRY_POINTS})
