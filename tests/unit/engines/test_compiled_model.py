"""Symbolic ABA / forward kinematics (casadi) against Pinocchio on random states."""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")
pin = pytest.importorskip("pinocchio")

from hydropin.engines.compiled.symbolic import SymbolicRobot, joint_table, model_fingerprint
from hydropin.errors import ModelError

TWO_LINK = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0.25 0 0"/><mass value="4"/>
    <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0837" iyz="0" izz="0.0837"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.25 0 0"/><mass value="3"/>
    <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0628" iyz="0" izz="0.0628"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>
"""


def _erd_share() -> Path | None:
    try:
        d = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        return None
    f = next((f for f in (d.files or []) if f.as_posix().endswith("share/example-robot-data/package.xml")), None)
    return None if f is None else Path(d.locate_file(f)).resolve().parent / "robots"


ERD = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "hyq": "hyq_description/robots/hyq_no_sensors.urdf",
}


def _synthetic():
    """A branched tree with every supported joint type and random placements/inertias."""
    pin.seed(3)
    m = pin.Model()
    joints = [
        (0, pin.JointModelRevoluteUnaligned(np.array([0.36, 0.48, 0.8]))),
        (1, pin.JointModelPX()),
        (2, pin.JointModelRY()),
        (3, pin.JointModelPrismaticUnaligned(np.array([2.0, -4.0, 4.0]) / 6.0)),
        (1, pin.JointModelRX()),
        (5, pin.JointModelPZ()),
        (2, pin.JointModelRZ()),
    ]
    for k, (parent, jm) in enumerate(joints):
        jid = m.addJoint(parent, jm, pin.SE3.Random(), f"j{k}")
        m.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
    return m


def _model(name):
    if name == "two_link":
        return pin.buildModelFromXML(TWO_LINK)
    if name == "synthetic":
        return _synthetic()
    share = _erd_share()
    if share is None:
        pytest.skip("example-robot-data not installed")
    return pin.buildModelFromUrdf(str(share / ERD[name]))


@pytest.mark.parametrize("name", ["two_link", "synthetic", "ur5", "panda", "hyq"])
def test_aba_and_fk_match_pinocchio(name):
    model = _model(name)
    sr = SymbolicRobot(model)
    q = ca.SX.sym("q", model.nq)
    v = ca.SX.sym("v", model.nv)
    tau = ca.SX.sym("tau", model.nv)
    oM = sr.forward_kinematics(q)
    f = ca.Function("f", [q, v, tau], [sr.aba(q, v, tau)] + [ca.vertcat(ca.vec(R), p) for R, p in oM])
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(10):
        qn = rng.uniform(-2.0, 2.0, model.nq)
        vn = rng.normal(scale=2.0, size=model.nv)
        tn = rng.normal(scale=5.0, size=model.nv)
        out = f(qn, vn, tn)
        a_ref = pin.aba(model, data, qn, vn, tn)
        a = np.array(out[0]).ravel()
        assert np.max(np.abs(a - a_ref)) <= 1e-12 * max(1.0, np.max(np.abs(a_ref)))
        pin.forwardKinematics(model, data, qn)
        for j in range(model.njoints):
            Rp = np.array(out[1 + j]).ravel()
            np.testing.assert_allclose(Rp[:9].reshape(3, 3, order="F"), data.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(Rp[9:], data.oMi[j].translation, atol=1e-12)


def test_point_jacobian_matches_pinocchio():
    model = _model("synthetic")
    sr = SymbolicRobot(model)
    q = ca.SX.sym("q", model.nq)
    oM = sr.forward_kinematics(q)
    r = np.array([0.1, -0.2, 0.3])
    jid = 4
    pos = sr.point_position(oM, jid, ca.DM(r))
    f = ca.Function("f", [q], [pos, ca.jacobian(pos, q)])
    data = model.createData()
    qn = np.random.default_rng(2).uniform(-1, 1, model.nq)
    P, J = (np.array(x) for x in f(qn))
    pin.computeJointJacobians(model, data, qn)
    pin.updateFramePlacements(model, data)
    Jj = pin.getJointJacobian(model, data, jid, pin.LOCAL_WORLD_ALIGNED)
    lever = P.ravel() - data.oMi[jid].translation
    J_ref = Jj[:3] - np.cross(lever, Jj[3:].T).T  # v_point = v_origin + w x lever
    np.testing.assert_allclose(J, J_ref, atol=1e-12)


def test_planar_root_is_rejected_with_joint_name():
    # free-flyer and continuous joints are supported (tests/test_symbolic_joints.py); planar is not
    model = pin.buildModelFromXML(TWO_LINK, pin.JointModelPlanar())
    with pytest.raises(ModelError, match="root_joint.*Planar.*engine='reference'"):
        joint_table(model)


def test_continuous_joint_is_accepted_with_its_widths():
    urdf = TWO_LINK.replace('name="j2" type="revolute"', 'name="j2" type="continuous"')
    model = pin.buildModelFromXML(urdf)
    sr = SymbolicRobot(model)
    assert (sr.nq, sr.nv) == (3, 2)
    assert [(j.kind, j.idx_q, j.idx_v, j.nq, j.nv) for j in sr.joints] == [("R", 0, 0, 1, 1), ("RUB", 1, 1, 2, 1)]


def test_fingerprint_changes_with_inertia_not_with_pickle():
    import pickle

    model = _model("two_link")
    fp = model_fingerprint(model)
    assert model_fingerprint(pickle.loads(pickle.dumps(model))) == fp
    model.inertias[2].mass = 3.5
    assert model_fingerprint(model) != fp
