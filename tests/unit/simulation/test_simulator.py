"""hp.Simulator: a robot and one set of options; hp.simulate, hp.prepare and hp.simulate_batch are thin
wrappers over it (the same numbers, bit for bit); engine="auto" is the one default."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.errors import OptionError

casadi = pytest.importorskip("casadi")
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
T = np.linspace(0.0, 0.05, 11)


def _same(a, b):
    assert np.array_equal(a.t, b.t) and np.array_equal(a.states, b.states)
    assert np.array_equal(a.p_cap, b.p_cap) and np.array_equal(a.ee_force, b.ee_force)


@needs_cc
@pytest.mark.parametrize("engine", ["reference", "compiled", "auto"])
@pytest.mark.parametrize("options", [dict(method="RK45", rtol=1e-7), dict(method="RK4", dt=1e-4),
                                     dict(method="auto")], ids=["RK45", "RK4", "auto"])
def test_run_equals_simulate_and_prepare(paper, engine, options):
    sim = hp.Simulator(paper, engine=engine, t_eval=T, **options)
    assert sim.options == hp.SimOptions(engine=engine, t_eval=T, **options) and sim.robot is paper
    inp = hp.inputs.sine(1e-3, 20.0)
    starts = [paper.rest_state(), paper.rest_state(paper.q_nominal + [0.05, -0.02])]
    run = hp.prepare(paper, 0.05, inp, engine=engine, t_eval=T, **options)
    for x0 in starts + starts:
        a = sim.run(x0, 0.05, hp.inputs.sine(1e-3, 20.0))
        _same(a, hp.simulate(paper, x0, 0.05, inp, engine=engine, t_eval=T, **options))
        _same(a, run(x0))
        _same(a, sim.prepare(0.05, inp)(x0))
        assert a.stats["engine"] == ("reference" if engine == "reference" else "compiled")


@needs_cc
def test_a_simulator_keeps_its_setups_by_value(paper):
    sim = hp.Simulator(paper, engine="compiled", method="RK4", dt=1e-4)
    a = sim.setup(paper.rest_state(), 0.05, hp.inputs.sine(1e-3, 20.0))
    assert sim.setup(paper.rest_state(), 0.05, hp.inputs.sine(1e-3, 20.0)) is a
    assert sim.setup(paper.rest_state(), 0.05, hp.inputs.sine(2e-3, 20.0)) is not a
    assert sim.setup(paper.rest_state(), 0.04, hp.inputs.sine(1e-3, 20.0)) is not a
    ctrl = hp.control.position(hp.targets.constant(paper.q_nominal), kp=2e-3)
    b = sim.setup(paper.rest_state(), 0.05, None, controller=ctrl)
    assert sim.setup(paper.rest_state(), 0.05, None, controller=ctrl) is not b   # a controller is not kept


@needs_cc
def test_run_batch_equals_simulate_batch(paper):
    designs = [{}, {"cyl1": {"cap_area": 7.4e-4}}]
    inp = hp.inputs.sine(5e-4, 20.0)
    sim = hp.Simulator(paper, method="RK45", rtol=1e-8)
    a = sim.run_batch(designs, None, 0.05, inp)
    b = hp.simulate_batch(paper, designs, duration=0.05, inputs=inp, method="RK45", rtol=1e-8)
    c = hp.simulate_batch(paper, designs, duration=0.05, inputs=inp, options=sim.options)
    for other in (b, c):
        assert np.array_equal(a.states, other.states) and np.array_equal(a.t, other.t)
    assert a.stats["engine"] == "compiled"
    one = sim.run(paper.rest_state(), 0.05, inp)
    np.testing.assert_allclose(a.q[0], hp.simulate(paper, paper.rest_state(), 0.05, inp, method="RK45", rtol=1e-8,
                                                   t_eval=a.t).q, rtol=0, atol=1e-12)
    assert one.stats["engine"] == "compiled"


def test_auto_is_the_default_and_picks_the_engine_a_run_can_use(paper):
    assert hp.SimOptions().engine == "auto"
    x0 = paper.rest_state()
    assert hp.simulate(paper, x0, 0.01).stats["engine"] == "compiled"
    assert hp.prepare(paper, 0.01)(x0).stats["engine"] == "compiled"
    assert hp.simulate_batch(paper, [{}], duration=0.01).stats["engine"] == "compiled"
    # what the compiled engine cannot do runs on the reference engine under "auto" ...
    u = lambda t: np.full(2, 1e-4 * np.sin(40.0 * t))  # noqa: E731
    cases = [dict(inputs=u), dict(method="Radau"), dict(external_force=lambda t: np.zeros(3)),
             dict(external_force=[0.0, 0.0, -1.0], external_force_frame="link1"),
             dict(inputs=u, compiler="none")]
    for case in cases:
        case = dict(case)
        inputs = case.pop("inputs", None)
        tr = hp.simulate(paper, x0, 2e-3, inputs, **case)
        assert tr.stats["engine"] == "reference", case
    # ... and an explicit engine="compiled" keeps its error
    with pytest.raises(OptionError, match="cannot evaluate a Python callable input"):
        hp.simulate(paper, x0, 2e-3, u, engine="compiled")
    with pytest.raises(OptionError, match="'Radau' is not available on engine='compiled'"):
        hp.simulate(paper, x0, 2e-3, method="Radau", engine="compiled")


def test_a_robot_without_cylinders_runs_on_the_reference_engine_under_auto(paper):
    import dataclasses

    bare = dataclasses.replace(paper, cylinders=())
    tr = hp.simulate(bare, np.zeros(bare.nx), 0.01)
    assert tr.stats["engine"] == "reference"


def test_the_cli_and_the_design_tools_default_to_auto():
    from hydropin.apps.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["simulate", "paper_2dof"]).engine == "auto"
    assert parser.parse_args(["paper"]).engine == "auto"
    import inspect

    from hydropin.apps.paper import run_paper
    from hydropin.design import DesignProblem

    assert inspect.signature(DesignProblem).parameters["engine"].default == "auto"
    assert inspect.signature(run_paper).parameters["engine"].default == "auto"


def test_a_trajectory_gives_its_arrays_at_no_cost_and_raw_is_deprecated(paper):
    x0 = paper.rest_state()
    tr = hp.simulate(paper, x0, 0.01, hp.inputs.sine(1e-3, 50.0), t_eval=T[:3] / 5)
    t, states, stats = tr.t, tr.states, tr.stats
    assert not tr.materialised                   # t, states and stats are there; nothing derived was computed
    with pytest.warns(DeprecationWarning, match="raw=True"):
        t2, X2, stats2 = hp.simulate(paper, x0, 0.01, hp.inputs.sine(1e-3, 50.0), t_eval=T[:3] / 5, raw=True)
    assert np.array_equal(t, t2) and np.array_equal(states, X2) and stats2["engine"] == stats["engine"]


def test_bad_simulator_arguments(paper):
    with pytest.raises(OptionError, match="a Simulator runs a hydropin Robot"):
        hp.Simulator("paper_2dof")
    with pytest.raises(OptionError, match="`options` must be an hp.SimOptions"):
        hp.Simulator(paper, {"method": "RK4"})
    with pytest.raises(OptionError, match="unknown options"):
        hp.Simulator(paper, metod="RK4")
    sim = hp.Simulator(paper, hp.SimOptions(method="RK4"), dt=1e-4)
    assert sim.options.dt == 1e-4 and sim.options.method == "RK4"
    with pytest.raises(OptionError, match=r"`dt` must be in \(0, duration\]"):
        sim.run(paper.rest_state(), 1e-5)


def test_a_simulator_pickles_as_its_robot_and_options(paper):
    import pickle

    sim = hp.Simulator(paper, method="RK4", dt=1e-4)
    sim.run(paper.rest_state(), 0.002)
    back = pickle.loads(pickle.dumps(sim))
    assert back.options == sim.options and back.robot.name == paper.name
    assert np.array_equal(back.run(back.robot.rest_state(), 0.002).states, sim.run(paper.rest_state(), 0.002).states)


def test_an_explicit_run_that_crawled_through_an_end_stop_says_so(paper):
    """The check at the start cannot foresee an end stop reached later: a finished RK45 run that took more than
    1e6 steps per simulated second says it crawled, naming method='auto'; a stiff-free run says nothing."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traj = hp.simulate(paper, paper.rest_state(), 0.29, 1.0, engine="compiled")   # on its stop from 0.27 s
    crawl = [str(w.message) for w in caught if "steps for 0.29 s" in str(w.message)]
    assert traj.stats["steps"] > 1e6 * 0.29
    assert len(crawl) == 1 and f"{traj.stats['steps']:.3g} RK45 steps" in crawl[0] and "method='auto'" in crawl[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error", hp.HydropinWarning)
        hp.simulate(paper, paper.rest_state(), 1.0, hp.inputs.sine(1e-3, 300.0), engine="compiled")


def test_a_run_that_rk4_blew_up_names_the_step_that_holds(paper, paper_no_stops):
    # paper_2dof's fastest mode at rest is about 1.7e3 rad/s: RK4's region ends near h|λ| = 2.8
    with pytest.raises(hp.errors.SimulationError) as err:
        hp.simulate(paper, paper.rest_state(), 0.2, None, method="RK4", dt=2e-3, engine="compiled")
    assert "RK4 with a step of 0.002 s is unstable" in str(err.value) and "dt=0.001 is stable" in str(err.value)
    hp.simulate(paper, paper.rest_state(), 0.2, None, method="RK4", dt=1e-3, engine="compiled")   # as it says
    # a stable step that fails for another reason (a piston out of its stroke) is not blamed on the step
    with pytest.raises(hp.errors.SimulationError) as err:
        hp.simulate(paper_no_stops, paper_no_stops.rest_state(), 1.0, hp.inputs.step(1.0), method="RK4",
                    dt=1e-4, engine="compiled")
    assert "left its stroke" in str(err.value) and "RK4 with a step" not in str(err.value)
