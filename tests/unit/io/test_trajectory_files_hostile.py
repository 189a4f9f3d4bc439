"""Trajectory files are checked from their headers before anything is decompressed (bombs, dtypes, widths,
design tables)."""


from __future__ import annotations

import json
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from _hostile import cli

import hydropin as hp
from hydropin import errors


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    robot = hp.load_robot("arm_1dof")
    tr = hp.simulate(robot, robot.rest_state(), 2e-3, hp.inputs.sine(1e-3, 300.0), method="RK4", dt=2e-4)
    path = tr.save(tmp_path_factory.mktemp("traj") / "run.npz")
    with np.load(path) as z:
        return path, {k: z[k] for k in z.files}


def _header_only_npz(path: Path, shapes: dict, meta: dict) -> None:
    """An npz whose members carry headers claiming ``shapes`` but only a few bytes of data: a bomb
    needs no more to make a naive loader allocate."""
    from numpy.lib import format as npy

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("meta.npy", "w") as fh:
            npy.write_array(fh, np.array(json.dumps(meta)))
        for name, shape in shapes.items():
            with zf.open(name + ".npy", "w") as fh:
                npy.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": shape})
                fh.write(bytes(64))


@pytest.mark.parametrize("n", [50_000_000, 3_000_000_000])
def test_a_decompression_bomb_is_refused_from_its_headers(saved, tmp_path, n):
    from hydropin.results.trajectory import ARRAYS

    _, arrays = saved
    meta = json.loads(str(arrays["meta"]))
    shapes = {k: (n,) + arrays[k].shape[1:] for k in ARRAYS}
    bomb = tmp_path / "bomb.npz"
    _header_only_npz(bomb, shapes, meta)
    assert bomb.stat().st_size < 100_000
    start = time.perf_counter()
    with pytest.raises(errors.TrajectoryFileError, match=r"bomb\.npz: its arrays would take [\d.e+]+ GB in memory "
                                                         rf"\({n} samples\), above the limit"):
        hp.Trajectory.load(bomb)
    assert time.perf_counter() - start < 2.0


def test_the_size_limit_applies_to_real_files_too(saved):
    path, arrays = saved
    with pytest.raises(errors.TrajectoryFileError, match=r"above the limit of 1e-06 GB"):
        hp.Trajectory.load(path, max_bytes=1_000)
    assert len(hp.Trajectory.load(path)) == arrays["t"].size


@pytest.mark.parametrize("name,array", [
    ("q", lambda a: a.astype(str)),
    ("p_cap", lambda a: a.astype(complex)),
    ("v", lambda a: a > 0),
    ("energy", lambda a: a.astype(np.int64)),
    ("states", lambda a: a.astype("datetime64[s]")),
])
def test_arrays_of_other_dtypes_are_refused(saved, tmp_path, name, array):
    _, arrays = saved
    arrays = dict(arrays)
    arrays[name] = array(arrays[name])
    np.savez(tmp_path / "typed.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=r"typed\.npz is not a readable hydropin \.npz \(array "
                                                         rf"`{name}` has dtype"):
        hp.Trajectory.load(tmp_path / "typed.npz")


@pytest.mark.parametrize("name,width", [("q", 3), ("p_cap", 2), ("states", 5), ("ee_position", 2)])
def test_arrays_whose_widths_disagree_with_the_metadata_are_refused(saved, tmp_path, name, width):
    _, arrays = saved
    arrays = dict(arrays)
    arrays[name] = np.zeros((arrays["t"].size, width))
    np.savez(tmp_path / "wide.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=r"wide\.npz: array widths "
                                                         rf"\{{.*'{name}'.*do not fit 1 cylinders and 1 joints"):
        hp.Trajectory.load(tmp_path / "wide.npz")


@pytest.mark.parametrize("edit,pattern", [
    (lambda d: d.update(joint_damping=[363.0, 1.0, 2.0]), r"design table `joint_damping` must be a list of 1 numbers "
                                                          r"\(one per joint\), got 3 entries"),
    (lambda d: d.update(joint_damping="363"), r"`joint_damping` must be a list of 1 numbers.*got str"),
    (lambda d: d.update(q_nominal=[True]), r"`q_nominal` must be a list of 1 numbers"),
    (lambda d: d["cylinders"].append({"name": "ghost"}), r"`cylinders` must be rows naming the cylinders \['cyl1'\]"),
    (lambda d: d.update(fluid={"pressure": 1.0}), r"design table `fluid` must map"),
    (lambda d: d.update(pump=1), r"design table: unknown entries \['pump'\]"),
])
def test_a_malformed_design_table_is_refused_at_load(saved, tmp_path, edit, pattern):
    _, arrays = saved
    arrays = dict(arrays)
    meta = json.loads(str(arrays["meta"]))
    edit(meta["design"])
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "design.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=pattern):
        hp.Trajectory.load(tmp_path / "design.npz")


@pytest.mark.parametrize("name,where", [("p_cap", "all"), ("states", "one"), ("q", "one")])
def test_non_finite_states_in_a_file_are_refused(saved, tmp_path, name, where):
    _, arrays = saved
    arrays = dict(arrays)
    a = arrays[name].copy()
    if where == "all":
        a[:] = np.nan
    else:
        a[-1, 0] = np.inf
    arrays[name] = a
    np.savez(tmp_path / "nan.npz", **arrays)
    with pytest.raises(errors.TrajectoryFileError, match=rf"nan\.npz: `{name}` is not finite at \d+ of \d+ samples"):
        hp.Trajectory.load(tmp_path / "nan.npz")
    if name == "p_cap":  # the replay CLI says so in one line
        cli(tmp_path, "replay", tmp_path / "nan.npz", "--html", tmp_path / "r.html", pattern=r"`p_cap` is not finite")


def test_an_impossible_design_table_is_a_trajectory_error_when_rebuilt(saved):
    from hydropin.results.trajectory import robot_for_trajectory

    path, _ = saved
    tr = hp.Trajectory.load(path)
    robot = hp.load_robot("arm_1dof")
    tr.design = dict(tr.design, fluid=dict(tr.design["fluid"], supply_pressure=1.5e9))
    tr.design_fingerprint = "changed"
    with pytest.raises(errors.TrajectoryFileError, match=r"describes an impossible robot: "
                                                         r".*`supply_pressure` = 1\.5e\+09 Pa"):
        robot_for_trajectory(robot, tr)
    tr.design = dict(tr.design, joint_damping=[1.0, 2.0])
    with pytest.raises(errors.TrajectoryFileError, match=r"`joint_damping` must be a list of 1 numbers"):
        robot_for_trajectory(robot, tr)
