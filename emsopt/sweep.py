"""Sweeps: a grid of scenarios x methods x parameters, run on Dask, one row per cell in a CSV
table that is written as cells finish.

A cell is (scenario, method, parameter values). Parameters are scenario keys (as ``--set`` takes
them: ``soc_batt_initial``, ``sc_cells_parallel``, ``current_weight``, ...), which apply to every
cell, or ``METHOD.OPTION`` (``mpc.horizon``, ``dp.grid_points``), which apply to that method's
cells only (the other methods run once per value of the rest). Every row carries the cell's
key (``cell_id``), its parameter values, the architecture.md section 7 metrics with the gap to the
certified bound of the cell's problem, and ``error`` (empty, or the exception that stopped the
cell: a failed cell is recorded and the sweep goes on).

Nothing is lost when a run is stopped: each finished cell is appended to the table at once (one
``write`` of a whole line, flushed); a rerun with the same output reads the table, skips the
cells already in it (failed ones too, unless ``retry_failed``) and appends the rest. A line a
kill cut short is dropped on resume. Every cell id has exactly one row: one sweep at a time
writes a table (a lock on ``<table>.lock``; a second sweep is refused with a clear error), and
the rows of cells that run again (worker failures, or failures with ``retry_failed``) are
removed from the table, replaced atomically, before they run. Each problem's bound is a task of its own, run once and
ahead of its cells; a cell that finishes before its bound waits for it in the client (on a
stop, such a row is not written, and its cell runs again on resume).

The cells run on ``dask.distributed``: a local cluster of ``workers`` processes by default (one
thread each, numba limited to ``threads_per_worker`` threads), or an existing cluster given by
its scheduler address. The local cluster listens on the loopback interface only (127.0.0.1,
free ports, no dashboard). A scheduler address the user gives is trusted: its workers run
the cells' code and unpickle what the client sends, so give only a cluster you control. The workers are separate processes: a method registered in a notebook
or script must be registered in an importable module the workers import too (a cell of a
method they do not know fails with UnknownNameError). A cell's identity hashes the scenario's
resolved values (an edited scenario file makes new cells), the method's resolved options and
whether the bound is computed; a row a worker failure stopped is run again on resume.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import EmsoptError, InfeasibleProblemError, InvalidParameterError

KEY_COLUMNS = ("cell_id", "scenario", "method")
TAIL_COLUMNS = ("bound_J", "bound_status", "bound_error", "error", "cell_wall_s", "worker")
WORKER_FAILURE = "worker failure: "
MAX_WORKERS = 256  # processes (and numba threads) of a local cluster  # a row whose cell never ran to its end: rerun on resume


@dataclass(frozen=True)
class Cell:
    """One cell of a sweep: a scenario, a method, scenario overrides and method options.

    ``fingerprint`` is what the cell's identity hashes: the scenario's resolved values (with the
    overrides applied, so an edited scenario file is a new cell), the method, its resolved
    options (defaults included) and whether the bound is computed.

    Parameters
    ----------
    scenario : str
        A bundled scenario name or scenario file, or ``family:KIND:SEED``.
    method : str
        A registered method's name.
    overrides : tuple
        ((key as given, value), ...): scenario keys, values in the schema's types.
    options : tuple
        ((option, value), ...): method options as given.
    fingerprint : str, optional
        What the cell's identity hashes (above).
    """

    scenario: str
    method: str
    overrides: tuple  # ((key as given, value), ...) scenario keys, values in the schema's types
    options: tuple  # ((option, value), ...) method options as given
    fingerprint: str = ""

    @property
    def cell_id(self) -> str:
        """The cell's key: 16 hex digits of the SHA-1 of its fingerprint."""
        return hashlib.sha1(self.fingerprint.encode()).hexdigest()[:16]

    def parameters(self) -> dict:
        """The cell's parameter values, as the table's columns hold them.

        Returns
        -------
        dict
            Scenario key -> value, and ``METHOD.OPTION`` -> value.
        """
        out = dict(self.overrides)
        out.update({f"{self.method}.{k}": v for k, v in self.options})
        return out


def _plain_value(v):
    """numpy scalars and arrays as plain Python values (the ids and the CSV need them)."""
    if hasattr(v, "tolist"):
        return v.tolist()
    if isinstance(v, list | tuple):
        return [_plain_value(x) for x in v]
    return v


def grid_cells(scenarios, methods, parameters: dict | None = None, method_options=None,
               bound: bool = True):  # fmt: skip
    """The cells of a grid (see the module doc).

    Validates every name, key and value first (in the calling process, so that no cell fails
    for a mistake in the grid itself).

    Parameters
    ----------
    scenarios : sequence of str
        Bundled scenario names or paths of scenario files.
    methods : sequence of str
        Registered method names.
    parameters : dict, optional
        Key -> values (scenario keys, or METHOD.OPTION for one method's cells).
    method_options : dict, optional
        Method -> options held fixed in every cell of that method.
    bound : bool, default True
        Whether the cells compute the bound (part of their identity).

    Returns
    -------
    list of Cell
        The cells, one per distinct cell id, in the grid's order.

    Raises
    ------
    InvalidParameterError
        For an empty grid, a parameter without values, an unknown scenario key or method
        option, options for a method that is not swept, two parameters that are the same
        key, or a value of the wrong type.
    UnknownNameError
        For an unknown method or scenario.
    """
    from .methods import get_method
    from .scenario import SCHEMA, _coerce, load_scenario, resolve_key

    scenarios = list(dict.fromkeys(scenarios))
    methods = list(dict.fromkeys(methods))
    if not scenarios or not methods:
        raise InvalidParameterError("sweep: give at least one scenario and one method")
    parameters = dict(parameters or {})
    method_options = dict(method_options or {})
    for name in methods:
        get_method(name)  # unknown names raise
    loaded = {name: load_scenario(name) for name in scenarios}
    scen_keys, meth_keys, canonical = {}, {}, {}
    for key, values in parameters.items():
        values = list(dict.fromkeys(_plain_value(v) for v in values))
        if not values:
            raise InvalidParameterError(f"sweep: parameter '{key}' has no values")
        method, dot, option = key.partition(".")
        if dot and method in methods:
            get_method(method).resolve_options({option: None})  # an unknown option raises
            meth_keys.setdefault(method, {})[option] = values
            continue
        if dot and _is_method(method):
            raise InvalidParameterError(
                f"sweep: parameter '{key}' is for method '{method}', which is not swept "
                f"({', '.join(methods)})"
            )
        section, name = resolve_key(key)  # an unknown scenario key raises
        full = f"{section}.{name}" if section else name
        if full in canonical:
            raise InvalidParameterError(
                f"sweep: parameters '{canonical[full]}' and '{key}' are the same scenario key"
            )
        canonical[full] = key
        typ = SCHEMA[section][name][0]
        scen_keys[key] = list(dict.fromkeys(_coerce(key, v, typ) for v in values))
    for name, opts in method_options.items():
        if name not in methods:
            raise InvalidParameterError(f"sweep: options given for '{name}', which is not swept")
        get_method(name).resolve_options(opts)
    cells = []
    s_items = sorted(scen_keys.items())
    for scenario in scenarios:
        for s_vals in itertools.product(*(v for _, v in s_items)):
            overrides = tuple((k, v) for (k, _), v in zip(s_items, s_vals))
            data = loaded[scenario].with_overrides(dict(overrides)).data  # bad values raise here
            for method in methods:
                m_items = sorted(meth_keys.get(method, {}).items())
                base = dict(method_options.get(method, {}))
                spec = get_method(method)
                for m_vals in itertools.product(*(v for _, v in m_items)):
                    opts = {**base, **{k: v for (k, _), v in zip(m_items, m_vals)}}
                    resolved = spec.resolve_options(opts)
                    fp = json.dumps([data, method, sorted(resolved.items()), bool(bound)],
                                    sort_keys=True, default=str)  # fmt: skip
                    cells.append(Cell(scenario, method, overrides, tuple(sorted(opts.items())), fp))
    unique = {}
    for c in cells:
        unique.setdefault(c.cell_id, c)
    return list(unique.values())


def _is_method(name):
    from .methods import method_names

    return name in method_names()


_BOUNDS: dict = {}


def run_cell(cell: Cell, bound: bool = True, numba_threads: int = 1, grid_points: int = 0) -> dict:
    """Run one cell (in a worker): the row of the table.

    Never raises for an emsopt error or a solver failure: the row's ``error`` says what
    happened; a bound that fails leaves the method's result and says why in ``bound_error``.

    Parameters
    ----------
    cell : Cell
        The cell.
    bound : bool, default True
        Compute the problem's bound (once per problem in this process) and the gap.
    numba_threads : int, default 1
        Numba threads for the cell.
    grid_points : int or "auto", default 0
        With the bound: also the grid bound on this many SC energy points, the larger bound
        kept (:func:`problem_bound`).

    Returns
    -------
    dict
        The row: the cell's key and parameters, the metrics, the bound's columns, ``error``,
        ``cell_wall_s`` [s] and ``worker``.
    """
    import os
    import socket

    t0 = time.perf_counter()
    row = {"cell_id": cell.cell_id, "scenario": cell.scenario, "method": cell.method,
           **cell.parameters(), "error": "", "bound_error": "",
           "worker": f"{socket.gethostname()}:{os.getpid()}"}  # fmt: skip
    try:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))
        from .solve import solve

        problem = cell_problem(cell.scenario, cell.overrides)
        result = solve(problem, cell.method, **dict(cell.options))
    except (EmsoptError, ArithmeticError, ValueError, RuntimeError, MemoryError) as exc:
        row["error"] = _error_text(exc)
        # a problem (or a method) that proves there is no feasible trajectory is a result
        row["status"] = "infeasible" if isinstance(exc, InfeasibleProblemError) else "error"
        row["cell_wall_s"] = time.perf_counter() - t0
        return row
    lb = result.lower_bound_J
    if lb is not None:  # the relaxation's own bound (method convex)
        row["bound_status"] = result.info.get("status", "")
    if bound and (lb is None or grid_points):
        key = (cell.scenario, cell.overrides)
        if key not in _BOUNDS:
            _BOUNDS[key] = problem_bound(cell.scenario, cell.overrides, problem, grid_points)
        other, error, status = _BOUNDS[key]
        if other is not None and (lb is None or other > lb):  # the larger certified bound
            lb, row["bound_status"] = other, status
            result.set_gap_reference(lb)
        elif lb is None:
            row["bound_error"], row["bound_status"] = error, status
    row.update({k: v for k, v in result.to_dict().items() if k != "method"})
    row["bound_J"] = lb
    row["cell_wall_s"] = time.perf_counter() - t0
    return row


def _error_text(exc) -> str:
    """One line for a table cell: the exception's type and message, whitespace collapsed."""
    return f"{type(exc).__name__}: {' '.join(str(exc).split())}"


def cell_problem(scenario: str, overrides: tuple):
    """The problem of a cell.

    A scenario (bundled name or file) with its overrides, or a problem of the seeded family,
    named ``family:KIND:SEED`` (emsopt.family).

    Parameters
    ----------
    scenario : str
        A bundled scenario name or scenario file, or ``family:KIND:SEED``.
    overrides : tuple
        ((key, value), ...) scenario overrides (not used for the family).

    Returns
    -------
    PowerSplitProblem
        The problem.

    Raises
    ------
    EmsoptError
        Whatever :func:`load_scenario`, :meth:`Scenario.problem` or
        :func:`emsopt.family.random_problem` raise.
    """
    if scenario.startswith("family:"):
        from .family import random_problem

        _, kind, seed = scenario.split(":")
        return random_problem(int(seed), kind)
    from .scenario import load_scenario

    return load_scenario(scenario, dict(overrides)).problem()


def problem_bound(scenario: str, overrides: tuple, problem=None, grid_points: int = 0) -> tuple:
    """The certified bound of one cell problem: the convex relaxation's, or with
    ``grid_points`` the larger of it and the grid bound's (convex.grid_lower_bound on that many
    SC energy points, its SoC band and GRID_BOUND_REFINE rounds of refinement under
    known_upper_bound: the better of the relaxation's plan and dp's; problems with a wear
    weight keep the convex one).

    In a sweep it is a task of its own, once per problem, ahead of the cells. Never raises
    for an emsopt error or a solver failure: the error text says what happened.

    Parameters
    ----------
    scenario : str
        The cell's scenario (as :func:`cell_problem` takes it).
    overrides : tuple
        The cell's scenario overrides.
    problem : PowerSplitProblem, optional
        The problem, where it is already built.
    grid_points : int or "auto", default 0
        0: the convex bound alone.

    Returns
    -------
    tuple
        (bound [J] or None, error text, the convex program's solver status).
    """
    try:
        if problem is None:
            problem = cell_problem(scenario, overrides)
        from .methods.convex import bound_status, grid_lower_bound, lower_bound
        from .methods.convex.grid_bound import GRID_BOUND_REFINE, known_upper_bound

        lb = lower_bound(problem)
        if grid_points and problem.wear_weight_j_per_pct == 0.0:
            # the SoC band and the refinement take the better of the relaxation's plan and
            # dp's, both feasible trajectories: LB <= the optimum <= that
            j_ub = known_upper_bound(problem)
            lb = max(lb, grid_lower_bound(problem, points=grid_points, upper_bound_J=j_ub,
                                          refine=GRID_BOUND_REFINE))  # fmt: skip
        return lb, "", bound_status(problem) or ""
    except (EmsoptError, ArithmeticError, ValueError, RuntimeError, MemoryError) as exc:
        return None, _error_text(exc), ""


def _with_bound(row: dict, bound: tuple) -> dict:
    """A cell's row (run without the bound) completed with its problem's bound and gap; a row
    with a bound of its own (method convex) keeps the larger of the two."""
    from .result import gap_pct

    own = row.get("bound_J")
    if own is not None and (bound[0] is None or own >= bound[0]):
        return row  # the relaxation's own bound (method convex), no smaller than the problem's
    row["bound_J"], row["bound_error"], row["bound_status"] = bound
    row["gap_pct"] = gap_pct(row.get("objective_J"), bound[0])
    return row


class Table:
    """The sweep's CSV table: fixed columns, rows appended one line at a time.

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file (its folder must exist).
    parameter_keys : sequence of str
        The parameter columns (between the key columns and the metrics).

    Raises
    ------
    InvalidParameterError
        For a path that does not end in .csv or whose folder does not exist.
    """

    def __init__(self, path, parameter_keys):
        from .result import METRIC_FIELDS

        self.path = Path(path)
        if self.path.suffix.lower() != ".csv":
            raise InvalidParameterError(f"sweep: output '{path}' should end in .csv")
        if not self.path.parent.exists():
            raise InvalidParameterError(f"sweep: folder '{self.path.parent}' does not exist")
        metrics = [m for m in METRIC_FIELDS if m != "method"]
        # a parameter named like a metric (soc_batt_initial) is one column: the same value
        self.columns = list(dict.fromkeys([*KEY_COLUMNS, *parameter_keys, *metrics,
                                           *TAIL_COLUMNS]))  # fmt: skip

    @contextlib.contextmanager
    def exclusive(self):
        """Hold the table's lock for one sweep (a context manager).

        An advisory lock on ``<table>.lock``, released by the OS when the process ends,
        however it ends: a second sweep on the same table is refused at once instead of
        running every cell again beside the first.

        Yields
        ------
        Table
            This table.

        Raises
        ------
        InvalidParameterError
            Where the lock file cannot be created, or another sweep holds the lock.
        """
        lock_path = self.path.with_name(self.path.name + ".lock")
        try:
            fh = open(lock_path, "a+")
        except OSError as exc:
            raise InvalidParameterError(
                f"sweep: cannot create the lock file '{lock_path}' ({exc.strerror})"
            ) from None
        try:
            if not _try_lock(fh):
                raise InvalidParameterError(
                    f"sweep: '{self.path}' is being written by another sweep (it holds "
                    f"'{lock_path}'); wait for it to finish, or give another output file"
                )
            yield self
        finally:
            _unlock(fh)
            fh.close()

    def finished(self, retry_failed: bool) -> dict:
        """The rows already in the table, as cell_id -> error.

        Checks first that the header is this sweep's; a last line a kill cut short is cut off
        in place. Rows of cells that will run again (a worker failure stopped them; with
        ``retry_failed`` every failed one) and older duplicates of a cell id are removed from
        the table (rewritten whole and replaced atomically), so that every cell keeps exactly
        one row. Call it holding ``exclusive()``.

        Parameters
        ----------
        retry_failed : bool
            Whether the cells whose row records an error run again.

        Returns
        -------
        dict
            Cell id -> error ('' for a success) of the cells that do not run again.

        Raises
        ------
        InvalidParameterError
            Where the file holds another sweep's table (its columns differ).
        """
        if not self.path.exists():
            return {}
        raw = self.path.read_bytes()
        end = raw.rfind(b"\n") + 1
        header, _, _ = raw.partition(b"\n")
        if end == 0:  # not even a whole header line: a kill during the first write
            os.truncate(self.path, 0)
            return {}
        columns = next(csv.reader([header.decode("utf-8")]))
        if columns != self.columns:
            raise InvalidParameterError(
                f"sweep: '{self.path}' holds another sweep's table (its columns differ); give "
                "another output file or remove it"
            )
        if end < len(raw):
            os.truncate(self.path, end)
            raw = raw[:end]
        done, rows = {}, list(csv.DictReader(io.StringIO(raw.decode("utf-8"))))
        last = {}  # cell_id -> index of its last row
        for i, row in enumerate(rows):
            if row.get("cell_id"):
                # a bound a worker failure stopped: the cell runs again (with its bound)
                lost = (row.get("bound_error") or "").startswith(WORKER_FAILURE)
                done[row["cell_id"]] = WORKER_FAILURE if lost else row.get("error", "")
                last[row["cell_id"]] = i
        rerun = {k for k, e in done.items() if e.startswith(WORKER_FAILURE) or (retry_failed and e)}
        keep = sorted(i for k, i in last.items() if k not in rerun)
        if len(keep) != len(rows):  # rows to drop (reruns, duplicates, no id): rewrite
            self._rewrite([rows[i] for i in keep])
        return {k: e for k, e in done.items() if k not in rerun}

    def _rewrite(self, rows) -> None:
        """Replace the table by its header and ``rows`` atomically (a temporary file beside
        it, flushed to disk, then renamed over it): a kill leaves the old table or the new
        one, whole."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=self.columns, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)

    def append(self, row: dict) -> None:
        """Append one row (one ``write`` of a whole line, flushed).

        The header comes first in a new file.

        Parameters
        ----------
        row : dict
            Column -> value; missing columns are left empty, others ignored.
        """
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


def _try_lock(fh) -> bool:
    """Take an exclusive, non-blocking advisory lock on an open file: False if another
    process holds it."""
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def _unlock(fh) -> None:
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        try:
            fh.seek(0)
            msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)
        except OSError:
            pass
        return
    fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


class _Progress:
    """A one-line progress bar on stderr: done / total, failures, elapsed, estimate."""

    def __init__(self, total, skipped, enabled, label="sweep"):
        self.label = label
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
        print(f"{start}{self.label} [{bar:<30}] {self.done}/{self.total} cells, {self.failed} failed, "
              f"{el:5.0f} s, ~{eta:4.0f} s left", end=end, file=sys.stderr, flush=True)  # fmt: skip


def sweep(scenarios, methods, parameters=None, *, out, method_options=None, scheduler=None,
          workers: int = 2, threads_per_worker: int = 1, bound: bool = True,
          retry_failed: bool = False, progress: bool = True):  # fmt: skip
    """Run the grid's cells on Dask and return their rows.

    A cell is (scenario, method, parameter values); a failed cell is recorded in its row and
    the sweep goes on. The table is resumable (see the module doc).

    Parameters
    ----------
    scenarios : sequence of str
        Bundled scenario names or paths of scenario files.
    methods : sequence of str
        Registered method names.
    parameters : dict, optional
        Key -> values (scenario keys, or METHOD.OPTION for one method's cells).
    out : str or pathlib.Path
        The CSV file; finished cells already in it are skipped (see the module doc).
    method_options : dict, optional
        Method -> options held fixed in every cell of that method.
    scheduler : str, optional
        Address of an existing Dask scheduler (None: a local cluster of ``workers``
        processes; with an address, ``workers`` is not used).
    workers : int, default 2
        Processes of the local cluster, 1 to ``MAX_WORKERS``.
    threads_per_worker : int, default 1
        Numba threads per cell, 1 to ``MAX_WORKERS``.
    bound : bool, default True
        Fill gap_pct with the convex relaxation's bound of each cell's problem.
    retry_failed : bool, default False
        Run again the cells whose earlier row records an error.
    progress : bool, default True
        A progress bar on stderr.

    Returns
    -------
    pandas.DataFrame
        One row per cell, in the grid's order (the file may hold more cells of the same
        table from other runs).

    Raises
    ------
    InvalidParameterError
        For a mistake in the grid (an empty grid, an unknown key or option, a bad value), an
        output that does not end in .csv, is in a missing folder, holds another sweep's
        table or is being written by another sweep, workers or threads out of range, or a
        scheduler that cannot be reached.
    UnknownNameError
        For an unknown method or scenario.

    See Also
    --------
    compare_sweep : Runs :func:`compare` for every value of one key, in the calling process.
    """
    cells = grid_cells(scenarios, methods, parameters, method_options, bound)
    return run_cells(cells, out=out, scheduler=scheduler, workers=workers,
                     threads_per_worker=threads_per_worker, bound=bound,
                     retry_failed=retry_failed, progress=progress)  # fmt: skip


def run_cells(cells, *, out, scheduler=None, workers: int = 2, threads_per_worker: int = 1,
              bound: bool = True, retry_failed: bool = False, progress: bool = True,
              label: str = "sweep", grid_points: int = 0):  # fmt: skip
    """Run cells on Dask into the table ``out`` (resumable; see the module doc).

    ``sweep`` and ``emsopt.family`` call it with their own cells.

    Parameters
    ----------
    cells : sequence of Cell
        The cells.
    out : str or pathlib.Path
        The CSV file; finished cells already in it are skipped.
    scheduler : str, optional
        Address of an existing Dask scheduler (None: a local cluster).
    workers : int, default 2
        Processes of the local cluster, 1 to ``MAX_WORKERS``.
    threads_per_worker : int, default 1
        Numba threads per cell, 1 to ``MAX_WORKERS``.
    bound : bool, default True
        Fill gap_pct with the convex relaxation's bound of each cell's problem.
    retry_failed : bool, default False
        Run again the cells whose earlier row records an error.
    progress : bool, default True
        A progress bar on stderr.
    label : str, default "sweep"
        The run's name in messages and the progress bar.
    grid_points : int or "auto", default 0
        With the bound: the grid bound too, on this many SC energy points (0: none; see
        :func:`problem_bound`).

    Returns
    -------
    pandas.DataFrame
        The cells' rows, in the cells' order.

    Raises
    ------
    InvalidParameterError
        For workers or threads out of range, an output that does not end in .csv, is in a
        missing folder, holds another sweep's table or is being written by another sweep, or
        a scheduler that cannot be reached.
    """
    import pandas as pd

    if not (1 <= int(workers) <= MAX_WORKERS and 1 <= int(threads_per_worker) <= MAX_WORKERS):
        raise InvalidParameterError(
            f"{label}: workers={workers}, threads={threads_per_worker}; valid is 1 to "
            f"{MAX_WORKERS} each (a local cluster; give --scheduler for a larger one)"
        )
    keys = sorted(dict.fromkeys(k for c in cells for k in c.parameters()))
    table = Table(out, keys)
    with table.exclusive():  # one sweep per table: a second one is refused
        done = table.finished(retry_failed)
        todo = [c for c in cells if c.cell_id not in done]
        if progress:
            print(f"{label}: {len(cells)} cells, {len(cells) - len(todo)} already in "
                  f"{table.path}, {len(todo)} to run", file=sys.stderr)  # fmt: skip
        if todo:
            _run_on_dask(todo, table, scheduler, int(workers), int(threads_per_worker), bound,
                         _Progress(len(todo), len(cells) - len(todo), progress, label),
                         grid_points)  # fmt: skip
    df = pd.read_csv(table.path, dtype={"cell_id": str, "error": str, "worker": str})
    df["error"] = df["error"].fillna("")
    df = df.drop_duplicates("cell_id", keep="last")
    ids = [c.cell_id for c in cells]  # this grid's rows, in the grid's order
    return df.set_index("cell_id").reindex(ids).reset_index()


def _run_on_dask(cells, table, scheduler, workers, threads, bound, bar, grid_points=0):
    from dask.distributed import as_completed

    from .cluster import dask_client

    with dask_client(scheduler, workers, "sweep") as client:
        _run_cells(client, as_completed, cells, table, threads, bound, bar, grid_points)


def _run_cells(client, as_completed, cells, table, threads, bound, bar, grid_points=0):
    # each problem's bound once, as a task of its own ahead of the cells (a worker that
    # computed it per cell would repeat it on every worker its cells land on); a cell's
    # row waits for its problem's bound only if it finishes first
    keys = dict.fromkeys((c.scenario, c.overrides) for c in cells) if bound else {}
    bounds_of = {client.submit(problem_bound, *k, None, grid_points, priority=10, pure=False): k
                 for k in keys}  # fmt: skip
    futures = {client.submit(run_cell, c, False, threads, key=f"cell-{c.cell_id}"): c
               for c in cells}  # fmt: skip
    known, waiting = {}, {k: [] for k in keys}

    def finish(row):
        table.append(row)
        bar.update(row)

    for fut in as_completed([*bounds_of, *futures]):
        if fut in bounds_of:
            key = bounds_of[fut]
            try:
                known[key] = fut.result()
            except Exception as exc:  # a worker died
                known[key] = (None, WORKER_FAILURE + _error_text(exc), "")
            for row in waiting.pop(key):
                finish(_with_bound(row, known[key]))
            continue
        cell = futures[fut]
        try:
            row = fut.result()
        except Exception as exc:  # a worker died or the task raised something unexpected
            row = {"cell_id": cell.cell_id, "scenario": cell.scenario, "method": cell.method,
                   **cell.parameters(), "status": "error",
                   "error": WORKER_FAILURE + _error_text(exc)}  # fmt: skip
        key = (cell.scenario, cell.overrides)
        if not bound or row.get("error") or (row.get("bound_J") is not None
                                             and not grid_points):  # fmt: skip
            finish(row)  # no bound wanted, a failed cell, or the relaxation's own bound
        elif key in known:
            finish(_with_bound(row, known[key]))
        else:
            waiting[key].append(row)
