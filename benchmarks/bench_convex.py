"""The convex relaxation's speed (issue 5): the full-horizon solve of bus-vecto-urban including
cvxpy's compilation (target: under 1 s), and a scaling run at 500, 2000, 8000 and 20000 stages
(the bus-vecto-urban stages cut or repeated) whose time should grow close to linearly (fitted
exponent at most 1.3). cvxpy's compilation is reported apart from the solver's own time.
"""

from __future__ import annotations

import platform
import time

import numpy as np

import emsopt
from emsopt.methods.convex import Relaxation
from emsopt.stages import Stages


def stages_of_length(st: Stages, n: int) -> Stages:
    reps = int(np.ceil(n / st.n))
    fields = {}
    for key, value in st.__dict__.items():
        fields[key] = np.tile(value, reps)[:n] if isinstance(value, np.ndarray) else value
    return Stages(**fields)


def timed_solve(problem, joint=False):
    t0 = time.perf_counter()
    relax = Relaxation(problem, problem.n, joint=joint)
    t_build = time.perf_counter() - t0
    relax.solve("CLARABEL")
    total = time.perf_counter() - t0
    solver = relax.cp_problem.solver_stats.solve_time
    compile_s = relax.cp_problem.compilation_time or 0.0
    return total, t_build, compile_s, solver, relax.cp_problem.solver_stats.num_iters


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}")  # fmt: skip
    prob = emsopt.load_scenario("bus-vecto-urban").problem()
    timed_solve(emsopt.load_scenario("bus-sort2").problem())  # imports and first compile
    print("\n1. bus-vecto-urban, full horizon (2142 stages), best of 3")
    runs = [timed_solve(prob) for _ in range(3)]
    total, build, comp, solver, iters = min(runs)
    print(f"   total {total:.3f} s = building the cvxpy problem {build:.3f} s + compiling "
          f"{comp:.3f} s + Clarabel {solver:.3f} s (+ interface); {iters} iterations")  # fmt: skip

    print("\n1b. the default bound: first pass (the relaxation alone, its plan simulated: an "
          "upper bound J_ub),\n    the SoC band of trajectories no worse than J_ub, the joint "
          "envelope on it, the second solve")  # fmt: skip
    from emsopt.methods.convex import (
        INTERNAL_EPS_W,
        joint_envelope,
        lower_bound,
        plan_upper_bound,
        soc_band,
    )

    best = None
    for _ in range(3):
        fresh = emsopt.load_scenario("bus-vecto-urban").problem()
        t0 = time.perf_counter()
        j_ub = plan_upper_bound(fresh)
        t_ub = time.perf_counter() - t0
        s_lo, s_hi = soc_band(fresh, j_ub)
        rows, _, _ = joint_envelope(fresh, upper_bound_J=j_ub)
        rows_i, _, _ = joint_envelope(fresh, eps_w=INTERNAL_EPS_W, upper_bound_J=j_ub,
                                      coordinate="internal")  # fmt: skip
        t_env = time.perf_counter() - t0 - t_ub
        lb = lower_bound(fresh)
        total = time.perf_counter() - t0
        if best is None or total < best[0]:
            best = (total, t_ub, t_env, total - t_ub - t_env, rows.size, rows_i.size, j_ub, lb,
                    float(np.max(s_hi - s_lo)))  # fmt: skip
    total, t_ub, t_env, t_solve, lines, lines_i, j_ub, lb, width = best
    print(f"   total {total:.3f} s = first pass {t_ub:.3f} s + band and lines {t_env:.3f} s "
          f"({lines} lines in P_sc, {lines / prob.n:.1f} per stage, and {lines_i} in P_int) "
          f"+ second solve {t_solve:.3f} s "
          f"(best of 3)")  # fmt: skip
    print(f"   J_ub {j_ub / 3.6e6:.4f} kWh, widest SoC band {width:.4f}, bound "
          f"{lb / 3.6e6:.4f} kWh")  # fmt: skip
    runs = [timed_solve(prob, joint=True) for _ in range(3)]
    total, build, comp, solver, iters = min(runs)
    print(f"   for comparison, the envelope without J_ub (the band bounded from above only): total "
          f"{total:.3f} s, Clarabel {solver:.3f} s, {iters} iterations")  # fmt: skip

    print("\n2. scaling (stages of bus-vecto-urban cut or repeated; terminal condition free)")
    print(f"   {'stages':>7} {'total [s]':>10} {'compile [s]':>12} {'solver [s]':>11} {'iters':>6}")
    ns, ts = [], []
    for n in (500, 2000, 8000, 20000):
        st = stages_of_length(prob.stages, n)
        p = emsopt.PowerSplitProblem(st, prob.powertrain, 1.0, 1.0, terminal_sc="free")
        total, build, comp, solver, iters = timed_solve(p)
        ns.append(n)
        ts.append(total)
        print(f"   {n:>7} {total:>10.3f} {comp:>12.3f} {solver:>11.3f} {iters:>6}")
    slope = np.polyfit(np.log(ns), np.log(ts), 1)[0]
    print(f"   fitted exponent of time against stages: {slope:.2f} (target <= 1.3)")


if __name__ == "__main__":
    main()
