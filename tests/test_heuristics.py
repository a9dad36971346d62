"""The thesis heuristics (moving_average, power_filter): their arithmetic by hand, what they must
show on the bundled bus scenarios, the discharge-ahead rule on a descent, and their errors."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt
from emsopt.errors import InvalidParameterError, UnknownNameError
from emsopt.methods.moving_average import moving_average_demand, sc_correction
from emsopt.methods.power_filter import low_pass, zero_phase
from emsopt.physics import sc_bus_power_limits, sc_bus_request, sc_internal_power
from emsopt.readers import from_profile
from emsopt.stages import build_stages

_cache = {}


def results(scenario):
    """battery_only_no_regen, battery_only and the heuristics with their defaults."""
    if scenario not in _cache:
        prob = emsopt.load_scenario(scenario).problem()
        names = ["battery_only_no_regen", "battery_only", "moving_average", "power_filter",
                 "power_filter_zero_phase"]  # fmt: skip
        _cache[scenario] = prob, {m: emsopt.solve(prob, m) for m in names}
    return _cache[scenario]


# --- arithmetic by hand -------------------------------------------------------------------------
def test_moving_average_is_time_weighted_inside_parts_and_reaches_back_at_a_part_end():
    p = np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0])
    dt = np.array([1.0, 1.0, 2.0, 1.0, 1.0, 1.0, 1.0])
    got = moving_average_demand(p, dt, battery_horizon=2, route_horizon=4)
    # part [0, 4): windows [0,2) [1,3) [2,4) and, at the part's end, [2,4) again
    # part [4, 7): windows [4,6) [5,7) and [5,7)
    want = [
        (10 + 20) / 2, (20 + 60) / 3, (60 + 40) / 3, (60 + 40) / 3,
        (50 + 60) / 2, (60 + 70) / 2, (60 + 70) / 2,
    ]  # fmt: skip
    assert np.allclose(got, want, rtol=1e-15)
    # a horizon longer than the route is the whole route's time-weighted mean
    whole = moving_average_demand(p, dt, 1000, 1000)
    assert np.allclose(whole, (p * dt).sum() / dt.sum())


def test_sc_correction_by_hand():
    dt = np.full(5, 2.0)
    e_min, e_max, c, r_sc = 100.0, 1000.0, 10.0, 0.0
    # the SC idle: the correction charges the missing energy over the horizon's 10 s
    idle = np.zeros(5)
    got = sc_correction(0, 400.0, idle, dt, 5, 900.0, True, c, r_sc, e_min, e_max)
    assert got == pytest.approx((900.0 - 400.0) / 10.0, rel=1e-12)
    # a horizon of 2 stages: 4 s
    got = sc_correction(0, 400.0, idle, dt, 2, 900.0, True, c, r_sc, e_min, e_max)
    assert got == pytest.approx(500.0 / 4.0, rel=1e-12)
    # charging 100 W (lossless, r_sc = 0) from 900 J: full after stage 0, 400 J over by the end
    charge = np.full(5, -100.0)
    got = sc_correction(0, 900.0, charge, dt, 5, 900.0, True, c, r_sc, e_min, e_max)
    assert got == pytest.approx(min((1000.0 - (900.0 + 200.0 * (j + 1))) / (2.0 * (j + 1))
                                    for j in range(5)), rel=1e-12)  # fmt: skip
    # without discharge_ahead only this stage's overflow counts: (1000 - 1100) / 2
    got = sc_correction(0, 900.0, charge, dt, 5, 900.0, False, c, r_sc, e_min, e_max)
    assert got == pytest.approx(-50.0, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(frac=hs.floats(0.0, 1.0), soc=hs.floats(0.26, 1.0))
def test_sc_bus_request_inverts_sc_internal_power(sort2_problem, frac, soc):
    sc = sort2_problem.supercapacitor
    args = sort2_problem.powertrain.converter.kernel_args()
    e = sc.energy(soc)
    lo, hi = sc_bus_power_limits(e, 2.0, sc.capacitance_f, sc.esr_ohm, sc.energy_min_j,
                                 sc.energy_upper_j, sc.max_current_a, *args)  # fmt: skip
    u = lo + frac * (hi - lo)
    p_int = sc_internal_power(u, e, sc.capacitance_f, sc.esr_ohm, args[0], args[1])
    back = sc_bus_request(p_int, e, sc.capacitance_f, sc.esr_ohm, args[0], args[1])
    assert back == pytest.approx(u, rel=1e-9, abs=1e-6)


def test_causal_filter_ignores_the_future_and_zero_phase_does_not():
    rng = np.random.default_rng(1)
    p = rng.normal(0, 5e4, 200)
    dt = rng.uniform(0.5, 3.0, 200)
    q = p.copy()
    q[120:] += 1e5
    assert np.array_equal(low_pass(p, dt, 30.0, 0.0)[:120], low_pass(q, dt, 30.0, 0.0)[:120])
    assert not np.allclose(zero_phase(p, dt, 30.0)[:120], zero_phase(q, dt, 30.0)[:120])
    # backward Euler by hand: y0 = 0 + 1/(30 + 1) (p0 - 0)
    y = low_pass([31.0, 31.0], [1.0, 1.0], 30.0, 0.0)
    assert y[0] == pytest.approx(1.0) and y[1] == pytest.approx(1.0 + 30.0 / 31.0)


# --- what the issue asks to show on bundled scenarios -------------------------------------------
@pytest.mark.parametrize("scenario", ["bus-sort2", "bus-vecto-urban"])
def test_heuristics_lower_the_peak_keep_the_sc_window_and_end_at_target(scenario):
    prob, res = results(scenario)
    ref = res["battery_only"].metrics
    no_regen = res["battery_only_no_regen"].metrics
    sc = prob.supercapacitor
    # the least peak reduction each method must reach (measured: 5.5/4.4, 2.5/2.0, 3.9/3.7)
    least = {
        "bus-sort2": {"moving_average": 5.0, "power_filter": 2.0, "power_filter_zero_phase": 3.0},
        "bus-vecto-urban": {
            "moving_average": 3.0, "power_filter": 1.5, "power_filter_zero_phase": 3.0,
        },
    }[scenario]  # fmt: skip
    for name, ratio in least.items():
        r = res[name]
        m = r.metrics
        assert m["status"] == "ok", (name, m["status"])
        assert ref["c_rate_max"] / m["c_rate_max"] >= ratio, (name, m["c_rate_max"])
        assert m["soc_batt_delta"] < no_regen["soc_batt_delta"]
        assert m["improvement_pct"] > 0
        tol = 1e-9 * sc.energy_max_j
        assert r.e_sc.min() >= sc.energy_min_j - tol and r.e_sc.max() <= sc.energy_upper_j + tol
        assert r.e_sc[-1] >= prob.e_sc_terminal_min - 1e-6 * sc.energy_max_j
        assert m["ledger_residual"] < 1e-9


def test_moving_average_ends_at_its_target_when_the_sc_starts_low():
    base = emsopt.load_scenario("bus-sort2").problem()
    prob = emsopt.PowerSplitProblem(base.stages, base.powertrain, 0.8, 0.5, terminal_sc="full")
    r = emsopt.solve(prob, "moving_average")
    assert r.status == "ok"
    assert r.e_sc[-1] == pytest.approx(prob.supercapacitor.energy_upper_j, rel=1e-6)


def test_moving_average_discharges_ahead_of_a_descent():
    """A descent whose regeneration the battery cannot take (charge current 20 A) with the SC
    full: the rule discharges the SC before the descent, so less goes to the friction brakes."""
    ps = emsopt.load_parameter_set("bus").copy_with({"battery.Maximum charge current [A]": 20.0})
    pt = ps.to_powertrain()
    route = from_profile([0, 200, 1000, 2200, 2600, 2800], [0, 13.9, 13.9, 13.9, 13.9, 0],
                         elevation_m=[0, 0, 0, -60, -60, -60], name="descent")  # fmt: skip
    st = build_stages(route, pt)
    prob = emsopt.PowerSplitProblem(st, pt, soc_batt_initial=0.8, soc_sc_initial=1.0)
    top = np.searchsorted(st.s, 1000.0)
    for horizon in (1, 110):
        on = emsopt.solve(prob, "moving_average", battery_horizon=horizon)
        off = emsopt.solve(prob, "moving_average", battery_horizon=horizon, discharge_ahead=False)
        assert on.status == "ok" and off.status == "ok"
        assert on.metrics["friction_brake_J"] < 0.8 * off.metrics["friction_brake_J"]
        if horizon == 1:  # no averaging: only the rule empties the SC before the descent
            assert off.e_sc[top] == pytest.approx(prob.supercapacitor.energy_upper_j)
            assert on.e_sc[top] < off.e_sc[top] - 0.2 * prob.supercapacitor.energy_max_j


def test_presets_and_explicit_horizons():
    prob, _ = results("bus-sort2")
    a = emsopt.solve(prob, "moving_average", preset="thesis-3")
    b = emsopt.solve(prob, "moving_average", battery_horizon=50, recharge_horizon=20,
                     route_horizon=100)  # fmt: skip
    assert np.array_equal(a["P_cv"], b["P_cv"])
    c = emsopt.solve(prob, "moving_average", preset="thesis-3", battery_horizon=110)
    assert not np.array_equal(a["P_cv"], c["P_cv"])
    # a horizon longer than the route is clipped to it
    long = emsopt.solve(prob, "moving_average", battery_horizon=10**6, recharge_horizon=10**6,
                        route_horizon=10**6)  # fmt: skip
    n = prob.n
    exact = emsopt.solve(prob, "moving_average", battery_horizon=n, recharge_horizon=n,
                         route_horizon=n)  # fmt: skip
    assert np.array_equal(long["P_cv"], exact["P_cv"])
    assert long.decision_times_s is not None and long.metrics["decision_time_max_s"] > 0


# --- errors -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "method, options, error, match",
    [
        ("moving_average", {"battery_horizon": 0}, InvalidParameterError, "battery_horizon=0"),
        ("moving_average", {"recharge_horizon": -5}, InvalidParameterError, "recharge_horizon"),
        ("moving_average", {"route_horizon": 2.5}, InvalidParameterError, "route_horizon"),
        ("moving_average", {"battery_horizon": True}, InvalidParameterError, "battery_horizon"),
        ("moving_average", {"sc_target_soc": 0.1}, InvalidParameterError, "outside the SC window"),
        ("moving_average", {"sc_target_soc": 1.2}, InvalidParameterError, "0.25..1.0"),
        ("moving_average", {"preset": "thesis-9"}, UnknownNameError, "thesis-1"),
        ("moving_average", {"horizon": 10}, InvalidParameterError, "unknown option 'horizon'"),
        ("power_filter", {"tau_s": 0.0}, InvalidParameterError, "tau_s"),
        ("power_filter", {"soc_tau_s": -1.0}, InvalidParameterError, "soc_tau_s"),
        ("power_filter", {"kinetic_reserve": -0.5}, InvalidParameterError, "kinetic_reserve"),
        ("power_filter_zero_phase", {"sc_target_soc": 0.0}, InvalidParameterError, "SC window"),
        ("power_filter", {"trip_end_stages": -1}, InvalidParameterError, "trip_end_stages"),
    ],
)
def test_bad_options_raise(sort2_problem, method, options, error, match):
    with pytest.raises(error, match=match):
        emsopt.solve(sort2_problem, method, **options)


# --- thesis-style tables ------------------------------------------------------------------------
def test_sweep_of_initial_soc_gives_the_thesis_rows():
    sc = emsopt.load_scenario("bus-sort2")
    sweep = emsopt.compare_sweep(sc, "soc_batt_initial", [1.0, 0.6],
                                 ["battery_only_no_regen", "moving_average"])  # fmt: skip
    df = sweep.thesis_table()
    assert list(df.columns) == [1.0, 0.6]
    init = df.loc[("moving_average", "Initial battery SoC [%]")]
    assert list(init) == pytest.approx([100.0, 60.0])
    ref = df.loc[("battery_only_no_regen", "Improvement [%]")]
    assert list(ref) == pytest.approx([0.0, 0.0], abs=1e-12)
    for v, comp in zip(sweep.values, sweep.comparisons):
        m = comp["moving_average"].metrics
        assert df.loc[("moving_average", "Maximal C-rate [1/h]"), v] == m["c_rate_max"]
        assert df.loc[("moving_average", "Final battery SoC [%]"), v] == pytest.approx(
            m["soc_batt_final"] * 100
        )
    assert len(sweep.table) == 4
    text = sweep.format_thesis()
    assert "Maximal computing time per stage [s]" in text and "sweep of soc_batt_initial" in text


def test_sweep_of_a_method_option_runs_the_other_methods_once():
    sc = emsopt.load_scenario("bus-sort2")
    sweep = emsopt.compare_sweep(sc, "moving_average.battery_horizon", [50, 110],
                                 ["battery_only", "moving_average"])  # fmt: skip
    first, second = sweep.comparisons
    assert first["battery_only"] is second["battery_only"]
    assert first["moving_average"].options["battery_horizon"] == 50
    assert second["moving_average"].options["battery_horizon"] == 110
    with pytest.raises(InvalidParameterError, match="unknown option 'nope'"):
        emsopt.compare_sweep(sc, "moving_average.nope", [1], ["moving_average"])
    with pytest.raises(InvalidParameterError, match="not among the methods compared"):
        emsopt.compare_sweep(sc, "moving_average.battery_horizon", [1], ["battery_only"])
    with pytest.raises(InvalidParameterError, match="unknown scenario key 'colour'"):
        emsopt.compare_sweep(sc, "colour", [1], ["battery_only"])


@pytest.mark.parametrize("remainder_s", [1e-3, 0.25])
def test_a_short_last_stage_still_meets_the_terminal_condition(remainder_s):
    """car-udds in 1 s time stages, its timeline ending a fraction of a second past a whole
    second: the last stage is that fraction (issue 12). The trip's end is counted in the
    route's typical stage duration, so the policies that refill at the end meet the terminal
    condition in the stages before it, and no sub-second refill at the converter's limit makes
    the C-rate's peak (at most 1 % above the peak with a whole last stage; before the fix a
    1 ms last stage raised it from 1.02 to 1.64 C and missed the terminal energy by 23 kJ)."""
    from emsopt.methods._heuristic import trip_end
    from emsopt.problem import PowerSplitProblem
    from emsopt.stages import build_stages

    base = emsopt.load_scenario("car-udds")
    t, _, v = base.route().timeline()
    peaks = {}
    for extra in (0.0, remainder_s):
        tt = t.copy()
        tt[-1] += extra
        route = emsopt.from_cycle(tt, v)
        pt = base.problem().powertrain
        st = build_stages(route, pt, kind="time", dt=1.0)
        assert st.dt[-1] == pytest.approx(extra if extra else 1.0, rel=1e-6)
        prob = PowerSplitProblem(stages=st, powertrain=pt, soc_batt_initial=0.8,
                                 soc_sc_initial=1.0, terminal_sc="sustain", route=route)  # fmt: skip
        start, t_rem = trip_end(st.dt, 1)
        assert start == (st.n - 2 if extra else st.n - 1) and t_rem[start] >= 1.0 - 1e-9
        for m in ("aecms", "power_filter", "power_filter_zero_phase", "moving_average"):
            r = emsopt.solve(prob, m)
            assert r.status == "ok", (m, extra, r.status, r.e_sc[-1], prob.e_sc_terminal_min)
            peaks.setdefault(m, []).append(r.metrics["c_rate_max"])
    for m, (whole, short) in peaks.items():
        assert short <= whole * 1.01, m
