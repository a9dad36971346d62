"""A certified lower bound by dynamic programming over cells of SC energy, which sees what a
convex program cannot: the per-stage nonconvexity of the converter at light load
(formulations/convex.md section 9).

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
phi_0(E_0), so the bound holds for every phi), linear on each cell. The first pass takes
phi = 0; each further pass takes the value function the previous pass found, whose slope is
the marginal value of SC energy, so that what a move within a cell pair changes in the stage's
cost is paid back by the potential to first order. Every pass gives a bound; the largest is
returned.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ...errors import EmsoptError
from .band import battery_kappa, soc_band, terminal_energy
from .envelope import _stage_samples, stage_arguments

#: SC energy grid points (cells = points - 1)
GRID_BOUND_POINTS = 401
#: samples of the SC terminal power per stage (the converter's kinks added)
GRID_BOUND_SAMPLES = 201
#: passes (the first with no potential, each further one with the previous pass's values)
GRID_BOUND_PASSES = 1
#: the largest stages x cells the bound builds (three float arrays of that size)
GRID_BOUND_MAX_CELLS = 20_000_000
#: every stage's bound is lowered by this much power [W] times its duration (rounding)
GRID_BOUND_MARGIN_W = 1e-3


@njit(cache=True)
def _internal(x, v, r):
    """SC internal power [W] for terminal power x [W] at voltage v [V] (physics's chain)."""
    d = v * v - 4.0 * r * x
    if d < 0.0:
        d = 0.0
    return v * 2.0 * x / (v + d**0.5)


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
def _interval_min(a, b, xa, xb, v, r, xs, fs, need, n, c_i, v2, dt, sigma):
    """A lower bound on min over SC internal power xi in [a, b] (terminal power xa .. xb) of
    G(F(term(xi))) dt + sigma xi, piece by piece of the samples: on a piece F >= its chord less
    need_v (or F >= its right end where need_v is infinite), G of that is convex and
    nonincreasing in the terminal power, the terminal power is concave in xi, so the function
    is convex on the piece, bounded below by its two end tangents' crossing."""
    if n == 1 or xb <= xa:  # one sample (the only feasible terminal power) or a point
        f = fs[0]
        if n > 1:
            f0, slope = _piece_line(xs, fs, need, _piece_at(xs, n, xa))
            f = f0 + slope * xa
        g, _ = _g_hat(f, c_i, v2)
        return g * dt + min(sigma * a, sigma * b)
    best = np.inf
    w = _piece_at(xs, n, xa)
    while w < n - 1 and xs[w] < xb:
        pa = max(xa, xs[w])
        pb = min(xb, xs[w + 1])
        ia = a if pa == xa else _internal(pa, v, r)
        ib = b if pb == xb else _internal(pb, v, r)
        f0, slope = _piece_line(xs, fs, need, w)
        ha, da = _tangent_values(ia, pa, v, r, f0, slope, c_i, v2, dt, sigma)
        hb, db = _tangent_values(ib, pb, v, r, f0, slope, c_i, v2, dt, sigma)
        if da >= 0.0 or ib <= ia:
            m = ha
        elif db <= 0.0:
            m = hb
        else:  # the tangents at the ends cross inside: a convex function lies above both
            xc = (hb - ha + da * ia - db * ib) / (da - db)
            m = min(ha + da * (xc - ia), ha, hb)
        if m < best:
            best = m
        w += 1
    return best


@njit(cache=True)
def _part_min(a, b, v, r_sc, xs, fs, need, n, c_i, v2, dt, sigma):
    """_interval_min over SC internal power [a, b] (np.inf where empty), its terminal powers
    clipped to the samples' range (beyond it no plant decision is feasible)."""
    if a > b:
        return np.inf
    xa = a - r_sc * a * a / (v * v)
    xb = b - r_sc * b * b / (v * v)
    if xb < xs[0] or xa > xs[n - 1]:
        return np.inf
    if xa < xs[0]:
        xa = xs[0]
        a = _internal(xa, v, r_sc)
    if xb > xs[n - 1]:
        xb = xs[n - 1]
        b = _internal(xb, v, r_sc)
    return _interval_min(a, b, xa, xb, v, r_sc, xs, fs, need, n, c_i, v2, dt, sigma)


@njit(cache=True)
def _row_value(lo_i, hi_i, wp_i, s_i, mid_i, dt, xs, fs, need, n, c_i, v2, cap, r_sc, i_max, e,
               mids, w_next, wp_next, s_next):  # fmt: skip
    """The bound on the shifted cost from SC energy in [lo_i, hi_i] at a stage's start: the
    least over the next stage's cells j of the pair's stage bound plus w_next[j].

    The pair's shift is phi_k+1(E') - phi_k(E) = base + ds E - s' dt xi (E' = E - xi dt, ds
    = s' - s, s and s' the two cells' slopes); the least ds E over the start energies that
    the move xi allows (E in the cell and E - xi dt in cell j) is a hinge in xi, so each pair
    is bounded on the two sides of the hinge's kink."""
    v = (2.0 * hi_i / cap) ** 0.5  # the cell's highest voltage: the least SC loss
    xi_lo = -v * i_max
    xi_hi = min(v * i_max, v * v / (2.0 * r_sc))
    best = np.inf
    # the cells a move within [xi_lo, xi_hi] can reach (uniform cells; the exact test below)
    h = e[1] - e[0]
    j0 = max(int(np.floor((lo_i - xi_hi * dt - e[0]) / h)) - 1, 0)
    j1 = min(int(np.ceil((hi_i - xi_lo * dt - e[0]) / h)) + 1, mids.size)
    for j in range(j0, j1):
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
            low = _part_min(a, min(b, kink), v, r_sc, xs, fs, need, n, c_i, v2, dt, sigma)
            high = _part_min(max(a, kink), b, v, r_sc, xs, fs, need, n, c_i, v2, dt,
                             sigma + ds * dt) - ds * dt * kink  # fmt: skip
            val = base + ds * lo_i + min(low, high)
        else:  # the largest E: min(hi_i, hi_j + xi dt), the kink at (hi_i - hi_j) / dt
            kink = (hi_i - e[j + 1]) / dt
            low = _part_min(a, min(b, kink), v, r_sc, xs, fs, need, n, c_i, v2, dt,
                            sigma + ds * dt) - ds * dt * kink  # fmt: skip
            high = _part_min(max(a, kink), b, v, r_sc, xs, fs, need, n, c_i, v2, dt, sigma)
            val = base + ds * hi_i + min(low, high)
        if val < best:
            best = val
    return best


@njit(parallel=True, cache=True)
def _backward(e, mids, e0, dt, xs_all, fs_all, need_all, off, cnt, c_i, v2, cap, r_sc, i_max,
              w_term, wp, s, w, margin_w):  # fmt: skip
    """One pass: w[k, i] for k = N .. 1 over the cells, then w[0, 0] from the point e0."""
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
        if k == 0:
            w[0, 0] = _row_value(e0, e0, 0.0, 0.0, e0, dt[0], xs, fs, need, n, c_i, v2[0], cap,
                                 r_sc, i_max, e, mids, w[1], wp[1], s[1]) - low  # fmt: skip
            continue
        for i in prange(cells):
            w[k, i] = _row_value(e[i], e[i + 1], wp[k, i], s[k, i], mids[i], dt[k], xs, fs,
                                 need, n, c_i, v2[k], cap, r_sc, i_max, e, mids, w[k + 1],
                                 wp[k + 1], s[k + 1]) - low  # fmt: skip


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
    of SC energy (module docstring; formulations/convex.md section 9).

    Parameters
    ----------
    problem : PowerSplitProblem
        Without a wear weight (the wear's own nonconvexity is not bounded here yet).
    points : int, default GRID_BOUND_POINTS
        SC energy grid points over the problem's window (points - 1 cells), 3 .. 100 001.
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
        A wear weight, an argument out of range, or stages x cells above
        GRID_BOUND_MAX_CELLS.
    """
    from .relaxation import plan_upper_bound

    if problem.wear_weight_j_per_pct > 0.0:
        raise EmsoptError("grid_lower_bound: wear_weight_j_per_pct must be 0 (the wear's "
                          f"nonconvexity is not bounded by it), got {problem.wear_weight_j_per_pct}")  # fmt: skip
    for name, val, lo_, hi_ in (("points", points, 3, 100_001), ("samples", samples, 3, 100_001),
                                ("passes", passes, 1, 10)):  # fmt: skip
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
    plant = problem.plant
    e = np.linspace(plant.energy_min_j, plant.energy_upper_j, points)
    mids = 0.5 * (e[1:] + e[:-1])
    e_term = terminal_energy(problem) if problem.terminal_sc != "free" else -np.inf
    w_term = np.where(e[1:] >= e_term, 0.0, np.inf)
    dt = np.asarray(problem.stages.dt, dtype=float)
    wp = np.zeros((n_st + 1, cells))
    s = np.zeros((n_st + 1, cells))
    w = np.empty((n_st + 1, cells))
    # the first pass's potential: -|multiplier| of the relaxation alone's SC energy balance
    # that defines E_k, times E (the marginal value of SC energy along the route)
    lam = _multipliers(problem)
    if lam is not None:
        idx = np.clip(np.arange(n_st + 1) - 1, 0, lam.size - 1)
        s[1:n_st] = -lam[idx[1:n_st], None]
        wp[1:n_st] = s[1:n_st] * mids[None, :]
    best = -np.inf
    for _ in range(passes):
        _backward(e, mids, float(problem.e_sc_initial), dt, xs_all, fs_all, need_all, off, cnt,
                  float(problem.current_weight), v2, float(plant.capacitance_f), float(plant.esr_ohm),
                  float(plant.sc_max_current_a), w_term, wp, s, w, GRID_BOUND_MARGIN_W)  # fmt: skip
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
