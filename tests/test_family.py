"""The methods' claims on a seeded subset of the problem family (emsopt.family), not only on
the bundled scenarios (issue 12): the bound below every feasible result and random feasible
plans; dp never infeasible where another method is feasible; dp at 1001 points not beaten by
the heuristics (1e-6 relative) nor by the continuous optimisers beyond its grid's resolution;
results independent of call order; no "ok" with the terminal condition missed; the plant
serves dp's plan as it is."""

import numpy as np
import pytest

import emsopt
from emsopt.errors import EmsoptError, InfeasibleProblemError
from emsopt.family import draws, parse_seeds, random_problem
from emsopt.methods.convex import lower_bound
from emsopt.physics import COL

MAX_STAGES = 150  # small problems: the subset runs in a few minutes
N_SEEDS = 40
HEURISTICS = ("battery_only", "aecms", "power_filter")  # dp must beat them to 1e-6
OPTIMISERS = ("ecms", "convex")  # continuous decisions: dp within its grid's resolution
GRID_RTOL = 1e-3


def _subset():
    seeds, s = [], 0
    while len(seeds) < N_SEEDS:
        try:
            if random_problem(s).n <= MAX_STAGES:
                seeds.append(s)
        except InfeasibleProblemError:
            pass
        s += 1
    return seeds


SEEDS = _subset()


def test_the_family_is_deterministic_and_varied():
    a, b = random_problem(7), random_problem(7)
    assert np.array_equal(a.stages.P_D, b.stages.P_D) and a.terminal_sc == b.terminal_sc
    assert draws(7) == draws(7) and draws(7) != draws(8)
    kinds = {draws(s)["stage_kind"] for s in SEEDS} | {draws(s)["terminal_sc"] for s in SEEDS}
    assert kinds >= {"position", "time", "sustain", "full", "free"}
    assert {draws(s)["vehicle"] for s in SEEDS} == {"bus", "car"}
    assert {draws(s, "car")["vehicle"] for s in range(5)} == {"car"}


def test_bad_seeds_and_kinds_are_refused():
    with pytest.raises(emsopt.InvalidParameterError, match="seed"):
        random_problem(-1)
    with pytest.raises(emsopt.InvalidParameterError, match="kind"):
        random_problem(1, "truck")
    assert parse_seeds("0:3,7,2") == [0, 1, 2, 7]
    for bad in ("3:1", "a", "0:99999999999"):
        with pytest.raises(emsopt.InvalidParameterError, match="family seeds"):
            parse_seeds(bad)


def _run(problem, method, **opts):
    try:
        return emsopt.solve(problem, method, **opts)
    except EmsoptError as exc:  # infeasible, or a method that fails (recorded, not feasible)
        return exc


def _with_random_plans(problem, results, rng, scales):
    """``results`` plus random open-loop plans at the given fractions of the converter's rating,
    and the feasible ones of all (a method that raised counts as not feasible)."""
    rated = problem.powertrain.converter.rated_power_w
    for i, scale in enumerate(scales):
        plan = emsopt.Plan(rng.uniform(-1, 1, problem.n) * rated * scale)
        results[f"random plan {i}"] = emsopt.simulate(problem, plan, method=f"random {i}")
    return {m: r for m, r in results.items() if not isinstance(r, Exception) and r.feasible}


def _bound_below(problem, feasible, label=None):
    """The certified bound, checked below every feasible result (1e-9); None where the
    relaxation proves the problem infeasible, and then nothing may be feasible."""
    try:
        lb = lower_bound(problem)
    except InfeasibleProblemError:
        assert not feasible, list(feasible)
        return None
    for m, r in feasible.items():
        assert lb <= r.objective_J + 1e-9 * abs(r.objective_J), (label, m, lb, r.objective_J)
    return lb


@pytest.mark.parametrize("seed", SEEDS)
def test_the_claims_hold_on_the_family(seed):
    problem = random_problem(seed)
    results = {m: _run(problem, m) for m in ("dp", *HEURISTICS, *OPTIMISERS)}
    rng = np.random.default_rng(seed)
    feasible = _with_random_plans(problem, results, rng, (0.05, 0.3, 1.0))
    for m, r in feasible.items():  # "ok" means the terminal condition is met
        assert problem.terminal_ok(r.e_sc[-1]), m
    if _bound_below(problem, feasible) is None:
        return
    from emsopt.methods.convex import bound_status

    assert bound_status(problem) == "optimal"  # the "convex status optimal on all"
    if "dp" not in feasible:
        assert not feasible, f"dp: {results['dp']}; feasible: {list(feasible)}"
        return
    # every dp path is a plant trajectory: the plant serves each request of the plan as it is
    table = feasible["dp"].table
    served, asked = table[:, COL["P_cv"]], table[:, COL["P_cv_request"]]
    assert np.allclose(served, asked, rtol=1e-9, atol=1e-6), np.flatnonzero(served != asked)
    j_dp = feasible["dp"].objective_J
    for m, r in feasible.items():
        if m == "dp":
            continue
        rtol = GRID_RTOL if m in OPTIMISERS else 1e-6
        assert j_dp <= r.objective_J + rtol * abs(r.objective_J), (m, j_dp, r.objective_J)


@pytest.mark.parametrize("seed", SEEDS[:4])
def test_results_do_not_depend_on_call_order(seed):
    """ecms, dp and convex on a fresh problem and on one that has already seen the bound and
    the other methods: the same objective to the last bit."""
    fresh = {m: _run(random_problem(seed), m) for m in ("ecms", "dp", "convex")}
    used = random_problem(seed)
    try:
        lower_bound(used)
    except EmsoptError:
        pass
    for m in ("convex", "dp", "ecms"):
        again = _run(used, m)
        if isinstance(fresh[m], Exception):
            assert isinstance(again, Exception), m
        else:
            assert again.objective_J == fresh[m].objective_J, m


def test_emsopt_family_cli_writes_one_row_per_seed_and_method_and_resumes(tmp_path, capsys):
    from emsopt.cli import main

    out = tmp_path / "fam.csv"
    # the grid bound on 401 points, not "auto" (8441 on these short routes: 30 s against 13 s;
    # test_grid_bound.py checks "auto" in a family run)
    argv = ["family", "--seeds", "0:2,5", "--methods", "battery_only,dp", "--out", str(out),
            "--workers", "1", "--grid-bound", "401"]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "battery_only" in text and "gap_median_pct" in text and "infeasible" in text
    import pandas as pd

    df = pd.read_csv(out)
    assert len(df) == 6 and sorted(set(df["seed"])) == [0, 1, 5]
    assert set(df.columns) >= {"status", "objective_J", "bound_J", "gap_pct", "solve_time_s",
                               "error", "bound_status"}  # fmt: skip
    bounded = df["bound_J"].notna()
    assert bounded.any() and (df.loc[bounded, "bound_status"] == "optimal").all()
    assert "bound: " in text and "(problems)" in text
    assert main(argv) == 0  # a rerun skips the finished rows
    assert "6 already in" in capsys.readouterr().err
    df2 = pd.read_csv(out)
    assert len(df2) == 6 and df2["cell_id"].is_unique


WEAR_FACTORS = (1.0, 10.0, 100.0)  # times the economic weight of the problem's battery


# the first 20 of the subset in the default run, the other 20 marked slow (dp with the wear is
# about five times slower than without: BENCHMARKS.md, dp)
@pytest.mark.parametrize(
    "seed", [*SEEDS[:20], *(pytest.param(s, marks=pytest.mark.slow) for s in SEEDS[20:])]
)
def test_the_bound_and_dp_hold_with_the_battery_wear_on_the_family(seed):
    """With the wear in the objective (issue 16) at 1, 10 or 100 times the economic weight
    (drawn per seed): the bound below every feasible result and random plans, and dp at 1001
    points not beaten by the heuristics (1e-6) nor, beyond its grid's resolution, by convex."""
    import dataclasses

    from emsopt.ageing import economic_wear_weight

    base = random_problem(seed)
    rng = np.random.default_rng([seed, 16])
    factor = float(rng.choice(WEAR_FACTORS))
    w = factor * economic_wear_weight(base.battery)
    problem = dataclasses.replace(base, wear_weight_j_per_pct=w)
    results = {m: _run(problem, m) for m in ("dp", *HEURISTICS, "convex")}
    feasible = _with_random_plans(problem, results, rng, (0.05, 0.3))
    for r in feasible.values():
        assert r.objective_J == pytest.approx(
            r.metrics["battery_chemical_energy_J"] + w * r.metrics["battery_wear_pct"]
            + problem.current_weight * float(np.dot(r["I_B"] ** 2, problem.stages.dt)),
            rel=1e-9)  # fmt: skip
    if _bound_below(problem, feasible, factor) is None:
        return
    if "dp" not in feasible:
        assert not feasible, f"dp: {results['dp']}; feasible: {list(feasible)}"
        return
    # dp's grid: a continuous trajectory is followed within half a grid step per stage, each
    # step of SC energy worth at most m (ageing.wear_price_factor) of battery cost and its
    # losses; with the wear, the objective (energy less regeneration plus wear) can be near 0,
    # so the grid's error is measured by this, not relative to the objective (seed 26 at 10x:
    # dp 1001 points -0.256 MJ, 4001 points -0.297 MJ, convex -0.294 MJ, nlp -0.307 MJ)
    from emsopt.ageing import wear_price_factor

    dp = feasible["dp"]
    grid_tol = problem.n * dp.info["grid_resolution_J"] * wear_price_factor(problem)
    for m, r in feasible.items():
        if m == "dp" or m.startswith("random"):
            continue
        tol = max(GRID_RTOL * abs(r.objective_J), grid_tol) if m == "convex" else (
            1e-6 * abs(r.objective_J))  # fmt: skip
        assert dp.objective_J <= r.objective_J + tol, (factor, m, dp.objective_J, r.objective_J)
