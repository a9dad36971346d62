"""Limits on what an input may make emsopt allocate, and on physically plausible values.

Sizes derived from input (stages from a route's duration or length and the stage size, route
points from laps, DP cells from grid points and stages, seeds of a family run) are checked
against these limits *before* any array is made, so that no input value, however large, makes
the program allocate without bound: it gets an :class:`InvalidParameterError` naming the key,
the size it would need and the limit. Values no road vehicle has (a speed of 1e308 m/s, a
latitude of 148 degrees) are refused with their index and value instead of overflowing
silently. The limits are module constants, documented here; a study that needs more changes
them deliberately (``emsopt.limits.MAX_STAGES = ...``) rather than by accident.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidParameterError, InvalidRouteError

#: stages of one problem: 2 million is 23 days at 1 s per stage, or 40,000 km at 20 m
MAX_STAGES = 2_000_000
#: points (knots) of one route, after its laps are repeated
MAX_ROUTE_POINTS = 10_000_000
#: cells of one DP pass, grid points x stages (its tables hold a few numbers per cell)
MAX_DP_CELLS = 250_000_000
#: seeds of one family run (each seed is a problem and a row per method)
MAX_FAMILY_SEEDS = 1_000_000

#: the fastest a road vehicle of this field goes [m/s] (540 km/h)
MAX_SPEED_MPS = 150.0
#: the steepest road grade (rise over run); the steepest public roads are about 0.35
MAX_GRADE = 1.0
#: the longest a route may last [s] (ten years), and the longest single stop
MAX_DURATION_S = 3.2e8
#: the shortest stage [s]: powers are energies over durations, and a subnormal dwell
#: (5e-324 s) made them overflow to NaN in the relaxation
MIN_STAGE_S = 1e-6
#: vehicle mass range [kg]
MASS_RANGE_KG = (1.0, 1.0e6)


#: the largest input file read [bytes]: a route, scenario or parameter file (a 1 Hz cycle of a
#: year is about 30 MB); /dev/zero as a route was read until memory ran out
MAX_FILE_BYTES = 256 * 2**20


def read_bytes(path, what: str) -> bytes:
    """The bytes of an input file, at most MAX_FILE_BYTES.

    The file is read no further than one byte past the limit, so a device or a huge file
    costs nothing.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    what : str
        What the file is ("CSV route", "scenario", ...), for the message.

    Returns
    -------
    bytes
        The file's content.

    Raises
    ------
    InvalidParameterError
        Naming the file, where it is larger than ``MAX_FILE_BYTES``.
    OSError
        Where the file cannot be opened or read (the caller's to report).
    """
    from pathlib import Path

    with open(Path(path), "rb") as fh:
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise InvalidParameterError(
            f"{what} '{path}': larger than {MAX_FILE_BYTES // 2**20} MiB (emsopt.limits."
            "MAX_FILE_BYTES); is it the right file?"
        )
    return data


def read_text(path, what: str) -> str:
    """:func:`read_bytes` decoded as UTF-8 (a byte-order mark accepted).

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    what : str
        What the file is ("CSV route", "scenario", ...), for the message.

    Returns
    -------
    str
        The file's text.

    Raises
    ------
    InvalidParameterError
        Naming the file, where it is larger than ``MAX_FILE_BYTES``, or naming the file and
        the first bad byte, where it is not UTF-8.
    OSError
        Where the file cannot be opened or read (the caller's to report).
    """
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidParameterError(
            f"{what} '{path}': not a UTF-8 text file (byte {exc.start} is "
            f"0x{data[exc.start]:02x}); save it as UTF-8"
        ) from None


def check_size(key: str, size: float, limit: int, what: str, hint: str = "") -> int:
    """A size derived from input, checked against a limit before anything is allocated.

    Parameters
    ----------
    key : str
        The input key the size comes from, named in the message.
    size : int or float
        The size the input would make (a float may be infinite or NaN, both refused).
    limit : int
        The largest size allowed (one of this module's ``MAX_*`` constants, named in the
        message, or any other number).
    what : str
        What is counted ("position stages", "seeds", ...).
    hint : str, optional
        How to stay within the limit, appended to the message.

    Returns
    -------
    int
        ``size`` as an int.

    Raises
    ------
    InvalidParameterError
        Naming ``key``, the size and the limit, where ``size`` is beyond ``limit``.
    """
    too_big = size > limit if isinstance(size, int) else (not math.isfinite(size) or size > limit)
    if too_big:
        if isinstance(size, int):
            shown = f"{size:,}" if size < 10**30 else f"about 1e{len(str(size)) - 1}"
        else:
            shown = f"{size:,.0f}" if math.isfinite(size) and size < 1e30 else f"{size:g}"
        name = {MAX_STAGES: "MAX_STAGES", MAX_ROUTE_POINTS: "MAX_ROUTE_POINTS",
                MAX_DP_CELLS: "MAX_DP_CELLS", MAX_FAMILY_SEEDS: "MAX_FAMILY_SEEDS"}.get(limit)  # fmt: skip
        where = f" (emsopt.limits.{name})" if name else ""
        raise InvalidParameterError(
            f"{key}: this would make {shown} {what}; the limit is {limit:,}{where}"
            + (f"; {hint}" if hint else "")
        )
    return int(size)


def check_range(what: str, values, low: float, high: float, unit: str, source: str = "") -> None:
    """Check that every value is within [low, high].

    Parameters
    ----------
    what : str
        What the values are ("speed", "grade", ...), for the message.
    values : array_like
        The values, flattened (NaN is out of range).
    low : float
        Smallest valid value, in ``unit``.
    high : float
        Largest valid value, in ``unit``.
    unit : str
        The values' unit, for the message.
    source : str, optional
        The file or route, put in front of the message.

    Raises
    ------
    InvalidRouteError
        Naming the first bad index and value, and the valid range.
    """
    a = np.asarray(values, dtype=float).ravel()
    with np.errstate(invalid="ignore"):
        bad = np.flatnonzero(~((a >= low) & (a <= high)))
    if bad.size:
        i = int(bad[0])
        where = f"{source}: " if source else ""
        raise InvalidRouteError(
            f"{where}{what} at index {i} is {a[i]:.6g} {unit}; valid is {low:g} to {high:g} {unit}"
        )
