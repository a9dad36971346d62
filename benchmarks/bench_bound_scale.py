"""The certified bound at scale (issue 17, item 1): the bound by blocks
(emsopt.methods.convex.block_bound, formulations/convex.md 3b) on 2 local Dask workers, on
routes of 1, 2, 4 and 8 laps of VECTO urban (the bundled bus-long's route, 40 km a lap), with
the time exponent in the number of stages fitted from them; and on bus-long itself (7 laps,
15,035 stages) against the monolithic default bound, run in a fresh process, with the peak
memory of each.

Targets (issue 17): bus-long's bound <= 10 s on 2 workers, <= 1 GiB, within 0.01 % of the
monolithic bound; a 2,750 km route (about 70 laps) in <= 120 s; the exponent <= 1.05.
``--laps`` changes the sizes (e.g. 1,2,4,8,70 for the 2,750 km route; beyond 8 laps the
battery has 5 strings for every 6 laps, so that it can serve the route).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time

import numpy as np

MONOLITHIC = r"""
import json, resource, sys, time
import emsopt
from emsopt.methods.convex import lower_bound
problem = emsopt.load_scenario("bus-long").problem()
t0 = time.perf_counter()
value = lower_bound(problem)
print(json.dumps({"seconds": time.perf_counter() - t0, "value_J": value,
                  "peak_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


def _peak_bytes():
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def by_blocks(client, laps):
    import emsopt
    from emsopt.methods.convex import block_bound

    over = {"route.laps": laps}
    if laps > 8:  # bus-long's 5 battery strings serve 8 laps; 5 more for every 6 laps beyond
        over["battery_cells_parallel"] = 5 * -(-laps // 6)
    problem = emsopt.load_scenario("bus-long", over).problem()
    client.run(lambda: None)  # the workers up before the clock starts
    t0 = time.perf_counter()
    b = block_bound(problem, client=client)
    secs = time.perf_counter() - t0
    peaks = client.run(_peak_bytes)
    print(f"   {laps:>4} laps {problem.n:>7} stages {problem.route.length_m / 1e3:>7.0f} km: "
          f"{secs:>7.1f} s (aecms {b.seconds['upper_bound']:.1f}, prices "
          f"{b.seconds['prices']:.1f}, blocks {b.seconds['blocks']:.1f}), "
          f"{b.cuts.size + 1} blocks, workers' peak {max(peaks.values()) / 2**30:.3f} GiB, "
          f"bound {b.value_J / 3.6e6:.4f} kWh", flush=True)  # fmt: skip
    return problem.n, secs, b.value_J


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laps", default="1,2,4,8")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-monolithic", action="store_true")
    args = ap.parse_args()
    from emsopt.cluster import dask_client

    print(f"machine: {platform.node()} {platform.machine()}, Python {platform.python_version()}")
    laps = [int(x) for x in args.laps.split(",")]
    with dask_client(None, args.workers) as client:
        print(f"the bound by blocks on {args.workers} local workers:")
        rows = [by_blocks(client, n) for n in laps]
        if len(rows) >= 2:
            n, t = np.log([r[0] for r in rows]), np.log([r[1] for r in rows])
            slope = np.polyfit(n, t, 1)[0]
            print(f"   time exponent in the stages (least squares over {len(rows)} sizes): "
                  f"{slope:.3f} (target <= 1.05)")  # fmt: skip
        if args.no_monolithic:
            return
        _, secs, value = by_blocks(client, 7)
    out = subprocess.run([sys.executable, "-c", MONOLITHIC], capture_output=True, text=True,
                         check=True)  # fmt: skip
    mono = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"bus-long, the monolithic default bound in a fresh process: {mono['seconds']:.1f} s, "
          f"peak {mono['peak_bytes'] / 2**30:.3f} GiB, {mono['value_J'] / 3.6e6:.4f} kWh; by "
          f"blocks {secs:.1f} s ({mono['seconds'] / secs:.2f} times faster), relative "
          f"difference {(value - mono['value_J']) / mono['value_J']:.2e} (target 1e-4)")  # fmt: skip


if __name__ == "__main__":
    main()
