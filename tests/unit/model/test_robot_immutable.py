"""A Robot is immutable in fact: read-only arrays, its own Pinocchio model, variants that leave their base
alone, and the same answer on every path and in every process."""

from __future__ import annotations

import dataclasses
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.model import variants
from hydropin.physics.kinematics import scratch_data

ROOT = Path(__file__).resolve().parents[3]


def _write(array: np.ndarray) -> None:
    array[...] = 0.0


@pytest.mark.parametrize("name", ["q_nominal", "joint_damping"])
def test_an_in_place_write_into_the_robots_arrays_raises(paper, name):
    with pytest.raises(ValueError, match="read-only"):
        _write(getattr(paper, name))


def test_an_in_place_write_into_the_parameters_raises(paper):
    for f in dataclasses.fields(paper.params):
        value = getattr(paper.params, f.name)
        if isinstance(value, np.ndarray):
            with pytest.raises(ValueError, match="read-only"):
                _write(value)
    with pytest.raises(dataclasses.FrozenInstanceError):
        paper.params = None


def test_kept_derived_values_are_read_only(paper):
    kin = hp.cylinder_kinematics(paper)
    with pytest.raises(ValueError, match="read-only"):
        _write(kin.stroke)
    rest = paper.rest_state()
    rest.p_cap[0] = 1.0          # a rest state handed out is the caller's own copy
    assert paper.rest_state().p_cap[0] != 1.0


def test_arrays_handed_in_are_copied(paper):
    q = paper.q_nominal.copy()
    robot = dataclasses.replace(paper, q_nominal=q)
    q[0] = 0.3                   # the caller's array stays the caller's
    assert robot.q_nominal[0] == paper.q_nominal[0] and not robot.q_nominal.flags.writeable
    damping = paper.joint_damping.copy()
    robot = paper.with_joint_damping(damping)
    damping[:] = 9.0
    assert np.array_equal(robot.joint_damping, paper.joint_damping)


def test_the_pinocchio_model_is_the_robots_own(paper):
    model = paper.model.copy()
    robot = hp.Robot(paper.name, model, paper.cylinders, paper.fluid, paper.joint_damping, paper.q_nominal,
                     end_effector=paper.end_effector)
    assert robot.model is not model      # a model handed in is copied
    model.gravity = pin.Motion(np.array([0.0, 0.0, 9.81]), np.zeros(3))
    np.testing.assert_array_equal(robot.rest_state().p_cap, paper.rest_state().p_cap)
    # variants share their base's model; with_gravity and with_payload make their own
    assert paper.replace_cylinder(0, rod_point=(0.22, 0.0, 0.0)).model is paper.model
    assert paper.with_fluid(supply_pressure=8e6).model is paper.model
    moon = paper.with_gravity([0.0, 0.0, -1.62])
    assert moon.model is not paper.model and np.allclose(paper.model.gravity.linear, [0.0, 0.0, -9.81])
    assert moon.with_fluid(supply_pressure=8e6).model is moon.model
    heavy = paper.with_payload(1.0, paper.end_effector)
    assert heavy.model is not paper.model


def test_a_variant_leaves_its_base_alone(paper):
    before = {f.name: getattr(paper.params, f.name).tobytes() for f in dataclasses.fields(paper.params)}
    table, rest = paper.design_table(), paper.rest_state()
    cylinders = paper.cylinders
    for variant in (paper.replace_cylinder("cyl1", rod_point=(0.22, 0.0, 0.0)),
                    paper.replace_cylinders({0: {"stroke": 0.09}, 1: {"base_point": (0.33, 0.0, 0.0)}}),
                    paper.with_design({"q_nominal": [0.1, -1.0]}), paper.with_fluid(supply_pressure=9e6)):
        variant.rest_state()
        assert variant.design_table() != table
    assert paper.cylinders is cylinders and paper.design_table() == table
    assert {f.name: getattr(paper.params, f.name).tobytes() for f in dataclasses.fields(paper.params)} == before
    assert paper.rest_state().p_cap.tobytes() == rest.p_cap.tobytes()


def test_the_population_core_is_one_variant_per_design(paper):
    """cylinder_variants of B designs: each is replace_cylinders of its own changes; errors in place."""
    population = [{0: {"rod_point": (0.2 + 0.01 * k, 0.0, 0.0)}} for k in range(5)]
    population.insert(2, {0: {"stroke": -1.0}})
    got = variants.cylinder_variants(paper, population)
    assert isinstance(got[2], hp.errors.AnnotationError) and "stroke" in str(got[2])
    for changes, robot in zip(population, got):
        if isinstance(robot, Exception):
            continue
        one = paper.replace_cylinders(changes)
        assert robot.cylinders == one.cylinders
        assert robot.params.mid_length.tobytes() == one.params.mid_length.tobytes()
        assert variants.points_variant_of(paper, robot)
    states = hp.model.statics.rest_states([r for r in got if isinstance(r, hp.Robot)])
    for r, s in zip([r for r in got if isinstance(r, hp.Robot)], states):
        assert s.p_cap.tobytes() == r.rest_state().p_cap.tobytes()


def test_the_variant_builder_knows_the_robots_fields():
    assert set(variants.ROBOT_DERIVED_FIELDS) == {f.name for f in dataclasses.fields(hp.Robot) if not f.init}
    shared = {f.name for f in dataclasses.fields(hp.Robot) if f.init and f.name != "cylinders"}
    assert set(variants._SHARED_FIELDS) == shared   # the fields points_variant_of compares


def test_pickled_robots_stay_immutable_and_equal(paper):
    variant = paper.replace_cylinder(0, rod_point=(0.22, 0.0, 0.0))
    back = pickle.loads(pickle.dumps(variant))
    assert not back.q_nominal.flags.writeable and not back.params.mid_length.flags.writeable
    assert back.rest_state().p_cap.tobytes() == variant.rest_state().p_cap.tobytes()
    assert back.with_fluid(supply_pressure=8e6).model is back.model   # the unpickled model is owned


_CHILD = """
import pickle, sys
import hydropin as hp
robot = hp.load_robot("paper_2dof").replace_cylinder(0, rod_point=(0.22, 0.0, 0.0))
s = robot.rest_state()
tr = hp.simulate(robot, s, 0.01, hp.inputs.sine(1e-3, 300.0), engine="reference", method="RK4", dt=1e-4)
sys.stdout.buffer.write(pickle.dumps((s.p_cap.tobytes(), tr.states.tobytes())))
"""


def test_two_processes_give_the_same_answer(paper):
    robot = paper.replace_cylinder(0, rod_point=(0.22, 0.0, 0.0))
    s = robot.rest_state()
    tr = hp.simulate(robot, s, 0.01, hp.inputs.sine(1e-3, 300.0), engine="reference", method="RK4", dt=1e-4)
    # a bare environment (no hash seed, no cache folder of ours), but the BLAS configuration kept: e.g.
    # OPENBLAS_CORETYPE picks OpenBLAS's kernels, and other kernels round the reference engine's products
    # differently (a machine that sets it failed this test without it)
    blas = {k: v for k, v in os.environ.items() if k.startswith(("OPENBLAS_", "OMP_", "MKL_", "NPY_"))}
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, check=True,
                         env={**blas, "PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}).stdout
    assert pickle.loads(out) == (s.p_cap.tobytes(), tr.states.tobytes())


def test_scratch_data_is_per_thread(paper):
    here = scratch_data(paper)
    assert scratch_data(paper) is here
    there = []
    t = threading.Thread(target=lambda: there.append(scratch_data(paper)))
    t.start()
    t.join()
    assert there[0] is not here
    assert paper.create_data() is not here and paper.create_data() is not paper.create_data()
