"""compare(): several methods on one problem, one table, one figure, one JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass

from .errors import InvalidParameterError
from .methods import get_method, method_names
from .problem import PowerSplitProblem
from .result import METRIC_FIELDS, Result
from .solve import solve


def _pct(name):
    return lambda m: None if m[name] is None else m[name] * 100.0


#: The rows of thesis tables 3.3 to 3.5 (label, value from a Result's metrics, format), and
#: the gap to the certified bound every table of emsopt has. "Improvement [%]" is the thesis's
#: row name (kept as the table's key); it is against battery only without recuperation, as
#: :data:`IMPROVEMENT_NOTE` says in the printed table.
THESIS_ROWS = (
    ("Initial battery SoC [%]", _pct("soc_batt_initial"), ".1f"),
    ("Final battery SoC [%]", _pct("soc_batt_final"), ".1f"),
    ("SoC_B difference [%]", _pct("soc_batt_delta"), ".2f"),
    ("Average C-rate [1/h]", lambda m: m["c_rate_mean"], ".3f"),
    ("Maximal C-rate [1/h]", lambda m: m["c_rate_max"], ".3f"),
    ("C-rate standard deviation [1/h]", lambda m: m["c_rate_std"], ".3f"),
    ("Improvement [%]", lambda m: m["improvement_pct"], ".1f"),
    ("Gap to the certified lower bound [%]", lambda m: m["gap_pct"], ".3f"),
    ("Maximal computing time per stage [s]", lambda m: m["decision_time_max_s"], ".2e"),
    ("Solve time [s]", lambda m: m["solve_time_s"], ".3f"),
    ("Final SC SoC [%]", _pct("soc_sc_final"), ".1f"),
    ("Status", lambda m: m["status"], "s"),
)

#: What improvement_pct is measured against, for every table that shows it.
IMPROVEMENT_REFERENCE = "battery only without recuperation"
IMPROVEMENT_NOTE = (
    "Improvement: of the battery's SoC drop, against battery only without recuperation",
    "(the run of battery_only_no_regen on the same problem)",
)
#: The widest line of the terminal tables (method names up to 27 characters).
TERMINAL_WIDTH = 100


def thesis_table(columns: dict):
    """Thesis-style table (tables 3.3 to 3.5): rows (method, quantity), one column per entry
    of ``columns`` (label -> list of Results). The per-stage computing time is that of a
    closed-loop policy's decisions (None for an open-loop plan, whose whole time is the solve
    time); improvement is against battery only without recuperation (``df.attrs["notes"]``
    says so), the gap against the certified lower bound (None where none was computed)."""
    import pandas as pd

    data = {}
    for label, results in columns.items():
        data[label] = [get(r.metrics) for r in results for _, get, _ in THESIS_ROWS]
    first = next(iter(columns.values()))
    index = pd.MultiIndex.from_tuples(
        [(r.method, q) for r in first for q, _, _ in THESIS_ROWS], names=["method", "quantity"]
    )
    df = pd.DataFrame(data, index=index)
    df.attrs["notes"] = {
        "Improvement [%]": f"against {IMPROVEMENT_REFERENCE}",
        "Gap to the certified lower bound [%]": "(objective - LB) / LB, LB the convex "
        "relaxation's certified lower bound",
    }
    return df


def _thesis_label(quantity: str) -> str:
    return quantity + " *" if quantity == "Improvement [%]" else quantity


def format_thesis_table(df, title: str) -> str:
    """``thesis_table`` for a terminal: one block per method, the columns in groups that fit
    :data:`TERMINAL_WIDTH`; a footnote says what the improvement is against."""
    formats = {q: f for q, _, f in THESIS_ROWS}
    labels = [str(c) for c in df.columns]
    width = max(10, *(len(x) + 2 for x in labels))
    per_block = max(1, (TERMINAL_WIDTH - 40) // width)
    lines = [title]
    for start in range(0, len(labels), per_block):
        cols = list(range(start, min(start + per_block, len(labels))))
        if start:
            lines.append("")
        for method in dict.fromkeys(df.index.get_level_values(0)):
            lines.append(f"{method:<40}" + "".join(f"{labels[j]:>{width}}" for j in cols))
            for quantity, row in df.loc[method].iterrows():
                cells = []
                for j in cols:
                    v = row.iloc[j]
                    cells.append("-" if v is None or v != v else format(v, formats[quantity]))
                lines.append(f"  {_thesis_label(quantity):<38}"
                             + "".join(f"{c:>{width}}" for c in cells))  # fmt: skip
    lines += ["* " + IMPROVEMENT_NOTE[0], "  " + IMPROVEMENT_NOTE[1]]
    lines.append("Gap: (objective - LB) / LB against the certified lower bound LB of the convex "
                 "relaxation")  # fmt: skip
    return "\n".join(lines)


def _fmt(v, fmt: str, scale: float = 1.0) -> str:
    return "-" if v is None or v != v else format(v * scale, fmt)


def _time(t) -> str:
    """A computing time: three decimals, or two digits where that would read 0.000."""
    return _fmt(t, ".1e" if t is not None and 0 < t < 5e-4 else ".3f")


def format_terminal_table(name: str, results, bound_J: float | None) -> str:
    """The comparison table for a terminal, in two blocks that each fit
    :data:`TERMINAL_WIDTH` (for method names up to 27 characters): what each method knows,
    its status, objective, gap and improvement and computing time; then the battery and the
    SC. Footnotes say what the improvement is against and what the gap is."""
    if not results:
        return f"scenario {name}\n(no results)"
    kinds = [method_class(r.method, r.options) for r in results]

    def text_width(values, head):
        return max(len(head), *(len(v) for v in values)) + 1

    w_m = max(24, text_width([r.method for r in results], "method"))
    w_k = text_width(kinds, "knows")
    w_s = text_width([str(r.metrics["status"]) for r in results], "status")
    first = (  # (header, unit, width, value)
        ("objective", "[kWh]", 10, lambda m: _fmt(m["objective_J"], ".4f", 1 / 3.6e6)),
        ("gap", "[%]", 9, lambda m: _fmt(m["gap_pct"], ".3f")),
        ("improv.*", "[%]", 9, lambda m: _fmt(m["improvement_pct"], ".2f")),
        ("time", "[s]", 10, lambda m: _time(m["solve_time_s"])),
    )
    second = (
        ("SoC_B end", "[%]", 10, lambda m: _fmt(m["soc_batt_final"], ".3f", 100)),
        ("dSoC_B", "[%]", 8, lambda m: _fmt(m["soc_batt_delta"], ".3f", 100)),
        ("C mean", "[1/h]", 8, lambda m: _fmt(m["c_rate_mean"], ".3f")),
        ("C max", "[1/h]", 8, lambda m: _fmt(m["c_rate_max"], ".3f")),
        ("SoC_SC end", "[%]", 11, lambda m: _fmt(m["soc_sc_final"], ".2f", 100)),
        ("brakes", "[kWh]", 8, lambda m: _fmt(m["friction_brake_J"], ".3f", 1 / 3.6e6)),
    )
    lines = [f"scenario {name}"]
    for block, cols in enumerate((first, second)):
        lead = [("method", w_m)] + ([("knows", w_k), ("status", w_s)] if block == 0 else [])
        head = "".join(f"{h:<{w}}" for h, w in lead) + "".join(f"{h:>{w}}" for h, _, w, _ in cols)
        units = " " * sum(w for _, w in lead) + "".join(f"{u:>{w}}" for _, u, w, _ in cols)
        if block:
            lines.append("")
        lines += [head.rstrip(), units]
        for r, kind in zip(results, kinds):
            m = r.metrics
            cells = [r.method] + ([kind, str(m["status"])] if block == 0 else [])
            row = "".join(f"{c:<{w}}" for c, (_, w) in zip(cells, lead))
            lines.append(row + "".join(f"{get(m):>{w}}" for _, _, w, get in cols))
    lines += ["* " + IMPROVEMENT_NOTE[0], "  " + IMPROVEMENT_NOTE[1]]
    if any(r.reference_soc_delta is None for r in results):
        lines.append(
            "  '-': the reference run is not feasible on this problem (or moves no charge)"
        )
    if bound_J is not None:
        own = any(r.lower_bound_J is not None and r.lower_bound_J < bound_J for r in results)
        lines.append(f"gap = (objective - LB) / LB, LB = {bound_J / 3.6e6:.4f} kWh: the certified "
                     "lower bound (convex relaxation)")  # fmt: skip
        lines.append("  on every feasible policy"
                     + ("; a relaxation's own row: against its own bound" if own else ""))  # fmt: skip
    else:
        lines.append("gap: '-', no lower bound was computed (compare(..., bound=False))")
    return "\n".join(lines)


def method_class(method: str, options: dict | None = None) -> str:
    """What a method knows, for tables and figures: "causal", "look-ahead p=N" (N stages; the
    method's horizon option) or "full route"."""
    try:
        knows = get_method(method).knows
    except Exception:  # a result of a method registered elsewhere and gone: say nothing
        return ""
    if knows == "causal":
        return "causal"
    if knows == "route":
        return "full route"
    opts = options or {}
    horizons = [v for k, v in opts.items() if k == "horizon" or k.endswith("_horizon")]
    horizons = [v for v in horizons if isinstance(v, int | float) and v is not None]
    return f"look-ahead p={max(horizons):g}" if horizons else "look-ahead"


@dataclass
class Comparison:
    """Results of several methods on one problem, with their table, figures and report.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem every result ran on.
    results : list of Result
        One result per method, in the order compared.

    See Also
    --------
    compare : builds a Comparison by running the methods.
    """

    problem: PowerSplitProblem
    results: list[Result]

    def __getitem__(self, method: str) -> Result:
        for r in self.results:
            if r.method == method:
                return r
        raise KeyError(method)

    @property
    def table(self):
        """One row per method: architecture.md section 7 metrics plus what the method knows
        (pandas DataFrame indexed by method; ``improvement_pct`` is against battery only
        without recuperation)."""
        import pandas as pd

        rows = []
        for r in self.results:
            row = r.to_dict()
            row["knows"] = get_method(r.method).knows if r.method in method_names() else ""
            row["class"] = method_class(r.method, r.options)
            rows.append(row)
        df = pd.DataFrame(rows)
        return df.set_index("method")

    @property
    def bound_J(self) -> float | None:
        """The certified lower bound [J] every gap is measured against (None without one)."""
        own = [r.lower_bound_J for r in self.results if r.lower_bound_J is not None]
        refs = [r.bound_J for r in self.results if r.bound_J is not None]
        return max(own + refs) if own or refs else None

    def to_json(self, path=None) -> str:
        """The results as JSON: a list of objects, one per method, with the architecture.md
        section 7 names (and extras).

        Parameters
        ----------
        path : str or path-like, optional
            Also write the text to this file.

        Returns
        -------
        str
            The JSON text.
        """
        text = json.dumps([r.to_dict() for r in self.results], indent=2, allow_nan=False)
        if path is not None:
            with open(path, "w") as fh:
                fh.write(text + "\n")
        return text

    def to_csv(self, path) -> None:
        """Write :attr:`table` as CSV.

        Parameters
        ----------
        path : str or path-like
            The file to write.
        """
        self.table.to_csv(path)

    def format_table(self) -> str:
        """The table for a terminal (energies in kWh, SoC in %), in two blocks of at most 100
        characters each (method names up to 28 characters): the objective and its gap, then
        the battery and the SC. The improvement is against battery only without
        recuperation, as the footnote says.

        Returns
        -------
        str
            The table's text.
        """
        return format_terminal_table(self.problem.name, self.results, self.bound_J)

    def thesis_table(self):
        """The thesis's table layout (tables 3.3 to 3.5) for this one problem, with the gap to
        the certified lower bound as a row.

        Returns
        -------
        pandas.DataFrame
            Rows (method, quantity), one column (the problem's name).
        """
        return thesis_table({self.problem.name: self.results})

    def format_thesis(self) -> str:
        """:meth:`thesis_table` for a terminal.

        Returns
        -------
        str
            One block per method, with a footnote on the improvement's reference.
        """
        return format_thesis_table(self.thesis_table(), f"scenario {self.problem.name}")

    def figures(self) -> dict:
        """The comparison's figures by key (emsopt.figures.FIGURES): demand and elevation,
        power per method, SoC per method, losses per method, gap against computing time.

        Returns
        -------
        dict of str to matplotlib.figure.Figure
            Each figure carries a one-sentence caption (emsopt.figures.caption).
        """
        from .figures import comparison_figures

        return comparison_figures(self)

    def report(self, path, pareto=None) -> str:
        """Write the self-contained HTML report (emsopt.report): the scenario, the table, the
        figures with their captions and an interactive view, in one file that loads nothing
        from the network.

        Parameters
        ----------
        path : str or path-like
            The HTML file to write.
        pareto : Pareto, optional
            An :func:`emsopt.pareto` run of the same scenario: adds its section (energy
            against battery wear, the certified frontier).

        Returns
        -------
        str
            The path written.
        """
        from .report import write_report

        return write_report(self, path, pareto=pareto)

    def plot(self, methods=None):
        """Demand, battery power and both SoCs over distance (or time), each method in its
        fixed style (emsopt.figures.method_style); ``methods`` None draws the readable subset
        (the baselines and the best of each class), "all" every method, a list those.

        Parameters
        ----------
        methods : None, "all" or list of str, optional
            Which methods to draw.

        Returns
        -------
        matplotlib.figure.Figure
            Four panels; its caption says what to look at.

        Raises
        ------
        InvalidParameterError
            For a method name that is not among the results.
        """
        import matplotlib.pyplot as plt

        from .figures import _set_caption, _shown_text, method_style, plain_text, select_results

        st = self.problem.stages
        x, xlabel = st.plot_axis()
        shown = select_results(self, methods)
        fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
        ax[0].step(x[:-1], st.P_D / 1e3, where="post", color="k", lw=0.7)
        ax[0].set_ylabel("demand P_D [kW]")
        e_max = self.problem.supercapacitor.energy_max_j
        for r in shown:
            name, style = plain_text(r.method), method_style(r.method).line()
            ax[1].step(x[:-1], r["P_B"] / 1e3, where="post", lw=0.8, label=name, **style)
            ax[2].plot(x, r.soc * 100, lw=0.9, label=name, **style)
            ax[3].plot(x, r.e_sc / e_max * 100, lw=0.9, label=name, **style)
        lo, hi = (edge * 100 for edge in self.problem.soc_sc_window)
        edges = [ax[3].axhline(v, color="0.45", ls="--", lw=0.8) for v in (lo, hi)]
        edges[0].set_label(f"SC window {lo:g}..{hi:g} %")
        ax[1].set_ylabel("battery P_B [kW]")
        ax[2].set_ylabel("battery SoC [%]")
        ax[3].set_ylabel("SC SoC [%]")
        ax[3].set_xlabel(xlabel)
        if shown:
            ax[1].legend(loc="upper right", fontsize=8, ncol=min(3, len(shown)))
        ax[3].legend(handles=edges[:1], loc="lower right", fontsize=8)
        n_all = len(self.results)
        more = "" if len(shown) == n_all else f", {len(shown)} of {n_all} methods"
        ax[0].set_title(f"comparison on {plain_text(self.problem.name)}{more}")
        fig.tight_layout()
        return _set_caption(fig, "The demand, the battery's power and both states of charge: look "
                                 "at how each method flattens the battery's power by cycling the "
                                 f"SC inside its window. {_shown_text(self, shown)}")  # fmt: skip


def _check_options(names, per_method_options):
    for name in names:
        get_method(name)  # an unknown method name raises
    for key in per_method_options:
        if key not in names:
            get_method(key)
            raise InvalidParameterError(f"options given for method '{key}', which is not compared")


def _method_list(methods) -> list[str]:
    """``methods`` as a list of registered names (None: every registered method); an empty
    list, a bare string or a name that is not registered raise, each options checked before
    any method runs."""
    if methods is None:
        return method_names()
    if isinstance(methods, str) or not all(isinstance(m, str) for m in methods):
        raise InvalidParameterError(f"methods: expected a list of method names, got {methods!r}")
    names = list(methods)
    if not names:
        raise InvalidParameterError("methods: an empty list; give at least one method name")
    for name in names:
        get_method(name)  # an unknown name raises before anything runs
    return names


def compare(problem: PowerSplitProblem, methods=None, *, bound: bool = True, progress=None,
            **per_method_options) -> Comparison:  # fmt: skip
    """Run several methods on one problem through the one plant and tabulate them.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem every method solves.
    methods : list of str, optional
        Registered method names (default: every registered method).
    bound : bool, default True
        Fill every result's gap_pct with the convex relaxation's certified lower bound (the
        bound of a compared ``convex`` run, else one solve of it, cached per problem).
    progress : callable, optional
        Called as ``progress(i, n, method, result)`` after each method.
    **per_method_options : dict
        Method name -> its options dict, e.g. ``dp={"grid_points": 2001}``.

    Returns
    -------
    Comparison
        The results in the order of ``methods``.

    Raises
    ------
    UnknownNameError
        For a method that is not registered.
    InvalidParameterError
        For an empty method list, options of a method not compared or an unknown option
        (checked before any method runs).
    """
    names = _method_list(methods)
    _check_options(names, per_method_options)
    results = []
    for i, name in enumerate(names, 1):
        results.append(solve(problem, name, **per_method_options.get(name, {})))
        if progress is not None:
            progress(i, len(names), name, results[-1])
    if bound:
        fill_gaps(problem, results)
    return Comparison(problem, results)


def fill_gaps(problem, results) -> float | None:
    """Set every result's gap against the relaxation's bound; returns the bound [J]."""
    from .methods.convex import lower_bound

    own = [r.lower_bound_J for r in results if r.lower_bound_J is not None]
    lb = max(own) if own else lower_bound(problem)  # every one is valid: the tightest
    for r in results:
        if r.lower_bound_J is None:
            r.set_gap_reference(lb)
    return lb


@dataclass
class SweepComparison:
    """One Comparison per value of a swept scenario key or method option.

    Parameters
    ----------
    key : str
        The swept key: a scenario key or ``METHOD.OPTION``.
    values : list
        The values swept, in order.
    comparisons : list of Comparison
        One per value.

    See Also
    --------
    compare_sweep : builds a SweepComparison.
    """

    key: str
    values: list
    comparisons: list[Comparison]

    @property
    def table(self):
        """Long format: one row per (value, method), with columns sweep_key and sweep_value."""
        import pandas as pd

        frames = []
        for value, comp in zip(self.values, self.comparisons):
            df = comp.table.reset_index()
            df.insert(0, "sweep_value", value)
            df.insert(0, "sweep_key", self.key)
            frames.append(df)
        return pd.concat(frames, ignore_index=True)

    def thesis_table(self):
        """Thesis layout: rows (method, quantity), one column per swept value.

        Returns
        -------
        pandas.DataFrame
            The gap to the certified lower bound is one of the rows.
        """
        return thesis_table({v: c.results for v, c in zip(self.values, self.comparisons)})

    def format_thesis(self) -> str:
        """:meth:`thesis_table` for a terminal.

        Returns
        -------
        str
            The columns in groups that fit 100 characters.
        """
        name = self.comparisons[0].problem.name
        return format_thesis_table(self.thesis_table(), f"scenario {name}, sweep of {self.key}")

    def format_table(self) -> str:
        """Every value's :meth:`Comparison.format_table`, one after the other.

        Returns
        -------
        str
            The tables' text.
        """
        return "\n\n".join(
            f"{self.key} = {v}\n{c.format_table()}" for v, c in zip(self.values, self.comparisons)
        )

    def to_json(self, path=None) -> str:
        """The results as JSON: a list of objects, one per (value, method), each with
        sweep_key and sweep_value.

        Parameters
        ----------
        path : str or path-like, optional
            Also write the text to this file.

        Returns
        -------
        str
            The JSON text.
        """
        rows = [
            {"sweep_key": self.key, "sweep_value": v, **r.to_dict()}
            for v, c in zip(self.values, self.comparisons)
            for r in c.results
        ]
        text = json.dumps(rows, indent=2, allow_nan=False)
        if path is not None:
            with open(path, "w") as fh:
                fh.write(text + "\n")
        return text

    def to_csv(self, path) -> None:
        """Write :attr:`table` (long format) as CSV.

        Parameters
        ----------
        path : str or path-like
            The file to write.
        """
        self.table.to_csv(path, index=False)


def compare_sweep(scenario, key: str, values, methods=None, *, progress=None,
                  **per_method_options):  # fmt: skip
    """Run :func:`compare` for every value of a scenario key or of a method option.

    Methods a method-option sweep does not touch are run once.

    Parameters
    ----------
    scenario : Scenario
        The scenario swept (``emsopt.load_scenario``).
    key : str
        A scenario key as ``--set`` takes it (e.g. ``soc_batt_initial``) or a method option
        ``METHOD.OPTION`` of a compared method (e.g. ``moving_average.battery_horizon``).
    values : iterable
        The values of ``key``.
    methods : list of str, optional
        Registered method names (default: every registered method).
    progress : callable, optional
        Called as ``progress(i, n, label, result)`` after each run, label "KEY=VALUE method".
    **per_method_options : dict
        Method name -> its options dict, held fixed.

    Returns
    -------
    SweepComparison
        One Comparison per value.

    Raises
    ------
    InvalidParameterError
        For no values, an unknown scenario key or option, or a method option of a method
        that is not compared.
    UnknownNameError
        For a method that is not registered.
    """
    from .scenario import resolve_key
    from .solve import solve

    names = _method_list(methods)
    _check_options(names, per_method_options)
    values = list(values)
    if not values:
        raise InvalidParameterError(f"sweep of '{key}': no values given")
    method, dot, option = key.partition(".")
    comps = []
    done = [0]
    total = len(values) * len(names)

    def report(value, name, result):
        done[0] += 1
        if progress is not None:
            progress(done[0], total, f"{key}={value} {name}", result)

    if dot and method in method_names():
        if method not in names:
            raise InvalidParameterError(
                f"sweep key '{key}': method '{method}' is not among the methods compared "
                f"({', '.join(names)})"
            )
        get_method(method).resolve_options({option: None})  # an unknown option raises
        problem = scenario.problem()
        fixed = {}
        for value in values:
            results = []
            for name in names:
                opts = dict(per_method_options.get(name, {}))
                if name == method:
                    opts[option] = value
                    results.append(solve(problem, name, **opts))
                    report(value, name, results[-1])
                    continue
                if name not in fixed:
                    fixed[name] = solve(problem, name, **opts)
                results.append(fixed[name])
                report(value, name, fixed[name])
            fill_gaps(problem, results)
            comps.append(Comparison(problem, results))
    else:
        resolve_key(key)  # an unknown scenario key raises
        for value in values:
            problem = scenario.with_overrides({key: value}).problem()
            comps.append(compare(problem, names, progress=lambda i, n, name, r, v=value:
                                 report(v, name, r), **per_method_options))  # fmt: skip
    return SweepComparison(key, values, comps)


__all__ = ["Comparison", "SweepComparison", "compare", "compare_sweep", "METRIC_FIELDS"]
