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
    _linear_cost,
    _wear_cost_minorant,
    _wear_piece_min,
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
    none = np.zeros(0)
    bound = _interval_min(a, b, lo_x, hi_x, v, r, xs, fs, need, xs.size, c_i, v2, dt, sigma, none,
                          none)  # fmt: skip
    dense = _dense(a, b, v, r, xs, fs, need, c_i, v2, dt, sigma).min()
    assert bound <= dense + 1e-9 * abs(dense)
    assert bound >= dense - 1e-3 * abs(dense)  # the tangents' crossing is close


def _worn(seed, factor):
    from emsopt.ageing import economic_wear_weight

    base = random_problem(seed)
    return dataclasses.replace(
        base, wear_weight_j_per_pct=factor * economic_wear_weight(base.battery)
    )


@pytest.mark.parametrize("factor", [1.0, 100.0])
def test_the_wear_cost_minorant_lies_below_the_least_cost_from_the_right(factor):
    """L(q) <= min over q' >= q of q' + c_I q'^2 / Voc^2 + w K_w f(|q'| / (Voc Q)), the
    published model's f, on a dense grid of chemical powers, and within 1 % of it (and 1e-4
    of its range: the chords' allowance)."""
    problem = dataclasses.replace(_worn(SEEDS[0], factor), current_weight=0.01)
    bat = problem.battery
    life = bat.cycle_life
    v = np.array([bat.ocv(bat.soc_max)])
    qg, lg = _wear_cost_minorant(problem, v, 401)
    q = np.linspace(qg[0, 0], qg[0, -1], 200_001)
    c = np.abs(q) / (v[0] * bat.capacity_ah)
    wk = problem.wear_weight_j_per_pct * life.wear_rate_coefficient()
    cost = q + 0.01 * q * q / v[0] ** 2 + wk * c * life.severity(c)
    least = np.minimum.accumulate(cost[::-1])[::-1]
    low = np.array([_linear_cost(x, qg[0], lg[0]) for x in q[::50]])
    assert np.all(low <= least[::50] + 1e-9 * np.abs(least[::50]))
    assert np.all(low >= least[::50] - 1e-2 * np.abs(least[::50]) - 1e-4 * np.max(np.abs(least)))


@pytest.mark.parametrize("seed", range(4))
def test_the_wear_kernel_bounds_the_dense_minimum(seed):
    rng = np.random.default_rng([seed, 16])
    v, r, dt = rng.uniform(200, 400), rng.uniform(0.01, 0.1), rng.uniform(0.5, 4)
    qg = np.sort(rng.uniform(-2e5, 2e5, 30))
    lg = np.maximum.accumulate(np.cumsum(rng.uniform(0, 1, 30)) * 1e4 - 1e5)  # nondecreasing
    f0, slope = rng.uniform(-5e4, 5e4), -rng.uniform(0.8, 1.5)
    pa, pb = np.sort(rng.uniform(-1e5, 1e5, 2))
    ia = v * 2 * pa / (v + np.sqrt(v * v - 4 * r * pa))
    ib = v * 2 * pb / (v + np.sqrt(v * v - 4 * r * pb))
    sigma = rng.uniform(0.2, 3.0) * dt
    bound = _wear_piece_min(ia, ib, pa, pb, v, r, f0, slope, qg, lg, dt, sigma)
    xi = np.linspace(ia, ib, 20001)
    x = xi - r * xi * xi / (v * v)
    dense = np.array([_linear_cost(f0 + slope * t, qg, lg) for t in x]) * dt + sigma * xi
    assert bound <= dense.min() + 1e-9 * abs(dense.min())
    assert bound >= dense.min() - 1e-3 * abs(dense.min())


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


@pytest.mark.parametrize("seed", SEEDS[:10])
def test_the_grid_bound_holds_with_the_battery_wear_on_the_family(seed):
    """With the wear at 1, 10 or 100 times the economic weight (drawn per seed): the grid bound
    below dp, convex and random plans."""
    rng = np.random.default_rng([seed, 16])
    problem = _worn(seed, float(rng.choice([1.0, 10.0, 100.0])))
    results = {m: _run(problem, m) for m in ("dp", "convex", "battery_only")}
    feasible = _with_random_plans(problem, results, rng, (0.05, 0.3))
    try:
        convex = lower_bound(problem)
    except InfeasibleProblemError:
        assert not feasible
        return
    bound = grid_lower_bound(problem, points=201)
    for m, r in feasible.items():
        assert bound <= r.objective_J + 1e-9 * abs(r.objective_J), (m, bound, r.objective_J)
    assert np.isfinite(convex)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_the_grid_bound_started_from_a_trajectorys_costate_holds_and_is_its_own_bound(seed):
    """start (emsopt.pareto's): the first potential from dp's costate, two passes, at 100 times
    the economic wear weight: below dp, ecms and random plans; cached apart from the bound
    without it (the same value as a fresh problem's); a start of the wrong length refused."""
    problem = _worn(seed, 100.0)
    results = {m: _run(problem, m) for m in ("dp", "ecms", "battery_only")}
    feasible = _with_random_plans(problem, results, np.random.default_rng([seed, 7]), (0.3,))
    if "dp" not in feasible:
        pytest.skip("dp has no trajectory here")
    dp = feasible["dp"]
    j_ub = min(r.objective_J for r in feasible.values())
    started = grid_lower_bound(problem, points=201, passes=2, upper_bound_J=j_ub, start=dp.e_sc)
    for m, r in feasible.items():
        assert started <= r.objective_J + 1e-9 * abs(r.objective_J), (m, started, r.objective_J)
    plain = grid_lower_bound(problem, points=201, passes=2, upper_bound_J=j_ub)
    fresh = grid_lower_bound(dataclasses.replace(problem), points=201, passes=2,
                             upper_bound_J=j_ub)  # fmt: skip
    assert plain == fresh
    with pytest.raises(EmsoptError, match="start must hold"):
        grid_lower_bound(problem, points=201, start=dp.e_sc[:-1])


def test_the_grid_bound_refuses_what_it_cannot_bound(monkeypatch):
    from emsopt.methods.convex import grid_bound

    problem = random_problem(SEEDS[0])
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


def test_auto_points_spend_the_budget_of_pairs_and_refine_short_routes():
    """points="auto": odd, within the range, finer for shorter routes (the same budget of
    pairs of cells), the estimated pairs within the budget, and the same bound as asking for
    that many points."""
    from emsopt.methods.convex.grid_bound import (
        GRID_BOUND_AUTO_PAIRS,
        GRID_BOUND_AUTO_RANGE,
        auto_points,
        check_points,
    )

    short, long_ = random_problem(86), random_problem(1)  # 17 and 279 stages
    a, b = auto_points(short), auto_points(long_)
    for pts in (a, b):
        assert pts % 2 == 1 and GRID_BOUND_AUTO_RANGE[0] <= pts <= GRID_BOUND_AUTO_RANGE[1]
    assert a > b
    plant = long_.plant
    window = plant.energy_upper_j - plant.energy_min_j
    v = (2 * plant.energy_upper_j / plant.capacitance_f) ** 0.5
    span = min(v * plant.sc_max_current_a, v * v / (2 * plant.esr_ohm)) + v * plant.sc_max_current_a
    share = np.minimum(1.0, span * long_.stages.dt / window).sum()
    assert (b - 1) ** 2 * share <= GRID_BOUND_AUTO_PAIRS < (b + 2) ** 2 * share
    assert grid_lower_bound(short, points="auto") == grid_lower_bound(short, points=a)
    assert check_points("x", " Auto ") == "auto" and check_points("x", 0) == 0
    with pytest.raises(EmsoptError, match="grid_lower_bound: points"):
        grid_lower_bound(short, points=0)


def test_the_cli_takes_grid_points_as_auto_a_number_or_refuses_them_in_one_line(tmp_path, capsys):
    """emsopt family --grid-bound: 0 is the convex bound alone (bound_J the same as without
    the grid on a problem where the convex one is the tighter), a word other than auto exits
    2 with one line."""
    import pandas as pd

    from emsopt.cli import main

    base = ["family", "--seeds", "13", "--methods", "dp", "--workers", "1"]
    assert main([*base, "--out", str(tmp_path / "a.csv"), "--grid-bound", "0"]) == 0
    assert main([*base, "--out", str(tmp_path / "b.csv"), "--grid-bound", "401"]) == 0
    alone = pd.read_csv(tmp_path / "a.csv")["bound_J"].iloc[0]
    grid = pd.read_csv(tmp_path / "b.csv")["bound_J"].iloc[0]
    assert grid > alone  # seed 13: the grid bound is the tighter (BENCHMARKS.md, family)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main([*base, "--out", str(tmp_path / "c.csv"), "--grid-bound", "fine"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--grid-bound" in err and "auto" in err and len(err.splitlines()) == 1


def test_a_move_at_the_converters_rating_from_low_in_a_cell_keeps_a_bound_below_its_cost():
    """A review found moves at the converter's rating that start low in their cell, feasible in
    the plant, whose pair bound was infinite (the rating was read as an SC internal power at
    the cell's top voltage, where it is least); on seed 29 at 401 points: every such move's
    pair bound is finite and at most the plant's cost of the stage."""
    from emsopt.methods.convex import grid_bound as gb
    from emsopt.methods.convex.band import battery_kappa, soc_band
    from emsopt.methods.convex.envelope import _stage_samples, stage_arguments
    from emsopt.methods.convex.relaxation import plan_upper_bound
    from emsopt.physics import COL, NCOL, _sc_voltage, plant_step

    problem, points = random_problem(29), 401
    j_ub = plan_upper_bound(problem)
    x, g, g2_down, g1, floor, per_stage = stage_arguments(problem, 201, j_ub)
    plant, st = problem.plant, problem.stages
    e = np.linspace(plant.energy_min_j, plant.energy_upper_j, points)
    h = e[1] - e[0]
    s_lo, s_hi = soc_band(problem, j_ub)
    v2 = battery_kappa(problem.battery, s_lo, s_hi)[1] ** 2
    out, none, moves = np.zeros((1, NCOL)), np.zeros(0), 0
    for k in range(1, 6):
        size = x.size + 2
        xs, fs, ps, need = (np.empty(size) for _ in range(4))
        p_d, ex, ep, p_cut, kappa = per_stage[k]
        n = _stage_samples(x, g, g2_down, g1, p_d, ex, ep, floor, p_cut, kappa, xs, fs, ps, need)
        dt, soc = float(st.dt[k]), float(s_hi[k])
        for i in range(points - 1):
            e0 = e[i] + 1e-6 * h  # low in cell i
            plant_step(soc, e0, plant.converter_rated_w, 0.0, float(st.P_D[k]),
                       float(st.brake_cap[k]), dt, plant, out, 0)  # fmt: skip
            e1 = e0 - out[0, COL["P_sc_int"]] * dt
            j = int(np.floor((e1 - e[0]) / h))
            if out[0, COL["clipped"]] or out[0, COL["shortfall"]] > 0 or not 0 <= j < points - 1:
                continue
            moves += 1
            v, v_lo = (
                _sc_voltage(e[i + 1], plant.capacitance_f),
                _sc_voltage(e[i], plant.capacitance_f),
            )
            i_max, r = plant.sc_max_current_a, plant.esr_ohm
            a = max((e[i] - e[j + 1]) / dt, -v * i_max)
            b = min((e[i + 1] - e[j]) / dt, v * i_max, v * v / (2 * r))
            bound = gb._part_min(a, b, v, v_lo, r, xs, fs, need, n, problem.current_weight,
                                 v2[k], dt, 0.0, none, none)  # fmt: skip
            cost = (
                out[0, COL["P_chem"]] * dt + problem.current_weight * out[0, COL["I_B"]] ** 2 * dt
            )
            assert np.isfinite(bound) and bound <= cost + 1e-9 * abs(cost), (k, i, bound, cost)
    assert moves > 0


@pytest.mark.parametrize("seed", SEEDS[:12])
def test_the_soc_band_given_the_sc_energy_holds_on_every_feasible_trajectory(seed):
    """cell_soc_band: the SoC at each stage's start of every feasible trajectory with J <= J_ub
    lies in the band of its SC energy's range (here the trajectory's own energy +- 1 kJ, and
    J_ub its own objective), and that band lies within soc_band's."""
    from emsopt.methods.convex.band import cell_soc_band, soc_band

    problem = random_problem(seed)
    results = {m: _run(problem, m) for m in ("dp", "ecms", "battery_only")}
    feasible = _with_random_plans(problem, results, np.random.default_rng([seed, 5]), (0.3,))
    n = problem.n
    for m, r in feasible.items():
        e = r.e_sc[:n, None]
        lo, hi = cell_soc_band(problem, r.objective_J, e - 1e3, e + 1e3)
        s = r.soc[:n]
        assert np.all(lo[:, 0] <= s + 1e-12) and np.all(s <= hi[:, 0] + 1e-12), m
        band_lo, band_hi = soc_band(problem, r.objective_J)
        assert np.all(lo[:, 0] >= band_lo) and np.all(hi[:, 0] <= band_hi), m


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_the_soc_band_with_a_large_wear_weight_holds_on_every_feasible_trajectory(seed):
    """At 100 times the economic wear weight most of an objective is wear, which the SoC
    band's loss budget takes off (formulations/convex.md 2c, delta): the SoC of every feasible
    trajectory (dp, ecms, battery only, random plans) still lies in soc_band and in
    cell_soc_band of its own objective, the tightest case."""
    from emsopt.methods.convex.band import cell_soc_band, soc_band

    problem = _worn(seed, 100.0)
    results = {m: _run(problem, m) for m in ("dp", "ecms", "battery_only")}
    feasible = _with_random_plans(problem, results, np.random.default_rng([seed, 6]), (0.3,))
    assert feasible
    n = problem.n
    for m, r in feasible.items():
        s = r.soc[:n]
        band_lo, band_hi = soc_band(problem, r.objective_J)
        assert np.all(band_lo <= s + 1e-12) and np.all(s <= band_hi + 1e-12), m
        e = r.e_sc[:n, None]
        lo, hi = cell_soc_band(problem, r.objective_J, e - 1e3, e + 1e3)
        assert np.all(lo[:, 0] <= s + 1e-12) and np.all(s <= hi[:, 0] + 1e-12), m


def test_zones_of_the_soc_band_tighten_the_grid_bound_on_a_near_zero_route():
    """Seed 18 (c_I = 0.1, 33 stages, the objective near -3 kJ): the battery's SoC band over
    the whole SC window is 0.02 wide, so its Voc and R corners cost about 4.8 J; zones of
    cells with the band of their SC energy range recover most of it, still below dp."""
    from emsopt.methods.convex import grid_bound

    problem = random_problem(18)
    one = grid_bound._GridProblem(problem, 1001, 201, None, zones=1)
    many = grid_bound._GridProblem(problem, 1001, 201, None, zones=16)
    assert many.zones == 16 and one.zones == 1
    wp, s = one.linear_potential(-grid_bound._multipliers(problem))
    b1, b16 = one.run(wp, s)[0], many.run(wp, s)[0]
    dp = _run(problem, "dp")
    assert b1 + 2.0 < b16 <= dp.objective_J


# seeds 3 and 5 take 20 to 30 s each (the refined cells of their long windows): run with the slow
@pytest.mark.parametrize(
    "seed",
    [pytest.param(s, marks=pytest.mark.slow) if s in (3, 5) else s for s in (18, *SEEDS[:6])],
)
def test_the_refinement_keeps_every_trajectory_no_worse_than_the_upper_bound(seed):
    """kept_bands: every feasible trajectory whose objective is at most J_ub has its SC energy
    inside the kept band at every stage (here J_ub is the worst of dp, ecms and a random plan,
    so all of them must lie inside), and the refined bound stays below each of them."""
    from emsopt.methods.convex import grid_bound

    problem = random_problem(seed)
    results = {m: _run(problem, m) for m in ("dp", "ecms")}
    feasible = _with_random_plans(problem, results, np.random.default_rng([seed, 3]), (0.05,))
    if not feasible:
        return
    j_ub = max(r.objective_J for r in feasible.values())
    grid = grid_bound._GridProblem(problem, 201, 201, j_ub)
    wp, s = grid.linear_potential(-grid_bound._multipliers(problem))
    value, phi = grid.run(wp, s)
    lo, hi = grid.kept_bands(wp, s, phi, j_ub)
    tol = 1e-6 * problem.supercapacitor.energy_max_j
    for m, r in feasible.items():
        e = r.e_sc
        assert np.all(lo[1:] - tol <= e[1:]) and np.all(e[1:] <= hi[1:] + tol), m
    refined = grid_lower_bound(problem, points=201, upper_bound_J=j_ub, refine=2)
    assert refined >= value - 1e-9 * abs(value)
    for m, r in feasible.items():
        assert refined <= r.objective_J + 1e-9 * abs(r.objective_J), (m, refined, r.objective_J)


def test_the_refinement_closes_most_of_the_near_zero_routes_slack():
    """Seed 18 (objective near -2.95 kJ): one round of refinement under dp's objective leaves
    the bound within 0.1 % of the best method (0.38 % without it, 0.45 % below dp)."""
    from emsopt.methods.convex.grid_bound import known_upper_bound

    problem = random_problem(18)
    j_ub = known_upper_bound(problem)
    dp = _run(problem, "dp")
    assert j_ub <= dp.objective_J
    plain = grid_lower_bound(problem, points=2547, upper_bound_J=j_ub)
    refined = grid_lower_bound(problem, points=2547, upper_bound_J=j_ub, refine=1)
    best = min(dp.objective_J, _run(problem, "ecms").objective_J)
    assert plain < refined <= best
    assert (best - refined) / abs(refined) < 1e-3 < (best - plain) / abs(plain)
