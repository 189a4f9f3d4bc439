"""The rest state balances what the cylinders can and reports the rest (issue 24, A.4).

Example-robot-data arms carry gravity on joints no cylinder drives (a wrist, the fingers): the default
``rest_state()`` returns the least-squares balance with that load as ``State.residual``, warned once, the same
in the API and the CLI; ``strict=True`` refuses it; degenerate cylinders (a zero moment arm) stay refused.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from conftest import erd_param

import hydropin as hp
from hydropin import errors
from hydropin.physics.plant.environment import joint_servo

ARMS = [erd_param("panda_3cyl"), erd_param("ur5")]


def _independent_residual(robot, state) -> np.ndarray:
    """g(q) − Gᵀ f from Pinocchio's gravity and the moment arms, with f from the state's pressures."""
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), state.q)
    G = hp.cylinder_kinematics(robot, state.q).G
    f = state.p_cap * robot.params.cap_area - state.p_head * robot.params.head_area
    return g - G.T @ f


def _recorded(call):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = call()
    return out, [str(w.message) for w in caught if issubclass(w.category, errors.HydropinWarning)]


@pytest.mark.parametrize("name", ARMS)
def test_default_rest_state_holds_what_the_cylinders_can(name):
    hp.clear_caches()
    robot = hp.load_robot(name)
    rest, texts = _recorded(robot.rest_state)
    resid = _independent_residual(robot, rest)
    np.testing.assert_allclose(rest.residual, resid, atol=1e-9 * max(1.0, np.abs(resid).max()))
    G = hp.cylinder_kinematics(robot, rest.q).G
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), rest.q)
    driven = np.abs(G).max(axis=0) > 0
    # the balance is the least-squares one (normal equations: the residual is orthogonal to what the cylinders
    # can push), and a joint no cylinder reaches keeps its whole gravity load
    assert np.abs(G @ resid).max() < 1e-9 * max(1.0, np.abs(g).max()) * np.abs(G).max()
    np.testing.assert_allclose(resid[~driven], g[~driven], atol=1e-12)
    loaded = np.flatnonzero(np.abs(resid) > 1e-6)
    assert loaded.size and (~driven[loaded]).any()
    # reported once, naming each loaded joint
    assert len(texts) == 1 and "State.residual" in texts[0]
    names = [robot.model.names[robot.model.joints[j].id] for j in range(1, robot.model.njoints)
             if any(robot.model.joints[j].idx_v == i for i in loaded)]
    assert names and all(f"'{n}'" in texts[0] for n in names)
    _, again = _recorded(robot.rest_state)
    assert again == []   # once per robot model
    with pytest.raises(errors.StateError, match="cannot balance the static load"):
        robot.rest_state(strict=True)
    # state() and the explicit least squares agree with the default
    np.testing.assert_allclose(robot.rest_state(strict=False).p_cap, rest.p_cap)
    np.testing.assert_allclose(robot.state().p_cap, rest.p_cap)


@pytest.mark.parametrize("name", ARMS)
def test_residual_at_other_postures_and_with_a_force(name):
    robot = hp.load_robot(name)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = robot.q_nominal + rng.uniform(-0.05, 0.05, robot.nq)
        rest = _recorded(lambda q=q: robot.rest_state(q))[0]
        np.testing.assert_allclose(rest.residual, _independent_residual(robot, rest), atol=1e-8)
    d = np.array([0.0, 0.0, -5.0])
    rest = _recorded(lambda: robot.rest_state(external_force=d))[0]
    data = robot.model.createData()
    frame = robot.end_effector_id
    pin.computeJointJacobians(robot.model, data, rest.q)
    pin.updateFramePlacements(robot.model, data)
    J = pin.getFrameJacobian(robot.model, data, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
    np.testing.assert_allclose(rest.residual, _independent_residual(robot, rest) - J.T @ d, atol=1e-8)


@pytest.mark.parametrize("name", ARMS)
def test_a_joint_servo_with_the_residual_holds_the_arm(name):
    """The residual is exactly what a servo must add: with it as feed-forward the accelerations at rest are 0,
    and a robot whose servo covers the joints is not warned about."""
    hp.clear_caches()
    robot = hp.load_robot(name)
    rest = _recorded(robot.rest_state)[0]
    model = robot.model
    held = [str(model.names[j]) for j in range(1, model.njoints)
            if model.joints[j].nv == 1 and abs(rest.residual[model.joints[j].idx_v]) > 1e-6]
    iv = [model.joints[model.getJointId(n)].idx_v for n in held]
    f = rest.p_cap * robot.params.cap_area - rest.p_head * robot.params.head_area
    G = hp.cylinder_kinematics(robot, rest.q).G
    tau = np.zeros(robot.nv)
    tau[iv] = rest.residual[iv]
    data = model.createData()
    a_held = pin.aba(model, data, rest.q, np.zeros(robot.nv), G.T @ f + tau)
    a_free = pin.aba(model, data, rest.q, np.zeros(robot.nv), G.T @ f)
    assert np.abs(a_held).max() < 1e-6 * max(1.0, np.abs(a_free).max())
    assert np.abs(a_free).max() > 1e-3   # without it the arm sinks
    hp.clear_caches()
    servoed = robot.with_environment(joint_servo(held, kp=100.0, kd=1.0, feedforward=rest.residual[iv]))
    s, texts = _recorded(servoed.rest_state)
    assert texts == [] and np.allclose(s.residual, rest.residual)


def test_degenerate_cylinders_stay_refused(paper):
    """A zero moment arm leaves a load on the joint the cylinder was meant to carry: refused by default."""
    flat = paper.replace_cylinder(1, rod_point=(0.0, 0.0, 0.0))
    with pytest.raises(errors.StateError, match="cannot balance the static load.*zero moment arm"):
        flat.rest_state()
    assert _recorded(lambda: flat.rest_state(strict=False))[0].residual is not None
    # a full robot is balanced exactly whatever `strict` says: the same kept state
    for strict in (None, True, False):
        np.testing.assert_allclose(paper.rest_state(strict=strict).residual, 0.0, atol=1e-9)


def test_cli_starts_from_the_api_rest_state(tmp_path):
    from conftest import HAVE_ERD

    if not HAVE_ERD:
        pytest.skip("example-robot-data is not installed")
    from hydropin.apps.cli import main

    out = tmp_path / "run.npz"
    assert main(["-q", "simulate", "ur5", "--duration", "0.001", "--samples", "3", "--engine", "reference",
                 "--method", "RK4", "--dt", "1e-4", "--out", str(out)]) == 0
    tr = hp.Trajectory.load(out)
    rest = _recorded(hp.load_robot("ur5").rest_state)[0]
    np.testing.assert_allclose(tr.p_cap[0], rest.p_cap, rtol=1e-12)
