"""Every script in examples/ runs to completion (the examples are part of the documentation)."""

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.py"))


def test_there_are_examples():
    assert len(EXAMPLES) >= 4


#: Examples that run a whole robot task for minutes: marked slow (CI runs them too).
SLOW_EXAMPLES = {"09_hyq_squat.py", "11_panda_pick_place_study.py"}


@pytest.mark.parametrize("script", [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW_EXAMPLES else p
                                    for p in EXAMPLES], ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    # Run from a scratch folder: outputs land there, and the installed hydropin is the one imported.
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "HYDROPIN_QUICK": "1", "MPLBACKEND": "Agg"})
    assert res.returncode == 0, f"{script.name} failed:\n{res.stdout[-2000:]}\n{res.stderr[-4000:]}"
