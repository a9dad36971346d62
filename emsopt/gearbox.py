"""Gearbox and final drive: ratios and a constant mechanical efficiency."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError

MAX_GEARS = 32


@dataclass(frozen=True)
class Gearbox:
    """Gear ratios i_s, final drive i_0 and transmission efficiency eta_t (seed eq. 2.8).

    Motor speed omega = v i_0 i_s / r_t; the shaft power is P_wheel / eta_t when driving and
    P_wheel eta_t when braking. The gear is chosen per stage (see powertrain.Powertrain.demand).
    """

    ratios: np.ndarray
    final_drive: float
    efficiency: float
    name: str = field(default="gearbox", compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "ratios", check.array("gearbox ratios", self.ratios, positive_values=True))
        if self.ratios.size > MAX_GEARS:  # the demand is computed for every gear at every stage
            raise InvalidParameterError(
                f"gearbox ratios: {self.ratios.size:,} gears; valid is 1 to {MAX_GEARS}"
            )
        set_(self, "final_drive", check.positive("gearbox final_drive", self.final_drive))
        set_(self, "efficiency", check.fraction("gearbox efficiency", self.efficiency, low=1e-3))

    @property
    def total_ratios(self) -> np.ndarray:
        """i_0 i_s for every gear."""
        return self.final_drive * self.ratios
