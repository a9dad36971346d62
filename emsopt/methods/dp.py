"""``dp``: dynamic programming over the SC energy, exact on its grid (architecture.md section 4; the
mathematics, the battery iteration and the options: ``formulations/dp.md``).

The state is the SC energy on a uniform grid E_0..E_{G-1} over the problem's SC window. A
transition of stage k goes from grid point i to grid point j: that fixes the SC internal power
(E_i - E_j) / dt_k exactly; the plant's own physics then give, in the inverse direction, the SC
current and terminal power, the converter's bus power, the battery power (with friction braking
for what the battery cannot take) and its chemical power. A path of the DP is therefore a
trajectory of the plant. Infeasible transitions are masked (a state without a feasible path has
policy -1; no cost stands in for infinity); the band of j reachable from i follows from the
SC's energy window, current limit, real root and the converter's rating; the battery power
rises with j, so the scan of a row stops at the battery's discharge limit.

The battery's Voc and R depend on its SoC; the default 1-D DP evaluates them (and the
battery's limits) along a nominal SoC trajectory and iterates: solve, simulate, take the
simulated SoC as the new nominal, until the path stops changing. A last pass on a grid
``refine`` times finer keeps only a corridor of states around the chosen path (section 6b).
On long routes the coarse passes after the first and the pass on ``grid_points`` keep
corridors around the path before, too (``fine_corridor``, section 6c).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from .._validate import _short, integer
from ..ageing import wear_args, wear_cost
from ..errors import InfeasibleProblemError, InvalidParameterError
from ..physics import (
    COL,
    _source_current,
    battery_power_limits,
    converter_sc_power,
    sc_bus_request,
)
from ..policy import Plan
from ..progress import Progress, resolve
from . import register

#: relative margin kept below the battery's discharge limit, so that rounding in the plant
#: never turns a DP transition at the limit into a shortfall
BATTERY_MARGIN = 1e-9


# ----------------------------------------------------------------------------------------------
# Compiled kernels
# ----------------------------------------------------------------------------------------------
@njit(cache=True)
def sc_power_caps(ei, c, r_sc, i_max, psc_lo, psc_hi):
    """The SC internal power interval [W] at energy ei [J] that does not depend on the stage:
    current limit, real root and converter rating (psc_lo, psc_hi: its SC-side powers)."""
    v = math.sqrt(2.0 * ei / c)
    hi = min(v * i_max, v * v / (2.0 * r_sc), v * _source_current(psc_hi, v, r_sc))
    lo = max(-v * i_max, v * _source_current(psc_lo, v, r_sc))
    return lo, hi


@njit(cache=True)
def band_from_caps(ei, dt, e_lo, de, g, e_min, e_max, cap_lo, cap_hi):
    """Grid indices [j0, j1] reachable in a stage of dt [s] from energy ei [J]: the energy
    window and the caps of sc_power_caps; j0 > j1 when none."""
    pi_hi = min((ei - e_min) / dt, cap_hi)
    pi_lo = max((ei - e_max) / dt, cap_lo)
    if pi_hi < pi_lo:
        return 1, 0
    j0 = math.ceil((ei - pi_hi * dt - e_lo) / de - 1e-9)
    j1 = math.floor((ei - pi_lo * dt - e_lo) / de + 1e-9)
    return max(j0, 0), min(j1, g - 1)


@njit(cache=True)
def sc_band(ei, dt, e_lo, de, g, c, r_sc, e_min, e_max, i_max, psc_lo, psc_hi):
    """Grid indices [j0, j1] the SC can reach in one stage of duration dt [s] from energy ei [J]
    (energy window, current limit, real root, converter rating); j0 > j1 when none."""
    cap_lo, cap_hi = sc_power_caps(ei, c, r_sc, i_max, psc_lo, psc_hi)
    return band_from_caps(ei, dt, e_lo, de, g, e_min, e_max, cap_lo, cap_hi)


@njit(cache=True)
def transition_bus_power(ei, ej, dt, c, r_sc, p_bp, eta):
    """Bus-side converter power [W] of the transition ei -> ej [J] in a stage of dt [s]: the
    plant's inverse of its SC internal power (physics.sc_bus_request)."""
    return sc_bus_request((ei - ej) / dt, ei, c, r_sc, p_bp, eta)


@njit(cache=True)
def best_transition(
    ei, j0, j1, grid, dt, p_d, brake_cap, voc, rb, pb_lo, pb_hi, c_i, wear, c, r_sc, p_bp, eta,
    cost_next, valid_next,
):  # fmt: skip
    """Best next grid index from energy ei over j0..j1: (cost, j, transitions evaluated);
    j = -1 when no transition is feasible. Stage cost = (Voc I_B + c_I I_B^2) dt plus w times
    the battery's wear (wear_cost, unless ``wear`` is None)."""
    inv_dt = 1.0 / dt
    best = 0.0
    best_j = -1
    evaluated = 0
    for j in range(j0, j1 + 1):
        if not valid_next[j]:
            continue
        p = (ei - grid[j]) * inv_dt
        pcv = sc_bus_request(p, ei, c, r_sc, p_bp, eta)
        pb = p_d - pcv
        if pb > pb_hi:  # P_B rises with j: no later j is feasible either
            break
        evaluated += 1
        if pb < pb_lo:  # regeneration the battery cannot take goes to the friction brakes
            if pb_lo - pb > brake_cap:
                continue
            pb = pb_lo
        ib = _source_current(pb, voc, rb)
        cost = (voc * ib + c_i * ib * ib) * dt + cost_next[j]
        if wear is not None:  # a compile-time branch: None compiles without the term
            cost += wear_cost(ib, dt, wear)
        if best_j < 0 or cost < best:
            best = cost
            best_j = j
    return best, best_j, evaluated


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _battery_cost(pb, pb_lo, pb_hi, brake_cap, voc, voc2, four_r, inv_2r, c_i, wear, dt):
    """Stage cost (Voc I_B + c_I I_B^2) dt (plus w times the wear unless ``wear`` is None) at
    battery power pb, the brakes taking what the battery cannot (+inf where the battery
    cannot supply pb or the brakes cannot take it)."""
    pb_eff = max(pb, pb_lo)
    ib = (voc - math.sqrt(max(voc2 - four_r * pb_eff, 0.0))) * inv_2r
    bad = (pb > pb_hi) | (pb_lo - pb > brake_cap)
    cost = (voc * ib + c_i * ib * ib) * dt
    if wear is not None:  # a compile-time branch: None compiles without the term
        cost += wear_cost(ib, dt, wear)
    return np.inf if bad else cost


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def best_transition_fast(
    ei, j0, j1, grid, dt, p_d, brake_cap, voc, rb, pb_lo, pb_hi, c_i, wear, c, r_sc,
    seg_s, seg_b, seg_inv_b, seg_inv_2s, seg_t_dis, seg_t_chg, pt_dis, pt_chg, psc_need,
    psc_allow, cost_next_inf, work, w0=0,
):  # fmt: skip
    """best_transition with the same mathematics, arranged for SIMD: the row is cut where the
    SC power changes sign and where the converter map changes segment (P_sc is monotone in j),
    so each piece is a branch-free loop with constant coefficients; the battery's chemical
    power is Voc (Voc - sqrt(Voc^2 - 4 R P_B)) / (2R). ``cost_next_inf`` is the next stage's
    cost-to-go with +inf at states without a feasible path (a mask, not a penalty).
    psc_need / psc_allow: the SC terminal power at which the battery reaches its discharge
    limit / the brakes their capacity (stage constants); j outside them is cut from the row
    (one index of slack; the exact test stays in the loop). pt_dis / pt_chg: the SC internal
    power at each segment's end for this energy (row_thresholds), which cut the row.
    ``work``: scratch for the row's costs, entry j - w0 for column j (j0 - w0 .. j1 - w0)."""
    v2 = 2.0 * ei / c
    v = math.sqrt(v2)
    de = (grid[-1] - grid[0]) / (grid.size - 1)  # as SCGrid.resolution_j
    # battery discharge limit: P_sc >= psc_need  <=>  j <= ... (nan: cannot bind)
    if psc_need == psc_need:
        p_need = v * _source_current(psc_need, v, r_sc)
        j1 = min(j1, int(math.floor((ei - p_need * dt - grid[0]) / de)) + 1)
    # brake capacity: P_sc <= psc_allow  <=>  j >= ... (nan: cannot bind)
    if psc_allow == psc_allow:
        p_allow = v * _source_current(psc_allow, v, r_sc)
        j0 = max(j0, int(math.ceil((ei - p_allow * dt - grid[0]) / de)) - 1)
    if j1 < j0:
        return 0.0, -1, 0
    k_r = r_sc / v2
    inv_dt = 1.0 / dt
    inv_2r = 0.5 / rb
    voc2 = voc * voc
    four_r = 4.0 * rb
    nseg = seg_s.size
    # index where the SC power changes sign: E_j <= ei discharges
    jz = min(j1, int(math.floor((ei - grid[0]) / de + 1e-12)))
    # --- discharge side, segment by segment (P_sc falls as j rises) ---------------------
    hi = jz
    for m in range(nseg):
        if hi < j0:
            break
        t = seg_t_dis[m] if m < nseg - 1 else np.inf
        # j with P_sc(j) <= t: E_j >= ei - p_t dt
        if t == np.inf:
            lo = j0
        else:
            lo = max(j0, int(math.ceil((ei - pt_dis[m] * dt - grid[0]) / de - 1e-12)))
        lo = min(lo, hi + 1)
        # segment m serves P_sc in (t_{m-1}, t_m]: j in [jm_lo, ...]; we walk from hi down
        s_m, b_m = seg_s[m], seg_b[m]
        for j in range(lo, hi + 1):
            p = (ei - grid[j]) * inv_dt
            psc = p - k_r * p * p
            pcv = psc * b_m / (1.0 - s_m * psc)
            work[j - w0] = _battery_cost(p_d - pcv, pb_lo, pb_hi, brake_cap, voc, voc2, four_r,
                                         inv_2r, c_i, wear, dt) + cost_next_inf[j]  # fmt: skip
        hi = lo - 1
    # --- charge side (P_sc < 0), |P_sc| rises with j --------------------------------------
    lo = max(j0, jz + 1)
    for m in range(nseg):
        if lo > j1:
            break
        t = seg_t_chg[m] if m < nseg - 1 else np.inf
        if t == np.inf:
            hi = j1
        else:  # pt_chg[m]: the internal power (< 0) at P_sc = -t
            hi = min(j1, int(math.floor((ei - pt_chg[m] * dt - grid[0]) / de + 1e-12)))
        hi = max(hi, lo - 1)
        s_m, b_m, ib_m, i2s_m = seg_s[m], seg_b[m], seg_inv_b[m], seg_inv_2s[m]
        flat = s_m == 0.0
        for j in range(lo, hi + 1):
            p = (ei - grid[j]) * inv_dt
            a = k_r * p * p - p  # -P_sc > 0
            if flat:
                pcv = -a * ib_m
            else:
                pcv = -(math.sqrt(b_m * b_m + 4.0 * s_m * a) - b_m) * i2s_m
            work[j - w0] = _battery_cost(p_d - pcv, pb_lo, pb_hi, brake_cap, voc, voc2, four_r,
                                         inv_2r, c_i, wear, dt) + cost_next_inf[j]  # fmt: skip
        lo = hi + 1
    best, best_j = row_argmin(work, j0 - w0, j1 - w0)
    return best, (best_j + w0 if best_j >= 0 else -1), j1 - j0 + 1


@njit(cache=True)
def row_argmin(work, j0, j1):
    """(min, first index of it) of work[j0..j1]; (inf, -1) when all are +inf. Four running
    (min, index) pairs in step: independent chains of compares and selects the CPU overlaps."""
    b0 = b1 = b2 = b3 = np.inf
    i0 = i1 = i2 = i3 = -1
    j = j0
    while j + 3 <= j1:
        x0, x1, x2, x3 = work[j], work[j + 1], work[j + 2], work[j + 3]
        c0, c1, c2, c3 = x0 < b0, x1 < b1, x2 < b2, x3 < b3
        b0 = x0 if c0 else b0
        i0 = j if c0 else i0
        b1 = x1 if c1 else b1
        i1 = j + 1 if c1 else i1
        b2 = x2 if c2 else b2
        i2 = j + 2 if c2 else i2
        b3 = x3 if c3 else b3
        i3 = j + 3 if c3 else i3
        j += 4
    best, bi = np.inf, -1
    while j <= j1:
        if work[j] < best:
            best, bi = work[j], j
        j += 1
    # the smallest value; among equal ones the first index
    for bb, ii in ((b0, i0), (b1, i1), (b2, i2), (b3, i3)):
        if ii >= 0 and (bb < best or (bb == best and ii < bi)):
            best, bi = bb, ii
    return best, bi


@njit(cache=True)
def row_thresholds(energies, c, r_sc, seg_t_dis, seg_t_chg):
    """Per energy (rows) and converter segment: the SC internal power at the segment's upper
    end when discharging (P_sc = t_dis) and charging (P_sc = -t_chg). Stage-independent."""
    nseg = seg_t_dis.size
    dis = np.zeros((energies.size, nseg))
    chg = np.zeros((energies.size, nseg))
    for i in range(energies.size):
        v = math.sqrt(2.0 * energies[i] / c)
        for m in range(nseg - 1):
            dis[i, m] = v * _source_current(seg_t_dis[m], v, r_sc)
            chg[i, m] = v * _source_current(-seg_t_chg[m], v, r_sc)
    return dis, chg


@njit(cache=True)
def battery_cuts(p_d, pb_lo, pb_hi, brake_cap, p_bp, eta):
    """Stage constants: the SC terminal power below which the battery would exceed its
    discharge limit, and above which the brakes could not take what the battery cannot; NaN
    where the converter's rating already keeps the SC inside (the cut cannot bind)."""
    p_rated = p_bp[-1]
    need = converter_sc_power(p_d - pb_hi, p_bp, eta) if p_d - pb_hi > -p_rated else np.nan
    allow = p_d - pb_lo + brake_cap
    allow = converter_sc_power(allow, p_bp, eta) if allow < p_rated else np.nan
    return need, allow


@njit(cache=True, parallel=True)
def backward_pass(
    k_first, k_last, grid, reach_lo, reach_hi, dt, p_d, brake_cap, voc, rb, pb_lo, pb_hi, c_i,
    wear, c, r_sc, e_min, e_max, i_max, psc_lo, psc_hi, p_bp, eta, seg, pt_dis, pt_chg, cap_lo,
    cap_hi, cost, valid, policy, cost_map, k_off, compact,
):  # fmt: skip
    """Stages k_last .. k_first (backward) for every grid state within the forward-reachable
    range [reach_lo[k], reach_hi[k]] (rows in parallel threads). ``cost`` and ``valid`` hold
    the cost-to-go of stage k_last + 1 on entry and of stage k_first on exit;
    ``policy[k - k_off, i]`` gets the best next index (-1: no feasible path), or
    ``policy[k - k_off, i - reach_lo[k]]`` when ``compact`` (a corridor's rows only);
    ``cost_map[k - k_off]`` the cost-to-go when it has rows. ``seg`` holds the converter's
    segment coefficients (SCGrid.seg). Returns the transitions evaluated."""
    g = grid.size
    de = (grid[-1] - grid[0]) / (grid.size - 1)  # as SCGrid.resolution_j
    store = cost_map.shape[0] > 0
    nxt = np.empty(g)
    best_row = np.empty(g)
    best_j = np.empty(g, dtype=np.int64)
    evaluated = 0
    v_lo, v_hi = g, -1  # the next stage's states with a feasible path lie in [v_lo, v_hi]
    for i in range(g):
        if valid[i]:
            v_lo = min(v_lo, i)
            v_hi = max(v_hi, i)
    for k in range(k_last, k_first - 1, -1):
        # only [v_lo, v_hi] is read (the rows' columns are cut to it) and reset: a corridor's
        # stage costs its width here, not the grid's
        for i in range(v_lo, v_hi + 1):
            nxt[i] = cost[i] if valid[i] else np.inf
        need, allow = battery_cuts(p_d[k], pb_lo[k], pb_hi[k], brake_cap[k], p_bp, eta)
        lo_k, hi_k = reach_lo[k], reach_hi[k]
        count = 0
        for i in prange(lo_k, hi_k + 1):
            j0, j1 = band_from_caps(grid[i], dt[k], grid[0], de, g, e_min, e_max, cap_lo[i],
                                    cap_hi[i])  # fmt: skip
            j0, j1 = max(j0, v_lo), min(j1, v_hi)
            best, bj, n_eval = best_transition_fast(
                grid[i], j0, j1, grid, dt[k], p_d[k], brake_cap[k], voc[k], rb[k], pb_lo[k],
                pb_hi[k], c_i, wear, c, r_sc, seg[0], seg[1], seg[2], seg[3], seg[4], seg[5],
                pt_dis[i], pt_chg[i], need, allow, nxt, np.empty(max(j1 - j0 + 1, 1)), j0,
            )  # fmt: skip
            count += n_eval
            best_row[i] = best
            best_j[i] = bj
        evaluated += count
        # loops, not array expressions: numba makes each of those a parallel region of its own,
        # and waking the threads (OpenMP, waiting passively) two more times a stage made a
        # coarse pass 2.3x slower (BENCHMARKS.md, dp)
        col0 = lo_k if compact else 0
        for i in range(v_lo, v_hi + 1):
            valid[i] = False
        for i in range(policy.shape[1]):
            policy[k - k_off, i] = -1
        v_lo, v_hi = g, -1
        for i in range(lo_k, hi_k + 1):
            if best_j[i] >= 0:
                cost[i] = best_row[i]
                valid[i] = True
                policy[k - k_off, i - col0] = best_j[i]
                v_lo = min(v_lo, i)
                v_hi = max(v_hi, i)
        if store:
            for i in range(g):
                cost_map[k - k_off, i] = cost[i] if valid[i] else np.nan
    return evaluated


@njit(cache=True)
def forward_reach(e0, k0, n, grid, dt, c, r_sc, e_min, e_max, i_max, psc_lo, psc_hi,
                  reach_lo, reach_hi, keep_lo=None, keep_hi=None):  # fmt: skip
    """Grid index range each stage k0+1 .. n can reach from energy e0 at stage k0 (SC limits
    only); entries k0+1 .. n of reach_lo / reach_hi are written. ``keep_lo`` / ``keep_hi``
    (per stage, optional): the states kept (a corridor), which the ranges are cut to, so that
    a stage costs the corridor's width, not the reach's."""
    g = grid.size
    de = (grid[-1] - grid[0]) / (grid.size - 1)  # as SCGrid.resolution_j
    lo, hi = sc_band(e0, dt[k0], grid[0], de, g, c, r_sc, e_min, e_max, i_max, psc_lo, psc_hi)
    reach_lo[k0 + 1] = lo
    reach_hi[k0 + 1] = hi
    for k in range(k0 + 1, n + 1):
        if keep_lo is not None:
            reach_lo[k] = max(reach_lo[k], keep_lo[k])
        if keep_hi is not None:
            reach_hi[k] = min(reach_hi[k], keep_hi[k])
        if k == n:
            break
        new_lo, new_hi = g, -1
        for i in range(reach_lo[k], reach_hi[k] + 1):
            j0, j1 = sc_band(grid[i], dt[k], grid[0], de, g, c, r_sc, e_min, e_max, i_max,
                             psc_lo, psc_hi)  # fmt: skip
            if j0 <= j1:
                new_lo = min(new_lo, j0)
                new_hi = max(new_hi, j1)
        reach_lo[k + 1] = new_lo
        reach_hi[k + 1] = new_hi


# ----------------------------------------------------------------------------------------------
# The DP on a problem
# ----------------------------------------------------------------------------------------------
def converter_segments(p_bp, eta):
    """Per segment m of the converter map (eta linear in |P_cv| between breakpoints m and m+1,
    constant beyond the last): slope s, intercept b (eta = b + s |P_cv|), 1/b, 1/(2s) (0 where
    flat), and the SC-side power at the segment's upper end when discharging (p/eta) and
    charging (p eta)."""
    s = np.diff(eta) / np.diff(p_bp)
    b = eta[:-1] - s * p_bp[:-1]
    s = np.append(s, 0.0)
    b = np.append(b, eta[-1])
    inv_2s = np.where(s != 0.0, 0.5 / np.where(s != 0.0, s, 1.0), 0.0)
    t_dis = np.append(p_bp[1:] / eta[1:], np.inf)
    t_chg = np.append(p_bp[1:] * eta[1:], np.inf)
    return s, b, 1.0 / b, inv_2s, t_dis, t_chg


def energy_grid(problem, points: int) -> np.ndarray:
    """The uniform SC energy grid [J] of about ``points`` points over the window, with the
    initial energy and the terminal target on it exactly (issue 12): the initial energy is a
    grid point, and so is the window's bottom (``sustain``, whose target is the initial energy,
    and ``free``, whose target is the bottom) or its top (``full``); the other end of the
    window lies less than one spacing beyond the last grid point. A target off the grid made
    every DP path end above it and pay for energy it did not need (dp up to 0.11 % worse than
    battery_only), and a start off the grid could leave no grid point within a short stage's
    reach."""
    sc = problem.supercapacitor
    lo, hi, e0 = sc.energy_min_j, sc.energy_upper_j, problem.e_sc_initial
    if e0 <= lo or e0 >= hi:
        return np.linspace(lo, hi, points)
    top = problem.terminal_sc == "full"
    span = hi - e0 if top else e0 - lo  # the anchored side, from e0 to its window end
    plain = (hi - lo) / (points - 1)
    # n1 steps over the anchored side: the spacing stays within 0.5..1.5 x the plain one (a
    # start within half a spacing of its end is the grid's end itself: n1 = 0), so the grid
    # has at most about 2 points per plain one whatever the start (no unbounded grid)
    n1 = min(round(span / plain), points - 1)
    h = span / n1 if n1 > 0 else plain
    n2 = max(0, math.floor((hi - lo - span) / h + 1e-9))  # the other side: what fits
    steps = np.arange(-n1, n2 + 1) if not top else np.arange(-n2, n1 + 1)
    grid = e0 + h * steps
    if top:
        grid[n2] = e0  # exact, not rounded
        if n1 > 0:
            grid[-1] = hi
        grid[0] = max(grid[0], lo)
    else:
        grid[n1] = e0
        if n1 > 0:
            grid[0] = lo
        grid[-1] = min(grid[-1], hi)
    return grid


class SCGrid:
    """The SC energy grid of a problem and its constant SC/converter arguments."""

    def __init__(self, problem, points: int, *, rows: int | None = None):
        """``rows``: the states a stage keeps at most (a corridor's width; default ``points``),
        which with the stages sizes the DP's tables and is checked against MAX_DP_CELLS."""
        from ..limits import MAX_DP_CELLS, check_size

        sc = problem.supercapacitor
        points = integer("dp: grid_points", points, minimum=3)
        rows = points if rows is None else min(rows, points)
        check_size("dp: grid_points", rows * problem.n, MAX_DP_CELLS, "DP cells",
                   f"{rows:,} points x {problem.n:,} stages; give fewer grid points")  # fmt: skip
        self.e = energy_grid(problem, points)
        self.points = int(self.e.size)
        conv = problem.powertrain.converter
        p_bp, eta, p_rated = conv.kernel_args()
        self.sc_args = (
            sc.capacitance_f, sc.esr_ohm, sc.energy_min_j, sc.energy_upper_j, sc.max_current_a,
            converter_sc_power(-p_rated, p_bp, eta), converter_sc_power(p_rated, p_bp, eta),
        )  # fmt: skip
        self.conv_args = (p_bp, eta)
        self.seg = converter_segments(p_bp, eta)
        self.thresholds = row_thresholds(self.e, sc.capacitance_f, sc.esr_ohm, self.seg[4],
                                         self.seg[5])  # fmt: skip
        # the spacing from the ends: e[1] - e[0] carries the rounding of e[0] and e[1], which
        # over 8,000 spacings moved the top end by 1e-8 of a spacing, past the bands'
        # tolerance (1e-9), and left no path to a 'full' terminal target
        self.resolution_j = (self.e[-1] - self.e[0]) / (self.points - 1)
        caps = [sc_power_caps(e, *self.sc_args[:2], *self.sc_args[4:]) for e in self.e]
        self.caps = (np.array([x[0] for x in caps]), np.array([x[1] for x in caps]))

    def row_thresholds(self, e: float):
        """row_thresholds of one energy (off the grid): two arrays, one entry per segment."""
        dis, chg = row_thresholds(np.array([float(e)]), *self.sc_args[:2], self.seg[4],
                                  self.seg[5])  # fmt: skip
        return dis[0], chg[0]

    def terminal_valid(self, problem) -> np.ndarray:
        tol = 1e-9 * problem.supercapacitor.energy_max_j
        return self.e >= problem.e_sc_terminal_min - tol


def battery_along(problem, soc_nominal, k0: int = 0, k_end: int | None = None):
    """Battery Voc, R and terminal power limits per stage at the nominal SoC (the discharge
    limit lowered by BATTERY_MARGIN): arrays over all stages, filled for k0 .. k_end - 1 from
    ``soc_nominal`` (one SoC per stage of that window, or one for all of it)."""
    bat = problem.battery
    st = problem.stages
    k_end = st.n if k_end is None else k_end
    soc = np.broadcast_to(np.asarray(soc_nominal, dtype=float), (k_end - k0,))
    voc, rb, lo, hi = (np.zeros(st.n) for _ in range(4))
    voc[k0:k_end] = bat.ocv(soc)
    rb[k0:k_end] = bat.resistance(soc)
    for m in range(k_end - k0):
        k = k0 + m
        lo[k], hi[k], _, _ = battery_power_limits(
            soc[m], st.dt[k], voc[k], rb[k], bat.capacity_as, bat.max_discharge_current_a,
            bat.max_charge_current_a, bat.soc_min, bat.soc_max,
        )  # fmt: skip
    hi -= BATTERY_MARGIN * np.abs(hi)
    return voc, rb, lo, hi


def _convex_nominal(problem):
    """The battery SoC along the relaxation alone's plan simulated in the plant (the default
    bound's first pass, convex.relaxation_plan): a nominal SoC for a first pass whose
    battery-only nominal left no feasible path (a battery that battery-only would empty,
    which the SC's help spares). Raises InfeasibleProblemError where the relaxation proves
    the problem infeasible."""
    from .convex import relaxation_plan

    return relaxation_plan(problem).soc[:-1]


def solve_on_grid(problem, grid: SCGrid, battery, *, k0=0, e0=None, k_end=None,
                  terminal_valid=None, store_maps=False, progress=None,
                  corridor=None):  # fmt: skip
    """One DP over stages k0 .. k_end - 1 from SC energy e0 (default: the problem's start) to
    the terminal mask at k_end (default: the problem's terminal condition at the route's end).
    ``corridor``: None (every reachable state) or two integer arrays (lo, hi) over stages
    0 .. k_end: the grid indices each stage's states are kept within (the refinement pass).

    Returns a dict: path (grid indices of stages k0+1 .. k_end), P_cv per stage, cost (the DP's
    cost from e0), policy (row k - k0 for stage k; int16/int32, -1 where no feasible path; with
    a corridor, column i - lo[k] for state i),
    transitions, optional cost_map (row k - k0: the cost-to-go of stage k, NaN where no
    feasible path; row 0 stays NaN: stage k0 starts from e0). Raises InfeasibleProblemError
    naming the stage where the grid or the terminal condition leaves no feasible path."""
    st = problem.stages
    n = st.n if k_end is None else k_end
    e0 = problem.e_sc_initial if e0 is None else e0
    voc, rb, pb_lo, pb_hi = battery
    wear = wear_args(problem)
    g = grid.points
    c, r_sc = grid.sc_args[0], grid.sc_args[1]
    p_bp, eta = grid.conv_args
    dtype = np.int16 if g < 32767 else np.int32
    reach_lo = np.zeros(n + 1, dtype=np.int64)
    reach_hi = np.full(n + 1, -1, dtype=np.int64)
    compact = corridor is not None
    if compact:  # the rows kept: the corridor within the reachable range
        forward_reach(e0, k0, n, grid.e, st.dt, *grid.sc_args, reach_lo, reach_hi,
                      np.asarray(corridor[0], dtype=np.int64),
                      np.asarray(corridor[1], dtype=np.int64))  # fmt: skip
    else:
        forward_reach(e0, k0, n, grid.e, st.dt, *grid.sc_args, reach_lo, reach_hi)
    width = int(max((reach_hi - reach_lo)[k0 + 1 : n].max(initial=0), 0)) + 1 if compact else g
    policy = np.full((n - k0, width), -1, dtype=dtype)
    cost = np.zeros(g)
    valid = grid.terminal_valid(problem) if terminal_valid is None else terminal_valid.copy()
    cost_map = np.full((n - k0 + 1, g) if store_maps else (0, g), np.nan)
    if store_maps:
        cost_map[n - k0] = np.where(valid, 0.0, np.nan)
    evaluated = 0
    chunk = 100
    bar = progress or Progress(n - k0, "dp", False)
    try:  # a stage with no path raises: end the progress line first
        last = n - 1
        while last > k0:
            first = max(k0 + 1, last - chunk + 1)
            evaluated += backward_pass(
                first, last, grid.e, reach_lo, reach_hi, st.dt, st.P_D, st.brake_cap, voc, rb,
                pb_lo, pb_hi, problem.current_weight, wear, *grid.sc_args, p_bp, eta, grid.seg,
                *grid.thresholds, *grid.caps, cost, valid, policy, cost_map, k0, compact,
            )  # fmt: skip
            if not valid[reach_lo[first] : reach_hi[first] + 1].any():
                _no_path(problem, grid, policy, reach_lo, reach_hi, first, last, k0, compact)
            bar.update(n - first)
            last = first - 1
        # stage k0 from the exact initial energy
        j0, j1 = sc_band(e0, st.dt[k0], grid.e[0], grid.resolution_j, g, *grid.sc_args)
        best, bj, n_eval = best_transition_fast(
            e0, j0, j1, grid.e, st.dt[k0], st.P_D[k0], st.brake_cap[k0], voc[k0], rb[k0],
            pb_lo[k0], pb_hi[k0], problem.current_weight, wear, c, r_sc, *grid.seg,
            *grid.row_thresholds(e0),
            *battery_cuts(st.P_D[k0], pb_lo[k0], pb_hi[k0], st.brake_cap[k0], p_bp, eta),
            np.where(valid, cost, np.inf), np.empty(g),
        )  # fmt: skip
        evaluated += n_eval
        bar.update(n - k0)
        if bj < 0:
            _no_path(problem, grid, policy, reach_lo, reach_hi, k0, n - 1, k0, compact,
                     initial=True)  # fmt: skip
    except BaseException:
        bar.close()
        raise
    path = np.empty(n - k0, dtype=np.int64)
    path[0] = bj
    for k in range(k0 + 1, n):
        col0 = reach_lo[k] if compact else 0
        path[k - k0] = policy[k - k0, path[k - k0 - 1] - col0]
    energies = np.concatenate(([e0], grid.e[path]))
    p_cv = np.array([
        transition_bus_power(energies[m], energies[m + 1], st.dt[k0 + m], c, r_sc, p_bp, eta)
        for m in range(n - k0)
    ])  # fmt: skip
    out = {"path": path, "P_cv": p_cv, "cost": best, "policy": policy, "transitions": evaluated}
    if store_maps:
        out["cost_map"] = cost_map
    return out


def _no_path(problem, grid, policy, reach_lo, reach_hi, first, last, k0, compact=False,
             initial=False):  # fmt: skip
    """Raise InfeasibleProblemError naming the stage where the path breaks: the latest stage
    whose reachable states have no feasible path on (a stage's transitions cannot reach the
    states of the next stage that still lead to the terminal condition), or k0 when only the
    initial state's own transitions fail."""
    stage = k0
    if not initial:
        stage = first
        for k in range(last, first - 1, -1):
            lo, hi = reach_lo[k], reach_hi[k]
            col0 = lo if compact else 0
            if lo > hi or not (policy[k - k0, lo - col0 : hi - col0 + 1] >= 0).any():
                stage = k
                break
    raise InfeasibleProblemError(
        f"dp: with {grid.points} grid points ({grid.resolution_j / 3.6e3:.3g} Wh apart) no SC "
        f"state reachable at stage {stage} has a feasible path to the terminal condition "
        f"'{problem.terminal_sc}' (E >= {problem.e_sc_terminal_min / 3.6e3:.4g} Wh at the end); "
        "use a finer grid (grid_points) or a looser terminal condition (terminal_sc)"
    )


def _improves(new, old, fewer_clipped=False) -> bool:
    """Whether a pass's plan (a history entry) is kept over ``old``'s: feasible where that
    was, and either fewer clipped stages at no more cost (``fewer_clipped``: a repair) or a
    lower cost with no more clipped stages (a refinement)."""
    if new["feasible"] < old["feasible"]:
        return False
    if fewer_clipped:
        return (new["simulated_J"] <= old["simulated_J"]
                and new["clipped_stages"] < old["clipped_stages"])  # fmt: skip
    return (new["simulated_J"] < old["simulated_J"]
            and new["clipped_stages"] <= old["clipped_stages"])  # fmt: skip


#: the refined grid's points at most (refine is lowered to stay within it)
MAX_REFINED_POINTS = 100_001
#: corridor passes at most: each is centred on the path of the one before
MAX_REFINE_PASSES = 3


def _refine(problem, grid, sol, ref, factor, radius, rtol, progress):
    """The refinement (formulations/dp.md, section 6b): the DP again on a grid ``factor``
    times finer, its states kept within ``radius`` spacings of ``grid`` around the path of
    ``sol`` (a fine pass; ``ref`` its history entry), along the battery SoC that path had in the
    plant (_corridor_passes). Returns ([(history entry, solution) per corridor pass], the
    refined grid's points), ([], None) where the refined grid would be no finer or the tables
    too large."""
    from ..errors import EmsoptError
    from ..simulate import simulate

    factor = min(factor, (MAX_REFINED_POINTS - 1) // (grid.points - 1))
    if factor < 2:
        return [], None
    width = 2 * radius * factor + 3  # rows a stage keeps at most
    try:
        fine = SCGrid(problem, (grid.points - 1) * factor + 1, rows=width)
    except EmsoptError:  # more cells than the limit allows: no refinement
        return [], None
    soc = simulate(problem, Plan(sol["P_cv"])).soc[:-1]
    steps = _corridor_passes(problem, fine, grid.e[sol["path"]], soc,
                             radius * grid.resolution_j, ref, rtol, progress,
                             f"dp refinement {{}} ({fine.points} points, +-{radius} spacings)")  # fmt: skip
    return steps, (fine.points if steps else None)  # None: no pass ran (as the doc says)


def _corridor_passes(problem, grid, path_e, soc, half, ref, rtol, progress, label, expand=False):
    """DP passes on ``grid`` keeping at each stage only the states within ``half`` [J] of the
    path ``path_e`` (SC energies at stages 1 .. N), along the battery SoC ``soc``; a plan the
    plant clips is repaired on windows inside the corridor (as build repairs a full pass); the
    corridor is centred on each new path while that path meets its edge and gains more than
    rtol over the pass before (``ref``: the history entry of the plan the first pass starts
    from), MAX_REFINE_PASSES at most. ``label``: the progress bar's, ``{}`` the pass's number;
    ``expand``: each solution's policy as a full table (stages x grid, -1 outside the
    corridor). Returns [(history entry, solution)], empty where the first pass has no path."""
    n = problem.n
    half = half * (1.0 + 1e-12)
    steps = []
    for it in range(MAX_REFINE_PASSES):
        lo = np.zeros(n + 1, dtype=np.int64)
        hi = np.full(n + 1, grid.points - 1, dtype=np.int64)
        lo[1:] = np.searchsorted(grid.e, path_e - half, "left")
        hi[1:] = np.searchsorted(grid.e, path_e + half, "right") - 1
        bar = Progress(n, label.format(it + 1), progress)
        battery = battery_along(problem, soc)
        try:
            new = solve_on_grid(problem, grid, battery, corridor=(lo, hi), progress=bar)
        except InfeasibleProblemError:  # the corridor's points miss a narrow passage
            break
        new["battery"] = battery
        if expand:
            new["policy"] = _full_policy(new["policy"], lo, grid.points)
        entry, sim = _pass_entry(problem, grid, new)
        steps.append((entry, new))
        if entry["clipped_stages"]:  # repaired on windows as a full pass is (build)
            window = _window_repair(problem, grid, new, sim.soc[:-1], corridor=(lo, hi))
            if window is not None:
                w_entry, w_sim = _pass_entry(problem, grid, window)
                steps.append((dict(w_entry, repair="windows", windows=window["windows"]), window))
                if _improves(w_entry, entry, fewer_clipped=True):
                    entry, new, sim = w_entry, window, w_sim
        gain = ref["simulated_J"] - entry["simulated_J"]
        edge = _meets_edge(new["path"], lo, hi, grid.points)
        if not _improves(entry, ref) or gain <= rtol * abs(ref["simulated_J"]) or not edge:
            break
        ref, path_e, soc = entry, grid.e[new["path"]], sim.soc[:-1]
    return steps


def _full_policy(compact, lo, points):
    """A corridor pass's policy (row k, column i - lo[k]) as the full table (column i; -1
    outside the corridor)."""
    rows, width = compact.shape
    full = np.full((rows, points), -1, dtype=compact.dtype)
    for k in range(rows):
        w = min(width, points - int(lo[k]))
        full[k, lo[k] : lo[k] + w] = compact[k, :w]
    return full


#: a long route's coarse passes after the first: the corridor's half-width in coarse spacings
COARSE_CORRIDOR_RADIUS = 16


def _coarse_corridor(problem, coarse, path, battery, progress, label):
    """A coarse pass kept within COARSE_CORRIDOR_RADIUS spacings of the coarse ``path`` (grid
    indices of stages 1 .. N) of the pass before; None where it has no path or its path meets
    the corridor's edge (the whole grid then decides)."""
    n = problem.n
    lo = np.zeros(n + 1, dtype=np.int64)
    hi = np.full(n + 1, coarse.points - 1, dtype=np.int64)
    lo[1:] = np.maximum(path - COARSE_CORRIDOR_RADIUS, 0)
    hi[1:] = np.minimum(path + COARSE_CORRIDOR_RADIUS, coarse.points - 1)
    try:
        sol = solve_on_grid(problem, coarse, battery, corridor=(lo, hi),
                            progress=Progress(n, label, progress))  # fmt: skip
    except InfeasibleProblemError:
        return None
    return None if _meets_edge(sol["path"], lo, hi, coarse.points) else sol


def _meets_edge(path, lo, hi, points) -> bool:
    """Whether a corridor pass's path (stages 1 .. N) lies on its corridor's edge [lo, hi]
    anywhere the edge is not the grid's own end (where a better path could lie beyond)."""
    return bool(
        (((path == lo[1:]) & (lo[1:] > 0)) | ((path == hi[1:]) & (hi[1:] < points - 1))).any()
    )


#: fine_corridor="auto": the fine pass keeps the whole grid up to this many stages x points
FINE_CORRIDOR_CELLS = 5_000_000
#: fine_corridor="auto" beyond FINE_CORRIDOR_CELLS: the corridor's half-width in coarse spacings
FINE_CORRIDOR_RADIUS = 8


def _fine_radius(problem, grid, fine_corridor, store_maps):
    """The fine pass's corridor half-width in coarse spacings, or 0 for the whole grid (the
    option fine_corridor: "auto", "off" or an integer >= 1; store_maps keeps the whole grid)."""
    if isinstance(fine_corridor, str) and fine_corridor.strip().lower() in ("auto", "off"):
        if fine_corridor.strip().lower() == "off" or store_maps:
            return 0
        # not with the battery's wear in the objective: there the coarse grid's path can lie
        # far from the fine optimum (car-udds at 100 times the economic weight: 0.47 % worse
        # in corridors, formulations/dp.md 6c)
        long = problem.n * grid.points > FINE_CORRIDOR_CELLS
        return FINE_CORRIDOR_RADIUS if long and not problem.wear_weight_j_per_pct > 0 else 0
    try:
        radius = integer("dp: fine_corridor", fine_corridor, minimum=1, maximum=1000)
    except InvalidParameterError:
        raise InvalidParameterError(
            f"dp: fine_corridor={_short(fine_corridor)}; valid: 'auto', 'off' or an integer "
            "1 .. 1000 (the corridor's half-width in spacings of the coarse grid)"
        ) from None
    return 0 if store_maps else radius


def build(problem, *, grid_points, coarse_points, max_iterations, rtol, battery_model,
          soc_points, store_maps, refine, refine_radius, fine_corridor,
          progress) -> Plan:  # fmt: skip
    """The DP's Plan for ``problem`` (see the module doc)."""
    from ..simulate import simulate

    if battery_model not in ("nominal", "2d"):
        raise InvalidParameterError(
            f"dp: battery_model={battery_model!r}; valid: 'nominal' (1-D DP along a nominal "
            "battery SoC, iterated) or '2d' (DP over battery SoC and SC energy, short routes)"
        )
    if not isinstance(store_maps, (bool, np.bool_)):
        raise InvalidParameterError(f"dp: store_maps={store_maps!r}; valid: true or false")
    try:
        progress = resolve(progress)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"dp: {exc}") from None
    grid = SCGrid(problem, grid_points)
    iterations = integer("dp: max_iterations", max_iterations, minimum=1, maximum=100)
    refine = integer("dp: refine", refine, minimum=1, maximum=64)  # not used by the 2-D mode
    refine_radius = integer("dp: refine_radius", refine_radius, minimum=1, maximum=1000)
    fine_radius = _fine_radius(problem, grid, fine_corridor, store_maps)
    if battery_model == "2d":
        from ..limits import MAX_DP_CELLS, check_size
        from . import dp2d

        soc_points = integer("dp: soc_points", soc_points, minimum=2)
        check_size("dp: soc_points", soc_points * grid.points * (problem.n + 1), MAX_DP_CELLS,
                   "DP cells", f"{soc_points:,} SoC x {grid.points:,} SC points x "
                   f"{problem.n + 1:,} stages; give fewer points")  # fmt: skip
        return dp2d.build(problem, grid, soc_points,
                          progress=progress)  # fmt: skip
    rtol = float(rtol)
    if not (rtol >= 0.0 and math.isfinite(rtol)):
        raise InvalidParameterError(f"dp: rtol={rtol!r}; valid is a finite number >= 0")
    t0 = time.perf_counter()
    soc_nominal = simulate(problem, Plan(np.zeros(problem.n))).soc[:-1]
    retried = False
    coarse_points = integer("dp: coarse_points", coarse_points, minimum=0)
    if coarse_points in (1, 2):
        raise InvalidParameterError(f"dp: coarse_points={coarse_points}; valid: 0 (none) or >= 3")
    coarse = SCGrid(problem, coarse_points) if 3 <= coarse_points < grid.points else None
    history, passes, socs, previous, transitions, converged = [], [], [], None, 0, False
    # the nominal SoC is iterated on the coarse grid (when given), then one pass on the fine one
    plan_grids = [coarse or grid] * iterations + ([grid] if coarse else [])
    for it, on in enumerate(plan_grids):
        final = coarse is not None and it == len(plan_grids) - 1
        if converged and not final:
            continue
        if final and fine_radius and previous is not None:
            # a long route's fine pass in a corridor around the last coarse path (section 6c)
            steps = _corridor_passes(
                problem, grid, coarse.e[previous[0]], soc_nominal,
                fine_radius * coarse.resolution_j, history[-1], rtol, progress,
                f"dp pass {it + 1}.{{}} ({grid.points} points, +-{fine_radius} coarse spacings)",
                expand=True,
            )  # fmt: skip
            if steps:
                for h, s in steps:
                    transitions += s["transitions"]
                    history.append(dict(h, corridor=fine_radius))
                    passes.append(s)
                    socs.append(simulate(problem, Plan(s["P_cv"])).soc[:-1])
                break  # else: no path in the corridor, the whole grid below
        sol = None
        if fine_radius and on is coarse and previous is not None:
            # a long route's later coarse passes: first in a corridor around the path before
            battery = battery_along(problem, soc_nominal)
            sol = _coarse_corridor(problem, coarse, previous[0], battery, progress,
                                   f"dp pass {it + 1} ({on.points} points, corridor)")  # fmt: skip
        if sol is None:
            bar = Progress(problem.n, f"dp pass {it + 1} ({on.points} points)", progress)
            try:
                battery = battery_along(problem, soc_nominal)
                sol = solve_on_grid(problem, on, battery, store_maps=store_maps and on is grid,
                                    progress=bar)  # fmt: skip
            except InfeasibleProblemError as exc:
                if it > 0 or retried:
                    raise
                # the battery-only nominal SoC can empty a battery the SC would spare, and the
                # coarse grid's steps can be too large for a stage's narrow feasible range: start
                # again from the relaxation's plan on the fine grid (or from its proof that
                # nothing is feasible)
                try:
                    retried, soc_nominal = True, _convex_nominal(problem)
                except InfeasibleProblemError:
                    msg = str(exc).split("; use a finer grid")[0]
                    raise InfeasibleProblemError(
                        f"{msg}; the convex relaxation proves that no policy has a feasible "
                        "trajectory either (a finer grid would not help: check the terminal "
                        "condition, the windows and the limits)"
                    ) from None
                if on is coarse:  # a coarse grid can miss what the fine one holds: iterate there
                    on, coarse = grid, None
                    plan_grids[:] = [grid] * len(plan_grids)
                battery = battery_along(problem, soc_nominal)
                sol = solve_on_grid(problem, on, battery, store_maps=store_maps, progress=bar)
        sol["battery"] = battery  # the battery model it planned with (a repair's reference)
        transitions += sol["transitions"]
        entry, sim = _pass_entry(problem, on, sol)
        history.append(entry)
        passes.append(sol if on is grid else None)
        socs.append(sim.soc[:-1] if on is grid else None)
        if previous is not None and not final:
            same = np.array_equal(previous[0], sol["path"])
            small = abs(sim.objective_J - previous[1]) <= rtol * abs(previous[1])
            converged = same or small
        previous = (sol["path"], sim.objective_J)
        if not final:
            soc_nominal = sim.soc[:-1]
        if converged and coarse is None:
            break
    history = [dict(h, fine=p is not None) for h, p in zip(history, passes)]
    # the plan of the pass that simulates best (every pass is a plant trajectory)
    fine = [m for m, h in enumerate(history) if h["fine"]]
    ok = [m for m in fine if history[m]["feasible"]] or fine
    best = min(ok, key=lambda m: history[m]["simulated_J"])
    if history[best]["clipped_stages"]:
        # the plant clipped the plan where the battery's SoC differed from the nominal one (a
        # battery at its window's top takes less charge): the plan re-solved along the SoC it
        # actually had, first on windows around the clipped stages (their ends pinned to the
        # plan's own energies), then, where that is not kept, over the whole route; a repair
        # is kept if it simulates no worse with fewer clipped stages
        old = history[best]
        window = None if store_maps else _window_repair(problem, grid, passes[best], socs[best])
        if window is not None:
            transitions += window["transitions"]
            entry, _ = _pass_entry(problem, grid, window)
            history.append(dict(entry, fine=True, repair="windows", windows=window["windows"]))
            passes.append(window)
            if _improves(history[-1], old, fewer_clipped=True):
                best = len(history) - 1
        if best != len(history) - 1 or window is None:
            bar = Progress(problem.n, f"dp pass {len(history) + 1} (repair)", progress)
            sol = solve_on_grid(problem, grid, battery_along(problem, socs[best]),
                                store_maps=store_maps, progress=bar)  # fmt: skip
            transitions += sol["transitions"]
            entry, _ = _pass_entry(problem, grid, sol)
            history.append(dict(entry, fine=True, repair="route"))
            passes.append(sol)
            if _improves(history[-1], old, fewer_clipped=True):
                best = len(history) - 1
    chosen = best
    refined_points = None
    if refine > 1:  # a pass on a finer grid in a corridor around the chosen path
        steps, refined_points = _refine(problem, grid, passes[best], history[best], refine,
                                        refine_radius, rtol, progress)  # fmt: skip
        for h, s in steps:
            transitions += s["transitions"]
            history.append(dict(h, fine=True, refined=True))
            passes.append(s)
            if _improves(history[-1], history[best]):
                best = len(history) - 1
    sol = passes[best]
    # the plan as the plant runs it: a request the plant clipped is replaced by what it served
    # (the same trajectory and objective, so that the plan is a plant trajectory exactly)
    p_cv = sol["P_cv"]
    if history[best]["clipped_stages"]:
        p_cv = simulate(problem, Plan(p_cv)).table[:, COL["P_cv"]].copy()
    elapsed = time.perf_counter() - t0
    info = {
        "first_nominal": "convex plan" if retried else "battery only",
        "coarse_used": coarse is not None,
        "grid_points": grid.points, "grid_resolution_J": grid.resolution_j,
        "iterations": len(history), "converged": converged, "history": history,
        "chosen_pass": best + 1, "clipped_stages": history[best]["clipped_stages"],
        "refined_grid_points": refined_points, "refined": best != chosen,
        "transitions": transitions,
        "transitions_per_s": transitions / elapsed, "policy": passes[chosen]["policy"],
    }  # fmt: skip
    if store_maps:
        info["cost_to_go_J"] = passes[chosen]["cost_map"]  # the full grid's, as the policy
    return Plan(p_cv, predicted_objective_J=sol["cost"], info=info)


REPAIR_MARGIN = 200  # stages before and after a clipped stage that its repair re-solves


def _window_repair(problem, grid, sol, soc, margin: int = REPAIR_MARGIN, corridor=None):
    """``sol``'s plan (a fine pass) re-solved along the battery SoC ``soc`` it had in the plant,
    on windows of ``margin`` stages around each stage the plant clipped (overlapping windows
    merged): each window starts from the plan's energy at its first stage and ends at the plan's
    grid point at its last (the route's terminal condition where it reaches the end), so the
    stages between windows keep the plan. A dict like solve_on_grid's: P_cv, path, cost (the
    DP's prediction of the spliced plan: ``sol``'s, less each window's old cost, the same
    window solved along the battery ``sol`` planned with, where by the principle of
    optimality ``sol``'s own path between the pins is optimal, plus the window's new cost),
    policy (``sol``'s: the feedback table of the pass repaired, which the plan leaves inside
    the windows), transitions, and ``windows``; None where a window has no path (the route's
    repair then decides). ``corridor``: solve_on_grid's, for a refinement's pass."""
    from ..simulate import simulate

    n = problem.n
    sim = simulate(problem, Plan(sol["P_cv"]))
    windows: list[list[int]] = []
    for k in _clipped_stages(sim, sol["P_cv"]):
        a, b = max(int(k) - margin, 0), min(int(k) + margin + 1, n)
        if windows and a <= windows[-1][1]:
            windows[-1][1] = max(windows[-1][1], b)
        else:
            windows.append([a, b])
    battery = battery_along(problem, soc)
    path, p_cv = sol["path"].copy(), sol["P_cv"].copy()
    transitions, cost = 0, sol["cost"]
    for a, b in windows:
        e_a = problem.e_sc_initial if a == 0 else float(grid.e[path[a - 1]])
        pin = None
        if b < n:  # the plan's own energy at the window's end
            pin = np.zeros(grid.points, dtype=bool)
            pin[path[b - 1]] = True
        try:
            w = solve_on_grid(problem, grid, battery, k0=a, e0=e_a, k_end=b, terminal_valid=pin,
                              corridor=corridor)  # fmt: skip
            was = solve_on_grid(problem, grid, sol["battery"], k0=a, e0=e_a, k_end=b,
                                terminal_valid=pin, corridor=corridor)  # fmt: skip
        except InfeasibleProblemError:
            return None
        path[a:b], p_cv[a:b] = w["path"], w["P_cv"]
        transitions += w["transitions"] + was["transitions"]
        cost += w["cost"] - was["cost"]
    return {"path": path, "P_cv": p_cv, "cost": cost, "policy": sol["policy"],
            "transitions": transitions, "windows": [tuple(w) for w in windows]}  # fmt: skip


def _pass_entry(problem, grid, sol):
    """(the history entry of a pass's solution ``sol`` on ``grid``, its simulation): grid
    points, predicted and simulated objective, feasibility, clipped stages."""
    from ..simulate import simulate

    sim = simulate(problem, Plan(sol["P_cv"]))
    entry = {"grid_points": grid.points, "predicted_J": sol["cost"],
             "simulated_J": sim.objective_J, "feasible": sim.feasible,
             "clipped_stages": _clipped(sim, sol["P_cv"])}  # fmt: skip
    return entry, sim


def _clipped_stages(sim, p_cv) -> np.ndarray:
    """The stages whose requests the plant clipped (served P_cv differs from the request)."""
    served = sim.table[:, COL["P_cv"]]
    return np.flatnonzero(np.abs(served - p_cv) > 1e-9 * (np.abs(p_cv) + 1.0))


def _clipped(sim, p_cv) -> int:
    """How many stages' requests the plant clipped."""
    return int(_clipped_stages(sim, p_cv).size)


OPTIONS = {
    "grid_points": (1001, "SC energy grid points over the SC window"),
    "coarse_points": (201, "grid points of the passes that iterate the nominal battery SoC "
                      "before the one pass on grid_points (0: iterate on grid_points itself)"),
    "max_iterations": (4, "1-D DP passes at most (solve, simulate, update the nominal battery "
                       "SoC) until the path stops changing"),
    "rtol": (1e-6, "the passes also stop when the simulated objective changes by less than "
             "rtol (relative) from one pass to the next"),
    "battery_model": ("nominal", "'nominal': battery Voc and R along a nominal SoC, iterated; "
                      "'2d': DP over (battery SoC, SC energy), for short routes"),
    "soc_points": (41, "battery SoC grid points of the 2-D DP"),
    "store_maps": (False, "keep the cost-to-go map (stages x grid) in info['cost_to_go_J']"),
    "refine": (8, "after the passes on grid_points, the DP again on a grid this many times "
               "finer, its states kept in a corridor around the chosen path (1: none)"),
    "refine_radius": (8, "the corridor's half-width, in spacings of the grid_points grid"),
    "fine_corridor": ("auto", "the coarse passes after the first and the pass on grid_points "
                      "in corridors around the path before (with coarse_points): 'off' (the "
                      "whole grid), an integer (the pass on grid_points within that many coarse "
                      "spacings of the last coarse path), 'auto' "
                      f"({FINE_CORRIDOR_RADIUS} where stages x grid_points exceed "
                      f"{FINE_CORRIDOR_CELLS:.0e} and the objective has no wear term, else "
                      "the whole grid)"),
    "progress": ("auto", "a progress bar on stderr: 'auto' where stderr is a terminal, true, "
                 "false"),
}  # fmt: skip

register(
    "dp",
    build,
    knows="route",
    description="dynamic programming over the SC energy, exact on its grid (reference)",
    options=OPTIONS,
    formulation="dp.md",
)
