"""The command line: the main job, its files, and one-line errors for a user's mistakes."""

import json
import subprocess
import sys

import pytest

from emsopt.cli import main
from emsopt.result import METRIC_FIELDS


def run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _check_compare_writes_table_csv_json_png(args, name, tmp_path, capsys):
    js = tmp_path / "r.json"
    code, out, err = run(["compare", *args, "--out", str(tmp_path / "o"), "--json", str(js)],
                         capsys)  # fmt: skip
    assert code == 0, err
    assert name in out
    assert "battery_only_no_regen" in out and "battery_only " in out
    data = json.loads(js.read_text())
    from emsopt.methods import method_names

    assert [d["method"] for d in data] == method_names()
    for d in data:
        assert all(k in d for k in METRIC_FIELDS)
        assert d["ledger_residual"] < 1e-9
        # the bound is the relaxation's own; every method's gap is measured against it
        assert (d["lower_bound_J"] is not None) == (d["method"] == "convex")
        assert d["gap_pct"] is not None and d["gap_pct"] >= -1e-4
    for name in ("comparison.csv", "comparison.json", "comparison.png"):
        assert (tmp_path / "o" / name).stat().st_size > 0


@pytest.mark.slow
def test_compare_default_scenario_writes_table_csv_json_png(tmp_path, capsys):
    """The README's main job: every method on the default scenario (bus-vecto-urban)."""
    _check_compare_writes_table_csv_json_png([], "bus-vecto-urban", tmp_path, capsys)


def test_compare_every_method_writes_table_csv_json_png(tmp_path, capsys):
    """The same on one lap of bus-sort2 (the default run; the default scenario is slow)."""
    _check_compare_writes_table_csv_json_png(["--scenario", "bus-sort2", "--set", "route.laps=1"],
                                             "bus-sort2", tmp_path, capsys)  # fmt: skip


def test_compare_sweep_thesis_layout(tmp_path, capsys):
    js = tmp_path / "s.json"
    code, out, err = run(
        ["compare", "--scenario", "bus-sort2", "--methods", "battery_only_no_regen,moving_average",
         "--sweep", "soc_batt_initial=1.0,0.5", "--layout", "thesis", "--json", str(js),
         "--out", str(tmp_path / "o")],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    assert "sweep of soc_batt_initial" in out and "Maximal C-rate [1/h]" in out
    data = json.loads(js.read_text())
    assert [(d["sweep_value"], d["method"]) for d in data] == [
        (1.0, "battery_only_no_regen"), (1.0, "moving_average"),
        (0.5, "battery_only_no_regen"), (0.5, "moving_average"),
    ]  # fmt: skip
    assert data[3]["soc_batt_initial"] == pytest.approx(0.5)
    assert (tmp_path / "o" / "thesis_table.csv").read_text().count("moving_average") >= 8


def test_solve_with_set_and_files(tmp_path, capsys):
    code, out, err = run(
        ["solve", "--scenario", "car-udds", "--method", "battery_only", "--set",
         "soc_batt_initial=0.6", "--json", str(tmp_path / "s.json"), "--csv", str(tmp_path / "s.csv")],
        capsys,
    )  # fmt: skip
    assert code == 0, err
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["soc_batt_initial"] == pytest.approx(0.6)
    assert (tmp_path / "s.csv").read_text().count("\n") > 1000


def test_listing_commands(capsys):
    code, out, _ = run(["scenarios"], capsys)
    assert code == 0 and all(
        s in out for s in ("bus-vecto-urban", "bus-sort2", "car-udds", "car-wltc")
    )
    code, out, _ = run(["methods"], capsys)
    assert code == 0 and "battery_only_no_regen" in out


BAD_TOML = "name = 'x'\nvehicle = \n"


@pytest.mark.parametrize(
    "argv, match",
    [
        (["compare", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["compare", "--methods", "battery_only,magic"], "unknown method 'magic'"),
        (["compare", "--set", "nonsense=1"], "unknown scenario key 'nonsense'"),
        (["compare", "--set", "soc_batt_min=0.9", "--set", "soc_batt_max=0.5"], "inverted"),
        (["compare", "--set", "soc_batt_initial=abc"], "expected a float"),
        (["compare", "--set", "vehicle=truck"], "unknown vehicle 'truck'"),
        (["compare", "--set", "route.cycle=nocycle"], "unknown drive cycle"),
        (
            ["compare", "--methods", "battery_only", "--option", "battery_only.x=1"],
            "unknown option 'x'",
        ),
        (["compare", "--option", "oops"], "METHOD.KEY=VALUE"),
        (["solve", "--method", "magic"], "unknown method"),
        (["compare", "--set", "discretisation.ds_m=-5"], "ds"),
        (["compare", "--sweep", "soc_batt_initial"], "KEY=V1,V2"),
        (["compare", "--sweep", "nope=1,2"], "unknown scenario key 'nope'"),
        (
            ["compare", "--methods", "battery_only", "--sweep", "soc_batt_initial=2.0"],
            "soc_batt_initial",
        ),
        (["compare", "--sweep", "soc_batt_initial=1,", "--sweep", "laps=1,2"], "one KEY"),
        (
            ["compare", "--methods", "moving_average", "--option", "moving_average.preset=x"],
            "unknown preset",
        ),
        (
            [
                "compare",
                "--methods",
                "moving_average",
                "--sweep",
                "moving_average.battery_horizon=0",
            ],
            "battery_horizon=0",
        ),
    ],
)
def test_user_mistakes_print_one_line_and_exit_non_zero(argv, match, capsys):
    code, out, err = run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("emsopt: error:")
    assert match in lines[0]
    assert "Traceback" not in err


def test_malformed_scenario_file(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(BAD_TOML)
    code, _, err = run(["compare", "--scenario", str(f)], capsys)
    assert code == 2 and "malformed TOML" in err


def test_scenario_file_with_csv_route_and_vehicle_limit(tmp_path, capsys):
    (tmp_path / "r.csv").write_text("time_s,speed_mps\n0,0\n10,25\n20,25\n30,0\n")
    (tmp_path / "s.toml").write_text(
        'name = "steep"\nvehicle = "car"\n[route]\nfile = "r.csv"\n'
        '[discretisation]\nkind = "time"\ndt_s = 1.0\n'
    )
    code, _, err = run(["compare", "--scenario", str(tmp_path / "s.toml")], capsys)
    assert code == 2 and "cannot follow the route" in err and "stage" in err
    code, out, err = run(
        ["solve", "--scenario", str(tmp_path / "s.toml"), "--method", "battery_only",
         "--set", "cap_demand=true", "--json", str(tmp_path / "o.json")], capsys
    )  # fmt: skip
    assert code == 0, err
    assert json.loads((tmp_path / "o.json").read_text())["demand_cut_J"] > 0


def test_infeasible_result_makes_solve_exit_1(tmp_path, capsys):
    code, out, err = run(
        ["solve", "--scenario", "bus-vecto-urban", "--method", "battery_only_no_regen",
         "--set", "soc_batt_initial=0.5"], capsys
    )  # fmt: skip
    assert code == 1
    assert "VIOLATION" in out and "infeasible" in err


def test_console_script_entry_point_runs():
    r = subprocess.run(
        [sys.executable, "-m", "emsopt.cli", "scenarios"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "bus-sort2" in r.stdout


def test_swept_values_may_be_toml_arrays_and_inline_tables():
    from emsopt.cli import _parse_value, _split_values

    raw = '0.9,0.7,{max_iter=50, tol=1e-6},[1, 2],"a,b"'
    assert [_parse_value(v) for v in _split_values(raw)] == [
        0.9, 0.7, {"max_iter": 50, "tol": 1e-6}, [1, 2], "a,b"]  # fmt: skip


def test_every_subcommands_help_prints(capsys):
    """argparse formats help strings with %: a bare '%' in one (J per % of capacity) made
    'emsopt pareto --help' raise a TypeError."""
    from emsopt.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"solve", "compare", "pareto", "sweep", "family"} <= set(sub.choices)
    for name in sub.choices:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0, name
        assert "usage: emsopt " + name in capsys.readouterr().out
