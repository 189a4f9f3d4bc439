"""Batches of designs: batched results must equal single runs, serial or through executors."""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

pytest.importorskip("casadi")

import hydropin as hp
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.errors import DesignError, OptionError, SimulationError
from hydropin.simulation.batch import apply_design, simulate_batch
from hydropin.simulation.simulate import initial_vector, simulate_compiled

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _designs(rng, n):
    """Paper §V designs (a1, a2, b1, b2) plus varied areas, valve and supply (physics.md §8-9)."""
    out = []
    for _ in range(n):
        a1, a2, b1, b2 = rng.uniform([0.10, 0.10, 0.15, 0.15], [0.25, 0.25, 0.30, 0.30])
        out.append({
            0: {"base_point": (0.0, 0.0, 0.3 - a1), "rod_point": (b1, 0.0, 0.0),
                "flow_coefficient": rng.uniform(1.2e-7, 2.0e-7)},
            1: {"base_point": (0.5 - a2, 0.0, 0.0), "rod_point": (b2, 0.0, 0.0),
                "cap_area": rng.uniform(6e-4, 8e-4)},
            "fluid": {"supply_pressure": rng.uniform(6e6, 8e6)},
        })
    return out


def test_paper_design_points_are_where_physics_says(paper):
    """The test designs use the pedestal/link frames of physics.md §8 (guards the helper above)."""
    c1, c2 = paper.cylinders
    assert c1.base_link == "pedestal" and np.allclose(c1.base_point, (0.0, 0.0, 0.15))
    assert c2.base_link == "link1" and np.allclose(c2.base_point, (0.35, 0.0, 0.0))


@pytest.mark.parametrize("method,rep", [("RK45", "casimir"), ("RK4", "pressure"), ("ABM4", "reduced"),
                                        ("RK23", "pressure"), ("ROS23", "casimir")])
def test_batched_equals_single_runs(paper, rng, method, rep):
    designs = _designs(rng, 5)
    te = np.linspace(0.0, 0.02, 11)
    kw = dict(duration=0.02, inputs=hp.inputs.sine(1e-3, 300.0), representation=rep, method=method,
              rtol=1e-7, dt=2e-5, t_eval=te)
    res = simulate_batch(paper, designs, **kw)
    assert res.states.shape == (5, te.size, paper.nx)
    for b, d in enumerate(designs):
        robot = apply_design(paper, d)
        y0 = initial_vector(robot, robot.rest_state(), rep)
        _, X, stats = simulate_compiled(robot, y0, raw=True, **kw)
        np.testing.assert_array_equal(res.states[b], X)
        assert res.rhs_count[b] == stats["rhs_count"]
    # the designs really differ
    assert np.max(np.abs(res.states[0] - res.states[1])) > 1e-6


def test_batched_equals_reference_engine(paper, rng):
    """A batched design against the reference engine with the same fixed-step method."""
    d = _designs(rng, 3)
    te = np.linspace(0.0, 0.01, 6)
    kw = dict(duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0), representation="casimir", method="RK4",
              dt=1e-5, t_eval=te)
    res = simulate_batch(paper, d, **kw)
    robot = apply_design(paper, d[2])
    ref = hp.simulate(robot, robot.rest_state(), **kw)
    scale = np.max(np.abs(ref.states), axis=0)
    assert np.max(np.abs(res.states[2] - ref.states) / scale) <= 1e-9


@pytest.mark.parametrize("pool", [ThreadPoolExecutor, ProcessPoolExecutor])
def test_executor_results_equal_serial(paper, rng, pool):
    designs = _designs(rng, 7)
    kw = dict(duration=0.01, inputs=hp.inputs.step(8e-4), representation="pressure", method="RK45", rtol=1e-7)
    serial = simulate_batch(paper, designs, **kw)
    with pool(max_workers=2) as ex:
        par = simulate_batch(paper, designs, executor=ex, chunks=3, **kw)
    assert par.stats["chunks"] == 3
    np.testing.assert_array_equal(par.states, serial.states)
    np.testing.assert_array_equal(par.rhs_count, serial.rhs_count)


def test_designs_are_set_up_in_worker_processes_as_here(paper, rng):
    """With a process pool the designs are set up (variants, rest states, packed parameters, the auto
    choices) in the workers: the same robots, failures, method and states as the serial batch."""
    designs = _designs(rng, 6)
    designs.insert(3, {0: {"stroke": -1.0}})                        # invalid: reported, the others run
    kw = dict(duration=0.05, inputs=hp.inputs.sine(1e-3, 300.0), representation="casimir", method="auto",
              accuracy=1e-6, on_failure="nan", warn=False)
    # a single run first: the casimir representation it used (and the batch reuses) must still pickle
    hp.simulate(paper, paper.rest_state(), 0.01, kw["inputs"], representation="casimir", engine="compiled")
    serial = simulate_batch(paper, designs, **kw)
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = simulate_batch(paper, designs, executor=ex, chunks=3, **kw)
        with pytest.raises(DesignError, match=r"design 3 .*stroke"):
            simulate_batch(paper, designs, executor=ex, chunks=3, **{**kw, "on_failure": "raise"})
        # an x0 callable that cannot be pickled is run here instead, with the same result
        local = simulate_batch(paper, designs, x0=lambda r: r.rest_state(), executor=ex, chunks=3, **kw)
    assert serial.stats["setup_in"] == "here" and par.stats["setup_in"] == "workers"
    assert local.stats["setup_in"] == "here"
    assert par.failures == serial.failures and par.failures[3] is not None and "stroke" in par.failures[3]
    assert par.stats["method"] == serial.stats["method"] == "RK4" and par.stats["dt"] == serial.stats["dt"]
    assert par.stats["auto_error_estimate"] == serial.stats["auto_error_estimate"]
    np.testing.assert_array_equal(par.states, serial.states)
    np.testing.assert_array_equal(local.states, serial.states)
    for a, b in zip(par.robots, serial.robots):
        assert a.cylinders == b.cylinders and a.fluid == b.fluid and a.model is paper.model
        np.testing.assert_array_equal(a.params.mid_length, b.params.mid_length)


def test_a_workers_design_changing_the_circuit_recompiles_the_batch_union(paper, rng):
    # Design 4 (in the second worker's chunk) adds leakage: every design must run the union's kernel,
    # as in the serial batch.
    designs = _designs(rng, 5)
    designs[4] = {**designs[4], 0: {**designs[4][0], "internal_leakage": 2e-12}}
    kw = dict(duration=0.02, inputs=hp.inputs.sine(1e-3, 300.0), method="RK45", rtol=1e-7)
    serial = simulate_batch(paper, designs, **kw)
    with ProcessPoolExecutor(max_workers=2) as ex:
        par = simulate_batch(paper, designs, executor=ex, chunks=2, **kw)
    assert par.robots[0].circuit == par.robots[4].circuit == serial.robots[0].circuit
    assert serial.robots[0].circuit != paper.circuit
    np.testing.assert_array_equal(par.states, serial.states)


def test_initial_states_options(paper, rng):
    designs = _designs(rng, 2)
    q0 = paper.q_nominal + np.array([0.05, -0.05])
    res = simulate_batch(paper, designs, x0=lambda r: r.rest_state(q0), duration=0.005, method="RK4", dt=1e-4)
    np.testing.assert_allclose(res.q[:, 0], np.tile(q0, (2, 1)))
    with pytest.raises(SimulationError, match="`x0` must be"):
        simulate_batch(paper, designs, x0=np.zeros(3), duration=0.005, method="RK4")
    for bad in ("abc", {"q": 1}, [paper.rest_state(), np.zeros(paper.nx)], object()):   # named, not a numpy error
        with pytest.raises(OptionError, match=r"`x0` must be None \(rest states\), a State.*; got"):
            simulate_batch(paper, designs, x0=bad, duration=0.005, method="RK4")


def test_failed_design_raise_or_nan(paper, rng):
    designs = _designs(rng, 3)
    kw = dict(duration=0.05, inputs=hp.inputs.sine(1e-3, 300.0), method="RK45", rtol=1e-9, max_steps=20)
    with pytest.raises(SimulationError, match=r"design 0.*maximum number of steps"):
        simulate_batch(paper, designs, **kw)
    res = simulate_batch(paper, designs, on_failure="nan", **kw)
    assert np.all(res.status == -1) and not res.ok.any()
    assert np.isnan(res.states[:, -1]).all()


def test_design_errors(paper, arm):
    with pytest.raises(DesignError, match="empty"):
        simulate_batch(paper, [], duration=0.01)
    with pytest.raises(DesignError, match="another topology"):
        simulate_batch(paper, [arm], duration=0.01)
    with pytest.raises(DesignError, match="must be a Robot or a mapping"):
        simulate_batch(paper, [3.0], duration=0.01)


def test_batch_result_helpers(paper, rng):
    designs = _designs(rng, 2)
    res = simulate_batch(paper, designs, duration=0.005, method="RK4", dt=1e-4, representation="casimir",
                         inputs=hp.inputs.sine(1e-3, 300.0), t_eval=np.linspace(0, 0.005, 3))
    traj = res.trajectory(1)
    pc, ph = res.pressures(1)
    np.testing.assert_allclose(traj.p_cap, pc, rtol=1e-12)
    np.testing.assert_allclose(traj.q, res.q[1])
    assert len(res) == 2


def test_executor_runs_the_jacobian_kernel_for_ros23(paper, rng):
    # The workers must load the kernel with the Jacobian compiled in, as the serial path does.
    from concurrent.futures import ThreadPoolExecutor

    designs = _designs(rng, 3)
    kw = dict(duration=0.02, inputs=hp.inputs.sine(1e-3, 300.0), method="ROS23", rtol=1e-6)
    serial = simulate_batch(paper, designs, **kw)
    with ThreadPoolExecutor(max_workers=2) as ex:
        par = simulate_batch(paper, designs, executor=ex, chunks=2, **kw)
    assert par.ok.all()
    np.testing.assert_array_equal(par.states, serial.states)


def _point_designs(rng, n):
    """Attachment points only (the sweep's commonest design), with aliases and a cylinder named twice."""
    out = []
    for _ in range(n):
        a1, a2, b1, b2 = rng.uniform([0.10, 0.10, 0.15, 0.15], [0.25, 0.25, 0.30, 0.30])
        out.append({0: {"base_point": (0.0, 0.0, 0.3 - a1), "rod_end_point": [b1, 0.0, 0.0]},
                    "cyl2" if rng.uniform() < 0.5 else 1: {"base_xyz": np.array([0.5 - a2, 0.0, 0.0]),
                                                           "rod_point": (b2, 0.0, 0.0)}})
    out[1] = {**out[1], "cyl1": {"rod_point": (0.21, 0.0, 0.0)}}        # cylinder 0 again, by name
    return out


#: Designs the points-only set-up must leave to the one-by-one one (each with its message there).
_ODD_POINT_DESIGNS = [
    {0: {"base_point": (0.0, 0.0, np.nan)}}, {0: {"base_point": (0.0, 0.0, 5e3)}},
    {"cyl9": {"base_point": (0.0, 0.0, 0.1)}},
    {0: {"base_point": (0.0, 0.0)}}, {0: {"base_point": "abc"}}, {0: {"rod_point": (3.0, 0.0, 0.0)}},
    {0: {"base_point": (0.0, 0.0, 0.0)}, 1: {"rod_point": (0.01, 0.0, 0.0)}}, {0: {"stroke": 0.2}},
    {0: {"rod_point": (0.2, 0.0, 0.0)}, "fluid": {"supply_pressure": 7e6}}, {0: [1.0]}, 3.0,
    {1: {"rod_point": (0.0, 0.0, 0.0)}}, {1: {"rod_point": (0.0005, 0.0, 0.0)}},   # no rest state
]


def _same_batches(together, alone, designs):
    """Two batches of ``designs`` with the same failures, states, auto choice and robots, bit for bit."""
    assert together.failures == alone.failures
    np.testing.assert_array_equal(together.states, alone.states)
    np.testing.assert_array_equal(together.rhs_count, alone.rhs_count)
    for key in ("method", "dt", "auto_error_estimate"):
        assert together.stats.get(key) == alone.stats.get(key), key
    for a, b in zip(together.robots, alone.robots):
        assert a.cylinders == b.cylinders and a.circuit == b.circuit and a.fluid == b.fluid
        assert [repr(vars(c)) for c in a.cylinders] == [repr(vars(c)) for c in b.cylinders]   # types too
        for f in dataclasses.fields(a.params):
            assert np.asarray(getattr(a.params, f.name)).tobytes() == np.asarray(getattr(b.params, f.name)).tobytes()


@pytest.mark.parametrize("rep", ["pressure", "casimir"])
@pytest.mark.parametrize("circuit", [False, True])
def test_points_only_designs_set_up_together_as_one_by_one(paper, rng, rep, circuit):
    """Designs that move attachment points only and start at rest are set up together (one population of
    variants and rest states); the same batch with their rest states given (``x0=robot.rest_state()``: each
    design set up alone) has the same failures, named as before, the same states, auto choice and robots,
    bit for bit. ``circuit``: a pump supply and a spool lag (extra states)."""
    if circuit:
        paper = paper.with_fluid(pump_flow=2e-5, supply_volume=5e-4).replace_cylinder(0, spool_time_constant=2e-3)
        assert paper.circuit.n_extra == 2
    designs = _point_designs(rng, 12)
    for k, odd in enumerate(_ODD_POINT_DESIGNS):
        designs.insert(2 * k + 1, odd)
    kw = dict(duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0), representation=rep, method="auto", accuracy=1e-6,
              on_failure="nan", warn=False)
    together = simulate_batch(paper, designs, **kw)
    alone = simulate_batch(paper, designs, x0=lambda r: r.rest_state(), **kw)
    _same_batches(together, alone, designs)
    assert sum(f is not None for f in together.failures) == len(_ODD_POINT_DESIGNS) - 4
    assert "design 23 ({1: {'rod_point': (0.0, 0.0, 0.0)}}) is invalid: robot 'paper_2dof': the cylinders " \
        "cannot balance" in together.failures[23]
    assert "design 24" in together.failures[24] and "cannot hold the static load" in together.failures[24]
    assert "design 1 ({0: {'base_point': (0.0, 0.0, nan)}}) is invalid" in together.failures[1]
    # each valid row is the single run of its design
    for b in [b for b, f in enumerate(together.failures) if f is None][::7]:
        robot = apply_design(paper, designs[b])
        single = hp.simulate(robot, robot.rest_state(), engine="compiled", **{k: v for k, v in kw.items()
                                                                            if k != "on_failure"})
        np.testing.assert_allclose(together.states[b][-1], single.states[-1], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("rep", ["pressure", "casimir"])
def test_points_only_robots_are_set_up_like_one_by_one(paper, rng, rep):
    """Robots that are points-only variants of the base (what a design problem hands its batches, their rest
    states kept by the feasibility check) are set up together too: the same batch with their rest states given
    has the same numbers, bit for bit; a robot that differs otherwise (an area, the fluid, the base itself, a
    point with another mid-stroke length given) and a design whose rest state is impossible are in it too."""
    from hydropin.design import planar_arm_space
    from hydropin.model.statics import kept_rest_state

    space = planar_arm_space(paper)
    robots = []
    while len(robots) < 6:
        x = space.lower + rng.random(space.dim) * (space.upper - space.lower)
        try:
            robots.append(space.robot_at(paper, x))
        except hp.errors.HydropinError:
            continue
    others = [paper, robots[0].replace_cylinder(0, cap_area=1.1 * paper.cylinders[0].cap_area),
              robots[1].with_fluid(supply_pressure=0.9 * paper.fluid.supply_pressure),
              paper.replace_cylinder(1, rod_point=(0.0, 0.0, 0.0)),           # cannot balance at rest
              paper.replace_cylinder(0, base_point=(0.0, 0.0, 0.12), mid_length=paper.cylinders[0].mid_length)]
    assert all(kept_rest_state(r) is not None for r in robots)   # robot_at's feasibility check made them
    designs = robots[:3] + others + robots[3:] + _point_designs(rng, 2)
    kw = dict(duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0), representation=rep, method="auto", accuracy=1e-6,
              on_failure="nan", warn=False)
    together = simulate_batch(paper, designs, **kw)
    alone = simulate_batch(paper, designs, x0=lambda r: r.rest_state(), **kw)
    _same_batches(together, alone, designs)
    assert together.failures[6] is not None and "balance" in together.failures[6]
    assert all(together.robots[k] is designs[k] for k in range(len(designs)) if isinstance(designs[k], hp.Robot)
               and together.failures[k] is None)


def test_points_only_batch_equals_single_runs(paper, rng):
    designs = _point_designs(rng, 4)
    kw = dict(duration=0.01, inputs=hp.inputs.sine(1e-3, 300.0), method="RK45", rtol=1e-7,
              t_eval=np.linspace(0.0, 0.01, 6))
    res = simulate_batch(paper, designs, **kw)
    for b, d in enumerate(designs):
        robot = apply_design(paper, d)
        _, X, _ = simulate_compiled(robot, initial_vector(robot, robot.rest_state(), "pressure"), raw=True, **kw)
        np.testing.assert_array_equal(res.states[b], X)
