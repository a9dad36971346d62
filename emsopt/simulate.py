"""simulate(): the ONE plant every method is judged by (architecture.md sections 1 and 4)."""

from __future__ import annotations

import time

import numpy as np

from .errors import InvalidParameterError, SolverError
from .physics import NCOL, compiled_entry, plant_step, run_plan
from .policy import Plan, PlantState, Policy
from .problem import PowerSplitProblem
from .result import Result


def simulate(
    problem: PowerSplitProblem,
    decisions: Plan | Policy,
    *,
    method: str = "",
    options: dict | None = None,
    solve_time_s: float = 0.0,
    reference_soc_delta: float | None = None,
) -> Result:
    """Run the plant over all stages with a Plan (open loop) or a Policy (closed loop).

    The saturation rules of architecture.md section 4 are applied to every request; the result carries
    the trajectories, the metrics of architecture.md section 7, the energy ledger and, where the battery
    could not cover a demand, the first violating stage and its shortfall.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem to run.
    decisions : Plan or Policy
        A Plan (one ``P_cv`` per stage) or a Policy (asked at every stage, after
        ``reset(problem)``).
    method : str, optional
        The method's name, recorded in the result.
    options : dict, optional
        The method's options, recorded in the result.
    solve_time_s : float, default 0.0
        Time the method spent planning [s]; a policy's decision time is added.
    reference_soc_delta : float, optional
        Battery SoC drop [-] of the reference (battery only, no recuperation), for
        improvement_pct (None: improvement_pct is left empty).

    Returns
    -------
    Result
        The run: trajectories, metrics, ledger and status.

    Raises
    ------
    InvalidParameterError
        For a Plan with another number of stages than the problem, or ``decisions`` that is
        neither a Plan nor a Policy.
    SolverError
        Where a Policy's ``decide`` returns something that is not a finite number, or the
        plant produces a non-finite value.

    See Also
    --------
    solve : Builds a registered method's decisions and simulates them.
    """
    st = problem.stages
    n = st.n
    out = np.empty((n, NCOL))
    soc = np.empty(n + 1)
    e = np.empty(n + 1)
    plant = problem.plant
    brake_cap = st.brake_cap
    decision_times = None
    if isinstance(decisions, Plan):
        if len(decisions) != n:
            raise InvalidParameterError(
                f"plan has {len(decisions)} stages, the problem has {n}; give one P_cv per stage"
            )
        brake = decisions.P_brake if decisions.P_brake is not None else np.zeros(n)
        run_plan(
            problem.soc_batt_initial, problem.e_sc_initial, decisions.P_cv, brake, st.P_D,
            brake_cap, st.dt, plant, out, soc, e,
        )  # fmt: skip
        predicted = decisions.predicted_objective_J
        info = dict(decisions.info)
    elif isinstance(decisions, Policy):
        decisions.reset(problem)
        sc = problem.supercapacitor
        soc[0], e[0] = problem.soc_batt_initial, problem.e_sc_initial
        decision_times = np.empty(n)
        clock = time.perf_counter
        step = compiled_entry(plant_step, float(soc[0]), float(e[0]), 0.0, 0.0,
                              float(st.P_D[0]), float(brake_cap[0]), float(st.dt[0]), plant,
                              out, 0)  # fmt: skip
        for k in range(n):
            state = PlantState(k, soc[k], e[k], e[k] / sc.energy_max_j, float(sc.voltage(e[k])))
            t0 = clock()
            u = decisions.decide(k, state)
            decision_times[k] = clock() - t0
            try:
                u = float(u)
            except (TypeError, ValueError):
                raise SolverError(
                    f"policy {method or type(decisions).__name__}: decide() returned {u!r} at "
                    f"stage {k}; expected a power in W"
                ) from None
            if not np.isfinite(u):
                raise SolverError(
                    f"policy {method or type(decisions).__name__}: decide() returned {u} at "
                    f"stage {k}; expected a finite power in W"
                )
            soc[k + 1], e[k + 1] = step(
                soc[k], e[k], u, 0.0, st.P_D[k], brake_cap[k], st.dt[k], plant, out, k
            )
        solve_time_s += float(decision_times.sum())
        predicted = decisions.predicted_objective_J
        info = dict(decisions.info)
    else:
        raise InvalidParameterError(
            f"simulate() takes a Plan or a Policy, got {type(decisions).__name__}"
        )
    return Result(
        problem=problem, method=method, options=dict(options or {}), table=out, soc=soc, e_sc=e,
        solve_time_s=solve_time_s, predicted_objective_J=predicted, info=info,
        decision_times_s=decision_times, reference_soc_delta=reference_soc_delta,
    )  # fmt: skip
