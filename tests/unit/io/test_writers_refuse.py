"""Writers never destroy what is at their target: a device, FIFO or socket is refused (an atomic write renames
a new file over its path), so is a path that is one of the inputs (the URDF a sidecar names, the trajectory a
replay reads), and so are names the file system cannot take. No test here writes towards /dev/null itself:
its refusal is checked on the pure check, and saves run into a FIFO or a symlink in a temporary folder."""

from __future__ import annotations

import os
import shutil
import socket
import stat
from pathlib import Path

import numpy as np
import pytest
from _hostile import cli

import hydropin as hp
from hydropin.errors import HydropinError, OutputError
from hydropin.io.paths import check_target, write_text_atomic


@pytest.fixture(scope="module")
def robot():
    return hp.load_robot("arm_1dof")


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.hydro.toml"
    os.mkfifo(path)
    return path


def _is_fifo(path: Path) -> bool:
    return stat.S_ISFIFO(os.lstat(path).st_mode)


def _writers(robot, tmp_path):
    traj = hp.simulate(robot, robot.rest_state(), 0.005, engine="reference")
    return {
        "save_sidecar": lambda p: robot.save_sidecar(p),
        "save_urdf": lambda p: robot.save_urdf(p),
        "Trajectory.save": lambda p: traj.save(p),
        "write_text_atomic": lambda p: write_text_atomic(p, "x"),
    }


def test_a_fifo_is_refused_by_every_writer(robot, tmp_path, fifo):
    for name, write in _writers(robot, tmp_path).items():
        target = fifo if name != "Trajectory.save" else fifo.with_name("pipe.npz")
        if not target.exists():
            os.mkfifo(target)
        with pytest.raises(OutputError, match="FIFO"):
            write(target)
        assert _is_fifo(target), name        # still the FIFO, not replaced by a file


def test_devices_and_sockets_are_refused(robot, tmp_path):
    # the pure check only, on the real device: nothing is written towards /dev/null
    for device in ("/dev/null", "/dev/zero"):
        if os.path.exists(device):
            with pytest.raises(OutputError, match="a device"):
                check_target(device, "sidecar")
    # a save through a symlink to the device: were the check missing, the rename would replace the link only
    link = tmp_path / "null.hydro.toml"
    link.symlink_to("/dev/null")
    with pytest.raises(OutputError, match="a device"):
        robot.save_sidecar(link)
    assert link.is_symlink() and os.readlink(link) == "/dev/null"
    sock_path = tmp_path / "s.toml"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(sock_path))
        with pytest.raises(OutputError, match="a socket"):
            robot.save_sidecar(sock_path)
    assert stat.S_ISSOCK(os.lstat(sock_path).st_mode)


def test_a_writer_never_replaces_its_input(robot, tmp_path):
    """save_sidecar / save_urdf onto the robot's own URDF (also through another spelling and a hard link)."""
    urdf = tmp_path / "arm.urdf"
    shutil.copy(robot.urdf_path, urdf)
    mine = hp.load_robot(str(urdf))
    before = urdf.read_bytes()
    (tmp_path / "sub").mkdir()
    os.link(urdf, tmp_path / "hard.urdf")
    for target in (urdf, tmp_path / "sub" / ".." / "arm.urdf", tmp_path / "hard.urdf"):
        for write in (mine.save_sidecar, mine.save_urdf):
            with pytest.raises(OutputError, match="one of the files it is made from"):
                write(target)
    assert urdf.read_bytes() == before
    # another path is written, and loads back
    out = mine.save_sidecar(tmp_path / "arm.hydro.toml")
    assert hp.load_robot(str(out)).design_fingerprint() == mine.design_fingerprint()


@pytest.mark.parametrize("path, match", [("a\x00b.toml", "NUL"), ("x" * 300 + ".toml", "characters"),
                                         ("", "not a usable"), (5, "str or a pathlib.Path"),
                                         (b"bytes.toml", "str or a pathlib.Path")])
def test_unusable_names_are_refused_by_name(robot, tmp_path, path, match):
    if isinstance(path, str) and path:
        path = str(tmp_path / path) if "\x00" not in path else path
    with pytest.raises(OutputError, match=match):
        robot.save_sidecar(path)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("urdf", [5, 1.5, b"x.urdf", "a\x00b.urdf", ["x.urdf"]])
def test_save_sidecar_urdf_argument_checked(robot, tmp_path, urdf):
    with pytest.raises(HydropinError, match="urdf"):
        robot.save_sidecar(tmp_path / "x.hydro.toml", urdf=urdf)
    assert not (tmp_path / "x.hydro.toml").exists()


def test_replay_refuses_to_write_over_its_trajectory(robot, tmp_path):
    traj = hp.simulate(robot, robot.rest_state(), 0.005, engine="reference")
    run = traj.save(tmp_path / "run.npz")
    before = run.read_bytes()
    cli(tmp_path, "replay", run, "--html", run, pattern="one of the files it is made from")
    cli(tmp_path, "replay", "run.npz", "--html", tmp_path / "." / "run.npz", pattern="one of the files it is made")
    assert run.read_bytes() == before and np.load(run, allow_pickle=False)["meta"].size == 1
    os.mkfifo(tmp_path / "out.html")
    cli(tmp_path, "replay", run, "--html", tmp_path / "out.html", pattern="FIFO", timeout=60)
    assert _is_fifo(tmp_path / "out.html")
