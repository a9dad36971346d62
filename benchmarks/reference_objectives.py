"""The objective of every registered method with its defaults on every bundled scenario, written
to ``benchmarks/reference_objectives.json``: the reference a refactoring must reproduce (issue
14: "no behaviour change", to 1e-9 relative). tests/test_reference_objectives.py (marked slow)
runs the methods again and compares.

    python benchmarks/reference_objectives.py [--out benchmarks/reference_objectives.json]
        [--scenarios a,b] [--methods m,n] [--update]

A method that fails on a scenario is recorded with its error's type, which the test expects
again. Run it on the code *before* a change that must not change behaviour, commit the JSON,
then make the change. After a change that is *meant* to change a method's results (a fix, with
its own tests), ``--update --methods that_method`` rewrites that method's rows only and keeps
the others, so that the rest of the package is still held to the old values.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings
from datetime import date
from pathlib import Path

import emsopt
from emsopt.errors import EmsoptError
from emsopt.methods import method_names

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "reference_objectives.json"


def run(scenario: str, method: str) -> dict:
    problem = emsopt.load_scenario(scenario).problem()
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = emsopt.solve(problem, method)
    except EmsoptError as exc:
        return {"error": type(exc).__name__, "time_s": time.perf_counter() - t0}
    return {"objective_J": r.objective_J, "status": r.status, "time_s": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--scenarios", default=",".join(emsopt.bundled_scenarios(long=False)))
    ap.add_argument("--methods", default=",".join(method_names()))
    ap.add_argument(
        "--update",
        action="store_true",
        help="merge the rows run into the existing file instead of replacing it",
    )
    args = ap.parse_args()
    table = {}
    if args.update and Path(args.out).exists():
        table = json.loads(Path(args.out).read_text())["objectives"]
    for scenario in args.scenarios.split(","):
        for method in args.methods.split(","):
            row = run(scenario, method)
            table.setdefault(scenario, {})[method] = row
            print(f"{scenario:<18} {method:<24} {row.get('objective_J', row.get('error'))!s:>24} "
                  f"{row['time_s']:8.2f} s", flush=True)  # fmt: skip
    out = {"date": date.today().isoformat(), "machine": platform.machine(),
           "python": platform.python_version(), "emsopt": emsopt.__version__,
           "objectives": table}  # fmt: skip
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
