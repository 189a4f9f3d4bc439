"""Inputs are value objects: binding one to a robot returns a checked copy, equal inputs have equal keys."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.physics.inputs import Input, as_input


def test_binding_returns_a_checked_copy_and_leaves_the_input_as_it_was():
    amp = np.array([1e-3, 2e-3])
    inp = hp.inputs.sine(amp, 300.0)
    bound = inp.check(2)
    assert bound is not inp and bound.is_bound and bound.m == 2
    assert not inp.is_bound and inp.m == 1 and inp.params["amplitude"] is amp   # the caller's object, untouched
    assert bound.bound(2) is bound and as_input(bound, 2) is bound                # bound once
    amp[0] = 5e-3                                                                 # the caller's array changes:
    assert bound.params["amplitude"][0] == 1e-3 and not bound.params["amplitude"].flags.writeable
    assert inp.encoded(2)[2][0] == 5e-3                                           # ... and the input follows it
    with pytest.raises(hp.errors.SimulationError, match="has 2 entries but the robot has 3 cylinders"):
        inp.check(3)
    assert inp.m == 1
    with pytest.raises(TypeError):
        inp.params["frequency"] = 1.0


def test_equal_inputs_have_equal_value_keys():
    assert hp.inputs.sine(1e-3, 1.0).value_key() == hp.inputs.sine(1e-3, 1.0).value_key()
    assert hp.inputs.sine(1e-3, 1.0).value_key() != hp.inputs.sine(1e-3, 2.0).value_key()
    assert hp.inputs.sine(1e-3, 1.0).value_key() != hp.inputs.step(1e-3, 1.0).value_key()
    assert hp.inputs.sine(1e-3, 1.0, phase=0.0).value_key() != hp.inputs.sine(1e-3, 1.0, phase=-0.0).value_key()
    t, u = np.array([0.0, 0.1]), np.array([0.0, 1e-3])
    assert hp.inputs.sampled(t, u).value_key() == hp.inputs.sampled(t.copy(), u.copy()).value_key()
    assert hp.inputs.sampled(t, u).value_key() != hp.inputs.piecewise_constant(t, u).value_key()
    buf = np.array([1e-3, 1e-3])
    inp = hp.inputs.sine(buf, 5.0)
    before = inp.value_key()
    buf[1] = 2e-3                                     # an in-place change is a new key
    assert inp.value_key() != before
    assert inp.check(2).value_key() == inp.value_key()   # the bound copy has the same numbers

    def u(t):
        return np.zeros(2)

    assert as_input(u, 2).value_key() == as_input(u, 2).value_key()           # a callable: by identity
    assert as_input(u, 2).value_key() != as_input(lambda t: np.zeros(2), 2).value_key()

    class Mine(Input):
        kind = "mine"

    assert Mine().value_key() is None                 # a user's subclass may keep state: no value key


def test_a_fresh_equal_input_finds_the_kept_setup(paper):
    import sys

    kept = sys.modules["hydropin.simulation.simulate"].SETUPS
    x0 = paper.rest_state()
    kw = dict(engine="compiled", method="RK4", dt=1e-4, t_eval=np.linspace(0.0, 0.01, 3))
    first = hp.simulate(paper, x0, 0.01, hp.inputs.sine(1e-3, 50.0), **kw)
    n = len(kept)
    setups = list(kept._data.values())
    for _ in range(3):
        again = hp.simulate(paper, x0, 0.01, hp.inputs.sine(1e-3, 50.0), **kw)
        assert np.array_equal(again.states, first.states) and np.array_equal(again.u, first.u)
    assert len(kept) == n and list(kept._data.values())[-1] in setups
