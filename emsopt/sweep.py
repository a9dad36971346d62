"""Sweeps: a grid of scenarios x methods x parameters, run on Dask, one row per cell in a CSV
table that is written as cells finish.

A cell is (scenario, method, parameter values). Parameters are scenario keys (as ``--set`` takes
them: ``soc_batt_initial``, ``sc_cells_parallel``, ``current_weight``, ...), which apply to every
cell, or ``METHOD.OPTION`` (``mpc.horizon``, ``dp.grid_points``), which apply to that method's
cells only (the other methods run once per value of the rest). Every row carries the cell's
key (``cell_id``), its parameter values, the DESIGN section 7 metrics with the gap to the
certified bound of the cell's problem, and ``error`` (empty, or the exception that stopped the
cell: a failed cell is recorded and the sweep goes on).

Nothing is lost when a run is stopped: each finished cell is appended to the table at once (one
``write`` of a whole line, flushed); a rerun with the same output reads the table, skips the
cells already in it (failed ones too, unless ``retry_failed``) and appends the rest. A line a
kill cut short is dropped on resume.

The cells run on ``dask.distributed``: a local cluster of ``workers`` processes by default (one
thread each, numba limited to ``threads_per_worker`` threads), or an existing cluster given by
its scheduler address.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import EmsoptError, InvalidParameterError

KEY_COLUMNS = ("cell_id", "scenario", "method")
TAIL_COLUMNS = ("error", "cell_wall_s", "worker")


@dataclass(frozen=True)
class Cell:
    """One cell of a sweep: a scenario, a method, scenario overrides and method options."""

    scenario: str
    method: str
    overrides: tuple  # ((key, value), ...) scenario keys
    options: tuple  # ((option, value), ...) method options

    @property
    def cell_id(self) -> str:
        text = json.dumps([self.scenario, self.method, list(self.overrides), list(self.options)],
                          sort_keys=True, default=str)  # fmt: skip
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    def parameters(self) -> dict:
        out = dict(self.overrides)
        out.update({f"{self.method}.{k}": v for k, v in self.options})
        return out


def grid_cells(scenarios, methods, parameters: dict | None = None, method_options=None):
    """The cells of a grid (see the module doc); validates every name and key first."""
    from .methods import get_method
    from .scenario import load_scenario, resolve_key

    scenarios = list(scenarios)
    methods = list(methods)
    if not scenarios or not methods:
        raise InvalidParameterError("sweep: give at least one scenario and one method")
    parameters = dict(parameters or {})
    method_options = dict(method_options or {})
    for name in methods:
        get_method(name)  # unknown names raise
    for name in scenarios:
        load_scenario(name)
    scen_keys, meth_keys = {}, {}
    for key, values in parameters.items():
        values = list(values)
        if not values:
            raise InvalidParameterError(f"sweep: parameter '{key}' has no values")
        method, dot, option = key.partition(".")
        if dot and method in methods:
            get_method(method).resolve_options({option: None})  # an unknown option raises
            meth_keys.setdefault(method, {})[option] = values
        elif dot and method not in methods and _is_method(method):
            raise InvalidParameterError(
                f"sweep: parameter '{key}' is for method '{method}', which is not swept "
                f"({', '.join(methods)})"
            )
        else:
            resolve_key(key)  # an unknown scenario key raises
            scen_keys[key] = values
    for name, opts in method_options.items():
        if name not in methods:
            raise InvalidParameterError(f"sweep: options given for '{name}', which is not swept")
        get_method(name).resolve_options(opts)
    cells = []
    s_items = list(scen_keys.items())
    for scenario in scenarios:
        for s_vals in itertools.product(*(v for _, v in s_items)):
            overrides = tuple((k, v) for (k, _), v in zip(s_items, s_vals))
            for method in methods:
                m_items = list(meth_keys.get(method, {}).items())
                base = dict(method_options.get(method, {}))
                for m_vals in itertools.product(*(v for _, v in m_items)):
                    opts = {**base, **{k: v for (k, _), v in zip(m_items, m_vals)}}
                    cells.append(Cell(scenario, method, overrides, tuple(sorted(opts.items()))))
    return cells


def _is_method(name):
    from .methods import method_names

    return name in method_names()


_BOUNDS: dict = {}


def run_cell(cell: Cell, bound: bool = True, numba_threads: int = 1) -> dict:
    """Run one cell (in a worker): the row of the table. Never raises for an emsopt error or a
    solver failure: the row's ``error`` says what happened."""
    import os
    import socket

    t0 = time.perf_counter()
    row = {"cell_id": cell.cell_id, "scenario": cell.scenario, "method": cell.method,
           **cell.parameters(), "error": "",
           "worker": f"{socket.gethostname()}:{os.getpid()}"}  # fmt: skip
    try:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
        from .methods.convex import lower_bound
        from .scenario import load_scenario
        from .solve import solve

        problem = load_scenario(cell.scenario, dict(cell.overrides)).problem()
        result = solve(problem, cell.method, **dict(cell.options))
        if bound and result.lower_bound_J is None:
            key = (cell.scenario, cell.overrides)
            if key not in _BOUNDS:
                _BOUNDS[key] = lower_bound(problem)
            result.set_gap_reference(_BOUNDS[key])
        row.update({k: v for k, v in result.to_dict().items() if k != "method"})
    except (EmsoptError, ArithmeticError, ValueError, RuntimeError) as exc:
        row["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        row["status"] = "error"
    row["cell_wall_s"] = time.perf_counter() - t0
    return row


class Table:
    """The sweep's CSV table: fixed columns, rows appended one line at a time."""

    def __init__(self, path, parameter_keys):
        from .result import METRIC_FIELDS

        self.path = Path(path)
        if self.path.suffix.lower() != ".csv":
            raise InvalidParameterError(f"sweep: output '{path}' should end in .csv")
        if not self.path.parent.exists():
            raise InvalidParameterError(f"sweep: folder '{self.path.parent}' does not exist")
        metrics = [m for m in METRIC_FIELDS if m != "method"]
        self.columns = [*KEY_COLUMNS, *parameter_keys, *metrics, *TAIL_COLUMNS]

    def finished(self, retry_failed: bool) -> dict:
        """cell_id -> error ('' for a success) of the rows already in the table; drops a last
        line a kill cut short, and checks the header is this sweep's."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            return {}
        raw = self.path.read_bytes()
        if not raw.endswith(b"\n"):
            raw = raw[: raw.rfind(b"\n") + 1]
            self.path.write_bytes(raw)
        reader = csv.DictReader(io.StringIO(raw.decode("utf-8")))
        if reader.fieldnames != self.columns:
            raise InvalidParameterError(
                f"sweep: '{self.path}' holds another sweep's table (its columns differ); give "
                "another output file or remove it"
            )
        done = {}
        for row in reader:
            if row.get("cell_id"):
                done[row["cell_id"]] = row.get("error", "")
        return {k: e for k, e in done.items() if not (retry_failed and e)}

    def append(self, row: dict) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, extrasaction="ignore",
                           lineterminator="\n")  # fmt: skip
        if new:
            w.writeheader()
        w.writerow({k: _plain(row.get(k)) for k in self.columns})
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(buf.getvalue())
            fh.flush()


def _plain(v):
    if v is None:
        return ""
    if isinstance(v, float) and v != v:
        return ""
    return v


class _Progress:
    """A one-line progress bar on stderr: done / total, failures, elapsed, estimate."""

    def __init__(self, total, skipped, enabled):
        self.total, self.done, self.failed = total, 0, 0
        self.skipped, self.enabled = skipped, enabled
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def update(self, row):
        self.done += 1
        self.failed += bool(row.get("error"))
        last = self.done == self.total
        # redrawn in place on a terminal; in a log, a line at every tenth of the cells
        if not self.enabled or not (self.tty or last or self.done % max(1, self.total // 10) == 0):
            return
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        bar = "#" * int(30 * self.done / self.total)
        start, end = ("\r", "\n" if last else "") if self.tty else ("", "\n")
        print(f"{start}sweep [{bar:<30}] {self.done}/{self.total} cells, {self.failed} failed, "
              f"{el:5.0f} s, ~{eta:4.0f} s left", end=end, file=sys.stderr, flush=True)  # fmt: skip


def sweep(scenarios, methods, parameters=None, *, out, method_options=None, scheduler=None,
          workers: int = 2, threads_per_worker: int = 1, bound: bool = True,
          retry_failed: bool = False, progress: bool = True):  # fmt: skip
    """Run the grid's cells on Dask and return their rows (a pandas DataFrame, in the grid's
    order; the file may hold more cells of the same table from other runs).

    Args:
        scenarios: bundled scenario names or paths of scenario files.
        methods: registered method names.
        parameters: key -> values (scenario keys, or METHOD.OPTION for one method's cells).
        out: the CSV file; finished cells already in it are skipped (see the module doc).
        method_options: method -> options held fixed in every cell of that method.
        scheduler: address of an existing Dask scheduler (None: a local cluster).
        workers: processes of the local cluster; threads_per_worker: numba threads per cell.
        bound: fill gap_pct with the convex relaxation's bound of each cell's problem.
        retry_failed: run again the cells whose earlier row records an error.
        progress: a progress bar on stderr.
    """
    import pandas as pd

    if int(workers) < 1 or int(threads_per_worker) < 1:
        raise InvalidParameterError("sweep: workers and threads_per_worker must be >= 1")
    cells = grid_cells(scenarios, methods, parameters, method_options)
    keys = list(dict.fromkeys(k for c in cells for k in c.parameters()))
    table = Table(out, keys)
    done = table.finished(retry_failed)
    todo = [c for c in cells if c.cell_id not in done]
    if progress:
        print(f"sweep: {len(cells)} cells, {len(cells) - len(todo)} already in {table.path}, "
              f"{len(todo)} to run", file=sys.stderr)  # fmt: skip
    if todo:
        _run_on_dask(todo, table, scheduler, int(workers), int(threads_per_worker), bound,
                     _Progress(len(todo), len(cells) - len(todo), progress))  # fmt: skip
    df = pd.read_csv(table.path, dtype={"cell_id": str, "error": str, "worker": str})
    df["error"] = df["error"].fillna("")
    df = df.drop_duplicates("cell_id", keep="last")
    ids = [c.cell_id for c in cells]  # this grid's rows, in the grid's order
    return df.set_index("cell_id").reindex(ids).reset_index()


def _run_on_dask(cells, table, scheduler, workers, threads, bound, bar):
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InvalidParameterError(
                f"sweep: cannot reach the Dask scheduler at '{scheduler}' ({exc})"
            ) from None
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)  # fmt: skip
        client = Client(cluster)
    try:
        futures = {client.submit(run_cell, c, bound, threads, key=f"cell-{c.cell_id}"): c
                   for c in cells}  # fmt: skip
        for fut in as_completed(list(futures)):
            try:
                row = fut.result()
            except Exception as exc:  # a worker died or the task raised something unexpected
                cell = futures[fut]
                row = {"cell_id": cell.cell_id, "scenario": cell.scenario, "method": cell.method,
                       **cell.parameters(), "status": "error",
                       "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}  # fmt: skip
            table.append(row)
            bar.update(row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
