"""Issue 24 B.8: the design step response defaults to ``method="auto"`` at a stated accuracy.

The scores of the new default agree with the former one (RK45 at rtol 1e-7) to the stated
``STEP_SCORE_AGREEMENT`` on the paper's designs and on excavator_3dof, and both agree with a tight RK45 run
(rtol 1e-11, an independent reference) to the same bound.
"""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.design.problem import DesignProblem
from hydropin.design.space import planar_arm_space, space_from_mapping
from hydropin.design.step import STEP_ACCURACY, STEP_RTOL, STEP_SCORE_AGREEMENT, StepResponse
from hydropin.errors import DesignError

OLD = StepResponse(method="RK45", rtol=1e-7)          # the former default, spelt out
TIGHT = StepResponse(method="RK45", rtol=1e-11)
OBJECTIVES = ("e3", "stroke_margin", "peak_pressure", "peak_flow", "hydraulic_energy")


def test_default_is_auto_at_the_stated_accuracy():
    step = StepResponse()
    assert step.method == "auto" and step.accuracy == STEP_ACCURACY == 1e-7 and step.rtol is None
    assert step.solver() == {"method": "auto", "accuracy": STEP_ACCURACY}
    d = step.to_dict()
    assert d["method"] == "auto" and d["accuracy"] == STEP_ACCURACY and "rtol" not in d
    assert StepResponse(**d) == step
    assert DesignProblem(hp.load_robot("paper_2dof"), planar_arm_space(hp.load_robot("paper_2dof"))).step == step


@pytest.mark.parametrize("kw, method, rtol", [(dict(rtol=1e-6), "RK45", 1e-6), (dict(method="RK45"), "RK45", STEP_RTOL),
                                              (dict(method="ROS23", rtol=1e-6), "ROS23", 1e-6),
                                              (dict(method="RK4", dt=1e-4), "RK4", STEP_RTOL)])
def test_fixed_methods_keep_their_meaning(kw, method, rtol):
    """A tolerance (or a step) without a method still means RK45, and a fixed method's description is the
    former one (so a sweep database made with it is still this sweep)."""
    step = StepResponse(**kw)
    assert step.method == method and step.rtol == rtol and step.accuracy is None
    assert set(step.to_dict()) == {"amplitude", "duration", "n_samples", "method", "rtol", "dt"}


@pytest.mark.parametrize("kw, match", [(dict(method="auto", rtol=1e-6), "rtol"), (dict(method="auto", dt=1e-4), "dt"),
                                       (dict(method="RK45", accuracy=1e-6), "accuracy"),
                                       (dict(accuracy=0.0), "accuracy"), (dict(accuracy=float("nan")), "accuracy"),
                                       (dict(accuracy=True), "accuracy"), (dict(accuracy="1e-6"), "accuracy"),
                                       (dict(method=None, rtol=-1.0), "rtol")])
def test_inconsistent_settings_refused(kw, match):
    with pytest.raises(DesignError, match=match):
        StepResponse(**kw)


def _scores(problem, X):
    out = problem.evaluate_batch(X)
    assert all(r.feasible for r in out), [r.reason for r in out]
    return np.array([[r.values[n] for n in OBJECTIVES] for r in out])


def _agree(a, b):
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def _paper():
    robot = hp.load_robot("paper_2dof")
    space = planar_arm_space(robot)
    X = space.lower + np.random.default_rng(7).random((8, space.dim)) * (space.upper - space.lower)
    return robot, space, np.vstack([space.nominal(robot), X])


def _excavator():
    robot = hp.load_robot("excavator_3dof")
    variables = [{"name": f"r{k}", "cylinder": c.name, "field": "rod_point", "component": "x",
                  "bounds": sorted([0.9 * c.rod_point[0], 1.1 * c.rod_point[0]])}
                 for k, c in enumerate(robot.cylinders) if abs(c.rod_point[0]) > 1e-3]
    space = space_from_mapping({"name": "rods", "variables": variables})
    X = space.lower + np.random.default_rng(2).random((3, space.dim)) * (space.upper - space.lower)
    return robot, space, np.vstack([space.nominal(robot), X])


@pytest.mark.parametrize("case", [_paper, _excavator])
def test_scores_agree_with_the_former_default(case):
    robot, space, X = case()
    new = _scores(DesignProblem(robot, space, OBJECTIVES, engine="compiled", normalize=False), X)
    old = _scores(DesignProblem(robot, space, OBJECTIVES, engine="compiled", normalize=False, step=OLD), X)
    tight = _scores(DesignProblem(robot, space, OBJECTIVES, engine="compiled", normalize=False, step=TIGHT), X)
    assert _agree(old, tight) < STEP_SCORE_AGREEMENT            # the reference is a reference
    for j, name in enumerate(OBJECTIVES):
        if name == "stroke_margin":   # a margin near 0 has no relative error: compare on the stroke's scale (1)
            assert np.max(np.abs(new[:, j] - old[:, j])) < STEP_SCORE_AGREEMENT, name
            assert np.max(np.abs(new[:, j] - tight[:, j])) < STEP_SCORE_AGREEMENT, name
        else:
            assert _agree(new[:, j], old[:, j]) < STEP_SCORE_AGREEMENT, name
            assert _agree(new[:, j], tight[:, j]) < STEP_SCORE_AGREEMENT, name


def test_reference_engine_default_agrees():
    """The reference engine runs the same default (auto's ROS23 as Radau) to the same agreement."""
    robot, space, X = _paper()
    X = X[:2]
    new = _scores(DesignProblem(robot, space, OBJECTIVES, engine="reference", normalize=False), X)
    old = _scores(DesignProblem(robot, space, OBJECTIVES, engine="compiled", normalize=False, step=OLD), X)
    assert _agree(new, old) < STEP_SCORE_AGREEMENT


def test_step_file_table_reads_accuracy(tmp_path):
    from hydropin.design.space import space_to_toml
    from hydropin.design.sweep_file import read_tables

    robot = hp.load_robot("paper_2dof")
    path = tmp_path / "s.toml"
    path.write_text(space_to_toml(planar_arm_space(robot), step={"accuracy": 1e-6}))
    assert read_tables(path)[3] == StepResponse(accuracy=1e-6)
    path.write_text(space_to_toml(planar_arm_space(robot), step={"rtol": 1e-6}))
    assert read_tables(path)[3].method == "RK45"
    path.write_text(space_to_toml(planar_arm_space(robot), step={"method": "auto", "rtol": 1e-6}))
    with pytest.raises(DesignError, match="auto"):
        read_tables(path)
