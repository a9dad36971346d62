"""Battery wear (emsopt.ageing, formulations/ageing.md): Wang et al. (2011)'s cycle-life fit as a
severity-weighted Ah-throughput, against an independent computation of the published model on
each method's simulated current."""

import numpy as np
import pytest

import emsopt
from emsopt.ageing import CycleLifeModel

# Wang et al., J. Power Sources 196 (2011) 3942-3948: eq. 2 and table 2, written out again here
R_GAS, T_K = 8.314462618, 298.15
C_FIT, B_FIT = [0.5, 2.0, 6.0, 10.0], [31630.0, 21681.0, 12934.0, 15512.0]
TEST_CELL_AH, EOL_PCT = 2.2, 20.0


def published_wear_pct(current_a, dt_s, pack_ah):
    """The capacity a current trace costs [%]: each stage's throughput, per Ah of capacity and
    scaled to the 2.2 Ah test cell, over that cell's throughput to 20 % loss at the stage's
    C-rate (Wang's eq. 2 solved for the throughput), times 20 %."""
    total = 0.0
    for i, dt in zip(np.abs(current_a), dt_s):
        c = i / pack_ah
        b = np.interp(c, C_FIT, B_FIT)
        gamma_ah = (EOL_PCT / (b * np.exp(-(31700.0 - 370.3 * c) / (R_GAS * T_K)))) ** (1 / 0.55)
        total += EOL_PCT * (i * dt / 3600.0 * TEST_CELL_AH / pack_ah) / gamma_ah
    return total


@pytest.mark.parametrize("scenario", ["bus-sort2", "car-udds"])
def test_every_methods_wear_is_the_published_model_on_its_current(scenario):
    problem = emsopt.load_scenario(scenario).problem()
    for method in ("battery_only_no_regen", "battery_only", "moving_average", "aecms"):
        r = emsopt.solve(problem, method)
        expected = published_wear_pct(r["I_B"], problem.stages.dt, problem.battery.capacity_ah)
        assert r.metrics["battery_wear_pct"] == pytest.approx(expected, rel=1e-9), method
        assert r.to_dict()["battery_wear_pct"] == r.metrics["battery_wear_pct"]
    base = emsopt.solve(problem, "battery_only_no_regen").metrics["battery_wear_pct"]
    assert 0 < base < 1  # one trip costs a small fraction of a per cent


def test_nominal_cycling_reaches_the_end_of_life_exactly():
    """Cycling at the nominal C-rate for the model's equivalent cycles to the end of life
    costs exactly the end-of-life loss; Wang's formula at that throughput says 20 %."""
    m = CycleLifeModel()
    n_nom = m.cycles_to_end_of_life(m.nominal_c_rate)
    pack_ah = 130.0
    current = m.nominal_c_rate * pack_ah
    hours = n_nom / m.nominal_c_rate  # throughput n_nom * Q at c_nom
    wear = m.wear_pct([current], [hours * 3600.0], pack_ah).sum()
    assert wear == pytest.approx(20.0, rel=1e-12)
    assert m.capacity_loss_pct(m.nominal_c_rate, n_nom * TEST_CELL_AH) == pytest.approx(20.0)
    assert m.severity(m.nominal_c_rate) == pytest.approx(1.0, rel=1e-15)
    # the published fit: at 2C a cell loses less per Ah than at C/2, at 10C far more
    assert m.severity(2.0) < 1.0 < m.severity(10.0)


def test_a_warmer_cell_wears_faster_and_bad_parameters_are_refused(tmp_path):
    problem = emsopt.load_scenario("bus-sort2").problem()
    r = emsopt.solve(problem, "battery_only")
    cool = problem.battery.wear_pct(r["I_B"], problem.stages.dt).sum()
    warm_model = CycleLifeModel(temperature_k=318.15)
    warm = warm_model.wear_pct(r["I_B"], problem.stages.dt, problem.battery.capacity_ah).sum()
    # Arrhenius: 31.7 kJ/mol from 25 to 45 C is a factor 2.2 on the loss per Ah^0.55, so
    # 2.2^(1/0.55) = 4.3 on the throughput to the end of life
    assert 4 < warm / cool < 4.5
    for bad, match in ((dict(exponent=-0.5), "exponent"), (dict(c_rates=(2.0, 0.5, 6.0, 10.0)),
                       "C-rates"), (dict(pre_exponential=(1.0, 2.0)), "one factor per C-rate"),
                       (dict(temperature_k=float("nan")), "temperature_k")):  # fmt: skip
        with pytest.raises(emsopt.InvalidParameterError, match=match):
            CycleLifeModel(**bad)
    # a parameter file's key with its unit; a misspelt one is refused by name
    bus = emsopt.load_parameter_set("bus")
    hot = bus.copy_with({"battery.Cell temperature [K]": 318.15})
    assert hot.to_powertrain().battery.cycle_life.temperature_k == 318.15
    from pathlib import Path

    text = (Path(emsopt.__file__).parent / "data" / "parameters" / "bus.toml").read_text()
    bad = tmp_path / "bus_bad.toml"
    bad.write_text(text.replace('"Cell temperature [K]"', '"Cell temperatur [K]"'))
    with pytest.raises(emsopt.InvalidParameterError, match="unknown key 'Cell temperatur"):
        emsopt.load_parameter_set(str(bad))
