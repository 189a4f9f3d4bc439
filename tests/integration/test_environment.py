"""Environment loads (issue 12, item 2): contacts, springs, joint limits, payloads and gravity.

- A tip pushing on a wall at stall: the penalty contact's static force equals the stall force mapped
  through the kinematics, J_e^{-T} Gᵀ f (with gravity: minus g(q)), from Pinocchio and finite
  differences here (≤ 1 %), in both engines.
- The loads' power vᵀ τ_loads closes the energy balance exactly.
- A joint driven into its limit stays within the documented penetration; without the limit it does not.
- A payload and a changed gravity are seen by both engines exactly as by Pinocchio.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.engines.compiled.engine import get_kernel
from hydropin.engines.reference import ReferenceRHS
from hydropin.physics.plant.environment import LIMIT_PENETRATION
from hydropin.physics.schema import pack_params

#: Stiff contacts and limits: the L-stable method of each engine (explicit ones take 10⁵ steps here).
STIFF = {"reference": "Radau", "compiled": "ROS23"}


def _frame_position(robot, frame, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.model.getFrameId(frame)].translation)


def _fd(fn, q, eps=1e-7):
    """Central-difference Jacobian of fn at q (nq == nv here)."""
    cols = [(np.atleast_1d(fn(q + eps * e)) - np.atleast_1d(fn(q - eps * e))) / (2 * eps) for e in np.eye(q.size)]
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_wall_contact_holds_the_stall_force(engine, gravity):
    # the valve root's linear zone: near stall the exact √Δp has an infinite slope and every method crawls
    robot = hp.load_robot("arm_1dof").with_fluid(valve_regularization=1e4)
    if not gravity:
        robot = robot.with_gravity((0.0, 0.0, 0.0))
    tip = robot.end_effector
    q0 = robot.q_nominal
    z_wall = _frame_position(robot, tip, q0)[2]        # touching at the start
    k_wall = 1e6
    wall = hp.environment.wall(tip, normal=(0, 0, -1), origin=(0, 0, z_wall), stiffness=k_wall, damping=2e3)
    x0 = robot.rest_state(q0) if gravity else robot.state(q0, p_cap=[3e6], p_head=[3e6 * 7e-4 / 5.4e-4])
    tr = hp.simulate(robot, x0, 2.0, hp.inputs.step(5e-3), environment=wall, engine=engine, method=STIFF[engine],
                     rtol=1e-8, t_eval=np.linspace(0, 2, 201))
    q = tr.q[-1]
    assert np.max(np.abs(tr.v[-1])) < 1e-3                          # (nearly) at rest against the wall
    p = robot.params
    stall = p.cap_area * robot.fluid.supply_pressure - p.head_area * robot.fluid.tank_pressure  # p+ = p_s, p− = p_t
    np.testing.assert_allclose(tr.force[-1], stall, rtol=0.01)
    f = tr.force[-1]
    # independent: G from the lengths' finite differences, J_e from the tip's, g from Pinocchio's RNEA
    G = _fd(lambda qq: hp.cylinder_kinematics(robot, qq).l, q)            # (m, nv)
    Je = _fd(lambda qq: _frame_position(robot, tip, qq), q)               # (3, nv)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
    n = np.array([0.0, 0.0, -1.0])
    F_balance = float((g - G.T @ f)[0] / (Je.T @ n)[0])                   # J_cᵀ n F_n + Gᵀ f − g = 0
    delta = _frame_position(robot, tip, q)[2] - z_wall
    F_contact = k_wall * delta                                             # the penalty law at rest
    assert F_contact > 0
    assert abs(F_contact - F_balance) <= 0.01 * abs(F_balance)
    if not gravity:   # the endpoint force of the cylinders, J_e^{-T} Gᵀ f (a 1-DOF arm: along the wall normal)
        assert abs(F_contact - float((G.T @ f)[0] / -(Je.T @ n)[0])) <= 0.01 * F_contact


def test_loads_close_the_power_balance():
    """Spring and penalty contact with friction on paper_2dof: H(t) − H(0) = ∫ Σ P dt, power_loads included
    (without it the residual is large)."""
    robot = hp.load_robot("paper_2dof")
    tip = robot.end_effector
    pos = _frame_position(robot, tip, robot.q_nominal)
    loads = [hp.environment.spring(tip, stiffness=(2e4, 0, 5e3), damping=(50, 0, 20)),
             hp.environment.wall(tip, normal=(-1, 0, 0), origin=pos + np.array([0.004, 0, 0]), stiffness=5e5,
                                 damping=500, friction=0.5, slip_velocity=1e-2)]
    t = np.linspace(0.0, 0.1, 4001)
    for engine in ("reference", "compiled"):
        tr = hp.simulate(robot, robot.rest_state(), 0.1, hp.inputs.sine(4e-4, 20), environment=loads, engine=engine,
                         method="DOP853" if engine == "reference" else "RK45", rtol=1e-10, t_eval=t)
        P = tr.total_power
        work = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(t))])
        scale = np.sum(0.5 * (np.abs(P[1:]) + np.abs(P[:-1])) * np.diff(t))
        assert np.max(np.abs(tr.energy - tr.energy[0] - work)) < 1e-5 * scale, engine
        without = work - np.concatenate([[0.0], np.cumsum(0.5 * (tr.power_loads[1:] + tr.power_loads[:-1])
                                                          * np.diff(t))])
        assert np.max(np.abs(tr.energy - tr.energy[0] - without)) > 100 * 1e-5 * scale
        assert np.max(np.abs(tr.power_loads)) > 0


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_joint_limit_keeps_a_driven_joint_inside(engine):
    robot = hp.load_robot("arm_1dof").with_fluid(valve_regularization=1e4)
    model = robot.model.copy()
    model.upperPositionLimit[0] = 0.002
    limited = dataclasses.replace(robot, model=model)
    free = limited.with_joint_limits(False)
    u = hp.inputs.step(5e-3)            # the valve wide open: the cylinder pushes up to its stall force
    te = np.linspace(0, 1.0, 201)
    with pytest.warns(hp.HydropinWarning, match="limit torque holds it there"):
        tr = hp.simulate(limited, limited.rest_state(), 1.0, u, engine=engine, method=STIFF[engine], rtol=1e-8,
                         t_eval=te)
    assert tr.q[:, 0].max() <= 0.002 + 1.5 * LIMIT_PENETRATION
    assert tr.q[-1, 0] > 0.002                          # pressed against the limit, not bounced off
    assert tr.force[-1, 0] > 0.5 * robot.params.cap_area[0] * robot.fluid.supply_pressure   # and pushing hard
    tr_free = hp.simulate(free, free.rest_state(), 1.0, u, engine=engine, method=STIFF[engine], rtol=1e-8, t_eval=te,
                          warn=False)
    assert tr_free.q[:, 0].max() > 0.002 + 5 * LIMIT_PENETRATION


def test_joint_limit_torque_by_hand():
    robot = hp.load_robot("arm_1dof")
    model = robot.model.copy()
    model.upperPositionLimit[0] = 0.05
    model.lowerPositionLimit[0] = -0.05
    r = dataclasses.replace(robot, model=model).with_joint_limits(True, stiffness=1e5, damping=200.0, transition=1e-3)
    P = pack_params(r)
    x = r.rest_state().vector(r)
    free = dataclasses.replace(robot, model=model).with_joint_limits(False)
    kern = get_kernel(r, "pressure").impl
    for q, v, want in ((0.06, 0.0, -1e5 * 0.01), (0.06, 0.3, -(1e5 * 0.01 + 200 * 0.3)), (0.0505, 0.3,
                       -(1e5 * 5e-4 + 200 * 0.3 * 0.5)), (0.06, -50.0, 0.0), (-0.07, 0.1, 1e5 * 0.02 - 200 * 0.1),
                       (0.01, 1.0, 0.0)):
        xx = x.copy()
        xx[0], xx[1] = q, v
        M = pin.crba(model, model.createData(), np.array([q]))[0, 0]
        a_free = ReferenceRHS(free, "pressure", None)(0.0, xx)[1]
        a_ref = ReferenceRHS(r, "pressure", None, params=P)(0.0, xx)[1]
        a_c = kern.eval_rhs(xx, np.zeros(1), P)[1]
        assert a_ref - a_free == pytest.approx(want / M, rel=1e-9, abs=1e-12)
        assert a_c - a_free == pytest.approx(want / M, rel=1e-9, abs=1e-9)


def test_payload_and_gravity_match_pinocchio():
    robot = hp.load_robot("paper_2dof")
    heavy = robot.with_payload(2.5, robot.end_effector, point=(0.0, 0.0, 0.01), inertia=np.diag([1e-3, 2e-3, 3e-3]))
    moon = robot.with_gravity((0.0, 0.0, -1.62))
    x = robot.rest_state().vector(robot)
    x[2:4] = (0.3, -0.2)
    for r in (heavy, moon):
        q, v = x[:2], x[2:4]
        a_pin = pin.aba(r.model, r.model.createData(), q, v, np.zeros(2) + ReferenceRHS(r, "pressure", None)
                        .evaluate(0.0, x).tau)
        a_ref = ReferenceRHS(r, "pressure", None)(0.0, x)[2:4]
        a_c = get_kernel(r, "pressure").impl.eval_rhs(x, np.zeros(2), pack_params(r))[2:4]
        np.testing.assert_allclose(a_ref, a_pin, rtol=1e-12)
        np.testing.assert_allclose(a_c, a_pin, rtol=1e-9)
    # the payload by hand: a point mass at the tip (plus its inertia) on the last link
    data = robot.model.createData()
    M0 = pin.crba(robot.model, data, x[:2])
    M1 = pin.crba(heavy.model, heavy.model.createData(), x[:2])
    pin.computeJointJacobians(robot.model, data, x[:2])
    fid = robot.model.getFrameId(robot.end_effector)
    pin.updateFramePlacements(robot.model, data)
    J = pin.getFrameJacobian(robot.model, data, fid, pin.ReferenceFrame.LOCAL)
    off = np.array([0.0, 0.0, 0.01])
    Jp = J[:3] - np.cross(off, J[3:].T).T       # velocity of the offset point, frame axes
    I = np.diag([1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(M1 - M0, 2.5 * Jp.T @ Jp + J[3:].T @ I @ J[3:], rtol=1e-10, atol=1e-12)
    assert not np.allclose(robot.model.gravity.linear, moon.model.gravity.linear)


def test_environment_errors_name_the_culprit():
    robot = hp.load_robot("paper_2dof")
    with pytest.raises(hp.HydropinError, match="no frame 'hand'"):
        robot.with_environment(hp.environment.contact("hand"))
    with pytest.raises(hp.HydropinError, match="`stiffness` must be a finite number > 0"):
        hp.environment.contact(robot.end_effector, stiffness=-1)
    with pytest.raises(hp.HydropinError, match="`normal` must be a non-zero direction"):
        hp.environment.wall(robot.end_effector, normal=(0, 0, 0), origin=(0, 0, 0))
    with pytest.raises(hp.HydropinError, match="expected loads"):
        robot.with_environment("floor")
    with pytest.raises(hp.HydropinError, match="`mass` must be a positive"):
        robot.with_payload(-1.0, robot.end_effector)
    with pytest.raises(hp.HydropinError, match="not a limited joint"):
        hp.simulate(robot.with_joint_limits(stiffness={"elbow": 1.0}), robot.rest_state(), 0.01)


def test_urdf_joint_friction_in_both_engines(tmp_path):
    """<dynamics friction="F"> becomes τ_f = −F tanh(q̇ / v_f) on that joint (v_f the default), in both engines."""
    from test_floating_base import MIMIC_URDF

    from hydropin.physics.plant.environment import DEFAULT_FRICTION_VELOCITY

    text = MIMIC_URDF.replace('<mimic joint="j1" multiplier="2.0" offset="0.0"/>', '<dynamics friction="5.0"/>')
    path = tmp_path / "fric.urdf"
    path.write_text(text, encoding="utf-8")
    robot = hp.load_robot(path)
    assert np.asarray(robot.model.friction)[1] == 5.0
    free = robot.with_environment(hp.environment.JointFriction(np.zeros(2)))
    P, Pf = pack_params(robot), pack_params(free)
    x = robot.rest_state(np.array([0.1, 0.2]), strict=False).vector(robot)
    kern, kern_f = get_kernel(robot, "pressure").impl, get_kernel(free, "pressure").impl
    M = pin.crba(robot.model, robot.model.createData(), x[:2])
    for v2 in (0.0, 5e-4, -0.3):
        xx = x.copy()
        xx[3] = v2
        tau = np.array([0.0, -5.0 * np.tanh(v2 / DEFAULT_FRICTION_VELOCITY)])
        want = np.linalg.solve(M, tau)
        d_ref = ReferenceRHS(robot, "pressure", None)(0.0, xx)[2:4] - ReferenceRHS(free, "pressure", None)(0.0, xx)[2:4]
        d_c = kern.eval_rhs(xx, np.zeros(1), P)[2:4] - kern_f.eval_rhs(xx, np.zeros(1), Pf)[2:4]
        np.testing.assert_allclose(d_ref, want, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(d_c, want, rtol=1e-9, atol=1e-9)
