"""The HTML report of a comparison: one self-contained file (figures embedded as PNG data, the
interactive view's data as JSON, its script and style written inline, nothing from the
network; a Content-Security-Policy forbids the browser to fetch anything), readable offline
and in CI artefacts.

Sections: the scenario (vehicle and stores, the route with its elevation profile and, for a GPX
route, its track drawn from latitude and longitude), the table (architecture.md section 7
metrics, what each method knows, its gap to the certified bound), the interactive view (the SC's
SoC, the battery's and the converter's power along the route: a checkbox per method, zoom with
two sliders or by dragging across a panel), then the comparison figures (:mod:`emsopt.figures`),
each with its caption.

The inline script also counts the figures the browser decoded (``<body data-figures-rendered>``)
and, when the page is opened with the fragment ``#selftest``, drives the interactive view as a
reader would (unticks a method, drags a zoom, resets it, zooms with the sliders) and writes what
it saw into ``<pre id="selftest">``; the tests read both from headless Chromium.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
from pathlib import Path

import numpy as np

from .errors import InvalidParameterError

TABLE_COLUMNS = (
    # (metrics key or special, header, format)
    ("method", "method", "s"),
    ("class", "knows", "s"),
    ("status", "status", "s"),
    ("objective_J", "objective: battery chemical energy + c_I sum I_B^2 dt [kWh]", "kwh"),
    ("gap_pct", "gap to the certified lower bound [%]", ".3f"),
    ("soc_batt_final", "final battery SoC [%]", "pct"),
    ("c_rate_max", "max C-rate [1/h]", ".3f"),
    ("c_rate_std", "C-rate std [1/h]", ".3f"),
    ("soc_sc_final", "final SC SoC [%]", "pct"),
    ("friction_brake_J", "friction brakes [kWh]", "kwh"),
    ("improvement_pct", "improvement vs battery only without recuperation [%]", ".2f"),
    ("solve_time_s", "computing time [s]", ".3g"),
)

#: At most this many points per series in the interactive view; a longer route is drawn from
#: the minimum and maximum of each of MAX_POINTS / 2 buckets (its peaks kept), and says so.
MAX_POINTS = 4000

#: The browser may load nothing but the page's own inline script and style and its data: images.
CSP = ("default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
       "script-src 'unsafe-inline'; base-uri 'none'; form-action 'none'")  # fmt: skip

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1150px; color: #222; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f2f2f2; } td.s { text-align: left; white-space: nowrap; }
tr.bad td { color: #a00; }
figure { margin: 1.2em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; margin-top: 0.3em; }
.small { font-size: 0.85em; color: #555; }
#ex-methods { display: flex; flex-wrap: wrap; gap: 0.2em 1.1em; font-size: 0.85em; }
#ex-methods label { white-space: nowrap; cursor: pointer; }
#ex-methods .cls { color: #777; }
#ex-controls { margin: 0.5em 0; font-size: 0.85em; display: flex; flex-wrap: wrap;
               gap: 0.4em 1em; align-items: center; }
#ex-controls input[type=range] { width: 14em; vertical-align: middle; }
#ex-panels { position: relative; touch-action: none; user-select: none; }
#ex-panels svg { display: block; width: 100%; height: auto; cursor: crosshair; }
#ex-panels svg text { font-size: 11px; fill: #333; }
#selftest { white-space: pre-wrap; word-break: break-all; }
.ex-xlabel { text-align: center; font-size: 0.85em; color: #333; }
#ex-select { position: absolute; top: 0; bottom: 0; background: rgba(70, 130, 180, 0.18);
             border: 1px solid rgba(70, 130, 180, 0.6); display: none; pointer-events: none; }
"""

SCRIPT = r"""
(function () {
  "use strict";
  var W = 960, H = 190, L = 66, R = 14, T = 10, B = 26, PW = W - L - R, PH = H - T - B;
  var D = null, S = null;

  function esc(t) {
    return String(t).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;")
      .replace(/"/g, "&quot;");
  }
  function nice(lo, hi, n) {
    var span = hi - lo;
    if (!(span > 0)) { span = Math.abs(hi) || 1; lo -= span / 2; hi += span / 2; span = hi - lo; }
    var raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw))), f = raw / mag;
    var step = (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag, out = [];
    for (var v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
      out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    }
    return {ticks: out, step: step};
  }
  function fmt(v, step) {
    var d = Math.max(0, Math.min(6, -Math.floor(Math.log10(step) + 1e-9)));
    return v.toFixed(d);
  }
  function lower(xs, v) {  // first index with xs[i] >= v
    var a = 0, b = xs.length;
    while (a < b) { var m = (a + b) >> 1; if (xs[m] < v) { a = m + 1; } else { b = m; } }
    return a;
  }
  function visibleNames() {
    return D.methods.filter(function (m) { return S.visible[m.name]; })
      .map(function (m) { return m.name; });
  }

  function panelSvg(p) {
    var xs = D.axes[p.axis], x0 = S.x0, x1 = S.x1, shown = [];
    D.methods.forEach(function (m) { if (S.visible[m.name]) { shown.push(m); } });
    // the index range in view (a step series has one value fewer than its boundaries)
    var n = p.step ? xs.length - 1 : xs.length;
    var i0 = Math.max(0, lower(xs, x0) - 1), i1 = Math.min(n - 1, lower(xs, x1));
    var ylo = Infinity, yhi = -Infinity;
    shown.forEach(function (m) {
      var ys = m.series[p.key];
      for (var i = i0; i <= i1; i++) {
        var y = ys[i];
        if (y !== null) { if (y < ylo) { ylo = y; } if (y > yhi) { yhi = y; } }
      }
    });
    (p.refs || []).concat(p.zero ? [0] : []).forEach(function (v) {
      ylo = Math.min(ylo, v); yhi = Math.max(yhi, v);
    });
    if (!isFinite(ylo)) { ylo = 0; yhi = 1; }
    var pad = (yhi - ylo) * 0.06 || 1; ylo -= pad; yhi += pad;
    var sx = PW / (x1 - x0), sy = PH / (yhi - ylo);
    function px(x) { return (L + (x - x0) * sx).toFixed(1); }
    function py(y) { return (T + (yhi - y) * sy).toFixed(1); }
    var o = ['<svg viewBox="0 0 ' + W + " " + H + '" data-panel="' + p.key + '" data-x0="' +
             x0.toPrecision(8) + '" data-x1="' + x1.toPrecision(8) + '" data-lines="' +
             shown.length + '" role="img" aria-label="' + esc(p.label) + '">'];
    o.push('<defs><clipPath id="clip-' + p.key + '"><rect x="' + L + '" y="' + T + '" width="' +
           PW + '" height="' + PH + '"/></clipPath></defs>');
    o.push('<rect x="' + L + '" y="' + T + '" width="' + PW + '" height="' + PH +
           '" fill="#fff" stroke="#999"/>');
    var tx = nice(x0, x1, 8), ty = nice(ylo, yhi, 5);
    tx.ticks.forEach(function (v) {
      if (v < x0 || v > x1) { return; }
      o.push('<line x1="' + px(v) + '" x2="' + px(v) + '" y1="' + T + '" y2="' + (T + PH) +
             '" stroke="#eee"/><text x="' + px(v) + '" y="' + (H - 10) +
             '" text-anchor="middle" class="xtick">' + fmt(v, tx.step) + "</text>");
    });
    ty.ticks.forEach(function (v) {
      if (v < ylo || v > yhi) { return; }
      o.push('<line x1="' + L + '" x2="' + (L + PW) + '" y1="' + py(v) + '" y2="' + py(v) +
             '" stroke="#eee"/><text x="' + (L - 5) + '" y="' + (+py(v) + 4) +
             '" text-anchor="end">' + fmt(v, ty.step) + "</text>");
    });
    o.push('<text x="12" y="' + (T + PH / 2) + '" transform="rotate(-90 12 ' + (T + PH / 2) +
           ')" text-anchor="middle">' + esc(p.label) + "</text>");
    o.push('<g clip-path="url(#clip-' + p.key + ')">');
    if (p.zero && ylo < 0 && yhi > 0) {
      o.push('<line x1="' + L + '" x2="' + (L + PW) + '" y1="' + py(0) + '" y2="' + py(0) +
             '" stroke="#bbb"/>');
    }
    (p.refs || []).forEach(function (v, j) {
      o.push('<line x1="' + L + '" x2="' + (L + PW) + '" y1="' + py(v) + '" y2="' + py(v) +
             '" stroke="#777" stroke-dasharray="5,3" class="ref"/>');
      if (j === 0 && p.refLabel) {
        o.push('<text x="' + (L + PW - 4) + '" y="' + (+py(v) - 4) +
               '" text-anchor="end" class="ref-label">' + esc(p.refLabel) + "</text>");
      }
    });
    shown.forEach(function (m) {
      var ys = m.series[p.key], pts = [];
      for (var i = i0; i <= i1; i++) {
        var y = ys[i];
        if (y === null) { if (pts.length) { pts.push(null); } continue; }
        pts.push(px(xs[i]) + "," + py(y));
        if (p.step) { pts.push(px(xs[i + 1]) + "," + py(y)); }
      }
      var runs = [], cur = [];
      pts.forEach(function (q) { if (q === null) { runs.push(cur); cur = []; } else { cur.push(q); } });
      runs.push(cur);
      runs.forEach(function (run) {
        if (run.length < 2) { return; }
        o.push('<polyline data-method="' + esc(m.name) + '" fill="none" stroke="' + m.color +
               '" stroke-width="1.5"' + (m.dash ? ' stroke-dasharray="' + m.dash + '"' : "") +
               ' points="' + run.join(" ") + '"/>');
      });
    });
    o.push("</g></svg>");
    return o.join("");
  }

  function render() {
    var box = document.getElementById("ex-panels"), html = [];
    D.panels.forEach(function (p) { html.push(panelSvg(p)); });
    html.push('<div class="ex-xlabel">' + esc(D.xlabel) + '</div><div id="ex-select"></div>');
    box.innerHTML = html.join("");
    var span = D.xmax - D.xmin;
    document.getElementById("ex-from").value = Math.round((S.x0 - D.xmin) / span * 1000);
    document.getElementById("ex-to").value = Math.round((S.x1 - D.xmin) / span * 1000);
    var st = nice(S.x0, S.x1, 8).step / 10;
    document.getElementById("ex-range-text").textContent =
      fmt(S.x0, st) + " to " + fmt(S.x1, st) + " " + D.xunit;
    document.querySelectorAll("#ex-methods input").forEach(function (cb) {
      cb.checked = !!S.visible[cb.getAttribute("data-method")];
    });
  }

  function zoom(a, b) {
    var span = D.xmax - D.xmin, least = span / 1000;
    a = Math.max(D.xmin, Math.min(a, D.xmax)); b = Math.max(D.xmin, Math.min(b, D.xmax));
    if (b < a) { var t = a; a = b; b = t; }
    if (b - a < least) { b = Math.min(D.xmax, a + least); a = b - least; }
    S.x0 = a; S.x1 = b; render();
  }
  function show(name, on) { S.visible[name] = !!on; render(); }

  function controls() {
    var box = document.getElementById("ex-methods");
    D.methods.forEach(function (m) {
      var lab = document.createElement("label");
      lab.innerHTML = '<input type="checkbox" data-method="' + esc(m.name) + '"> ' +
        '<svg width="30" height="10" style="vertical-align: middle"><line x1="1" y1="5" ' +
        'x2="29" y2="5" stroke="' + m.color + '" stroke-width="2"' +
        (m.dash ? ' stroke-dasharray="' + m.dash + '"' : "") + '/></svg> ' + esc(m.name) +
        ' <span class="cls">(' + esc(m.cls) + ")</span>";
      box.appendChild(lab);
      lab.querySelector("input").addEventListener("change", function (ev) {
        show(m.name, ev.target.checked);
      });
    });
    function all(pick) {
      D.methods.forEach(function (m) { S.visible[m.name] = pick(m); }); render();
    }
    document.getElementById("ex-all").addEventListener("click", function () {
      all(function () { return true; });
    });
    document.getElementById("ex-none").addEventListener("click", function () {
      all(function () { return false; });
    });
    document.getElementById("ex-default").addEventListener("click", function () {
      all(function (m) { return m.shown; });
    });
    document.getElementById("ex-reset").addEventListener("click", function () {
      zoom(D.xmin, D.xmax);
    });
    var from = document.getElementById("ex-from"), to = document.getElementById("ex-to");
    function slide() {
      var span = D.xmax - D.xmin, a = +from.value, b = +to.value;
      if (a >= b) { if (this === from) { a = b - 1; } else { b = a + 1; } }
      zoom(D.xmin + span * a / 1000, D.xmin + span * b / 1000);
    }
    from.addEventListener("input", slide); to.addEventListener("input", slide);
    // drag across a panel to zoom into that stretch; double-click to see the whole route
    var panels = document.getElementById("ex-panels"), drag = null;
    function dataX(clientX) {
      var svg = panels.querySelector("svg"), r = svg.getBoundingClientRect(), k = r.width / W;
      var f = Math.max(0, Math.min(1, ((clientX - r.left) / k - L) / PW));
      return S.x0 + f * (S.x1 - S.x0);
    }
    function band(a, b) {
      var sel = document.getElementById("ex-select"), r = panels.getBoundingClientRect();
      sel.style.display = "block";
      sel.style.left = (Math.min(a, b) - r.left) + "px";
      sel.style.width = Math.abs(b - a) + "px";
    }
    panels.addEventListener("pointerdown", function (ev) {
      if (ev.button !== 0) { return; }
      drag = ev.clientX; band(drag, drag); ev.preventDefault();
    });
    window.addEventListener("pointermove", function (ev) {
      if (drag !== null) { band(drag, ev.clientX); }
    });
    window.addEventListener("pointerup", function (ev) {
      if (drag === null) { return; }
      var a = drag; drag = null;
      document.getElementById("ex-select").style.display = "none";
      if (Math.abs(ev.clientX - a) > 4) { zoom(dataX(a), dataX(ev.clientX)); }
    });
    panels.addEventListener("dblclick", function () { zoom(D.xmin, D.xmax); });
  }

  function selftest() {
    var out = {ok: false};
    function lines(name) {
      return document.querySelectorAll('#ex-panels polyline[data-method="' + name + '"]').length;
    }
    function pointer(type, x, y) {
      var target = type === "pointerdown" ? document.getElementById("ex-panels") : window;
      target.dispatchEvent(new PointerEvent(type, {clientX: x, clientY: y, bubbles: true,
                                                   button: 0, pointerId: 1, isPrimary: true}));
    }
    try {
      var name = visibleNames()[0];
      out.method = name;
      out.visible_before = visibleNames();
      out.lines_before = lines(name);
      document.querySelector('#ex-methods input[data-method="' + name + '"]').click();
      out.visible_after = visibleNames();
      out.lines_after = lines(name);
      out.checked_after = document.querySelector('#ex-methods input[data-method="' + name +
                                                 '"]').checked;
      var svg = document.querySelector("#ex-panels svg"), r = svg.getBoundingClientRect();
      var k = r.width / W, y = r.top + r.height / 2;
      pointer("pointerdown", r.left + (L + 0.2 * PW) * k, y);
      pointer("pointermove", r.left + (L + 0.35 * PW) * k, y);
      pointer("pointerup", r.left + (L + 0.5 * PW) * k, y);
      out.drag = [S.x0, S.x1];
      document.getElementById("ex-reset").click();
      out.reset = [S.x0, S.x1];
      var from = document.getElementById("ex-from"), to = document.getElementById("ex-to");
      from.value = 250; from.dispatchEvent(new Event("input", {bubbles: true}));
      to.value = 600; to.dispatchEvent(new Event("input", {bubbles: true}));
      out.zoom = [S.x0, S.x1];
      out.range = [D.xmin, D.xmax];
      out.ok = out.lines_before > 0 && out.lines_after === 0 && !out.checked_after &&
        out.visible_after.length === out.visible_before.length - 1 &&
        out.drag[0] > D.xmin && out.drag[1] < D.xmax && out.zoom[0] > D.xmin;
    } catch (e) {
      out.error = String(e);
    }
    var pre = document.getElementById("selftest");
    pre.textContent = JSON.stringify(out);
    pre.setAttribute("data-status", out.ok ? "pass" : "fail");
    pre.hidden = false;
  }

  function start() {
    var data = document.getElementById("ex-data");
    if (data) {
      D = JSON.parse(data.textContent);
      S = {visible: {}, x0: D.xmin, x1: D.xmax};
      D.methods.forEach(function (m) { S.visible[m.name] = m.shown; });
      controls();
      render();
      if (location.hash === "#selftest") { selftest(); }
    }
  }
  document.addEventListener("DOMContentLoaded", start);
  window.addEventListener("load", function () {
    var imgs = document.querySelectorAll("figure img"), ok = 0;
    imgs.forEach(function (im) { if (im.complete && im.naturalWidth > 0) { ok += 1; } });
    document.body.setAttribute("data-figures-rendered", String(ok));
    document.body.setAttribute("data-figures-total", String(imgs.length));
  });
})();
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


def _rounded(values, digits: int) -> list:
    """A list for JSON: rounded, None where not finite."""
    v = np.round(np.asarray(values, dtype=float), digits)
    return [None if not np.isfinite(a) else float(a) for a in v]


def _envelope(x, values, step: bool, buckets: int):
    """(x positions, minimum-maximum pairs) of ``values`` in ``buckets`` runs of stages: the
    peaks of a long series survive its thinning. ``step``: ``values`` has one value per stage
    between the boundaries ``x``; otherwise one per boundary."""
    n = len(values)
    edges = np.unique(np.linspace(0, n, buckets + 1).astype(int))
    lo, hi = edges[:-1], edges[1:]
    left = x[lo]  # a bucket spans x[lo] .. x[hi] (stage values), x[lo] .. x[hi - 1] (states)
    right = x[hi] if step else x[hi - 1]
    xs = np.column_stack([left + 0.25 * (right - left), left + 0.75 * (right - left)]).ravel()
    v = np.asarray(values, dtype=float)
    pairs = np.column_stack([np.minimum.reduceat(v, lo), np.maximum.reduceat(v, lo)]).ravel()
    return xs, pairs


def chart_data(comp, methods=None) -> dict:
    """The interactive view's data: x (distance [km] for position stages, time [s] otherwise),
    and per method its style, class, whether it is shown at first (the figures' default subset,
    or ``methods``) and three series: the SC's SoC [%] (at the stage boundaries), the battery's
    power P_B and the converter's P_cv [kW] (per stage). Routes of more than MAX_POINTS stages
    are thinned to the minimum and maximum of each of MAX_POINTS / 2 buckets."""
    from .figures import class_label, method_style, select_results

    p = comp.problem
    x, xlabel = p.stages.plot_axis()
    n = p.stages.n
    shown = {r.method for r in select_results(comp, methods)}
    e_max = p.supercapacitor.energy_max_j
    thin = n + 1 > MAX_POINTS
    buckets = MAX_POINTS // 2
    xd = 5 if p.stages.kind == "position" else 3
    series = {
        "sc": (lambda r: r.e_sc / e_max * 100, False, 3),
        "pb": (lambda r: r["P_B"] / 1e3, True, 3),
        "pcv": (lambda r: r["P_cv"] / 1e3, True, 3),
    }
    axes = {}
    if thin:
        axes["state"] = _rounded(_envelope(x, np.zeros(n + 1), False, buckets)[0], xd)
        axes["stage"] = _rounded(_envelope(x, np.zeros(n), True, buckets)[0], xd)
    else:
        axes["state"] = axes["stage"] = _rounded(x, xd)
    lo, hi = (v * 100 for v in p.soc_sc_window)
    panels = [
        {"key": "sc", "label": "SC SoC [%]", "axis": "state", "step": False, "refs": [lo, hi],
         "refLabel": f"SC window {lo:g}..{hi:g} %"},
        {"key": "pb", "label": "battery P_B [kW]", "axis": "stage", "step": not thin,
         "zero": True},
        {"key": "pcv", "label": "converter P_cv [kW]", "axis": "stage", "step": not thin,
         "zero": True},
    ]  # fmt: skip
    out_methods = []
    for r in comp.results:
        style = method_style(r.method)
        data = {}
        for key, (get, step, digits) in series.items():
            values = get(r)
            if thin:
                values = _envelope(x, values, step, buckets)[1]
            data[key] = _rounded(values, digits)
        out_methods.append({
            "name": r.method, "cls": class_label(style.knows), "color": style.color,
            "dash": style.svg_dasharray, "shown": r.method in shown, "series": data,
        })  # fmt: skip
    unit = xlabel.split("[")[-1].rstrip("]") if "[" in xlabel else ""
    return {
        "xlabel": xlabel, "xunit": unit, "xmin": float(x[0]), "xmax": float(x[-1]),
        "thinned": bool(thin), "axes": axes, "panels": panels, "methods": out_methods,
    }  # fmt: skip


def explorer_html(comp, methods=None) -> str:
    """The interactive view: controls, an empty panel box the inline script fills, its data as
    JSON (``<script type="application/json" id="ex-data">``) and its caption."""
    data = chart_data(comp, methods)
    text = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    n_shown = sum(m["shown"] for m in data["methods"])
    thinned = (f" The route's {comp.problem.stages.n} stages are drawn from the minimum and "
               f"maximum of {MAX_POINTS // 2} stretches." if data["thinned"] else "")  # fmt: skip
    where = "along the route" if comp.problem.stages.kind == "position" else "over time"
    return (
        '<h2 id="explore">Explore the route</h2>'
        '<figure id="fig-explore">'
        '<div id="ex-methods"></div>'
        '<div id="ex-controls">'
        '<span><button type="button" id="ex-all">all</button> '
        '<button type="button" id="ex-none">none</button> '
        '<button type="button" id="ex-default">default</button></span>'
        '<span>from <input type="range" id="ex-from" min="0" max="1000" value="0" '
        'aria-label="zoom: from"> to <input type="range" id="ex-to" min="0" max="1000" '
        'value="1000" aria-label="zoom: to"> <span id="ex-range-text"></span></span>'
        '<button type="button" id="ex-reset">whole route</button></div>'
        '<div id="ex-panels"><noscript>The interactive view needs JavaScript; the figures '
        "below show the same series.</noscript></div>"
        f"<figcaption>The SC's state of charge and the battery's and the converter's power "
        f"{where}: tick a method to show or hide it ({n_shown} of {len(data['methods'])} shown "
        "at first: the baselines and the best of each class), drag across a panel or move the "
        "sliders to zoom, double-click for the whole route; look at where each method spends "
        f"and refills the SC.{thinned}</figcaption>"
        "</figure>"
        f'<script type="application/json" id="ex-data">{text}</script>'
        '<pre id="selftest" class="small" hidden></pre>'
    )


def _head(title: str, note: str, problem) -> list[str]:
    """The page's head, title, the line under it and the scenario's table."""
    from . import __version__

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{CSS}</style><script>{SCRIPT}</script></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="small">emsopt {html.escape(__version__)}, written '
        f"{_dt.datetime.now().isoformat(timespec='seconds')}. {html.escape(note)}</p>",
        '<h2 id="scenario">Scenario</h2><table id="scenario-table"><tbody>',
    ]
    for key, value in _summary_rows(problem):
        parts.append(f'<tr><th class="s">{html.escape(key)}</th>'
                     f'<td class="s">{html.escape(value)}</td></tr>')  # fmt: skip
    parts.append("</tbody></table>")
    return parts


def render_report(comp, *, title: str | None = None, methods=None, pareto=None) -> str:
    """The report as one HTML string; ``methods`` chooses the methods the time series (and the
    interactive view at first) show (emsopt.figures.select_results); ``pareto`` (an
    emsopt.Pareto of the same scenario) adds the energy-against-wear section."""
    from .figures import comparison_figures, track_figure

    p = comp.problem
    title = title or f"emsopt comparison: {p.name}"
    bound = comp.bound_J
    note = (f"Certified lower bound (convex relaxation): {bound / 3.6e6:.4f} kWh." if bound
            else "No bound was computed (compare(..., bound=False)).")  # fmt: skip
    parts = _head(title, note, p)
    import matplotlib.pyplot as plt

    try:
        figs = comparison_figures(comp, methods=methods)
        track = track_figure(p.route)
        return _assemble(parts, figs, track, comp, methods, pareto)
    finally:
        plt.close("all")


def pareto_html(front) -> str:
    """The energy-against-wear section (id ``pareto``): the figure with its caption, the
    bound at each weight and the table of points."""
    from .figures import caption

    fig = front.plot()
    text = caption(fig)
    img = _png(fig)
    rows = []
    for _, r in front.to_pandas().iterrows():
        w = r["weight_j_per_pct"]
        wx = "-" if not np.isfinite(w) else f"{w / front.economic_weight:.3g}"
        gap = r["gap_pct"]
        gap = "-" if gap is None or not np.isfinite(gap) else f"{gap:.3f}"
        bad = ' class="bad"' if not r["feasible"] else ""
        rows.append(
            f'<tr{bad}><td class="s">{html.escape(str(r["method"]))}</td>'
            f'<td class="s">{html.escape(str(r["kind"]))}</td><td>{wx}</td>'
            f"<td>{r['energy_J'] / 3.6e6:.4f}</td><td>{r['battery_wear_pct'] * 1e4:.4f}</td>"
            f"<td>{r['objective_J'] / 3.6e6:.4f}</td><td>{gap}</td>"
            f'<td class="s">{html.escape(str(r["status"]))}</td></tr>'
        )
    bounds = ", ".join(f"{w / front.economic_weight:.3g}x: {b / 3.6e6:.4f} kWh"
                       for w, b in zip(front.weights, front.bounds_J))  # fmt: skip
    head = ("<th>method</th><th>kind</th><th>wear weight [x economic]</th>"
            "<th>energy [kWh]</th><th>battery wear [1e-4 %]</th><th>objective [kWh]</th>"
            "<th>gap to the bound at its weight [%]</th><th>status</th>")  # fmt: skip
    return "\n".join([
        '<h2 id="pareto">Energy against battery wear</h2>',
        '<p class="small">The objective J = E + w x (E: the battery\'s chemical energy and c_I '
        "sum I_B^2 dt; x: the battery's wear, % of nominal capacity; w: the wear weight). The "
        "certified bound LB(w) at each weight makes E >= LB(w) - w x hold for every feasible "
        "policy; the frontier is their upper envelope. Economic weight: "
        f"{front.economic_weight:.4g} J per %. Bounds: {html.escape(bounds)}.</p>",
        f'<figure id="fig-pareto"><img alt="energy against battery wear" '
        f'src="data:image/png;base64,{img}"><figcaption><b>Energy against battery wear.</b> '
        f"{html.escape(text)}</figcaption></figure>",
        f'<table id="pareto-table"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}'
        "</tbody></table>",
    ])  # fmt: skip


def render_pareto_report(front, *, title: str | None = None) -> str:
    """A report of an emsopt.Pareto alone: the scenario and the energy-against-wear section."""
    import matplotlib.pyplot as plt

    title = title or f"emsopt energy against battery wear: {front.problem.name}"
    note = (f"{len(front.weights)} wear weights, {len(front.points)} runs, each through the "
            "one plant.")  # fmt: skip
    try:
        parts = _head(title, note, front.problem)
        parts.append(pareto_html(front))
        parts.append("</body></html>")
        return "\n".join(parts)
    finally:
        plt.close("all")


def write_pareto_report(front, path, *, title: str | None = None) -> str:
    """Write :func:`render_pareto_report` to ``path`` (its folder must exist); returns the path
    as a string."""
    path = _report_path(path)
    path.write_text(render_pareto_report(front, title=title), encoding="utf-8")
    return str(path)


def _table_note(comp) -> str:
    from .comparison import IMPROVEMENT_REFERENCE

    text = (
        "Every method is run through the same plant; the gap is the simulated objective's "
        "distance from the certified lower bound. The improvement is that of the battery's SoC "
        f"drop against {IMPROVEMENT_REFERENCE} (battery_only_no_regen on the same problem)"
    )
    if any(r.reference_soc_delta is None for r in comp.results):
        text += ("; it is empty (-) because that reference run is not feasible on this problem "
                 "(or moves no charge)")  # fmt: skip
    return text + ". Rows in red did not meet the demand or the terminal SC condition."


def _assemble(parts, figs, track, comp, methods=None, pareto=None) -> str:
    from .figures import FIGURES, caption

    if track is not None:
        parts.append(
            f'<figure id="fig-track"><img alt="route track" src="data:image/png;base64,'
            f'{_png(track)}"><figcaption>{html.escape(caption(track))}</figcaption></figure>'
        )
    parts.append('<h2 id="table">Results</h2>')
    parts.append(f'<p class="small">{html.escape(_table_note(comp))}</p>')
    parts.append(table_html(comp))
    parts.append(explorer_html(comp, methods))
    if pareto is not None:
        parts.append(pareto_html(pareto))
    parts.append('<h2 id="figures">Figures</h2>')
    for key, title in FIGURES:
        fig = figs[key]
        text = caption(fig) or title
        parts.append(
            f'<figure id="fig-{key}"><img alt="{html.escape(title)}" '
            f'src="data:image/png;base64,{_png(fig)}">'
            f"<figcaption><b>{html.escape(title)}.</b> {html.escape(text)}</figcaption></figure>"
        )
    parts.append("</body></html>")
    return "\n".join(parts)


def _report_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise InvalidParameterError(f"report: '{path}' should end in .html")
    if not path.parent.exists():
        raise InvalidParameterError(f"report: folder '{path.parent}' does not exist")
    return path


def write_report(comp, path, *, title: str | None = None, methods=None, pareto=None) -> str:
    """Write the report to ``path`` (its folder must exist); returns the path as a string."""
    path = _report_path(path)
    path.write_text(render_report(comp, title=title, methods=methods, pareto=pareto),
                    encoding="utf-8")  # fmt: skip
    return str(path)
