"""emsopt.pareto: energy against battery wear at several wear weights, the certified bound at
each weight and the frontier it gives (formulations/ageing.md section 5)."""

import dataclasses
import json
import sys

import numpy as np
import pandas as pd
import pytest

import emsopt
from emsopt.ageing import economic_wear_weight
from emsopt.pareto import Pareto, parse_weights

# five weights from 0 to one where the wear dominates the objective (at 100 times the economic
# weight the wear term is about six times the energy on bus-sort2)
WEIGHTS = ["0", "1x", "3x", "10x", "100x"]
FAST = ["dp", "aecms", "convex", "power_filter"]


def _check_front(front, always_feasible=("dp", "convex")):
    """The bound at each weight below every feasible run's objective at that weight (and the
    baselines' objectives recomputed at every weight), no point below the frontier, and the
    frontier through each bound: F(0) = max over w of LB(w) is LB(0). dp and convex are
    feasible at every weight (aecms, causal, may miss the terminal condition at large weights:
    formulations/ageing.md section 5)."""
    pts = front.points
    must = pts[pts["method"].isin(always_feasible)]
    assert must["feasible"].all(), must[~must["feasible"]]
    pts = pts[pts["feasible"]]
    for w, lb in zip(front.weights, front.bounds_J):
        assert np.isfinite(lb)
        at_w = pts[pts["weight_j_per_pct"] == w]
        assert len(at_w)
        assert np.all(lb <= at_w["objective_J"]), (w, at_w)
        assert list(at_w["objective_J"]) == pytest.approx(
            list(at_w["energy_J"] + w * at_w["battery_wear_pct"]), rel=1e-12)  # fmt: skip
        base = pts[pts["kind"] == "baseline"]
        assert np.all(lb <= base["energy_J"] + w * base["battery_wear_pct"])
    assert front.violations().empty
    assert front.frontier(0.0) == pytest.approx(max(front.bounds_J), rel=1e-12)


# car-udds at 4 s stages (343 instead of 1370): the default run's time; every bundled scenario
# as it is in the slow test below
SHORT = {"bus-sort2": {}, "car-udds": {"discretisation.dt_s": 4.0}}


@pytest.mark.parametrize("scenario", sorted(SHORT))
def test_the_bound_lies_below_every_method_at_every_weight_and_no_point_below_the_frontier(
        scenario):  # fmt: skip
    # dp on 401 points here (its cost grows with the grid's square); the 30 % at the
    # default 1001 points is tested in test_ageing.py
    front = emsopt.pareto(emsopt.load_scenario(scenario, SHORT[scenario]), FAST, WEIGHTS,
                          dp={"grid_points": 401})  # fmt: skip
    assert len(front.weights) == 5
    assert front.weights[-1] == pytest.approx(100 * front.economic_weight)
    _check_front(front)
    dp = front.points[front.points["method"] == "dp"].sort_values("weight_j_per_pct")
    # dp trades energy for wear: its wear at the largest weight well below its wear at 0, for
    # more energy (otherwise the weight would not have been needed)
    assert dp["battery_wear_pct"].iloc[-1] <= 0.8 * dp["battery_wear_pct"].iloc[0]
    assert dp["energy_J"].iloc[-1] > dp["energy_J"].iloc[0]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["bus-sort2", "bus-vecto-urban", "car-udds", "car-wltc"])
def test_every_method_on_every_bundled_scenario_stays_above_the_frontier(scenario):
    methods = ["dp", "dp_receding", "ecms", "aecms", "convex", "mpc", "nlp", "power_filter",
               "power_filter_zero_phase"]  # fmt: skip
    _check_front(emsopt.pareto(scenario, methods, WEIGHTS))


def test_the_frontier_is_the_envelope_of_the_bounds_lines_and_finds_a_point_below_it():
    """F(x) = max_i (LB_i - w_i x), by hand on three lines; a point placed below it is reported,
    a point on a line is not."""
    pts = pd.DataFrame([
        {"method": "a", "kind": "method", "weight_j_per_pct": 0.0, "status": "ok",
         "feasible": True, "energy_J": 10.0, "battery_wear_pct": 3.0, "objective_J": 10.0,
         "gap_pct": 0.0},
        {"method": "b", "kind": "method", "weight_j_per_pct": 1.0, "status": "ok",
         "feasible": True, "energy_J": 11.5, "battery_wear_pct": 1.0, "objective_J": 12.5,
         "gap_pct": 0.0},
    ])  # fmt: skip
    front = Pareto(None, np.array([0.0, 1.0, 2.0]), np.array([10.0, 12.5, 13.0]), pts, 1.0)
    # lines: 10; 12.5 - x; 13 - 2x  ->  F(0) = 13, F(0.5) = 12, F(1) = 11.5, F(2.5) = 10
    assert front.frontier([0.0, 0.5, 1.0, 2.5, 4.0]) == pytest.approx([13, 12, 11.5, 10, 10])
    assert front.violations().empty  # b lies on F at x = 1 (11.5), a above it (10 >= 10)
    pts.loc[1, "energy_J"] = 11.4  # now below F(1) = 11.5
    bad = front.violations()
    assert list(bad["method"]) == ["b"] and bad["below_J"].iloc[0] == pytest.approx(0.1)
    pts.loc[1, "feasible"] = False  # an infeasible run is no policy: not a violation
    assert front.violations().empty


def test_weights_are_read_as_joules_per_percent_or_multiples_of_the_economic_weight():
    battery = emsopt.load_scenario("bus-sort2").problem().battery
    econ = economic_wear_weight(battery)
    assert parse_weights("0, 10x ,2e9", battery) == [0.0, 2e9, pytest.approx(10 * econ)]
    assert parse_weights([5, "1X", 5], battery) == [5.0, pytest.approx(econ)]
    for bad in (["-1"], ["1y"], [float("nan")], ["inf"], [True], [], ["1e16"]):
        with pytest.raises(emsopt.InvalidParameterError, match="weights"):
            parse_weights(bad, battery)
    with pytest.raises(emsopt.InvalidParameterError, match="at most 50"):
        parse_weights(range(51), battery)


def test_bad_arguments_are_refused_before_anything_runs():
    problem = emsopt.load_scenario("bus-sort2").problem()
    with pytest.raises(emsopt.UnknownNameError):
        emsopt.pareto(problem, ["dp", "nope"])
    with pytest.raises(emsopt.InvalidParameterError, match="both the methods and the baselines"):
        emsopt.pareto(problem, ["moving_average"])
    with pytest.raises(emsopt.InvalidParameterError, match="unknown option 'foo'"):
        emsopt.pareto(problem, ["dp"], dp={"foo": 1})
    with pytest.raises(emsopt.InvalidParameterError, match="list of method names"):
        emsopt.pareto(problem, "dp")
    with pytest.raises(emsopt.InvalidParameterError, match="no method"):
        emsopt.pareto(problem, [], baselines=())
    for bad in (1, -3, 0.5):
        with pytest.raises(emsopt.InvalidParameterError, match="grid_points"):
            emsopt.pareto(problem, ["dp"], grid_points=bad)


def test_the_grid_bound_raises_the_frontier_and_keeps_it_below_every_point():
    """With the grid bound (formulations/convex.md 6a) LB(w) is at least the convex one at
    every weight, far above it where the wear weighs (its nonconvexity), and still no point
    lies below the frontier."""
    scenario = emsopt.load_scenario("bus-sort2")
    weights = ["10x"]  # (at w = 0 the grid bound's three passes alone take about 25 s)
    plain = emsopt.pareto(scenario, ["dp", "convex"], weights, dp={"grid_points": 401},
                          baselines=("battery_only",))  # fmt: skip
    grid = emsopt.pareto(scenario, ["dp", "convex"], weights, dp={"grid_points": 401},
                         baselines=("battery_only",), grid_points=401)  # fmt: skip
    assert np.all(grid.bounds_J >= plain.bounds_J)
    # at 10 times the economic weight dp is 6.8 % above the convex bound, under 1 % above this
    dp = grid.points[(grid.points["method"] == "dp")].sort_values("weight_j_per_pct")
    gap = (dp["objective_J"].iloc[-1] - grid.bounds_J[-1]) / grid.bounds_J[-1]
    assert gap < 0.01 < (dp["objective_J"].iloc[-1] - plain.bounds_J[-1]) / plain.bounds_J[-1]
    _check_front(grid)


def test_the_problems_own_weight_is_ignored_and_the_baselines_run_once(monkeypatch):
    """pareto sets the weight itself: a problem with a wear weight gives the same points as one
    without; each baseline runs once whatever the number of weights."""
    scenario = emsopt.load_scenario("car-udds", SHORT["car-udds"])
    calls = []
    real = emsopt.solve

    def counting(problem, method, **kw):
        calls.append((method, problem.wear_weight_j_per_pct))
        return real(problem, method, **kw)

    monkeypatch.setattr(sys.modules["emsopt.solve"], "solve", counting)
    worn = scenario.with_overrides({"wear_weight_j_per_pct": 5e9}).problem()
    a = emsopt.pareto(worn, ["convex"], ["0", "10x"], baselines=("battery_only",))
    assert [c for c in calls if c[0] == "battery_only"] == [("battery_only", 0.0)]
    assert sorted(w for m, w in calls if m == "convex") == [
        0.0,
        pytest.approx(10 * a.economic_weight),
    ]
    b = emsopt.pareto(dataclasses.replace(worn, wear_weight_j_per_pct=0.0), ["convex"],
                      ["0", "10x"], baselines=("battery_only",))  # fmt: skip
    assert np.allclose(a.points["objective_J"], b.points["objective_J"], rtol=1e-9)
    assert a.problem.wear_weight_j_per_pct == 0.0
    # every run's Result is kept; the relaxation alone gives a bound no higher than the joint's
    w10 = a.weights[1]
    assert a.results[("convex", w10)].objective_J == pytest.approx(
        a.points["objective_J"].iloc[1], rel=1e-12)  # fmt: skip
    assert ("battery_only", None) in a.results
    assert list(a.points["weight_x_economic"].iloc[:2]) == pytest.approx([0.0, 10.0])
    plain = emsopt.pareto(worn, ["convex"], ["0", "10x"], baselines=(), joint_bound=False)
    assert np.all(plain.bounds_J <= a.bounds_J * (1 + 1e-9))
    assert plain.violations().empty


def test_figure_report_and_cli(tmp_path, capsys):
    """The figure shades the certified region and draws every front and baseline; the report
    holds the section; the CLI writes its files, prints the table and refuses bad weights in one
    line."""
    import matplotlib

    matplotlib.use("Agg")
    from emsopt.cli import main
    from emsopt.figures import caption

    front = emsopt.pareto(emsopt.load_scenario("car-udds", SHORT["car-udds"]), ["convex"],
                          ["0", "30x"], joint_bound=False)  # fmt: skip
    fig = front.plot()
    gids = [a.get_gid() for a in fig.axes[0].get_children()]
    assert "certified-region" in gids and "frontier" in gids and "method-front" in gids
    assert gids.count("baseline-point") + gids.count("baseline-off-axis") == 3
    assert "no policy" in caption(fig)
    html = front.report(tmp_path / "p.html")
    text = open(html, encoding="utf-8").read()
    assert 'id="pareto"' in text and 'id="pareto-table"' in text and "data:image/png" in text
    comp = emsopt.compare(front.problem, ["battery_only", "convex"])
    text = open(comp.report(tmp_path / "c.html", pareto=front), encoding="utf-8").read()
    assert 'id="pareto"' in text and 'id="results"' in text

    out = tmp_path / "cli"
    rc = main(["pareto", "--scenario", "car-udds", "--set", "discretisation.dt_s=4",
               "--plain-bound", "--methods", "convex", "--weights", "0,30x",
               "--baselines", "battery_only", "--csv", str(out / "p.csv"), "--plot",
               str(out / "p.png"), "--report", str(out / "p.html")])  # fmt: skip
    printed = capsys.readouterr().out
    assert rc == 0 and "bound LB(w)" in printed and "economic weight" in printed
    table = pd.read_csv(out / "p.csv")
    assert list(table["method"]) == ["convex", "convex", "battery_only"]
    assert np.all(table["bound_J"].iloc[:2] <= table["objective_J"].iloc[:2])
    assert (out / "p.png").stat().st_size > 0 and (out / "p.html").stat().st_size > 0
    rc = main(["pareto", "--scenario", "car-udds", "--weights", "0,-3"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "weights[1]='-3'" in err
    json.dumps(front.bounds().to_dict())  # plain numbers, no objects
