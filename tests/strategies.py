"""Hypothesis strategies for component maps the loaders ACCEPT, and for short random problems.

What the bound and the plant rely on is checked when a component is built
(formulations/plant.md, "Assumptions and their guards"); these strategies draw freely inside
what the constructors accept, so a property that holds over them holds for every map a user can
load. To widen them, widen the ranges below: the constructors' checks stay the filter, so a draw
they refuse is skipped (``hypothesis.assume``), never tested against a weaker rule.

* ``converters``: 2 to 6 breakpoints, the last one from 0.3 to 1.5 times the rating (20 to
  300 kW), so the map may end inside the rating or beyond it; efficiency starting in 0.5..0.99
  and stepping by -0.75..+0.25 per breakpoint (clipped to 0.2..1), so steeply falling and
  rising segments both occur (issue 19's 0.97 -> 0.24 among them) and the whole-segment
  monotonicity check is what filters.
* ``batteries``: the bus pack (180 cells in series) with 2 to 6 SoC breakpoints, cell OCV
  2.6..3.8 V in any order (non-monotone tables are accepted by the loader, so they are drawn),
  cell resistance 0.3..6 mOhm, discharge limit 300..1500 A, charge limit 1..700 A, window
  minimum 0..0.4 and maximum 0.6..1.
* ``supercapacitors``: the bus bank with 150..220 cells in series, 1..2 strings, current
  limit 50..1000 A, window minimum 0.05..0.5.
* ``problems``: the bus body on a route of 2 to 5 segments of 20..250 m at 0..20 m/s with
  grades of -12..+12 %, stops of 0, 1, 5, 20 or 40 s, time stages (1..5 s) or position stages (10..60 m,
  instant or average), demand capped at the motor's peak; the components above, auxiliary
  load 0..20 kW, initial SoCs inside the windows, terminal sustain / full / free, c_I in
  {0, 1e-3, 1e-2, 0.1}; at most ``MAX_STAGES`` stages.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import assume
from hypothesis import strategies as hs

import emsopt
from emsopt.converter import Converter
from emsopt.errors import EmsoptError
from emsopt.stages import build_stages

MAX_STAGES = 60
_BUS = emsopt.load_parameter_set("bus").to_powertrain()


@hs.composite
def converters(draw):
    rated = draw(hs.floats(20e3, 300e3))
    n = draw(hs.integers(2, 6))
    top = rated * draw(hs.floats(0.3, 1.5))
    inner = sorted(draw(hs.lists(hs.floats(0.02, 0.98), min_size=n - 2, max_size=n - 2)))
    p = np.array([0.0, *[f * top for f in inner], top])
    assume(np.all(np.diff(p) > 1.0))
    eta = [draw(hs.floats(0.5, 0.99))]
    for _ in range(n - 1):
        eta.append(min(max(eta[-1] + draw(hs.floats(-0.75, 0.25)), 0.2), 1.0))
    try:
        return Converter(rated, p, np.array(eta))
    except EmsoptError:
        assume(False)


@hs.composite
def batteries(draw):
    n = draw(hs.integers(2, 6))
    inner = sorted(draw(hs.lists(hs.floats(0.05, 0.95), min_size=n - 2, max_size=n - 2)))
    bp = np.array([0.0, *inner, 1.0])
    assume(np.all(np.diff(bp) > 1e-3))
    ocv = draw(hs.lists(hs.floats(2.6, 3.8), min_size=n, max_size=n))
    res = draw(hs.lists(hs.floats(0.3e-3, 6e-3), min_size=n, max_size=n))
    soc_min = draw(hs.floats(0.0, 0.4))
    soc_max = draw(hs.floats(0.6, 1.0))
    try:
        return replace(
            _BUS.battery, soc_breakpoints=bp, cell_ocv_v=np.array(ocv),
            cell_resistance_ohm=np.array(res),
            max_discharge_current_a=draw(hs.floats(300.0, 1500.0)),
            max_charge_current_a=draw(hs.floats(1.0, 700.0)),
            soc_min=soc_min, soc_max=soc_max,
        )  # fmt: skip
    except EmsoptError:
        assume(False)


@hs.composite
def supercapacitors(draw):
    try:
        return replace(
            _BUS.supercapacitor, cells_series=draw(hs.integers(150, 220)),
            cells_parallel=draw(hs.integers(1, 2)), max_current_a=draw(hs.floats(50.0, 1000.0)),
            soc_min=draw(hs.floats(0.05, 0.5)),
        )  # fmt: skip
    except EmsoptError:
        assume(False)


@hs.composite
def routes(draw):
    n = draw(hs.integers(2, 5))
    ds = draw(hs.lists(hs.floats(20.0, 250.0), min_size=n, max_size=n))
    v = draw(hs.lists(hs.floats(0.0, 20.0), min_size=n + 1, max_size=n + 1))
    v = [0.0 if x < 1.0 else x for x in v]
    for i in range(n):  # no segment with zero speed at both ends
        if v[i] == 0.0 and v[i + 1] == 0.0:
            v[i + 1] = 5.0
    grade = draw(hs.lists(hs.floats(-0.12, 0.12), min_size=n + 1, max_size=n + 1))
    dwell = [draw(hs.sampled_from([0.0, 1.0, 5.0, 20.0, 40.0])) if x == 0.0 else 0.0 for x in v]
    s = np.concatenate(([0.0], np.cumsum(ds)))
    return emsopt.from_profile(s, v, grade=grade, dwell_s=dwell, name="random")


@hs.composite
def problems(draw, battery=None, converter=None):
    """A short random problem (module docstring); ``battery`` / ``converter`` pin a component."""
    pt = replace(
        _BUS,
        battery=battery if battery is not None else draw(batteries()),
        supercapacitor=draw(supercapacitors()),
        converter=converter if converter is not None else draw(converters()),
        auxiliary_power_w=draw(hs.floats(0.0, 20e3)),
    )
    route = draw(routes())
    if draw(hs.booleans()):
        kw = dict(kind="time", dt=float(draw(hs.integers(1, 5))))
    else:
        kw = dict(kind="position", ds=draw(hs.floats(10.0, 60.0)),
                  dt_mode=draw(hs.sampled_from(["instant", "average"])))  # fmt: skip
    try:
        st = build_stages(route, pt, cap_demand=True, **kw)
    except EmsoptError:
        assume(False)
    assume(st.n <= MAX_STAGES)
    bat, sc = pt.battery, pt.supercapacitor
    try:
        return emsopt.PowerSplitProblem(
            st, pt,
            soc_batt_initial=draw(hs.floats(bat.soc_min, bat.soc_max)),
            soc_sc_initial=draw(hs.floats(sc.soc_min, sc.soc_max)),
            terminal_sc=draw(hs.sampled_from(["sustain", "full", "free"])),
            current_weight=draw(hs.sampled_from([0.0, 1e-3, 1e-2, 0.1])),
            name="random",
        )  # fmt: skip
    except EmsoptError:  # a demand no state can serve: refused at construction, by design
        assume(False)
