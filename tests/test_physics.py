"""The stage physics (emsopt.physics): one stage against hand-solved currents, the saturation rules, the converter inverse, the plant record."""

import math

import numpy as np
import pytest
from conftest import one_stage_problem, simple_powertrain

import emsopt
from emsopt.physics import converter_bus_power, converter_sc_power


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
