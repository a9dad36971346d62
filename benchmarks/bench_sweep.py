"""A sweep of 40 cells on a local Dask cluster of 1 and of 2 workers (issue 7 target: at least
1.6x faster on 2), measured in one run; the cluster's start is included in both."""

from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path

import emsopt

GRID = dict(
    scenarios=["bus-sort2"],
    methods=["dp", "mpc", "ecms", "aecms"],
    parameters={"soc_batt_initial": [1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 0.65, 0.6, 0.55]},
    method_options={"dp": {"grid_points": 401}, "mpc": {"horizon": 30}},
)


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"{os.cpu_count()} cores, python {platform.python_version()}")  # fmt: skip
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}.csv"
            t0 = time.perf_counter()
            df = emsopt.sweep(out=out, workers=workers, progress=False, **GRID)
            times[workers] = time.perf_counter() - t0
            ok = int((df["error"] == "").sum())
            print(f"   {workers} worker(s): {len(df)} cells ({ok} ok) in {times[workers]:6.1f} s; "
                  f"sum of the cells' own wall time {df['cell_wall_s'].sum():6.1f} s")  # fmt: skip
    print(f"   speed-up on 2 workers: {times[1] / times[2]:.2f}x (target >= 1.6x)")


if __name__ == "__main__":
    main()
