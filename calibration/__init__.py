"""Calibrating a bolt type from training data (paper Sections 3-4, Eqs. 19-23).

- :mod:`calibration.data` -- training data (CSV, or tap recordings with a manifest)
- :mod:`calibration.evaluator` -- fast tabulated modal quantities at the training tensions
- :mod:`calibration.fit` -- least squares (:func:`calibrate`) with identifiability checks
- :mod:`calibration.bayes` -- emcee posterior and posterior predictive spread
- :mod:`calibration.report` -- tables, text summary and figures
- :mod:`calibration.cli` -- the ``calibrate-bolt`` command

Importing the package has no side effects; submodules load on first use.
"""

from __future__ import annotations

__all__ = ["calibrate", "load_training_data", "sample_posterior"]


def calibrate(*args, **kwargs):
    """Least-squares calibration; see :func:`calibration.fit.calibrate`."""
    from .fit import calibrate as _calibrate

    return _calibrate(*args, **kwargs)


def load_training_data(*args, **kwargs):
    """Read training data; see :func:`calibration.data.load_training_data`."""
    from .data import load_training_data as _load

    return _load(*args, **kwargs)


def sample_posterior(*args, **kwargs):
    """emcee posterior; see :func:`calibration.bayes.sample_posterior`."""
    from .bayes import sample_posterior as _sample

    return _sample(*args, **kwargs)
