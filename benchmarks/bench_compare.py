"""`emsopt compare` on the default scenario with every registered method (issue 7 target:
under a minute on this machine), with the HTML report: per-method computing time and the
wall time of the whole command as a newcomer runs it."""

from __future__ import annotations

import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main():
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.html"
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-m", "emsopt.cli", "compare", "--report",
                              str(report)], capture_output=True, text=True)  # fmt: skip
        wall = time.perf_counter() - t0
        if out.returncode != 0:
            print(out.stderr)
            sys.exit(1)
        print(out.stderr.rstrip())  # the progress lines: per-method computing time
        print(
            f"whole command (import, every method, bound, table, report): {wall:.1f} s; "
            f"report {report.stat().st_size / 1e3:.0f} kB"
        )


if __name__ == "__main__":
    main()
