"""emsopt: energy management of electric vehicles with a battery and a supercapacitor bank.

One route model, one plant, one comparison harness; see docs/architecture.md.

The public names, by what they are for:

* routes: :class:`Route` and its readers :func:`load_cycle`, :func:`bundled_cycles`,
  :func:`from_cycle`, :func:`from_profile`, :func:`read_csv`, :func:`read_gpx`;
* the vehicle: :class:`ParameterSet` (:func:`load_parameter_set`,
  :func:`bundled_parameter_sets`) and the components it builds, :class:`Powertrain`,
  :class:`Vehicle`, :class:`Gearbox`, :class:`Motor`, :class:`Battery`,
  :class:`Supercapacitor`, :class:`Converter`, and the battery cells' cycle-life model
  :class:`CycleLifeModel` (the wear every result reports);
* the problem: :func:`build_stages` (:class:`Stages`), :class:`PowerSplitProblem`, or a
  :class:`Scenario` (:func:`load_scenario`, :func:`bundled_scenarios`) that builds both;
  :mod:`emsopt.family`, the seeded problem family;
* methods: the registry (:func:`register`, :func:`get_method`, :func:`method_names`) and
  what a method returns, a :class:`Plan` or a :class:`Policy` (which sees a
  :class:`PlantState`);
* running: :func:`solve` and :func:`simulate` (a :class:`Result`), :func:`compare` and
  :func:`compare_sweep` (:class:`Comparison`, :class:`SweepComparison`), :func:`sweep` (on
  Dask), :func:`pareto` (energy against battery wear, :class:`Pareto`), :func:`size` (the SC
  bank sized with the energy management, :class:`Sizing`);
* errors: :class:`EmsoptError` and its subclasses.

Examples
--------
>>> import emsopt
>>> problem = emsopt.load_scenario("bus-vecto-urban").problem()  # doctest: +SKIP
>>> print(emsopt.solve(problem, "dp").summary())  # doctest: +SKIP
"""

import os as _os

# numba's OpenMP threads (dp's parallel rows) busy-wait between parallel regions by default:
# with the cores shared (a notebook beside a test run, several Dask workers) dp ran 3 to 40
# times slower; waiting passively costs about 6 % on an idle machine (BENCHMARKS.md, dp).
# Set before the OpenMP runtime starts; OMP_WAIT_POLICY=active in the environment keeps it.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from . import family
from .ageing import CycleLifeModel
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
from .pareto import Pareto, pareto
from .policy import Plan, PlantState, Policy
from .powertrain import Powertrain
from .problem import PowerSplitProblem
from .readers import bundled_cycles, from_cycle, from_profile, load_cycle, read_csv, read_gpx
from .result import Result
from .route import Route
from .scenario import Scenario, bundled_scenarios, load_scenario
from .simulate import simulate
from .sizing import Sizing, size
from .solve import solve
from .stages import Stages, build_stages
from .supercapacitor import Supercapacitor
from .sweep import sweep
from .vehicle import Vehicle

__version__ = "0.1.0"

__all__ = [
    "family", "CycleLifeModel", "Battery", "Comparison", "compare", "compare_sweep", "SweepComparison", "Converter", "EmsoptError", "InfeasibleProblemError",
    "InvalidParameterError", "InvalidRouteError", "SolverError", "UnknownNameError",
    "VehicleLimitError", "Gearbox", "get_method", "method_names", "register", "Motor",
    "ParameterSet", "bundled_parameter_sets", "load_parameter_set", "Plan", "PlantState",
    "Policy", "Powertrain", "PowerSplitProblem", "bundled_cycles", "from_cycle", "from_profile",
    "load_cycle", "read_csv", "read_gpx", "Result", "Route", "Scenario", "bundled_scenarios",
    "load_scenario", "simulate", "solve", "Stages", "build_stages", "Supercapacitor", "sweep",
    "Vehicle", "Pareto", "pareto", "Sizing", "size",
]  # fmt: skip
