"""Sizing the SC bank with the energy management (formulations/sizing.md; issue 18): the joint
program's continuous optimum against a dp sweep, its certified curve below dp at every size,
the program's SC scaling against the bank built at that size, and bad input."""

import numpy as np
import pytest

import emsopt
from emsopt.errors import InfeasibleProblemError, InvalidParameterError
from emsopt.sizing import size


@pytest.fixture(scope="module")
def sort2():
    """bus-sort2 sized over 1..8 strings, dp at every size. Cells at 1.5 EUR (a string's 200
    cells 300 EUR) put the optimum inside the range: at the default 45 EUR one string wins."""
    return size("bus-sort2", strings=(1, 8), cell_price_eur=1.5, dp="range")


def test_the_continuous_optimum_is_within_one_string_of_dps_best(sort2):
    z = sort2
    assert 1.0 < z.strings_continuous < 8.0  # inside the range: the test can fail
    assert z.best_strings is not None
    assert abs(z.strings_continuous - z.best_strings) <= 1.0
    assert z.best_strings in range(min(z.neighbours) - 1, max(z.neighbours) + 2)


def test_the_curve_is_a_bound_below_dp_at_every_size(sort2):
    t = sort2.table
    assert list(t.strings) == list(range(1, 9)) and (t.dp_status == "ok").all()
    assert (t.bound_total_eur <= t.dp_total_eur * (1 + 1e-9)).all()
    assert (t.bound_J <= t.dp_J * (1 + 1e-9)).all()
    # the joint program bounds every size at once: below the curve's least value
    assert sort2.bound_eur <= t.bound_total_eur.min() * (1 + 1e-9)
    # and costs add up: the cells' share is the price times the cells
    assert t.cells_eur.tolist() == [1.5 * 200 * n for n in range(1, 9)]
    # a larger bank never needs more battery energy (the bound falls with the strings)
    assert (np.diff(t.bound_J) <= 1e-6 * t.bound_J.iloc[0]).all()


def test_the_programs_sc_scaling_is_the_bank_built_at_that_size():
    """The relaxation of the 8-string problem scaled to 4 strings against the relaxation of the
    4-string problem itself (both without the internal-power envelope, whose SC loss depends on
    the bank, and on the whole SoC window): the same program, so the same optimum."""
    from emsopt.methods.convex.relaxation import Relaxation

    sc = emsopt.load_scenario("bus-sort2", {"route.laps": 1})
    p8 = sc.with_overrides({"sc_cells_parallel": 8}).problem()
    p4 = sc.with_overrides({"sc_cells_parallel": 4}).problem()
    scaled = Relaxation(p8, p8.n, sc_scale=0.5)
    own = Relaxation(p4, p4.n, sc_scale=1.0)  # 1.0: the same program, 2b' left out too
    scaled.solve()
    own.solve()
    assert scaled.cp_problem.value == pytest.approx(own.cp_problem.value, rel=1e-7)


@pytest.mark.parametrize("options, match", [
    ({"cell_price_eur": -1.0}, "cell_price_eur"),
    ({"energy_price_eur_per_kwh": 0.0}, "energy_price"),
    ({"trips": 0}, "trips"),
    ({"life_km": -5.0}, "life_km"),
    ({"strings": (0, 3)}, "strings"),
    ({"strings": (3, 3)}, "strings"),
    ({"strings": (1, 1000)}, "strings"),
    ({"dp": "all"}, "dp"),
    ({"battery_strings": (0, 2)}, "battery_strings"),
    ({"battery_strings": (2, 1)}, "battery_strings"),
    ({"battery_strings": (1, 2), "battery_price_eur_per_kwh": -3.0}, "battery_price"),
])  # fmt: skip
def test_bad_sizing_input(options, match):
    with pytest.raises(InvalidParameterError, match=match):
        size("bus-sort2", **{"dp": "none", **options})


def test_a_range_that_cannot_serve_the_route_is_named():
    sc = emsopt.load_scenario("bus-sort2", {"soc_batt_initial": 0.101, "soc_batt_min": 0.1,
                                            "route.laps": 30})  # fmt: skip
    with pytest.raises(
        InfeasibleProblemError, match=r"largest stores of the range \(8 SC strings\)"
    ):
        size(sc, dp="none")


def test_emsopt_size_on_the_command_line(tmp_path, capsys):
    import pandas as pd

    from emsopt.cli import main

    out = tmp_path / "size.csv"
    assert main(["size", "--scenario", "bus-sort2", "--set", "route.laps=1", "--strings", "1:3",
                 "--cell-price", "1.5", "--csv", str(out), "--plot",
                 str(tmp_path / "size.png")]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "joint program:" in text and "certified total cost" in text
    t = pd.read_csv(out)
    assert list(t.strings) == [1, 2, 3] and (tmp_path / "size.png").stat().st_size > 0
    ran = t[t.dp_status == "ok"]
    assert len(ran) >= 1 and (ran.bound_total_eur <= ran.dp_total_eur).all()
    for bad, match in ((["--strings", "3"], "LOW:HIGH"), (["--trips", "0"], "trips"),
                       (["--cell-price", "-1"], "cell_price_eur")):  # fmt: skip
        assert main(["size", "--scenario", "bus-sort2", "--dp", "none", *bad]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1
    assert main(["size", "--scenario", "bus-sort2", "--set", "route.laps=1", "--strings", "1:2",
                 "--battery-strings", "1:2", "--battery-price", "45", "--battery-wear",
                 "--dp", "none"]) == 0  # fmt: skip
    text = capsys.readouterr().out
    assert "battery strings (neighbours" in text and "77.0 kWh a string" in text
    assert main(["size", "--scenario", "bus-sort2", "--battery-strings", "2", "--dp", "none"]) == 2
    assert "--battery-strings" in capsys.readouterr().err


def test_the_battery_limits_scale_per_string_where_asked():
    sc = emsopt.load_scenario("bus-sort2", {"route.laps": 1})
    pack = sc.with_overrides({"battery_cells_parallel": 3}).problem().battery
    per = sc.with_overrides({"battery_cells_parallel": 3,
                             "battery_limits_per_string": True}).problem().battery  # fmt: skip
    assert pack.max_discharge_current_a == 1300.0 and pack.capacity_ah == 390.0
    assert per.max_discharge_current_a == 3 * 1300.0 and per.max_charge_current_a == 3 * 650.0
    assert per.nominal_energy_kwh == pytest.approx(3 * 180 * 3.29 * 130 / 1000)


@pytest.mark.parametrize("weights", [{}, {"wear": 4e9, "current_weight": 0.01}])
def test_the_programs_battery_scaling_is_the_battery_built_at_that_size(weights):
    """The relaxation of a 4-string battery scaled to 2 strings (its cone and its energy
    majorant as perspectives, its limits and its wear's lines scaled) against the relaxation of
    the 2-string problem: the same program, so the same optimum; with the wear priced per % of
    the pack (twice the weight at twice the strings) and c_I too."""
    from emsopt.methods.convex.relaxation import Relaxation

    sc = emsopt.load_scenario(
        "bus-sort2", {"route.laps": 1, "current_weight": weights.get("current_weight", 0)}
    )

    def at(strings):
        over = {"battery_cells_parallel": strings, "battery_limits_per_string": True}
        if "wear" in weights:
            over["wear_weight_j_per_pct"] = weights["wear"] * strings
        return sc.with_overrides(over).problem()

    p4, p2 = at(4), at(2)
    scaled, own = Relaxation(p4, p4.n, battery_scale=0.5), Relaxation(p2, p2.n)
    scaled.solve()
    own.solve()
    assert own.energy_aware and (own.wear is not None) == ("wear" in weights)
    assert scaled.cp_problem.value == pytest.approx(own.cp_problem.value, rel=1e-7)
    # and the 4-string program itself is not the 2-string one: the check can fail
    full = Relaxation(p4, p4.n)
    full.solve()
    assert full.cp_problem.value < own.cp_problem.value * (1 - 1e-3)


@pytest.fixture(scope="module")
def both():
    """bus-sort2 with the SC over 1..3 strings and the battery over 1..3, dp at every pair.
    At 1.5 EUR a cell and 45 EUR/kWh (a 77 kWh string 3,464 EUR) both optima are inside."""
    return size("bus-sort2", strings=(1, 3), battery_strings=(1, 3), cell_price_eur=1.5,
                battery_price_eur_per_kwh=45.0, dp="range")  # fmt: skip


def test_sc_and_battery_sized_together_within_one_string_of_dps_best(both):
    z = both
    t = z.table
    assert len(t) == 9 and (t.dp_status == "ok").all()
    assert 1.0 < z.battery_strings_continuous < 3.0  # inside: the test can fail
    assert abs(z.strings_continuous - z.best_strings) <= 1.0
    assert abs(z.battery_strings_continuous - z.best_battery_strings) <= 1.0
    assert set(z.battery_neighbours) <= {1, 2, 3} and len(z.battery_neighbours) >= 1
    # the curve bounds dp at every pair, the joint program bounds the curve
    assert (t.bound_total_eur <= t.dp_total_eur * (1 + 1e-9)).all()
    assert z.bound_eur <= t.bound_total_eur.min() * (1 + 1e-9)
    # the battery's price: a string's nominal energy times 45 EUR/kWh
    kwh = z.settings["battery_string_kwh"]
    assert kwh == pytest.approx(180 * 3.29 * 130 / 1000)
    assert np.allclose(t.battery_eur, 45.0 * kwh * t.battery_strings)
    # more battery strings (less resistance) never need more energy at a fixed SC size
    for _, part in t.groupby("strings"):
        assert (np.diff(part.sort_values("battery_strings").bound_J) < 0).all()
    assert z.plan is not None and z.plan.feasible


def test_the_battery_wear_priced_at_the_sizings_prices():
    """battery_wear: the wear weight of every size's problem is the economic weight of its
    pack at the sizing's battery and energy prices (a per cent of a pack of m strings costs m
    times a string's), and the wear adds to the certified cost."""
    from emsopt.ageing import economic_wear_weight
    from emsopt.sizing import _problem_at

    sc = emsopt.load_scenario("bus-sort2", {"route.laps": 1})
    opts = {"strings": (1, 2), "battery_strings": (1, 2), "cell_price_eur": 1.5,
            "battery_price_eur_per_kwh": 45.0, "dp": "none", "curve": False}  # fmt: skip
    worn = size(sc, battery_wear=True, **opts)
    plain = size(sc, **opts)
    top = _problem_at(sc, 2, 2)
    w = economic_wear_weight(top.battery, 45.0, 0.25)
    assert worn.settings["wear_weight_j_per_pct"] == pytest.approx(w, rel=1e-12)
    assert plain.settings["wear_weight_j_per_pct"] == 0.0
    assert worn.bound_eur > plain.bound_eur * (1 + 1e-4)
    assert (worn.table.bound_J > plain.table.bound_J).all()
