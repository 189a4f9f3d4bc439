"""e3 with the tip against a wall (issue 13, item 1): ``[step] wall = true`` / ``StepResponse(wall=True)`` runs the
valve step with the tip blocked by :func:`hydropin.design.problem.tip_wall`. Checked against a direct simulation of
the same robot and wall, in both engines, and against the static balance at the wall: the wall's normal force k δ
equals the force the cylinders exert at the tip beyond gravity and damping, J_eᵀF = Gᵀf − g − D q̇."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.design import DesignProblem, planar_arm_space, space_to_toml
from hydropin.design.problem import StepResponse, rest_state, tip_wall
from hydropin.design.step import STEP_SCORE_AGREEMENT
from hydropin.design.sweep_file import sweep_from_file
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.errors import DesignError
from hydropin.physics.kinematics import cylinder_kinematics

ENGINES = ["reference"] + (["compiled"] if find_compiler() is not None else [])


def _refined_peak(t, y):
    i = int(np.argmax(y))
    if 0 < i < len(y) - 1:
        a, b, c = np.polyfit(t[i - 1:i + 2], y[i - 1:i + 2], 2)
        if a < 0:
            return c - b * b / (4 * a)
    return float(y[i])


@pytest.fixture(scope="module")
def paper():
    return hp.load_robot("paper_2dof")


def test_the_wall_touches_the_tip_and_faces_the_step(paper):
    wall = tip_wall(paper)
    x0 = rest_state(paper)
    free = hp.simulate(paper, x0, 0.01, hp.inputs.step(1e-3), rtol=1e-10, t_eval=np.linspace(0, 0.01, 11))
    assert np.allclose(wall.origin, free.ee_position[0], atol=1e-12)
    assert abs(np.linalg.norm(wall.normal) - 1.0) < 1e-12
    # without the wall the tip would go into it (n·(r − o) < 0) from the first samples on
    assert np.all((free.ee_position[1:] - wall.origin) @ wall.normal < 0)


@pytest.mark.parametrize("engine", ENGINES)
def test_e3_at_the_wall_equals_a_direct_simulation(paper, engine):
    step = StepResponse(wall=True)
    problem = DesignProblem(paper, planar_arm_space(paper), ("e3",), normalize=False, engine=engine, step=step)
    got = problem.nominal_values["e3"]
    robot = paper.with_environment(tip_wall(paper))
    tr = hp.simulate(robot, rest_state(robot), step.duration, hp.inputs.step(step.amplitude), t_eval=step.t_eval(),
                     engine=engine, **step.solver())
    assert got == pytest.approx(_refined_peak(tr.t, np.linalg.norm(tr.ee_force, axis=1)), rel=1e-9)
    free = DesignProblem(paper, planar_arm_space(paper), ("e3",), normalize=False, engine=engine).nominal_values
    assert got > 5 * free["e3"]          # a blocked tip takes the cylinders' force, a free one mostly gravity


def test_engines_agree_at_the_wall(paper):
    if len(ENGINES) < 2:
        pytest.skip("no C compiler")
    # one fixed integrator on both engines: they agree to 1e-6 (auto runs ROS23 on one, Radau on the other)
    vals = [DesignProblem(paper, planar_arm_space(paper), ("e3",), normalize=False, engine=e,
                          step=StepResponse(wall=True, method="RK45")).nominal_values["e3"] for e in ENGINES]
    assert vals[0] == pytest.approx(vals[1], rel=1e-6)
    auto = [DesignProblem(paper, planar_arm_space(paper), ("e3",), normalize=False, engine=e,
                          step=StepResponse(wall=True)).nominal_values["e3"] for e in ENGINES]
    assert auto == pytest.approx(vals, rel=STEP_SCORE_AGREEMENT)   # the default, to its stated agreement


def test_static_balance_at_the_wall(paper):
    """After the step has settled (1 s), the tip rests on the wall, creeping along it at the regularised
    friction's slip speed (mm/s, no acceleration): the wall's normal force k δ + c δ̇ equals the normal component
    of the force the arm exerts, from the joint torques."""
    robot = paper.with_environment(tip_wall(paper))
    wall = robot.elements[-1]
    tr = hp.simulate(robot, rest_state(robot), 1.0, hp.inputs.step(1e-3), rtol=1e-9, t_eval=np.linspace(0, 1, 201),
                     engine=ENGINES[-1])
    q, v = tr.q[-1], tr.v[-1]
    assert np.max(np.abs(np.diff(tr.v[-10:], axis=0))) < 1e-6        # quasi-static: no acceleration
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(robot.end_effector)
    pin.framesForwardKinematics(model, data, q)
    depth = -float(wall.normal @ (data.oMf[fid].translation - wall.origin))
    assert depth > 0
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    ramp = min(depth / wall.transition, 1.0)          # the damping ramps in over the transition depth
    normal_force = wall.stiffness * depth + wall.damping * -float(wall.normal @ (J @ v)) * ramp
    G = cylinder_kinematics(robot, q).G
    p = robot.params
    f = p.cap_area * tr.p_cap[-1] - p.head_area * tr.p_head[-1]
    tau = G.T @ f - pin.computeGeneralizedGravity(model, model.createData(), q) - robot.joint_damping * v
    push = np.linalg.lstsq(J.T, tau, rcond=None)[0]
    assert -float(wall.normal @ push) == pytest.approx(normal_force, rel=1e-3)


def test_e3_at_the_wall_grows_with_the_moment_arms(paper):
    space = planar_arm_space(paper)
    problem = DesignProblem(paper, space, ("e3",), normalize=False, engine=ENGINES[-1], step=StepResponse(wall=True))
    short, long = problem.evaluate_batch(np.array([[0.10, 0.10, 0.15, 0.15], [0.25, 0.25, 0.30, 0.30]]))
    assert long.values["e3"] > 1.3 * short.values["e3"]


def test_wall_in_the_space_file(paper, tmp_path):
    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(planar_arm_space(paper), step={"wall": True, "duration": 0.1}))
    problem, _ = sweep_from_file(path, paper)
    assert problem.step.wall and any(getattr(e, "kind", "") == "contact" for e in problem.robot.elements)
    again = problem.with_options(normalize=False).robot           # the wall is added once, not once per copy
    assert sum(getattr(e, "kind", "") == "contact" for e in again.elements) == 1
    path.write_text(space_to_toml(planar_arm_space(paper), step={"wall": "yes"}))
    with pytest.raises(DesignError, match="wall"):
        sweep_from_file(path, paper)


def test_wall_step_refuses_a_controller_task(paper):
    kp = hp.control.position_gains(paper, 0.02)
    robot = paper.with_controller(hp.control.position(hp.targets.step(paper.q_nominal + 0.1), kp=kp))
    with pytest.raises(DesignError, match="controller task"):
        DesignProblem(robot, planar_arm_space(robot), ("e3",), step=StepResponse(wall=True))


def test_the_wall_faces_what_the_valves_do_not_the_sag():
    """ur5 has 2 cylinders on 6 joints: its rest state is a least-squares balance, and it sags. The wall faces
    the step's displacement less the valves-closed drift; with no step there is nothing to face."""
    robot = hp.load_robot("ur5")
    with pytest.raises(DesignError, match="does not move the tip"):
        tip_wall(robot, 0.0)
    x0 = rest_state(robot)
    te = np.array([0.0, 2e-3])
    run = [hp.simulate(robot, x0, 2e-3, hp.inputs.step(u), rtol=1e-10, t_eval=te, warn=False).ee_position
           for u in (1e-3, 0.0)]
    d = (run[0][-1] - run[0][0]) - (run[1][-1] - run[1][0])
    assert np.allclose(tip_wall(robot).normal, -d / np.linalg.norm(d), atol=1e-9)
