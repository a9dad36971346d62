"""simulate(): plans and policies through the one plant, violations, the terminal condition, the energy ledger, properties over random requests."""

import numpy as np
import pytest
from conftest import one_stage_problem, simple_powertrain
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt

_cache = {}


def _sort2():
    """One lap of SORT 2 (49 stages) for the property test."""
    if "p" not in _cache:
        _cache["p"] = emsopt.load_scenario(
            "bus-sort2", {"route.laps": 1, "route.lap_stop_s": 0.0}
        ).problem()
    return _cache["p"]


def test_static_infeasibility_names_the_stage():
    pt = simple_powertrain(voc=100.0, r=0.5)  # at most 100^2 / (4 * 0.5) = 5 kW
    with pytest.raises(emsopt.InfeasibleProblemError, match="stage 0"):
        one_stage_problem(pt, 200e3)


def test_running_out_of_battery_is_a_violation_with_the_stage():
    # 3 MJ of demand; the battery's window holds 2.7 MJ, the SC 0.6 MJ more: feasible with
    # the SC's help, a violation for a plan that leaves it out
    pt = simple_powertrain()
    prob = one_stage_problem(pt, 100e3, dt=10.0, soc=0.125, n=3)
    res = emsopt.simulate(prob, emsopt.Plan(np.zeros(prob.n)))
    assert res.status == "infeasible"
    k = res.metrics["first_violation_stage"]
    assert k is not None and res["shortfall"][k] > 0
    assert res.soc.min() >= 0.1 - 1e-12
    assert "VIOLATION" in res.summary()


def test_terminal_condition_is_checked(simple):
    prob = one_stage_problem(simple, 20e3, soc_sc=0.9, terminal="sustain")
    res = emsopt.simulate(prob, emsopt.Plan(np.full(prob.n, 10e3)))
    assert res.status == "terminal_violated" and not res.feasible
    res = emsopt.simulate(prob, emsopt.Plan(np.zeros(prob.n)))
    assert res.feasible


def test_policy_and_plan_give_the_same_trajectory(sort2_problem):
    prob = sort2_problem
    rng = np.random.default_rng(1)
    u = rng.uniform(-50e3, 50e3, prob.n)

    class Replay(emsopt.Policy):
        def decide(self, k, state):
            return u[k]

    a = emsopt.simulate(prob, emsopt.Plan(u))
    b = emsopt.simulate(prob, Replay())
    assert np.array_equal(a.table, b.table)
    assert b.metrics["decision_time_max_s"] is not None


@pytest.mark.parametrize("scenario", ["bus-sort2", "car-udds", "bus-vecto-urban", "car-wltc"])
def test_baselines_balance_the_ledger(scenario):
    prob = emsopt.load_scenario(scenario).problem()
    for method in ("battery_only", "battery_only_no_regen"):
        res = emsopt.solve(prob, method)
        assert res.feasible
        assert res.metrics["ledger_residual"] < 1e-9
        assert np.all(res["P_cv"] == 0)
    no_regen = emsopt.solve(prob, "battery_only_no_regen")
    regen = emsopt.solve(prob, "battery_only")
    # without recuperation every regenerated watt is braked and the battery never charges
    assert no_regen.metrics["friction_brake_J"] == pytest.approx(
        (prob.stages.brake_cap * prob.stages.dt).sum(), rel=1e-9
    )
    assert regen.metrics["soc_batt_delta"] < no_regen.metrics["soc_batt_delta"]
    assert no_regen.metrics["improvement_pct"] == pytest.approx(0.0, abs=1e-12)
    assert regen.metrics["improvement_pct"] > 0


@settings(max_examples=60, deadline=None)
@given(
    requests=hs.lists(hs.floats(-300e3, 300e3), min_size=49, max_size=49),
    brakes=hs.lists(hs.floats(0.0, 200e3), min_size=49, max_size=49),
    soc0=hs.floats(0.15, 1.0),
    soc_sc0=hs.floats(0.25, 1.0),
)
def test_any_requests_keep_the_windows_and_balance_the_ledger(requests, brakes, soc0, soc_sc0):
    base = _sort2()
    prob = emsopt.PowerSplitProblem(base.stages, base.powertrain, soc0, soc_sc0, terminal_sc="free")
    res = emsopt.simulate(prob, emsopt.Plan(np.array(requests), P_brake=np.array(brakes)))
    bat, sc = prob.battery, prob.supercapacitor
    assert res.soc.min() >= bat.soc_min - 1e-12 and res.soc.max() <= bat.soc_max + 1e-12
    # the SC window holds exactly after every step, by construction (physics.plant_step)
    assert res.e_sc.min() >= sc.energy_min_j and res.e_sc.max() <= sc.energy_upper_j
    assert res.metrics["ledger_residual"] < 1e-9
    assert np.all(np.abs(res["I_sc"]) <= sc.max_current_a * (1 + 1e-12))
    assert np.all(res["I_B"] <= bat.max_discharge_current_a * (1 + 1e-12))
    assert np.all(res["I_B"] >= -bat.max_charge_current_a * (1 + 1e-12))
    assert np.all(res["P_brake"] <= prob.stages.brake_cap * (1 + 1e-12) + 1e-9)
    assert np.all(res["converter_loss"] >= 0)
    ok = res["shortfall"] == 0
    served = prob.stages.P_D - res["shortfall"] + res["P_brake"]
    assert np.allclose((res["P_B"] + res["P_cv"])[ok], served[ok], rtol=1e-12, atol=1e-6)
