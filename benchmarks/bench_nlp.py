"""The full-horizon NLP (issue 6 targets: under 10 s on bus-vecto-urban, within 0.05 % of the
bound on bus-vecto-urban and car-wltc): gap to the certified bound, IPOPT's iterations and
status, wall time by part; the DP it starts from beside it, and a start from the convex plan."""

from __future__ import annotations

import platform
import time

import emsopt
from emsopt.errors import SolverError
from emsopt.methods.convex import lower_bound


def gap(r, lb):
    return (r.objective_J - lb) / lb * 100


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}")  # fmt: skip
    warm = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    emsopt.solve(warm, "nlp")  # compile the kernels once
    print(f"   {'scenario':<16} {'method':<14} {'status':<8} {'gap [%]':>8} {'iter':>5} "
          f"{'warm [s]':>8} {'ipopt [s]':>9} {'total [s]':>9}  IPOPT")  # fmt: skip
    for scenario in ("bus-sort2", "bus-vecto-urban", "car-wltc"):
        prob = emsopt.load_scenario(scenario).problem()
        lb = lower_bound(prob)
        t0 = time.perf_counter()
        dp = emsopt.solve(prob, "dp")
        t_dp = time.perf_counter() - t0
        print(f"   {scenario:<16} {'dp':<14} {dp.status:<8} {gap(dp, lb):>8.4f} {'-':>5} "
              f"{'-':>8} {'-':>9} {t_dp:>9.2f}")  # fmt: skip
        for ws, max_iter in (("dp", 500), ("convex", 300)):
            t0 = time.perf_counter()
            try:
                r = emsopt.solve(prob, "nlp", warm_start=ws, max_iter=max_iter)
            except SolverError as exc:
                print(f"   {scenario:<16} {'nlp/' + ws:<14} {'failed':<8} {'-':>8} "
                      f"{max_iter:>5} {'-':>8} {'-':>9} {time.perf_counter() - t0:>9.2f}  "
                      f"{str(exc)[:90]}")  # fmt: skip
                continue
            t = time.perf_counter() - t0
            i = r.info
            print(f"   {scenario:<16} {'nlp/' + ws:<14} {r.status:<8} {gap(r, lb):>8.4f} "
                  f"{i['iterations']:>5} {i['warm_start_s']:>8.2f} {i['ipopt_s']:>9.2f} "
                  f"{t:>9.2f}  {i['ipopt_status']}")  # fmt: skip


if __name__ == "__main__":
    main()
