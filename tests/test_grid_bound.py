"""The bound by DP over cells of SC energy (convex.grid_lower_bound, formulations/convex.md
section 9): its kernel against a dense evaluation, the bound below every feasible result and
random plans on the family subset, above the convex bound where the converter's light load
makes the convex one loose, and its refusals."""

import dataclasses

import numpy as np
import pytest
from test_family import SEEDS, _run, _with_random_plans

from emsopt.errors import EmsoptError, InfeasibleProblemError
from emsopt.family import random_problem
from emsopt.methods.convex import lower_bound
from emsopt.methods.convex.grid_bound import (
    GRID_BOUND_MAX_CELLS,
    _g_hat,
    _interval_min,
    grid_lower_bound,
)


def _dense(a, b, v, r, xs, fs, need, c_i, v2, dt, sigma, m=20001):
    """h = G(l(term(xi))) dt + sigma xi on m points of [a, b], with l the samples' chords less
    need (the function _interval_min bounds)."""
    xi = np.linspace(a, b, m)
    x = xi - r * xi * xi / (v * v)
    k = np.clip(np.searchsorted(xs, x, side="right") - 1, 0, xs.size - 2)
    slope = (fs[k + 1] - fs[k]) / (xs[k + 1] - xs[k])
    q = fs[k] + slope * (x - xs[k]) - need[k]
    g = np.array([_g_hat(float(qq), c_i, v2)[0] for qq in q])
    return g * dt + sigma * xi


@pytest.mark.parametrize("seed", range(6))
def test_the_kernel_bounds_the_dense_minimum_and_nearly_reaches_it(seed):
    rng = np.random.default_rng(seed)
    v, r, dt = rng.uniform(200, 400), rng.uniform(0.01, 0.1), rng.uniform(0.5, 4)
    xs = np.sort(rng.uniform(-8e4, 8e4, 40))
    # a nonincreasing, nonconvex F: a convex curve with a dent (the converter's light load)
    fs = 4e4 - 0.9 * xs + 2e-6 * xs**2 + 3e3 * np.exp(-((xs / 1e4) ** 2))
    fs = np.minimum.accumulate(fs)
    need = rng.uniform(0, 5, xs.size - 1)
    c_i, v2 = float(rng.choice([0.0, 0.01, 0.1])), rng.uniform(300, 700) ** 2
    sigma = rng.uniform(0.5, 1.3) * dt
    lo_x, hi_x = np.sort(rng.uniform(xs[0], xs[-1], 2))
    a = v * 2 * lo_x / (v + np.sqrt(v * v - 4 * r * lo_x))
    b = v * 2 * hi_x / (v + np.sqrt(v * v - 4 * r * hi_x))
    bound = _interval_min(a, b, lo_x, hi_x, v, r, xs, fs, need, xs.size, c_i, v2, dt, sigma)
    dense = _dense(a, b, v, r, xs, fs, need, c_i, v2, dt, sigma).min()
    assert bound <= dense + 1e-9 * abs(dense)
    assert bound >= dense - 1e-3 * abs(dense)  # the tangents' crossing is close


# the first 20 problems of the family subset without a wear weight (all of them: w = 0)
@pytest.mark.parametrize("seed", SEEDS[:20])
def test_the_grid_bound_holds_below_every_feasible_result_on_the_family(seed):
    problem = random_problem(seed)
    results = {m: _run(problem, m) for m in ("dp", "ecms", "aecms", "battery_only")}
    feasible = _with_random_plans(problem, results, np.random.default_rng([seed, 9]),
                                  (0.05, 0.3, 1.0))  # fmt: skip
    try:
        lower_bound(problem)
    except InfeasibleProblemError:
        assert not feasible
        return
    bound = grid_lower_bound(problem, points=201)
    assert np.isfinite(bound) or not feasible
    for m, r in feasible.items():
        assert bound <= r.objective_J + 1e-9 * abs(r.objective_J), (m, bound, r.objective_J)


def test_the_grid_bound_is_tighter_than_the_convex_one_where_the_converter_time_shares():
    """Seed 170 (bus, c_I = 0.1): the convex bound is 0.26 % below dp, because the convex
    program lets a stage mix converter operating points at light load; the grid bound does
    not, and comes closer with more cells."""
    problem = random_problem(170)
    convex = lower_bound(problem)
    coarse = grid_lower_bound(problem, points=401)
    fine = grid_lower_bound(problem, points=801)
    assert convex < coarse < fine
    dp = _run(problem, "dp")
    assert fine <= dp.objective_J


def test_the_grid_bound_refuses_what_it_cannot_bound(monkeypatch):
    from emsopt.methods.convex import grid_bound

    problem = random_problem(SEEDS[0])
    worn = dataclasses.replace(problem, wear_weight_j_per_pct=1e9)
    with pytest.raises(EmsoptError, match="wear_weight_j_per_pct"):
        grid_lower_bound(worn)
    for name, bad in (("points", 2), ("samples", 10**6), ("passes", 0), ("points", 3.5)):
        with pytest.raises(EmsoptError, match=name):
            grid_lower_bound(problem, **{name: bad})
    assert GRID_BOUND_MAX_CELLS == grid_bound.GRID_BOUND_MAX_CELLS
    monkeypatch.setattr(grid_bound, "GRID_BOUND_MAX_CELLS", 100 * (problem.n + 1))
    grid_lower_bound(problem, points=101)  # 100 cells: at the limit
    with pytest.raises(EmsoptError, match="GRID_BOUND_MAX_CELLS"):
        grid_lower_bound(problem, points=102)


def test_a_family_run_takes_the_larger_bound_and_refuses_bad_points(tmp_path):
    """problem_bound with the grid keeps the larger of the two certified bounds; run_family
    refuses grid points it cannot use, naming the field."""
    import emsopt
    from emsopt.family import run_family
    from emsopt.sweep import problem_bound

    seed = 13  # bus, free end: the grid bound is above the convex one (BENCHMARKS.md, family)
    name = f"family:mixed:{seed}"
    alone = problem_bound(name, ())
    both = problem_bound(name, (), grid_points=801)
    grid = grid_lower_bound(random_problem(seed), points=801)
    assert alone[0] < grid and both[0] == max(alone[0], grid) and both[2] == alone[2]
    for bad in (1, -1, 2.5, 200_000):
        with pytest.raises(emsopt.InvalidParameterError, match="grid_points"):
            run_family([seed], ["dp"], out=tmp_path / "f.csv", grid_points=bad, progress=False)
