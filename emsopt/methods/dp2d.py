"""The 2-D DP of ``dp`` (``battery_model="2d"``): the state is (battery SoC, SC energy), to
validate the 1-D DP along a nominal SoC on short routes (``formulations/dp.md``).

The SC energy is on the exact grid of the 1-D DP (a transition i -> j fixes the SC internal
power); the battery SoC that a transition reaches is not on a grid, so the cost-to-go is
interpolated linearly in SoC between the grid's SoC points (a state whose SoC falls outside the
grid takes the value of the nearest SoC point; where one of the two neighbours has no feasible
path, the other's value is taken). The decisions are
made in closed loop: at every stage the policy evaluates the transitions from the plant's exact
(SoC, E) with the battery at that exact SoC, and the interpolated cost-to-go of the next stage.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..ageing import wear_args, wear_cost
from ..errors import InfeasibleProblemError
from ..physics import _source_current, battery_power_limits, sc_bus_request
from ..policy import Policy
from ..progress import Progress
from .dp import BATTERY_MARGIN, sc_band


@njit(cache=True)
def row_2d(
    soc, ei, j0, j1, grid, soc_lo, d_soc, dt, p_d, brake_cap, c_i, wear,
    soc_bp, voc_tab, r_tab, q_as, i_dis, i_chg, soc_min, soc_max,
    c, r_sc, p_bp, eta, cost_next, valid_next,
):  # fmt: skip
    """Best next SC index from (soc, ei) at one stage: (cost, j, transitions evaluated)."""
    voc = np.interp(soc, soc_bp, voc_tab)
    rb = np.interp(soc, soc_bp, r_tab)
    pb_lo, pb_hi, _, _ = battery_power_limits(soc, dt, voc, rb, q_as, i_dis, i_chg, soc_min,
                                              soc_max)  # fmt: skip
    pb_hi -= BATTERY_MARGIN * abs(pb_hi)
    ns = cost_next.shape[0]
    best = 0.0
    best_j = -1
    evaluated = 0
    for j in range(j0, j1 + 1):
        p = (ei - grid[j]) / dt
        pcv = sc_bus_request(p, ei, c, r_sc, p_bp, eta)
        pb = p_d - pcv
        if pb > pb_hi:
            break
        evaluated += 1
        if pb < pb_lo:
            if pb_lo - pb > brake_cap:
                continue
            pb = pb_lo
        ib = _source_current(pb, voc, rb)
        soc_next = soc - ib * dt / q_as
        x = min(max((soc_next - soc_lo) / d_soc, 0.0), ns - 1.0)  # constant beyond the grid
        s = min(int(math.floor(x)), ns - 2)
        w = x - s
        a, b = valid_next[s, j], valid_next[s + 1, j]
        if not (a or b):
            continue
        if a and b:
            ctg = (1.0 - w) * cost_next[s, j] + w * cost_next[s + 1, j]
        else:  # one neighbour has no feasible path: the other's value
            ctg = cost_next[s, j] if a else cost_next[s + 1, j]
        cost = (voc * ib + c_i * ib * ib) * dt + ctg
        if wear is not None:  # a compile-time branch: None compiles without the term
            cost += wear_cost(ib, dt, wear)
        if best_j < 0 or cost < best:
            best = cost
            best_j = j
    return best, best_j, evaluated


@njit(cache=True)
def backward_2d(
    k, grid, socs, dt, p_d, brake_cap, c_i, wear, soc_bp, voc_tab, r_tab, q_as, i_dis, i_chg,
    soc_min, soc_max, c, r_sc, e_min, e_max, i_max, psc_lo, psc_hi, p_bp, eta,
    cost_next, valid_next, cost, valid,
):  # fmt: skip
    """One stage k of the 2-D DP over every (SoC, E) grid state; returns transitions."""
    g = grid.size
    de = (grid[-1] - grid[0]) / (grid.size - 1)  # as SCGrid.resolution_j
    d_soc = socs[1] - socs[0]
    evaluated = 0
    for s in range(socs.size):
        for i in range(g):
            j0, j1 = sc_band(grid[i], dt[k], grid[0], de, g, c, r_sc, e_min, e_max, i_max,
                             psc_lo, psc_hi)  # fmt: skip
            best, bj, n_eval = row_2d(
                socs[s], grid[i], j0, j1, grid, socs[0], d_soc, dt[k], p_d[k], brake_cap[k],
                c_i, wear, soc_bp, voc_tab, r_tab, q_as, i_dis, i_chg, soc_min, soc_max, c, r_sc,
                p_bp, eta, cost_next, valid_next,
            )  # fmt: skip
            evaluated += n_eval
            valid[s, i] = bj >= 0
            cost[s, i] = best if bj >= 0 else 0.0
    return evaluated


def soc_range(problem) -> tuple[float, float]:
    """The battery SoC range the grid covers: from a little above the start down to well below
    what battery-only driving without recuperation would reach."""
    from ..simulate import simulate
    from .baselines import battery_only_no_regen

    bat = problem.battery
    drop = problem.soc_batt_initial - simulate(problem, battery_only_no_regen(problem)).soc.min()
    lo = max(bat.soc_min, problem.soc_batt_initial - 1.5 * drop - 0.01)
    hi = min(bat.soc_max, problem.soc_batt_initial + 0.25 * drop + 0.01)
    return lo, hi


class DP2DPolicy(Policy):
    """Closed-loop decisions from the 2-D DP's value functions (see the module doc)."""

    def __init__(self, grid, socs, costs, valids, predicted, info):
        super().__init__()
        self.grid, self.socs, self.costs, self.valids = grid, socs, costs, valids
        self.predicted_objective_J = predicted
        self.info = info

    def reset(self, problem) -> None:
        self.problem = problem
        st = problem.stages
        self._args = (st.dt, st.P_D, st.brake_cap)

    def decide(self, k, state) -> float:
        problem, grid = self.problem, self.grid
        st = problem.stages
        bat = problem.battery
        e = state.e_sc
        j0, j1 = sc_band(e, st.dt[k], grid.e[0], grid.resolution_j, grid.points, *grid.sc_args)
        best, bj, _ = row_2d(
            state.soc_batt, e, j0, j1, grid.e, self.socs[0], self.socs[1] - self.socs[0],
            st.dt[k], st.P_D[k], st.brake_cap[k], problem.current_weight, wear_args(problem),
            *bat.kernel_args(),
            bat.soc_min, bat.soc_max, grid.sc_args[0], grid.sc_args[1], *grid.conv_args,
            self.costs[k + 1], self.valids[k + 1],
        )  # fmt: skip
        if bj < 0:
            raise InfeasibleProblemError(
                f"dp (2d): at stage {k} no transition from SoC {state.soc_batt:.4f}, "
                f"E_sc {e / 3.6e3:.4g} Wh leads to a state with a feasible path; use more "
                "soc_points or grid_points"
            )
        from .dp import transition_bus_power

        c, r_sc = grid.sc_args[0], grid.sc_args[1]
        return transition_bus_power(e, grid.e[bj], st.dt[k], c, r_sc, *grid.conv_args)


def build(problem, grid, soc_points: int, *, progress=False) -> DP2DPolicy:
    st = problem.stages
    bat = problem.battery
    lo, hi = soc_range(problem)
    socs = np.linspace(lo, hi, soc_points)
    n, g = st.n, grid.points
    costs = np.zeros((n + 1, soc_points, g))
    valids = np.zeros((n + 1, soc_points, g), dtype=np.bool_)
    valids[n] = grid.terminal_valid(problem)[None, :]
    bar = Progress(n, "dp 2d", bool(progress))
    wear = wear_args(problem)
    evaluated = 0
    for k in range(n - 1, -1, -1):
        evaluated += backward_2d(
            k, grid.e, socs, st.dt, st.P_D, st.brake_cap, problem.current_weight, wear,
            *bat.kernel_args(), bat.soc_min, bat.soc_max, *grid.sc_args, *grid.conv_args,
            costs[k + 1], valids[k + 1], costs[k], valids[k],
        )  # fmt: skip
        if not valids[k].any():
            raise InfeasibleProblemError(
                f"dp (2d): no (SoC, E) state at stage {k} has a feasible path to the terminal "
                f"condition with {g} SC and {soc_points} SoC points over SoC {lo:.3f}..{hi:.3f}; "
                "use a finer grid or a looser terminal condition"
            )
        if k % 50 == 0:
            bar.update(n - k)
    bar.update(n)
    # the DP's own prediction: the value at the start, interpolated in SoC
    policy = DP2DPolicy(grid, socs, costs, valids, None, {})
    e0 = problem.e_sc_initial
    j0, j1 = sc_band(e0, st.dt[0], grid.e[0], grid.resolution_j, g, *grid.sc_args)
    best, bj, _ = row_2d(
        problem.soc_batt_initial, e0, j0, j1, grid.e, socs[0], socs[1] - socs[0], st.dt[0],
        st.P_D[0], st.brake_cap[0], problem.current_weight, wear, *bat.kernel_args(), bat.soc_min,
        bat.soc_max, grid.sc_args[0], grid.sc_args[1], *grid.conv_args, costs[1], valids[1],
    )  # fmt: skip
    if bj < 0:
        raise InfeasibleProblemError(
            "dp (2d): the initial state has no feasible path to the terminal condition; use a "
            "finer grid or a looser terminal condition"
        )
    policy.predicted_objective_J = best
    policy.info = {
        "battery_model": "2d", "grid_points": g, "soc_points": soc_points,
        "soc_range": (lo, hi), "transitions": evaluated, "grid_resolution_J": grid.resolution_j,
    }  # fmt: skip
    return policy
