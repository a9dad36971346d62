"""The method ``convex``: the relaxation's bound and its plan, registered."""

from __future__ import annotations

import time

import numpy as np

from ...errors import InvalidParameterError
from .. import register
from .band import soc_band
from .relaxation import (
    P0,
    Relaxation,
    _bound,
    _first_point,
    _remember_dual,
    _remember_joint_plan,
    _tracking_plan,
    plan_upper_bound,
    solve_joint,
)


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
    t1 = time.perf_counter()
    relax = solve_joint(
        lambda near: Relaxation(problem, problem.n, joint=joint_envelope, upper_bound_J=j_ub,
                                near=near),
        _first_point(problem, solver), solver,
    )  # fmt: skip
    t_all = time.perf_counter() - t1
    t_solve = relax.solve_s
    t_build = t_all - t_solve
    status = relax.cp_problem.status
    bound = _bound(relax)
    problem.cache[("convex_lower_bound", solver, bool(joint_envelope))] = bound
    problem.cache[("convex_bound_status", solver, bool(joint_envelope))] = status
    _remember_dual(problem, relax)
    _remember_joint_plan(problem, relax, solver)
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
        "envelope_programs": relax.rounds,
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
