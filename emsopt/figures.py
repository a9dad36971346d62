"""The figures of a comparison (and of its scenario), as matplotlib Figures.

Every function takes a :class:`~emsopt.Comparison` (or a problem) and returns a new Figure; the
HTML report (:mod:`emsopt.report`) and ``Comparison.figures()`` use them. Units are in the axis
labels; the x axis is distance for position-based stages, time otherwise.

Each figure carries a one-sentence caption saying what to look at (:func:`caption`, the
report prints it under the figure). Each method has one fixed style (:func:`method_style`):
its line style says what it knows (solid: causal, dashed: look-ahead, dash-dot: full route),
its colour is its own, the same in every figure and every comparison. The time series over
the route show a readable subset by default (the best method of each class and the baselines,
:func:`default_methods`); ``methods=`` chooses others, ``methods="all"`` draws every one.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

#: (key, title) of the comparison figures, in the order of the report
FIGURES = (
    ("demand", "Demand at the DC bus and elevation"),
    ("power", "Battery and SC (converter) power per method"),
    ("power_detail", "Battery and SC power per method: detail around the highest demand"),
    ("soc", "Battery and SC state of charge per method"),
    ("losses", "Where the energy goes: losses per method"),
    ("tradeoff", "Gap to the bound against computing time"),
)

LOSSES = (
    ("battery_loss_J", "battery R I^2"),
    ("sc_loss_J", "SC ESR"),
    ("converter_loss_J", "DC/DC converter"),
    ("friction_brake_J", "friction brakes"),
)
# grey shades for the losses (the colours belong to the methods)
_LOSS_FILL = (("#3d3d3d", ""), ("#8a8a8a", ""), ("#c8c8c8", ""), ("#ffffff", "///"))

#: The floors of the gap-vs-time figure's log axes: a smaller value (a heuristic's
#: microseconds, a gap of zero) is drawn at the floor with its own marker, and said so.
TIME_FLOOR_S = 1e-4
GAP_FLOOR_PCT = 1e-4


def _sci(v: float) -> str:
    """1e-4 as "1e-4" (not "0.0001")."""
    mantissa, exp = f"{v:.0e}".split("e")
    return f"{mantissa}e{int(exp)}"


#: The reference runs, drawn in black and grey (the improvement's reference is black).
BASELINES = {"battery_only_no_regen": "#000000", "battery_only": "#808080"}

# Sixteen colours, none of them black or grey, dealt to the three classes in turn (each class
# has its own, so two methods of different classes never share a colour among the first 15).
_PALETTE = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22",
    "#17becf", "#393b79", "#006d2c", "#e7ba52", "#843c39", "#7b4173", "#5254a3", "#f781bf",
)  # fmt: skip

#: class (MethodSpec.knows) -> (label, marker, colours, line styles as dash patterns [points]).
#: The first line style is the class's; a class with more methods than colours goes on with
#: the next pattern (distinct pairs for 15 methods or more in any one class).
CLASSES = {
    "causal": ("causal", "o", tuple(_PALETTE[i] for i in (3, 1, 11, 12, 15, 14)),
               ((), (1.0, 1.6), (7.0, 1.5, 1.0, 1.5, 1.0, 1.5))),
    "lookahead": ("look-ahead", "s", tuple(_PALETTE[i] for i in (4, 2, 8, 10, 13)),
                  ((5.0, 2.0), (2.0, 1.2), (9.0, 2.0, 2.0, 2.0))),
    "route": ("full route", "^", tuple(_PALETTE[i] for i in (0, 6, 5, 7, 9)),
              ((6.0, 1.8, 1.2, 1.8), (10.0, 2.0), (3.0, 1.0, 1.0, 1.0, 1.0, 1.0))),
}  # fmt: skip


@dataclass(frozen=True)
class MethodStyle:
    """How a method is drawn: ``color``, ``dashes`` (on/off lengths in points, () for a solid
    line), ``marker`` (its class's), ``knows`` ("causal", "lookahead", "route" or "" for a
    method no longer registered)."""

    color: str
    dashes: tuple
    marker: str
    knows: str

    @property
    def linestyle(self):
        """The matplotlib line style ("-" or (0, dashes))."""
        return "-" if not self.dashes else (0, self.dashes)

    @property
    def svg_dasharray(self) -> str:
        """The SVG stroke-dasharray (at a line width of 1.5; "" for a solid line)."""
        return ",".join(f"{d * 1.5:g}" for d in self.dashes)

    def line(self) -> dict:
        """Keyword arguments for ``ax.plot`` / ``ax.step``."""
        return {"color": self.color, "linestyle": self.linestyle}


def method_style(name: str) -> MethodStyle:
    """The fixed style of a method: the line style of its class and a colour from its class's
    colours by its registration order within the class (the baselines black and grey), so
    the same method looks the same in every figure, whichever others are compared. A method
    that is no longer registered is drawn dotted, its colour from its name."""
    from .methods import get_method, method_names

    try:
        knows = get_method(name).knows
    except Exception:  # a result of a method registered elsewhere and gone
        color = _PALETTE[zlib.crc32(str(name).encode()) % len(_PALETTE)]
        return MethodStyle(color, (1.0, 1.0), "x", "")
    label, marker, colours, dashes = CLASSES[knows]
    if name in BASELINES:
        return MethodStyle(BASELINES[name], dashes[0], marker, knows)
    peers = [n for n in method_names() if n not in BASELINES and get_method(n).knows == knows]
    i = peers.index(name)
    return MethodStyle(colours[i % len(colours)], dashes[(i // len(colours)) % len(dashes)],
                       marker, knows)  # fmt: skip


def class_label(knows: str) -> str:
    """'causal', 'look-ahead', 'full route' for a MethodSpec.knows."""
    return CLASSES[knows][0] if knows in CLASSES else "?"


def caption(fig) -> str:
    """The one-sentence caption a figure of this module carries ("" for another figure)."""
    return getattr(fig, "emsopt_caption", "")


def _set_caption(fig, text: str):
    fig.emsopt_caption = " ".join(text.split())
    return fig


def plain_text(text) -> str:
    """User text (a scenario, route or method name) for a figure, shown as typed: matplotlib
    reads a pair of '$' as math (and fails on an unbalanced one), so each '$' is escaped."""
    return str(text).replace("$", r"\$")


def _plt():
    import matplotlib.pyplot as plt  # late: importing emsopt does not load matplotlib

    return plt


def _names(names) -> str:
    names = list(names)
    if len(names) <= 2:
        return " and ".join(names)
    return ", ".join(names[:-1]) + " and " + names[-1]


# --- which methods a time series shows ----------------------------------------------------------
def default_methods(comp) -> list[str]:
    """The readable subset of a comparison for the time series: the baselines compared and the
    best method (lowest simulated objective among the feasible ones) of each class, in the
    comparison's order."""
    best = {}
    for r in comp.results:
        if r.method in BASELINES or not r.feasible:
            continue
        knows = method_style(r.method).knows
        if knows not in best or r.metrics["objective_J"] < best[knows].metrics["objective_J"]:
            best[knows] = r
    keep = {r.method for r in best.values()} | {r.method for r in comp.results
                                                  if r.method in BASELINES}  # fmt: skip
    return [r.method for r in comp.results if r.method in keep]


def select_results(comp, methods=None) -> list:
    """The results a time series draws: ``methods`` None (the :func:`default_methods`), "all",
    or a list of compared method names (another name raises)."""
    from .errors import InvalidParameterError

    if methods is None:
        methods = default_methods(comp)
    elif isinstance(methods, str):
        if methods != "all":
            raise InvalidParameterError(f"methods={methods!r}: give None, 'all' or a list of "
                                        "compared method names")  # fmt: skip
        methods = [r.method for r in comp.results]
    compared = [r.method for r in comp.results]
    for m in methods:
        if m not in compared:
            raise InvalidParameterError(f"methods: '{m}' is not among the compared methods "
                                        f"({', '.join(compared)})")  # fmt: skip
    return [r for r in comp.results if r.method in set(methods)]


def _shown_text(comp, shown) -> str:
    names = [r.method for r in shown]
    rest = len(comp.results) - len(names)
    if rest <= 0:
        return f"Shown: every method ({_names(names)})."
    return (f"Shown: {_names(names)} (the baselines and the best of each class; "
            f"{rest} more with methods=[...] or in the report's interactive view).")  # fmt: skip


# --- the figures ------------------------------------------------------------------------------
def demand_figure(problem):
    """Demand P_D at the bus over the route, with the elevation profile on a second axis."""
    plt = _plt()
    st = problem.stages
    x, xlabel = st.plot_axis()
    fig, ax = plt.subplots(figsize=(11, 3.6))
    ax.step(x[:-1], st.P_D / 1e3, where="post", color="k", lw=0.7, label="demand P_D")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_ylabel("demand P_D [kW]")
    ax.set_xlabel(xlabel)
    route = problem.route
    elevation = ""
    if route is not None and st.kind == "position":
        ax2 = ax.twinx()
        xr = route.s_m / 1000.0  # km, as plot_axis (stages keep the route's own distances)
        ax2.fill_between(xr, route.z_m, route.z_m.min(), color="tab:green", alpha=0.15, lw=0)
        ax2.plot(xr, route.z_m, color="tab:green", lw=0.8)
        ax2.set_ylabel("elevation [m]", color="tab:green")
        elevation = " (green: the elevation, whose climbs and descents shape both)"
    e = st.energy_summary()
    ax.set_title(
        f"{plain_text(problem.name)}: {st.n} stages, {st.ds.sum() / 1000:.2f} km, "
        f"+{e['bus_positive_J'] / 3.6e6:.2f} / {e['bus_negative_J'] / 3.6e6:.2f} kWh at the bus"
    )
    fig.tight_layout()
    return _set_caption(fig, (
        f"The power the two stores must deliver at the DC bus along the route{elevation}: look "
        f"at the peaks (up to {st.P_D.max() / 1e3:.0f} kW) the SC should take off the battery "
        f"and at the braking phases ({-e['bus_negative_J'] / 3.6e6:.2f} kWh in all) that "
        "recharge it."
    ))  # fmt: skip


def detail_window(problem, stages: int = 60):
    """(x0, x1) in plot units: about ``stages`` stages (at most the route) centred on the stage
    of the highest demand, for a detail of the per-method figures."""
    st = problem.stages
    x, _ = st.plot_axis()
    k = int(np.argmax(st.P_D))
    lo = max(0, min(k - stages // 2, st.n - stages))
    hi = min(st.n, lo + stages)
    return float(x[lo]), float(x[hi])


def _per_method_panels(comp, top, bottom, labels, step, window=None, methods=None, lw=0.9):
    """Two stacked panels over the route, one line per shown method (its fixed style): top(r)
    and bottom(r) give the values (stage values drawn as steps when ``step``, state values at
    the stage boundaries otherwise); ``window`` = (x0, x1) limits the x axis."""
    plt = _plt()
    x, xlabel = comp.problem.stages.plot_axis()
    shown = select_results(comp, methods)
    fig, ax = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    if window is not None:
        ax[1].set_xlim(*window)
    for r in shown:
        style = method_style(r.method).line()
        for axis, values in ((ax[0], top(r)), (ax[1], bottom(r))):
            if step:
                axis.step(x[:-1], values, where="post", lw=lw, label=plain_text(r.method),
                          **style)  # fmt: skip
            else:
                axis.plot(x, values, lw=lw, label=plain_text(r.method), **style)
    ax[0].set_ylabel(labels[0])
    ax[1].set_ylabel(labels[1])
    ax[1].set_xlabel(xlabel)
    if shown:
        ax[0].legend(loc="upper right", fontsize=7, ncol=min(3, len(shown)))
    return fig, ax, shown


def power_figure(comp, window=None, methods=None):
    """Battery terminal power P_B and converter (SC) power P_cv per method; ``window`` =
    (x0, x1) in the x axis's units for a detail; ``methods`` as :func:`select_results`."""
    fig, ax, shown = _per_method_panels(
        comp, lambda r: r["P_B"] / 1e3, lambda r: r["P_cv"] / 1e3,
        ("battery P_B [kW]", "converter P_cv [kW]\n(> 0: SC discharges)"), step=True,
        window=window, methods=methods, lw=0.8,
    )  # fmt: skip
    for a in ax:
        a.axhline(0.0, color="0.6", lw=0.5)
    fig.tight_layout()
    where = ""
    if window is not None:
        unit = "km" if comp.problem.stages.kind == "position" else "s"
        where = f" around the highest demand ({window[0]:.3g} to {window[1]:.3g} {unit})"
    return _set_caption(fig, (
        f"Look at how far each method's SC power (lower panel) takes the demand's peaks off "
        f"the battery (upper panel){where}: the flatter the battery's power, the smaller its "
        f"resistive loss. {_shown_text(comp, shown)}"
    ))  # fmt: skip


def soc_figure(comp, methods=None):
    """Battery SoC and SC energy-based SoC per method, with the SC window (dashed);
    ``methods`` as :func:`select_results`."""
    p = comp.problem
    e_max = p.supercapacitor.energy_max_j
    fig, ax, shown = _per_method_panels(
        comp, lambda r: r.soc * 100, lambda r: r.e_sc / e_max * 100,
        ("battery SoC [%]", "SC SoC [%]"), step=False, methods=methods,
    )  # fmt: skip
    lo, hi = (edge * 100 for edge in p.soc_sc_window)
    edges = [ax[1].axhline(edge, color="0.45", ls="--", lw=0.8, gid="sc-window")
             for edge in (lo, hi)]  # fmt: skip
    edges[0].set_label(f"SC window {lo:g}..{hi:g} %")
    ax[1].legend(handles=edges[:1], loc="lower right", fontsize=7)
    fig.tight_layout()
    return _set_caption(fig, (
        f"Look at how deep each method cycles the SC inside its window (dashed, {lo:g} to "
        f"{hi:g} %) and where it recharges it; the lower the battery's SoC falls, the more the "
        f"method cost. {_shown_text(comp, shown)}"
    ))  # fmt: skip


def losses_figure(comp):
    """Stacked bars per method: battery, SC, converter losses and friction braking [kWh]."""
    plt = _plt()
    names = [plain_text(r.method) for r in comp.results]
    fig, ax = plt.subplots(figsize=(11, 4.2))
    bottom = np.zeros(len(names))
    for (key, label), (fill, hatch) in zip(LOSSES, _LOSS_FILL):
        vals = np.array([r.metrics[key] / 3.6e6 for r in comp.results])
        ax.bar(names, vals, bottom=bottom, label=label, color=fill, hatch=hatch,
               edgecolor="0.25", linewidth=0.4)  # fmt: skip
        bottom += vals
    ax.set_ylabel("energy [kWh]")
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)
    for tick in ax.get_xticklabels():
        tick.set_horizontalalignment("right")
        tick.set_rotation_mode("anchor")
    ax.legend(fontsize=8)
    ax.set_title("losses and friction braking over the route")
    fig.tight_layout()
    text = "Look at which loss dominates and how much each method saves on it"
    if comp.results:
        lo, hi = int(np.argmin(bottom)), int(np.argmax(bottom))
        text += (f": {comp.results[lo].method} loses least ({bottom[lo]:.3f} kWh), "
                 f"{comp.results[hi].method} most ({bottom[hi]:.3f} kWh)")  # fmt: skip
    return _set_caption(fig, text + ".")


def _free(bb, others, pad=1.5) -> bool:
    """True when the box ``bb`` (display units, grown by ``pad``) meets none of ``others``."""
    return not any(
        bb.x0 - pad < o.x1 and o.x0 < bb.x1 + pad and bb.y0 - pad < o.y1 and o.y0 < bb.y1 + pad
        for o in others
    )


def _within(bb, frame, pad=2.0) -> bool:
    """True when the box ``bb`` lies inside ``frame`` less ``pad`` (always, for no frame)."""
    return frame is None or (bb.x0 >= frame.x0 + pad and bb.x1 <= frame.x1 - pad
                             and bb.y0 >= frame.y0 + pad and bb.y1 <= frame.y1 - pad)  # fmt: skip


def _candidates(radii, directions=16):
    """Offsets (dx, dy) [points] with their text anchors, nearest first, right-up first."""
    out = []
    for r in radii:
        for j in range(directions):
            a = math.radians(30.0 + 360.0 * j / directions)
            dx, dy = r * math.cos(a), r * math.sin(a)
            ha = "left" if dx > 0.3 * r else ("right" if dx < -0.3 * r else "center")
            va = "bottom" if dy > 0.3 * r else ("top" if dy < -0.3 * r else "center")
            out.append((dx, dy, ha, va, r))
    return out


def place_labels(ax, xy, labels, *, colors=None, fontsize=7, marker_pt=4.0, leader_pt=11.0):
    """Label the points ``xy`` (data units) so that no two labels overlap and no label covers
    a point: greedy, the most crowded points first, each label at the nearest of a ring of
    candidate positions whose text box (measured with the renderer) is free and inside the
    axes; a label set further than ``leader_pt`` from its point gets a leader line. Call it
    after the figure's layout is final (tight_layout moves the axes). Returns the Texts."""
    from matplotlib.transforms import Bbox

    fig = ax.figure
    ax.set_xlim(ax.get_xlim())  # the leader lines must not rescale the axes
    ax.set_ylim(ax.get_ylim())
    renderer = fig.canvas.get_renderer()
    px = fig.dpi / 72.0
    pts = ax.transData.transform(np.asarray(xy, dtype=float).reshape(-1, 2))
    rad = marker_pt * px
    placed = [Bbox.from_extents(x - rad, y - rad, x + rad, y + rad) for x, y in pts]
    frame = ax.get_window_extent(renderer)
    crowd = [int(np.sum(np.hypot(*(pts - p).T) < 40 * px)) for p in pts]
    order = sorted(range(len(pts)), key=lambda i: (-crowd[i], i))
    near = _candidates((6, 10, 15, 21, 28, 36, 46, 58, 72))
    far = _candidates(range(80, 400, 10), 24)
    fig_box = fig.bbox
    texts = [None] * len(pts)
    for i in order:
        color = colors[i] if colors is not None else "k"
        t = ax.annotate(labels[i], xy[i], xytext=(0, 0), textcoords="offset points",
                        fontsize=fontsize, color=color, annotation_clip=False, gid="method-label")  # fmt: skip
        choice = None
        for within, pool in ((frame, near), (frame, far), (fig_box, far), (None, far)):
            for dx, dy, ha, va, r in pool:
                t.set_position((dx, dy))
                t.set_ha(ha)
                t.set_va(va)
                bb = t.get_window_extent(renderer)
                if _within(bb, within) and _free(bb, placed):
                    choice = (bb, r)
                    break
            if choice is not None:
                break
        if choice is None:  # nowhere free within 400 points (never seen): the last one tried
            choice = (bb, r)
        bb, r = choice
        placed.append(bb)
        texts[i] = t
        if r > leader_pt:  # a leader line from the point to the nearest point of the box
            x, y = pts[i]
            ex, ey = min(max(x, bb.x0), bb.x1), min(max(y, bb.y0), bb.y1)
            start = np.array([x, y]) + (np.array([ex, ey]) - [x, y]) * (rad / max(
                np.hypot(ex - x, ey - y), 1e-9))  # fmt: skip
            line = ax.transData.inverted().transform([start, [ex, ey]])
            ax.plot(line[:, 0], line[:, 1], color=color, lw=0.5, alpha=0.8, clip_on=False,
                    gid="leader-line")  # fmt: skip
    return texts


def _decades(lo: float, hi: float, least: float = 1.5) -> tuple[float, float]:
    """(lo, hi) widened about its middle (in log) to span at least ``least`` decades."""
    span = math.log10(hi / lo)
    if span >= least:
        return lo, hi
    grow = 10 ** ((least - span) / 2)
    return lo / grow, hi * grow


def tradeoff_figure(comp):
    """Every method as a point: gap to the certified bound [%] against computing time [s], in
    its style's colour and its class's marker; a time below TIME_FLOOR_S (a gap below
    GAP_FLOOR_PCT) is drawn at the floor with a left (down) pointing marker, and the legend
    says so; labels are placed so that they do not overlap (:func:`place_labels`)."""
    plt = _plt()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(9, 5.2))
    points, labels, colors = [], [], []
    clamped_t = clamped_g = below = 0
    left_out = []
    for r in comp.results:
        gap = r.gap_pct
        if gap is None or not r.feasible:
            left_out.append(r.method)
            continue
        style = method_style(r.method)
        t_raw = r.metrics["solve_time_s"]
        t = max(t_raw, TIME_FLOOR_S)
        g = max(gap, GAP_FLOOR_PCT)
        label = plain_text(r.method)
        if gap < 0:  # below a certified bound: a bug somewhere, never hidden
            label += f" (BELOW THE BOUND: {gap:.2g} %)"
            marker, color, size, gid = "X", "red", 80, "below-bound"
            below += 1
        elif t_raw < TIME_FLOOR_S:
            marker, color, size, gid = "<", style.color, 55, "clamped-time"
            clamped_t += 1
            clamped_g += gap < GAP_FLOOR_PCT
        elif gap < GAP_FLOOR_PCT:
            marker, color, size, gid = "v", style.color, 55, "clamped-gap"
            clamped_g += 1
        else:
            marker, color, size, gid = style.marker, style.color, 40, "method-point"
        ax.scatter([t], [g], marker=marker, s=size, color=color, zorder=3, gid=gid)
        points.append((t, g))
        labels.append(label)
        colors.append(color)
    handles = [Line2D([], [], ls="", marker=m, color="0.3", label=lab)
               for lab, m, _, _ in CLASSES.values()]  # fmt: skip
    if clamped_t:
        handles.append(Line2D([], [], ls="", marker="<", color="0.3", markersize=7,
                              label=f"< {_sci(TIME_FLOOR_S)} s, drawn at {_sci(TIME_FLOOR_S)}"))  # fmt: skip
    if clamped_g:
        handles.append(Line2D([], [], ls="", marker="v", color="0.3", markersize=7,
                              label=f"< {_sci(GAP_FLOOR_PCT)} %, drawn at {_sci(GAP_FLOOR_PCT)}"))  # fmt: skip
    if below:
        handles.append(Line2D([], [], ls="", marker="X", color="red", label="below the bound"))
    if points:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ts, gs = np.array(points).T
        # the floors are the least values drawn; 1.5 decades or more each, major ticks labelled
        ax.set_xlim(*_decades(ts.min() / 2.5, ts.max() * 6))
        ax.set_ylim(*_decades(gs.min() / 3, gs.max() * 4))
        from matplotlib.ticker import NullFormatter

        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        if clamped_t:
            ax.axvline(TIME_FLOOR_S, color="0.6", lw=0.6, ls=":", zorder=1)
        if clamped_g:
            ax.axhline(GAP_FLOOR_PCT, color="0.6", lw=0.6, ls=":", zorder=1)
    else:
        ax.text(0.5, 0.5, "no feasible result with a gap to a bound\n(compare(..., bound=True))",
                ha="center", va="center", transform=ax.transAxes)  # fmt: skip
    ax.set_xlabel("computing time [s] (planning and all decisions)")
    ax.set_ylabel("gap to the certified lower bound [%]")
    ax.legend(handles=handles, fontsize=8, title="what the method knows", title_fontsize=8,
              loc="upper left", bbox_to_anchor=(1.01, 1.0))  # fmt: skip
    ax.grid(True, which="both", lw=0.3)
    ax.set_title("gap to the bound against computing time")
    fig.tight_layout()
    if points:
        place_labels(ax, points, labels, colors=colors)
    text = "Lower is closer to the optimum, further left is faster"
    drawn = [r for r in comp.results if r.gap_pct is not None and r.feasible and r.gap_pct >= 0]
    if drawn:
        best = min(drawn, key=lambda r: (r.gap_pct, r.metrics["solve_time_s"]))
        text += (f": {best.method} comes closest to the bound ({best.gap_pct:.3g} % in "
                 f"{best.metrics['solve_time_s']:.3g} s)")  # fmt: skip
    notes = []
    if clamped_t:
        notes.append(f"a time < {_sci(TIME_FLOOR_S)} s is drawn at {_sci(TIME_FLOOR_S)} "
                     "(left-pointing marker)")  # fmt: skip
    if clamped_g:
        notes.append(f"a gap < {_sci(GAP_FLOOR_PCT)} % at {_sci(GAP_FLOOR_PCT)} (down-pointing "
                     "marker)")  # fmt: skip
    if left_out:
        notes.append(f"not drawn (infeasible or without a bound): {_names(left_out)}")
    text += "; " + "; ".join(notes) + "." if notes else "."
    return _set_caption(fig, text)


def pareto_figure(pareto, ax=None):
    """Energy against battery wear (emsopt.pareto): each method's points over the weights
    joined into its front, in its style; the baselines as single points; the certified
    frontier F(x) = max_i (LB(w_i) - w_i x) as a black line with the region below it shaded,
    where no policy can lie. Energy is the objective without the wear [kWh]; wear in a power
    of ten of the per cent of nominal capacity chosen for the data."""
    plt = _plt()

    df = pareto.points
    ok = df[df["feasible"]]
    if ax is None:
        fig, ax = plt.subplots(figsize=(9, 5.4))
    else:
        fig = ax.figure
    wear = ok["battery_wear_pct"].to_numpy()
    top = float(np.max(wear)) if wear.size else 1.0
    exp = int(math.floor(math.log10(top))) if top > 0 else 0
    unit = 10.0**exp
    x_hi = 1.15 * top if top > 0 else 1.0
    xs = np.linspace(0.0, x_hi, 400)
    f = pareto.frontier(xs)
    # the energy axis spans the fronts; a baseline far above them (battery only without
    # recuperation spends far more) is drawn at the top edge with its value written
    y_all = ok["energy_J"].to_numpy() / 3.6e6
    fronts_y = ok[ok["kind"] == "method"]["energy_J"].to_numpy() / 3.6e6
    core = fronts_y if fronts_y.size else y_all
    y_cap = np.inf
    if core.size:
        f_lo = float(np.min(core))
        if np.isfinite(f).any():
            f_lo = min(f_lo, float(np.min(f[np.isfinite(f) & (xs <= top)])) / 3.6e6)
        y_cap = float(np.max(core)) + 1.5 * max(float(np.max(core)) - f_lo, 1e-3 * abs(f_lo))
    lines = [(r, df[df["method"] == r]) for r in dict.fromkeys(ok["method"])]
    for name, rows in lines:
        rows = rows[rows["feasible"]].sort_values("battery_wear_pct")
        style = method_style(name)
        x, y = rows["battery_wear_pct"] / unit, rows["energy_J"] / 3.6e6
        if (rows["kind"] == "baseline").all():
            far = y > y_cap
            if (~far).any():
                ax.scatter(x[~far], y[~far], marker="D", s=46, color=style.color, zorder=4,
                           edgecolor="white", label=f"{plain_text(name)} (baseline)",
                           gid="baseline-point")  # fmt: skip
            for xi, yi in zip(x[far], y[far]):
                ax.scatter([xi], [y_cap], marker="^", s=60, color=style.color, zorder=4,
                           clip_on=False, gid="baseline-off-axis",
                           label=f"{plain_text(name)} (baseline, {yi:.4g} kWh: above the axis)")  # fmt: skip
            continue
        ax.plot(x, y, marker=style.marker, ms=5, lw=1.3, label=plain_text(name), zorder=3,
                gid="method-front", **style.line())  # fmt: skip
    finite = np.isfinite(f)
    y_pts = np.minimum(y_all, y_cap)
    if finite.any():
        fk = f / 3.6e6
        lo = min(float(np.min(fk[finite & (xs <= top)])) if top > 0 else float(fk[0]),
                 float(np.min(y_pts)) if y_pts.size else float(fk[0]))  # fmt: skip
        hi = float(np.max(y_pts)) if y_pts.size else float(np.max(fk[finite]))
        pad = 0.06 * max(hi - lo, 1e-6)
        floor = lo - pad
        ax.plot(xs / unit, fk, color="black", lw=1.2, zorder=2, gid="frontier",
                label="certified frontier max_i (LB(w_i) - w_i x)")  # fmt: skip
        ax.fill_between(xs / unit, floor, fk, where=fk > floor, facecolor="0.88", hatch="///",
                        edgecolor="0.6", lw=0.0, zorder=1, gid="certified-region",
                        label="no policy can lie here (certified)")  # fmt: skip
        ax.set_ylim(floor, hi + pad)
    ax.set_xlim(0.0, x_hi / unit)
    ax.set_xlabel(f"battery wear on the trip [1e{exp} % of nominal capacity]"
                  if exp else "battery wear on the trip [% of nominal capacity]")  # fmt: skip
    ax.set_ylabel("energy: battery chemical energy + c_I sum I_B^2 dt [kWh]")
    ax.set_title(f"energy against battery wear: {plain_text(pareto.problem.name)}")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    wx = ", ".join(f"{w / pareto.economic_weight:.3g}" for w in pareto.weights)
    text = (f"Each method's points are its runs at the wear weights {wx} times the economic "
            f"weight ({pareto.economic_weight:.3g} J per %); no policy of any method can lie in "
            "the shaded region, below the certified frontier")  # fmt: skip
    fronts = ok[ok["kind"] == "method"]
    if len(pareto.weights) > 1 and len(fronts):
        best = min(dict.fromkeys(fronts["method"]),
                   key=lambda m: fronts[fronts["method"] == m]["gap_pct"].mean())  # fmt: skip
        rows = fronts[fronts["method"] == best].sort_values("weight_j_per_pct")
        if len(rows) > 1 and rows["battery_wear_pct"].iloc[0] > 0:
            a, b = rows.iloc[0], rows.iloc[-1]
            cut = (1 - b["battery_wear_pct"] / a["battery_wear_pct"]) * 100
            more = (b["energy_J"] / a["energy_J"] - 1) * 100
            text += (f"; {best}'s wear falls {cut:.3g} % from the smallest to the largest weight "
                     f"for {more:.3g} % more energy")  # fmt: skip
    bad = pareto.violations()
    if len(bad):
        text += f"; BELOW THE FRONTIER (a bug): {_names(list(bad['method']))}"
    return _set_caption(fig, text + ".")


def track_figure(route):
    """The route's track drawn from latitude and longitude (GPX routes); None without."""
    if route is None or route.lat_deg is None or route.lon_deg is None:
        return None
    plt = _plt()
    lat, lon = np.asarray(route.lat_deg), np.asarray(route.lon_deg)
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(lon, lat, color="0.4", lw=0.8)
    # the track's own points (the route's knots may differ in number: stops, resampling)
    sc = None
    if np.size(route.z_m) == lat.size:
        sc = ax.scatter(lon, lat, c=route.z_m, s=4, cmap="viridis")
    ax.plot(lon[:1], lat[:1], "go", label="start")
    ax.plot(lon[-1:], lat[-1:], "rs", label="end")
    ax.set_aspect(1.0 / np.cos(np.radians(np.mean(lat))))
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("latitude [deg]")
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="elevation [m]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _set_caption(fig, "The route drawn from its GPX latitude and longitude, coloured by "
                             "elevation: look for the climbs the battery and the SC must cover.")  # fmt: skip


def comparison_figures(comp, methods=None) -> dict:
    """The comparison figures by key (see :data:`FIGURES`); ``methods`` chooses the methods of
    the time series (:func:`select_results`), each figure's caption by :func:`caption`."""
    return {
        "demand": demand_figure(comp.problem),
        "power": power_figure(comp, methods=methods),
        "power_detail": power_figure(comp, window=detail_window(comp.problem), methods=methods),
        "soc": soc_figure(comp, methods=methods),
        "losses": losses_figure(comp),
        "tradeoff": tradeoff_figure(comp),
    }


def sizing_figure(sizing, ax=None):
    """The total cost against the SC bank's size (emsopt.Sizing.plot): the certified curve (no
    policy of that size below it), dp's costs above it, the joint program's bound and its
    continuous optimum; where the battery's strings were sized too, one curve per battery
    size, in its colour.

    Parameters
    ----------
    sizing : Sizing
        What emsopt.size found.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes (default: a new figure).

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    else:
        fig = ax.figure
    df = sizing.table
    sized_b = "battery_strings" in df
    curve = df["bound_total_eur"].to_numpy() / 1e3
    finite = curve[np.isfinite(curve)]
    dp_costs = df["dp_total_eur"].to_numpy() / 1e3 if "dp_total_eur" in df else finite
    top = np.nanmax(np.r_[finite, dp_costs[np.isfinite(dp_costs)]])
    floor = np.nanmin(finite) - 0.25 * max(top - np.nanmin(finite), 1e-9)
    groups = df.groupby("battery_strings") if sized_b else [(None, df)]
    dp_label = "dp (feasible, the plant's cost)"
    for i, (nb, part) in enumerate(groups):
        colour = f"C{i}" if sized_b else "0.3"
        label = f"{nb} battery strings: certified bound" if sized_b else (
            "certified bound at each size")  # fmt: skip
        ax.plot(part["strings"], part["bound_total_eur"] / 1e3, "-", color=colour, label=label)
        if not sized_b:
            ax.fill_between(part["strings"], part["bound_total_eur"] / 1e3, floor, color="0.88",
                            hatch="//", edgecolor="0.65", label="no policy of that size below")  # fmt: skip
        ok = part["dp_status"] == "ok" if "dp_status" in part else part["strings"] < 0
        if ok.any():
            ax.plot(part.loc[ok, "strings"], part.loc[ok, "dp_total_eur"] / 1e3, "o",
                    color=f"C{i}" if sized_b else "C0", label=dp_label)  # fmt: skip
            dp_label = "_"  # one legend entry (in each curve's colour)
    ax.axhline(sizing.bound_eur / 1e3, color="0.3", linestyle=":",
               label="the joint program's bound: no size below")  # fmt: skip
    opt = f"joint program's optimum, {sizing.strings_continuous:.2f} strings"
    if sized_b:
        opt += f" (battery {sizing.battery_strings_continuous:.2f})"
    ax.axvline(sizing.strings_continuous, color="C3", linestyle="--", label=opt)
    ax.set_ylim(floor, top + 0.1 * (top - floor))
    ax.set_xlabel("SC strings in parallel")
    ax.set_ylabel("total cost over the life [kEUR]")
    s = sizing.settings
    title = (f"{s['scenario']}: energy at {s['energy_price_eur_per_kwh']} EUR/kWh over "
             f"{s['trips']:.0f} trips + cells at {s['cell_price_eur']} EUR")  # fmt: skip
    if sized_b:
        title += f"\n+ the battery at {s['battery_price_eur_per_kwh']} EUR/kWh"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7 if sized_b else 8)
    return fig
