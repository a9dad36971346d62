"""Bidirectional DC/DC converter between the SC bank and the DC bus: efficiency over power."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError
from .physics import converter_bus_power, converter_sc_power


@dataclass(frozen=True)
class Converter:
    """Efficiency eta_cv(|P_cv|), piecewise linear over the bus-side power (seed eq. 2.21).

    P_sc = P_cv / eta when the SC discharges (P_cv >= 0), P_sc = P_cv eta when it charges.

    Args:
        rated_power_w: |P_cv| limit [W].
        power_breakpoints_w: |P_cv| grid [W], starting at 0, increasing.
        efficiency: eta at each breakpoint, in (0, 1]; held constant beyond the last breakpoint.
    """

    rated_power_w: float
    power_breakpoints_w: np.ndarray
    efficiency: np.ndarray
    name: str = field(default="converter", compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "rated_power_w", check.positive("converter rated_power_w", self.rated_power_w))
        p = check.array("converter power_breakpoints_w", self.power_breakpoints_w, increasing=True)
        eta = check.array("converter efficiency", self.efficiency, positive_values=True)
        if p[0] != 0.0 or p.size < 2:
            raise InvalidParameterError(
                "converter power_breakpoints_w: need at least 2 values starting at 0 W, got "
                f"{p.tolist()}"
            )
        if eta.size != p.size:
            raise InvalidParameterError(
                f"converter efficiency: {eta.size} values for {p.size} power breakpoints; "
                "give one per breakpoint"
            )
        if np.any(eta > 1.0):
            i = int(np.flatnonzero(eta > 1.0)[0])
            raise InvalidParameterError(
                f"converter efficiency: value at index {i} is {eta[i]}, valid is 0 < eta <= 1"
            )
        # The map must make P_sc a strictly increasing function of P_cv on both sides, or the
        # inverse is not unique: P / eta(P) and P eta(P) increasing at every breakpoint.
        g = p / eta
        h = p * eta
        if np.any(np.diff(g) <= 0) or np.any(np.diff(h) <= 0):
            raise InvalidParameterError(
                "converter efficiency: the map makes SC power non-monotonic in converter power "
                "(P/eta(P) and P*eta(P) must increase); use a smoother efficiency curve"
            )
        set_(self, "power_breakpoints_w", p)
        set_(self, "efficiency", eta)

    def eta(self, p_cv):
        """Efficiency at bus-side power p_cv [W] (any sign)."""
        return np.interp(np.abs(p_cv), self.power_breakpoints_w, self.efficiency)

    def sc_power(self, p_cv: float) -> float:
        """SC-side power [W] for bus-side power p_cv [W]."""
        return converter_sc_power(float(p_cv), self.power_breakpoints_w, self.efficiency)

    def bus_power(self, p_sc: float) -> float:
        """Bus-side power [W] for SC-side power p_sc [W] (exact inverse of sc_power)."""
        return converter_bus_power(float(p_sc), self.power_breakpoints_w, self.efficiency)

    def kernel_args(self):
        """The arguments of physics.plant_step that describe this converter."""
        return (self.power_breakpoints_w, self.efficiency, self.rated_power_w)
