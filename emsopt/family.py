"""The seeded problem family: problems a researcher brings, drawn at random but reproducibly.

Every claim about a method (the bound holds, dp is exact on its grid and never falsely
infeasible, the gaps of nlp and ecms) is checked on this family, not only on the four bundled
scenarios (architecture.md section 5). ``random_problem(seed, kind)`` is deterministic in (seed, kind)
and in emsopt's version of this module (``FAMILY_VERSION``, part of every family cell's id).

What is drawn (``draws(seed, kind)`` returns the values; all from one numpy PCG64 stream):

* vehicle: the bundled ``bus`` or ``car`` parameter set (kind "mixed": either, 50/50; "bus",
  "car": that one);
* route (50/50): a random stop-and-go trip at 1 Hz (2 to 8 legs, each an acceleration to a
  cruise speed of 3..15 m/s for the bus, 5..30 m/s for the car, a cruise of 0..60 s, a
  deceleration at 0.5..1.5 m/s2 and a stop of 0..40 s; the grade of each leg uniform in
  -15..+15 %), or a bundled drive cycle of that vehicle class (bus: VECTO urban, SORT 1-3;
  car: UDDS, HWFET, US06, WLTC) cut to a random window;
* stages (50/50): position (ds uniform 5..50 m, "instant" or "average") or time (dt an
  integer 1..5 s); the trip's length is drawn so that the stage count is about log-uniform in
  15..700 (``MAX_FAMILY_STAGES`` caps it);
* windows: battery SoC minimum 0.05..0.3 and maximum 0.8..1.0, SC minimum 0.1..0.5 and maximum
  0.85..1.0; initial SoCs uniform across them;
* components: SC cells in series 0.7..1.3 x the set's, in parallel 1..3; battery strings
  1..3; battery discharge current limit 0.3..1.2 x and charge limit 0.05..1.2 x the set's;
  SC current limit 0.3..1.5 x; converter rating 0.3..1.5 x; auxiliary load 0..20 kW (bus),
  0..5 kW (car); the motor's regeneration fraction 0..1;
* objective: c_I in {0, 1e-3, 1e-2, 0.1} W/A2; terminal SC condition sustain, full or free.

Traction beyond the motor's peak is capped (``cap_demand``). A draw no state of the stores can
serve raises InfeasibleProblemError at construction (``PowerSplitProblem``'s static check);
other infeasible draws build, and every method reports them infeasible. Both count as
"infeasible" in a family run (``emsopt family``; the runner is :func:`run_family`).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidParameterError
from .limits import MAX_FAMILY_SEEDS, check_size

FAMILY_VERSION = 1
#: the grid bound's SC energy points in a family run (run_family, ``emsopt family``): the
#: bound is the larger of the convex one and the grid bound, on as many points as its budget
#: of pairs allows (convex.grid_bound.auto_points; BENCHMARKS.md, family)
GRID_POINTS = "auto"
FAMILY_KINDS = ("mixed", "bus", "car")
MAX_FAMILY_STAGES = 900
MAX_SEED = 2**63 - 1
_CYCLES = {"bus": ("vecto_urban_bus_13m", "sort1", "sort2", "sort3"),
           "car": ("udds", "hwfet", "us06", "wltc_class3b")}  # fmt: skip


def _check(seed, kind):
    if (
        isinstance(seed, bool)
        or not isinstance(seed, int | np.integer)
        or not 0 <= seed <= MAX_SEED
    ):
        raise InvalidParameterError(f"family seed: got {seed!r}, valid is an integer 0..2^63-1")
    if kind not in FAMILY_KINDS:
        raise InvalidParameterError(
            f"family kind: got {kind!r}, valid is one of {', '.join(FAMILY_KINDS)}"
        )
    return int(seed)


def draws(seed: int, kind: str = "mixed") -> dict:
    """The values drawn for ``seed`` (module docstring): plain numbers and names.

    Parameters
    ----------
    seed : int
        The seed, 0 to 2^63 - 1.
    kind : {"mixed", "bus", "car"}, default "mixed"
        Which vehicles are drawn ("mixed": either, 50/50).

    Returns
    -------
    dict
        Name -> drawn value (vehicle, stages, route, windows, initial SoCs, component scales,
        objective and terminal condition), with ``seed`` and ``kind``.

    Raises
    ------
    InvalidParameterError
        For a seed that is not an integer in 0 to 2^63 - 1, or an unknown kind.

    Examples
    --------
    >>> from emsopt import family
    >>> family.draws(7, "bus")["vehicle"]
    'bus'
    """
    seed = _check(seed, kind)
    rng = np.random.Generator(np.random.PCG64([FAMILY_VERSION, FAMILY_KINDS.index(kind), seed]))
    u = rng.uniform
    vehicle = kind if kind != "mixed" else ("bus" if u() < 0.5 else "car")
    d = {"seed": seed, "kind": kind, "vehicle": vehicle}
    d["stage_kind"] = "position" if u() < 0.5 else "time"
    d["ds_m"] = float(u(5.0, 50.0))
    d["dt_mode"] = "instant" if u() < 0.5 else "average"
    d["dt_s"] = float(rng.integers(1, 6))
    d["target_stages"] = int(round(math.exp(u(math.log(15.0), math.log(700.0)))))
    d["route"] = "stop-and-go" if u() < 0.5 else str(rng.choice(_CYCLES[vehicle]))
    d["route_seed"] = int(rng.integers(0, 2**31))
    d["soc_batt_window"] = (float(u(0.05, 0.3)), float(u(0.8, 1.0)))
    d["soc_sc_window"] = (float(u(0.1, 0.5)), float(u(0.85, 1.0)))
    d["soc_batt_initial"] = float(u(*d["soc_batt_window"]))
    d["soc_sc_initial"] = float(u(*d["soc_sc_window"]))
    d["sc_series_scale"] = float(u(0.7, 1.3))
    d["sc_parallel"] = int(rng.integers(1, 4))
    d["battery_parallel"] = int(rng.integers(1, 4))
    d["discharge_scale"] = float(u(0.3, 1.2))
    d["charge_scale"] = float(u(0.05, 1.2))
    d["sc_current_scale"] = float(u(0.3, 1.5))
    d["converter_scale"] = float(u(0.3, 1.5))
    d["auxiliary_w"] = float(u(0.0, 20e3 if vehicle == "bus" else 5e3))
    d["regeneration_fraction"] = float(u(0.0, 1.0))
    d["current_weight"] = float(rng.choice([0.0, 1e-3, 1e-2, 0.1]))
    d["terminal_sc"] = str(rng.choice(["sustain", "full", "free"]))
    return d


def _stop_and_go(rng, vehicle, duration_s):
    """A 1 Hz speed trace of legs (accelerate, cruise, brake, stop) and a grade per leg."""
    from .readers import from_cycle

    v_hi = 15.0 if vehicle == "bus" else 30.0
    legs = int(rng.integers(2, 9))
    v_all, g_all = [0.0], [0.0]
    for _ in range(legs):
        cruise = rng.uniform(3.0 if vehicle == "bus" else 5.0, v_hi)
        acc = rng.uniform(0.5, 1.5)
        grade = rng.uniform(-0.15, 0.15)
        up = np.arange(1.0, math.ceil(cruise / acc) + 1) * acc
        leg = np.concatenate([np.minimum(up, cruise), np.full(int(rng.integers(0, 61)), cruise),
                              np.maximum(cruise - up, 0.0), np.zeros(int(rng.integers(0, 41)))])  # fmt: skip
        v_all += leg.tolist()
        g_all += [grade] * leg.size
    v, g = np.array(v_all), np.array(g_all)
    # cut to the drawn duration; a cut inside a leg brakes to a stop
    n = int(min(v.size, max(duration_s, 10)))
    v, g = v[:n], g[:n]
    if v[-1] > 0.0:  # cut inside a leg: brake to a stop at 1 m/s2
        ramp = np.arange(v[-1] - 1.0, 0.0, -1.0)
        v = np.concatenate([v, ramp, [0.0]])
        g = np.concatenate([g, np.full(ramp.size + 1, g[-1])])
    return from_cycle(np.arange(v.size, dtype=float), v, grade=g, name="stop-and-go")


def _cycle_window(rng, name, duration_s):
    """A bundled cycle cut to a window of about ``duration_s`` seconds, resampled at 1 Hz (the
    cycle's own elevation kept)."""
    from .readers import from_cycle, load_cycle

    route = load_cycle(name)
    t, s, v = route.timeline()
    span = min(duration_s, t[-1])
    t0 = rng.uniform(0.0, max(t[-1] - span, 0.0))
    tt = np.arange(t0, t0 + span + 1e-9, 1.0)
    vv = np.interp(tt, t, v)
    zz = route.elevation_at(np.interp(tt, t, s))
    return from_cycle(tt - tt[0], vv, elevation_m=zz, name=f"{name} window")


def random_problem(seed: int, kind: str = "mixed"):
    """The family's problem of ``seed`` (module docstring).

    Deterministic in (seed, kind) and ``FAMILY_VERSION``. Traction beyond the motor's peak is
    capped (``cap_demand``).

    Parameters
    ----------
    seed : int
        The seed, 0 to 2^63 - 1.
    kind : {"mixed", "bus", "car"}, default "mixed"
        Which vehicles are drawn ("mixed": either, 50/50).

    Returns
    -------
    PowerSplitProblem
        The problem, named ``family-<kind>-<seed>``, with its route.

    Raises
    ------
    InvalidParameterError
        For a seed that is not an integer in 0 to 2^63 - 1, or an unknown kind.
    InfeasibleProblemError
        For a draw whose demand no state of the stores can serve.
    """
    from .parameters import load_parameter_set
    from .problem import PowerSplitProblem
    from .stages import build_stages

    d = draws(seed, kind)
    base = load_parameter_set(d["vehicle"])
    v = base.values
    ps = base.copy_with(
        {
            "supercapacitor.Cells in series [-]": max(
                2, round(v["supercapacitor"]["Cells in series [-]"] * d["sc_series_scale"])
            ),
            "supercapacitor.Cells in parallel [-]": d["sc_parallel"],
            "battery.Cells in parallel [-]": d["battery_parallel"],
            "battery.Maximum discharge current [A]": v["battery"]["Maximum discharge current [A]"]
            * d["discharge_scale"] * d["battery_parallel"],
            "battery.Maximum charge current [A]": v["battery"]["Maximum charge current [A]"]
            * d["charge_scale"] * d["battery_parallel"],
            "supercapacitor.Maximum current [A]": v["supercapacitor"]["Maximum current [A]"]
            * d["sc_current_scale"],
            "converter.Rated power [W]": v["converter"]["Rated power [W]"] * d["converter_scale"],
            "auxiliary.Auxiliary power [W]": d["auxiliary_w"],
            "motor.Regeneration fraction [-]": d["regeneration_fraction"],
        },
        source=f"emsopt.family draw (seed {d['seed']}, kind {kind})",
    )  # fmt: skip
    pt = ps.to_powertrain()
    rng = np.random.Generator(np.random.PCG64(d["route_seed"]))
    # the trip's duration for about target_stages stages: time stages take dt each; position
    # stages ds / v at a mean moving speed of about 7 m/s (bus) or 12 m/s (car)
    mean_v = 7.0 if d["vehicle"] == "bus" else 12.0
    step_s = d["dt_s"] if d["stage_kind"] == "time" else d["ds_m"] / mean_v
    duration = d["target_stages"] * step_s
    stages = None
    for _ in range(8):  # shorten until the stage count is within the cap
        if d["route"] == "stop-and-go":
            route = _stop_and_go(rng, d["vehicle"], duration)
        else:
            route = _cycle_window(rng, d["route"], duration)
        stages = build_stages(route, pt, kind=d["stage_kind"], ds=d["ds_m"], dt=d["dt_s"],
                              dt_mode=d["dt_mode"], cap_demand=True)  # fmt: skip
        if stages.n <= MAX_FAMILY_STAGES:
            break
        duration *= 0.5 * MAX_FAMILY_STAGES / stages.n
    return PowerSplitProblem(
        stages, pt, soc_batt_initial=d["soc_batt_initial"], soc_sc_initial=d["soc_sc_initial"],
        soc_batt_window=d["soc_batt_window"], soc_sc_window=d["soc_sc_window"],
        terminal_sc=d["terminal_sc"], current_weight=d["current_weight"],
        name=f"family-{kind}-{d['seed']}", route=route,
    )  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Family runs: seeds x methods, one row each, on Dask (the sweep's table and runner)
# ----------------------------------------------------------------------------------------------
def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0:200"`` (a range, end excluded), ``"3,7,11"`` or a mix (``"0:5,9"``).

    Parameters
    ----------
    text : str
        The seeds, as ``emsopt family --seeds`` takes them.

    Returns
    -------
    list of int
        The seeds, each once, in the order given.

    Raises
    ------
    InvalidParameterError
        For a part that is not a seed or a range, a seed out of 0 to 2^63 - 1, or more than
        ``limits.MAX_FAMILY_SEEDS`` seeds.

    Examples
    --------
    >>> from emsopt import family
    >>> family.parse_seeds("0:3,9,1")
    [0, 1, 2, 9]
    """
    seeds = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            if ":" in part:
                a, b = part.split(":")
                lo, hi = int(a), int(b)
                if hi <= lo:
                    raise ValueError
                check_size("family seeds", len(seeds) + hi - lo, MAX_FAMILY_SEEDS, "seeds",
                           f"the range '{part}' has {hi - lo:,}")  # fmt: skip
                seeds.extend(range(lo, hi))
            else:
                check_size("family seeds", len(seeds) + 1, MAX_FAMILY_SEEDS, "seeds")
                seeds.append(int(part))
        except ValueError:
            raise InvalidParameterError(
                f"family seeds: '{part}' is not a seed or a range; valid: 0:200, 3,7,11 or 0:5,9"
            ) from None
    for s_ in seeds:
        _check(s_, "mixed")
    return list(dict.fromkeys(seeds))


def family_cells(
    seeds,
    methods,
    kind: str = "mixed",
    method_options=None,
    bound: bool = True,
    grid_points: int = 0,
):
    """The cells of a family run (one per seed and method), validated in the caller.

    Parameters
    ----------
    seeds : sequence of int
        The seeds.
    methods : sequence of str
        Registered method names.
    kind : {"mixed", "bus", "car"}, default "mixed"
        Which vehicles are drawn.
    method_options : dict, optional
        Method -> options held fixed in every cell of that method.
    bound : bool, default True
        Whether the cells compute the bound (part of their identity).
    grid_points : int or "auto", default 0
        The grid bound's SC energy points (0: none; part of the cells' identity with the
        bound).

    Returns
    -------
    list of emsopt.sweep.Cell
        One cell per seed and method, scenario ``family:KIND:SEED``.

    Raises
    ------
    InvalidParameterError
        For no seed or no method, options for a method that is not run, an unknown option,
        a bad seed or an unknown kind.
    UnknownNameError
        For an unknown method.
    """
    import json

    from .methods import get_method
    from .sweep import Cell

    method_options = dict(method_options or {})
    methods = list(dict.fromkeys(methods))
    if not methods or not len(seeds):
        raise InvalidParameterError("family: give at least one seed and one method")
    for name in method_options:
        if name not in methods:
            raise InvalidParameterError(f"family: options given for '{name}', which is not run")
    resolved = {m: get_method(m).resolve_options(method_options.get(m, {})) for m in methods}
    from .methods.convex.grid_bound import GRID_BOUND_REVISION

    cells = []
    for seed in seeds:
        seed = _check(seed, kind)
        for m in methods:
            ident = [
                "family",
                FAMILY_VERSION,
                kind,
                seed,
                m,
                sorted(resolved[m].items()),
                bool(bound),
            ]
            if bound and grid_points:
                ident.append(["grid_points", grid_points, GRID_BOUND_REVISION])
            fp = json.dumps(ident, sort_keys=True, default=str)
            opts = tuple(sorted(method_options.get(m, {}).items()))
            cells.append(Cell(f"family:{kind}:{seed}", m, (("seed", seed),), opts, fp))
    return cells


def run_family(seeds, methods, *, out, kind: str = "mixed", method_options=None,
               scheduler=None, workers: int = 2, threads_per_worker: int = 1, bound: bool = True,
               retry_failed: bool = False, progress: bool = True,
               grid_points: int = GRID_POINTS):  # fmt: skip
    """Run ``methods`` on the family's problems of ``seeds``.

    On Dask, like ``emsopt.sweep`` (a local cluster or ``scheduler``), one CSV row per seed
    and method in ``out`` (resumable: a rerun skips the finished rows); see :func:`summary`
    for the statistics ``emsopt family`` prints.

    Parameters
    ----------
    seeds : sequence of int
        The seeds (:func:`parse_seeds` reads them from text).
    methods : sequence of str
        Registered method names.
    out : str or pathlib.Path
        The CSV file; finished rows already in it are skipped.
    kind : {"mixed", "bus", "car"}, default "mixed"
        Which vehicles are drawn.
    method_options : dict, optional
        Method -> options held fixed in every cell of that method.
    scheduler : str, optional
        Address of an existing Dask scheduler (None: a local cluster of ``workers``
        processes).
    workers : int, default 2
        Processes of the local cluster.
    threads_per_worker : int, default 1
        Numba threads per cell.
    bound : bool, default True
        Fill gap_pct with the certified bound of each problem.
    grid_points : int or "auto", default GRID_POINTS
        The bound is the larger of the convex one and the grid bound on this many SC energy
        points (convex.grid_lower_bound; 0: the convex one alone, "auto" or 3 .. 100 001
        otherwise).
    retry_failed : bool, default False
        Run again the cells whose earlier row records an error.
    progress : bool, default True
        A progress bar on stderr.

    Returns
    -------
    pandas.DataFrame
        The rows, one per seed and method.

    Raises
    ------
    InvalidParameterError
        For a mistake in the run's arguments (as :func:`family_cells` and
        :func:`emsopt.sweep` check them) or its output table.
    UnknownNameError
        For an unknown method.
    """
    from .methods.convex.grid_bound import check_points
    from .sweep import run_cells

    grid_points = check_points("family: grid_points", grid_points)
    cells = family_cells(seeds, methods, kind, method_options, bound, grid_points)
    return run_cells(cells, out=out, scheduler=scheduler, workers=workers,
                     threads_per_worker=threads_per_worker, bound=bound,
                     retry_failed=retry_failed, progress=progress, label="family",
                     grid_points=grid_points)  # fmt: skip


def summary(rows):
    """Per method: the counts of ok / infeasible / error rows and the gaps to the bound.

    "infeasible" is a row whose problem or method proved it infeasible, or whose trajectory
    missed a limit or the terminal condition.

    Parameters
    ----------
    rows : pandas.DataFrame
        The rows of a family run (:func:`run_family`).

    Returns
    -------
    pandas.DataFrame
        One row per method (the index): ``ok``, ``infeasible``, ``error`` (counts) and, over
        the ok rows with a bound, ``gap_median_pct``, ``gap_p90_pct``, ``gap_max_pct`` (the
        median, 90th percentile and maximum gap to the bound [%]).
    """
    import pandas as pd

    out = []
    for method, g in rows.groupby("method", sort=False):
        status = g["status"].fillna("error")
        ok = status == "ok"
        bad = status.isin(["infeasible", "terminal_violated"])
        gaps = pd.to_numeric(g.loc[ok, "gap_pct"], errors="coerce").dropna()
        out.append({
            "method": method, "ok": int(ok.sum()), "infeasible": int(bad.sum()),
            "error": int((~ok & ~bad).sum()),
            "gap_median_pct": float(gaps.median()) if gaps.size else float("nan"),
            "gap_p90_pct": float(gaps.quantile(0.9)) if gaps.size else float("nan"),
            "gap_max_pct": float(gaps.max()) if gaps.size else float("nan"),
        })  # fmt: skip
    return pd.DataFrame(out).set_index("method")


def bound_counts(rows) -> dict:
    """How the bound ended on the problems of ``rows`` (one count per seed).

    Parameters
    ----------
    rows : pandas.DataFrame
        The rows of a family run (:func:`run_family`).

    Returns
    -------
    dict
        Outcome -> number of seeds: the solver status of the bound's program ("optimal",
        "optimal_inaccurate", "fallback ..."), "infeasible" (the problem was refused at
        construction or the relaxation proved it infeasible) or "error" (the bound failed).
    """
    counts: dict = {}
    for _, g in rows.groupby("seed", sort=True):
        status = [v for v in g.get("bound_status", []) if isinstance(v, str) and v]
        errors = [v for v in g["bound_error"] if isinstance(v, str) and v]
        if status:
            key = status[0]
        elif errors and not errors[0].startswith("InfeasibleProblemError"):
            key = "error"
        else:  # refused at construction, or the relaxation proved it infeasible
            key = "infeasible"
        counts[key] = counts.get(key, 0) + 1
    return counts
