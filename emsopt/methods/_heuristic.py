"""What the rule-based policies (moving_average, power_filter) share.

* :func:`internal_power_request`: the bus-side converter request for a wanted SC internal
  power, moved into what the battery and the SC can do in this stage (battery limits first,
  so that the SC helps where the battery cannot; then the SC's own interval, which the plant
  would enforce anyway).
* :func:`sc_target_energy`: the SC energy a policy steers to, from an option or from the
  problem's terminal condition, with a clear error outside the SC window.
* the policies they return are :class:`~emsopt.methods.policies.KernelPolicy` (one compiled
  decision function per stage).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import InvalidParameterError
from ..physics import battery_power_limits, battery_stage_limits, sc_bus_request, sc_stage_limits


@njit(cache=True)
def internal_power_request(p_int, p_d, soc, e, dt, plant):
    """The bus-side converter request [W] for SC internal power p_int [W] at SC energy e, moved
    into what this stage allows: first into [P_D - P_B,max, P_D - P_B,min] (the battery's
    interval at SoC ``soc``), then into the SC's interval [lo, hi] (which wins where they
    clash). ``plant`` is ``PowerSplitProblem.plant`` (physics.PlantParameters)."""
    u = sc_bus_request(p_int, e, plant.capacitance_f, plant.esr_ohm, plant.converter_power_w,
                       plant.converter_efficiency)  # fmt: skip
    _, _, pb_lo, pb_hi, _, _ = battery_stage_limits(plant, soc, dt)
    u = min(max(u, p_d - pb_hi), p_d - pb_lo)
    lo, hi = sc_stage_limits(plant, e, dt)
    return min(max(u, lo), hi)


def trip_end(dt, trip_end_stages: int) -> tuple[int, np.ndarray]:
    """(first stage of the trip's end, time left [s] from each stage's start): the trip's end
    is the last ``trip_end_stages`` stages counted in the route's typical (median) stage
    duration, so that a last stage much shorter than the others (a 0.25 s remainder of a
    time discretisation) does not leave a policy one sub-second stage to meet its terminal
    condition: the end then starts where at least that much time is left. 0 stages: never
    (the route's length)."""
    dt = np.asarray(dt, dtype=float)
    t_rem = np.cumsum(dt[::-1])[::-1]
    if not trip_end_stages:
        return dt.size, t_rem
    need = trip_end_stages * float(np.median(dt)) * (1.0 - 1e-9)
    # the latest stage from whose start at least `need` seconds are left (t_rem falls with k)
    start = int(np.searchsorted(-t_rem, -need, side="right")) - 1
    return min(max(start, 0), max(dt.size - trip_end_stages, 0)), t_rem


def battery_current_power_limits(problem) -> tuple[float, float]:
    """Battery terminal power interval [W] of its current limits (and real root) at the
    initial SoC's Voc and R, without the SoC window: what a prediction can count on the battery
    for at any stage."""
    bat = problem.battery
    soc = problem.soc_batt_initial
    lo, hi, _, _ = battery_power_limits(
        soc, 1.0, float(bat.ocv(soc)), float(bat.resistance(soc)), bat.capacity_as,
        bat.max_discharge_current_a, bat.max_charge_current_a, -np.inf, np.inf,
    )  # fmt: skip
    return lo, hi


def sc_target_energy(problem, sc_target_soc, method: str) -> float:
    """SC energy target [J]: ``sc_target_soc`` (energy-based SoC, inside the problem's SC
    window) or, when None, the terminal condition's (sustain: the initial energy; full: the
    window's top; free: the initial energy)."""
    sc = problem.supercapacitor
    if sc_target_soc is None:
        if problem.terminal_sc == "full":
            return sc.energy_upper_j
        return problem.e_sc_initial
    lo, hi = problem.soc_sc_window
    try:
        x = float(sc_target_soc)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"{method}: sc_target_soc={sc_target_soc!r} is not a number; valid is {lo}..{hi}"
        ) from None
    if not lo <= x <= hi:
        raise InvalidParameterError(
            f"{method}: sc_target_soc={sc_target_soc!r} is outside the SC window {lo}..{hi}"
        )
    return sc.energy(x)


def horizon_option(method: str, name: str, value) -> int:
    """A horizon in stages: an integer >= 1 (longer than the route is fine and clipped)."""
    ok = isinstance(value, (int, np.integer, float)) and not isinstance(value, bool)
    if ok:
        ok = float(value).is_integer() and value >= 1
    if not ok:
        raise InvalidParameterError(
            f"{method}: {name}={value!r}; valid is a whole number of stages >= 1 "
            "(a horizon longer than the route is clipped to it)"
        )
    return int(value)
