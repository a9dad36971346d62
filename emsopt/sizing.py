"""size(): the SC bank's strings in parallel (and the battery's) sized with the energy
management, as one convex program, checked by dp (formulations/sizing.md; issue 18).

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

The battery's strings in parallel m may be a second decision (``battery_strings``): its
capacity, current limits and energies scale with m, its resistance falls as 1 / m, and the
relaxation's battery terms are their perspectives, linear in m (formulations/sizing.md 5);
each string costs the pack's price per kWh times its nominal energy.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

# the energy's and the battery's prices: the ageing model's
from .ageing import ENERGY_PRICE_EUR_PER_KWH, PACK_PRICE_EUR_PER_KWH, economic_wear_weight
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
        ``dp_total_eur``, ``dp_status``; where the battery is sized, one row per pair of
        sizes, with ``battery_strings`` and ``battery_eur`` (in the totals).
    best_strings : int or None
        The size of the least dp total cost (None where dp ran nowhere feasible).
    plan : Result or None
        dp's result at ``best_strings``.
    settings : dict
        The prices, the life, the trips and the range.
    seconds : dict
        Wall time [s] of the joint program, the curve and dp.
    battery_strings_continuous : float or None
        The joint program's battery strings where they were sized (else None).
    battery_neighbours : tuple of int
        Their integer neighbours (empty where the battery was not sized).
    best_battery_strings : int or None
        The battery strings of dp's least total cost where they were sized.
    """

    strings_continuous: float
    neighbours: tuple
    bound_eur: float
    table: object
    best_strings: int | None
    plan: object
    settings: dict
    seconds: dict
    battery_strings_continuous: float | None = None
    battery_neighbours: tuple = ()
    best_battery_strings: int | None = None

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


def _range(name, value):
    """(low, high) of a range of strings, checked."""
    if (not isinstance(value, (tuple, list)) or len(value) != 2
            or not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                       for v in value)
            or not 1 <= value[0] < value[1] <= MAX_STRINGS):  # fmt: skip
        raise InvalidParameterError(
            f"size: {name}={value!r}; valid: (low, high) integers, 1 <= low < high <= {MAX_STRINGS}"
        )
    return int(value[0]), int(value[1])


def _neighbours(x, lo, hi):
    """The integer neighbours of x inside lo..hi (one where x is an integer or at an end)."""
    a, b = int(math.floor(x + 1e-9)), int(math.ceil(x - 1e-9))
    return tuple(sorted({max(min(a, hi), lo), max(min(b, hi), lo)}))


def _problem_at(scenario, strings, battery_strings=None, wear=None):
    """The scenario's problem with ``strings`` SC strings in parallel and, where given,
    ``battery_strings`` battery strings, each string keeping its cells' current limits.
    ``wear``: None (the scenario's wear weight) or (w, own): the wear weight, a price per % of
    the pack, w [J per %] a string times the battery's strings (``own`` where not given)."""
    over = {"sc_cells_parallel": int(strings)}
    if battery_strings is not None:
        over.update(battery_cells_parallel=int(battery_strings), battery_limits_per_string=True)
    if wear is not None:
        w, own = wear
        over["problem.wear_weight_j_per_pct"] = w * int(battery_strings or own)
    return scenario.with_overrides(over).problem()


def _dp_cost(scenario, strings, battery_strings, wear, dp_options):
    """((strings, battery strings), objective [J] or None, status, Result or None) of dp at
    that size."""
    from .solve import solve

    key = (strings, battery_strings)
    try:
        r = solve(_problem_at(scenario, strings, battery_strings, wear), "dp",
                  **dp_options)  # fmt: skip
    except InfeasibleProblemError as exc:
        return key, None, f"infeasible: {' '.join(str(exc).split())[:200]}", None
    except EmsoptError as exc:
        return key, None, f"error: {' '.join(str(exc).split())[:200]}", None
    return key, (r.objective_J if r.feasible else None), r.status, r


def size(scenario, *, strings=(1, 8), battery_strings=None, trips=None, life_km=LIFE_KM,
         energy_price_eur_per_kwh=ENERGY_PRICE_EUR_PER_KWH, cell_price_eur=CELL_PRICE_EUR,
         battery_price_eur_per_kwh=PACK_PRICE_EUR_PER_KWH, battery_wear=False,
         dp="neighbours", dp_options=None, curve=True, client=None) -> Sizing:  # fmt: skip
    """Size the SC bank's strings in parallel (and the battery's) with the energy management
    (module doc).

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (its bank's cells in series and cell data are kept; its strings in
        parallel are what is sized), or a bundled scenario's name.
    strings : tuple of int, default (1, 8)
        The range of SC strings in parallel, 1 <= low < high <= ``MAX_STRINGS``.
    battery_strings : tuple of int, optional
        The range of battery strings in parallel (same rules), sized together with the SC's
        (formulations/sizing.md section 5): each string keeps its cells' current limits (the
        vehicle's parameter set's pack limits over its own strings: scenario key
        ``components.battery_limits_per_string``) and the problem's wear weight, a price per %
        of the scenario's pack, grows with the strings. Default: the scenario's battery, not
        sized.
    trips : float, optional
        Trips of the route over the vehicle's life (> 0); default ``life_km`` / the route's
        length.
    life_km : float, default LIFE_KM
        The vehicle's life [km] (> 0), where ``trips`` is not given.
    energy_price_eur_per_kwh : float, default ENERGY_PRICE_EUR_PER_KWH
        Price of the battery's energy [EUR/kWh] (> 0).
    cell_price_eur : float, default CELL_PRICE_EUR
        Price of one SC cell [EUR] (>= 0).
    battery_price_eur_per_kwh : float, default PACK_PRICE_EUR_PER_KWH
        Price of the battery [EUR per kWh of nominal energy] (>= 0), where its strings are
        sized: a string costs this times its nominal energy; with ``battery_wear``, the
        price of the capacity the wear costs.
    battery_wear : bool, default False
        Price the battery's wear in the objective at the sizing's own prices: the wear weight
        ``ageing.economic_wear_weight`` of the pack at ``battery_price_eur_per_kwh`` and
        ``energy_price_eur_per_kwh`` (formulations/ageing.md), for every size; default: the
        scenario's wear weight (0 unless it sets one).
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
    n_lo, n_hi = _range("strings", strings)
    sized_b = battery_strings is not None
    b_lo, b_hi = _range("battery_strings", battery_strings) if sized_b else (None, None)
    if dp not in DP_CHOICES:
        raise InvalidParameterError(f"size: dp={dp!r}; valid: {', '.join(DP_CHOICES)}")
    price = _positive("energy_price_eur_per_kwh", energy_price_eur_per_kwh)
    cell = _positive("cell_price_eur", cell_price_eur, strict=False)
    b_price = _positive("battery_price_eur_per_kwh", battery_price_eur_per_kwh, strict=False)
    wear = None  # the scenario's wear weight where neither is asked
    if sized_b or battery_wear:
        params = scen.parameter_set()
        own = params["battery.Cells in parallel [-]"]
        if battery_wear:  # at the sizing's own prices, per string
            one = dataclasses.replace(params.to_powertrain().battery, cells_parallel=1)
            w = economic_wear_weight(one, b_price, price) if b_price > 0 else 0.0
        else:  # the scenario's weight is a price per % of its own pack
            w = float(scen.data.get("problem", {}).get("wear_weight_j_per_pct", 0.0)) / own
        wear = (w, own)
    what = f"{n_hi} SC strings" + (f" and {b_hi} battery strings" if sized_b else "")
    try:
        top = _problem_at(scen, n_hi, b_hi, wear)
    except InfeasibleProblemError as exc:
        raise InfeasibleProblemError(
            f"size: even the largest stores of the range ({what}) cannot serve the route: {exc}"
        ) from None
    if trips is None:
        length_m = float(np.sum(top.stages.ds)) if top.route is None else top.route.length_m
        trips = _positive("life_km", life_km) * 1e3 / length_m
    trips = _positive("trips", trips)
    series = top.supercapacitor.cells_series
    eur_per_j = trips * price / 3.6e6  # the route's objective [J] in EUR over the life
    string_eur = b_price * top.battery.nominal_energy_kwh / b_hi if sized_b else 0.0
    # the program's objective is in MJ of the route; the strings' prices in the same unit
    cell_mj_per_scale = cell * series * n_hi / (eur_per_j * E0)
    string_mj_per_scale = string_eur * (b_hi or 0) / (eur_per_j * E0)

    # the joint program: the strings continuous
    t0 = time.perf_counter()
    s = cp.Variable(name="strings_over_max")
    sb = cp.Variable(name="battery_strings_over_max") if sized_b else None
    relax = Relaxation(top, top.n, joint=not sized_b, sc_scale=s, sc_scale_min=n_lo / n_hi,
                       battery_scale=sb)  # fmt: skip
    objective = relax.cp_problem.objective.args[0] + cell_mj_per_scale * s
    box = [s >= n_lo / n_hi, s <= 1.0]
    if sized_b:
        objective = objective + string_mj_per_scale * sb
        box += [sb >= b_lo / b_hi, sb <= 1.0]
    relax.cp_problem = cp.Problem(cp.Minimize(objective), [*relax.cp_problem.constraints, *box])
    try:
        relax.solve()
    except InfeasibleProblemError:
        raise InfeasibleProblemError(
            f"size: no SC bank of {n_lo} to {n_hi} strings"
            + (f" with a battery of {b_lo} to {b_hi} strings" if sized_b else "")
            + f" can serve the route of '{top.name}' (the joint program is infeasible)"
        ) from None
    n_star = float(s.value) * n_hi
    nb_star = float(sb.value) * b_hi if sized_b else None
    bound_eur = _bound(relax) * eur_per_j
    neighbours = _neighbours(n_star, n_lo, n_hi)
    b_neighbours = _neighbours(nb_star, b_lo, b_hi) if sized_b else ()
    secs = {"joint": time.perf_counter() - t0}

    # the curve: at each battery size, the SC-scaled program of that size's problem
    t0 = time.perf_counter()
    rows = []
    dp_sizes = list(range(n_lo, n_hi + 1)) if dp == "range" else list(neighbours)
    b_sizes = [None]
    if sized_b:
        b_sizes = list(range(b_lo, b_hi + 1)) if dp == "range" else list(b_neighbours)
    for nb in range(b_lo, b_hi + 1) if sized_b else [None]:
        if not curve and nb not in b_sizes:
            continue
        try:
            top_b = top if nb in (None, b_hi) else _problem_at(scen, n_hi, nb, wear)
        except InfeasibleProblemError:
            top_b = None  # this battery cannot serve the route with any bank of the range
        for n in range(n_lo, n_hi + 1):
            if not curve and n not in dp_sizes:
                continue
            b = math.inf  # no policy at this size: the bound is +inf
            if top_b is not None:
                fixed = Relaxation(top_b, top_b.n, joint=True, sc_scale=n / n_hi,
                                   sc_scale_min=n_lo / n_hi)  # fmt: skip
                try:
                    fixed.solve()
                    b = _bound(fixed)
                except InfeasibleProblemError:
                    pass
            row = {"strings": n}
            if sized_b:
                row |= {"battery_strings": nb, "battery_eur": string_eur * nb}
            row |= {"cells_eur": cell * series * n, "bound_J": b,
                    "bound_total_eur": b * eur_per_j + cell * series * n
                    + (string_eur * nb if sized_b else 0.0)}  # fmt: skip
            rows.append(row)
    table = pd.DataFrame(rows)
    secs["curve"] = time.perf_counter() - t0

    # dp: at the neighbours (or over the range), every pair where both are sized
    best, best_b, plan = None, None, None
    if dp != "none":
        t0 = time.perf_counter()
        opts = dict(dp_options or {})
        opts.setdefault("progress", False)
        pairs = [(n, nb) for nb in b_sizes for n in dp_sizes]
        args = [(scen, n, nb, wear, opts) for n, nb in pairs]
        if client is None:
            out = [_dp_cost(*a) for a in args]
        else:
            out = client.gather([client.submit(_dp_cost, *a, pure=False) for a in args])
        by = {key: (j, st, r) for key, j, st, r in out}
        keys = list(zip(table.strings, table.battery_strings if sized_b else [None] * len(table)))
        table["dp_J"] = [by[k][0] if k in by and by[k][0] is not None else np.nan for k in keys]
        table["dp_status"] = [by[k][1] if k in by else "not run" for k in keys]
        table["dp_total_eur"] = (table["dp_J"] * eur_per_j + table["cells_eur"]
                                 + (table["battery_eur"] if sized_b else 0.0))  # fmt: skip
        feasible = table[table["dp_status"] == "ok"]
        if len(feasible):
            row = feasible.loc[feasible["dp_total_eur"].idxmin()]
            best = int(row["strings"])
            best_b = int(row["battery_strings"]) if sized_b else None
            plan = by[(best, best_b)][2]
        secs["dp"] = time.perf_counter() - t0
    secs["total"] = time.perf_counter() - t_all
    settings = {"scenario": scen.name, "strings": (n_lo, n_hi), "trips": trips,
                "energy_price_eur_per_kwh": price, "cell_price_eur": cell,
                "cells_series": series,
                "battery_wear": bool(battery_wear),
                # the wear weight [J per %] of the largest stores' problem
                "wear_weight_j_per_pct": top.wear_weight_j_per_pct}  # fmt: skip
    if sized_b:
        settings |= {"battery_strings": (b_lo, b_hi), "battery_price_eur_per_kwh": b_price,
                     "battery_string_eur": string_eur,
                     "battery_string_kwh": top.battery.nominal_energy_kwh / b_hi}  # fmt: skip
    return Sizing(strings_continuous=n_star, neighbours=neighbours, bound_eur=bound_eur,
                  table=table, best_strings=best, plan=plan, settings=settings,
                  seconds=secs, battery_strings_continuous=nb_star,
                  battery_neighbours=b_neighbours, best_battery_strings=best_b)  # fmt: skip
