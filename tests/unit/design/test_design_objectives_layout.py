"""hydropin.design.objectives: split by kind, every name reachable from the package, records picklable."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

import hydropin.design.objectives as objectives
from hydropin.design.objectives import BUILTIN, Objective, get_objective, over_postures
from hydropin.errors import DesignError

PKG = Path(objectives.__file__).resolve().parent

#: Every name the design tools, the apps, the tests and the docs import from hydropin.design.objectives.
NAMES = ("BUILTIN", "E1", "E2", "E3", "FORCE_CAPACITY", "GAUSS_ORDER", "HYDRAULIC_ENERGY", "MOMENT_ARM", "Objective",
         "PEAK_FLOW", "PEAK_PRESSURE", "SATURATION_TIME", "STROKE_MARGIN", "TRACKING", "WORKSPACE_MAX_SAMPLES",
         "WORKSPACE_METHODS", "WORKSPACE_REPLICATES", "WORKSPACE_SAMPLES", "WORKSPACE_VOLUME", "WorkspaceEstimate",
         "cylinder_jacobian", "cylinder_joints", "driven_velocities", "endpoint_force", "force_capacity",
         "get_objective", "hydraulic_energy", "manipulability", "moment_arm", "over_postures", "peak", "peak_flow",
         "peak_pressure", "saturation_time", "stroke_box", "stroke_margin", "tracking", "workspace_area",
         "workspace_areas", "workspace_estimate", "workspace_measure", "workspace_measures", "workspace_volume",
         "_batch_kinematics", "_probes")

KINDS = {"e1": "kinematic", "moment_arm": "kinematic", "force_capacity": "kinematic", "e2": "workspace",
         "workspace_volume": "workspace", "e3": "response", "stroke_margin": "response", "peak_pressure": "response",
         "peak_flow": "response", "hydraulic_energy": "response", "tracking": "task", "saturation_time": "task"}


@pytest.mark.parametrize("name", NAMES)
def test_every_name_imports_from_the_package(name):
    assert getattr(objectives, name) is not None
    if not name.startswith("_"):
        assert name in objectives.__all__


def test_each_module_stays_under_700_lines():
    sizes = {p.name: len(p.read_text(encoding="utf-8").splitlines()) for p in PKG.glob("*.py")}
    assert {"base.py", "kinematic.py", "workspace.py", "response.py", "task.py", "registry.py"} <= set(sizes)
    assert max(sizes.values()) <= 700, sizes


def test_each_builtin_lives_in_the_module_of_its_kind_and_pickles():
    assert set(BUILTIN) == set(KINDS)
    for name, obj in BUILTIN.items():
        assert obj.name == name and get_objective(name) is obj
        assert obj.func.__module__ == f"hydropin.design.objectives.{KINDS[name]}", name
        back = pickle.loads(pickle.dumps(obj))           # worker processes receive them
        assert back == obj and back.func is obj.func


def test_get_objective_takes_names_objects_and_callables_and_refuses_the_rest():
    def mine(robot, trajectory):
        return 1.0

    o = Objective("x", mine, needs_trajectory=False)
    assert get_objective(o) is o
    wrapped = get_objective(mine)
    assert wrapped.name == "mine" and wrapped.func is mine and wrapped.needs_trajectory
    with pytest.raises(DesignError, match="unknown objective 'e4'.*built-ins are"):
        get_objective("e4")
    with pytest.raises(DesignError, match="an objective must be a name"):
        get_objective(3.0)


def test_a_posture_set_pickles_and_refuses_trajectory_objectives(paper):
    worst = over_postures("e1", [paper.q_nominal, paper.q_nominal + 0.05])
    back = pickle.loads(pickle.dumps(worst))
    assert back.name == "e1_min" and back(paper) == worst(paper) <= objectives.manipulability(paper)
    with pytest.raises(DesignError, match="reads a trajectory"):
        over_postures("e3", [paper.q_nominal])


def test_variants_of_one_robot_share_its_model_memos(paper):
    # what depends on the model, q_nominal and the end effector only is kept once per base robot
    from hydropin.design import planar_arm_space

    space = planar_arm_space(paper)
    variant = space.robot_at(paper, space.lower)
    assert objectives.batch_kinematics(variant) is objectives.batch_kinematics(paper)
    assert objectives.driven_velocities(variant) == objectives.driven_velocities(paper)
    assert objectives.stroke_box(variant).tolist() != objectives.stroke_box(paper).tolist()   # per design
