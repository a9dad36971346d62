"""ECMS by shooting: the terminal condition holds in simulation, the factor is the smallest
that meets it, the convex dual is the first guess, and failures raise SolverError."""

import numpy as np
import pytest
from conftest import unreachable_full_sc_problem
from hypothesis import given, settings
from hypothesis import strategies as hs

import emsopt
from emsopt.errors import InfeasibleProblemError, InvalidParameterError, SolverError
from emsopt.methods.convex import lower_bound
from emsopt.methods.ecms import ECMSPolicy
from emsopt.simulate import simulate


@pytest.fixture(scope="module")
def lap():
    return emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()


def test_ecms_meets_the_terminal_condition_near_the_bound(lap):
    fresh = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    first = emsopt.solve(fresh, "ecms")  # solves the relaxation alone for its dual itself
    assert first.info["guess_from"] == "convex dual"
    lb = lower_bound(lap)
    r = emsopt.solve(lap, "ecms")
    assert r.objective_J == first.objective_J  # the same whatever ran before (issue 12)
    assert r.status == "ok" and lap.terminal_ok(r.e_sc[-1])
    assert lb <= r.objective_J <= 1.01 * lb
    assert r.info["guess_from"] == "convex dual" and 0.8 < r.info["first_guess"] < 1.3
    # the bracket's factor is (to the bisection's tolerance) the smallest that meets the
    # condition, and the factor used is no worse than it
    s_min = r.info["smallest_meeting_s0"]
    below = simulate(lap, ECMSPolicy(s_min * (1 - 5e-3), False))  # tolerance 1e-3
    assert below.status == "terminal_violated"
    at_min = simulate(lap, ECMSPolicy(s_min, False))
    assert at_min.feasible and r.objective_J <= at_min.objective_J


def test_a_dynamic_costate_also_meets_the_condition(lap):
    r = emsopt.solve(lap, "ecms", costate="dynamic")
    assert r.status == "ok" and r.info["costate"] == "dynamic"


def test_an_unreachable_target_raises_solver_error():
    prob = unreachable_full_sc_problem()  # the SC cannot be filled in time
    with pytest.raises(SolverError, match="ecms: no initial factor"):
        emsopt.solve(prob, "ecms", s0=1.0, max_shots=6, costate="constant")
    # the default tries the relaxation's costate too, whose program proves it infeasible
    with pytest.raises(InfeasibleProblemError, match="relaxation infeasible"):
        emsopt.solve(prob, "ecms", s0=1.0, max_shots=6)


@pytest.mark.parametrize("options, match", [({"costate": "frozen"}, "costate"),
                                            ({"max_shots": 2}, "max_shots"),
                                            ({"s0": 0.0}, "s0"), ({"s0": float("nan")}, "s0"),
                                            ({"s0": -1.0}, "s0"), ({"tolerance": 0}, "tolerance"),
                                            ({"scan_shots": 1}, "scan_shots"),
                                            ({"scan_shots": -2}, "scan_shots"),
                                            ({"blend": "yes"}, "blend"),
                                            ({"tracking_gains": []}, "tracking_gains"),
                                            ({"tracking_gains": [0.0]}, "tracking_gains"),
                                            ({"tracking_gains": [True]}, "tracking_gains"),
                                            ({"tracking_gains": [1.0] * 9}, "tracking_gains"),
                                            ({"tracking_gains": "2"}, "tracking_gains")])  # fmt: skip
def test_bad_ecms_options(lap, options, match):
    with pytest.raises(InvalidParameterError, match=match):
        emsopt.solve(lap, "ecms", **options)


def test_arcs_option_and_costate_reset_on_the_window(lap):
    none = emsopt.solve(lap, "ecms", costate="dynamic", arcs="none")
    reset = emsopt.solve(lap, "ecms", costate="dynamic", arcs="reset")
    assert none.status == reset.status == "ok" and reset.info["arcs"] == "reset"
    # the SC starts full: without the restart the costate drifts down all route long and
    # the shooting has to start it higher, which costs energy early on
    assert reset.objective_J <= none.objective_J
    assert reset.info["s0"] <= none.info["s0"]
    with pytest.raises(InvalidParameterError, match="arcs"):
        emsopt.solve(lap, "ecms", arcs="jump")


# --- the Hamiltonian, from CasADi ------------------------------------------------------------
@pytest.fixture(scope="module")
def bus():
    return emsopt.load_scenario("bus-vecto-urban").problem()


@settings(max_examples=300, deadline=None)
@given(
    soc=hs.floats(0.15, 1.0),
    frac=hs.floats(0.26, 1.0),
    p_d=hs.floats(-1.5e5, 2.2e5),
    s=hs.floats(0.5, 2.0),
    dt=hs.floats(0.5, 5.0),
)
def test_compiled_hamiltonian_and_costate_derivative_match_casadi(bus, soc, frac, p_d, s, dt):
    from emsopt.methods.aecms import (
        feasible_interval,
        hamiltonian,
        hamiltonian_function,
        minimise_hamiltonian,
    )
    from emsopt.physics import sc_internal_power_de

    if "H" not in _cache:
        _cache["H"] = hamiltonian_function(bus)
    fn = _cache["H"]
    plant = bus.plant
    c, r_sc = plant.capacitance_f, plant.esr_ohm
    p_bp, eta = plant.converter_power_w, plant.converter_efficiency
    e = frac * bus.supercapacitor.energy_max_j
    cap = 0.5 * max(-p_d, 0.0)
    a, b, voc, rb, pb_lo = feasible_interval(p_d, cap, soc, e, dt, plant)
    u = minimise_hamiltonian(a, b, s, p_d, cap, e, voc, rb, pb_lo, 0.0, None, c, r_sc, p_bp, eta)
    h, dh_du, dh_de = (float(x) for x in fn(u, e, soc, s, p_d, pb_lo))
    ref = hamiltonian(u, s, p_d, cap, e, voc, rb, pb_lo, 0.0, None, c, r_sc, p_bp, eta)
    assert h == pytest.approx(ref, rel=1e-12, abs=1e-6)
    assert dh_de == pytest.approx(s * sc_internal_power_de(u, e, c, r_sc, p_bp, eta), rel=1e-9)
    # first-order optimality of the minimiser where H is smooth around it
    kinks = np.concatenate([p_bp, -p_bp])
    h_scale = 1e-3 * (b - a) + 1.0
    if a + h_scale < u < b - h_scale and np.min(np.abs(kinks - u)) > h_scale:
        if abs(p_d - u - max(p_d - u, pb_lo)) == 0 and abs(p_d - u - pb_lo) > h_scale:
            assert abs(dh_du) < 1e-4


_cache = {}


def test_the_shooting_is_a_function_whose_objective_the_plant_reproduces(lap):
    """ecms._shoot (issue 14: the shooting loop as a tested function of its own): for a costate
    model and a first guess it returns the factor, the profile and the objective of its best
    closed-loop run; the policy built from them, run through simulate(), gives that objective
    and meets the terminal condition."""
    from emsopt.methods.ecms import ECMSPolicy, _shoot

    for dynamic in (False, True):
        run = _shoot(lap, dynamic, True, 1.0, np.ones(lap.n), 40, 1e-3, 16, 48, True)
        policy = ECMSPolicy(run["s0"], dynamic, True, run["profile"])
        r = simulate(lap, policy, method="ecms")
        assert r.feasible and lap.terminal_ok(r.e_sc[-1])
        assert r.objective_J == pytest.approx(run["objective_J"], rel=1e-12)
        assert run["smallest_meeting_s0"] > 0 and run["shots"] > 10
        if run["blend"] is not None:
            assert 0 <= run["blend"]["stage"] <= lap.n


def test_the_tracking_costate_prices_sc_energy_by_its_deviation_from_the_reference(lap):
    """costate 'tracking': s_k = s0 w_k exp(-gain (E - E_ref,k) / window). With the SC above
    its reference the factor is lower (SC energy cheaper), so the stage rule draws more from
    the SC than with the SC below it; a zero deviation gives the untracked rule exactly."""
    from emsopt.methods.ecms import _decide

    plant, st = lap.plant, lap.stages
    k = int(np.argmax(st.P_D))  # a traction stage
    e = 0.5 * (plant.energy_min_j + plant.energy_upper_j)
    window = plant.energy_upper_j - plant.energy_min_j
    ones = np.ones(st.n)

    def u(e_ref_at_k, gain):
        e_ref = np.full(st.n, e_ref_at_k)
        return _decide(k, lap.soc_batt_initial, e, st.P_D, st.brake_cap, st.dt,
                       np.array([1.05, 1.05]), False, False, lap.current_weight, None, plant, ones,
                       e_ref, gain)  # fmt: skip

    plain = u(0.0, 0.0)
    assert u(e, 2.0) == plain  # on the reference: the untracked rule
    above, below = u(e - 0.2 * window, 2.0), u(e + 0.2 * window, 2.0)
    assert above > plain > below  # SC above its reference: more SC power [W]


def test_tracking_reaches_dp_where_the_other_costates_do_not():
    """Family seed 175 (a bus, 18 stages, sustain, c_I = 0.1): the constant, dynamic and
    relaxation-shaped costates end 3.2 % above the bound (measured); the tracking costate
    follows the relaxation's SC trajectory and the default ecms lands within 0.05 % of dp."""
    from emsopt.family import random_problem

    problem = random_problem(175)
    lb = lower_bound(problem)
    j_dp = emsopt.solve(problem, "dp").objective_J
    three = emsopt.solve(problem, "ecms", costate="relaxation").objective_J
    res = emsopt.solve(problem, "ecms")
    assert res.status == "ok" and res.info["costate_used"].startswith("tracking")
    assert lb <= j_dp and (three - lb) / lb > 0.02
    assert res.objective_J <= j_dp * (1 + 5e-4)
