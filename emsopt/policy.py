"""What a method returns: a Plan (open loop) or a Policy (closed loop) (architecture.md section 6)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidParameterError


@dataclass
class Plan:
    """Open-loop decisions for every stage.

    Args:
        P_cv: requested converter power at the bus side [W], one per stage (> 0: SC discharges).
        P_brake: requested friction braking at the bus side [W] (>= 0), optional; the plant
            allows it only up to the motor's regenerated power of the stage.
        predicted_objective_J: the method's own estimate of the objective, reported beside the
            simulated one, never instead of it.
        info: anything else the method wants to report (iterations, slack, ...).
        lower_bound_J: a relaxation's certified lower bound [J] on the objective of every
            feasible policy of the problem (None for every other method).
    """

    P_cv: np.ndarray
    P_brake: np.ndarray | None = None
    predicted_objective_J: float | None = None
    info: dict = field(default_factory=dict)
    lower_bound_J: float | None = None

    def __post_init__(self):
        self.P_cv = _finite("Plan.P_cv", self.P_cv)
        if self.P_brake is not None:
            self.P_brake = _finite("Plan.P_brake", self.P_brake)
            if self.P_brake.size != self.P_cv.size:
                raise InvalidParameterError(
                    f"Plan.P_brake: {self.P_brake.size} values for {self.P_cv.size} stages"
                )

    def __len__(self) -> int:
        return int(self.P_cv.size)


@dataclass
class PlantState:
    """What a closed-loop policy sees at the start of stage k."""

    k: int
    soc_batt: float
    e_sc: float
    soc_sc: float
    v_sc: float


class Policy:
    """Closed-loop controller: ``reset(problem)`` once, then ``decide(k, state) -> P_cv`` [W]
    at every stage. Subclasses may set ``predicted_objective_J`` (their own estimate),
    ``lower_bound_J`` (a relaxation's certified bound) and ``info``."""

    predicted_objective_J: float | None = None
    lower_bound_J: float | None = None

    def __init__(self):
        self.info: dict = {}

    def reset(self, problem) -> None:  # pragma: no cover - trivial default
        """Prepare for a run of ``problem`` (called by simulate before stage 0)."""

    def decide(self, k: int, state: PlantState) -> float:
        """Requested converter power [W] for stage k."""
        raise NotImplementedError


def _finite(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float).ravel()
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InvalidParameterError(f"{name}: value at stage {bad[0]} is {a[bad[0]]}, not finite")
    return a
