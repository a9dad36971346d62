"""The route model at scale (issue 17, item 3): reading a 1e6-sample time-based CSV (1 s for
11.6 days of stop-and-go) and building position stages on it, with their peak memory; reading
a GPX track of 200,000 timed points (about 20 MB) with the streamed reader.

Targets: the CSV read in <= 5 s, position stages on it in <= 30 s and <= 2 GiB. Prints the
times (best of three after a warm-up: numba's cache and pandas' import excluded) and the peak
of Python's allocations (tracemalloc) of one build.
"""

from __future__ import annotations

import platform
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

import emsopt

N = 1_000_000


def best_of(fn, repeats=3):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main():
    print(f"machine: {platform.node()} {platform.machine()}, Python {platform.python_version()}")
    t = np.arange(N, dtype=float)
    v = np.abs(8.0 * np.sin(t / 60.0))  # stop-and-go: a standstill every 188 s
    v[v < 0.5] = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.csv"
        np.savetxt(path, np.c_[t, v], delimiter=",", header="time_s,speed_mps", comments="",
                   fmt="%.6g")  # fmt: skip
        mb = path.stat().st_size / 1e6
        emsopt.read_csv(path)  # warm-up
        secs, route = best_of(lambda: emsopt.read_csv(path))
    print(f"read_csv: {N} samples ({mb:.1f} MB): {secs:.2f} s -> {route.s_m.size} knots, "
          f"{route.stop_s_m.size} stops, {route.length_m / 1000:.0f} km (target <= 5 s)")  # fmt: skip
    powertrain = emsopt.load_parameter_set("bus").to_powertrain()

    def build():
        return emsopt.build_stages(route, powertrain, kind="position", ds=20.0)

    build()
    secs, st = best_of(build)
    tracemalloc.start()
    build()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(f"position stages (20 m): {st.n} stages in {secs:.2f} s, peak {peak / 2**30:.3f} GiB "
          "(targets <= 30 s, <= 2 GiB)")  # fmt: skip
    gpx_track(200_000)


def gpx_track(n):
    """A timed GPX track of n points, 1 s apart, a standstill of 30 s every 600 points."""
    import datetime as dt

    rng = np.random.default_rng(0)
    lat = 48.0 + np.cumsum(rng.uniform(0.0, 1e-4, n))
    lon = 2.0 + np.cumsum(rng.uniform(-5e-5, 1e-4, n))
    ele = 100.0 + np.cumsum(rng.normal(0.0, 0.05, n))
    t = np.cumsum(np.where(np.arange(n) % 600 == 0, 30.0, 1.0))
    t0 = dt.datetime(2024, 5, 1, 8, 0, 0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.gpx"
        with open(path, "w") as f:
            f.write('<?xml version="1.0" encoding="UTF-8"?>\n<gpx version="1.1" creator="b" '
                    'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>\n')  # fmt: skip
            for i in range(n):
                stamp = (t0 + dt.timedelta(seconds=float(t[i]))).isoformat()
                f.write(f'<trkpt lat="{lat[i]:.7f}" lon="{lon[i]:.7f}"><ele>{ele[i]:.2f}</ele>'
                        f"<time>{stamp}Z</time></trkpt>\n")  # fmt: skip
            f.write("</trkseg></trk></gpx>\n")
        mb = path.stat().st_size / 1e6
        emsopt.read_gpx(path)  # warm-up
        secs, route = best_of(lambda: emsopt.read_gpx(path))
    print(f"read_gpx: {n} points ({mb:.1f} MB): {secs:.2f} s -> {route.s_m.size} knots, "
          f"{route.stop_s_m.size} stops, {route.length_m / 1000:.0f} km")  # fmt: skip


if __name__ == "__main__":
    main()
