"""Battery pack: cells in series and parallel, Voc(SoC) and R(SoC) tables, current and SoC limits."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from ._validate import MAX_CELLS
from .ageing import CycleLifeModel
from .errors import InvalidParameterError


@dataclass(frozen=True)
class Battery:
    """A pack of identical cells (Thevenin model, seed fig. 2.6).

    Parameters are per cell where the name says so; pack values are derived:
    Voc_pack = n_series Voc_cell, R_pack = n_series / n_parallel R_cell, Q_pack = n_parallel Q_cell.
    The open-circuit voltage and the resistance are tables over SoC, interpolated linearly.

    Parameters
    ----------
    cells_series : int
        Cells in series in the pack [-], 1 to ``MAX_CELLS``.
    cells_parallel : int
        Parallel strings of the pack [-], 1 to ``MAX_CELLS``.
    cell_capacity_ah : float
        Cell capacity [A h], > 0.
    soc_breakpoints : array_like
        SoC grid of the tables [-]: fractions in [0, 1], strictly increasing, at least 2.
    cell_ocv_v : array_like
        Cell open-circuit voltage at each breakpoint [V], > 0.
    cell_resistance_ohm : array_like
        Cell internal resistance at each breakpoint [Ohm], > 0.
    max_discharge_current_a : float
        Pack discharge current limit [A], > 0.
    max_charge_current_a : float
        Pack charge current limit [A], > 0.
    soc_min : float, default 0.1
        Lower end of the allowed SoC window [-] (fraction).
    soc_max : float, default 1.0
        Upper end of the allowed SoC window [-] (fraction), > ``soc_min``.
    name : str, default "battery"
        A label (not compared).
    cycle_life : CycleLifeModel, optional
        The cells' cycle-life model, for the wear of the battery (emsopt.ageing; default
        Wang et al. 2011's graphite/LiFePO4 fit at 25 C).

    Raises
    ------
    InvalidParameterError
        For a value that is not valid (not a number, out of range, a table of the wrong
        length or not increasing, an inverted SoC window); the message names the field.

    See Also
    --------
    Supercapacitor, Converter, Powertrain

    Examples
    --------
    >>> from emsopt import Battery
    >>> pack = Battery(cells_series=100, cells_parallel=2, cell_capacity_ah=50.0,
    ...                soc_breakpoints=[0.0, 1.0], cell_ocv_v=[3.2, 4.1],
    ...                cell_resistance_ohm=[0.002, 0.001], max_discharge_current_a=300.0,
    ...                max_charge_current_a=150.0)
    >>> pack.capacity_ah
    100.0
    >>> float(pack.ocv(0.5))
    365.0
    """

    cells_series: int
    cells_parallel: int
    cell_capacity_ah: float
    soc_breakpoints: np.ndarray
    cell_ocv_v: np.ndarray
    cell_resistance_ohm: np.ndarray
    max_discharge_current_a: float
    max_charge_current_a: float
    soc_min: float = 0.1
    soc_max: float = 1.0
    name: str = field(default="battery", compare=False)
    cycle_life: CycleLifeModel = field(default_factory=CycleLifeModel)

    def __post_init__(self):
        set_ = object.__setattr__
        for key in ("cells_series", "cells_parallel"):
            set_(self, key, check.integer(f"battery {key}", getattr(self, key), maximum=MAX_CELLS))
        set_(
            self,
            "cell_capacity_ah",
            check.positive("battery cell_capacity_ah", self.cell_capacity_ah),
        )
        bp = check.array("battery soc_breakpoints", self.soc_breakpoints, increasing=True)
        if bp[0] < 0 or bp[-1] > 1 or bp.size < 2:
            raise InvalidParameterError(
                f"battery soc_breakpoints: need at least 2 values inside [0, 1], got {bp.tolist()}"
            )
        ocv = check.array("battery cell_ocv_v", self.cell_ocv_v, positive_values=True)
        res = check.array(
            "battery cell_resistance_ohm", self.cell_resistance_ohm, positive_values=True
        )
        for key, a in (("cell_ocv_v", ocv), ("cell_resistance_ohm", res)):
            if a.size != bp.size:
                raise InvalidParameterError(
                    f"battery {key}: {a.size} values for {bp.size} soc_breakpoints; give one per breakpoint"
                )
        set_(self, "soc_breakpoints", bp)
        set_(self, "cell_ocv_v", ocv)
        set_(self, "cell_resistance_ohm", res)
        for key in ("max_discharge_current_a", "max_charge_current_a"):
            set_(self, key, check.positive(f"battery {key}", getattr(self, key)))
        set_(self, "soc_min", check.fraction("battery soc_min", self.soc_min))
        set_(self, "soc_max", check.fraction("battery soc_max", self.soc_max))
        check.window("battery SoC window (soc_min, soc_max)", self.soc_min, self.soc_max)
        if not isinstance(self.cycle_life, CycleLifeModel):
            raise InvalidParameterError(
                f"battery cycle_life: expected an emsopt.ageing.CycleLifeModel, got "
                f"{type(self.cycle_life).__name__}"
            )

    # --- pack quantities ----------------------------------------------------------------------
    @property
    def capacity_ah(self) -> float:
        """Pack capacity Q [A h]."""
        return self.cells_parallel * self.cell_capacity_ah

    def wear_pct(self, current_a, dt_s):
        """The capacity each stage costs the pack [% of nominal] (its cycle-life model's
        severity-weighted Ah-throughput, formulations/ageing.md).

        Parameters
        ----------
        current_a : array_like
            Battery current per stage [A].
        dt_s : array_like
            Stage durations [s].

        Returns
        -------
        numpy.ndarray
            Wear per stage [%].
        """
        return self.cycle_life.wear_pct(current_a, dt_s, self.capacity_ah)

    @property
    def nominal_energy_kwh(self) -> float:
        """Pack nominal energy [kWh]: the capacity times the open-circuit voltage at SoC 0.5
        (what a pack's price per kWh refers to).

        Returns
        -------
        float
            The energy [kWh].
        """
        return float(self.ocv(0.5)) * self.capacity_ah / 1000.0

    @property
    def capacity_as(self) -> float:
        """Pack capacity [A s] (= 3600 Q_Ah)."""
        return 3600.0 * self.capacity_ah

    @property
    def ocv_table_v(self) -> np.ndarray:
        """Pack open-circuit voltage at the SoC breakpoints [V]."""
        return self.cells_series * self.cell_ocv_v

    @property
    def resistance_table_ohm(self) -> np.ndarray:
        """Pack internal resistance at the SoC breakpoints [Ohm]."""
        return self.cells_series / self.cells_parallel * self.cell_resistance_ohm

    def ocv(self, soc):
        """Pack open-circuit voltage at a SoC, linear in the table.

        Parameters
        ----------
        soc : float or array_like
            Battery SoC [-] (fraction); clamped to the table's ends.

        Returns
        -------
        float or numpy.ndarray
            Pack open-circuit voltage [V], of the shape of ``soc``.
        """
        return np.interp(soc, self.soc_breakpoints, self.ocv_table_v)

    def resistance(self, soc):
        """Pack internal resistance at a SoC, linear in the table.

        Parameters
        ----------
        soc : float or array_like
            Battery SoC [-] (fraction); clamped to the table's ends.

        Returns
        -------
        float or numpy.ndarray
            Pack internal resistance [Ohm], of the shape of ``soc``.
        """
        return np.interp(soc, self.soc_breakpoints, self.resistance_table_ohm)

    @property
    def nominal_energy_j(self) -> float:
        """Energy [J] between SoC 0 and 1 at open circuit (integral of Voc dQ)."""
        soc = np.linspace(0.0, 1.0, 2001)
        return float(np.trapezoid(self.ocv(soc), soc) * self.capacity_as)

    def kernel_args(self):
        """The battery's tables and limits as dp2d's kernels take them.

        The plant itself takes ``problem.plant`` (physics.PlantParameters).

        Returns
        -------
        tuple
            ``(soc_breakpoints, ocv_table_v [V], resistance_table_ohm [Ohm], capacity_as
            [A s], max_discharge_current_a [A], max_charge_current_a [A])``.
        """
        return (
            self.soc_breakpoints,
            self.ocv_table_v,
            self.resistance_table_ohm,
            self.capacity_as,
            self.max_discharge_current_a,
            self.max_charge_current_a,
        )

    def with_window(self, soc_min: float, soc_max: float) -> "Battery":
        """A copy with another SoC window.

        Parameters
        ----------
        soc_min : float
            Lower end of the new SoC window [-] (fraction).
        soc_max : float
            Upper end of the new SoC window [-] (fraction), > ``soc_min``.

        Returns
        -------
        Battery
            The same pack with the window ``soc_min`` .. ``soc_max``.

        Raises
        ------
        InvalidParameterError
            For a value outside [0, 1] or an inverted window.
        """
        from dataclasses import replace

        return replace(self, soc_min=soc_min, soc_max=soc_max)
