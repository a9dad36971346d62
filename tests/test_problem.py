"""PowerSplitProblem: the values it refuses at construction (bad fields, a route that needs more
energy than the battery's window holds), and what it carries between calls (ProblemCache),
declared and never changing a method's result."""

import pytest
from conftest import one_stage_problem, simple_powertrain

import emsopt
from emsopt.errors import InvalidParameterError
from emsopt.problem import ProblemCache


def test_the_cache_takes_only_declared_kinds():
    cache = ProblemCache()
    cache["reference_soc_delta"] = 0.1
    cache[("convex_lower_bound", "CLARABEL", True)] = 1.0
    assert "reference_soc_delta" in cache and len(cache) == 2
    assert cache.setdefault(("soc_band", 1.0, 3), "band") == "band"
    for key in ("ecms_guess", ("mpc_state", 1)):
        with pytest.raises(KeyError, match="not a declared kind"):
            cache[key] = 1
        with pytest.raises(KeyError, match="not a declared kind"):
            cache.setdefault(key, 1)
    assert cache.get("convex_sc_dual") is None


def test_a_method_after_the_bound_gives_what_it_gives_on_a_fresh_problem():
    """Issue 14: two runs of a method on two fresh copies of a problem, one with the bound
    computed first, give identical results (bus-sort2: ecms once read the bound's dual only
    if present)."""
    from emsopt.methods.convex import lower_bound

    make = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem
    for method in ("ecms", "aecms", "convex"):
        fresh = emsopt.solve(make(), method)
        seen = make()
        lower_bound(seen)
        assert "convex_lower_bound" in {k[0] for k in seen.cache._d if isinstance(k, tuple)}
        again = emsopt.solve(seen, method)
        assert again.objective_J == fresh.objective_J, method
        assert (again.table == fresh.table).all(), method


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"soc_batt_window": (0.9, 0.2)}, "inverted"),
        ({"soc_sc_window": (0.5, 0.5)}, "inverted"),
        ({"soc_batt_initial": 0.05}, "outside the battery window"),
        ({"soc_sc_initial": 1.5}, "soc_sc_initial"),
        ({"terminal_sc": "maybe"}, "terminal_sc"),
        ({"current_weight": -1.0}, "current_weight"),
    ],
)
def test_problem_rejects_bad_values(sort2_problem, kwargs, match):
    base = dict(stages=sort2_problem.stages, powertrain=sort2_problem.powertrain)
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.PowerSplitProblem(**base, **kwargs)


def test_a_route_that_needs_more_energy_than_the_window_holds_is_refused_at_once():
    """5 MJ of demand against 2.2 MJ in the battery's window and 0.6 MJ in the SC: refused
    at construction, for every method, with the shortfall in kWh (issue 12)."""
    pt = simple_powertrain()
    with pytest.raises(emsopt.InfeasibleProblemError, match=r"short by at least 0\.[5-6]\d* kWh"):
        one_stage_problem(pt, 100e3, dt=10.0, soc=0.12, n=5)
