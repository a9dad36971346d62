"""No behaviour change (issue 14): every registered method with its defaults on every bundled
scenario gives the objective recorded by benchmarks/reference_objectives.py before the
refactoring, to 1e-9 relative (or the same error). The quick methods run in the default test
run; the long ones (more than 1 s in the reference run) are marked slow (pytest -m slow)."""

import json
import warnings
from pathlib import Path

import pytest

import emsopt
from emsopt.errors import EmsoptError

REFERENCE = Path(__file__).resolve().parent.parent / "benchmarks" / "reference_objectives.json"
TABLE = json.loads(REFERENCE.read_text())["objectives"]
CASES = [
    pytest.param(scenario, method, row, id=f"{scenario}-{method}",
                 marks=[pytest.mark.slow] if row["time_s"] > 1.0 else [])
    for scenario, rows in TABLE.items() for method, row in rows.items()
]  # fmt: skip


def _problem(scenario):
    # a fresh problem for every method, as in the reference run: nothing a method caches on
    # a problem can change another's result
    return emsopt.load_scenario(scenario).problem()


@pytest.mark.parametrize("scenario, method, row", CASES)
def test_every_method_gives_the_reference_objective(scenario, method, row):
    problem = _problem(scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if "error" in row:
            with pytest.raises(EmsoptError) as exc_info:
                emsopt.solve(problem, method)
            assert type(exc_info.value).__name__ == row["error"]
            return
        r = emsopt.solve(problem, method)
    assert r.status == row["status"]
    assert r.objective_J == pytest.approx(row["objective_J"], rel=1e-9), (scenario, method)


def test_the_reference_covers_every_method_and_scenario():
    from emsopt.methods import method_names

    assert set(TABLE) == set(emsopt.bundled_scenarios(long=False))
    for rows in TABLE.values():
        assert set(rows) == set(method_names())
