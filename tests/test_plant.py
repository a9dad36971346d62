"""The plant: stage equations against hand-solved currents, saturation, ledger, properties."""

import math

import numpy as np
import pytest
from conftest import simple_powertrain
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt
from emsopt.physics import converter_bus_power, converter_sc_power
from emsopt.stages import build_stages


def one_stage_problem(pt, p_d_w, dt=2.0, soc=0.8, soc_sc=0.8, terminal="free", n=1):
    """A problem of stages at constant speed whose bus demand is p_d_w (set directly)."""
    route = emsopt.from_profile([0.0, 10.0 * dt * n], [10.0, 10.0])
    st = build_stages(route, pt, kind="time", dt=dt)
    st = type(st)(**{**st.__dict__, "P_D": np.full(st.n, float(p_d_w))})
    return emsopt.PowerSplitProblem(st, pt, soc, soc_sc, terminal_sc=terminal)


def test_battery_current_by_hand(simple):
    prob = one_stage_problem(simple, 50e3)
    res = emsopt.simulate(prob, emsopt.Plan(np.zeros(prob.n)))
    # I = (Voc - sqrt(Voc^2 - 4 R P)) / (2 R), Voc = 600 V, R = 0.1 Ohm, P = 50 kW
    i_hand = (600 - math.sqrt(600**2 - 4 * 0.1 * 50e3)) / (2 * 0.1)
    assert res["I_B"][0] == pytest.approx(i_hand, rel=1e-12)
    assert res["P_chem"][0] == pytest.approx(600 * i_hand, rel=1e-12)
    assert res.soc[1] == pytest.approx(0.8 - i_hand * 2.0 / (3600 * 50), rel=1e-12)


def test_sc_and_converter_by_hand(simple):
    prob = one_stage_problem(simple, 50e3)
    res = emsopt.simulate(prob, emsopt.Plan(np.full(prob.n, 20e3)))
    sc = simple.supercapacitor
    c, r = sc.capacitance_f, sc.esr_ohm
    assert c == pytest.approx(30.0) and r == pytest.approx(0.03)
    e0 = 0.8 * 0.5 * 30.0 * 270.0**2
    v = math.sqrt(2 * e0 / c)
    p_sc = 20e3 / 0.95
    i_hand = (v - math.sqrt(v * v - 4 * r * p_sc)) / (2 * r)
    assert res["I_sc"][0] == pytest.approx(i_hand, rel=1e-12)
    assert res.e_sc[1] == pytest.approx(e0 - v * i_hand * 2.0, rel=1e-12)
    p_b = 50e3 - 20e3
    assert res["I_B"][0] == pytest.approx((600 - math.sqrt(600**2 - 0.4 * p_b)) / 0.2, rel=1e-12)
    assert res["converter_loss"][0] == pytest.approx(p_sc - 20e3, rel=1e-12)


def test_charging_from_the_bus(simple):
    prob = one_stage_problem(simple, -30e3)
    res = emsopt.simulate(prob, emsopt.Plan(np.full(prob.n, -10e3)))
    assert res["P_sc"][0] == pytest.approx(-10e3 * 0.95)
    assert res["I_sc"][0] < 0 and res["I_B"][0] < 0
    assert res.e_sc[1] > res.e_sc[0] and res.soc[1] > res.soc[0]


@pytest.mark.parametrize("name", ["bus", "car"])
def test_converter_inverse_is_exact(name):
    cv = emsopt.load_parameter_set(name).to_powertrain().converter
    for p in np.linspace(-cv.rated_power_w * 1.2, cv.rated_power_w * 1.2, 2001):
        back = converter_bus_power(converter_sc_power(p, cv.power_breakpoints_w, cv.efficiency),
                                   cv.power_breakpoints_w, cv.efficiency)  # fmt: skip
        assert back == pytest.approx(p, rel=1e-12, abs=1e-9)


def test_sc_request_beyond_its_energy_is_clipped_to_the_window(simple):
    prob = one_stage_problem(simple, 80e3, dt=5.0, soc_sc=0.3)
    res = emsopt.simulate(prob, emsopt.Plan(np.full(prob.n, 90e3)))
    e_min = simple.supercapacitor.energy_min_j
    assert res.e_sc.min() >= e_min * (1 - 1e-12)
    assert res.e_sc[1] == pytest.approx(e_min, rel=1e-9)
    assert res["clipped"][0] == 1.0
    assert res["P_B"][0] == pytest.approx(80e3 - res["P_cv"][0], rel=1e-12)


def test_regeneration_neither_store_takes_goes_to_the_brakes():
    pt = simple_powertrain(peak_power=500e3)
    prob = one_stage_problem(pt, -150e3, soc=1.0, soc_sc=1.0)
    st = prob.stages
    # the brake allowance is the motor's regenerated power: make the motor regenerate
    st = type(st)(**{**st.__dict__, "P_motor": np.full(st.n, -150e3)})
    prob = emsopt.PowerSplitProblem(st, pt, 1.0, 1.0, terminal_sc="free")
    res = emsopt.simulate(prob, emsopt.Plan(np.zeros(prob.n)))
    assert np.allclose(res["P_brake"], 150e3)
    assert np.allclose(res["I_B"], 0.0, atol=1e-9)
    assert res.feasible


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


def test_a_route_that_needs_more_energy_than_the_window_holds_is_refused_at_once():
    """5 MJ of demand against 2.2 MJ in the battery's window and 0.6 MJ in the SC: refused
    at construction, for every method, with the shortfall in kWh (issue 12)."""
    pt = simple_powertrain()
    with pytest.raises(emsopt.InfeasibleProblemError, match=r"short by at least 0\.[5-6]\d* kWh"):
        one_stage_problem(pt, 100e3, dt=10.0, soc=0.12, n=5)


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


_cache = {}


def _sort2():
    """One lap of SORT 2 (49 stages) for the property test."""
    if "p" not in _cache:
        _cache["p"] = emsopt.load_scenario(
            "bus-sort2", {"route.laps": 1, "route.lap_stop_s": 0.0}
        ).problem()
    return _cache["p"]


def test_result_table_plot_and_comparison(sort2_problem):
    import matplotlib

    matplotlib.use("Agg")
    comp = emsopt.compare(sort2_problem, ["battery_only_no_regen", "battery_only"])
    res = comp["battery_only"]
    df = res.to_pandas()
    assert len(df) == sort2_problem.n
    assert {"P_B_W", "I_B_A", "soc_batt", "soc_sc", "c_rate"} <= set(df.columns)
    assert df["soc_batt_end"].iloc[-1] == pytest.approx(res.metrics["soc_batt_final"])
    assert len(res.plot().axes) == 3
    assert len(comp.plot().axes) == 4
    assert list(comp.table.index) == ["battery_only_no_regen", "battery_only"]
    assert "battery_only" in comp.format_table()


def test_the_plant_parameters_are_one_named_record_read_by_name():
    """Issue 14: the plant travelled as a 16-value positional tuple that methods sliced by
    position. Now one named record, built once per problem, its fields the components' values;
    plant_step takes it as one argument (10 parameters); no method indexes it by position."""
    import inspect
    import re
    from pathlib import Path

    from emsopt.physics import PlantParameters, plant_step

    prob = emsopt.load_scenario("bus-sort2").problem()
    plant = prob.plant
    assert isinstance(plant, PlantParameters) and prob.plant is plant  # built once
    sc, bat, conv = prob.supercapacitor, prob.battery, prob.powertrain.converter
    assert plant.capacitance_f == sc.capacitance_f and plant.energy_upper_j == sc.energy_upper_j
    assert plant.max_charge_a == bat.max_charge_current_a and plant.soc_max == bat.soc_max
    np.testing.assert_array_equal(plant.converter_efficiency, conv.efficiency)
    assert len(inspect.signature(plant_step.py_func).parameters) <= 10
    pkg = Path(emsopt.__file__).parent
    for path in pkg.rglob("*.py"):
        text = path.read_text()
        assert not re.search(r"\bplant\[\s*\d", text), path  # plant[8], plant[8:12]
        assert "kernel_args()[" not in text and "*plant," not in text, path
