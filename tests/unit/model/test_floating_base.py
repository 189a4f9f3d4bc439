"""Robots with continuous joints and floating bases: loading, states, rest states and kinematics.

No simulation here (the engines' right-hand side is not covered): ``load_robot``, ``Robot.state``,
``rest_state``, cylinder kinematics (Pinocchio and batched) against finite differences along
``pin.integrate``, the hyq_floating sidecar against the fixed-base hyq, write-back and the
floating base's round trip through a trajectory's ``robot_source``.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from test_kinematics import fd_jacobian_of_lengths

import hydropin as hp
from hydropin import errors
from hydropin.io.locate import example_robot_data_urdf
from hydropin.physics.batch_kinematics import BatchKinematics
from hydropin.physics.configuration import held_velocity_rows, is_floating_base, normalize_configuration
from hydropin.physics.kinematics import point_jacobian_frame

FEET = ("lf_foot", "rf_foot", "lh_foot", "rh_foot")

CYLINDER = """
cap_area = 2.0e-4
head_area = 1.2e-4
stroke = 0.1
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 2.0e-5
"""


def _pendulum_urdf() -> str:
    try:
        return str(example_robot_data_urdf("example-robot-data:double_pendulum_description/urdf/"
                                           "double_pendulum_continuous.urdf"))
    except errors.RobotNotFoundError:
        pytest.skip("example-robot-data without double_pendulum_continuous")


def _pendulum_sidecar(tmp_path: Path, extra: str = "", nominal: str = "joint1 = 0.3\njoint2 = 0.4") -> Path:
    """ERD's double_pendulum_continuous (joint1 and joint2 continuous, RUBX) with two
    cylinders: base_link -> link1 (spans joint1) and link1 -> link2 (spans the continuous joint2)."""
    path = tmp_path / "dpc.hydro.toml"
    path.write_text(f"""[hydraulics]
version = 1
urdf = "{_pendulum_urdf()}"
bulk_modulus = 1.5e9
supply_pressure = 16.0e6
joint_damping = 1.0
{extra}
[hydraulics.nominal]
{nominal}

[[hydraulics.cylinder]]
name = "c1"
base_link = "base_link"
base_point = [0.0, 0.06, 0.0]
rod_link = "link1"
rod_point = [0.0, 0.03, 0.08]
{CYLINDER}
[[hydraulics.cylinder]]
name = "c2"
base_link = "link1"
base_point = [0.0, 0.05, 0.0]
rod_link = "link2"
rod_point = [0.0, 0.05, 0.05]
{CYLINDER}
""", encoding="utf-8")
    return path


@pytest.fixture
def pendulum(tmp_path):
    return hp.load_robot(_pendulum_sidecar(tmp_path))


@pytest.fixture(scope="module")
def hyq_floating():
    try:
        return hp.load_robot("hyq_floating")
    except errors.RobotNotFoundError:
        pytest.skip("example-robot-data not installed")


@pytest.fixture(scope="module")
def hyq():
    return hp.load_robot("hyq")


def _random_q(robot, rng, scale: float = 0.2) -> np.ndarray:
    return pin.integrate(robot.model, robot.q_nominal, scale * rng.standard_normal(robot.nv))


# ------------------------------------------------------------------ continuous joints
def test_pendulum_loads_with_continuous_joint(pendulum):
    model = pendulum.model
    assert (model.nq, model.nv) == (4, 2)
    assert [model.joints[j].shortname() for j in (1, 2)] == ["JointModelRUBX", "JointModelRUBX"]
    # [nominal] gives a continuous joint's angle; hydropin stores (cos θ, sin θ)
    np.testing.assert_allclose(pendulum.q_nominal, [np.cos(0.3), np.sin(0.3), np.cos(0.4), np.sin(0.4)],
                               atol=1e-15)
    assert pendulum.joint_damping.shape == (2,)
    assert not is_floating_base(model) and "floating_base" not in pendulum.origin


def test_pendulum_state_and_rest_state(pendulum):
    q = pin.integrate(pendulum.model, pendulum.q_nominal, np.array([0.05, -0.1]))
    s = pendulum.state(q, np.array([0.2, -0.3]))
    assert s.q.shape == (4,) and s.v.shape == (2,)
    rest = pendulum.rest_state()     # two cylinders, two joints: an exact balance
    kin = pendulum.cylinder_state()
    f = rest.p_cap * pendulum.params.cap_area - rest.p_head * pendulum.params.head_area
    g = pin.computeGeneralizedGravity(pendulum.model, pendulum.data(), pendulum.q_nominal)
    np.testing.assert_allclose(kin.G.T @ f, g, atol=1e-9 * max(1.0, np.abs(g).max()))
    with pytest.raises(errors.StateError, match=r"`v` must have shape \(2,\)"):
        pendulum.state(q, np.zeros(3))
    with pytest.raises(errors.StateError, match=r"`q` must have shape \(4,\)"):
        pendulum.state(np.zeros(2))


def test_pendulum_unit_pair_is_checked(pendulum):
    q = pendulum.q_nominal.copy()
    q[2:] *= 1.01
    with pytest.raises(errors.StateError, match=r"joint 'joint2': q\[2:4\] .* \(cos θ, sin θ\) pair and must have "
                                                r"norm 1, got 1\.01.*normalize_configuration"):
        pendulum.state(q)
    with pytest.raises(errors.StateError, match="joint 'joint2'"):
        pendulum.rest_state(q)
    assert pendulum.state(normalize_configuration(pendulum.model, q)).q.shape == (4,)


def test_pendulum_moment_arms_match_finite_differences(pendulum):
    rng = np.random.default_rng(1)
    bk = BatchKinematics(pendulum)
    for _ in range(4):
        q = _random_q(pendulum, rng)
        kin = hp.cylinder_kinematics(pendulum, q)
        assert kin.G.shape == (2, 2)
        np.testing.assert_allclose(kin.G, fd_jacobian_of_lengths(pendulum, q), atol=1e-8)
        assert abs(kin.G[0, 0]) > 1e-3 and abs(kin.G[1, 1]) > 1e-3, "each cylinder moves with its joint"
        L, G = bk.cylinders(q[None], pendulum.params)
        np.testing.assert_allclose(L[0], kin.l, atol=1e-13)
        np.testing.assert_allclose(G[0], kin.G, atol=1e-12)
    # xdot = G v along the motion
    v = np.array([0.3, -0.7])
    kin = hp.cylinder_kinematics(pendulum, pendulum.q_nominal, v)
    np.testing.assert_allclose(kin.xdot, kin.G @ v)


def test_pendulum_sidecar_round_trip(pendulum, tmp_path):
    back = hp.load_robot(pendulum.save_sidecar(tmp_path / "back.hydro.toml"))
    # the angle atan2(sin, cos) is written: (cos θ, sin θ) comes back equal to the last bit or so
    np.testing.assert_allclose(back.q_nominal, pendulum.q_nominal, rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.cylinder_state().l, pendulum.cylinder_state().l, atol=1e-14)


def test_continuous_nominal_needs_an_angle(tmp_path):
    with pytest.raises(errors.AnnotationError, match=r"nominal posture of joint 'joint2' \(JointModelRUBX\) is "
                                                     r"\[1\.0, 0\.0\]; expected its angle θ in rad"):
        hp.load_robot(_pendulum_sidecar(tmp_path, nominal="joint2 = [1.0, 0.0]"))


# ------------------------------------------------------------------ floating base
def test_hyq_floating_loads(hyq_floating):
    model = hyq_floating.model
    assert (model.nq, model.nv) == (19, 18)
    assert model.names[1] == "root_joint" and is_floating_base(model)
    assert hyq_floating.origin["floating_base"] is True
    assert held_velocity_rows(model) == slice(6, None)
    np.testing.assert_array_equal(hyq_floating.q_nominal[3:7], [0, 0, 0, 1])


def test_hyq_floating_feet_touch_the_ground(hyq_floating):
    data = hyq_floating.data()
    pin.framesForwardKinematics(hyq_floating.model, data, hyq_floating.q_nominal)
    for foot in FEET:
        assert hyq_floating.model.existFrame(foot), foot
        z = data.oMf[hyq_floating.model.getFrameId(foot)].translation[2]
        assert abs(z) < 1e-3, (foot, z)


def test_hyq_floating_matches_fixed_base(hyq_floating, hyq):
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = _random_q(hyq_floating, rng)     # base moved and turned too: lengths depend on the legs only
        l_float = hp.cylinder_kinematics(hyq_floating, q).l
        l_fixed = hp.cylinder_kinematics(hyq, q[7:]).l
        np.testing.assert_allclose(l_float, l_fixed, atol=1e-12)
    np.testing.assert_allclose([c.mid_length for c in hyq_floating.cylinders],
                               [c.mid_length for c in hyq.cylinders], atol=1e-12)


def test_hyq_floating_rest_state_holds_the_base(hyq_floating, hyq):
    # the haa joints carry no cylinder (as on hyq): only the least-squares balance exists
    with pytest.raises(errors.StateError, match="cannot balance the static load"):
        hyq_floating.rest_state(strict=True)
    rest = hyq_floating.rest_state(strict=False)
    assert rest.q.shape == (19,) and rest.v.shape == (18,) and not rest.v.any()
    np.testing.assert_allclose(rest.p_cap, hyq.rest_state(strict=False).p_cap, rtol=1e-9)
    # the cylinders balance the hfe/kfe gravity torques of the legs, not the base's weight
    kin = hyq_floating.cylinder_state()
    f = rest.p_cap * hyq_floating.params.cap_area - rest.p_head * hyq_floating.params.head_area
    g = pin.computeGeneralizedGravity(hyq_floating.model, hyq_floating.data(), hyq_floating.q_nominal)
    driven = [int(hyq_floating.model.idx_vs[hyq_floating.model.getJointId(f"{leg}_{j}_joint")])
              for leg in ("lf", "lh", "rf", "rh") for j in ("hfe", "kfe")]
    np.testing.assert_allclose((kin.G.T @ f)[driven], g[driven], rtol=1e-9)
    assert np.abs(g[:6]).max() > 100.0   # the weight the base holder carries


def test_a_floating_base_without_ground_contact_is_warned_once_with_its_weight():
    """Nothing under the base: the rest state says the robot falls, naming its weight (m g) and the fix; standing
    on ground contacts (hp.apps.quadruped.hyq()) it does not."""
    import subprocess
    import sys

    code = ("import warnings, hydropin as hp, pinocchio as pin\n"
            "from hydropin.apps.quadruped import hyq\n"
            "with warnings.catch_warnings(record=True) as w:\n"   # on its feet first: nothing said
            "    warnings.simplefilter('always')\n"
            "    hyq()\n"
            "print(sum('no ground contact' in str(x.message) for x in w))\n"
            "r = hp.load_robot('hyq_floating')\n"
            "r.rest_state(strict=False); r.rest_state(strict=False)\n"
            "print(pin.computeTotalMass(r.model) * 9.81)\n")
    out = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    on_feet, weight = out.stdout.split()
    assert on_feet == "0"
    said = [line for line in out.stderr.splitlines() if "no ground contact" in line]
    assert len(said) == 1, out.stderr
    weight = float(weight)
    assert f"({weight:.4g} N)" in said[0] and "ground_stance" in said[0]


def test_hyq_floating_moment_arms_and_batch(hyq_floating):
    rng = np.random.default_rng(3)
    bk = BatchKinematics(hyq_floating)
    Q = np.array([_random_q(hyq_floating, rng) for _ in range(3)])
    L, G = bk.cylinders(Q, hyq_floating.params)
    ee_r, ee_J = bk.end_effector(Q)
    data = hyq_floating.data()
    for k, q in enumerate(Q):
        kin = hp.cylinder_kinematics(hyq_floating, q)
        np.testing.assert_allclose(kin.G, fd_jacobian_of_lengths(hyq_floating, q), atol=1e-8)
        np.testing.assert_allclose(kin.G[:, :6], 0.0, atol=1e-12)   # cylinders act inside the robot
        np.testing.assert_allclose(L[k], kin.l, atol=1e-12)
        np.testing.assert_allclose(G[k], kin.G, atol=1e-12)
        # the end effector (lf_foot) moves with the base: all 18 columns against Pinocchio
        J = point_jacobian_frame(hyq_floating, data, q)
        np.testing.assert_allclose(ee_J[k], J, atol=1e-12)
        pin.framesForwardKinematics(hyq_floating.model, data, q)
        np.testing.assert_allclose(ee_r[k], data.oMf[hyq_floating.end_effector_id].translation, atol=1e-12)


def test_unnormalised_quaternion_names_the_base(hyq_floating):
    q = hyq_floating.q_nominal.copy()
    q[3:7] = [0.0, 0.0, 0.1, 1.0]
    with pytest.raises(errors.StateError, match=r"robot 'hyq_floating': joint 'root_joint': q\[3:7\] = .* "
                                                r"quaternion \(x, y, z, w\) and must have norm 1, got 1\.00498"):
        hyq_floating.state(q)
    with pytest.raises(errors.StateError, match="joint 'root_joint'"):
        hp.cylinder_kinematics(hyq_floating, q)
    s = hyq_floating.state(normalize_configuration(hyq_floating.model, q), np.ones(18) * 0.01)
    assert s.v.shape == (18,)


def test_floating_base_keyword_and_round_trip(tmp_path, hyq):
    ff = hp.load_robot("hyq", floating_base=True)
    assert ff.nq == 19 and ff.origin["floating_base"] is True
    fixed = hp.load_robot("hyq_floating", floating_base=False)
    assert fixed.nq == 12 and fixed.origin["floating_base"] is False
    assert "floating_base" not in hyq.origin          # fixed-base origins are as they were
    with pytest.raises(errors.ModelError, match=r"`floating_base` must be True, False or None .*got 'yes'"):
        hp.load_robot("hyq", floating_base="yes")
    # the trajectory's robot_source keeps the choice; the replay path reloads the same robot
    from hydropin.io.trajectory_file import source_for_file, source_from_meta
    from hydropin.results.trajectory import robot_metadata
    saved = json.loads(json.dumps(source_for_file(robot_metadata(ff)["robot_source"], tmp_path / "t.npz")))
    src = source_from_meta(saved)
    assert src["floating_base"] is True
    from hydropin.apps.replay_cli import _robot_from_source
    again = _robot_from_source(SimpleNamespace(robot_source=src, robot_name=ff.name), tmp_path / "t.npz")
    assert (again.nq, again.nv) == (19, 18) and again.fingerprint() == ff.fingerprint()
    # the written sidecar and URDF say floating_base themselves
    side = hp.load_robot(ff.save_sidecar(tmp_path / "ff.hydro.toml"))
    assert side.nq == 19 and side.design_fingerprint() == ff.design_fingerprint()
    urdf = hp.load_robot(ff.save_urdf(tmp_path / "ff.urdf", check_meshes=False))
    assert urdf.nq == 19 and urdf.design_fingerprint() == ff.design_fingerprint()


def _hyq_variant(tmp_path: Path, edit) -> Path:
    text = (Path(hp.bundled_robots()["hyq_floating"])).read_text(encoding="utf-8")
    path = tmp_path / "bad.hydro.toml"
    path.write_text(edit(text), encoding="utf-8")
    return path


def test_floating_base_must_be_a_bool(tmp_path):
    path = _hyq_variant(tmp_path, lambda t: t.replace("floating_base = true", 'floating_base = "yes"'))
    with pytest.raises(errors.AnnotationError, match=r"bad\.hydro\.toml: `floating_base` must be true or false, "
                                                     r"got 'yes' \(str\)"):
        hp.load_robot(path)
    path = _hyq_variant(tmp_path, lambda t: t.replace("floating_base = true", "floating_base = 1"))
    with pytest.raises(errors.AnnotationError, match="`floating_base` must be true or false, got 1"):
        hp.load_robot(path)


def test_free_flyer_nominal_needs_seven_numbers(tmp_path):
    path = _hyq_variant(tmp_path, lambda t: t.replace("root_joint = [0.0, 0.0, 0.58925545, 0.0, 0.0, 0.0, 1.0]",
                                                      "root_joint = [0.0, 0.0, 0.58]"))
    with pytest.raises(errors.AnnotationError, match=r"nominal posture of joint 'root_joint' \(JointModelFreeFlyer\)"
                                                     r" is \[0\.0, 0\.0, 0\.58\]; expected 7 numbers"):
        hp.load_robot(path)
    path = _hyq_variant(tmp_path, lambda t: t.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0, 2.0]"))
    with pytest.raises(errors.AnnotationError, match=r"root_joint'.*norm 2; expected 1"):
        hp.load_robot(path)


def test_root_joint_nominal_without_floating_base(tmp_path):
    path = _hyq_variant(tmp_path, lambda t: t.replace("floating_base = true", ""))
    with pytest.raises(errors.AnnotationError, match="nominal posture names unknown joint 'root_joint'"):
        hp.load_robot(path)


MIMIC_URDF = """<?xml version="1.0"?>
<robot name="mimic2" xmlns:hydro="https://hydropin.org/schema/1">
  <link name="world"/>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="4"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.08"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.2 0 0"/><mass value="2"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="world"/><child link="l1"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1e4" velocity="10"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1e4" velocity="10"/>
    <mimic joint="j1" multiplier="2.0" offset="0.0"/></joint>
  <hydro:hydraulics version="1" bulk_modulus="1.5e9" supply_pressure="7e6" joint_damping="100">
    <hydro:cylinder name="c1" cap_area="7e-4" head_area="5.4e-4" stroke="0.075" cap_dead_volume="2e-6"
        head_dead_volume="2e-6" flow_coefficient="1.63e-7" base_link="world" base_point="0.15 0 0"
        rod_link="l1" rod_point="0.2 0 0"/>
  </hydro:hydraulics>
</robot>
"""


def test_mimic_joint_is_an_independent_joint(tmp_path):
    path = tmp_path / "mimic2.urdf"
    path.write_text(MIMIC_URDF, encoding="utf-8")
    robot = hp.load_robot(path)
    # documented (docs/annotations.md): the mimic relation is not enforced; j2 is a joint of its own
    assert (robot.nq, robot.nv) == (2, 2)
    assert "Mimic" not in "".join(robot.model.joints[j].shortname() for j in (1, 2))
    assert robot.state(np.array([0.1, 0.05])).q.shape == (2,)


def test_nominal_posture_off_the_unit_sphere_is_refused(hyq_floating):
    q = hyq_floating.q_nominal.copy()
    q[6] = 2.0
    with pytest.raises(errors.ModelError, match=r"robot 'hyq_floating': `q_nominal`: joint 'root_joint'"):
        hyq_floating.with_nominal(q)
    dv = np.r_[np.zeros(6), 0.1 * np.ones(12)]
    moved = hyq_floating.with_nominal(pin.integrate(hyq_floating.model, hyq_floating.q_nominal, dv))
    assert moved.nq == 19
