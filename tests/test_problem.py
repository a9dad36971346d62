"""PowerSplitProblem: what it carries between calls (ProblemCache), declared and never changing
a method's result."""

import pytest

import emsopt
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
