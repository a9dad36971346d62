"""Small input checks shared by the components: each raises InvalidParameterError naming the field."""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidParameterError


def positive(name: str, value, *, allow_zero: bool = False) -> float:
    """``value`` as a float that is finite and > 0 (>= 0 with allow_zero)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        valid = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(f"{name}: got {value!r}, valid is a finite number {valid}")
    return x


def integer(name: str, value, *, minimum: int = 1) -> int:
    """``value`` as an int >= minimum (a float with an integral value is accepted)."""
    try:
        ok = not isinstance(value, bool) and int(value) == value and value >= minimum
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise InvalidParameterError(f"{name}: got {value!r}, valid is an integer >= {minimum}")
    return int(value)


def fraction(name: str, value, *, low: float = 0.0, high: float = 1.0) -> float:
    """``value`` as a float in [low, high]."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name}: expected a number, got {value!r}") from None
    if not (low <= x <= high):
        raise InvalidParameterError(f"{name}: got {value!r}, valid is {low} <= value <= {high}")
    return x


def array(name: str, value, *, increasing: bool = False, positive_values: bool = False):
    """``value`` as a finite 1-D float array (strictly increasing / > 0 where asked)."""
    try:
        a = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name}: expected a list of numbers, got {value!r}") from None
    if a.size < 1:
        raise InvalidParameterError(f"{name}: empty list, expected at least one number")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InvalidParameterError(f"{name}: value at index {bad[0]} is {a[bad[0]]}, not finite")
    if increasing and a.size > 1:
        bad = np.flatnonzero(np.diff(a) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InvalidParameterError(
                f"{name}: must increase strictly, but index {i} ({a[i]}) <= index {i - 1} "
                f"({a[i - 1]})"
            )
    if positive_values:
        bad = np.flatnonzero(a <= 0)
        if bad.size:
            raise InvalidParameterError(
                f"{name}: value at index {bad[0]} is {a[bad[0]]}, valid values are > 0"
            )
    return a


def window(name: str, low: float, high: float) -> None:
    """A [low, high] window must not be inverted."""
    if not low < high:
        raise InvalidParameterError(
            f"{name}: the window is inverted or empty (minimum {low} >= maximum {high}); "
            "valid is minimum < maximum"
        )
