"""Scenarios: TOML files that name the vehicle, route, discretisation, initial SoCs, windows and
terminal condition. Bundled ones load by name; overrides ``KEY=VALUE`` (``--set``) take a key
as 'section.key' or a bare key that is unique across sections."""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .errors import InvalidParameterError, UnknownNameError
from .limits import read_text

DEFAULT_SCENARIO = "bus-vecto-urban"

# section -> key -> (type, doc); "" is the top level
SCHEMA = {
    "": {
        "name": (str, "label of the scenario"),
        "description": (str, "one line"),
        "vehicle": (str, "parameter set: bundled name (bus, car) or path to a .toml"),
    },
    "route": {
        "cycle": (str, "bundled drive cycle name"),
        "file": (str, "path of a CSV or GPX route (relative to the scenario file)"),
        "cruise_speed_kmh": (float, "GPX without timestamps or speeds: constant speed [km/h]"),
        "smoothing_m": (float, "GPX: elevation smoothing window [m]"),
        "stop_speed_mps": (
            float,
            "GPX with timestamps: legs slower than this are standstill [m/s]",
        ),
        "laps": (int, "drive the route this many times in a row (default 1)"),
        "lap_stop_s": (float, "stop at the end of every lap [s] (default 0)"),
    },
    "discretisation": {
        "kind": (str, "position or time"),
        "ds_m": (float, "position-based stage length [m]"),
        "dt_s": (float, "time-based stage duration [s]"),
        "dt_mode": (str, "position-based stage time: instant or average"),
        "cap_demand": (bool, "cap traction beyond the motor's peak instead of an error"),
    },
    "components": {
        "sc_cells_parallel": (int, "parallel strings of the SC bank (default: the vehicle's)"),
        "battery_cells_parallel": (int, "parallel strings of the battery (default: the vehicle's)"),
        "battery_limits_per_string": (
            bool,
            "the battery's current limits scale with battery_cells_parallel from the "
            "vehicle's (each string keeps its cells' rating; default false: the pack's "
            "limits as the parameter set gives them)",
        ),
    },
    "problem": {
        "soc_batt_initial": (float, "battery SoC at the start (fraction)"),
        "soc_sc_initial": (float, "SC energy-based SoC at the start (fraction)"),
        "soc_batt_min": (float, "battery SoC window minimum (default: the vehicle's)"),
        "soc_batt_max": (float, "battery SoC window maximum"),
        "soc_sc_min": (float, "SC SoC window minimum (energy-based)"),
        "soc_sc_max": (float, "SC SoC window maximum"),
        "terminal_sc": (str, "sustain (E_N >= E_0), full (E_N = E_max) or free"),
        "current_weight": (float, "c_I [W/A^2], weight of c_I I_B^2 in the objective"),
        "wear_weight_j_per_pct": (
            float,
            "w [J per % of battery capacity], weight of the "
            "battery's wear in the objective (formulations/ageing.md)",
        ),
    },
}


#: Bundled scenarios of the route model's scale (issue 17): a day's route of about 15,000
#: stages, for benchmarks and studies; the tests that run every method on every scenario leave
#: them out (``bundled_scenarios(long=False)``).
LONG_SCENARIOS = ("bus-long",)


def bundled_scenarios(long: bool = True) -> list[str]:
    """Names of the scenarios shipped with emsopt.

    Parameters
    ----------
    long : bool, default True
        Include the long ones (:data:`LONG_SCENARIOS`: bus-long, 277 km).

    Returns
    -------
    list of str
        The names :func:`load_scenario` takes, sorted.
    """
    from .readers import bundled_names

    names = bundled_names("scenarios", ".toml")
    return names if long else [n for n in names if n not in LONG_SCENARIOS]


@dataclass
class Scenario:
    """A scenario's values (by section), where it came from, and how to build its problem.

    Made by :func:`load_scenario`; the sections and keys are ``SCHEMA``'s (the module's).

    Parameters
    ----------
    data : dict
        The values: top-level keys (``name``, ``description``, ``vehicle``) and one dict per
        section (``route``, ``discretisation``, ``components``, ``problem``).
    base_dir : pathlib.Path, optional
        The folder relative paths (vehicle, route file) are taken from (the scenario file's;
        None for a bundled scenario).
    source : str, optional
        Where the scenario came from.

    See Also
    --------
    load_scenario, bundled_scenarios

    Examples
    --------
    >>> import emsopt
    >>> scenario = emsopt.load_scenario("bus-vecto-urban", {"soc_batt_initial": 0.7})
    >>> scenario.data["problem"]["soc_batt_initial"]
    0.7
    >>> problem = scenario.problem()  # doctest: +SKIP
    """

    data: dict
    base_dir: Path | None = None
    source: str = ""

    @property
    def name(self) -> str:
        """The scenario's name (its ``name`` key, default "scenario")."""
        return self.data.get("name", "scenario")

    def with_overrides(self, overrides: dict) -> "Scenario":
        """A copy with values replaced.

        Parameters
        ----------
        overrides : dict
            Key -> value; keys 'section.key' or unique bare keys; string values are parsed as
            TOML values (numbers, booleans) or taken as strings.

        Returns
        -------
        Scenario
            The copy.

        Raises
        ------
        InvalidParameterError
            For ``overrides`` that is not a dict with str keys, an unknown key (with the
            closest valid one) or a value of the wrong type.
        """
        if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
            raise InvalidParameterError(
                f"scenario overrides: expected a dict of key -> value with str keys, got "
                f"{str(overrides)[:60]!r}"
            )
        data = copy.deepcopy(self.data)
        for key, raw in overrides.items():
            section, name = resolve_key(key)
            typ = SCHEMA[section][name][0]
            value = _coerce(key, raw, typ)
            (data if section == "" else data.setdefault(section, {}))[name] = value
        return Scenario(data, self.base_dir, self.source)

    def parameter_set(self):
        """The vehicle's parameter set with the ``components`` overrides (the strings in
        parallel, the battery's limits per string).

        Returns
        -------
        ParameterSet
            The set the scenario's powertrain is built from.

        Raises
        ------
        InvalidParameterError
            For a scenario without a vehicle or a value the parameter set refuses.
        UnknownNameError
            For an unknown vehicle.
        """
        from .parameters import load_parameter_set

        vehicle = self.data.get("vehicle")
        if not vehicle:
            raise InvalidParameterError(f"scenario '{self.name}': no vehicle given")
        vpath = Path(vehicle)
        if vpath.suffix == ".toml" and not vpath.is_absolute() and self.base_dir is not None:
            vehicle = str(self.base_dir / vpath)
        params = load_parameter_set(vehicle)
        comp = dict(self.data.get("components", {}))
        keys = {"sc_cells_parallel": "supercapacitor.Cells in parallel [-]",
                "battery_cells_parallel": "battery.Cells in parallel [-]"}  # fmt: skip
        updates = {keys[k]: v for k, v in comp.items() if k in keys}
        if comp.get("battery_limits_per_string") and "battery_cells_parallel" in comp:
            # the pack's limits of the parameter set are its strings' together
            ratio = comp["battery_cells_parallel"] / params["battery.Cells in parallel [-]"]
            for lim in ("Maximum discharge current [A]", "Maximum charge current [A]"):
                updates[f"battery.{lim}"] = params[f"battery.{lim}"] * ratio
        if updates:
            params = params.copy_with(updates)
        return params

    def problem(self):
        """Build the PowerSplitProblem of this scenario.

        Loads the vehicle's parameter set (with the ``components`` overrides), reads the
        route, discretises it and sets the initial SoCs, windows, terminal condition and
        current weight of the ``problem`` section (defaults: the problem's and the
        components').

        Returns
        -------
        PowerSplitProblem
            The problem, named by the scenario, with its route.

        Raises
        ------
        InvalidParameterError
            For a scenario without a vehicle, a route section without exactly one of cycle and
            file, or any value the parameter set, the stages or the problem refuse.
        UnknownNameError
            For an unknown vehicle or drive cycle.
        InvalidRouteError
            For a route file that cannot be read or a route that is not physical.
        VehicleLimitError
            Where the vehicle cannot follow the route (and ``cap_demand`` is not set).
        InfeasibleProblemError
            Where no state of the stores can serve the route (the problem's static check).
        """
        from .problem import PowerSplitProblem
        from .stages import build_stages

        params = self.parameter_set()
        powertrain = params.to_powertrain()
        route = self.route()
        disc = self.data.get("discretisation", {})
        stages = build_stages(
            route,
            powertrain,
            kind=disc.get("kind", "position"),
            ds=disc.get("ds_m", 20.0),
            dt=disc.get("dt_s", 1.0),
            dt_mode=disc.get("dt_mode", "instant"),
            cap_demand=disc.get("cap_demand", False),
        )
        p = self.data.get("problem", {})
        bat, sc = powertrain.battery, powertrain.supercapacitor
        return PowerSplitProblem(
            stages=stages,
            powertrain=powertrain,
            soc_batt_initial=p.get("soc_batt_initial", 0.8),
            soc_sc_initial=p.get("soc_sc_initial", 1.0),
            soc_batt_window=(
                p.get("soc_batt_min", bat.soc_min),
                p.get("soc_batt_max", bat.soc_max),
            ),
            soc_sc_window=(p.get("soc_sc_min", sc.soc_min), p.get("soc_sc_max", sc.soc_max)),
            terminal_sc=p.get("terminal_sc", "sustain"),
            current_weight=p.get("current_weight", 0.0),
            wear_weight_j_per_pct=p.get("wear_weight_j_per_pct", 0.0),
            name=self.name,
            route=route,
        )

    def route(self):
        """The scenario's Route (a bundled cycle or a CSV or GPX file, repeated ``laps`` times).

        Returns
        -------
        Route
            The route.

        Raises
        ------
        InvalidParameterError
            For a route section without exactly one of cycle and file, a file that is neither
            .csv nor .gpx, or a value out of range (``laps``, a file too large).
        UnknownNameError
            For an unknown drive cycle.
        InvalidRouteError
            For a route file that cannot be read or a route that is not physical.
        """
        from . import readers

        r = self.data.get("route", {})
        if ("cycle" in r) == ("file" in r):
            raise InvalidParameterError(
                f"scenario '{self.name}': [route] needs exactly one of 'cycle' (a bundled cycle: "
                f"{', '.join(readers.bundled_cycles())}) or 'file' (a CSV or GPX path)"
            )
        laps, lap_stop = r.get("laps", 1), r.get("lap_stop_s", 0.0)
        if "cycle" in r:
            return readers.load_cycle(r["cycle"]).repeated(laps, lap_stop)
        return self._route_file(r, readers).repeated(laps, lap_stop)

    def _route_file(self, r, readers):
        path = Path(r["file"])
        if not path.is_absolute() and self.base_dir is not None:
            path = self.base_dir / path
        if path.suffix.lower() == ".gpx":
            return readers.read_gpx(
                path,
                cruise_speed_kmh=r.get("cruise_speed_kmh"),
                smoothing_m=r.get("smoothing_m", 50.0),
                stop_speed_mps=r.get("stop_speed_mps", 0.5),
            )
        if path.suffix.lower() == ".csv":
            return readers.read_csv(path)
        raise InvalidParameterError(
            f"scenario '{self.name}': route file '{path}' is neither .csv nor .gpx"
        )


def resolve_key(key: str):
    """(section, name) of a scenario key 'section.key' or a unique bare key.

    Parameters
    ----------
    key : str
        The key as given (``--set``).

    Returns
    -------
    tuple of str
        (section, name); the section is "" for top-level keys.

    Raises
    ------
    InvalidParameterError
        For an unknown key (with the closest valid one, or the valid keys).
    """
    if "." in key:
        section, _, name = key.partition(".")
        if section in SCHEMA and name in SCHEMA[section]:
            return section, name
    else:
        hits = [s for s, keys in SCHEMA.items() if key in keys]
        if len(hits) == 1:
            return hits[0], key
    valid = [f"{s}.{k}" if s else k for s, keys in SCHEMA.items() for k in keys]
    bare = [k for keys in SCHEMA.values() for k in keys]
    raise InvalidParameterError(f"unknown scenario key '{key}'; {_suggest(key, valid + bare)}")


def _suggest(key: str, valid) -> str:
    """'did you mean ...?' for the closest valid name, else the list of valid names."""
    import difflib

    close = difflib.get_close_matches(str(key), list(dict.fromkeys(valid)), n=1, cutoff=0.6)
    if close:
        return f"did you mean '{close[0]}'?"
    return f"valid keys: {', '.join(dict.fromkeys(valid))}"


def _coerce(key, raw, typ):
    value = raw
    if isinstance(raw, str):
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except (tomllib.TOMLDecodeError, RecursionError):
            value = raw
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if typ is str and not isinstance(value, str) and isinstance(raw, str):
        value = raw  # a command-line text that TOML reads as a number: the text itself
    if not isinstance(value, typ) or (typ is float and isinstance(value, bool)):
        raise InvalidParameterError(f"scenario key '{key}': got {raw!r}, expected a {typ.__name__}")
    return value


def load_scenario(name_or_path=DEFAULT_SCENARIO, overrides: dict | None = None) -> Scenario:
    """A scenario by bundled name or path to a TOML file, with optional overrides.

    Parameters
    ----------
    name_or_path : str or pathlib.Path, default "bus-vecto-urban"
        A bundled scenario's name (:func:`bundled_scenarios`), or the path of a ``.toml``
        file (at most ``limits.MAX_FILE_BYTES``, UTF-8).
    overrides : dict, optional
        Key -> value, as :meth:`Scenario.with_overrides` takes them.

    Returns
    -------
    Scenario
        The scenario; :meth:`Scenario.problem` builds its problem.

    Raises
    ------
    UnknownNameError
        For a name that is neither a bundled scenario nor an existing file.
    InvalidParameterError
        For a file that cannot be read or is malformed TOML, an unknown section or key, a
        value of the wrong type, or a bad override.

    Examples
    --------
    >>> import emsopt
    >>> emsopt.load_scenario("car-udds").name
    'car-udds'
    """
    p = Path(str(name_or_path))
    if p.suffix == ".toml" or p.exists():
        try:
            text = read_text(p, "scenario")
        except OSError as exc:
            raise InvalidParameterError(f"cannot read scenario '{p}': {exc.strerror}") from None
        base, source = p.resolve().parent, str(p)
    else:
        names = bundled_scenarios()
        if str(name_or_path) not in names:
            raise UnknownNameError(
                f"unknown scenario '{name_or_path}'; bundled scenarios are: {', '.join(names)} "
                "(or give the path of a .toml file)"
            )
        text = (
            resources.files("emsopt") / "data" / "scenarios" / f"{name_or_path}.toml"
        ).read_text()
        base, source = None, f"bundled scenario {name_or_path}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InvalidParameterError(f"scenario '{name_or_path}': malformed TOML ({exc})") from None
    except RecursionError:
        raise InvalidParameterError(f"scenario '{name_or_path}': nested too deeply") from None
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in SCHEMA or key == "":
                raise InvalidParameterError(
                    f"scenario '{name_or_path}': unknown section [{key}]; sections are "
                    f"{', '.join(s for s in SCHEMA if s)}"
                )
            for k, v in value.items():
                if k not in SCHEMA[key]:
                    raise InvalidParameterError(
                        f"scenario '{name_or_path}': unknown key '{k}' in [{key}]; "
                        f"{_suggest(k, SCHEMA[key])}"
                    )
                value[k] = _coerce(f"{key}.{k}", v, SCHEMA[key][k][0])
        elif key not in SCHEMA[""]:
            raise InvalidParameterError(
                f"scenario '{name_or_path}': unknown key '{key}'; {_suggest(key, SCHEMA[''])}"
            )
        else:
            data[key] = _coerce(key, value, SCHEMA[""][key][0])
    scenario = Scenario(data, base, source)
    return scenario.with_overrides(overrides) if overrides else scenario
