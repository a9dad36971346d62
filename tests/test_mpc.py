"""Receding-horizon convex MPC: both variants run in the plant, stay above the bound, reach the
terminal condition; prediction error costs; bad options raise."""

import pytest

import emsopt
from emsopt.errors import InvalidParameterError
from emsopt.methods.convex import lower_bound


@pytest.fixture(scope="module")
def lap():
    return emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()


@pytest.mark.parametrize("variant", ["cone", "qp"])
def test_mpc_is_feasible_above_the_bound_and_ends_at_target(lap, variant):
    lb = lower_bound(lap)
    r = emsopt.solve(lap, "mpc", horizon=20, variant=variant)
    assert r.status == "ok"
    assert r.objective_J >= lb * (1 - 1e-6)
    assert r.objective_J <= 1.03 * lb  # within 3 % of the bound on one lap
    assert lap.terminal_ok(r.e_sc[-1])
    assert r.info["solver"] == {"cone": "CLARABEL", "qp": "OSQP"}[variant]
    assert r.info["solver_median_s"] > 0 and r.info["step_median_s"] > 0
    assert 0 < r.info["overhead_median_s"] < r.info["step_median_s"]
    assert r.info["engine"] == "direct"


@pytest.mark.parametrize("variant", ["cone", "qp"])
def test_the_direct_engine_decides_as_cvxpy_does(variant):
    """Issue 17 item 2: the solver's data updated in place (engine="direct") against every
    step through cvxpy: the same closed-loop objective to 1e-6 relative and the same SC
    trajectory, on a lap whose long horizon runs past the route's end (padded stages) and
    whose terminal target cannot be met from some stages (the second, relaxed solve)."""
    import numpy as np

    lap = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    runs = {e: emsopt.solve(lap, "mpc", horizon=30, variant=variant, engine=e)
            for e in ("direct", "cvxpy")}  # fmt: skip
    a, b = runs["direct"], runs["cvxpy"]
    assert a.info["engine"] == "direct" and b.info["engine"] == "cvxpy"
    assert a.status == b.status == "ok"
    assert a.objective_J == pytest.approx(b.objective_J, rel=1e-6)
    scale = lap.supercapacitor.energy_max_j
    assert np.max(np.abs(a.e_sc - b.e_sc)) <= 1e-4 * scale


def test_the_cone_steps_retry_where_the_first_settings_fall_short(monkeypatch):
    """The cone variant's first try (no iterative refinement) is retried with Clarabel's
    defaults where it is not "optimal", by both engines: with a first try that cannot finish
    (2 iterations) every step is retried and the closed loop is the defaults' own."""
    from emsopt.methods import mpc as mpc_module

    lap = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    monkeypatch.setitem(mpc_module.SETTINGS, "CLARABEL", {})
    ref = emsopt.solve(lap, "mpc", horizon=20, variant="cone")
    assert ref.info["retried_solves"] == 0
    monkeypatch.setitem(mpc_module.SETTINGS, "CLARABEL", {"max_iter": 2})
    for engine in ("direct", "cvxpy"):
        r = emsopt.solve(lap, "mpc", horizon=20, variant="cone", engine=engine)
        assert r.info["retried_solves"] == r.info["solves"] > 0
        assert r.objective_J == pytest.approx(ref.objective_J, rel=1e-7)


def test_a_longer_horizon_does_not_cost_more_and_prediction_error_does(lap):
    short = emsopt.solve(lap, "mpc", horizon=5)
    long = emsopt.solve(lap, "mpc", horizon=40)
    assert long.objective_J <= short.objective_J * (1 + 1e-6)
    noisy = emsopt.solve(lap, "mpc", horizon=40, prediction="noise", prediction_error=0.3)
    scaled = emsopt.solve(lap, "mpc", horizon=40, prediction="scale", prediction_error=-0.3)
    for r in (noisy, scaled):
        assert r.status == "ok"
        assert r.objective_J >= long.objective_J * (1 - 1e-4)


@pytest.mark.parametrize(
    "options, match",
    [
        ({"horizon": 0}, "horizon"),
        ({"variant": "lp"}, "variant"),
        ({"prediction": "oracle"}, "prediction"),
        ({"prediction_error": 5.0}, "prediction_error"),
        ({"seed": -1}, "seed"),
        ({"engine": "fast"}, "engine"),
    ],
)
def test_bad_mpc_options(lap, options, match):
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.solve(lap, "mpc", **options)


def test_move_blocking_keeps_the_first_stages_and_the_energy():
    import numpy as np

    from emsopt.methods.mpc import aggregate, blocking

    starts = blocking(100, 20)
    assert starts.size == 20 and list(starts[:10]) == list(range(10))
    assert np.all(np.diff(starts) > 0) and starts[-1] < 100
    assert list(blocking(7, 20)) == list(range(7))  # short horizons are not blocked
    rng = np.random.default_rng(0)
    p_d, cap, dt = rng.normal(0, 5e4, 100), rng.uniform(0, 1e4, 100), rng.uniform(0.5, 3, 100)
    pb, cb, db = aggregate(starts, p_d, cap, dt)
    assert db.sum() == pytest.approx(dt.sum())
    assert (pb * db).sum() == pytest.approx((p_d * dt).sum())
    assert (cb * db).sum() == pytest.approx((cap * dt).sum())
    assert np.allclose(pb[:10], p_d[:10]) and np.allclose(db[:10], dt[:10])


def test_program_stages_option(lap):
    r = emsopt.solve(lap, "mpc", horizon=40, program_stages=40)
    assert r.info["program_stages"] == 40 and r.status == "ok"
    with pytest.raises(InvalidParameterError, match="program_stages"):
        emsopt.solve(lap, "mpc", program_stages=1)


def test_reduced_accuracy_solves_are_in_the_info_and_one_warning(lap, monkeypatch):
    """Issue 13: the solver's "Solution may be inaccurate" was only a cvxpy warning per step,
    not in the result. Here every third horizon program reports optimal_inaccurate: the count
    and the first stage are in result.info, with one RuntimeWarning at the route's end."""
    from emsopt.methods.mpc import MPCPolicy

    real = MPCPolicy._solve
    calls = []

    def flaky(self, values):
        status = real(self, values)
        calls.append(status)
        return "optimal_inaccurate" if len(calls) % 3 == 0 and status == "optimal" else status

    monkeypatch.setattr(MPCPolicy, "_solve", flaky)
    with pytest.warns(RuntimeWarning, match="reduced accuracy") as record:
        r = emsopt.solve(lap, "mpc", horizon=10)
    assert len([w for w in record if "reduced accuracy" in str(w.message)]) == 1
    assert r.info["inaccurate_solves"] == len(calls) // 3 > 0
    assert r.info["first_inaccurate_stage"] == 2
