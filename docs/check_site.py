"""Checks of the built documentation site (run by .ci/run after sphinx-build -W):

    python docs/check_site.py docs/_build/html

Every public name of ``emsopt.__all__`` has an API page, every formulation page and notebook
is in the site (the notebooks with their outputs), the CLI reference lists every command, and
no page loads a script, a style sheet or a font from the network (the site works offline).
Exits 1 with one line per finding.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import emsopt
from emsopt.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
REMOTE = re.compile(
    r"""<(script|link|img|iframe)\b[^>]*\b(src|href)\s*=\s*["']?(https?:)?//""", re.I
)


def main(site: str) -> int:
    html = Path(site)
    problems = []
    for name in emsopt.__all__:
        page = html / "_generated" / "api" / f"emsopt.{name}.html"
        if not page.is_file():
            problems.append(f"no API page for emsopt.{name} ({page})")
    for md in sorted((ROOT / "formulations").glob("*.md")):
        if (
            md.name != "README.md"
            and not (html / "_generated" / "formulations" / f"{md.stem}.html").is_file()
        ):
            problems.append(f"formulations/{md.name} is not in the site")
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        page = html / "_generated" / "notebooks" / f"{nb.stem}.html"
        if not page.is_file():
            problems.append(f"notebooks/{nb.name} is not in the site")
        elif "cell_output" not in page.read_text(errors="replace"):
            problems.append(f"notebooks/{nb.name} is in the site without its outputs")
    cli = html / "_generated" / "cli.html"
    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    text = cli.read_text() if cli.is_file() else ""
    for command in sub.choices:
        if f"emsopt {command}" not in text:
            problems.append(f"the CLI reference lacks 'emsopt {command}'")
    for page in html.rglob("*.html"):
        m = REMOTE.search(page.read_text(errors="replace"))
        if m:
            problems.append(f"{page.relative_to(html)} loads from the network: {m.group(0)[:80]}")
    for p in problems:
        print(f"docs: {p}")
    print(f"docs: {'ok' if not problems else f'{len(problems)} problems'} "
          f"({len(emsopt.__all__)} API pages checked)")  # fmt: skip
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/_build/html"))
