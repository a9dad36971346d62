"""A GPX route of our own making (an arc with a hill, no timestamps: constant cruise speed) and
a vehicle changed in code: the bundled car with a bank of two parallel SC strings; a comparison
and its HTML report with the track drawn from the GPX coordinates."""

import sys
import tempfile
from pathlib import Path

import numpy as np

import emsopt

folder = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp())
folder.mkdir(parents=True, exist_ok=True)

# 1. Write a GPX track: about 3 km on an arc with a 30 m hill in the middle.
t = np.linspace(0.0, np.pi, 121)
lat = 50.0 + 0.02 * np.sin(t)
lon = 14.4 + 0.02 * (1.0 - np.cos(t))
ele = 200.0 + 30.0 * np.sin(t) ** 2
points = "".join(
    f'<trkpt lat="{a:.7f}" lon="{b:.7f}"><ele>{e:.2f}</ele></trkpt>'
    for a, b, e in zip(lat, lon, ele)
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
problem = emsopt.PowerSplitProblem(stages, powertrain, soc_batt_initial=0.7, name="gpx-hill",
                                   route=route)  # fmt: skip
print(problem.describe())
for method in ("battery_only_no_regen", "battery_only"):
    print(emsopt.solve(problem, method).summary())

# 4. A comparison with its report: the track is drawn from the GPX latitude and longitude.
comparison = emsopt.compare(problem, ["battery_only", "aecms", "ecms", "dp"])
print(comparison.format_table())
print("wrote", comparison.report(folder / "gpx-hill.html"))
