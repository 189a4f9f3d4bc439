"""The Trajectory container: held fields, one Derived computing the rest once, copies and pickles."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

import hydropin as hp
from hydropin.results.derived import trajectory_from_states
from hydropin.results.trajectory import (
    ARRAYS,
    CIRCUIT_ARRAYS,
    METADATA_FIELDS,
    OPTIONAL_ARRAYS,
    STATE_FIELDS,
    Derived,
    Trajectory,
    robot_metadata,
)


@pytest.fixture(scope="module")
def run(paper):
    t, X, stats = hp.simulate(paper, paper.rest_state(), 0.02, hp.inputs.sine(1e-3, 5.0), engine="compiled",
                              t_eval=np.linspace(0.0, 0.02, 21), raw=True)
    full = trajectory_from_states(paper, t, X, inputs=hp.inputs.sine(1e-3, 5.0), stats=stats)
    return paper, t, X, stats, full


def _deferred(run, calls: list, *, moment_arms=None):
    robot, t, X, stats, full = run

    def derive():
        calls.append("derive")
        return full if moment_arms is None else (full, moment_arms)

    def describe():
        calls.append("describe")
        return robot_metadata(robot)

    return Trajectory.deferred(t, X, robot.nq, robot.nv, "pressure", dict(stats), derive, describe)


def test_fields_are_the_schema_and_only_the_state_is_held():
    names = [f.name for f in dataclasses.fields(Trajectory)]
    assert set(names) == {*ARRAYS, *CIRCUIT_ARRAYS, *OPTIONAL_ARRAYS, *METADATA_FIELDS, "representation", "stats"}
    assert set(STATE_FIELDS) <= set(names)


def test_deferred_computes_metadata_and_arrays_once_each(run):
    robot, t, X, _, full = run
    calls = []
    tr = _deferred(run, calls)
    assert not tr.materialised and np.shares_memory(tr.q, X) and calls == []   # q, v: views of the states
    assert tr.robot_name == "paper_2dof" and tr.design_fingerprint == robot.design_fingerprint()
    assert calls == ["describe"] and not tr.materialised                 # metadata without the arrays
    for _ in range(3):
        np.testing.assert_array_equal(tr.p_cap, full.p_cap)
    assert calls == ["describe", "derive"] and tr.materialised
    for f in dataclasses.fields(Trajectory):
        a, b = getattr(tr, f.name), getattr(full, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b), f.name
        elif f.name != "stats":
            assert a == b, f.name
    assert set(tr.__dict__) == {*STATE_FIELDS, "derived"}                 # the rest lives in the Derived
    assert calls == ["describe", "derive"]


def test_moment_arms_come_with_the_arrays(run):
    G = np.ones((21, 2, 2))
    calls = []
    tr = _deferred(run, calls, moment_arms=G)
    assert tr.moment_arms is G and calls == ["derive"]
    assert _deferred(run, []).moment_arms is None
    assert dataclasses.replace(tr).moment_arms is None      # a replaced trajectory may have moved postures


def test_setting_a_field_and_replace_leave_the_original(run):
    _, _, _, _, full = run
    tr = _deferred(run, [])
    moved = dataclasses.replace(tr, x=tr.x + 1.0)
    assert tr.materialised and isinstance(moved, Trajectory) and moved.materialised
    np.testing.assert_array_equal(moved.x, full.x + 1.0)
    np.testing.assert_array_equal(tr.x, full.x)
    moved.p_cap = np.zeros_like(full.p_cap)
    assert not moved.p_cap.any() and tr.p_cap is full.p_cap


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
def test_copies_are_complete_and_independent(run, how):
    _, _, _, _, full = run
    tr = _deferred(run, [], moment_arms=np.zeros((21, 2, 2)))
    other = {"copy": copy.copy, "deepcopy": copy.deepcopy, "pickle": lambda o: pickle.loads(pickle.dumps(o))}[how](tr)
    assert other.materialised and other.robot_name == "paper_2dof"
    for name in (*ARRAYS, *CIRCUIT_ARRAYS):
        np.testing.assert_array_equal(getattr(other, name), getattr(full, name), err_msg=name)
    other.energy = np.zeros(21)
    np.testing.assert_array_equal(tr.energy, full.energy)
    assert other.derived is not tr.derived


def test_summary_only_where_there_is_a_way_to_make_one(run):
    robot, t, X, stats, full = run
    assert getattr(full, "summary", None) is None and not hasattr(full, "summary")
    made = []
    tr = Trajectory.deferred(t, X, robot.nq, robot.nv, "pressure", stats, lambda: full, lambda: robot_metadata(robot),
                             summary=lambda traj: made.append(traj) or "the summary")
    assert tr.summary == "the summary" and tr.summary == "the summary" and made == [tr]
    assert not tr.materialised          # made from what it needed only


def test_from_parts_fills_the_absent_optional_arrays(run):
    robot, t, X, stats, full = run
    values = {k: getattr(full, k) for k in ARRAYS if k not in STATE_FIELDS}
    tr = Trajectory.from_parts(t, X[:, :2], X[:, 2:4], X, "pressure", {}, {**values, **robot_metadata(robot)})
    assert tr.target is None and tr.spool is None and tr.materialised
    assert tr.power["leakage"].shape == t.shape and not tr.power["leakage"].any()


def test_a_derived_without_a_way_raises_attribute_error():
    with pytest.raises(AttributeError):
        Derived().get("p_cap")
