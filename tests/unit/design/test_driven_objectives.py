"""Issue 24 A.1: objectives take their dimension from the joints the cylinders drive, and an objective that is
zero or round-off at the nominal design is refused at the door by every entry point.

Arms of example-robot-data whose cylinders turn parallel axes (Unitree Z1's joints 2-4, a Panda with cylinders
on joints 2, 4, 6) move the tip in a plane: e1 is the area the cylinders' unit velocities sweep there, computed
here independently by finite differences of Pinocchio's forward kinematics and of the pin distances.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.apps import design_cli
from hydropin.design import optimize
from hydropin.design.objectives import Objective, cylinder_jacobian, driven_velocities, manipulability
from hydropin.design.problem import DesignProblem
from hydropin.design.space import space_from_mapping
from hydropin.errors import DesignError

CYL = """
[[hydraulics.cylinder]]
name = "{name}"
cap_area = 2.0e-4
head_area = 1.2e-4
stroke = 0.08
cap_dead_volume = 2.0e-6
head_dead_volume = 2.0e-6
flow_coefficient = 2.0e-5
viscous_friction = 50.0
base = {{ link = "{base}", xyz = {bxyz} }}
rod_end = {{ link = "{rod}", xyz = {rxyz} }}
"""

#: Z1 with cylinders across joints 2, 3, 4 (parallel y axes); the pins sit off the arm's plane (y != 0) so that
#: the cylinders are not in it either (the old e1 was round-off there, not an exact zero).
Z1 = dict(urdf="z1_description/urdf/z1.urdf", ee="link06", nominal={"joint2": 1.0, "joint3": -1.2, "joint4": 0.2},
          cylinders=[("shoulder", "link01", [0.08, 0.01, 0.0], "link02", [-0.12, 0.013, 0.04]),
                     ("elbow", "link02", [-0.2, 0.012, 0.05], "link03", [0.08, -0.01, 0.06]),
                     ("wrist", "link03", [0.12, 0.0, 0.0], "link04", [0.04, 0.011, 0.04])])
#: A Panda with cylinders across joints 2, 4, 6 (parallel axes with joints 1, 3, 5 at zero).
PANDA = dict(urdf="panda_description/urdf/panda.urdf", ee="panda_hand_tcp",
             nominal={"panda_joint2": 0.3, "panda_joint4": -1.5, "panda_joint6": 1.5},
             cylinders=[("shoulder", "panda_link1", [0.12, 0.0, -0.05], "panda_link2", [0.0, -0.15, 0.06]),
                        ("elbow", "panda_link3", [0.08, 0.0, -0.12], "panda_link4", [-0.05, 0.1, 0.0]),
                        ("wrist", "panda_link5", [0.0, 0.08, -0.1], "panda_link6", [0.08, 0.0, 0.0])])
ARMS = {"z1": Z1, "panda246": PANDA}


def sidecar(spec: dict, end_effector: str | None = None) -> str:
    nominal = "\n".join(f"{k} = {v}" for k, v in spec["nominal"].items())
    cyls = "".join(CYL.format(name=n, base=b, bxyz=bx, rod=r, rxyz=rx) for n, b, bx, r, rx in spec["cylinders"])
    return (f'[hydraulics]\nversion = 1\nurdf = "example-robot-data:{spec["urdf"]}"\nbulk_modulus = 1.5e9\n'
            f'supply_pressure = 16.0e6\njoint_damping = 30.0\nend_effector = "{end_effector or spec["ee"]}"\n\n'
            f"[hydraulics.nominal]\n{nominal}\n{cyls}")


def load(tmp_path, name: str, end_effector: str | None = None):
    path = tmp_path / f"{name}{'_' + end_effector if end_effector else ''}.hydro.toml"
    path.write_text(sidecar(ARMS[name], end_effector))
    return hp.load_robot(path), path


def rod_space(robot) -> dict:
    """Three variables: each cylinder's rod pin x, +-20 % of its nominal value (0.02 m when it is 0)."""
    out = []
    for k, c in enumerate(robot.cylinders):
        x0 = float(c.rod_point[0])
        half = 0.2 * abs(x0) or 0.02
        out.append({"name": f"r{k}", "cylinder": c.name, "field": "rod_point", "component": "x",
                    "bounds": [x0 - half, x0 + half]})
    return {"name": "rods", "variables": out}


# --------------------------------------------------------------------------- the independent e1
def _tip(robot, q):
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    return np.array(data.oMf[robot.end_effector_id].translation)


def _lengths(robot, q):
    model = robot.model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    out = []
    for c in robot.cylinders:
        a = data.oMi[c.base_joint].act(np.asarray(c.base_point_joint, dtype=float))
        b = data.oMi[c.rod_joint].act(np.asarray(c.rod_point_joint, dtype=float))
        out.append(np.linalg.norm(b - a))
    return np.array(out)


def independent_e1(robot, h: float = 1e-6, q=None) -> tuple[float, int]:
    """(e1, task dimension) from central differences: J_e,S and G_S on the driven joints (1-DOF joints here,
    so q and v indices coincide), J_c = J_e,S G_S^-1; e1 is the square root of the sum of the principal minors
    of order d of J_c^T J_c (the d-th elementary symmetric function of its eigenvalues), d the rank of J_e,S."""
    S = driven_velocities(robot)
    assert robot.nq == robot.nv
    q0 = np.array(robot.q_nominal if q is None else q, dtype=float)
    Je, G = np.zeros((3, len(S))), np.zeros((robot.m, len(S)))
    for k, i in enumerate(S):
        dq = np.zeros(robot.nq)
        dq[i] = h
        Je[:, k] = (_tip(robot, q0 + dq) - _tip(robot, q0 - dq)) / (2 * h)
        G[:, k] = (_lengths(robot, q0 + dq) - _lengths(robot, q0 - dq)) / (2 * h)
    d = int(np.linalg.matrix_rank(Je, tol=1e-6 * np.abs(Je).max()))
    M = (Je @ np.linalg.inv(G)).T @ (Je @ np.linalg.inv(G))
    from itertools import combinations

    minors = sum(np.linalg.det(M[np.ix_(c, c)]) for c in combinations(range(M.shape[0]), d))
    return float(np.sqrt(minors)), d


@pytest.mark.parametrize("name", sorted(ARMS))
def test_e1_of_parallel_axis_arms_is_the_planar_area(tmp_path, name):
    robot, _ = load(tmp_path, name)
    e1_ref, d = independent_e1(robot)
    assert d == 2                                       # the cylinders move the tip in a plane
    e1 = manipulability(robot)
    assert e1 == pytest.approx(e1_ref, rel=1e-5)
    # not round-off: the same order as the product of J_c's two largest singular values
    sv = np.linalg.svd(cylinder_jacobian(robot), compute_uv=False)
    assert e1 == pytest.approx(sv[0] * sv[1], rel=1e-12) and sv[2] < 1e-9 * sv[0]


@pytest.mark.parametrize("name", sorted(ARMS))
def test_e1_at_other_postures_has_the_driven_dimension(tmp_path, name):
    """Posture sets (over_postures) read the same rank: every posture of a parallel-axis arm has a planar e1."""
    robot, _ = load(tmp_path, name)
    rng = np.random.default_rng(3)
    S = driven_velocities(robot)
    for _ in range(3):
        q = np.array(robot.q_nominal, dtype=float)
        q[S] += 0.05 * rng.standard_normal(len(S))
        sv = np.linalg.svd(cylinder_jacobian(robot, q), compute_uv=False)
        assert manipulability(robot, q=q) == pytest.approx(sv[0] * sv[1], rel=1e-12)


@pytest.mark.parametrize("name", ["paper_2dof", "excavator_3dof", "panda_3cyl", "ur5", "arm_1dof"])
def test_bundled_e1_unchanged(name):
    """On the bundled robots the driven task rank equals the old rank over all joints: e1 stays as it was
    (the product of J_c's singular values over the rank of the whole J_e)."""
    robot = hp.load_robot(name)
    model = robot.model
    data = model.createData()
    Je = pin.computeFrameJacobian(model, data, robot.q_nominal, robot.end_effector_id,
                                  pin.LOCAL_WORLD_ALIGNED)[:3].reshape(3, robot.nv)
    sv_e = np.linalg.svd(Je, compute_uv=False)
    rank_all = int(np.sum(sv_e > 1e-10 * sv_e[0]))
    sv = np.linalg.svd(cylinder_jacobian(robot), compute_uv=False)
    assert manipulability(robot) == pytest.approx(float(np.prod(sv[:rank_all])), rel=1e-13)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_normalised_e1_of_a_population_is_order_one(tmp_path, name):
    """The swarm of `hydropin optimize` saw normalised e1 = 18.9 from round-off; now every design of the space
    scores e1 within a small factor of the nominal one, and the nominal design scores exactly 1."""
    robot, _ = load(tmp_path, name)
    space = space_from_mapping(rod_space(robot))
    problem = DesignProblem(robot, space, ["e1", "moment_arm"], engine="reference")
    assert problem.nominal_result().normalized["e1"] == 1.0
    X = space.lower + np.random.default_rng(0).random((6, space.dim)) * (space.upper - space.lower)
    res = [r for r in problem.evaluate_batch(X) if r.feasible]
    assert res
    for r in res:
        assert 0.1 < r.normalized["e1"] < 10.0
        assert r.values["e1"] == pytest.approx(manipulability(space.robot_at(robot, r.x)), rel=1e-12)


# --------------------------------------------------------------------------- refused at the door
#: End effectors the driven joints do not move (a link before the first driven joint).
STILL = {"z1": "link01", "panda246": "panda_link1"}


@pytest.mark.parametrize("name", sorted(ARMS))
def test_zero_e1_refused_by_the_problem(tmp_path, name):
    robot, _ = load(tmp_path, name, STILL[name])
    assert manipulability(robot) < 1e-12            # what the problem would have normalised by
    space = space_from_mapping(rod_space(robot))
    for normalize in (True, False):
        with pytest.raises(DesignError) as info:
            DesignProblem(robot, space, ["e1", "moment_arm"], normalize=normalize, engine="reference")
        text = str(info.value)
        assert "e1" in text and "does not move" in text and "end_effector" in text
        assert "moment_arm" in text                  # what it can use instead


@pytest.mark.parametrize("name", sorted(ARMS))
def test_zero_e1_refused_by_optimize_before_any_design(tmp_path, name, monkeypatch):
    """The API's optimize builds a problem first: the refusal comes before the swarm scores anything."""
    robot, _ = load(tmp_path, name, STILL[name])
    space = space_from_mapping(rod_space(robot))
    calls = []
    monkeypatch.setattr(DesignProblem, "evaluate_batch", lambda self, *a, **k: calls.append(1))
    with pytest.raises(DesignError, match="does not move"):
        optimize(DesignProblem(robot, space, ["e1"], engine="reference"), "pso", iterations=1, population=2)
    assert calls == []


def _space_file(tmp_path, robot) -> str:
    from hydropin.design.space import space_to_toml

    path = tmp_path / "space.toml"
    path.write_text(space_to_toml(space_from_mapping(rod_space(robot)),
                                  objectives={"names": ["e1", "moment_arm"], "engine": "reference"},
                                  sweep={"method": "random", "n": 2, "seed": 0}))
    return str(path)


@pytest.mark.parametrize("command", ["optimize", "sweep"])
@pytest.mark.parametrize("name", sorted(ARMS))
def test_zero_e1_refused_by_the_cli(tmp_path, name, command, capsys):
    robot, path = load(tmp_path, name, STILL[name])
    space = _space_file(tmp_path, robot)
    db = tmp_path / "r.sqlite"
    argv = {"optimize": ["optimize", str(path), "--space", space, "--iterations", "1", "--particles", "2",
                         "--no-plots", "--out", str(tmp_path / "o"), "-q"],
            "sweep": ["sweep", str(path), "--space", space, "--db", str(db), "--workers", "0", "-q"]}[command]
    assert design_cli.main(argv) == 1
    err = capsys.readouterr().err
    assert "e1" in err and "does not move" in err and "Traceback" not in err
    assert not db.exists() and not (tmp_path / "o" / "result.json").exists()


@pytest.mark.parametrize("name", sorted(ARMS))
def test_cli_optimize_e1_on_parallel_axis_arm_is_meaningful(tmp_path, name, capsys):
    """`hydropin optimize` on the arm: the optimum's normalised e1 is of order one (no round-off ratio)."""
    import json

    robot, path = load(tmp_path, name)
    space = _space_file(tmp_path, robot)
    out = tmp_path / "o"
    assert design_cli.main(["optimize", str(path), "--space", space, "--iterations", "2", "--particles", "3",
                            "--objectives", "e1,moment_arm", "--no-plots", "--out", str(out), "-q"]) == 0
    summary = json.loads((out / "result.json").read_text())
    assert summary["nominal"]["e1"] == pytest.approx(manipulability(robot), rel=1e-12)
    assert 0.1 < summary["normalized"]["e1"] < 10.0


# --------------------------------------------------------------------------- any objective zero at the nominal
def _zero(robot, trajectory=None):
    return 0.0


def _cost(robot, trajectory=None):
    return -float(np.sum(robot.params.stroke))


@pytest.mark.parametrize("objectives", [[Objective("flat", _zero, needs_trajectory=False)],
                                        [Objective("flat", _zero, needs_trajectory=False),
                                         Objective("cost", _cost, needs_trajectory=False)]])
def test_an_objective_zero_at_the_nominal_is_refused_with_the_fix(objectives):
    robot = hp.load_robot("paper_2dof")
    from hydropin.design.space import planar_arm_space

    space = planar_arm_space(robot)
    problem = DesignProblem(robot, space, objectives, engine="reference")
    with pytest.raises(DesignError) as info:
        problem.evaluate(space.nominal(robot))
    text = str(info.value)
    assert "['flat']" in text and "zero at the nominal" in text and "normalize=False" in text and "drop" in text
    if len(objectives) == 2:
        assert "keep ['cost']" in text
    # without normalisation a zero nominal value divides nothing: accepted
    raw = DesignProblem(robot, space, objectives, engine="reference", normalize=False)
    assert raw.evaluate(space.nominal(robot)).values["flat"] == 0.0


@pytest.mark.parametrize("name", sorted(ARMS))
def test_posture_set_e1_has_the_driven_dimension(tmp_path, name):
    """over_postures(e1) on a parallel-axis arm: the worst planar e1 over the set, accepted by the problem."""
    from hydropin.design.objectives import over_postures

    robot, _ = load(tmp_path, name)
    S = driven_velocities(robot)
    Q = np.repeat(np.array(robot.q_nominal, dtype=float)[None], 3, axis=0)
    Q[1, S] += 0.05
    Q[2, S] -= 0.05
    obj = over_postures("e1", Q)
    problem = DesignProblem(robot, space_from_mapping(rod_space(robot)), [obj], engine="reference")
    expected = min(manipulability(robot, q=q) for q in Q)
    assert problem.nominal_values[obj.name] == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(min(independent_e1(robot, q=q)[0] for q in Q), rel=1e-5)
