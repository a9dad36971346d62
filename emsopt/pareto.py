"""pareto(): energy against battery wear, every method at several wear weights, with the
certified frontier below which no policy can lie (formulations/ageing.md section 5).

For a wear weight w [J per % of capacity] every feasible policy's objective is
J_w = E + w x, with x its battery wear [% of nominal capacity] and E the objective without the
wear (the battery's chemical energy plus c_I sum I_B^2 dt). The convex relaxation gives a
certified LB(w) <= J_w of every feasible policy, so every policy's (x, E) lies on or above the
line E = LB(w) - w x, and hence above their upper envelope

    F(x) = max_i (LB(w_i) - w_i x)

over the weights computed: the certified frontier. The region below F is shaded in the figure:
no policy, of any method, can reach it. The methods that optimise the weighted objective are
run at every weight and give each a front; the baselines (battery only, the thesis's moving
average), whose decisions do not depend on w, are run once and drawn as points.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

from .errors import InvalidParameterError

#: The methods run at every weight by default (each optimises the weighted objective).
DEFAULT_METHODS = ("dp", "aecms", "convex")
#: The runs whose decisions do not depend on the wear weight: run once, drawn as points.
BASELINES = ("battery_only_no_regen", "battery_only", "moving_average")
#: passes of the grid bound at each weight (grid_points): each further one takes the previous
#: one's estimate of the value function as its potential, which more than halves dp's gap
#: above it at 10 to 100 times the economic weight on bus-sort2 (formulations/grid_bound.md)
GRID_PASSES = 3
#: The default weights, as multiples of the economic weight (ageing.economic_wear_weight).
DEFAULT_WEIGHTS = ("0", "1x", "3x", "10x", "30x", "100x")
MAX_WEIGHTS = 50  # weights at most in one call (each is one bound and one run per method)
#: Points whose energy lies below the frontier by more than this (relative to the energy of
#: battery_only_no_regen, or 1 J) are violations (numerical noise of the bound is far less).
FRONTIER_RTOL = 1e-9

_MULTIPLE = re.compile(r"^\s*([0-9.eE+-]+)\s*[xX]\s*$")


def parse_weights(values, battery) -> list[float]:
    """Wear weights [J per %] from numbers or strings: ``"2e9"`` is 2e9 J per %, ``"10x"`` ten
    times the economic weight of ``battery`` (ageing.economic_wear_weight).

    Parameters
    ----------
    values : iterable of float or str
        The weights, at least one, each >= 0 and finite.
    battery : Battery
        The pack whose economic weight a multiple refers to.

    Returns
    -------
    list of float
        The weights [J per %], sorted increasing, duplicates removed.

    Raises
    ------
    InvalidParameterError
        For no weight, more than MAX_WEIGHTS, a negative, infinite or unreadable one.
    """
    from .ageing import economic_wear_weight

    if isinstance(values, str):
        values = [v for v in values.split(",") if v.strip()]
    values = list(values)
    if not values:
        raise InvalidParameterError("pareto: weights: none given; give at least one, e.g. 0,10x")
    if len(values) > MAX_WEIGHTS:
        raise InvalidParameterError(
            f"pareto: weights: {len(values)} given; valid are at most {MAX_WEIGHTS}"
        )
    out = []
    econ = None
    for i, v in enumerate(values):
        w = None
        if isinstance(v, str):
            m = _MULTIPLE.match(v)
            try:
                if m:
                    econ = economic_wear_weight(battery) if econ is None else econ
                    w = float(m.group(1)) * econ
                else:
                    w = float(v)
            except ValueError:
                w = None
        elif isinstance(v, int | float) and not isinstance(v, bool):
            w = float(v)
        if w is None or not math.isfinite(w) or w < 0 or w > 1e15:
            raise InvalidParameterError(
                f"pareto: weights[{i}]={v!r}; valid are numbers 0 <= w <= 1e15 [J per % of "
                "capacity] or multiples of the economic weight such as '10x'"
            )
        out.append(w)
    return sorted(set(out))


@dataclasses.dataclass
class Pareto:
    """The energy-wear trade-off of several methods on one problem (see the module doc).

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem at w = 0 (the others differ only in their wear weight).
    weights : numpy.ndarray
        The wear weights [J per %], increasing.
    bounds_J : numpy.ndarray
        LB(w) [J] at each weight (NaN where the bound could not be computed).
    points : pandas.DataFrame
        One row per run: method, kind ("method" or "baseline"), weight_j_per_pct (NaN for a
        baseline), weight_x_economic (the same over the economic weight), status, feasible, energy_J (objective without the wear), battery_wear_pct,
        objective_J (at the run's weight, the baselines at w = 0) and gap_pct (against the
        bound at the run's weight).
    economic_weight : float
        The economic wear weight [J per %] of the problem's battery, for reference.
    results : dict
        Every run's Result by (method, weight [J per %]); a baseline's weight is None.
    """

    problem: object
    weights: np.ndarray
    bounds_J: np.ndarray
    points: object
    economic_weight: float
    results: dict = dataclasses.field(default_factory=dict, repr=False)

    def frontier(self, wear_pct):
        """The certified frontier F(x) = max_i (LB(w_i) - w_i x) [J]: no feasible policy
        whose wear is x has an energy below it.

        Parameters
        ----------
        wear_pct : float or array_like
            Battery wear x [% of nominal capacity].

        Returns
        -------
        float or numpy.ndarray
            F(x) [J] (-inf where no bound was computed).
        """
        x = np.asarray(wear_pct, dtype=float)
        ok = np.isfinite(self.bounds_J)
        if not ok.any():
            return np.full(x.shape, -np.inf) if x.ndim else -np.inf
        lines = self.bounds_J[ok][:, None] - self.weights[ok][:, None] * x.reshape(1, -1)
        out = lines.max(axis=0)
        return out.reshape(x.shape) if x.ndim else float(out[0])

    def violations(self):
        """The feasible points that lie below the certified frontier (there should be none:
        a point below it would be a policy better than a certified bound, a bug).

        Returns
        -------
        pandas.DataFrame
            The rows of ``points`` below the frontier, with the column ``below_J``.
        """
        pts = self.points[self.points["feasible"]].copy()
        f = self.frontier(pts["battery_wear_pct"].to_numpy())
        pts["below_J"] = f - pts["energy_J"].to_numpy()
        tol = FRONTIER_RTOL * max(self._scale_J(), 1.0)
        return pts[pts["below_J"] > tol]

    def _scale_J(self) -> float:
        ref = self.points[self.points["method"] == "battery_only_no_regen"]["energy_J"]
        return float(abs(ref.iloc[0])) if len(ref) else float(np.nanmax(np.abs(self.bounds_J)))

    def to_pandas(self):
        """The points as a table (a copy of ``points``) with the bound at each run's weight.

        Returns
        -------
        pandas.DataFrame
            ``points`` plus ``bound_J`` (LB at the run's weight; NaN for the baselines).
        """
        df = self.points.copy()
        lb = dict(zip(self.weights, self.bounds_J))
        df["bound_J"] = [lb.get(w, np.nan) for w in df["weight_j_per_pct"]]
        return df

    def bounds(self):
        """The bound at each weight.

        Returns
        -------
        pandas.DataFrame
            Columns weight_j_per_pct, weight_x_economic and bound_J.
        """
        import pandas as pd

        return pd.DataFrame({
            "weight_j_per_pct": self.weights,
            "weight_x_economic": self.weights / self.economic_weight,
            "bound_J": self.bounds_J,
        })  # fmt: skip

    def format_table(self) -> str:
        """A terminal table: one row per run, energy [kWh], wear [1e-4 %], objective and gap.

        Returns
        -------
        str
            The table, at most 100 columns wide.
        """
        lines = [f"{'method':<24}{'w [x econ]':>11}{'energy [kWh]':>14}{'wear [1e-4 %]':>15}"
                 f"{'objective [kWh]':>17}{'gap [%]':>10}  status"]  # fmt: skip
        for _, r in self.points.iterrows():
            w = r["weight_j_per_pct"]
            wx = "-" if not np.isfinite(w) else f"{w / self.economic_weight:.3g}"
            gap = "-" if r["gap_pct"] is None or not np.isfinite(r["gap_pct"]) else (
                f"{r['gap_pct']:.3f}")  # fmt: skip
            lines.append(
                f"{r['method'][:23]:<24}{wx:>11}{r['energy_J'] / 3.6e6:>14.4f}"
                f"{r['battery_wear_pct'] * 1e4:>15.4f}{r['objective_J'] / 3.6e6:>17.4f}"
                f"{gap:>10}  {r['status']}"
            )
        lines.append("bound LB(w) [kWh]: " + ", ".join(
            f"{w / self.economic_weight:.3g}x: {b / 3.6e6:.4f}"
            for w, b in zip(self.weights, self.bounds_J)))  # fmt: skip
        lines.append(f"economic weight: {self.economic_weight:.4g} J per % of capacity")
        return "\n".join(lines)

    def plot(self, ax=None):
        """Energy against battery wear: each method's front, the baselines as points, the
        certified region shaded (emsopt.figures.pareto_figure).

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Draw into these axes (default: a new figure).

        Returns
        -------
        matplotlib.figure.Figure
            The figure, with its caption (emsopt.figures.caption).
        """
        from .figures import pareto_figure

        return pareto_figure(self, ax=ax)

    def report(self, path) -> str:
        """Write a self-contained HTML report: the scenario, the figure and the table.

        Parameters
        ----------
        path : str or path-like
            The HTML file to write.

        Returns
        -------
        str
            The path written.
        """
        from .report import write_pareto_report

        return write_pareto_report(self, path)


def check_arguments(problem, methods=None, weights=None, baselines=BASELINES,
                    per_method_options=None):  # fmt: skip
    """The arguments of :func:`pareto` checked before anything runs: (problem, methods, weights
    [J per %], baselines). Raises what :func:`pareto` raises for them."""
    from .comparison import _check_options
    from .methods import get_method
    from .problem import PowerSplitProblem

    if not isinstance(problem, PowerSplitProblem):
        from .scenario import Scenario, load_scenario

        scenario = problem if isinstance(problem, Scenario) else load_scenario(problem)
        problem = scenario.problem()
    for what, names in (("methods", methods), ("baselines", baselines)):
        if isinstance(names, str) or (names is not None
                                      and not all(isinstance(m, str) for m in names)):  # fmt: skip
            raise InvalidParameterError(
                f"pareto: {what}: expected a list of method names, got {names!r}"
            )
    methods = list(DEFAULT_METHODS if methods is None else methods)
    baselines = list(baselines or ())
    if not methods and not baselines:
        raise InvalidParameterError("pareto: no method given; give at least one, e.g. dp")
    both = sorted(set(methods) & set(baselines))
    if both:
        raise InvalidParameterError(
            f"pareto: {', '.join(both)} among both the methods and the baselines; a baseline "
            "is run once, a method at every weight"
        )
    for name in methods + baselines:
        get_method(name)  # an unknown name raises before anything runs
    per_method_options = per_method_options or {}
    _check_options(methods + baselines, per_method_options)
    for name, opts in per_method_options.items():
        get_method(name).resolve_options(opts)  # an unknown option raises
    weights = parse_weights(DEFAULT_WEIGHTS if weights is None else weights, problem.battery)
    return problem, methods, weights, baselines


def pareto(problem, methods=None, weights=None, *, baselines=BASELINES, progress=None,
           joint_bound=True, grid_points=0, **per_method_options) -> Pareto:  # fmt: skip
    """Every method at several wear weights, with the certified frontier (module doc).

    Parameters
    ----------
    problem : PowerSplitProblem or Scenario or str
        The problem (its own wear weight is ignored), a Scenario or a bundled scenario's name.
    methods : list of str, optional
        Methods run at every weight (default DEFAULT_METHODS: dp, aecms, convex).
    weights : list of float or str, optional
        Wear weights [J per %] or multiples of the economic weight ("10x"); default
        DEFAULT_WEIGHTS (0 to 100 times the economic weight).
    baselines : tuple of str, default BASELINES
        Methods run once (their decisions do not depend on the weight), drawn as points.
    progress : callable, optional
        Called as ``progress(i, n, label, result)`` after each run.
    joint_bound : bool, default True
        The bound with the joint envelope (the tightest, the default of
        ``methods.convex.lower_bound``); False: the relaxation alone, a few times faster on
        long routes and looser (still certified).
    grid_points : int or "auto", default 0
        With a number of SC energy points (3 to 100 001, or "auto"), LB(w) is the larger of the convex
        bound and the grid bound on that many points (``methods.convex.grid_lower_bound``,
        formulations/grid_bound.md; GRID_PASSES passes), which sees the wear's nonconvexity
        in the current that the convex bound cannot; with the wear its first potential is
        the best feasible run's costate (grid_lower_bound's ``start``). On bus-sort2 at 10 /
        100 times the economic weight dp is 6.8 / 8.1 % above the convex bound and about 0.1
        / 0.2 % above the grid bound on 801 points (one to two minutes a weight there, longer
        on long routes; BENCHMARKS.md). 0: the convex bound alone.
    **per_method_options : dict
        Method name -> its options dict, e.g. ``dp={"grid_points": 2001}``.

    Returns
    -------
    Pareto
        The points, the bound at every weight and the frontier.

    Raises
    ------
    InvalidParameterError
        For bad weights, no method at all, a method both among ``methods`` and ``baselines``,
        or options of a method not run.
    UnknownNameError
        For a method that is not registered.
    """
    import pandas as pd

    from .ageing import economic_wear_weight
    from .methods.convex import grid_lower_bound, lower_bound
    from .methods.convex.grid_bound import check_points
    from .methods.convex.relaxation import plan_upper_bound
    from .solve import solve

    grid_points = check_points("pareto: grid_points", grid_points)

    problem, methods, weights, baselines = check_arguments(problem, methods, weights, baselines,
                                                           per_method_options)  # fmt: skip
    econ = economic_wear_weight(problem.battery)
    base = dataclasses.replace(problem, wear_weight_j_per_pct=0.0)
    total = len(weights) * len(methods) + len(baselines)
    done = [0]
    rows = []
    results = {}

    def record(name, kind, w, result, lb):
        m = result.metrics
        wear = m["battery_wear_pct"]
        energy = result.objective_J - (0.0 if not np.isfinite(w) else w) * wear
        gap = None
        if result.feasible and lb is not None and np.isfinite(lb) and lb != 0:
            gap = (result.objective_J - lb) / abs(lb) * 100.0
        rows.append({"method": name, "kind": kind, "weight_j_per_pct": w,
                     "weight_x_economic": w / econ, "status": result.status, "feasible": bool(result.feasible),
                     "energy_J": energy, "battery_wear_pct": wear,
                     "objective_J": result.objective_J, "gap_pct": gap})  # fmt: skip
        results[(name, None if kind == "baseline" else w)] = result
        done[0] += 1
        if progress is not None:
            label = name if kind == "baseline" else f"{name} w={w / econ:.3g}x"
            progress(done[0], total, label, result)

    bounds = []
    for w in weights:
        pw = base if w == 0 else dataclasses.replace(problem, wear_weight_j_per_pct=w)
        runs = [(name, solve(pw, name, **per_method_options.get(name, {}))) for name in methods]
        try:
            lb = lower_bound(pw, joint=bool(joint_bound))
            if grid_points:
                # the grid bound's SoC band: the trajectories no worse than the best feasible
                # run at this weight (or the relaxation's plan): LB <= the optimum <= that;
                # with the wear, the best run's costate starts its passes' potential (the
                # convex program's prices are right where the objective is energy alone)
                known = [plan_upper_bound(pw)] + [r.objective_J for _, r in runs if r.feasible]
                feasible = [r for _, r in runs if r.feasible and w > 0]
                best = min(feasible, key=lambda r: r.objective_J) if feasible else None
                lb = max(lb, grid_lower_bound(pw, points=grid_points, passes=GRID_PASSES,
                                              upper_bound_J=float(min(known)),
                                              start=None if best is None else best.e_sc))  # fmt: skip
        except Exception as exc:  # the frontier keeps the other weights' lines
            import warnings

            warnings.warn(f"pareto: no bound at w = {w:.4g} J/% ({exc})", RuntimeWarning,
                          stacklevel=2)  # fmt: skip
            lb = np.nan
        bounds.append(lb)
        for name, result in runs:
            record(name, "method", w, result, lb)
    lb0 = bounds[0] if weights[0] == 0 else None
    for name in baselines:
        record(name, "baseline", np.nan, solve(base, name, **per_method_options.get(name, {})),
               lb0)  # fmt: skip
    return Pareto(base, np.asarray(weights, dtype=float), np.asarray(bounds, dtype=float),
                  pd.DataFrame(rows), econ, results)  # fmt: skip
