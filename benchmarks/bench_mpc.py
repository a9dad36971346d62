"""Receding-horizon convex MPC on bus-vecto-urban (issue 5): the gap to the certified bound as
the horizon shrinks (p = 10, 30, 100, 300; target: p = 100 within 2 %), the step time at
p = 100 with cvxpy's own overhead apart from the solver's (targets: median below 5 ms for the
cone program with Clarabel, below 2 ms for the QP with OSQP), and what prediction error costs.
Issue 17 item 2: at p = 100 each variant also runs with engine="cvxpy" (every step through
cvxpy, the reference) in the same run: the step's ratio, and the closed-loop objectives'
relative difference (target 1e-6; step targets 0.5 ms for the QP, 2 ms for the cone), and
the cone's first try (no iterative refinement) against Clarabel's defaults at every step.
"""

from __future__ import annotations

import platform
import time

import emsopt
from emsopt.methods.convex import lower_bound


def run(problem, lb, **options):
    t0 = time.perf_counter()
    r = emsopt.solve(problem, "mpc", **options)
    total = time.perf_counter() - t0
    step = r.info["step_median_s"]  # one solve, cvxpy included
    solver = r.info["solver_median_s"]
    overhead = r.info["overhead_median_s"]
    gap = (r.objective_J - lb) / lb * 100
    opts = ", ".join(f"{k}={v}" for k, v in options.items())
    print(f"   {opts:<52} {r.status:<18} {gap:>8.3f} {step * 1e3:>10.2f} {solver * 1e3:>10.2f} "
          f"{overhead * 1e3:>10.2f} {total:>8.1f}")  # fmt: skip
    return r


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}")  # fmt: skip
    prob = emsopt.load_scenario("bus-vecto-urban").problem()
    lb = lower_bound(prob)
    print(f"bus-vecto-urban, {prob.n} stages, bound {lb / 3.6e6:.4f} kWh")
    print(f"   {'options':<52} {'status':<18} {'gap [%]':>8} {'step [ms]':>10} "
          f"{'solver':>10} {'overhead':>10} {'total [s]':>8}")  # fmt: skip
    print("   (step: median wall time of one program's solve, the data's update included; "
          "solver: the solver's own solve call (engine cvxpy: the time the solver reports); "
          "overhead: the rest (engine cvxpy: cvxpy's compilation_time))")  # fmt: skip
    for p in (10, 30):
        run(prob, lb, horizon=p, variant="cone")
    for variant in ("cone", "qp"):
        ref = run(prob, lb, horizon=100, variant=variant, engine="cvxpy")
        new = run(prob, lb, horizon=100, variant=variant)
        if variant == "cone":
            new_cone = new
        print(f"   -> {variant}: the direct engine's step is {ref.info['step_median_s'] / new.info['step_median_s']:.2f}"
              f" times faster than cvxpy's; objectives differ by "
              f"{abs(new.objective_J / ref.objective_J - 1):.1e} relative")  # fmt: skip
    # the cone's first try without iterative refinement against Clarabel's defaults, the
    # reference closed loop before 2026-12-22 (both direct)
    from emsopt.methods import mpc as mpc_module

    first = dict(mpc_module.SETTINGS["CLARABEL"])
    mpc_module.SETTINGS["CLARABEL"] = {}
    try:
        print("   Clarabel's defaults at every step (the reference before 2026-12-22):")
        ref = run(prob, lb, horizon=100, variant="cone")
    finally:
        mpc_module.SETTINGS["CLARABEL"] = first
    print(f"   -> cone: the first try {first} makes the step "
          f"{ref.info['step_median_s'] / new_cone.info['step_median_s']:.2f} times faster; "
          f"objectives differ by {abs(new_cone.objective_J / ref.objective_J - 1):.1e} "
          f"relative; {new_cone.info['retried_solves']} of {new_cone.info['solves']} solves "
          "retried with the defaults")  # fmt: skip
    run(prob, lb, horizon=300, variant="cone")
    for prediction, err in (("noise", 0.1), ("noise", 0.3), ("scale", 0.1), ("scale", -0.1)):
        run(prob, lb, horizon=100, variant="cone", prediction=prediction, prediction_error=err)


if __name__ == "__main__":
    main()
