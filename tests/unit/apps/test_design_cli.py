"""`hydropin optimize` / `hydropin sweep` error paths: one line `hydropin: error: ...`, exit 1, before any work.

(Exit 2 is for usage errors that argparse sees; these are run failures, exit 1, since the CLI split them.)"""

from __future__ import annotations

import argparse
import inspect

import pytest

import hydropin as hp
from hydropin.apps import cli
from hydropin.design import planar_arm_space, space_to_toml
from hydropin.design.sweep import SweepDatabase, dask_executor
from hydropin.errors import DesignError

UNWRITABLE = "/proc/hydropin-test"  # /proc refuses new files even for root


def _run(argv, capsys):
    """hydropin's real entry point in this process; returns (exit code, stderr lines)."""
    code = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def _one_error_line(code, err, *needles):
    assert code == 1, err
    assert len(err) == 1 and err[0].startswith("hydropin: error: "), err  # no traceback
    for n in needles:
        assert n in err[0], err


@pytest.fixture()
def space_file(paper, tmp_path):
    f = tmp_path / "space.toml"
    f.write_text(space_to_toml(planar_arm_space(paper), sweep={"method": "lhs", "n": 2, "seed": 1},
                               objectives={"names": ["e1"], "engine": "reference"}))
    return f


def test_optimize_unwritable_out_fails_before_the_run(capsys, monkeypatch):
    import hydropin.design.optimize as opt

    def boom(*a, **k):  # the optimisation must not start
        raise AssertionError("optimiser ran before --out was checked")

    monkeypatch.setattr(opt, "pso", boom)
    code, err = _run(["optimize", "paper_2dof", "--out", f"{UNWRITABLE}/zz", "--engine", "reference"], capsys)
    _one_error_line(code, err, "--out", "/proc/hydropin-test/zz")


def test_optimize_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    code, err = _run(["optimize", "paper_2dof", "--out", str(f), "--engine", "reference"], capsys)
    _one_error_line(code, err, "not a folder")


@pytest.mark.parametrize("option,value", [("--iterations", "0"), ("--particles", "0"), ("--iterations", "-3"),
                                          ("--workers", "-1"), ("--iterations", "two")])
def test_optimize_counts_are_validated_by_argparse(option, value, capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main(["optimize", "paper_2dof", option, value])
    assert ex.value.code == 2
    assert f"argument {option}" in capsys.readouterr().err


def test_workers_zero_is_allowed_but_iterations_zero_is_not():
    from hydropin.apps.design_cli import add_optimize_arguments, add_sweep_arguments

    p = add_optimize_arguments(argparse.ArgumentParser())
    assert p.parse_args(["paper_2dof", "--workers", "0"]).workers == 0
    s = add_sweep_arguments(argparse.ArgumentParser())
    assert s.parse_args(["r", "--space", "x", "--workers", "0"]).workers == 0
    with pytest.raises(SystemExit):
        s.parse_args(["r", "--space", "x", "--n", "0"])


def test_sweep_unwritable_db(space_file, capsys):
    code, err = _run(["sweep", "paper_2dof", "--space", str(space_file), "--db", f"{UNWRITABLE}/x.sqlite",
                      "--workers", "0", "--quiet"], capsys)
    _one_error_line(code, err, "--db", "/proc/hydropin-test/x.sqlite")


def test_sweep_database_wraps_sqlite_errors(tmp_path):
    with pytest.raises(DesignError, match=r"/proc/x\.sqlite.*unable to open"):
        SweepDatabase("/proc/x.sqlite")
    # a folder where the file should be: sqlite3 itself fails, the error names the file
    with pytest.raises(DesignError, match="sweep database"):
        SweepDatabase(tmp_path)


def test_sweep_unknown_export_rejected_before_the_sweep(space_file, tmp_path, capsys):
    db = tmp_path / "r.sqlite"
    code, err = _run(["sweep", "paper_2dof", "--space", str(space_file), "--db", str(db), "--workers", "0",
                      "--quiet", "--export", str(tmp_path / "t.xlsx")], capsys)
    _one_error_line(code, err, "--export", "t.xlsx", ".csv")
    assert not db.exists()  # nothing was computed or stored
    code, err = _run(["sweep", "paper_2dof", "--space", str(space_file), "--db", str(db), "--workers", "0",
                      "--quiet", "--export", f"{UNWRITABLE}/t.csv"], capsys)
    _one_error_line(code, err, "--export", "/proc/hydropin-test")
    code, err = _run(["sweep", "paper_2dof", "--space", str(space_file), "--db", str(db), "--workers", "0",
                      "--quiet", "--plot", "a1"], capsys)
    _one_error_line(code, err, "--plot")
    assert not db.exists()


def test_unreachable_scheduler_is_a_quick_design_error():
    pytest.importorskip("distributed")
    default = inspect.signature(dask_executor).parameters["connect_timeout"].default
    assert 1.0 <= default <= 10.0  # not distributed's 30 s
    with pytest.raises(DesignError, match=r"--scheduler tcp://127\.0\.0\.1:1.*cannot connect"):
        with dask_executor("tcp://127.0.0.1:1", connect_timeout=1.0):
            pass


def test_sweep_scheduler_and_workers_are_checked_before_the_sweep(space_file, tmp_path, capsys, monkeypatch):
    db = tmp_path / "r.sqlite"
    base = ["sweep", "paper_2dof", "--space", str(space_file), "--db", str(db), "--quiet"]
    code, err = _run(base + ["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], capsys)
    _one_error_line(code, err, "--workers 2 with --scheduler = tcp://127.0.0.1:1", "drop --workers")
    code, err = _run(base + ["--scheduler", "local", "--workers", "0"], capsys)
    _one_error_line(code, err, "--workers 0 with --scheduler = local", "at least one worker")
    monkeypatch.setenv("HYDROPIN_SCHEDULER", "tcp://127.0.0.1:1")  # used when --scheduler is not given
    code, err = _run(base + ["--workers", "2"], capsys)
    _one_error_line(code, err, "$HYDROPIN_SCHEDULER = tcp://127.0.0.1:1", "unset $HYDROPIN_SCHEDULER")
    assert not db.exists()


def test_design_cli_has_no_own_error_handler():
    """hydropin.apps.cli_support.run_main is the one place that turns errors into lines and exit codes."""
    import inspect
    import subprocess
    import sys

    import hydropin.apps.cli as cli
    import hydropin.apps.design_cli as dcli

    for module in (dcli, cli):
        src = inspect.getsource(module)
        assert 'print(f"hydropin: error' not in src and "run_main(" in src
    res = subprocess.run([sys.executable, "-m", "hydropin.apps.design_cli", "sweep", "paper_2dof", "--n", "-3"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr and "--n" in res.stderr, res.stderr


# --------------------------------------------------------------------------- one design-space format
def test_optimize_reads_the_tables_sweep_reads(paper, tmp_path, capsys):
    import json

    import numpy as np

    from hydropin.apps.design_cli import _optimize_problem, add_optimize_arguments
    from hydropin.design.sweep_file import sweep_from_file

    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(planar_arm_space(paper), objectives={"names": ["e1", "e3"], "weights": [0.3, 0.7],
                                                                        "engine": "compiled"},
                                  step={"amplitude": 5e-4, "duration": 0.05, "n_samples": 51}))
    parse = add_optimize_arguments(argparse.ArgumentParser()).parse_args
    problem = _optimize_problem(paper, parse(["paper_2dof", "--space", str(path)]))
    swept, _ = sweep_from_file(path, paper)
    assert problem.names == swept.names == ["e1", "e3"] and problem.weights == swept.weights
    assert problem.step == swept.step and problem.step.amplitude == 5e-4 and problem.engine == "compiled"
    x = planar_arm_space(paper).nominal(paper) + np.array([0.01, -0.01, 0.02, 0.0])
    a, b = problem.evaluate(x), swept.evaluate(x)
    assert a.values == b.values and a.score == b.score     # the same value for the same design and tables
    # the command line over the file
    flags = _optimize_problem(paper, parse(["paper_2dof", "--space", str(path), "--step-amplitude", "2e-4",
                                            "--objectives", "e1,e2,e3", "--engine", "reference"]))
    assert flags.step.amplitude == 2e-4 and flags.step.duration == 0.05 and flags.names == ["e1", "e2", "e3"]
    assert flags.weights == {"e1": 0.4, "e2": 0.2, "e3": 0.4} and flags.engine == "reference"   # Case I
    code, err = _run(["optimize", "paper_2dof", "--step-amplitude", "2.0"], capsys)
    _one_error_line(code, err, "amplitude", "1 m")
    # the flags replace objectives before any is checked against the robot: arm_1dof has no e2
    arm = _optimize_problem(hp.load_robot("arm_1dof"), parse(["arm_1dof", "--objectives", "e1,e3"]))
    assert arm.names == ["e1", "e3"]
    out = tmp_path / "opt"
    code = cli.main(["optimize", "paper_2dof", "--space", str(path), "--iterations", "1", "--particles", "2",
                     "--no-plots", "--out", str(out), "--quiet"])
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    assert result["step"]["amplitude"] == 5e-4 and result["weights"] == {"e1": 0.3, "e3": 0.7}


def test_objectives_refuse_a_robot_before_any_simulation(excavator, monkeypatch):
    import hydropin.design.problem as problem_module
    from hydropin.design import DesignProblem
    from hydropin.design.space import DesignSpace, DesignVariable

    def no_simulation(*a, **k):
        raise AssertionError("a step response was simulated before the objectives were checked")

    monkeypatch.setattr(problem_module, "default_simulator", no_simulation)
    space = DesignSpace((DesignVariable("area", 5e-4, 2e-3, field="cap_area", cylinder=excavator.cylinder_names[0]),))
    with pytest.raises(DesignError) as info:
        DesignProblem(excavator, space, ("e1", "e2", "tracking"), engine="compiled")
    msg = str(info.value)
    # e1 and e2 hold for the 3-cylinder excavator (e2 as a sampled area); a task objective needs a controller
    assert "['tracking']" in msg and "no controller" in msg and "['e1', 'e2', 'e3', " in msg
