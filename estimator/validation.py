"""Small converter functions that validate input at public entry points.

In the style of scipy.signal: each raises ``ValueError`` (or a subclass given by
``error``) naming the argument, and returns the converted value. Never use
``assert`` for input checks.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np


def as_float(value, name: str, *, error: type[Exception] = ValueError) -> float:
    """Return ``value`` as a finite-or-infinite float (NaN is rejected)."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if math.isnan(out):
        raise error(f"{name} must not be NaN")
    return out


def as_nonnegative(value, name: str, *, allow_inf: bool = False,
                   error: type[Exception] = ValueError) -> float:
    """Return ``value`` as a float >= 0 (``inf`` only if ``allow_inf``)."""
    out = as_float(value, name, error=error)
    if out < 0:
        raise error(f"{name} must be >= 0, got {out!r}")
    if math.isinf(out) and not allow_inf:
        raise error(f"{name} must be finite, got {out!r}")
    return out


def as_positive(value, name: str, *, error: type[Exception] = ValueError) -> float:
    """Return ``value`` as a finite float > 0."""
    out = as_float(value, name, error=error)
    if not (out > 0 and math.isfinite(out)):
        raise error(f"{name} must be a finite number > 0, got {out!r}")
    return out


def as_positive_int(value, name: str, *, error: type[Exception] = ValueError) -> int:
    """Return ``value`` as an int >= 1."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise error(f"{name} must be a positive integer, got {value!r}")
    if value < 1:
        raise error(f"{name} must be >= 1, got {value!r}")
    return int(value)


def as_finite_array(value, name: str, *, nonnegative: bool = False,
                    error: type[Exception] = ValueError) -> np.ndarray:
    """Return ``value`` as a float ndarray with only finite entries."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric") from None
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} must contain only finite values")
    if nonnegative and np.any(arr < 0):
        raise error(f"{name} must be >= 0")
    return arr


def as_range(value: Iterable, name: str, *, error: type[Exception] = ValueError
             ) -> tuple[float, float]:
    """Return ``value`` as an increasing pair ``(low, high)`` of finite floats."""
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise error(f"{name} must satisfy low < high with finite values, got {value!r}")
    return low, high
