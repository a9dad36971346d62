"""The vehicle body: longitudinal road load (seed eqs. 2.3 to 2.7 and 2.11; architecture.md section 3)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InvalidParameterError
from .limits import MASS_RANGE_KG

GRAVITY_M_S2 = 9.80665  # standard gravity (the seed rounds to 9.8)


@dataclass(frozen=True)
class Vehicle:
    """Mass, aerodynamics, rolling resistance, rotating inertia and tyre.

    Road load at the wheel (architecture.md section 3; rolling resistance only while moving):
    F = rho/2 A_f C_d v^2 + M g (mu_r cos theta + sin theta) + M (1 + delta) v dv/ds,
    P_wheel = F v.

    Parameters
    ----------
    mass_kg : float
        Vehicle mass M [kg], within ``limits.MASS_RANGE_KG`` (1 kg to 1e6 kg).
    frontal_area_m2 : float
        Frontal area A_f [m2], > 0.
    drag_coefficient : float
        Aerodynamic drag coefficient C_d [-], >= 0.
    rolling_coefficient : float
        Rolling resistance coefficient mu_r [-], >= 0.
    air_density_kg_m3 : float
        Air density rho [kg/m3], > 0.
    rotating_mass_factor : float
        Rotating mass factor delta [-], >= 0: the rotating inertia as a share of the mass.
    tyre_radius_m : float
        Tyre (rolling) radius r_t [m], > 0.
    name : str, default "vehicle"
        A label (not compared).

    Raises
    ------
    InvalidParameterError
        For a value that is not a finite number in its range; the message names the field.
    """

    mass_kg: float
    frontal_area_m2: float
    drag_coefficient: float
    rolling_coefficient: float
    air_density_kg_m3: float
    rotating_mass_factor: float
    tyre_radius_m: float
    name: str = field(default="vehicle", compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        for key in ("mass_kg", "frontal_area_m2", "air_density_kg_m3", "tyre_radius_m"):
            set_(self, key, check.positive(f"vehicle {key}", getattr(self, key)))
        low, high = MASS_RANGE_KG
        if not low <= self.mass_kg <= high:  # a value no road vehicle has
            raise InvalidParameterError(
                f"vehicle mass_kg: got {self.mass_kg:g} kg; valid is {low:g} to {high:g} kg"
            )
        for key in ("drag_coefficient", "rolling_coefficient", "rotating_mass_factor"):
            set_(self, key, check.positive(f"vehicle {key}", getattr(self, key), allow_zero=True))

    def traction_force(self, v, a, theta, moving):
        """Force at the wheels (the road load of the class docstring).

        Parameters
        ----------
        v : float or array_like
            Mean speed [m/s] (for the aerodynamic drag).
        a : float or array_like
            Acceleration term v dv/ds [m/s2].
        theta : float or array_like
            Road grade angle [rad].
        moving : bool or array_like of bool
            Where true, rolling resistance is counted.

        Returns
        -------
        numpy.ndarray
            Traction force at the wheels [N] (> 0: driving, < 0: braking), broadcast over the
            arguments.
        """
        v = np.asarray(v, float)
        drag = 0.5 * self.air_density_kg_m3 * self.frontal_area_m2 * self.drag_coefficient * v**2
        mg = self.mass_kg * GRAVITY_M_S2
        rolling = np.where(moving, mg * self.rolling_coefficient * np.cos(theta), 0.0)
        climbing = mg * np.sin(theta)
        inertia = self.mass_kg * (1.0 + self.rotating_mass_factor) * np.asarray(a, float)
        return drag + rolling + climbing + inertia
