"""``convex``: the full-horizon convex relaxation of the plant, its certified lower bound and
its plan (architecture.md section 5; the mathematics and why the bound holds: ``formulations/convex.md``).

Variables per stage (scaled to 100 kW and 1 MJ so that long routes stay well conditioned): SC
internal, terminal and bus-side (converter) power, friction brake power, battery chemical
power, SC energy. Every loss is replaced by a convex function that is never larger than the
plant's anywhere in the operating window, and each equality by the inequality in the
direction that lets the relaxed system waste power:

* SC (exact in energy coordinates, Murgovski et al.): P_sc <= P_int - R_sc C P_int^2 / (2E),
  a rotated cone in (P_int, E, P_int - P_sc); |I_sc| <= I_max as P_int^2 <= (2 I_max^2 / C) E;
  the real root as P_int <= E / (R_sc C).
* Converter: P_cv <= g_hat(P_sc), g_hat a concave majorant of the plant's bus-power map g
  (the converter loss by its convex minorant): the map's own concave pieces where their
  efficiency line lies above the map's, hull chords lifted by a dense sample's excess and the
  map's exact curvature between samples.
* Battery: P_B <= P_chem - kappa P_chem^2, kappa the least R / Voc^2 over the battery's SoC
  window (P_B = P_chem - (R / Voc^2) P_chem^2 exactly at any SoC); P_chem >= -Voc_max I_chg.
* Balance: P_B = P_D - P_cv + P_brake with 0 <= P_brake <= the stage's brake capacity.

* Joint envelope (default): P_chem >= per-stage lines below the battery's cost through the
  converter's exact map, at the least R / Voc^2 of the stage's battery SoC band; the band holds
  for every trajectory no worse than a first pass's simulated plan (soc_band).

Every plant trajectory (no worse than that plan, for the envelope) is feasible for the
relaxation with the same or a larger objective, so its optimum (less the solver's gap
tolerance) is a lower bound on the optimum, hence on the simulated objective of every feasible
policy. All constraints are vectorised over the stages (one cone per family).
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from numba import njit

from ..errors import InfeasibleProblemError, InvalidParameterError, SolverError
from ..physics import (
    _source_current,
    converter_bus_power,
    converter_sc_power,
    source_current,
    terminal_power,
)
from . import register
from ._heuristic import KernelPolicy, internal_power_request

P0 = 1e5  # W: the unit of power inside the program
E0 = 1e6  # J: the unit of energy inside the program
GAP_RTOL = 1e-8  # Clarabel's relative gap tolerance, taken off the primal value
INACCURATE_RTOL = 1e-4  # taken off when the solver reports reduced accuracy only
# every joint-envelope line lies this far below what it must [W]: lines through the very
# points where other constraints bind made Clarabel stall at reduced accuracy (car-udds: 192
# iterations, optimal_inaccurate; 38 and optimal with 1e-3 W, for 3e-7 kWh of bound)
ENVELOPE_OFFSET_W = 1e-3
# the thinning tolerance [W] of the envelope in the SC internal power (2b'): its lines matter
# where the converter is poor at low power, and a coarse one keeps the program small (on
# bus-vecto-urban 17k lines instead of 89k at 20 W, for 0.0004 kWh of bound)
INTERNAL_EPS_W = 1000.0
# the most hull lines of the converter majorant on one run of consecutive hull edges
LINES_PER_RUN = 32


# ----------------------------------------------------------------------------------------------
# The convex pieces (functions of the component objects, no copied numbers)
# ----------------------------------------------------------------------------------------------
def converter_majorant(converter, samples: int = 4001, tol_w: float = 0.05):
    """A concave majorant g_hat >= g of the plant's bus power g(P_sc) on the converter's SC-side
    range, as the minimum of few pieces: where the efficiency falls with power (slope s < 0)
    g is concave and its own formula is used (``("dis", b, -s)``: g = b x / (1 - s x);
    ``("chg", b, -s)``: g = (sqrt(b^2 + 4 |s| x) - b) / (2 |s|) for x < 0); where it rises,
    g is convex and its concave hull is chords (``("line", a, c)``: g_hat = a x + c).
    An analytic piece is kept only where its efficiency line lies above the map's efficiency
    on the whole range (exact: both piecewise linear) and a dense sample agrees. The lines are
    hull edges (each above every sample), at most LINES_PER_RUN per run of consecutive edges
    (where g is concave and no analytic piece holds), each lifted by what g can rise above it
    on a ten times denser sample: the sample's excess plus h^2 / 8 max(-g'', 0) between its
    points (converter_curvature). Needs a map that converter.check_monotone_map accepts (the
    SC-side range [P_sc(-rated), P_sc(rated)] is then the image of the rating). Returns
    (pieces, lo, hi, margin [W], deficit) with margin the largest lift and deficit the largest
    g_hat - g on the dense sample [W]."""
    p_bp, eta, p_rated = converter.kernel_args()
    lo = converter_sc_power(-p_rated, p_bp, eta)
    hi = converter_sc_power(p_rated, p_bp, eta)
    g_of = np.vectorize(lambda v: converter_bus_power(v, p_bp, eta))
    knots = np.concatenate((p_bp / eta, -p_bp * eta, [0.0]))  # the map's kinks on the SC side
    knots = knots[(knots >= lo) & (knots <= hi)]
    dense = np.unique(np.concatenate((np.linspace(lo, hi, 10 * samples + 1), knots)))
    g = g_of(dense)
    pieces, values = [], []
    slopes = np.append(np.diff(eta) / np.diff(p_bp), 0.0)
    inter = eta - slopes * p_bp
    for m in range(p_bp.size):  # the analytic concave pieces
        s_m, b_m = slopes[m], inter[m]
        if s_m >= 0.0:
            continue
        for kind in ("dis", "chg"):
            if (kind, b_m, -s_m) in pieces:
                continue
            val = _piece_value((kind, b_m, -s_m), dense)
            # the inverse form used in the program, sigma P^2 + b P <= x for "chg" and
            # P / (b - sigma P) <= x for "dis", is equivalent only where that map rises
            # (P >= -b / (2 sigma), P < b / sigma) and the root is real: on the whole range
            rises = p_rated < (b_m / (2.0 * -s_m) if kind == "chg" else b_m / -s_m)
            real = kind == "dis" or b_m * b_m + 4.0 * -s_m * lo >= 0.0
            # exact: on its own side the piece is the map of the efficiency line b + s P, which
            # majorises the map iff the line lies above eta on [0, rated]; on the other side
            # (a "dis" piece at x < 0, a "chg" piece at x > 0) it majorises the map iff
            # eta(P) (b - s P) <= 1 on [0, rated] (formulations/convex.md 2.4). Both sides are
            # piecewise linear or quadratic in P: checked at the breakpoints, the rating and
            # the stationary points, not sampled
            pts = np.append(p_bp[p_bp <= p_rated], p_rated)
            above = np.all(np.interp(pts, p_bp, eta) <= b_m + s_m * pts + 1e-12)
            other = _max_product(p_bp, eta, p_rated, b_m, -s_m) <= 1.0 + 1e-12
            if rises and real and above and other:
                pieces.append((kind, b_m, -s_m))
                values.append(val)
    # hull lines where the analytic pieces do not already follow g
    knots = np.concatenate((p_bp / eta, -p_bp * eta))
    x = np.unique(
        np.concatenate((np.linspace(lo, hi, samples), knots[(knots >= lo) & (knots <= hi)]))
    )
    y = g_of(x)
    hull = _upper_hull(x, y)
    covered = np.min(values, axis=0) if values else np.full(dense.size, np.inf)
    loose = dense[covered - g > tol_w]
    # the hull edges [x_i0, x_i1] (closed) that hold a loose point
    xh = x[hull]
    edges = np.unique(np.concatenate((np.searchsorted(xh, loose, side="left") - 1,
                                      np.searchsorted(xh, loose, side="right") - 1)))  # fmt: skip
    edges = edges[(edges >= 0) & (edges < hull.size - 1)]
    # Every hull edge's line lies above every sample, so any subset of them still majorises
    # the samples; where g is concave and no analytic piece holds, the hull follows g sample
    # by sample, and a run of consecutive edges is thinned to at most LINES_PER_RUN lines,
    # within the least tolerance that needs no more: the count grows with the map's
    # segments, not with its curvature
    lines = []
    for run in np.split(edges, np.flatnonzero(np.diff(edges) > 1) + 1):
        if run.size == 0:
            continue
        i0, i1 = hull[run], hull[run + 1]
        a = (y[i1] - y[i0]) / (x[i1] - x[i0])
        c = y[i0] - a * x[i0]
        eps = tol_w
        keep = _thin_lines(a, c, xh, y[hull], eps)
        while keep.size > LINES_PER_RUN:
            eps *= 2.0
            keep = _thin_lines(a, c, xh, y[hull], eps)
        lines += [(float(a[j]), float(c[j])) for j in keep]
    margin = 0.0
    if lines:
        # each line is lifted by what g can rise above it between two dense samples (the
        # kinks are among them): on an interval g <= its chord + h^2 / 8 max(-g'', 0)
        # (converter_curvature: the map's own second derivative, exact), and chord - line is
        # linear, so largest at an end
        _, down, _ = converter_curvature(dense, p_bp, eta)
        h = np.diff(dense)
        bend = down * h**2 / 8.0
        lifted = []
        for a_m, c_m in lines:
            over = g - (a_m * dense + c_m)
            # also g <= g_j+1 on the interval (g rises) and the line >= its left end (a > 0):
            # g - l <= over_j+1 + a h, finite where the curvature is not (a map at the
            # guard's limit, d(P eta)/dP -> 0 at a segment's end)
            per = np.minimum(np.maximum(over[:-1], over[1:]) + bend, over[1:] + abs(a_m) * h)
            lift = max(float(np.max(per)), 0.0)
            lift += 1e-9 * p_rated
            margin = max(margin, lift)
            lifted.append(("line", a_m, c_m + lift))
        pieces += lifted
    g_hat = np.min([_piece_value(pc, dense) for pc in pieces], axis=0)
    # cannot happen by construction (rounding aside); never run without it
    if not np.all(g_hat >= g - 1e-9 * p_rated - 1e-6):
        raise SolverError("convex: the converter majorant lies below the map (a bug)")
    return pieces, lo, hi, margin, float(np.max(g_hat - g))


def _max_product(p_bp, eta, p_rated, b, sigma):
    """max over P in [0, p_rated] of eta(P) (b + sigma P) [-], eta the converter's piecewise
    linear map (constant beyond its last breakpoint): a quadratic on each piece, so its largest
    value is at a piece's end or at its stationary point."""
    pts = np.unique(np.append(p_bp[p_bp < p_rated], p_rated))
    e = np.interp(pts, p_bp, eta)
    best = float(np.max(e * (b + sigma * pts)))
    for p0, p1, e0, e1 in zip(pts[:-1], pts[1:], e[:-1], e[1:]):
        s = (e1 - e0) / (p1 - p0)  # eta = e0 + s (P - p0); d/dP (eta (b + sigma P)) = 0 at:
        if s != 0.0 and sigma != 0.0:
            q = ((s * p0 - e0) * sigma - s * b) / (2.0 * s * sigma)
            if p0 < q < p1:
                best = max(best, (e0 + s * (q - p0)) * (b + sigma * q))
    return best


def _thin_lines(a, c, xh, yh, eps):
    """Indices of the fewest of the lines a x + c (consecutive edges of an upper concave hull
    with vertices (xh, yh), slopes falling) whose minimum stays within eps [W] of the hull,
    first and last kept (greedy: from a kept line, the farthest next one whose crossing with
    it lies within eps of the hull; the excess grows with the distance, so bisection)."""
    m = a.size
    keep = [0]
    i = 0
    while i < m - 1:
        lo_j, hi_j = i + 1, m - 1  # lo_j is always acceptable (adjacent edges cross on the hull)
        while lo_j < hi_j:
            j = (lo_j + hi_j + 1) // 2
            xc = (c[j] - c[i]) / (a[i] - a[j]) if a[i] > a[j] else xh[0]
            if a[i] * xc + c[i] - np.interp(xc, xh, yh) <= eps:
                lo_j = j
            else:
                hi_j = j - 1
        i = lo_j
        keep.append(i)
    return np.array(keep, dtype=int)


def _piece_value(piece, x):
    kind, a, c = piece
    if kind == "line":
        return a * x + c
    if kind == "dis":  # b x / (1 + sigma x)
        return a * x / (1.0 + c * x)
    with np.errstate(invalid="ignore"):  # NaN where the root is not real: the piece fails
        # "chg": (sqrt(a^2 + 4 c x) - a) / (2 c), written free of cancellation (c may be tiny)
        return 2.0 * x / (a + np.sqrt(a * a + 4.0 * c * x))


def _upper_hull(x, y):
    """Indices of the upper concave hull of points sorted by x (Andrew's monotone chain)."""
    hull: list[int] = []
    for i in range(x.size):
        while len(hull) >= 2:
            i0, i1 = hull[-2], hull[-1]
            # drop i1 if it lies on or below the chord i0 -> i
            if (y[i1] - y[i0]) * (x[i] - x[i0]) <= (y[i] - y[i0]) * (x[i1] - x[i0]):
                hull.pop()
            else:
                break
        hull.append(i)
    return np.array(hull)


def battery_kappa(battery, soc_lo: float, soc_hi: float):
    """(kappa, Voc_max): the least R / Voc^2 [1/W] and the largest Voc [V] over SoC in
    [soc_lo, soc_hi]. R and Voc are linear between the table's breakpoints, so on each piece
    R >= its smaller end and Voc <= its larger end: kappa is bounded below piece by piece."""
    bp = battery.soc_breakpoints
    pts = np.unique(np.clip(np.concatenate(([soc_lo, soc_hi], bp)), soc_lo, soc_hi))
    r = battery.resistance(pts)
    v = battery.ocv(pts)
    kappa = np.inf
    for m in range(pts.size - 1):
        kappa = min(kappa, min(r[m], r[m + 1]) / max(v[m], v[m + 1]) ** 2)
    if pts.size == 1:
        kappa = float(r[0] / v[0] ** 2)
    return float(kappa), float(v.max())


def battery_power_max(battery, soc_lo: float, soc_hi: float) -> float:
    """An upper bound [W] on the terminal power the battery can deliver at any SoC in
    [soc_lo, soc_hi], per table piece (R, Voc linear in SoC): where the current limit binds on
    the whole piece (I_max <= Voc / (2 R) at both ends: Voc / R is linear-fractional, so
    monotone on the piece) the power Voc I_max - R I_max^2 is linear in SoC and its larger end
    value is exact; elsewhere the root's Voc^2 / (4 R) by the corner bound
    Voc_max^2 / (4 R_min)."""
    bp = battery.soc_breakpoints
    pts = np.unique(np.clip(np.concatenate(([soc_lo, soc_hi], bp)), soc_lo, soc_hi))
    r, v = battery.resistance(pts), battery.ocv(pts)
    i_max = battery.max_discharge_current_a
    if pts.size == 1:
        r, v = np.repeat(r, 2), np.repeat(v, 2)
    best = -np.inf
    for m in range(max(pts.size - 1, 1)):
        ends = terminal_power(i_max, v[m : m + 2], r[m : m + 2])
        if i_max <= min(v[m] / (2.0 * r[m]), v[m + 1] / (2.0 * r[m + 1])):
            best = max(best, float(ends.max()))
        else:
            best = max(best, max(v[m], v[m + 1]) ** 2 / (4.0 * min(r[m], r[m + 1])))
    return float(best)


def _soc_grid_energy(battery, soc0: float, points: int):
    """(grid, phi): SoC points over the window with the table's breakpoints and soc0 among
    them, and Phi(s) = Q integral_s^{s0} Voc [J] there (exact: Voc is linear between them;
    decreasing in s)."""
    bp, lo, hi = battery.soc_breakpoints, battery.soc_min, battery.soc_max
    inner = bp[(bp > lo) & (bp < hi)]
    grid = np.unique(np.concatenate((np.linspace(lo, hi, points), inner, [soc0])))
    v = battery.ocv(grid)
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(grid))))
    return grid, battery.capacity_as * (cum[int(np.searchsorted(grid, soc0))] - cum)


def battery_energy_majorant(battery, soc0: float, points: int = 400):
    """Lines (a_m, b_m) with t(z) = min_m (a_m z + b_m) >= the largest Voc^2 / R [W] the battery
    can have once its chemical energy drawn since the start is z [J].

    Why: with Voc rising with SoC, every stage's chemical energy Voc(s_k) I_k dt is at least
    the open-circuit energy between s_k and s_{k+1}, Phi(s_{k+1}) - Phi(s_k) with
    Phi(s) = Q integral_s^{s0} Voc; summed, z_k >= Phi(s_k), i.e. s_k >= Phi^-1(z_k). The loss
    R I^2 = (R / Voc^2) P_chem^2 is then at least P_chem^2 / M(z_k), M(z) the largest Voc^2 / R
    over SoC in [Phi^-1(z), soc_max] (a corner bound per table piece). M rises with z; the
    lines are the upper concave hull of its right-end values on a z grid, so they majorise it.
    Also returns z_min = Phi(soc_max) (z_k >= z_min: the battery cannot be charged above its
    window). None when Voc does not rise with SoC (the argument needs it)."""
    voc = battery.ocv_table_v
    if np.any(np.diff(voc) < 0):
        return None
    q = battery.capacity_as
    s_all, phi = _soc_grid_energy(battery, soc0, points)
    v_all = battery.ocv(s_all)
    # M at each grid SoC as the lower end: max over pieces of [s_j, hi] of Voc_max^2 / R_min
    r_all = battery.resistance(s_all)
    piece = np.maximum(v_all[1:], v_all[:-1]) ** 2 / np.minimum(r_all[1:], r_all[:-1])
    m_from = np.maximum.accumulate(piece[::-1])[::-1]  # max over pieces j.. end
    m_from = np.append(m_from, piece[-1])
    z = phi[::-1]  # increasing: from Phi(hi) (most negative) to Phi(lo)
    m = m_from[::-1]
    # right-end values on each [z_i, z_i+1] (M rises with z), then the concave hull
    vals = np.append(m[1:], m[-1])
    z_pts = np.append(z, z[-1] + abs(z[-1]) + q * v_all.max())  # flat beyond the bottom
    vals = np.append(vals, vals[-1])
    hull = _upper_hull(z_pts, vals)
    zs, ms = z_pts[hull], vals[hull]
    a = np.diff(ms) / np.diff(zs)
    b = ms[:-1] - a * zs[:-1]
    return a, b, float(phi[-1])


def _chem_floor(w, duration, kappa):
    """The least chemical energy [J] that delivers terminal energy w [J] over ``duration`` [s]
    at loss coefficient >= kappa [1/W]: z - kappa z^2 / T >= w (Cauchy-Schwarz on the loss
    sum kappa P_chem^2 dt >= kappa z^2 / T) gives z >= 2 w / (1 + sqrt(1 - 4 kappa w / T)),
    elementwise; w itself where w <= 0 or the root is not real (z >= w always holds)."""
    w = np.asarray(w, dtype=float)
    t = np.maximum(np.asarray(duration, dtype=float), 1e-12)
    p = np.maximum(w, 0.0) / t  # the mean terminal power
    ok = (w > 0.0) & (1.0 - 4.0 * kappa * p >= 0.0)
    # T f(w / T), f the least chemical power for a terminal power: the plant's Thevenin source
    # current at unit voltage and resistance kappa (P_chem = Voc I, R / Voc^2 = kappa)
    return np.where(ok, t * source_current(p, 1.0, kappa), w)


def battery_energy_shortfall(problem):
    """(shortfall [J], stage k): how much more chemical energy the route needs from the
    battery before stage k than its SoC window can hold, at the stage where that is largest;
    shortfall <= 0 where no such proof exists. Valid for every feasible trajectory (no upper
    bound on the objective is used): z_k >= the least chemical energy that covers the demand
    before stage k once the SC has given all it can (_chem_floor), and z_k <= Phi(s_k) +
    delta <= Phi(soc_min) + delta, delta <= (1/2Q) max|dVoc/dSoC| I_max^2 sum dt^2 (the
    plant takes Voc at the stage start; soc_band, formulations/convex.md 2c). Needs Voc
    rising with SoC (else (0, 0): no proof)."""
    bat, st, sc = problem.battery, problem.stages, problem.supercapacitor
    bp, voc_t = bat.soc_breakpoints, bat.ocv_table_v
    if np.any(np.diff(voc_t) < 0):
        return 0.0, 0
    s0 = float(problem.soc_batt_initial)
    _, phi = _soc_grid_energy(bat, s0, 201)
    kappa, _ = battery_kappa(bat, bat.soc_min, bat.soc_max)
    e_lo = sc.energy_min_j - 1e-6 * sc.energy_max_j
    w_d = np.concatenate(([0.0], np.cumsum(st.P_D * st.dt)))  # demand before stage k [J]
    t = np.concatenate(([0.0], np.cumsum(st.dt)))
    z_lo = _chem_floor(w_d - (problem.e_sc_initial - e_lo), t, kappa)
    i_max = max(bat.max_discharge_current_a, bat.max_charge_current_a)
    lip = float(np.max(np.abs(np.diff(voc_t) / np.diff(bp))))
    delta = lip * i_max**2 * float(np.sum(st.dt**2)) / (2.0 * bat.capacity_as)
    excess = z_lo - (float(phi[0]) + delta)  # phi[0] = Phi(soc_min), the window's most
    k = int(np.argmax(excess))
    return float(excess[k]), k


def soc_band(problem, upper_bound_J: float = np.inf, passes: int = 3):
    """(s_lo, s_hi): bounds on the battery SoC at the start of every stage (arrays of length N)
    that hold for every feasible plant trajectory whose objective is at most upper_bound_J
    (the objective of a known feasible trajectory; np.inf: no such restriction, and a wider
    band). formulations/convex.md section 2c.

    Why: with Phi(s) = Q integral_s^{s0} Voc and z_k the chemical energy drawn before stage
    k, Phi(s_k) <= z_k <= Phi(s_k) + delta (the plant takes Voc at the stage start: each step
    adds Q integral (Voc(s_j) - Voc) ds over the step, >= 0 as Voc rises, <= L_j I_j^2 dt_j^2
    / (2 Q) with L_j the steepest Voc slope on the step). z_k is pinned by the route: the SC
    gives the bus at most E_0 - E_lo before stage k and takes at most E_up - E_N after it,
    P_chem >= P_B and the loss is at least kappa z^2 / T (_chem_floor), and z_N <= J <=
    upper_bound_J. delta is bounded by the loss budget J_ub - W_B,N spread over the stages
    where it weighs most (a knapsack, largest L_j dt_j first, I_j <= the current limit).
    Each pass takes the slopes L_j on the previous pass's band. The inverse of Phi is rounded
    outward to a fine grid. None of this is an approximation: every plant trajectory with
    J <= upper_bound_J lies inside the band. Full window where Voc does not rise with SoC."""
    key = ("soc_band", float(upper_bound_J), int(passes))
    if key not in problem.cache:
        problem.cache[key] = _soc_band(problem, upper_bound_J, passes)
    return problem.cache[key]


def _soc_band(problem, upper_bound_J, passes):
    bat, st, sc = problem.battery, problem.stages, problem.supercapacitor
    n, lo, hi = st.n, bat.soc_min, bat.soc_max
    s0 = float(problem.soc_batt_initial)
    s_lo, s_hi = np.full(n, lo), np.full(n, hi)
    s_lo[0] = s_hi[0] = s0
    bp, voc_t = bat.soc_breakpoints, bat.ocv_table_v
    if np.any(np.diff(voc_t) < 0) or n < 2:
        return s_lo, s_hi
    q = bat.capacity_as
    inner = bp[(bp > lo) & (bp < hi)]
    grid, phi = _soc_grid_energy(bat, s0, 4001)
    kappa, _ = battery_kappa(bat, lo, hi)
    r_min = float(np.min(bat.resistance(np.concatenate((grid[[0, -1]], inner)))))
    tol_e = 1e-6 * sc.energy_max_j  # the plant's own tolerance on the SC's energy
    e0, e_lo = problem.e_sc_initial, sc.energy_min_j - tol_e
    e_up, e_t = max(sc.energy_upper_j, sc.energy_max_j) + tol_e, terminal_energy(problem)
    w_d = np.concatenate(([0.0], np.cumsum(st.P_D * st.dt)))  # demand before stage k [J]
    t = np.concatenate(([0.0], np.cumsum(st.dt)))
    z_lo = _chem_floor(w_d[:n] - (e0 - e_lo), t[:n], kappa)
    z_up = np.full(n, np.inf)
    budget = np.inf  # sum_j I_j^2 dt_j [A^2 s]
    if np.isfinite(upper_bound_J):
        tail = _chem_floor(w_d[n] - w_d[:n] - (e_up - e_t), t[n] - t[:n], kappa)
        z_up = upper_bound_J - tail
        budget = max(upper_bound_J - (w_d[n] - (e0 - e_t)), 0.0) / r_min
    i_max = max(bat.max_discharge_current_a, bat.max_charge_current_a)
    slopes = np.diff(voc_t) / np.diff(bp)
    for _ in range(passes):
        # steepest Voc slope on each step's SoC range (between the bands of k and k + 1)
        a = np.minimum(s_lo, np.append(s_lo[1:], lo))
        b = np.maximum(s_hi, np.append(s_hi[1:], hi))
        over = (bp[:-1][None, :] < b[:, None]) & (bp[1:][None, :] > a[:, None])
        lip = np.max(np.where(over, slopes[None, :], 0.0), axis=1)
        weight = lip * st.dt  # delta = (1 / 2Q) sum_j weight_j (I_j^2 dt_j)
        cap = i_max**2 * st.dt
        order = np.argsort(-weight)
        room = np.clip(budget - np.concatenate(([0.0], np.cumsum(cap[order])[:-1])), 0.0, None)
        delta = float(np.sum(weight[order] * np.minimum(cap[order], room))) / (2.0 * q)
        # s_k >= Phi^-1(z_up): the largest grid SoC with Phi >= z_up (outward rounding)
        i_lo = np.searchsorted(-phi, -z_up, side="right") - 1
        new_lo = np.where(i_lo >= 0, grid[np.clip(i_lo, 0, grid.size - 1)], lo)
        # s_k <= Phi^-1(z_lo - delta): the smallest grid SoC with Phi <= z_lo - delta
        i_hi = np.searchsorted(-phi, -(z_lo - delta), side="left")
        new_hi = np.where(i_hi < grid.size, grid[np.clip(i_hi, 0, grid.size - 1)], hi)
        new_lo[0] = new_hi[0] = s0
        s_lo, s_hi = np.maximum(s_lo, new_lo), np.minimum(s_hi, new_hi)
        s_hi = np.maximum(s_hi, s_lo)  # empty only if no trajectory has J <= the upper bound
    return s_lo, s_hi


def converter_curvature(x, p_bp, eta):
    """(up, down, slope): for each interval [x_i, x_i+1] of sorted SC-side powers x [W] with
    the converter map's kinks among them, upper bounds on max(g'', 0) and max(-g'', 0) [1/W]
    and on g' [-] of the bus-power map g over the interval. On a segment where
    eta = b + s |P_cv|: discharging g = b x / (1 - s x), g' = b / (1 - s x)^2,
    g'' = 2 b s / (1 - s x)^3; charging g' = 1 / sqrt(b^2 - 4 s x), g'' = 2 s / (b^2 - 4 s x)^1.5;
    beyond the last breakpoint g is linear. g' and |g''| are monotone on a segment, so the
    larger of their two end values bounds them: exact, not sampled."""
    x = np.asarray(x, dtype=float)
    p_bp, eta = np.asarray(p_bp, dtype=float), np.asarray(eta, dtype=float)
    slopes = np.diff(eta) / np.diff(p_bp)
    icpt = eta[:-1] - slopes * p_bp[:-1]
    mid = 0.5 * (x[1:] + x[:-1])
    dis = mid >= 0.0
    # the segment of each interval, from its midpoint (the kinks are samples: no interval
    # straddles one); index p_bp.size - 1 = beyond the last breakpoint (linear, g'' = 0)
    seg = np.where(
        dis,
        np.searchsorted(p_bp[1:] / eta[1:], mid, side="left"),
        np.searchsorted(p_bp[1:] * eta[1:], -mid, side="left"),
    )
    inside = seg < slopes.size
    sg = np.where(inside, slopes[np.minimum(seg, slopes.size - 1)], 0.0)
    bg = np.where(inside, icpt[np.minimum(seg, slopes.size - 1)], eta[-1])
    g1 = np.zeros(mid.size)
    g2 = np.zeros((2, mid.size))
    for e, end in enumerate((x[:-1], x[1:])):
        with np.errstate(divide="ignore", invalid="ignore"):
            dsc = np.maximum(bg * bg - 4.0 * sg * end, 1e-300)
            d1 = np.where(dis, bg / (1.0 - sg * end) ** 2, 1.0 / np.sqrt(dsc))
            d2 = np.where(dis, 2.0 * bg * sg / (1.0 - sg * end) ** 3, 2.0 * sg / dsc**1.5)
        g1 = np.maximum(g1, d1)
        g2[e] = np.where(sg != 0.0, d2, 0.0)
    return (np.maximum(g2.max(axis=0), 0.0), np.maximum(-g2.min(axis=0), 0.0), g1)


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
    # how far F can lie below its chord on each sample interval
    need = np.zeros(n - 1)
    for v in range(n - 1):
        if ps[v] <= floor:  # on the floor for the whole interval: F is constant there
            continue
        # every sample interval the pair spans (one, unless rounding dropped a sample)
        j0 = min(max(np.searchsorted(x, xs[v], side="right") - 1, 0), m - 2)
        j1 = min(max(np.searchsorted(x, xs[v + 1], side="left") - 1, j0), m - 2)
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
            found = False
            hc = 0.0
            for v in range(i, j + 1):  # the hull's value at x* (on one of segments i..j)
                x0, x1 = xs[hull[v]], xs[hull[v + 1]]
                if x0 <= xc <= x1:
                    hc = fs[hull[v]] + (fs[hull[v + 1]] - fs[hull[v]]) * (xc - x0) / (x1 - x0)
                    found = True
                    break
            if not found:
                break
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
    for q in range(start, k):
        a, b0 = out_a[q], out_b[q]
        margin = 0.0
        for v in range(n - 1):
            if need[v] > 0.0:
                gap = min(fs[v] - (a * xs[v] + b0), fs[v + 1] - (a * xs[v + 1] + b0))
                flat = max(a * xs[v], a * xs[v + 1]) + b0 - fs[v + 1]
                short = min(need[v] - gap, flat)
                if short > margin:
                    margin = short
        out_b[q] = b0 - margin - ENVELOPE_OFFSET_W
    return k


def joint_envelope(problem, samples: int = 1601, eps_w: float = 20.0,
                   upper_bound_J: float = np.inf, coordinate: str = "sc"):  # fmt: skip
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
    SC, whose loss the relaxation pays at the mean power of a stage (2b')."""
    if coordinate not in ("sc", "internal"):
        raise ValueError(
            f"joint_envelope: coordinate must be 'sc' or 'internal', not {coordinate!r}"
        )
    key = ("joint_envelope", samples, eps_w, float(upper_bound_J), coordinate)
    if key in problem.cache:
        return problem.cache[key]
    bat, st = problem.battery, problem.stages
    conv = problem.powertrain.converter
    p_bp, eta, rated = conv.kernel_args()
    lo = converter_sc_power(-rated, p_bp, eta)
    hi = converter_sc_power(rated, p_bp, eta)
    s_lo, s_hi = soc_band(problem, upper_bound_J)  # cached per problem and upper bound
    kappas = np.array([battery_kappa(bat, a, b)[0] for a, b in zip(s_lo, s_hi)])
    socs = np.unique(np.concatenate((np.linspace(bat.soc_min, bat.soc_max, 201),
                                     bat.soc_breakpoints)))  # fmt: skip
    socs = socs[(socs >= bat.soc_min) & (socs <= bat.soc_max)]
    # the least battery power the plant allows anywhere in the window (charge limit)
    floor = float(np.min(-bat.max_charge_current_a * bat.ocv(socs)
                         - bat.resistance(socs) * bat.max_charge_current_a**2))  # fmt: skip
    # and the most it can deliver on the stage's band (current limit or the root's end)
    pb_max = np.array([battery_power_max(bat, a, b) for a, b in zip(s_lo, s_hi)])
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
    per = x.size + 2
    out_a = np.empty(st.n * per)
    out_b = np.empty(st.n * per)
    rows = np.empty(st.n * per, dtype=np.int64)
    k = 0
    for s_ in range(st.n):
        # F's kink where the battery reaches its floor, x = P_sc(P_D - floor), and the end of
        # what the battery can deliver on the band: min(its power limit, its root 1 / 4 kappa)
        p_cut = min(pb_max[s_], 0.25 / kappas[s_])
        extra_p = np.array([p_cut, floor])
        extra_x = np.array([converter_sc_power(min(max(st.P_D[s_] - p, -rated), rated), p_bp,
                                               eta) for p in extra_p])  # fmt: skip
        keep = (extra_x > lo) & (extra_x < hi)
        if to_coord is not None:
            extra_x = to_coord(extra_x)
        order = np.argsort(extra_x[keep])
        k1 = _stage_envelope(x, g, g2_down, g1, st.P_D[s_], extra_x[keep][order],
                             extra_p[keep][order], floor, p_cut, kappas[s_], eps_w, out_a,
                             out_b, k)  # fmt: skip
        rows[k:k1] = s_
        k = k1
    out = (rows[:k], out_a[:k], out_b[:k])
    problem.cache[key] = out
    return out


# ----------------------------------------------------------------------------------------------
# The program
# ----------------------------------------------------------------------------------------------
class Relaxation:
    """The relaxation of stages ``k0 .. k0 + n - 1`` as a cvxpy problem. With ``parametric`` the
    demand, brake capacity, stage durations, initial and terminal SC energy are cvxpy
    Parameters (DPP), so the problem compiles once and is re-solved with new values (mpc)."""

    def __init__(self, problem, n: int, *, parametric: bool = False, terminal: str | None = None,
                 joint: bool = False, upper_bound_J: float = np.inf):  # fmt: skip
        import cvxpy as cp

        self.problem = problem
        self.n = n
        sc = problem.supercapacitor
        bat = problem.battery
        conv = problem.powertrain.converter
        self.majorant = converter_majorant(conv)
        pieces, psc_lo, psc_hi, _, _ = self.majorant
        self.kappa, self.voc_max = battery_kappa(bat, bat.soc_min, bat.soc_max)
        terminal = problem.terminal_sc if terminal is None else terminal

        def value(name, shape, val=None, nonneg=False):
            if parametric:
                return cp.Parameter(shape, name=name, nonneg=nonneg)
            return val

        # data (scaled)
        self.P_D = value("P_D", n, nonneg=False)
        self.cap = value("brake_cap", n, nonneg=True)
        self.h = value("dt_scaled", n, nonneg=True)  # dt P0 / E0
        self.e_init = value("e0", (), nonneg=True)
        self.e_term = value("e_term", (), nonneg=True)
        self.parametric = parametric
        if not parametric:
            st = problem.stages
            self.P_D = st.P_D[:n] / P0
            self.cap = st.brake_cap[:n] / P0
            self.h = st.dt[:n] * P0 / E0
            self.e_init = problem.e_sc_initial / E0
            self.e_term = terminal_energy(problem) / E0

        # variables (scaled)
        self.p_int = cp.Variable(n, name="P_int")
        self.p_sc = cp.Variable(n, name="P_sc")
        self.p_cv = cp.Variable(n, name="P_cv")
        self.brake = cp.Variable(n, name="P_brake", nonneg=True)
        self.q = cp.Variable(n, name="P_chem")
        self.e = cp.Variable(n + 1, name="E_sc")
        e_min, e_max = sc.energy_min_j / E0, sc.energy_upper_j / E0
        rc = sc.esr_ohm * sc.capacitance_f
        k_sc = 2.0 * E0 / (rc * P0)  # P_int^2 <= E (P_int - P_sc) k_sc
        k_i = 2.0 * sc.max_current_a**2 * E0 / (sc.capacitance_f * P0**2)  # P_int^2 <= k_i E
        # the battery power as a variable, so that the Parameter 1 / (kappa P0) multiplies
        # no Parameter (P_D) in the battery cone: the program stays DPP
        p_b = cp.Variable(n, name="P_B")
        ek = self.e[:-1]
        z = k_sc * (self.p_int - self.p_sc)
        # 1 / (kappa P0): a Parameter for mpc, which takes kappa at the measured SoC
        self.inv_kp = value("inv_kappa_P0", (), nonneg=True)
        if not parametric:
            self.inv_kp = 1.0 / (self.kappa * P0)
        w = self.inv_kp * (self.q - p_b)
        self.balance = self.e[1:] == ek - cp.multiply(self.h, self.p_int)  # SC energy balance
        cons = [
            p_b == self.P_D - self.p_cv + self.brake,
            self.balance,
            self.e[0] == self.e_init,
            # the window at stages 1 .. n-1 (e[0] is fixed; at the end the terminal condition
            # and the window's bottom: dropping E_N <= E_max relaxes, and keeps an interior)
            self.e[1:] >= e_min,
            self.e[1:n] <= e_max,
            # SC: P_int^2 <= E z  (rotated cone, one per stage, vectorised)
            cp.SOC(ek + z, cp.vstack([2.0 * self.p_int, ek - z]), axis=0),
            # SC current limit: P_int^2 <= k_i E
            cp.SOC(ek + k_i, cp.vstack([2.0 * self.p_int, ek - k_i]), axis=0),
            self.p_int <= ek * (E0 / (rc * P0)),
            # converter: P_cv <= g_hat(P_sc), SC-side range, rating
            self.p_sc >= psc_lo / P0,
            self.p_sc <= psc_hi / P0,
            cp.abs(self.p_cv) <= conv.rated_power_w / P0,
            self.brake <= self.cap,
        ]
        self.joint = bool(joint) and not parametric
        # the largest Voc over each stage's SoC band (2c) in the default program, else the
        # window's: P_chem = Voc I_B with -I_charge <= I_B <= I_discharge
        voc_k = np.full(n, self.voc_max)
        if self.joint:
            s_lo, s_hi = soc_band(problem, upper_bound_J)  # cached per problem and upper bound
            voc_k = np.array([battery_kappa(bat, a, b)[1] for a, b in zip(s_lo, s_hi)])[:n]
        cons += [
            self.q >= -voc_k * bat.max_charge_current_a / P0,
            self.q <= voc_k * bat.max_discharge_current_a / P0,
        ]
        self.energy_aware = False
        lines = None if parametric else battery_energy_majorant(bat, problem.soc_batt_initial)
        if lines is None:
            # battery: P_B <= P_chem - kappa P_chem^2, i.e. P_chem^2 <= w * 1
            cons.append(cp.SOC(w + 1.0, cp.vstack([2.0 * self.q, w - 1.0]), axis=0))
        else:  # (implies the window-wide kappa: M(z) <= 1 / kappa)
            # the battery's loss through the chemical energy drawn so far (see
            # battery_energy_majorant): P_chem^2 <= (P_chem - P_B) t, t <= lines(z) / P0
            a_z, b_z, z_min = lines
            t0 = float(np.max(b_z)) / P0  # the scale of Voc^2 / R in P0: keeps the cone balanced
            self.z = cp.Variable(n + 1, name="W_chem")  # MJ drawn since the start
            t = cp.Variable(n, name="Voc2_over_R_scaled", nonneg=True)  # (Voc^2 / R) / (P0 t0)
            y = t0 * (self.q - p_b)
            cons += [
                self.z[0] == 0.0,
                self.z[1:] == self.z[:-1] + cp.multiply(self.h, self.q),
                self.z >= z_min / E0,
                cp.SOC(y + t, cp.vstack([2.0 * self.q, y - t]), axis=0),
            ]
            for a_m, b_m in zip(a_z, b_z):
                cons.append(t <= (a_m * E0 * self.z[:-1] + b_m) / (P0 * t0))
            self.energy_aware = True
        for kind, a_m, c_m in pieces:  # P_cv <= each piece of g_hat (scaled by P0)
            if kind == "line":
                cons.append(self.p_cv <= a_m * self.p_sc + c_m / P0)
                continue
            # the concave pieces through their inverses, which are convex and well scaled:
            # P_cv <= b x / (1 + sigma x)  <=>  P_cv / (b - sigma P_cv) <= x, written as
            # P_cv / b + (sigma / b) u <= x with u >= P_cv^2 / (b - sigma P_cv) (a rotated
            # cone); P_cv <= (sqrt(b^2 + 4 sigma x) - b) / (2 sigma)  <=>  sigma P_cv^2 + b P_cv
            # <= x. Both maps are increasing on the converter's range.
            sig = c_m * P0
            if kind == "dis":
                u = cp.Variable(n, name="P_cv_dis_aux")
                zz = a_m - sig * self.p_cv
                cons += [
                    cp.SOC(u + zz, cp.vstack([2.0 * self.p_cv, u - zz]), axis=0),
                    self.p_cv / a_m + (sig / a_m) * u <= self.p_sc,
                ]
            else:
                cons.append(sig * cp.square(self.p_cv) + a_m * self.p_cv <= self.p_sc)
        if terminal in ("sustain", "full"):
            cons.append(self.e[n] >= self.e_term)
        self.terminal = terminal
        obj = self.h @ self.q  # chemical energy [MJ]
        c_i = problem.current_weight
        if self.joint:  # P_chem >= the per-stage convexified battery-through-converter cost
            rows, a_j, b_j = joint_envelope(problem, upper_bound_J=upper_bound_J)
            keep = rows < n
            rows, a_j, b_j = rows[keep], a_j[keep], b_j[keep]
            cons.append(self.q[rows] >= cp.multiply(a_j, self.p_sc[rows]) + b_j / P0)
            # the same in the SC internal power, the SC's loss at its largest energy (2b')
            rows, a_j, b_j = joint_envelope(problem, eps_w=INTERNAL_EPS_W,
                                            upper_bound_J=upper_bound_J,
                                            coordinate="internal")  # fmt: skip
            keep = rows < n
            rows, a_j, b_j = rows[keep], a_j[keep], b_j[keep]
            cons.append(self.q[rows] >= cp.multiply(a_j, self.p_int[rows]) + b_j / P0)
        if c_i > 0:  # c_I I^2 = c_I (P_chem / Voc)^2 >= c_I (P_chem / Voc_max,k)^2
            obj = obj + cp.sum(cp.multiply(c_i * P0 / voc_k**2 * self.h, cp.square(self.q)))
        self.cp_problem = cp.Problem(cp.Minimize(obj), cons)

    def set_data(self, p_d, brake_cap, dt, e0, e_term, kappa):
        """Values of the parameters (parametric programs): demand, brake capacity and duration
        of the horizon's stages (arrays of length n; pad with dt = 0 beyond the route's end),
        initial and terminal SC energy [J], kappa [1/W]."""
        self.P_D.value = np.asarray(p_d, dtype=float) / P0
        self.cap.value = np.asarray(brake_cap, dtype=float) / P0
        self.h.value = np.asarray(dt, dtype=float) * P0 / E0
        self.e_init.value = max(e0 / E0, 0.0)
        self.e_term.value = max(e_term / E0, 0.0)
        self.inv_kp.value = 1.0 / (kappa * P0)

    def solve(self, solver: str = "CLARABEL", **settings):
        t0 = time.perf_counter()
        self.solver_name = solver
        try:
            self.cp_problem.solve(solver=solver, **settings)
        except Exception as exc:  # cvxpy.SolverError and solver-specific failures
            raise SolverError(f"convex: solver {solver} failed: {exc}") from None
        status = self.cp_problem.status
        if status in ("infeasible", "infeasible_inaccurate"):
            raise InfeasibleProblemError(
                f"convex: solver {solver} reports the relaxation {status}; since every plant "
                f"trajectory is feasible for it, the problem '{self.problem.name}' itself has no "
                "feasible trajectory (check the terminal condition, the windows and the limits)"
            )
        if status not in ("optimal", "optimal_inaccurate"):
            raise SolverError(f"convex: solver {solver} returned status '{status}'")
        return status, time.perf_counter() - t0

    def slack(self):
        """Largest slack [W] of each relaxed relation at the solution: how far the relaxed
        system wastes power compared with the plant's equalities."""
        conv = self.problem.powertrain.converter
        sc = self.problem.supercapacitor
        p_int, p_sc, p_cv = (v.value * P0 for v in (self.p_int, self.p_sc, self.p_cv))
        e = self.e.value[:-1] * E0
        q = self.q.value * P0
        p_b = (np.asarray(self.P_D.value if self.parametric else self.P_D)
               - self.p_cv.value + self.brake.value) * P0  # fmt: skip
        sc_slack = (
            p_int - sc.esr_ohm * sc.capacitance_f * p_int**2 / (2.0 * np.maximum(e, 1.0)) - p_sc
        )
        p_bp, eta, _ = conv.kernel_args()
        g = np.array([converter_bus_power(x, p_bp, eta) for x in p_sc])
        cv_slack = g - p_cv
        bat_slack = q - self.kappa * q**2 - p_b
        return {
            "sc_W": float(np.max(sc_slack)),
            "converter_W": float(np.max(cv_slack)),
            "battery_W": float(np.max(bat_slack)),
            "converter_J": float(
                np.sum(np.maximum(cv_slack, 0) * self.problem.stages.dt[: self.n])
            ),
        }


def terminal_energy(problem) -> float:
    """The terminal condition's least final SC energy [J], less the plant's own tolerance
    (Result.terminal_ok accepts 1e-6 E_max below it)."""
    return problem.e_sc_terminal_min - 1e-6 * problem.supercapacitor.energy_max_j


def lower_bound(problem, solver: str = "CLARABEL", joint: bool = True) -> float:
    """The relaxation's certified lower bound [J] on the objective of every feasible policy
    (cached per problem); ``joint`` adds the per-stage joint envelope of battery and converter
    on the SoC band of the trajectories no worse than the plain relaxation's simulated plan
    (tighter, slower: joint_envelope, soc_band, plan_upper_bound)."""
    key = ("convex_lower_bound", solver, bool(joint))
    if key not in problem.cache:
        j_ub = plan_upper_bound(problem, solver) if joint else np.inf
        relax = Relaxation(problem, problem.n, joint=joint, upper_bound_J=j_ub)
        try:
            relax.solve(solver)
        except SolverError as exc:
            if not joint:
                raise
            # the relaxation alone solved in the first pass: a weaker bound, still certified
            warnings.warn(f"convex: the program with the joint envelope failed ({exc}); the "
                          "bound is the relaxation's alone", RuntimeWarning, stacklevel=2)  # fmt: skip
            problem.cache[key] = lower_bound(problem, solver, joint=False)
            problem.cache[("convex_bound_status", solver, True)] = (
                "fallback (the relaxation alone): "
                + problem.cache[("convex_bound_status", solver, False)])  # fmt: skip
            return problem.cache[key]
        problem.cache[key] = _bound(relax)
        problem.cache[("convex_bound_status", solver, bool(joint))] = relax.cp_problem.status
        _remember_dual(problem, relax)
    return problem.cache[key]


def bound_status(problem, solver: str = "CLARABEL", joint: bool = True) -> str | None:
    """The solver's status of the program whose optimum gave ``lower_bound`` ("optimal",
    "optimal_inaccurate", or "fallback ..." where the joint program failed); None before the
    bound was computed for this problem."""
    return problem.cache.get(("convex_bound_status", solver, bool(joint)))


def plan_upper_bound(problem, solver: str = "CLARABEL") -> float:
    """The simulated objective [J] of the plan of the relaxation without the joint envelope:
    a feasible plant trajectory, so the optimum is no larger (np.inf when the plan is not
    feasible). soc_band restricts the joint envelope to trajectories no worse than it."""
    res = relaxation_plan(problem, solver)
    return res.objective_J if res.feasible else np.inf


def relaxation_plan(problem, solver: str = "CLARABEL"):
    """The Result of the relaxation alone's plan (its SC energy tracked) in the plant: the
    first pass of the default bound, and the nominal SoC dp falls back to. Cached per problem;
    also caches that relaxation's bound and dual. Raises InfeasibleProblemError where the
    relaxation proves the problem infeasible."""
    key = ("convex_relaxation_plan", solver)
    if key not in problem.cache:
        from ..simulate import simulate

        relax = Relaxation(problem, problem.n, joint=False)
        relax.solve(solver)
        problem.cache.setdefault(("convex_lower_bound", solver, False), _bound(relax))
        problem.cache.setdefault(("convex_bound_status", solver, False), relax.cp_problem.status)
        _remember_dual(problem, relax)
        problem.cache[key] = simulate(problem, _tracking_plan(problem, relax), method="convex")
    return problem.cache[key]


def _tracking_plan(problem, relax):
    return EnergyTrackingPolicy(
        relax.e.value * E0, problem.e_sc_terminal_min + 1e-9 * problem.supercapacitor.energy_max_j
    )


def _remember_dual(problem, relax) -> None:
    """Keep the mean |multiplier| of the SC energy balance (J/J) of the relaxation ALONE
    (the same value whichever call solved it first; ecms's first guess, sc_dual)."""
    dual = relax.balance.dual_value
    if not relax.joint and dual is not None and np.all(np.isfinite(dual)):
        problem.cache["convex_sc_dual"] = float(np.mean(np.abs(dual)))
        problem.cache["convex_sc_dual_stages"] = np.abs(np.asarray(dual, dtype=float))


def sc_dual(problem, solver: str = "CLARABEL") -> float | None:
    """The relaxation alone's mean |multiplier| of the SC energy balance (J/J), solved here
    if no call has solved it for this problem yet (None where the solver gives no finite
    dual). A function of the problem only: a caller's result never depends on call order."""
    if "convex_sc_dual" not in problem.cache:
        relaxation_plan(problem, solver)  # solves the relaxation alone once and keeps its dual
        problem.cache.setdefault("convex_sc_dual", None)
    return problem.cache["convex_sc_dual"]


def sc_dual_profile(problem, solver: str = "CLARABEL") -> np.ndarray | None:
    """The relaxation alone's |multiplier| of the SC energy balance per stage (J/J), divided by
    its mean: the shape of the value of SC energy along the route, with the jumps where the
    SC's window or the terminal condition binds (ecms's costate="relaxation"). None where
    the solver gives no finite dual or a degenerate one (all zero). Same caching as sc_dual."""
    mean = sc_dual(problem, solver)
    dual = problem.cache.get("convex_sc_dual_stages")
    if mean is None or dual is None or not mean > 0:
        return None
    # a stage whose multiplier is (numerically) zero keeps a small positive factor, so that the
    # Hamiltonian still prices SC energy there
    return np.maximum(dual, 1e-6 * mean) / mean


def _bound(relax) -> float:
    """The solver's primal optimum less its gap tolerance: 1e-8 relative (Clarabel's full
    accuracy), 1e-4 relative when it reports only reduced accuracy (optimal_inaccurate) or
    when another solver, whose tolerances may be looser, solved it."""
    value = float(relax.cp_problem.value) * E0
    full = relax.cp_problem.status == "optimal" and getattr(relax, "solver_name", "") == "CLARABEL"
    tol = GAP_RTOL if full else INACCURATE_RTOL
    return value - tol * abs(value) - tol * E0


class EnergyTrackingPolicy(KernelPolicy):
    """Runs a planned SC energy trajectory in the plant: at every stage the bus-side request
    whose SC internal power brings the measured energy to the plan's next value (the exact
    inverse of the converter and ESR), moved into the stage's battery and SC limits. An
    open-loop P_cv would let rounding and the relaxation's slack drift the SC energy away
    from the plan; tracking the energy keeps the plan's terminal condition."""

    def __init__(self, e_plan, e_final_min):
        super().__init__()
        self.e_plan = np.array(e_plan, dtype=float)
        self.e_plan[-1] = max(self.e_plan[-1], e_final_min)

    def reset(self, problem) -> None:
        st = problem.stages
        self._kernel = _track
        self._args = (self.e_plan, st.P_D, st.dt, problem.plant)
        self.warm_up(problem)


@njit(cache=True)
def _track(k, soc, e, e_plan, p_d, dt, plant):
    return internal_power_request((e - e_plan[k + 1]) / dt[k], p_d[k], soc, e, dt[k], plant)


def build(problem, *, solver, joint_envelope):
    import cvxpy as cp

    if solver not in cp.installed_solvers():
        raise InvalidParameterError(
            f"convex: solver {solver!r} is not installed; installed: "
            f"{', '.join(cp.installed_solvers())}"
        )
    t0 = time.perf_counter()
    j_ub = plan_upper_bound(problem, solver) if joint_envelope else np.inf
    t_ub = time.perf_counter() - t0
    relax = Relaxation(problem, problem.n, joint=joint_envelope, upper_bound_J=j_ub)
    t_build = time.perf_counter() - t0 - t_ub
    status, t_solve = relax.solve(solver)
    bound = _bound(relax)
    problem.cache[("convex_lower_bound", solver, bool(joint_envelope))] = bound
    problem.cache[("convex_bound_status", solver, bool(joint_envelope))] = status
    _remember_dual(problem, relax)
    plan = _tracking_plan(problem, relax)
    plan.predicted_objective_J = bound
    band_width = None
    if joint_envelope:
        s_lo, s_hi = soc_band(problem, j_ub)
        band_width = float(np.max(s_hi - s_lo))
    plan.info = {
        "solver": solver, "status": status, "build_s": t_build, "solve_s": t_solve,
        "first_pass_s": t_ub, "upper_bound_J": j_ub, "soc_band_width_max": band_width,
        "solver_s": relax.cp_problem.solver_stats.solve_time,
        "iterations": relax.cp_problem.solver_stats.num_iters,
        "slack": relax.slack(), "kappa_per_W": relax.kappa, "voc_max_V": relax.voc_max,
        "converter_pieces": len(relax.majorant[0]), "converter_margin_W": relax.majorant[3],
        "converter_deficit_W": relax.majorant[4], "P_cv_plan_W": relax.p_cv.value * P0,
    }  # fmt: skip
    plan.lower_bound_J = bound
    return plan


register(
    "convex",
    build,
    knows="route",
    description="full-horizon convex relaxation (cvxpy): a certified lower bound and its plan",
    options={
        "solver": ("CLARABEL", "cvxpy solver for the cone program (CLARABEL, ECOS, SCS, ...)"),
        "joint_envelope": (
            True,
            "add the per-stage convex envelope of the battery's cost through the converter on "
            "each stage's battery SoC band (a tighter bound after a first pass, about 4x the "
            "time; False: the relaxation alone)",
        ),
    },
    formulation="convex.md",
)
