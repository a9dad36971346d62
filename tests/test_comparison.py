"""compare_sweep reports its progress: one call per run, with the swept value and method."""

import emsopt


def test_a_sweep_reports_every_run():
    scenario = emsopt.load_scenario("bus-sort2")
    calls = []
    sweep = emsopt.compare_sweep(
        scenario, "moving_average.battery_horizon", [60, 110], ["battery_only", "moving_average"],
        progress=lambda i, n, label, result: calls.append((i, n, label, result.status)),
    )  # fmt: skip
    assert [c[:2] for c in calls] == [(1, 4), (2, 4), (3, 4), (4, 4)]
    assert calls[1][2] == "moving_average.battery_horizon=60 moving_average"
    assert calls[3][2] == "moving_average.battery_horizon=110 moving_average"
    assert len(sweep.comparisons) == 2
    calls.clear()
    emsopt.compare_sweep(scenario, "soc_batt_initial", [0.7, 0.8], ["battery_only"],
                         progress=lambda i, n, label, r: calls.append((i, n, label)))  # fmt: skip
    assert calls == [(1, 2, "soc_batt_initial=0.7 battery_only"),
                     (2, 2, "soc_batt_initial=0.8 battery_only")]  # fmt: skip
