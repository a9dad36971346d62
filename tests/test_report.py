"""The comparison's figures and its HTML report: self-contained, every figure and the table
rendered in headless Chromium, the GPX track drawn, the CLI's --report."""

import html
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

import emsopt
from emsopt.cli import main
from emsopt.errors import InvalidParameterError
from emsopt.figures import FIGURES, LOSSES

FAST = ["battery_only", "moving_average", "aecms", "power_filter", "ecms", "convex"]


@pytest.fixture(scope="module")
def comp():
    prob = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    return emsopt.compare(prob, FAST)


@pytest.fixture(scope="module")
def gpx_comp(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gpx")
    t = np.linspace(0.0, np.pi, 150)
    lat, lon = 50.0 + 0.01 * np.sin(t), 14.4 + 0.02 * (1 - np.cos(t))
    ele = 200.0 + 25.0 * np.sin(t) ** 2
    pts = [f'<trkpt lat="{a:.7f}" lon="{b:.7f}"><ele>{e:.2f}</ele></trkpt>'
           for a, b, e in zip(lat, lon, ele)]  # fmt: skip
    pts = "".join(pts[:10] + [pts[9]] + pts[10:])  # a repeated point, as recorded tracks have
    gpx = folder / "arc.gpx"
    gpx.write_text('<?xml version="1.0"?><gpx version="1.1" creator="t" '
                   f'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>{pts}</trkseg></trk></gpx>')  # fmt: skip
    route = emsopt.read_gpx(gpx, cruise_speed_kmh=40.0)
    pt = emsopt.load_parameter_set("car").to_powertrain()
    stages = emsopt.build_stages(route, pt, kind="position", ds=20.0)
    prob = emsopt.PowerSplitProblem(stages, pt, soc_batt_initial=0.7, name="gpx-arc", route=route)
    return emsopt.compare(prob, ["battery_only", "aecms", "convex"])


def test_figures_and_the_loss_bars_add_up(comp):
    figs = comp.figures()
    assert list(figs) == [k for k, _ in FIGURES]
    bars = figs["losses"].axes[0].patches
    n = len(comp.results)
    assert len(bars) == n * len(LOSSES)
    for i, r in enumerate(comp.results):  # the stacked bar's top is the sum of the losses
        top = max(b.get_y() + b.get_height() for b in bars[i::n])
        total = sum(r.metrics[k] for k, _ in LOSSES) / 3.6e6
        assert top == pytest.approx(total, rel=1e-9)
    points = figs["tradeoff"].axes[0].collections
    assert sum(len(c.get_offsets()) for c in points) == sum(r.feasible for r in comp.results)


def test_table_has_the_method_class(comp):
    df = comp.table
    assert df.loc["aecms", "class"] == "causal"
    assert df.loc["convex", "class"] == "full route"
    assert df.loc["moving_average", "class"].startswith("look-ahead")


def test_report_is_self_contained(comp, tmp_path):
    path = comp.report(tmp_path / "r.html")
    text = open(path, encoding="utf-8").read()
    assert not re.search(r'(src|href)="(https?:)?//', text)  # nothing fetched from the network
    assert "<link" not in text
    assert text.count('src="data:image/png;base64,') == len(FIGURES)
    assert text.count("<tr") - text.count('<tr><th class="s">') == len(FAST) + 1  # + header
    with pytest.raises(InvalidParameterError, match="html"):
        comp.report(tmp_path / "r.pdf")
    with pytest.raises(InvalidParameterError, match="does not exist"):
        comp.report(tmp_path / "nope" / "r.html")


def _chromium():
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("EMSOPT_REQUIRE_CHROMIUM"):
            pytest.fail("EMSOPT_REQUIRE_CHROMIUM is set but chromium is not installed")
        pytest.skip("chromium is not installed (.ci/run installs Debian's package)")
    return exe


def _rendered_dom(path, tmp_path):
    exe = _chromium()
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000",
           "--dump-dom", f"file://{path}"]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout


def test_report_renders_in_headless_chromium(comp, tmp_path):
    path = comp.report(tmp_path / "r.html")
    dom = _rendered_dom(path, tmp_path)
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert f'data-figures-rendered="{len(FIGURES)}"' in body, body
    assert f'data-figures-total="{len(FIGURES)}"' in body
    table = re.search(r'<table id="results">.*?</table>', dom, re.S).group(0)
    for r in comp.results:
        assert f'<td class="s">{r.method}</td>' in table


def test_gpx_report_draws_the_track(gpx_comp, tmp_path):
    path = gpx_comp.report(tmp_path / "g.html")
    dom = _rendered_dom(path, tmp_path)
    assert 'id="fig-track"' in dom
    n = len(FIGURES) + 1
    assert f'data-figures-rendered="{n}"' in re.search(r"<body[^>]*>", dom).group(0)


def test_cli_report(tmp_path, capsys):
    path = tmp_path / "new" / "c.html"  # the README's command writes into a new folder
    code = main(["compare", "--scenario", "car-udds", "--methods", "battery_only,aecms",
                 "--report", str(path)])  # fmt: skip
    assert code == 0 and path.stat().st_size > 10000
    err = capsys.readouterr().err
    assert "[2/2] aecms" in err  # progress, one line per method
    assert main(["compare", "--methods", "battery_only", "--report", str(tmp_path / "c.txt")]) == 2
    assert "should end in .html" in capsys.readouterr().err
    code = main(["compare", "--methods", "battery_only", "--sweep", "soc_batt_initial=0.9,0.8",
                 "--report", str(path)])  # fmt: skip
    assert code == 2 and "not with --sweep" in capsys.readouterr().err


def test_report_without_a_bound_still_renders(tmp_path):
    prob = emsopt.load_scenario("car-udds").problem()
    comp = emsopt.compare(prob, ["battery_only", "aecms"], bound=False)
    text = open(comp.report(tmp_path / "n.html"), encoding="utf-8").read()
    assert "No bound was computed" in text
    assert text.count('src="data:image/png;base64,') == len(FIGURES)


# --- issue 15: styles, subsets, labels, honest axes, captions, the interactive view ----------
def _fake(results, names, **metrics):
    """Copies of real results under other method names (and metrics), for layouts that need
    many methods without running them all."""
    import copy

    out = []
    for i, name in enumerate(names):
        r = copy.copy(results[i % len(results)])
        r.method = name
        r.metrics = dict(r.metrics, method=name)
        for key, values in metrics.items():
            r.metrics[key] = values[i]
        out.append(r)
    return out


def test_every_method_has_its_own_style_from_its_class():
    from emsopt.figures import CLASSES, method_style
    from emsopt.methods import _REGISTRY, get_method, method_names, register

    names = method_names()
    styles = {n: method_style(n) for n in names}
    pairs = [(s.color, s.linestyle) for s in styles.values()]
    assert len(set(pairs)) == len(names) == 12
    assert len({s.color for s in styles.values()}) == len(names)  # the bundled: colours alone
    assert styles == {n: method_style(n) for n in names}  # stable across calls
    for n, s in styles.items():  # the line style says what the method knows
        assert s.knows == get_method(n).knows
        assert s.dashes == CLASSES[s.knows][3][0]
        assert s.marker == CLASSES[s.knows][1]
    assert {styles[n].linestyle for n in names} == {"-", (0, (5.0, 2.0)),
                                                    (0, (6.0, 1.8, 1.2, 1.8))}  # fmt: skip
    # plug-ins get styles too, up to 16 methods and beyond all distinct; nobody else's changes
    build = get_method("battery_only").build
    extra = [f"plugin_style_test_{i}" for i in range(8)]
    try:
        for i, name in enumerate(extra):
            register(name, build, knows=("causal", "lookahead", "route", "causal")[i % 4],
                     description="a plug-in")  # fmt: skip
        everyone = {n: method_style(n) for n in method_names()}
        assert len(everyone) == 20
        assert len({(s.color, s.linestyle) for s in everyone.values()}) == 20
        assert {n: everyone[n] for n in names} == styles
    finally:
        for name in extra:
            _REGISTRY.pop(name, None)
    gone = method_style("not_registered_anywhere")  # a result of a method gone: still drawn
    assert gone == method_style("not_registered_anywhere") and gone.knows == ""


def test_time_series_show_a_readable_subset_and_methods_chooses(comp):
    from emsopt.figures import caption, default_methods, method_style, power_figure, soc_figure

    subset = default_methods(comp)
    # the baseline and the best feasible method of each class
    assert "battery_only" in subset
    for knows in ("causal", "lookahead", "route"):
        peers = [r for r in comp.results if r.feasible and r.method != "battery_only"
                 and method_style(r.method).knows == knows]  # fmt: skip
        best = min(peers, key=lambda r: r.objective_J)
        assert best.method in subset
        assert all(r.method not in subset for r in peers if r is not best)
    assert len(subset) == 4 < len(comp.results)

    def drawn(fig):
        lines = [ln for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")]
        return {ln.get_label(): ln for ln in lines}

    fig = power_figure(comp)
    assert set(drawn(fig)) == set(subset)
    for name, line in drawn(fig).items():  # in the method's own style
        assert line.get_color() == method_style(name).color
    assert "2 more with methods=" in caption(fig)
    assert set(drawn(soc_figure(comp, methods="all"))) == {r.method for r in comp.results}
    assert set(drawn(soc_figure(comp, methods=["ecms"]))) == {"ecms"}
    with pytest.raises(InvalidParameterError, match="not among the compared"):
        power_figure(comp, methods=["dp"])
    fig = comp.plot()
    assert {ln.get_label() for ln in fig.axes[2].get_lines()} == set(subset)


def test_the_sc_window_is_labelled_and_every_figure_has_a_caption(comp):
    from emsopt.figures import caption

    figs = comp.figures()
    sc_panel = figs["soc"].axes[1]
    legend = [t.get_text() for t in sc_panel.get_legend().get_texts()]
    assert legend == ["SC window 25..100 %"]
    assert sum(ln.get_gid() == "sc-window" for ln in sc_panel.get_lines()) == 2
    for key, fig in figs.items():
        text = caption(fig)
        assert text.endswith(".") and len(text) > 60, (key, text)
        assert text.count(". ") <= 2  # a sentence (and the subset's note), not a paragraph
    assert "look" in caption(figs["demand"]).lower()


def _label_boxes(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    texts = [t for t in fig.axes[0].texts if t.get_gid() == "method-label"]
    return texts, [t.get_window_extent(renderer) for t in texts]


def _overlaps(boxes):
    return [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes))
            if boxes[i].overlaps(boxes[j])]  # fmt: skip


def test_gap_vs_time_labels_never_overlap(comp):
    from emsopt.figures import tradeoff_figure
    from emsopt.methods import method_names

    # the fixture's own points, and a crowd: twelve methods within a few per cent of each other
    names = method_names()
    n = len(names)
    crowd = emsopt.Comparison(comp.problem, _fake(
        comp.results, names, solve_time_s=[1e-3 * (1 + 0.04 * i) for i in range(n)],
        gap_pct=[0.1 * (1 + 0.05 * (i % 4)) for i in range(n)],
    ))  # fmt: skip
    for c in (comp, crowd):
        fig = tradeoff_figure(c)
        texts, boxes = _label_boxes(fig)
        assert sorted(t.get_text() for t in texts) == sorted(r.method for r in c.results)
        assert not _overlaps(boxes), [texts[i].get_text() for pair in _overlaps(boxes)
                                      for i in pair]  # fmt: skip
        frame = fig.bbox
        for b in boxes:  # and inside the figure
            assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1
        # no label covers a point
        ax = fig.axes[0]
        pts = ax.transData.transform(np.vstack([col.get_offsets() for col in ax.collections]))
        for b in boxes:
            assert not any(b.x0 < x < b.x1 and b.y0 < y < b.y1 for x, y in pts)
    # the same labels set the naive way (a fixed offset) would overlap: the test can fail
    renderer = fig.canvas.get_renderer()
    for t in texts:
        t.set_position((4, 3))
        t.set_ha("left")
        t.set_va("bottom")
    assert _overlaps([t.get_window_extent(renderer) for t in texts])
    leaders = [ln for ln in fig.axes[0].get_lines() if ln.get_gid() == "leader-line"]
    assert leaders  # labels moved away from a crowd keep a line to their point


def test_times_below_the_axis_floor_are_marked(comp):
    from emsopt.figures import TIME_FLOOR_S, caption, tradeoff_figure

    names = [r.method for r in comp.results]
    times = [1e-6, 5e-5, 2e-3, 0.1, 0.3, 1.0][: len(names)]
    fig = tradeoff_figure(emsopt.Comparison(comp.problem, _fake(
        comp.results, names, solve_time_s=times)))  # fmt: skip
    ax = fig.axes[0]
    clamped = [c for c in ax.collections if c.get_gid() == "clamped-time"]
    others = [c for c in ax.collections if c.get_gid() == "method-point"]
    assert len(clamped) == 2 and len(others) == len(names) - 2
    for c in clamped:  # drawn at the floor, with a marker of their own
        assert c.get_offsets()[0][0] == pytest.approx(TIME_FLOOR_S)
        assert c.get_paths()[0] != others[0].get_paths()[0]
    assert all(c.get_offsets()[0][0] > TIME_FLOOR_S for c in others)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "< 1e-4 s, drawn at 1e-4" in legend
    assert "< 1e-4 s is drawn at 1e-4" in caption(fig)
    assert ax.get_xlim()[0] < TIME_FLOOR_S  # the floor is inside the axes
    # no clamped time: no such legend entry (it says what is drawn, not a boilerplate)
    fig = tradeoff_figure(emsopt.Comparison(comp.problem, _fake(
        comp.results, names, solve_time_s=[1e-3] * len(names))))  # fmt: skip
    assert not any("drawn at" in t.get_text() for t in fig.axes[0].get_legend().get_texts())


def _terminal_comparison(comp):
    """Every bundled method's name, the widest class and status texts, as a table would show."""
    from emsopt.methods import get_method, method_names

    names = method_names()
    fakes = _fake(comp.results, names, status=["terminal_violated"] * len(names))
    for r in fakes:
        r.options = {"horizon": 1000} if get_method(r.method).knows == "lookahead" else {}
    return emsopt.Comparison(comp.problem, fakes)


def test_terminal_table_fits_100_columns_and_names_the_reference(comp, capsys):
    wide = _terminal_comparison(comp)
    text = wide.format_table()
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    for r in wide.results:  # every method in both blocks, every value still there
        assert sum(line.startswith(r.method + " ") for line in lines) == 2
    assert "look-ahead p=1000" in text and "terminal_violated" in text
    assert "against battery only without recuperation" in text
    assert "gap" in lines[1] and "improv.*" in lines[1]
    # through the command line, as the README runs it
    code = main(["compare", "--scenario", "bus-sort2", "--set", "route.laps=1", "--methods",
                 "battery_only_no_regen,power_filter_zero_phase,moving_average"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0
    table = out[out.index("scenario bus-sort2") :].splitlines()
    assert len(table) > 8 and max(len(line) for line in table) <= 100


def test_thesis_layout_has_the_gap_row(comp, capsys):
    df = comp.thesis_table()
    label = "Gap to the certified lower bound [%]"
    for r in comp.results:
        assert df.loc[(r.method, label), comp.problem.name] == r.gap_pct
    assert "without recuperation" in df.attrs["notes"]["Improvement [%]"]
    text = comp.format_thesis()
    rows = [line for line in text.splitlines() if line.strip().startswith(label)]
    assert len(rows) == len(comp.results)
    for row, r in zip(rows, comp.results):
        assert row.split()[-1] == f"{r.gap_pct:.3f}"
    assert "against battery only without recuperation" in text
    assert max(len(line) for line in text.splitlines()) <= 100
    code = main(["compare", "--scenario", "bus-sort2", "--set", "route.laps=1", "--methods",
                 "battery_only,aecms", "--layout", "thesis"])  # fmt: skip
    out = capsys.readouterr().out
    assert code == 0 and out.count(label) == 2


def test_html_says_what_the_improvement_is_against(comp):
    from emsopt.report import render_report, table_html

    head = re.search(r"<thead>.*?</thead>", table_html(comp)).group(0)
    assert "improvement vs battery only without recuperation [%]" in head
    assert "gap to the certified lower bound [%]" in head
    text = render_report(comp)
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", text, re.S)
    assert len(captions) == len(FIGURES) + 1  # + the interactive view's
    from emsopt.figures import caption

    for key, fig in comp.figures().items():
        assert any(html.escape(caption(fig)) in c for c in captions), key


def test_report_has_no_network_reference(comp, tmp_path):
    text = open(comp.report(tmp_path / "r.html"), encoding="utf-8").read()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//)""", text, re.I)
    assert not re.search(r"""url\(\s*["']?\s*(https?:|//)""", text, re.I)
    assert not re.search(r"@import|<link|<iframe|<object|<embed", text, re.I)
    assert not re.search(r"\bfetch\(|XMLHttpRequest|WebSocket|EventSource|import\(", text)
    assert "sendBeacon" not in text and "<base" not in text
    scripts = re.findall(r"<script([^>]*)>", text)
    assert scripts and all("src" not in s for s in scripts)
    csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', text).group(1)
    assert "default-src 'none'" in csp and "img-src data:" in csp  # the browser fetches nothing


def test_interactive_view_toggles_and_zooms_in_headless_chromium(comp, tmp_path):
    import json

    from emsopt.figures import default_methods

    path = comp.report(tmp_path / "r.html")
    dom = _rendered_dom(f"{path}#selftest", tmp_path)
    pre = re.search(r'<pre id="selftest"[^>]*data-status="(\w+)"[^>]*>(.*?)</pre>', dom, re.S)
    assert pre is not None, "the page's self-test did not run"
    out = json.loads(pre.group(2).replace("&quot;", '"').replace("&amp;", "&"))
    assert pre.group(1) == "pass", out
    first = default_methods(comp)
    assert out["visible_before"] == first  # the figures' subset is shown at first
    gone = out["method"]
    assert out["visible_after"] == [m for m in first if m != gone]
    assert out["lines_before"] == 3 and out["lines_after"] == 0  # one line per panel
    # the DOM as the browser left it: the unticked method drawn nowhere, the others everywhere
    svgs = re.findall(r'<svg viewBox="0 0 \d+ \d+" data-panel=[^>]*>.*?</svg>', dom, re.S)
    assert len(svgs) == 3
    for svg in svgs:
        assert f'data-method="{gone}"' not in svg
        for m in out["visible_after"]:
            assert f'data-method="{m}"' in svg
        assert f'data-lines="{len(out["visible_after"])}"' in svg
    # the zooms: a drag across 20 %..50 % of the panel, the whole route, sliders 25 %..60 %
    x, _ = comp.problem.stages.plot_axis()
    span = x[-1] - x[0]
    assert out["drag"] == pytest.approx([x[0] + 0.2 * span, x[0] + 0.5 * span], abs=0.01 * span)
    assert out["reset"] == pytest.approx([x[0], x[-1]])
    assert out["zoom"] == pytest.approx([x[0] + 0.25 * span, x[0] + 0.6 * span], rel=1e-6)
    x0 = float(re.search(r'data-x0="([^"]+)"', svgs[0]).group(1))
    x1 = float(re.search(r'data-x1="([^"]+)"', svgs[0]).group(1))
    assert (x0, x1) == pytest.approx(out["zoom"], rel=1e-6)
    # every drawn point of the zoomed panels lies in view (one stage either side)
    ticks = [float(t) for t in re.findall(r'class="xtick">([-\d.]+)<', svgs[0])]
    assert ticks and all(x0 <= t <= x1 for t in ticks)


def test_interactive_view_thins_a_long_route_and_keeps_its_peaks(comp, monkeypatch):
    from emsopt import report

    full = report.chart_data(comp)
    assert not full["thinned"]
    assert len(full["methods"][0]["series"]["pb"]) == comp.problem.stages.n
    monkeypatch.setattr(report, "MAX_POINTS", 20)
    thin = report.chart_data(comp)
    assert thin["thinned"] and len(thin["axes"]["stage"]) == 20
    for m, r in zip(thin["methods"], comp.results):
        pb = m["series"]["pb"]
        assert len(pb) == 20
        assert max(pb) == pytest.approx(r["P_B"].max() / 1e3, abs=1e-3)
        assert min(pb) == pytest.approx(r["P_B"].min() / 1e3, abs=1e-3)
    assert "stretches" in report.explorer_html(comp)
