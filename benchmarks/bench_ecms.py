"""ECMS by shooting (issue 6 target: under 0.5 s on bus-vecto-urban, within 0.5 % of the bound)
and the causal aecms beside it: gap to the certified bound, shots and wall time, for the
default (costate "auto": the three costate models, scan, search and blend), each costate model
alone, and the fast settings (constant costate, no search, no blend)."""

from __future__ import annotations

import platform
import time

import emsopt
from emsopt.methods.convex import lower_bound


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}")  # fmt: skip
    emsopt.solve(emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem(), "ecms")
    print(f"   {'scenario':<16} {'method':<6} {'costate':<10} {'status':<8} {'gap [%]':>8} "
          f"{'s0':>8} {'shots':>6} {'time [s]':>9}")  # fmt: skip
    for scenario in ("bus-sort2", "bus-vecto-urban", "car-wltc"):
        prob = emsopt.load_scenario(scenario).problem()
        lb = lower_bound(prob)
        fast = {"costate": "constant", "scan_shots": 0, "search_shots": 0, "blend": False}
        for method, opts in (("ecms", {}), ("ecms", {"costate": "constant"}),
                             ("ecms", {"costate": "dynamic"}), ("ecms", {"costate": "relaxation"}),
                             ("ecms", fast), ("aecms", {})):  # fmt: skip
            t0 = time.perf_counter()
            r = emsopt.solve(prob, method, **opts)
            t = time.perf_counter() - t0
            s0 = r.info.get("s0", float("nan"))
            shots = r.info.get("shots", "-")
            label = (
                "fast" if opts is fast else opts.get("costate", "auto" if method == "ecms" else "-")
            )
            print(f"   {scenario:<16} {method:<6} {label:<10} {r.status:<8} "
                  f"{(r.objective_J - lb) / lb * 100:>8.3f} {s0:>8.4f} {shots!s:>6} {t:>9.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
