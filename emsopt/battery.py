"""Battery pack: cells in series and parallel, Voc(SoC) and R(SoC) tables, current and SoC limits."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from ._validate import MAX_CELLS
from .errors import InvalidParameterError


@dataclass(frozen=True)
class Battery:
    """A pack of identical cells (Thevenin model, seed fig. 2.6).

    Parameters are per cell where the name says so; pack values are derived:
    Voc_pack = n_series Voc_cell, R_pack = n_series / n_parallel R_cell, Q_pack = n_parallel Q_cell.

    Args:
        cells_series, cells_parallel: pack arrangement [-].
        cell_capacity_ah: cell capacity [A h].
        soc_breakpoints: SoC grid of the tables, fractions in [0, 1], increasing.
        cell_ocv_v: cell open-circuit voltage at each breakpoint [V].
        cell_resistance_ohm: cell internal resistance at each breakpoint [Ohm].
        max_discharge_current_a, max_charge_current_a: pack current limits [A], both > 0.
        soc_min, soc_max: the allowed SoC window (fractions).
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

    # --- pack quantities ----------------------------------------------------------------------
    @property
    def capacity_ah(self) -> float:
        """Pack capacity Q [A h]."""
        return self.cells_parallel * self.cell_capacity_ah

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
        """Pack open-circuit voltage [V] at SoC (fraction), linear in the table."""
        return np.interp(soc, self.soc_breakpoints, self.ocv_table_v)

    def resistance(self, soc):
        """Pack internal resistance [Ohm] at SoC (fraction), linear in the table."""
        return np.interp(soc, self.soc_breakpoints, self.resistance_table_ohm)

    @property
    def nominal_energy_j(self) -> float:
        """Energy [J] between SoC 0 and 1 at open circuit (integral of Voc dQ)."""
        soc = np.linspace(0.0, 1.0, 2001)
        return float(np.trapezoid(self.ocv(soc), soc) * self.capacity_as)

    def kernel_args(self):
        """The battery's tables and limits as dp2d's kernels take them (the plant itself takes
        problem.plant, physics.PlantParameters)."""
        return (
            self.soc_breakpoints,
            self.ocv_table_v,
            self.resistance_table_ohm,
            self.capacity_as,
            self.max_discharge_current_a,
            self.max_charge_current_a,
        )

    def with_window(self, soc_min: float, soc_max: float) -> "Battery":
        """A copy with another SoC window."""
        from dataclasses import replace

        return replace(self, soc_min=soc_min, soc_max=soc_max)
