"""Hostile input (issue 13): every bad input is one EmsoptError through the API and one line on
stderr with exit 2 through the CLI, with nothing written or overwritten; sizes derived from
input are refused before anything is allocated; user text in figures is plain text."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import emsopt
from emsopt.errors import EmsoptError

# --- the files the cases read ---------------------------------------------------------------
GPX = """<?xml version="1.0"?>
<gpx version="1.1" creator="t" xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>
<trkpt lat="{lat0}" lon="9.0"><ele>{ele0}</ele></trkpt>
<trkpt lat="45.001" lon="9.0"><ele>{ele1}</ele></trkpt>
<trkpt lat="45.002" lon="9.0"><ele>100</ele></trkpt>
</trkseg></trk></gpx>
"""

FILES = {
    "speed_1e308.csv": "time_s,speed_mps\n0,0\n1,1e308\n2,0\n",
    "time_1e300.csv": "time_s,speed_mps\n0,0\n1,5\n2,0\n1e300,0\n",
    "stop_1e12.csv": "time_s,speed_mps\n0,0\n1,5\n2,0\n1000000000000,0\n1000000000001,5\n"
    "1000000000002,0\n",
    "dwell_1e12.csv": "distance_m,speed_mps,dwell_s\n0,0,0\n50,5,0\n100,0,1e12\n",
    "grade_500.csv": "time_s,speed_mps,grade\n0,0,0\n1,5,5\n2,0,0\n",
    "misspelled.csv": "time_s,sped_mps\n0,0\n1,5\n2,0\n",
    "latin1.csv": "time_s,speed_mps\n0,0\n1,5\n2,0\n# Geschwindigkeit \xfcber Grund\n",
    "bom.csv": "\ufefftime_s,speed_mps\n0,0\n1,5\n2,5\n3,0\n",
    "ele_nan.gpx": GPX.format(lat0="45.0", ele0="100", ele1="nan"),
    "lat_148.gpx": GPX.format(lat0="148.0", ele0="100", ele1="100"),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_inputs")
    for name, text in FILES.items():
        enc = "latin-1" if name.startswith("latin1") else "utf-8"
        (d / name).write_bytes(text.encode(enc))
    (d / "binary.csv").write_bytes(bytes(range(256)) * 4)
    secret = d / "secret.txt"  # a file that is not a route, its first line private
    secret.write_text("root:x:0:0:the first line of a private file\nmore\n")
    (d / "link.csv").symlink_to(secret)
    heavy = (Path(emsopt.__file__).parent / "data" / "parameters" / "car.toml").read_text()
    (d / "heavy.toml").write_text(heavy.replace("value = 1600.0", "value = 1.0e9", 1))
    (d / "a_file").write_text("in the way of a folder\n")
    (d / "name_list.toml").write_text('name = [1, 2]\nvehicle = "car"\n[route]\ncycle = "udds"\n')
    (d / "latin1.toml").write_bytes('name = "Stra\xdfe"\n'.encode("latin-1"))
    return d


def scenario_file(d: Path, route: str, kind: str = "time", vehicle: str = "car") -> str:
    path = d / f"scenario_{Path(route).stem}_{kind}.toml"
    path.write_text(f'name = "t"\nvehicle = "{vehicle}"\n[route]\nfile = "{d / route}"\n'
                    f'[discretisation]\nkind = "{kind}"\n')  # fmt: skip
    return str(path)


# (id, CLI arguments after the command, the message's telling part); {d} is the files' folder
CASES = [
    (
        "laps_1e9",
        ["solve", "--method", "battery_only", "--set", "laps=1000000000"],
        "laps: this would make 5,806,000,000,001 route points",
    ),
    (
        "dt_1e-7",
        ["solve", "--method", "battery_only", "--set", "kind=time", "--set", "dt_s=1e-7"],
        "dt_s: this would make 81,300,000,001 time stages",
    ),
    (
        "ds_1e-9",
        ["solve", "--method", "battery_only", "--set", "ds_m=1e-9"],
        "ds_m: this would make",
    ),
    (
        "dt_negative",
        ["solve", "--method", "battery_only", "--set", "kind=time", "--set", "dt_s=-1"],
        "dt",
    ),
    (
        "soc_nan",
        ["solve", "--method", "battery_only", "--set", "soc_batt_initial=nan"],
        "soc_batt_initial",
    ),
    (
        "soc_1.5",
        ["solve", "--method", "battery_only", "--set", "soc_batt_initial=1.5"],
        "soc_batt_initial",
    ),
    (
        "misspelled_key",
        ["solve", "--method", "battery_only", "--set", "soc_bat_initial=0.5"],
        "did you mean 'soc_batt_initial'",
    ),
    ("unknown_method", ["solve", "--method", "no_such_method"], "no_such_method"),
    (
        "dp_cells",
        ["solve", "--method", "dp", "--option", "dp.grid_points=1000000000000"],
        "DP cells",
    ),
    (
        "speed_1e308",
        ["solve", "--method", "battery_only", "--scenario", "{speed_1e308.csv}"],
        "speed at index 1 is 1e+308 m/s",
    ),
    (
        "time_1e300",
        ["solve", "--method", "battery_only", "--scenario", "{time_1e300.csv}"],
        "time at index 3 is 1e+300",
    ),
    (
        "stop_1e12",
        ["solve", "--method", "battery_only", "--scenario", "{stop_1e12.csv}"],
        "time at index 3 is 1e+12",
    ),
    (
        "dwell_1e12",
        ["solve", "--method", "battery_only", "--scenario", "{dwell_1e12.csv:position}"],
        "dwell at index 2 is 1e+12 s",
    ),
    (
        "grade_500",
        ["solve", "--method", "battery_only", "--scenario", "{grade_500.csv}"],
        "grade at index 1 is 5",
    ),
    (
        "misspelled_column",
        ["solve", "--method", "battery_only", "--scenario", "{misspelled.csv}"],
        "did you mean 'speed_mps'",
    ),
    (
        "latin1",
        ["solve", "--method", "battery_only", "--scenario", "{latin1.csv}"],
        "not a UTF-8 text file",
    ),
    (
        "binary",
        ["solve", "--method", "battery_only", "--scenario", "{binary.csv}"],
        "not a UTF-8 text file",
    ),
    (
        "system_file",
        ["solve", "--method", "battery_only", "--scenario", "{link.csv}"],
        "the first line is not a header",
    ),
    (
        "gpx_ele_nan",
        ["solve", "--method", "battery_only", "--scenario", "{ele_nan.gpx:position}"],
        "ele_nan.gpx: elevation (<ele>) of point at index 1 is nan",
    ),
    (
        "gpx_lat_148",
        ["solve", "--method", "battery_only", "--scenario", "{lat_148.gpx:position}"],
        "latitude of point at index 0 is 148",
    ),
    (
        "mass_1e9",
        ["solve", "--method", "battery_only", "--set", "vehicle={heavy.toml}"],
        "mass_kg: got 1e+09 kg",
    ),
    (
        "plot_under_a_file",
        [
            "solve",
            "--method",
            "battery_only",
            "--set",
            "route.laps=1",
            "--scenario",
            "bus-sort2",
            "--plot",
            "{a_file}/x.png",
        ],
        "--plot: cannot make the folder",
    ),
    ("family_seeds", ["family", "--seeds", "0:2000000"], "family seeds: this would make"),
    ("family_bad_seed", ["family", "--seeds", "x"], "not a seed or a range"),
    ("argparse_missing", ["solve"], "the following arguments are required: --method"),
    ("argparse_unknown_command", ["optimise"], "invalid choice"),
    (
        "sweep_out_not_csv",
        ["sweep", "--methods", "aecms", "--out", "{d}/t.txt"],
        "should end in .csv",
    ),
    # found by a read-only hostile-input review (issue 13), each once a traceback, a memory
    # blow-up, a hang or an "ok" with an infinite objective
    (
        "current_weight_1e308",
        ["solve", "--method", "battery_only", "--set", "current_weight=1e308"],
        "current_weight: got 1e+308",
    ),
    (
        "cells_1e18",
        [
            "solve",
            "--method",
            "battery_only",
            "--set",
            "battery_cells_parallel=1000000000000000000",
        ],
        "cells_parallel",
    ),
    (
        "laps_400_digits",
        ["solve", "--method", "battery_only", "--set", "laps=" + "9" * 400],
        "about 1e",
    ),
    (
        "dp_iterations",
        ["solve", "--method", "dp", "--option", "dp.max_iterations=1000000000"],
        "max_iterations",
    ),
    (
        "dp_store_maps_text",
        ["solve", "--method", "dp", "--option", "dp.store_maps='yes'"],
        "store_maps",
    ),
    (
        "mpc_horizon_1e12",
        ["solve", "--method", "mpc", "--option", "mpc.horizon=1000000000000"],
        "mpc: horizon",
    ),
    (
        "ecms_scan_1e9",
        ["solve", "--method", "ecms", "--option", "ecms.scan_shots=1000000000"],
        "scan_shots",
    ),
    (
        "ecms_tolerance_tiny",
        ["solve", "--method", "ecms", "--option", "ecms.tolerance=1e-300"],
        "tolerance",
    ),
    ("aecms_kp_bool", ["solve", "--method", "aecms", "--option", "aecms.kp=true"], "kp"),
    (
        "plot_unknown_format",
        ["solve", "--method", "battery_only", "--plot", "{d}/new/r.xyz"],
        "no figure format",
    ),
    (
        "json_into_proc",
        ["solve", "--method", "battery_only", "--csv", "/proc/x.csv"],
        "--csv: cannot write into '/proc'",
    ),
    (
        "scenario_dev_zero",
        ["solve", "--method", "battery_only", "--scenario", "/dev/zero"],
        "larger than 256 MiB",
    ),
    (
        "vehicle_dev_zero",
        ["solve", "--method", "battery_only", "--set", "vehicle=/dev/zero"],
        "larger than 256 MiB",
    ),
    (
        "deep_nesting",
        [
            "solve",
            "--method",
            "battery_only",
            "--set",
            "soc_batt_initial=" + "[" * 3000 + "]" * 3000,
        ],
        "soc_batt_initial",
    ),
    ("empty_method_list", ["compare", "--methods", ","], "no method name given"),
    (
        "sweep_workers_1e5",
        ["sweep", "--methods", "aecms", "--out", "{d}/w.csv", "--workers", "100000"],
        "valid is 1 to 256",
    ),
    (
        "scenario_name_list",
        ["solve", "--method", "battery_only", "--scenario", "{name_list.toml}"],
        "scenario key 'name'",
    ),
    (
        "scenario_not_utf8",
        ["solve", "--method", "battery_only", "--scenario", "{latin1.toml}"],
        "not a UTF-8 text file",
    ),
]


def _expand(arg: str, d: Path) -> str:
    """{name} -> the file's path; {name.csv:position} -> a scenario on it with that stage kind;
    a route file as --scenario becomes a scenario file around it."""
    import re

    m = re.fullmatch(r"\{([^}:]+\.(?:csv|gpx))(?::(\w+))?\}", arg)
    if m:
        return scenario_file(d, m.group(1), m.group(2) or "time")
    return re.sub(
        r"\{([^}]+)\}", lambda g: str(d) if g.group(1) == "d" else str(d / g.group(1)), arg
    )


@pytest.mark.parametrize("case, argv, message", CASES, ids=[c[0] for c in CASES])
def test_every_bad_input_is_one_line_exit_2_and_nothing_written(case, argv, message, files,
                                                               tmp_path, capsys):  # fmt: skip
    from emsopt.cli import main

    argv = [_expand(a, files) for a in argv]
    out = tmp_path / "out"
    if argv[0] == "solve" and "--plot" not in argv:
        argv += ["--json", str(out / "result.json")]  # must not be made
    before = {p.name: p.read_bytes() for p in files.iterdir() if p.is_file()}
    with pytest.raises(SystemExit) as exc_info:
        raise SystemExit(main(argv))
    assert exc_info.value.code == 2, case
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, (case, err)
    assert lines[0].startswith("emsopt") and ": error: " in lines[0], (case, err)
    assert message in lines[0], (case, lines[0])
    assert "Traceback" not in err and "root:x" not in err
    assert not out.exists(), case  # nothing written
    after = {p.name: p.read_bytes() for p in files.iterdir() if p.is_file()}
    assert {k: after.get(k) for k in before} == before  # nothing overwritten


def test_the_same_inputs_raise_emsopt_errors_through_the_api(files):
    from emsopt.family import parse_seeds
    from emsopt.readers import from_cycle, read_csv, read_gpx

    def raises(fn, match):
        with pytest.raises(EmsoptError, match=match):
            fn()

    raises(lambda: emsopt.load_scenario("car-udds", {"laps": 10**9}).problem(), "laps")
    raises(lambda: emsopt.load_scenario("car-udds", {"kind": "time", "dt_s": 1e-7}).problem(),
           "dt_s")  # fmt: skip
    raises(lambda: from_cycle([0, 1, 2], [0, 1e308, 0]), "speed at index 1")
    raises(lambda: from_cycle([0, 1, 1e300], [0, 5, 0]), "time at index 2")
    for name, match in (("latin1.csv", "UTF-8"), ("binary.csv", "UTF-8"),
                        ("link.csv", "not a header"), ("grade_500.csv", "grade"),
                        ("dwell_1e12.csv", "dwell")):  # fmt: skip
        raises(lambda name=name: read_csv(files / name), match)
    raises(lambda: read_gpx(files / "ele_nan.gpx"), "elevation")
    raises(lambda: read_gpx(files / "lat_148.gpx"), "latitude")
    raises(lambda: parse_seeds("0:1000,5:3000000"), "family seeds")
    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    raises(lambda: emsopt.solve(prob, ["aecms"]), "method name")
    raises(lambda: emsopt.compare(prob, []), "empty list")
    raises(lambda: emsopt.load_scenario("car-udds", {5: 1}), "str keys")
    raises(lambda: emsopt.load_scenario("car-udds", "laps=2"), "dict")
    raises(lambda: from_cycle(["a", "b"], [0, 1]), "list of numbers")
    raises(lambda: from_cycle([0, 1, 2], [0, 1, 0], elevation_m=[0, 1]), "2 elevations")
    raises(lambda: from_cycle([0, 1, 2], [0, 1, 0], grade=[0, 0]), "2 grades")
    raises(lambda: read_csv(None), "file path")
    raises(lambda: read_gpx(None), "file path")
    raises(lambda: emsopt.PowerSplitProblem(stages=prob.stages, powertrain=prob.powertrain,
                                            soc_batt_window=(0.1,)), "soc_batt_window")  # fmt: skip
    raises(lambda: emsopt.readers.smooth_elevation(np.array([0.0, 1e6]), np.zeros(2), 1e-6),
           "smoothing_m")  # fmt: skip
    route = read_csv(files / "bom.csv")  # a byte-order mark is accepted
    assert route.length_m == pytest.approx(10.0)
    with pytest.raises(EmsoptError, match="stages"):  # a route lasting 1e8 s in 1 ms stages
        emsopt.build_stages(from_cycle([0, 1, 2, 1e8], [0, 5, 0, 0]),
                            emsopt.load_scenario("car-udds").problem().powertrain,
                            kind="time", dt=1e-3)  # fmt: skip


def test_user_text_in_figures_is_plain_text(tmp_path, capsys):
    """Matplotlib math syntax in a scenario name ('$x^2$', an unbalanced '$') broke compare
    --out (after the CSV and JSON), solve --plot and --report. Now the figures show it as typed."""
    from emsopt.cli import main

    name = "trip $x^2$ and $5"
    common = ["--scenario", "bus-sort2", "--set", "route.laps=1", "--set", f"name={name}"]
    assert main(["solve", "--method", "battery_only", *common,
                 "--plot", str(tmp_path / "p" / "solve.png")]) == 0  # fmt: skip
    assert main(["compare", "--methods", "battery_only,aecms", *common,
                 "--out", str(tmp_path / "c"), "--report", str(tmp_path / "r.html")]) == 0  # fmt: skip
    assert (tmp_path / "p" / "solve.png").stat().st_size > 1000
    assert (tmp_path / "c" / "comparison.png").stat().st_size > 1000
    html = (tmp_path / "r.html").read_text()
    assert "trip $x^2$ and $5" in html or "trip $x^2$ and $5".replace("$", "&#36;") in html
    capsys.readouterr()


def test_a_reference_that_is_not_feasible_gives_no_improvement():
    """improvement_pct is measured against battery_only_no_regen; where that run is not
    feasible (here: a full SC at the end is required, which battery only never gives), the
    improvement is empty instead of a number against an invalid trajectory."""
    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1, "terminal_sc": "full",
                                              "soc_sc_initial": 0.5}).problem()  # fmt: skip
    ref = emsopt.solve(prob, "battery_only_no_regen")
    assert not ref.feasible
    r = emsopt.solve(prob, "aecms")
    assert r.metrics["improvement_pct"] is None
    ok = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    assert emsopt.solve(ok, "aecms").metrics["improvement_pct"] is not None


@pytest.mark.skipif(sys.platform != "linux", reason="resource limits as on Linux")
@pytest.mark.parametrize("args, message", [
    (["--set", "laps=1000000000"], "route points"),
    (["--set", "kind=time", "--set", "dt_s=1e-7"], "time stages"),
    (["--set", "ds_m=1e-9"], "position stages"),
    (["--option", "dp.grid_points=1000000000000", "--method", "dp"], "DP cells"),
], ids=["laps", "dt_s", "ds_m", "dp_grid_points"])  # fmt: skip
def test_oversized_inputs_fail_fast_under_a_memory_limit(args, message):
    """In a process whose address space is capped at 3 GiB (the interpreter, numpy and numba
    need about 1.5), each oversized input fails at once with the clear error: it never
    allocates what it would need (7.3 GB to 7.3 TiB before the fix)."""
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))\n"
        "from emsopt.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    argv = ["solve", "--method", "battery_only", *args]
    if "--method" in args[2:]:
        argv = ["solve", *args]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                          env=env, timeout=300)  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0] and "MemoryError" not in proc.stderr


def test_a_scenario_key_far_from_any_lists_the_valid_ones():
    with pytest.raises(EmsoptError, match="valid keys: .*soc_batt_initial"):
        emsopt.load_scenario("bus-sort2", {"zzzz_qqqq": 1})


def test_numpy_overflow_is_never_the_only_sign(files):
    """A speed of 1e308 once gave a 0.01 km route with only numpy's overflow warnings: now an
    error, and with warnings turned into errors nothing else overflows on the way."""
    with np.errstate(all="raise"):
        with pytest.raises(EmsoptError, match="speed"):
            emsopt.readers.read_csv(files / "speed_1e308.csv")


def test_a_subnormal_dwell_is_refused_not_a_nan_later():
    """A dwell of 5e-324 s made a 5e-324 s stage, and the relaxation's powers overflowed to NaN
    (dp, convex and nlp failed with "decide() returned nan"). Refused where it is read, and a
    hand-made Stages with such a stage is refused too."""
    from emsopt.readers import from_profile

    with pytest.raises(EmsoptError, match=r"dwell at index 2 is 4.94e-324 s"):
        from_profile([0, 50, 100, 150, 200], [0, 5, 0, 5, 0], dwell_s=[0, 0, 5e-324, 0, 0])
    st = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem().stages
    import dataclasses

    dt = st.dt.copy()
    dt[3] = 1e-9
    with pytest.raises(EmsoptError, match="stages dt: 1e-09 s at stage 3"):
        dataclasses.replace(st, dt=dt)
