"""Long routes (issue 17): every method and the certified bound on the bundled ``bus-long``
(7 laps of VECTO urban, 277 km, about 15,000 position stages at 20 m), each in a fresh process,
with its wall time and the process's peak resident memory.

Targets (issue 17): the bound <= 10 s on 2 workers and <= 1 GiB; mpc (p = 100) <= 25 s; dp <=
8 s; nlp <= 20 s; no method above 1 GiB. ``--scenario`` runs another one (bus-vecto-urban for
the 1.5 s target of the default bound).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
import emsopt
from emsopt.methods.convex import lower_bound
what, scenario = sys.argv[1], sys.argv[2]
problem = emsopt.load_scenario(scenario).problem()
t0 = time.perf_counter()
if what == "bound":
    value, status = lower_bound(problem), "ok"
else:
    opts = {"mpc": {"horizon": 100, "progress": False}, "dp": {"progress": False},
            "nlp": {"progress": False}}.get(what, {})
    r = emsopt.solve(problem, what, **opts)
    value, status = r.objective_J, r.status
secs = time.perf_counter() - t0
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"what": what, "seconds": secs, "peak_bytes": rss, "value_J": value,
                  "status": status, "stages": problem.n}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="bus-long")
    ap.add_argument("--what", default="bound,convex,dp,mpc,nlp,aecms",
                    help="comma-separated: bound and method names")  # fmt: skip
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()}, Python {platform.python_version()}")
    for what in args.what.split(","):
        out = subprocess.run([sys.executable, "-c", CHILD, what, args.scenario],
                             capture_output=True, text=True)  # fmt: skip
        if out.returncode:
            print(f"{what}: failed: {out.stderr.strip().splitlines()[-1]}")
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{what:<8} {row['stages']} stages: {row['seconds']:7.2f} s, peak "
              f"{row['peak_bytes'] / 2**30:.3f} GiB, {row['value_J'] / 3.6e6:.4f} kWh "
              f"({row['status']})")  # fmt: skip


if __name__ == "__main__":
    main()
