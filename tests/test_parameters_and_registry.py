"""Parameter sets, components and the method registry."""

import re
from pathlib import Path

import numpy as np
import pytest

import emsopt
from emsopt.errors import InvalidParameterError, UnknownNameError
from emsopt.methods import get_method, method_names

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


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"soc_batt_window": (0.9, 0.2)}, "inverted"),
        ({"soc_sc_window": (0.5, 0.5)}, "inverted"),
        ({"soc_batt_initial": 0.05}, "outside the battery window"),
        ({"soc_sc_initial": 1.5}, "soc_sc_initial"),
        ({"terminal_sc": "maybe"}, "terminal_sc"),
        ({"current_weight": -1.0}, "current_weight"),
    ],
)
def test_problem_rejects_bad_values(sort2_problem, kwargs, match):
    base = dict(stages=sort2_problem.stages, powertrain=sort2_problem.powertrain)
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.PowerSplitProblem(**base, **kwargs)


def test_components_reject_bad_values():
    with pytest.raises(InvalidParameterError, match="converter efficiency"):
        emsopt.Converter(1e3, [0.0, 1e3], [0.9, 1.2])
    with pytest.raises(InvalidParameterError, match="soc_breakpoints"):
        emsopt.Battery(1, 1, 10.0, [0.5, 0.2], [3.0, 3.1], [1e-3, 1e-3], 10.0, 10.0)
    with pytest.raises(InvalidParameterError, match="soc_min"):
        emsopt.Supercapacitor(1, 1, 100.0, 1e-3, 2.7, 10.0, 0.0, 1.0)


def test_unknown_method_and_option():
    with pytest.raises(UnknownNameError, match="battery_only"):
        get_method("nope")
    with pytest.raises(InvalidParameterError, match="unknown option 'x'"):
        get_method("battery_only").resolve_options({"x": 1})


def test_every_method_has_a_formulation_page_that_names_its_module():
    for name in method_names():
        spec = get_method(name)
        page = ROOT / "formulations" / spec.formulation
        assert spec.formulation and page.exists(), f"{name}: no formulations page"
        module = spec.build.__module__.split(".")[-1]
        assert module in page.read_text(), f"{page.name} does not name module {module}"
        assert name in page.read_text()


def test_every_formulation_page_names_modules_that_exist():
    pages = sorted((ROOT / "formulations").glob("*.md"))
    assert pages
    for page in pages:
        paths = set(re.findall(r"emsopt/[\w/]+\.py", page.read_text()))
        assert paths, f"{page.name} names no module"
        for rel in paths:
            assert (ROOT / rel).exists(), f"{page.name} names {rel}, which does not exist"


def test_every_option_of_every_method_is_documented():
    for name in method_names():
        spec = get_method(name)
        assert spec.description, name
        for option, (_, doc) in spec.options.items():
            assert isinstance(doc, str) and len(doc) > 10, f"{name}.{option}: no documentation"


def test_register_refuses_a_taken_name_and_malformed_options():
    """Issue 14: register() silently replaced a method of the same name."""
    from emsopt.methods import _REGISTRY, register

    spec = get_method("battery_only")
    with pytest.raises(InvalidParameterError, match="already registered"):
        register("battery_only", spec.build, knows="causal", description="x")
    for bad, match in ((dict(name="has space"), "identifier"),
                       (dict(options={"k": 1}), "must be \\(default, doc\\)")):  # fmt: skip
        kwargs = {"name": "fresh_name_for_test", "options": None, **bad}
        with pytest.raises(InvalidParameterError, match=match):
            register(kwargs.pop("name"), spec.build, knows="causal", description="x", **kwargs)
    try:
        register("fresh_name_for_test", spec.build, knows="causal", description="once")
        again = register("fresh_name_for_test", spec.build, knows="causal", description="twice",
                         replace=True)  # fmt: skip
        assert get_method("fresh_name_for_test") is again
    finally:
        _REGISTRY.pop("fresh_name_for_test", None)


def test_plug_ins_are_found_through_their_entry_point_group(monkeypatch):
    """A plug-in package declares a module under the entry-point group emsopt.methods; its
    import registers its methods. A broken plug-in is reported and left out."""
    import emsopt.methods as registry

    loaded = []

    class EP:
        def __init__(self, name, fn):
            self.name, self.value, self._fn = name, f"plugin_{name}:x", fn

        def load(self):
            return self._fn()

    def good():
        loaded.append("good")

    def broken():
        raise ImportError("no module named plugin_broken")

    def fake_entry_points(group):
        assert group == "emsopt.methods"
        return [EP("good", good), EP("broken", broken)]

    monkeypatch.setattr("importlib.metadata.entry_points", fake_entry_points)
    monkeypatch.setattr(registry, "_PLUGINS_LOADED", False)
    with pytest.warns(RuntimeWarning, match="plug-in 'broken'.*no module named plugin_broken"):
        registry._load_plugins()
    assert loaded == ["good"]
    registry._load_plugins()  # once per process
    assert loaded == ["good"]
