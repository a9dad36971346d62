"""The HTML report of a comparison: one self-contained file (figures embedded as PNG data, no
script or style from the network), readable offline and in CI artefacts.

Sections: the scenario (vehicle and stores, the route with its elevation profile and, for a GPX
route, its track drawn from latitude and longitude), the table (architecture.md section 7 metrics, what
each method knows, its gap to the certified bound), then the comparison figures
(:mod:`emsopt.figures`). A few lines of inline script count the figures the browser decoded
and write the count into ``<body data-figures-rendered>``; the tests read it from headless
Chromium.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
from pathlib import Path

from .errors import InvalidParameterError

TABLE_COLUMNS = (
    # (metrics key or special, header, format)
    ("method", "method", "s"),
    ("class", "knows", "s"),
    ("status", "status", "s"),
    ("objective_J", "battery chemical energy [kWh]", "kwh"),
    ("gap_pct", "gap to the bound [%]", ".3f"),
    ("soc_batt_final", "final battery SoC [%]", "pct"),
    ("c_rate_max", "max C-rate [1/h]", ".3f"),
    ("c_rate_std", "C-rate std [1/h]", ".3f"),
    ("soc_sc_final", "final SC SoC [%]", "pct"),
    ("friction_brake_J", "friction brakes [kWh]", "kwh"),
    ("improvement_pct", "improvement vs battery only [%]", ".2f"),
    ("solve_time_s", "computing time [s]", ".3f"),
)

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1150px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f2f2f2; } td.s { text-align: left; }
tr.bad td { color: #a00; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #555; }
.small { font-size: 0.85em; color: #555; }
"""

CHECK = """
window.addEventListener("load", function () {
  var imgs = document.querySelectorAll("figure img");
  var ok = 0;
  imgs.forEach(function (im) { if (im.complete && im.naturalWidth > 0) { ok += 1; } });
  document.body.setAttribute("data-figures-rendered", String(ok));
  document.body.setAttribute("data-figures-total", String(imgs.length));
});
"""


def _png(fig) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _cell(value, fmt) -> tuple[str, str]:
    if value is None or (isinstance(value, float) and value != value):
        return "-", ""
    if fmt == "s":
        return html.escape(str(value)), "s"
    if fmt == "kwh":
        return f"{value / 3.6e6:.4f}", ""
    if fmt == "pct":
        return f"{value * 100:.2f}", ""
    return format(value, fmt), ""


def table_html(comp) -> str:
    """The comparison table as an HTML table (id ``results``)."""
    from .comparison import method_class

    head = "".join(f"<th>{html.escape(h)}</th>" for _, h, _ in TABLE_COLUMNS)
    rows = []
    for r in comp.results:
        m = dict(r.metrics)
        m["class"] = method_class(r.method, r.options)
        cells = []
        for key, _, fmt in TABLE_COLUMNS:
            text, cls = _cell(m.get(key), fmt)
            cells.append(f'<td class="{cls}">{text}</td>' if cls else f"<td>{text}</td>")
        bad = ' class="bad"' if not r.feasible or r.status != "ok" else ""
        rows.append(f"<tr{bad}>{''.join(cells)}</tr>")
    return (
        f'<table id="results"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
    )


def _summary_rows(problem) -> list[tuple[str, str]]:
    st, bat, sc = problem.stages, problem.battery, problem.supercapacitor
    conv = problem.powertrain.converter
    veh = problem.powertrain.vehicle
    e = st.energy_summary()
    rows = [
        ("stages", f"{st.n} {st.kind}-based ({st.dt_mode}), {st.dt.sum():.0f} s, "
                   f"{st.ds.sum() / 1000:.2f} km"),
        ("demand at the bus", f"+{e['bus_positive_J'] / 3.6e6:.2f} kWh / "
                              f"{e['bus_negative_J'] / 3.6e6:.2f} kWh, peak "
                              f"{st.P_D.max() / 1e3:.1f} kW"),
        ("vehicle", f"{veh.mass_kg:.0f} kg, frontal area {veh.frontal_area_m2:g} m2, "
                    f"c_d {veh.drag_coefficient:g}, c_r {veh.rolling_coefficient:g}"),
        ("battery", f"{bat.cells_series}s{bat.cells_parallel}p, {bat.capacity_ah:.0f} Ah, "
                    f"Voc {bat.ocv_table_v.min():.0f}..{bat.ocv_table_v.max():.0f} V, "
                    f"SoC {problem.soc_batt_initial:.2f} in {bat.soc_min:.2f}..{bat.soc_max:.2f}"),
        ("supercapacitor", f"{sc.capacitance_f:.1f} F, ESR {sc.esr_ohm * 1e3:.1f} mOhm, "
                           f"{sc.energy_max_j / 3.6e6 * 1e3:.0f} Wh, SoC "
                           f"{problem.soc_sc_initial:.2f} in {sc.soc_min:.2f}..{sc.soc_max:.2f}"),
        ("converter", f"{conv.rated_power_w / 1e3:.0f} kW, efficiency "
                      f"{conv.efficiency.min():.3f}..{conv.efficiency.max():.3f}"),
        ("terminal SC condition", problem.terminal_sc),
        ("battery stress weight c_I", f"{problem.current_weight:g} W/A2"),
    ]  # fmt: skip
    route = problem.route
    if route is not None:
        rows.insert(0, ("route", f"{route.name} ({route.source or 'no source given'}), "
                                 f"elevation {route.z_m.min():.0f}..{route.z_m.max():.0f} m, "
                                 f"{route.stop_s_m.size} stops"))  # fmt: skip
    return rows


def render_report(comp, *, title: str | None = None) -> str:
    """The report as one HTML string."""
    from . import __version__
    from .figures import comparison_figures, track_figure

    p = comp.problem
    title = title or f"emsopt comparison: {p.name}"
    bound = comp.bound_J
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{CSS}</style><script>{CHECK}</script></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="small">emsopt {html.escape(__version__)}, written '
        f"{_dt.datetime.now().isoformat(timespec='seconds')}. "
        + (
            f"Certified lower bound (convex relaxation): {bound / 3.6e6:.4f} kWh."
            if bound
            else "No bound was computed (compare(..., bound=False))."
        )
        + "</p>",
        '<h2 id="scenario">Scenario</h2><table id="scenario-table"><tbody>',
    ]
    for key, value in _summary_rows(p):
        parts.append(f'<tr><th class="s">{html.escape(key)}</th>'
                     f'<td class="s">{html.escape(value)}</td></tr>')  # fmt: skip
    parts.append("</tbody></table>")
    import matplotlib.pyplot as plt

    try:
        figs = comparison_figures(comp)
        track = track_figure(p.route)
        return _assemble(parts, figs, track, comp)
    finally:
        plt.close("all")


def _assemble(parts, figs, track, comp) -> str:
    from .figures import FIGURES

    if track is not None:
        parts.append(
            f'<figure id="fig-track"><img alt="route track" src="data:image/png;base64,'
            f'{_png(track)}"><figcaption>The route drawn from its GPX latitude and longitude, '
            "coloured by elevation.</figcaption></figure>"
        )
    parts.append('<h2 id="table">Results</h2>')
    parts.append(
        '<p class="small">Every method is run through the same plant; the gap is the simulated '
        "objective's distance from the certified lower bound. Rows in red did not meet the "
        "demand or the terminal SC condition.</p>"
    )
    parts.append(table_html(comp))
    parts.append('<h2 id="figures">Figures</h2>')
    for key, caption in FIGURES:
        parts.append(
            f'<figure id="fig-{key}"><img alt="{html.escape(caption)}" '
            f'src="data:image/png;base64,{_png(figs[key])}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>"
        )
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(comp, path, *, title: str | None = None) -> str:
    """Write the report to ``path`` (its folder must exist); returns the path as a string."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise InvalidParameterError(f"report: '{path}' should end in .html")
    if not path.parent.exists():
        raise InvalidParameterError(f"report: folder '{path.parent}' does not exist")
    path.write_text(render_report(comp, title=title), encoding="utf-8")
    return str(path)
