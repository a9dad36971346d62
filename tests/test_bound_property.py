"""The certified bound over random ACCEPTED component maps and random short routes (issue 19).

For every problem drawn by ``strategies.problems`` (what the constructors accept: random
converter efficiency tables, OCV and resistance tables, current limits, windows, routes, stage
kinds, terminal conditions, c_I), the bound must lie below the simulated objective of every
feasible policy: random open-loop plans (with and without brake requests), closed-loop
policies (the regeneration-to-SC rule of the issue's reproducer, an SC-energy feedback), the
battery-only baseline and dp. Where the relaxation says "infeasible", no policy may be feasible.
"""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as hs
from strategies import problems

import emsopt
from emsopt.errors import InfeasibleProblemError
from emsopt.methods.convex import lower_bound
from emsopt.policy import Plan, Policy

# deterministic in CI (a failure there reproduces); random elsewhere, to explore
PROPERTY = settings(
    max_examples=120, deadline=None, derandomize=os.environ.get("CI") == "true",
    suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow],
)  # fmt: skip


class RegenToSC(Policy):
    """u = P_D while regenerating (the SC takes it all), else -c: the issue's reproducer."""

    def __init__(self, charge_w):
        super().__init__()
        self.charge_w = charge_w

    def reset(self, problem):
        self.p_d = problem.stages.P_D

    def decide(self, k, state):
        return self.p_d[k] if self.p_d[k] < 0 else -self.charge_w


class EnergyFeedback(Policy):
    """u = frac P_D + gain (E - E_target) / dt: a closed loop that steers to the end target."""

    def __init__(self, frac, gain):
        super().__init__()
        self.frac, self.gain = frac, gain

    def reset(self, problem):
        self.st = problem.stages
        self.target = max(problem.e_sc_terminal_min, problem.supercapacitor.energy_min_j)

    def decide(self, k, state):
        dt = self.st.dt[k]
        return self.frac * self.st.P_D[k] + self.gain * (state.e_sc - self.target) / dt


def _decisions(problem, rng):
    rated = problem.powertrain.converter.rated_power_w
    n = problem.n
    yield "battery_only", None
    yield "dp", None
    for scale in (0.1, 1.0):
        yield "random plan", Plan(rng.uniform(-scale, scale, n) * rated)
    brake = rng.uniform(0.0, 1.0, n) * problem.stages.brake_cap
    yield "random plan + brake", Plan(rng.uniform(-0.3, 0.3, n) * rated, P_brake=brake)
    yield "regen to SC", RegenToSC(rng.uniform(0.0, 1.0) * rated)
    yield "energy feedback", EnergyFeedback(rng.uniform(0.0, 1.0), rng.uniform(0.05, 1.0))


@PROPERTY
@given(problem=problems(), seed=hs.integers(0, 2**32 - 1))
def test_the_bound_is_below_every_feasible_policy_on_random_accepted_maps(problem, seed):
    rng = np.random.default_rng(seed)
    results = []
    for name, dec in _decisions(problem, rng):
        try:
            if dec is None:
                r = emsopt.solve(problem, name, **({"grid_points": 201} if name == "dp" else {}))
            else:
                r = emsopt.simulate(problem, dec, method=name)
        except InfeasibleProblemError:
            continue
        assert np.isfinite(r.objective_J), name
        assert r.metrics["ledger_residual"] < 1e-9, name
        sc = problem.supercapacitor
        assert np.all((r.e_sc >= sc.energy_min_j) & (r.e_sc <= sc.energy_upper_j)), name
        results.append(r)
    feasible = [r for r in results if r.feasible]
    event(f"feasible policies: {'none' if not feasible else 'some'}")
    event(f"dp feasible: {any(r.method == 'dp' for r in feasible)}")
    try:
        lb = lower_bound(problem)
    except InfeasibleProblemError:
        assert not feasible, [r.method for r in feasible]
        return
    for r in feasible:
        assert lb <= r.objective_J + 1e-9 * abs(r.objective_J), (r.method, lb, r.objective_J)


@pytest.mark.parametrize("terminal", ["full", "sustain"])
def test_the_issue_19_map_is_refused_and_an_accepted_steep_map_keeps_the_bound(terminal):
    """The reproducer's converter (eta falls from 0.97 at 50 kW to 0.2426 at 200 kW: P eta
    peaks at 125 kW inside the last segment) is refused at construction, naming the segment
    and the condition; the same route with a map that still falls steeply but stays monotone
    keeps the bound below the reproducer's policy and dp."""
    from emsopt.readers import from_profile
    from emsopt.stages import build_stages

    base = emsopt.load_parameter_set("bus")
    bp = [0, 2e3, 5e3, 10e3, 25e3, 50e3, 200e3]
    bad = [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.2426]
    with pytest.raises(emsopt.InvalidParameterError, match=r"segment 5 .*d\(P\*eta\)/dP"):
        base.copy_with({"converter.Efficiency [-]": bad,
                        "converter.Efficiency power breakpoints [W]": bp}).to_powertrain()  # fmt: skip
    pt = base.copy_with({
        "converter.Efficiency [-]": bad[:-1] + [0.6],
        "converter.Efficiency power breakpoints [W]": bp,
        "battery.Maximum charge current [A]": 1.0,
    }).to_powertrain()  # fmt: skip
    route = from_profile([0.0, 300.0, 310.0], [10.0, 10.0, 0.0], grade=[-0.1] * 3,
                         dwell_s=[0, 0, 60.0])  # fmt: skip
    st = build_stages(route, pt, kind="time", dt=1.0)
    problem = emsopt.PowerSplitProblem(st, pt, 0.8, 0.25, terminal_sc=terminal)
    lb = lower_bound(problem)
    for r in (emsopt.simulate(problem, RegenToSC(50e3)), emsopt.solve(problem, "dp")):
        if r.feasible:
            assert lb <= r.objective_J * (1 + 1e-9)
    # few majorant lines however steep the map (the count follows segments, not curvature)
    from emsopt.methods.convex import LINES_PER_RUN, converter_majorant

    pieces = converter_majorant(pt.converter)[0]
    assert len(pieces) <= 2 * LINES_PER_RUN * (len(bp) - 1)


@settings(max_examples=60, deadline=None, derandomize=os.environ.get("CI") == "true")
@given(tail=hs.floats(0.0, 1.0), charge_w=hs.floats(0.0, 1.0), start=hs.floats(0.25, 0.9),
       terminal=hs.sampled_from(["full", "sustain", "free"]))  # fmt: skip
def test_the_bound_holds_where_issue_19_broke_it(tail, charge_w, start, terminal):
    """The defect's own setting, over accepted maps: the issue's converter with its last
    efficiency drawn from the steepest fall the guard accepts (d(P eta)/dP -> 0 at 200 kW) to
    flat, a battery that takes 1 A of charge, a downhill run and a stop; the issue's policy
    (regeneration to the SC, then charging it at a random power) and dp."""
    from emsopt.readers import from_profile
    from emsopt.stages import build_stages

    bp = [0, 2e3, 5e3, 10e3, 25e3, 50e3, 200e3]
    # from the issue's 0.2426 to flat: below 0.5543 ((7/3) eta - 1.2933 = 0, d(P eta)/dP = 0
    # at 200 kW) the guard refuses the map, and only the maps it accepts are tested; a weaker
    # guard would let the issue's maps through to this test
    last = 0.2 + tail * (0.97 - 0.2)
    try:
        pt = emsopt.load_parameter_set("bus").copy_with({
            "converter.Efficiency [-]": [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, last],
            "converter.Efficiency power breakpoints [W]": bp,
            "battery.Maximum charge current [A]": 1.0,
        }).to_powertrain()  # fmt: skip
    except emsopt.InvalidParameterError:
        assert last < 0.5544, f"a monotone map refused (last efficiency {last})"
        assume(False)
    route = from_profile([0.0, 300.0, 310.0], [10.0, 10.0, 0.0], grade=[-0.1] * 3,
                         dwell_s=[0, 0, 60.0])  # fmt: skip
    problem = emsopt.PowerSplitProblem(build_stages(route, pt, kind="time", dt=1.0), pt, 0.8,
                                       start, terminal_sc=terminal)  # fmt: skip
    results = [
        emsopt.simulate(problem, RegenToSC(charge_w * 200e3)),
        emsopt.solve(problem, "dp", grid_points=201),
    ]
    sc = problem.supercapacitor
    for r in results:
        assert np.all((r.e_sc >= sc.energy_min_j) & (r.e_sc <= sc.energy_upper_j))
    lb = lower_bound(problem)
    for r in results:
        if r.feasible:
            assert lb <= r.objective_J * (1 + 1e-9), (r.method, lb, r.objective_J)
