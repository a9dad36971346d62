"""A custom vehicle file and a scenario file of our own: the bundled car made into a heavier
van with a bank of two SC strings, written as a parameter file (every value with its source),
a scenario that names it, a comparison on WLTC and its HTML report."""

import sys
import tempfile
from pathlib import Path

import emsopt

folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
folder.mkdir(parents=True, exist_ok=True)

# 1. The vehicle file: start from the bundled car, change what differs, say why.
van = emsopt.load_parameter_set("car").copy_with(
    {
        "vehicle.Total mass [kg]": 2300.0,
        "vehicle.Frontal area [m2]": 3.1,
        "vehicle.Drag coefficient [-]": 0.33,
        "supercapacitor.Cells in parallel [-]": 2,
    },
    source="example: a small delivery van built on the car's powertrain",
)
vehicle_file = van.to_toml(folder / "van.toml", name="van",
                           description="example van: the car's powertrain, 2.3 t, two SC strings")  # fmt: skip

# 2. The scenario file names the vehicle file (relative to the scenario) and a bundled cycle.
scenario_file = folder / "van-wltc.toml"
scenario_file.write_text(
    'name = "van-wltc"\n'
    'description = "example: the van on WLTC class 3b, time-based at 1 s"\n'
    'vehicle = "van.toml"\n\n'
    '[route]\ncycle = "wltc_class3b"\n\n'
    '[discretisation]\nkind = "time"\ndt_s = 1.0\n\n'
    '[problem]\nsoc_batt_initial = 0.8\nsoc_sc_initial = 1.0\nterminal_sc = "sustain"\n'
)

# 3. Load, compare, report.
problem = emsopt.load_scenario(scenario_file).problem()
print(f"vehicle file {vehicle_file}")
print(problem.describe())
comparison = emsopt.compare(problem, ["battery_only", "aecms", "ecms", "convex"])
print(comparison.format_table())
print("wrote", comparison.report(folder / "van-wltc.html"))
