"""The convex relaxation: its losses never exceed the plant's, its bound holds for every method
on every bundled scenario, its plan, and its errors."""

import numpy as np
import pytest
from conftest import unreachable_full_sc_problem
from hypothesis import given, settings
from hypothesis import strategies as st

import emsopt
from emsopt.errors import InfeasibleProblemError, InvalidParameterError
from emsopt.methods import method_names
from emsopt.methods.convex import _piece_value, battery_kappa, converter_majorant, lower_bound
from emsopt.physics import converter_bus_power


@pytest.mark.parametrize("name", ["bus", "car"])
def test_relaxed_losses_never_exceed_the_plants(name):
    pt = emsopt.load_parameter_set(name).to_powertrain()
    bat, sc, conv = pt.battery, pt.supercapacitor, pt.converter
    # battery: the relaxation's least chemical power for P_B is never above the plant's
    kappa, voc_max = battery_kappa(bat, bat.soc_min, bat.soc_max)
    for soc in np.linspace(bat.soc_min, bat.soc_max, 181):
        voc, r = float(bat.ocv(soc)), float(bat.resistance(soc))
        i = np.linspace(
            -bat.max_charge_current_a, min(bat.max_discharge_current_a, voc / (2 * r)), 301
        )
        p_b = voc * i - r * i**2
        p_chem = voc * i
        relaxed = (1.0 - np.sqrt(1.0 - 4.0 * kappa * p_b)) / (2.0 * kappa)
        assert np.all(relaxed <= p_chem + 1e-9 * np.abs(p_chem) + 1e-9), soc
        assert np.all(p_chem >= -voc_max * bat.max_charge_current_a)
        assert np.all((p_chem / voc_max) ** 2 <= i**2 * (1 + 1e-12) + 1e-12)  # the c_I term
    # SC: the relaxed terminal power is the plant's (exact in energy coordinates)
    for e in np.linspace(sc.energy_min_j, sc.energy_upper_j, 51):
        v = np.sqrt(2 * e / sc.capacitance_f)
        i_sc = np.linspace(-sc.max_current_a, sc.max_current_a, 201)
        p_int = v * i_sc
        plant = v * i_sc - sc.esr_ohm * i_sc**2
        relaxed = p_int - sc.esr_ohm * sc.capacitance_f * p_int**2 / (2 * e)
        np.testing.assert_allclose(relaxed, plant, rtol=1e-12, atol=1e-6)
        assert np.all(p_int**2 <= 2 * sc.max_current_a**2 * e / sc.capacitance_f * (1 + 1e-12))
    # converter: the concave majorant is never below the map (so its loss is never above)
    pieces, lo, hi, margin, deficit = converter_majorant(conv)
    x = np.linspace(lo, hi, 200_001)
    p_bp, eta, _ = conv.kernel_args()
    g = np.array([converter_bus_power(v, p_bp, eta) for v in x])
    g_hat = np.min([_piece_value(pc, x) for pc in pieces], axis=0)
    assert np.all(g_hat >= g - 1e-9)
    assert len(pieces) <= 8 and deficit < 0.01 * conv.rated_power_w


_bounds = {}


def bound_and_results(scenario):
    if scenario not in _bounds:
        prob = emsopt.load_scenario(scenario).problem()
        fast = {
            "dp": {"grid_points": 201},
            "dp_receding": {"horizon": 10, "grid_points": 101},
            "mpc": {"horizon": 20},
        }
        names = [m for m in method_names()]
        comp = emsopt.compare(prob, names, **fast)
        _bounds[scenario] = prob, comp
    return _bounds[scenario]


# the two car scenarios (46 s and 41 s of the default run on the 2-core EPYC of 2026-12-21)
# run with the slow tests; the seeded family checks the same claim on 20 problems by default
SLOW_SCENARIOS = ("car-wltc", "car-udds")


@pytest.mark.parametrize("scenario", [
    pytest.param(s, marks=pytest.mark.slow) if s in SLOW_SCENARIOS else s
    for s in emsopt.bundled_scenarios(long=False)
])  # fmt: skip
def test_the_bound_holds_for_every_feasible_method(scenario):
    prob, comp = bound_and_results(scenario)
    lb = comp["convex"].lower_bound_J
    assert lb is not None and lb > 0
    for r in comp.results:
        if r.feasible:
            assert r.objective_J >= lb * (1 - 1e-6), (r.method, r.objective_J, lb)
            assert r.gap_pct is not None and r.gap_pct >= -1e-4
        if r.method != "convex":
            assert r.lower_bound_J is None
    assert comp["convex"].feasible  # the relaxation's plan, tracked in the plant
    assert comp["convex"].info["status"] == "optimal"  # full accuracy: the 1e-8 deduction


def test_convex_plan_and_dp_against_the_bound_on_vecto():
    prob, comp = bound_and_results("bus-vecto-urban")
    cv = comp["convex"]
    assert cv.status == "ok" and cv.gap_pct <= 0.5
    slack = cv.info["slack"]
    assert set(slack) >= {"sc_W", "converter_W", "battery_W"}
    assert cv.info["status"] == "optimal"
    # the first pass's plan is a feasible trajectory, so its objective is above the bound
    assert cv.info["upper_bound_J"] >= cv.lower_bound_J
    assert 0.0 < cv.info["soc_band_width_max"] < 0.08
    assert comp["dp"].gap_pct < 0.5  # 201 points; see BENCHMARKS.md for 1001


def test_an_infeasible_relaxation_proves_the_problem_infeasible():
    prob = unreachable_full_sc_problem()
    with pytest.raises(InfeasibleProblemError, match="CLARABEL.*itself has no feasible"):
        emsopt.solve(prob, "convex")


def test_unknown_solver():
    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    with pytest.raises(InvalidParameterError, match="not installed"):
        emsopt.solve(prob, "convex", solver="NOPE")


@pytest.mark.parametrize("scenario", [
    pytest.param(s, marks=pytest.mark.slow) if s in SLOW_SCENARIOS else s
    for s in emsopt.bundled_scenarios(long=False)
])  # fmt: skip
def test_the_energy_aware_battery_bound_holds_along_every_trajectory(scenario):
    """Along every method's simulated trajectory: z_k (chemical energy drawn so far) is at least
    z_min, and R / Voc^2 at the actual SoC is at least 1 / t(z_k), t the majorant's lines."""
    from emsopt.methods.convex import battery_energy_majorant

    prob, comp = bound_and_results(scenario)
    bat = prob.battery
    a, b, z_min = battery_energy_majorant(bat, prob.soc_batt_initial)
    for r in comp.results:
        z = np.concatenate(([0.0], np.cumsum(r["P_chem"] * prob.stages.dt)))
        assert np.all(z >= z_min - 1e-9 * abs(z).max() - 1e-6), r.method
        soc = r.soc[:-1]
        kappa = bat.resistance(soc) / bat.ocv(soc) ** 2
        t = np.min(a[:, None] * z[:-1][None, :] + b[:, None], axis=0)
        assert np.all(kappa * t >= 1 - 1e-12), r.method


def test_analytic_converter_pieces_only_where_their_inverse_form_is_equivalent():
    """A map whose charge piece's inverse sigma P^2 + b P stops rising inside the range (here
    at 101 kW of a 200 kW rating, where the line 0.9 - 4.4e-6 P would take it) must not use
    that piece; the majorant still holds."""
    from emsopt.converter import Converter

    conv = Converter(power_breakpoints_w=[0, 9e4, 2e5], efficiency=[0.9, 0.5, 0.5],
                     rated_power_w=2e5)  # fmt: skip
    pieces, lo, hi, _, _ = converter_majorant(conv)
    for kind, b, sigma in pieces:
        if kind == "chg":
            assert conv.rated_power_w < b / (2 * sigma)
    x = np.linspace(lo, hi, 40_001)
    p_bp, eta, _ = conv.kernel_args()
    g = np.array([converter_bus_power(v, p_bp, eta) for v in x])
    g_hat = np.min([_piece_value(pc, x) for pc in pieces], axis=0)
    assert np.all(g_hat >= g - 1e-9)


@pytest.mark.parametrize("scenario", ["bus-vecto-urban", "car-udds"])
def test_the_joint_envelope_lies_below_the_battery_cost_through_the_converter(scenario):
    """On a sample 19x denser than the envelope's, at the least R / Voc^2 of each stage's SoC
    band: every line lies below the least chemical power the battery needs for that P_sc."""
    from emsopt.methods.convex import joint_envelope, plan_upper_bound, soc_band
    from emsopt.physics import converter_bus_power, converter_sc_power

    prob = emsopt.load_scenario(scenario).problem()
    j_ub = plan_upper_bound(prob)
    rows, a, b = joint_envelope(prob, upper_bound_J=j_ub)
    s_lo, s_hi = soc_band(prob, j_ub)
    bat = prob.battery
    p_bp, eta, rated = prob.powertrain.converter.kernel_args()
    lo, hi = converter_sc_power(-rated, p_bp, eta), converter_sc_power(rated, p_bp, eta)
    x = np.linspace(lo, hi, 30011)  # other points than the envelope's own samples
    g = np.array([converter_bus_power(v, p_bp, eta) for v in x])
    socs = np.linspace(bat.soc_min, bat.soc_max, 201)
    i_c = bat.max_charge_current_a
    floor = np.min(-i_c * bat.ocv(socs) - bat.resistance(socs) * i_c**2)
    for k in range(0, prob.n, max(1, prob.n // 60)):
        band = np.linspace(s_lo[k], s_hi[k], 41)
        kappa = float(np.min(bat.resistance(band) / bat.ocv(band) ** 2))
        p_b = np.maximum(prob.stages.P_D[k] - g, floor)
        d = 1.0 - 4.0 * kappa * p_b
        ok = d >= 0
        chem = 2.0 * p_b[ok] / (1.0 + np.sqrt(d[ok]))  # the least chemical power for P_B
        sel = rows == k
        env = np.max(a[sel][:, None] * x[None, ok] + b[sel][:, None], axis=0)
        assert np.all(env <= chem + 1e-6), (k, float(np.max(env - chem)))


# car-wltc (30 s: its methods' comparison) with the slow tests; car-udds stays in the default run
@pytest.mark.parametrize("scenario", [
    pytest.param(s, marks=pytest.mark.slow) if s == "car-wltc" else s
    for s in emsopt.bundled_scenarios(long=False)
])  # fmt: skip
def test_every_trajectory_lies_in_its_soc_band_and_above_the_joint_envelope(scenario):
    """soc_band(problem, J) must contain every feasible trajectory whose objective is at most J:
    each method's own trajectory in the band of its own objective, every one in the band
    without an upper bound; and along every trajectory no worse than the first pass's plan,
    P_chem >= the joint envelope's lines at the simulated P_sc."""
    from emsopt.methods.convex import joint_envelope, plan_upper_bound, soc_band

    prob, comp = bound_and_results(scenario)
    wide = soc_band(prob)
    j_ub = plan_upper_bound(prob)
    rows, a, b = joint_envelope(prob, upper_bound_J=j_ub)
    rows_i, a_i, b_i = joint_envelope(prob, upper_bound_J=j_ub, coordinate="internal")
    checked = 0
    for r in comp.results:
        if not r.feasible:
            continue
        soc = r.soc[:-1]
        for s_lo, s_hi in (soc_band(prob, r.objective_J), wide):
            assert np.all(soc >= s_lo - 1e-12) and np.all(soc <= s_hi + 1e-12), r.method
        if r.objective_J <= j_ub:
            env = a * r["P_sc"][rows] + b
            assert np.all(env <= r["P_chem"][rows] + 1e-6), r.method
            env = a_i * r["P_sc_int"][rows_i] + b_i  # the same in the SC internal power (2b')
            assert np.all(env <= r["P_chem"][rows_i] + 1e-6), r.method
            checked += 1
    assert checked >= 2  # at least dp and the convex plan


@pytest.mark.parametrize("scenario", ["bus-vecto-urban", "car-udds"])
def test_the_internal_power_envelope_lies_below_the_cost_at_every_sc_energy(scenario):
    """2b': on a dense grid of SC internal power and SC energy over the whole window (other
    points than the envelope's samples), at the least R / Voc^2 of each stage's SoC band, every
    line lies below the least chemical power the battery needs for the P_sc that P_int gives
    at that energy (P_sc = P_int - R C P_int^2 / 2E)."""
    from emsopt.methods.convex import joint_envelope, plan_upper_bound, soc_band
    from emsopt.physics import converter_bus_power, converter_sc_power

    prob = emsopt.load_scenario(scenario).problem()
    sc, bat = prob.supercapacitor, prob.battery
    j_ub = plan_upper_bound(prob)
    rows, a, b = joint_envelope(prob, upper_bound_J=j_ub, coordinate="internal")
    with pytest.raises(ValueError, match="coordinate"):
        joint_envelope(prob, coordinate="bus")
    s_lo, s_hi = soc_band(prob, j_ub)
    p_bp, eta, rated = prob.powertrain.converter.kernel_args()
    lo, hi = converter_sc_power(-rated, p_bp, eta), converter_sc_power(rated, p_bp, eta)
    rc = sc.esr_ohm * sc.capacitance_f
    socs = np.linspace(bat.soc_min, bat.soc_max, 201)
    i_c = bat.max_charge_current_a
    floor = np.min(-i_c * bat.ocv(socs) - bat.resistance(socs) * i_c**2)
    checked = 0
    for e in np.linspace(sc.energy_min_j, sc.energy_upper_j, 7):
        p_int = np.linspace(-2.0 * e / rc, e / rc, 9001)
        p_sc = p_int - rc * p_int**2 / (2.0 * e)
        inside = (p_sc >= lo) & (p_sc <= hi)
        p_int, p_sc = p_int[inside], p_sc[inside]
        g = np.array([converter_bus_power(v, p_bp, eta) for v in p_sc])
        for k in range(0, prob.n, max(1, prob.n // 25)):
            band = np.linspace(s_lo[k], s_hi[k], 41)
            kappa = float(np.min(bat.resistance(band) / bat.ocv(band) ** 2))
            p_b = np.maximum(prob.stages.P_D[k] - g, floor)
            d = 1.0 - 4.0 * kappa * p_b
            ok = d >= 0
            chem = 2.0 * p_b[ok] / (1.0 + np.sqrt(d[ok]))
            sel = rows == k
            env = np.max(a[sel][:, None] * p_int[None, ok] + b[sel][:, None], axis=0)
            assert np.all(env <= chem + 1e-6), (e, k, float(np.max(env - chem)))
            checked += 1
    assert checked > 100


def test_the_internal_power_envelope_charges_time_sharing_through_a_poor_low_power_converter(
    monkeypatch,
):
    """Family seed 86 (a car whose converter runs 85 % at 0 and 97 % at 10 kW): without 2b' the
    relaxation runs the SC at a low mean power, paying the hull's chord for the converter and
    the SC's loss at that mean, where a plant trajectory must switch between powers and pay the
    SC's loss at each. With the envelope in P_int (2b') the bound is higher (measured: 326 J of
    659 J between the bound and nlp), and still below dp and nlp."""
    from emsopt.family import random_problem
    from emsopt.methods import convex

    prob = random_problem(86)
    lb = convex.lower_bound(prob)
    orig = convex.joint_envelope

    def no_internal(problem, samples=1601, eps_w=20.0, upper_bound_J=np.inf, coordinate="sc",
                    stages=None):  # fmt: skip
        rows, a, b = orig(problem, samples, eps_w, upper_bound_J, "sc", stages)
        if coordinate == "internal":  # no lines: the envelope in P_sc alone
            return rows[:0], a[:0], b[:0]
        return rows, a, b

    monkeypatch.setattr(convex.relaxation, "joint_envelope", no_internal)  # where it is called
    plain = convex.lower_bound(random_problem(86))
    assert lb > plain + 100.0  # J
    for method in ("dp", "nlp"):
        r = emsopt.solve(prob, method)
        assert r.feasible and r.objective_J >= lb, method


def test_the_soc_band_narrows_with_the_upper_bound():
    from emsopt.methods.convex import plan_upper_bound, soc_band

    prob = emsopt.load_scenario("bus-vecto-urban").problem()
    j_ub = plan_upper_bound(prob)
    s_lo, s_hi = soc_band(prob, j_ub)
    w_lo, w_hi = soc_band(prob)
    assert np.all(s_lo >= w_lo) and np.all(s_hi <= w_hi)
    assert s_lo[0] == s_hi[0] == prob.soc_batt_initial
    # a 75 kWh pack, 2.8 kWh of losses and a 0.8 kWh SC window: a band of a few % SoC
    assert float(np.max(s_hi - s_lo)) < 0.08
    assert np.all(w_lo[1:] == prob.battery.soc_min)  # no upper bound: nothing keeps the SoC up


def test_chem_floor_against_a_hand_calculation():
    from emsopt.methods.convex import _chem_floor

    # 1 kWh over 100 s at kappa 5e-7 / W: z - 5e-7 z^2 / 100 = 3.6e6 -> the smaller root
    z = float(_chem_floor(3.6e6, 100.0, 5e-7))
    assert z - 5e-7 * z**2 / 100.0 == pytest.approx(3.6e6, rel=1e-12)
    assert 3.6e6 < z < 2 * 3.6e6
    assert float(_chem_floor(-1e6, 100.0, 5e-7)) == -1e6  # charging: only z >= w
    assert float(_chem_floor(1e12, 1.0, 5e-7)) == 1e12  # no real root: only z >= w


def test_the_joint_envelope_tightens_the_bound_on_vecto():
    prob = emsopt.load_scenario("bus-vecto-urban").problem()
    plain = lower_bound(prob, joint=False)
    joint = lower_bound(prob)
    assert joint > plain * (1 + 7e-4)  # 0.13 % measured


@pytest.mark.parametrize("scenario", ["bus-vecto-urban", "car-wltc"])
def test_issue_6_targets_nlp_within_0_05_and_ecms_within_0_5_pct_of_the_bound(scenario):
    """The certified bound puts numbers on both: the NLP of the exact plant within 0.05 % of
    it, ECMS shooting within 0.5 %, both meeting the terminal condition in the plant."""
    prob, comp = bound_and_results(scenario)
    for method, target in (("nlp", 0.05), ("ecms", 0.5)):
        r = comp[method]
        assert r.status == "ok" and r.terminal_ok, (method, r.status)
        assert 0.0 <= r.gap_pct < target, (method, r.gap_pct)


@pytest.mark.parametrize("name", ["bus", "car"])
@pytest.mark.parametrize("scale_r", [1.0, 4.0])  # x4: the root Voc / 2R binds below I_max
def test_battery_power_max_bounds_what_the_battery_delivers(name, scale_r):
    import dataclasses

    from emsopt.methods.convex import battery_power_max

    bat = emsopt.load_parameter_set(name).to_powertrain().battery
    bat = dataclasses.replace(bat, cell_resistance_ohm=bat.cell_resistance_ohm * scale_r)
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = np.sort(rng.uniform(bat.soc_min, bat.soc_max, 2))
        s = np.linspace(a, b, 20001)
        v, r = bat.ocv(s), bat.resistance(s)
        i = np.minimum(bat.max_discharge_current_a, v / (2 * r))
        true = float(np.max(v * i - r * i**2))
        bound = battery_power_max(bat, a, b)
        assert true <= bound * (1 + 1e-12)
        assert bound <= true * 1.02  # a corner bound, not a loose one


def test_gaps_are_measured_against_the_tightest_bound_of_the_compared_runs():
    from emsopt.comparison import fill_gaps

    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    loose = emsopt.solve(prob, "convex", joint_envelope=False)
    tight = emsopt.solve(prob, "convex")
    other = emsopt.solve(prob, "battery_only")
    assert tight.lower_bound_J > loose.lower_bound_J
    assert fill_gaps(prob, [loose, tight, other]) == tight.lower_bound_J
    assert other.bound_J == tight.lower_bound_J
    assert other.gap_pct == pytest.approx(
        (other.objective_J - tight.lower_bound_J) / tight.lower_bound_J * 100, rel=1e-12
    )
    comp = emsopt.Comparison(prob, [loose, tight, other])
    assert comp.bound_J == tight.lower_bound_J
    assert f"LB = {tight.lower_bound_J / 3.6e6:.4f} kWh" in comp.format_table()
    assert "against its own bound" in comp.format_table()  # the loose run's row
    assert "own bound" not in emsopt.Comparison(prob, [tight, other]).format_table()
    assert emsopt.Comparison(prob, [emsopt.solve(prob, "battery_only")]).bound_J is None


_band_problems = {}


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale_kw=st.floats(0.0, 150.0),
       soc0=st.sampled_from([1.0, 0.7, 0.3]), brake=st.booleans())  # fmt: skip
def test_random_plans_stay_in_the_soc_band_of_their_own_objective(seed, scale_kw, soc0, brake):
    """Any feasible trajectory, however wasteful: random open-loop converter requests (and
    friction braking) on one lap of bus-sort2 with a free terminal SC energy."""
    from emsopt.methods.convex import soc_band

    if soc0 not in _band_problems:
        _band_problems[soc0] = emsopt.load_scenario(
            "bus-sort2", {"route.laps": 1, "terminal_sc": "free", "soc_batt_initial": soc0}
        ).problem()
    prob = _band_problems[soc0]
    rng = np.random.default_rng(seed)
    p_cv = np.convolve(rng.normal(0.0, scale_kw * 1e3, prob.n), np.ones(5) / 5, mode="same")
    p_brake = rng.uniform(0.0, 2e4, prob.n) if brake else None
    r = emsopt.simulate(prob, emsopt.Plan(p_cv, P_brake=p_brake))
    if not r.feasible:
        return
    s_lo, s_hi = soc_band(prob, r.objective_J)
    soc = r.soc[:-1]
    assert np.all(soc >= s_lo - 1e-12) and np.all(soc <= s_hi + 1e-12)


@pytest.mark.parametrize("name", ["bus", "car"])
def test_converter_curvature_bounds_the_maps_second_derivative(name):
    """Central differences of the plant's bus-power map inside every interval of a coarse
    sample stay within the analytic bounds on max(g'', 0), max(-g'', 0) and g' (to the
    differences' own rounding), and the bounds are nearly attained (not loose)."""
    from emsopt.methods.convex import converter_curvature
    from emsopt.physics import converter_sc_power

    conv = emsopt.load_parameter_set(name).to_powertrain().converter
    p_bp, eta, rated = conv.kernel_args()
    lo, hi = converter_sc_power(-rated, p_bp, eta), converter_sc_power(rated, p_bp, eta)
    knots = np.concatenate((p_bp / eta, -p_bp * eta, [0.0]))
    x = np.unique(np.concatenate((np.linspace(lo, hi, 81), knots[(knots >= lo) & (knots <= hi)])))
    up, down, slope = converter_curvature(x, p_bp, eta)
    assert up.max() > 0 and down.max() > 0  # the bundled maps have both shapes
    for i in range(x.size - 1):
        w = x[i + 1] - x[i]
        hh = min(100.0, w / 10.0)  # the differences' step, inside the interval
        t = np.linspace(x[i] + hh, x[i + 1] - hh, 9)
        gv = lambda v: converter_bus_power(v, p_bp, eta)  # noqa: E731
        g2 = np.array([(gv(v + hh) - 2 * gv(v) + gv(v - hh)) / hh**2 for v in t])
        noise = 1e-15 * rated / hh**2
        assert np.all(g2 <= up[i] * (1 + 1e-3) + noise), i
        assert np.all(-g2 <= down[i] * (1 + 1e-3) + noise), i
        if up[i] > 0:
            assert g2.max() >= 0.5 * up[i]
        g1 = np.array([(gv(v + hh) - gv(v - hh)) / (2 * hh) for v in t])
        assert np.all(g1 <= slope[i] * (1 + 1e-6)) and g1.max() >= 0.98 * slope[i], i


def test_the_bound_where_the_battery_root_sets_the_cut():
    """At SoC 0.1-0.2 the bus's battery delivers most at its root Voc / 2R (below the current
    limit): the envelope's last interval has unbounded curvature. Every stage still has lines
    (the monotone shortfall), the program solves to optimal, and the bound holds."""
    from emsopt.methods.convex import (
        battery_kappa,
        battery_power_max,
        joint_envelope,
        plan_upper_bound,
        soc_band,
    )

    prob = emsopt.load_scenario("bus-sort2", {"soc_batt_initial": 0.2}).problem()
    bat = prob.battery
    j_ub = plan_upper_bound(prob)
    s_lo, s_hi = soc_band(prob, j_ub)
    root = [0.25 / battery_kappa(bat, a, b)[0] <= battery_power_max(bat, a, b) * (1 + 1e-12)
            for a, b in zip(s_lo, s_hi)]  # fmt: skip
    assert any(root)  # the case this test is about
    rows, a, b = joint_envelope(prob, upper_bound_J=j_ub)
    assert np.all(np.isfinite(b)) and np.unique(rows).size == prob.n
    lb = lower_bound(prob)
    plain = lower_bound(prob, joint=False)
    assert lb > plain
    for method, opts in (("dp", {"grid_points": 201}), ("nlp", {}), ("battery_only", {})):
        r = emsopt.solve(prob, method, **opts)
        assert r.feasible and r.objective_J >= lb, method
        if r.objective_J <= j_ub:
            assert np.all(a * r["P_sc"][rows] + b <= r["P_chem"][rows] + 1e-6), method


def _fail_joint_programs(monkeypatch):
    """Every program with the joint envelope fails in the solver (the relaxation alone solves)."""
    from emsopt.errors import SolverError
    from emsopt.methods import convex

    solve = convex.Relaxation.solve

    def failing(self, *args, **kwargs):
        if self.joint:
            raise SolverError("convex: solver CLARABEL returned status 'unbounded'")
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(convex.Relaxation, "solve", failing)


def test_the_bound_falls_back_to_the_relaxation_alone_when_the_joint_program_fails(monkeypatch):

    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    plain = lower_bound(prob, joint=False)
    _fail_joint_programs(monkeypatch)
    with pytest.warns(RuntimeWarning, match="joint envelope failed.*unbounded"):
        assert lower_bound(prob) == plain


def test_each_try_of_the_solve_ladder_runs_with_its_own_settings(monkeypatch):
    """Relaxation.solve's first try (here one that cannot finish: 2 iterations) is followed by
    Clarabel's defaults on a new solver: cvxpy's cached solver would keep the first try's
    settings and stop again (as it did before each try got warm_start=False)."""
    from emsopt.methods.convex import relaxation as rel

    problem = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    ref = rel.Relaxation(problem, problem.n)
    ref.solve()
    monkeypatch.setattr(rel, "CLARABEL_FIRST", {"max_iter": 2})
    relax = rel.Relaxation(problem, problem.n)
    status, _ = relax.solve()
    assert status == "optimal"
    assert relax.cp_problem.value == pytest.approx(ref.cp_problem.value, rel=1e-7)


def test_near_lines_keep_the_line_that_holds_and_its_neighbours():
    from emsopt.methods.convex import relaxation as rel

    # two stages: 5 lines y = m x (slopes -2..2) and 3 lines y = m x + 1 (slopes 0..2)
    rows = np.array([0, 0, 0, 0, 0, 1, 1, 1])
    a = np.array([-2.0, -1.0, 0.0, 1.0, 2.0, 0.0, 1.0, 2.0])
    b = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    w = rel.ENVELOPE_NEAR_LINES
    assert w == 2
    # at x = -10 stage 0's slope -2 line holds: it and the next two; stage 1's slope 0 line
    keep = rel._near_lines(rows, a, b, [{"sc": np.array([-10.0, -10.0])}], "sc")
    assert keep.tolist() == [True, True, True, False, False, True, True, True]
    # at x = 10 the steepest lines hold; with both points, the union
    keep = rel._near_lines(rows, a, b, [{"sc": np.array([10.0, 10.0])}], "sc")
    assert keep.tolist() == [False, False, True, True, True, True, True, True]
    both = [{"sc": np.array([-10.0, 5.0])}, {"sc": np.array([10.0, 5.0])}]
    assert rel._near_lines(rows, a, b, both, "sc").all()
    assert rel._near_lines(rows, a, b, None, "sc").all()


def _lap_joint_program():
    """One lap of bus-sort2: (problem, make(near) -> its joint Relaxation on the lines near
    ``near``, the program with every line solved)."""
    from emsopt.methods.convex import relaxation as rel

    problem = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    j_ub = rel.plan_upper_bound(problem)

    def make(near):
        return rel.Relaxation(problem, problem.n, joint=True, upper_bound_J=j_ub, near=near)

    whole = make(None)
    whole.solve()
    return problem, make, whole


def test_the_joint_program_on_a_few_lines_reaches_the_whole_programs_optimum():
    """solve_joint: from the relaxation alone's operating point one program (the default
    bound), from a point far off the solution (every stage at the SC's most negative power)
    more than one; each ends at the optimum of the program with every line, and the program on
    a subset of the lines alone is a relaxation (its optimum no higher)."""
    from emsopt.methods.convex import relaxation as rel

    problem, make, whole = _lap_joint_program()
    ref = whole.cp_problem.value
    assert whole.envelope_violation() <= rel.ENVELOPE_VIOLATION_W
    good = rel.solve_joint(make, rel._first_point(problem))
    assert good.rounds == 1 and good.near is not None
    assert good.cp_problem.value == pytest.approx(ref, rel=1e-7)
    far = [{"sc": np.full(problem.n, -1e6), "internal": np.full(problem.n, -1e6)}]
    once = make(far)
    once.solve()
    assert once.cp_problem.value <= ref * (1 + 1e-8)
    assert once.envelope_violation() > rel.ENVELOPE_VIOLATION_W  # the lines left out matter
    again = rel.solve_joint(make, far)
    assert again.rounds > 1
    assert again.cp_problem.value == pytest.approx(ref, rel=1e-7)
    assert again.envelope_violation() <= rel.ENVELOPE_VIOLATION_W


def test_a_failing_program_on_a_few_lines_falls_back_to_all_lines(monkeypatch):
    """A solver failure of a program with lines left out says nothing of the whole one:
    solve_joint then solves the program with every line (before, lower_bound fell back to the
    relaxation alone's weaker bound)."""
    from emsopt.errors import SolverError
    from emsopt.methods.convex import relaxation as rel

    problem, make, whole = _lap_joint_program()
    solve = rel.Relaxation.solve

    def failing(self, *args, **kwargs):
        if self.near is not None:
            raise SolverError("convex: solver CLARABEL returned status 'unbounded'")
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(rel.Relaxation, "solve", failing)
    relax = rel.solve_joint(make, rel._first_point(problem))
    assert relax.near is None
    assert relax.cp_problem.value == pytest.approx(whole.cp_problem.value, rel=1e-9)


def test_joint_plan_is_convexs_plan_and_none_where_the_joint_program_failed(monkeypatch):
    """joint_plan (ecms's tracking reference) is the plant run of convex's own plan, whichever
    of lower_bound and convex solved the program first; None where the joint program failed
    and the bound fell back to the relaxation alone (ecms then tracks the relaxation's plan)."""
    from emsopt.methods.convex import joint_plan

    first = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    by_bound = joint_plan(first)
    other = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    plan = emsopt.solve(other, "convex")
    assert np.array_equal(joint_plan(other).e_sc, plan.e_sc)
    assert np.array_equal(by_bound.e_sc, plan.e_sc)
    _fail_joint_programs(monkeypatch)
    broken = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    with pytest.warns(RuntimeWarning, match="joint envelope failed"):
        assert joint_plan(broken) is None
    res = emsopt.solve(broken, "ecms", costate="tracking")
    assert res.feasible


@pytest.mark.parametrize("where", ["not linux", "no libc", "no malloc_trim"])
def test_returning_freed_memory_is_skipped_where_glibc_is_not(monkeypatch, where):
    """relaxation._return_freed_memory calls glibc's malloc_trim between the bound's two solves;
    on another platform, or a C library without it (musl), it does nothing and raises nothing."""
    import ctypes
    import sys

    from emsopt.methods.convex import relaxation

    calls = []
    if where == "not linux":
        monkeypatch.setattr(sys, "platform", "darwin")
        monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: calls.append(a))
    elif where == "no libc":

        def refuse(*args, **kwargs):
            raise OSError("no such library")

        monkeypatch.setattr(ctypes, "CDLL", refuse)
    else:
        monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: object())
    assert relaxation._return_freed_memory() is None
    assert calls == []
