"""The assumptions the bound and the plant rely on, and their guards (formulations/plant.md and
formulations/convex.md, "Assumptions and their guards"): each one is refused at construction
when it fails, and where it holds the plant's inverses are exact on every accepted map."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from strategies import converters

import emsopt
from emsopt.converter import Converter
from emsopt.methods.convex import _max_product, _piece_value, converter_majorant
from emsopt.physics import (
    converter_bus_power,
    converter_sc_power,
    sc_bus_request,
    sc_internal_power,
)


def _bisect(f, target, lo, hi, iters=200):
    """The x in [lo, hi] with f(x) = target, f increasing (plain bisection)."""
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if f(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize(
    "eta, segment, condition",
    [
        # the issue-19 map: P eta rises at every breakpoint but peaks at 125 kW inside segment 5
        ([0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.2426], 5, r"d\(P\*eta\)/dP = -0.727"),
        # falls so steeply on the first segment that P eta turns at 10 kW
        ([0.9, 0.45, 0.45, 0.45, 0.45, 0.45, 0.45], 0, r"d\(P\*eta\)/dP"),
        # rises so steeply that P / eta falls: the segment's intercept b <= 0
        ([0.2, 0.2, 0.2, 0.2, 0.2, 0.9, 0.9], 4, r"d\(P/eta\)/dP"),
    ],
)
def test_a_map_that_is_monotone_only_at_its_breakpoints_is_refused(eta, segment, condition):
    bp = [0, 2e3, 5e3, 10e3, 25e3, 50e3, 200e3]
    with pytest.raises(emsopt.InvalidParameterError, match=rf"segment {segment} .*{condition}"):
        Converter(200e3, bp, eta)


def test_the_refusal_is_one_line_through_the_parameter_file(tmp_path):
    """The loader path a user takes (a parameter set with the map) gives one line naming the
    map, the segment and the condition."""
    ps = emsopt.load_parameter_set("bus").copy_with(
        {"converter.Efficiency [-]": [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.2426],
         "converter.Efficiency power breakpoints [W]": [0, 2e3, 5e3, 10e3, 25e3, 50e3, 200e3]}
    )  # fmt: skip
    with pytest.raises(emsopt.InvalidParameterError) as info:
        ps.to_powertrain()
    msg = str(info.value)
    assert "\n" not in msg and "converter efficiency: segment 5" in msg and "125" in msg


@settings(max_examples=150, deadline=None)
@given(conv=converters(), frac=hs.lists(hs.floats(-1.0, 1.0), min_size=20, max_size=20))
def test_the_converter_inverse_is_exact_on_every_accepted_map(conv, frac):
    """converter_bus_power against bisection of converter_sc_power on samples across the whole
    SC-side range, and the forward map strictly increasing there."""
    p_bp, eta, rated = conv.kernel_args()
    lo, hi = converter_sc_power(-rated, p_bp, eta), converter_sc_power(rated, p_bp, eta)
    dense = np.linspace(-rated, rated, 2001)
    assert np.all(np.diff([converter_sc_power(u, p_bp, eta) for u in dense]) > 0)
    for f in frac:
        x = lo * -f if f < 0 else hi * f
        exact = converter_bus_power(x, p_bp, eta)
        ref = _bisect(lambda u: converter_sc_power(u, p_bp, eta), x, -1.01 * rated, 1.01 * rated)
        assert exact == pytest.approx(ref, rel=1e-9, abs=1e-6 * rated)
        assert converter_sc_power(exact, p_bp, eta) == pytest.approx(x, rel=1e-12, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(conv=converters(), soc=hs.floats(0.05, 1.0), frac=hs.floats(-1.0, 1.0))
def test_the_sc_chain_inverse_is_exact_on_every_accepted_map(conv, soc, frac):
    """sc_bus_request (internal power -> bus power) against bisection of sc_internal_power."""
    sc = emsopt.load_parameter_set("bus").to_powertrain().supercapacitor
    c, r = sc.capacitance_f, sc.esr_ohm
    e = soc * sc.energy_max_j
    p_bp, eta, rated = conv.kernel_args()
    v = sc.voltage(e)
    p_int = frac * min(v * v / (2 * r), v * sc.max_current_a) * 0.999
    exact = sc_bus_request(p_int, e, c, r, p_bp, eta)
    span = 10 * max(abs(exact), rated)
    ref = _bisect(lambda u: sc_internal_power(u, e, c, r, p_bp, eta), p_int, -span, span)
    assert exact == pytest.approx(ref, rel=1e-9, abs=1e-6 * rated)


@settings(max_examples=60, deadline=None)
@given(conv=converters())
def test_the_majorant_lies_above_the_map_and_its_size_follows_the_segments(conv):
    """On any accepted map: the majorant's pieces lie above g on a sample 10x denser than its
    own hull's (plus the exact other-side condition of the analytic pieces), and the number of
    lines is bounded by the map's segments, however curved the map is."""
    from emsopt.methods.convex import LINES_PER_RUN

    pieces, lo, hi, _, _ = converter_majorant(conv)
    p_bp, eta, rated = conv.kernel_args()
    # on the FORWARD map (not through the inverse the majorant is built on): every bus-side
    # power u of the rating gives an SC-side x = P_sc(u) inside [lo, hi] with g_hat(x) >= u
    u = np.linspace(-rated, rated, 40_001)
    x = np.array([converter_sc_power(v, p_bp, eta) for v in u])
    assert np.all((x >= lo - 1e-9 * rated) & (x <= hi + 1e-9 * rated))
    g_hat = np.min([_piece_value(pc, x) for pc in pieces], axis=0)
    assert np.all(g_hat >= u - 1e-9 * rated)
    assert len(pieces) <= 2 * (LINES_PER_RUN + 2) * p_bp.size
    for kind, b, sigma in pieces:
        if kind != "line":
            assert _max_product(p_bp, eta, rated, b, sigma) <= 1 + 1e-12


def test_max_product_against_a_dense_sample():
    p_bp, eta = np.array([0.0, 4e4, 1e5]), np.array([0.8, 0.97, 0.9])
    for b, sigma in ((0.99, 1e-7), (1.01, 5e-7), (0.9, 2e-6)):
        p = np.linspace(0, 1.5e5, 300_001)
        dense = np.max(np.interp(p, p_bp, eta) * (b + sigma * p))
        assert _max_product(p_bp, eta, 1.5e5, b, sigma) == pytest.approx(dense, rel=1e-9)


def test_the_cli_refuses_the_map_in_one_line(tmp_path, capsys):
    """A vehicle file with a map that is monotone only at its breakpoints: exit 2, one line on
    stderr naming the converter's segment and the condition, nothing solved."""
    from pathlib import Path

    from emsopt.cli import main

    src = Path(emsopt.__file__).parent / "data" / "parameters" / "bus.toml"
    text = src.read_text().replace(
        "value = [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.965, 0.955]",
        "value = [0.85, 0.90, 0.93, 0.95, 0.965, 0.97, 0.97, 0.30]",
    )
    assert "0.97, 0.30]" in text
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code = main(["solve", "--set", f"vehicle={path}", "--method", "battery_only"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "converter efficiency: segment 6" in err
    assert "d(P*eta)/dP" in err


@pytest.mark.parametrize(
    "field, value, match",
    [("dt", [1.0, 0.0, 1.0], "stages dt: 0 s at stage 1; valid is dt >= 1e-06 s"),
     ("dt", [1.0, -2.0, 1.0], "stages dt: -2 s at stage 1"),
     ("P_D", [1.0, np.nan, 1.0], "stages P_D: value at stage 1 is nan"),
     ("ds", [1.0, np.inf, 1.0], "stages ds: value at stage 1 is inf"),
     ("P_motor", [1.0, 2.0], "stages P_motor: 2 values for 3 stages")],
)  # fmt: skip
def test_hand_made_stages_are_checked(field, value, match):
    """What the plant and the bound divide by or sum: refused in a hand-made Stages."""
    route = emsopt.from_profile([0.0, 30.0], [10.0, 10.0])
    st = emsopt.build_stages(route, emsopt.load_parameter_set("bus").to_powertrain(),
                             kind="time", dt=1.0)  # fmt: skip
    assert st.n == 3
    with pytest.raises(emsopt.InvalidParameterError, match=match.replace(".", r"\.")):
        type(st)(**{**st.__dict__, field: np.array(value)})
