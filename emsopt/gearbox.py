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

    Parameters
    ----------
    ratios : array_like
        Gear ratios i_s [-], each > 0; 1 to ``MAX_GEARS`` (32) gears.
    final_drive : float
        Final drive ratio i_0 [-], > 0.
    efficiency : float
        Transmission efficiency eta_t [-], in [0.001, 1].
    name : str, default "gearbox"
        A label (not compared).

    Raises
    ------
    InvalidParameterError
        For a value that is not valid (a ratio <= 0, more than ``MAX_GEARS`` gears, an
        efficiency outside [0.001, 1]); the message names the field.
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
        """Overall ratio i_0 i_s of every gear [-]."""
        return self.final_drive * self.ratios
