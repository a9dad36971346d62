"""The stage physics of the plant (architecture.md section 4), in ONE place.

Everything that turns powers into currents, losses and state changes lives here: the simulator,
and later DP and the NLP, call these functions; nothing else writes these formulas again.

Conventions: SI units; power > 0 delivers to the DC bus (discharge), < 0 absorbs (charge).

* Thevenin source (battery: Voc, R; supercapacitor: V = sqrt(2E/C), ESR): terminal power
  P = V I - R I^2, so I = (V - sqrt(V^2 - 4 R P)) / (2 R), written in the cancellation-free form
  I = 2 P / (V + sqrt(V^2 - 4 R P)); internal (chemical) power V I.
* Converter: P_sc = P_cv / eta(|P_cv|) when discharging, P_sc = P_cv * eta(|P_cv|) when charging,
  eta piecewise linear over |P_cv|; the inverse (P_sc -> P_cv) is solved exactly per segment.
* :func:`plant_step` is one stage of the plant with the saturation rules of architecture.md section 4.

The scalar kernels are compiled with numba (``cache=True``), so that a plan of 10^5 stages is
simulated in well under a second and DP can evaluate 10^8 transitions per second.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

# Columns of the per-stage output of plant_step (one row per stage).
COLUMNS = (
    "P_cv_request",  # W, what the method asked for
    "P_cv",  # W, converter power at the bus side after saturation
    "P_sc",  # W, SC terminal power
    "I_sc",  # A
    "P_sc_int",  # W, SC internal power V I_sc (E_next = E - P_sc_int dt)
    "V_sc",  # V, SC internal voltage at the stage start
    "P_B",  # W, battery terminal power
    "I_B",  # A
    "P_chem",  # W, battery chemical power Voc I_B
    "Voc",  # V
    "R_B",  # Ohm
    "P_brake",  # W, friction braking at the bus side (regeneration refused)
    "shortfall",  # W, demand neither store could cover (a violation where > 0)
    "battery_loss",  # W, R I_B^2
    "sc_loss",  # W, R_sc I_sc^2
    "converter_loss",  # W, P_sc - P_cv (>= 0)
    "ledger_residual",  # J, per-stage energy ledger residual
    "clipped",  # 1.0 where the request was changed by the saturation rules
)
COL = {name: i for i, name in enumerate(COLUMNS)}
NCOL = len(COLUMNS)


# ----------------------------------------------------------------------------------------------
# Formulas. Written with plain arithmetic so that they also work on numpy arrays (and on CasADi
# symbols, for the NLP); compiled copies for the kernels are made with njit below.
# ----------------------------------------------------------------------------------------------
def source_current(p, v, r):
    """Current [A] of a Thevenin source (open-circuit voltage v [V], resistance r [Ohm]) that
    delivers terminal power p [W]. Callers keep v^2 >= 4 r p; a discriminant that rounding made
    slightly negative counts as 0 ((d + |d|) / 2 is max(d, 0) in plain arithmetic)."""
    d = v * v - 4.0 * r * p
    return 2.0 * p / (v + (0.5 * (d + abs(d))) ** 0.5)


def terminal_power(i, v, r):
    """Terminal power [W] of a Thevenin source at current i [A]: v i - r i^2."""
    return v * i - r * i * i


def sc_voltage(e, c):
    """Internal voltage [V] of an ideal capacitance c [F] holding energy e [J]."""
    return (2.0 * e / c) ** 0.5


def sc_energy(v, c):
    """Energy [J] of an ideal capacitance c [F] at voltage v [V]."""
    return 0.5 * c * v * v


_terminal_power = njit(cache=True)(terminal_power)
_sc_voltage = njit(cache=True)(sc_voltage)


_source_current = njit(cache=True)(source_current)


@njit(cache=True)
def converter_sc_power(p_cv, p_bp, eta):
    """SC-side power [W] for bus-side converter power p_cv [W] (eta over |p_cv|)."""
    e = np.interp(abs(p_cv), p_bp, eta)
    if p_cv >= 0.0:
        return p_cv / e
    return p_cv * e


@njit(cache=True)
def converter_bus_power(p_sc, p_bp, eta):
    """Bus-side converter power [W] for SC-side power p_sc [W]: the exact inverse of
    converter_sc_power (eta is linear in |p_cv| on each segment)."""
    n = p_bp.size
    if p_sc >= 0.0:
        # P_cv / eta(P_cv) = p_sc  ->  on a segment eta = eta_i + s (P - p_i)
        for i in range(n - 1):
            if p_sc <= p_bp[i + 1] / eta[i + 1]:
                s = (eta[i + 1] - eta[i]) / (p_bp[i + 1] - p_bp[i])
                b = eta[i] - s * p_bp[i]
                return p_sc * b / (1.0 - s * p_sc)
        return p_sc * eta[n - 1]
    a = -p_sc
    # |P_cv| eta(|P_cv|) = a  ->  s P^2 + b P - a = 0
    for i in range(n - 1):
        if a <= p_bp[i + 1] * eta[i + 1]:
            s = (eta[i + 1] - eta[i]) / (p_bp[i + 1] - p_bp[i])
            b = eta[i] - s * p_bp[i]
            d = b * b + 4.0 * s * a
            if d < 0.0:
                d = 0.0
            return -2.0 * a / (b + d**0.5)
    return -a / eta[n - 1]


@njit(cache=True)
def sc_internal_from_terminal(p_sc, e, c, r_sc):
    """SC internal power V I_sc [W] (E_next = E - P_sc_int dt) for SC terminal power p_sc [W]
    at SC energy e [J]."""
    v = _sc_voltage(e, c)
    return v * _source_current(p_sc, v, r_sc)


@njit(cache=True)
def sc_internal_power(u, e, c, r_sc, p_bp, eta):
    """SC internal power V I_sc [W] for a bus-side converter power u [W] at SC energy e [J]:
    the plant's own chain, converter then ESR."""
    return sc_internal_from_terminal(converter_sc_power(u, p_bp, eta), e, c, r_sc)


@njit(cache=True)
def sc_bus_request(p_int, e, c, r_sc, p_bp, eta):
    """Bus-side converter power [W] that makes the SC deliver internal power p_int [W] at SC
    energy e [J]: the exact inverse of sc_internal_power (where the root is real)."""
    v = _sc_voltage(e, c)
    return converter_bus_power(_terminal_power(p_int / v, v, r_sc), p_bp, eta)


@njit(cache=True)
def sc_bus_power_limits(e, dt, c, r_sc, e_min, e_max, i_max, p_bp, eta, p_rated):
    """Interval [lo, hi] of bus-side converter power [W] the SC can serve in one stage of
    duration dt [s] from energy e [J]: energy window, current limit, real root, converter rating."""
    v = _sc_voltage(e, c)
    pi_hi = min((e - e_min) / dt, v * i_max, v * v / (2.0 * r_sc))
    pi_lo = max((e - e_max) / dt, -v * i_max)
    if pi_hi < pi_lo:
        pi_hi = pi_lo
    i_hi = pi_hi / v
    i_lo = pi_lo / v
    hi = converter_bus_power(_terminal_power(i_hi, v, r_sc), p_bp, eta)
    lo = converter_bus_power(_terminal_power(i_lo, v, r_sc), p_bp, eta)
    return max(lo, -p_rated), min(hi, p_rated)


@njit(cache=True)
def battery_power_limits(soc, dt, voc, r, q_as, i_dis_max, i_chg_max, soc_min, soc_max):
    """Interval [lo, hi] of battery terminal power [W] in one stage: current limits, SoC window
    (q_as: capacity [A s]) and the real root; returns (lo, hi, i_lo, i_hi)."""
    i_hi = min(i_dis_max, (soc - soc_min) * q_as / dt, voc / (2.0 * r))
    i_lo = max(-i_chg_max, (soc - soc_max) * q_as / dt)
    if i_hi < i_lo:
        i_hi = i_lo
    return _terminal_power(i_lo, voc, r), _terminal_power(i_hi, voc, r), i_lo, i_hi


class PlantParameters(NamedTuple):
    """The plant's parameters, built once per problem (``PowerSplitProblem.plant``) and passed
    as one argument to the compiled stage functions, which read them by name (numba compiles
    a NamedTuple's fields as a typed record). A new plant parameter is a new field here and a
    value in ``PowerSplitProblem.plant``; no method changes. architecture.md section 4."""

    soc_breakpoints: np.ndarray  # battery SoC table breakpoints [-]
    ocv_v: np.ndarray  # open-circuit voltage at the breakpoints [V]
    resistance_ohm: np.ndarray  # internal resistance at the breakpoints [Ohm]
    capacity_as: float  # battery capacity [A s]
    max_discharge_a: float  # battery discharge current limit [A]
    max_charge_a: float  # battery charge current limit [A] (> 0)
    soc_min: float  # the problem's battery SoC window [-]
    soc_max: float
    capacitance_f: float  # SC bank [F]
    esr_ohm: float  # SC bank series resistance [Ohm]
    energy_min_j: float  # the problem's SC energy window [J]
    energy_upper_j: float
    sc_max_current_a: float  # SC current limit [A]
    converter_power_w: np.ndarray  # converter map: |P_cv| breakpoints [W]
    converter_efficiency: np.ndarray  # efficiency at the breakpoints [-]
    converter_rated_w: float  # converter rating [W]


def compiled_entry(dispatcher, *example_args):
    """The compiled entry point of a numba function for the types of ``example_args`` (compiled
    here if needed): called from Python once per stage, it skips numba's per-call type
    dispatch, which is slow for a PlantParameters argument (a NamedTuple; BENCHMARKS.md).
    The dispatcher itself where no exact overload is found."""
    from numba import typeof

    dispatcher(*example_args)
    sig = tuple(typeof(a) for a in example_args)
    cres = dispatcher.overloads.get(sig)
    return dispatcher if cres is None else cres.entry_point


@njit(cache=True)
def battery_stage_limits(plant, soc, dt):
    """(Voc [V], R [Ohm], P_B,min, P_B,max [W], the currents at them [A]) of the battery at SoC
    ``soc`` over a stage of ``dt`` [s]: current limits, real root and SoC window."""
    voc = np.interp(soc, plant.soc_breakpoints, plant.ocv_v)
    r = np.interp(soc, plant.soc_breakpoints, plant.resistance_ohm)
    pb_lo, pb_hi, i_lo, i_hi = battery_power_limits(
        soc, dt, voc, r, plant.capacity_as, plant.max_discharge_a, plant.max_charge_a,
        plant.soc_min, plant.soc_max,
    )  # fmt: skip
    return voc, r, pb_lo, pb_hi, i_lo, i_hi


@njit(cache=True)
def sc_stage_limits(plant, e, dt):
    """(lo, hi): the bus-side converter requests [W] the SC can serve at energy ``e`` over a
    stage of ``dt`` [s] (window, current limit, real root, converter rating)."""
    return sc_bus_power_limits(
        e, dt, plant.capacitance_f, plant.esr_ohm, plant.energy_min_j, plant.energy_upper_j,
        plant.sc_max_current_a, plant.converter_power_w, plant.converter_efficiency,
        plant.converter_rated_w,
    )  # fmt: skip


@njit(cache=True)
def plant_step(soc, e, u_req, brake_req, p_d, brake_cap, dt, plant, out, k):
    """One stage of the plant (architecture.md section 4, formulations/plant.md) with the
    saturation rules; ``plant`` is the problem's PlantParameters.

    Writes row k of ``out`` (columns :data:`COLUMNS`) and returns (soc_next, e_next).
    """
    return _step(soc, e, u_req, brake_req, p_d, brake_cap, dt, *_fields(plant), out, k)


@njit(cache=True)
def _fields(plant):
    """The record's fields in _step's order (here only: plant_step and run_plan unpack the
    record once and pass its fields on)."""
    return (plant.soc_breakpoints, plant.ocv_v, plant.resistance_ohm, plant.capacity_as,
            plant.max_discharge_a, plant.max_charge_a, plant.soc_min, plant.soc_max,
            plant.capacitance_f, plant.esr_ohm, plant.energy_min_j, plant.energy_upper_j,
            plant.sc_max_current_a, plant.converter_power_w, plant.converter_efficiency,
            plant.converter_rated_w)  # fmt: skip


@njit(cache=True)
def _step(soc, e, u_req, brake_req, p_d, brake_cap, dt, soc_bp, voc_tab, r_tab, q_as,
          i_dis_max, i_chg_max, soc_min, soc_max, c, r_sc, e_min, e_max, i_sc_max, p_bp, eta,
          p_rated, out, k):  # fmt: skip
    """plant_step with the record's fields as arguments (private to this module: every caller
    outside it passes the record)."""
    row = out[k]
    row[:] = 0.0
    tol = 1e-9 * (abs(u_req) + abs(p_d) + 1.0)
    # --- supercapacitor and converter: clip the request to what the SC can serve --------------
    lo, hi = sc_bus_power_limits(e, dt, c, r_sc, e_min, e_max, i_sc_max, p_bp, eta, p_rated)
    u = min(max(u_req, lo), hi)
    clipped = abs(u - u_req) > tol
    brake = min(max(brake_req, 0.0), brake_cap)
    # --- battery covers the rest -------------------------------------------------------------
    voc = np.interp(soc, soc_bp, voc_tab)
    r = np.interp(soc, soc_bp, r_tab)
    pb_lo, pb_hi, i_lo, i_hi = battery_power_limits(
        soc, dt, voc, r, q_as, i_dis_max, i_chg_max, soc_min, soc_max
    )
    shortfall = 0.0
    p_b = p_d - u + brake
    if p_b < pb_lo:
        # regeneration neither store can take goes to the friction brakes ...
        extra = min(pb_lo - p_b, brake_cap - brake)
        brake += extra
        p_b += extra
        if p_b < pb_lo - tol:
            # ... and an SC discharge the bus cannot absorb is reduced
            u = p_d + brake - pb_lo
            clipped = True
        if p_b < pb_lo:
            p_b = pb_lo
    elif p_b > pb_hi:
        if brake > 0.0:  # a brake request while the battery is short: brake less
            less = min(brake, p_b - pb_hi)
            brake -= less
            p_b -= less
        if p_b > pb_hi:  # a demand the battery cannot cover either: a violation
            shortfall = p_b - pb_hi
            p_b = pb_hi
    # --- states and losses -------------------------------------------------------------------
    v = _sc_voltage(e, c)
    p_sc = converter_sc_power(u, p_bp, eta)
    i_sc = _source_current(p_sc, v, r_sc)
    p_int = v * i_sc
    # the SC window by construction: the limits above keep E_next inside it up to the rounding
    # of the inverse chain (u -> P_sc -> I_sc); that rounding is taken off here, never more
    e_next = e - p_int * dt
    if (e_next < e_min or e_next > e_max) and dt > 0.0:
        e_next = min(max(e_next, e_min), e_max)
        p_int = (e - e_next) / dt
        i_sc = p_int / v
    if p_b == pb_hi:
        i_b = i_hi
    elif p_b == pb_lo:
        i_b = i_lo
    else:
        i_b = _source_current(p_b, voc, r)
    p_chem = voc * i_b
    loss_b = r * i_b * i_b
    loss_sc = r_sc * i_sc * i_sc
    loss_cv = p_sc - u
    ledger = (p_chem + p_int - (p_d - shortfall + brake + loss_b + loss_sc + loss_cv)) * dt
    row[0] = u_req
    row[1] = u
    row[2] = p_sc
    row[3] = i_sc
    row[4] = p_int
    row[5] = v
    row[6] = p_b
    row[7] = i_b
    row[8] = p_chem
    row[9] = voc
    row[10] = r
    row[11] = brake
    row[12] = shortfall
    row[13] = loss_b
    row[14] = loss_sc
    row[15] = loss_cv
    row[16] = ledger
    row[17] = 1.0 if clipped else 0.0
    return soc - i_b * dt / q_as, e_next


@njit(cache=True)
def run_plan(soc0, e0, u_req, brake_req, p_d, brake_cap, dt, plant, out, soc, e):
    """Simulate an open-loop plan over all stages; fills out (N x NCOL), soc and e (N + 1)."""
    _run(soc0, e0, u_req, brake_req, p_d, brake_cap, dt, *_fields(plant), out, soc, e)


@njit(cache=True)
def _run(soc0, e0, u_req, brake_req, p_d, brake_cap, dt, soc_bp, voc_tab, r_tab, q_as,
         i_dis_max, i_chg_max, soc_min, soc_max, c, r_sc, e_min, e_max, i_sc_max, p_bp, eta,
         p_rated, out, soc, e):  # fmt: skip
    """run_plan's loop with the record's fields as arguments: arrays that arrive as arguments
    are borrowed, with no reference counting per stage, which reading them from a tuple inside
    the loop costs (BENCHMARKS.md, simulate: the A/B)."""
    soc[0] = soc0
    e[0] = e0
    for k in range(p_d.size):
        soc[k + 1], e[k + 1] = _step(soc[k], e[k], u_req[k], brake_req[k], p_d[k], brake_cap[k],
                                     dt[k], soc_bp, voc_tab, r_tab, q_as, i_dis_max, i_chg_max,
                                     soc_min, soc_max, c, r_sc, e_min, e_max, i_sc_max, p_bp,
                                     eta, p_rated, out, k)  # fmt: skip


def objective_j(out, dt, current_weight, wear_weight=0.0, battery=None):
    """The problem's objective [J] of plant rows ``out`` (plant_step's columns) over stages of
    duration dt [s]: sum (P_chem + c_I I_B^2) dt, plus w times the battery's wear [%] where
    the wear weight w [J per %] is not 0 (architecture.md section 4, formulations/ageing.md);
    ``battery`` (its cycle-life model) is needed then."""
    j = float(np.dot(out[:, COL["P_chem"]] + current_weight * out[:, COL["I_B"]] ** 2, dt))
    if wear_weight:
        j += wear_weight * float(battery.wear_pct(out[:, COL["I_B"]], dt).sum())
    return j


@njit(cache=True)
def sc_internal_power_de(u, e, c, r_sc, p_bp, eta):
    """d P_sc_int / d E [W/J] at a fixed bus-side request u [W] (the SC terminal power is then
    fixed by the converter): with I = I_sc, V = sqrt(2E/C) and D = V - 2 R_sc I the root,
    d(V I)/dV = -2 R_sc I^2 / D and dV/dE = 1 / (C V). The ECMS costate equation uses it;
    tests check it against CasADi's derivative of :func:`sc_internal_power_sym`."""
    v = _sc_voltage(e, c)
    i = _source_current(converter_sc_power(u, p_bp, eta), v, r_sc)
    d = v - 2.0 * r_sc * i
    if d <= 0.0:
        return -np.inf
    return -2.0 * r_sc * i * i / (d * c * v)


# ----------------------------------------------------------------------------------------------
# Symbolic versions for CasADi (the NLP and the ECMS Hamiltonian). The Thevenin formulas above
# are plain arithmetic and are used on CasADi symbols as they are; what numba evaluates with
# np.interp and branches is written here once with CasADi's operations.
# ----------------------------------------------------------------------------------------------
def _softplus(y, w):
    """max(y, 0) rounded over a width w (w log(1 + e^(y/w)), overflow-free); w = 0: exact."""
    import casadi as ca

    if w <= 0.0:
        return ca.fmax(y, 0.0)
    return ca.fmax(y, 0.0) + w * ca.log1p(ca.exp(-ca.fabs(y) / w))


def interp_sym(x, bp, values, smooth: float = 0.0):
    """np.interp(x, bp, values) as a CasADi expression (elementwise on vectors): a sum of
    hinge terms at the breakpoints, held constant beyond both ends. With ``smooth`` > 0 each
    hinge is rounded over that width in x (the NLP needs second derivatives); the rounding
    raises the value by at most smooth ln 2 times the slope change at each breakpoint."""
    bp = np.asarray(bp, dtype=float)
    values = np.asarray(values, dtype=float)
    slopes = np.diff(values) / np.diff(bp)
    changes = np.concatenate([[slopes[0]], np.diff(slopes), [-slopes[-1]]])
    out = values[0] + 0.0 * x
    for p, ds in zip(bp, changes):
        if ds != 0.0:
            out = out + ds * _softplus(x - p, smooth)
    return out


def converter_sc_power_sym(p_cv, p_bp, eta):
    """converter_sc_power as a CasADi expression (exact: a branch at 0, kinks at the
    breakpoints)."""
    import casadi as ca

    e = interp_sym(ca.fabs(p_cv), p_bp, eta)
    return ca.if_else(p_cv >= 0, p_cv / e, p_cv * e)


def converter_sc_power_split_sym(p_dis, p_chg, p_bp, eta, smooth: float = 0.0):
    """SC-side power [W] for a bus-side power written as P_cv = p_dis - p_chg with both >= 0:
    p_dis / eta(p_dis) - p_chg eta(p_chg). Equal to converter_sc_power where one part is 0,
    with no branch at P_cv = 0 (the map's corner); ``smooth`` [W] rounds the efficiency's
    kinks (:func:`interp_sym`) so that the NLP has second derivatives."""
    return p_dis / interp_sym(p_dis, p_bp, eta, smooth) - p_chg * interp_sym(
        p_chg, p_bp, eta, smooth
    )


def sc_internal_power_sym(u, e, c, r_sc, p_bp, eta):
    """sc_internal_power as a CasADi expression (the plant's chain: converter, then ESR)."""
    v = sc_voltage(e, c)
    return v * source_current(converter_sc_power_sym(u, p_bp, eta), v, r_sc)
