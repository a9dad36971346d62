"""The certified bound by blocks (formulations/convex.md 3b; issue 17 item 1): a valid bound for
any prices, the monolithic bound itself at the joint program's own multipliers, tight with
its estimated prices, below every feasible run on the seeded family, the same on Dask."""

import numpy as np
import pytest

import emsopt
from emsopt.errors import EmsoptError, InfeasibleProblemError, InvalidParameterError
from emsopt.family import random_problem
from emsopt.methods.convex.band import chemical_energy_bounds
from emsopt.methods.convex.blocks import _block_value, _z_start, block_bound, cut_points
from emsopt.methods.convex.relaxation import Relaxation, _bound, plan_upper_bound


@pytest.fixture(scope="module")
def lap():
    """One lap of bus-sort2 (its battery's loss majorant in the chemical energy drawn, 2.5)
    with its joint program solved: (problem, J_ub, bound, SC prices, chemical-energy prices)."""
    p = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    j_ub = plan_upper_bound(p)
    r = Relaxation(p, p.n, joint=True, upper_bound_J=j_ub)
    r.solve()
    assert r.energy_aware
    lam = -np.asarray(r.balance.dual_value)
    mu = -np.asarray(r.z_chain.dual_value)
    return p, j_ub, _bound(r), lam, mu


def _blocks_at(problem, cuts, j_ub, lam, mu):
    """The blocks' certified sum at prices lam, mu (per cut)."""
    z_bounds = chemical_energy_bounds(problem, j_ub)
    edges = np.concatenate(([0], cuts, [problem.n]))
    a, m = np.concatenate(([0.0], lam, [0.0])), np.concatenate(([0.0], mu, [0.0]))
    return sum(_block_value(problem, int(edges[b]), int(edges[b + 1]), (a[b], a[b + 1]), j_ub,
                            _z_start(z_bounds, int(edges[b])), "CLARABEL", (m[b], m[b + 1]))[0]
               for b in range(edges.size - 1))  # fmt: skip


def test_at_the_joint_programs_own_multipliers_the_blocks_give_its_bound(lap):
    """Strong duality made visible: the blocks priced with the monolithic program's
    multipliers of SC energy and of the chemical energy drawn, at three cuts, sum to its
    bound (1e-6: each block takes off its own solver tolerance, and a block's start may be a
    little tighter than the monolithic program, whose relaxed chemical energy at a cut is
    not bound by what every plant trajectory no worse than J_ub keeps)."""
    p, j_ub, mono, lam, mu = lap
    cuts = cut_points(p.n, p.n // 4 + 1)
    assert cuts.size == 3
    total = _blocks_at(p, cuts, j_ub, lam[cuts - 1], mu[cuts - 1])
    assert total == pytest.approx(mono, rel=1e-6)


def test_any_prices_give_a_bound_and_wrong_ones_a_loose_one(lap):
    """Weak duality: at prices far from the multipliers the sum stays below the monolithic
    bound (and so below every policy), and falls well below it."""
    p, j_ub, mono, lam, mu = lap
    cuts = cut_points(p.n, p.n // 4 + 1)
    rng = np.random.default_rng(0)
    for _ in range(2):
        total = _blocks_at(p, cuts, j_ub, rng.uniform(-3.0, 1.0, cuts.size),
                           rng.uniform(-0.01, 0.01, cuts.size))  # fmt: skip
        assert total <= mono * (1 + 1e-6)
        assert total < mono * (1 - 1e-4)


def test_the_estimated_prices_make_it_tight(lap):
    p, j_ub, mono, lam, mu = lap
    b = block_bound(p, block_stages=p.n // 3 + 1, overlap_stages=100, upper_bound_J=j_ub)
    assert b.cuts.size == 2 and all(s == "optimal" for s in b.statuses)
    assert b.value_J == pytest.approx(mono, rel=1e-4)
    dp = emsopt.solve(p, "dp")
    assert b.value_J <= dp.objective_J
    np.testing.assert_allclose(b.prices, lam[b.cuts - 1], atol=0.02)
    # its default upper bound (aecms's objective) narrows the band too
    d = block_bound(p, block_stages=p.n // 3 + 1, overlap_stages=100)
    assert np.isfinite(d.upper_bound_J) and d.value_J >= mono * (1 - 1e-4)


def _family(count, low=60, high=400):
    """The first ``count`` seeds whose problems (accepted at construction) have low to high
    stages: long enough for two cuts, short enough for the default run."""
    seeds, s = [], 0
    while len(seeds) < count:
        try:
            if low <= random_problem(s).n <= high:
                seeds.append(s)
        except InfeasibleProblemError:
            pass
        s += 1
    return seeds


FAMILY = _family(6)


def _run(problem, method):
    try:
        return emsopt.solve(problem, method)
    except EmsoptError as exc:
        return exc


@pytest.mark.parametrize("seed", FAMILY)
def test_the_block_bound_lies_below_every_feasible_run_on_the_family(seed):
    problem = random_problem(seed)
    try:
        b = block_bound(problem, block_stages=problem.n // 3 + 1, overlap_stages=20)
    except InfeasibleProblemError:  # a proof: then no method may find a feasible run
        for m in ("dp", "aecms", "battery_only"):
            r = _run(problem, m)
            assert isinstance(r, Exception) or not r.feasible, (seed, m)
        return
    assert b.cuts.size == 2
    for m in ("dp", "aecms", "battery_only", "convex"):
        r = _run(problem, m)
        if not isinstance(r, Exception) and r.feasible:
            assert b.value_J <= r.objective_J + 1e-9 * abs(r.objective_J), (seed, m)


def test_on_dask_it_is_the_same_bound(lap):
    pytest.importorskip("distributed")
    from emsopt.cluster import dask_client

    p, j_ub, *_ = lap
    serial = block_bound(p, block_stages=p.n // 2 + 1, overlap_stages=50, upper_bound_J=j_ub)
    with dask_client(None, 2) as client:
        par = block_bound(p, block_stages=p.n // 2 + 1, overlap_stages=50, upper_bound_J=j_ub,
                          client=client)  # fmt: skip
    assert par.value_J == pytest.approx(serial.value_J, rel=1e-9)


@pytest.mark.parametrize("options, match", [
    ({"block_stages": 1}, "block_stages"),
    ({"block_stages": 2.5}, "block_stages"),
    ({"overlap_stages": 0}, "overlap_stages"),
])  # fmt: skip
def test_bad_block_options(lap, options, match):
    with pytest.raises(InvalidParameterError, match=match):
        block_bound(lap[0], **options)


def test_emsopt_bound_on_the_command_line(tmp_path, capsys):
    import json

    from emsopt.cli import main
    from emsopt.methods.convex import lower_bound

    args = ["bound", "--scenario", "bus-sort2", "--set", "route.laps=1"]
    assert main([*args, "--plain", "--json", str(tmp_path / "p.json")]) == 0
    plain = json.loads((tmp_path / "p.json").read_text())
    p = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    assert plain["bound_J"] == pytest.approx(lower_bound(p, joint=False), rel=1e-9)
    assert main([*args, "--blocks", "30", "--overlap", "10", "--workers", "1",
                 "--json", str(tmp_path / "b.json")]) == 0  # fmt: skip
    blocks = json.loads((tmp_path / "b.json").read_text())
    assert blocks["blocks"] == 2 and blocks["method"] == "blocks"
    assert blocks["bound_J"] <= emsopt.solve(p, "dp").objective_J
    assert "by 2 blocks" in capsys.readouterr().out
    for bad, match in ((["--workers", "3"], "--blocks N"), (["--blocks", "9", "--plain"], "plain"),
                       (["--blocks", "1"], "block_stages")):  # fmt: skip
        assert main([*args, *bad]) == 2
        err = capsys.readouterr().err
        assert match in err and len(err.strip().splitlines()) == 1


def test_the_bound_by_blocks_does_not_depend_on_what_ran_before():
    """Each block takes its envelope lines near its own price program's solution, handed to
    it with its prices (not found in the problem's cache: a cached point of an earlier call
    with other settings changed the bound by 3e-10 relative, which a review reproduced)."""
    fresh = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    ref = block_bound(fresh, block_stages=40, overlap_stages=20)
    seen = emsopt.load_scenario("bus-sort2", {"route.laps": 1}).problem()
    block_bound(seen, block_stages=40, overlap_stages=5)
    again = block_bound(seen, block_stages=40, overlap_stages=20)
    assert again.value_J == ref.value_J
    assert np.array_equal(again.prices, ref.prices)
