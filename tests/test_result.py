"""Result: its table, to_pandas, plot and summary, and a Comparison of results."""

import pytest

import emsopt


def test_result_table_plot_and_comparison(sort2_problem):
    import matplotlib

    matplotlib.use("Agg")
    comp = emsopt.compare(sort2_problem, ["battery_only_no_regen", "battery_only"])
    res = comp["battery_only"]
    df = res.to_pandas()
    assert len(df) == sort2_problem.n
    assert {"P_B_W", "I_B_A", "soc_batt", "soc_sc", "c_rate"} <= set(df.columns)
    assert df["soc_batt_end"].iloc[-1] == pytest.approx(res.metrics["soc_batt_final"])
    assert len(res.plot().axes) == 3
    assert len(comp.plot().axes) == 4
    assert list(comp.table.index) == ["battery_only_no_regen", "battery_only"]
    assert "battery_only" in comp.format_table()
