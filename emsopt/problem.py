"""PowerSplitProblem: stages + powertrain + objective + windows + initial and terminal states."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _validate as check
from .errors import InfeasibleProblemError, InvalidParameterError
from .physics import PlantParameters, objective_j, terminal_power
from .powertrain import Powertrain
from .route import Route
from .stages import Stages

TERMINAL_SC = ("sustain", "full", "free")


class ProblemCache:
    """What a problem carries between calls (architecture.md section 7).

    The results of computations that are functions of the problem alone, each computed on
    first use by whichever caller needs it and then shared, so that a method's result never
    depends on what ran before on the same problem object. Only the kinds declared here may be
    stored (a key is a kind or a tuple starting with one); a dict otherwise (``in``, ``[]``,
    ``get``, ``setdefault``).

    Attributes
    ----------
    KINDS : dict
        Kind -> what it holds: the only keys (or first elements of tuple keys) allowed.
    """

    KINDS = {
        "reference_soc_delta": "the SoC drop of battery_only_no_regen, the reference of "
                               "improvement_pct (None where that run is not feasible)",
        "convex_relaxation_plan": "(solver): the relaxation alone's plan run in the plant, a "
                                  "Result (convex.relaxation_plan)",
        "convex_relaxation_point": "(solver): that relaxation's P_sc and P_int per stage [W], "
                                   "where the joint program's lines are taken (solve_joint)",
        "convex_lower_bound": "(solver, joint): the certified lower bound [J]",
        "convex_joint_energy": "(solver): the SC energy [J] of the default bound's program's "
                               "solution",
        "convex_joint_dual": "(solver): that program's SC energy balance multipliers (J/J), "
                             "the grid bound's potential (convex.joint_dual)",
        "convex_joint_plan": "(solver): that solution's plan run in the plant, a Result, or "
                             "None where the program failed (convex.joint_plan)",
        "convex_bound_status": "(solver, joint): the solver status of the bound's program",
        "convex_sc_dual": "the relaxation alone's mean |multiplier| of the SC energy balance "
                          "(ecms's first guess)",
        "convex_sc_dual_stages": "the same multipliers per stage (ecms's costate shape)",
        "soc_band": "(J_ub, passes): the battery SoC band of the trajectories no worse than "
                    "J_ub, and its last pass's delta [J]",
        "joint_envelope": "(samples, eps, J_ub, coordinate, k0, k1): the envelope's lines of "
                          "stages k0 .. k1 - 1",
        "converter_majorant": "the converter's concave majorant (convex.converter_majorant)",
        "grid_lower_bound": "(points, samples, passes, J_ub, refine, start): the bound by DP over "
                            "cells of SC energy [J] (convex.grid_lower_bound)",
    }  # fmt: skip

    def __init__(self):
        self._d: dict = {}

    @classmethod
    def _check(cls, key):
        kind = key[0] if isinstance(key, tuple) else key
        if kind not in cls.KINDS:
            raise KeyError(
                f"ProblemCache: {kind!r} is not a declared kind ({', '.join(cls.KINDS)})"
            )
        return key

    def __contains__(self, key) -> bool:
        return key in self._d

    def __getitem__(self, key):
        return self._d[key]

    def __setitem__(self, key, value) -> None:
        self._d[self._check(key)] = value

    def get(self, key, default=None):
        """The value stored under ``key``, else ``default`` (as ``dict.get``).

        Parameters
        ----------
        key : str or tuple
            A kind, or a tuple starting with one.
        default : object, optional
            Returned where nothing is stored under ``key``.

        Returns
        -------
        object
            The stored value, or ``default``.
        """
        return self._d.get(key, default)

    def setdefault(self, key, value):
        """The value stored under ``key``, storing ``value`` first where there is none.

        Parameters
        ----------
        key : str or tuple
            A kind, or a tuple starting with one.
        value : object
            Stored where nothing is stored under ``key`` yet.

        Returns
        -------
        object
            The stored value.

        Raises
        ------
        KeyError
            For a key whose kind is not declared in ``KINDS``.
        """
        return self._d.setdefault(self._check(key), value)

    def __len__(self) -> int:
        return len(self._d)

    def keys(self, kind: str | None = None) -> list:
        """The keys stored, or those of one kind.

        Parameters
        ----------
        kind : str, optional
            Only the keys of this kind (the key itself or a tuple's first element).

        Returns
        -------
        list
            The keys.
        """
        return [k for k in self._d
                if kind is None or (k[0] if isinstance(k, tuple) else k) == kind]  # fmt: skip


@dataclass
class PowerSplitProblem:
    """The energy-management problem every method solves (architecture.md sections 4 and 6).

    Minimise  sum_k P_chem,k dt_k + c_I sum_k I_B,k^2 dt_k  over the converter power P_cv,k,
    subject to the plant of architecture.md section 4, the SoC windows and the terminal SC condition.

    At construction the problem is checked for static feasibility: a battery window that
    cannot supply the route's chemical energy even with the SC emptied, or a stage whose
    demand exceeds what battery and SC together can deliver, is refused.

    Parameters
    ----------
    stages : Stages
        What is driven (:func:`build_stages`).
    powertrain : Powertrain
        With what it is driven.
    soc_batt_initial : float, default 0.8
        Battery SoC at the start [-] (fraction), inside the battery window.
    soc_sc_initial : float, default 1.0
        SC energy-based SoC at the start [-] (fraction), inside the SC window.
    soc_batt_window : tuple of float, optional
        Battery SoC window (min, max) [-] (fractions); default: the battery's window.
    soc_sc_window : tuple of float, optional
        SC energy-based SoC window (min, max) [-] (fractions); default: the SC bank's window.
    terminal_sc : {"sustain", "full", "free"}, default "sustain"
        Terminal SC condition: "sustain" (E_N >= E_0, the default), "full" (E_N = E_max of
        the window, the thesis's choice) or "free".
    current_weight : float, default 0.0
        Weight c_I [W/A^2] of the battery stress term c_I I_B^2; 0 to 1e3.
    wear_weight_j_per_pct : float, default 0.0
        Weight w [J per % of the battery's capacity] of the battery's wear in the objective
        (formulations/ageing.md): 0, the default, optimises energy alone as the seed thesis
        does; ``emsopt.ageing.economic_wear_weight(battery)`` is the weight of a replacement
        price against an energy price. 0 to 1e15.
    name : str, default "problem"
        A label (the scenario's name).
    route : Route, optional
        The route the stages came from (for plots and reports).

    Attributes
    ----------
    battery : Battery
        The powertrain's battery with the problem's SoC window.
    supercapacitor : Supercapacitor
        The powertrain's SC bank with the problem's SoC window.
    cache : ProblemCache
        What the problem carries between calls (architecture.md section 7).

    Raises
    ------
    InvalidParameterError
        For a window that is not (min, max) of fractions or is inverted, an initial SoC
        outside its window, an unknown ``terminal_sc`` or a ``current_weight`` outside
        0 to 1e3 W/A^2.
    InfeasibleProblemError
        Where no state of the stores can serve the route (the static check above); the
        message names the stage and what would be needed.

    See Also
    --------
    Scenario.problem : Builds the problem of a scenario.
    solve : Runs a method on it.
    """

    stages: Stages
    powertrain: Powertrain
    soc_batt_initial: float = 0.8
    soc_sc_initial: float = 1.0
    soc_batt_window: tuple | None = None
    soc_sc_window: tuple | None = None
    terminal_sc: str = "sustain"
    current_weight: float = 0.0
    wear_weight_j_per_pct: float = 0.0
    name: str = "problem"
    route: Route | None = None
    cache: ProblemCache = field(default_factory=lambda: ProblemCache(), init=False, repr=False,
                                compare=False)  # fmt: skip
    _plant: PlantParameters | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        bat = self.powertrain.battery
        sc = self.powertrain.supercapacitor
        bw = self.soc_batt_window or (bat.soc_min, bat.soc_max)
        sw = self.soc_sc_window or (sc.soc_min, sc.soc_max)
        for name, w in (("soc_batt_window", bw), ("soc_sc_window", sw)):
            if isinstance(w, (str, bytes)) or np.size(w) != 2:
                raise InvalidParameterError(f"{name}: got {w!r}; valid is (min, max)")
        bw = (check.fraction("soc_batt_min", bw[0]), check.fraction("soc_batt_max", bw[1]))
        sw = (check.fraction("soc_sc_min", sw[0]), check.fraction("soc_sc_max", sw[1]))
        check.window("battery SoC window (soc_batt_min, soc_batt_max)", *bw)
        check.window("SC SoC window (soc_sc_min, soc_sc_max)", *sw)
        self.soc_batt_window, self.soc_sc_window = bw, sw
        self.battery = bat.with_window(*bw)
        self.supercapacitor = sc.with_window(*sw)
        self.soc_batt_initial = check.fraction("soc_batt_initial", self.soc_batt_initial)
        self.soc_sc_initial = check.fraction("soc_sc_initial", self.soc_sc_initial)
        if not bw[0] <= self.soc_batt_initial <= bw[1]:
            raise InvalidParameterError(
                f"soc_batt_initial: {self.soc_batt_initial} is outside the battery window "
                f"{bw[0]}..{bw[1]}"
            )
        if not sw[0] <= self.soc_sc_initial <= sw[1]:
            raise InvalidParameterError(
                f"soc_sc_initial: {self.soc_sc_initial} is outside the SC window {sw[0]}..{sw[1]}"
            )
        if self.terminal_sc not in TERMINAL_SC:
            raise InvalidParameterError(
                f"terminal_sc: got {self.terminal_sc!r}, valid is one of {', '.join(TERMINAL_SC)}"
            )
        # c_I of 1e3 W/A^2 already makes 100 A cost 10 MW: beyond it, a typo (1e308 gave an
        # "inf kWh" objective with status ok)
        self.current_weight = check.positive("current_weight", self.current_weight,
                                             allow_zero=True, maximum=1e3)  # fmt: skip
        self.wear_weight_j_per_pct = check.positive(
            "wear_weight_j_per_pct", self.wear_weight_j_per_pct, allow_zero=True, maximum=1e15
        )
        self._check_static_feasibility()

    # --- derived quantities -----------------------------------------------------------------
    def objective_j(self, out) -> float:
        """The objective [J] of plant rows ``out`` (physics.COLUMNS, one row per stage):
        chemical energy, c_I sum I_B^2 dt and w times the battery's wear (physics.objective_j).

        Parameters
        ----------
        out : numpy.ndarray
            The plant's rows (N x physics.NCOL).

        Returns
        -------
        float
            The objective [J].
        """
        return objective_j(out, self.stages.dt, self.current_weight, self.wear_weight_j_per_pct,
                           self.battery)  # fmt: skip

    @property
    def n(self) -> int:
        """Number of stages."""
        return self.stages.n

    @property
    def e_sc_initial(self) -> float:
        """SC energy at the start [J]."""
        return self.supercapacitor.energy(self.soc_sc_initial)

    @property
    def e_sc_terminal_min(self) -> float:
        """Lowest SC energy allowed at the end [J] by the terminal condition."""
        if self.terminal_sc == "sustain":
            return self.e_sc_initial
        if self.terminal_sc == "full":
            return self.supercapacitor.energy_upper_j
        return self.supercapacitor.energy_min_j

    def terminal_ok(self, e_final: float, rtol: float = 1e-6) -> bool:
        """Whether a final SC energy meets the terminal condition.

        Parameters
        ----------
        e_final : float
            SC energy at the end of the route [J].
        rtol : float, default 1e-6
            Tolerance, as a fraction of E_max [-].

        Returns
        -------
        bool
            True where ``e_final >= e_sc_terminal_min - rtol E_max``.
        """
        return bool(e_final >= self.e_sc_terminal_min - rtol * self.supercapacitor.energy_max_j)

    @property
    def plant(self) -> PlantParameters:
        """The plant's parameters as one named record (physics.PlantParameters), built once.

        Battery, its SoC window, SC and its energy window, converter: what physics.plant_step
        and every compiled decision take, read by name.
        """
        if self._plant is None:
            bat, sc = self.battery, self.supercapacitor
            conv = self.powertrain.converter
            f64 = np.ascontiguousarray
            self._plant = PlantParameters(
                soc_breakpoints=f64(bat.soc_breakpoints, dtype=float),
                ocv_v=f64(bat.ocv_table_v, dtype=float),
                resistance_ohm=f64(bat.resistance_table_ohm, dtype=float),
                capacity_as=float(bat.capacity_as),
                max_discharge_a=float(bat.max_discharge_current_a),
                max_charge_a=float(bat.max_charge_current_a),
                soc_min=float(bat.soc_min), soc_max=float(bat.soc_max),
                capacitance_f=float(sc.capacitance_f), esr_ohm=float(sc.esr_ohm),
                energy_min_j=float(sc.energy_min_j), energy_upper_j=float(sc.energy_upper_j),
                sc_max_current_a=float(sc.max_current_a),
                converter_power_w=f64(conv.power_breakpoints_w, dtype=float),
                converter_efficiency=f64(conv.efficiency, dtype=float),
                converter_rated_w=float(conv.rated_power_w),
            )  # fmt: skip
        return self._plant

    def max_deliverable_power_w(self) -> float:
        """Upper bound of what battery and SC together can deliver to the bus in any state.

        The battery's best over its window plus the converter's best over the SC window.

        Returns
        -------
        float
            The bound [W].
        """
        bat, sc, cv = self.battery, self.supercapacitor, self.powertrain.converter
        # Voc I - R I^2 grows with Voc and falls with R: the largest Voc and smallest R over
        # the window (tables are linear between breakpoints) bound it from above
        bp = bat.soc_breakpoints
        soc = np.concatenate(
            [[bat.soc_min, bat.soc_max], bp[(bp > bat.soc_min) & (bp < bat.soc_max)]]
        )
        voc, r = float(bat.ocv(soc).max()), float(bat.resistance(soc).min())
        i = min(bat.max_discharge_current_a, voc / (2 * r))
        p_batt = terminal_power(i, voc, r)
        v = sc.voltage(sc.energy_upper_j)
        i_sc = min(sc.max_current_a, v / (2 * sc.esr_ohm))
        p_sc = terminal_power(i_sc, v, sc.esr_ohm)
        return p_batt + min(cv.rated_power_w, cv.bus_power(p_sc))

    def _check_static_feasibility(self):
        from .methods.convex import battery_energy_shortfall

        short, k = battery_energy_shortfall(self)
        if short > 0:
            st = self.stages
            where = "the route's end" if k >= st.n else f"stage {k} (at {st.s[k]:.0f} m)"
            raise InfeasibleProblemError(
                f"infeasible: the battery's SoC window {self.battery.soc_min:.3g}.."
                f"{self.soc_batt_initial:.3g} (from the initial SoC down) cannot supply the "
                f"chemical energy the route needs by {where}, even with the SC emptied: short "
                f"by at least {short / 3.6e6:.3g} kWh; a higher initial SoC, a lower soc_min, "
                "a larger battery or a shorter route would be needed"
            )
        p_max = self.max_deliverable_power_w()
        over = np.flatnonzero(self.stages.P_D > p_max)
        if over.size:
            k = int(over[0])
            raise InfeasibleProblemError(
                f"infeasible: stage {k} (at {self.stages.s[k]:.0f} m) demands "
                f"{self.stages.P_D[k] / 1e3:.1f} kW at the DC bus, battery and SC together deliver "
                f"at most {p_max / 1e3:.1f} kW ({over.size} stages exceed it); a larger battery "
                "or SC bank, or cap_demand with a weaker motor, would be needed"
            )

    def describe(self) -> str:
        """A few lines: stages, stores, windows, terminal condition.

        Returns
        -------
        str
            The description, lines separated by newlines.
        """
        st, bat, sc = self.stages, self.battery, self.supercapacitor
        e = st.energy_summary()
        return "\n".join(
            [
                f"problem {self.name}: {st.n} {st.kind}-based stages ({st.dt_mode}), "
                f"{st.dt.sum():.0f} s, {st.ds.sum() / 1000:.2f} km",
                f"  demand at the bus: +{e['bus_positive_J'] / 3.6e6:.2f} kWh / "
                f"{e['bus_negative_J'] / 3.6e6:.2f} kWh, peak {st.P_D.max() / 1e3:.1f} kW",
                f"  battery {bat.capacity_ah:.0f} Ah, SoC {self.soc_batt_initial:.2f} in "
                f"{bat.soc_min:.2f}..{bat.soc_max:.2f}; SC {sc.energy_max_j / 3.6e6 * 1e3:.0f} Wh, "
                f"SoC {self.soc_sc_initial:.2f} in {sc.soc_min:.2f}..{sc.soc_max:.2f}; terminal "
                f"{self.terminal_sc}; c_I = {self.current_weight:g} W/A2"
                + (
                    f"; wear weight {self.wear_weight_j_per_pct:.3g} J/%"
                    if self.wear_weight_j_per_pct
                    else ""
                ),
            ]
        )
