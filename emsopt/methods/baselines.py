"""Battery-only baselines (seed section 3.3.2, tables 3.3 and 3.4): the SC stays idle.

* ``battery_only_no_regen``: the battery supplies everything and braking energy goes to the
  friction brakes (the thesis's reference for improvement_pct).
* ``battery_only``: the battery supplies everything and takes the regenerated energy as far as
  its charge current and SoC window allow (the rest goes to the friction brakes).
"""

from __future__ import annotations

import numpy as np

from ..policy import Plan
from . import register


def battery_only(problem) -> Plan:
    """P_cv = 0 at every stage."""
    return Plan(np.zeros(problem.n), predicted_objective_J=None)


def battery_only_no_regen(problem) -> Plan:
    """P_cv = 0 and friction braking for all the motor's regenerated power."""
    return Plan(np.zeros(problem.n), P_brake=problem.stages.brake_cap.copy())


register(
    "battery_only_no_regen",
    battery_only_no_regen,
    knows="causal",
    description="battery alone, braking energy to the friction brakes (thesis table 3.3)",
    formulation="baselines.md",
)
register(
    "battery_only",
    battery_only,
    knows="causal",
    description="battery alone with recuperation (thesis table 3.4)",
    formulation="baselines.md",
)
