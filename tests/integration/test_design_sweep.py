"""Sweeps: sampling, SQLite storage, SIGKILL/Ctrl-C resume, executors (serial, process pool, dask), export.

The sweeps use the full objectives (e1, e2 and e3 with a short step response on the reference
engine), so every row carries simulation statistics.
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from _content import assert_figure

from hydropin.design import DesignProblem, StepResponse, SweepPlan, planar_arm_space, sample, space_to_toml
from hydropin.design.sweep import dask_executor, export, load_dataframe, read_rows, run_sweep
from hydropin.errors import DesignError

STEP = StepResponse(duration=0.03, n_samples=61)
# columns that legitimately differ between runs (timings)
TIMING = {"sim_wall_time", "wall_time"}


@pytest.fixture(scope="module")
def problem(paper):
    return DesignProblem(paper, planar_arm_space(paper), weights="I", step=STEP)


def rows_without_timing(path):
    cols, rows = read_rows(path)
    keep = [i for i, c in enumerate(cols) if c not in TIMING]
    return [tuple(r[i] for i in keep) for r in rows]


# --------------------------------------------------------------------------- sampling
def test_samplers_are_deterministic_and_well_formed(problem, rng):
    space = problem.space
    grid = sample(space, "grid", points=[2, 3, 1, 2])
    assert grid.shape == (12, 4)
    np.testing.assert_allclose(np.unique(grid[:, 1]), [0.10, 0.175, 0.25])
    np.testing.assert_allclose(np.unique(grid[:, 2]), [0.225])
    lhs = sample(space, "lhs", n=17, seed=4)
    np.testing.assert_array_equal(lhs, sample(space, "lhs", n=17, seed=4))
    assert not np.array_equal(lhs, sample(space, "lhs", n=17, seed=5))
    # one sample per stratum in every variable
    strata = np.floor(space.to_unit(lhs) * 17).astype(int)
    for d in range(4):
        assert sorted(strata[:, d]) == list(range(17))
    rnd = sample(space, "random", n=50, seed=1)
    assert np.all((rnd >= space.lower) & (rnd <= space.upper))
    with pytest.raises(DesignError, match="unknown sampling method"):
        SweepPlan("simplex")
    # The low-discrepancy sequences (scipy.stats.qmc): deterministic per seed, inside the bounds, and
    # more even than uniform random points (scipy's centred L2 discrepancy of the unit-cube points).
    from scipy.stats import qmc

    rnd64 = space.to_unit(sample(space, "random", n=64, seed=3))
    for method in ("sobol", "halton"):
        pts = sample(space, method, n=64, seed=3)
        np.testing.assert_array_equal(pts, sample(space, method, n=64, seed=3))
        assert not np.array_equal(pts, sample(space, method, n=64, seed=4))
        assert np.all((pts >= space.lower) & (pts <= space.upper))
        assert qmc.discrepancy(space.to_unit(pts)) < 0.5 * qmc.discrepancy(rnd64), method
    assert SweepPlan("halton", n=10).samples(space).shape == (10, 4)
    with pytest.raises(DesignError, match="grid `points`"):
        sample(space, "grid", points=[2, 3])


# --------------------------------------------------------------------------- executors
def test_serial_process_pool_and_dask_give_identical_rows(problem, tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    plan = SweepPlan("lhs", n=8, seed=11)
    s = run_sweep(problem, plan, tmp_path / "serial.sqlite", workers=0, progress=False)
    assert (s.n_total, s.n_computed, s.n_ok) == (8, 8, 8)
    with ProcessPoolExecutor(max_workers=2) as ex:
        run_sweep(problem, plan, tmp_path / "pool.sqlite", executor=ex, chunk=1, progress=False)
    run_sweep(problem, plan, tmp_path / "default.sqlite", progress=False)  # default: a process pool
    with dask_executor(n_workers=2, temporary_directory=str(tmp_path / "dask")) as ex:
        run_sweep(problem, plan, tmp_path / "dask.sqlite", executor=ex, chunk=3, progress=False)
    ref = rows_without_timing(tmp_path / "serial.sqlite")
    assert [r[0] for r in ref] == list(range(8))
    for name in ("pool", "default", "dask"):
        assert rows_without_timing(tmp_path / f"{name}.sqlite") == ref, name
    df = load_dataframe(tmp_path / "serial.sqlite")
    assert list(df.index) == list(range(8)) and (df["status"] == "ok").all() and (df["steps"] > 0).all()
    np.testing.assert_allclose(df[["a1", "a2", "b1", "b2"]].to_numpy(), plan.samples(problem.space))


# --------------------------------------------------------------------------- resume
SCRIPT = """
import sys
import hydropin as hp
from hydropin.design import DesignProblem, StepResponse, SweepPlan, planar_arm_space, run_sweep
robot = hp.load_robot("paper_2dof")
problem = DesignProblem(robot, planar_arm_space(robot), weights="I",
                        step=StepResponse(duration=0.03, n_samples=61))
plan = SweepPlan("lhs", n=int(sys.argv[2]), seed=5)
if __name__ == "__main__":  # dask's LocalCluster spawns its workers: they import this file
    if sys.argv[3] == "dask":
        from hydropin.design.pool import dask_executor
        with dask_executor(n_workers=2, temporary_directory=sys.argv[4]) as ex:
            run_sweep(problem, plan, sys.argv[1], executor=ex, progress=False, commit_interval=0.0, chunk=1)
    else:
        run_sweep(problem, plan, sys.argv[1], workers=int(sys.argv[3]), progress=False, commit_interval=0.0,
                  chunk=1)
"""


def _count(path) -> int:
    try:
        con = sqlite3.connect(str(path), timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("workers", [0, 2, "dask"], ids=["serial", "pool", "dask"])
def test_sigkill_mid_sweep_then_resume_gives_exactly_the_uninterrupted_rows(problem, tmp_path, workers):
    if workers == "dask":
        pytest.importorskip("distributed")
    n = 24
    script = tmp_path / "sweep_script.py"
    script.write_text(textwrap.dedent(SCRIPT))
    db = tmp_path / "killed.sqlite"
    proc = subprocess.Popen([sys.executable, str(script), str(db), str(n), str(workers), str(tmp_path / "dask")],
                            start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        while _count(db) < 3 and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
        if workers == "dask":
            # SIGKILL the sweep process alone (no cleanup runs): its LocalCluster workers must end by themselves
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            deadline = time.time() + 20
            while _group_alive(proc.pid) and time.time() < deadline:
                time.sleep(0.1)
            assert not _group_alive(proc.pid), "dask workers outlived the SIGKILLed sweep"
        else:
            # SIGKILL the whole process group (the sweep and its pool workers): no cleanup runs
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    done_at_kill = _count(db)
    assert 3 <= done_at_kill < n, (f"kill did not land mid-run ({done_at_kill} rows); "
                                   f"stderr: {proc.stderr.read()[-500:]}")
    plan = SweepPlan("lhs", n=n, seed=5)
    s = run_sweep(problem, plan, db, workers=0, resume=True, progress=False)
    assert s.n_done_before == done_at_kill and s.n_computed == n - done_at_kill
    run_sweep(problem, plan, tmp_path / "whole.sqlite", workers=0, progress=False)
    killed, whole = rows_without_timing(db), rows_without_timing(tmp_path / "whole.sqlite")
    assert len(killed) == n and len({r[0] for r in killed}) == n
    assert killed == whole


_CALLS = {"n": 0}


def _interrupting(robot, traj):
    """A user objective that raises KeyboardInterrupt on its 4th call (a Ctrl-C mid-sweep)."""
    _CALLS["n"] += 1
    if _CALLS["n"] == 4:
        raise KeyboardInterrupt
    return float(traj.q[-1, 0])


def test_ctrl_c_keeps_finished_rows_and_resume_completes(paper, tmp_path):
    from hydropin.design import Objective

    obj = Objective("lift", _interrupting)
    prob = DesignProblem(paper, planar_arm_space(paper), ("e1", obj), step=STEP)
    prob.set_nominal_values({"e1": 21.1207, "lift": 1.0})
    plan = SweepPlan("random", n=6, seed=2)
    _CALLS["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        run_sweep(prob, plan, tmp_path / "c.sqlite", workers=0, chunk=1, commit_interval=10.0, progress=False)
    assert _count(tmp_path / "c.sqlite") == 3          # flushed on the way out although the interval was long
    s = run_sweep(prob, plan, tmp_path / "c.sqlite", workers=0, resume=True, progress=False)
    assert (s.n_done_before, s.n_computed) == (3, 3)
    assert [r[0] for r in read_rows(tmp_path / "c.sqlite")[1]] == list(range(6))


# --------------------------------------------------------------------------- guards
def test_databases_are_never_silently_overwritten(problem, tmp_path):
    db = tmp_path / "s.sqlite"
    plan = SweepPlan("random", n=2, seed=0)
    run_sweep(problem, plan, db, workers=0, progress=False)
    before = rows_without_timing(db)
    with pytest.raises(DesignError, match="already holds this sweep.*--resume"):
        run_sweep(problem, plan, db, workers=0, progress=False)
    with pytest.raises(DesignError, match="different sweep.*plan"):
        run_sweep(problem, SweepPlan("random", n=3, seed=0), db, workers=0, resume=True, progress=False)
    with pytest.raises(DesignError, match="different sweep.*representation"):
        run_sweep(problem.with_options(representation="casimir"), plan, db, workers=0, resume=True, progress=False)
    with pytest.raises(DesignError, match="different sweep.*weights"):
        run_sweep(problem.with_options(weights="II"), plan, db, workers=0, resume=True, progress=False)
    assert rows_without_timing(db) == before and len(before) == 2
    text = tmp_path / "notes.sqlite"
    text.write_text("my notes")
    with pytest.raises(DesignError, match="not an SQLite database"):
        run_sweep(problem, plan, text, workers=0, progress=False)
    assert text.read_text() == "my notes"
    foreign = tmp_path / "foreign.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE t (x)")
    con.commit()
    con.close()
    with pytest.raises(DesignError, match="not a hydropin sweep database"):
        run_sweep(problem, plan, foreign, workers=0, progress=False)


def test_export_and_objective_map(problem, tmp_path):
    from hydropin.design.plots import plot_objective_map

    db = tmp_path / "g.sqlite"
    run_sweep(problem.with_options(objectives=("e1", "e2"), weights=None), SweepPlan("grid", points=[3, 1, 3, 1]), db,
              workers=0, progress=False)
    csv = export(db, tmp_path / "g.csv")
    lines = csv.read_text().splitlines()
    assert lines[0].startswith("idx,a1,a2,b1,b2,status") and len(lines) == 10
    try:
        import pyarrow  # noqa: F401
        export(db, tmp_path / "g.parquet")
    except ImportError:
        with pytest.raises(DesignError, match="Parquet export needs pyarrow"):
            export(db, tmp_path / "g.parquet")
    with pytest.raises(DesignError, match="unknown export format"):
        export(db, tmp_path / "g.xlsx")
    fig = plot_objective_map(db, "a1", "b1", tmp_path / "map.png", z="e2")
    assert_figure(tmp_path / "map.png")
    fig.clf()


def test_cli_sweep_with_space_file(paper, tmp_path, capsys):
    from hydropin.apps.design_cli import add_sweep_arguments
    from hydropin.apps.design_cli import run_sweep as cli_sweep

    space_file = tmp_path / "space.toml"
    space_file.write_text(space_to_toml(planar_arm_space(paper), sweep={"method": "lhs", "n": 4, "seed": 1},
                                        objectives={"names": ["e1", "e2"], "engine": "reference"}))
    parser = add_sweep_arguments(argparse.ArgumentParser())
    db = tmp_path / "cli.sqlite"
    argv = ["paper_2dof", "--space", str(space_file), "--db", str(db), "--workers", "0", "--quiet",
            "--export", str(tmp_path / "cli.csv"), "--plot", "a1,b1"]
    assert cli_sweep(parser.parse_args(argv)) == 0
    assert "4/4 designs" in capsys.readouterr().out
    assert (tmp_path / "cli.csv").is_file() and db.with_suffix(".png").is_file()
    with pytest.raises(DesignError, match="--resume"):
        cli_sweep(parser.parse_args(argv))
    assert cli_sweep(parser.parse_args(argv + ["--resume"])) == 0
    with pytest.raises(DesignError, match="different sweep"):
        cli_sweep(parser.parse_args(argv + ["--resume", "--n", "5"]))


def test_resume_refuses_an_lhs_sweep_whose_samples_or_sampler_differ(problem, tmp_path):
    """LHS samples come from scipy.stats.qmc: a database drawn with other samples is never completed
    with new ones (another numpy/scipy, or the hand-written sampler of older versions)."""
    import json
    import sqlite3

    from hydropin.design import SweepPlan, run_sweep
    from hydropin.errors import DesignError

    plan = SweepPlan("lhs", n=3, seed=4)
    db = tmp_path / "lhs.sqlite"
    run_sweep(problem, plan, db, workers=0, progress=False)
    con = sqlite3.connect(db)
    with con:
        con.execute("UPDATE meta SET value = ? WHERE key = 'samples_sha256'", ("0" * 64,))
        con.execute("DELETE FROM results WHERE idx = 2")
    con.close()
    with pytest.raises(DesignError, match=r"designs were drawn differently"):
        run_sweep(problem, plan, db, workers=0, resume=True, progress=False)
    con = sqlite3.connect(db)
    spec = json.loads(con.execute("SELECT value FROM meta WHERE key = 'spec'").fetchone()[0])
    spec.pop("sampler", None)                          # as a database of the hand-written sampler
    with con:
        con.execute("UPDATE meta SET value = ? WHERE key = 'spec'", (json.dumps(spec),))
        con.execute("UPDATE meta SET value = 'old' WHERE key = 'sweep_id'")
    con.close()
    with pytest.raises(DesignError, match=r"holds a different sweep .*differences in: \['sampler'\]"):
        run_sweep(problem, plan, db, workers=0, resume=True, progress=False)


def test_cli_sweep_on_a_local_dask_cluster_gives_the_serial_rows(paper, tmp_path, capsys):
    pytest.importorskip("distributed")
    from hydropin.apps.design_cli import add_sweep_arguments
    from hydropin.apps.design_cli import run_sweep as cli_sweep

    space_file = tmp_path / "space.toml"
    space_file.write_text(space_to_toml(planar_arm_space(paper), sweep={"method": "lhs", "n": 6, "seed": 3},
                                        objectives={"names": ["e1", "e2"], "engine": "reference"}))
    parser = add_sweep_arguments(argparse.ArgumentParser())
    base = ["paper_2dof", "--space", str(space_file), "--quiet"]
    assert cli_sweep(parser.parse_args(base + ["--db", str(tmp_path / "serial.sqlite"), "--workers", "0"])) == 0
    assert cli_sweep(parser.parse_args(base + ["--db", str(tmp_path / "dask.sqlite"), "--scheduler", "local",
                                               "--workers", "2"])) == 0
    assert "6/6 designs" in capsys.readouterr().out
    assert rows_without_timing(tmp_path / "dask.sqlite") == rows_without_timing(tmp_path / "serial.sqlite")
