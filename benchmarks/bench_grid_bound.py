"""The bound by DP over cells of SC energy (convex.grid_lower_bound, formulations/grid_bound.md)
against the convex bound, on the problem family and with the battery wear.

    python benchmarks/bench_grid_bound.py [--seeds 0:40] [--points 801,1601]
                                          [--scenario bus-sort2,car-udds] [--weights 0,1,10,100]
                                          [--passes 1,2]

Part 1, the family (issue 12): per seed the best of dp and ecms (the best method's objective,
each run in the plant), the convex bound and the grid bound at each number of points; printed:
how often the grid bound is the tighter one and the tightness (the best method's gap to the
bound) with the convex bound alone and with the larger of the two, median and maximum, and
the grid bound's time. Every grid bound is checked below the best objective.

Part 2, the wear (issue 16): on each ``--scenario`` (comma-separated) at the weights (times the economic weight of
its battery), dp's gap to the convex bound and to the larger of the two (the grid bound with
``--passes``, its SoC band that of the trajectories no worse than dp's and, with the wear,
its first potential dp's costate, as emsopt.pareto takes it; ``--convex-start``: the convex program's
multipliers instead), and the grid bound's time. One core for numba's threads is not forced: the machine's (2 here).
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
import warnings

import numba
import numpy as np

import emsopt
from emsopt.ageing import economic_wear_weight
from emsopt.errors import EmsoptError
from emsopt.family import parse_seeds, random_problem
from emsopt.methods.convex import grid_lower_bound, lower_bound
from emsopt.methods.convex.relaxation import plan_upper_bound


def _best(problem, methods=("dp", "ecms")):
    best = np.inf
    for m in methods:
        try:
            r = emsopt.solve(problem, m)
        except EmsoptError:
            continue
        if r.feasible:
            best = min(best, r.objective_J)
    return best


def _gap(j, lb):
    return (j - lb) / abs(lb) * 100.0


def family(seeds, points):
    rows = []
    for seed in seeds:
        try:
            problem = random_problem(seed)
            convex = lower_bound(problem)
        except EmsoptError:
            continue
        best = _best(problem)
        if not np.isfinite(best):
            continue
        row = {"seed": seed, "convex": _gap(best, convex)}
        for pts in points:
            t0 = time.perf_counter()
            grid = grid_lower_bound(problem, points=pts)
            row[f"t{pts}"] = time.perf_counter() - t0
            assert grid <= best + 1e-9 * abs(best), (seed, pts, grid, best)
            row[f"grid{pts}"] = grid > convex
            row[f"both{pts}"] = _gap(best, max(convex, grid))
        rows.append(row)
    print(f"family: {len(rows)} feasible problems of seeds {seeds[0]}..{seeds[-1]}")
    c = np.array([r["convex"] for r in rows])
    print(f"  convex bound alone: tightness median {np.median(c):.4f} %, max {c.max():.4f} % "
          f"(seed {rows[int(np.argmax(c))]['seed']})")  # fmt: skip
    for pts in points:
        b = np.array([r[f"both{pts}"] for r in rows])
        t = np.array([r[f"t{pts}"] for r in rows])
        tighter = sum(r[f"grid{pts}"] for r in rows)
        print(f"  with the grid bound, {pts} points: tightness median {np.median(b):.4f} %, "
              f"max {b.max():.4f} % (seed {rows[int(np.argmax(b))]['seed']}); grid tighter on "
              f"{tighter} of {len(rows)}; its time {t.sum():.1f} s in all, max {t.max():.2f} s")  # fmt: skip


def wear(scenario, weights, points, passes=(1,), start=True):
    base = emsopt.load_scenario(scenario).problem()
    w0 = economic_wear_weight(base.battery)
    print(f"{scenario}: dp's gap to the bound at w = factor x {w0:.3g} J/% (economic)")
    for f in weights:
        problem = dataclasses.replace(base, wear_weight_j_per_pct=f * w0)
        convex = lower_bound(problem)
        run = emsopt.solve(problem, "dp")
        dp = run.objective_J
        j_ub = min(plan_upper_bound(problem), dp)  # as emsopt.pareto: the best feasible run
        line = f"  {f:g}x: convex {_gap(dp, convex):.3f} %"
        for pts in points:
            for n in passes:
                t0 = time.perf_counter()
                grid = grid_lower_bound(problem, points=pts, passes=n, upper_bound_J=j_ub,
                                        start=run.e_sc if start and f > 0 else None)  # fmt: skip
                line += (f", max(convex, grid {pts}, {n} pass{'es' if n > 1 else ''}) "
                         f"{_gap(dp, max(convex, grid)):.3f} % "
                         f"({time.perf_counter() - t0:.1f} s)")  # fmt: skip
        print(line, flush=True)


def main():
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0:40")
    ap.add_argument("--points", default="801,1601")
    ap.add_argument("--scenario", default="bus-sort2", help="bundled scenarios, comma-separated")
    ap.add_argument("--weights", default="0,1,3,10,30,100")
    ap.add_argument("--skip-family", action="store_true")
    ap.add_argument("--passes", default="1,2", help="passes of the wear's grid bounds")
    ap.add_argument(
        "--convex-start",
        action="store_true",
        help="the first potential from the convex multipliers, not dp's costate",
    )
    args = ap.parse_args()
    points = [int(p) for p in args.points.split(",")]
    print(f"{time.strftime('%Y-%m-%d')}, {platform.processor() or platform.machine()}, "
          f"numba threads {numba.get_num_threads()}")  # fmt: skip
    if not args.skip_family:
        family(parse_seeds(args.seeds), points)
    for scenario in args.scenario.split(","):
        wear(
            scenario,
            [float(w) for w in args.weights.split(",")],
            points[:1],
            [int(n) for n in args.passes.split(",")],
            start=not args.convex_start,
        )


if __name__ == "__main__":
    main()
