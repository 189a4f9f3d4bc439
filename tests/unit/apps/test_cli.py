"""The command line: listing, a simulation with its files, and the main job `hydropin paper`."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
from _content import assert_figure

import hydropin as hp

EXE = shutil.which("hydropin")


def run(*args, cwd):
    cmd = [EXE, *args] if EXE else [sys.executable, "-m", "hydropin", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=900)


def test_robots_lists_every_bundled_robot(tmp_path):
    res = run("robots", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    for name in hp.bundled_robots():
        assert name in res.stdout


def test_robots_lists_a_robot_that_does_not_load_as_unavailable(tmp_path, monkeypatch, capsys):
    """An example-robot-data robot whose data is missing is listed as unavailable (was a NameError)."""
    from hydropin.apps.cli import main
    from hydropin.io.locate import ERD_ENV

    monkeypatch.setenv(ERD_ENV, str(tmp_path))   # no example-robot-data/ in there
    assert main(["robots"]) == 0
    assert "unavailable: $" + ERD_ENV in capsys.readouterr().out


def test_simulate_writes_a_loadable_trajectory_and_plot(tmp_path):
    res = run("simulate", "paper_2dof", "--input", "sine:0.001,300", "--duration", "0.02", "--representation",
              "casimir", "--out", "run.npz", "--plot", "run.png", "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    traj = hp.Trajectory.load(tmp_path / "run.npz")
    assert traj.representation == "casimir" and traj.t[-1] == pytest.approx(0.02)
    assert np.ptp(traj.u[:, 0]) == pytest.approx(2e-3, rel=1e-2)   # the sine reached ±1 mm
    assert_figure(tmp_path / "run.png")


def test_simulate_reads_a_csv_input(tmp_path):
    (tmp_path / "u.csv").write_text("t,u1,u2\n0,0,0\n0.01,0.001,-0.001\n0.02,0.001,-0.001\n")
    res = run("simulate", "paper_2dof", "--input", "u.csv", "--duration", "0.02", "--out", "r.npz", "--quiet",
              cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    traj = hp.Trajectory.load(tmp_path / "r.npz")
    assert traj.u[-1] == pytest.approx([1e-3, -1e-3])


def test_paper_quick_writes_the_report(tmp_path):
    res = run("paper", "--quick", "--out", "paper", "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-3000:]
    report = (tmp_path / "paper" / "report.md").read_text()
    for heading in ("Fig. 3", "Table II", "Table III", "Design optimisation", "Replays"):
        assert heading in report
    for key in ("fig3", "table2", "table3"):
        assert (tmp_path / "paper" / f"{key}.png").is_file()
        for rep in ("pressure", "casimir", "reduced"):
            hp.Trajectory.load(tmp_path / "paper" / f"{key}_{rep}.npz")
    assert list((tmp_path / "paper").glob("replay_*.html"))
