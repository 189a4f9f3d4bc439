"""Issue 24 A.2 / E.30 / A.6: frames resolved by kind, "universe" refused as a joint, one name per robot.

A URDF where a link and a joint share a name ("tool": a fixed joint and the link it carries, like
Z1's gripperStator; "arm": a revolute joint and its child link) is loaded, and every place that
names a frame is checked against an independent computation on the body frame: end effector,
payload, contact, spring, external force; then a run and its derived arrays (nothing crashes after
a run).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin import errors
from hydropin.physics.frames import resolve_frame, resolve_joint

SHARED_URDF = """<?xml version="1.0"?>
<robot name="shared_description" xmlns:hydro="https://hydropin.org/schema/1">
  <link name="world"/>
  <link name="arm"><inertial><origin xyz="0.25 0 0"/><mass value="4"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.08"/></inertial></link>
  <link name="tool"><inertial><origin xyz="0.05 0 0"/><mass value="1"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <joint name="arm" type="revolute"><parent link="world"/><child link="arm"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1e4" velocity="10"/></joint>
  <joint name="tool" type="fixed"><parent link="arm"/><child link="tool"/><origin xyz="0.5 0 0" rpy="0 0.3 0"/></joint>
  <hydro:hydraulics version="1" bulk_modulus="1.5e9" supply_pressure="7e6" joint_damping="100"
      end_effector="tool">
    <hydro:cylinder name="c1" cap_area="7e-4" head_area="5.4e-4" stroke="0.075" cap_dead_volume="2e-6"
        head_dead_volume="2e-6" flow_coefficient="1.63e-7" base_link="world" base_point="0.15 0 0"
        rod_link="arm" rod_point="0.2 0 0"/>
  </hydro:hydraulics>
</robot>
"""


@pytest.fixture
def shared(tmp_path):
    path = tmp_path / "shared.urdf"
    path.write_text(SHARED_URDF, encoding="utf-8")
    return hp.load_robot(path)


def _body(model, name):
    return next(i for i, f in enumerate(model.frames) if f.name == name and f.type == pin.FrameType.BODY)


def test_pinocchio_alone_cannot_pick_the_shared_name(shared):
    """The defect's precondition: Pinocchio's own look-up raises on these names."""
    for name in ("tool", "arm"):
        with pytest.raises(Exception, match="Several frames match"):
            shared.model.getFrameId(name)


@pytest.mark.parametrize("name", ["tool", "arm"])
def test_a_shared_name_means_the_link_and_a_prefix_asks_for_the_joint(shared, name):
    model = shared.model
    fid = resolve_frame(model, name, what="test")
    assert model.frames[fid].type == pin.FrameType.BODY and fid == _body(model, name)
    other = resolve_frame(model, f"joint:{name}" if name == "arm" else f"fixed_joint:{name}", what="test")
    assert model.frames[other].name == name and model.frames[other].type != pin.FrameType.BODY
    with pytest.raises(errors.ModelError, match=r"has no sensor frame.*body"):
        resolve_frame(model, name, what="test", kind="sensor")
    with pytest.raises(errors.ModelError, match="unknown frame kind"):
        resolve_frame(model, name, what="test", kind="bogus")
    with pytest.raises(errors.ModelError, match=r"test has no frame 'nope'; frames: \[.*'tool'"):
        resolve_frame(model, "nope", what="test")


def test_end_effector_is_the_body_frame_and_its_jacobian_is_right(shared):
    """The end-effector outputs on a shared name follow the link (finite differences of its position)."""
    model = shared.model
    fid = shared.end_effector_id
    assert fid == _body(model, "tool")
    q = np.array([0.4])
    from hydropin.physics.kinematics import point_jacobian_frame
    J = point_jacobian_frame(shared, model.createData(), q)

    def pos(qq):
        d = model.createData()
        pin.framesForwardKinematics(model, d, qq)
        return d.oMf[fid].translation.copy()

    h = 1e-6
    fd = (pos(q + h) - pos(q - h)) / (2 * h)
    np.testing.assert_allclose(J[:, 0], fd, rtol=1e-6, atol=1e-9)


def test_payload_on_a_shared_name_goes_to_the_link(shared):
    """with_payload("tool"): the added gravity torque is that of a point on the tool link's body frame."""
    heavy = shared.with_payload(2.0, "tool", point=(0.1, 0.0, 0.0))
    q = np.array([0.2])
    g0 = pin.computeGeneralizedGravity(shared.model, shared.model.createData(), q)
    g1 = pin.computeGeneralizedGravity(heavy.model, heavy.model.createData(), q)
    d = shared.model.createData()
    pin.framesForwardKinematics(shared.model, d, q)
    M = d.oMf[_body(shared.model, "tool")]
    r = M.act(np.array([0.1, 0.0, 0.0])) - d.oMi[1].translation   # lever from the joint axis (world)
    axis = d.oMi[1].rotation @ np.array([0.0, -1.0, 0.0])
    want = np.dot(np.cross(r, np.array([0.0, 0.0, 2.0 * 9.81])), axis)
    np.testing.assert_allclose(g1 - g0, [want], rtol=1e-9)


@pytest.mark.parametrize("make", [
    lambda: hp.environment.contact("tool", normal=(0, 0, 1), origin=(0, 0, -5.0)),
    lambda: hp.environment.spring("tool", stiffness=100.0),
    lambda: hp.environment.wall("tool", normal=(-1, 0, 0), origin=(5.0, 0, 0)),
    lambda: hp.environment.ground(["tool"], height=-5.0),
])
def test_loads_on_a_shared_name_attach(shared, make):
    from hydropin.physics.plant.base import frame_anchor

    on = shared.with_environment(make())
    assert on.elements   # checked at the door against the robot (frames resolved)
    jid, local = frame_anchor(shared, "tool", (0.1, 0.2, 0.3), what="test")
    body = shared.model.frames[_body(shared.model, "tool")]
    assert jid == body.parentJoint
    np.testing.assert_allclose(local, body.placement.act(np.array([0.1, 0.2, 0.3])), atol=1e-15)


def test_a_run_on_a_shared_name_keeps_its_result(shared):
    """Simulate with the end effector and an external force on the shared name, then read the derived arrays."""
    x0 = shared.rest_state(strict=False)
    for frame in ("tool", "arm", "fixed_joint:tool"):
        tr = hp.simulate(shared, x0, 0.01, external_force=np.array([0.0, 0.0, -5.0]), external_force_frame=frame,
                         engine="reference", method="RK45")
        assert np.all(np.isfinite(tr.q)) and tr.ee_position.shape[0] == tr.t.shape[0]
        assert np.all(np.isfinite(tr.ee_position))
    # the body frame of "tool" and its fixed-joint frame share an origin: the same run, bar round-off
    a = hp.simulate(shared, x0, 0.01, external_force=np.array([0.0, 0.0, -5.0]), external_force_frame="tool",
                    engine="reference", method="RK45")
    b = hp.simulate(shared, x0, 0.01, external_force=np.array([0.0, 0.0, -5.0]),
                    external_force_frame="fixed_joint:tool", engine="reference", method="RK45")
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)


# ----------------------------------------------------------------------------- "universe" is no joint
def test_universe_is_refused_wherever_joints_are_named(shared, tmp_path):
    model = shared.model
    with pytest.raises(errors.ModelError, match="'universe' is Pinocchio's name for the fixed world"):
        resolve_joint(model, "universe", what="test")
    with pytest.raises(errors.ModelError, match="universe.*fixed world"):
        shared.with_environment(hp.environment.joint_servo(["universe"], kp=10.0))
    with pytest.raises(errors.ModelError, match="universe.*fixed world"):
        shared.with_controller(hp.control.position(hp.targets.constant([0.1]), joints=["universe"], kp=1.0))
    for table in ('<hydro:nominal joint="universe" position="0.1"/>', '<hydro:damping joint="universe" value="1"/>'):
        text = SHARED_URDF.replace('rod_link="arm" rod_point="0.2 0 0"/>', 'rod_link="arm" rod_point="0.2 0 0"/>'
                                   + table)
        path = tmp_path / "u.urdf"
        path.write_text(text, encoding="utf-8")
        with pytest.raises(errors.AnnotationError, match="universe.*fixed world"):
            hp.load_robot(path)
    path = tmp_path / "s.urdf"
    path.write_text(SHARED_URDF, encoding="utf-8")
    with pytest.raises(errors.AnnotationError, match="universe.*fixed world"):
        hp.load_robot(path, joint_friction={"universe": 1.0})


def test_universe_is_refused_by_ground_stance():
    from hydropin.apps.quadruped import ground_stance

    robot = hp.load_robot("hyq_floating")
    with pytest.raises(errors.ModelError, match="universe.*fixed world"):
        ground_stance(robot, ["lf_foot", "rf_foot", "lh_foot", "rh_foot"], servo_joints=["universe"])


# ----------------------------------------------------------------------------- one name per robot
def test_one_name_whichever_way_a_robot_is_loaded(tmp_path):
    erd = pytest.importorskip("hydropin.io.locate")
    from _first_day import Z1, Z1_URDF, annotations

    names = {hp.load_robot(Z1_URDF, annotations=annotations("z1")).name,
             hp.load_robot("z1", annotations=annotations("z1")).name,
             hp.load_robot(str(erd.example_robot_data_urdf("z1")), annotations=annotations("z1")).name}
    assert names == {"z1"}
    base = hp.load_robot(Z1_URDF, annotations=Z1)
    side = base.save_sidecar(tmp_path / "optimum.hydro.toml")   # the name hydropin optimize writes
    assert hp.load_robot(side).name == "z1"
    assert hp.load_robot("z1", annotations=side).name == "z1"
    # a sidecar of the user's names the robot it annotates, loaded alone or as annotations=
    mine = tmp_path / "z1_3cyl.hydro.toml"
    mine.write_text(side.read_text().replace('name = "z1"\n', ""), encoding="utf-8")
    assert hp.load_robot(mine).name == hp.load_robot("z1", annotations=mine).name == "z1_3cyl"
    # bundled robots keep their names
    assert [hp.load_robot(n).name for n in ("paper_2dof", "panda_3cyl", "hyq")] == ["paper_2dof", "panda_3cyl",
                                                                                     "hyq"]


def test_the_annotations_name_wins(tmp_path):
    path = tmp_path / "shared.urdf"
    path.write_text(SHARED_URDF.replace('joint_damping="100"', 'joint_damping="100" name="my arm"'),
                    encoding="utf-8")
    assert hp.load_robot(path).name == "my arm"
    path.write_text(SHARED_URDF, encoding="utf-8")
    assert hp.load_robot(path).name == "shared"   # <robot name="shared_description">, the suffix dropped
    moved = tmp_path / "renamed.urdf"
    moved.write_text(SHARED_URDF, encoding="utf-8")
    assert hp.load_robot(moved).name == "shared"  # a renamed file keeps its robot's name
    with pytest.raises(errors.AnnotationError, match="`name` must be a robot name"):
        bad = tmp_path / "bad.urdf"
        bad.write_text(SHARED_URDF.replace('joint_damping="100"', 'joint_damping="100" name=" "'), encoding="utf-8")
        hp.load_robot(bad)
