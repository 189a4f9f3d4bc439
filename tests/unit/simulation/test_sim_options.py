"""hp.SimOptions: one frozen set of run options, one documented default each, checked when made."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import hydropin as hp
from hydropin.errors import OptionError
from hydropin.simulation.options import DEFAULT_MAX_STEPS, FIELDS, SimOptions


def test_the_defaults_are_the_documented_ones():
    o = hp.SimOptions()
    assert (o.engine, o.method, o.rtol, o.atol, o.dt, o.accuracy) == ("auto", "RK45", 1e-8, None, None, None)
    assert (o.representation, o.initial_representation, o.casimir_reference) == ("pressure", "pressure", "mid")
    assert o.t_eval is None and o.max_step == math.inf and o.first_step is None
    assert o.max_steps == DEFAULT_MAX_STEPS == 50_000_000 and o.max_wall_time == math.inf
    assert o.max_output_bytes == 2 * 1024 ** 3
    assert (o.progress, o.warn, o.compiler, o.derived) == (None, True, None, None)  # progress: a terminal, after 2 s
    assert o.target_accuracy == 1e-6
    # every field is documented in the class docstring, with its default
    doc = hp.SimOptions.__doc__
    for name in FIELDS:
        assert f"\n    {name} :" in doc, name


def test_frozen_replace_and_equal_by_value():
    t = np.linspace(0.0, 1.0, 5)
    o = hp.SimOptions(method="RK4", dt=1e-4, t_eval=t)
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.rtol = 1e-6
    t[:] = 7.0                                         # the caller's array: the options keep their own copy
    assert np.array_equal(o.t_eval, np.linspace(0.0, 1.0, 5)) and not o.t_eval.flags.writeable
    assert o == hp.SimOptions(method="RK4", dt=1e-4, t_eval=np.linspace(0.0, 1.0, 5))
    assert hash(o) == hash(hp.SimOptions(method="RK4", dt=1e-4, t_eval=np.linspace(0.0, 1.0, 5)))
    assert o != hp.SimOptions(method="RK4", dt=2e-4, t_eval=np.linspace(0.0, 1.0, 5))
    r = o.replace(dt=2e-4)
    assert r.dt == 2e-4 and o.dt == 1e-4 and r.method == "RK4" and o.replace() is o
    with pytest.raises(OptionError, match="`dt` must be a positive number of seconds"):
        o.replace(dt=-1.0)                              # a changed copy is checked like new options
    assert hp.SimOptions.from_keywords({"max_steps": None}).max_steps == DEFAULT_MAX_STEPS


@pytest.mark.parametrize("options,pattern", [
    (dict(engine="gpu"), r"unknown engine 'gpu'; choose one of \['reference', 'compiled'\] \(or 'auto'\)"),
    (dict(method="Euler"), r"unknown method 'Euler'; choose one of \[.*'RK45'.*'ABM4'.*\]"),
    (dict(rtol=0.0), r"`rtol` must be a positive number, got 0.0"),
    (dict(atol=-1.0), r"`atol` must be a positive scalar or a \(nx,\) array"),
    (dict(atol=np.ones((2, 2))), r"`atol` must be a positive scalar or a \(nx,\) array"),
    (dict(dt=0.0), r"`dt` must be a positive number of seconds"),
    (dict(method="auto", dt=1e-4), r"method='auto' chooses the step itself; drop `dt`"),
    (dict(accuracy=1e-6), r"`accuracy` is the target of method='auto'"),
    (dict(method="auto", accuracy=-1.0), r"`accuracy` must be a positive finite number.*accuracy=1e-6"),
    (dict(representation="hamiltonian"), r"unknown representation 'hamiltonian'; choose one of"),
    (dict(initial_representation="energy"), r"unknown `initial_representation` 'energy'"),
    (dict(casimir_reference="tank"), r"unknown casimir_reference 'tank'; choose one of \['mid', 'area'\]"),
    (dict(t_eval=np.zeros((2, 2))), r"`t_eval` must be a non-empty 1-dimensional array of times \[s\]"),
    (dict(t_eval=["a"]), r"`t_eval` must be a 1-dimensional array of times \[s\]"),
    (dict(max_step=-1.0), r"`max_step` must be a positive number of seconds"),
    (dict(first_step=0.0), r"`first_step` must be a positive number of seconds"),
    (dict(max_steps=0), r"`max_steps` must be a positive integer, got 0"),
    (dict(max_steps=1.5), r"`max_steps` must be a positive integer"),
    (dict(max_wall_time=0.0), r"`max_wall_time` must be a positive number of seconds"),
    (dict(max_output_bytes=-1), r"`max_output_bytes` must be a positive number of bytes"),
    (dict(progress="yes"), r"`progress` must be True, False or None"),
    (dict(compiler=3), r"`compiler` must be a C compiler's name or path, or 'none'"),
    (dict(derived="numpy"), r"`derived` must be 'compiled' or 'reference', got 'numpy'"),
])
def test_every_option_is_checked_when_made(options, pattern):
    with pytest.raises(OptionError, match=pattern):
        hp.SimOptions(**options)


def test_unknown_keywords_name_the_fields():
    with pytest.raises(OptionError, match=r"unknown options \['metod'\] for hp.simulate \(engine='auto'\); known: "
                                          r"\['engine', 'method'"):
        SimOptions.from_keywords({"metod": "RK4"})
    with pytest.raises(OptionError, match=r"unknown options \['threads'\] for the compiled engine"):
        SimOptions.from_keywords({"threads": 2, "engine": "compiled"})


def test_the_same_options_as_keywords_or_as_an_object(paper):
    kw = dict(engine="compiled", method="RK4", dt=1e-4, t_eval=np.linspace(0.0, 0.02, 5))
    a = hp.simulate(paper, paper.rest_state(), 0.02, hp.inputs.sine(1e-3, 50.0), **kw)
    b = hp.simulate(paper, paper.rest_state(), 0.02, hp.inputs.sine(1e-3, 50.0), options=hp.SimOptions(**kw))
    c = hp.simulate(paper, paper.rest_state(), 0.02, hp.inputs.sine(1e-3, 50.0),
                    options=hp.SimOptions(engine="compiled", method="RK4"), dt=1e-4, t_eval=kw["t_eval"])
    for other in (b, c):
        assert np.array_equal(a.states, other.states) and np.array_equal(a.t, other.t)
    with pytest.raises(OptionError, match="unknown options"):
        hp.simulate(paper, paper.rest_state(), 0.02, None, metod="RK4")
