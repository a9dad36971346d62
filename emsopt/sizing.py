"""size(): the SC bank's strings in parallel sized with the energy management, as one convex
program, checked by dp (formulations/sizing.md; issue 18).

The number of strings n (each the bank's cells in series) is a continuous decision s = n /
n_max in the relaxation of formulations/convex.md: the bank's energies (window, initial,
terminal) scale with n, its RC time constant stays, its current limit (the converter's) does
not scale. The total cost over the vehicle's life is

    cost(n) = price_energy x (life_km / route_km) x J(n) + price_cell x cells_series x n,

J the route's objective (the battery's chemical energy, its wear where the problem prices it).
The program minimises the relaxed cost over n in [n_min, n_max]: its optimum is a certified
lower bound on the cost of every size and every policy, and its n the continuous optimum.
At each integer size the same program with n fixed gives a certified bound on that size's
cost (the curve); dp at the integer neighbours of the optimum and over the range gives
feasible costs above the curve.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .ageing import ENERGY_PRICE_EUR_PER_KWH  # the energy's price: the ageing model's
from .errors import EmsoptError, InfeasibleProblemError, InvalidParameterError

#: Price of one SC cell [EUR]: assumption, a 3000 F 2.7 V cell bought in volume (distributors'
#: prices for Maxwell BCAP3000 / Skeleton SCA3200-class cells, 2024: about 30 to 60 EUR).
CELL_PRICE_EUR = 45.0
#: The vehicle's life [km]: assumption, a city bus at 60,000 km a year for 12 years (UITP's
#: typical urban bus: 50,000 to 70,000 km a year, 12 to 15 years).
LIFE_KM = 720_000.0

MAX_STRINGS = 64  # the most strings a range may reach (each a problem dp solves)
DP_CHOICES = ("neighbours", "range", "none")


@dataclasses.dataclass
class Sizing:
    """What :func:`size` found.

    Parameters
    ----------
    strings_continuous : float
        The continuous optimum of the joint program [strings].
    neighbours : tuple of int
        Its two integer neighbours (one where it is an integer or at the range's end).
    bound_eur : float
        The joint program's certified lower bound on the total cost of every size [EUR].
    table : pandas.DataFrame
        One row per integer size: ``strings``, ``cells_eur``, ``bound_J`` (the route's
        certified bound at that size), ``bound_total_eur``, and where dp ran ``dp_J``,
        ``dp_total_eur``, ``dp_status``.
    best_strings : int or None
        The size of the least dp total cost (None where dp ran nowhere feasible).
    plan : Result or None
        dp's result at ``best_strings``.
    settings : dict
        The prices, the life, the trips and the range.
    seconds : dict
        Wall time [s] of the joint program, the curve and dp.
    """

    strings_continuous: float
    neighbours: tuple
    bound_eur: float
    table: object
    best_strings: int | None
    plan: object
    settings: dict
    seconds: dict

    def to_pandas(self):
        """The table (one row per integer size).

        Returns
        -------
        pandas.DataFrame
            A copy of ``table``.
        """
        return self.table.copy()

    def format_table(self) -> str:
        """The table as text, costs in kEUR and energies in kWh.

        Returns
        -------
        str
            One line per integer size.
        """
        df = self.table.copy()
        for c in [c for c in df.columns if c.endswith("_eur")]:
            df[c.replace("_eur", "_keur")] = df.pop(c) / 1e3
        for c in [c for c in df.columns if c.endswith("_J")]:
            df[c.replace("_J", "_kWh")] = df.pop(c) / 3.6e6
        return df.to_string(index=False, float_format=lambda v: f"{v:.3f}")

    def plot(self, ax=None):
        """The total cost against the size: the certified curve (no policy of that size below
        it), dp's costs above it, the joint program's bound and its continuous optimum.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Draw into these axes (default: a new figure).

        Returns
        -------
        matplotlib.figure.Figure
            The figure.
        """
        from .figures import sizing_figure

        return sizing_figure(self, ax)


def _positive(name, value, strict=True):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= 0 if strict else value < 0):
        raise InvalidParameterError(
            f"size: {name}={value!r}; valid: a number {'>' if strict else '>='} 0"
        )
    return float(value)


def _problem_at(scenario, strings):
    """The scenario's problem with ``strings`` SC strings in parallel."""
    return scenario.with_overrides({"sc_cells_parallel": int(strings)}).problem()


def _dp_cost(scenario, strings, dp_options):
    """(strings, objective [J] or None, status, Result or None) of dp at that size."""
    from .solve import solve

    try:
        r = solve(_problem_at(scenario, strings), "dp", **dp_options)
    except EmsoptError as exc:
        return strings, None, f"error: {' '.join(str(exc).split())[:200]}", None
    return strings, (r.objective_J if r.feasible else None), r.status, r


def size(scenario, *, strings=(1, 8), trips=None, life_km=LIFE_KM,
         energy_price_eur_per_kwh=ENERGY_PRICE_EUR_PER_KWH, cell_price_eur=CELL_PRICE_EUR,
         dp="neighbours", dp_options=None, curve=True, client=None) -> Sizing:  # fmt: skip
    """Size the SC bank's strings in parallel with the energy management (module doc).

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (its bank's cells in series and cell data are kept; its strings in
        parallel are what is sized), or a bundled scenario's name.
    strings : tuple of int, default (1, 8)
        The range of strings in parallel, 1 <= low < high <= ``MAX_STRINGS``.
    trips : float, optional
        Trips of the route over the vehicle's life (> 0); default ``life_km`` / the route's
        length.
    life_km : float, default LIFE_KM
        The vehicle's life [km] (> 0), where ``trips`` is not given.
    energy_price_eur_per_kwh : float, default ENERGY_PRICE_EUR_PER_KWH
        Price of the battery's energy [EUR/kWh] (> 0).
    cell_price_eur : float, default CELL_PRICE_EUR
        Price of one SC cell [EUR] (>= 0).
    dp : str, default "neighbours"
        Where dp runs: "neighbours" (the continuous optimum's integer neighbours), "range"
        (every integer size of the range, the neighbours among them) or "none".
    dp_options : dict, optional
        dp's options (default: its own).
    curve : bool, default True
        The certified bound at every integer size of the range (one relaxation each); False:
        only at the sizes dp runs.
    client : dask.distributed.Client, optional
        Where dp's runs go (in parallel); by default one after another here.

    Returns
    -------
    Sizing
        The continuous optimum, its neighbours, the certified curve, dp's costs and plan.

    Raises
    ------
    InvalidParameterError
        For a price that is negative (the energy's must be > 0), trips or a life <= 0, a
        range that is not 1 <= low < high <= MAX_STRINGS, or an unknown ``dp``.
    InfeasibleProblemError
        Where no size in the range can serve the route (the largest bank's relaxation is
        infeasible, or its problem is refused), naming the range.
    """
    import cvxpy as cp
    import pandas as pd

    from .methods.convex.relaxation import E0, Relaxation, _bound
    from .scenario import Scenario, load_scenario

    t_all = time.perf_counter()
    scen = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if (not isinstance(strings, (tuple, list)) or len(strings) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                       for v in strings)
            or not 1 <= strings[0] < strings[1] <= MAX_STRINGS):  # fmt: skip
        raise InvalidParameterError(
            f"size: strings={strings!r}; valid: (low, high) integers, 1 <= low < high <= "
            f"{MAX_STRINGS}"
        )
    n_lo, n_hi = int(strings[0]), int(strings[1])
    if dp not in DP_CHOICES:
        raise InvalidParameterError(f"size: dp={dp!r}; valid: {', '.join(DP_CHOICES)}")
    price = _positive("energy_price_eur_per_kwh", energy_price_eur_per_kwh)
    cell = _positive("cell_price_eur", cell_price_eur, strict=False)
    try:
        top = _problem_at(scen, n_hi)
    except InfeasibleProblemError as exc:
        raise InfeasibleProblemError(
            f"size: even the largest bank of the range ({n_hi} strings) cannot serve the "
            f"route: {exc}"
        ) from None
    if trips is None:
        length_m = float(np.sum(top.stages.ds)) if top.route is None else top.route.length_m
        trips = _positive("life_km", life_km) * 1e3 / length_m
    trips = _positive("trips", trips)
    series = top.supercapacitor.cells_series
    eur_per_j = trips * price / 3.6e6  # the route's objective [J] in EUR over the life
    # the program's objective is in MJ of the route; a string's cells in the same unit
    cell_mj_per_scale = cell * series * n_hi / (eur_per_j * E0)

    def program(scale):
        relax = Relaxation(top, top.n, joint=True, sc_scale=scale,
                           sc_scale_min=n_lo / n_hi)  # fmt: skip
        return relax

    # the joint program: the strings continuous
    t0 = time.perf_counter()
    s = cp.Variable(name="strings_over_max")
    relax = program(s)
    objective = relax.cp_problem.objective.args[0] + cell_mj_per_scale * s
    relax.cp_problem = cp.Problem(cp.Minimize(objective),
                                  [*relax.cp_problem.constraints, s >= n_lo / n_hi, s <= 1.0])  # fmt: skip
    try:
        relax.solve()
    except InfeasibleProblemError:
        raise InfeasibleProblemError(
            f"size: no SC bank of {n_lo} to {n_hi} strings can serve the route of "
            f"'{top.name}' (the joint program is infeasible)"
        ) from None
    n_star = float(s.value) * n_hi
    bound_eur = _bound(relax) * eur_per_j
    lo_i, hi_i = int(math.floor(n_star + 1e-9)), int(math.ceil(n_star - 1e-9))
    neighbours = tuple(sorted({max(min(lo_i, n_hi), n_lo), max(min(hi_i, n_hi), n_lo)}))
    secs = {"joint": time.perf_counter() - t0}

    # the curve: the same program at each integer size
    t0 = time.perf_counter()
    rows = []
    dp_sizes = list(range(n_lo, n_hi + 1)) if dp == "range" else list(neighbours)
    for n in range(n_lo, n_hi + 1):
        if not curve and n not in dp_sizes:
            continue
        fixed = program(n / n_hi)
        try:
            fixed.solve()
            b = _bound(fixed)
        except InfeasibleProblemError:
            b = math.inf  # no policy at this size: the bound is +inf
        rows.append({"strings": n, "cells_eur": cell * series * n, "bound_J": b,
                     "bound_total_eur": b * eur_per_j + cell * series * n})  # fmt: skip
    table = pd.DataFrame(rows)
    secs["curve"] = time.perf_counter() - t0

    # dp: every size of the range (the neighbours among them)
    best, plan = None, None
    if dp != "none":
        t0 = time.perf_counter()
        opts = dict(dp_options or {})
        opts.setdefault("progress", False)
        sizes = dp_sizes
        if client is None:
            out = [_dp_cost(scen, n, opts) for n in sizes]
        else:
            out = client.gather([client.submit(_dp_cost, scen, n, opts, pure=False)
                                 for n in sizes])  # fmt: skip
        by = {n: (j, st, r) for n, j, st, r in out}
        table["dp_J"] = [by[n][0] if n in by and by[n][0] is not None else np.nan
                         for n in table.strings]  # fmt: skip
        table["dp_status"] = [by[n][1] if n in by else "not run" for n in table.strings]
        table["dp_total_eur"] = table["dp_J"] * eur_per_j + table["cells_eur"]
        feasible = table[table["dp_status"] == "ok"]
        if len(feasible):
            best = int(feasible.loc[feasible["dp_total_eur"].idxmin(), "strings"])
            plan = by[best][2]
        secs["dp"] = time.perf_counter() - t0
    secs["total"] = time.perf_counter() - t_all
    settings = {"scenario": scen.name, "strings": (n_lo, n_hi), "trips": trips,
                "energy_price_eur_per_kwh": price, "cell_price_eur": cell,
                "cells_series": series}  # fmt: skip
    return Sizing(strings_continuous=n_star, neighbours=neighbours, bound_eur=bound_eur,
                  table=table, best_strings=best, plan=plan, settings=settings,
                  seconds=secs)  # fmt: skip
