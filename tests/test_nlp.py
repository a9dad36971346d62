"""The full-horizon NLP (CasADi + IPOPT): it is a plant trajectory at least as good as its
warm start, above the bound, reports IPOPT's status, and fails with SolverError; the symbolic
physics it is built from agrees with the compiled plant."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt
from emsopt import physics
from emsopt.errors import InvalidParameterError, SolverError
from emsopt.methods.convex import lower_bound


@pytest.fixture(scope="module")
def udds():
    prob = emsopt.load_scenario("car-udds").problem()
    return prob, emsopt.solve(prob, "dp"), emsopt.solve(prob, "nlp")


@pytest.fixture(scope="module")
def lap():
    return emsopt.load_scenario("bus-sort2", {"route.laps": 2}).problem()


def test_nlp_is_a_feasible_plant_trajectory_no_worse_than_its_warm_start(udds):
    prob, dp, r = udds
    assert r.status == "ok" and prob.terminal_ok(r.e_sc[-1])
    assert r.info["ipopt_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert r.info["iterations"] > 0 and r.info["warm_start"] == "dp"
    assert r.info["warm_start_objective_J"] == pytest.approx(dp.objective_J, rel=1e-12)
    lb = lower_bound(prob)
    assert lb <= r.objective_J <= dp.objective_J * (1 + 1e-6)
    # IPOPT's objective is the plant's up to the rounding of the kinks
    assert r.predicted_objective_J == pytest.approx(r.objective_J, rel=1e-3)


def test_nlp_keeps_its_warm_start_where_ipopt_ends_worse_in_the_plant():
    """The family's seed 188 (13 stages, terminal free): IPOPT's local optimum of the rounded
    program is 0.41 % above its dp start in the plant; nlp keeps the start's trajectory."""
    from emsopt.family import random_problem

    prob = random_problem(188)
    r = emsopt.solve(prob, "nlp")
    start = r.info["warm_start_objective_J"]
    assert r.status == "ok" and prob.terminal_ok(r.e_sc[-1])
    assert r.info["kept_warm_start"] is True
    assert r.info["ipopt_plan_objective_J"] > start * (1 + 1e-3)  # IPOPT's plan: worse
    assert r.objective_J == pytest.approx(start, rel=1e-7)


def test_nlp_improves_on_the_dp_grid_where_the_sc_works(lap):
    dp = emsopt.solve(lap, "dp", grid_points=201)
    r = emsopt.solve(lap, "nlp")  # warm start: dp at its default grid
    assert r.status == "ok"
    assert r.objective_J < dp.objective_J  # the coarse grid's error is removed
    assert r.objective_J >= lower_bound(lap) * (1 - 1e-9)


def test_the_stages_on_two_threads_give_the_same_iterates(monkeypatch):
    """Program maps the stages on numba's thread count (one in the default run): on two
    threads IPOPT takes the same iterations to the same solution."""
    from emsopt.methods import nlp

    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(nlp.numba, "get_num_threads", lambda t=threads: t)
        runs[threads] = emsopt.solve(prob, "nlp", warm_start="convex")
    one, two = runs[1], runs[2]
    assert one.info["iterations"] == two.info["iterations"] > 0
    assert np.array_equal(one.info["P_cv_plan_W"], two.info["P_cv_plan_W"])
    assert one.objective_J == two.objective_J


def test_the_compiled_stages_give_the_same_iterates():
    """jit=True compiles the stage's functions to C (CasADi's JIT): the same operations as
    CasADi's virtual machine, so IPOPT takes the same iterations to the same plan."""
    from emsopt.methods import nlp

    if nlp.c_compiler() is None:
        pytest.skip("no C compiler on the PATH: jit=True falls back (tested below)")
    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    off = emsopt.solve(prob, "nlp", jit=False)
    on = emsopt.solve(prob, "nlp", jit=True)
    assert off.info["jit"] == "off" and on.info["jit"].startswith("compiled")
    assert on.info["iterations"] == off.info["iterations"] > 0
    np.testing.assert_allclose(on.info["P_cv_plan_W"], off.info["P_cv_plan_W"], rtol=0, atol=1e-6)
    assert on.objective_J == pytest.approx(off.objective_J, rel=1e-12)


@pytest.mark.parametrize(
    "compiler, says", [(None, "off (no C compiler found"), ("false", "off (compiling failed")]
)
def test_jit_without_a_working_compiler_runs_the_program_interpreted(monkeypatch, compiler, says):
    """No compiler on the PATH, or one that fails (`false` exits 1): the program is built
    again without the JIT, and info['jit'] says why."""
    from emsopt.methods import nlp

    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    monkeypatch.setattr(nlp, "c_compiler", lambda: compiler)
    r = emsopt.solve(prob, "nlp", jit=True)
    assert r.status == "ok" and r.info["jit"].startswith(says)
    assert r.info["iterations"] > 0


def test_the_stall_stop_ends_ipopt_early_with_the_same_plan(udds):
    """car-udds: with stall_tol=0 IPOPT runs to its tolerance; the default stall test stops it
    where the objective has stopped moving, iterations earlier, and the plan's plant objective
    is the same to 1e-8."""
    prob, _, stalled = udds
    full = emsopt.solve(prob, "nlp", stall_tol=0)
    assert full.info["ipopt_status"] == "Solve_Succeeded"
    assert stalled.info["ipopt_status"] == "Solved_To_Acceptable_Level"
    assert stalled.info["iterations"] < full.info["iterations"]
    assert stalled.info["ipopt_plan_objective_J"] == pytest.approx(
        full.info["ipopt_plan_objective_J"], rel=1e-8
    )


def test_nlp_from_the_convex_plan(udds):
    prob, _, _ = udds
    r = emsopt.solve(prob, "nlp", warm_start="convex")
    assert r.status == "ok" and r.info["warm_start"] == "convex"
    assert r.objective_J <= r.info["warm_start_objective_J"] * (1 + 1e-6)


def test_ipopt_failure_raises_solver_error_with_status_and_attempts(lap):
    with pytest.raises(SolverError, match="Maximum_Iterations_Exceeded.*monotone barrier"):
        emsopt.solve(lap, "nlp", max_iter=1)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"warm_start": "moving_average"}, "warm_start"),
        ({"warm_start": "battery_only"}, "warm_start"),
        ({"smoothing": 0.9}, "smoothing"),
        ({"ipopt": {"no_such_option": 1}}, "no_such_option"),
        ({"ipopt": "fast"}, "dict"),
        ({"max_iter": 0}, "max_iter"),
        ({"stall_tol": -1e-9}, "stall_tol"),
        ({"stall_tol": 2.0}, "stall_tol"),
        ({"jit": "yes"}, "jit"),
        ({"jit": 1}, "jit"),
    ],
)
def test_bad_nlp_options(udds, options, match):
    prob, _, _ = udds
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.solve(prob, "nlp", **options)


# --- the symbolic physics ----------------------------------------------------------------
@pytest.fixture(scope="module")
def bus():
    return emsopt.load_scenario("bus-vecto-urban").problem()


def _fn(expr_of, *names):
    xs = [ca.SX.sym(n) for n in names]
    return ca.Function("f", xs, [expr_of(*xs)])


@settings(max_examples=200, deadline=None)
@given(x=hs.floats(-0.2, 1.2))
def test_interp_sym_is_np_interp_and_its_rounding_is_bounded(x):
    bp = np.array([0.0, 0.1, 0.3, 0.7, 1.0])
    val = np.array([2.0, 3.0, 3.2, 3.3, 3.6])
    exact = _fn(lambda s: physics.interp_sym(s, bp, val), "s")
    assert float(exact(x)) == pytest.approx(np.interp(x, bp, val), abs=1e-12)
    w = 0.01
    rounded = _fn(lambda s: physics.interp_sym(s, bp, val, smooth=w), "s")
    changes = np.abs(np.diff(np.concatenate([[0], np.diff(val) / np.diff(bp), [0]])))
    assert abs(float(rounded(x)) - np.interp(x, bp, val)) <= w * np.log(2) * changes.sum() + 1e-12


@settings(max_examples=200, deadline=None)
@given(u=hs.floats(-2.5e5, 2.5e5), frac=hs.floats(0.26, 1.0))
def test_symbolic_converter_and_sc_chain_match_the_plant(bus, u, frac):
    sc = bus.supercapacitor
    p_bp, eta, _ = bus.powertrain.converter.kernel_args()
    e = frac * sc.energy_max_j
    exact = physics.converter_sc_power(u, p_bp, eta)
    split = _fn(lambda a, b: physics.converter_sc_power_split_sym(a, b, p_bp, eta), "a", "b")
    assert float(split(max(u, 0.0), max(-u, 0.0))) == pytest.approx(exact, rel=1e-12, abs=1e-9)
    sym = _fn(lambda a: physics.converter_sc_power_sym(a, p_bp, eta), "a")
    assert float(sym(u)) == pytest.approx(exact, rel=1e-12, abs=1e-9)
    chain = _fn(
        lambda a, b: physics.sc_internal_power_sym(a, b, sc.capacitance_f, sc.esr_ohm, p_bp, eta),
        "a",
        "b",
    )
    ref = physics.sc_internal_power(u, e, sc.capacitance_f, sc.esr_ohm, p_bp, eta)
    if np.isfinite(ref) and u * u < 0.2 * (2 * e / sc.capacitance_f) ** 2 / sc.esr_ohm:
        assert float(chain(u, e)) == pytest.approx(ref, rel=1e-10, abs=1e-6)
