"""The figures of a comparison (and of its scenario), as matplotlib Figures.

Every function takes a :class:`~emsopt.Comparison` (or a problem) and returns a new Figure; the
HTML report (:mod:`emsopt.report`) and ``Comparison.figures()`` use them. Units are in the axis
labels; the x axis is distance for position-based stages, time otherwise.
"""

from __future__ import annotations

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


def plain_text(text) -> str:
    """User text (a scenario, route or method name) for a figure, shown as typed: matplotlib
    reads a pair of '$' as math (and fails on an unbalanced one), so each '$' is escaped."""
    return str(text).replace("$", r"\$")


def _plt():
    import matplotlib.pyplot as plt  # late: importing emsopt does not load matplotlib

    return plt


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
    if route is not None and st.kind == "position":
        ax2 = ax.twinx()
        xr = route.s_m / 1000.0  # km, as plot_axis (stages keep the route's own distances)
        ax2.fill_between(xr, route.z_m, route.z_m.min(), color="tab:green", alpha=0.15, lw=0)
        ax2.plot(xr, route.z_m, color="tab:green", lw=0.8)
        ax2.set_ylabel("elevation [m]", color="tab:green")
    e = st.energy_summary()
    ax.set_title(
        f"{plain_text(problem.name)}: {st.n} stages, {st.ds.sum() / 1000:.2f} km, "
        f"+{e['bus_positive_J'] / 3.6e6:.2f} / {e['bus_negative_J'] / 3.6e6:.2f} kWh at the bus"
    )
    fig.tight_layout()
    return fig


def detail_window(problem, stages: int = 60):
    """(x0, x1) in plot units: about ``stages`` stages (at most the route) centred on the stage
    of the highest demand, for a detail of the per-method figures."""
    st = problem.stages
    x, _ = st.plot_axis()
    k = int(np.argmax(st.P_D))
    lo = max(0, min(k - stages // 2, st.n - stages))
    hi = min(st.n, lo + stages)
    return float(x[lo]), float(x[hi])


def _per_method_panels(comp, top, bottom, labels, step, window=None):
    """Two stacked panels over the route, one line per method: top(r) and bottom(r) give the
    values (stage values drawn as steps when ``step``, state values at the stage boundaries
    otherwise); ``window`` = (x0, x1) limits the x axis."""
    plt = _plt()
    x, xlabel = comp.problem.stages.plot_axis()
    fig, ax = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    if window is not None:
        ax[1].set_xlim(*window)
    for r in comp.results:
        for axis, values in ((ax[0], top(r)), (ax[1], bottom(r))):
            if step:
                axis.step(x[:-1], values, where="post", lw=0.7, label=plain_text(r.method))
            else:
                axis.plot(x, values, lw=0.9, label=plain_text(r.method))
    ax[0].set_ylabel(labels[0])
    ax[1].set_ylabel(labels[1])
    ax[1].set_xlabel(xlabel)
    ax[0].legend(loc="upper right", fontsize=7, ncol=3)
    fig.tight_layout()
    return fig, ax


def power_figure(comp, window=None):
    """Battery terminal power P_B and converter (SC) power P_cv per method; ``window`` =
    (x0, x1) in the x axis's units for a detail."""
    fig, _ = _per_method_panels(
        comp, lambda r: r["P_B"] / 1e3, lambda r: r["P_cv"] / 1e3,
        ("battery P_B [kW]", "converter P_cv [kW]\n(> 0: SC discharges)"), step=True,
        window=window,
    )  # fmt: skip
    return fig


def soc_figure(comp):
    """Battery SoC and SC energy-based SoC per method, with the SC window."""
    p = comp.problem
    e_max = p.supercapacitor.energy_max_j
    fig, ax = _per_method_panels(
        comp, lambda r: r.soc * 100, lambda r: r.e_sc / e_max * 100,
        ("battery SoC [%]", "SC SoC [%]"), step=False,
    )  # fmt: skip
    for edge in p.soc_sc_window:
        ax[1].axhline(edge * 100, color="0.5", ls="--", lw=0.7)
    return fig


def losses_figure(comp):
    """Stacked bars per method: battery, SC, converter losses and friction braking [kWh]."""
    plt = _plt()
    names = [plain_text(r.method) for r in comp.results]
    fig, ax = plt.subplots(figsize=(11, 4.2))
    bottom = np.zeros(len(names))
    for key, label in LOSSES:
        vals = np.array([r.metrics[key] / 3.6e6 for r in comp.results])
        ax.bar(names, vals, bottom=bottom, label=label)
        bottom += vals
    ax.set_ylabel("energy [kWh]")
    ax.tick_params(axis="x", labelrotation=35, labelsize=8)
    ax.legend(fontsize=8)
    ax.set_title("losses and friction braking over the route")
    fig.tight_layout()
    return fig


def tradeoff_figure(comp):
    """Every method as a point: gap to the certified bound [%] against computing time [s]."""
    plt = _plt()
    from .comparison import method_class

    fig, ax = plt.subplots(figsize=(8, 5))
    markers = {"causal": "o", "look-ahead": "s", "full route": "^"}
    drawn = 0
    for r in comp.results:
        gap = r.gap_pct
        if gap is None or not r.feasible:
            continue
        kind = method_class(r.method, r.options).split(" p=")[0]
        t = max(r.metrics["solve_time_s"], 1e-4)
        label = plain_text(r.method)
        if gap < 0:  # below a certified bound: a bug somewhere, never hidden
            label += f" (BELOW THE BOUND: {gap:.2g} %)"
            ax.scatter([t], [1e-4], marker="X", s=80, color="red")
        else:
            ax.scatter([t], [max(gap, 1e-4)], marker=markers.get(kind, "x"), s=40)
        ax.annotate(label, (t, max(gap, 1e-4)), fontsize=7, xytext=(4, 3),
                    textcoords="offset points")  # fmt: skip
        drawn += 1
    for kind, m in markers.items():
        ax.scatter([], [], marker=m, color="0.3", label=kind)
    if drawn:
        ax.set_xscale("log")
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no feasible result with a gap to a bound\n(compare(..., bound=True))",
                ha="center", va="center", transform=ax.transAxes)  # fmt: skip
    ax.set_xlabel("computing time [s] (planning and all decisions)")
    ax.set_ylabel("gap to the lower bound [%]")
    ax.legend(fontsize=8, title="what the method knows", title_fontsize=8)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    return fig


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
    return fig


def comparison_figures(comp) -> dict:
    """The comparison figures by key (see :data:`FIGURES`)."""
    return {
        "demand": demand_figure(comp.problem),
        "power": power_figure(comp),
        "power_detail": power_figure(comp, window=detail_window(comp.problem)),
        "soc": soc_figure(comp),
        "losses": losses_figure(comp),
        "tradeoff": tradeoff_figure(comp),
    }
