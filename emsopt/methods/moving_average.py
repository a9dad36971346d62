"""``moving_average``: the thesis's look-ahead moving-average algorithm (seed section 3.3,
figures 3.1 to 3.3, eqs. 3.4 to 3.6). The mathematics and every choice the thesis leaves open:
``formulations/moving_average.md``.

Per stage k (closed loop, the plant's state is known):

1. Battery share: the time-weighted mean <P_D>_k of the demand over a window of
   ``battery_horizon`` stages starting at k, kept inside k's part of the route (parts of
   ``route_horizon`` stages); near a part's end the window keeps its length and reaches back.
   SC share: r_k = P_D,k - <P_D>_k (eq. 3.4). Both are state-independent: computed in reset().
2. SC discharge and recharge control (fig. 3.3): the SC energy is predicted over the next
   ``recharge_horizon`` stages with the SC taking r_j, through the plant's converter and ESR
   (eq. 3.6 with the plant's own maps). A constant correction c of the SC's internal power is
   chosen, the smallest that keeps the prediction above E_min (the 25 % rule), brings it to the
   target at the horizon's end (recharge) and, with ``discharge_ahead``, keeps it below E_max
   before coming braking (discharge first, so the SC can take all the braking energy; the
   100 % rule). Where these clash, the earliest event wins.
3. P_B = <P_D> + P_add (eq. 3.5): the request is P_cv = converter power for the SC internal
   power P_int(r_k) - c, moved into the battery's and the SC's limits of the stage.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import UnknownNameError
from ..physics import sc_internal_from_terminal
from . import register
from ._heuristic import (
    battery_current_power_limits,
    horizon_option,
    internal_power_request,
    sc_target_energy,
)
from .policies import KernelPolicy

#: Thesis table 3.5, in its order: (battery power, SC recharge, total route) horizons in stages.
PRESETS = {
    "thesis-1": (110, 80, 270),
    "thesis-2": (270, 270, 270),
    "thesis-3": (50, 20, 100),
}


def moving_average_demand(p_d, dt, battery_horizon: int, route_horizon: int) -> np.ndarray:
    """<P_D>_k [W]: time-weighted mean of p_d over ``battery_horizon`` stages from k, inside
    k's part (parts of ``route_horizon`` stages); near a part's end the window reaches back so
    that it keeps its length (never shorter than the part)."""
    p_d = np.asarray(p_d, dtype=float)
    dt = np.asarray(dt, dtype=float)
    n = p_d.size
    k = np.arange(n)
    start = (k // route_horizon) * route_horizon
    stop = np.minimum(start + route_horizon, n)
    b = np.minimum(k + battery_horizon, stop)
    a = np.maximum(start, b - battery_horizon)
    ce = np.concatenate(([0.0], np.cumsum(p_d * dt)))
    ct = np.concatenate(([0.0], np.cumsum(dt)))
    return (ce[b] - ce[a]) / (ct[b] - ct[a])


@njit(cache=True)
def sc_correction(k, e, p_sc, dt, n_r, e_target, discharge_ahead, c, r_sc, e_min, e_max):
    """Constant correction [W] of the SC internal power (> 0: charge more, from the battery)
    from the predicted SC energy over stages k .. k + n_r - 1 with the SC delivering terminal
    power p_sc[j] (the converter's SC side of its share r_j):
    the smallest |c| with E_j + c T_j >= E_min for every j, E_end + c T >= e_target and (with
    discharge_ahead, else only for j = k) E_j + c T_j <= E_max; T_j is the time from the
    start of stage k to the end of stage j. Where no c meets all, the earliest stage's wins."""
    n = p_sc.size
    end = min(k + n_r, n)
    energy = e
    t = 0.0
    lower = -np.inf
    lower_at = n
    upper = np.inf
    upper_at = n
    for j in range(k, end):
        energy -= sc_internal_from_terminal(p_sc[j], max(energy, e_min), c, r_sc) * dt[j]
        t += dt[j]
        need = (e_min - energy) / t
        if need > lower:
            lower = need
            lower_at = j
        if discharge_ahead or j == k:
            room = (e_max - energy) / t
            if room < upper:
                upper = room
                upper_at = j
    need = (e_target - energy) / t
    if need > lower:
        lower = need
        lower_at = end - 1
    if lower <= upper:
        if lower > 0.0:
            return lower
        if upper < 0.0:
            return upper
        return 0.0
    return lower if lower_at <= upper_at else upper


@njit(cache=True)
def _decide(k, soc, e, p_sc, p_d, dt, n_r, e_target, discharge_ahead, plant):
    c, r_sc = plant.capacitance_f, plant.esr_ohm
    e_min, e_max = plant.energy_min_j, plant.energy_upper_j
    corr = sc_correction(k, e, p_sc, dt, n_r, e_target, discharge_ahead, c, r_sc, e_min, e_max)
    p_int = sc_internal_from_terminal(p_sc[k], e, c, r_sc) - corr
    return internal_power_request(p_int, p_d[k], soc, e, dt[k], plant)


class MovingAveragePolicy(KernelPolicy):
    """The thesis's moving-average algorithm as a closed-loop Policy (see the module doc)."""

    def __init__(self, battery_horizon, recharge_horizon, route_horizon, e_target,
                 discharge_ahead):  # fmt: skip
        super().__init__()
        self.battery_horizon = battery_horizon
        self.recharge_horizon = recharge_horizon
        self.route_horizon = route_horizon
        self.e_target = e_target
        self.discharge_ahead = bool(discharge_ahead)

    def reset(self, problem) -> None:
        st = problem.stages
        self.average_demand_w = moving_average_demand(
            st.P_D, st.dt, self.battery_horizon, self.route_horizon
        )
        # the battery's share within its current limits; the SC is predicted to take the rest
        lo, hi = battery_current_power_limits(problem)
        self.sc_share_w = st.P_D - np.clip(self.average_demand_w, lo, hi)
        p_sc = np.array([problem.powertrain.converter.sc_power(u) for u in self.sc_share_w])
        self._kernel = _decide
        self._args = (
            p_sc, st.P_D, st.dt, self.recharge_horizon, self.e_target,
            self.discharge_ahead, problem.plant,
        )  # fmt: skip
        self.info = {
            "battery_horizon": self.battery_horizon,
            "recharge_horizon": self.recharge_horizon,
            "route_horizon": self.route_horizon,
            "sc_target_soc": self.e_target / problem.supercapacitor.energy_max_j,
        }
        self.warm_up(problem)


def build(problem, *, preset, battery_horizon, recharge_horizon, route_horizon, sc_target_soc,
          discharge_ahead) -> MovingAveragePolicy:  # fmt: skip
    """The Policy for ``problem``; explicit horizons override the preset's."""
    try:
        defaults = PRESETS[preset]
    except (KeyError, TypeError):
        raise UnknownNameError(
            f"moving_average: unknown preset {preset!r}; presets are: "
            + ", ".join(f"{k} {v}" for k, v in PRESETS.items())
        ) from None
    given = (battery_horizon, recharge_horizon, route_horizon)
    names = ("battery_horizon", "recharge_horizon", "route_horizon")
    nb, nr, nt = (
        horizon_option("moving_average", name, d if g is None else g)
        for name, g, d in zip(names, given, defaults)
    )
    e_target = sc_target_energy(problem, sc_target_soc, "moving_average")
    return MovingAveragePolicy(nb, nr, nt, e_target, discharge_ahead)


register(
    "moving_average",
    build,
    knows="lookahead",
    description="thesis 3.3: battery takes the look-ahead moving average of the demand, SC the "
    "rest, with look-ahead SC recharge/discharge control",
    options={
        "preset": (
            "thesis-1",
            "horizons of thesis table 3.5: thesis-1 (110, 80, 270), "
            "thesis-2 (270, 270, 270), thesis-3 (50, 20, 100) stages",
        ),
        "battery_horizon": (None, "stages averaged for the battery power (None: the preset's)"),
        "recharge_horizon": (
            None,
            "stages over which the SC energy is predicted and steered (None: the preset's)",
        ),
        "route_horizon": (
            None,
            "stages per route part, each averaged on its own (None: the "
            "preset's; longer than the route: one part)",
        ),
        "sc_target_soc": (
            None,
            "SC SoC at each recharge horizon's end (None: the terminal condition's)",
        ),
        "discharge_ahead": (
            True,
            "discharge the SC ahead of braking it could not take when full (thesis fig. 3.3)",
        ),
    },  # fmt: skip
    formulation="moving_average.md",
)
