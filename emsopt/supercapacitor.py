"""Supercapacitor bank: ideal capacitance plus ESR (seed fig. 2.8), voltage window, current limit."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from . import _validate as check
from ._validate import MAX_CELLS
from .errors import InvalidParameterError
from .physics import sc_energy, sc_voltage


@dataclass(frozen=True)
class Supercapacitor:
    """A bank of identical cells, cells_series x cells_parallel.

    Bank capacitance C = n_p C_cell / n_s, ESR R = n_s R_cell / n_p, rated voltage n_s V_cell.
    The SoC is energy-based, SoC_sc = E / E_max with E_max = C V_rated^2 / 2 (architecture.md section 4);
    the window soc_min..soc_max is the energy window, i.e. a voltage window
    V_rated sqrt(soc_min) .. V_rated sqrt(soc_max).

    Parameters
    ----------
    cells_series : int
        Cells in series in the bank [-], 1 to ``MAX_CELLS``.
    cells_parallel : int
        Parallel strings of the bank [-], 1 to ``MAX_CELLS``.
    cell_capacitance_f : float
        Cell capacitance [F], > 0.
    cell_esr_ohm : float
        Cell equivalent series resistance [Ohm], > 0.
    cell_rated_voltage_v : float
        Cell rated voltage [V], > 0.
    max_current_a : float
        Bank current limit [A] (charge and discharge), > 0.
    soc_min : float, default 0.25
        Lower end of the energy-based SoC window [-] (fraction), > 0.
    soc_max : float, default 1.0
        Upper end of the energy-based SoC window [-] (fraction), > ``soc_min``.
    name : str, default "supercapacitor"
        A label (not compared).

    Raises
    ------
    InvalidParameterError
        For a value that is not valid (not a number, out of range, ``soc_min`` = 0, an
        inverted window); the message names the field.
    """

    cells_series: int
    cells_parallel: int
    cell_capacitance_f: float
    cell_esr_ohm: float
    cell_rated_voltage_v: float
    max_current_a: float
    soc_min: float = 0.25
    soc_max: float = 1.0
    name: str = field(default="supercapacitor", compare=False)

    def __post_init__(self):
        set_ = object.__setattr__
        for key in ("cells_series", "cells_parallel"):
            set_(
                self,
                key,
                check.integer(f"supercapacitor {key}", getattr(self, key), maximum=MAX_CELLS),
            )
        for key in ("cell_capacitance_f", "cell_esr_ohm", "cell_rated_voltage_v", "max_current_a"):
            set_(self, key, check.positive(f"supercapacitor {key}", getattr(self, key)))
        set_(self, "soc_min", check.fraction("supercapacitor soc_min", self.soc_min))
        set_(self, "soc_max", check.fraction("supercapacitor soc_max", self.soc_max))
        if self.soc_min <= 0:
            raise InvalidParameterError(
                "supercapacitor soc_min: got 0; valid is > 0 (the voltage must stay above zero)"
            )
        check.window("supercapacitor SoC window (soc_min, soc_max)", self.soc_min, self.soc_max)

    @property
    def capacitance_f(self) -> float:
        """Bank capacitance [F]."""
        return self.cells_parallel * self.cell_capacitance_f / self.cells_series

    @property
    def esr_ohm(self) -> float:
        """Bank ESR [Ohm]."""
        return self.cells_series * self.cell_esr_ohm / self.cells_parallel

    @property
    def rated_voltage_v(self) -> float:
        """Bank rated voltage [V]."""
        return self.cells_series * self.cell_rated_voltage_v

    @property
    def energy_max_j(self) -> float:
        """E_max = C V_rated^2 / 2 [J] (SoC_sc = 1)."""
        return sc_energy(self.rated_voltage_v, self.capacitance_f)

    @property
    def energy_min_j(self) -> float:
        """Lowest allowed energy [J] (soc_min E_max)."""
        return self.soc_min * self.energy_max_j

    @property
    def energy_upper_j(self) -> float:
        """Highest allowed energy [J] (soc_max E_max)."""
        return self.soc_max * self.energy_max_j

    def voltage(self, energy_j):
        """Internal voltage of the bank at a stored energy.

        Parameters
        ----------
        energy_j : float or array_like
            Stored energy [J], >= 0.

        Returns
        -------
        float or numpy.ndarray
            Internal (open-circuit) voltage sqrt(2 E / C) [V].
        """
        return sc_voltage(energy_j, self.capacitance_f)

    def energy(self, soc):
        """Stored energy at an energy-based SoC.

        Parameters
        ----------
        soc : float or array_like
            Energy-based SoC [-] (fraction).

        Returns
        -------
        float or numpy.ndarray
            Energy soc E_max [J].
        """
        return soc * self.energy_max_j

    def with_window(self, soc_min: float, soc_max: float) -> "Supercapacitor":
        """A copy with another SoC window.

        Parameters
        ----------
        soc_min : float
            Lower end of the new energy-based SoC window [-] (fraction), > 0.
        soc_max : float
            Upper end of the new window [-] (fraction), > ``soc_min``.

        Returns
        -------
        Supercapacitor
            The same bank with the window ``soc_min`` .. ``soc_max``.

        Raises
        ------
        InvalidParameterError
            For a value outside (0, 1] or an inverted window.
        """
        return replace(self, soc_min=soc_min, soc_max=soc_max)
