"""emsopt: energy management of electric vehicles with a battery and a supercapacitor bank.

One route model, one plant, one comparison harness; see docs/architecture.md.
"""

from . import family
from .battery import Battery
from .comparison import Comparison, SweepComparison, compare, compare_sweep
from .converter import Converter
from .errors import (
    EmsoptError,
    InfeasibleProblemError,
    InvalidParameterError,
    InvalidRouteError,
    SolverError,
    UnknownNameError,
    VehicleLimitError,
)
from .gearbox import Gearbox
from .methods import get_method, method_names, register
from .motor import Motor
from .parameters import ParameterSet, bundled_parameter_sets, load_parameter_set
from .policy import Plan, PlantState, Policy
from .powertrain import Powertrain
from .problem import PowerSplitProblem
from .readers import bundled_cycles, from_cycle, from_profile, load_cycle, read_csv, read_gpx
from .result import Result
from .route import Route
from .scenario import Scenario, bundled_scenarios, load_scenario
from .simulate import simulate
from .solve import solve
from .stages import Stages, build_stages
from .supercapacitor import Supercapacitor
from .sweep import sweep
from .vehicle import Vehicle

__version__ = "0.1.0"

__all__ = [
    "family", "Battery", "Comparison", "compare", "compare_sweep", "SweepComparison", "Converter", "EmsoptError", "InfeasibleProblemError",
    "InvalidParameterError", "InvalidRouteError", "SolverError", "UnknownNameError",
    "VehicleLimitError", "Gearbox", "get_method", "method_names", "register", "Motor",
    "ParameterSet", "bundled_parameter_sets", "load_parameter_set", "Plan", "PlantState",
    "Policy", "Powertrain", "PowerSplitProblem", "bundled_cycles", "from_cycle", "from_profile",
    "load_cycle", "read_csv", "read_gpx", "Result", "Route", "Scenario", "bundled_scenarios",
    "load_scenario", "simulate", "solve", "Stages", "build_stages", "Supercapacitor", "sweep",
    "Vehicle",
]  # fmt: skip
