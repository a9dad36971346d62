"""The DP (dp, dp_receding): exactness on its grid, the battery iteration against the 2-D DP,
nested-grid monotonicity, optimality against the other methods, masks and errors."""

import numpy as np
import pytest
from conftest import unreachable_full_sc_problem
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt
from emsopt.errors import InfeasibleProblemError, InvalidParameterError
from emsopt.methods import dp
from emsopt.stages import build_stages

ONE_LAP = {"route.laps": 1, "route.lap_stop_s": 0.0}
_cache = {}


def lap_problem(flat_battery=False, **kw):
    """bus-sort2, one lap (49 stages); optionally with SoC-independent Voc and R."""
    key = ("lap", flat_battery, tuple(sorted(kw.items())))
    if key not in _cache:
        sc = emsopt.load_scenario("bus-sort2", ONE_LAP)
        base = sc.problem()
        pt = base.powertrain
        if flat_battery:
            ps = emsopt.load_parameter_set("bus").copy_with({
                "battery.Cell open-circuit voltage [V]": [3.3] * 13,
                "battery.Cell resistance [Ohm]": [1.0e-3] * 13,
            })  # fmt: skip
            pt = ps.to_powertrain()
        st = build_stages(sc.route(), pt)
        args = dict(soc_batt_initial=0.8, soc_sc_initial=1.0)
        args.update(kw)
        _cache[key] = emsopt.PowerSplitProblem(st, pt, **args)
    return _cache[key]


# --- exactness ----------------------------------------------------------------------------------
@pytest.mark.parametrize("terminal, wear", [("sustain", 0.0), ("full", 0.0), ("free", 0.0),
                                            ("sustain", 1e11), ("free", 1e12)])  # fmt: skip
def test_predicted_equals_simulated_with_a_soc_independent_battery(terminal, wear):
    """The DP's cost is the plant's objective: energy, and the battery's wear times its
    weight where that is not 0 (wear_cost, the same function as ageing.wear_pct)."""
    prob = lap_problem(flat_battery=True, terminal_sc=terminal, soc_sc_initial=0.7,
                       wear_weight_j_per_pct=wear)  # fmt: skip
    r = emsopt.solve(prob, "dp", grid_points=301, coarse_points=0)
    assert r.status == "ok"
    pred, sim = r.metrics["predicted_objective_J"], r.objective_J
    assert abs(pred - sim) <= 1e-9 * abs(sim), (pred, sim)
    # the plan lands on grid energies: the plant's SC energies are the grid's to rounding (the
    # refined grid's where the refinement's plan was kept)
    grid = dp.SCGrid(prob, 301)
    if r.info["refined"]:
        grid = dp.SCGrid(prob, (grid.points - 1) * 8 + 1)
    nearest = np.abs(r.e_sc[1:, None] - grid.e[None, :]).min(axis=1)
    assert nearest.max() <= 1e-9 * prob.supercapacitor.energy_max_j
    assert prob.terminal_ok(r.e_sc[-1])


def test_simd_row_equals_the_scalar_reference():
    prob = emsopt.load_scenario("bus-sort2").problem()
    grid = dp.SCGrid(prob, 401)
    st = prob.stages
    voc, rb, lo, hi = dp.battery_along(prob, np.full(prob.n, 0.7))
    rng = np.random.default_rng(3)
    cost_next = rng.uniform(0.0, 5e5, grid.points)
    valid = rng.uniform(size=grid.points) > 0.1
    p_bp, eta = grid.conv_args
    from emsopt.ageing import economic_wear_weight

    worn = type(prob)(prob.stages, prob.powertrain, 0.8, 1.0,
                      wear_weight_j_per_pct=10 * economic_wear_weight(prob.battery))  # fmt: skip
    wear = dp.wear_args(worn)  # the wear's stage cost in both kernels too
    for k in rng.integers(0, st.n, 60):
        for i in rng.integers(0, grid.points, 8):
            ei = (
                grid.e[i] if i % 2 else grid.e[i] + 0.37 * grid.resolution_j * (i < grid.points - 1)
            )
            j0, j1 = dp.sc_band(ei, st.dt[k], grid.e[0], grid.resolution_j, grid.points,
                                *grid.sc_args)  # fmt: skip
            args = (ei, j0, j1, grid.e, st.dt[k], st.P_D[k], st.brake_cap[k], voc[k], rb[k],
                    lo[k], hi[k], 0.0, wear, grid.sc_args[0], grid.sc_args[1])  # fmt: skip
            ref = dp.best_transition(*args, p_bp, eta, cost_next, valid)
            fast = dp.best_transition_fast(
                *args, *grid.seg, *grid.row_thresholds(ei), *dp.battery_cuts(st.P_D[k], lo[k], hi[k], st.brake_cap[k], p_bp,
                                                   eta),
                np.where(valid, cost_next, np.inf), np.empty(grid.points),
            )  # fmt: skip
            assert (ref[1] < 0) == (fast[1] < 0)
            if ref[1] >= 0:
                assert fast[0] == pytest.approx(ref[0], rel=1e-12, abs=1e-6)


@settings(max_examples=40, deadline=None)
@given(soc_sc=hs.floats(0.3, 1.0), p_scale=hs.floats(0.2, 1.5))
def test_transition_power_is_what_the_plant_turns_back_into_the_energy_step(soc_sc, p_scale):
    from emsopt.physics import sc_internal_power

    prob = lap_problem()
    sc = prob.supercapacitor
    grid = dp.SCGrid(prob, 101)
    e = sc.energy(soc_sc)
    dt = 2.0
    j0, j1 = dp.sc_band(e, dt, grid.e[0], grid.resolution_j, grid.points, *grid.sc_args)
    p_bp, eta = grid.conv_args
    for j in range(j0, j1 + 1):
        u = dp.transition_bus_power(e, grid.e[j], dt, sc.capacitance_f, sc.esr_ohm, p_bp, eta)
        p_int = sc_internal_power(u, e, sc.capacitance_f, sc.esr_ohm, p_bp, eta)
        assert e - p_int * dt == pytest.approx(grid.e[j], rel=1e-12, abs=1e-6)


# --- the battery iteration against the 2-D DP ---------------------------------------------------
@pytest.mark.parametrize("scenario, overrides", [("bus-sort2", None), ("car-udds", None)])
def test_iterated_1d_is_within_0p01_pct_of_2d(scenario, overrides):
    prob = emsopt.load_scenario(scenario, overrides).problem()
    one = emsopt.solve(prob, "dp", grid_points=101, coarse_points=0, refine=1)  # like 2-D
    two = emsopt.solve(prob, "dp", grid_points=101, battery_model="2d", soc_points=21)
    assert one.status == "ok" and two.status == "ok"
    assert abs(one.objective_J - two.objective_J) <= 1e-4 * two.objective_J
    # the 2-D DP's own prediction: its value at the start, interpolated in SoC
    assert two.metrics["predicted_objective_J"] == pytest.approx(two.objective_J, rel=1e-4)


# --- optimality on its grid ---------------------------------------------------------------------
def test_nested_grids_never_raise_the_optimum():
    prob = lap_problem(flat_battery=True)
    costs = [emsopt.solve(prob, "dp", grid_points=g, coarse_points=0).metrics[
        "predicted_objective_J"] for g in (26, 51, 101, 201)]  # fmt: skip
    assert all(b <= a * (1 + 1e-12) for a, b in zip(costs, costs[1:])), costs
    assert costs[-1] < costs[0]


@pytest.mark.parametrize("scenario", ["bus-sort2", "car-udds"])
def test_dp_is_not_beaten_by_the_other_methods(scenario):
    prob = emsopt.load_scenario(scenario).problem()
    best = emsopt.solve(prob, "dp", grid_points=201)
    assert best.status == "ok"
    for name in ("battery_only_no_regen", "battery_only", "moving_average", "power_filter",
                 "power_filter_zero_phase"):  # fmt: skip
        other = emsopt.solve(prob, name)
        if other.feasible:
            assert best.objective_J <= other.objective_J, name


def test_receding_horizon_reaches_dp_and_pays_for_short_horizons():
    prob = lap_problem()
    full = emsopt.solve(prob, "dp", grid_points=101, coarse_points=0, refine=1)  # one grid
    long = emsopt.solve(prob, "dp_receding", horizon=prob.n, grid_points=101)
    short = emsopt.solve(prob, "dp_receding", horizon=5, grid_points=101)
    assert long.status == "ok" and short.status == "ok"
    assert long.objective_J == pytest.approx(full.objective_J, rel=1e-6)
    assert short.objective_J >= full.objective_J * (1 - 1e-9)
    assert prob.terminal_ok(short.e_sc[-1])


# --- the refinement: a finer grid in a corridor (formulations/dp.md, section 6b) ---------------
def test_a_corridor_as_wide_as_the_grid_is_the_plain_dp_and_a_narrow_one_stays_inside():
    """The corridor's compact policy (columns from each stage's first row) against the full
    table: a corridor over the whole grid gives the same path and cost; a narrow one a path
    inside it and a cost no lower."""
    prob = lap_problem(terminal_sc="sustain", soc_sc_initial=0.6)
    grid = dp.SCGrid(prob, 201)
    battery = dp.battery_along(prob, np.full(prob.n, 0.7))
    plain = dp.solve_on_grid(prob, grid, battery)
    n, g = prob.n, grid.points
    wide = dp.solve_on_grid(prob, grid, battery, corridor=(np.zeros(n + 1, int),
                                                            np.full(n + 1, g - 1)))  # fmt: skip
    assert np.array_equal(wide["path"], plain["path"]) and wide["cost"] == plain["cost"]
    centre = np.concatenate(([0], plain["path"]))
    lo, hi = np.maximum(centre - 3, 0), np.minimum(centre + 3, g - 1)
    lo[-1], hi[-1] = 0, g - 1  # the terminal condition decides the last stage
    narrow = dp.solve_on_grid(prob, grid, battery, corridor=(lo, hi))
    assert narrow["policy"].shape[1] == 7 < g
    assert np.array_equal(narrow["path"], plain["path"])  # the optimum lies inside
    shifted = dp.solve_on_grid(prob, grid, battery, corridor=(lo + 5, hi + 5))
    inside = (shifted["path"] >= lo[1:] + 5) & (shifted["path"] <= hi[1:] + 5)
    assert inside[:-1].all() and shifted["cost"] >= plain["cost"]


def test_the_refinement_takes_dp_to_the_optimum_on_short_stages():
    """Family seed 151 (135 stages of 0.4 to 22 s, terminal free): on 1001 points dp was 0.26 %
    above nlp, converging only slowly with the grid (issue 12). The refinement (8x finer, a
    corridor of 8 spacings) gains more than 0.2 %; refine=1 is the plain DP."""
    from emsopt.family import random_problem

    prob = random_problem(151)
    plain = emsopt.solve(prob, "dp", refine=1)
    refined = emsopt.solve(prob, "dp")
    assert not plain.info["refined"] and plain.info["refined_grid_points"] is None
    assert not any(h.get("refined") for h in plain.info["history"])
    assert refined.info["refined"] and refined.info["refined_grid_points"] > 7900
    assert refined.status == "ok" and prob.terminal_ok(refined.e_sc[-1])
    assert refined.objective_J < plain.objective_J - 2e-3 * abs(plain.objective_J)
    kept = refined.info["history"][refined.info["chosen_pass"] - 1]
    assert kept["refined"] and kept["simulated_J"] == refined.objective_J


def test_a_full_target_is_reached_on_a_fine_grid():
    """The grid's spacing was e[1] - e[0], whose rounding over 8,016 spacings moved the top of
    the grid by 1e-8 of a spacing, past the bands' tolerance: dp on family seed 0 (terminal
    full) at 8017 points said no path reached the target (issue 12: never falsely infeasible)."""
    from emsopt.family import random_problem

    prob = random_problem(0)
    assert prob.terminal_sc == "full"
    r = emsopt.solve(prob, "dp", grid_points=8017, refine=1)
    assert r.info["grid_points"] == 8017 and r.status == "ok"
    assert prob.terminal_ok(r.e_sc[-1])


@pytest.mark.parametrize("seed", [0, 2, 7, 56, 151])
def test_a_long_routes_corridors_find_the_whole_grids_plan_on_the_family(seed, monkeypatch):
    """fine_corridor (formulations/dp.md, section 6c): the coarse passes after the first and the
    pass on grid_points kept in corridors around the path before. Forced on family problems
    (short routes, where "auto" keeps the whole grid), dp finds the whole grid's objective
    (seeds 0 .. 199: equal on all but four, within 1.2e-6: formulations/dp.md 6c), its passes on
    grid_points carry the corridor, and the policy is the full table."""
    from emsopt.family import random_problem

    prob = random_problem(seed)
    whole = emsopt.solve(prob, "dp", fine_corridor="off")
    auto = emsopt.solve(prob, "dp")  # a short route: the whole grid
    assert auto.objective_J == whole.objective_J
    assert not any("corridor" in h for h in auto.info["history"])
    forced = emsopt.solve(prob, "dp", fine_corridor=8)
    assert forced.status == whole.status == "ok" and prob.terminal_ok(forced.e_sc[-1])
    assert forced.objective_J == pytest.approx(whole.objective_J, rel=1e-8)
    on_grid = [h for h in forced.info["history"] if h["fine"] and not h.get("refined")]
    assert on_grid and all(h["corridor"] == 8 for h in on_grid)
    g = forced.info["grid_points"]
    assert forced.info["policy"].shape == (prob.n, g)
    monkeypatch.setattr(dp, "FINE_CORRIDOR_CELLS", 0)  # "auto" on a route above the limit
    long_ = emsopt.solve(prob, "dp")
    assert long_.objective_J == forced.objective_J
    assert any(h.get("corridor") == dp.FINE_CORRIDOR_RADIUS for h in long_.info["history"])


def test_auto_keeps_the_whole_grid_where_the_objective_has_the_wear(monkeypatch):
    """With the battery's wear in the objective the coarse path can lie far from the fine
    optimum (car-udds at 100 times the economic weight: 0.47 % worse in corridors,
    formulations/dp.md 6c), so "auto" keeps the whole grid there even above the limit; an
    integer still forces the corridors."""
    import dataclasses

    from emsopt.ageing import economic_wear_weight
    from emsopt.family import random_problem

    prob = random_problem(2)
    worn = dataclasses.replace(prob, wear_weight_j_per_pct=economic_wear_weight(prob.battery))
    monkeypatch.setattr(dp, "FINE_CORRIDOR_CELLS", 0)  # every route above the limit
    plain = emsopt.solve(prob, "dp")
    assert any(h.get("corridor") == dp.FINE_CORRIDOR_RADIUS for h in plain.info["history"])
    auto = emsopt.solve(worn, "dp")
    assert auto.status == "ok" and not any("corridor" in h for h in auto.info["history"])
    forced = emsopt.solve(worn, "dp", fine_corridor=8)
    assert any(h.get("corridor") == 8 for h in forced.info["history"])


def test_a_corridor_without_a_path_leaves_the_pass_to_the_whole_grid(monkeypatch):
    """Never falsely infeasible: where a corridor has no path (here every corridor pass is made
    to fail), the coarse passes and the pass on grid_points run on the whole grid."""
    prob = lap_problem(terminal_sc="sustain", soc_sc_initial=0.6)
    whole = emsopt.solve(prob, "dp", grid_points=201, fine_corridor="off", refine=1)

    def no_path(*args, **kwargs):
        if kwargs.get("corridor") is not None:
            raise InfeasibleProblemError("no path in the corridor")
        return real(*args, **kwargs)

    real = dp.solve_on_grid
    monkeypatch.setattr(dp, "solve_on_grid", no_path)
    r = emsopt.solve(prob, "dp", grid_points=201, fine_corridor=4, refine=1)
    assert r.status == "ok" and r.objective_J == pytest.approx(whole.objective_J, rel=1e-12)
    assert not any("corridor" in h for h in r.info["history"])


def test_the_full_policy_of_a_corridor_pass_is_its_compact_one_in_place():
    compact = np.array([[3, 4, -1], [5, 6, 7]], dtype=np.int16)
    full = dp._full_policy(compact, np.array([2, 0]), 5)
    assert full.dtype == np.int16
    assert full.tolist() == [[-1, -1, 3, 4, -1], [5, 6, 7, -1, -1]]
    edge = dp._full_policy(compact, np.array([3, 4]), 5)  # a corridor cut by the grid's top
    assert edge.tolist() == [[-1, -1, -1, 3, 4], [-1, -1, -1, -1, 5]]


@pytest.mark.parametrize(
    "option, value",
    [("refine", 0), ("refine", 2.5), ("refine", 65), ("refine_radius", 0), ("refine_radius", True),
     ("fine_corridor", 0), ("fine_corridor", 1001), ("fine_corridor", "wide"),
     ("fine_corridor", True), ("fine_corridor", 2.5), ("fine_corridor", None)],
)  # fmt: skip
def test_bad_refinement_options_are_refused(option, value):
    for mode in ("nominal", "2d"):  # the 2-D mode has no refinement, but checks it too
        with pytest.raises(InvalidParameterError, match=option):
            emsopt.solve(lap_problem(), "dp", grid_points=51, battery_model=mode,
                         **{option: value})  # fmt: skip


# --- outputs ------------------------------------------------------------------------------------
def test_policy_is_small_integers_and_maps_are_masked():
    prob = lap_problem(terminal_sc="full", soc_sc_initial=0.5)
    r = emsopt.solve(prob, "dp", grid_points=81, coarse_points=0, store_maps=True)
    policy, ctg = r.info["policy"], r.info["cost_to_go_J"]
    g = r.info["grid_points"]  # about 81: the grid is anchored at the initial energy
    assert abs(g - 81) <= 2
    assert policy.dtype == np.int16 and policy.shape == (prob.n, g)
    assert ctg.shape == (prob.n + 1, g)
    assert np.isnan(ctg[-1, :-1]).all() and ctg[-1, -1] == 0.0  # only "full" ends the route
    assert np.array_equal(np.isnan(ctg[1:-1]), policy[1:] < 0)
    assert not np.isinf(ctg[~np.isnan(ctg)]).any()
    assert "cost_to_go_J" not in emsopt.solve(prob, "dp", grid_points=81).info


# --- errors -------------------------------------------------------------------------------------
def test_a_grid_too_coarse_for_a_stage_names_the_stage():
    ps = emsopt.load_parameter_set("bus").copy_with(
        {"battery.Maximum discharge current [A]": 150.0}
    )
    pt = ps.to_powertrain()
    st = build_stages(emsopt.load_scenario("bus-sort2", ONE_LAP).route(), pt)
    prob = emsopt.PowerSplitProblem(st, pt, 0.8, 1.0)
    assert emsopt.solve(prob, "dp", grid_points=201).status == "ok"  # the SC can help ...
    with pytest.raises(InfeasibleProblemError, match=r"stage \d+.*grid_points"):
        emsopt.solve(prob, "dp", grid_points=3)  # ... but not in steps of a third of its window


def test_an_unreachable_terminal_target_names_the_stage():
    prob = unreachable_full_sc_problem()
    # the stage and the condition, and (issue 12) not "use a finer grid" where the relaxation
    # proves that no policy meets it
    with pytest.raises(
        InfeasibleProblemError, match=r"stage \d+.*terminal condition 'full'.*relaxation proves"
    ) as err:
        emsopt.solve(prob, "dp", grid_points=101)  # fmt: skip
    assert "use a finer grid" not in str(err.value)


@pytest.mark.parametrize(
    "method, options, match",
    [
        ("dp", {"grid_points": 2}, "grid_points"),
        ("dp", {"battery_model": "3d"}, "battery_model"),
        ("dp", {"max_iterations": 0}, "max_iterations"),
        ("dp", {"rtol": -1.0}, "rtol"),
        ("dp", {"coarse_points": 2}, "coarse_points"),
        ("dp_receding", {"horizon": 0}, "horizon"),
        ("dp_receding", {"grid_points": 1.5}, "grid_points"),
    ],
)
def test_bad_dp_options(method, options, match):
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.solve(lap_problem(), method, **options)


@pytest.mark.parametrize("terminal", ["sustain", "full", "free"])
@pytest.mark.parametrize("soc_sc", [0.25, 0.25 + 1e-14, 0.2512, 0.3711, 0.8, 1.0 - 1e-14, 1.0])
def test_the_grid_holds_the_start_and_the_target_exactly(terminal, soc_sc):
    """Issue 12: the initial energy and the terminal target are grid points (not rounded),
    the grid is uniform and inside the window."""
    from emsopt.methods.dp import energy_grid

    prob = lap_problem(terminal_sc=terminal, soc_sc_initial=soc_sc)
    sc = prob.supercapacitor
    g = energy_grid(prob, 201)
    assert abs(g.size - 201) <= 2  # n1 rounded: the spacing within 1 % of the plain one
    assert g[0] >= sc.energy_min_j and g[-1] <= sc.energy_upper_j
    assert np.ptp(np.diff(g)) <= 1e-9 * sc.energy_max_j
    assert prob.e_sc_initial in g
    target = {"sustain": prob.e_sc_initial, "full": sc.energy_upper_j,
              "free": sc.energy_min_j}[terminal]  # fmt: skip
    # on the grid, or (a start within half a spacing of it) the start is the grid's end
    assert target in g or abs(target - prob.e_sc_initial) < 0.5 * (g[1] - g[0])


def test_the_plant_serves_the_dp_plan_of_a_full_battery_as_it_is():
    """bus-vecto-urban starts with the battery at its SoC window's top: the nominal SoC of the
    last pass let dp plan 1 kW of charge the battery had no room for at stage 1 (the plant
    clipped stages 1 and 4). The repair pass along the SoC the plan actually had removes it;
    the returned plan is served as it is, stage by stage (issue 12)."""
    from emsopt.physics import COL

    problem = emsopt.load_scenario("bus-vecto-urban").problem()
    assert problem.soc_batt_initial == problem.battery.soc_max
    plan = emsopt.methods.get_method("dp").build(problem, **{
        k: d for k, (d, _) in emsopt.methods.get_method("dp").options.items()})  # fmt: skip
    assert plan.info["clipped_stages"] == 0
    # the repair re-solved a window around the clipped stages only (their ends pinned to the
    # plan's energies), kept: no stage clipped, no worse than the plan it repaired
    kept = plan.info["history"][plan.info["chosen_pass"] - 1]
    repaired = plan.info["history"][plan.info["chosen_pass"] - 2]
    assert kept["repair"] == "windows" and kept["windows"] == [(0, 205)]
    assert repaired["clipped_stages"] > 0 and kept["simulated_J"] <= repaired["simulated_J"]
    # the plan kept is the refinement's (8x finer grid, in a corridor), which the plant clipped
    # at the same stages and the same windows repaired; it is better than the full grid's
    assert kept["refined"] and repaired["refined"] and plan.info["refined"]
    full = [h for h in plan.info["history"] if h["fine"] and not h.get("refined")]
    assert kept["simulated_J"] < min(h["simulated_J"] for h in full if not h["clipped_stages"])
    table = emsopt.simulate(problem, plan).table
    assert np.array_equal(table[:, COL["P_cv"]], plan.P_cv)


def test_where_no_window_repairs_the_plan_the_whole_route_does(monkeypatch):
    """The windows' repair fails (here: forced), so the pass along the plan's own SoC over the
    whole route repairs it, as before the windows: the same plant objective to 1e-9."""
    from emsopt.methods import dp as dp_module

    problem = emsopt.load_scenario("bus-vecto-urban").problem()
    windows = emsopt.solve(problem, "dp", refine=1)
    monkeypatch.setattr(dp_module, "_window_repair", lambda *a, **k: None)
    route = emsopt.solve(emsopt.load_scenario("bus-vecto-urban").problem(), "dp", refine=1)
    assert route.info["history"][-1]["repair"] == "route" and route.info["clipped_stages"] == 0
    assert windows.objective_J == pytest.approx(route.objective_J, rel=1e-9)
