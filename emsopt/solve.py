"""solve(): run one registered method on a problem and judge it by the plant."""

from __future__ import annotations

import time

from .methods import get_method
from .problem import PowerSplitProblem
from .result import Result
from .simulate import simulate

REFERENCE_METHOD = "battery_only_no_regen"


def reference_soc_delta(problem: PowerSplitProblem) -> float | None:
    """Battery SoC drop of the reference (battery only, no recuperation), cached per problem.

    None where the reference itself is not feasible on the problem (its battery cannot cover
    the demand alone, or it misses the SC's terminal condition): an improvement over a run
    that is not a valid trajectory means nothing, so improvement_pct is left empty.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem; the value is cached in ``problem.cache``.

    Returns
    -------
    float or None
        The reference's battery SoC drop [-] (fraction), or None.
    """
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
    (empty where that reference is not feasible on the problem). A relaxation's certified
    lower bound, where the method gives one, is recorded in the result.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem to solve.
    method : str
        A registered method's name (:func:`method_names` lists them).
    **options
        The method's options (``emsopt methods`` lists them with their defaults); the ones
        not given take their defaults.

    Returns
    -------
    Result
        The method's decisions as the plant served them.

    Raises
    ------
    UnknownNameError
        For a method that is not registered.
    InvalidParameterError
        For an unknown option or a value the method refuses.
    InfeasibleProblemError
        Where the method proves the problem infeasible.
    SolverError
        Where the method's solver fails, or its decisions are not finite powers.

    See Also
    --------
    simulate : Runs given decisions through the plant.
    compare : Several methods on one problem.

    Examples
    --------
    >>> import emsopt
    >>> problem = emsopt.load_scenario("bus-vecto-urban").problem()  # doctest: +SKIP
    >>> result = emsopt.solve(problem, "dp")  # doctest: +SKIP
    >>> print(result.summary())  # doctest: +SKIP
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
