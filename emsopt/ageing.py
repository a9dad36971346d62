"""Battery wear: severity-weighted Ah-throughput from a published cycle-life model
(formulations/ageing.md).

The capacity loss of a graphite/LiFePO4 cell cycled at a constant C-rate ``c`` and absolute
temperature ``T`` (Wang et al., 2011, eq. 2 with table 2's pre-exponential factors):

    Q_loss [%] = B(c) exp(-(E_a - alpha c) / (R T)) A^z,

with A the Ah-throughput of the tested cell (2.2 Ah, A123 ANR26650M1), E_a = 31,700 J/mol,
alpha = 370.3 J/(mol C-rate), z = 0.55 and B(c) fitted at C/2, 2C, 6C and 10C (31,630, 21,681,
12,934, 15,512), taken linear in c between them and constant beyond. The throughput that
takes a cell from new to the end of its life (``end_of_life_loss_pct``, 20 %) at constant
conditions is then

    Gamma(c) = (Q_eol / (B(c) exp(-(E_a - alpha c) / (R T))))^(1/z)   [A h],

and the severity factor of a condition is how many times faster it consumes the life than the
nominal condition (Onori, Serrao & Rizzoni, 2016, ch. 5; Serrao et al., 2011):
sigma(c) = Gamma(c_nom) / Gamma(c). A stage of current I_B and duration dt wears the pack by

    wear [%] = Q_eol * sigma(|I_B| / Q) * |I_B| dt / (3600 Q N_nom),

with Q the pack's capacity [A h] and N_nom = Gamma(c_nom) / Q_test the equivalent full cycles
to the end of life at the nominal condition: cycling at the nominal C-rate until the
throughput reaches N_nom Q costs exactly Q_eol. The model has no SoC dependence (Wang's fit has
none) and the temperature is a parameter (no thermal model). The energy ledger is untouched:
wear is a cost, not a power.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import InvalidParameterError

GAS_CONSTANT = 8.314462618  # R [J/(mol K)]


@dataclass(frozen=True)
class CycleLifeModel:
    """Wang et al. (2011)'s cycle-life fit of a graphite/LiFePO4 cell, as a severity factor.

    Parameters
    ----------
    c_rates : tuple of float
        C-rates [1/h] at which the pre-exponential factor was fitted, increasing.
    pre_exponential : tuple of float
        The fitted factor B [-] at each of ``c_rates`` (Wang et al., table 2).
    activation_energy_j_mol : float
        E_a [J/mol].
    c_rate_coefficient_j_mol : float
        alpha [J/(mol C-rate)]: how the C-rate lowers the activation energy.
    exponent : float
        z [-], the power of the Ah-throughput.
    test_cell_capacity_ah : float
        Capacity of the tested cell [A h] (Wang's A is that cell's throughput).
    temperature_k : float
        Cell temperature [K].
    end_of_life_loss_pct : float
        Capacity loss at the end of life [%].
    nominal_c_rate : float
        The C-rate [1/h] whose severity is 1.

    Raises
    ------
    InvalidParameterError
        For non-positive values, unsorted C-rates or tables of different lengths.
    """

    c_rates: tuple = (0.5, 2.0, 6.0, 10.0)
    pre_exponential: tuple = (31630.0, 21681.0, 12934.0, 15512.0)
    activation_energy_j_mol: float = 31700.0
    c_rate_coefficient_j_mol: float = 370.3
    exponent: float = 0.55
    test_cell_capacity_ah: float = 2.2
    temperature_k: float = 298.15
    end_of_life_loss_pct: float = 20.0
    nominal_c_rate: float = 0.5

    def __post_init__(self):
        c = np.asarray(self.c_rates, dtype=float)
        b = np.asarray(self.pre_exponential, dtype=float)
        if c.ndim != 1 or c.size < 1 or c.shape != b.shape:
            raise InvalidParameterError(
                f"cycle life: {c.size} C-rates and {b.size} pre-exponential factors; give one "
                "factor per C-rate"
            )
        if not (np.all(np.isfinite(c)) and np.all(c >= 0) and np.all(np.diff(c) > 0)):
            raise InvalidParameterError(
                f"cycle life: C-rates {c.tolist()}: valid are finite values >= 0, increasing"
            )
        if not (np.all(np.isfinite(b)) and np.all(b > 0)):
            raise InvalidParameterError(
                f"cycle life: pre-exponential factors {b.tolist()}: valid are finite values > 0"
            )
        for key in ("activation_energy_j_mol", "exponent", "test_cell_capacity_ah",
                    "temperature_k", "end_of_life_loss_pct", "nominal_c_rate"):  # fmt: skip
            v = getattr(self, key)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    and v > 0):  # fmt: skip
                raise InvalidParameterError(f"cycle life: {key}={v!r}; valid is a number > 0")
        if not math.isfinite(self.c_rate_coefficient_j_mol):
            raise InvalidParameterError(
                f"cycle life: c_rate_coefficient_j_mol={self.c_rate_coefficient_j_mol!r}; "
                "valid is a finite number"
            )
        object.__setattr__(self, "c_rates", tuple(float(x) for x in c))
        object.__setattr__(self, "pre_exponential", tuple(float(x) for x in b))

    def _rate_factor(self, c):
        """B(c) exp(-(E_a - alpha c) / (R T)) [-]: the capacity loss per (A h)^z."""
        c = np.asarray(c, dtype=float)
        b = np.interp(c, self.c_rates, self.pre_exponential)
        rt = GAS_CONSTANT * self.temperature_k
        return b * np.exp(-(self.activation_energy_j_mol - self.c_rate_coefficient_j_mol * c) / rt)

    def capacity_loss_pct(self, c_rate, throughput_ah):
        """Wang et al.'s capacity loss [%] of the tested cell after ``throughput_ah`` of
        cycling at a constant ``c_rate``.

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].
        throughput_ah : float or array_like
            Ah-throughput of the tested cell [A h].

        Returns
        -------
        float or numpy.ndarray
            Capacity lost [%].
        """
        return self._rate_factor(c_rate) * np.asarray(throughput_ah, dtype=float) ** self.exponent

    def cycles_to_end_of_life(self, c_rate):
        """Equivalent full cycles to the end of life at a constant ``c_rate``: Gamma(c) /
        Q_test, the throughput per unit of capacity [A h / A h].

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].

        Returns
        -------
        float or numpy.ndarray
            Equivalent full cycles [-].
        """
        gamma = (self.end_of_life_loss_pct / self._rate_factor(c_rate)) ** (1.0 / self.exponent)
        return gamma / self.test_cell_capacity_ah

    def severity(self, c_rate):
        """sigma(c) = Gamma(c_nom) / Gamma(c) [-]: how many times faster than at the nominal
        C-rate a condition consumes the cell's life per Ah.

        Parameters
        ----------
        c_rate : float or array_like
            C-rate [1/h].

        Returns
        -------
        float or numpy.ndarray
            The severity factor (1 at ``nominal_c_rate``).
        """
        return self.cycles_to_end_of_life(self.nominal_c_rate) / self.cycles_to_end_of_life(c_rate)

    def wear_pct(self, current_a, dt_s, capacity_ah):
        """The capacity each stage costs the pack [%]: Q_eol sigma(c) abs(I) dt /
        (3600 Q N_nom), c = abs(I) / Q.

        Parameters
        ----------
        current_a : array_like
            The battery's current per stage [A] (either sign).
        dt_s : array_like
            Stage durations [s].
        capacity_ah : float
            The pack's capacity Q [A h].

        Returns
        -------
        numpy.ndarray
            Wear per stage [% of the nominal capacity].
        """
        i = np.abs(np.asarray(current_a, dtype=float))
        c = i / capacity_ah
        n_nom = self.cycles_to_end_of_life(self.nominal_c_rate)
        throughput = i * np.asarray(dt_s, dtype=float) / 3600.0  # [A h]
        return self.end_of_life_loss_pct * self.severity(c) * throughput / (capacity_ah * n_nom)
