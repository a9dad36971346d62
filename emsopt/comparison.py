"""compare(): several methods on one problem, one table, one figure, one JSON."""

from __future__ import annotations

import json
from dataclasses import dataclass

from .methods import get_method, method_names
from .problem import PowerSplitProblem
from .result import METRIC_FIELDS, Result
from .solve import solve


@dataclass
class Comparison:
    """Results of several methods on one problem."""

    problem: PowerSplitProblem
    results: list[Result]

    def __getitem__(self, method: str) -> Result:
        for r in self.results:
            if r.method == method:
                return r
        raise KeyError(method)

    @property
    def table(self):
        """One row per method: DESIGN section 7 metrics plus what the method knows."""
        import pandas as pd

        rows = []
        for r in self.results:
            row = r.to_dict()
            row["knows"] = get_method(r.method).knows if r.method in method_names() else ""
            rows.append(row)
        df = pd.DataFrame(rows)
        return df.set_index("method")

    def to_json(self, path=None) -> str:
        """A list of objects, one per method, with the DESIGN section 7 names (and extras)."""
        text = json.dumps([r.to_dict() for r in self.results], indent=2, allow_nan=False)
        if path is not None:
            with open(path, "w") as fh:
                fh.write(text + "\n")
        return text

    def to_csv(self, path) -> None:
        """The table as CSV."""
        self.table.to_csv(path)

    def format_table(self) -> str:
        """The table for a terminal (energies in kWh, SoC in %)."""
        head = (
            f"{'method':<24}{'status':<19}{'objective':>11}{'SoC_B end':>10}{'dSoC_B':>8}"
            f"{'C mean':>8}{'C max':>8}{'SoC_SC end':>11}{'improv.':>9}{'brakes':>8}"
            f"{'gap':>8}{'time':>9}"
        )
        units = (
            f"{'':<24}{'':<19}{'[kWh]':>11}{'[%]':>10}{'[%]':>8}{'[1/h]':>8}{'[1/h]':>8}"
            f"{'[%]':>11}{'[%]':>9}{'[kWh]':>8}{'[%]':>8}{'[s]':>9}"
        )
        lines = [f"scenario {self.problem.name}", head, units]
        for r in self.results:
            m = r.metrics

            def opt(v, fmt):
                return "-" if v is None else format(v, fmt)

            lines.append(
                f"{r.method:<24}{m['status']:<19}{m['objective_J'] / 3.6e6:>11.4f}"
                f"{m['soc_batt_final'] * 100:>10.3f}{m['soc_batt_delta'] * 100:>8.3f}"
                f"{m['c_rate_mean']:>8.3f}{m['c_rate_max']:>8.3f}{m['soc_sc_final'] * 100:>11.2f}"
                f"{opt(m['improvement_pct'], '.2f'):>9}{m['friction_brake_J'] / 3.6e6:>8.3f}"
                f"{opt(m['gap_pct'], '.3f'):>8}{m['solve_time_s']:>9.3f}"
            )
        return "\n".join(lines)

    def plot(self):
        """Battery power, SC power and both SoCs per method, over distance (or time)."""
        import matplotlib.pyplot as plt

        st = self.problem.stages
        x, xlabel = st.plot_axis()
        fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
        ax[0].step(x[:-1], st.P_D / 1e3, where="post", color="k", lw=0.7)
        ax[0].set_ylabel("demand P_D [kW]")
        e_max = self.problem.supercapacitor.energy_max_j
        for r in self.results:
            ax[1].step(x[:-1], r["P_B"] / 1e3, where="post", lw=0.7, label=r.method)
            ax[2].plot(x, r.soc * 100, lw=0.9, label=r.method)
            ax[3].plot(x, r.e_sc / e_max * 100, lw=0.9, label=r.method)
        ax[1].set_ylabel("battery P_B [kW]")
        ax[2].set_ylabel("battery SoC [%]")
        ax[3].set_ylabel("SC SoC [%]")
        ax[3].set_xlabel(xlabel)
        ax[1].legend(loc="upper right", fontsize=8)
        ax[0].set_title(f"comparison on {self.problem.name}")
        fig.tight_layout()
        return fig


def compare(problem: PowerSplitProblem, methods=None, **per_method_options) -> Comparison:
    """Run ``methods`` (default: every registered method) on ``problem``;
    ``per_method_options`` maps a method name to its options dict."""
    names = list(methods) if methods else method_names()
    for key in per_method_options:
        if key not in names:
            get_method(key)  # unknown method name raises
            from .errors import InvalidParameterError

            raise InvalidParameterError(f"options given for method '{key}', which is not compared")
    results = [solve(problem, name, **per_method_options.get(name, {})) for name in names]
    return Comparison(problem, results)


__all__ = ["Comparison", "compare", "METRIC_FIELDS"]
