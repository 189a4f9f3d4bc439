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
