"""The comparison's figures and its HTML report: self-contained, every figure and the table
rendered in headless Chromium, the GPX track drawn, the CLI's --report."""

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
