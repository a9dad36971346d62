"""The joint envelope of battery and converter per stage (formulations/convex.md 2b, 2b'),
compiled with numba."""

from __future__ import annotations

import numpy as np
from numba import njit

from ...physics import _source_current, converter_bus_power, converter_sc_power
from .band import battery_kappa, battery_power_max, soc_band
from .majorants import converter_curvature

# every joint-envelope line lies this far below what it must [W]: lines through the very
# points where other constraints bind made Clarabel stall at reduced accuracy
# (formulations/convex.md 2b has the figures)
ENVELOPE_OFFSET_W = 1e-3


@njit(cache=True)
def _shortfall(fs, xs, need_v, v, a, b0):
    """How far F can lie below the line a x + b0 on sample interval v [W] (the smaller of
    need_v less the line's gap below the samples, and F's fall across the interval; see
    _stage_envelope)."""
    gap = min(fs[v] - (a * xs[v] + b0), fs[v + 1] - (a * xs[v + 1] + b0))
    flat = max(a * xs[v], a * xs[v + 1]) + b0 - fs[v + 1]
    return min(need_v - gap, flat)


@njit(cache=True)
def _stage_samples(x, g, g2_down, g1, p_d, x_extra, p_extra, floor, p_cut, kappa, xs, fs, ps,
                   need):  # fmt: skip
    """The samples of one stage's F (see _stage_envelope) and how far F can dip below its chord
    on each sample interval: fills xs, fs, ps (SC power, F, battery power before the floor) and
    need (size n - 1: F >= chord - need_v on [xs_v, xs_v+1], np.inf where the curvature is
    unbounded); returns n, the number of samples (those where the battery would deliver more
    than p_cut are left out). xs, fs, ps need x.size + x_extra.size places. Used by the
    envelope and by the grid bound (grid_bound.py)."""
    m = x.size
    ne = x_extra.size
    n = 0
    i = 0
    j = 0
    while i < m or j < ne:
        if j < ne and (i >= m or x_extra[j] <= x[i]):
            xi, pi = x_extra[j], p_extra[j]
            j += 1
        else:
            xi, pi = x[i], p_d - g[i]
            i += 1
        pb = max(pi, floor)
        if pb > p_cut or (n > 0 and xi <= xs[n - 1]):
            continue
        xs[n] = xi
        # f(pb): the plant's source current at unit voltage and resistance kappa (p_cut <=
        # 1 / (4 kappa) keeps its root real; it takes a rounding-negative one as 0)
        fs[n] = _source_current(pb, 1.0, kappa)
        ps[n] = pi
        n += 1
    # how far F can lie below its chord on each sample interval
    need[: max(n - 1, 0)] = 0.0
    n_le = 0  # how many samples x are <= xs[v] (searchsorted right), and < xs[v + 1] (left):
    n_lt = 0  # both only grow with v, as xs rises
    for v in range(n - 1):
        while n_le < m and x[n_le] <= xs[v]:
            n_le += 1
        while n_lt < m and x[n_lt] < xs[v + 1]:
            n_lt += 1
        if ps[v] <= floor:  # on the floor for the whole interval: F is constant there
            continue
        # every sample interval the pair spans (one, unless rounding dropped a sample)
        j0 = min(max(n_le - 1, 0), m - 2)
        j1 = min(max(n_lt - 1, j0), m - 2)
        down = 0.0
        slope = 0.0
        for jj in range(j0, j1 + 1):
            down = max(down, g2_down[jj])
            slope = max(slope, g1[jj])
        d = 1.0 - 4.0 * kappa * ps[v]
        if d <= 1e-12:  # the battery's root at the interval's end: f'' is unbounded there
            need[v] = np.inf
            continue
        curv = 2.0 * kappa / d**1.5 * slope * slope + down / d**0.5
        hv = xs[v + 1] - xs[v]
        need[v] = curv * hv * hv / 8.0
    return n


@njit(cache=True)
def _stage_envelope(x, g, g2_down, g1, p_d, x_extra, p_extra, floor, p_cut, kappa, eps, out_a,
                    out_b, start):  # fmt: skip
    """One stage's lines (written from ``start``; returns the next free index) of a convex
    minorant of F(x) = f(max(p_d - g(x), floor)) over the SC terminal power x, with
    f(P) = 2 P / (1 + sqrt(1 - 4 kappa P)) the battery's chemical power for terminal power P
    at the least R / Voc^2 of the stage's SoC band: the lower hull of F on the samples x plus
    ``x_extra`` (the floor's kink, where the battery power is p_extra = floor, and the point
    where it reaches p_cut, the most the battery can deliver), thinned to the hull's own lines
    while every hull vertex stays within ``eps`` [W], lowered by what F can dip below a chord
    between two samples: F'' = f'' g'^2 - f' g'' <= f''(P_left) max g'^2 + f'(P_left)
    max(-g'', 0) =: M, so F >= chord - M h^2 / 8 (exact bounds: f' and f'' rise with P, P
    falls with x; g' and g'' from converter_curvature). Samples where the battery would deliver
    more than p_cut are left out (no plant trajectory goes there). Where M is large or infinite
    (the battery's root at the range's end) F >= F(x_right) on the interval (F never rises with
    x) bounds the shortfall instead."""
    m = x.size
    ne = x_extra.size
    xs = np.empty(m + ne)
    fs = np.empty(m + ne)
    ps = np.empty(m + ne)
    need = np.empty(max(m + ne - 1, 1))
    n = _stage_samples(x, g, g2_down, g1, p_d, x_extra, p_extra, floor, p_cut, kappa, xs, fs, ps,
                       need)  # fmt: skip
    if n == 0:  # no sample the battery can serve: no line (the problem's own check refuses it)
        return start
    # lower convex hull (monotone chain)
    hull = np.empty(n, dtype=np.int64)
    h = 0
    for i in range(n):
        while h >= 2:
            i0, i1 = hull[h - 2], hull[h - 1]
            if (fs[i1] - fs[i0]) * (xs[i] - xs[i0]) >= (fs[i] - fs[i0]) * (xs[i1] - xs[i0]):
                h -= 1
            else:
                break
        hull[h] = i
        h += 1
    if h == 1:  # a single feasible sample: a flat line through it
        out_a[start] = 0.0
        out_b[start] = fs[hull[0]] - ENVELOPE_OFFSET_W
        return start + 1
    # thin: keep a subset of the hull's segments whose maximum is within eps of the hull
    nseg = h - 1
    i = 0
    k = start
    while True:
        v0, v1 = hull[i], hull[i + 1]
        a = (fs[v1] - fs[v0]) / (xs[v1] - xs[v0])
        out_a[k] = a
        out_b[k] = fs[v0] - a * xs[v0]
        k += 1
        if i >= nseg - 1:
            break
        best = i + 1
        j = i + 2
        while j < nseg:
            w0, w1 = hull[j], hull[j + 1]
            aj = (fs[w1] - fs[w0]) / (xs[w1] - xs[w0])
            bj = fs[w0] - aj * xs[w0]
            # the hull less max(L_i, L_j) is convex on each side of the lines' crossing x*
            # and 0 at the two segments' own vertices: its largest value is at x*
            if aj <= a:
                break
            xc = (out_b[k - 1] - bj) / (aj - a)
            # the hull's value at x*: on the first of segments i..j that ends at or beyond x*
            # (a binary search; the segments are sorted and contiguous)
            lo_v, hi_v = i, j + 1
            while lo_v < hi_v:
                mid = (lo_v + hi_v) // 2
                if xs[hull[mid + 1]] >= xc:
                    hi_v = mid
                else:
                    lo_v = mid + 1
            if lo_v > j or not xs[hull[lo_v]] <= xc:
                break
            x0, x1 = xs[hull[lo_v]], xs[hull[lo_v + 1]]
            hc = fs[hull[lo_v]] + (fs[hull[lo_v + 1]] - fs[hull[lo_v]]) * (xc - x0) / (x1 - x0)
            if hc - (a * xc + out_b[k - 1]) > eps:
                break
            best = j
            j += 1
        i = best
    # a line L below the samples: on interval v, F - L >= (chord - L) - need_v, and chord - L
    # is linear, so at least its smaller end value; also F >= F(x_v+1) there (F never rises
    # with x: P_B falls), so F - L >= F(x_v+1) - max(L(x_v), L(x_v+1)). L is lowered by the
    # smaller of the two shortfalls (each argument alone is valid), finite even where the
    # curvature is not (the battery's root at the interval's end)
    #
    # Only intervals near the line's own hull segment can lower it: the hull less L is convex
    # and 0 on that segment, so it grows away from it, and every sample lies on or above the
    # hull; once it reaches the largest finite need at a hull vertex, no interval beyond
    # that vertex has need_v - gap_v > 0. The scan stops there (the same maximum as over every
    # interval: the lines checked equal, array for array, on bus-vecto-urban and 14 family
    # problems); the intervals of infinite need are visited on their own.
    need_max = 0.0
    n_inf = 0
    for v in range(n - 1):
        if need[v] == np.inf:
            n_inf += 1
        elif need[v] > need_max:
            need_max = need[v]
    infinite = np.empty(n_inf, dtype=np.int64)
    c = 0
    for v in range(n - 1):
        if need[v] == np.inf:
            infinite[c] = v
            c += 1
    vertex = np.zeros(n, dtype=np.bool_)
    for t in range(h):
        vertex[hull[t]] = True
    seg = 0  # the hull segment of line q (lines are hull segments, in order)
    for q in range(start, k):
        a, b0 = out_a[q], out_b[q]
        # the hull segment this line runs along: the first from seg on with slope a
        while seg < h - 2:
            v0, v1 = hull[seg], hull[seg + 1]
            if (fs[v1] - fs[v0]) / (xs[v1] - xs[v0]) == a and fs[v0] - a * xs[v0] == b0:
                break
            seg += 1
        left, right = hull[seg], hull[seg + 1]
        margin = 0.0
        for side in range(2):
            v = left - 1 if side == 0 else left
            while 0 <= v < n - 1:
                # stop at a hull vertex beyond the segment where hull - L >= need_max
                edge = v + 1 if side == 0 else v
                if vertex[edge] and (edge < left or edge > right) and (
                        fs[edge] - (a * xs[edge] + b0) >= need_max):  # fmt: skip
                    break
                if need[v] > 0.0:
                    short = _shortfall(fs, xs, need[v], v, a, b0)
                    if short > margin:
                        margin = short
                v = v - 1 if side == 0 else v + 1
        for v in infinite:
            short = _shortfall(fs, xs, need[v], v, a, b0)
            if short > margin:
                margin = short
        out_b[q] = b0 - margin - ENVELOPE_OFFSET_W
    return k


def joint_envelope(problem, samples: int = 1601, eps_w: float = 20.0,
                   upper_bound_J: float = np.inf, coordinate: str = "sc",
                   stages: tuple[int, int] | None = None):  # fmt: skip
    """Per-stage lines (rows, a [-], b [W]) with P_chem,k >= a P_sc,k + b for every plant
    trajectory with objective <= upper_bound_J: the battery's chemical power as a function of
    the SC terminal power through the converter's exact map and the battery's loss at the least
    R / Voc^2 over the stage's SoC band (soc_band; the whole window where upper_bound_J is
    infinite), convexified per stage. It charges the relaxation for what mixing operating
    points costs the battery, where the converter's hull alone lets the relaxation time-share
    along chords for free (formulations/convex.md sections 2b, 2c). Cached per problem.

    ``coordinate="internal"``: the lines are in the SC internal power instead, P_chem,k >=
    a P_int,k + b, with the SC's own loss taken at the largest energy the SC can hold,
    P_sc = P_int - (R C / 2 E_hi) P_int^2 >= the plant's P_sc at any E <= E_hi (the loss falls
    as E rises, and F never rises with P_sc). This also charges what time-sharing costs the
    SC, whose loss the relaxation pays at the mean power of a stage (2b').

    ``stages=(k0, k1)``: the lines of stages k0 .. k1 - 1 only (a block of the decomposed
    bound, blocks.py); the rows are the route's stage indices."""
    if coordinate not in ("sc", "internal"):
        raise ValueError(
            f"joint_envelope: coordinate must be 'sc' or 'internal', not {coordinate!r}"
        )
    k0, k1 = (0, problem.n) if stages is None else (int(stages[0]), int(stages[1]))
    key = ("joint_envelope", samples, eps_w, float(upper_bound_J), coordinate, k0, k1)
    if key in problem.cache:
        return problem.cache[key]
    # a stage's lines depend on the stage alone: a window already built around this one has
    # them (the bound by blocks builds each block's price window first, on the same worker)
    for other in problem.cache.keys("joint_envelope"):
        if other[:5] == key[:5] and other[5] <= k0 and k1 <= other[6]:
            rows, a, b = problem.cache[other]
            keep = (rows >= k0) & (rows < k1)
            problem.cache[key] = (rows[keep], a[keep], b[keep])
            return problem.cache[key]
    x, g, g2_down, g1, floor, stages_args = stage_arguments(problem, samples, upper_bound_J,
                                                            coordinate, k0, k1)  # fmt: skip
    per = x.size + 2
    out_a = np.empty((k1 - k0) * per)
    out_b = np.empty((k1 - k0) * per)
    rows = np.empty((k1 - k0) * per, dtype=np.int64)
    k = 0
    for s_, (p_d, extra_x, extra_p, p_cut, kappa) in zip(range(k0, k1), stages_args):
        k1_ = _stage_envelope(x, g, g2_down, g1, p_d, extra_x, extra_p, floor, p_cut, kappa,
                              eps_w, out_a, out_b, k)  # fmt: skip
        rows[k:k1_] = s_
        k = k1_
    out = (rows[:k], out_a[:k], out_b[:k])
    problem.cache[key] = out
    return out


def stage_arguments(problem, samples: int, upper_bound_J: float = np.inf, coordinate: str = "sc",
                    k0: int = 0, k1: int | None = None, bands=None):  # fmt: skip
    """What _stage_samples needs for stages k0 .. k1 - 1 (joint_envelope's docstring has the
    model): (x, g, g2_down, g1, floor, per_stage) with the coordinate's samples x, the bus
    power g there, the converter's curvature bounds per sample interval, the least battery
    power of the window [W] and, per stage, (P_D, extra_x, extra_p, p_cut, kappa): the floor's
    kink and the battery's limit as extra samples, the most the battery can deliver on the
    stage's SoC band [W] and its least R / Voc^2 there [1/W]. ``bands`` = (stages, s_lo, s_hi)
    (arrays of one length): per_stage has one entry per element instead, for that stage on
    that SoC range (a part of its band; grid_lower_bound's zones)."""
    k1 = problem.n if k1 is None else k1
    bat, st = problem.battery, problem.stages
    conv = problem.powertrain.converter
    p_bp, eta, rated = conv.kernel_args()
    lo = converter_sc_power(-rated, p_bp, eta)
    hi = converter_sc_power(rated, p_bp, eta)
    if bands is None:
        s_lo, s_hi = soc_band(problem, upper_bound_J)  # cached per problem and upper bound
        stages, s_lo, s_hi = np.arange(k0, k1), s_lo[k0:k1], s_hi[k0:k1]
    else:
        stages, s_lo, s_hi = (np.asarray(b) for b in bands)
    kappas = battery_kappa(bat, s_lo, s_hi)[0]
    socs = np.unique(np.concatenate((np.linspace(bat.soc_min, bat.soc_max, 201),
                                     bat.soc_breakpoints)))  # fmt: skip
    socs = socs[(socs >= bat.soc_min) & (socs <= bat.soc_max)]
    # the least battery power the plant allows anywhere in the window (charge limit)
    floor = float(np.min(-bat.max_charge_current_a * bat.ocv(socs)
                         - bat.resistance(socs) * bat.max_charge_current_a**2))  # fmt: skip
    # and the most it can deliver on the stage's band (current limit or the root's end)
    pb_max = battery_power_max(bat, s_lo, s_hi)
    knots = np.concatenate((p_bp / eta, -p_bp * eta, [0.0]))
    if coordinate == "internal":
        sc = problem.supercapacitor
        e_hi = max(sc.energy_upper_j, problem.e_sc_initial) * (1.0 + 1e-12)
        a_sc = sc.esr_ohm * sc.capacitance_f / (2.0 * e_hi)  # P_sc = h(P_int) = P_int - a P_int^2
        hi = min(hi, 0.25 / a_sc)  # the most P_sc the SC has at any E <= E_hi (P_int = 1 / 2a)
    knots = knots[(knots >= lo) & (knots <= hi)]
    if coordinate == "sc":
        x = np.unique(np.concatenate((np.linspace(lo, hi, samples), knots)))
        x_sc = x
        to_coord = None
    else:
        # P_int = h^-1(P_sc) on h's rising branch; the knots' P_sc exact, so no sample
        # interval straddles a kink of the map
        def to_coord(v):
            return 2.0 * v / (1.0 + np.sqrt(np.maximum(1.0 - 4.0 * a_sc * v, 0.0)))

        p_lo, p_hi = to_coord(lo), to_coord(hi)
        x = np.linspace(p_lo, p_hi, samples)
        x_sc = np.minimum(x - a_sc * x * x, hi)
        both = np.concatenate((x, to_coord(knots)))
        both_sc = np.concatenate((x_sc, knots))
        x, first = np.unique(both, return_index=True)
        x_sc = both_sc[first]
    g = np.array([converter_bus_power(v, p_bp, eta) for v in x_sc])
    _, g2_down, g1 = converter_curvature(x_sc, p_bp, eta)
    if coordinate == "internal":
        # G(P_int) = g(h(P_int)): G' = g' h', G'' = g'' h'^2 + g' h'' with h' = 1 - 2 a P_int
        # (linear: its largest |value| on an interval is at an end) and h'' = -2a, so
        # -G'' <= max(-g'', 0) max h'^2 + g' 2a and G' <= g' max |h'|
        hp = np.maximum(np.abs(1.0 - 2.0 * a_sc * x[:-1]), np.abs(1.0 - 2.0 * a_sc * x[1:]))
        g2_down = g2_down * hp * hp + g1 * 2.0 * a_sc
        g1 = g1 * hp
    per_stage = []
    for row, s_ in enumerate(stages):
        # F's kink where the battery reaches its floor, x = P_sc(P_D - floor), and the end of
        # what the battery can deliver on the band: min(its power limit, its root 1 / 4 kappa)
        p_cut = min(pb_max[row], 0.25 / kappas[row])
        extra_p = np.array([p_cut, floor])
        extra_x = np.array([converter_sc_power(min(max(st.P_D[s_] - p, -rated), rated), p_bp,
                                               eta) for p in extra_p])  # fmt: skip
        keep = (extra_x > lo) & (extra_x < hi)
        if to_coord is not None:
            extra_x = to_coord(extra_x)
        order = np.argsort(extra_x[keep])
        per_stage.append((st.P_D[s_], extra_x[keep][order], extra_p[keep][order], p_cut,
                          kappas[row]))  # fmt: skip
    return x, g, g2_down, g1, floor, per_stage
