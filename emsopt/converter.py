"""Bidirectional DC/DC converter between the SC bank and the DC bus: efficiency over power."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError
from .physics import converter_bus_power, converter_sc_power


@dataclass(frozen=True)
class Converter:
    """Efficiency ``eta_cv(abs(P_cv))``, piecewise linear over the bus-side power (seed eq. 2.21).

    P_sc = P_cv / eta when the SC discharges (P_cv >= 0), P_sc = P_cv eta when it charges.
    The map must make the SC-side power a strictly increasing function of the bus-side power
    over every whole segment (see ``converter.check_monotone_map``).

    Parameters
    ----------
    rated_power_w : float
        Limit of ``abs(P_cv)`` [W], > 0.
    power_breakpoints_w : array_like
        Grid of ``abs(P_cv)`` [W]: starting at 0, strictly increasing, at least 2 values.
    efficiency : array_like
        Efficiency eta at each breakpoint [-], in (0, 1]; held constant beyond the last
        breakpoint.
    name : str, default "converter"
        A label (not compared), used in error messages.

    Raises
    ------
    InvalidParameterError
        For a value that is not valid (a non-positive rating, a grid that does not start at
        0 W or does not increase, an efficiency outside (0, 1] or of the wrong length, or a
        map on which the SC-side power is not monotone); the message names the field.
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
        check_monotone_map(p, eta, self.name)
        set_(self, "power_breakpoints_w", p)
        set_(self, "efficiency", eta)

    def eta(self, p_cv):
        """Efficiency at a bus-side power.

        Parameters
        ----------
        p_cv : float or array_like
            Bus-side converter power [W], any sign (the map is over ``abs(p_cv)``).

        Returns
        -------
        float or numpy.ndarray
            Efficiency eta [-], of the shape of ``p_cv``.
        """
        return np.interp(np.abs(p_cv), self.power_breakpoints_w, self.efficiency)

    def sc_power(self, p_cv: float) -> float:
        """SC-side power for a bus-side power.

        Parameters
        ----------
        p_cv : float
            Bus-side converter power [W] (> 0: the SC discharges).

        Returns
        -------
        float
            SC-side power [W]: ``p_cv / eta`` when discharging, ``p_cv * eta`` when charging.
        """
        return converter_sc_power(float(p_cv), self.power_breakpoints_w, self.efficiency)

    def bus_power(self, p_sc: float) -> float:
        """Bus-side power for an SC-side power (exact inverse of :meth:`sc_power`).

        Parameters
        ----------
        p_sc : float
            SC-side converter power [W] (> 0: the SC discharges).

        Returns
        -------
        float
            Bus-side power [W].
        """
        return converter_bus_power(float(p_sc), self.power_breakpoints_w, self.efficiency)

    def kernel_args(self):
        """The arguments of physics.plant_step that describe this converter.

        Returns
        -------
        tuple
            ``(power_breakpoints_w [W], efficiency [-], rated_power_w [W])``.
        """
        return (self.power_breakpoints_w, self.efficiency, self.rated_power_w)


def map_segments(p, eta):
    """Slope and intercept of eta = b + s P on each segment [p_i, p_i+1] of a map.

    Parameters
    ----------
    p : numpy.ndarray
        Power breakpoints [W], strictly increasing.
    eta : numpy.ndarray
        Efficiency at each breakpoint [-].

    Returns
    -------
    s : numpy.ndarray
        Slope of each segment [1/W].
    b : numpy.ndarray
        Intercept of each segment [-].
    """
    s = np.diff(eta) / np.diff(p)
    return s, eta[:-1] - s * p[:-1]


def check_monotone_map(p, eta, name: str = "converter") -> None:
    """Refuse an efficiency map on which the SC-side power is not strictly increasing.

    The SC-side power must be a strictly increasing function of the bus-side power over every
    WHOLE segment (formulations/plant.md, "Assumptions and their guards"). With
    eta = b + s P on a segment:

    * discharge, P_sc = P / eta: d(P / eta)/dP = b / eta^2, of one sign on the segment: b > 0;
    * charge, ``abs(P_sc)`` = P eta: d(P eta)/dP = b + 2 s P, linear in P: > 0 at both ends.

    Then P_sc(P_cv) is a bijection of [-rated, rated] onto [P_sc(-rated), P_sc(rated)], its
    exact per-segment inverse (physics.converter_bus_power) is the only root, and the relaxation's
    SC-side range and majorant (formulations/convex.md 2.3, 2.4) hold. Checking only at the
    breakpoints is not enough: a steeply falling segment makes P eta a concave parabola whose top
    lies inside the segment.

    Parameters
    ----------
    p : numpy.ndarray
        Power breakpoints [W], strictly increasing.
    eta : numpy.ndarray
        Efficiency at each breakpoint [-].
    name : str, default "converter"
        The component's name, put in front of the error message.

    Raises
    ------
    InvalidParameterError
        Naming the first segment where the discharge or the charge power is not increasing,
        and how to change the map.
    """
    s, b = map_segments(p, eta)
    for i in range(s.size):
        where = (
            f"{name} efficiency: segment {i} ({p[i]:g} W -> {p[i + 1]:g} W, eta {eta[i]:g} -> "
            f"{eta[i + 1]:g})"
        )
        if b[i] <= 0.0:
            raise InvalidParameterError(
                f"{where}: d(P/eta)/dP = {b[i]:.4g}/eta^2 <= 0, so the SC discharge power P/eta "
                "falls as the bus power rises; valid maps have eta_i - s p_i > 0 on every "
                "segment (let eta rise less steeply)"
            )
        for end in (p[i], p[i + 1]):
            d = b[i] + 2.0 * s[i] * end
            if d <= 0.0:
                raise InvalidParameterError(
                    f"{where}: d(P*eta)/dP = {d:.4g} <= 0 at P = {end:g} W, so the SC charge "
                    f"power P*eta peaks at P = {-b[i] / (2.0 * s[i]) / 1e3:.4g} kW and falls beyond; "
                    "valid maps have d(P*eta)/dP = eta + s P > 0 over every whole segment (let "
                    "eta fall less steeply)"
                )
