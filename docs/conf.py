"""Sphinx configuration of emsopt's documentation site (built in CI with warnings as errors):

    pip install -e ".[docs]"
    sphinx-build -W --keep-going -b html docs docs/_build/html

The site is built from the repository alone and works offline: the API pages come from the
docstrings (autosummary over ``emsopt.__all__``, numpydoc), the formulation pages from
``formulations/``, the notebooks from ``notebooks/`` (executed at build time with the small
settings of ``EMSOPT_NOTEBOOK_FAST=1``, so their outputs are shown), the CLI reference from
argparse, and the mathematics is typeset by a local copy of MathJax (jupyter-server-mathjax's,
copied into the site), so no page loads anything from the network. Nothing is fetched at build
time either (no intersphinx).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import emsopt

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
GENERATED = HERE / "_generated"  # written at every build, git-ignored

project = "emsopt"
author = "the emsopt developers"
copyright = "2026, the emsopt developers"
release = version = emsopt.__version__

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx.ext.mathjax",
]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]
html_theme = "furo"
html_title = f"emsopt {release}"

# MyST: $...$ and $$...$$ mathematics as in formulations/ and the notebooks
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
# the notebooks run at build time, with the small settings the tests use
nb_execution_mode = "force"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_merge_streams = True
os.environ.setdefault("EMSOPT_NOTEBOOK_FAST", "1")

# the API: one page per public name, from its docstring
autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"  # numpydoc's Parameters sections say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# MathJax 2.7 from jupyter-server-mathjax, copied into the site (no CDN)
try:
    import jupyter_server_mathjax

    _mathjax = Path(jupyter_server_mathjax.__file__).parent / "static"
except ImportError:  # the docs extra installs it; a CDN would break "works offline"
    raise RuntimeError(
        "docs: jupyter-server-mathjax is not installed (pip install -e '.[docs]'); the site "
        "uses its local MathJax instead of a CDN"
    ) from None
html_static_path = []
if _mathjax is not None:
    (GENERATED / "static").mkdir(parents=True, exist_ok=True)
    target = GENERATED / "static" / "mathjax"
    if not target.exists():
        shutil.copytree(_mathjax, target)
    html_static_path.append(str(GENERATED / "static"))
    mathjax_path = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"
    mathjax2_config = {"tex2jax": {"inlineMath": [["\\(", "\\)"]],
                                   "displayMath": [["\\[", "\\]"]]}}  # fmt: skip


def _write(path: Path, text: str) -> None:
    """Write a generated page only when its text changed (Sphinx rebuilds what changed)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def _formulations() -> list[str]:
    """The formulation pages, copied from formulations/ (the one place they are written)."""
    names = []
    for page in sorted((ROOT / "formulations").glob("*.md")):
        if page.name == "README.md":
            continue
        _write(GENERATED / "formulations" / page.name, page.read_text())
        names.append(page.stem)
    return names


def _notebooks() -> list[str]:
    names = []
    for book in sorted((ROOT / "notebooks").glob("*.ipynb")):
        target = GENERATED / "notebooks" / book.name
        target.parent.mkdir(parents=True, exist_ok=True)
        if not target.exists() or target.read_bytes() != book.read_bytes():
            shutil.copyfile(book, target)
        names.append(book.stem)
    return names


def _cli_reference() -> None:
    """The command line's reference, from the argparse parser itself."""
    from emsopt.cli import build_parser

    parser = build_parser()
    parser.prog = "emsopt"
    out = ["# Command line\n",
           "Generated from `emsopt.cli.build_parser()` at every build: what `emsopt --help` "
           "and `emsopt COMMAND --help` print. A user's mistake prints one line "
           "`emsopt: error: ...` and exits with 2.\n",
           "```text", parser.format_help().rstrip(), "```\n"]  # fmt: skip
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        out += [f"## `emsopt {name}`\n", "```text", p.format_help().rstrip(), "```\n"]
    _write(GENERATED / "cli.md", "\n".join(out))


def _api() -> None:
    """One autosummary entry per public name of emsopt.__all__ (modules, classes, functions)."""
    import inspect

    groups = {"Modules": [], "Classes": [], "Exceptions": [], "Functions": []}
    for name in emsopt.__all__:
        obj = getattr(emsopt, name)
        if inspect.ismodule(obj):
            groups["Modules"].append(name)
        elif inspect.isclass(obj) and issubclass(obj, BaseException):
            groups["Exceptions"].append(name)
        elif inspect.isclass(obj):
            groups["Classes"].append(name)
        else:
            groups["Functions"].append(name)
    out = ["# API reference\n",
           "Every public name of `emsopt` (`emsopt.__all__`), one page each, from its "
           "docstring.\n"]  # fmt: skip
    for title, names in groups.items():
        if not names:
            continue
        out += [f"## {title}\n", "```{eval-rst}", ".. currentmodule:: emsopt", "",
                ".. autosummary::", "   :toctree: api", "   :nosignatures:", ""]  # fmt: skip
        out += [f"   {n}" for n in sorted(names)] + ["```\n"]
    _write(GENERATED / "api.md", "\n".join(out))


def _index(formulations: list[str], notebooks: list[str]) -> None:
    out = [
        "# Formulations\n",
        "One page of mathematics per method and for the plant: what it solves, what it "
        "approximates or relaxes and why a bound holds, its options and its sources "
        "(copied from `formulations/` at every build).\n",
        "```{toctree}",
        ":maxdepth: 1",
        "",
    ] + [f"formulations/{n}" for n in formulations]
    _write(GENERATED / "formulations.md", "\n".join(out + ["```\n"]))
    out = [
        "# Notebooks\n",
        "The notebooks of `notebooks/`, executed when the site is built (with the small "
        "settings `EMSOPT_NOTEBOOK_FAST=1` that the tests use).\n",
        "```{toctree}",
        ":maxdepth: 1",
        "",
    ] + [f"notebooks/{n}" for n in notebooks]
    _write(GENERATED / "notebooks.md", "\n".join(out + ["```\n"]))


_index(_formulations(), _notebooks())
_cli_reference()
_api()

# numpydoc's checks on every documented object (warnings, errors under -W): every parameter
# documented and no unknown one (PR01, PR02), a Returns section where something is returned
# (RT01)
numpydoc_validation_checks = {"PR01", "PR02", "RT01"}
# objects whose docstrings are not part of the public reference's contract
numpydoc_validation_exclude = {r"\.__init__$", r"\._[a-z]"}
