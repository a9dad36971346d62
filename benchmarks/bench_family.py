"""The methods on the seeded problem family (issue 12): gap statistics to the certified bound.

    python benchmarks/bench_family.py [--seeds 0:200] [--methods ...] [--out family_bench.csv]

Runs ``emsopt.family.run_family`` (Dask, a local cluster of 2 workers; resumable: the CSV
keeps the finished rows) and prints, per method, the counts of ok / infeasible / error rows
and the median, 90th percentile and maximum gap over the ok rows; then the checks of the
issue: the bound below every ok row, the tightness of the bound (the best method's gap per
problem), dp at 1001 points against the other methods, nlp's failures and convex's status.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from emsopt.family import bound_counts, draws, parse_seeds, run_family, summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0:200")
    ap.add_argument("--methods", default="battery_only,dp,ecms,nlp,convex,aecms")
    ap.add_argument("--out", default="family_bench.csv")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    methods = args.methods.split(",")
    t0 = time.perf_counter()
    df = run_family(seeds, methods, out=args.out, workers=args.workers, progress=False)
    wall = time.perf_counter() - t0
    print(f"{len(seeds)} seeds x {len(methods)} methods, {wall:.0f} s on {args.workers} workers")
    print(summary(df).to_string(float_format=lambda v: f"{v:.4f}"))
    ok = df["status"] == "ok"
    bound = pd.to_numeric(df["bound_J"], errors="coerce")
    obj = pd.to_numeric(df["objective_J"], errors="coerce")
    below = ok & bound.notna() & (obj < bound - 1e-9 * bound.abs())
    print(f"\nbound: {int(bound.groupby(df['seed']).first().notna().sum())} problems with a "
          f"bound; ok rows below it: {int(below.sum())}")  # fmt: skip
    gap = pd.to_numeric(df["gap_pct"], errors="coerce").where(ok)
    best = gap.groupby(df["seed"]).min().dropna()
    print(f"tightness (best method's gap per problem, {best.size} problems): median "
          f"{best.median():.4f} %, 90th percentile {best.quantile(0.9):.4f} %, max "
          f"{best.max():.4f} %")  # fmt: skip
    # per terminal condition (issue 12: the targets hold on each): median / max gap per method
    terminal = df["seed"].map({s: draws(int(s))["terminal_sc"] for s in df["seed"].unique()})
    by_end = gap.groupby([df["method"], terminal]).agg(["median", "max", "count"]).unstack()
    print("gap by terminal condition, median / max [%] (ok rows):")
    for m in by_end.index:
        print(f"  {m:>12}: " + ", ".join(
            f"{t} {by_end.loc[m, ('median', t)]:.4f} / {by_end.loc[m, ('max', t)]:.4f} "
            f"({int(by_end.loc[m, ('count', t)])})" for t in ("sustain", "full", "free")
            if ("median", t) in by_end.columns))  # fmt: skip
    worst = best.sort_values().tail(5)
    best_j = obj.where(ok).groupby(df["seed"]).min()
    lb = bound.groupby(df["seed"]).first()
    print("  loosest:", ", ".join(
        f"seed {s} {g:.3f} % ({(best_j[s] - lb[s]) / 1e3:.2f} kJ above a bound of "
        f"{lb[s] / 1e3:.1f} kJ)" for s, g in worst.items()))  # fmt: skip
    print("bound program: " + ", ".join(f"{v} {k}" for k, v in bound_counts(df).items())
          + " (problems)")  # fmt: skip
    piv = obj.where(ok).groupby([df["seed"], df["method"]]).first().unstack()
    if "dp" in piv:
        for m in piv.columns:
            if m == "dp":
                continue
            rel = ((piv["dp"] - piv[m]) / piv[m].abs()).dropna()
            print(f"dp vs {m}: dp worse by > 1e-6 on {int((rel > 1e-6).sum())} of {rel.size}, "
                  f"largest {rel.max() * 100 if rel.size else np.nan:.4f} %")  # fmt: skip
        st = df.pivot_table(index="seed", columns="method", values="status", aggfunc="first")
        others_ok = (st.drop(columns="dp") == "ok").any(axis=1)
        false_inf = int(((st["dp"] != "ok") & others_ok).sum())
        print(f"dp not ok where another method is ok: {false_inf}")
    for m, col in (("nlp", "error"), ("convex", "status")):
        rows = df[df["method"] == m]
        if len(rows):
            print(f"{m}: " + ", ".join(f"{k}: {v}" for k, v in
                                       rows[col].fillna("").str[:60].value_counts().items()))  # fmt: skip


if __name__ == "__main__":
    main()
