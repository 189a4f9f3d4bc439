"""The fast design path gives the results of the straightforward one, bit for bit (issue 14).

:meth:`DesignSpace.robot_at` builds a variant with one ``Robot.replace_cylinders`` call (one check per
changed cylinder, the model's placements shared through ``Robot.model_memo``), rest states are
memoised per design, and e1/e2 reuse what depends on the model only. The reference here is the
path before that: one ``replace_cylinder`` per cylinder (each a fully validated robot with empty
caches), then :func:`check_feasible` and the objectives on that fresh robot, and the step
responses of robots rebuilt once more (so no memo is shared with the fast path).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin.design import DesignProblem, DesignSpace, DesignVariable, InfeasibleDesignError, planar_arm_space, pso
from hydropin.design.objectives import endpoint_force, manipulability, stroke_box, workspace_area
from hydropin.design.problem import _compiled_batch
from hydropin.design.space import POINT_FIELDS, check_feasible
from hydropin.errors import AnnotationError, DesignError, HydropinWarning, ModelError, StateError
from hydropin.physics.inputs import step as step_input


def _reference_variant(space: DesignSpace, robot, x):
    """The robot of design ``x`` the slow way: with_fluid, then one replace_cylinder per cylinder."""
    changes, fluid = {}, {}
    for v, val in zip(space.variables, x):
        fv = v.field_value(val)
        if v.cylinder is None:
            fluid[v.field] = fv
            continue
        ch = changes.setdefault(v.cylinder, {})
        if v.field in POINT_FIELDS:
            point = list(ch.get(v.field, getattr(robot.cylinders[robot.cylinder_index(v.cylinder)], v.field)))
            point[v.component] = fv
            ch[v.field] = tuple(point)
        else:
            ch[v.field] = fv
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HydropinWarning)
        out = robot.with_fluid(**fluid) if fluid else robot
        for name, ch in changes.items():
            out = out.replace_cylinder(name, **ch)
    return out


def _reference(problem: DesignProblem, X: np.ndarray) -> list[tuple[str, str, dict]]:
    """(status, reason, raw values) per design, computed design by design on fresh robots."""
    out, ok = [], []
    for x in X:
        try:
            try:
                robot = _reference_variant(problem.space, problem.robot, x)
            except (AnnotationError, ModelError, StateError) as exc:
                raise InfeasibleDesignError(" ".join(str(exc).split())) from None
            check_feasible(robot)
        except InfeasibleDesignError as exc:
            out.append(("infeasible", exc.reason, {}))
            continue
        out.append(("ok", "", {"e1": manipulability(robot), "e2": workspace_area(robot)}))
        ok.append(len(out) - 1)
    # e3 from robots built once more: their rest states are computed afresh in the batch
    fresh = [_reference_variant(problem.space, problem.robot, X[k]) for k in ok]
    trajs = _compiled_batch(fresh, problem.representation, problem.step, step_input(problem.step.amplitude), True)
    for k, robot, traj in zip(ok, fresh, trajs):
        out[k][2]["e3"] = endpoint_force(robot, traj)
    return out


def _spaces(robot) -> list[tuple[DesignSpace, int, dict]]:
    wide = planar_arm_space(robot, a_bounds=(0.005, 0.6), b_bounds=(0.005, 0.6), name="wide")
    c1, c2 = robot.cylinders
    # fluid + scalar fields: a cap area below the head area (spec check), a mid-stroke length that puts
    # the piston outside its stroke (resolved cylinder), a load the cylinders cannot hold (rest state)
    mixed = DesignSpace((
        DesignVariable("mid1", c1.mid_length - 0.06, c1.mid_length + 0.06, field="mid_length", cylinder=c1.name),
        DesignVariable("cap2", 0.5 * c2.head_area, 2.0 * c2.cap_area, field="cap_area", cylinder=c2.name),
        DesignVariable("ps", 3e5, 2.1e7, field="supply_pressure"),
    ), name="mixed")
    # forced rows: {row: {variable: value}} (the rest random)
    return [(planar_arm_space(robot), 20, {}), (wide, 10, {0: {"b1": 0.005}, 1: {"b1": 0.006}}),
            (mixed, 12, {0: {"mid1": c1.mid_length, "cap2": c2.cap_area, "ps": 3e5},
                         1: {"mid1": c1.mid_length + 0.06},
                         2: {"cap2": 0.5 * c2.head_area, "mid1": c1.mid_length}})]


def test_fast_path_equals_reference_bit_for_bit(paper, rng):
    for space, n, forced in _spaces(paper):
        problem = DesignProblem(paper, space, ("e1", "e2", "e3"), "I", engine="compiled")
        X = space.lower + rng.random((n, space.dim)) * (space.upper - space.lower)
        for row, values in forced.items():
            for name, val in values.items():
                X[row, space.index(name)] = val
        got = problem.evaluate_batch(X)
        ref = _reference(problem, X)
        statuses = [r.status for r in got]
        assert statuses == [s for s, _, _ in ref], space.name
        assert [r.reason for r in got] == [why for _, why, _ in ref], space.name
        for r, (_, _, values) in zip(got, ref):
            assert r.values == values   # exact: the same floating-point operations
        if space.name == "paper":
            assert statuses.count("ok") == n
        else:
            assert 0 < statuses.count("infeasible") < n, (space.name, statuses)
        if space.name == "mixed":   # every kind of rejection is exercised
            reasons = " ".join(r.reason for r in got)
            assert "outside its stroke" in reasons and "cannot hold the static load" in reasons
            assert "head_area" in reasons or "head area" in reasons, reasons


def test_replace_cylinders_is_one_replace_cylinder_per_cylinder(paper):
    changes = {"cyl1": {"base_point": (0.0, 0.0, 0.12), "stroke": 0.08},
               "cyl2": {"rod_point": (0.25, 0.0, 0.0), "cap_area": 8e-4}}
    fast = paper.replace_cylinders(changes)
    slow = paper.replace_cylinder("cyl1", **changes["cyl1"]).replace_cylinder("cyl2", **changes["cyl2"])
    assert fast.cylinders == slow.cylinders
    assert fast.design_table() == slow.design_table()
    assert np.array_equal(fast.params.mid_length, slow.params.mid_length)
    # the first error is the one of the chained calls, with the same message
    # (each kind of error: one the stroke rule would also hit, non-finite and out-of-range numbers,
    # pin points out of reach, an unknown field, a given mid-stroke length off the stroke, the
    # second cylinder's error after a valid first one)
    for bad in ({"cyl1": {"stroke": -1.0}}, {"cyl1": {"stroke": float("nan")}}, {"cyl2": {"nope": 1.0}},
                {"cyl1": {"mid_length": 0.4}}, {"cyl2": {"mid_length": -0.1}}, {"cyl1": {"rod_point": (1e5, 0, 0)}},
                {"cyl1": {"cap_area": float("inf")}}, {"cyl1": {"cap_area": 8e-4}, "cyl2": {"head_area": 1.0}},
                {"cyl1": {"stroke": -1.0, "rod_point": (1e5, 0, 0)}}):
        with pytest.raises((AnnotationError, ModelError)) as e_fast:
            paper.replace_cylinders(bad)
        with pytest.raises((AnnotationError, ModelError)) as e_slow:
            out = paper
            for name, ch in bad.items():
                out = out.replace_cylinder(name, **ch)
        assert type(e_fast.value) is type(e_slow.value) and str(e_fast.value) == str(e_slow.value)


def test_rest_state_memo_returns_copies(paper):
    robot = paper.replace_cylinders({"cyl1": {"rod_point": (0.22, 0.0, 0.0)}})
    first = robot.rest_state()
    expected = [a.copy() for a in (first.q, first.v, first.p_cap, first.p_head)]
    first.p_cap[:] = -1.0
    first.q[:] = 9.0
    again = robot.rest_state()
    for a, b in zip((again.q, again.v, again.p_cap, again.p_head), expected):
        assert np.array_equal(a, b)
    # the memo keys on the arguments: another posture or no balance is another state
    assert not np.array_equal(robot.rest_state(balance=False).p_cap, expected[2])
    q = robot.q_nominal + np.array([0.0, 0.05])
    assert not np.array_equal(robot.rest_state(q).p_cap, expected[2])
    assert np.array_equal(robot.rest_state(q).q, q)
    # only q_nominal is kept: a loop over postures does not fill (and flush) the design's memo
    size = len(robot.__dict__["_memo"])
    for dq in np.linspace(-0.05, 0.05, 80):
        robot.rest_state(robot.q_nominal + np.array([0.0, dq]), strict=False)
    assert len(robot.__dict__["_memo"]) == size


def test_case_one_pso_optimum_unchanged(paper):
    """Case I (10 particles x 50 iterations, seed 0): the optimum of the code before issue 14."""
    problem = DesignProblem(paper, planar_arm_space(paper), ("e1", "e2", "e3"), "I", engine="compiled")
    res = pso(problem, n_particles=10, iterations=50, seed=0)
    assert res.n_evaluations == 510
    np.testing.assert_allclose(res.x, [0.1, 0.1, 0.15, 0.15], rtol=0, atol=1e-12)
    assert res.score == pytest.approx(1.6050305046897453, rel=1e-12)


def _verdict(make, *args):
    """(robot, None) of a design path ``make(*args)``, or (None, reason) when it is infeasible."""
    try:
        out = make(*args)
        check_feasible(out)
        return out, None
    except InfeasibleDesignError as exc:
        return None, exc.reason


def test_points_variant_equals_replace_cylinders(paper, rng):
    """robot_at of a points-only space takes Robot._points_variant; the robot (cylinders, params arrays,
    circuit, rest state) and every verdict and message are those of the replace_cylinders path."""
    spaces = [planar_arm_space(paper), planar_arm_space(paper, a_bounds=(0.001, 0.6), b_bounds=(0.001, 0.6)),
              planar_arm_space(paper, a_bounds=(0.001, 0.6), b_bounds=(0.001, 0.03)),
              planar_arm_space(paper, a_bounds=(0.3, 0.6), b_bounds=(0.001, 0.6)),
              planar_arm_space(paper, a_bounds=(0.0, 0.3), b_bounds=(0.0, 0.3))]
    fast_taken = kinds = 0
    reasons = set()
    for space in spaces:
        assert space._points_only
        X = space.lower + rng.random((60, space.dim)) * (space.upper - space.lower)
        if space.lower[0] == 0.0:
            # a rod end on its joint axis (zero moment arm), both pins there (zero length: the fallback)
            X[:4] = [[0.1, 0.1, 0.0, 0.2], [0.1, 0.1, 0.2, 0.0], [0.0, 0.1, 0.0, 0.2], [0.1, 0.0, 0.2, 0.0]]
        for x in X:
            arr = space.check_vector(x)
            fast = space._points_robot(paper, arr)
            fast_taken += fast is not None
            got, why = _verdict(space.robot_at, paper, x)
            ref, ref_why = _verdict(space._replaced_robot, paper, arr)
            assert why == ref_why
            if why is not None:
                reasons |= {k for k in ("cannot hold", "zero moment arm", "zero pin-to-pin") if k in why}
                continue
            assert got.cylinders == ref.cylinders
            assert [type(v) for c in got.cylinders for v in c.base_point + c.rod_point] == \
                [type(v) for c in ref.cylinders for v in c.base_point + c.rod_point]
            for name in got.params.__dataclass_fields__:
                a, b = getattr(got.params, name), getattr(ref.params, name)
                assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
            assert got.circuit == ref.circuit
            s, t = got.rest_state(), ref.rest_state()
            assert s.p_cap.tobytes() == t.p_cap.tobytes() and s.p_head.tobytes() == t.p_head.tobytes()
            assert manipulability(got) == manipulability(ref) and workspace_area(got) == workspace_area(ref)
            kinds += 1
    assert fast_taken > kinds // 2 and kinds > 50
    assert len(reasons) == 3, reasons   # every kind of infeasible points-only design


def _reference_stroke_box(robot) -> np.ndarray:
    """stroke_box before its model facts were kept (a verbatim copy): all cylinders' lengths and moment
    arms at the probes by BatchKinematics.cylinders, the limits read per design, np.angle and np.clip."""
    from hydropin.design.objectives import _batch_kinematics, _probes, cylinder_joints

    model = robot.model
    spans = cylinder_joints(robot)
    joints = [next(iter(s)) for s in spans if len(s) == 1]
    if len(joints) != len(spans) or sorted(joints) != list(range(1, model.njoints)) or robot.nq != robot.nv:
        raise DesignError(
            f"e2 (workspace) needs every cylinder to span exactly one joint and every joint to carry one cylinder; "
            f"robot '{robot.name}' has cylinders spanning joints {[sorted(s) for s in spans]} of {model.njoints - 1}."
        )
    kin = _batch_kinematics(robot)
    params = robot.params
    half, mid, q0 = 0.5 * params.stroke, params.mid_length, robot.q_nominal
    box = np.empty((robot.nv, 2))
    kinds = tuple(kin.kinds[j] == "R" for j in joints)
    Q, frames = _probes(kin, q0, joints, kinds)
    lengths = kin.cylinders(Q, params, frames=frames)[0]
    for i, j in enumerate(joints):
        k = model.idx_qs[j]
        revolute = kinds[i]
        f = lengths[3 * i:3 * i + 3, i] ** 2
        targets = [t for t in (mid[i] + half[i], mid[i] - half[i]) if t > 0]
        roots = []
        if revolute and targets:
            A, B = 0.5 * (f[0] + f[2]), 0.5 * (f[0] - f[2])
            C = f[1] - A
            R = np.hypot(B, C)
            if R > 0:
                phi = np.arctan2(C, B)
                roots += [float(np.angle(np.exp(1j * (phi + s)))) for s in (0.0, np.pi)]
                for target in targets:
                    T = target ** 2
                    if abs(T - A) <= R:
                        a = np.arccos(np.clip((T - A) / R, -1.0, 1.0))
                        roots += [float(np.angle(np.exp(1j * (phi + s * a)))) for s in (1.0, -1.0)]
        assert revolute   # the bundled arms' cylinder joints
        neg, pos = [r for r in roots if r < 0], [r for r in roots if r > 0]
        lo_root, hi_root = (max(neg) if neg else -np.inf), (min(pos) if pos else np.inf)
        lo_lim = float(model.lowerPositionLimit[k]) - q0[k] if np.isfinite(model.lowerPositionLimit[k]) else -np.inf
        hi_lim = float(model.upperPositionLimit[k]) - q0[k] if np.isfinite(model.upperPositionLimit[k]) else np.inf
        lo_lim, hi_lim = max(lo_lim, -np.pi), min(hi_lim, np.pi)
        box[i] = q0[k] + max(lo_root, lo_lim), q0[k] + min(hi_root, hi_lim)
    return box


@pytest.mark.parametrize("name", ["paper_2dof", "arm_1dof"])
def test_stroke_box_equals_reference_bit_for_bit(name, rng):
    robot = hp.load_robot(name)
    space = planar_arm_space(robot, a_bounds=(0.005, 0.6), b_bounds=(0.005, 0.6))
    X = space.lower + rng.random((150, space.dim)) * (space.upper - space.lower)
    compared = 0
    for x in X:
        try:
            design = space.robot_at(robot, x)
        except InfeasibleDesignError:
            continue
        assert stroke_box(design).tobytes() == _reference_stroke_box(design).tobytes()
        compared += 1
    assert compared > 50


def test_stroke_box_refusal_unchanged():
    robot = hp.load_robot("excavator_3dof")
    with pytest.raises(DesignError) as got:
        stroke_box(robot)
    with pytest.raises(DesignError) as ref:
        _reference_stroke_box(robot)
    assert str(got.value) == str(ref.value)
