"""The project's one exceptions module.

Every error a user can trigger is a :class:`BoltTensionError` that also subclasses a builtin,
so callers can catch ``ValueError`` without knowing this package, and the CLIs catch
:class:`BoltTensionError` to print a one-line message instead of a traceback. File-system
failures stay the builtin ``OSError``.

Classes, by where the error arises::

    BoltTensionError
    ├── ArgumentError        an argument of a public function (estimator.validation)
    ├── ConfigError          a bolt config (estimator.model.config)
    ├── ModelError           the forward model (estimator.model, estimator.contact)
    ├── SignalError          a recording (estimator.signal)
    ├── IdentificationError  modal identification (estimator.signal.modal)
    ├── InversionError       tension inference (estimator.inference)
    └── CalibrationError     calibration of a bolt type (calibration)
"""

from __future__ import annotations

__all__ = [
    "BoltTensionError",
    "ArgumentError",
    "ConfigError",
    "ModelError",
    "SignalError",
    "IdentificationError",
    "InversionError",
    "CalibrationError",
]


class BoltTensionError(Exception):
    """Base class of every error this package raises on purpose."""


class ArgumentError(BoltTensionError, ValueError):
    """An argument is of the wrong type or out of range (the message names it)."""


class ConfigError(BoltTensionError, ValueError):
    """A bolt config (YAML) is missing, malformed, or has an invalid field."""


class SignalError(BoltTensionError, ValueError):
    """A recording cannot be read or holds no usable tap response."""


class IdentificationError(BoltTensionError, ValueError):
    """No mode could be identified in the requested band."""


class CalibrationError(BoltTensionError, ValueError):
    """Training data or a calibration setting is invalid."""


class InversionError(BoltTensionError, ValueError):
    """The tension posterior cannot be formed from the given measurement."""


class ModelError(BoltTensionError, ValueError):
    """The forward model was asked for something it cannot compute."""
