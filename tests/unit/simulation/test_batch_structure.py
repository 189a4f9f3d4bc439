"""A batch shares one kernel, generated from the base robot's structure: a design whose elements differ in
structure (which frame touches a plane, which joints a controller or a servo reads, its space, its target)
must be refused by name, never run with the base's layout; and ``on_failure="nan"`` survives a batch in
which no design survives set-up."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.errors import DesignError

DURATION = 0.02
RUN = dict(engine="reference", method="RK45", rtol=1e-6)


def _frame_position(robot, frame: str) -> np.ndarray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_nominal)
    return data.oMf[robot.model.getFrameId(frame)].translation.copy()


def _wall(robot, frame: str, **options):
    """A wall just above the tip, which it already presses (0.1 mm into it) at the nominal posture."""
    tip = _frame_position(robot, "tip")
    return hp.environment.wall(frame, normal=(0, 0, -1), origin=tip - [0, 0, 1e-4], **options)


def _variants():
    """(base robot, design robot of the same parameter count but another element structure)."""
    arm, two = hp.load_robot("arm_1dof"), hp.load_robot("paper_2dof")
    target1 = hp.targets.constant([0.0])
    yield "wall frame", arm.with_environment(_wall(arm, "tip")), arm.with_environment(_wall(arm, "link1"))
    yield ("controlled joint",
           two.with_controller(hp.control.position(target1, kp=1.0, joints=["joint1"])),
           two.with_controller(hp.control.position(target1, kp=1.0, joints=["joint2"])))
    yield ("control space",
           arm.with_controller(hp.control.position(target1, kp=1.0, space="joint")),
           arm.with_controller(hp.control.position(target1, kp=1.0, space="cylinder")))
    yield ("servo joint",
           two.with_environment(hp.environment.joint_servo(["joint1"], kp=10.0)),
           two.with_environment(hp.environment.joint_servo(["joint2"], kp=10.0)))
    yield ("controller target",
           arm.with_controller(hp.control.position(hp.targets.constant([0.0]), kp=1.0)),
           arm.with_controller(hp.control.position(hp.targets.constant([0.1]), kp=1.0)))


VARIANTS = list(_variants())


@pytest.mark.parametrize("case", VARIANTS, ids=[v[0] for v in VARIANTS])
def test_a_design_of_another_structure_is_refused_by_name(case):
    name, base, other = case
    from hydropin.physics.plant.elements import n_element_params
    assert n_element_params(base) == n_element_params(other)   # the counts match: only the structure differs
    with pytest.raises(DesignError, match="design 0: its (elements|controller)"):
        hp.simulate_batch(base, [other], duration=DURATION, **RUN)
    res = hp.simulate_batch(base, [other], duration=DURATION, on_failure="nan", **RUN)
    assert res.failures[0] is not None and "split the batch" in res.failures[0]
    assert np.all(np.isnan(res.states[0])) and res.status[0] == -8


def test_a_design_of_the_same_structure_runs_as_alone():
    """Numbers of the elements may vary (a softer wall): the batch row is that design's single run."""
    arm = hp.load_robot("arm_1dof")
    base = arm.with_environment(_wall(arm, "tip"))
    soft = arm.with_environment(_wall(arm, "tip", stiffness=2e5))
    step = hp.inputs.step(5e-3)
    res = hp.simulate_batch(base, [base, soft], duration=DURATION, inputs=step, **RUN)
    assert res.failures == [None, None]
    for b, r in enumerate((base, soft)):
        alone = hp.simulate(r, r.rest_state(), DURATION, step, t_eval=res.t, **RUN)
        np.testing.assert_allclose(res.states[b], alone.states, rtol=1e-9, atol=1e-12)
    assert not np.allclose(res.states[0], res.states[1])   # the two walls did act differently


def test_on_failure_nan_survives_a_batch_without_a_valid_design():
    arm = hp.load_robot("arm_1dof")
    walled = arm.with_environment(_wall(arm, "tip"))
    cases = [
        (arm, [{"cyl1": {"stroke": -1.0}}, {"cyl1": {"stroke": np.nan}}]),   # no design survives set-up
        (walled, [arm, arm]),                        # element counts differ from the base's
        (arm, [walled]),
    ]
    for base, designs in cases:
        res = hp.simulate_batch(base, designs, duration=DURATION, on_failure="nan", **RUN)
        assert len(res) == len(designs)
        assert all(isinstance(f, str) and f.startswith("design ") for f in res.failures), res.failures
        assert np.all(np.isnan(res.states)) and np.all(res.status == -8)
        assert res.stats["chunks"] == 0
