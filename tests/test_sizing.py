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
])  # fmt: skip
def test_bad_sizing_input(options, match):
    with pytest.raises(InvalidParameterError, match=match):
        size("bus-sort2", **{"dp": "none", **options})


def test_a_range_that_cannot_serve_the_route_is_named():
    sc = emsopt.load_scenario("bus-sort2", {"soc_batt_initial": 0.101, "soc_batt_min": 0.1,
                                            "route.laps": 30})  # fmt: skip
    with pytest.raises(InfeasibleProblemError, match=r"largest bank of the range \(8 strings\)"):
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
