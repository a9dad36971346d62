"""The battery: its loss coefficient and power bounds over SoC ranges, its chemical energy
majorant (formulations/convex.md 2.5), the route's energy shortfall check and the SoC band of
the trajectories no worse than a known one (2c)."""

from __future__ import annotations

import numpy as np

from ...physics import source_current, terminal_power
from .majorants import _upper_hull


def _band_points(battery, soc_lo, soc_hi):
    """(r, v) [Ohm, V] at the points lo, the table's breakpoints clipped to [lo, hi], hi of each
    SoC range (rows; sorted along a row). Consecutive points bound the table's linear pieces on
    the range; a repeated point makes an empty piece, which never changes a bound below (its
    value is that of a point some true piece ends at)."""
    lo = np.atleast_1d(np.asarray(soc_lo, dtype=float))[:, None]
    hi = np.atleast_1d(np.asarray(soc_hi, dtype=float))[:, None]
    pts = np.concatenate((lo, np.clip(battery.soc_breakpoints[None, :], lo, hi), hi), axis=1)
    return battery.resistance(pts), battery.ocv(pts)


def battery_kappa(battery, soc_lo, soc_hi):
    """(kappa, Voc_max): the least R / Voc^2 [1/W] and the largest Voc [V] over SoC in
    [soc_lo, soc_hi]. R and Voc are linear between the table's breakpoints, so on each piece
    R >= its smaller end and Voc <= its larger end: kappa is bounded below piece by piece.
    ``soc_lo``, ``soc_hi``: numbers (two floats returned) or arrays (two arrays, one value per
    range)."""
    r, v = _band_points(battery, soc_lo, soc_hi)
    kappa = np.min(np.minimum(r[:, :-1], r[:, 1:]) / np.maximum(v[:, :-1], v[:, 1:]) ** 2, axis=1)
    voc = v.max(axis=1)
    if np.ndim(soc_lo) == 0 and np.ndim(soc_hi) == 0:
        return float(kappa[0]), float(voc[0])
    return kappa, voc


def battery_power_max(battery, soc_lo, soc_hi):
    """An upper bound [W] on the terminal power the battery can deliver at any SoC in
    [soc_lo, soc_hi], per table piece (R, Voc linear in SoC): where the current limit binds on
    the whole piece (I_max <= Voc / (2 R) at both ends: Voc / R is linear-fractional, so
    monotone on the piece) the power Voc I_max - R I_max^2 is linear in SoC and its larger end
    value is exact; elsewhere the root's Voc^2 / (4 R) by the corner bound
    Voc_max^2 / (4 R_min). Numbers (a float returned) or arrays (an array)."""
    r, v = _band_points(battery, soc_lo, soc_hi)
    i_max = battery.max_discharge_current_a
    ends = terminal_power(i_max, v, r)
    r0, r1, v0, v1 = r[:, :-1], r[:, 1:], v[:, :-1], v[:, 1:]
    binds = i_max <= np.minimum(v0 / (2.0 * r0), v1 / (2.0 * r1))
    piece = np.where(binds, np.maximum(ends[:, :-1], ends[:, 1:]),
                     np.maximum(v0, v1) ** 2 / (4.0 * np.minimum(r0, r1)))  # fmt: skip
    best = piece.max(axis=1)
    if np.ndim(soc_lo) == 0 and np.ndim(soc_hi) == 0:
        return float(best[0])
    return best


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
    upper_bound_J. delta is bounded by the loss budget z_max - W_B,N (z_max the largest z_N
    with z_N + S(z_N, T) <= upper_bound_J, S the least current penalty and wear that so much
    chemical energy costs, _stress_floor) spread over the stages where it weighs most (a
    knapsack, largest L_j dt_j first, I_j <= the current limit).
    Each pass takes the slopes L_j on the previous pass's band. The inverse of Phi is rounded
    outward to a fine grid. None of this is an approximation: every plant trajectory with
    J <= upper_bound_J lies inside the band. Full window where Voc does not rise with SoC."""
    return _soc_band_cached(problem, upper_bound_J, passes)[:2]


def _soc_band_cached(problem, upper_bound_J, passes=3):
    """(s_lo, s_hi, delta) of soc_band, cached per problem (delta [J]: the bound on z_k -
    Phi(s_k) its last pass took; np.inf where the band is the whole window)."""
    key = ("soc_band", float(upper_bound_J), int(passes))
    if key not in problem.cache:
        problem.cache[key] = _soc_band(problem, upper_bound_J, passes)
    return problem.cache[key]


def cell_soc_band(problem, upper_bound_J, e_low, e_high):
    """(s_lo, s_hi): bounds on the battery SoC at the start of stage k (rows k = 0 .. N - 1) of
    every feasible plant trajectory whose objective is at most upper_bound_J and whose SC
    energy at that start lies in [e_low[k, z], e_high[k, z]] (arrays of shape (N, Z)): soc_band
    with the SC's contribution pinned by the energy range (chemical_energy_bounds with
    e_low, e_high), within soc_band's own bounds. formulations/grid_bound.md, the SoC band per
    zone."""
    e_low = np.asarray(e_low, dtype=float)
    e_high = np.asarray(e_high, dtype=float)
    s_lo, s_hi, delta = _soc_band_cached(problem, upper_bound_J)
    out_lo = np.broadcast_to(s_lo[:, None], e_low.shape).copy()
    out_hi = np.broadcast_to(s_hi[:, None], e_low.shape).copy()
    if not np.isfinite(delta):
        return out_lo, out_hi
    bat = problem.battery
    grid, phi = _soc_grid_energy(bat, float(problem.soc_batt_initial), 4001)
    z_lo, z_up = chemical_energy_bounds(problem, upper_bound_J, e_low, e_high)
    i_lo = np.searchsorted(-phi, -z_up, side="right") - 1
    new_lo = np.where(i_lo >= 0, grid[np.clip(i_lo, 0, grid.size - 1)], bat.soc_min)
    i_hi = np.searchsorted(-phi, -(z_lo - delta), side="left")
    new_hi = np.where(i_hi < grid.size, grid[np.clip(i_hi, 0, grid.size - 1)], bat.soc_max)
    out_lo = np.maximum(out_lo, new_lo)
    out_hi = np.minimum(out_hi, new_hi)
    out_lo[0] = out_hi[0] = float(problem.soc_batt_initial)
    return out_lo, np.maximum(out_hi, out_lo)  # empty only if no trajectory is that good


def _soc_band(problem, upper_bound_J, passes):
    bat, st = problem.battery, problem.stages
    n, lo, hi = st.n, bat.soc_min, bat.soc_max
    s0 = float(problem.soc_batt_initial)
    s_lo, s_hi = np.full(n, lo), np.full(n, hi)
    s_lo[0] = s_hi[0] = s0
    bp, voc_t = bat.soc_breakpoints, bat.ocv_table_v
    if np.any(np.diff(voc_t) < 0) or n < 2:
        return s_lo, s_hi, np.inf
    q = bat.capacity_as
    inner = bp[(bp > lo) & (bp < hi)]
    grid, phi = _soc_grid_energy(bat, s0, 4001)
    kappa, _ = battery_kappa(bat, lo, hi)
    r_min = float(np.min(bat.resistance(np.concatenate((grid[[0, -1]], inner)))))
    e0, e_t = problem.e_sc_initial, terminal_energy(problem)
    w_d = np.concatenate(([0.0], np.cumsum(st.P_D * st.dt)))  # demand before stage k [J]
    z_lo, z_up = chemical_energy_bounds(problem, upper_bound_J)
    budget = np.inf  # sum_j I_j^2 dt_j [A^2 s]
    if np.isfinite(upper_bound_J):
        # the loss z_N - W_B: z_N + S(z_N, T) <= J_ub with S the least current penalty and
        # wear so much chemical energy costs (_stress_floor), W_B >= the demand less the SC's
        stress = _stress_floor(problem)
        z_max = upper_bound_J
        if stress is not None:
            z_max = float(_chem_ceiling(upper_bound_J, float(np.sum(st.dt)), stress))
        budget = max(z_max - (w_d[n] - (e0 - e_t)), 0.0) / r_min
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
    return s_lo, s_hi, delta


def chemical_energy_bounds(problem, upper_bound_J: float = np.inf, e_low=None, e_high=None):
    """(z_lo, z_up): bounds [J] on the chemical energy drawn from the battery before each stage
    (arrays of length N), for every feasible plant trajectory whose objective is at most
    upper_bound_J: the SC gives the bus at most E_0 - E_lo before stage k and takes at most
    E_up - E_term after it, P_chem >= P_B and the loss is at least kappa z^2 / T
    (_chem_floor), and z_N <= J less the least current penalty and wear that so much chemical
    energy costs (_stress_floor; z_up is +inf where upper_bound_J is). soc_band's pin
    (formulations/convex.md 2c); also the start of a block of the decomposed bound (3b).
    ``e_low``, ``e_high`` (arrays of shape (N, Z), optional): the SC energy at stage k's start
    lies in [e_low, e_high] (E_lo, E_up become these); the bounds are then (N, Z) arrays."""
    bat, st, sc = problem.battery, problem.stages, problem.supercapacitor
    n = st.n
    kappa, _ = battery_kappa(bat, bat.soc_min, bat.soc_max)
    tol_e = 1e-6 * sc.energy_max_j  # the plant's own tolerance on the SC's energy
    e0, e_lo = problem.e_sc_initial, sc.energy_min_j - tol_e
    e_up, e_t = max(sc.energy_upper_j, sc.energy_max_j) + tol_e, terminal_energy(problem)
    w_d = np.concatenate(([0.0], np.cumsum(st.P_D * st.dt)))  # demand before stage k [J]
    t = np.concatenate(([0.0], np.cumsum(st.dt)))
    w_before, t_before = w_d[:n], t[:n]
    w_after, t_after = w_d[n] - w_d[:n], t[n] - t[:n]
    if e_low is not None:
        e_lo = np.asarray(e_low, dtype=float) - tol_e
        e_up = np.asarray(e_high, dtype=float) + tol_e
        w_before, t_before = w_before[:, None], t_before[:, None]
        w_after, t_after = w_after[:, None], t_after[:, None]
    z_lo = _chem_floor(w_before - (e0 - e_lo), t_before, kappa)
    z_up = np.full(np.shape(z_lo), np.inf)
    if np.isfinite(upper_bound_J):
        tail = _chem_floor(w_after - (e_up - e_t), t_after, kappa)
        stress = _stress_floor(problem)
        t_before = np.broadcast_to(t_before, np.shape(tail))
        if stress is None:
            z_up = upper_bound_J - tail
        else:
            # z_k + S(z_k, t_k) + tail + S(tail, T - t_k) <= J <= upper_bound_J, S rising in z
            room = upper_bound_J - tail - stress(tail, t_after)
            z_up = _chem_ceiling(room, t_before, stress)
    return z_lo, z_up


def _chem_ceiling(room, duration, stress):
    """The largest chemical energy z [J] (elementwise, to rounding, from above) with z +
    stress(z, duration) <= room: S rises with z, so by bisection."""
    room = np.asarray(room, dtype=float)
    lo_z, hi_z = np.minimum(room, 0.0), np.maximum(room, 0.0)
    for _ in range(80):
        mid = 0.5 * (lo_z + hi_z)
        ok = mid + stress(mid, duration) <= room
        lo_z, hi_z = np.where(ok, mid, lo_z), np.where(ok, hi_z, mid)
    return hi_z


def _stress_floor(problem):
    """S(z, T): a lower bound [J] on c_I sum I_B^2 dt + w wear over a span of duration T [s]
    whose battery draws chemical energy z [J] (0 for z <= 0), as a function of arrays z and T;
    None where the problem has neither term. |I_B| >= |P_chem| / Voc_max, so the span's charge
    is at least z / Voc_max: Cauchy-Schwarz gives sum I^2 dt >= (z / Voc_max)^2 / T, and
    Jensen on the wear's convex, nondecreasing minorant f_hat (ageing.wear_rate_minorant)
    sum dt f(c) >= T f_hat(z / (Voc_max Q T)). Rises with z."""
    from ...ageing import wear_rate_minorant

    c_i, w = float(problem.current_weight), float(problem.wear_weight_j_per_pct)
    if c_i <= 0.0 and w <= 0.0:
        return None
    bat = problem.battery
    _, voc_max = battery_kappa(bat, bat.soc_min, bat.soc_max)
    q_ah = bat.capacity_ah
    if w > 0.0:
        life = bat.cycle_life
        c_max = max(bat.max_discharge_current_a, bat.max_charge_current_a) / q_ah
        alpha, beta = wear_rate_minorant(life, c_max)
        k_w = w * life.wear_rate_coefficient()

    def stress(z, dur):
        z = np.maximum(np.asarray(z, dtype=float), 0.0)
        dur = np.maximum(np.asarray(dur, dtype=float), 1e-12)
        out = c_i * (z / voc_max) ** 2 / dur
        if w > 0.0:
            c = z / (voc_max * q_ah * dur)  # the mean C-rate [1/h]: mean current / Q
            flat = np.atleast_1d(c).ravel()
            f_hat = np.max(alpha[:, None] * flat[None, :] + beta[:, None], axis=0)
            out = out + k_w * dur * np.maximum(f_hat.reshape(np.shape(c)), 0.0)
        return out

    return stress


def terminal_energy(problem) -> float:
    """The terminal condition's least final SC energy [J], less the plant's own tolerance
    (Result.terminal_ok accepts 1e-6 E_max below it)."""
    return problem.e_sc_terminal_min - 1e-6 * problem.supercapacitor.energy_max_j
