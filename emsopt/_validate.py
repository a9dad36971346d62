"""Small input checks shared by the components: each raises InvalidParameterError naming the field."""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidParameterError

#: the largest magnitude any physical input may have: beyond it products and squares in the
#: stage formulas overflow (a capacity of 1e308 made "inf Ah" and a status "ok")
MAX_MAGNITUDE = 1e15
#: cells in series or in parallel of a battery or SC bank (a large bus pack has a few thousand)
MAX_CELLS = 100_000


def positive(
    name: str, value, *, allow_zero: bool = False, maximum: float = MAX_MAGNITUDE
) -> float:
    """``value`` as a float that is finite, > 0 (>= 0 with allow_zero) and <= maximum; a bool
    is not a number here."""
    try:
        if isinstance(value, (bool, np.bool_)):
            raise TypeError
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InvalidParameterError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero) or x > maximum:
        valid = ">= 0" if allow_zero else "> 0"
        raise InvalidParameterError(
            f"{name}: got {value!r}, valid is a finite number {valid} and <= {maximum:g}"
        )
    return x


def integer(name: str, value, *, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int >= minimum (and <= maximum when given; a float with an integral
    value is accepted, a bool is not)."""
    try:
        ok = (not isinstance(value, (bool, np.bool_)) and int(value) == value
              and value >= minimum and (maximum is None or value <= maximum))  # fmt: skip
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        top = f" and <= {maximum:,}" if maximum is not None else ""
        raise InvalidParameterError(
            f"{name}: got {_short(value)}, valid is an integer >= {minimum}{top}"
        )
    return int(value)


def _short(value) -> str:
    """repr of a value for a message, never more than 60 characters (a 400-digit integer)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:40] + f"... ({len(text)} characters)"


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
