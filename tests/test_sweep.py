"""Sweeps on Dask: the grid, a failed cell recorded while the sweep goes on, and a run killed
midway and resumed without losing or repeating a cell."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

import emsopt
from emsopt.errors import InvalidParameterError
from emsopt.sweep import Cell, grid_cells, run_cell


def test_grid_cells_and_their_errors():
    cells = grid_cells(["bus-sort2", "car-udds"], ["aecms", "mpc"],
                       {"soc_batt_initial": [0.9, 0.7], "mpc.horizon": [10, 20, 30]})  # fmt: skip
    # per scenario and initial SoC: aecms once, mpc once per horizon
    assert len(cells) == 2 * 2 * (1 + 3)
    assert len({c.cell_id for c in cells}) == len(cells)
    assert {c.parameters().get("mpc.horizon") for c in cells if c.method == "mpc"} == {10, 20, 30}
    with pytest.raises(InvalidParameterError, match="unknown scenario key"):
        grid_cells(["bus-sort2"], ["aecms"], {"soc_initial": [0.9]})
    with pytest.raises(InvalidParameterError, match="not swept"):
        grid_cells(["bus-sort2"], ["aecms"], {"mpc.horizon": [10]})
    with pytest.raises(InvalidParameterError, match="unknown option"):
        grid_cells(["bus-sort2"], ["mpc"], {"mpc.horizn": [10]})
    with pytest.raises(InvalidParameterError, match="no values"):
        grid_cells(["bus-sort2"], ["aecms"], {"soc_batt_initial": []})


def test_a_failing_cell_records_its_error():
    row = run_cell(Cell("bus-sort2", "aecms", (("soc_batt_initial", 0.05),), ()), bound=False)
    assert row["status"] == "error" and "soc_batt_initial" in row["error"]
    ok = run_cell(Cell("bus-sort2", "aecms", (("route.laps", 1),), ()))
    assert ok["error"] == "" and ok["status"] == "ok" and ok["gap_pct"] >= 0


def _rows(path):
    if not path.exists():
        return 0
    return max(0, sum(1 for line in path.read_text().splitlines() if line) - 1)


def test_sweep_killed_midway_resumes_on_two_workers(tmp_path):
    out = tmp_path / "sweep.csv"
    args = ["--scenarios", "bus-sort2", "--methods", "mpc,aecms",
            "--param", "route.laps=1,2", "--param", "mpc.horizon=10,15,20,25,30",
            "--param", "soc_batt_initial=0.9,0.5", "--out", str(out), "--workers", "2"]  # fmt: skip
    total = 2 * 2 * (5 + 1)
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "emsopt.cli", "sweep", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)  # fmt: skip
    t0 = time.time()
    while _rows(out) < 4 and proc.poll() is None and time.time() - t0 < 300:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the client and its local cluster's workers
    proc.wait()
    first = pd.read_csv(out, dtype={"error": str})
    assert 4 <= len(first) < total, "the sweep was not stopped midway"
    # resume: the finished cells are skipped, the rest run, nothing twice
    df = emsopt.sweep(["bus-sort2"], ["mpc", "aecms"],
                      {"route.laps": [1, 2], "mpc.horizon": [10, 15, 20, 25, 30],
                       "soc_batt_initial": [0.9, 0.5]},
                      out=out, workers=2, progress=False)  # fmt: skip
    raw = pd.read_csv(out, dtype={"error": str})
    assert len(raw) == total and raw["cell_id"].is_unique
    assert len(df) == total and (df["status"] == "ok").all()
    kept = raw.set_index("cell_id").loc[first["cell_id"], "worker"]
    assert list(kept) == list(first["worker"])  # the first run's rows are untouched
    assert (df["gap_pct"] >= -1e-4).all()
    # every row of a problem carries the same bound, and its gap is measured against it
    assert df.groupby(["route.laps", "soc_batt_initial"])["bound_J"].nunique().eq(1).all()
    gap = (df["objective_J"] - df["bound_J"]) / df["bound_J"].abs() * 100
    np.testing.assert_allclose(df["gap_pct"], gap, rtol=1e-9)


def test_failed_cells_are_recorded_and_retried_on_request(tmp_path):
    out = tmp_path / "f.csv"
    grid = {"soc_batt_initial": [0.9, 0.05], "route.laps": [1]}
    df = emsopt.sweep(["bus-sort2"], ["aecms"], grid, out=out, workers=2, progress=False)
    assert len(df) == 2
    bad = df[df["error"] != ""]
    assert len(bad) == 1 and "outside the battery window" in bad["error"].iloc[0]
    again = emsopt.sweep(["bus-sort2"], ["aecms"], grid, out=out, workers=1, progress=False,
                         retry_failed=True)  # fmt: skip
    raw = pd.read_csv(out)  # the failed cell ran once more, its row replaced, not repeated
    assert len(again) == 2 and len(raw) == 2 and raw["cell_id"].is_unique
    with pytest.raises(InvalidParameterError, match="another sweep"):
        emsopt.sweep(["bus-sort2"], ["aecms"], {"current_weight": [0.0]}, out=out, progress=False)


def test_sweep_on_an_existing_cluster_by_its_scheduler_address(tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:  # fmt: skip
        df = emsopt.sweep(["bus-sort2"], ["aecms", "battery_only"], {"route.laps": [1]},
                          out=tmp_path / "s.csv", scheduler=cluster.scheduler_address,
                          progress=False)  # fmt: skip
        assert len(df) == 2 and (df["status"] == "ok").all()
        assert df["worker"].nunique() == 1  # the cluster's one worker ran both
    with pytest.raises(InvalidParameterError, match="cannot reach the Dask scheduler"):
        emsopt.sweep(["bus-sort2"], ["aecms"], {"route.laps": [1]}, out=tmp_path / "t.csv",
                     scheduler="tcp://127.0.0.1:9", progress=False)  # fmt: skip


def test_cell_ids_are_stable_and_values_are_checked_before_any_cell_runs():
    a = grid_cells(["bus-sort2"], ["aecms", "mpc"],
                   {"soc_batt_initial": [0.9, 0.7], "mpc.horizon": [10, 20]})  # fmt: skip
    b = grid_cells(["bus-sort2"], ["mpc", "aecms"],
                   {"mpc.horizon": np.array([10, 20]), "soc_batt_initial": [0.9, 0.7, 0.9]})  # fmt: skip
    assert {c.cell_id for c in a} == {c.cell_id for c in b}  # order, numpy, duplicates
    c = grid_cells(["bus-sort2"], ["aecms"], {"sc_cells_parallel": np.arange(1, 3)})
    assert [dict(x.overrides)["sc_cells_parallel"] for x in c] == [1, 2]
    with pytest.raises(InvalidParameterError, match="expected a int"):
        grid_cells(["bus-sort2"], ["aecms"], {"sc_cells_parallel": [1.5]})
    with pytest.raises(InvalidParameterError, match="same scenario key"):
        grid_cells(["bus-sort2"], ["aecms"],
                   {"soc_batt_initial": [0.9], "problem.soc_batt_initial": [0.8]})  # fmt: skip
    # the bound is part of a cell's identity: a run without it is another cell
    d = grid_cells(["bus-sort2"], ["aecms"], {"soc_batt_initial": [0.9]}, bound=False)
    assert d[0].cell_id not in {x.cell_id for x in a}


def test_a_cut_line_is_dropped_in_place_and_a_cut_header_starts_afresh(tmp_path):
    from emsopt.sweep import Table

    t = Table(tmp_path / "t.csv", ["route.laps"])
    t.append({"cell_id": "a", "scenario": "s", "method": "m", "status": "ok"})
    t.append({"cell_id": "b", "scenario": "s", "method": "m", "status": "ok"})
    with open(t.path, "a") as fh:
        fh.write("c,s,m,1,ok,4.2")  # a kill in the middle of a line
    assert set(t.finished(retry_failed=False)) == {"a", "b"}
    assert t.path.read_text().endswith("\n")
    t.append({"cell_id": "w", "error": "worker failure: KilledWorker: x"})
    assert "w" not in t.finished(retry_failed=False)  # runs again on resume
    (tmp_path / "h.csv").write_text("cell_id,scen")  # a kill during the first write
    assert Table(tmp_path / "h.csv", ["route.laps"]).finished(False) == {}


def test_a_row_whose_bound_a_worker_failure_stopped_runs_again(tmp_path):
    from emsopt.sweep import WORKER_FAILURE, Table

    table = Table(tmp_path / "b.csv", ["soc_batt_initial"])
    table.append({"cell_id": "a", "scenario": "bus-sort2", "method": "aecms", "error": "",
                  "bound_error": f"{WORKER_FAILURE}KilledWorker: the worker died"})  # fmt: skip
    table.append({"cell_id": "b", "scenario": "bus-sort2", "method": "aecms", "error": "",
                  "bound_error": "SolverError: convex: solver CLARABEL failed"})  # fmt: skip
    table.append({"cell_id": "c", "scenario": "bus-sort2", "method": "aecms", "error": ""})
    # a bound the solver refused is a result (kept); one a dead worker stopped is not
    assert table.finished(retry_failed=False) == {"b": "", "c": ""}


def _one_row_per_cell(path):
    text = path.read_text()
    header = text.splitlines()[0]
    assert text.count(header) == 1  # one header
    raw = pd.read_csv(path, dtype={"error": str})
    assert raw["cell_id"].is_unique
    return raw


def test_a_second_sweep_on_a_table_in_use_is_refused_and_the_table_keeps_one_row_per_cell(
    tmp_path,
):
    """Issue 13: two sweeps on one CSV both ran every cell (24 cells, 48 rows). Now the second
    is refused at once (one line, exit 2) while the first holds the table's lock, and the first
    ends with one header and one row per cell."""
    out = tmp_path / "two.csv"
    args = ["sweep", "--scenarios", "bus-sort2", "--methods", "aecms,battery_only",
            "--param", "route.laps=1", "--param", "soc_batt_initial=0.9,0.8,0.7,0.6",
            "--out", str(out), "--workers", "1"]  # fmt: skip
    env = {**os.environ, "MPLBACKEND": "Agg"}
    first = subprocess.Popen([sys.executable, "-m", "emsopt.cli", *args], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    lock = tmp_path / "two.csv.lock"
    t0 = time.time()
    while not lock.exists() and first.poll() is None and time.time() - t0 < 120:
        time.sleep(0.02)
    second = subprocess.run([sys.executable, "-m", "emsopt.cli", *args], env=env,
                            capture_output=True, text=True)  # fmt: skip
    first.wait(timeout=600)
    assert first.returncode == 0
    if second.returncode == 0:  # the first had already finished: the second skipped every cell
        assert "8 already in" in second.stderr
    else:
        assert second.returncode == 2
        err = [line for line in second.stderr.splitlines() if line.strip()]
        assert len(err) == 1 and "another sweep" in err[0] and "Traceback" not in second.stderr
    raw = _one_row_per_cell(out)
    assert len(raw) == 8


def test_the_lock_refuses_a_second_writer_in_the_same_process_too(tmp_path):
    from emsopt.sweep import Table

    a, b = Table(tmp_path / "x.csv", []), Table(tmp_path / "x.csv", [])
    with a.exclusive():
        with pytest.raises(InvalidParameterError, match="another sweep"):
            with b.exclusive():
                pass
    with b.exclusive():  # released when the first sweep ends
        pass


def test_a_worker_failure_row_is_replaced_on_resume_never_repeated(tmp_path):
    """Issue 13: a cell a worker failure stopped (a MemoryError the sweep did not catch) ran
    again on every resume, each time appending a row (8 cells, 12 rows). Now its row is
    replaced: after two resumes, one row per cell."""
    from emsopt.sweep import WORKER_FAILURE, Table

    out = tmp_path / "w.csv"
    grid = {"soc_batt_initial": [0.9, 0.8], "route.laps": [1]}
    cells = grid_cells(["bus-sort2"], ["aecms"], grid)
    keys = sorted(dict.fromkeys(k for c in cells for k in c.parameters()))
    table = Table(out, keys)
    for c in cells:  # the first run: every cell stopped by a dead worker
        table.append({"cell_id": c.cell_id, "scenario": c.scenario, "method": c.method,
                      **c.parameters(), "status": "error",
                      "error": f"{WORKER_FAILURE}KilledWorker: out of memory"})  # fmt: skip
    table.append({"cell_id": cells[0].cell_id, "scenario": "bus-sort2", "method": "aecms",
                  "status": "error", "error": f"{WORKER_FAILURE}KilledWorker: again"})  # fmt: skip
    for _ in range(2):
        df = emsopt.sweep(["bus-sort2"], ["aecms"], grid, out=out, workers=1, progress=False)
        raw = _one_row_per_cell(out)
        assert len(raw) == 2 and (raw["error"].fillna("") == "").all()
        assert (df["status"] == "ok").all()


def test_a_memory_error_in_a_cell_is_an_error_row_not_a_worker_failure(monkeypatch):
    import importlib

    sweep_module = importlib.import_module("emsopt.sweep")  # emsopt.sweep is also a function

    def boom(*args, **kwargs):
        raise MemoryError("Unable to allocate 7.3 TiB")

    monkeypatch.setattr(sweep_module, "cell_problem", boom)
    row = run_cell(Cell("bus-sort2", "aecms", (), ()), bound=False)
    assert row["status"] == "error" and row["error"].startswith("MemoryError: Unable")
