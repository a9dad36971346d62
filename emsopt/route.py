"""Route: where the vehicle goes and how fast (architecture.md section 3).

A route is a list of knots along the road: distance travelled s [m] (strictly increasing),
speed v [m/s] and elevation z [m], plus stops (a position and a dwell time). Between two knots
the acceleration is constant, so v^2 is linear in s, the travel time of a segment is
2 ds / (v_i + v_{i+1}) and v is linear in time: a 1 Hz drive cycle is represented exactly. The
grade between two knots is theta = asin(dz / ds), so the potential energy of a route is exactly
M g (z_end - z_start).

Readers live in :mod:`emsopt.readers`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidRouteError


@dataclass(frozen=True)
class Route:
    """Knots (s [m], v [m/s], z [m]) and stops (position [m], dwell [s]).

    Between two knots the acceleration is constant (module docstring). The readers
    (:func:`load_cycle`, :func:`from_cycle`, :func:`from_profile`, :func:`read_csv`,
    :func:`read_gpx`) build routes from drive cycles, profiles and files.

    Parameters
    ----------
    s_m : array_like
        Distance along the road at each knot [m], strictly increasing, starting anywhere;
        at least 2 knots.
    v_mps : array_like
        Speed at each knot [m/s], >= 0; two consecutive knots may not both be 0.
    z_m : array_like
        Elevation at each knot [m]; ``abs(dz)`` <= ds between knots.
    stop_s_m : array_like, optional
        Standstill positions [m] (at knots with speed 0), increasing, within the route.
    stop_dwell_s : array_like, optional
        Dwell time at each stop [s], >= 0.
    name : str, default "route"
        A label.
    source : str, optional
        Where the route came from.
    lat_deg : array_like, optional
        Latitude of the track's points [degrees], for drawing (GPX routes).
    lon_deg : array_like, optional
        Longitude of the track's points [degrees], for drawing (GPX routes).

    Raises
    ------
    InvalidRouteError
        For a route that is not physical (fewer than 2 knots, arrays of different lengths, a
        value that is not finite, distance that does not increase, a negative speed, zero
        speed at both ends of a segment, ``abs(dz)`` > ds, a stop outside the route or where
        the speed is not 0, a negative dwell); the message names the index and the value.

    Examples
    --------
    >>> from emsopt import Route
    >>> route = Route(s_m=[0.0, 100.0, 200.0], v_mps=[0.0, 10.0, 0.0], z_m=[0.0, 1.0, 2.0],
    ...               stop_s_m=[200.0], stop_dwell_s=[30.0])
    >>> route.length_m, route.duration_s
    (200.0, 70.0)
    """

    s_m: np.ndarray
    v_mps: np.ndarray
    z_m: np.ndarray
    stop_s_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stop_dwell_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    name: str = "route"
    source: str = ""
    lat_deg: np.ndarray | None = None
    lon_deg: np.ndarray | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        s = finite_array("distance", self.s_m)
        v = finite_array("speed", self.v_mps)
        z = finite_array("elevation", self.z_m)
        if s.size < 2:
            raise InvalidRouteError(
                f"route '{self.name}': {s.size} point(s); a route needs at least 2 points "
                "with increasing distance"
            )
        if v.size != s.size or z.size != s.size:
            raise InvalidRouteError(
                f"route '{self.name}': {s.size} distances, {v.size} speeds, {z.size} elevations; "
                "give one of each per point"
            )
        ds = np.diff(s)
        bad = np.flatnonzero(ds <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InvalidRouteError(
                f"route '{self.name}': distance does not increase at index {i} "
                f"({s[i]} m after {s[i - 1]} m); valid is strictly increasing distance"
            )
        bad = np.flatnonzero(v < 0)
        if bad.size:
            raise InvalidRouteError(
                f"route '{self.name}': negative speed {v[bad[0]]} m/s at index {bad[0]}; "
                "valid is speed >= 0"
            )
        bad = np.flatnonzero((v[:-1] == 0) & (v[1:] == 0))
        if bad.size:
            i = int(bad[0])
            raise InvalidRouteError(
                f"route '{self.name}': speed is 0 at both ends of the {ds[i]:.3g} m segment "
                f"between index {i} and {i + 1}; the vehicle cannot cover distance at zero speed "
                "(give a speed > 0 or a dwell at one point)"
            )
        bad = np.flatnonzero(np.abs(np.diff(z)) > ds * (1 + 1e-12))
        if bad.size:
            i = int(bad[0])
            raise InvalidRouteError(
                f"route '{self.name}': elevation changes by {z[i + 1] - z[i]:.3g} m over "
                f"{ds[i]:.3g} m of road between index {i} and {i + 1}; valid is |dz| <= ds"
            )
        stop_s = np.asarray(self.stop_s_m, float).ravel()
        dwell = np.asarray(self.stop_dwell_s, float).ravel()
        if stop_s.size != dwell.size:
            raise InvalidRouteError(
                f"route '{self.name}': {stop_s.size} stop positions for {dwell.size} dwell times"
            )
        bad = np.flatnonzero(~np.isfinite(dwell) | (dwell < 0))
        if bad.size:
            raise InvalidRouteError(
                f"route '{self.name}': dwell time {dwell[bad[0]]} s at stop {bad[0]}; valid is >= 0"
            )
        if stop_s.size:
            if np.any(stop_s < s[0]) or np.any(stop_s > s[-1]) or np.any(np.diff(stop_s) < 0):
                raise InvalidRouteError(
                    f"route '{self.name}': stop positions must lie within the route "
                    f"[{s[0]}, {s[-1]}] m in increasing order"
                )
            v_at = self.speed_at(stop_s, _s=s, _v=v)
            bad = np.flatnonzero(v_at > 1e-9)
            if bad.size:
                raise InvalidRouteError(
                    f"route '{self.name}': stop {bad[0]} at {stop_s[bad[0]]} m, where the speed "
                    f"is {v_at[bad[0]]:.3g} m/s; a stop must be at a point with speed 0"
                )
        set_(self, "s_m", s)
        set_(self, "v_mps", v)
        set_(self, "z_m", z)
        set_(self, "stop_s_m", stop_s)
        set_(self, "stop_dwell_s", dwell)

    # --- profile ------------------------------------------------------------------------------
    @property
    def length_m(self) -> float:
        """Distance from the first to the last knot [m]."""
        return float(self.s_m[-1] - self.s_m[0])

    @property
    def theta_rad(self) -> np.ndarray:
        """Grade angle of each segment between knots [rad]: asin(dz / ds)."""
        return np.arcsin(np.clip(np.diff(self.z_m) / np.diff(self.s_m), -1.0, 1.0))

    @property
    def segment_time_s(self) -> np.ndarray:
        """Moving time of each segment between knots [s] (constant acceleration)."""
        return 2.0 * np.diff(self.s_m) / (self.v_mps[:-1] + self.v_mps[1:])

    @property
    def moving_time_s(self) -> float:
        """Time in motion [s]."""
        return float(self.segment_time_s.sum())

    @property
    def dwell_time_s(self) -> float:
        """Time at standstill [s]."""
        return float(self.stop_dwell_s.sum())

    @property
    def duration_s(self) -> float:
        """Moving plus dwell time [s]."""
        return self.moving_time_s + self.dwell_time_s

    @property
    def average_speed_mps(self) -> float:
        """Average speed in motion [m/s] (length / moving time)."""
        return self.length_m / self.moving_time_s

    def speed_at(self, s, _s=None, _v=None):
        """Speed at a distance along the road (v^2 linear between knots).

        Parameters
        ----------
        s : float or array_like
            Distance along the road [m].
        _s : numpy.ndarray, optional
            Internal: knot distances [m] to use instead of the route's (for the checks at
            construction).
        _v : numpy.ndarray, optional
            Internal: knot speeds [m/s] to use instead of the route's.

        Returns
        -------
        float or numpy.ndarray
            Speed [m/s], of the shape of ``s``.
        """
        s_k = self.s_m if _s is None else _s
        v_k = self.v_mps if _v is None else _v
        return np.sqrt(np.interp(s, s_k, v_k**2))

    def elevation_at(self, s):
        """Elevation at a distance along the road (linear between knots).

        Parameters
        ----------
        s : float or array_like
            Distance along the road [m].

        Returns
        -------
        float or numpy.ndarray
            Elevation [m], of the shape of ``s``.
        """
        return np.interp(s, self.s_m, self.z_m)

    def moving_time_at(self, s):
        """Moving time from the route's start to a distance (dwell not counted).

        Parameters
        ----------
        s : float or array_like
            Distance along the road [m].

        Returns
        -------
        numpy.ndarray
            Moving time [s], of the shape of ``s``.
        """
        s = np.asarray(s, float)
        t_knot = np.concatenate([[0.0], np.cumsum(self.segment_time_s)])
        i = np.clip(np.searchsorted(self.s_m, s, side="right") - 1, 0, self.s_m.size - 2)
        v_s = self.speed_at(s)
        rest = s - self.s_m[i]
        denom = self.v_mps[i] + v_s
        with np.errstate(invalid="ignore", divide="ignore"):
            part = np.where(rest > 0, 2.0 * rest / denom, 0.0)
        return t_knot[i] + part

    def timeline(self):
        """The trip in time, dwell included, v linear in t between entries.

        Each stop (with a dwell > 0) appears twice, arrival and departure, at the same
        position.

        Returns
        -------
        t : numpy.ndarray
            Time since the start [s].
        s : numpy.ndarray
            Distance along the road [m].
        v : numpy.ndarray
            Speed [m/s].
        """
        t_move = self.moving_time_at(self.s_m)
        ts, ss, vs = [], [], []
        stop_i = 0
        acc = 0.0
        for k, s_k in enumerate(self.s_m):
            t_k = t_move[k] + acc
            ts.append(t_k)
            ss.append(s_k)
            vs.append(self.v_mps[k])
            while stop_i < self.stop_s_m.size and abs(self.stop_s_m[stop_i] - s_k) <= 1e-9 * max(
                1.0, abs(s_k)
            ):
                acc += self.stop_dwell_s[stop_i]
                if self.stop_dwell_s[stop_i] > 0:
                    ts.append(t_move[k] + acc)
                    ss.append(s_k)
                    vs.append(0.0)
                stop_i += 1
        return np.array(ts), np.array(ss), np.array(vs)

    def to_pandas(self):
        """Knots as a DataFrame.

        Returns
        -------
        pandas.DataFrame
            One row per knot: ``distance_m`` [m], ``speed_mps`` [m/s], ``elevation_m`` [m],
            ``moving_time_s`` [s].
        """
        import pandas as pd

        return pd.DataFrame(
            {
                "distance_m": self.s_m,
                "speed_mps": self.v_mps,
                "elevation_m": self.z_m,
                "moving_time_s": self.moving_time_at(self.s_m),
            }
        )

    def repeated(self, laps: int, lap_stop_s: float = 0.0) -> Route:
        """The route driven ``laps`` times in a row.

        With a stop of ``lap_stop_s`` [s] at the end of every lap (the terminus; added to any
        dwell the route has at its ends). Elevation continues from lap to lap; a lap must end
        at the speed it starts with.

        Parameters
        ----------
        laps : int
            Laps [-], >= 1.
        lap_stop_s : float, default 0.0
            Stop at the end of every lap [s], 0 to ``limits.MAX_DURATION_S``.

        Returns
        -------
        Route
            The repeated route (this route itself for one lap without a stop).

        Raises
        ------
        InvalidParameterError
            For ``laps`` that is not an integer >= 1, a ``lap_stop_s`` that is not a number
            >= 0, or more points than ``limits.MAX_ROUTE_POINTS``.
        InvalidRouteError
            For a ``lap_stop_s`` beyond ``limits.MAX_DURATION_S``, or a route that does not
            end at the speed it starts with (at standstill, with a stop between laps).
        """
        from ._validate import integer, positive
        from .limits import MAX_DURATION_S, MAX_ROUTE_POINTS, check_size

        laps = integer("laps", laps)
        lap_stop_s = positive("lap_stop_s", lap_stop_s, allow_zero=True)
        if lap_stop_s > MAX_DURATION_S:
            raise InvalidRouteError(f"lap_stop_s: got {lap_stop_s:g} s; valid is 0 to "
                                    f"{MAX_DURATION_S:g} s")  # fmt: skip
        check_size("laps", laps * (self.s_m.size - 1 + 2 * self.stop_s_m.size) + 1,
                   MAX_ROUTE_POINTS, "route points",
                   f"laps of {self.s_m.size:,} points each")  # fmt: skip
        if laps == 1 and lap_stop_s == 0.0:
            return self
        v0, v1 = self.v_mps[0], self.v_mps[-1]
        if v0 != v1 or (lap_stop_s > 0 and v1 != 0):
            raise InvalidRouteError(
                f"route '{self.name}': it starts at {v0:.3g} m/s and ends at {v1:.3g} m/s; "
                "laps (and a stop between them) need a route that starts and ends at standstill"
            )
        s0, length, rise = self.s_m[0], self.length_m, self.z_m[-1] - self.z_m[0]
        s = [self.s_m[:1]]
        v = [self.v_mps[:1]]
        z = [self.z_m[:1]]
        stops, dwells = {}, {}
        for lap in range(laps):
            s.append(self.s_m[1:] + lap * length)
            v.append(self.v_mps[1:])
            z.append(self.z_m[1:] + lap * rise)
            for pos, dwell in zip(self.stop_s_m + lap * length, self.stop_dwell_s):
                key = round(float(pos - s0), 9)
                stops[key] = pos
                dwells[key] = dwells.get(key, 0.0) + dwell
            end = round(float((lap + 1) * length), 9)
            if lap_stop_s > 0:
                stops[end] = self.s_m[-1] + lap * length
                dwells[end] = dwells.get(end, 0.0) + lap_stop_s
        keys = sorted(stops)
        s = np.concatenate(s)
        # every stop is at a knot, but a lap's first stop (at its start) and the knot there
        # (the previous lap's last) are sums in another order, apart by an ulp or so (on 7 laps
        # of VECTO urban: 3e-11 m, which put the stop on the pull-away): snap to the knot
        stop_s = np.array([stops[k] for k in keys])
        if stop_s.size:
            j = np.clip(np.searchsorted(s, stop_s), 1, s.size - 1)
            j = np.where(np.abs(s[j - 1] - stop_s) <= np.abs(s[j] - stop_s), j - 1, j)
            close = np.abs(s[j] - stop_s) <= 1e-9 * np.maximum(1.0, np.abs(stop_s))
            stop_s = np.where(close, s[j], stop_s)
        return Route(
            s, np.concatenate(v), np.concatenate(z),
            stop_s_m=stop_s,
            stop_dwell_s=np.array([dwells[k] for k in keys]),
            name=f"{self.name} x{laps}" if laps > 1 else self.name,
            source=self.source,
        )  # fmt: skip

    def describe(self) -> str:
        """One line: length, duration, speed, elevation range and stops.

        Returns
        -------
        str
            The description.
        """
        return (
            f"{self.name}: {self.length_m / 1000:.2f} km, {self.duration_s:.0f} s "
            f"({self.dwell_time_s:.0f} s standstill at {self.stop_s_m.size} stops), "
            f"average moving speed {self.average_speed_mps * 3.6:.1f} km/h, "
            f"elevation {self.z_m.min():.1f}..{self.z_m.max():.1f} m"
        )


def finite_array(what: str, value) -> np.ndarray:
    """``value`` as a 1-D float array; a NaN or infinity raises, naming its index.

    Parameters
    ----------
    what : str
        What the values are, for the message.
    value : array_like
        The values (flattened).

    Returns
    -------
    numpy.ndarray
        The values as floats.

    Raises
    ------
    InvalidRouteError
        For a value that is not a number, or not finite.
    """
    try:
        a = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidRouteError(
            f"{what}: expected a list of numbers, got {str(value)[:60]!r}"
        ) from None
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InvalidRouteError(
            f"{what} at index {bad[0]} is {a[bad[0]]}; valid is a finite number"
        )
    return a
