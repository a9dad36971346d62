"""A cvxpy DPP program compiled once into its solver's own data, then re-solved with new
Parameter values without the modelling layer (issue 17, item 2; used by ``mpc``).

cvxpy compiles a DPP program into data that are affine in its Parameters: with theta the
Parameters' values stacked (and a trailing 1), every datum the solver sees (q, A, b and P) is
T theta for a fixed sparse T. ``CompiledProgram`` reads T once, column by column, from cvxpy's
own compiled program (its ``apply_parameters``, one call per Parameter entry, with the sparsity
pattern kept fixed), checks it against cvxpy at the Parameters' current values, and from then
on each ``solve()`` is one sparse product, the solver's in-place update of its vectors and
matrices (OSQP's ``update`` with the previous solution as warm start, as cvxpy's own OSQP
interface does; a fresh Clarabel solver, or Clarabel's ``update`` with ``reuse=True``) and the
solve. The variables' values are read off the solver's x at cvxpy's own column offsets.

Supported: OSQP for programs cvxpy sends to a QP solver, Clarabel for cone programs (zero,
nonnegative and second-order cones). Anything else, or a cvxpy whose internals differ from
what is read here, raises ``NotCompilable``; the caller then solves through cvxpy.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import SolverError

MAX_PROBE_ENTRIES = 5e7  # Parameter entries x data read off cvxpy at most (about 1 minute)


class NotCompilable(Exception):
    """The program (or this cvxpy) cannot be compiled into solver data here."""


class CompiledProgram:
    """``cp_problem`` (a DPP cvxpy Problem) compiled for ``solver`` ("OSQP" or "CLARABEL");
    ``settings``: the solver's options (OSQP: as passed to ``cvxpy``'s ``solve``, of which
    ``warm_start`` is handled here). ``reuse``: for Clarabel, update one solver in place
    (its symbolic factorisation and equilibration kept from the first data) instead of a
    fresh one per solve. ``retry``: Clarabel's settings for a second solve where the first
    ends short of "optimal" (a second solver, built on first need and updated the same way;
    ``retries`` counts them). After ``solve()``: ``solver_s`` the wall time of the solver's
    solve calls, ``update_s`` that of the data's product and the solver's update before it [s]."""

    def __init__(self, cp_problem, solver: str, settings: dict | None = None,
                 reuse: bool = False, retry: dict | None = None):  # fmt: skip
        import cvxpy.settings as s

        self.problem, self.solver_name = cp_problem, solver
        self.settings = dict(settings or {})
        self.reuse = reuse
        self.retry = None if retry is None else dict(retry)
        self.retries = 0
        self.solver_retry = None
        if not cp_problem.is_dpp():
            # cvxpy would fold the Parameters' values into the data once: frozen, not updated
            raise NotCompilable("the program is not DPP (its data are not affine in its "
                                "Parameters)")  # fmt: skip
        try:
            data, _, _ = cp_problem.get_problem_data(solver)
            prog = data[s.PARAM_PROB]
            self.dims = prog.cone_dims
            self.var_col = dict(prog.var_id_to_col)
            self.n_x = prog.x.size
            cols = dict(prog.param_id_to_col)
            self.quad = prog.P is not None
            from cvxpy.lin_ops.lin_op import CONSTANT_ID
        except (AttributeError, KeyError, ImportError, TypeError) as exc:
            raise NotCompilable(f"cvxpy's compiled program is not readable here: {exc}") from None
        if solver == "OSQP" and (self.dims.soc or self.dims.exp or self.dims.psd):
            raise NotCompilable("OSQP takes zero and nonnegative cones only")
        if self.dims.exp or self.dims.psd or self.dims.p3d or self.dims.pnd:
            raise NotCompilable("only zero, nonnegative and second-order cones are compiled")
        self.prog = prog
        size = prog.total_param_size
        params = {p.id: p for p in cp_problem.parameters()}
        if set(params) - set(cols) or set(cols) - set(params) - {CONSTANT_ID}:
            raise NotCompilable("the compiled program's Parameters are not the problem's")
        missing = [p.name() for p in params.values() if p.value is None]
        if missing:
            raise NotCompilable(f"Parameters without a value: {', '.join(missing)}")
        length = len(self._apply(None, zero_offset=False)[0])
        if (size + 1) * length > MAX_PROBE_ENTRIES:
            raise NotCompilable(
                f"{size} Parameter entries x {length} data: reading the map would take more "
                f"than {MAX_PROBE_ENTRIES:.0e} evaluations"
            )
        self.params = [(params[pid], col) for pid, col in cols.items() if pid != CONSTANT_ID]
        self.theta = np.zeros(size + 1)
        self.theta[-1] = 1.0

        # T column by column: each Parameter entry alone, then the constant
        columns, pattern = [], None
        zeros = {p.id: np.zeros(p.shape) for p, _ in self.params}
        for p, col in self.params:
            for j in range(p.size):
                vals = dict(zeros)
                unit = np.zeros(p.size)
                unit[j] = 1.0
                vals[p.id] = unit.reshape(p.shape, order="F")
                vec, pat = self._apply(vals, zero_offset=True)
                if pattern is None:
                    pattern = pat
                elif not _same(pattern, pat):
                    raise NotCompilable("the sparsity pattern changes with the Parameters")
                nz = np.flatnonzero(vec)
                columns.append((col + j, nz, vec[nz]))
        vec, pat = self._apply(zeros, zero_offset=False)
        if pattern is not None and not _same(pattern, pat):
            raise NotCompilable("the sparsity pattern changes with the Parameters")
        pattern = pat
        nz = np.flatnonzero(vec)
        columns.append((size, nz, vec[nz]))
        import scipy.sparse as sp

        # T from each column's nonzeros (its memory: T's own, not data x Parameters)
        rows_t, cols_t, vals_t = [], [], []
        for j, nz, vals in columns:
            rows_t.append(nz)
            cols_t.append(np.full(nz.size, j))
            vals_t.append(vals)
        self.T = sp.csr_matrix((np.concatenate(vals_t), (np.concatenate(rows_t),
                                np.concatenate(cols_t))), shape=(length, size + 1))  # fmt: skip
        self._layout(pattern)
        # the check: T theta against cvxpy at the Parameters' current values
        ref, _ = self._apply(None, zero_offset=False)
        got = self.T @ self._theta()
        if not np.allclose(got, ref, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(ref).max())):
            raise NotCompilable("the affine map read off cvxpy does not reproduce its data")
        self.solver = self.cones = None
        self.last = None
        self.status = None
        self.solve_s = self.solver_s = self.update_s = 0.0

    # -- reading cvxpy's compiled program -------------------------------------------------
    def _apply(self, values, zero_offset):
        """One evaluation of cvxpy's compiled data: (the data as one vector, the pattern)."""
        prog = self.prog
        if self.quad:
            P, q, d, A, b = prog.apply_parameters(values, zero_offset=zero_offset,
                                                  keep_zeros=True, quad_obj=True)  # fmt: skip
        else:
            q, d, A, b = prog.apply_parameters(values, zero_offset=zero_offset, keep_zeros=True)
            P = None
        A = A.tocsc()
        parts = [np.asarray(q, dtype=float).ravel(), np.atleast_1d(float(d)), A.data,
                 np.asarray(b, dtype=float).ravel()]  # fmt: skip
        pat = [A.shape, A.indices.copy(), A.indptr.copy()]
        if P is not None:
            P = P.tocsc()
            parts.append(P.data)
            pat += [P.shape, P.indices.copy(), P.indptr.copy()]
        return np.concatenate(parts), pat

    def _layout(self, pattern):
        import scipy.sparse as sp

        (m, n), a_idx, a_ptr = pattern[:3]
        self.m = m
        nq, na = n, a_idx.size
        self.sl_q = slice(0, nq)
        self.sl_d = nq
        self.sl_a = slice(nq + 1, nq + 1 + na)
        self.sl_b = slice(nq + 1 + na, nq + 1 + na + m)
        self.a_pattern = (a_idx, a_ptr, (m, n))
        if self.quad:
            _, p_idx, p_ptr = pattern[3:]
            start = self.sl_b.stop
            self.sl_p = slice(start, start + p_idx.size)
            # the upper triangle, as both solvers take it
            rows = p_idx
            colidx = np.repeat(np.arange(n), np.diff(p_ptr))
            self.p_keep = rows <= colidx
            up = sp.csc_matrix((np.arange(1, p_idx.size + 1, dtype=float), p_idx, p_ptr),
                               shape=(n, n))  # fmt: skip
            up = sp.triu(up, format="csc")
            up.sort_indices()
            self.p_order = up.data.astype(int) - 1  # positions in P's data, in triu's order
            self.p_pattern = (up.indices, up.indptr, (n, n))
        else:
            self.p_pattern = (np.zeros(0, dtype=np.int32), np.zeros(n + 1, dtype=np.int32),
                              (n, n))  # fmt: skip
            self.p_order = np.zeros(0, dtype=int)
        z = self.dims.zero
        # the rows' signs into the solver's form (cvxpy's A x + b in K)
        self.row_sign = np.ones(m)
        if self.solver_name == "OSQP":
            self.row_sign[z:] = -1.0  # F = -A_ineq, F x <= g = b_ineq; A_eq x = -b_eq
        else:
            self.row_sign[:] = -1.0  # Clarabel: (-A) x + s = b, s in K
        self.a_sign = self.row_sign[a_idx]

    def _theta(self, values=None):
        for p, col in self.params:
            val = p.value if values is None else values.get(p)
            if val is None:
                raise SolverError(f"compiled program: Parameter {p.name()} has no value")
            self.theta[col : col + p.size] = np.asarray(val, dtype=float).ravel(order="F")
        return self.theta

    # -- solving --------------------------------------------------------------------------
    def solve(self, values: dict | None = None) -> str:
        """Solve at the Parameters' current values, or at ``values``.

        Parameters
        ----------
        values : dict, optional
            cvxpy Parameter -> value, taken as they are: without cvxpy's checks of a value's
            shape and sign, which cost a third of a millisecond a step in mpc; every Parameter
            must have one.

        Returns
        -------
        str
            The status in cvxpy's words ("optimal", "optimal_inaccurate", "infeasible", ...).
        """
        t0 = time.perf_counter()
        v = self.T @ self._theta(values)
        q = v[self.sl_q]
        a = v[self.sl_a] * self.a_sign
        b = v[self.sl_b]
        px = v[self.sl_p][self.p_order] if self.quad else np.zeros(0)
        self.offset = float(v[self.sl_d])
        z = self.dims.zero
        if self.solver_name == "OSQP":
            u = b.copy()
            u[:z] = -b[:z]
            low = np.full(self.m, -np.inf)
            low[:z] = u[:z]
            res = self._solve_osqp(q, a, low, u, px, t0)
        else:
            res = self._solve_clarabel(q, a, b, px, t0)
        self.solve_s = time.perf_counter() - t0
        return res

    def _solve_osqp(self, q, a, low, up, px, t0):
        import osqp
        import scipy.sparse as sp
        from cvxpy.reductions.solvers.qp_solvers.osqp_qpif import OSQP

        opts = {k: v for k, v in self.settings.items() if k != "warm_start"}
        if self.solver is None:
            self.P = sp.csc_matrix((px, *self.p_pattern[:2]), shape=self.p_pattern[2])
            self.A = sp.csc_matrix((a, *self.a_pattern[:2]), shape=self.a_pattern[2])
            self.solver = osqp.OSQP()
            self.solver.setup(self.P, q, self.A, low, up, verbose=False, **opts)
            self.prev = (q, low, up, px, a)
        else:
            # as cvxpy's OSQP interface: the changed data in place, the last optimum as the
            # warm start
            pq, pl, pu, ppx, pa = self.prev
            new = {}
            for key, val, old in (("q", q, pq), ("l", low, pl), ("u", up, pu)):
                if np.any(val != old):
                    new[key] = val
            if np.any(px != ppx):
                new["Px"] = px
            if np.any(a != pa):
                new["Ax"] = a
            if new:
                self.solver.update(**new)
            if self.status == "optimal" and self.settings.get("warm_start", True):
                self.solver.warm_start(self.last.x, self.last.y)
            self.prev = (q, low, up, px, a)
        t1 = time.perf_counter()
        self.update_s = t1 - t0
        self.last = self.solver.solve(raise_error=False)
        self.solver_s = time.perf_counter() - t1
        self.status = OSQP.STATUS_MAP.get(self.last.info.status_val, "solver_error")
        self.last_status = self.last.info.status
        self.x = self.last.x
        return self.status

    def _solve_clarabel(self, q, a, b, px, t0):
        import clarabel
        import scipy.sparse as sp
        from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import (
            CLARABEL,
            dims_to_solver_cones,
        )

        if self.cones is None:
            self.cones = dims_to_solver_cones(self.dims)

        def matrices():
            P = sp.csc_matrix((px, *self.p_pattern[:2]), shape=self.p_pattern[2])
            A = sp.csc_matrix((a, *self.a_pattern[:2]), shape=self.a_pattern[2])
            # the nonzeros alone can update a solver where they are in the matrices' own order
            # (canonical: sorted indices, no duplicates), as Clarabel stores them
            self.values_update = bool(P.has_canonical_format and A.has_canonical_format)
            return P, A

        def ready(solver, options):
            """The solver with this data: updated in place where allowed, else a new one."""
            if solver is None or not (self.reuse and solver.is_data_update_allowed()):
                settings = clarabel.DefaultSettings()
                settings.verbose = False
                for key, val in options.items():
                    setattr(settings, key, val)
                P, A = matrices()
                return clarabel.DefaultSolver(P, q, A, b, self.cones, settings)
            if getattr(self, "values_update", False):
                solver.update(P=px, q=q, A=a, b=b)  # no matrices built: a sixth of a step
            else:
                P, A = matrices()
                solver.update(P=P, q=q, A=A, b=b)
            return solver

        self.solver = ready(self.solver, self.settings)
        t1 = time.perf_counter()
        self.update_s = t1 - t0
        sol = self.solver.solve()
        status = CLARABEL.STATUS_MAP.get(str(sol.status), "solver_error")
        if self.retry is not None and status != "optimal":
            self.solver_retry = ready(self.solver_retry, self.retry)
            sol = self.solver_retry.solve()
            status = CLARABEL.STATUS_MAP.get(str(sol.status), "solver_error")
            self.retries += 1
        self.solver_s = time.perf_counter() - t1
        self.last = sol
        self.status = status
        self.last_status = sol.status
        self.x = np.asarray(sol.x) if sol.x is not None else None
        return self.status

    def value(self, variable) -> np.ndarray:
        """The variable's value at the last solution (cvxpy's column layout)."""
        if variable.id not in self.var_col:
            raise NotCompilable(f"variable {variable.name()} is not a column of the program")
        col = self.var_col[variable.id]
        return self.x[col : col + variable.size].reshape(variable.shape, order="F")

    @property
    def objective(self) -> float:
        """The program's objective at the last solution (cvxpy's scaling)."""
        x = self.x
        v = self.T @ self.theta
        val = float(v[self.sl_q] @ x) + self.offset
        if self.quad:
            import scipy.sparse as sp

            P = sp.csc_matrix((v[self.sl_p][self.p_order], *self.p_pattern[:2]),
                              shape=self.p_pattern[2])  # fmt: skip
            val += 0.5 * float(x @ (P @ x) + x @ (P.T @ x) - x @ (P.diagonal() * x))
        return val


def _same(a, b) -> bool:
    return all(
        (x == y) if isinstance(x, tuple) else (x.shape == y.shape and np.array_equal(x, y))
        for x, y in zip(a, b)
    )
