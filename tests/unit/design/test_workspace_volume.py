"""The sampled workspace measure (issue 13, item 1) and e2 on any arm, against independent computations.

paper_2dof has an exact reference (e2's Gauss–Legendre quadrature); panda is checked against a plain
Monte-Carlo written here with Pinocchio alone; excavator_3dof (3 joints onto a plane, redundant)
against a fine occupancy estimate from forward kinematics written here in numpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import HAVE_ERD

import hydropin as hp
from hydropin.design import DesignProblem, DesignSpace, DesignVariable
from hydropin.design.objectives import (
    BUILTIN,
    E2,
    WorkspaceEstimate,
    workspace_area,
    workspace_estimate,
    workspace_measures,
    workspace_volume,
)
from hydropin.errors import DesignError

needs_erd = pytest.mark.skipif(not HAVE_ERD, reason="example-robot-data not installed")


@pytest.fixture(scope="module")
def paper():
    return hp.load_robot("paper_2dof")


@pytest.fixture(scope="module")
def excavator():
    return hp.load_robot("excavator_3dof")


@pytest.fixture(scope="module")
def panda():
    return hp.load_robot("panda_3cyl")


# --------------------------------------------------------------------------- independent kinematics
def _axis(model, j: int) -> np.ndarray:
    """The rotation axis of revolute joint j in its own frame."""
    name = model.joints[j].shortname()
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(model.joints[j].extract().axis, dtype=float)
    assert name[:-1] == "JointModelR", f"this test's kinematics handles revolute joints, got {name}"
    return np.eye(3)["XYZ".index(name[-1])]


def _world_points(model, data, robot):
    """Per cylinder: world rod and base pin positions and each spanned joint's (axis, origin, moves rod?)."""
    def world(j, p):
        return np.asarray(data.oMi[j].act(np.asarray(p, float))) if j else np.asarray(p, float)

    return [(world(c.rod_joint, c.rod_point_joint), world(c.base_joint, c.base_point_joint)) for c in robot.cylinders]


def _subtree_of(model, j: int, body_joint: int) -> bool:
    """True when the body of ``body_joint`` moves with joint ``j`` (j on its support path)."""
    k = body_joint
    while k > 0:
        if k == j:
            return True
        k = model.parents[k]
    return False


def _feasible_by_hand(robot, data, q, G0_sign) -> tuple[bool, np.ndarray]:
    """Strokes, dead points (moment-arm signs as at q_nominal) at posture q with Pinocchio alone
    (forwardKinematics already run); returns (feasible, signs of the spanned moment arms)."""
    model = robot.model
    signs = {}
    ok = True
    for i, (c, (rr, rb)) in enumerate(zip(robot.cylinders, _world_points(model, data, robot))):
        d = rr - rb
        L = np.linalg.norm(d)
        e = d / L
        ok &= abs(L - robot.params.mid_length[i]) <= 0.5 * robot.params.stroke[i]
        for j in range(1, model.njoints):
            on_rod, on_base = _subtree_of(model, j, c.rod_joint), _subtree_of(model, j, c.base_joint)
            if on_rod == on_base:
                continue      # j moves both pins or neither: not spanned
            w = data.oMi[j].rotation @ _axis(model, j)
            p = data.oMi[j].translation
            rate = np.cross(w, rr - p) if on_rod else -np.cross(w, rb - p)
            signs[(i, j)] = np.sign(e @ rate)
    if G0_sign is not None:
        ok &= all(s == G0_sign[key] for key, s in signs.items() if G0_sign[key] != 0)
    return bool(ok), signs


def _limits(robot, j: int) -> tuple[float, float]:
    model, q0 = robot.model, robot.q_nominal
    k = model.idx_qs[j]
    return max(model.lowerPositionLimit[k], q0[k] - np.pi), min(model.upperPositionLimit[k], q0[k] + np.pi)


# --------------------------------------------------------------------------- paper_2dof: exact reference
def test_paper_jacobian_estimate_matches_exact_quadrature(paper):
    exact = workspace_area(paper)
    est = workspace_estimate(paper)
    assert isinstance(est, WorkspaceEstimate) and est.method == "jacobian" and est.dimension == 2
    assert est.joints == ("joint1", "joint2") and est.samples >= 2 ** 14
    assert abs(est.value - exact) <= max(est.error, 1e-12 * exact)
    assert est.value == pytest.approx(exact, rel=1e-2)
    # a coarse run has a real error bar and must still cover the exact value
    coarse = workspace_estimate(paper, samples=64, replicates=8)
    assert coarse.error > 0 and abs(coarse.value - exact) <= coarse.error


def test_paper_occupancy_bracket_contains_exact(paper):
    exact = workspace_area(paper)
    for n in (2 ** 14, 2 ** 16):
        est = workspace_estimate(paper, samples=n, method="occupancy")
        assert est.method == "occupancy" and est.dimension == 2 and est.cell > 0
        assert est.value - est.error <= exact <= est.value + est.error
        assert est.error < 0.1 * exact


def test_e2_on_paper_is_still_the_exact_quadrature(paper):
    space = hp.design.planar_arm_space(paper)
    rng = np.random.default_rng(3)
    robots = [paper] + [space.robot_at(paper, space.lower + u * (space.upper - space.lower))
                        for u in rng.random((4, space.dim))]
    exact = [workspace_area(r) for r in robots]
    assert [E2(r) for r in robots] == exact                   # bit-identical, not approximately
    assert workspace_measures(robots) == exact
    assert E2.batch(robots) == exact
    # the sampled objective is a different number (its own estimate), registered on its own
    assert BUILTIN["workspace_volume"](paper) == workspace_volume(paper) != exact


# --------------------------------------------------------------------------- panda: plain Monte-Carlo by hand
def _panda_box_by_hand(robot, joints, step=2e-3, pad=0.02):
    """Per driven joint, the feasible interval around q_nominal found by stepping one joint at a time with
    Pinocchio (every cylinder spans one joint on panda), padded so the box surely contains the set."""
    import pinocchio as pin

    model, data, q0 = robot.model, robot.model.createData(), robot.q_nominal
    pin.forwardKinematics(model, data, q0)
    _, sign0 = _feasible_by_hand(robot, data, q0, None)
    box = []
    for j in joints:
        k = model.idx_qs[j]
        lo_lim, hi_lim = _limits(robot, j)
        edges = []
        for direction, limit in ((-1.0, lo_lim), (1.0, hi_lim)):
            t = q0[k]
            while (t + direction * step - limit) * direction <= 0:
                q = q0.copy()
                q[k] = t + direction * step
                pin.forwardKinematics(model, data, q)
                if not _feasible_by_hand(robot, data, q, sign0)[0]:
                    break
                t = q[k]
            edges.append(t)
        box.append((max(edges[0] - pad, lo_lim), min(edges[1] + pad, hi_lim)))
    return np.array(box), sign0


@needs_erd
def test_panda_volume_matches_plain_monte_carlo_with_pinocchio(panda):
    import pinocchio as pin

    est = workspace_estimate(panda)
    assert est.method == "jacobian" and est.dimension == 3
    assert est.joints == ("panda_joint1", "panda_joint2", "panda_joint4")
    assert E2(panda) == est.value and E2.batch([panda]) == [est.value]
    assert 0 < est.error <= 0.02 * est.value

    model, data = panda.model, panda.model.createData()
    joints = [model.getJointId(n) for n in est.joints]
    box, sign0 = _panda_box_by_hand(panda, joints)
    cols = [model.idx_vs[j] for j in joints]
    rng = np.random.default_rng(11)
    n = 6000
    U = box[:, 0] + rng.random((n, 3)) * (box[:, 1] - box[:, 0])
    f = np.zeros(n)
    for s, u in enumerate(U):
        q = panda.q_nominal.copy()
        q[[model.idx_qs[j] for j in joints]] = u
        pin.forwardKinematics(model, data, q)
        if not _feasible_by_hand(panda, data, q, sign0)[0]:
            continue
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, panda.end_effector_id, pin.LOCAL_WORLD_ALIGNED)[:3][:, cols]
        f[s] = np.sqrt(np.linalg.det(J.T @ J))
    size = np.prod(box[:, 1] - box[:, 0])
    mc, mc_err = size * f.mean(), 1.96 * size * f.std(ddof=1) / np.sqrt(n)
    assert 0.5 < np.mean(f > 0) < 1.0        # the padded box reaches outside the feasible set: a real test
    assert abs(est.value - mc) <= np.hypot(est.error, mc_err)
    assert mc_err < 0.02 * mc                # ... and a tight one


@needs_erd
def test_panda_objectives_refuse_nothing_and_are_positive(panda):
    for name in ("e1", "e2", "force_capacity", "workspace_volume"):
        obj = BUILTIN[name]
        assert obj.refusal(panda) is None, name
        value = obj(panda)
        assert np.isfinite(value) and value > 0, (name, value)


@needs_erd
def test_panda_design_problem_evaluates_nominal_without_simulating(panda, monkeypatch):
    space = DesignSpace((
        DesignVariable("s_lever", 0.06, 0.10, field="rod_point", cylinder="slew", component="x"),
        DesignVariable("e_base", 0.06, 0.10, field="base_point", cylinder="elbow", component="x"),
    ))
    problem = DesignProblem(panda, space, ("e1", "e2", "force_capacity"))
    assert not problem.needs_trajectory

    def no_simulation(*args, **kwargs):
        raise AssertionError("a kinematic objective simulated")

    monkeypatch.setattr(hp, "simulate", no_simulation)
    monkeypatch.setattr(DesignProblem, "_trajectories", no_simulation)
    nominal = problem.nominal_values
    assert set(nominal) == {"e1", "e2", "force_capacity"}
    assert all(np.isfinite(v) and v > 0 for v in nominal.values())
    assert nominal["e2"] == workspace_volume(panda)
    res = problem.evaluate(space.nominal(panda))
    assert res.status == "ok" and res.values == nominal      # the same design reproduces its values exactly


# --------------------------------------------------------------------------- excavator: redundant, occupancy
def _chain_fk(robot, Q):
    """Joint rotations and origins {j: (N, 3, 3), (N, 3)} of an all-revolute chain at postures Q (N, nq),
    composed in numpy from the model's joint placements (no hydropin kinematics)."""
    model = robot.model
    n = len(Q)
    R = {0: np.broadcast_to(np.eye(3), (n, 3, 3))}
    p = {0: np.zeros((n, 3))}
    for j in range(1, model.njoints):
        a = _axis(model, j)
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        q = Q[:, model.idx_qs[j]]
        Rq = np.eye(3) + np.sin(q)[:, None, None] * K + (1 - np.cos(q))[:, None, None] * (K @ K)
        M = model.jointPlacements[j]
        par = model.parents[j]
        R[j] = R[par] @ M.rotation @ Rq
        p[j] = p[par] + np.einsum("nij,j->ni", R[par], M.translation)
    return R, p


def _excavator_by_hand(robot, Q, sign0=None):
    """Feasibility (N,) and tip positions (N, 3) at postures Q: strokes and the signs of the moment arms
    e · (ω_j × (r − p_j)) of every spanned joint j, with :func:`_chain_fk`; ``sign0`` None returns the signs."""
    model = robot.model
    R, p = _chain_fk(robot, Q)

    def world(j, pt):
        return p[j] + np.einsum("nij,j->ni", R[j], np.asarray(pt, float))

    ok = np.ones(len(Q), bool)
    signs = {}
    for i, c in enumerate(robot.cylinders):
        rr, rb = world(c.rod_joint, c.rod_point_joint), world(c.base_joint, c.base_point_joint)
        L = np.linalg.norm(rr - rb, axis=1)
        e = (rr - rb) / L[:, None]
        ok &= np.abs(L - robot.params.mid_length[i]) <= 0.5 * robot.params.stroke[i]
        for j in range(1, model.njoints):
            on_rod, on_base = _subtree_of(model, j, c.rod_joint), _subtree_of(model, j, c.base_joint)
            if on_rod == on_base:
                continue
            w = R[j] @ _axis(model, j)
            rate = np.cross(w, rr - p[j]) if on_rod else -np.cross(w, rb - p[j])
            signs[(i, j)] = np.sign(np.einsum("nk,nk->n", e, rate))
    if sign0 is None:
        return signs
    for key, s in signs.items():
        if sign0[key][0] != 0:
            ok &= s == sign0[key][0]
    frame = model.frames[robot.end_effector_id]
    return ok, world(frame.parentJoint, frame.placement.translation)


def test_excavator_occupancy_bracket_contains_fine_estimate(excavator):
    import pinocchio as pin

    robot = excavator
    est = workspace_estimate(robot)
    assert est.method == "occupancy" and est.dimension == 2 and est.value > 0 and est.error > 0
    assert E2.refusal(robot) is None and E2(robot) == est.value
    with pytest.raises(DesignError, match="redundant"):
        workspace_estimate(robot, method="jacobian")

    # the numpy forward kinematics of this test against Pinocchio at a few postures
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(5)
    Qc = robot.q_nominal + 0.5 * rng.standard_normal((4, robot.nq))
    sign0 = _excavator_by_hand(robot, robot.q_nominal[None, :])
    _, tip = _excavator_by_hand(robot, Qc, sign0)
    for q, x in zip(Qc, tip):
        pin.framesForwardKinematics(model, data, q)
        assert np.allclose(data.oMf[robot.end_effector_id].translation, x, atol=1e-12)

    # fine estimate: uniform postures in the joint-limit box (the boom joint's range first found by a 1-D
    # scan: its cylinder spans it alone), then a fine occupancy grid in the plane of the arm
    lim = np.array([_limits(robot, j) for j in range(1, model.njoints)])
    scan = np.repeat(robot.q_nominal[None, :], 20001, axis=0)
    scan[:, 0] = np.linspace(*lim[0], 20001)
    inside = scan[_excavator_by_hand(robot, scan, sign0)[0], 0]
    lim[0] = inside.min() - 0.01, inside.max() + 0.01
    Y = []
    for _ in range(16):
        Q = lim[:, 0] + rng.random((2 ** 16, robot.nq)) * (lim[:, 1] - lim[:, 0])
        ok, tip = _excavator_by_hand(robot, Q, sign0)
        Y.append(tip[ok])
    Y = np.concatenate(Y)
    assert np.ptp(Y[:, 1]) < 1e-9                         # the arm moves in its x-z plane
    Y, h = Y[:, [0, 2]], 0.02
    idx = np.floor((Y - Y.min(axis=0)) / h).astype(int) + 1
    grid = np.zeros(idx.max(axis=0) + 2, bool)
    grid[idx[:, 0], idx[:, 1]] = True
    inner = grid & np.roll(grid, 1, 0) & np.roll(grid, -1, 0) & np.roll(grid, 1, 1) & np.roll(grid, -1, 1)
    lo, hi = inner.sum() * h * h, grid.sum() * h * h
    fine = 0.5 * (lo + hi)
    assert hi - lo < est.error                           # the fine estimate is much sharper than the default
    assert est.value - est.error <= fine <= est.value + est.error
    # 16x the samples: a bracket half as wide that still holds the fine value (it is narrow enough to
    # exclude a stroke test at 0.6 L instead of L/2, or one without the dead-point test: 2.87 and 2.89 m²
    # at its lower end)
    big = workspace_estimate(robot, samples=2 ** 18)
    assert big.error < 0.5 * est.error
    assert big.value - big.error <= fine <= big.value + big.error


# --------------------------------------------------------------------------- convergence and determinism
def test_error_shrinks_with_samples_and_seed_repeats(paper, excavator):
    # coarse runs, so that the replicate spread is far above round-off
    small = workspace_estimate(paper, samples=256, replicates=16)
    large = workspace_estimate(paper, samples=1024, replicates=16)
    assert large.error * 1.5 <= small.error
    occ_small = workspace_estimate(excavator, samples=2 ** 13)
    occ_large = workspace_estimate(excavator, samples=2 ** 15)
    assert occ_large.error * 1.5 <= occ_small.error
    for robot in (paper, excavator):
        a, b = workspace_estimate(robot, seed=4), workspace_estimate(robot, seed=4)
        assert a == b
        assert workspace_estimate(robot, seed=5).value != a.value


def test_arguments_are_checked(paper):
    with pytest.raises(DesignError, match="`method`"):
        workspace_estimate(paper, method="grid")
    with pytest.raises(DesignError, match="`replicates`"):
        workspace_estimate(paper, replicates=1)
    with pytest.raises(DesignError, match="`samples`"):
        workspace_estimate(paper, samples=4, replicates=4)


# --------------------------------------------------------------------------- refusals, before any simulation
def test_refusals_name_the_robot_before_simulating(paper, monkeypatch):
    no_ee = dataclasses.replace(paper, end_effector=None)
    for name in ("e2", "workspace_volume"):
        why = BUILTIN[name].refusal(no_ee)
        assert why is not None and "'paper_2dof'" in why and "end effector" in why and "end_effector" in why
    with pytest.raises(DesignError, match="no end effector"):
        workspace_volume(no_ee)
    on_base = dataclasses.replace(paper, end_effector="pedestal")      # a frame the joints do not move
    why = E2.refusal(on_base)
    assert why is not None and "'paper_2dof'" in why and "does not move" in why and "`end_effector`" in why
    assert BUILTIN["workspace_volume"].refusal(on_base) == why
    no_cyl = hp.load_robot("arm_1dof")
    no_cyl = dataclasses.replace(no_cyl, cylinders=())
    why = E2.refusal(no_cyl)
    assert why is not None and "'arm_1dof'" in why and "no cylinders" in why

    def no_simulation(*args, **kwargs):
        raise AssertionError("refused objectives must not simulate")

    monkeypatch.setattr(DesignProblem, "_trajectories", no_simulation)
    with pytest.raises(DesignError, match=r"\['e2'\] cannot be computed for robot 'paper_2dof'.*end effector"):
        DesignProblem(no_ee, hp.design.planar_arm_space(paper), ("e2",))


@needs_erd
def test_quadruped_varies_only_the_legs_joints_that_move_its_foot():
    hyq = hp.load_robot("hyq")
    model = hyq.model
    est = workspace_estimate(hyq)
    foot_chain = set()
    j = int(model.frames[hyq.end_effector_id].parentJoint)
    while j > 0:
        foot_chain.add(model.names[j])
        j = model.parents[j]
    assert set(est.joints) <= foot_chain and len(est.joints) == 3     # one leg, not all twelve joints
    assert est.method == "jacobian" and est.dimension == 3 and 0 < est.error < 0.02 * est.value
    assert E2.refusal(hyq) is None and E2(hyq) == est.value


def test_bad_workspace_arguments_are_named():
    from hydropin.design.objectives import workspace_estimate
    from hydropin.errors import DesignError

    robot = hp.load_robot("paper_2dof")
    cases = ((dict(seed=-1), "seed"), (dict(replicates=np.inf), "replicates"), (dict(samples=np.nan), "samples"),
             (dict(samples=10**8), "samples"), (dict(method=3), "method"), (dict(samples=True), "samples"))
    for kw, name in cases:
        with pytest.raises(DesignError, match=f"`{name}`"):
            workspace_estimate(robot, **kw)
