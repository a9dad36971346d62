"""Route readers: bundled drive cycles, CSV files and GPX tracks (architecture.md section 3).

* Drive cycle (time, speed, grade or elevation): distance by the trapezoid rule (exact for
  constant acceleration between samples); a run of zero-speed samples becomes one stop with its
  dwell time; grade given as rise over run is converted with atan.
* CSV: ``time_s`` + speed (a cycle), or ``distance_m``/``distance_km`` + speed (a profile along
  the road, optional ``dwell_s`` at points of zero speed); speed as ``speed_mps`` or
  ``speed_kmh``; optional ``elevation_m`` or ``grade`` (rise over run) or ``grade_pct``.
* GPX: lat/lon/elevation; speed from timestamps, from a per-point ``<speed>``, or a constant
  cruise speed. Horizontal distance is the WGS-84 geodesic (Vincenty's inverse formula); the
  elevation is smoothed over a distance window before the grade is taken from it.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
from importlib import resources
from pathlib import Path

import numpy as np
from numba import njit

from .errors import EmsoptError, InvalidRouteError, UnknownNameError
from .limits import MAX_DURATION_S, MAX_GRADE, MAX_SPEED_MPS, MIN_STAGE_S, check_range, read_text
from .route import Route
from .route import finite_array as _column

CYCLE_ALIASES = {
    "vecto-urban": "vecto_urban_bus_13m",
    "vecto_urban": "vecto_urban_bus_13m",
    "wltc": "wltc_class3b",
    "wltc3b": "wltc_class3b",
}


def bundled_names(folder: str, suffix: str) -> list[str]:
    """Names of the files with ``suffix`` in emsopt/data/<folder>, without the suffix.

    Parameters
    ----------
    folder : str
        The folder of emsopt/data ("cycles", "parameters", "scenarios").
    suffix : str
        The file suffix (".csv", ".toml").

    Returns
    -------
    list of str
        The names, sorted.
    """
    base = resources.files("emsopt") / "data" / folder
    return sorted(p.name[: -len(suffix)] for p in base.iterdir() if p.name.endswith(suffix))


def bundled_cycles() -> list[str]:
    """Names of the drive cycles shipped with emsopt (see emsopt/data/cycles/README.md).

    Returns
    -------
    list of str
        The names :func:`load_cycle` takes, sorted.

    Examples
    --------
    >>> import emsopt
    >>> "udds" in emsopt.bundled_cycles()
    True
    """
    return bundled_names("cycles", ".csv")


def load_cycle(name: str) -> Route:
    """A bundled drive cycle by name (``emsopt.readers.bundled_cycles()`` lists them).

    Parameters
    ----------
    name : str
        A bundled cycle's name, or an alias (``vecto-urban``, ``vecto_urban``, ``wltc``,
        ``wltc3b``).

    Returns
    -------
    Route
        The cycle as a route, named by the cycle.

    Raises
    ------
    UnknownNameError
        For a name that is not a bundled cycle (the message lists them).

    Examples
    --------
    >>> import emsopt
    >>> emsopt.load_cycle("wltc").name
    'wltc_class3b'
    """
    key = CYCLE_ALIASES.get(name, name)
    names = bundled_cycles()
    if key not in names:
        raise UnknownNameError(
            f"unknown drive cycle '{name}'; bundled cycles are: {', '.join(names)}"
        )
    text = (resources.files("emsopt") / "data" / "cycles" / f"{key}.csv").read_text()
    route = _read_csv_text(text, source=f"bundled cycle {key} (emsopt/data/cycles/README.md)")
    object.__setattr__(route, "name", key)
    return route


# --------------------------------------------------------------------------------------------
# Drive cycles
# --------------------------------------------------------------------------------------------
def from_cycle(
    time_s, speed_mps, grade=None, elevation_m=None, *, name="cycle", source=""
) -> Route:
    """A route from a drive cycle sampled in time.

    Distance by the trapezoid rule (exact for constant acceleration between samples); a run
    of zero-speed samples becomes one stop with its dwell time; the grade is converted with
    atan (module docstring).

    Parameters
    ----------
    time_s : array_like
        Sample times [s], strictly increasing, at least 2.
    speed_mps : array_like
        Speed at each sample [m/s], >= 0.
    grade : array_like, optional
        Rise over run at each sample [-] (0.05 = 5 %).
    elevation_m : array_like, optional
        Elevation at each sample [m] (not with grade). Without either, the route is flat.
    name : str, default "cycle"
        The route's name, also put in front of error messages.
    source : str, optional
        Where the cycle came from.

    Returns
    -------
    Route
        The route along the road.

    Raises
    ------
    InvalidRouteError
        For samples that are not a physical cycle (fewer than 2, lengths that differ, a value
        that is not finite or out of range, time that does not increase, a negative speed,
        both grade and elevation, a vehicle that never moves); the message names the index
        and the value.

    Examples
    --------
    >>> from emsopt import from_cycle
    >>> route = from_cycle([0, 1, 2, 3], [0.0, 2.0, 2.0, 0.0], grade=[0.0, 0.02, 0.02, 0.0])
    >>> route.length_m
    4.0
    """
    t = _column("time_s", time_s)
    v = _column("speed_mps", speed_mps)
    if t.size < 2:
        raise InvalidRouteError(f"{name}: {t.size} sample(s); a drive cycle needs at least 2")
    if v.size != t.size:
        raise InvalidRouteError(f"{name}: {t.size} times but {v.size} speeds")
    check_range("time", t - t[0], 0.0, MAX_DURATION_S, "s after the first sample", name)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InvalidRouteError(
            f"{name}: time does not increase at index {i} ({t[i]} s after {t[i - 1]} s); "
            "valid is strictly increasing time"
        )
    _check_speed(name, v)
    ds = 0.5 * (v[:-1] + v[1:]) * np.diff(t)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    z = _elevation(name, ds, grade, elevation_m)
    return _collapse_standstill(s, v, z, np.diff(t), name=name, source=source)


def _elevation(name, ds, grade, elevation_m):
    """Elevation at the points [m]: given, or integrated from the grade (rise over run, the
    mean of a segment's two ends, converted with atan); flat where neither is given."""
    if grade is not None and elevation_m is not None:
        raise InvalidRouteError(f"{name}: give either grade or elevation, not both")
    if elevation_m is not None:
        z = _column("elevation_m", elevation_m)
        if z.size != ds.size + 1:
            raise InvalidRouteError(f"{name}: {z.size} elevations for {ds.size + 1} points")
        return z
    g = np.zeros(ds.size + 1) if grade is None else _column("grade", grade)
    if g.size != ds.size + 1:
        raise InvalidRouteError(f"{name}: {g.size} grades for {ds.size + 1} points")
    check_range("grade", g, -MAX_GRADE, MAX_GRADE, "(rise over run)", name)
    theta = np.arctan(0.5 * (g[:-1] + g[1:]))
    return np.concatenate([[0.0], np.cumsum(ds * np.sin(theta))])


@njit(cache=True)
def _standstill_runs(s, dt):
    """The kept samples and the stops of _collapse_standstill (a loop over the samples,
    compiled: a route of 1e6 samples took 7 s in Python)."""
    n = s.size
    keep = np.empty(n, dtype=np.int64)
    stops_s = np.empty(n)
    stops_dwell = np.empty(n)
    nk, ns = 1, 0
    keep[0] = 0
    dwell = 0.0
    for i in range(1, n):
        last = s[keep[nk - 1]]
        if s[i] - last <= 1e-9 * max(1.0, abs(s[i])):
            dwell += dt[i - 1]
            continue
        if dwell > 0:
            stops_s[ns] = last
            stops_dwell[ns] = dwell
            ns += 1
            dwell = 0.0
        keep[nk] = i
        nk += 1
    if dwell > 0:
        stops_s[ns] = s[keep[nk - 1]]
        stops_dwell[ns] = dwell
        ns += 1
    return keep[:nk].copy(), stops_s[:ns].copy(), stops_dwell[:ns].copy()


def _collapse_standstill(s, v, z, dt, *, name, source) -> Route:
    """Merge samples that do not move (ds = 0) into one knot and a stop with their dwell."""
    keep, stops_s, stops_dwell = _standstill_runs(np.asarray(s, dtype=float),
                                                  np.asarray(dt, dtype=float))  # fmt: skip
    if keep.size < 2:
        raise InvalidRouteError(f"{name}: the vehicle never moves; a route needs distance > 0")
    v_k = v[keep].copy()
    # stop knots have speed 0 by construction (both neighbours were 0)
    v_k[np.searchsorted(s[keep], stops_s)] = 0.0
    return Route(
        s_m=s[keep],
        v_mps=v_k,
        z_m=z[keep],
        stop_s_m=stops_s,
        stop_dwell_s=stops_dwell,
        name=name,
        source=source,
    )


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------
def read_csv(path, *, name: str | None = None) -> Route:
    """A route from a CSV file (columns as in the module docstring).

    ``time_s`` + speed is a drive cycle (read as :func:`from_cycle` does), ``distance_m`` or
    ``distance_km`` + speed a profile along the road (read as :func:`from_profile` does).

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file (at most ``limits.MAX_FILE_BYTES``, UTF-8).
    name : str, optional
        The route's name (default: the file's stem).

    Returns
    -------
    Route
        The route.

    Raises
    ------
    InvalidRouteError
        For a file that cannot be read or is not a route (no header of known columns, an
        unknown or repeated column, a field that is not a number, no speed column, both
        grade and elevation, ...), or a route that is not physical; the message names the
        row and column.
    InvalidParameterError
        For a file larger than ``limits.MAX_FILE_BYTES`` or not UTF-8.
    """
    path = _path(path, "CSV route")
    try:  # at most limits.MAX_FILE_BYTES; a byte-order mark (spreadsheet exports) accepted
        text = read_text(path, "CSV route")
    except OSError as exc:
        raise InvalidRouteError(f"cannot read CSV route '{path}': {exc.strerror}") from None
    route = _read_csv_text(text, source=str(path))
    object.__setattr__(route, "name", name or path.stem)
    return route


def _exact_columns(text: str, source: str) -> dict:
    """The columns of any CSV the csv module reads, field by field (the reference reader,
    whose errors name the row and column)."""
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:  # a field longer than the csv module's limit, a NUL byte
        raise InvalidRouteError(f"{source}: not a readable CSV ({exc})") from None
    rows = [r for r in rows if r and any(c.strip() for c in r) and not r[0].startswith("#")]
    if not rows:
        raise InvalidRouteError(f"{source}: empty CSV; expected a header and at least 2 rows")
    header = [h.strip() for h in rows[0]]
    _check_header(header, source)
    data = {h: [] for h in header}
    for line_no, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InvalidRouteError(
                f"{source}: row {line_no} has {len(row)} fields, the header has {len(header)}"
            )
        for h, cell in zip(header, row):
            try:
                data[h].append(float(cell))
            except ValueError:
                raise InvalidRouteError(
                    f"{source}: row {line_no}, column '{h}': '{cell}' is not a number"
                ) from None
    return {h: np.array(vals) for h, vals in data.items()}


_CSV_COLUMNS = frozenset({
    "time_s", "distance_m", "distance_km", "speed_mps", "speed_kmh",
    "elevation_m", "grade", "grade_pct", "dwell_s",
})  # fmt: skip


def _check_header(header, source) -> None:
    known = _CSV_COLUMNS
    unknown = [h for h in header if h not in known]
    if unknown and len(unknown) == len(header):  # not a header at all: quote none of it
        raise InvalidRouteError(
            f"{source}: the first line is not a header of known columns; a route CSV starts "
            f"with a header of {', '.join(sorted(known))}"
        )
    if unknown:
        shown = unknown[0] if len(unknown[0]) <= 32 else unknown[0][:29] + "..."
        close = difflib.get_close_matches(unknown[0], sorted(known), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise InvalidRouteError(
            f"{source}: unknown column {shown!r}{hint}; valid columns are "
            f"{', '.join(sorted(known))}"
        )
    if len(set(header)) != len(header):
        twice = next(h for h in header if header.count(h) > 1)
        raise InvalidRouteError(f"{source}: the column '{twice[:32]}' appears twice in the header")


def _fast_columns(text: str, source: str):
    """The columns of a plain CSV (no quotes, every field a finite number, every row as long
    as the header) parsed by pandas' C reader: {header: array}, or None for any other file,
    which the exact reader below then reads (and names the row and column of what is wrong).
    The same rows are kept as there: blank rows, rows of empty fields and rows whose first
    field starts with '#' are skipped."""
    if '"' in text or "\r" in text.replace("\r\n", "\n") or "\x00" in text:
        return None
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    lines = [ln for ln in lines if not ln.startswith("#") and ln.replace(",", "").strip()]
    if len(lines) < 2:
        return None
    header = [h.strip() for h in lines[0].split(",")]
    _check_header(header, source)
    import pandas as pd

    try:
        df = pd.read_csv(io.StringIO("\n".join(lines[1:])), header=None, names=range(len(header)),
                         dtype=float, engine="c", skip_blank_lines=False,
                         skipinitialspace=True)  # fmt: skip
    except Exception:  # a field that is not a number, a row too long: the exact reader says so
        return None
    arr = df.to_numpy(dtype=float)
    if arr.shape != (len(lines) - 1, len(header)) or not np.all(np.isfinite(arr)):
        return None  # a short row (NaN), a non-finite value: the exact reader says which
    return {h: arr[:, i].copy() for i, h in enumerate(header)}


def _read_csv_text(text: str, *, source: str) -> Route:
    cols = _fast_columns(text, source)
    if cols is None:
        cols = _exact_columns(text, source)
    for h, a in cols.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InvalidRouteError(
                f"{source}: column '{h}', data row {bad[0] + 1} is {a[bad[0]]}; valid is a finite number"
            )
    if "speed_mps" in cols and "speed_kmh" in cols:
        raise InvalidRouteError(f"{source}: give speed_mps or speed_kmh, not both")
    if "speed_mps" in cols:
        v = cols["speed_mps"]
    elif "speed_kmh" in cols:
        v = cols["speed_kmh"] / 3.6
    else:
        raise InvalidRouteError(f"{source}: no speed column; add speed_mps or speed_kmh")
    if "grade" in cols and "grade_pct" in cols:
        raise InvalidRouteError(f"{source}: give grade or grade_pct, not both")
    grade = cols.get("grade", cols["grade_pct"] / 100 if "grade_pct" in cols else None)
    elevation = cols.get("elevation_m")
    if grade is not None and elevation is not None:
        raise InvalidRouteError(f"{source}: give either a grade or an elevation column, not both")
    if "time_s" in cols:
        if "distance_m" in cols or "distance_km" in cols or "dwell_s" in cols:
            raise InvalidRouteError(
                f"{source}: a time-based CSV (time_s) takes no distance or dwell column"
            )
        return from_cycle(cols["time_s"], v, grade, elevation, name=source, source=source)
    if "distance_m" in cols:
        s = cols["distance_m"]
    elif "distance_km" in cols:
        s = cols["distance_km"] * 1000.0
    else:
        raise InvalidRouteError(
            f"{source}: no time_s or distance column; add time_s (a drive cycle) or "
            "distance_m (a profile along the road)"
        )
    return from_profile(
        s, v, grade, elevation, dwell_s=cols.get("dwell_s"), name=source, source=source
    )


def from_profile(
    distance_m, speed_mps, grade=None, elevation_m=None, *, dwell_s=None, name="profile", source=""
) -> Route:
    """A route from a speed profile along the road (distance strictly increasing).

    Parameters
    ----------
    distance_m : array_like
        Distance along the road at each point [m], strictly increasing, at least 2 points.
    speed_mps : array_like
        Speed at each point [m/s], >= 0.
    grade : array_like, optional
        Rise over run at each point [-] (0.05 = 5 %).
    elevation_m : array_like, optional
        Elevation at each point [m] (not with grade). Without either, the route is flat.
    dwell_s : array_like, optional
        Dwell time at each point [s]: 0 (no stop) or at least ``limits.MIN_STAGE_S``, and
        only at points of speed 0.
    name : str, default "profile"
        The route's name, also put in front of error messages.
    source : str, optional
        Where the profile came from.

    Returns
    -------
    Route
        The route, with a stop at every point with a dwell.

    Raises
    ------
    InvalidRouteError
        For a profile that is not physical (fewer than 2 points, lengths that differ, a
        value that is not finite or out of range, a negative speed, a dwell where the speed
        is not 0, distance that does not increase, ...); the message names the index and the
        value.

    Examples
    --------
    >>> from emsopt import from_profile
    >>> route = from_profile([0.0, 50.0, 100.0], [0.0, 10.0, 0.0], dwell_s=[20.0, 0.0, 0.0])
    >>> route.dwell_time_s
    20.0
    """
    s = _column("distance_m", distance_m)
    v = _column("speed_mps", speed_mps)
    if s.size < 2:
        raise InvalidRouteError(f"{name}: {s.size} point(s); a route needs at least 2 points")
    _check_speed(name, v)
    z = _elevation(name, np.diff(s), grade, elevation_m)
    stops_s, stops_dwell = np.zeros(0), np.zeros(0)
    if dwell_s is not None:
        d = _column("dwell_s", dwell_s)
        if d.size != s.size:
            raise InvalidRouteError(f"{name}: {d.size} dwell times for {s.size} points")
        check_range("dwell", d, 0.0, MAX_DURATION_S, "s", name)
        short = np.flatnonzero((d > 0) & (d < MIN_STAGE_S))
        if short.size:
            raise InvalidRouteError(
                f"{name}: dwell at index {short[0]} is {d[short[0]]:.3g} s; valid is 0 (no stop) "
                f"or at least {MIN_STAGE_S:g} s"
            )
        bad = np.flatnonzero((d > 0) & (v > 0))
        if bad.size:
            raise InvalidRouteError(
                f"{name}: dwell {d[bad[0]]} s at index {bad[0]} where the speed is "
                f"{v[bad[0]]} m/s; a dwell needs speed 0"
            )
        stops_s, stops_dwell = s[d > 0], d[d > 0]
    return Route(s, v, z, stops_s, stops_dwell, name=name, source=source)


# --------------------------------------------------------------------------------------------
# GPX
# --------------------------------------------------------------------------------------------
def read_gpx(
    path,
    *,
    cruise_speed_kmh: float | None = None,
    smoothing_m: float = 50.0,
    stop_speed_mps: float = 0.5,
    name: str | None = None,
) -> Route:
    """A route from a GPX track (or route) with elevation.

    Speed comes from the timestamps, else from a ``<speed>`` per point [m/s], else from
    ``cruise_speed_kmh`` (constant speed all along). With timestamps, a leg slower than
    ``stop_speed_mps`` is standstill: its time becomes a dwell and its distance (GPS jitter) is
    dropped; a moving leg between two standstills gets a triangular speed profile with the same
    mean speed. Elevation is smoothed by a centred moving average over ``smoothing_m`` metres.
    Horizontal distance is the WGS-84 geodesic (``readers.geodesic_distance_m``).

    Parameters
    ----------
    path : str or pathlib.Path
        The GPX file (at most ``limits.MAX_FILE_BYTES``, UTF-8); every point needs an
        ``<ele>``.
    cruise_speed_kmh : float, optional
        Constant speed [km/h] for a GPX without timestamps or speeds, > 0 (required there).
    smoothing_m : float, default 50.0
        Elevation smoothing window [m]: 0 (no smoothing) or 1 to 1e6.
    stop_speed_mps : float, default 0.5
        With timestamps: legs slower than this are standstill [m/s], 0 to 10.
    name : str, optional
        The route's name (default: the file's stem).

    Returns
    -------
    Route
        The route, with the track's latitude and longitude for drawing.

    Raises
    ------
    InvalidRouteError
        For a file that cannot be read or is malformed GPX, fewer than 2 points, a point
        without elevation, a latitude, longitude, elevation or time out of range, no speed
        source, or an option out of range.
    InvalidParameterError
        For a file larger than ``limits.MAX_FILE_BYTES`` or not UTF-8, or a smoothing
        window that would resample the route to more than ``limits.MAX_ROUTE_POINTS``
        points.
    """
    path = _path(path, "GPX route")
    label = name or path.stem
    try:
        text = read_text(path, "GPX route")
    except EmsoptError:
        raise
    except OSError as exc:
        raise InvalidRouteError(f"cannot read GPX '{path}': {exc.strerror}") from None
    lat, lon, ele, times, speeds = _gpx_points(text, path)
    del text
    for what, values, lo, hi, unit in (("latitude", lat, -90.0, 90.0, "degrees"),
                                       ("longitude", lon, -180.0, 180.0, "degrees"),
                                       ("elevation (<ele>)", ele, -500.0, 9000.0, "m")):  # fmt: skip
        check_range(f"{what} of point", values, lo, hi, unit, str(path))
    dx = geodesic_distance_m(lat[:-1], lon[:-1], lat[1:], lon[1:])
    x = np.concatenate([[0.0], np.cumsum(dx)])
    if x[-1] <= 0:
        raise InvalidRouteError(
            f"{path}: all points are at the same place; the route has no length"
        )
    z = smooth_elevation(x, ele, smoothing_m)
    source = f"GPX {path}"
    if times is not None:
        t = times
        if (
            isinstance(stop_speed_mps, bool)
            or not isinstance(stop_speed_mps, (int, float))
            or not (0.0 <= stop_speed_mps <= 10.0)
        ):
            raise InvalidRouteError(f"stop_speed_mps: got {stop_speed_mps!r}; valid is 0 to 10 m/s")
        return _gpx_timed(x, z, t, stop_speed_mps, label, source, lat, lon, path)
    if speeds is not None:
        keep = np.concatenate([[True], dx > 0])
        v = speeds[keep]
        xs, zs = x[keep], z[keep]
        s = _along_road(xs, zs)
        return _with_track(from_profile(s, v, elevation_m=zs, name=label, source=source), lat, lon)
    if cruise_speed_kmh is None:
        raise InvalidRouteError(
            f"{path}: the GPX has neither timestamps nor a speed per point; give a constant "
            "cruise speed (cruise_speed_kmh, CLI/scenario key route.cruise_speed_kmh)"
        )
    if (
        isinstance(cruise_speed_kmh, bool)
        or not isinstance(cruise_speed_kmh, (int, float))
        or not (0 < cruise_speed_kmh <= MAX_SPEED_MPS * 3.6 and math.isfinite(cruise_speed_kmh))
    ):
        raise InvalidRouteError(f"cruise_speed_kmh: got {cruise_speed_kmh}, valid is > 0")
    keep = np.concatenate([[True], dx > 0])
    xs, zs = x[keep], z[keep]
    s = _along_road(xs, zs)
    v = np.full(s.size, cruise_speed_kmh / 3.6)
    return _with_track(from_profile(s, v, elevation_m=zs, name=label, source=source), lat, lon)


GPX_CHUNK_CHARS = 1 << 20  # the GPX text is fed to the XML parser in pieces of this size


def _gpx_points(text: str, path):
    """The points of a GPX document, streamed (xml.etree's pull parser, each point's element
    cleared once read): those of its tracks (every segment, in order), else of its routes. Returns arrays
    (lat, lon, ele) and, where every point has one, the times [s after the first point] and
    the ``<speed>`` [m/s] (GPX 1.0), else None for each. Errors name the point."""
    import xml.etree.ElementTree as ET

    parser = ET.XMLPullParser(events=("end",))
    cols = ([], [])  # track points, route points: (lat, lon, ele, time, speed) strings
    kind_of = {}  # tag -> 0 (trkpt), 1 (rtept) or None, whatever the namespace
    name_of = {}  # a child's tag -> its local name

    def kind(tag):
        if tag not in kind_of:
            kind_of[tag] = {"trkpt": 0, "rtept": 1}.get(tag.rsplit("}", 1)[-1])
        return kind_of[tag]

    def local(tag):
        if tag not in name_of:
            name_of[tag] = tag.rsplit("}", 1)[-1]
        return name_of[tag]

    def read(events):
        for _, el in events:
            k = kind(el.tag)
            if k is None:
                continue
            child = {local(c.tag): c.text for c in el}
            cols[k].append((el.get("lat"), el.get("lon"), child.get("ele"),
                            child.get("time"), child.get("speed")))  # fmt: skip
            el.clear()  # the point is read: its element keeps nothing

    try:
        for i in range(0, len(text), GPX_CHUNK_CHARS):
            parser.feed(text[i : i + GPX_CHUNK_CHARS])
            read(parser.read_events())
        parser.close()
        read(parser.read_events())
    except ET.ParseError as exc:
        raise InvalidRouteError(f"{path}: malformed GPX ({exc})") from None
    rows = cols[0] or cols[1]
    if len(rows) < 2:
        raise InvalidRouteError(f"{path}: {len(rows)} point(s); a GPX route needs at least 2")
    lat_s, lon_s, ele_s, time_s, speed_s = zip(*rows)
    del rows

    def numbers(values, what):
        try:
            return np.array(values, dtype=float)
        except (TypeError, ValueError):
            for i, v in enumerate(values):
                try:
                    float(v)
                except (TypeError, ValueError):
                    raise InvalidRouteError(
                        f"{path}: {what} of point {i} is {v!r}, not a number"
                    ) from None
            raise

    for what, values in (("lat", lat_s), ("lon", lon_s)):
        if None in values:
            raise InvalidRouteError(
                f"{path}: point {values.index(None)} has no '{what}' attribute; a GPX point "
                "needs lat and lon"
            )
    if None in ele_s:
        raise InvalidRouteError(
            f"{path}: point {ele_s.index(None)} has no elevation (<ele>); emsopt needs the "
            "elevation of every point to compute the grade"
        )
    lat, lon, ele = (
        numbers(lat_s, "latitude"),
        numbers(lon_s, "longitude"),
        numbers(ele_s, "elevation (<ele>)"),
    )
    times = None
    if None not in time_s:
        import pandas as pd

        try:
            stamps = pd.to_datetime(pd.Series(time_s, dtype=object).str.strip(), utc=True,
                                    format="ISO8601")  # fmt: skip
        except (ValueError, TypeError):
            for i, v in enumerate(time_s):
                try:
                    pd.to_datetime(v.strip(), utc=True, format="ISO8601")
                except (ValueError, TypeError):
                    raise InvalidRouteError(
                        f"{path}: time of point {i} is {v!r}; valid is an ISO 8601 time "
                        "(2024-05-01T08:00:00Z)"
                    ) from None
            raise
        times = (stamps - stamps.iloc[0]).dt.total_seconds().to_numpy(dtype=float)
    speeds = None
    if None not in speed_s:
        speeds = numbers(speed_s, "speed (<speed>)")
    return lat, lon, ele, times, speeds


def _with_track(route: Route, lat, lon) -> Route:
    object.__setattr__(route, "lat_deg", lat)
    object.__setattr__(route, "lon_deg", lon)
    return route


def _along_road(x, z):
    """Distance along the road from horizontal distance x and elevation z."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])


def _path(path, what: str) -> Path:
    if not isinstance(path, (str, Path)) or not str(path):
        raise InvalidRouteError(f"{what}: expected a file path, got {path!r}")
    return Path(path)


def _gpx_timed(x, z, t, stop_speed, label, source, lat, lon, path) -> Route:
    check_range("time of point", t, 0.0, MAX_DURATION_S, "s after the first point", str(path))
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        raise InvalidRouteError(
            f"{path}: timestamp of point {bad[0] + 1} does not come after point {bad[0]}; "
            "valid is strictly increasing time"
        )
    dx = np.diff(x)
    moving = dx / dt >= stop_speed
    if not moving.any():
        raise InvalidRouteError(f"{path}: the track never moves faster than {stop_speed} m/s")
    # Knot positions: horizontal distance with standstill legs removed; a standstill leg's
    # time is a dwell at the knot it starts from (the number of moving legs before it)
    xs = np.concatenate(([0.0], np.cumsum(dx[moving])))
    zs = np.concatenate(([z[0]], z[1:][moving]))
    w = dx[moving] / dt[moving]
    n = xs.size
    knot = np.cumsum(moving)  # a standstill leg i starts from knot cumsum(moving)[i]
    dwell = np.bincount(knot[~moving], weights=dt[~moving], minlength=n)  # in leg order
    stopped = np.zeros(n, dtype=bool)
    stopped[knot[~moving]] = True
    s = _along_road(xs, zs)
    w = w * np.diff(s) / np.diff(xs)  # leg speed along the road
    # a knot's speed: the mean of its legs' speeds (one at the ends), 0 at a standstill
    v = np.empty(n)
    v[0], v[-1] = w[0], w[-1]
    v[1:-1] = (w[:-1] + w[1:]) / 2
    v[stopped] = 0.0
    # a moving leg between two zero-speed knots: triangle profile with the same mean speed
    tri = np.flatnonzero((v[:-1] == 0) & (v[1:] == 0))
    s_out = np.insert(s, tri + 1, 0.5 * (s[tri] + s[tri + 1]))
    v_out = np.insert(v, tri + 1, 2.0 * w[tri])
    z_out = np.insert(zs, tri + 1, 0.5 * (zs[tri] + zs[tri + 1]))
    stop_s, stop_dwell = s[stopped], dwell[stopped]
    route = Route(s_out, v_out, z_out, stop_s, stop_dwell, name=label, source=source)
    return _with_track(route, lat, lon)


def smooth_elevation(x, z, window_m: float):
    """Centred moving average of z over a distance window (resampled at <= 1 m).

    The window is at least 1 m (the resampled route has at most limits.MAX_ROUTE_POINTS
    points) and at most the route's length.

    Parameters
    ----------
    x : numpy.ndarray
        Horizontal distance of the points [m], increasing.
    z : numpy.ndarray
        Elevation of the points [m].
    window_m : float
        Window [m]: 0 (no smoothing) or 1 to 1e6.

    Returns
    -------
    numpy.ndarray
        The smoothed elevation at ``x`` [m].

    Raises
    ------
    InvalidRouteError
        For a window that is not 0 or a number in 1 to 1e6.
    InvalidParameterError
        Where the resampled route would have more than limits.MAX_ROUTE_POINTS points.
    """
    from .limits import MAX_ROUTE_POINTS, check_size

    if (
        isinstance(window_m, bool)
        or not isinstance(window_m, (int, float, np.floating))
        or not (math.isfinite(window_m) and (window_m == 0 or 1.0 <= window_m <= 1e6))
    ):
        raise InvalidRouteError(
            f"smoothing_m: got {window_m!r}; valid is 0 (no smoothing) or 1 to 1e6 m"
        )
    if window_m == 0:
        return np.asarray(z, float)
    check_size("smoothing_m", (x[-1] - x[0]) / min(1.0, window_m / 10.0), MAX_ROUTE_POINTS,
               "resampled points", "the route is too long for this window")  # fmt: skip
    step = min(1.0, window_m / 10.0)
    grid = np.arange(x[0], x[-1] + step, step)
    zg = np.interp(grid, x, z)
    half = max(1, int(round(window_m / step / 2)))
    padded = np.concatenate([np.full(half, zg[0]), zg, np.full(half, zg[-1])])
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    smooth = np.convolve(padded, kernel, mode="valid")
    return np.interp(x, grid, smooth)


_WGS84_A = 6378137.0
_WGS84_F = 1 / 298.257223563


def geodesic_distance_m(lat1, lon1, lat2, lon2, *, iterations: int = 200):
    """Distance on the WGS-84 ellipsoid between points (Vincenty 1975, inverse formula).

    Falls back to the spherical haversine where Vincenty does not converge (nearly antipodal
    points, never consecutive track points).

    Parameters
    ----------
    lat1 : float or array_like
        Latitude of the first points [degrees].
    lon1 : float or array_like
        Longitude of the first points [degrees].
    lat2 : float or array_like
        Latitude of the second points [degrees].
    lon2 : float or array_like
        Longitude of the second points [degrees].
    iterations : int, default 200
        Largest number of Vincenty iterations [-].

    Returns
    -------
    numpy.ndarray
        Distance [m] between each pair of points.
    """
    a, f = _WGS84_A, _WGS84_F
    b = a * (1 - f)
    phi1, phi2 = np.radians(np.asarray(lat1, float)), np.radians(np.asarray(lat2, float))
    L = np.radians(np.asarray(lon2, float) - np.asarray(lon1, float))
    U1 = np.arctan((1 - f) * np.tan(phi1))
    U2 = np.arctan((1 - f) * np.tan(phi2))
    sU1, cU1, sU2, cU2 = np.sin(U1), np.cos(U1), np.sin(U2), np.cos(U2)
    lam = L.copy()
    for _ in range(iterations):
        sl, cl = np.sin(lam), np.cos(lam)
        sin_sigma = np.sqrt((cU2 * sl) ** 2 + (cU1 * sU2 - sU1 * cU2 * cl) ** 2)
        cos_sigma = sU1 * sU2 + cU1 * cU2 * cl
        sigma = np.arctan2(sin_sigma, cos_sigma)
        with np.errstate(invalid="ignore", divide="ignore"):
            sin_alpha = np.where(sin_sigma > 0, cU1 * cU2 * sl / sin_sigma, 0.0)
            cos2_alpha = 1 - sin_alpha**2
            cos_2sm = np.where(cos2_alpha > 0, cos_sigma - 2 * sU1 * sU2 / cos2_alpha, 0.0)
        C = f / 16 * cos2_alpha * (4 + f * (4 - 3 * cos2_alpha))
        lam_new = L + (1 - C) * f * sin_alpha * (
            sigma + C * sin_sigma * (cos_2sm + C * cos_sigma * (-1 + 2 * cos_2sm**2))
        )
        done = np.all(np.abs(lam_new - lam) < 1e-12)
        lam = lam_new
        if done:
            break
    u2 = cos2_alpha * (a**2 - b**2) / b**2
    A = 1 + u2 / 16384 * (4096 + u2 * (-768 + u2 * (320 - 175 * u2)))
    B = u2 / 1024 * (256 + u2 * (-128 + u2 * (74 - 47 * u2)))
    d_sigma = (
        B
        * sin_sigma
        * (
            cos_2sm
            + B
            / 4
            * (
                cos_sigma * (-1 + 2 * cos_2sm**2)
                - B / 6 * cos_2sm * (-3 + 4 * sin_sigma**2) * (-3 + 4 * cos_2sm**2)
            )
        )
    )
    dist = b * A * (sigma - d_sigma)
    if not np.all(np.isfinite(dist)):
        hav = (
            2
            * 6371008.8
            * np.arcsin(
                np.sqrt(
                    np.sin((phi2 - phi1) / 2) ** 2
                    + np.cos(phi1) * np.cos(phi2) * np.sin(L / 2) ** 2
                )
            )
        )
        dist = np.where(np.isfinite(dist), dist, hav)
    return dist


def _check_speed(name, v):
    bad = np.flatnonzero(v < 0)
    if bad.size:
        raise InvalidRouteError(
            f"{name}: negative speed {v[bad[0]]} m/s at index {bad[0]}; valid is speed >= 0"
        )
    # a speed no road vehicle has (1e308 m/s overflowed the distance to a 0.01 km route)
    check_range("speed", v, 0.0, MAX_SPEED_MPS, "m/s", name)
