"""Issue 24 A.3 / A.5 / D.17: joint friction at load, annotations as a dict, `hydropin info`, URDF validation."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from test_names_at_the_door import SHARED_URDF

import hydropin as hp
from hydropin import errors
from hydropin.apps.cli import main
from hydropin.physics.plant.environment import DEFAULT_FRICTION_VELOCITY, JointFriction, default_loads

FRICTION_URDF = SHARED_URDF.replace('<axis xyz="0 -1 0"/>', '<axis xyz="0 -1 0"/><dynamics friction="3.0"/>')


@pytest.fixture
def rough(tmp_path):
    path = tmp_path / "rough.urdf"
    path.write_text(FRICTION_URDF, encoding="utf-8")
    return path


def _friction_torque(robot, v):
    """The joint-friction torque (nv,) the robot's default loads apply at velocity v, from the element's numbers."""
    loads = [e for e in default_loads(robot, robot.elements) + list(robot.elements) if isinstance(e, JointFriction)]
    if not loads:
        return np.zeros(robot.nv)
    p = loads[0].numbers(robot)
    return -p[:-1] * np.tanh(v / p[-1])


def test_urdf_friction_is_said_at_load_with_its_values(rough, caplog):
    with caplog.at_level(logging.INFO, logger="hydropin"):
        robot = hp.load_robot(rough)
    lines = [r.getMessage() for r in caplog.records if "Coulomb friction" in r.getMessage()]
    assert len(lines) == 1 and "arm 3" in lines[0] and f"v_f = {DEFAULT_FRICTION_VELOCITY:g}" in lines[0]
    assert "joint_friction = 0" in lines[0]
    # the default regularisation: the torque at v_f is tanh(1) of the full friction
    np.testing.assert_allclose(_friction_torque(robot, np.array([DEFAULT_FRICTION_VELOCITY])), [-3.0 * np.tanh(1.0)])


@pytest.mark.parametrize("how, want", [
    ({"joint_friction": 0}, 0.0),
    ({"joint_friction": 0.5}, 0.5),
    ({"joint_friction": {"arm": 1.25}}, 1.25),
])
def test_friction_softened_or_dropped_by_argument(rough, how, want, caplog):
    with caplog.at_level(logging.INFO, logger="hydropin"):
        robot = hp.load_robot(rough, **how)
    assert float(robot.model.friction[0]) == want
    assert (not any("Coulomb friction" in r.getMessage() for r in caplog.records)) == (want == 0.0)
    v = np.array([0.3])
    np.testing.assert_allclose(_friction_torque(robot, v), -want * np.tanh(v / DEFAULT_FRICTION_VELOCITY))


def test_friction_in_the_annotations_and_its_velocity(rough, tmp_path):
    text = FRICTION_URDF.replace('joint_damping="100"', 'joint_damping="100" joint_friction="0.2" '
                                 'joint_friction_velocity="0.1"')
    path = tmp_path / "soft.urdf"
    path.write_text(text, encoding="utf-8")
    robot = hp.load_robot(path)
    assert float(robot.model.friction[0]) == 0.2
    v = np.array([0.05])
    np.testing.assert_allclose(_friction_torque(robot, v), -0.2 * np.tanh(v / 0.1))
    # the argument wins over the annotation; the velocity too
    again = hp.load_robot(path, joint_friction=1.0, joint_friction_velocity=0.02)
    np.testing.assert_allclose(_friction_torque(again, v), -1.0 * np.tanh(v / 0.02))
    # written back and read again: the same friction
    back = hp.load_robot(robot.save_sidecar(tmp_path / "soft.hydro.toml"))
    np.testing.assert_allclose(_friction_torque(back, v), _friction_torque(robot, v))
    dropped = hp.load_robot(hp.load_robot(rough, joint_friction=0).save_sidecar(tmp_path / "none.hydro.toml"))
    assert not np.any(dropped.model.friction)


@pytest.mark.parametrize("bad, match", [
    ({"joint_friction": -1.0}, "must be >= 0"),
    ({"joint_friction": "x"}, "must be a number"),
    ({"joint_friction": True}, "boolean"),
    ({"joint_friction": {"nope": 1.0}}, "no joint 'nope'"),
    ({"joint_friction_velocity": 0.0}, "must be > 0"),
    ({"joint_friction_velocity": 1e9}, "joint_friction_velocity"),
])
def test_bad_friction_is_refused_by_name(rough, bad, match):
    with pytest.raises(errors.AnnotationError, match=match):
        hp.load_robot(rough, **bad)


# ----------------------------------------------------------------------------- annotations as a dict
def test_annotations_as_a_dict_equal_the_toml_file(tmp_path):
    from _first_day import Z1, Z1_URDF, annotations

    from_dict = hp.load_robot(Z1_URDF, annotations=annotations("z1"))
    inner = hp.load_robot(Z1_URDF, annotations=annotations("z1")["hydraulics"])
    side = from_dict.save_sidecar(tmp_path / "z1.hydro.toml")
    from_file = hp.load_robot(Z1_URDF, annotations=side)
    assert from_dict.design_fingerprint() == inner.design_fingerprint() == from_file.design_fingerprint()
    assert Z1["hydraulics"]["cylinder"][0]["name"] == "shoulder"   # the caller's dict is not changed
    for bad, match in [({"hydraulics": 5}, "must be a table"), ({}, "missing `version`"), (5, "expected a .hydro.toml"),
                       ({"hydraulics": {**Z1["hydraulics"], "bogus": 1}}, "unknown hydraulics field")]:
        with pytest.raises(errors.AnnotationError, match=match):
            hp.load_robot(Z1_URDF, annotations=bad)


# ----------------------------------------------------------------------------- hydropin info
def test_info_lists_what_a_user_needs_to_place_pins(capsys):
    assert main(["info", "z1"]) == 0
    out = capsys.readouterr().out
    assert "joint2: revolute" in out and "axis (0, 1, 0)" in out and "limits [0, 2.967]" in out
    assert "xyz (-0.35, 0, 0)" in out                     # joint3's origin as the URDF writes it
    assert "gripperStator: link and fixed joint (shared name)" in out
    assert "friction 2" in out and "no hydraulic annotations" in out
    assert "nominal posture q_nominal" in out


def test_info_shows_the_cylinders_and_their_moment_arms(capsys):
    from hydropin.apps.info_cli import describe

    text = describe("paper_2dof")
    robot = hp.load_robot("paper_2dof")
    G = hp.cylinder_kinematics(robot, robot.q_nominal).G
    for i, c in enumerate(robot.cylinders):
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(c.name + ":"))
        for j in np.flatnonzero(np.abs(G[i]) > 1e-12):
            assert f"{robot.model.names[int(j) + 1]} {G[i, j]:+.4g}" in line
    assert main(["info", "nope_robot"]) == 1   # a hydropin error: "the command failed", no traceback
    assert "no robot 'nope_robot'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- URDF validation
@pytest.mark.parametrize("edit, match", [
    (('<child link="tool"/>', '<child link="tol"/>'), "child link 'tol' is not a <link>"),
    (('<link name="tool">', '<link name="arm">'), r"link name\(s\) used twice: \['arm'\]"),
    (('<limit lower="-3" upper="3" effort="1e4" velocity="10"/>', ""), "joint 'arm' \\(revolute\\) has no <limit"),
    (('<link name="world"/>', '<link name="world"/><link name="stray"/>'), "one root link, found 2"),
    (('<parent link="world"/>', ''), "joint 'arm' needs exactly one <parent"),
])
def test_a_broken_tree_is_refused_before_pinocchio(tmp_path, edit, match):
    path = tmp_path / "broken.urdf"
    path.write_text(SHARED_URDF.replace(*edit, 1), encoding="utf-8")
    with pytest.raises(errors.ModelError, match=match) as info:
        hp.load_robot(path)
    assert "Fix the URDF" in str(info.value)


def test_yourdfpy_findings_join_the_message(tmp_path):
    path = tmp_path / "nolimit.urdf"
    path.write_text(SHARED_URDF.replace('<limit lower="-3" upper="3" effort="1e4" velocity="10"/>', ""),
                    encoding="utf-8")
    with pytest.raises(errors.ModelError, match="yourdfpy: .*<limit> of a .*joint is missing"):
        hp.load_robot(path)
