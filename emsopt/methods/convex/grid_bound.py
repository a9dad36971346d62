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
function the previous pass found. Every pass gives a bound; the largest is returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ...errors import EmsoptError
from ...physics import _sc_voltage, _source_current, _terminal_power
from .band import battery_kappa, soc_band, terminal_energy
from .envelope import _stage_samples, stage_arguments

#: SC energy grid points (cells = points - 1)
GRID_BOUND_POINTS = 401
#: samples of the SC terminal power per stage (the converter's kinks added)
GRID_BOUND_SAMPLES = 201
#: passes (the first with no potential, each further one with the previous pass's values)
GRID_BOUND_PASSES = 1
#: C-rates of the wear's cost minorant (with a wear weight; the fitted C-rates added)
GRID_BOUND_WEAR_SAMPLES = 401
#: points="auto": the most pairs of cells the bound may visit (its time grows with them: 1.5 to
#: 2.5 s a family problem on this machine, BENCHMARKS.md), and the range of points it picks from
GRID_BOUND_AUTO_PAIRS = 6e7
GRID_BOUND_AUTO_RANGE = (401, 12801)
#: the largest stages x cells the bound builds (three float arrays of that size)
GRID_BOUND_MAX_CELLS = 20_000_000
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
def _row_value(lo_i, hi_i, wp_i, s_i, mid_i, dt, xs, fs, need, n, c_i, v2, cap, r_sc, i_max, e,
               mids, w_next, wp_next, s_next, qg, lg, linear):  # fmt: skip
    """The bound on the shifted cost from SC energy in [lo_i, hi_i] at a stage's start: the
    least over the next stage's cells j of the pair's stage bound plus w_next[j] (``linear``:
    s_next is one value for every cell).

    The pair's shift is phi_k+1(E') - phi_k(E) = base + ds E - s' dt xi (E' = E - xi dt, ds
    = s' - s, s and s' the two cells' slopes); the least ds E over the start energies that
    the move xi allows (E in the cell and E - xi dt in cell j) is a hinge in xi, so each pair
    is bounded on the two sides of the hinge's kink."""
    v = _sc_voltage(hi_i, cap)  # the cell's highest voltage: the least SC loss
    v_lo = _sc_voltage(lo_i, cap)  # its lowest (where the converter's rating binds last)
    xi_lo = -v * i_max
    xi_hi = min(v * i_max, v * v / (2.0 * r_sc))
    best = np.inf
    # the cells a move within [xi_lo, xi_hi] can reach (uniform cells; the exact test below)
    h = e[1] - e[0]
    j0 = max(int(np.floor((lo_i - xi_hi * dt - e[0]) / h)) - 1, 0)
    j1 = min(int(np.ceil((hi_i - xi_lo * dt - e[0]) / h)) + 1, mids.size)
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
            floor_j[t] = (w_next[j] + wp_next[j] - s_next[j] * mids[j] - wp_i + s_i * mid_i
                          + min(ds * lo_i, ds * hi_i) + m_all)  # fmt: skip
            if floor_j[t] < floor_j[first - j0]:
                first = j
    for t in range(-1, j1 - j0):
        j = first if t < 0 else j0 + t
        if (t >= 0 and j == first) or floor_j[j - j0] >= best:
            continue
        wn = w_next[j]
        if wn == np.inf:
            continue
        a = max((lo_i - e[j + 1]) / dt, xi_lo)
        b = min((hi_i - e[j]) / dt, xi_hi)
        if a > b:
            continue
        base = wn + wp_next[j] - s_next[j] * mids[j] - wp_i + s_i * mid_i
        sigma = -s_next[j] * dt
        ds = s_next[j] - s_i
        if ds >= 0.0:  # least E: max(lo_i, lo_j + xi dt), the kink at xi = (lo_i - lo_j) / dt
            kink = (lo_i - e[j]) / dt
            low = _part_min(
                a, min(b, kink), v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg
            )
            high = _part_min(max(a, kink), b, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt,
                             sigma + ds * dt, qg, lg) - ds * dt * kink  # fmt: skip
            val = base + ds * lo_i + min(low, high)
        else:  # the largest E: min(hi_i, hi_j + xi dt), the kink at (hi_i - hi_j) / dt
            kink = (hi_i - e[j + 1]) / dt
            low = _part_min(a, min(b, kink), v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt,
                            sigma + ds * dt, qg, lg) - ds * dt * kink  # fmt: skip
            high = _part_min(
                max(a, kink), b, v, v_lo, r_sc, xs, fs, need, n, c_i, v2, dt, sigma, qg, lg
            )
            val = base + ds * hi_i + min(low, high)
        if val < best:
            best = val
    return best


@njit(parallel=True, cache=True)
def _backward(e, mids, e0, dt, xs_all, fs_all, need_all, off, cnt, c_i, v2, cap, r_sc, i_max,
              w_term, wp, s, w, margin_w, qg_all, lg_all):  # fmt: skip
    """One pass: w[k, i] for k = N .. 1 over the cells, then w[0, 0] from the point e0
    (qg_all, lg_all: the wear's cost minorant per stage, rows of 0 columns without it)."""
    nst = dt.size
    cells = mids.size
    w[nst, :] = w_term
    for k in range(nst - 1, -1, -1):
        o, n = off[k], cnt[k]
        xs = xs_all[o : o + n]
        fs = fs_all[o : o + n]
        need = need_all[o : o + max(n - 1, 1)]
        if n == 0:
            for i in range(cells):
                w[k, i] = np.inf
            continue
        low = margin_w * dt[k]
        linear = True
        for j in range(cells):
            if s[k + 1, j] != s[k + 1, 0]:
                linear = False
                break
        if k == 0:
            w[0, 0] = _row_value(e0, e0, 0.0, 0.0, e0, dt[0], xs, fs, need, n, c_i, v2[0], cap,
                                 r_sc, i_max, e, mids, w[1], wp[1], s[1], qg_all[0],
                                 lg_all[0], linear) - low  # fmt: skip
            continue
        for i in prange(cells):
            w[k, i] = _row_value(e[i], e[i + 1], wp[k, i], s[k, i], mids[i], dt[k], xs, fs,
                                 need, n, c_i, v2[k], cap, r_sc, i_max, e, mids, w[k + 1],
                                 wp[k + 1], s[k + 1], qg_all[k], lg_all[k],
                                 linear) - low  # fmt: skip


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
    its value there). f is taken on ``samples`` C-rates and the fitted ones, each chord lowered
    by what f can rise above it on its interval (ageing.wear_rate_minorant's allowance, per
    interval; its concave parts need none), so that the function of q is convex on each
    piece (the c_I term); its least value
    from each breakpoint on is exact, and the chords of those values are lowered by what the
    c_I term's curvature leaves, c_I / Voc^2 dq^2 / 4 (formulations/grid_bound.md)."""
    from ...ageing import _second_derivative

    bat = problem.battery
    life = bat.cycle_life
    q_ah = bat.capacity_ah
    c_max = max(bat.max_discharge_current_a, bat.max_charge_current_a) / q_ah
    kinks = [c for c in life.c_rates if 0.0 < c < c_max]
    cg = np.unique(np.concatenate((np.linspace(0.0, c_max, samples), kinks)))
    f = cg * life.severity(cg)
    f = np.minimum.accumulate(f[::-1])[::-1]  # f(c') >= this for every c' >= c
    d2 = np.maximum(_second_derivative(life, cg), 0.0)
    # each chord lowered by what f can rise above it on its own interval (M h^2 / 8, M twice
    # the larger end's f''); a breakpoint by the larger allowance of its two intervals, so
    # that the line between two lowered breakpoints lies under the interval's lowered chord
    allow = 2.0 * np.maximum(d2[:-1], d2[1:]) * np.diff(cg) ** 2 / 8.0
    f_lb = f - np.maximum(np.append(allow, 0.0), np.insert(allow, 0, 0.0))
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
    v = _sc_voltage(plant.energy_upper_j, plant.capacitance_f)
    span = (min(v * plant.sc_max_current_a, v * v / (2.0 * plant.esr_ohm))
            + v * plant.sc_max_current_a)  # fmt: skip
    share = float(np.sum(np.minimum(1.0, span * np.asarray(problem.stages.dt) / window)))
    lo, hi = GRID_BOUND_AUTO_RANGE
    cells = (GRID_BOUND_AUTO_PAIRS / max(share, 1e-12)) ** 0.5
    points = int(min(max(cells + 1.0, lo), hi, GRID_BOUND_MAX_CELLS / (problem.n + 1) + 1))
    return max(points - (1 - points % 2), 3)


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
                     passes: int = GRID_BOUND_PASSES, upper_bound_J: float | None = None):  # fmt: skip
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
        DP passes, each with the previous one's values as the potential, 1 .. 10.
    upper_bound_J : float, optional
        The objective of a known feasible trajectory [J]: the battery's SoC band is that of the
        trajectories no worse (soc_band). Default: the relaxation alone's plan
        (plan_upper_bound).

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
    from .relaxation import plan_upper_bound

    points = check_points("grid_lower_bound: points", points, allow_zero=False)
    if points == "auto":
        points = auto_points(problem)
    for name, val, lo_, hi_ in (("samples", samples, 3, 100_001), ("passes", passes, 1, 10)):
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
    key = ("grid_lower_bound", points, samples, passes, upper_bound_J)
    if key in problem.cache:
        return problem.cache[key]
    j_ub = plan_upper_bound(problem) if upper_bound_J is None else float(upper_bound_J)
    x, g, g2_down, g1, floor, per_stage = stage_arguments(problem, samples, j_ub)
    size = x.size + 2
    xs_all = np.empty(n_st * size)
    fs_all = np.empty(n_st * size)
    ps = np.empty(size)
    need_all = np.empty(n_st * size)
    off = np.arange(n_st, dtype=np.int64) * size
    cnt = np.zeros(n_st, dtype=np.int64)
    for k, (p_d, extra_x, extra_p, p_cut, kappa) in enumerate(per_stage):
        o = off[k]
        cnt[k] = _stage_samples(x, g, g2_down, g1, p_d, extra_x, extra_p, floor, p_cut, kappa,
                                xs_all[o:o + size], fs_all[o:o + size], ps,
                                need_all[o:o + size])  # fmt: skip
    bat = problem.battery
    s_lo, s_hi = soc_band(problem, j_ub)
    v2 = battery_kappa(bat, s_lo[:n_st], s_hi[:n_st])[1] ** 2
    if problem.wear_weight_j_per_pct > 0.0:
        qg, lg = _wear_cost_minorant(problem, np.sqrt(v2), GRID_BOUND_WEAR_SAMPLES)
    else:
        qg = lg = np.zeros((n_st, 0))
    plant = problem.plant
    e = np.linspace(plant.energy_min_j, plant.energy_upper_j, points)
    mids = 0.5 * (e[1:] + e[:-1])
    e_term = terminal_energy(problem) if problem.terminal_sc != "free" else -np.inf
    w_term = np.where(e[1:] >= e_term, 0.0, np.inf)
    dt = np.asarray(problem.stages.dt, dtype=float)
    wp = np.zeros((n_st + 1, cells))
    s = np.zeros((n_st + 1, cells))
    w = np.empty((n_st + 1, cells))
    # the first pass's potential: -|multiplier| of the SC energy balance that defines E_k in the
    # default bound's program (else the relaxation alone's), times E: the marginal value of SC
    # energy along the route
    lam = _multipliers(problem)
    if lam is not None:
        idx = np.clip(np.arange(n_st + 1) - 1, 0, lam.size - 1)
        s[1:n_st] = -lam[idx[1:n_st], None]
        wp[1:n_st] = s[1:n_st] * mids[None, :]
    best = -np.inf
    for _ in range(passes):
        _backward(e, mids, float(problem.e_sc_initial), dt, xs_all, fs_all, need_all, off, cnt,
                  float(problem.current_weight), v2, float(plant.capacitance_f), float(plant.esr_ohm),
                  float(plant.sc_max_current_a), w_term, wp, s, w, GRID_BOUND_MARGIN_W, qg,
                  lg)  # fmt: skip
        value = float(w[0, 0])
        if not np.isfinite(value):
            best = value if value == np.inf else best
            break
        best = max(best, value)
        phi = wp + w
        phi[0] = 0.0
        phi[n_st] = 0.0
        s = _slopes(phi, mids)
        wp = np.where(np.isfinite(phi), phi, 0.0)
        s = np.where(np.isfinite(s), s, 0.0)
    problem.cache[key] = best
    return best
