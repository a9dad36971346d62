"""A certified lower bound by dynamic programming over cells of SC energy, which sees what a
convex program cannot: the per-stage nonconvexity of the converter at light load
(formulations/grid_bound.md).

The SC energy window is cut into cells. For a stage and a pair of cells (the SC energy at the
stage's start in one, at its end in the other) the cost of the stage is bounded below over
every plant decision that makes that move, exactly up to rounding: the SC internal power lies
in an interval fixed by the two cells, the terminal power follows at the cell's highest
voltage (the least SC loss), and the battery's chemical power as a function of the SC terminal
power is bounded below by its samples less what it can dip between two of them
(envelope._stage_samples, the same rigorous chord bounds as the joint envelope, but not
convexified). A DP over the cells then bounds the whole trip below: every plant trajectory
passes through one cell a stage, and pays at least the pair's bound at every stage.

A cell pair leaves the SC energy's move within the pair free, a first-order slack per stage
that the DP would add up along the route. The costs are therefore shifted by a potential
phi_k(E) (any function: sum_k [c_k + phi_k+1(E_k+1) - phi_k(E_k)] = J + phi_N(E_N) -
phi_0(E_0), so the bound holds for every phi), linear on each cell: the first pass takes
-|lambda_k| E with lambda_k the default bound program's multiplier of the SC energy balance
(the marginal value of SC energy), so that what a move within a cell pair changes in the
stage's cost is paid back by the potential to first order; each further pass takes the value
function the previous pass estimates (the mean of its backward values and its forward ones,
negated). Every pass gives a bound; the largest is returned.

The cells of each stage are grouped into zones, each with the battery's SoC band of the
trajectories whose SC energy lies in it (band.cell_soc_band), and the last stage's cells start
at the terminal target. A refinement round (``refine``) bounds every trajectory through each
cell by a forward and a backward pass, keeps the cells some trajectory as good as a known one
(upper_bound_J) can pass through, and cuts what is kept at each stage into new cells: the
optimum's trajectory passes only there, so the DP over them still bounds the optimum.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ...errors import EmsoptError
from ...physics import _sc_voltage, _source_current, _terminal_power
from .band import battery_kappa, cell_soc_band, terminal_energy
from .envelope import _stage_samples, stage_arguments

#: SC energy grid points (cells = points - 1)
GRID_BOUND_POINTS = 401
#: samples of the SC terminal power per stage (the converter's kinks added)
GRID_BOUND_SAMPLES = 201
#: passes (each further one with the previous pass's estimate of the value function)
GRID_BOUND_PASSES = 1
#: zones of cells per stage, each with the battery's SoC band given its SC energy range
#: (cell_soc_band), at most as many as keep stages x zones x samples <= GRID_BOUND_ZONE_SAMPLES
GRID_BOUND_ZONES = 16
GRID_BOUND_ZONE_SAMPLES = 4_000_000
#: C-rates of the wear's cost minorant (with a wear weight; the fitted C-rates added)
GRID_BOUND_WEAR_SAMPLES = 401
#: points="auto": the most pairs of cells the bound may visit (its time grows with them: 1.5 to
#: 2.5 s a family problem on this machine, BENCHMARKS.md), and the range of points it picks from
GRID_BOUND_AUTO_PAIRS = 6e7
GRID_BOUND_AUTO_RANGE = (401, 12801)
#: the largest stages x cells the bound builds (three float arrays of that size)
GRID_BOUND_MAX_CELLS = 20_000_000
#: refinement rounds of the family's bound (sweep.problem_bound)
GRID_BOUND_REFINE = 1
#: the grid bound's recipe: part of a family cell's identity, so that a table is not resumed
#: across a change of it (2: zones of the SoC band, the terminal band, the refinement; 3: the
#: wear's knots where its rate is convex, the SoC band's loss budget less the least wear)
GRID_BOUND_REVISION = 3
#: refine rounds run while the bound is more than this far below the upper bound (relative)
GRID_BOUND_REFINE_GAP = 2e-4
#: every stage's bound is lowered by this much power [W] times its duration (rounding)
GRID_BOUND_MARGIN_W = 1e-3


@njit(cache=True)
def _internal(x, v, r):
    """SC internal power [W] for terminal power x [W] at voltage v [V]: V I_sc (physics)."""
    return v * _source_current(x, v, r)


@njit(cache=True)
def _terminal(xi, v, r):
    """SC terminal power [W] for internal power xi [W] at voltage v [V] (physics)."""
    return _terminal_power(xi / v, v, r)


@njit(cache=True)
def _g_hat(q, c_i, v2):
    """(G(q), G'(q)): the least stage cost per second [W] of chemical power at least q, with
    G(q) = q + c_I q^2 / Voc_max^2 on q >= q* = -Voc_max^2 / (2 c_I) and G(q*) below (G is
    then convex and nondecreasing)."""
    if c_i <= 0.0:
        return q, 1.0
    q_star = -v2 / (2.0 * c_i)
    if q <= q_star:
        return q_star + c_i * q_star * q_star / v2, 0.0
    return q + c_i * q * q / v2, 1.0 + 2.0 * c_i * q / v2


@njit(cache=True)
def _tangent_values(xi, x, v, r, f0, slope, c_i, v2, dt, sigma):
    """(h, h') at SC internal power xi [W] of h = G(l(term(xi))) dt + sigma xi on a piece where
    the chemical power is at least l(x) = f0 + slope x (x the terminal power)."""
    g, g1 = _g_hat(f0 + slope * x, c_i, v2)
    return g * dt + sigma * xi, g1 * slope * (1.0 - 2.0 * r * xi / (v * v)) * dt + sigma


@njit(cache=True)
def _tangent_floor(ia, ha, da, ib, hb, db):
    """A lower bound on min over [ia, ib] of a convex function with values ha, hb and slopes da,
    db at the ends: an end where the function rises away from the interval, else where the two
    end tangents cross (the function lies above both)."""
    if da >= 0.0 or ib <= ia:
        return ha
    if db <= 0.0:
        return hb
    xc = (hb - ha + da * ia - db * ib) / (da - db)
    return min(ha + da * (xc - ia), ha, hb)


@njit(cache=True)
def _piece_at(xs, n, x):
    """The sample interval w (0 .. n - 2) with xs[w] <= x, the last such (x >= xs[0])."""
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@njit(cache=True)
def _piece_line(xs, fs, need, w):
    """(f0, slope): the line f0 + slope x below F on sample interval w, its chord less need_w,
    or F's right end value where need_w is infinite (F never rises with x)."""
    if need[w] == np.inf:
        return fs[w + 1], 0.0
    slope = (fs[w + 1] - fs[w]) / (xs[w + 1] - xs[w])
    return fs[w] - slope * xs[w] - need[w], slope


@njit(cache=True)
def _wear_piece_min(ia, ib, pa, pb, v, r, f0, slope, qg, lg, dt, sigma):
    """A lower bound on min over xi in [ia, ib] (terminal power pa .. pb) of
    L(f0 + slope term(xi)) dt + sigma xi with L the stage's piecewise-linear, nondecreasing
    minorant of the cost per second as a function of the chemical power (qg, lg: its
    breakpoints and values; constant below the first, the last piece extended above): the
    interval is cut where the chemical power crosses a breakpoint, and on each part L is
    linear with a slope >= 0, so the function is convex there (tangents, as _interval_min)."""
    nq = qg.size
    if slope == 0.0 or pb <= pa:
        q = f0 + slope * pa
        return _linear_cost(q, qg, lg) * dt + min(sigma * ia, sigma * ib)
    best = np.inf
    q_hi = f0 + slope * pa  # the chemical power falls as the terminal power rises
    q_lo = f0 + slope * pb
    if q_hi <= qg[0]:  # below the first breakpoint: L is constant
        return lg[0] * dt + min(sigma * ia, sigma * ib)
    m = _piece_at(qg, nq, max(q_hi, qg[0]))
    while True:
        lo_q = qg[m] if m > 0 else -np.inf
        # the part of [pa, pb] where the chemical power lies in piece m
        xa_m = pa if q_hi <= qg[m + 1] or m == nq - 2 else (qg[m + 1] - f0) / slope
        xb_m = pb if q_lo >= lo_q else (lo_q - f0) / slope
        xa_m, xb_m = max(xa_m, pa), min(xb_m, pb)
        if xb_m >= xa_m:
            ja = ia if xa_m == pa else _internal(xa_m, v, r)
            jb = ib if xb_m == pb else _internal(xb_m, v, r)
            bq = (lg[m + 1] - lg[m]) / (qg[m + 1] - qg[m])
            aq = lg[m] - bq * qg[m]
            ha = (aq + bq * (f0 + slope * xa_m)) * dt + sigma * ja
            hb = (aq + bq * (f0 + slope * xb_m)) * dt + sigma * jb
            da = bq * slope * (1.0 - 2.0 * r * ja / (v * v)) * dt + sigma
            db = bq * slope * (1.0 - 2.0 * r * jb / (v * v)) * dt + sigma
            val = _tangent_floor(ja, ha, da, jb, hb, db)
            if val < best:
                best = val
        if m == 0 or q_lo >= qg[m]:
            break
        m -= 1
    if q_lo < qg[0]:  # the part below the first breakpoint: L constant there
        xq = (qg[0] - f0) / slope
        if xq < pb:
            jq = _internal(max(xq, pa), v, r)
            best = min(best, lg[0] * dt + min(sigma * jq, sigma * ib))
    return best


@njit(cache=True)
def _linear_cost(q, qg, lg):
    """L(q) of _wear_piece_min (constant below qg[0], the last piece extended above)."""
    nq = qg.size
    if q <= qg[0]:
        return lg[0]
    m = _piece_at(qg, nq, q)
    return lg[m] + (lg[m + 1] - lg[m]) / (qg[m + 1] - qg[m]) * (q - qg[m])


@njit(cache=True)
def _interval_min(a, b, xa, xb, v, r, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg):
    """A lower bound on min over SC internal power xi in [a, b] (terminal power xa .. xb) of
    G(F(term(xi))) dt + sigma xi, piece by piece of the samples: on a piece F >= its chord less
    need_v (or F >= its right end where need_v is infinite), G of that is convex and
    nonincreasing in the terminal power, the terminal power is concave in xi, so the function
    is convex on the piece, bounded below by its two end tangents' crossing. With the wear
    (qg non-empty) the cost per second is the piecewise-linear minorant of _wear_piece_min
    instead of G."""
    wear = qg.size > 0
    if n == 1 or xb <= xa:  # one sample (the only feasible terminal power) or a point
        f = fs[0]
        if n > 1:
            f0, slope = _piece_line(xs, fs, need, _piece_at(xs, n, xa))
            f = f0 + slope * xa
        g = _linear_cost(f, qg, lg) if wear else _g_hat(f, c_i, v2)[0]
        return g * dt + min(sigma * a, sigma * b)
    best = np.inf
    w = _piece_at(xs, n, xa)
    while w < n - 1 and xs[w] < xb:
        pa = max(xa, xs[w])
        pb = min(xb, xs[w + 1])
        ia = a if pa == xa else _internal(pa, v, r)
        ib = b if pb == xb else _internal(pb, v, r)
        f0, slope = _piece_line(xs, fs, need, w)
        if wear:
            m = _wear_piece_min(ia, ib, pa, pb, v, r, f0, slope, qg, lg, dt, sigma)
            best = min(best, m)
            w += 1
            continue
        ha, da = _tangent_values(ia, pa, v, r, f0, slope, c_i, v2, dt, sigma)
        hb, db = _tangent_values(ib, pb, v, r, f0, slope, c_i, v2, dt, sigma)
        m = _tangent_floor(ia, ha, da, ib, hb, db)
        if m < best:
            best = m
        w += 1
    return best


@njit(cache=True)
def _part_min(a, b, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg):
    """_interval_min over SC internal power [a, b] (np.inf where empty) for a start cell whose
    voltage lies in [v_lo, v], the terminal powers at the top voltage v (the least SC loss).
    Below the samples' range no plant decision is feasible. Above it (the converter's rating
    xs[n - 1]) the terminal power at v would exceed the rating, but at a lower voltage of the
    cell the same internal power gives less: up to internal(xs[n - 1], v_lo) the move may be
    feasible, with a terminal power of at most xs[n - 1], so it costs at least F's value there
    (F never rises), plus sigma xi."""
    if a > b:
        return np.inf
    top = np.inf
    t_star = _internal(xs[n - 1], v, r_sc)
    if b > t_star:
        b_top = min(b, _internal(xs[n - 1], v_lo, r_sc))
        a_top = max(a, t_star)
        if b_top >= a_top:
            g = _linear_cost(fs[n - 1], qg, lg) if qg.size > 0 else _g_hat(fs[n - 1], c_i, v2)[0]
            top = g * dt + min(sigma * a_top, sigma * b_top)
        b = t_star
        if a > b:
            return top
    xa = _terminal(a, v, r_sc)
    xb = _terminal(b, v, r_sc)
    if xb < xs[0]:
        return top
    if xa < xs[0]:
        xa = xs[0]
        a = _internal(xa, v, r_sc)
    xb = min(xb, xs[n - 1])
    main = _interval_min(a, b, xa, xb, v, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg)
    return min(main, top)


@njit(cache=True)
def _edge(lo, h, hi, cells, i):
    """Edge i (0 .. cells) of a stage's cells: lo + i h, the last one hi exactly."""
    return hi if i >= cells else lo + i * h


@njit(cache=True)
def _cell_moves(lo_i, hi_i, cap, r_sc, i_max):
    """(v, v_lo, xi_lo, xi_hi) of a start cell: its highest and lowest voltage and the SC
    internal powers the current limit and the real root allow at the highest."""
    v = _sc_voltage(hi_i, cap)  # the cell's highest voltage: the least SC loss
    v_lo = _sc_voltage(lo_i, cap)  # its lowest (where the converter's rating binds last)
    return v, v_lo, -v * i_max, min(v * i_max, v * v / (2.0 * r_sc))


@njit(cache=True)
def _pair(lo_i, hi_i, s_i, lo_j, hi_j, s_j, base, v, v_lo, xi_lo, xi_hi, dt, xs, fs, need, n,
          c_i, v2, r_sc, qg, lg):  # fmt: skip
    """The bound on a stage's shifted cost from SC energy in [lo_i, hi_i] at its start to
    [lo_j, hi_j] at its end (np.inf where no move joins them), plus ``base`` (the potential's
    constant part and the next values).

    The pair's shift is phi_k+1(E') - phi_k(E) = base + ds E - s' dt xi (E' = E - xi dt, ds
    = s' - s, s and s' the two cells' slopes); the least ds E over the start energies that
    the move xi allows (E in the cell and E - xi dt in cell j) is a hinge in xi, so each pair
    is bounded on the two sides of the hinge's kink."""
    a = max((lo_i - hi_j) / dt, xi_lo)
    b = min((hi_i - lo_j) / dt, xi_hi)
    if a > b:
        return np.inf
    sigma = -s_j * dt
    ds = s_j - s_i
    if ds >= 0.0:  # least E: max(lo_i, lo_j + xi dt), the kink at xi = (lo_i - lo_j) / dt
        kink = (lo_i - lo_j) / dt
        low = _part_min(a, min(b, kink), v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg,
                        lg)  # fmt: skip
        high = _part_min(max(a, kink), b, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt,
                         sigma + ds * dt, qg, lg) - ds * dt * kink  # fmt: skip
        return base + ds * lo_i + min(low, high)
    # the largest E: min(hi_i, hi_j + xi dt), the kink at (hi_i - hi_j) / dt
    kink = (hi_i - hi_j) / dt
    low = _part_min(a, min(b, kink), v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt,
                    sigma + ds * dt, qg, lg) - ds * dt * kink  # fmt: skip
    high = _part_min(max(a, kink), b, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg)
    return base + ds * hi_i + min(low, high)


@njit(cache=True)
def _shift_base(value, wp_j, s_j, mid_j, wp_i, s_i, mid_i):
    """``value`` (the other side's DP value) plus the potential's constant part of a pair's
    shift: phi_k+1 at the end cell j's mid less phi_k at the start cell i's, the slopes' terms
    taken out (the pair adds ds E - s_j dt xi itself)."""
    return value + wp_j - s_j * mid_j - wp_i + s_i * mid_i


@njit(cache=True)
def _candidate(t, first, base, floors, best):
    """(index, skip): a row's t-th pair to bound (t = -1: ``first``, the one whose floor is
    least; then base + t in order), to be skipped where it is ``first`` again or its floor is
    no better than the best value found."""
    j = first if t < 0 else base + t
    return j, (t >= 0 and j == first) or floors[j - base] >= best


@njit(cache=True)
def _row_value(lo_i, hi_i, wp_i, s_i, mid_i, dt, xs, fs, need, n, c_i, v2, cap, r_sc, i_max,
               g_lo, g_h, g_hi, cells, w_next, wp_next, s_next, qg, lg, linear):  # fmt: skip
    """The bound on the shifted cost from SC energy in [lo_i, hi_i] at a stage's start: the
    least over the next stage's cells j (edges g_lo + j g_h, the last g_hi) of the pair's
    stage bound plus w_next[j] (``linear``: s_next is one value for every cell)."""
    v, v_lo, xi_lo, xi_hi = _cell_moves(lo_i, hi_i, cap, r_sc, i_max)
    best = np.inf
    # the cells a move within [xi_lo, xi_hi] can reach (the exact test in _pair)
    j0 = max(int(np.floor((lo_i - xi_hi * dt - g_lo) / g_h)) - 1, 0)
    j1 = min(int(np.ceil((hi_i - xi_lo * dt - g_lo) / g_h)) + 1, cells)
    if j1 <= j0:
        return best
    # where the potential's slope is one for all cells (the first pass), the least stage cost
    # over every move bounds each pair's from below: the pair where that bound is least is
    # taken first, and every pair whose bound is no better than the best value found is left
    # out
    floor_j = np.full(j1 - j0, -np.inf)
    first = j0
    if linear:
        m_all = _part_min(xi_lo, xi_hi, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, -s_next[j0] * dt,
                          qg, lg)  # fmt: skip
        for t in range(j1 - j0):
            j = j0 + t
            ds = s_next[j] - s_i
            mid_j = g_lo + (j + 0.5) * g_h
            floor_j[t] = (_shift_base(w_next[j], wp_next[j], s_next[j], mid_j, wp_i, s_i, mid_i)
                          + min(ds * lo_i, ds * hi_i) + m_all)  # fmt: skip
            if floor_j[t] < floor_j[first - j0]:
                first = j
    for t in range(-1, j1 - j0):
        j, skip = _candidate(t, first, j0, floor_j, best)
        if skip:
            continue
        wn = w_next[j]
        if wn == np.inf:
            continue
        lo_j = _edge(g_lo, g_h, g_hi, cells, j)
        hi_j = _edge(g_lo, g_h, g_hi, cells, j + 1)
        mid_j = 0.5 * (lo_j + hi_j)
        base = _shift_base(wn, wp_next[j], s_next[j], mid_j, wp_i, s_i, mid_i)
        val = _pair(lo_i, hi_i, s_i, lo_j, hi_j, s_next[j], base, v, v_lo, xi_lo, xi_hi, dt, xs,
                    fs, need, n, c_i, v2, r_sc, qg, lg)  # fmt: skip
        if val < best:
            best = val
    return best


@njit(cache=True)
def _row_of(k, i, zones, zone_cells):
    """The (stage, zone) row of stage k's cell i."""
    return k * zones + min(i // zone_cells, zones - 1)


@njit(parallel=True, cache=True)
def _backward(g_lo, g_h, g_hi, e0, dt, xs_all, fs_all, need_all, off, cnt, c_i, v2, cap, r_sc,
              i_max, w_term, wp, s, w, margin_w, qg_all, lg_all, zones, zone_cells):  # fmt: skip
    """One pass: w[k, i] for k = N .. 1 over the cells (stage k's: edges g_lo[k] + i g_h[k],
    the last g_hi[k]), then w[0, 0] from the point e0. The samples of F (xs_all, fs_all,
    need_all from off, cnt), Voc_max^2 (v2) and the wear's cost minorant (qg_all, lg_all,
    rows of 0 columns without it) are per (stage, zone) row (_row_of)."""
    nst = dt.size
    cells = w.shape[1]
    w[nst, :] = w_term
    for k in range(nst - 1, -1, -1):
        low = margin_w * dt[k]
        linear = True
        for j in range(cells):
            if s[k + 1, j] != s[k + 1, 0]:
                linear = False
                break
        if k == 0:
            o, n = off[0], cnt[0]
            if n == 0:
                w[0, 0] = np.inf
                continue
            w[0, 0] = _row_value(e0, e0, 0.0, 0.0, e0, dt[0], xs_all[o : o + n],
                                 fs_all[o : o + n], need_all[o : o + max(n - 1, 1)], n, c_i,
                                 v2[0], cap, r_sc, i_max, g_lo[1], g_h[1], g_hi[1], cells, w[1],
                                 wp[1], s[1], qg_all[0], lg_all[0], linear) - low  # fmt: skip
            continue
        for i in prange(cells):
            r = _row_of(k, i, zones, zone_cells)
            o, n = off[r], cnt[r]
            if n == 0:
                w[k, i] = np.inf
                continue
            lo_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i)
            hi_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i + 1)
            w[k, i] = _row_value(lo_i, hi_i, wp[k, i], s[k, i], 0.5 * (lo_i + hi_i), dt[k],
                                 xs_all[o : o + n], fs_all[o : o + n],
                                 need_all[o : o + max(n - 1, 1)], n, c_i, v2[r], cap, r_sc,
                                 i_max, g_lo[k + 1], g_h[k + 1], g_hi[k + 1], cells, w[k + 1],
                                 wp[k + 1], s[k + 1], qg_all[r], lg_all[r],
                                 linear) - low  # fmt: skip


@njit(parallel=True, cache=True)
def _forward(g_lo, g_h, g_hi, e0, dt, xs_all, fs_all, need_all, off, cnt, c_i, v2, cap, r_sc,
             i_max, wp, s, f, margin_w, qg_all, lg_all, zones, zone_cells):  # fmt: skip
    """The forward pass of _backward: f[k, j] bounds the shifted cost of every trajectory from
    the start to SC energy in cell j at stage k's start (k = 1 .. N), so that f[k, i] +
    w[k, i] bounds the objective of every trajectory through the cell. Where the potential's
    slope is one for all of stage k + 1's cells, the least stage cost over every move from a
    start cell (m_all) bounds its pairs from below, and a pair whose bound is no better than
    the best value found is left out (as _row_value does)."""
    nst = dt.size
    cells = f.shape[1]
    e_top = np.max(g_hi)
    _, _, xi_lo_all, xi_hi_all = _cell_moves(e_top, e_top, cap, r_sc, i_max)
    m_all = np.empty(cells)
    for k in range(nst):
        low = margin_w * dt[k]
        linear = k > 0
        for j in range(cells):
            if s[k + 1, j] != s[k + 1, 0]:
                linear = False
                break
        if linear:
            for i in prange(cells):
                m_all[i] = np.inf
                r = _row_of(k, i, zones, zone_cells)
                o, n = off[r], cnt[r]
                if n == 0 or f[k, i] == np.inf:
                    continue
                lo_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i)
                hi_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i + 1)
                v, v_lo, xi_lo, xi_hi = _cell_moves(lo_i, hi_i, cap, r_sc, i_max)
                m_all[i] = _part_min(xi_lo, xi_hi, v, v_lo, r_sc, xs_all[o : o + n],
                                     fs_all[o : o + n], need_all[o : o + max(n - 1, 1)], n,
                                     c_i, v2[r], dt[k], -s[k + 1, 0] * dt[k], qg_all[r],
                                     lg_all[r])  # fmt: skip
        for j in prange(cells):
            best = np.inf
            lo_j = _edge(g_lo[k + 1], g_h[k + 1], g_hi[k + 1], cells, j)
            hi_j = _edge(g_lo[k + 1], g_h[k + 1], g_hi[k + 1], cells, j + 1)
            mid_j = 0.5 * (lo_j + hi_j)
            wpj, sj = wp[k + 1, j], s[k + 1, j]
            if k == 0:
                o, n = off[0], cnt[0]
                if n > 0:
                    v, v_lo, xi_lo, xi_hi = _cell_moves(e0, e0, cap, r_sc, i_max)
                    best = _pair(e0, e0, 0.0, lo_j, hi_j, sj, wpj - sj * mid_j, v, v_lo, xi_lo,
                                 xi_hi, dt[0], xs_all[o : o + n], fs_all[o : o + n],
                                 need_all[o : o + max(n - 1, 1)], n, c_i, v2[0], r_sc,
                                 qg_all[0], lg_all[0])  # fmt: skip
                f[1, j] = best - low
                continue
            # the start cells a move can join to cell j (the exact test in _pair)
            i0 = max(int(np.floor((lo_j + xi_lo_all * dt[k] - g_lo[k]) / g_h[k])) - 1, 0)
            i1 = min(int(np.ceil((hi_j + xi_hi_all * dt[k] - g_lo[k]) / g_h[k])) + 1, cells)
            if i1 <= i0:
                f[k + 1, j] = np.inf
                continue
            floor_i = np.full(i1 - i0, -np.inf)
            first = i0
            if linear:
                for t in range(i1 - i0):
                    i = i0 + t
                    lo_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i)
                    hi_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i + 1)
                    ds = sj - s[k, i]
                    floor_i[t] = (_shift_base(f[k, i], wpj, sj, mid_j, wp[k, i], s[k, i],
                                              0.5 * (lo_i + hi_i))
                                  + min(ds * lo_i, ds * hi_i) + m_all[i])  # fmt: skip
                    if floor_i[t] < floor_i[first - i0]:
                        first = i
            for t in range(-1, i1 - i0):
                i, skip = _candidate(t, first, i0, floor_i, best)
                if skip:
                    continue
                fi = f[k, i]
                if fi == np.inf:
                    continue
                r = _row_of(k, i, zones, zone_cells)
                o, n = off[r], cnt[r]
                if n == 0:
                    continue
                lo_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i)
                hi_i = _edge(g_lo[k], g_h[k], g_hi[k], cells, i + 1)
                v, v_lo, xi_lo, xi_hi = _cell_moves(lo_i, hi_i, cap, r_sc, i_max)
                base = _shift_base(fi, wpj, sj, mid_j, wp[k, i], s[k, i], 0.5 * (lo_i + hi_i))
                val = _pair(lo_i, hi_i, s[k, i], lo_j, hi_j, sj, base, v, v_lo, xi_lo, xi_hi,
                            dt[k], xs_all[o : o + n], fs_all[o : o + n],
                            need_all[o : o + max(n - 1, 1)], n, c_i, v2[r], r_sc, qg_all[r],
                            lg_all[r])  # fmt: skip
                if val < best:
                    best = val
            f[k + 1, j] = best - low


def _slopes(phi, mids):
    """Per cell the slope [-] of phi: the mean of the differences to its finite neighbours (0
    where it has none)."""
    fin = np.isfinite(phi)
    ok = fin[:, 1:] & fin[:, :-1]
    d = np.where(ok, np.diff(np.where(fin, phi, 0.0), axis=1) / np.diff(mids), 0.0)
    num = np.zeros_like(phi)
    cnt = np.zeros_like(phi)
    num[:, 1:] += d
    num[:, :-1] += d
    cnt[:, 1:] += ok
    cnt[:, :-1] += ok
    return np.where(cnt > 0, num / np.maximum(cnt, 1.0), 0.0)


def _wear_cost_minorant(problem, v_oc_max, samples: int):
    """(qg, lg): per stage (rows), breakpoints [W] and values [W] of a piecewise-linear,
    nondecreasing minorant L of the least cost per second at chemical power at least q,
    min over q' >= q of q' + c_I q'^2 / Voc^2 + w K_w f(|q'| / (Voc Q)), at the stage's largest
    Voc (|I_B| >= |P_chem| / Voc_max; f = c sigma(c) nondecreasing, so the wear is at least
    its value there). f is taken through ageing.wear_shape_knots on ``samples`` C-rates and
    the fitted ones (exact there; between them the end tangents where f is convex, the chord
    less an allowance elsewhere), so that the function of q is convex on each piece (the
    c_I term); its least value
    from each breakpoint on is exact, and the chords of those values are lowered by what the
    c_I term's curvature leaves, c_I / Voc^2 dq^2 / 4 (formulations/grid_bound.md)."""
    from ...ageing import wear_shape_knots

    bat = problem.battery
    life = bat.cycle_life
    q_ah = bat.capacity_ah
    c_max = max(bat.max_discharge_current_a, bat.max_charge_current_a) / q_ah
    cg, f_lb = wear_shape_knots(life, c_max, samples)
    f_lb = np.minimum.accumulate(f_lb[::-1])[::-1]  # f(c') >= this for every c' >= c
    wk = problem.wear_weight_j_per_pct * life.wear_rate_coefficient()
    c_i = float(problem.current_weight)
    unit = np.concatenate((-cg[::-1], cg[1:]))  # q / (Voc Q) at the breakpoints
    fu = np.concatenate((f_lb[::-1], f_lb[1:]))
    qg = v_oc_max[:, None] * q_ah * unit[None, :]
    a = c_i / v_oc_max[:, None] ** 2
    h = qg + a * qg * qg + wk * fu[None, :]  # the function at the breakpoints
    # its least value on each piece: convex there (linear plus a q^2), at the clamped
    # stationary point
    dq = np.diff(qg, axis=1)
    lin = 1.0 + wk * np.diff(fu)[None, :] / dq  # its slope without the c_I term
    with np.errstate(divide="ignore", invalid="ignore"):
        q_star = np.where(a > 0.0, -lin / (2.0 * a), -np.inf)
    q_star = np.clip(q_star, qg[:, :-1], qg[:, 1:])
    h_star = (h[:, :-1] + lin * (q_star - qg[:, :-1])
              + a * (q_star * q_star - qg[:, :-1] ** 2))  # fmt: skip
    piece = np.minimum(np.minimum(h[:, :-1], h[:, 1:]), h_star)
    least = np.empty_like(h)  # min over q' >= the breakpoint
    least[:, -1] = h[:, -1]
    least[:, :-1] = np.minimum.accumulate(piece[:, ::-1], axis=1)[:, ::-1]
    least[:, :-1] = np.minimum(least[:, :-1], least[:, -1:])
    lg = least - (a * np.max(dq, axis=1, keepdims=True) ** 2 / 4.0)
    return np.ascontiguousarray(qg), np.ascontiguousarray(lg)


def auto_points(problem) -> int:
    """The SC energy grid points of ``points="auto"``: the most (odd, within
    GRID_BOUND_AUTO_RANGE) whose pairs of cells a move can join number at most
    GRID_BOUND_AUTO_PAIRS. A stage of duration dt joins each cell to those within
    (P_max - P_min) dt of it, with P the SC internal power's range at the window's top voltage,
    so the pairs are about cells^2 sum_k min(1, (P_max - P_min) dt_k / window): short routes
    and short stages get finer cells (the cell slack falls with the cells' width;
    formulations/grid_bound.md)."""
    plant = problem.plant
    window = plant.energy_upper_j - plant.energy_min_j
    span = _move_span(problem)
    share = float(np.sum(np.minimum(1.0, span * np.asarray(problem.stages.dt) / window)))
    lo, hi = GRID_BOUND_AUTO_RANGE
    cells = (GRID_BOUND_AUTO_PAIRS / max(share, 1e-12)) ** 0.5
    points = int(min(max(cells + 1.0, lo), hi, GRID_BOUND_MAX_CELLS / (problem.n + 1) + 1))
    return max(points - (1 - points % 2), 3)


def _move_span(problem) -> float:
    """The width [W] of the SC internal power's range at the window's top voltage (current
    limit and real root): a stage of duration dt joins cells within span dt of each other."""
    plant = problem.plant
    v = _sc_voltage(plant.energy_upper_j, plant.capacitance_f)
    return (min(v * plant.sc_max_current_a, v * v / (2.0 * plant.esr_ohm))
            + v * plant.sc_max_current_a)  # fmt: skip


def check_points(name: str, value, allow_zero: bool = True):
    """``value`` as grid points for the bound: "auto", 0 (where ``allow_zero``: no grid bound)
    or an integer 3 .. 100 001; InvalidParameterError naming ``name`` otherwise."""
    from ...errors import InvalidParameterError

    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if ok and (3 <= value <= 100_001 or (allow_zero and value == 0)):
        return int(value)
    zero = "0 (no grid bound), " if allow_zero else ""
    raise InvalidParameterError(
        f"{name}: got {value!r}, valid is {zero}'auto' or an integer 3 to 100001"
    )


def _multipliers(problem):
    """|multiplier| (J/J) of the SC energy balance per stage: the default bound's program's
    (convex.joint_dual), else the relaxation alone's; None where neither solved."""
    from .relaxation import joint_dual, sc_dual, sc_dual_profile

    try:
        lam = joint_dual(problem)
        if lam is not None:
            return np.abs(lam)
        profile, mean = sc_dual_profile(problem), sc_dual(problem)
    except EmsoptError:  # the programs failed or proved infeasibility: no potential
        return None
    return None if profile is None else np.asarray(profile, dtype=float) * mean


def grid_lower_bound(problem, points: int = GRID_BOUND_POINTS, samples: int = GRID_BOUND_SAMPLES,
                     passes: int = GRID_BOUND_PASSES, upper_bound_J: float | None = None,
                     refine: int = 0, start=None):  # fmt: skip
    """A certified lower bound [J] on the objective of every feasible policy by DP over cells
    of SC energy (module docstring; formulations/grid_bound.md).

    Parameters
    ----------
    problem : PowerSplitProblem
        Any; with a wear weight the wear enters each pair's bound through
        _wear_cost_minorant, its nonconvexity in the current kept.
    points : int or "auto", default GRID_BOUND_POINTS
        SC energy grid points over the problem's window (points - 1 cells), 3 .. 100 001;
        "auto": auto_points (as many as GRID_BOUND_AUTO_PAIRS pairs of cells allow).
    samples : int, default GRID_BOUND_SAMPLES
        Samples of the SC terminal power per stage, 3 .. 100 001.
    passes : int, default GRID_BOUND_PASSES
        DP passes, 1 .. 10; each further one takes as its potential the previous one's
        estimate of the value function, the mean of its backward and forward passes'
        (value_estimate).
    upper_bound_J : float, optional
        The objective of a known feasible trajectory [J]: the battery's SoC band is that of the
        trajectories no worse (soc_band), and the refinement keeps the cells such trajectories
        can pass through. Default: the relaxation alone's plan (plan_upper_bound);
        known_upper_bound gives a better one.
    refine : int, default 0
        Rounds of refinement, 0 .. 5: a forward pass bounds the cost of every trajectory
        through each cell, the cells no trajectory as good as upper_bound_J passes through are
        left out, and the DP runs again on cells over what is left at each stage (as many as
        GRID_BOUND_AUTO_PAIRS pairs allow). A round runs only while the bound is more than
        GRID_BOUND_REFINE_GAP (relative) below upper_bound_J.
    start : array_like, optional
        The SC energies [J] of a feasible trajectory at the stages' starts and the route's end
        (N + 1 values, e.g. a Result's ``e_sc``): the first pass's potential takes its slopes
        from the trajectory's costate (trajectory_slopes) instead of the convex program's
        multipliers. Any potential gives a bound; this one starts the passes closer to the
        value function where the wear's kinks make the convex prices wrong.

    Returns
    -------
    float
        The bound [J]; np.inf where no trajectory is feasible.

    Raises
    ------
    EmsoptError
        An argument out of range, or stages x cells above GRID_BOUND_MAX_CELLS.
    InfeasibleProblemError
        Where the relaxation alone, solved for the SoC band's trajectory, proves the problem
        infeasible.
    """
    points = check_points("grid_lower_bound: points", points, allow_zero=False)
    if points == "auto":
        points = auto_points(problem)
    for name, val, lo_, hi_ in (("samples", samples, 3, 100_001), ("passes", passes, 1, 10),
                                ("refine", refine, 0, 5)):  # fmt: skip
        if not isinstance(val, (int, np.integer)) or not lo_ <= val <= hi_:
            raise EmsoptError(f"grid_lower_bound: {name} must be an integer in [{lo_}, {hi_}], "
                              f"got {val!r}")  # fmt: skip
    n_st = problem.n
    cells = points - 1
    if (n_st + 1) * cells > GRID_BOUND_MAX_CELLS:
        raise EmsoptError(
            f"grid_lower_bound: {n_st} stages x {cells} cells exceed the limit of "
            f"{GRID_BOUND_MAX_CELLS} (GRID_BOUND_MAX_CELLS); use fewer points"
        )
    if start is not None:
        start = np.asarray(start, dtype=float)
        if start.shape != (n_st + 1,) or not np.all(np.isfinite(start)):
            raise EmsoptError(f"grid_lower_bound: start must hold {n_st + 1} finite SC energies "
                              f"[J], got shape {start.shape}")  # fmt: skip
    key = ("grid_lower_bound", points, samples, passes, upper_bound_J, refine,
           None if start is None else start.tobytes())  # fmt: skip
    if key in problem.cache:
        return problem.cache[key]
    grid = _GridProblem(problem, points, samples, upper_bound_J)
    # the first pass's potential: -|multiplier| of the SC energy balance that defines E_k in the
    # default bound's program (else the relaxation alone's), times E: the marginal value of SC
    # energy along the route; or the costate of the trajectory ``start``
    lam = _multipliers(problem)

    def first_potential():
        if start is not None:
            slopes = grid.trajectory_slopes(start)
            if slopes is not None:
                return grid.linear_potential(slopes)
        return grid.zero_potential() if lam is None else grid.linear_potential(-lam)

    wp, s = first_potential()
    best, kept = -np.inf, None
    for done in range(1, passes + 1):
        value, phi = grid.run(wp, s)
        if not np.isfinite(value):
            best = value if value == np.inf else best
            break
        if value > best:
            best, kept = value, (wp, s, phi)
        if done < passes:
            wp, s = grid.potential_of(grid.value_estimate(wp, s, phi))
    j_ub = grid.j_ub
    for _ in range(refine):
        room = j_ub - best if kept is not None and np.isfinite(j_ub) else 0.0
        if room <= GRID_BOUND_REFINE_GAP * abs(best):
            break
        lo, hi = grid.kept_bands(*kept, j_ub)
        grid.set_bands(lo, hi, _refined_cells(problem, lo, hi, grid.cells))
        wp, s = first_potential()
        value, phi = grid.run(wp, s)
        if not np.isfinite(value):
            # no path through the kept cells: only rounding beyond the margins could leave
            # the optimum's cells out, so the bound stays the one before (never +inf here)
            break
        if value > best:
            best = value
        kept = (wp, s, phi)
    if np.isnan(best):
        raise EmsoptError(f"grid_lower_bound: the bound of '{problem.name}' is NaN (a defect)")
    problem.cache[key] = best
    return best


def known_upper_bound(problem) -> float:
    """The least objective [J] of two feasible plant trajectories: the relaxation alone's plan
    (plan_upper_bound) and dp's (its defaults); np.inf where neither is feasible. An upper
    bound on the optimum, for grid_lower_bound's SoC band and refinement (the family's bound,
    sweep.problem_bound)."""
    from ...solve import solve
    from .relaxation import plan_upper_bound

    best = plan_upper_bound(problem)
    try:
        res = solve(problem, "dp")
    except EmsoptError:  # dp found no path: the relaxation's plan alone
        return best
    return min(best, res.objective_J) if res.feasible else best


def _refined_cells(problem, lo, hi, cells: int) -> int:
    """Cells per stage over the bands [lo[k], hi[k]]: as many as GRID_BOUND_AUTO_PAIRS pairs
    allow (auto_points' count with each stage's band for the window), within
    GRID_BOUND_AUTO_RANGE, GRID_BOUND_MAX_CELLS and at least 2."""
    span = _move_span(problem)
    band = np.maximum(np.asarray(hi) - np.asarray(lo), 1e-9)[1:]
    share = float(np.sum(np.minimum(1.0, span * np.asarray(problem.stages.dt) / band)))
    want = (GRID_BOUND_AUTO_PAIRS / max(share, 1e-12)) ** 0.5
    top = min(GRID_BOUND_AUTO_RANGE[1] - 1, GRID_BOUND_MAX_CELLS // (problem.n + 1))
    return int(max(2, min(want, top)))


class _GridProblem:
    """The arrays of one grid bound (cells, each stage's samples of F, the wear's minorant),
    built once; :meth:`run` is one DP pass under a potential (wp, s: its value at each cell's
    mid and its slope there, rows 0 .. N), any potential giving a bound."""

    def __init__(self, problem, points, samples, upper_bound_J, zones=GRID_BOUND_ZONES):
        from .relaxation import plan_upper_bound

        self.problem = problem
        n_st = self.n = problem.n
        self.cells = points - 1
        self.samples = samples
        self.j_ub = plan_upper_bound(problem) if upper_bound_J is None else float(upper_bound_J)
        self.zones_wanted = int(zones)
        self._zones(self.zones_wanted)
        plant = problem.plant
        self.dt = np.asarray(problem.stages.dt, dtype=float)
        self.e_term = terminal_energy(problem) if problem.terminal_sc != "free" else -np.inf
        lo, hi = float(plant.energy_min_j), float(plant.energy_upper_j)
        bottom = np.full(n_st + 1, lo)
        # the route's end: every feasible trajectory ends at or above the terminal target, so
        # the last stage's cells start there (a cell across it would let the last move end
        # below it at the potential's price)
        bottom[n_st] = min(max(lo, self.e_term), hi)
        self.set_bands(bottom, np.full(n_st + 1, hi))

    def set_bands(self, lo, hi, cells=None):
        """Stage k's cells: ``cells`` (default: as many as now) of equal width over [lo[k],
        hi[k]] (k = 0 .. N; stage 0's start is the point E_0 whatever its band), and each
        zone's samples of F, SoC band (cell_soc_band: the battery's SoC given the SC energy
        range) and wear minorant."""
        if cells is not None and cells != self.cells:
            self.cells = int(cells)
            self._zones(self.zones_wanted)
        self.g_lo = np.ascontiguousarray(lo, dtype=float)
        self.g_hi = np.ascontiguousarray(hi, dtype=float)
        self.g_h = (self.g_hi - self.g_lo) / self.cells
        idx = np.arange(self.cells + 1)
        edges = self.g_lo[:, None] + idx[None, :] * self.g_h[:, None]
        edges[:, -1] = self.g_hi
        self.edges = edges
        self.mids = 0.5 * (edges[:, 1:] + edges[:, :-1])
        self.w_term = np.where(edges[-1, 1:] >= self.e_term, 0.0, np.inf)
        self._build_rows()

    def _zones(self, zones):
        """Zones of cells with a SoC band each: as many as GRID_BOUND_ZONE_SAMPLES allows."""
        size = self.samples + 8  # the samples, the converter's kinks and the stage's extra two
        fit = int(GRID_BOUND_ZONE_SAMPLES // max(self.n * size, 1))
        zones = max(1, min(int(zones), self.cells, fit))
        self.zone_cells = -(-self.cells // zones)  # cells per zone (the last may have fewer)
        self.zones = -(-self.cells // self.zone_cells)

    def value_estimate(self, wp, s, phi):
        """The next pass's potential: the mean of two estimates of the value function at each
        cell, from the backward pass (phi = wp + w: the potential plus the shifted cost-to-go)
        and from the forward one (wp - f + const: the potential less the shifted cost to
        arrive, since cost-to-arrive + cost-to-go is constant along the optimum); not finite
        where either is not."""
        f = self.forward(wp, s)
        w = phi - wp
        return np.where(np.isfinite(w) & np.isfinite(f), wp + 0.5 * (w - f), np.inf)

    def kept_bands(self, wp, s, phi, j_ub):
        """(lo, hi): per stage the SC energies of the cells some trajectory with objective at
        most j_ub can pass through, by the forward pass under the potential (wp, s) and the
        values phi = wp + w of the backward one (f + w bounds every trajectory through the
        cell; stage 0 keeps its band)."""
        f = self.forward(wp, s)
        through = f + (phi - wp)
        keep = through <= j_ub + GRID_BOUND_MARGIN_W * float(np.sum(self.dt)) + 1e-9 * abs(j_ub)
        lo, hi = self.g_lo.copy(), self.g_hi.copy()
        for k in range(1, self.n + 1):
            idx = np.flatnonzero(keep[k])
            if idx.size:
                lo[k], hi[k] = self.edges[k, idx[0]], self.edges[k, idx[-1] + 1]
        return lo, hi

    def _build_rows(self):
        """The samples of F, Voc_max^2 and the wear's minorant per (stage, zone) row k Z + z."""
        problem, n_st, nz = self.problem, self.n, self.zones
        first = np.minimum(np.arange(nz) * self.zone_cells, self.cells)
        last = np.minimum(first + self.zone_cells, self.cells)
        e_low = self.edges[:n_st][:, first]
        e_high = self.edges[:n_st][:, last]
        s_lo, s_hi = cell_soc_band(problem, self.j_ub, e_low, e_high)
        stages = np.repeat(np.arange(n_st), nz)
        s_lo, s_hi = s_lo.ravel(), s_hi.ravel()
        x, g, g2_down, g1, floor, per_row = stage_arguments(problem, self.samples, self.j_ub,
                                                            bands=(stages, s_lo, s_hi))  # fmt: skip
        rows = n_st * nz
        size = x.size + 2
        self.xs_all = np.empty(rows * size)
        self.fs_all = np.empty(rows * size)
        ps = np.empty(size)
        self.need_all = np.empty(rows * size)
        self.off = np.arange(rows, dtype=np.int64) * size
        self.cnt = np.zeros(rows, dtype=np.int64)
        for r, (p_d, extra_x, extra_p, p_cut, kappa) in enumerate(per_row):
            o = self.off[r]
            self.cnt[r] = _stage_samples(x, g, g2_down, g1, p_d, extra_x, extra_p, floor, p_cut,
                                         kappa, self.xs_all[o:o + size], self.fs_all[o:o + size],
                                         ps, self.need_all[o:o + size])  # fmt: skip
        self.v2 = battery_kappa(problem.battery, s_lo, s_hi)[1] ** 2
        if problem.wear_weight_j_per_pct > 0.0:
            self.qg, self.lg = _wear_cost_minorant(problem, np.sqrt(self.v2),
                                                   GRID_BOUND_WEAR_SAMPLES)  # fmt: skip
            if not (np.all(np.isfinite(self.lg)) and np.all(np.diff(self.qg, axis=1) > 0.0)):
                raise EmsoptError(f"grid_lower_bound: the wear's minorant of '{problem.name}' "
                                  "has an empty or NaN piece (a defect)")  # fmt: skip
        else:
            self.qg = self.lg = np.zeros((rows, 0))

    def zero_potential(self):
        """(wp, s): the potential 0."""
        return np.zeros((self.n + 1, self.cells)), np.zeros((self.n + 1, self.cells))

    def linear_potential(self, slopes):
        """(wp, s): phi_k(E) = slopes[k - 1] E at k = 1 .. N - 1 (slopes per stage; 0 at the
        route's ends)."""
        wp, s = self.zero_potential()
        n_st = self.n
        idx = np.clip(np.arange(n_st + 1) - 1, 0, slopes.size - 1)
        s[1:n_st] = slopes[idx[1:n_st], None]
        wp[1:n_st] = s[1:n_st] * self.mids[1:n_st]
        return wp, s

    def trajectory_slopes(self, e_sc, step_j: float = 200.0):
        """Per stage k = 0 .. N - 2 the costate of the trajectory e_sc (SC energies at the
        stages' starts and the route's end) at its end, -d b / d E' of the stage bound b at
        the trajectory's own move (a point pair, central differences over +-step_j [J]): the
        marginal value of SC energy that the next stage's potential takes (linear_potential's
        slopes). Stages where the difference is not finite take their neighbours'; None where
        none is."""
        plant = self.problem.plant
        cap, r_sc = float(plant.capacitance_f), float(plant.esr_ohm)
        i_max, c_i = float(plant.sc_max_current_a), float(self.problem.current_weight)
        n_st = self.n
        lam = np.full(max(n_st - 1, 0), np.nan)
        for k in range(n_st - 1):
            e, e2 = float(e_sc[k]), float(e_sc[k + 1])
            r = 0
            if k > 0:
                i = int(np.clip(np.searchsorted(self.edges[k], e) - 1, 0, self.cells - 1))
                r = _row_of(k, i, self.zones, self.zone_cells)
            o, n = self.off[r], self.cnt[r]
            if n == 0:
                continue
            v, v_lo, xi_lo, xi_hi = _cell_moves(e, e, cap, r_sc, i_max)
            args = (v, v_lo, xi_lo, xi_hi, self.dt[k], self.xs_all[o : o + n],
                    self.fs_all[o : o + n], self.need_all[o : o + max(n - 1, 1)], n, c_i,
                    self.v2[r], r_sc, self.qg[r], self.lg[r])  # fmt: skip
            up = _pair(e, e, 0.0, e2 + step_j, e2 + step_j, 0.0, 0.0, *args)
            down = _pair(e, e, 0.0, e2 - step_j, e2 - step_j, 0.0, 0.0, *args)
            lam[k] = -(up - down) / (2.0 * step_j)
        ok = np.flatnonzero(np.isfinite(lam))
        if ok.size == 0:
            return None
        return np.interp(np.arange(lam.size), ok, lam[ok])

    def potential_of(self, phi):
        """(wp, s): a potential through the values phi at the cells' mids (0 at the route's ends
        and where phi is not finite), its slopes the mean of the differences (_slopes)."""
        phi = np.array(phi, dtype=float)
        phi[0] = 0.0
        phi[self.n] = 0.0
        s = _slopes(phi, self.mids)
        return np.where(np.isfinite(phi), phi, 0.0), np.where(np.isfinite(s), s, 0.0)

    def run(self, wp, s):
        """One DP pass under the potential (wp, s): (the bound [J], phi = wp + w, the shifted
        values' bound plus the potential at every cell)."""
        problem, plant = self.problem, self.problem.plant
        w = np.empty((self.n + 1, self.cells))
        _backward(self.g_lo, self.g_h, self.g_hi, float(problem.e_sc_initial), self.dt,
                  self.xs_all, self.fs_all, self.need_all, self.off, self.cnt,
                  float(problem.current_weight), self.v2, float(plant.capacitance_f),
                  float(plant.esr_ohm), float(plant.sc_max_current_a), self.w_term, wp, s, w,
                  GRID_BOUND_MARGIN_W, self.qg, self.lg, self.zones,
                  self.zone_cells)  # fmt: skip
        return float(w[0, 0]), wp + w

    def forward(self, wp, s):
        """The forward pass under the same potential: f[k, i] (k = 1 .. N; row 0 unused)."""
        problem, plant = self.problem, self.problem.plant
        f = np.full((self.n + 1, self.cells), np.inf)
        _forward(self.g_lo, self.g_h, self.g_hi, float(problem.e_sc_initial), self.dt,
                 self.xs_all, self.fs_all, self.need_all, self.off, self.cnt,
                 float(problem.current_weight), self.v2, float(plant.capacitance_f),
                 float(plant.esr_ohm), float(plant.sc_max_current_a), wp, s, f,
                 GRID_BOUND_MARGIN_W, self.qg, self.lg, self.zones,
                 self.zone_cells)  # fmt: skip
        return f
