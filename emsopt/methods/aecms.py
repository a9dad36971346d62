"""``aecms``: causal adaptive ECMS (Onori et al.; ``formulations/aecms.md``).

At every stage the converter request minimises the Hamiltonian of the stage,

    H(P_cv) = P_chem(P_B) + c_I I_B^2 + s_k P_sc_int(P_cv, E_k),   P_B = P_D - P_cv (+ brake),

exactly on its feasible interval (the SC's and the battery's limits of the stage, the brakes
taking regeneration the battery cannot), with the plant's own physics. s_k is the equivalence
factor (J of battery chemical energy per J of SC energy; PMP's costate of the SC energy is
lambda = -s, as the cost-to-go falls when the SC holds more), and it follows the SC's state of
energy: s_k = lambda_0 + K_p (E_target - E_k) / (E_max - E_min) + K_i sum of the same error
times dt / 1000 s, all three scaled by ageing.wear_price_factor where the objective carries the
battery's wear (a watt of battery power then costs more than a watt). It needs no preview of
the route; over the last
``trip_end_stages`` stages the SC's rate is capped so that it meets the terminal condition.

The minimiser (:func:`minimise_hamiltonian`) brackets on a grid that includes the converter
map's breakpoints (where H has kinks), then refines by golden section around the best point.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._validate import integer, positive
from ..ageing import wear_args, wear_cost, wear_price_factor
from ..errors import InvalidParameterError
from ..physics import (
    _source_current,
    battery_stage_limits,
    sc_bus_request,
    sc_internal_power,
    sc_stage_limits,
)
from . import register
from ._heuristic import sc_target_energy, trip_end
from .policies import KernelPolicy

GRID = 48  # bracketing points (plus the converter's breakpoints)
GOLDEN = 0.6180339887498949
GOLDEN_STEPS = 28  # the refined bracket (two grid steps) shrinks 0.618^28 = 1.4e-6 times


@njit(cache=True)
def hamiltonian(u, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta):
    """H(u) [W] of the stage at converter request u [W] (u inside the feasible interval) with
    equivalence factor lam (> 0: the SC's energy costs lam times its amount)."""
    p_b = max(p_d - u, pb_lo)  # the brakes take what the battery cannot
    ib = _source_current(p_b, voc, rb)
    h = voc * ib + c_i * ib * ib + lam * sc_internal_power(u, e, c, r_sc, p_bp, eta)
    if wear is not None:  # w times the wear rate [W] (ageing.wear_cost over one second)
        h += wear_cost(ib, 1.0, wear)
    return h


def hamiltonian_function(problem):
    """The stage Hamiltonian as a CasADi Function built from the component models (physics'
    formulas on CasADi symbols, the exact converter map and SoC tables):

        H(u, E, soc, s, P_D, P_B_min) -> (H [W], dH/du [-], dH/dE [W/J])

    with the brakes taking what the battery cannot (P_B = max(P_D - u, P_B_min)). The compiled
    :func:`hamiltonian` the stage rules run is checked against it in the tests, and so is the
    costate equation's derivative (physics.sc_internal_power_de = (dH/dE) / s at fixed u)."""
    import casadi as ca

    from ..physics import interp_sym, sc_internal_power_sym, source_current

    bat, sc = problem.battery, problem.supercapacitor
    p_bp, eta, _ = problem.powertrain.converter.kernel_args()
    u, e, soc, s, p_d, pb_lo = (ca.SX.sym(n) for n in ("u", "E", "soc", "s", "P_D", "P_B_min"))
    voc = interp_sym(soc, bat.soc_breakpoints, bat.ocv_table_v)
    rb = interp_sym(soc, bat.soc_breakpoints, bat.resistance_table_ohm)
    ib = source_current(ca.fmax(p_d - u, pb_lo), voc, rb)
    h = voc * ib + problem.current_weight * ib * ib
    h = h + s * sc_internal_power_sym(u, e, sc.capacitance_f, sc.esr_ohm, p_bp, eta)
    args = [u, e, soc, s, p_d, pb_lo]
    return ca.Function(
        "hamiltonian", args, [h, ca.jacobian(h, u), ca.jacobian(h, e)],
        ["u", "E", "soc", "s", "P_D", "P_B_min"], ["H", "dH_du", "dH_dE"],
    )  # fmt: skip


@njit(cache=True)
def feasible_interval(p_d, brake_cap, soc, e, dt, plant):
    """[a, b] of converter requests [W] the stage allows: the SC's interval, the battery's
    discharge limit (u >= P_D - P_B,max) and the brakes' capacity (u <= P_D - P_B,min +
    brake cap); (a, b, voc, R, P_B,min). If the battery and the SC cannot serve the demand
    together, a = b = the SC's most."""
    voc, rb, pb_lo, pb_hi, _, _ = battery_stage_limits(plant, soc, dt)
    lo, hi = sc_stage_limits(plant, e, dt)
    a = max(lo, p_d - pb_hi)
    b = min(hi, p_d - pb_lo + brake_cap)
    if a > b:  # not servable: the SC's nearest end (the plant reports the shortfall)
        a = b = hi if p_d - pb_hi > hi else lo
    return a, b, voc, rb, pb_lo


@njit(cache=True)
def minimise_hamiltonian(a, b, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp,
                         eta):  # fmt: skip
    """argmin of H on [a, b]: the best of a grid (with the converter's breakpoints and u = 0,
    where H has kinks), then golden-section refinement between its neighbours."""
    if b <= a:
        return a
    best_u = a
    best_h = hamiltonian(a, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta)
    # the grid, then the kinks (the converter's breakpoints on both sides and u = 0): only
    # the best point matters, so no list is built or sorted
    for i in range(GRID + 2 * p_bp.size + 1):
        if i < GRID:
            u = min(a + (b - a) * (i + 1) / GRID, b)
        elif i < GRID + 2 * p_bp.size:
            j = i - GRID
            u = p_bp[j // 2] if j % 2 == 0 else -p_bp[j // 2]
            if u <= a or u >= b:
                continue
        else:
            u = min(max(0.0, a), b)
        h = hamiltonian(u, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta)
        if h < best_h:
            best_h = h
            best_u = u
    # refine in the bracket around the best point
    step = (b - a) / GRID
    lo = max(a, best_u - step)
    hi = min(b, best_u + step)
    x1 = hi - GOLDEN * (hi - lo)
    x2 = lo + GOLDEN * (hi - lo)
    h1 = hamiltonian(x1, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta)
    h2 = hamiltonian(x2, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta)
    for _ in range(GOLDEN_STEPS):
        if h1 <= h2:
            hi, x2, h2 = x2, x1, h1
            x1 = hi - GOLDEN * (hi - lo)
            h1 = hamiltonian(
                x1, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta
            )
        else:
            lo, x1, h1 = x1, x2, h2
            x2 = lo + GOLDEN * (hi - lo)
            h2 = hamiltonian(
                x2, lam, p_d, brake_cap, e, voc, rb, pb_lo, c_i, wear, c, r_sc, p_bp, eta
            )
    u = min(max(x1 if h1 <= h2 else x2, a), b)  # rounding may step an ulp outside
    if min(h1, h2) < best_h:
        return u
    return best_u


@njit(cache=True)
def _decide(k, soc, e, p_d, cap, dt, e_target, e_span, lam0, kp, ki, acc, trip_start, e_term,
            t_rem, c_i, wear, plant):  # fmt: skip
    c, r_sc = plant.capacitance_f, plant.esr_ohm
    p_bp, eta = plant.converter_power_w, plant.converter_efficiency
    err = (e_target - e) / e_span
    acc[0] += err * dt[k] / 1000.0
    lam = lam0 + kp * err + ki * acc[0]
    a, b, voc, rb, pb_lo = feasible_interval(p_d[k], cap[k], soc, e, dt[k], plant)
    if k >= trip_start:  # the SC's rate at most what meets the terminal energy at the end
        b = max(a, min(b, sc_bus_request((e - e_term) / t_rem[k], e, c, r_sc, p_bp, eta)))
    return minimise_hamiltonian(a, b, lam, p_d[k], cap[k], e, voc, rb, pb_lo, c_i, wear, c,
                                r_sc, p_bp, eta)  # fmt: skip


class AECMSPolicy(KernelPolicy):
    """Causal adaptive ECMS (see the module doc)."""

    def __init__(self, lambda0, kp, ki, e_target, trip_end_stages):
        super().__init__()
        self.lambda0, self.kp, self.ki = lambda0, kp, ki
        self.e_target, self.trip_end_stages = e_target, trip_end_stages

    def reset(self, problem) -> None:
        st = problem.stages
        sc = problem.supercapacitor
        trip_start, t_rem = trip_end(st.dt, self.trip_end_stages)
        e_term = problem.e_sc_terminal_min + 1e-9 * sc.energy_max_j
        self._acc = np.zeros(1)
        self._kernel = _decide
        # with the wear in the objective a watt of battery power costs more than a watt: the
        # factor (SC energy priced in battery cost) and its gains scale by that price
        m = wear_price_factor(problem)
        self._args = (
            st.P_D, st.brake_cap, st.dt, self.e_target, sc.energy_upper_j - sc.energy_min_j,
            m * self.lambda0, m * self.kp, m * self.ki, self._acc, trip_start, e_term, t_rem,
            problem.current_weight, wear_args(problem), problem.plant,
        )  # fmt: skip
        self.info = {"lambda0": self.lambda0, "kp": self.kp, "ki": self.ki,
                     "wear_price_factor": m}  # fmt: skip
        self.warm_up(problem)
        self._acc[0] = 0.0  # the warm-up call must not count in the integral


def build(problem, *, lambda0, kp, ki, sc_target_soc, trip_end_stages) -> AECMSPolicy:
    lam0 = positive("aecms: lambda0", lambda0)
    for name, value in (("kp", kp), ("ki", ki)):
        positive(f"aecms: {name}", value, allow_zero=True)
    if not math.isfinite(lam0) or lam0 > 10.0:
        raise InvalidParameterError(f"aecms: lambda0={lambda0!r}; valid is 0 < lambda0 <= 10")
    return AECMSPolicy(
        lam0,
        float(kp),
        float(ki),
        sc_target_energy(problem, sc_target_soc, "aecms"),
        integer("aecms: trip_end_stages", trip_end_stages, minimum=0),
    )


register(
    "aecms",
    build,
    knows="causal",
    description="causal adaptive ECMS: each stage minimises its Hamiltonian, the equivalence "
    "factor follows the SC's state of energy (no preview)",
    options={
        "lambda0": (1.0, "equivalence factor s at the SC target energy [J battery / J SC]"),
        "kp": (0.25, "proportional gain of the factor on (E_target - E) / (E_max - E_min)"),
        "ki": (0.0, "integral gain (error times dt / 1000 s)"),
        "sc_target_soc": (None, "SC SoC the factor steers to (None: the terminal condition's)"),
        "trip_end_stages": (
            1,
            "last stages in which the SC's rate is capped so that it meets "
            "the terminal condition (0: never)",
        ),
    },  # fmt: skip
    formulation="aecms.md",
)
