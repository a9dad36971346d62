"""solve(): run one registered method on a problem and judge it by the plant."""

from __future__ import annotations

import time

from .methods import get_method
from .problem import PowerSplitProblem
from .result import Result
from .simulate import simulate

REFERENCE_METHOD = "battery_only_no_regen"


def reference_soc_delta(problem: PowerSplitProblem) -> float | None:
    """Battery SoC drop of the reference (battery only, no recuperation), cached per problem;
    None where the reference itself is not feasible on the problem (its battery cannot cover
    the demand alone, or it misses the SC's terminal condition): an improvement over a run
    that is not a valid trajectory means nothing, so improvement_pct is left empty."""
    if "reference_soc_delta" not in problem.cache:
        spec = get_method(REFERENCE_METHOD)
        res = simulate(problem, spec.build(problem), method=REFERENCE_METHOD)
        problem.cache["reference_soc_delta"] = (
            res.metrics["soc_batt_delta"] if res.feasible else None
        )
    return problem.cache["reference_soc_delta"]


def solve(problem: PowerSplitProblem, method: str, **options) -> Result:
    """Build ``method``'s Plan or Policy for ``problem`` with ``options`` and simulate it.

    Unknown methods and options raise; the time the method spends (planning, and deciding in
    closed loop) is solve_time_s; improvement_pct is against battery only without recuperation
    (empty where that reference is not feasible on the problem).
    """
    spec = get_method(method)
    opts = spec.resolve_options(options)
    t0 = time.perf_counter()
    decisions = spec.build(problem, **opts)
    t_build = time.perf_counter() - t0
    result = simulate(
        problem, decisions, method=method, options=opts, solve_time_s=t_build,
        reference_soc_delta=reference_soc_delta(problem),
    )  # fmt: skip
    if decisions.lower_bound_J is not None:  # a relaxation's certified bound (Plan / Policy)
        result.set_lower_bound(decisions.lower_bound_J)
    return result
