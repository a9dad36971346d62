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


def test_the_minorant_lies_under_the_wear_rate_and_touches_its_envelope():
    """ageing.wear_rate_minorant: lines with slopes >= 0 under f(c) = c sigma(c) on the whole
    range (2 million random C-rates and a fine grid), touching f at 2C, where the convex
    envelope meets it (formulations/ageing.md section 4)."""
    from emsopt.ageing import wear_rate_minorant

    m = CycleLifeModel()
    alpha, beta = wear_rate_minorant(m, 10.0)
    assert np.all(alpha >= 0) and alpha.size <= 24
    c = np.concatenate([np.random.default_rng(1).uniform(0, 10, 2_000_000),
                        np.linspace(0, 10, 100_001), m.c_rates])  # fmt: skip
    under = np.max(np.outer(alpha, c) + beta[:, None], axis=0)
    assert np.all(under <= c * m.severity(c))
    at2 = np.max(alpha * 2.0 + beta)
    assert 2.0 * m.severity(2.0) - at2 < 1e-4  # tight where the envelope touches f


@pytest.mark.parametrize("samples", [11, 401])
def test_the_wear_shape_knots_lie_under_the_wear_rate_and_meet_it_at_the_samples(samples):
    """ageing.wear_shape_knots (the grid bound's wear minorant): the piecewise-linear function
    through its knots lies under f(c) = c sigma(c) on 2 million random C-rates and a fine grid
    (the fitted kinks included), is f itself at the grid C-rates, and is within f'' h^2 / 8 of
    f where f is convex (the end tangents meet there), far closer than the chords lowered by
    the allowance of wear_rate_minorant."""
    from emsopt.ageing import _second_derivative, wear_shape_knots

    m = CycleLifeModel()
    knots, vals = wear_shape_knots(m, 10.0, samples)
    assert np.all(np.diff(knots) >= 0.0) and knots[0] == 0.0 and knots[-1] == 10.0
    c = np.concatenate([np.random.default_rng(2).uniform(0, 10, 2_000_000),
                        np.linspace(0, 10, 100_001), m.c_rates])  # fmt: skip
    f = c * m.severity(c)
    low = np.interp(c, knots, vals)
    assert np.all(low <= f + 1e-12 * f)
    grid = knots[0::2]
    assert np.array_equal(vals[0::2], grid * m.severity(grid))
    h = np.diff(grid).max()
    slack = f - low
    assert slack.max() <= 2.0 * np.max(_second_derivative(m, c)) * h * h / 8.0
    assert slack.max() > 0.0  # a minorant, not f: the test can fail either way


@pytest.mark.parametrize("j", [47, 48, 150, 199])
def test_the_wear_shape_knots_stay_apart_where_the_range_ends_next_to_a_fitted_rate(j):
    """A current limit whose C-rate lies within an ulp of a fitted C-rate's multiple (a review
    found repeated knots there, NaN in the grid bound's minorant): the knots increase strictly
    and still lie under f, for c_max a grid point's rounding away from 2C and 6C."""
    from emsopt.ageing import wear_shape_knots

    m = CycleLifeModel()
    for kink in (2.0, 6.0):
        for c_max in (kink * 400 / j, np.nextafter(kink * 400 / j, 0), kink * (1 + 1e-15)):
            knots, vals = wear_shape_knots(m, float(c_max), 401)
            assert np.all(np.diff(knots) > 1e-9 * c_max), (kink, c_max)
            c = np.linspace(0.0, c_max, 20_001)
            f = c * m.severity(c)
            assert np.all(np.interp(c, knots, vals) <= f + 1e-12 * (1.0 + f))


def test_the_curvature_sign_of_the_wear_rate_holds_on_each_whole_interval():
    """ageing._curvature_sign: where it says convex (1) or concave (-1), f'' has that sign at
    200 points of the interval; both kinds occur on the default model's 400 intervals."""
    from emsopt.ageing import _curvature_sign, _second_derivative, wear_shape_knots

    m = CycleLifeModel()
    grid = wear_shape_knots(m, 10.0, 401)[0][0::2]
    sign = _curvature_sign(m, grid[:-1], grid[1:])
    assert (sign == 1).sum() > 100 and (sign == -1).sum() > 100
    t = np.linspace(0.0, 1.0, 200)[None, :]
    c = grid[:-1, None] + t * (np.diff(grid)[:, None] * (1.0 - 1e-9))
    d2 = _second_derivative(m, c.ravel()).reshape(c.shape)
    assert np.all(d2[sign == 1] >= 0.0)
    assert np.all(d2[sign == -1] <= 0.0)


def test_the_objective_adds_the_weighted_wear_and_the_bound_holds_at_every_weight():
    """J = E_chem + w wear (c_I = 0 here): the objective of every result is its chemical energy
    plus w times its wear, and the certified bound (with the wear's minorant) lies below every
    feasible method's objective and random plans, at 0, 10 and 100 times the economic weight
    (tests/test_pareto.py has five weights on two scenarios)."""
    from emsopt.ageing import economic_wear_weight
    from emsopt.methods.convex import lower_bound

    scenario = emsopt.load_scenario("bus-sort2")
    battery = scenario.problem().battery
    w_econ = economic_wear_weight(battery)
    energy_kwh = float(battery.ocv(0.5)) * battery.capacity_ah / 1000.0
    assert w_econ == pytest.approx(150.0 * energy_kwh / 20.0 / (0.25 / 3.6e6), rel=1e-12)
    rng = np.random.default_rng(3)
    for factor in (0.0, 10.0, 100.0):
        w = factor * w_econ
        problem = scenario.with_overrides({"wear_weight_j_per_pct": w}).problem()
        lb = lower_bound(problem)
        results = [emsopt.solve(problem, m, **({"grid_points": 201} if m == "dp" else {}))
                   for m in ("battery_only", "moving_average", "aecms", "dp", "convex")]  # fmt: skip
        rated = problem.powertrain.converter.rated_power_w
        for scale in (0.05, 0.3):
            plan = emsopt.Plan(rng.uniform(-1, 1, problem.n) * rated * scale)
            results.append(emsopt.simulate(problem, plan, method=f"random {scale}"))
        for r in results:
            m = r.metrics
            assert m["objective_J"] == pytest.approx(
                m["battery_chemical_energy_J"] + w * m["battery_wear_pct"], rel=1e-12
            )
            if r.feasible:
                assert lb <= r.objective_J, (factor, r.method, lb, r.objective_J)


def test_dp_trades_energy_for_wear_and_stays_the_best_method():
    """dp's stage cost carries the weighted wear: at 100 times the economic weight its wear on
    bus-sort2 is at least 30 % below its wear at w = 0 (the issue's figure), its objective is
    no worse than any other method's (to its grid's 1e-3), and it stays above the bound."""
    from emsopt.ageing import economic_wear_weight
    from emsopt.methods.convex import lower_bound

    scenario = emsopt.load_scenario("bus-sort2")
    w_big = 100 * economic_wear_weight(scenario.problem().battery)
    plain = emsopt.solve(scenario.problem(), "dp").metrics["battery_wear_pct"]
    problem = scenario.with_overrides({"wear_weight_j_per_pct": w_big}).problem()
    worn = emsopt.solve(problem, "dp")
    assert worn.metrics["battery_wear_pct"] <= 0.70 * plain
    lb = lower_bound(problem)
    assert lb <= worn.objective_J
    for m in ("battery_only", "moving_average", "aecms", "convex"):
        other = emsopt.solve(problem, m)
        assert worn.objective_J <= other.objective_J * (1 + 1e-3), m


@pytest.mark.parametrize("method", ["ecms", "aecms", "mpc", "mpc-qp", "nlp"])
def test_every_optimising_method_trades_energy_for_wear(method):
    """ecms and aecms minimise H = P_chem + c_I I^2 + s P_sc_int + w x the wear rate at every
    stage, mpc's programs (both variants) carry the wear's minorant and nlp the wear itself
    (rounded): at 10 times the economic weight they wear the battery less than at w = 0 and do
    better by the weighted objective than their energy-only runs would."""
    from emsopt.ageing import economic_wear_weight

    scenario = emsopt.load_scenario("bus-sort2")
    w = 10 * economic_wear_weight(scenario.problem().battery)
    opts = {"mpc-qp": {"variant": "qp"}}.get(method, {})
    method = method.split("-")[0]
    plain = emsopt.solve(scenario.problem(), method, **opts).metrics
    worn = emsopt.solve(scenario.with_overrides({"wear_weight_j_per_pct": w}).problem(), method,
                        **opts)  # fmt: skip
    assert worn.status == "ok"
    assert worn.metrics["battery_wear_pct"] < 0.9 * plain["battery_wear_pct"]
    plain_at_w = plain["battery_chemical_energy_J"] + w * plain["battery_wear_pct"]
    assert worn.objective_J < plain_at_w


def test_aecms_prices_sc_energy_at_the_weighted_cost_of_battery_power():
    """aecms scales its equivalence factor by m = 1 + w K_w alpha / (Voc(0.5) Q), alpha the
    envelope's slope at the nominal C-rate (by hand here from the minorant's lines); the
    relaxation's SC multiplier grows the same way, and with it the rule meets the terminal
    condition on car-udds at 3 times the economic weight (it ran the SC empty unscaled)."""
    from emsopt.ageing import economic_wear_weight, wear_rate_minorant
    from emsopt.methods.convex.relaxation import sc_dual

    scenario = emsopt.load_scenario("car-udds")
    bat = scenario.problem().battery
    w = 3 * economic_wear_weight(bat)
    problem = scenario.with_overrides({"wear_weight_j_per_pct": w}).problem()
    life = bat.cycle_life
    alpha, beta = wear_rate_minorant(life, max(bat.max_discharge_current_a,
                                               bat.max_charge_current_a) / bat.capacity_ah)  # fmt: skip
    slope = alpha[np.argmax(alpha * 0.5 + beta)]
    k_w = EOL_PCT / (3600.0 * life.cycles_to_end_of_life(0.5))
    m = 1 + w * k_w * slope / (float(bat.ocv(0.5)) * bat.capacity_ah)
    r = emsopt.solve(problem, "aecms")
    assert r.info["wear_price_factor"] == pytest.approx(m, rel=1e-12) and m > 1.1
    plain = sc_dual(scenario.problem())
    assert sc_dual(problem) / plain == pytest.approx(m, rel=0.08)
    assert r.status == "ok"
    assert emsopt.solve(scenario.problem(), "aecms").info["wear_price_factor"] == 1.0


def test_the_nlps_wear_is_the_kernels_wear_away_from_its_roundings():
    """ageing.wear_cost_sym (CasADi, for nlp) against ageing.wear_cost (numba, for dp and the
    Hamiltonian rules) at currents away from 0 and from the fitted C-rates: the roundings
    (smoothing 1e-4) move it by less than 1e-6 relative."""
    import casadi as ca

    from emsopt.ageing import economic_wear_weight, wear_args, wear_cost, wear_cost_sym

    scenario = emsopt.load_scenario("bus-sort2")
    w = economic_wear_weight(scenario.problem().battery)
    problem = scenario.with_overrides({"wear_weight_j_per_pct": w}).problem()
    ib = ca.SX.sym("ib")
    f = ca.Function("wear", [ib], [wear_cost_sym(ib, 2.0, problem, 1e-4)])
    args = wear_args(problem)
    q = problem.battery.capacity_ah
    for c in (0.2, 1.0, 1.7, 3.0, 5.5, 8.0, 9.5):
        for sign in (1.0, -1.0):
            exact = wear_cost(sign * c * q, 2.0, args)
            assert float(f(sign * c * q)) == pytest.approx(exact, rel=1e-6), (c, sign)
    assert wear_cost_sym(ib, 2.0, scenario.problem(), 0.1) == 0.0  # no wear weight: no term
