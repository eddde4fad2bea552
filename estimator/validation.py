"""Small converter functions that validate input at public entry points.

In the style of scipy.signal: each converter returns the converted value or raises an
error whose message names the argument. The error is
:class:`~estimator.exceptions.ArgumentError` (a ``BoltTensionError`` and a ``ValueError``,
so ``except ValueError`` keeps working), or the class passed as ``error``, so a module can
raise its own (``error=ModelError``). Never use ``assert`` for input checks.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from estimator.exceptions import ArgumentError

__all__ = [
    "as_float",
    "as_nonnegative",
    "as_positive",
    "as_positive_int",
    "as_finite_array",
    "as_range",
]


def as_float(value, name: str, *, error: type[Exception] = ArgumentError) -> float:
    """Return ``value`` as a float; ``inf`` passes, NaN and non-numbers do not.

    Parameters
    ----------
    value : object
        Anything ``float()`` accepts as a real number (int, float, numpy scalar, 0-d array,
        numeric string), in the caller's unit.
    name : str
        Argument name, quoted in the error message.
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    float
        The value, same unit.

    Raises
    ------
    error
        If ``value`` is not a real number or is NaN.
    """
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, got {value!r}") from None
    if math.isnan(out):
        raise error(f"{name} must not be NaN")
    return out


def as_nonnegative(value, name: str, *, allow_inf: bool = False,
                   error: type[Exception] = ArgumentError) -> float:
    """Return ``value`` as a float >= 0 (``inf`` only if ``allow_inf``).

    Parameters
    ----------
    value : object
        A real number, in the caller's unit.
    name : str
        Argument name, quoted in the error message.
    allow_inf : bool
        Accept ``+inf`` (e.g. a rigid support's stiffness).
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    float
        The value, same unit.

    Raises
    ------
    error
        If ``value`` is not a number, NaN, negative, or infinite without ``allow_inf``.
    """
    out = as_float(value, name, error=error)
    if out < 0:
        raise error(f"{name} must be >= 0, got {out!r}")
    if math.isinf(out) and not allow_inf:
        raise error(f"{name} must be finite, got {out!r}")
    return out


def as_positive(value, name: str, *, error: type[Exception] = ArgumentError) -> float:
    """Return ``value`` as a finite float > 0.

    Parameters
    ----------
    value : object
        A real number, in the caller's unit.
    name : str
        Argument name, quoted in the error message.
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    float
        The value, same unit.

    Raises
    ------
    error
        If ``value`` is not a number, NaN, <= 0 or infinite.
    """
    out = as_float(value, name, error=error)
    if not (out > 0 and math.isfinite(out)):
        raise error(f"{name} must be a finite number > 0, got {out!r}")
    return out


def as_positive_int(value, name: str, *, error: type[Exception] = ArgumentError) -> int:
    """Return ``value`` as an int >= 1.

    Parameters
    ----------
    value : int or numpy.integer
        A count (dimensionless). ``bool`` and floats, even integral ones, are refused, so a
        mistyped argument is not silently truncated.
    name : str
        Argument name, quoted in the error message.
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    int

    Raises
    ------
    error
        If ``value`` is not an integer or is < 1.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise error(f"{name} must be a positive integer, got {value!r}")
    if value < 1:
        raise error(f"{name} must be >= 1, got {value!r}")
    return int(value)


def as_finite_array(value, name: str, *, nonnegative: bool = False,
                    error: type[Exception] = ArgumentError) -> np.ndarray:
    """Return ``value`` as a float ndarray with only finite entries.

    Parameters
    ----------
    value : array_like
        Real numbers of any shape (a scalar gives a 0-d array), in the caller's unit.
    name : str
        Argument name, quoted in the error message.
    nonnegative : bool
        Also require every entry >= 0.
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    numpy.ndarray
        dtype float64, same shape and unit.

    Raises
    ------
    error
        If ``value`` is not numeric (complex included), holds NaN or inf, or a negative
        entry when ``nonnegative``.
    """
    try:
        if value is None:  # np.asarray(None, dtype=float) would be a NaN
            raise TypeError
        complex_input = np.iscomplexobj(value)
        arr = None if complex_input else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{name} must be numeric") from None
    if complex_input:  # float() would drop the imaginary part with only a warning
        raise error(f"{name} must be real, got complex values")
    if not np.all(np.isfinite(arr)):
        raise error(f"{name} must contain only finite values")
    if nonnegative and np.any(arr < 0):
        raise error(f"{name} must be >= 0")
    return arr


def as_range(value: Iterable, name: str, *, error: type[Exception] = ArgumentError
             ) -> tuple[float, float]:
    """Return ``value`` as an increasing pair ``(low, high)`` of finite floats.

    Parameters
    ----------
    value : iterable of two numbers
        ``(low, high)``, in the caller's unit (e.g. a band in Hz).
    name : str
        Argument name, quoted in the error message.
    error : type of Exception
        Class raised on bad input (default :class:`ArgumentError`).

    Returns
    -------
    tuple of float
        ``(low, high)``, same unit.

    Raises
    ------
    error
        If ``value`` is not exactly two numbers, either is not finite, or low >= high.
    """
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise error(f"{name} must satisfy low < high with finite values, got {value!r}")
    return low, high
