"""Task objectives under a controller (issue 13, item 1 in part): a robot with a controller runs its task
instead of the valve step, and tracking, peak pressure, peak flow, hydraulic energy and time in
saturation score it. Each value is recomputed here from a direct hp.simulate of the same task."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.design import DesignProblem, planar_arm_space
from hydropin.design.problem import StepResponse
from hydropin.errors import DesignError

NAMES = ("tracking", "peak_pressure", "peak_flow", "hydraulic_energy", "saturation_time")


def _controlled(limit=2e-4):
    robot = hp.load_robot("paper_2dof")
    kp = hp.control.position_gains(robot, 0.02)
    return robot.with_controller(hp.control.position(hp.targets.step(robot.q_nominal + [0.1, -0.05], t0=0.02), kp=kp,
                                                     limit=limit))


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_task_objectives_by_hand(engine):
    robot = _controlled()
    step = StepResponse(duration=0.3, rtol=1e-9)
    problem = DesignProblem(robot, planar_arm_space(robot), NAMES, normalize=False, engine=engine, step=step)
    got = problem.nominal_values
    tr = hp.simulate(robot, robot.rest_state(), step.duration, engine=engine, method=step.method, rtol=step.rtol,
                     t_eval=step.t_eval())
    assert got["tracking"] == pytest.approx(-np.max(np.abs(tr.q - tr.target)), rel=1e-6)
    assert got["peak_pressure"] == pytest.approx(-max(tr.p_cap.max(), tr.p_head.max()), rel=1e-8)
    assert got["peak_flow"] == pytest.approx(-max(np.abs(tr.flow_cap).max(), np.abs(tr.flow_head).max()), rel=1e-6)
    power = tr.p_supply * tr.flow_supply.sum(axis=1)
    energy = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(tr.t))
    assert got["hydraulic_energy"] == pytest.approx(-energy, rel=1e-6)
    at = np.any(np.abs(tr.u) >= 2e-4 * (1 - 1e-9), axis=1).astype(float)
    assert got["saturation_time"] == pytest.approx(-np.sum(0.5 * (at[1:] + at[:-1]) * np.diff(tr.t)), abs=1e-12)
    assert got["saturation_time"] < -0.005 and got["tracking"] < -1e-3     # the task saturated and lagged


def test_task_objectives_change_with_the_design():
    robot = _controlled()
    problem = DesignProblem(robot, planar_arm_space(robot), NAMES, normalize=False, engine="compiled",
                            step=StepResponse(duration=0.3))
    x0 = planar_arm_space(robot).nominal(robot)
    results = problem.evaluate_batch(np.stack([x0, x0 * np.where(np.arange(x0.size) % 2, 1.05, 0.95)]))
    assert all(r.feasible for r in results)
    assert results[0].values["peak_pressure"] != results[1].values["peak_pressure"]


def test_task_objectives_refuse_before_simulating():
    plain = hp.load_robot("paper_2dof")
    with pytest.raises(DesignError, match="no controller"):
        DesignProblem(plain, planar_arm_space(plain), ("tracking",), engine="compiled")
    with pytest.raises(DesignError, match="nothing saturates"):
        free = _controlled(limit=None)
        DesignProblem(free, planar_arm_space(free), ("saturation_time",), engine="compiled")


def test_e1_and_force_capacity_on_an_arm_with_fewer_cylinders_than_joints(tmp_path):
    """example-robot-data's panda (nv = 9) with 2 cylinders on joints 2 and 4: e1 and force_capacity hold the
    other joints and use G on the two driven ones. By hand: G from finite differences of Pinocchio pin
    distances, J_e from Pinocchio, e1 = √det(J_cᵀJ_c), capacity from a 720-direction bisection in the plane
    J_e,S spans (QR basis)."""
    import pinocchio as pin
    from conftest import HAVE_ERD
    from test_compiled import PANDA_SIDECAR
    from test_summary import _moment_arms_by_hand, capacity_by_bisection

    from hydropin.design.objectives import E1, FORCE_CAPACITY, driven_velocities

    if not HAVE_ERD:
        pytest.skip("example-robot-data not installed")
    path = tmp_path / "panda.hydro.toml"
    # the elbow cylinder from link 3 (not link 2): each cylinder then moves one joint (2 and 4)
    path.write_text(PANDA_SIDECAR.replace('base = { link = "panda_link2", xyz = [0.06, -0.1, 0.0] }',
                                          'base = { link = "panda_link3", xyz = [0.08, 0.0, -0.12] }'))
    robot = hp.load_robot(path)
    assert (robot.m, robot.nv) == (2, 9)
    S = driven_velocities(robot)
    model = robot.model
    assert S == [model.joints[model.getJointId(n)].idx_v for n in ("panda_joint2", "panda_joint4")]
    assert E1.refusal(robot) is None and FORCE_CAPACITY.refusal(robot) is None
    q0 = robot.q_nominal
    data = model.createData()
    G = _moment_arms_by_hand(robot)[:, S]
    Je = pin.computeFrameJacobian(model, data, q0, robot.end_effector_id, pin.LOCAL_WORLD_ALIGNED)[:3][:, S]
    Jc = Je @ np.linalg.inv(G)
    assert E1(robot) == pytest.approx(np.sqrt(np.linalg.det(Jc.T @ Jc)), rel=1e-6)
    g = pin.computeGeneralizedGravity(model, data, q0)[S]
    basis, _ = np.linalg.qr(Je)                     # (3, 2): the plane the tip moves in with joints 2 and 4
    best = capacity_by_bisection(robot, G, g, Je, basis, 1e6)
    value = FORCE_CAPACITY(robot)
    assert value > 0 and value == pytest.approx(best, rel=1e-4)
    # the elbow cylinder from link 2 moves joints 3 and 4: G is 2 x 3 on the driven joints, refused by name
    other = tmp_path / "panda2.hydro.toml"
    other.write_text(PANDA_SIDECAR)
    reason = E1.refusal(hp.load_robot(other))
    assert reason is not None and "m = 2 cylinders moving 3 joint velocities" in reason


def test_posture_set_objectives():
    """over_postures: the worst (or mean) of e1 / force_capacity over a posture set, each posture's value the
    objective at that q; a design problem takes it, and a set of the wrong width is refused by name."""
    from hydropin.design.objectives import E1, FORCE_CAPACITY, force_capacity, manipulability, over_postures

    robot = hp.load_robot("paper_2dof")
    Q = robot.q_nominal + np.array([[0.0, 0.0], [0.2, -0.1], [-0.15, 0.25], [0.1, 0.1]])
    e1s = [manipulability(robot, q=q) for q in Q]
    assert len(set(np.round(e1s, 12))) == 4                          # the postures differ
    assert over_postures("e1", Q)(robot) == pytest.approx(min(e1s), rel=1e-14)
    assert over_postures(E1, Q, reduce="mean")(robot) == pytest.approx(np.mean(e1s), rel=1e-14)
    assert over_postures("e1", Q[:1])(robot) == pytest.approx(E1(robot), rel=1e-12)   # q_nominal alone: e1
    fcs = [force_capacity(robot, q=q) for q in Q]
    assert over_postures(FORCE_CAPACITY, Q)(robot) == pytest.approx(min(fcs), rel=1e-14)
    problem = DesignProblem(robot, planar_arm_space(robot), (over_postures("e1", Q), "e2"), normalize=False)
    assert problem.nominal_values["e1_min"] == pytest.approx(min(e1s), rel=1e-12)
    with pytest.raises(DesignError, match="postures have 3 coordinates"):
        DesignProblem(robot, planar_arm_space(robot), (over_postures("e1", np.zeros((2, 3))),))
    with pytest.raises(DesignError, match="reads a trajectory"):
        over_postures("e3", Q)
