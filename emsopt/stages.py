"""Stages: what every method sees (architecture.md section 3).

Two discretisations of one route:

* position-based (``kind="position"``, fixed ds, default 20 m as in the seed thesis). Stage
  boundaries every ds metres (the last stage may be shorter), and at every point of zero speed
  (a stage never spans a stop; grid points closer than ds / 4 to a stop give way to it, so a
  stage next to a stop is between ds / 4 and 1.25 ds long, shorter only between two stops
  less than ds / 4 apart). The stage time is the segment's
  own travel time ("instant": dt = ds / mean speed of the segment, from the route's constant-
  acceleration model) or ds / the route's average moving speed ("average", seed tables 4.1 and
  4.2). A stop becomes a dwell stage (ds = 0, dt = dwell, P_D = auxiliary load) placed after the
  segment that contains it.
* time-based (``kind="time"``, fixed dt, e.g. 1 s): boundaries every dt seconds of the trip,
  dwell included; a stage that does not move is a standstill stage.

In both, a_k = (v_end^2 - v_start^2) / (2 ds) (the mean of v dv/ds), so the inertial energy of a
stage is exactly the change of kinetic energy, and sin(theta_k) = dz / ds, so its potential
energy is exactly M g dz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameterError
from .limits import MAX_STAGES, MIN_STAGE_S, check_size
from .powertrain import Powertrain
from .route import Route

KINDS = ("position", "time")
STAGE_COUNT_RTOL = 1e-6  # time stages: a remainder below this fraction of dt joins the last stage
DT_MODES = ("instant", "average")


@dataclass(frozen=True)
class Stages:
    """Arrays over stages k = 0..N-1 (SI units).

    dt [s], ds [m], v [m/s] (ds / dt), a [m/s2] (v dv/ds), theta [rad], s [m] and t [s] at the
    stage start, P_wheel [W], P_motor [W] (motor/inverter at the bus), P_aux [W],
    P_D [W] (DC-bus demand = P_motor + P_aux), P_friction_wheel [W] (braking the motor could not
    take), P_cut [W] (traction cut by cap_demand), gear (index, -1 when no gear is engaged),
    motor torque [N m], motor speed [rad/s], motor efficiency [-], over_continuous (motor above
    its continuous rating).

    Made by :func:`build_stages`; a hand-made Stages is checked for what the plant and the
    bound divide by or sum (formulations/plant.md, "Assumptions and their guards").

    Parameters
    ----------
    dt : numpy.ndarray
        Stage duration [s], each >= ``limits.MIN_STAGE_S``.
    ds : numpy.ndarray
        Stage length [m] (0: a dwell or standstill stage).
    v : numpy.ndarray
        Stage speed ds / dt [m/s].
    a : numpy.ndarray
        Acceleration term v dv/ds [m/s2] (the mean over the stage).
    theta : numpy.ndarray
        Grade angle [rad].
    s : numpy.ndarray
        Position at the stage start [m].
    t : numpy.ndarray
        Time at the stage start [s].
    P_wheel : numpy.ndarray
        Power at the wheels [W].
    P_motor : numpy.ndarray
        Electric power of motor/inverter at the bus [W] (< 0: regeneration).
    P_aux : numpy.ndarray
        Auxiliary load [W].
    P_D : numpy.ndarray
        DC-bus demand [W] = P_motor + P_aux.
    P_friction_wheel : numpy.ndarray
        Braking at the wheels the motor could not take [W].
    P_cut : numpy.ndarray
        Traction power cut by cap_demand [W].
    gear : numpy.ndarray
        Gear index, -1 when no gear is engaged.
    torque : numpy.ndarray
        Motor torque [N m].
    speed : numpy.ndarray
        Motor speed [rad/s].
    efficiency : numpy.ndarray
        Motor efficiency [-].
    over_continuous : numpy.ndarray
        Bool: the motor above its continuous rating.
    kind : {"position", "time"}, default "position"
        The discretisation.
    dt_mode : str, default "instant"
        Position-based stage time, "instant" or "average" ("time" for time-based stages).
    step : float, default 20.0
        The stage size: ds [m] (position) or dt [s] (time).

    Raises
    ------
    InvalidParameterError
        For ``dt``, ``ds``, ``P_D`` or ``P_motor`` of another length than the stages or with
        a value that is not finite, or a ``dt`` below ``limits.MIN_STAGE_S``.
    """

    dt: np.ndarray
    ds: np.ndarray
    v: np.ndarray
    a: np.ndarray
    theta: np.ndarray
    s: np.ndarray
    t: np.ndarray
    P_wheel: np.ndarray
    P_motor: np.ndarray
    P_aux: np.ndarray
    P_D: np.ndarray
    P_friction_wheel: np.ndarray
    P_cut: np.ndarray
    gear: np.ndarray
    torque: np.ndarray
    speed: np.ndarray
    efficiency: np.ndarray
    over_continuous: np.ndarray
    kind: str = "position"
    dt_mode: str = "instant"
    step: float = 20.0

    def __post_init__(self):
        # what the plant and the bound divide by or sum (formulations/plant.md, "Assumptions
        # and their guards"): the builders guarantee it; a hand-made Stages is checked here
        n = np.size(self.dt)
        for name in ("dt", "ds", "P_D", "P_motor"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != (n,):
                raise InvalidParameterError(f"stages {name}: {a.size} values for {n} stages")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise InvalidParameterError(
                    f"stages {name}: value at stage {bad[0]} is {a[bad[0]]}, not finite"
                )
        bad = np.flatnonzero(~(np.asarray(self.dt, dtype=float) >= MIN_STAGE_S))
        if bad.size:
            raise InvalidParameterError(
                f"stages dt: {self.dt[bad[0]]:.6g} s at stage {bad[0]}; valid is dt >= "
                f"{MIN_STAGE_S:g} s (a stage shorter than that makes the stage's powers "
                "overflow: check the route's dwell times and the stage size)"
            )

    @property
    def n(self) -> int:
        """Number of stages N."""
        return int(self.dt.size)

    def __len__(self) -> int:
        return self.n

    @property
    def brake_cap(self) -> np.ndarray:
        """Largest friction braking [W] the plant may apply at the bus side in each stage.

        The motor's regenerated power (friction brakes can stand in for regeneration only).
        """
        return np.maximum(-self.P_motor, 0.0)

    @property
    def is_dwell(self) -> np.ndarray:
        """Stages that do not move."""
        return self.ds <= 0

    def plot_axis(self, x: str | None = None):
        """The horizontal axis of plots: stage boundaries and their label.

        Parameters
        ----------
        x : {"distance", "time"}, optional
            Distance [km] (the default for position-based stages) or time [s] (the default
            for time-based stages).

        Returns
        -------
        boundaries : numpy.ndarray
            The N + 1 stage boundaries [km or s].
        label : str
            The axis label ("distance [km]" or "time [s]").
        """
        x = x or ("distance" if self.kind == "position" else "time")
        if x == "distance":
            return np.concatenate([self.s, [self.s[-1] + self.ds[-1]]]) / 1000, "distance [km]"
        return np.concatenate([self.t, [self.t[-1] + self.dt[-1]]]), "time [s]"

    def energy_summary(self) -> dict:
        """Route energies: wheel, DC bus, auxiliary, friction braking, cut demand.

        Returns
        -------
        dict
            ``wheel_positive_J``, ``wheel_negative_J`` (positive and negative wheel energy
            [J]), ``bus_positive_J``, ``bus_negative_J`` (DC-bus traction and regeneration
            [J]), ``auxiliary_J``, ``wheel_friction_brake_J``, ``demand_cut_J`` [J] and
            ``time_above_continuous_s`` (time above the motor's continuous rating [s]).
        """
        e_w = self.P_wheel * self.dt
        e_d = self.P_D * self.dt
        return {
            "wheel_positive_J": float(e_w[e_w > 0].sum()),
            "wheel_negative_J": float(e_w[e_w < 0].sum()),
            "bus_positive_J": float(e_d[e_d > 0].sum()),
            "bus_negative_J": float(e_d[e_d < 0].sum()),
            "auxiliary_J": float((self.P_aux * self.dt).sum()),
            "wheel_friction_brake_J": float((self.P_friction_wheel * self.dt).sum()),
            "demand_cut_J": float((self.P_cut * self.dt).sum()),
            "time_above_continuous_s": float(self.dt[self.over_continuous].sum()),
        }

    def to_pandas(self):
        """The stages as a DataFrame.

        Returns
        -------
        pandas.DataFrame
            One row per stage, one column per array (units in the column names).
        """
        import pandas as pd

        return pd.DataFrame(
            {
                "s_m": self.s,
                "t_s": self.t,
                "dt_s": self.dt,
                "ds_m": self.ds,
                "v_mps": self.v,
                "a_mps2": self.a,
                "theta_rad": self.theta,
                "P_wheel_W": self.P_wheel,
                "P_motor_W": self.P_motor,
                "P_aux_W": self.P_aux,
                "P_D_W": self.P_D,
                "P_friction_wheel_W": self.P_friction_wheel,
                "P_cut_W": self.P_cut,
                "gear": self.gear,
                "motor_torque_Nm": self.torque,
                "motor_speed_rad_s": self.speed,
                "motor_efficiency": self.efficiency,
                "over_continuous": self.over_continuous,
            }
        )


def position_kinematics(route: Route, ds: float = 20.0, dt_mode: str = "instant") -> dict:
    """Stage kinematics of the position-based discretisation (see module docstring).

    Parameters
    ----------
    route : Route
        The route.
    ds : float, default 20.0
        Stage length [m], > 0.
    dt_mode : {"instant", "average"}, default "instant"
        Stage time: the segment's own travel time, or ds / the route's average moving speed.

    Returns
    -------
    dict of numpy.ndarray
        ``dt`` [s], ``ds`` [m], ``v`` [m/s], ``v_road`` [m/s], ``a`` [m/s2], ``theta``
        [rad], ``s`` [m] and ``t`` [s] per stage, dwell stages included.

    Raises
    ------
    InvalidParameterError
        For a ``ds`` that is not a number > 0, an unknown ``dt_mode``, or more stages than
        ``limits.MAX_STAGES``.
    """
    if not (isinstance(ds, (int, float)) and math.isfinite(ds) and ds > 0):
        raise InvalidParameterError(f"ds: got {ds!r}, valid is a stage length > 0 m")
    if dt_mode not in DT_MODES:
        raise InvalidParameterError(
            f"dt_mode: got {dt_mode!r}, valid is one of {', '.join(DT_MODES)}"
        )
    s0, length = route.s_m[0], route.length_m
    n = check_size("ds_m", math.ceil(length / ds - 1e-9) + route.stop_s_m.size, MAX_STAGES,
                   "position stages", f"the route is {length:.6g} m long; give a longer stage")  # fmt: skip
    n = max(1, n - route.stop_s_m.size)
    bounds = s0 + np.minimum(np.arange(n + 1) * ds, length)
    bounds[-1] = route.s_m[-1]
    # Cut the grid at every point of zero speed (stops): a stage never spans a stop, where
    # braking and pulling away would cancel in one stage; grid points closer than ds / 4 to a
    # cut give way to it, so stages next to a cut are between ds / 4 and 1.25 ds long.
    cuts = route.s_m[1:-1][route.v_mps[1:-1] == 0]
    if cuts.size:
        near = _distance_to_nearest(bounds[1:-1], cuts) < ds / 4
        bounds = np.unique(np.concatenate([bounds[[0]], bounds[1:-1][~near], cuts, bounds[[-1]]]))
    v_b = route.speed_at(bounds)
    t_b = route.moving_time_at(bounds)
    dsk = np.diff(bounds)
    dt_move = np.diff(t_b)
    v_road = dsk / dt_move
    a = (v_b[1:] ** 2 - v_b[:-1] ** 2) / (2.0 * dsk)
    theta = np.arcsin(np.clip(np.diff(route.elevation_at(bounds)) / dsk, -1.0, 1.0))
    if dt_mode == "average":
        dt = dsk / route.average_speed_mps
    else:
        dt = dt_move
    v = dsk / dt
    kin = {
        "dt": dt, "ds": dsk, "v": v, "v_road": v_road, "a": a, "theta": theta,
        "s": bounds[:-1], "t": np.concatenate([[0.0], np.cumsum(dt)[:-1]]),
    }  # fmt: skip
    if route.stop_s_m.size:
        # dwell stage after the segment (s_a, s_b] that contains the stop; a stop at the start
        # comes before the first stage
        seg = np.searchsorted(bounds, route.stop_s_m, side="left") - 1
        kin = _insert_dwell(kin, seg + 1, route.stop_dwell_s, route.stop_s_m)
    return kin


def _distance_to_nearest(x, points):
    """For each of ``x``, the distance to the nearest of ``points`` (sorted): memory linear in
    len(x) + len(points) (a len(x) by len(points) matrix of distances took 40 GiB on a route
    of 1e6 samples, issue 17)."""
    i = np.searchsorted(points, x)
    left = points[np.clip(i - 1, 0, points.size - 1)]
    right = points[np.clip(i, 0, points.size - 1)]
    return np.minimum(np.abs(x - left), np.abs(right - x))


def _insert_dwell(kin: dict, at, dwell, where) -> dict:
    keep = dwell > 0
    at, dwell, where = at[keep], dwell[keep], where[keep]
    out = {}
    zeros = np.zeros(at.size)
    for key, arr in kin.items():
        if key == "dt":
            extra = dwell
        elif key == "s":
            extra = where
        else:
            extra = zeros
        out[key] = np.insert(arr, at, extra)
    out["t"] = np.concatenate([[0.0], np.cumsum(out["dt"])[:-1]])
    return out


def time_kinematics(route: Route, dt: float = 1.0) -> dict:
    """Stage kinematics of the time-based discretisation (see module docstring).

    Parameters
    ----------
    route : Route
        The route.
    dt : float, default 1.0
        Stage duration [s], > 0.

    Returns
    -------
    dict of numpy.ndarray
        ``dt`` [s], ``ds`` [m], ``v`` [m/s], ``v_road`` [m/s], ``a`` [m/s2], ``theta``
        [rad], ``s`` [m] and ``t`` [s] per stage.

    Raises
    ------
    InvalidParameterError
        For a ``dt`` that is not a number > 0, or more stages than ``limits.MAX_STAGES``.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise InvalidParameterError(f"dt: got {dt!r}, valid is a stage duration > 0 s")
    T, S, V = route.timeline()
    total = T[-1]
    # a relative tolerance: a timeline that ends a rounding error past a whole number of stages
    # (8071.0000000167 s at dt = 1 s) gets no sub-microsecond last stage; the last stage may be
    # up to 1e-6 dt longer than dt instead
    n = check_size("dt_s", math.ceil(total / dt - STAGE_COUNT_RTOL), MAX_STAGES, "time stages",
                   f"the route lasts {total:.6g} s; give a longer stage duration or position "
                   "stages")  # fmt: skip
    n = max(1, n)
    tb = np.minimum(np.arange(n + 1) * dt, total)
    tb[-1] = total
    i = np.clip(np.searchsorted(T, tb, side="right") - 1, 0, T.size - 2)
    v_b = np.interp(tb, T, V)
    s_b = S[i] + 0.5 * (V[i] + v_b) * (tb - T[i])  # v linear in t between timeline entries
    s_b = np.maximum.accumulate(s_b)
    dsk = np.diff(s_b)
    dtk = np.diff(tb)
    moving = dsk > 1e-9
    dsk = np.where(moving, dsk, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(moving, (v_b[1:] ** 2 - v_b[:-1] ** 2) / (2.0 * dsk), 0.0)
        sin_t = np.where(moving, np.diff(route.elevation_at(s_b)) / dsk, 0.0)
    v = dsk / dtk
    return {
        "dt": dtk, "ds": dsk, "v": v, "v_road": v, "a": a,
        "theta": np.arcsin(np.clip(sin_t, -1.0, 1.0)), "s": s_b[:-1], "t": tb[:-1],
    }  # fmt: skip


def build_stages(
    route: Route,
    powertrain: Powertrain,
    *,
    kind: str = "position",
    ds: float = 20.0,
    dt: float = 1.0,
    dt_mode: str = "instant",
    cap_demand: bool = False,
) -> Stages:
    """Discretise ``route`` and compute the demand of every stage with ``powertrain``.

    The two discretisations are described in the module docstring (architecture.md
    section 3).

    Parameters
    ----------
    route : Route
        The route.
    powertrain : Powertrain
        The vehicle and its components.
    kind : {"position", "time"}, default "position"
        Position-based stages of fixed ds, or time-based stages of fixed dt.
    ds : float, default 20.0
        Position-based stage length [m], > 0.
    dt : float, default 1.0
        Time-based stage duration [s], > 0.
    dt_mode : {"instant", "average"}, default "instant"
        Position-based stage time: the segment's own travel time ("instant") or ds / the
        route's average moving speed ("average", seed tables 4.1 and 4.2).
    cap_demand : bool, default False
        Cap traction beyond the motor's peak (and report the cut) instead of raising.

    Returns
    -------
    Stages
        The stages with their kinematics and demand.

    Raises
    ------
    InvalidParameterError
        For an unknown ``kind`` or ``dt_mode``, a ``ds`` or ``dt`` that is not a number > 0,
        or more stages than ``limits.MAX_STAGES``.
    VehicleLimitError
        Where the vehicle cannot follow the route: a speed beyond the motor's in every gear,
        or (without ``cap_demand``) traction beyond the motor's peak.

    Examples
    --------
    >>> import emsopt
    >>> powertrain = emsopt.load_parameter_set("bus").to_powertrain()
    >>> stages = emsopt.build_stages(emsopt.load_cycle("sort1"), powertrain, kind="time")
    >>> stages.kind, stages.step
    ('time', 1.0)
    """
    if kind == "position":
        kin = position_kinematics(route, ds, dt_mode)
        step = float(ds)
    elif kind == "time":
        kin = time_kinematics(route, dt)
        step = float(dt)
    else:
        raise InvalidParameterError(
            f"discretisation kind: got {kind!r}, valid is one of {', '.join(KINDS)}"
        )
    dem = powertrain.demand(
        v=kin["v"], v_road=kin["v_road"], a=kin["a"], theta=kin["theta"], ds=kin["ds"],
        dt=kin["dt"], cap_demand=cap_demand, stage_offset=kin["s"],
    )  # fmt: skip
    return Stages(
        dt=kin["dt"], ds=kin["ds"], v=kin["v"], a=kin["a"], theta=kin["theta"], s=kin["s"],
        t=kin["t"], P_wheel=dem["P_wheel"], P_motor=dem["P_motor"], P_aux=dem["P_aux"],
        P_D=dem["P_D"], P_friction_wheel=dem["P_friction_wheel"], P_cut=dem["P_cut"],
        gear=dem["gear"], torque=dem["torque"], speed=dem["speed"],
        efficiency=dem["efficiency"], over_continuous=dem["over_continuous"], kind=kind,
        dt_mode=dt_mode if kind == "position" else "time", step=step,
    )  # fmt: skip
