"""A Robot is constant: an in-place edit of its arrays raises, an edit of its Pinocchio model is refused by
every entry point that runs or ships it (both engines, a batch, a design of a batch, a pickled copy, a
2-worker batch), and a model handed in is the robot's own copy (editing the original has no effect)."""

from __future__ import annotations

import dataclasses
import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pinocchio as pin
import pytest

import hydropin as hp
from hydropin.errors import DesignError, ModelError

RUN = dict(method="RK45", rtol=1e-6)
T = 0.02


def _array_edits(r):
    yield "params.flow_coefficient", lambda: r.params.flow_coefficient.__setitem__(slice(None), 1e-6)
    yield "params.cap_area", lambda: r.params.cap_area.__setitem__(0, 1.0)
    yield "q_nominal", lambda: r.q_nominal.__setitem__(0, 1.0)
    yield "joint_damping", lambda: r.joint_damping.__setitem__(0, 0.0)


def _model_edits(r):
    yield "gravity", lambda m: m.gravity.linear.__setitem__(slice(None), 0.0)
    yield "inertias", lambda m: m.inertias.__setitem__(1, pin.Inertia.Random())
    yield "joint placements", lambda m: m.jointPlacements.__setitem__(1, pin.SE3.Random())
    yield "joint limits", lambda m: m.upperPositionLimit.__setitem__(0, 0.0)


def test_array_edits_raise_and_change_nothing():
    r = hp.load_robot("arm_1dof")
    table = r.design_table()
    for _name, edit in _array_edits(r):
        with pytest.raises(ValueError, match="read-only"):
            edit()
    assert r.design_table() == table
    assert r.params.flow_coefficient[0] == pytest.approx(1.63e-7, rel=1e-3)


@pytest.mark.parametrize("part", [name for name, _ in _model_edits(None)])
def test_an_edited_model_is_refused_by_every_entry_point(part):
    r = hp.load_robot("arm_1dof")
    x0 = r.rest_state()
    edit = dict(_model_edits(r))[part]
    edit(r.model)
    entries = {
        "reference": lambda: hp.simulate(r, x0, T, engine="reference", **RUN),
        "compiled": lambda: hp.simulate(r, x0, T, engine="compiled", **RUN),
        "batch": lambda: hp.simulate_batch(r, [{}], duration=T, **RUN),
        "pickle": lambda: pickle.dumps(r),
    }
    for _where, call in entries.items():
        with pytest.raises(ModelError, match=rf"changed in place \({part}"):
            call()
    # a design of a batch on a fresh base, with on_failure="nan": reported by name, not run
    fresh = hp.load_robot("arm_1dof")
    res = hp.simulate_batch(fresh, [{}, r], duration=T, on_failure="nan", engine="reference", **RUN)
    assert res.failures[0] is None and f"changed in place ({part}" in res.failures[1]
    with pytest.raises(DesignError, match="changed in place"):
        hp.simulate_batch(fresh, [r], duration=T, engine="reference", **RUN)


def test_a_two_worker_batch_refuses_an_edited_model():
    r = hp.load_robot("arm_1dof")
    r.model.gravity.linear[:] = 0.0
    with ProcessPoolExecutor(2) as pool:
        with pytest.raises(ModelError, match="changed in place"):
            hp.simulate_batch(r, [{}, {"cyl1": {"flow_coefficient": 2e-7}}], duration=T, executor=pool, **RUN)


def test_a_model_handed_in_is_copied():
    """Editing the model a robot was built from changes nothing: both engines give the untouched answer."""
    r = hp.load_robot("arm_1dof")
    mine = r.model.copy()
    r2 = dataclasses.replace(r, model=mine)
    assert r2.model is not mine
    mine.gravity.linear[:] = 0.0
    x0 = r.rest_state()
    for engine in ("reference", "compiled"):
        a = hp.simulate(r, x0, T, hp.inputs.step(1e-3), engine=engine, **RUN)
        b = hp.simulate(r2, x0, T, hp.inputs.step(1e-3), engine=engine, **RUN)
        np.testing.assert_allclose(a.states, b.states, rtol=1e-9, atol=1e-9)
    # and a variant built the documented way does run the other gravity (the check is not a false alarm)
    zero_g = r.with_gravity((0.0, 0.0, 0.0))
    te = np.linspace(0.0, T, 5)
    c = hp.simulate(zero_g, x0, T, engine="reference", t_eval=te, **RUN)
    d = hp.simulate(r, x0, T, engine="reference", t_eval=te, **RUN)
    assert not np.allclose(c.q, d.q, rtol=0, atol=1e-9)
    assert np.allclose(pickle.loads(pickle.dumps(zero_g)).model.gravity.linear, 0.0)
