"""hydropin.io.trajectory_file on plain arrays and metadata dicts (no Trajectory, no Robot)."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from hydropin.errors import TrajectoryFileError
from hydropin.io import trajectory_file as tf

N, NQ, M = 6, 2, 2


def _arrays(rng) -> dict:
    widths = {"t": (), "q": (NQ,), "v": (NQ,), "tau": (NQ,), "ee_position": (3,), "ee_force": (3,),
              "external_force": (3,), "states": (2 * NQ + 2 * M,)}
    out = {}
    for name in tf.ARRAYS:
        shape = (N, *widths.get(name, () if name in ("energy", *tf.POWER_TERMS.values()) else (M,)))
        out[name] = rng.standard_normal(shape)
    out["t"] = np.linspace(0.0, 0.5, N)
    return out


def _meta(**extra) -> dict:
    return {"robot_name": "arm", "representation": "pressure", "cylinder_names": ["c1", "c2"],
            "joint_names": ["j1", "j2"], "robot_fingerprint": "f" * 16, "design_fingerprint": "d" * 16,
            "design": {"fluid": {"supply_pressure": 2e7}, "joint_damping": [1.0, np.float64(2.0)]},
            "stats": {"steps": np.int64(3), "atol": np.array([1e-6, 1e-6])}, "robot_source": {}, **extra}


def test_round_trip_of_plain_arrays(rng, tmp_path):
    arrays = _arrays(rng)
    path = tf.write(tmp_path / "sub" / "run", arrays, _meta())
    assert path == tmp_path / "sub" / "run.npz" and os.listdir(path.parent) == ["run.npz"]
    back, meta = tf.read(path)
    for name, a in arrays.items():
        assert np.array_equal(back[name], a) and back[name].dtype == np.float64, name
    # the circuit arrays a file lacks, as such runs had them
    assert np.array_equal(back["spool"], arrays["u"]) and np.all(back["p_supply"] == 2e7)
    assert not back["leak_internal"].any() and back["relief_flow"].shape == (N,) and "target" not in back
    assert meta["stats"] == {"steps": 3, "atol": [1e-6, 1e-6]} and meta["design"]["joint_damping"] == [1.0, 2.0]
    assert meta["element_states"] == 0 and meta["robot_source"] == {}
    assert set(meta) == set(tf.META_DEFAULTS)
    with zipfile.ZipFile(path) as zf:
        assert zf.namelist()[0] == "meta.npy"
        assert json.loads(str(np.load(path)["meta"]))["format"] == tf.FORMAT


def test_source_paths_also_relative_to_the_file(tmp_path):
    urdf = tmp_path / "robots" / "arm.urdf"
    src = tf.source_for_file({"robot": str(urdf), "annotations": None, "floating_base": True, "x": 1.0},
                             tmp_path / "out" / "t.npz")
    assert src == {"robot": str(urdf), "annotations": None, "floating_base": True,
                   "robot_relative": os.path.join("..", "robots", "arm.urdf")}
    assert tf.source_from_meta({"robot": "arm", "n": 3}) == {"robot": "arm"} and tf.source_from_meta([1]) == {}


@pytest.mark.parametrize("change, message", [
    (lambda a: a.update(q=a["q"].astype(np.int64)), "dtype int64"),
    (lambda a: a.update(p_cap=a["p_cap"][:, :1]), "array widths"),
    (lambda a: a.update(x=a["x"][:-1]), "do not share the time axis"),
    (lambda a: a.update(t=a["t"][::-1].copy()), "strictly increasing"),
    (lambda a: a["states"].__setitem__((2, 0), np.nan), "`states` is not finite at 1 of 6 samples"),
])
def test_bad_arrays_are_refused(rng, tmp_path, change, message):
    arrays = _arrays(rng)
    change(arrays)
    path = tf.write(tmp_path / "bad.npz", arrays, _meta())
    with pytest.raises(TrajectoryFileError, match=message):
        tf.read(path)


def test_size_limit_and_meta_checks(rng, tmp_path):
    path = tf.write(tmp_path / "a.npz", _arrays(rng), _meta())
    with pytest.raises(TrajectoryFileError, match="above the limit"):
        tf.read(path, max_bytes=100)
    bad = tf.write(tmp_path / "b.npz", _arrays(rng), _meta(design={"cylinders": [{"name": "c9"}]}))
    with pytest.raises(TrajectoryFileError, match="rows naming the cylinders"):
        tf.read(bad)
    with pytest.raises(TrajectoryFileError, match="does not exist"):
        tf.read(tmp_path / "missing.npz")


def test_design_table_structure():
    tf.check_design_table({"joint_damping": [1.0, 2.0], "q_nominal": [0.0, 0.0, 1.0]}, 2, [], nq=3)
    with pytest.raises(TrajectoryFileError, match="list of 2 numbers"):
        tf.check_design_table({"joint_damping": [1.0, True]}, 2, [])
    with pytest.raises(TrajectoryFileError, match="`fluid` must map"):
        tf.check_design_table({"fluid": {"viscosity": 1.0}}, 2, [])
    with pytest.raises(TrajectoryFileError, match="unknown fields"):
        tf.check_design_table({"cylinders": [{"name": "c1", "colour": 1}]}, 2, ["c1"])
