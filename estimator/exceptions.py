"""The project's one exceptions module.

Every error subclasses a builtin, so callers can catch ``ValueError`` or
``OSError`` without knowing this package; the CLIs catch :class:`BoltTensionError`
to print a one-line message instead of a traceback.
"""

from __future__ import annotations


class BoltTensionError(Exception):
    """Base class of every error this package raises on purpose."""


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

