"""docs/tutorial.md runs as written: its files are written, its commands and scripts run in an empty
folder, in order, and what they print matches the outputs shown (``...`` stands for any text).

Block kinds (the fenced code blocks' info strings):
- ``<lang> file=NAME``: written to NAME;
- ``bash`` (``bash exit=N``): each line run through the shell, with the exit code N (default 0);
- ``python``: run as a script with this interpreter;
- ``text`` right after a ``bash`` or ``python`` block: its expected output (stdout and stderr together).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from _content import assert_figure, assert_replay
from conftest import HAVE_ERD

TUTORIAL = Path(__file__).resolve().parents[2] / "docs" / "tutorial.md"
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```\s*$", re.S | re.M)


def blocks(text: str) -> list[tuple[str, dict, str]]:
    """(kind, options, body) for every fenced block, in order."""
    out = []
    for m in FENCE.finditer(text):
        words = m.group(1).split()
        kind = words[0] if words else ""
        opts = dict(w.split("=", 1) for w in words[1:] if "=" in w)
        out.append((kind, opts, m.group(2)))
    return out


def steps(text: str) -> list[dict]:
    """Files to write and runnable blocks paired with their expected output."""
    out: list[dict] = []
    for kind, opts, body in blocks(text):
        if "file" in opts:
            out.append({"file": opts["file"], "body": body})
        elif kind in ("bash", "python"):
            out.append({"run": kind, "body": body, "exit": int(opts.get("exit", 0)), "expect": None})
        elif kind == "text" and out and out[-1].get("run") and out[-1]["expect"] is None:
            out[-1]["expect"] = body
    return out


def matches(expected: str, actual: str) -> bool:
    """Line by line; ``...`` in an expected line matches any text."""
    exp = [ln.rstrip() for ln in expected.strip("\n").splitlines()]
    act = [ln.rstrip() for ln in actual.strip("\n").splitlines()]
    if len(exp) != len(act):
        return False
    return all(re.fullmatch(".*".join(map(re.escape, e.split("..."))), a) for e, a in zip(exp, act))


def test_the_tutorial_has_what_it_promises():
    st = steps(TUTORIAL.read_text(encoding="utf-8"))
    files = {s["file"] for s in st if "file" in s}
    assert {"arm3.urdf", "arm3.hydro.toml", "space.toml"} <= files
    commands = " ".join(s["body"] for s in st if s.get("run") == "bash")
    for cmd in ("hydropin simulate", "--plot", "hydropin replay", "--html", "hydropin sweep"):
        assert cmd in commands
    assert all(s["expect"] is not None for s in st if s.get("run")), "every command shows its output"


def test_matcher_can_fail():
    assert matches("a ... c", "a bbb c") and not matches("a ... c", "a bbb d") and not matches("a", "a\nb")


def test_tutorial_runs_as_written(tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg", "HYDROPIN_CACHE_DIR": str(tmp_path / "cache"),
           # the `hydropin` of this interpreter's environment first
           "PATH": os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")}
    work = tmp_path / "work"
    work.mkdir()
    for k, step in enumerate(steps(TUTORIAL.read_text(encoding="utf-8"))):
        if not HAVE_ERD and "panda" in step["body"]:
            continue  # the example-robot-data section needs the `robots` extra
        if "file" in step:
            (work / step["file"]).write_text(step["body"], encoding="utf-8")
            continue
        if step["run"] == "python":
            script = work / f"_block{k}.py"
            script.write_text(step["body"], encoding="utf-8")
            cmd, shell = [sys.executable, str(script)], False
        else:
            cmd, shell = step["body"], True
        res = subprocess.run(cmd, shell=shell, cwd=work, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, timeout=300)
        where = f"tutorial block {k}:\n{step['body']}\n--- printed:\n{res.stdout}"
        assert res.returncode == step["exit"], where
        assert "Traceback" not in res.stdout, where
        if step["expect"] is not None:
            assert matches(step["expect"], res.stdout), f"{where}--- expected:\n{step['expect']}"
    assert_figure(work / "run.png")
    assert_replay(work / "run.html", "arm3")
    assert (work / "sweep.csv").is_file()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
