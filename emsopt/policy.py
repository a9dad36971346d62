"""What a method returns: a Plan (open loop) or a Policy (closed loop) (architecture.md section 6)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InvalidParameterError


@dataclass
class Plan:
    """Open-loop decisions for every stage.

    Parameters
    ----------
    P_cv : array_like
        Requested converter power at the bus side [W], one per stage (> 0: SC discharges);
        every value finite.
    P_brake : array_like, optional
        Requested friction braking at the bus side [W] (>= 0), one per stage; the plant
        allows it only up to the motor's regenerated power of the stage.
    predicted_objective_J : float, optional
        The method's own estimate of the objective [J], reported beside the simulated one,
        never instead of it.
    info : dict, optional
        Anything else the method wants to report (iterations, slack, ...).
    lower_bound_J : float, optional
        A relaxation's certified lower bound [J] on the objective of every feasible policy of
        the problem (None for every other method).

    Raises
    ------
    InvalidParameterError
        For a value of ``P_cv`` or ``P_brake`` that is not finite, or a ``P_brake`` of another
        length than ``P_cv``.

    See Also
    --------
    Policy : The closed-loop alternative.
    simulate : Runs a Plan through the plant.

    Examples
    --------
    >>> from emsopt import Plan
    >>> plan = Plan([0.0, 5e3, -2e3])
    >>> len(plan)
    3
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
    """What a closed-loop policy sees at the start of stage k.

    Parameters
    ----------
    k : int
        Stage index, 0 to N - 1.
    soc_batt : float
        Battery SoC [-] (fraction).
    e_sc : float
        SC energy [J].
    soc_sc : float
        SC energy-based SoC [-] (fraction of E_max).
    v_sc : float
        SC internal voltage [V].
    """

    k: int
    soc_batt: float
    e_sc: float
    soc_sc: float
    v_sc: float


class Policy:
    """Closed-loop controller: ``reset(problem)``, then ``decide(k, state) -> P_cv`` [W].

    ``reset(problem)`` is called once, then ``decide(k, state)`` at every stage.

    Subclasses override :meth:`decide` (and :meth:`reset` where they prepare anything). They
    may set ``predicted_objective_J`` (their own estimate), ``lower_bound_J`` (a relaxation's
    certified bound) and ``info``.

    Attributes
    ----------
    predicted_objective_J : float or None
        The policy's own estimate of the objective [J] (None: no estimate).
    lower_bound_J : float or None
        A relaxation's certified lower bound [J] (None for every other method).
    info : dict
        Anything else the policy wants to report.

    See Also
    --------
    Plan : The open-loop alternative.
    simulate : Runs a Policy through the plant.
    """

    predicted_objective_J: float | None = None
    lower_bound_J: float | None = None

    def __init__(self):
        self.info: dict = {}

    def reset(self, problem) -> None:  # pragma: no cover - trivial default
        """Prepare for a run of ``problem`` (called by simulate before stage 0).

        Parameters
        ----------
        problem : PowerSplitProblem
            The problem about to be run.
        """

    def decide(self, k: int, state: PlantState) -> float:
        """Requested converter power for stage k.

        Parameters
        ----------
        k : int
            Stage index, 0 to N - 1.
        state : PlantState
            The plant's state at the start of stage k.

        Returns
        -------
        float
            Requested converter power at the bus side [W] (> 0: SC discharges); simulate
            refuses a value that is not a finite number.

        Raises
        ------
        NotImplementedError
            In the base class: subclasses implement it.
        """
        raise NotImplementedError


def _finite(name: str, value) -> np.ndarray:
    a = np.asarray(value, dtype=float).ravel()
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InvalidParameterError(f"{name}: value at stage {bad[0]} is {a[bad[0]]}, not finite")
    return a
