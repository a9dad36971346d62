"""Progress of long runs (emsopt.progress): drawn on a terminal, quiet elsewhere, one line per
run that ends with a newline; the methods' ``progress`` option ("auto", True, False)."""

import io

import pytest
from conftest import one_stage_problem, simple_powertrain

import emsopt
from emsopt.progress import Progress, resolve


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_auto_draws_only_on_a_terminal_and_bad_values_are_refused():
    assert resolve("auto", Terminal()) is True
    assert resolve("auto", io.StringIO()) is False
    assert resolve(True, io.StringIO()) is True and resolve(False, Terminal()) is False
    for bad in ("yes", 1, None):
        with pytest.raises(emsopt.InvalidParameterError, match="progress"):
            resolve(bad)


def test_a_bar_is_one_line_redrawn_sparingly_and_ended_once():
    out = Terminal()
    bar = Progress(1000, "dp pass 1", "auto", stream=out)
    for k in range(1, 1001):
        bar.update(k)
    text = out.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert text.count("\r") < 50  # redrawn at most every 0.2 s, not 1,000 times
    assert "dp pass 1" in text and "100.0 %" in text.splitlines()[-1].split("\r")[-1]
    bar.close()
    assert out.getvalue() == text  # closed once
    quiet = io.StringIO()
    Progress(10, "dp", "auto", stream=quiet).update(10)
    assert quiet.getvalue() == ""


def test_a_counter_shows_its_last_count_when_closed():
    out = Terminal()
    bar = Progress(None, "nlp", True, stream=out)
    for k in range(1, 30):
        bar.update(k, "iterations")
    bar.close()
    assert out.getvalue().split("\r")[-1].startswith("nlp: 29 iterations")


@pytest.fixture(scope="module")
def small():
    return one_stage_problem(simple_powertrain(), 20e3, dt=2.0, n=12, soc_sc=0.6)


@pytest.mark.parametrize("method", ["dp", "dp_receding", "mpc", "nlp"])
def test_the_long_methods_report_progress_when_asked_and_are_quiet_by_default(small, method, capfd):
    quiet = emsopt.solve(small, method)  # "auto": the test's stderr is not a terminal
    assert capfd.readouterr().err == ""
    loud = emsopt.solve(small, method, progress=True)
    err = capfd.readouterr().err
    assert err.endswith("\n") and method.split("_")[0] in err
    assert loud.objective_J == quiet.objective_J  # progress changes nothing else
    with pytest.raises(emsopt.InvalidParameterError, match=f"{method}: progress='yes'"):
        emsopt.solve(small, method, progress="yes")
