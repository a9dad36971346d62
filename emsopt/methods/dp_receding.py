"""``dp_receding``: the thesis's POEM (section 3.5, after Kim et al.): at every stage a DP over
the next ``horizon`` stages, applying the first decision (``formulations/dp_receding.md``).

Each horizon's DP is the exact-on-its-grid DP of ``dp`` (emsopt/methods/dp.py): from the
plant's exact SC energy at stage k over the grid to a target at the horizon's end, with the
battery's Voc, R and limits at the present, measured SoC. The target at a horizon's end is the
problem's terminal condition (E >= E_0 when charge-sustaining, the window's top when "full");
where the SC cannot reach it within the horizon, the horizon asks for the fullest SC it can
reach instead (counted in info["relaxed_horizons"]). Once a horizon reaches the route's end,
its DP is the same for every later stage: it is solved once and its cost-to-go reused.
"""

from __future__ import annotations

import numpy as np

from .._validate import integer
from ..ageing import wear_args
from ..errors import InfeasibleProblemError, InvalidParameterError
from ..policy import Policy
from ..progress import Progress, resolve
from . import register
from .dp import (
    SCGrid,
    battery_along,
    battery_cuts,
    best_transition_fast,
    sc_band,
    solve_on_grid,
    transition_bus_power,
)


class RecedingDPPolicy(Policy):
    """POEM: a DP over the next ``horizon`` stages at every stage (see the module doc)."""

    def __init__(self, horizon: int, grid_points: int, progress: bool):
        super().__init__()
        self.horizon = horizon
        self.grid_points = grid_points
        self.progress = progress

    def reset(self, problem) -> None:
        self.problem = problem
        self.grid = SCGrid(problem, self.grid_points)
        self.target = self.grid.terminal_valid(problem)
        self.tail = None  # (k_start, cost map, battery) of the horizon that reaches the end
        self.relaxed = 0
        self.transitions = 0
        self.bar = Progress(problem.n, f"dp_receding p={self.horizon}", self.progress)
        self.info = {"horizon": self.horizon, "grid_points": self.grid.points}

    def decide(self, k, state) -> float:
        problem, grid = self.problem, self.grid
        n = problem.n
        k_end = min(k + self.horizon, n)
        if k % 25 == 0 or k == n - 1:
            self.bar.update(k + 1)
        if k_end == n:
            return self._from_tail(k, state)
        battery = battery_along(problem, state.soc_batt, k, k_end)
        try:
            sol = solve_on_grid(problem, grid, battery, k0=k, e0=state.e_sc, k_end=k_end,
                                terminal_valid=self.target)  # fmt: skip
        except InfeasibleProblemError:
            self.relaxed += 1
            sol = solve_on_grid(problem, grid, battery, k0=k, e0=state.e_sc, k_end=k_end,
                                terminal_valid=self._fullest(k, state.e_sc, k_end))  # fmt: skip
        self.transitions += sol["transitions"]
        self._report()
        return float(sol["P_cv"][0])

    def _fullest(self, k, e0, k_end):
        """Terminal mask of the fullest SC reachable at k_end (the SC limits only)."""
        from .dp import forward_reach

        n = self.problem.n
        lo = np.zeros(n + 1, dtype=np.int64)
        hi = np.full(n + 1, -1, dtype=np.int64)
        forward_reach(e0, k, n, self.grid.e, self.problem.stages.dt, *self.grid.sc_args, lo, hi)
        mask = np.zeros(self.grid.points, dtype=bool)
        mask[max(hi[k_end] - 1, 0) :] = True
        return mask

    def _from_tail(self, k, state) -> float:
        """The last horizon: solved once, then every later stage decides from its cost-to-go
        with the plant's exact state (the first stage's row)."""
        problem, grid = self.problem, self.grid
        st = problem.stages
        if self.tail is None:
            battery = battery_along(problem, state.soc_batt, k, problem.n)
            sol = solve_on_grid(problem, grid, battery, k0=k, e0=state.e_sc, store_maps=True)
            self.transitions += sol["transitions"]
            self.tail = (k, sol["cost_map"])
            self._report()
            return float(sol["P_cv"][0])
        k_start, cost_map = self.tail
        voc, rb, pb_lo, pb_hi = battery_along(problem, state.soc_batt, k, k + 1)
        row = cost_map[k + 1 - k_start]
        p_bp, eta = grid.conv_args
        c, r_sc = grid.sc_args[0], grid.sc_args[1]
        j0, j1 = sc_band(state.e_sc, st.dt[k], grid.e[0], grid.resolution_j, grid.points,
                         *grid.sc_args)  # fmt: skip
        best, bj, n_eval = best_transition_fast(
            state.e_sc, j0, j1, grid.e, st.dt[k], st.P_D[k], st.brake_cap[k], voc[k], rb[k],
            pb_lo[k], pb_hi[k], problem.current_weight, wear_args(problem), c, r_sc, *grid.seg,
            *grid.row_thresholds(state.e_sc),
            *battery_cuts(st.P_D[k], pb_lo[k], pb_hi[k], st.brake_cap[k], p_bp, eta),
            np.where(np.isnan(row), np.inf, row), np.empty(grid.points),
        )  # fmt: skip
        self.transitions += n_eval
        if bj < 0:
            raise InfeasibleProblemError(
                f"dp_receding: at stage {k} no transition from E_sc {state.e_sc / 3.6e3:.4g} Wh "
                f"reaches the terminal condition '{problem.terminal_sc}'; use a finer grid "
                "(grid_points) or a looser terminal condition"
            )
        self._report()
        return transition_bus_power(state.e_sc, grid.e[bj], st.dt[k], c, r_sc, p_bp, eta)

    def _report(self):
        self.info.update(relaxed_horizons=self.relaxed, transitions=self.transitions)


def build(problem, *, horizon, grid_points, progress) -> RecedingDPPolicy:
    return RecedingDPPolicy(
        integer("dp_receding: horizon", horizon, minimum=1),
        integer("dp_receding: grid_points", grid_points, minimum=3),
        _progress(progress),
    )


def _progress(value) -> bool:
    try:
        return resolve(value)
    except InvalidParameterError as exc:
        raise InvalidParameterError(f"dp_receding: {exc}") from None


register(
    "dp_receding",
    build,
    knows="lookahead",
    description="thesis 3.5 (POEM): a DP over the next `horizon` stages at every stage, "
    "first decision applied",
    options={
        "horizon": (30, "look-ahead in stages (the thesis shows 269, 30 and 10)"),
        "grid_points": (201, "SC energy grid points of each horizon's DP"),
        "progress": (
            "auto",
            "a progress bar on stderr: 'auto' where stderr is a terminal, true, false",
        ),
    },
    formulation="dp_receding.md",
)
