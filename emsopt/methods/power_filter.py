"""``power_filter`` and ``power_filter_zero_phase``: the demanded-power filter (seed section 3.4,
whose text our copy lacks; built after the frequency-split strategies of the literature, see
``formulations/power_filter.md``).

The battery takes a low-pass-filtered demand plus the power that steers the SC energy back to
its reference; the SC takes the rest:

* ``power_filter`` (causal): a first-order low-pass y_k = y_{k-1} + a_k (P_D,k - y_{k-1}),
  a_k = dt_k / (tau + dt_k) (backward Euler, stable for any dt), started at the auxiliary load.
* ``power_filter_zero_phase`` (knows the route): the same filter run forward and then backward
  over the route's demand, so that the battery share has no lag.

SoC feedback (both): the SC internal power is corrected by c_k = (E_ref,k - E_k) / soc_tau
(> 0: the battery recharges the SC), where E_ref,k = E_target - kinetic_reserve * E_kin(v_k)
keeps room for the braking energy of the present speed (E_kin = M (1 + delta) v^2 / 2), never
below the window's bottom. Over the last ``trip_end_stages`` stages the SC's internal power is
at most (E_k - E_terminal) / (time left), the rate that reaches the terminal energy at the
trip's end (the one thing these policies know of the route's end), so that a charge-sustaining
problem ends charge-sustained.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._validate import fraction, integer, positive
from ..physics import sc_internal_from_terminal
from . import register
from ._heuristic import internal_power_request, sc_target_energy, trip_end
from .policies import KernelPolicy


def low_pass(p_d, dt, tau_s: float, initial: float) -> np.ndarray:
    """First-order low-pass of p_d [W] over stages of duration dt [s], time constant tau_s [s]:
    y_k = y_{k-1} + dt_k / (tau_s + dt_k) (p_k - y_{k-1}), y_{-1} = initial. y_k depends on
    p_0..p_k only (causal)."""
    p_d = np.asarray(p_d, dtype=float)
    a = np.asarray(dt, dtype=float) / (tau_s + np.asarray(dt, dtype=float))
    y = np.empty_like(p_d)
    prev = float(initial)
    for k in range(p_d.size):
        prev += a[k] * (p_d[k] - prev)
        y[k] = prev
    return y


def zero_phase(p_d, dt, tau_s: float) -> np.ndarray:
    """The low-pass run forward, then backward over its own output (no phase lag; each pass
    starts at its first sample)."""
    p_d = np.asarray(p_d, dtype=float)
    fwd = low_pass(p_d, dt, tau_s, p_d[0])
    return low_pass(fwd[::-1], np.asarray(dt)[::-1], tau_s, fwd[-1])[::-1]


@njit(cache=True)
def _decide(k, soc, e, p_sc, p_d, dt, e_ref, t_rem, trip_start, e_term, soc_tau, plant):
    c, r_sc = plant.capacitance_f, plant.esr_ohm
    p_int = sc_internal_from_terminal(p_sc[k], e, c, r_sc) - (e_ref[k] - e) / soc_tau
    if k >= trip_start:  # at most the rate that reaches the terminal energy at the trip's end
        p_int = min(p_int, (e - e_term) / t_rem[k])
    return internal_power_request(p_int, p_d[k], soc, e, dt[k], plant)


class PowerFilterPolicy(KernelPolicy):
    """Low-pass battery share with SC SoC feedback (see the module doc)."""

    def __init__(self, *, zero_phase, tau_s, soc_tau_s, e_target, kinetic_reserve,
                 trip_end_stages):  # fmt: skip
        super().__init__()
        self.zero_phase = zero_phase
        self.tau_s = tau_s
        self.soc_tau_s = soc_tau_s
        self.e_target = e_target
        self.kinetic_reserve = kinetic_reserve
        self.trip_end_stages = trip_end_stages

    def reset(self, problem) -> None:
        st = problem.stages
        if self.zero_phase:
            self.battery_share_w = zero_phase(st.P_D, st.dt, self.tau_s)
        else:
            self.battery_share_w = low_pass(st.P_D, st.dt, self.tau_s, st.P_aux[0])
        conv = problem.powertrain.converter
        p_sc = np.array([conv.sc_power(u) for u in st.P_D - self.battery_share_w])
        veh = problem.powertrain.vehicle
        e_kin = 0.5 * veh.mass_kg * (1.0 + veh.rotating_mass_factor) * st.v**2
        e_floor = problem.supercapacitor.energy_min_j
        self.e_ref_j = np.maximum(self.e_target - self.kinetic_reserve * e_kin, e_floor)
        trip_start, t_rem = trip_end(st.dt, self.trip_end_stages)
        e_term = problem.e_sc_terminal_min + 1e-9 * problem.supercapacitor.energy_max_j
        self._kernel = _decide
        self._args = (
            p_sc, st.P_D, st.dt, self.e_ref_j, t_rem, trip_start, e_term, self.soc_tau_s,
            problem.plant,
        )  # fmt: skip
        self.info = {"tau_s": self.tau_s, "soc_tau_s": self.soc_tau_s}
        self.warm_up(problem)


def _build(problem, zero, name, tau_s, soc_tau_s, sc_target_soc, kinetic_reserve,
           trip_end_stages):  # fmt: skip
    return PowerFilterPolicy(
        zero_phase=zero,
        tau_s=positive(f"{name}: tau_s", tau_s),
        soc_tau_s=positive(f"{name}: soc_tau_s", soc_tau_s),
        e_target=sc_target_energy(problem, sc_target_soc, name),
        kinetic_reserve=fraction(f"{name}: kinetic_reserve", kinetic_reserve, high=2.0),
        trip_end_stages=integer(f"{name}: trip_end_stages", trip_end_stages, minimum=0),
    )


def build_causal(problem, **options) -> PowerFilterPolicy:
    return _build(problem, False, "power_filter", **options)


def build_zero_phase(problem, **options) -> PowerFilterPolicy:
    return _build(problem, True, "power_filter_zero_phase", **options)


OPTIONS = {
    "tau_s": (30.0, "time constant of the first-order low-pass [s]"),
    "soc_tau_s": (60.0, "time constant of the SC energy feedback [s]"),
    "sc_target_soc": (None, "SC SoC at standstill (None: the terminal condition's)"),
    "kinetic_reserve": (0.5, "share of the kinetic energy kept free in the SC while moving "
                        "(0: a constant reference)"),
    "trip_end_stages": (1, "last stages in which the SC's rate is capped so that it meets "
                        "the terminal condition (0: never)"),
}  # fmt: skip

register(
    "power_filter",
    build_causal,
    knows="causal",
    description="thesis 3.4: battery takes the low-pass-filtered demand plus SC SoC feedback, "
    "SC the rest (causal first-order filter)",
    options=OPTIONS,
    formulation="power_filter.md",
)
register(
    "power_filter_zero_phase",
    build_zero_phase,
    knows="route",
    description="the demanded-power filter run forward and backward over the route (no lag)",
    options=OPTIONS,
    formulation="power_filter.md",
)
