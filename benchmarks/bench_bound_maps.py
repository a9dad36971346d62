"""The certified bound on unusual but accepted converter maps (issue 19): majorant size and the
time of the default bound (two solves, band and joint envelope) on the issue's short route.

The route: 300 m downhill at 10 % and 10 m/s, a stop with a 60 s dwell, 1 s time stages; the
bundled bus with its battery's charge current limited to 1 A and the SC starting at 25 %,
terminal "full" (with --laps N > 1: N laps of it from standstill). Maps: the bundled one; the issue's map with its last efficiency raised until
it is accepted (0.6; 0.56: d(P eta)/dP = 0.013 at 200 kW; 0.5545: 5e-4, at the guard's
edge); a wavy 7-segment map. Each bound is timed warm (numba compiled, best of 3).

    python benchmarks/bench_bound_maps.py [--laps 1,6]
"""

from __future__ import annotations

import argparse
import time

import emsopt
from emsopt.methods.convex import converter_majorant, lower_bound
from emsopt.readers import from_profile
from emsopt.stages import build_stages

BP = [0, 2e3, 5e3, 10e3, 25e3, 50e3, 200e3]
MAPS = {
    "bundled bus": None,
    "issue map, last eta 0.6": (BP, [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.6]),
    "issue map, last eta 0.56": (BP, [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.56]),
    "issue map, last eta 0.5545": (BP, [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.5545]),
    "wavy": ([0, 5e3, 15e3, 30e3, 60e3, 90e3, 140e3, 200e3],
             [0.6, 0.9, 0.8, 0.95, 0.85, 0.97, 0.9, 0.93]),
}  # fmt: skip


def problem(mapping, laps):
    updates = {"battery.Maximum charge current [A]": 1.0}
    if mapping is not None:
        updates["converter.Efficiency power breakpoints [W]"] = mapping[0]
        updates["converter.Efficiency [-]"] = mapping[1]
    pt = emsopt.load_parameter_set("bus").copy_with(updates).to_powertrain()
    if laps == 1:
        route = from_profile([0.0, 300.0, 310.0], [10.0, 10.0, 0.0], grade=[-0.1] * 3,
                             dwell_s=[0, 0, 60.0])  # fmt: skip
    else:  # laps need a route that starts at standstill: 50 m to reach 10 m/s first
        route = from_profile([0.0, 50.0, 350.0, 360.0], [0.0, 10.0, 10.0, 0.0],
                             grade=[-0.1] * 4, dwell_s=[0, 0, 0, 60.0]).repeated(laps)  # fmt: skip
    st = build_stages(route, pt, kind="time", dt=1.0)
    return emsopt.PowerSplitProblem(st, pt, 0.8, 0.25, terminal_sc="full")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laps", default="1,6")
    args = ap.parse_args()
    lower_bound(problem(None, 1))  # compile the kernels once
    print(f"{'map':28s} {'stages':>6s} {'pieces':>6s} {'lift W':>9s} {'deficit W':>9s} "
          f"{'bound s':>8s} {'bound kWh':>10s}")  # fmt: skip
    for laps in (int(x) for x in args.laps.split(",")):
        for name, mapping in MAPS.items():
            best = float("inf")
            for _ in range(3):
                pr = problem(mapping, laps)  # a fresh problem: nothing cached
                t0 = time.perf_counter()
                lb = lower_bound(pr)
                best = min(best, time.perf_counter() - t0)
            pieces, _, _, margin, deficit = converter_majorant(pr.powertrain.converter)
            print(f"{name:28s} {pr.n:6d} {len(pieces):6d} {margin:9.3g} {deficit:9.4g} "
                  f"{best:8.3f} {lb / 3.6e6:10.5f}")  # fmt: skip


if __name__ == "__main__":
    main()
