"""The certified bound by blocks (formulations/convex.md section 3b; issue 17, item 1).

The route's stages are cut into blocks; the SC energy at each cut is duplicated (the end of one
block, the start of the next) and the equality of the two copies is dualised with a price
lambda [J/J]. For ANY prices the sum of the blocks' optima is a lower bound on the optimum of
the joint program (weak duality), hence on every feasible policy's objective: each block is a
relaxation of its stages (its start and end energies free in the SC window, the chemical
energy drawn before it free up to a bound that every trajectory no worse than a known one
keeps), solved on its own, on Dask workers where a client is given. The prices that make it
tight are the joint program's multipliers of the SC energy at the cuts; each is estimated on
a program of ``overlap_stages`` before and after its cut (the multiplier of SC energy depends
on the route nearby: the window binds every few stops), also solved in parallel. The blocks'
cost grows linearly with the route and their memory with the block size only.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ...errors import InvalidParameterError
from .band import chemical_energy_bounds
from .relaxation import CLARABEL_FIRST, Relaxation, _bound, solve_joint

DEFAULT_BLOCK_STAGES = 2000
DEFAULT_OVERLAP_STAGES = 200


@dataclass
class BlockBound:
    """The decomposed bound and how it was made.

    Parameters
    ----------
    value_J : float
        The certified lower bound [J]: the blocks' optima, each less its solver's tolerance.
    cuts : numpy.ndarray
        The stage index of each cut (where one block ends and the next starts).
    prices : numpy.ndarray
        The price [J/J] of SC energy at each cut, read off the overlapping programs: the
        derivative of the optimum with respect to it (negative where SC energy saves battery
        energy).
    z_prices : numpy.ndarray
        The price [J/J] of the chemical energy drawn before each cut (the battery's loss
        majorant depends on it, formulations/convex.md 2.5).
    block_values_J : numpy.ndarray
        Each block's certified optimum [J], its prices' terms included.
    upper_bound_J : float
        The objective of the feasible trajectory that narrowed the SoC band [J] (inf: none).
    seconds : dict
        Wall time [s] of the upper bound, the prices' pass and the blocks' pass.
    statuses : list of str
        The solver's status of each block.
    """

    value_J: float
    cuts: np.ndarray
    prices: np.ndarray
    z_prices: np.ndarray
    block_values_J: np.ndarray
    upper_bound_J: float
    seconds: dict = field(default_factory=dict)
    statuses: list = field(default_factory=list)


def cut_points(n: int, block_stages: int, multiple_of: int = 1) -> np.ndarray:
    """Where n stages are cut into blocks of (nearly) equal length, at most block_stages, their
    number a multiple of ``multiple_of`` (the workers: no worker idles in the last round)."""
    blocks = max(1, -(-n // block_stages))
    if multiple_of > 1 and blocks > 1:
        blocks = min(-(-blocks // multiple_of) * multiple_of, max(n // 2, 1))
    return np.linspace(0, n, blocks + 1).round().astype(int)[1:-1]


def _z_start(z_bounds, k):
    """The bounds on the chemical energy drawn before stage k (band.chemical_energy_bounds),
    as Relaxation's keywords: the lower one holds for every feasible trajectory, the upper one
    for those no worse than the known one (the pin of 2c). The lower one also keeps Clarabel
    well posed: a block of bus-long with the drawn energy free below took 189 iterations, 53
    with both bounds. Two numbers, not the route's arrays, go to a worker."""
    if k <= 0:
        return {}
    z_lo, z_up = z_bounds
    return {"z_start_min_J": float(z_lo[k]), "z_start_max_J": float(z_up[k])}


def _price_window(k0, k1, overlap, n):
    """The stages (a0, a1) of the price program of the block of stages k0 .. k1 - 1."""
    return max(k0 - overlap, 0), min(k1 + overlap, n)


def _prices_of_block(problem, k0, k1, overlap, upper_bound_J, z_start, solver, near=None):
    """The derivatives [J/J] of the optimum with respect to the SC energy at stages k0 and k1
    and to the chemical energy drawn before them (minus the value of one more joule there:
    about -1 for the SC's), estimated by the joint program on stages k0 - overlap .. k1 +
    overlap - 1, ends free: minus the multipliers of the SC energy balance and of the
    chemical energy's sum there. (lam_k0, lam_k1, mu_k0, mu_k1, point): the prices, 0 at the
    route's start or end, and the program's operating point on stages k0 .. k1 - 1 (the
    block's lines are taken near it). ``near``: an operating point of the window
    (solve_joint), or None (all lines)."""
    a0, a1 = _price_window(k0, k1, overlap, problem.n)

    def make(lines_near):
        return Relaxation(problem, a1 - a0, start=a0, block=True, joint=True,
                          upper_bound_J=upper_bound_J, near=lines_near, **z_start)  # fmt: skip

    def loose(relax):
        # prices need no certificate: Clarabel without iterative refinement, then with its
        # defaults, reduced accuracy accepted; the full ladder where neither is usable (with
        # the drawn energy bounded below at the start, 42 to 63 iterations on bus-long)
        for opts in (CLARABEL_FIRST, {}) if solver == "CLARABEL" else ({},):
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", "Solution may be inaccurate")
                    # a new solver each try (cvxpy's cached one would keep the first's settings)
                    relax.cp_problem.solve(solver=solver, warm_start=False, **opts)
                if relax.cp_problem.status in ("optimal", "optimal_inaccurate"):
                    return
            except Exception:  # cvxpy.SolverError and solver-specific failures: the next try
                pass
        relax.solve(solver)

    relax = solve_joint(make, None if near is None else [near], solver, solve=loose)
    lam = -np.asarray(relax.balance.dual_value, dtype=float)
    mu = (-np.asarray(relax.z_chain.dual_value, dtype=float) if relax.energy_aware
          else np.zeros(a1 - a0))  # fmt: skip

    def at(values, k):
        return float(values[k - a0 - 1]) if 0 < k < problem.n else 0.0

    # its operating point on the block's own stages: where the block takes its lines
    point = {c: v[k0 - a0 : k1 - a0] for c, v in relax.operating_point().items()}
    return at(lam, k0), at(lam, k1), at(mu, k0), at(mu, k1), point


def _block_value(problem, k0, k1, prices, upper_bound_J, z_start, solver,
                 z_prices=(0.0, 0.0), point=None):  # fmt: skip
    """(certified optimum [J], status) of the block of stages k0 .. k1 - 1 with its prices; its
    envelope lines those near ``point`` (its price program's operating point, solve_joint) where
    given, else all."""
    near = None if point is None else [point]

    def make(lines_near):
        return Relaxation(problem, k1 - k0, start=k0, block=True, joint=True,
                          upper_bound_J=upper_bound_J, prices=prices, z_prices=z_prices,
                          near=lines_near, **z_start)  # fmt: skip

    relax = solve_joint(make, near, solver)
    return _bound(relax), relax.cp_problem.status


def block_bound(problem, *, block_stages: int = DEFAULT_BLOCK_STAGES,
                overlap_stages: int = DEFAULT_OVERLAP_STAGES,
                upper_bound_J: float | None = None, client=None,
                solver: str = "CLARABEL") -> BlockBound:  # fmt: skip
    """The certified lower bound of ``problem`` by blocks (module doc).

    Parameters
    ----------
    problem : PowerSplitProblem
        The problem.
    block_stages : int, default 2000
        The most stages in a block (>= 2): the blocks' memory grows with it, not with the route.
        With a client, the number of blocks is rounded up to a multiple of its workers.
    overlap_stages : int, default 200
        Stages before and after each cut of the program that prices SC energy there (>= 1).
    upper_bound_J : float, optional
        The objective [J] of a feasible trajectory, which narrows the battery's SoC band
        (formulations/convex.md 2c); by default aecms's (np.inf where it is not feasible).
    client : dask.distributed.Client, optional
        Where the programs run (in parallel); by default one after another in this process.
    solver : str, default "CLARABEL"
        The cvxpy solver.

    Returns
    -------
    BlockBound
        The bound, the cuts, the prices and the times.

    Raises
    ------
    InvalidParameterError
        For a block or overlap length out of range.
    InfeasibleProblemError
        Where a block's relaxation is infeasible: the problem has no feasible trajectory.
    """
    if isinstance(block_stages, bool) or not isinstance(block_stages, (int, np.integer)) \
            or block_stages < 2:  # fmt: skip
        raise InvalidParameterError(f"block_bound: block_stages={block_stages!r}; valid: >= 2")
    if isinstance(overlap_stages, bool) or not isinstance(overlap_stages, (int, np.integer)) \
            or overlap_stages < 1:  # fmt: skip
        raise InvalidParameterError(f"block_bound: overlap_stages={overlap_stages!r}; valid: >= 1")
    secs = {}
    t0 = time.perf_counter()
    point = None
    if upper_bound_J is None:
        from ...solve import solve

        r = solve(problem, "aecms")
        upper_bound_J = r.objective_J if r.feasible else np.inf
        # its operating point: where the price programs take their envelope lines
        point = {"sc": r["P_sc"], "internal": r["P_sc_int"]}
    secs["upper_bound"] = time.perf_counter() - t0
    z_bounds = chemical_energy_bounds(problem, upper_bound_J)
    workers = 1
    if client is not None:
        try:
            workers = max(len(client.scheduler_info().get("workers", {})), 1)
        except Exception:  # a client without scheduler info: no rounding
            workers = 1
    cuts = cut_points(problem.n, int(block_stages), workers)
    edges = np.concatenate(([0], cuts, [problem.n]))

    # the problem sent to every worker once, held until both passes are done
    remote = None if client is None else client.scatter(problem, broadcast=True, hash=False)
    nb = edges.size - 1
    # block b's price program and block b itself on the same worker, consecutive blocks
    # together: the block's envelope lines are then its price window's (joint_envelope)
    where = [None] * nb
    if client is not None:
        try:
            names = sorted(client.scheduler_info().get("workers", {}))
        except Exception:  # a client without scheduler info: the scheduler places them
            names = []
        if names:
            where = [[names[b * len(names) // nb]] for b in range(nb)]

    def run(fn, args_list):
        if client is None:
            return [fn(problem, *a) for a in args_list]
        futures = [client.submit(fn, remote, *a, pure=False, workers=w, allow_other_workers=True)
                   for a, w in zip(args_list, where)]  # fmt: skip
        return client.gather(futures)

    t0 = time.perf_counter()

    def window(b):
        return _price_window(int(edges[b]), int(edges[b + 1]), int(overlap_stages), problem.n)

    price_args = [(int(edges[b]), int(edges[b + 1]), int(overlap_stages), upper_bound_J,
                   _z_start(z_bounds, window(b)[0]), solver,
                   None if point is None else {c: v[slice(*window(b))] for c, v in point.items()})
                  for b in range(nb)]  # fmt: skip
    priced = run(_prices_of_block, price_args)
    est = np.array([r[:4] for r in priced])
    points = [r[4] for r in priced]
    secs["prices"] = time.perf_counter() - t0
    # the SC energy's price at a cut: the mean of the two blocks' estimates (each from a
    # program whose end lies overlap_stages beyond the cut); the chemical energy's price: the
    # sum of what each later block's stages add to it (its estimate at its start less that
    # at its end), the route's end adding nothing
    lam = np.concatenate(([0.0], 0.5 * (est[:-1, 1] + est[1:, 0]), [0.0]))
    own = est[:, 2] - est[:, 3]
    mu = np.concatenate((np.cumsum(own[::-1])[::-1], [0.0]))
    mu[0] = 0.0
    t0 = time.perf_counter()
    args = [(int(edges[b]), int(edges[b + 1]), (lam[b], lam[b + 1]), upper_bound_J,
             _z_start(z_bounds, int(edges[b])), solver, (mu[b], mu[b + 1]), points[b])
            for b in range(nb)]  # fmt: skip
    out = run(_block_value, args)
    secs["blocks"] = time.perf_counter() - t0
    prices = lam[1:-1]
    z_prices = mu[1:-1]
    values = np.array([v for v, _ in out])
    return BlockBound(
        value_J=float(values.sum()), cuts=cuts, prices=prices, z_prices=z_prices,
        block_values_J=values,
        upper_bound_J=float(upper_bound_J), seconds=secs, statuses=[s for _, s in out],
    )  # fmt: skip


__all__ = ["BlockBound", "block_bound", "cut_points"]
