"""Sizing the SC bank (issue 18): the joint program and dp at the optimum's integer neighbours
on 2 local Dask workers, on bus-sort2 and bus-vecto-urban (target: under 30 s on 2 cores), then
the certified curve and dp at every size of 1..8 strings (the check: the optimum within one
string of dp's best, the curve below dp). Cells at 1.5 EUR (the optimum inside the range; at
the default 45 EUR one string wins).
"""

from __future__ import annotations

import platform
import time

import emsopt
from emsopt.cluster import dask_client


def main():
    print(f"machine: {platform.node()} {platform.machine()}, Python {platform.python_version()}")
    with dask_client(None, 2) as client:
        client.run(lambda: None)
        for name in ("bus-sort2", "bus-vecto-urban"):
            t0 = time.perf_counter()
            z = emsopt.size(name, cell_price_eur=1.5, curve=False, client=client)
            secs = time.perf_counter() - t0
            print(f"{name}: joint program + dp at the neighbours {z.neighbours}: {secs:.1f} s "
                  f"(joint {z.seconds['joint']:.1f} s, dp {z.seconds['dp']:.1f} s); optimum "
                  f"{z.strings_continuous:.3f} strings, dp's best {z.best_strings}")  # fmt: skip
            t0 = time.perf_counter()
            full = emsopt.size(name, cell_price_eur=1.5, dp="range", client=client)
            t = full.table
            below = bool((t.bound_total_eur <= t.dp_total_eur).all())
            print(f"   the check over 1..8 strings ({time.perf_counter() - t0:.1f} s): dp's best "
                  f"{full.best_strings}, |optimum - best| = "
                  f"{abs(full.strings_continuous - full.best_strings):.2f} strings, the curve "
                  f"below dp at every size: {below}; dp above the curve by "
                  f"{((t.dp_total_eur - t.bound_total_eur) / t.dp_total_eur * 100).max():.3f} % "
                  "at most")  # fmt: skip


if __name__ == "__main__":
    main()
