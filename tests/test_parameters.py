"""Parameter sets by name, their sources, and the components built from them."""

import re
from pathlib import Path

import numpy as np
import pytest

import emsopt
from emsopt.errors import InvalidParameterError, UnknownNameError

ROOT = Path(__file__).resolve().parents[1]


def test_bus_is_the_thesis_bus(bus):
    v, bat, sc = bus.vehicle, bus.battery, bus.supercapacitor
    assert (v.mass_kg, v.tyre_radius_m, v.drag_coefficient, v.frontal_area_m2) == (
        15000,
        0.48,
        0.382,
        6.1,
    )
    assert (v.rolling_coefficient, v.air_density_kg_m3) == (0.016, 1.25)
    assert bus.gearbox.ratios.size == 6
    assert bus.motor.continuous_power_w == 105e3
    assert bat.cells_series == 180 and bat.capacity_ah == 130.0  # 45 x 4 cells of 3.2 V
    assert sc.rated_voltage_v == pytest.approx(540.0) and sc.capacitance_f == pytest.approx(26.0)


def test_every_bundled_value_has_a_source():
    for name in emsopt.bundled_parameter_sets():
        ps = emsopt.load_parameter_set(name)
        for section, entries in ps.sources.items():
            for key, src in entries.items():
                assert isinstance(src, str) and len(src) > 5, (name, section, key)
                assert re.search(r"\[.*\]", key), f"{key}: keys carry their unit"


def test_missing_source_unknown_key_and_unknown_name(tmp_path):
    text = (ROOT / "emsopt/data/parameters/car.toml").read_text()
    f = tmp_path / "nosrc.toml"
    f.write_text(text.replace('{ value = 1600.0, source = "', '{ value = 1600.0, note = "'))
    with pytest.raises(InvalidParameterError, match="source"):
        emsopt.load_parameter_set(f)
    g = tmp_path / "badkey.toml"
    g.write_text(text.replace('"Total mass [kg]"', '"Total mass [lb]"'))
    with pytest.raises(InvalidParameterError, match="unknown key 'Total mass \\[lb\\]'"):
        emsopt.load_parameter_set(g)
    with pytest.raises(UnknownNameError, match="bus"):
        emsopt.load_parameter_set("truck")


def test_copy_with_overrides_a_component(car):
    ps = emsopt.load_parameter_set("car").copy_with({"supercapacitor.Cells in parallel [-]": 2})
    assert ps.to_powertrain().supercapacitor.capacitance_f == pytest.approx(
        2 * car.supercapacitor.capacitance_f
    )
    with pytest.raises(InvalidParameterError, match="several sections"):
        emsopt.load_parameter_set("car").copy_with({"Cells in series [-]": 2})


def test_motor_map_from_the_loss_model(bus):
    mot = bus.motor
    # at a grid point the map is the loss model itself
    t, w = mot.map_torque_nm[20], mot.map_speed_rad_s[20]
    loss = 0.012 * t**2 + 7.5 * w + 6.25e-5 * w**3 + 500.0
    assert mot.efficiency(t, w) == pytest.approx(t * w / (t * w + loss), rel=1e-12)
    assert 0.9 < mot.efficiency(500.0, 200.0) < 0.97
    assert np.all(mot.map_efficiency > 0)


def test_components_reject_bad_values():
    with pytest.raises(InvalidParameterError, match="converter efficiency"):
        emsopt.Converter(1e3, [0.0, 1e3], [0.9, 1.2])
    with pytest.raises(InvalidParameterError, match="soc_breakpoints"):
        emsopt.Battery(1, 1, 10.0, [0.5, 0.2], [3.0, 3.1], [1e-3, 1e-3], 10.0, 10.0)
    with pytest.raises(InvalidParameterError, match="soc_min"):
        emsopt.Supercapacitor(1, 1, 100.0, 1e-3, 2.7, 10.0, 0.0, 1.0)
