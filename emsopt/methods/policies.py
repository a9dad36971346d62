"""The policies methods share (architecture.md section 6):

* :class:`KernelPolicy`: a Policy whose decision is one compiled function of (k, SoC_B, E_sc,
  *arrays and constants prepared in reset), so that a decision costs a few microseconds;
* :class:`EnergyTrackingPolicy`: runs a planned SC energy trajectory in the plant (the convex
  plan, and any method that plans E rather than P_cv).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..physics import compiled_entry
from ..policy import PlantState, Policy
from ._heuristic import internal_power_request


class KernelPolicy(Policy):
    """A Policy whose decide() is ``self._kernel(k, soc, e, *self._args)``, a numba function
    and its arguments, both set by the subclass's reset()."""

    def __init__(self):
        super().__init__()
        self._kernel = None
        self._call = None  # the kernel's compiled entry, set by warm_up
        self._args: tuple = ()

    def decide(self, k: int, state: PlantState) -> float:
        return self._call(k, state.soc_batt, state.e_sc, *self._args)

    def warm_up(self, problem) -> None:
        """One decision outside the clock, so that loading the compiled code is not counted
        as the first stage's decision time; and the kernel's compiled entry for these
        arguments' types (physics.compiled_entry: no type dispatch per stage)."""
        self._call = compiled_entry(self._kernel, 0, float(problem.soc_batt_initial),
                                    float(problem.e_sc_initial), *self._args)  # fmt: skip


class EnergyTrackingPolicy(KernelPolicy):
    """Runs a planned SC energy trajectory in the plant: at every stage the bus-side request
    whose SC internal power brings the measured energy to the plan's next value (the exact
    inverse of the converter and ESR), moved into the stage's battery and SC limits. An
    open-loop P_cv would let rounding and the relaxation's slack drift the SC energy away
    from the plan; tracking the energy keeps the plan's terminal condition."""

    def __init__(self, e_plan, e_final_min):
        super().__init__()
        self.e_plan = np.array(e_plan, dtype=float)
        self.e_plan[-1] = max(self.e_plan[-1], e_final_min)

    def reset(self, problem) -> None:
        st = problem.stages
        self._kernel = _track
        self._args = (self.e_plan, st.P_D, st.dt, problem.plant)
        self.warm_up(problem)


@njit(cache=True)
def _track(k, soc, e, e_plan, p_d, dt, plant):
    return internal_power_request((e - e_plan[k + 1]) / dt[k], p_d[k], soc, e, dt[k], plant)
