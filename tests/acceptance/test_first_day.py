"""Issue 24's acceptance: the three example-robot-data robots of the first-day trial, end to end.

Unitree Z1 with 3 cylinders on its parallel pitch joints, Solo12 with 4 knee cylinders standing on the
ground, and the Panda with the bundled ``panda_3cyl`` sidecar's 3 cylinders: load, rest state,
simulate in both engines (short runs), a controller, a replay to HTML (headless), a small sweep and a
small optimisation -- no traceback, no hang, no lost result. Each assertion is written as the issue
wants it, including the parts other items of the issue fix (the default strict rest state, e1 on
parallel axes): those fail until they land, and are not skipped.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _first_day import SOLO12_FEET, SOLO12_URDF, Z1_URDF, annotations

import hydropin as hp
from hydropin.design import DesignProblem, DesignSpace, DesignVariable, SweepPlan, optimize, run_sweep
from hydropin.errors import HydropinError

pytestmark = pytest.mark.slow

ROBOTS = ("z1", "solo12", "panda")


def _load(which: str):
    if which == "z1":
        return hp.load_robot(Z1_URDF, annotations=annotations("z1"))
    if which == "solo12":
        return hp.load_robot(SOLO12_URDF, annotations=annotations("solo12"))
    return hp.load_robot("panda_3cyl")


def _start(robot):
    """A start the later steps can use whatever the default rest state does: on the ground for Solo12."""
    if robot.name == "solo12":
        from hydropin.apps.quadruped import ground_stance

        stance = ground_stance(robot, SOLO12_FEET)
        return stance.robot, stance.state
    return robot, robot.rest_state(strict=False)


@pytest.fixture(scope="module", params=ROBOTS)
def machine(request):
    robot = _load(request.param)
    return request.param, robot


def test_load(machine):
    which, robot = machine
    assert robot.name == which if which != "panda" else robot.name == "panda_3cyl"
    assert len(robot.cylinders) == {"z1": 3, "solo12": 4, "panda": 3}[which]
    assert robot.end_effector_id is not None        # Z1's end effector is the shared name gripperStator
    kin = hp.cylinder_kinematics(robot, robot.q_nominal)
    assert np.all(kin.margin > 0)                    # every piston inside its stroke at the nominal posture
    assert np.all(np.any(np.abs(kin.G) > 1e-3, axis=1))   # every cylinder has a moment arm
    if which == "z1":   # the reloaded URDF through other spellings is the same robot, with the same name
        again = hp.load_robot("z1", annotations=annotations("z1"))
        assert again.name == robot.name and again.design_fingerprint() == robot.design_fingerprint()


def test_rest_state_by_default(machine):
    """The default rest state of an arm whose gripper or wrist has no cylinder (issue 24 A.4): the cylinders
    balance what they can and the rest is reported, not refused; on the ground for the quadruped."""
    which, robot = machine
    if which == "solo12":
        on = robot.with_environment(hp.environment.ground(SOLO12_FEET))
        state, info = hp.environment.standing_state(on)
        assert np.all(np.isfinite(state.q)) and np.sum(info["normal_forces"]) > 0
        return
    state = robot.rest_state()
    assert np.all(np.isfinite(state.p_cap)) and np.all(np.isfinite(state.p_head))


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_simulate_both_engines(machine, engine):
    which, robot = machine
    run_robot, x0 = _start(robot)
    duration = 0.02 if engine == "reference" else 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        tr = hp.simulate(run_robot, x0, duration, engine=engine, max_wall_time=240.0)
    assert tr.t[-1] == pytest.approx(duration)
    assert np.all(np.isfinite(tr.q)) and np.all(np.isfinite(tr.p_cap))
    assert tr.ee_position.shape == (tr.t.shape[0], 3) and np.all(np.isfinite(tr.ee_position))
    # a joint friction regularised at the default velocity keeps the step count of a short run small
    assert tr.stats["steps"] < 20000


def test_friction_no_longer_stalls_the_z1():
    """Issue 24 A.3: 0.5 s of Z1 with its URDF's <dynamics friction> took 518,000 RK45 steps."""
    robot = _load("z1")
    x0 = robot.rest_state(strict=False)
    tr = hp.simulate(robot, x0, 0.5, method="RK45", engine="compiled")
    assert tr.stats["steps"] < 50000


def test_a_controller(machine):
    which, robot = machine
    run_robot, x0 = _start(robot)
    joints = list(hp.control.spanned_joints(run_robot))
    kp = hp.control.position_gains(run_robot, 0.1, joints=joints)
    model = run_robot.model
    q0 = np.array([x0.q[model.joints[model.getJointId(n)].idx_q] for n in joints])
    ctrl = hp.control.position(hp.targets.constant(q0 + 0.02), kp=kp, joints=joints, limit=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        tr = hp.simulate(run_robot.with_controller(ctrl), x0, 0.1, engine="compiled", max_wall_time=240.0)
    assert np.all(np.isfinite(tr.q))
    iq = [model.joints[model.getJointId(n)].idx_q for n in joints]
    moved = tr.q[-1, iq] - q0
    assert np.all(moved > 0), f"the controlled joints {joints} moved {moved} towards +0.02 rad"


def test_replay_to_html(machine, tmp_path):
    import meshcat  # noqa: F401 -- the viz extra, in the test extra: missing it is a failure, not a skip
    which, robot = machine
    run_robot, x0 = _start(robot)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        tr = hp.simulate(run_robot, x0, 0.05, engine="compiled", max_wall_time=240.0)
    out = hp.viz.record(run_robot, tr, tmp_path / f"{which}.html", fps=10)
    text = out.read_text(encoding="utf-8")
    assert out.stat().st_size > 1000 and "<html" in text.lower()
    assert out.stat().st_size < 20e6     # meshes shared, not copied per frame (issue 24 D.18)


def _space(robot) -> DesignSpace:
    """Two variables: the rod pin of the first two cylinders along their link's x, ±2 cm."""
    variables = []
    for c in robot.cylinders[:2]:
        v = float(c.rod_point[0])
        variables.append(DesignVariable(f"{c.name}_rod_x", v - 0.02, v + 0.02, "rod_point", c.name, "x"))
    return DesignSpace(tuple(variables), name=f"{robot.name}_pins", robot=robot.name)


def test_a_small_sweep_and_optimisation(machine, tmp_path):
    which, robot = machine
    problem = DesignProblem(robot, _space(robot), objectives=("moment_arm", "force_capacity"), engine="compiled")
    summary = run_sweep(problem, SweepPlan("grid", points=2), tmp_path / "sweep.db", workers=0, progress=False)
    assert summary.n_total == 4 and summary.n_computed == 4 and summary.n_ok == 4
    res = optimize(problem, "pso", iterations=2, population=4, seed=1)
    assert np.isfinite(res.score) and np.all(np.isfinite(res.x))
    assert res.result is not None and res.result.status == "ok"
    back = hp.load_robot(res.robot.save_sidecar(tmp_path / "optimum.hydro.toml"))
    assert back.name == robot.name                   # one name per robot (issue 24 A.6)
    assert back.design_fingerprint() == res.robot.design_fingerprint()


def test_e1_is_refused_or_meaningful(machine):
    """Issue 24 A.1: e1 on cylinders that turn parallel axes is round-off at the nominal design; it must be
    refused at the door (a hydropin error naming e1) or be a meaningful number."""
    which, robot = machine
    try:
        problem = DesignProblem(robot, _space(robot), objectives=("e1",), engine="compiled")
        nominal = problem.nominal_values
        value = float((nominal() if callable(nominal) else nominal)["e1"])
    except HydropinError as exc:
        # the advice "use normalize=False" cannot help: it gives a column of zeros
        assert "e1" in str(exc) and "normalize=False" not in str(exc), str(exc)
        return
    assert abs(value) > 1e-8, f"e1 = {value:g} at the nominal design of {which} is round-off, yet accepted"
