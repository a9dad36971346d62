"""Result: what simulate() made of a method's decisions: trajectories, metrics, ledger, plots."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .physics import COL

# architecture.md section 7: the JSON fields of every result, in this order.
METRIC_FIELDS = (
    "method", "status", "objective_J", "battery_chemical_energy_J", "battery_wear_pct",
    "soc_batt_initial",
    "soc_batt_final", "soc_batt_delta", "soc_sc_initial", "soc_sc_final", "c_rate_mean",
    "c_rate_max", "c_rate_std", "improvement_pct", "battery_loss_J", "sc_loss_J",
    "converter_loss_J", "friction_brake_J", "ledger_residual", "solve_time_s", "lower_bound_J",
    "gap_pct", "feasible",
)  # fmt: skip


def gap_pct(objective_J: float | None, bound_J: float | None) -> float | None:
    """How far an objective is above a certified lower bound: (J - LB) / abs(LB) * 100 [%].

    Parameters
    ----------
    objective_J : float or None
        The objective J [J].
    bound_J : float or None
        The certified lower bound LB [J].

    Returns
    -------
    float or None
        The gap [%]; None without an objective or a bound, or with a zero bound.
    """
    if objective_J is None or bound_J is None or bound_J == 0:
        return None
    return (objective_J - bound_J) / abs(bound_J) * 100.0


@dataclass
class Result:
    """One method's run through the plant.

    Made by :func:`simulate` (and so by :func:`solve`), not by hand. The metrics are computed at
    construction; per-stage columns of the plant table are ``result[name]``
    (physics.COLUMNS, e.g. ``result["P_B"]``), per-stage arrays through :meth:`to_pandas`.

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem that was run.
    method : str
        The method's name.
    options : dict
        The method's options.
    table : numpy.ndarray
        The plant table, shape (N, physics.NCOL), columns physics.COLUMNS.
    soc : numpy.ndarray
        Battery SoC [-] at the N + 1 stage boundaries.
    e_sc : numpy.ndarray
        SC energy [J] at the N + 1 stage boundaries.
    solve_time_s : float, default 0.0
        Time the method spent [s] (planning, and deciding in closed loop).
    predicted_objective_J : float, optional
        The method's own estimate of the objective [J].
    info : dict, optional
        What else the method reported.
    decision_times_s : numpy.ndarray, optional
        A policy's decision time per stage [s] (None for a Plan).
    reference_soc_delta : float, optional
        Battery SoC drop [-] of the reference (battery only, no recuperation), for
        improvement_pct.
    lower_bound_J : float, optional
        A certified lower bound [J] given by this result's method (a relaxation).
    bound_J : float, optional
        A relaxation's bound [J] on this problem, for gap_pct.

    Attributes
    ----------
    metrics : dict
        The metrics of architecture.md section 7 (``METRIC_FIELDS``), plus extras.
    status : str
        "ok", "infeasible" (a demand the battery could not cover) or "terminal_violated" (the
        SC misses its terminal condition).
    feasible : bool
        Whether ``status`` is "ok".
    violations : numpy.ndarray
        Stage indices with a shortfall.

    Raises
    ------
    SolverError
        Where the plant table or the trajectories hold a non-finite value (naming the stage).
    """

    problem: object
    method: str
    options: dict
    table: np.ndarray  # (N, physics.NCOL)
    soc: np.ndarray  # (N + 1,)
    e_sc: np.ndarray  # (N + 1,)
    solve_time_s: float = 0.0
    predicted_objective_J: float | None = None
    info: dict = field(default_factory=dict)
    decision_times_s: np.ndarray | None = None
    reference_soc_delta: float | None = None
    lower_bound_J: float | None = None
    bound_J: float | None = None  # a relaxation's bound on this problem, for gap_pct

    def __post_init__(self):
        finite = np.all(np.isfinite(self.table), axis=1)
        finite &= np.isfinite(self.soc[1:]) & np.isfinite(self.e_sc[1:])
        if not finite.all():
            from .errors import SolverError

            bad = int(np.flatnonzero(~finite)[0])
            raise SolverError(f"plant produced a non-finite value at stage {bad} ({self.method})")
        self.metrics = self._metrics()

    # --- per-stage access ---------------------------------------------------------------------
    def __getitem__(self, name: str) -> np.ndarray:
        """A per-stage column of the plant table (physics.COLUMNS), e.g. result['P_B']."""
        return self.table[:, COL[name]]

    @property
    def violations(self) -> np.ndarray:
        """Stages where the battery could not cover the demand (shortfall > 0)."""
        return np.flatnonzero(self["shortfall"] > 0)

    @property
    def terminal_ok(self) -> bool:
        """Whether the final SC energy meets the problem's terminal condition."""
        return self.problem.terminal_ok(self.e_sc[-1])

    @property
    def status(self) -> str:
        """The run's status: "ok", "infeasible" (a shortfall) or "terminal_violated"."""
        if self.violations.size:
            return "infeasible"
        if not self.terminal_ok:
            return "terminal_violated"
        return "ok"

    @property
    def feasible(self) -> bool:
        """Whether the run is a valid trajectory (``status`` is "ok")."""
        return self.status == "ok"

    @property
    def objective_J(self) -> float:
        """The objective [J]: battery chemical energy plus c_I sum I_B^2 dt."""
        return self.metrics["objective_J"]

    @property
    def gap_pct(self) -> float | None:
        """Gap [%] of the objective to the certified bound (None without a bound)."""
        return self.metrics["gap_pct"]

    def set_lower_bound(self, lower_bound_J: float | None) -> None:
        """Record a certified lower bound (this result is the relaxation's) and fill gap_pct.

        Parameters
        ----------
        lower_bound_J : float or None
            The relaxation's certified lower bound [J] (None: none).
        """
        self.lower_bound_J = lower_bound_J
        self.metrics = self._metrics()

    def set_gap_reference(self, bound_J: float | None) -> None:
        """Fill gap_pct against a relaxation's certified bound on the same problem.

        The result's own lower_bound_J stays null unless it is the relaxation.

        Parameters
        ----------
        bound_J : float or None
            The relaxation's certified bound [J] on this result's problem (None: none).
        """
        self.bound_J = bound_J
        self.metrics = self._metrics()

    # --- metrics -----------------------------------------------------------------------------
    def _metrics(self) -> dict:
        p = self.problem
        st = p.stages
        dt = st.dt
        t = self.table
        i_b = t[:, COL["I_B"]]
        q = p.battery.capacity_ah
        c_rate = np.abs(i_b) / q
        total_t = float(dt.sum())
        c_mean = float((c_rate * dt).sum() / total_t)
        c_std = float(math.sqrt(max(((c_rate - c_mean) ** 2 * dt).sum() / total_t, 0.0)))
        chem = float((t[:, COL["P_chem"]] * dt).sum())
        objective = p.objective_j(t)
        res = t[:, COL["ledger_residual"]]
        # relative to the ledger's largest terms (the demand too: where the stores can serve
        # nothing, a shortfall carries it)
        scale = float(((np.abs(t[:, COL["P_chem"]]) + np.abs(t[:, COL["P_sc_int"]])
                        + np.abs(st.P_D)) * dt).sum())  # fmt: skip
        ledger = max(abs(float(res.sum())), float(np.abs(res).max())) / max(scale, 1e-300)
        e_max = p.supercapacitor.energy_max_j
        d_soc = float(self.soc[0] - self.soc[-1])
        ref = self.reference_soc_delta
        improvement = None if ref in (None, 0) else (ref - d_soc) / ref * 100.0
        bound = self.lower_bound_J if self.lower_bound_J is not None else self.bound_J
        gap = gap_pct(objective, bound)
        viol = self.violations
        m = {
            "method": self.method,
            "status": self.status,
            "objective_J": objective,
            "battery_chemical_energy_J": chem,
            # capacity the trip cost the battery [% of nominal], from its cycle-life model on
            # the simulated current (emsopt.ageing, formulations/ageing.md)
            "battery_wear_pct": float(p.battery.wear_pct(i_b, dt).sum()),
            "soc_batt_initial": float(self.soc[0]),
            "soc_batt_final": float(self.soc[-1]),
            "soc_batt_delta": d_soc,
            "soc_sc_initial": float(self.e_sc[0] / e_max),
            "soc_sc_final": float(self.e_sc[-1] / e_max),
            "c_rate_mean": c_mean,
            "c_rate_max": float(c_rate.max()),
            "c_rate_std": c_std,
            "improvement_pct": improvement,
            "battery_loss_J": float((t[:, COL["battery_loss"]] * dt).sum()),
            "sc_loss_J": float((t[:, COL["sc_loss"]] * dt).sum()),
            "converter_loss_J": float((t[:, COL["converter_loss"]] * dt).sum()),
            "friction_brake_J": float((t[:, COL["P_brake"]] * dt).sum()),
            "ledger_residual": ledger,
            "solve_time_s": float(self.solve_time_s),
            "lower_bound_J": self.lower_bound_J,
            "gap_pct": gap,
            "feasible": self.status == "ok",
            # extras
            "predicted_objective_J": self.predicted_objective_J,
            "shortfall_J": float((t[:, COL["shortfall"]] * dt).sum()),
            "first_violation_stage": int(viol[0]) if viol.size else None,
            "clipped_stages": int(t[:, COL["clipped"]].sum()),
            "vehicle_friction_brake_J": float((st.P_friction_wheel * dt).sum()),
            "demand_cut_J": float((st.P_cut * dt).sum()),
            "motor_time_above_continuous_s": float(dt[st.over_continuous].sum()),
            "decision_time_max_s": None
            if self.decision_times_s is None
            else float(self.decision_times_s.max()),
        }
        return m

    def to_dict(self) -> dict:
        """Metrics as a JSON-ready dict.

        Returns
        -------
        dict
            The architecture.md section 7 fields first (``METRIC_FIELDS``, in that order), then
            the extras.
        """
        d = {k: self.metrics[k] for k in METRIC_FIELDS}
        d.update({k: v for k, v in self.metrics.items() if k not in d})
        return d

    def to_pandas(self):
        """Per-stage trajectories.

        Returns
        -------
        pandas.DataFrame
            One row per stage: position, time, demand, the plant's powers, currents and
            voltages (units in the column names), and the states at the stage start and end.
        """
        import pandas as pd

        st = self.problem.stages
        e_max = self.problem.supercapacitor.energy_max_j
        cols = {
            "s_m": st.s, "t_s": st.t, "dt_s": st.dt, "ds_m": st.ds, "v_mps": st.v,
            "P_D_W": st.P_D,
        }  # fmt: skip
        for name in (
            "P_cv_request", "P_cv", "P_sc", "I_sc", "P_sc_int", "V_sc", "P_B", "I_B", "P_chem",
            "Voc", "R_B", "P_brake", "shortfall", "battery_loss", "sc_loss", "converter_loss",
        ):  # fmt: skip
            unit = {"I_sc": "_A", "I_B": "_A", "V_sc": "_V", "Voc": "_V", "R_B": "_Ohm"}.get(
                name, "_W"
            )
            cols[name + unit] = self[name]
        cols["soc_batt"] = self.soc[:-1]
        cols["soc_batt_end"] = self.soc[1:]
        cols["E_sc_J"] = self.e_sc[:-1]
        cols["E_sc_end_J"] = self.e_sc[1:]
        cols["soc_sc"] = self.e_sc[:-1] / e_max
        cols["soc_sc_end"] = self.e_sc[1:] / e_max
        cols["c_rate"] = np.abs(self["I_B"]) / self.problem.battery.capacity_ah
        return pd.DataFrame(cols)

    def summary(self) -> str:
        """A short text report.

        Returns
        -------
        str
            Status, objective, SoCs, C-rates, losses, ledger residual, solve time and, where
            there are any, the improvement, the demand cut and the first violation.
        """
        m = self.metrics
        lines = [
            f"{self.method or 'result'} on {self.problem.name}: {m['status']}",
            f"  objective {m['objective_J'] / 3.6e6:.4f} kWh (battery chemical "
            f"{m['battery_chemical_energy_J'] / 3.6e6:.4f} kWh)",
            f"  battery SoC {m['soc_batt_initial']:.4f} -> {m['soc_batt_final']:.4f} "
            f"(delta {m['soc_batt_delta'] * 100:.3f} %), C-rate mean {m['c_rate_mean']:.3f} "
            f"max {m['c_rate_max']:.3f} std {m['c_rate_std']:.3f} 1/h",
            f"  SC SoC {m['soc_sc_initial']:.3f} -> {m['soc_sc_final']:.3f}",
            f"  losses: battery {m['battery_loss_J'] / 3.6e6:.4f}, SC {m['sc_loss_J'] / 3.6e6:.4f}, "
            f"converter {m['converter_loss_J'] / 3.6e6:.4f}, friction brakes "
            f"{m['friction_brake_J'] / 3.6e6:.4f} kWh",
            f"  ledger residual {m['ledger_residual']:.2e}, solve time {m['solve_time_s']:.4f} s",
        ]
        if m["improvement_pct"] is not None:
            lines.append(
                f"  improvement vs battery only without recuperation {m['improvement_pct']:.2f} %"
            )
        if m["demand_cut_J"] > 0:
            st = self.problem.stages
            cut = np.flatnonzero(st.P_cut > 0)
            lines.append(
                f"  demand cut (cap_demand): {m['demand_cut_J'] / 3.6e6:.4f} kWh at the wheels in "
                f"{cut.size} stages, first at stage {cut[0]} ({st.s[cut[0]]:.0f} m)"
            )
        if m["first_violation_stage"] is not None:
            k = m["first_violation_stage"]
            lines.append(
                f"  VIOLATION: first at stage {k}, shortfall {self['shortfall'][k] / 1e3:.2f} kW "
                f"({self.violations.size} stages, {m['shortfall_J'] / 3.6e6:.4f} kWh in all)"
            )
        return "\n".join(lines)

    def plot(self, axes=None, *, x: str | None = None):
        """Demand, battery and SC power, and both SoCs (the thesis's figures 3.4 to 3.6).

        Parameters
        ----------
        axes : sequence of matplotlib.axes.Axes, optional
            Three axes to draw on (default: a new figure with three rows).
        x : {"distance", "time"}, optional
            The horizontal axis: "distance" [km] (default for position-based stages) or
            "time" [s].

        Returns
        -------
        matplotlib.figure.Figure
            The figure.
        """
        import matplotlib.pyplot as plt

        st = self.problem.stages
        xs, xlabel = st.plot_axis(x)
        if axes is None:
            fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        fig = axes[0].figure
        step = dict(where="post")
        axes[0].step(xs[:-1], st.P_D / 1e3, color="k", lw=0.8, label="demand P_D", **step)
        axes[0].set_ylabel("power [kW]")
        axes[0].legend(loc="upper right")
        axes[1].step(xs[:-1], self["P_B"] / 1e3, lw=0.8, label="battery P_B", **step)
        axes[1].step(xs[:-1], self["P_cv"] / 1e3, lw=0.8, label="SC via converter P_cv", **step)
        axes[1].set_ylabel("power [kW]")
        axes[1].legend(loc="upper right")
        e_max = self.problem.supercapacitor.energy_max_j
        axes[2].plot(xs, self.soc * 100, label="battery SoC")
        axes[2].plot(xs, self.e_sc / e_max * 100, label="SC SoC (energy)")
        axes[2].set_ylabel("SoC [%]")
        axes[2].set_xlabel(xlabel)
        axes[2].legend(loc="lower left")
        from .figures import plain_text

        axes[0].set_title(f"{plain_text(self.method)} on {plain_text(self.problem.name)}")
        fig.tight_layout()
        return fig
