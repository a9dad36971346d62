"""Every notebook in notebooks/ executes top to bottom (with the small settings CI uses), checks
the claims its text makes, and writes its files only into its own out/ folder."""

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
EXPECTED = ["01_quickstart", "02_thesis_reproduction", "03_dp_vs_convex_vs_pmp",
            "04_mpc_horizon_and_prediction_error", "05_sc_sizing_sweep",
            "06_energy_vs_battery_wear", "07_sc_sizing_convex_vs_dp"]  # fmt: skip


def _claims_cells(book):
    """The code cells tagged "claims": the asserts on the numbers the notebook's text quotes."""
    return [c for c in book.cells
            if c.cell_type == "code" and "claims" in c.get("metadata", {}).get("tags", [])]  # fmt: skip


def test_the_notebooks_of_the_issue_are_there():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs_and_checks_its_claims(path):
    import nbformat

    book = nbformat.read(path, as_version=4)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code)
    claims = _claims_cells(book)
    assert claims and all("assert " in c.source for c in claims)


#: the notebooks that take minutes even with the small settings (grid bounds with the wear,
#: sizing by dp): marked slow, out of the default run; .ci/run executes them after it
SLOW = {"06_energy_vs_battery_wear", "07_sc_sizing_convex_vs_dp"}


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW else p for p in NOTEBOOKS],
    ids=lambda p: p.stem,
)
def test_notebook_executes(path, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("EMSOPT_NOTEBOOK_FAST", "1")
    monkeypatch.delenv("MPLBACKEND", raising=False)  # the kernel's inline backend
    book = nbformat.read(path, as_version=4)
    # a failing assert of a claims cell raises CellExecutionError here, naming the cell
    NotebookClient(book, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()  # fmt: skip
    errors = [o for c in book.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]  # fmt: skip
    assert not errors
    assert all(c.get("execution_count") for c in _claims_cells(book))  # the claims ran
    # the notebook's working folder is notebooks/ when opened in Jupyter: it writes into out/
    # only, which .gitignore covers
    written = [p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()]
    assert all(p.parts[0] == "out" for p in written), written
