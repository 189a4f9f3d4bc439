"""hp.prepare: a simulation checked and built once, run from many initial states. Every prepared run must equal
hp.simulate with the same options, bit for bit, in both engines, with and without a controller or
method="auto" (whose setups read x0 and are kept per initial state); errors come at prepare time."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.errors import OptionError

ENGINES = ["reference"] + (["compiled"] if find_compiler() is not None else [])
T = np.linspace(0.0, 0.2, 41)


@pytest.fixture(scope="module")
def robot():
    return hp.load_robot("paper_2dof")


def _same(a, b):
    assert np.array_equal(a.t, b.t) and np.array_equal(a.q, b.q) and np.array_equal(a.p_cap, b.p_cap)
    assert np.array_equal(a.ee_force, b.ee_force)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("options", [dict(method="RK45", rtol=1e-7), dict(method="RK4", dt=1e-4),
                                     dict(method="auto", accuracy=1e-6)], ids=["RK45", "RK4", "auto"])
def test_prepared_runs_equal_simulate(robot, engine, options):
    inputs = hp.inputs.sine(1e-3, 20.0)
    run = hp.prepare(robot, 0.2, inputs, engine=engine, t_eval=T, **options)
    assert run.prepared == (options["method"] != "auto")
    starts = [robot.rest_state(), robot.rest_state(robot.q_nominal + [0.05, -0.02])]
    for x0 in starts + starts:           # each start twice: a kept setup gives the same run again
        _same(run(x0), hp.simulate(robot, x0, 0.2, inputs, engine=engine, t_eval=T, **options))


@pytest.mark.parametrize("engine", ENGINES)
def test_prepared_controller_runs_start_their_targets_at_each_x0(robot, engine):
    kp = hp.control.position_gains(robot, 0.03)
    ctrl = hp.control.position(hp.targets.minimum_jerk(robot.q_nominal + [0.1, -0.05], 0.1), kp=kp)
    run = hp.prepare(robot, 0.2, controller=ctrl, engine=engine, t_eval=T, rtol=1e-8)
    assert not run.prepared
    a, b = robot.rest_state(), robot.rest_state(robot.q_nominal + [0.03, 0.0])
    ra, rb = run(a), run(b)
    _same(ra, hp.simulate(robot, a, 0.2, controller=ctrl, engine=engine, t_eval=T, rtol=1e-8))
    _same(rb, hp.simulate(robot, b, 0.2, controller=ctrl, engine=engine, t_eval=T, rtol=1e-8))
    assert ra.target[0, 0] != rb.target[0, 0]        # a minimum-jerk move starts where the joint is


def test_raw_and_the_input_as_prepared(robot):
    amp = np.array([1e-3, 1e-3])
    inputs = hp.inputs.sine(amp, 20.0)
    with pytest.warns(DeprecationWarning, match="raw=True"):
        run = hp.prepare(robot, 0.2, inputs, t_eval=T, raw=True)
    t, X, stats = run(robot.rest_state())
    with pytest.warns(DeprecationWarning, match="raw=True"):
        t2, X2, _ = hp.simulate(robot, robot.rest_state(), 0.2, inputs, t_eval=T, raw=True)
    assert np.array_equal(X, X2) and stats["call_time"] > 0
    tr = hp.simulate(robot, robot.rest_state(), 0.2, inputs, t_eval=T)   # the same arrays, in the Trajectory
    assert np.array_equal(tr.t, t) and np.array_equal(tr.states, X)
    with pytest.raises(TypeError):
        inputs.params["amplitude"] = 2e-3  # an input is a value: its parameters cannot be replaced
    amp[:] = 2e-3                          # a later change to the caller's array does not reach the prepared run
    assert np.array_equal(run(robot.rest_state())[1], X)
    with pytest.warns(DeprecationWarning):
        assert not np.array_equal(hp.simulate(robot, robot.rest_state(), 0.2, inputs, t_eval=T, raw=True)[1], X)


def test_errors_at_prepare_time(robot):
    with pytest.raises(OptionError, match="unknown options"):
        hp.prepare(robot, 0.2, None, metod="RK45")
    with pytest.raises(OptionError, match="duration"):
        hp.prepare(robot, -1.0, None)
    with pytest.raises(OptionError, match="method"):
        hp.prepare(robot, 0.2, None, method="RK99")
    run = hp.prepare(robot, 0.2, None, method="auto")
    with pytest.raises(hp.HydropinError):
        run("not a state")


def test_prepared_runs_keep_their_t_eval_and_inputs_follow_in_place_changes(robot):
    te = np.linspace(0.0, 0.2, 5)
    run = hp.prepare(robot, 0.2, None, t_eval=te)
    te[:] = [0.0, 0.3, 0.1, 0.5, np.nan]            # the caller reuses its array
    assert np.array_equal(run(robot.rest_state()).t, np.linspace(0.0, 0.2, 5))
    # hp.simulate with an input whose array is changed in place between calls: the new numbers, never a
    # stale encoding (a reused buffer of samples, MPC style), and a clear error for non-finite ones
    for engine in ENGINES:
        amp = np.array([1e-4, 1e-4])
        inp = hp.inputs.sine(amp, 2.0)
        a = hp.simulate(robot, robot.rest_state(), 0.2, inp, engine=engine, t_eval=T)
        amp[:] = 5e-4
        b = hp.simulate(robot, robot.rest_state(), 0.2, inp, engine=engine, t_eval=T)
        fresh = hp.simulate(robot, robot.rest_state(), 0.2, hp.inputs.sine(np.array([5e-4, 5e-4]), 2.0),
                            engine=engine, t_eval=T)
        assert not np.array_equal(a.q, b.q) and np.array_equal(b.q, fresh.q)
        amp[:] = np.nan
        with pytest.raises(hp.HydropinError, match="finite"):
            hp.simulate(robot, robot.rest_state(), 0.2, inp, engine=engine)


def test_dynamic_prepared_runs_check_their_options_at_prepare_time(robot):
    with pytest.raises(OptionError, match="engine"):
        hp.prepare(robot, 0.2, None, method="auto", engine="nope")
    with pytest.raises(OptionError, match="duration"):
        hp.prepare(robot, -1.0, None, method="auto")


@pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
def test_simulate_keeps_its_last_setups_and_never_serves_a_stale_one(robot):
    """hp.simulate with the arguments of a recent call reuses that call's checked setup (as a prepared run
    does); any change of an argument, also of an array changed in place, gets its own setup."""
    import sys

    sim = sys.modules["hydropin.simulation.simulate"]
    kept = sim.SETUPS

    def setups():
        return list(kept._data.values())

    kept.clear()
    x0 = robot.rest_state()
    amp = np.array([1e-3, -5e-4])
    inputs = hp.inputs.sine(amp, 20.0)
    t_eval = T.copy()
    kw = dict(engine="compiled", method="RK45", rtol=1e-7)

    def fresh(**changes):   # the same run with no memo: a new Simulator sets it up afresh
        args = {"inputs": inputs, "t_eval": t_eval, **kw, **changes}
        inp = args.pop("inputs")
        return hp.Simulator(robot, **args).run(x0, 0.2, inp)

    a = hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **kw)
    b = hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **kw)
    _same(a, b)
    assert len(kept) == 1
    setup = setups()[0]
    c = hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **kw)
    assert len(kept) == 1 and setups()[0] is setup
    _same(a, c)
    # an equal input built afresh is the same set-up (kept by value)
    again = hp.simulate(robot, x0, 0.2, hp.inputs.sine(np.array([1e-3, -5e-4]), 20.0), t_eval=t_eval, **kw)
    assert len(kept) == 1 and setups()[0] is setup
    _same(a, again)
    amp[1] = 8e-4                           # the input's array, changed in place
    d = hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **kw)
    assert not np.array_equal(d.q, a.q)
    _same(d, fresh())
    t_eval[-1] = 0.1975                     # the output grid, changed in place
    e = hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **kw)
    assert e.t[-1] == 0.1975
    _same(e, fresh())
    for changes in (dict(rtol=1e-8), dict(atol=1e-9), dict(warn=False), dict(representation="casimir")):
        _same(hp.simulate(robot, x0, 0.2, inputs, t_eval=t_eval, **{**kw, **changes}), fresh(**changes))
    other = robot.replace_cylinder("cyl1", cap_area=8e-4)
    assert not np.array_equal(hp.simulate(other, other.rest_state(), 0.2, inputs, t_eval=t_eval, **kw).q, e.q)
    assert len(kept) <= sim.SETUP_MEMO
    # a kept setup is no way around a check: True equals 1.0, but a bool is not a duration
    hp.simulate(robot, x0, 1.0, inputs, **kw)
    with pytest.raises(OptionError, match="duration"):
        hp.simulate(robot, x0, True, inputs, **kw)
    # method="auto" reads x0: another start, another choice
    starts = [robot.rest_state(), robot.rest_state(robot.q_nominal + [0.2, -0.3])]
    for s in starts + starts:
        got = hp.simulate(robot, s, 0.2, inputs, engine="compiled", method="auto", t_eval=t_eval)
        _same(got, hp.Simulator(robot, engine="compiled", method="auto", t_eval=t_eval).run(s, 0.2, inputs))
    # a controller passed to the call is not kept (the caller may change it): every call builds its own setup
    before = setups()
    target = robot.q_nominal + 0.05
    ctrl = hp.control.position(hp.targets.constant(target), kp=2e-3)
    hp.simulate(robot, x0, 0.05, None, engine="compiled", controller=ctrl)
    assert setups() == before
    # nor one attached to the robot: its target array is the caller's, and may change in place
    controlled = robot.with_controller(ctrl)
    first = hp.simulate(controlled, x0, 0.2, None, engine="compiled")
    target[:] = robot.q_nominal - 0.1
    moved = hp.simulate(controlled, x0, 0.2, None, engine="compiled")
    assert setups() == before and not np.allclose(moved.q[-1], first.q[-1])
