"""The compiled program (emsopt/methods/compiled.py): a cvxpy DPP program's solver data read
off once and updated in place must give cvxpy's own solution at every Parameter value."""

import numpy as np
import pytest

cp = pytest.importorskip("cvxpy")

from emsopt.methods.compiled import CompiledProgram, NotCompilable  # noqa: E402


def _socp():
    """A small program with every cone the mpc programs use: equalities, bounds, second-order
    cones; Parameters in the objective, the right-hand sides and the matrix."""
    n = 6
    a, b, h = cp.Parameter(n, name="a"), cp.Parameter(n, name="b"), cp.Parameter(n, nonneg=True)
    x, y, t = cp.Variable(n, name="x"), cp.Variable(n, name="y"), cp.Variable(n, name="t")
    cons = [
        x - y == b,
        cp.multiply(h, y) <= 3.0,
        x >= -2.0,
        cp.SOC(t + 1.0, cp.vstack([2.0 * x, t - 1.0]), axis=0),  # x^2 <= t
    ]
    prob = cp.Problem(cp.Minimize(a @ x + cp.sum(t) + 0.5 * cp.sum(y)), cons)
    return prob, (a, b, h), x


def _qp():
    n = 5
    q, lo = cp.Parameter(n, name="q"), cp.Parameter(name="lo")
    h = cp.Parameter(n, nonneg=True, name="h")
    x, s = cp.Variable(n, name="x"), cp.Variable(n + 1, name="s")
    cons = [s[1:] == s[:-1] - cp.multiply(h, x), s[0] == 1.0, s >= lo, cp.abs(x) <= 1.0]
    prob = cp.Problem(cp.Minimize(q @ x + cp.sum_squares(x) + 0.1 * cp.sum_squares(s)), cons)
    return prob, (q, lo, h), s


def _draw(params, rng):
    for p in params:
        if p.name() == "lo":  # the window's bottom, below the start s[0] = 1: feasible
            p.value = rng.uniform(-3.0, -1.0)
        elif p.is_nonneg():
            p.value = rng.uniform(0.2, 1.5, p.shape)
        else:
            p.value = rng.normal(0.0, 1.0, p.shape)


@pytest.mark.parametrize("make, solver, opts", [
    (_socp, "CLARABEL", {}),
    (_qp, "CLARABEL", {}),
    (_qp, "OSQP", {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "polishing": True}),
])  # fmt: skip
@pytest.mark.parametrize("reuse", [False, True])
def test_the_compiled_program_solves_as_cvxpy(make, solver, opts, reuse):
    rng = np.random.default_rng(3)
    prob, params, var = make()
    _draw(params, rng)
    fast = CompiledProgram(prob, solver, opts, reuse=reuse)
    for _ in range(4):  # new values each time: the solver is updated in place
        _draw(params, rng)
        status = fast.solve()
        prob.solve(solver=solver, **opts)
        assert status == prob.status == "optimal"
        assert fast.objective == pytest.approx(prob.value, rel=1e-6, abs=1e-6)
        # (the optimum is unique; the solvers stop within their tolerances of it)
        np.testing.assert_allclose(fast.value(var), var.value, rtol=1e-4, atol=2e-4)


def test_an_infeasible_program_is_reported_so():
    prob, (q, lo, h), s = _qp()
    q.value, h.value = np.zeros(5), np.ones(5)
    lo.value = 0.0
    fast = CompiledProgram(prob, "CLARABEL")
    assert fast.solve() == "optimal"
    lo.value = 2.0  # s[0] == 1 cannot be >= 2
    assert fast.solve() in ("infeasible", "infeasible_inaccurate")


def test_cones_it_does_not_compile_are_refused():
    x = cp.Variable(3)
    a = cp.Parameter(3, value=np.ones(3))
    prob = cp.Problem(cp.Minimize(a @ x), [cp.sum(cp.exp(x)) <= 1.0])
    with pytest.raises(NotCompilable, match="cones"):
        CompiledProgram(prob, "CLARABEL")


def test_a_program_that_is_not_dpp_is_refused_not_frozen():
    """Review finding: cvxpy folds the Parameters of a program that is not DPP into its data once;
    read off, they would stay frozen at their first values. Refused instead (mpc then uses cvxpy)."""
    a = cp.Parameter(value=1.0)
    x = cp.Variable(2)
    prob = cp.Problem(cp.Minimize(cp.sum(x)), [a * a * x >= 0.5])
    assert not prob.is_dpp()
    with pytest.raises(NotCompilable, match="not DPP"):
        CompiledProgram(prob, "CLARABEL")


def test_a_parameter_without_a_value_is_refused():
    prob, (a, b, h), _ = _socp()
    a.value, b.value = np.ones(6), np.zeros(6)  # h has none
    with pytest.raises(NotCompilable, match="without a value"):
        CompiledProgram(prob, "CLARABEL")


def test_the_map_is_stored_sparse():
    """T holds its nonzeros only: on mpc's cone program at 100 program stages the dense map
    would be 24 MB (review finding), its nonzeros about 7,400."""
    import emsopt
    from emsopt.methods.convex import Relaxation

    p = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    st = p.stages
    prog = Relaxation(p, 40, parametric=True)
    prog.set_data(st.P_D[:40], st.brake_cap[:40], st.dt[:40], p.e_sc_initial,
                  p.e_sc_terminal_min, 1e-6)  # fmt: skip
    fast = CompiledProgram(prog.cp_problem, "CLARABEL")
    assert fast.T.nnz < 0.01 * fast.T.shape[0] * fast.T.shape[1]
    assert fast.solve() == "optimal"


def test_a_first_solve_short_of_optimal_is_solved_again_with_the_retry_settings():
    """mpc's Clarabel runs without iterative refinement and solves again with the defaults
    where that ends short of "optimal": here a first try stopped after 2 iterations must be
    retried (counted) and give cvxpy's solution at its defaults."""
    rng = np.random.default_rng(5)
    prob, params, var = _socp()
    _draw(params, rng)
    fast = CompiledProgram(prob, "CLARABEL", {"max_iter": 2}, reuse=True, retry={})
    for i in range(3):
        _draw(params, rng)
        assert fast.solve() == "optimal" and fast.retries == i + 1
        prob.solve(solver="CLARABEL")
        assert fast.objective == pytest.approx(prob.value, rel=1e-6, abs=1e-6)
    plain = CompiledProgram(prob, "CLARABEL", {"max_iter": 2}, reuse=True)
    assert plain.solve() != "optimal" and plain.retries == 0  # without it: short, and so said
