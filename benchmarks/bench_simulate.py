"""Speed of simulate() on an open-loop plan (target: >= 100,000 stages per second).

Prints stages per second for a long plan (the bus-vecto-urban stages repeated to 200,000) after
one warm-up run (numba compilation is cached on disk and excluded), and for the default
scenario itself; also the closed-loop path (a Policy replaying the same plan) for comparison.
"""

from __future__ import annotations

import platform
import time

import numpy as np

import emsopt
from emsopt.stages import Stages


def repeat_stages(st: Stages, n_target: int) -> Stages:
    reps = int(np.ceil(n_target / st.n))
    fields = {}
    for key, value in st.__dict__.items():
        if isinstance(value, np.ndarray):
            fields[key] = np.tile(value, reps)[:n_target]
        else:
            fields[key] = value
    return Stages(**fields)


def best_of(fn, repeats=5):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    base = emsopt.load_scenario("bus-vecto-urban").problem()
    rng = np.random.default_rng(0)
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}"
    )
    for n in (base.n, 200_000):
        st = base.stages if n == base.n else repeat_stages(base.stages, n)
        prob = emsopt.PowerSplitProblem(st, base.powertrain, 1.0, 1.0, terminal_sc="free")
        plan = emsopt.Plan(rng.uniform(-60e3, 60e3, prob.n))
        emsopt.simulate(prob, plan)  # warm-up (compilation, caches)
        t = best_of(lambda prob=prob, plan=plan: emsopt.simulate(prob, plan))
        print(
            f"open-loop plan, {prob.n:>7} stages: {t * 1e3:8.2f} ms, {prob.n / t:12,.0f} stages/s"
        )

    class Replay(emsopt.Policy):
        def decide(self, k, state):
            return plan.P_cv[k]

    prob = emsopt.PowerSplitProblem(base.stages, base.powertrain, 1.0, 1.0, terminal_sc="free")
    plan = emsopt.Plan(rng.uniform(-60e3, 60e3, prob.n))
    emsopt.simulate(prob, Replay())
    t = best_of(lambda: emsopt.simulate(prob, Replay()), 3)
    print(
        f"closed-loop policy, {prob.n:>5} stages: {t * 1e3:8.2f} ms, {prob.n / t:12,.0f} stages/s"
    )


if __name__ == "__main__":
    main()
