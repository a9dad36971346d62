"""A method of our own, registered from outside the package and compared with the built-in
ones on the same plant, with the same bound.

The rule ("threshold"): the SC serves the demand above a threshold power and takes the
regeneration; between peaks it recharges towards full at a small power. It sees only the
present state and the present demand, so it registers as causal."""

import sys

import emsopt


class ThresholdPolicy(emsopt.Policy):
    def __init__(self, threshold_w, recharge_w):
        super().__init__()
        self.threshold_w, self.recharge_w = threshold_w, recharge_w

    def reset(self, problem):
        self.demand = problem.stages.P_D

    def decide(self, k, state):
        p_d = self.demand[k]
        if p_d > self.threshold_w:
            return p_d - self.threshold_w  # the SC shaves the peak
        if p_d < 0.0:
            return p_d  # the SC takes the regeneration (the plant clips what it cannot)
        # refill between peaks: full power until 2 % below full, then in proportion
        return -min(self.recharge_w, self.recharge_w * (1.0 - state.soc_sc) / 0.02)


def build(problem, *, threshold_kw, recharge_kw):
    if threshold_kw <= 0 or recharge_kw < 0:
        raise emsopt.InvalidParameterError(
            f"threshold: threshold_kw={threshold_kw}, recharge_kw={recharge_kw}; "
            "valid: threshold_kw > 0, recharge_kw >= 0"
        )
    return ThresholdPolicy(threshold_kw * 1e3, recharge_kw * 1e3)


emsopt.register(
    "threshold",
    build,
    knows="causal",
    description="the SC serves the demand above a threshold and takes the regeneration",
    options={
        "threshold_kw": (60.0, "demand above which the SC serves the rest [kW]"),
        "recharge_kw": (40.0, "recharge power at an empty SC between peaks [kW]"),
    },
)

problem = emsopt.load_scenario("bus-sort2").problem()
print(problem.describe())
comparison = emsopt.compare(
    problem, ["battery_only", "threshold", "moving_average", "aecms"],
    threshold={"threshold_kw": 50.0},
)  # fmt: skip
print(comparison.format_table())
r = comparison["threshold"]
print(f"threshold: {r.status}, {r.gap_pct:.2f} % above the certified bound, max C-rate "
      f"{r.metrics['c_rate_max']:.2f} 1/h against {comparison['battery_only'].metrics['c_rate_max']:.2f}")  # fmt: skip
if len(sys.argv) > 1:
    print("wrote", comparison.report(f"{sys.argv[1]}.html"))
