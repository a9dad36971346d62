"""Sizing the SC bank (issue 18): the joint program and dp at the optimum's integer neighbours
on 2 local Dask workers, on bus-sort2 and bus-vecto-urban (target: under 30 s on 2 cores), then
the certified curve and dp at every size of 1..8 strings (the check: the optimum within one
string of dp's best, the curve below dp). Cells at 1.5 EUR (the optimum inside the range; at
the default 45 EUR one string wins). Then both stores sized together (item 3): SC 1..4 and
battery 1..3 strings at 45 EUR/kWh of battery (a string of the thesis bus 3,464 EUR; at the
default 150 EUR/kWh one string wins), the joint program and dp at the neighbours' pairs, then
dp at every pair.
"""

from __future__ import annotations

import platform
import time

import emsopt
from emsopt.cluster import dask_client


def _below(t):
    """Whether the curve lies below dp at every size, and by how much dp lies above it."""
    below = bool((t.bound_total_eur <= t.dp_total_eur).all())
    over = ((t.dp_total_eur - t.bound_total_eur) / t.dp_total_eur * 100).max()
    return f"the curve below dp at every size: {below}; dp above the curve by {over:.3f} % at most"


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
            print(f"   the check over 1..8 strings ({time.perf_counter() - t0:.1f} s): dp's best "
                  f"{full.best_strings}, |optimum - best| = "
                  f"{abs(full.strings_continuous - full.best_strings):.2f} strings, "
                  f"{_below(full.table)}")  # fmt: skip
        for name in ("bus-sort2", "bus-vecto-urban"):
            opts = {"strings": (1, 4), "battery_strings": (1, 3), "cell_price_eur": 1.5,
                    "battery_price_eur_per_kwh": 45.0, "client": client}  # fmt: skip
            t0 = time.perf_counter()
            z = emsopt.size(name, curve=False, **opts)
            secs = time.perf_counter() - t0
            print(f"{name}, SC and battery: joint program + dp at the pairs of neighbours "
                  f"{z.neighbours} x {z.battery_neighbours}: {secs:.1f} s (joint "
                  f"{z.seconds['joint']:.1f} s, curve {z.seconds['curve']:.1f} s, dp "
                  f"{z.seconds['dp']:.1f} s); optimum {z.strings_continuous:.3f} SC and "
                  f"{z.battery_strings_continuous:.3f} battery strings, dp's best "
                  f"({z.best_strings}, {z.best_battery_strings})")  # fmt: skip
            t0 = time.perf_counter()
            full = emsopt.size(name, dp="range", **opts)
            print(f"   the check over 1..4 x 1..3 ({time.perf_counter() - t0:.1f} s): dp's best "
                  f"({full.best_strings}, {full.best_battery_strings}), "
                  f"{_below(full.table)}")  # fmt: skip


if __name__ == "__main__":
    main()
