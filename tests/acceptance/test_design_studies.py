"""The two worked design studies (issue 13, item 6): ``hydropin design-study NAME --budget ci`` end to end
from the CLI, each report's numbers checked against what they claim — a front no member of which dominates
another, the chosen design the weights' pick, the written-back files scoring identically, the task objectives
of the chosen design recomputed from a direct ``hp.simulate`` of its task — and the tasks' physics."""

from __future__ import annotations

import csv
import json
import os
import stat
import warnings

import numpy as np
import pytest
from conftest import HAVE_ERD

import hydropin as hp
from hydropin.apps.cli import main
from hydropin.apps.studies import (
    EXCAVATOR_CONTACT,
    EXCAVATOR_WALL_GAP,
    PANDA_ELECTRIC,
    STUDIES,
    excavator_dig_robot,
    panda_pick_place_robot,
)
from hydropin.design import DesignProblem, planar_arm_space
from hydropin.design.problem import StepResponse, rest_state
from hydropin.engines.compiled.codegen import find_compiler

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _have_meshcat() -> bool:
    try:
        import hydropin.viz as viz

        viz.require_meshcat()
        return True
    except Exception:
        return False


def _study_names():
    return [pytest.param(n, marks=pytest.mark.skipif(n.startswith("panda") and not HAVE_ERD,
                                                     reason="example-robot-data not installed"))
            for n in STUDIES]


def _task_run(robot, study):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        return hp.simulate(robot, rest_state(robot), study.step.duration, method=study.step.method,
                           rtol=study.step.rtol, t_eval=study.step.t_eval(), engine="compiled")


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("name", _study_names())
def test_study_end_to_end_from_the_cli(tmp_path, name, capsys):
    study = STUDIES[name]
    out = tmp_path / name
    assert main(["design-study", name, "--budget", "ci", "--out", str(out), "-q"]) == 0
    assert "report:" in capsys.readouterr().out
    data = json.loads((out / "report.json").read_text())
    files = ["report.md", "front.csv", "front.png", "convergence.png", "chosen.hydro.toml", "chosen.urdf"]
    files += ["nominal.html", "chosen.html"] if _have_meshcat() else []
    mask = os.umask(0)
    os.umask(mask)
    for f in files:
        assert (out / f).stat().st_size > 0, f
    for f in ("report.md", "report.json", "front.csv"):     # written atomically, with the user's usual mode
        assert stat.S_IMODE((out / f).stat().st_mode) == 0o666 & ~mask, f
    plan = study.budgets["ci"]
    assert data["evaluations"] == plan.pop_size * plan.n_gen
    simulated = data["evaluations"] - data["cached_evaluations"]
    assert 0 <= data["cached_evaluations"] < data["evaluations"]
    assert data["evaluations_per_second"] == pytest.approx(simulated / data["wall_time"])

    # the front: no member dominates another (all objectives maximised)
    with open(out / "front.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    names = list(study.weights)
    V = np.array([[float(r[n]) for n in names] for r in rows])
    assert len(V) == data["front_size"] >= 1
    for i in range(len(V)):
        dominated = np.all(V >= V[i], axis=1) & np.any(V > V[i], axis=1)
        assert not dominated.any(), f"front member {i} is dominated"
    # the chosen design is the member of largest weighted sum of values / |nominal|
    nom = np.array([abs(data["nominal"][n]) for n in names])
    w = np.array([study.weights[n] for n in names])
    best = int(np.argmax((V / nom) @ w))
    variables = list(data["chosen"]["x"])
    assert [float(rows[best][v]) for v in variables] == pytest.approx(list(data["chosen"]["x"].values()), rel=1e-12)
    assert np.all(np.diff(data["hypervolume"]) >= 0)

    # written back: both files load back to a design that scores exactly the same
    for key in ("sidecar", "urdf"):
        assert data["reloaded"][key] == data["chosen"]["values"], key
        assert data["reload_drift"][key] == 0.0

    # the chosen design's task objectives recomputed from a direct simulation of its task
    robot = study.robot(hp.load_robot(out / "chosen.hydro.toml"))
    tr = _task_run(robot, study)
    vals = data["chosen"]["values"]
    power = tr.p_supply * tr.flow_supply.sum(axis=1)
    energy = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(tr.t))
    assert vals["hydraulic_energy"] == pytest.approx(-energy, rel=1e-6)
    err = np.abs(tr.q[:, robot.controller._iq] - tr.target)
    if name == "excavator_dig":
        assert vals["approach_tracking"] == pytest.approx(-err[tr.t <= EXCAVATOR_CONTACT].max(), rel=1e-6)
        # e3: the peak endpoint force, refined by the parabola through the largest sample and its neighbours
        F = np.linalg.norm(tr.ee_force, axis=1)
        i = int(np.argmax(F))
        a, b, c = np.polyfit(tr.t[i - 1:i + 2], F[i - 1:i + 2], 2)
        assert vals["e3"] == pytest.approx(c - b * b / (4 * a) if a < 0 else F[i], rel=1e-6)
    else:
        assert vals["tracking"] == pytest.approx(-err.max(), rel=1e-6)


@needs_cc
def test_excavator_task_digs_into_the_wall():
    """The nominal task: free approach, then the teeth stop at the wall and the cylinders push. At the end,
    quasi-static, the wall's normal force k δ balances what the cylinders deliver at the teeth beyond gravity:
    J_eᵀ F_push = Gᵀ f − g(q) − D q̇ on the joints (least squares over the 3 joints; its x component)."""
    import pinocchio as pin

    robot = excavator_dig_robot()
    study = STUDIES["excavator_dig"]
    tr = _task_run(robot, study)
    wall = next(e for e in robot.elements if getattr(e, "kind", "") == "contact")
    x_wall = wall.origin[0]
    tip0 = tr.ee_position[0] if hasattr(tr, "ee_position") else None
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(robot.end_effector)
    q_end = tr.q[-1]
    pin.framesForwardKinematics(model, data, q_end)
    tip = data.oMf[fid].translation
    depth = tip[0] - x_wall
    assert 0.0 < depth < 0.01                           # at the wall, a few mm into the penalty layer
    assert tip0 is None or tip0[0] < x_wall - 0.9 * EXCAVATOR_WALL_GAP
    assert np.max(np.abs(tr.v[-20:])) < 1e-2            # pushing, not moving
    # the joint torque the cylinders deliver beyond gravity is the wall force through J_eᵀ
    from hydropin.physics.kinematics import cylinder_kinematics

    G = cylinder_kinematics(robot, q_end).G
    p = robot.params
    f = p.cap_area * tr.p_cap[-1] - p.head_area * tr.p_head[-1]
    tau = G.T @ f - pin.computeGeneralizedGravity(model, model.createData(), q_end) - robot.joint_damping * tr.v[-1]
    J = pin.computeFrameJacobian(model, data, q_end, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    push = np.linalg.lstsq(J.T, tau, rcond=None)[0]     # the force the teeth exert (the wall's, negated)
    assert push[0] == pytest.approx(wall.stiffness * depth, rel=1e-3)
    assert wall.stiffness * depth > 1e3                  # kilonewtons of digging force


@needs_cc
@pytest.mark.skipif(not HAVE_ERD, reason="example-robot-data not installed")
def test_panda_task_holds_the_electric_joints_and_tracks():
    robot = panda_pick_place_robot()
    plain = hp.load_robot("panda_3cyl")
    assert sum(i.mass for i in robot.model.inertias) == pytest.approx(sum(i.mass for i in plain.model.inertias) + 2.0)
    assert robot.m == 3 and robot.nv == 9
    tr = _task_run(robot, STUDIES["panda_pick_place"])
    model = robot.model
    for name in PANDA_ELECTRIC[:-1]:
        i = model.joints[model.getJointId(name)].idx_q
        # kp 2000 N·m/rad against the coupling torques of the slewing arm (about 10 N·m): mrad, not more
        assert np.max(np.abs(tr.q[:, i] - robot.q_nominal[i])) < 1e-2, name
    err = np.abs(tr.q[:, robot.controller._iq] - tr.target)
    assert err.max() < 0.05                                  # tracks the moves within 3 degrees
    assert err[tr.t < 0.1].max() < 1e-3                      # holds the start while the target holds
    assert err[-1].max() < 1e-2                              # within 10 mrad 0.1 s after the last move
    assert np.ptp(tr.target, axis=0).min() > 0.1             # the task moves every driven joint


def test_a_cost_stays_a_cost_when_normalised():
    """ê = e/|e_nominal|: the nominal design scores −1 in a cost, and the design drawing less energy scores
    higher (dividing by the negative nominal would reward more energy)."""
    robot = hp.load_robot("paper_2dof")
    kp = hp.control.position_gains(robot, 0.02)
    robot = robot.with_controller(hp.control.position(hp.targets.step(robot.q_nominal + [0.1, -0.05], t0=0.02),
                                                      kp=kp, limit=2e-4))
    space = planar_arm_space(robot)
    problem = DesignProblem(robot, space, ("hydraulic_energy",), engine="reference",
                            step=StepResponse(duration=0.2, rtol=1e-8))
    x0 = space.nominal(robot)
    a, b = problem.evaluate_batch(np.stack([x0, x0 * np.where(np.arange(x0.size) % 2, 1.05, 0.95)]))
    assert a.normalized["hydraulic_energy"] == pytest.approx(-1.0)
    ea, eb = -a.values["hydraulic_energy"], -b.values["hydraulic_energy"]
    assert ea != eb
    assert (b.score > a.score) == (eb < ea)


def test_design_study_cli_refuses_unknown_names_and_budgets(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["design-study", "excavator_dgi", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "excavator_dig" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["design-study", "excavator_dig", "--budget", "huge", "--out", str(tmp_path)])
    assert exc.value.code == 2


@needs_cc
@pytest.mark.parametrize("name", _study_names())
def test_study_problems_go_to_worker_processes_and_keep_one_controller(name):
    """--workers N pickles the problem (every objective, the posture sets included), and every design of a study
    runs the nominal design's controller: a reloaded design is scored as the optimiser scored it."""
    import pickle

    from hydropin.apps.studies import study_problem

    problem = study_problem(name)
    again = pickle.loads(pickle.dumps(problem))
    assert again.names == problem.names
    study = STUDIES[name]
    # a design far from the nominal one (other moment arms), built from the plain machine as a reload is
    plain = hp.load_robot({"excavator_dig": "excavator_3dof", "panda_pick_place": "panda_3cyl"}[name])
    design = problem.space.robot_at(plain, problem.space.lower)
    if name == "excavator_dig":   # its bucket cylinder spans two joints: this design would tune other gains
        assert not np.allclose(hp.control.position_gains(design, 0.06), hp.control.position_gains(plain, 0.06))
    other = study.robot(design)
    for key in ("kp", "ki", "feedforward"):
        assert np.array_equal(np.asarray(other.controller.raw_gains[key]),
                              np.asarray(problem.robot.controller.raw_gains[key])), key


def test_study_outputs_are_checked_before_the_optimisation(tmp_path, monkeypatch):
    from hydropin.design import optimize
    from hydropin.errors import DesignError

    def no_run(*a, **k):
        raise AssertionError("the optimisation started before the outputs were checked")

    monkeypatch.setattr(optimize, "run_pymoo", no_run)
    (tmp_path / "front.png").mkdir()
    with pytest.raises(DesignError, match="front.png"):
        from hydropin.apps.studies import run_study

        run_study("excavator_dig", tmp_path, budget="ci")
    with pytest.raises(DesignError, match="empty"):
        run_study("excavator_dig", "", budget="ci")
    with pytest.raises(DesignError, match="compiled engine"):
        run_study("excavator_dig", tmp_path / "x", budget="ci", engine="reference")
