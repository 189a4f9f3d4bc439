"""Design spaces, objectives e1-e3 against independent computations, optimisers, CLI (hydropin.design).

Reference values are computed inside the tests from the geometry of physics.md §8 (paper_2dof:
pedestal height H0 = 0.3 m, links ℓ = 0.5 m, masses 4 and 3 kg, q_nom = (0, −π/3)), never with
hydropin's own kinematics.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from _content import assert_figure

import hydropin as hp
from hydropin.design import (
    DesignProblem,
    DesignSpace,
    DesignVariable,
    InfeasibleDesignError,
    Objective,
    StepResponse,
    load_space,
    planar_arm_space,
    pso,
    run_differential_evolution,
    run_pymoo,
    space_from_mapping,
    space_to_toml,
)
from hydropin.design.fastkin import BatchKinematics, endpoint_forces
from hydropin.design.objectives import manipulability, stroke_box, workspace_area
from hydropin.errors import DesignError
from hydropin.physics.kinematics import cylinder_kinematics, point_jacobian_frame

H0, L1, L2, M1, M2, GRAV = 0.3, 0.5, 0.5, 4.0, 3.0, 9.81
STROKE = 0.075
Q_NOM = np.array([0.0, -np.pi / 3])


@pytest.fixture(scope="module")
def space(paper) -> DesignSpace:
    return planar_arm_space(paper)


def random_designs(space, rng, n):
    return space.lower + rng.random((n, space.dim)) * (space.upper - space.lower)


# --------------------------------------------------------------------------- hand geometry
def hand_lengths(a1, a2, b1, b2, q1, q2):
    """Pin-to-pin lengths of paper_2dof's cylinders from the law of cosines (physics.md §8)."""
    l1 = np.sqrt(a1 ** 2 + b1 ** 2 + 2 * a1 * b1 * np.sin(q1))   # base (0, −a1) below joint 1, rod b1 along link 1
    l2 = np.sqrt(a2 ** 2 + b2 ** 2 + 2 * a2 * b2 * np.cos(q2))   # base a2 before joint 2, rod b2 along link 2
    return l1, l2


def hand_jacobian(q):
    """Planar (x, z) tip Jacobian of the 2-link arm, positive q raises."""
    q1, q2 = q
    return np.array([[-L1 * np.sin(q1) - L2 * np.sin(q1 + q2), -L2 * np.sin(q1 + q2)],
                     [L1 * np.cos(q1) + L2 * np.cos(q1 + q2), L2 * np.cos(q1 + q2)]])


def hand_gravity(q):
    """Generalised gravity g(q) [N·m] of the two uniform rods."""
    q1, q2 = q
    g2 = M2 * GRAV * (L2 / 2) * np.cos(q1 + q2)
    g1 = (M1 * L1 / 2 + M2 * L1) * GRAV * np.cos(q1) + g2
    return np.array([g1, g2])


# --------------------------------------------------------------------------- spaces
def test_planar_space_maps_to_the_attachments_of_physics_md(paper, space):
    assert space.names == ["a1", "a2", "b1", "b2"]
    np.testing.assert_allclose(space.nominal(paper), [0.15, 0.15, 0.20, 0.20], atol=1e-12)
    r = space.robot_at(paper, [0.11, 0.22, 0.17, 0.28])
    c1, c2 = r.cylinders
    np.testing.assert_allclose(c1.base_point, [0, 0, H0 - 0.11], atol=1e-12)
    np.testing.assert_allclose(c1.rod_point, [0.17, 0, 0], atol=1e-12)
    np.testing.assert_allclose(c2.base_point, [L1 - 0.22, 0, 0], atol=1e-12)
    np.testing.assert_allclose(c2.rod_point, [0.28, 0, 0], atol=1e-12)
    # mid-stroke rule re-applied: the pistons sit at x = 0 in the nominal posture of the new design
    l1, l2 = hand_lengths(0.11, 0.22, 0.17, 0.28, *Q_NOM)
    np.testing.assert_allclose(r.params.mid_length, [l1, l2], rtol=1e-12)
    assert r.model is paper.model and paper.cylinders[0].rod_point == (0.2, 0.0, 0.0)


def test_toml_round_trip_and_extra_tables(paper, space, tmp_path):
    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(space, sweep={"method": "grid", "points": 3}))
    back = load_space(path)
    assert back == space and back.extra["sweep"] == {"method": "grid", "points": 3}
    np.testing.assert_array_equal(back.robot_at(paper, [0.2, 0.2, 0.2, 0.2]).params.rod_point,
                                  space.robot_at(paper, [0.2, 0.2, 0.2, 0.2]).params.rod_point)


def _var(**kw):
    base = dict(name="a", lower=0.1, upper=0.2, field="rod_point", cylinder="cyl1", component="x")
    base.update(kw)
    return base


@pytest.mark.parametrize("entry, match", [
    (_var(lower=0.2, upper=0.2), "empty"),
    (_var(lower=0.3, upper=0.2), "inverted"),
    (_var(field="piston_colour"), "unknown field"),
    (_var(component=None), "needs `component`"),
    (_var(component="w"), "needs `component`"),
    (_var(field="stroke", component="x"), "is a scalar"),
    (_var(cylinder=None), "needs `cylinder`"),
    (_var(name="2a"), "identifier"),
    (_var(lower=float("nan")), "finite"),
    (_var(scale=0.0), "non-zero"),
    ({**_var(), "colour": 3}, "unknown keys"),
])
def test_bad_space_entries(entry, match):
    with pytest.raises(DesignError, match=match):
        space_from_mapping({"variables": [entry]}, "test.toml")


def test_space_errors_name_the_culprit(paper, space, tmp_path):
    with pytest.raises(DesignError, match="no \\[\\[variables\\]\\]"):
        space_from_mapping({"variables": []})
    with pytest.raises(DesignError, match="appear more than once"):
        space_from_mapping({"variables": [_var(), _var(component="z")]})
    with pytest.raises(DesignError, match="no variable 'c9'"):
        space.index("c9")
    with pytest.raises(DesignError, match="unknown design variables \\['c9'\\]"):
        space.from_dict({"a1": 0.1, "a2": 0.1, "b1": 0.2, "b2": 0.2, "c9": 1.0})
    with pytest.raises(DesignError, match="outside its bounds"):
        space.robot_at(paper, [0.3, 0.15, 0.2, 0.2])
    with pytest.raises(DesignError, match="shape \\(4,\\)"):
        space.robot_at(paper, [0.15, 0.2])
    other = space_from_mapping({"variables": [_var(cylinder="boom")]})
    with pytest.raises(DesignError, match="no cylinder 'boom'.*does not fit"):
        other.robot_at(paper, [0.15])
    with pytest.raises(DesignError, match="written for robot 'paper_2dof', not 'arm_1dof'"):
        space.check_robot(hp.load_robot("arm_1dof"))
    bad = tmp_path / "bad.toml"
    bad.write_text("variables = [ {")
    with pytest.raises(DesignError, match="not valid TOML"):
        load_space(bad)
    with pytest.raises(DesignError, match="does not exist"):
        load_space(tmp_path / "missing.toml")


def test_infeasible_designs_are_reported_with_reasons(paper):
    # an explicit mid-stroke length makes the nominal posture fall outside the stroke
    stroke_space = DesignSpace((DesignVariable("mid1", 0.15, 0.35, field="mid_length", cylinder="cyl1"),))
    with pytest.raises(InfeasibleDesignError, match="outside its stroke"):
        stroke_space.robot_at(paper, [0.2])          # nominal length 0.25 m, |x| = 0.05 > L/2
    stroke_space.robot_at(paper, [0.26])             # |x| = 0.01 < L/2: fine
    # base point on joint 1's axis: the cylinder line passes through the joint -> G = 0
    arm_space = DesignSpace((DesignVariable("a1", -0.05, 0.2, field="base_point", cylinder="cyl1", component="z",
                                            offset=H0, scale=-1.0),))
    with pytest.raises(InfeasibleDesignError, match="zero moment arm"):
        arm_space.robot_at(paper, [0.0])
    problem = DesignProblem(paper, arm_space, ("e1", "e2"))
    res = problem.evaluate_batch(np.array([[0.0], [0.15]]))
    assert [r.status for r in res] == ["infeasible", "ok"]
    assert "zero moment arm" in res[0].reason and res[0].score == -np.inf and res[0].values == {}
    assert np.isfinite(res[1].score)


# --------------------------------------------------------------------------- objectives
def test_batch_kinematics_equals_pinocchio(rng):
    for name in ("arm_1dof", "paper_2dof", "excavator_3dof"):
        robot = hp.load_robot(name)
        kin = BatchKinematics(robot)
        Q = robot.q_nominal + 0.2 * rng.standard_normal((20, robot.nq))
        L, G = kin.cylinders(Q, robot.params)
        _, Je = kin.end_effector(Q)
        data = robot.data()
        for n in range(len(Q)):
            ref = cylinder_kinematics(robot, Q[n], data=data)
            np.testing.assert_allclose(L[n], ref.l, atol=1e-13)
            np.testing.assert_allclose(G[n], ref.G, atol=1e-13)
            np.testing.assert_allclose(Je[n], point_jacobian_frame(robot, data, Q[n]), atol=1e-13)


def test_e1_equals_the_closed_form(paper, space, rng):
    # J_c = J_e G^-1 with G = diag(dl1/dq1, dl2/dq2):  e1 = |det J_e| / |G11 G22| = ℓ1ℓ2 l1 l2 / (a1 b1 a2 b2 cos q1)
    for x in random_designs(space, rng, 5):
        a1, a2, b1, b2 = x
        l1, l2 = hand_lengths(a1, a2, b1, b2, *Q_NOM)
        g11 = a1 * b1 * np.cos(Q_NOM[0]) / l1
        g22 = -a2 * b2 * np.sin(Q_NOM[1]) / l2
        expected = abs(np.linalg.det(hand_jacobian(Q_NOM))) / abs(g11 * g22)
        assert manipulability(space.robot_at(paper, x)) == pytest.approx(expected, rel=1e-12)


def _hand_box(a1, a2, b1, b2):
    """Joint ranges within the strokes, on the nominal side of the dead points (q1 = ±π/2, q2 = 0)."""
    from scipy.optimize import brentq

    m1, m2 = hand_lengths(a1, a2, b1, b2, *Q_NOM)
    f1 = lambda q, s: hand_lengths(a1, a2, b1, b2, q, 0.0)[0] - m1 - s * STROKE / 2   # noqa: E731
    f2 = lambda q, s: hand_lengths(a1, a2, b1, b2, 0.0, q)[1] - m2 - s * STROKE / 2   # noqa: E731
    edges = []
    for f, lo, hi, q0 in ((f1, -np.pi / 2, np.pi / 2, Q_NOM[0]), (f2, -np.pi, 0.0, Q_NOM[1])):
        ends = []
        for side in (lo, hi):
            grid = np.linspace(q0, side, 2001)
            vals = np.array([max(f(q, 1.0), -f(q, -1.0)) for q in grid])
            k = np.flatnonzero(vals >= 0)
            if k.size == 0:
                ends.append(side)
            else:
                s = 1.0 if f(grid[k[0]], 1.0) >= 0 else -1.0
                ends.append(brentq(lambda q, f=f, s=s: f(q, s), grid[k[0] - 1], grid[k[0]], xtol=1e-14))
        edges.append(sorted(ends))
    return np.array(edges)


def test_e2_matches_closed_form_and_monte_carlo(paper, space, rng):
    designs = [space.nominal(paper), np.array([0.1, 0.1, 0.15, 0.15]), np.array([0.22, 0.12, 0.29, 0.18])]
    for x in designs:
        robot = space.robot_at(paper, x)
        box = _hand_box(*x)
        np.testing.assert_allclose(stroke_box(robot), box, atol=1e-10)
        # area of the tip image of the box: ∫∫ ℓ1ℓ2 |sin q2| dq = ℓ1ℓ2 Δq1 |cos q2a − cos q2b|
        closed = L1 * L2 * (box[0, 1] - box[0, 0]) * abs(np.cos(box[1, 0]) - np.cos(box[1, 1]))
        e2 = workspace_area(robot)
        assert e2 == pytest.approx(closed, rel=1e-10)
        # Monte-Carlo: tip points in a bounding box, two-link inverse kinematics (both elbows),
        # reachable if some solution has both pistons inside the stroke on the nominal side
        n = 1_500_000  # relative standard error ≈ 0.5 % for these areas
        px = rng.uniform(-0.2, 1.0, n)
        pz = rng.uniform(-0.8, 1.2, n) - H0
        c2 = (px ** 2 + pz ** 2 - L1 ** 2 - L2 ** 2) / (2 * L1 * L2)
        ok = np.abs(c2) <= 1
        hit = np.zeros(n, bool)
        m1, m2 = hand_lengths(*x, *Q_NOM)
        for elbow in (1.0, -1.0):
            q2 = elbow * np.arccos(np.clip(c2, -1, 1))
            q1 = np.arctan2(pz, px) - np.arctan2(L2 * np.sin(q2), L1 + L2 * np.cos(q2))
            q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
            l1, l2 = hand_lengths(*x, q1, q2)
            hit |= ok & (np.abs(l1 - m1) <= STROKE / 2) & (np.abs(l2 - m2) <= STROKE / 2) \
                & (np.abs(q1) < np.pi / 2) & (q2 < 0)
        mc = hit.mean() * 1.2 * 2.0
        assert mc == pytest.approx(e2, rel=0.02), (x, mc, e2)


def test_e3_static_equals_hand_gravity_force(paper, space):
    # u = 0: the rest state is an equilibrium, so F_e = J_e^{-T} g(q_nom) throughout
    problem = DesignProblem(paper, space, ("e3",), normalize=False,
                            step=StepResponse(amplitude=0.0, duration=0.02, n_samples=21, rtol=1e-10))
    for x in (space.nominal(paper), np.array([0.12, 0.2, 0.27, 0.16])):
        res = problem.evaluate(x)
        expected = np.linalg.norm(np.linalg.solve(hand_jacobian(Q_NOM).T, hand_gravity(Q_NOM)))
        assert res.values["e3"] == pytest.approx(expected, rel=1e-7)


def test_e3_step_response_against_quasi_static_balance(paper, space):
    # After the valve transient the arm moves slowly: J_eᵀ F_e = g(q) + D v (inertia negligible).
    x = np.array([0.15, 0.15, 0.2, 0.2])
    robot = space.robot_at(paper, x)
    traj = hp.simulate(robot, robot.rest_state(), 0.2, hp.inputs.step(1e-3), method="RK45", rtol=1e-8,
                       t_eval=np.linspace(0, 0.2, 401))
    qT, vT = traj.q[-1], traj.v[-1]
    f_qs = np.linalg.solve(hand_jacobian(qT).T, hand_gravity(qT) + 363.0 * vT)
    f_sim = traj.ee_force[-1][[0, 2]]
    np.testing.assert_allclose(f_sim, f_qs, rtol=2e-3)
    assert np.linalg.norm(363.0 * vT) > 0.05 * np.linalg.norm(hand_gravity(qT))  # the damping term matters
    # e3 is the peak: at least the static and the final force, and it equals the trajectory's maximum
    problem = DesignProblem(paper, space, ("e3",), normalize=False, step=StepResponse(rtol=1e-8))
    e3 = problem.evaluate(x).values["e3"]
    norms = np.linalg.norm(traj.ee_force, axis=1)
    assert norms.max() <= e3 <= norms.max() * (1 + 1e-3)
    assert e3 > np.linalg.norm(f_qs) and e3 > norms[0]
    # the vectorised endpoint force used with the compiled engine equals the Trajectory's
    np.testing.assert_allclose(endpoint_forces(robot, traj.states, "pressure"), traj.ee_force, atol=1e-9)


def test_weighted_normalised_score_and_user_objective(paper, space):
    def final_lift(robot, traj):
        return float(traj.q[-1, 0])

    user = Objective("lift", final_lift, unit="rad")
    problem = DesignProblem(paper, space, ("e1", "e2", user), {"e1": 0.5, "e2": 0.25, "lift": 0.25},
                            step=StepResponse(duration=0.05, n_samples=51))
    nom = problem.nominal_values
    assert problem.nominal_result().score == pytest.approx(1.0)
    x = np.array([0.2, 0.12, 0.25, 0.16])
    res = problem.evaluate(x)
    robot = space.robot_at(paper, x)
    # the problem's own integrator (the default step response's: method "auto" at its accuracy)
    traj = hp.simulate(robot, robot.rest_state(), 0.05, hp.inputs.step(1e-3), t_eval=np.linspace(0, 0.05, 51),
                       engine=problem.engine, **problem.step.solver())
    assert res.values["lift"] == pytest.approx(traj.q[-1, 0], rel=1e-9)
    expected = 0.5 * manipulability(robot) / nom["e1"] + 0.25 * workspace_area(robot) / nom["e2"] \
        + 0.25 * traj.q[-1, 0] / nom["lift"]
    assert res.score == pytest.approx(expected, rel=1e-9)
    with pytest.raises(DesignError, match="unknown objectives \\['e7'\\]"):
        DesignProblem(paper, space, ("e1",), {"e7": 1.0})
    with pytest.raises(DesignError, match="unknown objective 'e9'"):
        DesignProblem(paper, space, ("e9",))
    with pytest.raises(DesignError, match="unknown case"):
        DesignProblem(paper, space, weights="III")


# --------------------------------------------------------------------------- optimisers
def test_pso_reproducible_bounded_and_settling(paper, space):
    problem = DesignProblem(paper, space, ("e1", "e2"), {"e1": 0.3, "e2": 0.7})
    a = pso(problem, n_particles=10, iterations=25, seed=7)
    b = pso(problem, n_particles=10, iterations=25, seed=7)
    c = pso(problem, n_particles=10, iterations=25, seed=8)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert not np.array_equal(a.positions, c.positions)
    assert a.positions.shape == (26, 10, 4) and a.scores.shape == (26, 10)
    assert np.all(a.positions >= space.lower) and np.all(a.positions <= space.upper)
    assert np.all(np.diff(a.best_score) >= 0) and a.n_evaluations == 260
    # with inertia 1 the linearly shrinking clamp makes the swarm settle on one point
    assert np.max(np.ptp(a.positions[-1], axis=0)) < 0.02 * np.max(space.upper - space.lower)
    # e1 and e2 both grow as the moment arms shrink: the optimum is the lower corner
    np.testing.assert_allclose(a.x, space.lower, atol=2e-3)


def _bowl(robot, traj):
    """An interior optimum: −|rod-end x coordinates − 0.22 m|² (+1 so the nominal value is non-zero)."""
    return 1.0 - sum((c.rod_point[0] - 0.22) ** 2 for c in robot.cylinders)


def test_inertia_one_needs_the_shrinking_velocity_clamp(paper, space):
    problem = DesignProblem(paper, space, (Objective("bowl", _bowl, needs_trajectory=False),), normalize=False)
    runs = {s: pso(problem, n_particles=10, iterations=30, seed=4, clamp_schedule=s) for s in ("linear", "constant")}
    step = {s: np.abs(r.positions[-1] - r.positions[-2]).max() for s, r in runs.items()}
    assert step["constant"] > 10 * step["linear"]   # a constant clamp keeps the swarm moving at full speed
    spread = {s: np.ptp(r.positions[-1], axis=0).max() for s, r in runs.items()}
    assert spread["linear"] < 0.3 * spread["constant"]  # the shrinking clamp gathers the swarm
    np.testing.assert_allclose(runs["linear"].x[2:], [0.22, 0.22], atol=5e-3)


def test_pressure_and_casimir_reach_the_same_optimum(paper, space):
    runs = {}
    for rep in ("pressure", "casimir"):
        # one fixed integrator for both forms (auto would pick a tolerance per form): the forms must agree
        problem = DesignProblem(paper, space, weights="I", representation=rep,
                                step=StepResponse(duration=0.05, n_samples=101, method="RK45"))
        runs[rep] = pso(problem, n_particles=4, iterations=3, seed=3)
    p, c = runs["pressure"], runs["casimir"]
    np.testing.assert_allclose(c.x, p.x, atol=1e-12)
    np.testing.assert_allclose(c.scores, p.scores, rtol=1e-6)
    assert c.score == pytest.approx(p.score, rel=1e-6)


def test_scipy_and_pymoo_use_the_same_problem(paper, space):
    problem = DesignProblem(paper, space, ("e1", "e2"))
    nominal = problem.nominal_result().score
    de = run_differential_evolution(problem, maxiter=3, popsize=3, seed=1)
    assert de.score > nominal and np.all(de.x >= space.lower) and np.all(de.x <= space.upper)
    assert de.result.score == pytest.approx(problem.evaluate(de.x).score)
    ga = run_pymoo(problem, n_gen=3, seed=1)
    assert ga.score > nominal and ga.positions.shape[2] == 4
    from pymoo.algorithms.moo.nsga2 import NSGA2

    mo = run_pymoo(problem, NSGA2(pop_size=8), n_gen=2, seed=1, multi=True)
    assert len(mo.settings["pareto_x"]) >= 1


def test_pso_on_a_process_pool_equals_serial(paper, space):
    from concurrent.futures import ProcessPoolExecutor

    problem = DesignProblem(paper, space, ("e1", "e2"))
    serial = pso(problem, n_particles=6, iterations=3, seed=2)
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = pso(problem, n_particles=6, iterations=3, seed=2, executor=ex)
    np.testing.assert_array_equal(serial.positions, par.positions)
    np.testing.assert_array_equal(serial.scores, par.scores)


def test_a_population_goes_to_the_workers_as_batches_and_equals_serial(paper, space):
    # e3 needs step responses: each worker scores its share of the population as one batch.
    import pickle
    from concurrent.futures import ProcessPoolExecutor

    from hydropin.design.problem import _RECEIVED, _Shipped

    problem = DesignProblem(paper, space, ("e1", "e2", "e3"), "I")
    X = space.lower + np.random.default_rng(4).random((7, space.dim)) * (space.upper - space.lower)
    serial = problem.evaluate_batch(X)
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = problem.evaluate_batch(X, ex)
        small = problem.evaluate_batch(X, ex, chunksize=2)
    for a, b, c in zip(serial, par, small):
        assert a.status == b.status == c.status and a.values == b.values == c.values and a.score == b.score
    assert {r.stats.get("rhs_count") for r in serial if r.status == "ok"} == \
        {r.stats.get("rhs_count") for r in par if r.status == "ok"}
    with pytest.raises(DesignError, match="chunksize"):
        problem.evaluate_batch(X, ThreadPoolExecutor(1), chunksize=0)
    # a worker unpickles a problem once per content, and a changed problem anew
    _RECEIVED.clear()
    sent = pickle.dumps(_Shipped(problem))
    assert pickle.loads(sent) is pickle.loads(sent)
    other = problem.with_options(weights={"e1": 1.0, "e2": 0.0, "e3": 0.0})
    assert pickle.loads(pickle.dumps(_Shipped(other))) is not pickle.loads(sent)


def test_repeated_designs_are_answered_from_the_cache_with_the_same_results(paper, space):
    """A design vector scored before is not simulated again: the same numbers, flagged as cached;
    anything a score depends on (weights, nominal values) empties the cache."""
    import pickle

    from hydropin.design.problem import _Shipped

    problem = DesignProblem(paper, space, ("e1", "e2", "e3"), "I")
    plain = problem.with_options(cache=False)
    rng = np.random.default_rng(7)
    X = space.lower + rng.random((4, space.dim)) * (space.upper - space.lower)
    X = np.concatenate([X, X[[1, 1, 3]], [space.lower]])        # repeats within the batch, and a corner
    simulated = []

    def counting(problem_):
        inner = problem_._evaluate_serial
        problem_._evaluate_serial = lambda Y: simulated.append(len(Y)) or inner(Y)

    counting(problem)
    first = problem.evaluate_batch(X)
    again = problem.evaluate_batch(X[::-1])
    assert simulated == [5]                                     # 5 distinct designs, each simulated once
    expect = plain.evaluate_batch(X)
    for a, b in zip(first, expect):
        assert a.status == b.status and a.values == b.values and a.score == b.score
    assert [bool(r.stats.get("cached")) for r in first] == [False] * 4 + [True] * 3 + [False]
    assert all(r.stats.get("cached") and r.wall_time == 0.0 for r in again)
    assert [r.score for r in again] == [r.score for r in first[::-1]]
    again[0].values["e1"] = -1.0                                # a caller's change stays with the caller
    assert problem.evaluate_batch(X[-1:])[0].values == first[-1].values
    other = DesignProblem(paper, space, ("e1", "e2", "e3"), "I")   # the cache does not travel to workers
    _ = other.nominal_values
    before = pickle.dumps(_Shipped(other))
    other.evaluate_batch(X)
    assert pickle.dumps(_Shipped(other)) == before and len(other._scored) == 5
    problem.weights = {"e1": 1.0, "e2": 0.0, "e3": 0.0}          # a new score: nothing stale is served
    rescored = problem.evaluate_batch(X[:1])
    assert simulated == [5, 1] and rescored[0].score == pytest.approx(rescored[0].normalized["e1"])
    problem.set_nominal_values({"e1": 1.0, "e2": 1.0, "e3": 1.0})
    assert problem.evaluate_batch(X[:1])[0].score == pytest.approx(first[0].values["e1"]) and simulated[-1] == 1
    # another robot in place of the first (a variant with other areas): scored again, not served from the cache
    problem.robot = paper.replace_cylinder("cyl1", cap_area=9e-4)
    swapped = problem.evaluate_batch(X[:1])[0]
    assert simulated[-1] == 1 and len(simulated) == 4 and swapped.values["e3"] != first[0].values["e3"]


def test_the_cache_stays_bounded_and_a_batch_larger_than_it_is_whole(paper, space, monkeypatch):
    import hydropin.design.problem as problem_module

    monkeypatch.setattr(problem_module, "CACHE_SIZE", 3)
    problem = DesignProblem(paper, space, ("e1", "e2"))
    X = space.lower + np.random.default_rng(8).random((5, space.dim)) * (space.upper - space.lower)
    problem.evaluate_batch(X[:2])
    out = problem.evaluate_batch(np.concatenate([X[:2], X[2:], X[:1]]))      # 2 hits, 3 new, a repeat
    assert [bool(r.stats.get("cached")) for r in out] == [True, True, False, False, False, True]
    assert len(problem._scored) == 3 and out[0].values == out[-1].values


def test_pso_with_the_cache_follows_the_same_swarm(paper, space):
    problem = DesignProblem(paper, space, ("e1", "e2", "e3"), "I", engine="compiled")
    cached = pso(problem, n_particles=6, iterations=12, seed=3)
    fresh = pso(problem.with_options(cache=False), n_particles=6, iterations=12, seed=3)
    np.testing.assert_array_equal(cached.positions, fresh.positions)
    np.testing.assert_array_equal(cached.scores, fresh.scores)
    assert cached.n_cached > 0 and fresh.n_cached == 0 and cached.summary()["n_cached"] == cached.n_cached
    assert cached.n_evaluations == fresh.n_evaluations == 6 * 13


def test_all_infeasible_swarm_is_an_error(paper):
    arm_space = DesignSpace((DesignVariable("a1", -1e-9, 1e-9, field="base_point", cylinder="cyl1", component="z",
                                            offset=H0, scale=-1.0),))
    problem = DesignProblem(paper, arm_space, ("e1",))
    with pytest.raises(DesignError, match="every design the swarm visited was infeasible"):
        pso(problem, n_particles=3, iterations=1)


# --------------------------------------------------------------------------- CLI
def test_cli_optimize_writes_results(tmp_path, capsys):
    from hydropin.apps.design_cli import add_optimize_arguments, run_optimize

    parser = add_optimize_arguments(argparse.ArgumentParser())
    args = parser.parse_args(["paper_2dof", "--weights", "e1=0.5,e2=0.5", "--objectives", "e1,e2", "--iterations", "4",
                              "--out", str(tmp_path / "opt"), "--engine", "reference", "--quiet"])
    assert run_optimize(args) == 0
    out = json.loads((tmp_path / "opt" / "result.json").read_text())
    assert out["weights"] == {"e1": 0.5, "e2": 0.5} and set(out["x"]) == {"a1", "a2", "b1", "b2"}
    assert_figure(tmp_path / "opt" / "convergence.png")
    assert_figure(tmp_path / "opt" / "arm.png")
    assert "optimum: a1 =" in capsys.readouterr().out
    bad = parser.parse_args(["paper_2dof", "--weights", "e1=x"])
    with pytest.raises(DesignError, match="--weights"):
        run_optimize(bad)
    with pytest.raises(DesignError, match="no default design space"):
        run_optimize(parser.parse_args(["excavator_3dof"]))


def test_compiled_engine_plugs_in_without_code_changes(paper, space, rng):
    pytest.importorskip("casadi")
    ref = DesignProblem(paper, space, weights="I", step=StepResponse(duration=0.05, n_samples=101, rtol=1e-9))
    fast = ref.with_options(engine="compiled")
    X = random_designs(space, rng, 3)
    a, b = ref.evaluate_batch(X), fast.evaluate_batch(X)   # b: one batched compiled call
    single = [fast.evaluate(x) for x in X]                   # one compiled call per design
    for ra, rb, rs in zip(a, b, single):
        assert ra.values["e1"] == rb.values["e1"] and ra.values["e2"] == rb.values["e2"]
        assert rb.values["e3"] == pytest.approx(ra.values["e3"], rel=1e-6)
        assert rs.values == rb.values


def test_objectives_on_a_three_joint_arm(excavator):
    # planar 3-DOF: e1 is √det(J_c J_cᵀ) over the (x, z) plane; e2 (an area over 2 joints) is refused clearly
    from hydropin.design.objectives import cylinder_jacobian

    Jc = cylinder_jacobian(excavator)[[0, 2]]
    assert manipulability(excavator) == pytest.approx(np.sqrt(np.linalg.det(Jc @ Jc.T)), rel=1e-10)
    with pytest.raises(DesignError, match="2-DOF arms"):
        workspace_area(excavator)
    space = space_from_mapping({"robot": "excavator_3dof", "variables": [
        {"name": "boom_area", "cylinder": "boom", "field": "cap_area", "bounds": [2e-3, 4e-3]}]})
    problem = DesignProblem(excavator, space, ("e1", "e3"), step=StepResponse(duration=0.02, n_samples=21))
    res = problem.evaluate([3e-3])
    assert res.feasible and res.values["e1"] == pytest.approx(problem.nominal_values["e1"])  # areas do not move the tip
    assert res.stats["steps"] > 0


def test_paper_reproduction_writes_section_and_figures(tmp_path):
    from hydropin.apps.paper.design import run_paper_design

    out = run_paper_design(tmp_path / "design", iterations=2, particles=4, cases=("I",), link_prefix="design/")
    md = out["markdown"]
    assert md.startswith("## Design optimisation") and "| I | pressure |" in md and "| I | casimir |" in md
    assert "![design_arms](design/design_arms.png)" in md
    for p in out["figures"]:
        assert_figure(p)
    p, c = out["results"][("I", "pressure")], out["results"][("I", "casimir")]
    np.testing.assert_allclose(p.x, c.x, atol=1e-12)
    assert set(out["wall_times"]) == {("I", "pressure"), ("I", "casimir")}
    # the second e3 variant: the same case with the tip against a wall, where e3 is the blocked tip's force
    assert "### e3 with the tip against a wall" in md and set(out["wall_variant_times"]) == {"I"}
    assert out["wall_nominal"]["e3"] > 5 * p.result.values["e3"] / p.result.normalized["e3"]
