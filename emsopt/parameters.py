"""Parameter sets: data files with units in their keys and a source for every value.

A parameter set is a TOML file with sections [vehicle], [gearbox], [motor], [battery],
[supercapacitor], [converter], [auxiliary]; every entry is ``"Name [unit]" = { value = ...,
source = "..." }`` (PyBaMM-style keys; a source, or "assumption: why"). Bundled sets load by
name (``bus``, ``car``), others by path. ``ParameterSet.to_powertrain()`` builds the components.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from .ageing import CycleLifeModel
from .battery import Battery
from .converter import Converter
from .errors import InvalidParameterError, UnknownNameError
from .gearbox import Gearbox
from .limits import read_text
from .motor import Motor
from .powertrain import Powertrain
from .supercapacitor import Supercapacitor
from .vehicle import Vehicle

# section -> {key: argument name}; keys carry their units
SCHEMA = {
    "vehicle": {
        "Total mass [kg]": "mass_kg",
        "Frontal area [m2]": "frontal_area_m2",
        "Drag coefficient [-]": "drag_coefficient",
        "Rolling resistance coefficient [-]": "rolling_coefficient",
        "Air density [kg/m3]": "air_density_kg_m3",
        "Rotating mass factor [-]": "rotating_mass_factor",
        "Tyre radius [m]": "tyre_radius_m",
    },
    "gearbox": {
        "Gear ratios [-]": "ratios",
        "Final drive ratio [-]": "final_drive",
        "Transmission efficiency [-]": "efficiency",
    },
    "motor": {
        "Peak torque [N.m]": "peak_torque_nm",
        "Peak power [W]": "peak_power_w",
        "Continuous torque [N.m]": "continuous_torque_nm",
        "Continuous power [W]": "continuous_power_w",
        "Maximum speed [rad/s]": "max_speed_rad_s",
        "Peak generating power [W]": "peak_generating_power_w",
        "Regeneration fraction [-]": "regeneration_fraction",
    },
    "battery": {
        "Cells in series [-]": "cells_series",
        "Cells in parallel [-]": "cells_parallel",
        "Cell capacity [A.h]": "cell_capacity_ah",
        "SoC breakpoints [-]": "soc_breakpoints",
        "Cell open-circuit voltage [V]": "cell_ocv_v",
        "Cell resistance [Ohm]": "cell_resistance_ohm",
        "Maximum discharge current [A]": "max_discharge_current_a",
        "Maximum charge current [A]": "max_charge_current_a",
        "Minimum SoC [-]": "soc_min",
        "Maximum SoC [-]": "soc_max",
    },
    "supercapacitor": {
        "Cells in series [-]": "cells_series",
        "Cells in parallel [-]": "cells_parallel",
        "Cell capacitance [F]": "cell_capacitance_f",
        "Cell ESR [Ohm]": "cell_esr_ohm",
        "Cell rated voltage [V]": "cell_rated_voltage_v",
        "Maximum current [A]": "max_current_a",
        "Minimum SoC [-]": "soc_min",
        "Maximum SoC [-]": "soc_max",
    },
    "converter": {
        "Rated power [W]": "rated_power_w",
        "Efficiency power breakpoints [W]": "power_breakpoints_w",
        "Efficiency [-]": "efficiency",
    },
    "auxiliary": {"Auxiliary power [W]": "auxiliary_power_w"},
}
# The battery cells' cycle-life model (emsopt.ageing, formulations/ageing.md): optional keys of
# [battery]; a key left out takes Wang et al. (2011)'s value.
BATTERY_CYCLE_LIFE = {
    "Cycle-life C-rates [1/h]": "c_rates",
    "Cycle-life pre-exponential factors [-]": "pre_exponential",
    "Cycle-life activation energy [J/mol]": "activation_energy_j_mol",
    "Cycle-life C-rate coefficient [J/mol]": "c_rate_coefficient_j_mol",
    "Cycle-life throughput exponent [-]": "exponent",
    "Cycle-life test cell capacity [A.h]": "test_cell_capacity_ah",
    "Cell temperature [K]": "temperature_k",
    "End-of-life capacity loss [%]": "end_of_life_loss_pct",
    "Nominal C-rate [1/h]": "nominal_c_rate",
}
# The motor's efficiency comes either from the loss model or from a measured map.
MOTOR_LOSS_MODEL = {
    "Copper loss coefficient [W/(N.m)2]": "copper_loss_w_per_nm2",
    "Iron loss coefficient [W.s/rad]": "iron_loss_w_s_per_rad",
    "Windage loss coefficient [W.s3/rad3]": "windage_loss_w_s3_per_rad3",
    "Constant loss [W]": "constant_loss_w",
}
MOTOR_MAP = {
    "Efficiency map torque [N.m]": "map_torque_nm",
    "Efficiency map speed [rad/s]": "map_speed_rad_s",
    "Efficiency map [-]": "map_efficiency",
}


def bundled_parameter_sets() -> list[str]:
    """Names of the parameter sets shipped with emsopt.

    Returns
    -------
    list of str
        The names :func:`load_parameter_set` takes (``bus``, ``car``), sorted.
    """
    from .readers import bundled_names

    return bundled_names("parameters", ".toml")


@dataclass
class ParameterSet:
    """Values (SI, keys with units) and their sources, by section.

    Made by :func:`load_parameter_set`. A value is read as ``ps["section.Name [unit]"]``
    (an unknown key raises InvalidParameterError).

    Parameters
    ----------
    name : str
        The set's name.
    values : dict
        Section -> {"Name [unit]": value} (SI units, the unit in the key).
    sources : dict
        Section -> {"Name [unit]": source}: where each value came from (a source, or
        "assumption: why").
    description : str, optional
        One line.
    path : str, optional
        The file it was read from.
    overrides : dict, optional
        The values replaced by :meth:`copy_with`, by key.

    See Also
    --------
    load_parameter_set, bundled_parameter_sets
    """

    name: str
    values: dict
    sources: dict
    description: str = ""
    path: str = ""
    overrides: dict = field(default_factory=dict)

    def __getitem__(self, key: str):
        section, name = _split(key)
        try:
            return self.values[section][name]
        except KeyError:
            raise InvalidParameterError(f"parameter '{key}' is not in set '{self.name}'") from None

    def keys(self) -> list[str]:
        """All keys as 'section.Name [unit]'.

        Returns
        -------
        list of str
            The keys, section by section.
        """
        return [f"{s}.{k}" for s, d in self.values.items() for k in d]

    def copy_with(self, updates: dict, source: str = "override") -> "ParameterSet":
        """A copy with some values replaced.

        Parameters
        ----------
        updates : dict
            Key -> new value (in the key's unit); keys 'section.Name [unit]' (or a unique
            'Name [unit]').
        source : str, default "override"
            Recorded as the new values' source.

        Returns
        -------
        ParameterSet
            The copy; its ``overrides`` include ``updates``.

        Raises
        ------
        InvalidParameterError
            For an unknown key, or a bare key that is in several sections.

        Examples
        --------
        >>> import emsopt
        >>> bus = emsopt.load_parameter_set("bus")
        >>> heavier = bus.copy_with({"vehicle.Total mass [kg]": 19000.0})
        >>> heavier["vehicle.Total mass [kg]"]
        19000.0
        """
        values = {s: dict(d) for s, d in self.values.items()}
        sources = {s: dict(d) for s, d in self.sources.items()}
        for key, value in updates.items():
            section, name = self._resolve(key)
            values[section][name] = value
            sources[section][name] = source
        return ParameterSet(self.name, values, sources, self.description, self.path,
                            {**self.overrides, **updates})  # fmt: skip

    def _resolve(self, key: str):
        if "." in key.split("[")[0]:
            section, name = _split(key)
            if section in self.values and name in self.values[section]:
                return section, name
        else:
            hits = [(s, key) for s, d in self.values.items() if key in d]
            if len(hits) == 1:
                return hits[0]
            if len(hits) > 1:
                raise InvalidParameterError(
                    f"parameter '{key}' is in several sections ({', '.join(s for s, _ in hits)}); "
                    "write it as 'section.Name [unit]'"
                )
        raise InvalidParameterError(
            f"unknown parameter '{key}' in set '{self.name}'; valid keys are: {', '.join(self.keys())}"
        )

    def to_toml(self, path, *, name: str | None = None, description: str | None = None) -> str:
        """Write this set as a parameter file.

        The format :func:`load_parameter_set` reads, a source beside every value.

        Parameters
        ----------
        path : str or pathlib.Path
            The file to write (overwritten).
        name : str, optional
            The name written in the file (default: the set's).
        description : str, optional
            The description written in the file (default: the set's).

        Returns
        -------
        str
            The path.

        Raises
        ------
        OSError
            Where the file cannot be written.
        """

        def value(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, int | float):
                return repr(float(v)) if isinstance(v, float) else str(v)
            if isinstance(v, list | tuple) or hasattr(v, "tolist"):
                return "[" + ", ".join(value(x) for x in list(v)) + "]"
            return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'

        def text(t):
            return str(t).replace("\\", "\\\\").replace('"', '\\"')

        lines = [f'name = "{text(name or self.name)}"',
                 f'description = "{text(description or self.description)}"']  # fmt: skip
        for section, table in self.values.items():
            lines += ["", f"[{section}]"]
            for key, v in table.items():
                src = text(self.sources.get(section, {}).get(key, "unknown"))
                lines.append(f'"{key}" = {{ value = {value(v)}, source = "{src}" }}')
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
        return str(path)

    def to_powertrain(self) -> Powertrain:
        """Build the components of this set.

        The motor's map comes from the measured map where the set has one, else from the loss
        model (:meth:`Motor.from_loss_model`).

        Returns
        -------
        Powertrain
            The vehicle, gearbox, motor, battery, SC bank, converter and auxiliary load, with
            the set's sources.

        Raises
        ------
        InvalidParameterError
            For a value a component refuses (the message names the component and the field).
        """
        v = self.values

        def args(section, table):
            return {arg: v[section][key] for key, arg in table.items() if key in v[section]}

        motor_limits = args("motor", SCHEMA["motor"])
        if all(k in v["motor"] for k in MOTOR_MAP):
            motor = Motor(**motor_limits, **args("motor", MOTOR_MAP))
        else:
            motor = Motor.from_loss_model(**motor_limits, **args("motor", MOTOR_LOSS_MODEL))
        return Powertrain(
            vehicle=Vehicle(**args("vehicle", SCHEMA["vehicle"]), name=self.name),
            gearbox=Gearbox(**args("gearbox", SCHEMA["gearbox"])),
            motor=motor,
            battery=Battery(
                **args("battery", SCHEMA["battery"]),
                cycle_life=CycleLifeModel(**args("battery", BATTERY_CYCLE_LIFE)),
            ),
            supercapacitor=Supercapacitor(**args("supercapacitor", SCHEMA["supercapacitor"])),
            converter=Converter(**args("converter", SCHEMA["converter"])),
            auxiliary_power_w=v["auxiliary"]["Auxiliary power [W]"],
            name=self.name,
            sources=self.sources,
        )


def _split(key: str):
    head, _, rest = key.partition(".")
    return head, rest


def load_parameter_set(name_or_path) -> ParameterSet:
    """A parameter set by bundled name ('bus', 'car') or by path to a TOML file.

    The file's format is in the module docstring: sections [vehicle], [gearbox], [motor],
    [battery], [supercapacitor], [converter], [auxiliary], every entry
    ``"Name [unit]" = { value = ..., source = "..." }``.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A bundled set's name (:func:`bundled_parameter_sets`), or the path of a ``.toml``
        file (at most ``limits.MAX_FILE_BYTES``, UTF-8).

    Returns
    -------
    ParameterSet
        The values and their sources.

    Raises
    ------
    UnknownNameError
        For a name that is neither a bundled set nor an existing file.
    InvalidParameterError
        For a file that cannot be read or is malformed TOML, a missing section or key, an
        unknown key, an entry without a source, or a [motor] with neither the loss model nor
        the map.

    Examples
    --------
    >>> import emsopt
    >>> bus = emsopt.load_parameter_set("bus")
    >>> bus["vehicle.Total mass [kg]"]
    15000.0
    >>> powertrain = bus.to_powertrain()
    """
    text, label, path = _read(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InvalidParameterError(f"parameter set '{label}': malformed TOML ({exc})") from None
    except RecursionError:
        raise InvalidParameterError(f"parameter set '{label}': nested too deeply") from None
    values, sources = {}, {}
    for section, table in SCHEMA.items():
        if section not in data or not isinstance(data[section], dict):
            raise InvalidParameterError(
                f"parameter set '{label}': missing section [{section}]; sections are "
                f"{', '.join(SCHEMA)}"
            )
        allowed = dict(table)
        if section == "motor":
            allowed.update(MOTOR_LOSS_MODEL)
            allowed.update(MOTOR_MAP)
        if section == "battery":
            allowed.update(BATTERY_CYCLE_LIFE)
        values[section], sources[section] = {}, {}
        for key, entry in data[section].items():
            if key not in allowed:
                raise InvalidParameterError(
                    f"parameter set '{label}': unknown key '{key}' in [{section}]; valid keys "
                    f"are: {', '.join(allowed)}"
                )
            if not isinstance(entry, dict) or "value" not in entry or not entry.get("source"):
                raise InvalidParameterError(
                    f"parameter set '{label}': [{section}] '{key}' must be "
                    '{ value = ..., source = "..." } with a non-empty source'
                )
            values[section][key] = entry["value"]
            sources[section][key] = entry["source"]
        missing = [k for k in table if k not in values[section]]
        if missing:
            raise InvalidParameterError(
                f"parameter set '{label}': [{section}] is missing '{missing[0]}'"
            )
    motor = values["motor"]
    if not (all(k in motor for k in MOTOR_LOSS_MODEL) or all(k in motor for k in MOTOR_MAP)):
        raise InvalidParameterError(
            f"parameter set '{label}': [motor] needs either the loss model "
            f"({', '.join(MOTOR_LOSS_MODEL)}) or the map ({', '.join(MOTOR_MAP)})"
        )
    return ParameterSet(
        name=data.get("name", label), values=values, sources=sources,
        description=data.get("description", ""), path=path,
    )  # fmt: skip


def _read(name_or_path):
    p = Path(str(name_or_path))
    if p.suffix == ".toml" or p.exists():
        try:
            return read_text(p, "parameter set"), p.stem, str(p)
        except OSError as exc:
            raise InvalidParameterError(
                f"cannot read parameter set '{p}': {exc.strerror}"
            ) from None
    names = bundled_parameter_sets()
    if str(name_or_path) not in names:
        raise UnknownNameError(
            f"unknown vehicle '{name_or_path}'; bundled parameter sets are: {', '.join(names)} "
            "(or give the path of a .toml file)"
        )
    res = resources.files("emsopt") / "data" / "parameters" / f"{name_or_path}.toml"
    return res.read_text(), str(name_or_path), f"emsopt/data/parameters/{name_or_path}.toml"
