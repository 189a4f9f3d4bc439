"""Whole robots (issue 12, items 3-4): continuous and mimic joints simulate in both engines, and the
hydraulic quadruped stands on its own legs.

- double_pendulum_continuous (example-robot-data, nq = 4, nv = 2): both engines agree state by state and
  the unit pairs stay on the circle.
- A URDF <mimic> joint follows its joint through the coupling (a soft equality constraint); without it
  the joint hangs free.
- hyq_floating on four penalty contacts under joint position control: from the contact-balanced start it
  stays put to numerical precision; from a disturbed start it settles, base height drift ≤ 1 cm, no foot
  slipping more than 5 mm, in both engines. A squat tracks its targets.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_floating_base import MIMIC_URDF, _pendulum_sidecar

import hydropin as hp
from hydropin.apps.quadruped import HYQ_FEET, hyq, leg_controller, squat_targets
from hydropin.physics.plant.elements import elements_of
from hydropin.physics.plant.environment import MimicCoupling


def test_continuous_pendulum_in_both_engines(tmp_path):
    robot = hp.load_robot(_pendulum_sidecar(tmp_path))
    assert (robot.nq, robot.nv) == (4, 2)
    x0 = robot.rest_state(strict=False)
    te = np.linspace(0, 0.3, 31)
    runs = [hp.simulate(robot, x0, 0.3, hp.inputs.sine([2e-5, -3e-5], 5.0), engine=e, method="RK45", rtol=1e-10,
                        t_eval=te) for e in ("reference", "compiled")]
    assert np.max(np.abs(runs[0].q - runs[1].q)) < 1e-9
    assert np.max(np.abs(runs[0].v - runs[1].v)) < 1e-7 * max(1.0, np.abs(runs[0].v).max())
    for tr in runs:
        pairs = tr.q.reshape(-1, 2, 2)
        np.testing.assert_allclose(np.linalg.norm(pairs, axis=2), 1.0, atol=1e-8)   # (cos, sin) stays a unit pair
        assert np.ptp(np.arctan2(pairs[:, 1, 1], pairs[:, 1, 0])) > 1e-3            # and the joint moved


def test_mimic_joint_follows_its_joint(tmp_path):
    path = tmp_path / "mimic2.urdf"
    path.write_text(MIMIC_URDF, encoding="utf-8")
    robot = hp.load_robot(path)
    assert any(isinstance(e, MimicCoupling) for e in elements_of(robot))
    q0 = np.array([0.1, 0.2])
    x0 = robot.rest_state(q0, strict=False)
    te = np.linspace(0, 0.5, 51)
    runs = [hp.simulate(robot, x0, 0.5, hp.inputs.step(1e-2), engine=e, method="RK45", rtol=1e-9, t_eval=te,
                        warn=False) for e in ("reference", "compiled")]
    assert np.max(np.abs(runs[0].q - runs[1].q)) < 1e-8
    e = runs[1].q[:, 1] - 2.0 * runs[1].q[:, 0]
    assert np.ptp(runs[1].q[:, 0]) > 0.005                 # the driven joint moved
    assert np.max(np.abs(e)) < 2e-3                        # and the mimic joint with it (2 x, soft constraint)
    free = robot.with_environment(MimicCoupling(enabled=False))
    tr = hp.simulate(free, free.rest_state(q0, strict=False), 0.5, hp.inputs.step(1e-2), engine="compiled",
                     method="RK45", rtol=1e-9, t_eval=te, warn=False)
    assert np.max(np.abs(tr.q[:, 1] - 2.0 * tr.q[:, 0])) > 10 * np.max(np.abs(e))   # uncoupled: it drifts off


def _feet(robot, q):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, pin.normalize(robot.model, q))
    return np.array([data.oMf[robot.model.getFrameId(f)].translation for f in HYQ_FEET])


def _slip(robot, traj):
    f0 = _feet(robot, traj.q[0])
    return max(float(np.max(np.linalg.norm((_feet(robot, q) - f0)[:, :2], axis=1))) for q in traj.q)


STIFF = {"reference": "Radau", "compiled": "ROS23"}


@pytest.fixture(scope="module")
def stance():
    try:
        return hyq()
    except hp.HydropinError as exc:
        pytest.skip(f"hyq_floating unavailable: {exc}")


def test_hyq_balanced_start_stays_put(stance):
    """The contact-balanced start is a static equilibrium of the whole model: 2 s without motion."""
    for engine in ("reference", "compiled"):
        tr = hp.simulate(stance.robot, stance.state, 2.0, controller=leg_controller(stance), engine=engine,
                         method=STIFF[engine], rtol=1e-6, t_eval=np.linspace(0, 2, 21))
        assert np.max(np.abs(tr.v)) < 1e-6, engine
        assert np.ptp(tr.q[:, 2]) < 1e-6, engine


def test_hyq_stands_from_a_disturbed_start(stance):
    """Dropped from 1 mm above its standing height, knee chamber pressures 10 % off the balance: the stance
    lands and settles; base height drift ≤ 1 cm and no foot slips more than 5 mm over 2 s, in both engines
    (which agree)."""
    s = stance.state
    pc = s.p_cap.copy()
    knees = [i for i, n in enumerate(stance.robot.cylinder_names) if "kfe" in n]
    pc[knees] *= 1.1
    q = s.q.copy()
    q[2] += 0.001
    start = stance.robot.state(q, s.v, pc, s.p_head)
    ctrl = leg_controller(stance)
    te = np.linspace(0, 2.0, 201)
    runs = {}
    for engine in ("reference", "compiled"):
        tr = hp.simulate(stance.robot, start, 2.0, controller=ctrl, engine=engine, method=STIFF[engine], rtol=1e-6,
                         t_eval=te)
        runs[engine] = tr
        assert np.max(np.abs(tr.q[:, 2] - s.q[2])) < 0.01, engine
        assert _slip(stance.robot, tr) < 0.005, engine
        assert np.ptp(tr.q[:, 2]) > 1e-4, engine                 # it did move: a real disturbance
        assert np.max(np.abs(tr.v[-1])) < 5e-3, engine           # and (nearly) came to rest
    assert np.max(np.abs(runs["reference"].q - runs["compiled"].q)) < 1e-3


def test_hyq_squat_tracks(stance):
    ctrl = leg_controller(stance, squat_targets(stance, knee=0.2, period=1.0))
    tr = hp.simulate(stance.robot, stance.state, 1.5, controller=ctrl, engine="compiled", method="ROS23", rtol=1e-6,
                     t_eval=np.linspace(0, 1.5, 151), warn=False)
    model = stance.robot.model
    iq = [model.joints[model.getJointId(n)].idx_q for n in stance.driven_joints]
    assert np.max(np.abs(tr.q[:, iq] - tr.target)) < 0.02      # 10 % of the knee's 0.2 rad
    assert np.ptp(tr.q[:, 2]) > 0.03                             # the trunk went down and up
    assert abs(tr.q[-1, 2] - tr.q[0, 2]) < 2e-3
    assert _slip(stance.robot, tr) < 0.01


@pytest.mark.slow
def test_panda_fingers_follow_their_mimic(tmp_path):
    """example-robot-data's panda: panda_finger_joint2 mimics panda_finger_joint1 (multiplier 1); with the
    coupling on by default, a finger moved by a joint servo carries the other with it, in both engines."""
    from conftest import HAVE_ERD
    from test_compiled import PANDA_SIDECAR

    if not HAVE_ERD:
        pytest.skip("example-robot-data not installed")
    path = tmp_path / "panda.hydro.toml"
    path.write_text(PANDA_SIDECAR)
    robot = hp.load_robot(path)
    assert any(isinstance(e, MimicCoupling) for e in elements_of(robot))
    servo = hp.environment.joint_servo(["panda_finger_joint1"], kp=200.0, kd=5.0, reference=[0.03])
    robot = robot.with_environment(servo)
    model = robot.model
    i1, i2 = (model.joints[model.getJointId(n)].idx_q for n in ("panda_finger_joint1", "panda_finger_joint2"))
    x0 = robot.rest_state(strict=False)
    runs = [hp.simulate(robot, x0, 0.3, engine=e, method=STIFF[e], rtol=1e-8, t_eval=np.linspace(0, 0.3, 31),
                        warn=False) for e in ("reference", "compiled")]
    assert np.max(np.abs(runs[0].q - runs[1].q)) < 1e-6
    tr = runs[1]
    assert tr.q[-1, i1] > 0.01                                       # the servo opened finger 1
    assert np.max(np.abs(tr.q[:, i2] - tr.q[:, i1])) < 1e-3          # finger 2 came along
