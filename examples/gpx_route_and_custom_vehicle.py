"""A GPX route of our own making (a loop with a hill, no timestamps: constant cruise speed) and
a custom vehicle: the bundled car with a bank of two parallel SC strings."""

import sys
import tempfile
from pathlib import Path

import numpy as np

import emsopt

folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
folder.mkdir(parents=True, exist_ok=True)

# 1. Write a GPX track: 3 km along a meridian with a 30 m hill in the middle.
lat = 50.0 + np.linspace(0.0, 0.027, 121)  # about 3 km
ele = 200.0 + 30.0 * np.sin(np.linspace(0.0, np.pi, lat.size)) ** 2
points = "".join(
    f'<trkpt lat="{a:.7f}" lon="14.4"><ele>{e:.2f}</ele></trkpt>' for a, e in zip(lat, ele)
)
gpx = folder / "hill.gpx"
gpx.write_text(
    '<?xml version="1.0"?><gpx version="1.1" creator="emsopt example" '
    f'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{points}</trkseg></trk></gpx>'
)
route = emsopt.read_gpx(gpx, cruise_speed_kmh=50.0)
print(route.describe())

# 2. A custom vehicle: the bundled car, SC bank doubled.
params = emsopt.load_parameter_set("car").copy_with({"supercapacitor.Cells in parallel [-]": 2})
powertrain = params.to_powertrain()

# 3. Stages, problem, baselines.
stages = emsopt.build_stages(route, powertrain, kind="position", ds=20.0)
problem = emsopt.PowerSplitProblem(stages, powertrain, soc_batt_initial=0.7, name="gpx-hill")
print(problem.describe())
for method in ("battery_only_no_regen", "battery_only"):
    print(emsopt.solve(problem, method).summary())
