"""Every script in examples/ runs."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    arg = str(tmp_path / ("out.png" if script.name == "quickstart.py" else "out"))
    r = subprocess.run([sys.executable, str(script), arg], capture_output=True, text=True, env=env,
                       cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "battery_only" in r.stdout
