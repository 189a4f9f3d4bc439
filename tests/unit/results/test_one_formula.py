"""One formula each: the joint-type table, the rod force, the endpoint force and the validity thresholds,
each checked against its definition and against every place that uses it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.design.constraints import BUILTIN_CONSTRAINTS
from hydropin.design.fastkin import endpoint_forces
from hydropin.errors import ModelError
from hydropin.physics.batch_kinematics import BatchKinematics
from hydropin.physics.configuration import JOINT_KINDS, joint_axis, joint_kind, joint_kind_name
from hydropin.physics.hydraulics import rod_force
from hydropin.results.derived import trajectory_from_states
from hydropin.results.plotting import joint_kinds
from hydropin.results.validity import OVERPRESSURE_FACTOR, find_problems, limits, vapour_threshold

_AXIS = np.array([0.0, 0.6, 0.8])
_JOINTS = {
    **{f"JointModel{k}{a}": getattr(pin, f"JointModel{k}{a}")() for k in ("R", "P", "RUB") for a in "XYZ"},
    "JointModelRevoluteUnaligned": pin.JointModelRevoluteUnaligned(_AXIS),
    "JointModelPrismaticUnaligned": pin.JointModelPrismaticUnaligned(_AXIS),
    "JointModelFreeFlyer": pin.JointModelFreeFlyer(),
    "JointModelSpherical": pin.JointModelSpherical(),
}
_UNALIGNED_CONTINUOUS = """<robot name="c"><link name="a"/>
<link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
<link name="c"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
<joint name="j1" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0.6 0.8"/></joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.3 0 0.1" rpy="0.1 0.2 0"/>
<axis xyz="0.8 0 0.6"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""


@pytest.mark.parametrize("short", sorted(_JOINTS))
def test_the_table_is_pinocchio(short):
    model = _model_of(_JOINTS[short])
    joint = model.joints[1]        # as every caller meets joints: a model's
    info = JOINT_KINDS[short]
    assert joint.shortname() == short and joint_kind(joint) == info
    assert (joint.nq, joint.nv) == (info.nq, info.nv) and joint_kind_name(short) == info.kind
    axis = joint_axis(joint)
    if info.kind in ("free", "spherical"):
        assert axis is None
        return
    data = joint.createData()
    joint.calc(data, pin.neutral(model))
    S = np.asarray(data.S).ravel()
    np.testing.assert_array_equal(S[:3] if info.kind == "prismatic" else S[3:], axis)   # the motion subspace


def _model_of(joint):
    model = pin.Model()
    model.addJoint(0, joint, pin.SE3.Identity(), "j")
    return model


def test_unknown_joints_and_the_kinds_of_q_entries():
    assert joint_kind(pin.JointModelPlanar()) is None and joint_kind_name("JointModelPlanar") == "Planar"
    with pytest.raises(ModelError, match="JointModelPlanar"):
        joint_axis(_model_of(pin.JointModelPlanar()).joints[1])
    model = pin.Model()
    for i, short in enumerate(("JointModelFreeFlyer", "JointModelPY", "JointModelRUBZ", "JointModelRevoluteUnaligned")):
        model.addJoint(i, _JOINTS[short], pin.SE3.Identity(), f"j{i}")
    assert joint_kinds(model) == ["prismatic"] * 3 + ["unit"] * 4 + ["prismatic", "unit", "unit", "revolute"]


def test_batched_kinematics_of_an_unaligned_continuous_joint(rng):
    """The table's axis serves the batched kinematics too (it refused this joint before the table)."""
    model = pin.buildModelFromXML(_UNALIGNED_CONTINUOUS)
    assert model.joints[1].shortname() == "JointModelRevoluteUnboundedUnaligned"
    robot = type("R", (), {"model": model, "end_effector_id": None})()
    kin = BatchKinematics(robot)
    Q = np.stack([pin.randomConfiguration(model) for _ in range(8)])
    R, p = kin.placements(Q)
    data = model.createData()
    for k, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        for j in (1, 2):
            np.testing.assert_allclose(R[j][k], data.oMi[j].rotation, atol=1e-14)
            np.testing.assert_allclose(p[j][k], data.oMi[j].translation, atol=1e-14)


def test_rod_force_is_what_every_force_is_made_of(paper):
    tr = hp.simulate(paper, paper.rest_state(), 0.02, hp.inputs.sine(1e-3, 20.0), t_eval=np.linspace(0, 0.02, 11))
    ref = trajectory_from_states(paper, tr.t, tr.states, inputs=hp.inputs.sine(1e-3, 20.0))
    p = paper.params
    assert np.array_equal(rod_force(p, ref.p_cap, ref.p_head), p.cap_area * ref.p_cap - p.head_area * ref.p_head)
    # the ideal circuit's cylinder force: the rod force minus viscous friction, bit for bit
    assert np.array_equal(ref.force, rod_force(p, ref.p_cap, ref.p_head) - p.viscous_friction * ref.xdot)
    # and the same expression in generated code
    ca = pytest.importorskip("casadi")
    pc, ph, a, b = (ca.SX.sym(n) for n in ("pc", "ph", "a", "b"))
    assert str(rod_force(type("P", (), {"cap_area": a, "head_area": b}), pc, ph)) == str(a * pc - b * ph)


@pytest.mark.parametrize("name", ["paper_2dof", "excavator_3dof"])
def test_endpoint_force_of_raw_states_is_the_trajectorys(name):
    robot = hp.load_robot(name)
    tr = hp.simulate(robot, robot.rest_state(strict=False), 0.1, hp.inputs.step(1e-3), engine="compiled",
                     t_eval=np.linspace(0, 0.1, 51), warn=False)
    F = endpoint_forces(robot, tr.states, tr.representation)
    np.testing.assert_allclose(F, tr.ee_force, rtol=0, atol=1e-13 * np.abs(tr.ee_force).max())


def test_limits_hold_what_the_checks_read(paper):
    lim = limits(paper)
    assert lim is limits(paper) and lim.relief is None and lim.supply_sag is None
    assert lim.overpressure() == OVERPRESSURE_FACTOR * paper.fluid.supply_pressure
    assert lim.overpressure(3e7) == OVERPRESSURE_FACTOR * 3e7 and lim.vapour == vapour_threshold(paper.fluid)
    pumped = paper.with_fluid(pump_flow=1e-3, relief_pressure=7e6)
    assert limits(pumped).overpressure(1e9) == OVERPRESSURE_FACTOR * 7e6
    assert limits(pumped).supply_sag == 0.5 * pumped.fluid.supply_pressure
    np.testing.assert_array_equal(lim.half_stroke, 0.5 * paper.params.stroke)
    assert not lim.q_low.flags.writeable


def test_constraints_and_warnings_share_each_threshold(paper):
    """At a threshold exactly, the constraint is met (g = 0) and no warning is issued; one float beyond,
    g > 0 and the warning comes: the two read one definition."""
    tr = hp.simulate(paper, paper.rest_state(), 0.02, None, engine="compiled", t_eval=np.linspace(0, 0.02, 11))
    lim = limits(paper)
    j = int(np.flatnonzero(lim.limited)[0])
    cases = []
    for beyond in (False, True):
        edge = lim.q_high[j] if not beyond else np.nextafter(lim.q_high[j], np.inf)
        q = tr.q.copy()
        q[5, j] = edge
        cases.append(("joint_limits", "joint_limit", dataclasses.replace(tr, q=q)))
        top = lim.overpressure() if not beyond else np.nextafter(lim.overpressure(), np.inf)
        p = tr.p_cap.copy()
        p[5, 0] = top
        cases.append(("overpressure", "overpressure", dataclasses.replace(tr, p_cap=p)))
        low = lim.vapour if not beyond else np.nextafter(lim.vapour, -np.inf)
        p = tr.p_head.copy()
        p[5, 1] = low
        cases.append(("cavitation", "cavitation", dataclasses.replace(tr, p_head=p)))
    for k, (constraint, cause, moved) in enumerate(cases):
        beyond = k >= 3
        g = BUILTIN_CONSTRAINTS[constraint](paper, moved)
        found = {f.cause for f in find_problems(paper, moved.t, moved.q, moved.x, moved.p_cap, moved.p_head,
                                                p_supply=moved.p_supply)}
        assert (g > 0) == beyond and (cause in found) == beyond, (constraint, beyond, g, found)
