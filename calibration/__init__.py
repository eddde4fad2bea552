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


def calibrate(*args, **kwargs):
    """Least-squares calibration; see :func:`calibration.fit.calibrate`."""
    from .fit import calibrate as _calibrate

    return _calibrate(*args, **kwargs)


def calibrate_population(*args, **kwargs):
    """Population calibration; see :func:`calibration.population.calibrate_population`."""
    from .population import calibrate_population as _calibrate_population

    return _calibrate_population(*args, **kwargs)


def load_training_data(*args, **kwargs):
    """Read training data; see :func:`calibration.data.load_training_data`."""
    from .data import load_training_data as _load

    return _load(*args, **kwargs)


def sample_posterior(*args, **kwargs):
    """emcee posterior; see :func:`calibration.bayes.sample_posterior`."""
    from .bayes import sample_posterior as _sample

    return _sample(*args, **kwargs)
