"""Design constraints (:mod:`hydropin.design.constraints`): each built-in against a hand computation
on the same samples, the loop's summary against the samples, and every optimiser keeping to them."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.design import DesignProblem, nsga2, planar_arm_space, pso, run_differential_evolution, run_pymoo
from hydropin.design.constraints import BUILTIN_CONSTRAINTS, Constraint
from hydropin.design.problem import StepSummary
from hydropin.errors import DesignError
from hydropin.model.validation import LIMIT_TOLERANCE
from hydropin.physics.kinematics import cylinder_kinematics
from hydropin.results.summary import Summary
from hydropin.results.validity import JOINT_LIMIT_SLACK, VAPOUR_PRESSURE

TE = np.linspace(0.0, 0.05, 101)


def _by_hand(robot, tr) -> dict:
    """Every built-in g from the trajectory's arrays, written out here."""
    ps = robot.fluid.supply_pressure
    half = 0.5 * robot.params.stroke
    p = np.concatenate([tr.p_cap, tr.p_head], axis=1)
    data = robot.data()
    G = np.array([cylinder_kinematics(robot, q, data=data).G for q in tr.q])           # (N, m, nv)
    dom = np.argmax(np.abs(G[0]), axis=1)
    arms = G[:, np.arange(robot.m), dom] * np.sign(G[0, np.arange(robot.m), dom])
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    # as the validity warnings: a slack of JOINT_LIMIT_SLACK of the range, at least LIMIT_TOLERANCE
    tol = np.maximum(LIMIT_TOLERANCE * np.maximum(1.0, hi - lo), JOINT_LIMIT_SLACK * (hi - lo))
    return {"stroke": -np.min(1 - np.abs(tr.x).max(axis=0) / half),
            "overpressure": p.max() / (1.5 * ps) - 1,
            "cavitation": (VAPOUR_PRESSURE - p.min()) / ps,
            "dead_point": -arms.min(),
            "joint_limits": np.max(np.maximum(tr.q.max(axis=0) - (hi + tol), (lo - tol) - tr.q.min(axis=0)))}


@pytest.mark.parametrize("swing", [0.0, 2.0])
def test_builtins_by_hand_on_the_same_samples(paper, swing):
    rest = paper.rest_state()
    x0 = paper.state(rest.q, [swing, 0.0], rest.p_cap, rest.p_head)   # 2 rad/s against closed valves: cavitates
    tr = hp.simulate(paper, x0, 0.05, hp.inputs.step(1e-3) if swing == 0 else None, engine="compiled",
                     t_eval=TE, warn=False)
    hand = _by_hand(paper, tr)
    loop = StepSummary(paper, TE, Summary(paper, tr.summary.table, TE), {})
    for name, c in BUILTIN_CONSTRAINTS.items():
        assert c(paper, tr) == pytest.approx(hand[name], rel=1e-9, abs=1e-12), name
        assert c(paper, loop) == pytest.approx(hand[name], rel=1e-9, abs=1e-12), name
    if swing:
        assert hand["cavitation"] > 0 and hand["overpressure"] > 0      # the swung arm violates both
    else:
        assert all(v < 0 for v in hand.values()), hand


def _b1(robot, trajectory=None) -> float:
    return 0.2 - robot.cylinders[0].rod_point[0]    # b1 >= 0.2 m; the unconstrained optimum has 0.15


B1 = Constraint("b1_min", _b1, needs_trajectory=False, unit="m")


@pytest.fixture(scope="module")
def constrained(paper):
    return DesignProblem(paper, planar_arm_space(paper), ("e1", "e2", "e3"), "I", engine="compiled",
                         constraints=("stroke", B1))


def test_every_optimiser_keeps_the_constraints(constrained):
    free = pso(constrained.with_options(constraints=()), n_particles=8, iterations=15, seed=0)
    assert free.result.values and free.x[2] < 0.2            # without it, b1 goes below 0.2 m
    for res in (pso(constrained, n_particles=8, iterations=8, seed=0),
                run_differential_evolution(constrained, maxiter=3, popsize=3, seed=0),
                run_pymoo(constrained, n_gen=4, seed=0),
                nsga2(constrained, pop_size=10, n_gen=3, seed=0)):
        assert res.result.violation == 0.0 and res.x[2] >= 0.2 - 1e-12, res.method
        assert set(res.result.constraints) == {"stroke", "b1_min"}
    front = nsga2(constrained, pop_size=10, n_gen=3, seed=0).front
    assert np.all(front.X[:, 2] >= 0.2 - 1e-12)               # no violating design on the front


def test_penalty_and_acceptance(constrained, paper):
    space = planar_arm_space(paper)
    x = space.nominal(paper).copy()
    x[2] = 0.17                                               # b1 = 0.17: violates b1_min by 0.03 m
    r = constrained.evaluate(x)
    assert r.feasible and not r.acceptable and r.violation == pytest.approx(0.03)
    assert r.penalized_score == pytest.approx(r.score - 1e3 * 0.03)


def test_constraints_in_the_file_and_refusals(paper, tmp_path):
    from hydropin.design import space_to_toml
    from hydropin.design.store import result_columns
    from hydropin.design.sweep_file import sweep_from_file

    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(planar_arm_space(paper), constraints={"names": ["stroke", "overpressure"]},
                                  objectives={"engine": "compiled"}))
    problem, _ = sweep_from_file(path, paper)
    assert [c.name for c in problem.constraints] == ["stroke", "overpressure"]
    cols = [c for c, _ in result_columns(problem)]
    assert cols[-3:] == ["g_stroke", "g_overpressure", "violation"]
    path.write_text(space_to_toml(planar_arm_space(paper), constraints={"names": ["strok"]}))
    with pytest.raises(DesignError, match=r"\[constraints\].*unknown constraint 'strok'"):
        sweep_from_file(path, paper)
    with pytest.raises(DesignError, match="constraint names must be unique"):
        DesignProblem(paper, planar_arm_space(paper), ("e1",), constraints=("stroke", "stroke"))
