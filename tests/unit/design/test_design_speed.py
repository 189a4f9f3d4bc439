"""The design tools' results are those of the public one-by-one calls, and their numbers keep their physics.

:meth:`DesignProblem.evaluate_batch` builds its variants as one population of changes
(:func:`hydropin.model.variants.cylinder_variants`), keeps rest states per design and sets its step
responses up as arrays. Here its rows are compared, bit for bit, with robots built by one
``replace_cylinder`` call per cylinder, :func:`check_feasible`, the objectives and a batch of those
robots; and the numbers are checked against what they mean: a stroke box's edges are stroke ends,
dead points or joint limits, a rest state balances gravity.
"""

from __future__ import annotations

import warnings
from types import SimpleNamespace

import numpy as np
import pytest

import hydropin as hp
from hydropin.design import DesignProblem, DesignSpace, DesignVariable, InfeasibleDesignError, planar_arm_space, pso
from hydropin.design.objectives import endpoint_force, manipulability, stroke_box, workspace_area
from hydropin.design.space import POINT_FIELDS, check_feasible
from hydropin.design.step import StepResponse
from hydropin.errors import AnnotationError, DesignError, HydropinWarning, ModelError, StateError
from hydropin.model.statics import kept_rest_state
from hydropin.physics.inputs import step as step_input
from hydropin.simulation.batch import simulate_batch


def _chained_variant(space: DesignSpace, robot, x):
    """The robot of design ``x`` one public call at a time: with_fluid, then one replace_cylinder per cylinder."""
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


def _one_by_one(problem: DesignProblem, X: np.ndarray) -> list[tuple[str, str, dict]]:
    """(status, reason, raw values) per design from public calls on robots built one call at a time."""
    out, ok = [], []
    for x in X:
        try:
            try:
                robot = _chained_variant(problem.space, problem.robot, x)
            except (AnnotationError, ModelError, StateError) as exc:
                raise InfeasibleDesignError(" ".join(str(exc).split())) from None
            check_feasible(robot)
        except InfeasibleDesignError as exc:
            out.append(("infeasible", exc.reason, {}))
            continue
        out.append(("ok", "", {"e1": manipulability(robot), "e2": workspace_area(robot)}))
        ok.append(len(out) - 1)
    # e3: the step responses of robots built once more (no rest state kept), as one public batch
    fresh = [_chained_variant(problem.space, problem.robot, X[k]) for k in ok]
    step = problem.step
    res = simulate_batch(fresh[0], fresh, duration=step.duration, inputs=step_input(step.amplitude),
                         representation=problem.representation, t_eval=step.t_eval(), on_failure="nan",
                         keep="summary", engine="compiled", **step.solver())
    for k, robot, summary in zip(ok, fresh, res.summaries):
        out[k][2]["e3"] = endpoint_force(robot, SimpleNamespace(summary=summary))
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


def test_problem_rows_equal_one_by_one_calls(paper, rng):
    for space, n, forced in _spaces(paper):
        problem = DesignProblem(paper, space, ("e1", "e2", "e3"), "I", engine="compiled")
        X = space.lower + rng.random((n, space.dim)) * (space.upper - space.lower)
        for row, values in forced.items():
            for name, val in values.items():
                X[row, space.index(name)] = val
        got = problem.evaluate_batch(X)
        ref = _one_by_one(problem, X)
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


def test_rest_state_is_kept_and_handed_out_as_copies(paper):
    robot = paper.replace_cylinders({"cyl1": {"rod_point": (0.22, 0.0, 0.0)}})
    assert kept_rest_state(robot) is None
    first = robot.rest_state()
    kept = kept_rest_state(robot)
    assert kept is not None and not kept.p_cap.flags.writeable   # shared: read-only
    expected = [a.copy() for a in (first.q, first.v, first.p_cap, first.p_head)]
    first.p_cap[:] = -1.0
    first.q[:] = 9.0
    again = robot.rest_state()
    for a, b in zip((again.q, again.v, again.p_cap, again.p_head), expected):
        assert np.array_equal(a, b)
    # kept by the arguments: another posture or no balance is another state
    assert not np.array_equal(robot.rest_state(balance=False).p_cap, expected[2])
    q = robot.q_nominal + np.array([0.0, 0.05])
    assert not np.array_equal(robot.rest_state(q).p_cap, expected[2])
    assert np.array_equal(robot.rest_state(q).q, q)
    # only q_nominal is kept: a loop over postures does not flush the design's entries
    for dq in np.linspace(-0.05, 0.05, 80):
        robot.rest_state(robot.q_nominal + np.array([0.0, dq]), strict=False)
    assert kept_rest_state(robot) is kept


def test_case_one_pso_optimum_unchanged(paper):
    """Case I (10 particles x 50 iterations, seed 0): the optimum of the code before issue 14, bit for bit, with
    the step response it had then (RK45 at rtol 1e-7, the default before issue 24 B.8)."""
    problem = DesignProblem(paper, planar_arm_space(paper), ("e1", "e2", "e3"), "I", engine="compiled",
                            step=StepResponse(method="RK45"))
    res = pso(problem, n_particles=10, iterations=50, seed=0)
    assert res.n_evaluations == 510
    np.testing.assert_allclose(res.x, [0.1, 0.1, 0.15, 0.15], rtol=0, atol=1e-12)
    assert res.score == pytest.approx(1.6050305046897453, rel=1e-12)


def _points_spaces(robot) -> list[DesignSpace]:
    return [planar_arm_space(robot), planar_arm_space(robot, a_bounds=(0.001, 0.6), b_bounds=(0.001, 0.6)),
            planar_arm_space(robot, a_bounds=(0.001, 0.6), b_bounds=(0.001, 0.03)),
            planar_arm_space(robot, a_bounds=(0.3, 0.6), b_bounds=(0.001, 0.6)),
            planar_arm_space(robot, a_bounds=(0.0, 0.3), b_bounds=(0.0, 0.3))]


def test_points_designs_keep_their_physics(paper, rng):
    """robot_at of attachment points: the verdicts and messages of the one-by-one calls; a feasible
    variant's cylinders reach their mid-stroke at q_nominal, its rest state balances gravity
    (Gᵀ f = g(q) with f = A+ p+ − A− p−, p+ + p− = ps + pt) and its base is left as it was."""
    base_params = {name: getattr(paper.params, name).tobytes() for name in paper.params.__dataclass_fields__}
    base_cylinders = paper.cylinders
    g = paper.model.createData()
    import pinocchio as pin

    gravity = pin.computeGeneralizedGravity(paper.model, g, paper.q_nominal)
    kinds, reasons = 0, set()
    for space in _points_spaces(paper):
        X = space.lower + rng.random((60, space.dim)) * (space.upper - space.lower)
        if space.lower[0] == 0.0:
            # a rod end on its joint axis (zero moment arm), both pins there (zero length)
            X[:4] = [[0.1, 0.1, 0.0, 0.2], [0.1, 0.1, 0.2, 0.0], [0.0, 0.1, 0.0, 0.2], [0.1, 0.0, 0.2, 0.0]]
        for x in X:
            try:
                got = space.robot_at(paper, x)
                why = None
            except InfeasibleDesignError as exc:
                got, why = None, exc.reason
            try:
                ref = _chained_variant(space, paper, space.check_vector(x))
                check_feasible(ref)
                ref_why = None
            except (AnnotationError, ModelError, StateError) as exc:
                ref, ref_why = None, " ".join(str(exc).split())
            except InfeasibleDesignError as exc:
                ref, ref_why = None, exc.reason
            assert why == ref_why
            if why is not None:
                reasons |= {k for k in ("cannot hold", "zero moment arm", "zero pin-to-pin") if k in why}
                continue
            assert got.cylinders == ref.cylinders and got.design_table() == ref.design_table()
            for name in got.params.__dataclass_fields__:
                a, b = getattr(got.params, name), getattr(ref.params, name)
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
            kin = hp.cylinder_kinematics(got)
            np.testing.assert_allclose(kin.x, 0.0, atol=1e-12)   # mid-stroke at the nominal posture
            s = got.rest_state()
            p, fl = got.params, got.fluid
            np.testing.assert_allclose(s.p_cap + s.p_head, fl.supply_pressure + fl.tank_pressure, rtol=1e-15)
            f = p.cap_area * s.p_cap - p.head_area * s.p_head
            np.testing.assert_allclose(kin.G.T @ f, gravity, rtol=1e-9, atol=1e-9 * np.abs(gravity).max())
            assert s.p_cap.tobytes() == ref.rest_state().p_cap.tobytes()
            assert manipulability(got) == manipulability(ref) and workspace_area(got) == workspace_area(ref)
            kinds += 1
    assert kinds > 50
    assert len(reasons) == 3, reasons   # every kind of infeasible points-only design
    assert paper.cylinders is base_cylinders
    assert {name: getattr(paper.params, name).tobytes() for name in paper.params.__dataclass_fields__} == base_params


def _edge_kind(robot, i: int, j: int, k: int, q_edge: float, offset_limit: float) -> str:
    """What bounds the stroke box of cylinder ``i`` (joint velocity ``j``, configuration index ``k``) at ``q_edge``."""
    q = robot.q_nominal.copy()
    q[k] = q_edge
    kin = hp.cylinder_kinematics(robot, q)
    half = 0.5 * robot.params.stroke[i]
    if abs(abs(kin.x[i]) - half) <= 1e-9 * max(1.0, half):
        return "stroke end"
    if abs(kin.G[i, j]) <= 1e-9 * max(1.0, float(np.abs(kin.G).max())):
        return "dead point"
    if q_edge == offset_limit:
        return "limit"
    return f"nothing (x = {kin.x[i]:+.6g}, L/2 = {half:.6g}, G = {kin.G[i, j]:.3g})"


@pytest.mark.parametrize("name", ["paper_2dof", "arm_1dof"])
def test_stroke_box_edges_are_stroke_ends_dead_points_or_limits(name, rng):
    """Each edge of stroke_box is a root of l(q) = l_mid ± L/2, a dead point (∂l/∂q = 0) or a joint limit
    (q_nominal ± π for a revolute joint); inside, every piston is within its stroke and the moment arm
    keeps its sign."""
    robot = hp.load_robot(name)
    space = planar_arm_space(robot, a_bounds=(0.005, 0.6), b_bounds=(0.005, 0.6))
    X = space.lower + rng.random((150, space.dim)) * (space.upper - space.lower)
    model = robot.model
    checked, kinds = 0, set()
    for x in X:
        try:
            design = space.robot_at(robot, x)
        except InfeasibleDesignError:
            continue
        box = stroke_box(design)
        for i, c in enumerate(design.cylinders):
            jid = c.rod_joint
            j, k = model.idx_vs[jid], model.idx_qs[jid]
            q0 = design.q_nominal[k]
            lo_lim = max(float(model.lowerPositionLimit[k]) - q0, -np.pi) + q0
            hi_lim = min(float(model.upperPositionLimit[k]) - q0, np.pi) + q0
            assert box[j, 0] <= q0 <= box[j, 1]
            for edge, limit in ((box[j, 0], lo_lim), (box[j, 1], hi_lim)):
                kind = _edge_kind(design, i, j, k, edge, limit)
                assert kind in ("stroke end", "dead point", "limit"), (x, i, edge, kind)
                kinds.add(kind)
            signs = set()
            for qk in np.linspace(box[j, 0], box[j, 1], 41)[1:-1]:
                q = design.q_nominal.copy()
                q[k] = qk
                kin = hp.cylinder_kinematics(design, q)
                assert abs(kin.x[i]) < 0.5 * design.params.stroke[i] + 1e-12
                signs.add(bool(kin.G[i, j] > 0))
            assert len(signs) == 1
        checked += 1
    assert checked > 50
    assert "stroke end" in kinds, kinds   # the common edge (limits and dead points bound some designs)


def test_stroke_box_refuses_cylinders_over_several_joints():
    robot = hp.load_robot("excavator_3dof")
    with pytest.raises(DesignError, match=r"^e2 \(workspace\) needs every cylinder to span exactly one joint and every "
                                          r"joint to carry one cylinder; robot 'excavator_3dof' has cylinders spanning "
                                          r"joints \[.*\] of \d+\.$"):
        stroke_box(robot)
