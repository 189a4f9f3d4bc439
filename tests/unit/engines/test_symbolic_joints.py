"""Continuous, free-flyer and spherical joints in the symbolic dynamics and hydropin.physics.configuration.

Each model is checked at random states (unit quaternions, unit (cos, sin) pairs, random v and tau)
against Pinocchio: ``pin.aba``, ``pin.forwardKinematics`` (``data.oMi`` and points fixed in the
joint frames), ``pin.computeKineticEnergy``, ``pin.computePotentialEnergy`` and a central finite
difference of ``pin.integrate`` for the configuration rate.
"""

from __future__ import annotations

import importlib.metadata as md
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")
pin = pytest.importorskip("pinocchio")

from hydropin.engines.compiled.symbolic import SymbolicRobot, joint_table, model_fingerprint
from hydropin.errors import ModelError, StateError
from hydropin.physics import configuration as cf

_LINK = ('<link name="{n}"><inertial><origin xyz="{c}" rpy="0.1 -0.2 0.3"/><mass value="{m}"/>'
         '<inertia ixx="0.05" ixy="0.001" ixz="-0.002" iyy="0.04" iyz="0.003" izz="0.03"/></inertial></link>')


def _urdf(joints: str, links: list[tuple[str, str, float]]) -> str:
    body = "".join(_LINK.format(n=n, c=c, m=m) for n, c, m in links)
    return f'<?xml version="1.0"?><robot name="r"><link name="base"/>{body}{joints}</robot>'


#: two continuous joints, one about an unaligned axis (a RevoluteUnboundedUnaligned in Pinocchio)
CONTINUOUS = _urdf(
    '<joint name="c1" type="continuous"><parent link="base"/><child link="l1"/>'
    '<origin xyz="0 0 0.3" rpy="0.2 0 0"/><axis xyz="0 1 0"/></joint>'
    '<joint name="c2" type="continuous"><parent link="l1"/><child link="l2"/>'
    '<origin xyz="0.5 0 0"/><axis xyz="0 0.6 0.8"/></joint>',
    [("l1", "0.25 0 0", 4.0), ("l2", "0.2 0.05 0", 3.0)])

#: a hip and a knee below the body; loaded with a free-flyer root
LEG = _urdf(
    '<joint name="hip" type="revolute"><parent link="base"/><child link="thigh"/>'
    '<origin xyz="0.1 0 -0.05"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
    '<joint name="knee" type="revolute"><parent link="thigh"/><child link="shank"/>'
    '<origin xyz="0 0 -0.35"/><axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>',
    [("thigh", "0 0 -0.17", 2.0), ("shank", "0 0.01 -0.15", 1.0)]).replace(
    '<link name="base"/>', _LINK.format(n="base", c="0.02 -0.01 0.03", m=10.0))


def _erd_urdf(rel: str) -> Path | None:
    try:
        d = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        return None
    f = next((f for f in (d.files or []) if f.as_posix().endswith("share/example-robot-data/package.xml")), None)
    path = None if f is None else Path(d.locate_file(f)).resolve().parent / "robots" / rel
    return path if path is not None and path.is_file() else None


def _rubz_chain():
    """Hand-built branched tree of RUBZ/RUBX/RUBY joints with a bounded RY between them."""
    pin.seed(11)
    m = pin.Model()
    for k, (parent, jm) in enumerate([(0, pin.JointModelRUBZ()), (1, pin.JointModelRUBZ()),
                                      (2, pin.JointModelRY()), (1, pin.JointModelRUBX()),
                                      (4, pin.JointModelRUBY())]):
        jid = m.addJoint(parent, jm, pin.SE3.Random(), f"j{k}")
        m.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
    return m


def _mixed():
    """Free-flyer root, a second free-flyer and a spherical joint inside the tree, continuous joints."""
    pin.seed(5)
    m = pin.Model()
    for k, (parent, jm) in enumerate([(0, pin.JointModelFreeFlyer()), (1, pin.JointModelRUBZ()),
                                      (2, pin.JointModelRevoluteUnboundedUnaligned()),
                                      (1, pin.JointModelSpherical()), (4, pin.JointModelRY()),
                                      (2, pin.JointModelFreeFlyer()), (1, pin.JointModelPrismaticUnaligned(
                                          np.array([0.6, 0.0, 0.8])))]):
        jid = m.addJoint(parent, jm, pin.SE3.Random(), f"j{k}")
        m.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
    return m


def _model(name):
    if name == "double_pendulum_continuous":
        path = _erd_urdf("double_pendulum_description/urdf/double_pendulum_continuous.urdf")
        return pin.buildModelFromXML(CONTINUOUS) if path is None else pin.buildModelFromUrdf(str(path))
    if name == "continuous_unaligned":
        return pin.buildModelFromXML(CONTINUOUS)
    if name == "rubz_chain":
        return _rubz_chain()
    if name == "ff_leg":
        return pin.buildModelFromXML(LEG, pin.JointModelFreeFlyer())
    if name == "hyq_ff":
        hp = pytest.importorskip("hydropin")
        try:
            robot = hp.load_robot("hyq")
        except Exception as exc:  # example-robot-data missing: hydropin cannot locate hyq
            pytest.skip(f"hyq not loadable: {exc}")
        return pin.buildModelFromUrdf(str(robot.urdf_path), pin.JointModelFreeFlyer())
    if name == "mixed":
        return _mixed()
    raise AssertionError(name)


MODELS = ["double_pendulum_continuous", "continuous_unaligned", "rubz_chain", "ff_leg", "hyq_ff", "mixed"]


def _random_state(model, rng):
    """Unit quaternions / (cos, sin) pairs (normalised Gaussians: uniform on the sphere), random v, tau."""
    q = cf.normalize_configuration(model, rng.normal(size=model.nq))
    return q, rng.normal(scale=2.0, size=model.nv), rng.normal(scale=5.0, size=model.nv)


def _functions(model):
    sr = SymbolicRobot(model)
    q = ca.SX.sym("q", model.nq)
    v = ca.SX.sym("v", model.nv)
    tau = ca.SX.sym("tau", model.nv)
    oM = sr.forward_kinematics(q)
    levers = [ca.DM(np.array(model.inertias[j].lever)) for j in range(1, model.njoints)]
    points = [sr.point_position(oM, j, levers[j - 1]) for j in range(1, model.njoints)]
    f = ca.Function("f", [q, v, tau], [sr.aba(q, v, tau), sr.kinetic_energy(q, v), sr.potential_energy(q),
                                      sr.configuration_rate(q, v), ca.vertcat(*points)]
                    + [ca.vertcat(ca.vec(R), p) for R, p in oM])
    return sr, f


def _integrate_fd(model, q, v, h=1e-6):
    return (pin.integrate(model, q, v * h) - pin.integrate(model, q, -v * h)) / (2 * h)


@pytest.mark.parametrize("name", MODELS)
def test_against_pinocchio(name):
    model = _model(name)
    sr, f = _functions(model)
    assert sr.nq == model.nq and sr.nv == model.nv
    data = model.createData()
    rng = np.random.default_rng(7)
    worst = dict.fromkeys(("aba", "fk", "T", "U", "rate"), 0.0)
    for _ in range(20):
        qn, vn, tn = _random_state(model, rng)
        out = [np.array(x).ravel() for x in f(qn, vn, tn)]
        a, T, U, rate, pts = out[:5]
        a_ref = pin.aba(model, data, qn, vn, tn)
        worst["aba"] = max(worst["aba"], np.max(np.abs(a - a_ref)) / max(1.0, np.max(np.abs(a_ref))))
        pin.forwardKinematics(model, data, qn)
        for j in range(model.njoints):
            Rp = out[5 + j]
            np.testing.assert_allclose(Rp[:9].reshape(3, 3, order="F"), data.oMi[j].rotation, atol=1e-12)
            np.testing.assert_allclose(Rp[9:], data.oMi[j].translation, atol=1e-12)
        pts_ref = np.concatenate([data.oMi[j].act(model.inertias[j].lever) for j in range(1, model.njoints)])
        worst["fk"] = max(worst["fk"], np.max(np.abs(pts - pts_ref)))
        T_ref = pin.computeKineticEnergy(model, data, qn, vn)
        U_ref = pin.computePotentialEnergy(model, data, qn)
        worst["T"] = max(worst["T"], abs(T[0] - T_ref) / max(1.0, abs(T_ref)))
        worst["U"] = max(worst["U"], abs(U[0] - U_ref) / max(1.0, abs(U_ref)))
        rate_np = cf.configuration_rate(model, qn, vn)
        np.testing.assert_allclose(rate, rate_np, atol=1e-13)
        worst["rate"] = max(worst["rate"], np.max(np.abs(rate_np - _integrate_fd(model, qn, vn))))
    assert worst["aba"] <= 1e-9, worst
    assert worst["fk"] <= 1e-12, worst
    assert worst["T"] <= 1e-12 and worst["U"] <= 1e-12, worst
    assert worst["rate"] <= 1e-7, worst  # central difference: O(h²) truncation + O(eps/h) round-off


@pytest.mark.parametrize("name", ["rubz_chain", "hyq_ff", "mixed"])
def test_euler_step_is_pin_integrate_to_second_order(name):
    """q + dt dq/dt deviates from pin.integrate by O(dt²), and the symbolic ABA at that slightly
    non-unit q is pin.aba at its normalised copy (the transform divides by the block norms)."""
    model = _model(name)
    _, f = _functions(model)
    data = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        qn, vn, tn = _random_state(model, rng)
        rate = cf.configuration_rate(model, qn, vn)
        errs = [np.max(np.abs(qn + dt * rate - pin.integrate(model, qn, vn * dt))) for dt in (1e-2, 5e-3)]
        assert 3.5 < errs[0] / errs[1] < 4.5, errs
        q_euler = qn + 0.05 * rate  # unit blocks off by ~1e-3
        drift = [abs(np.linalg.norm(q_euler[s:s + n]) - 1.0) for s, n in cf.unit_groups(model)]
        assert max(drift) > 1e-5
        a = np.array(f(q_euler, vn, tn)[0]).ravel()
        a_ref = pin.aba(model, data, cf.normalize_configuration(model, q_euler), vn, tn)
        assert np.max(np.abs(a - a_ref)) <= 1e-9 * max(1.0, np.max(np.abs(a_ref)))


def test_joint_table_kinds_and_widths():
    table = joint_table(_mixed())
    assert [(j.kind, j.nq, j.nv) for j in table] == [("FF", 7, 6), ("RUB", 2, 1), ("RUB", 2, 1), ("S", 4, 3),
                                                     ("R", 1, 1), ("FF", 7, 6), ("P", 1, 1)]
    cont = joint_table(pin.buildModelFromXML(CONTINUOUS))
    assert [j.aligned for j in cont] == ["Y", None]
    np.testing.assert_allclose(cont[1].axis, [0.0, 0.6, 0.8], atol=1e-15)


def test_unit_groups_and_normalize_configuration():
    model = _mixed()
    groups = cf.unit_groups(model)
    assert groups == [(3, 4), (7, 2), (9, 2), (11, 4), (19, 4)]
    rng = np.random.default_rng(0)
    q = rng.normal(size=model.nq)
    qn = cf.normalize_configuration(model, q)
    np.testing.assert_allclose(qn, pin.normalize(model, q), atol=1e-15)
    for s, n in groups:
        assert abs(np.linalg.norm(qn[s:s + n]) - 1.0) < 1e-15
    others = np.setdiff1d(np.arange(model.nq), np.concatenate([np.arange(s, s + n) for s, n in groups]))
    np.testing.assert_array_equal(qn[others], q[others])
    np.testing.assert_allclose(cf.normalize_configuration(model, qn), qn, rtol=0, atol=1e-15)  # idempotent
    assert cf.unit_groups(pin.buildModelFromXML(LEG)) == []
    q[7:9] = 0.0
    with pytest.raises(StateError, match="joint 'j1'.*q\\[7:9\\]"):
        cf.normalize_configuration(model, q)
    with pytest.raises(StateError, match=r"q has shape \(3,\); expected \(24,\)"):
        cf.configuration_rate(model, np.zeros(3), np.zeros(model.nv))


def test_fingerprint_sees_the_new_joint_kinds():
    cont = pin.buildModelFromXML(CONTINUOUS)
    bounded = pin.buildModelFromXML(CONTINUOUS.replace('type="continuous"', 'type="revolute"').replace(
        "</joint>", '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'))
    assert model_fingerprint(cont) != model_fingerprint(bounded)
    ff = pin.buildModelFromXML(LEG, pin.JointModelFreeFlyer())
    sph = pin.buildModelFromXML(LEG, pin.JointModelSpherical())
    assert len({model_fingerprint(ff), model_fingerprint(sph), model_fingerprint(pin.buildModelFromXML(LEG))}) == 3


MIMIC = _urdf(
    '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>'
    '<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>'
    '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.5 0 0"/>'
    '<axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>'
    '<mimic joint="j1" multiplier="2" offset="0.1"/></joint>',
    [("l1", "0.25 0 0", 1.0), ("l2", "0.25 0 0", 1.0)])


def test_unsupported_joints_are_named():
    planar = pin.buildModelFromXML(LEG, pin.JointModelPlanar())
    with pytest.raises(ModelError, match=r"joint 'root_joint' is a JointModelPlanar \(nq=4, nv=3\).*'reference'"):
        SymbolicRobot(planar)
    with pytest.raises(ModelError, match="joint 'root_joint' is a JointModelPlanar"):
        cf.configuration_rate(planar, np.zeros(planar.nq), np.zeros(planar.nv))
    # Pinocchio 4 builds a mimic joint with nq == nv == 0 (it reuses j1's coordinate) and pin.aba
    # refuses such a model, so the symbolic ABA refuses it too
    mimic = pin.buildModelFromXML(MIMIC, mimic=True)
    assert mimic.joints[2].shortname() == "JointModelMimic" and (mimic.joints[2].nq, mimic.joints[2].nv) == (0, 0)
    with pytest.raises(ModelError, match=r"joint 'j2' is a JointModelMimic \(nq=0, nv=0\) \(pin.aba refuses"):
        joint_table(mimic)
    assert cf.unit_groups(mimic) == []
    np.testing.assert_array_equal(cf.configuration_rate(mimic, [0.3], [0.5]), [0.5])
