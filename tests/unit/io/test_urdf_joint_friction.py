"""save_urdf keeps the joint friction the robot has (issue 24, Low): what annotations or load_robot's
arguments changed is written into the URDF's <dynamics friction>, where Pinocchio reads it on reload,
and its regularisation velocity into <hydro:hydraulics>; joints whose friction is the file's keep their
text as it was."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

import hydropin as hp


def load(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # the friction notice at load
        return hp.load_robot(*args, **kwargs)


@pytest.mark.parametrize("friction, velocity", [({"joint1": 2.0, "joint2": 0.5}, 0.02), (1.5, None),
                                                ({"joint2": 3.0}, 0.5)])
def test_friction_given_at_load_survives_an_inline_write(tmp_path, friction, velocity):
    robot = load("paper_2dof", joint_friction=friction, joint_friction_velocity=velocity)
    back = load(robot.save_urdf(tmp_path / "f.urdf"))
    np.testing.assert_array_equal(np.asarray(back.model.friction), np.asarray(robot.model.friction))
    assert [e.velocity for e in back.elements] == [e.velocity for e in robot.elements]
    assert back.design_fingerprint() == robot.design_fingerprint()


def test_friction_dropped_at_load_stays_dropped(tmp_path):
    with_friction = load(load("paper_2dof", joint_friction={"joint1": 2.0}).save_urdf(tmp_path / "a.urdf"))
    assert np.asarray(with_friction.model.friction)[0] == 2.0
    dropped = load(with_friction.urdf_path, joint_friction=0.0)
    back = load(dropped.save_urdf(tmp_path / "b.urdf"))
    np.testing.assert_array_equal(np.asarray(back.model.friction), 0.0)
    assert not back.elements


def test_unchanged_friction_leaves_the_joints_text_alone(tmp_path):
    robot = load("paper_2dof")
    text = robot.save_urdf(tmp_path / "c.urdf").read_text(encoding="utf-8")
    assert "<dynamics" not in text and "joint_friction_velocity" not in text
