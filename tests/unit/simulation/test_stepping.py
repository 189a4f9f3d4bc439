"""Step by step (issue 26): hp.Simulator(robot, dt=..., n_envs=...).reset / step against whole runs."""

from __future__ import annotations

import numpy as np
import pytest

import hydropin as hp
from hydropin.engines.abi import Status
from hydropin.errors import OptionError, StateError

DT = 1e-3


def _commands(n, m, seed=0, scale=1e-3):
    return np.random.default_rng(seed).uniform(-scale, scale, (n, m))


def _run(robot, us, method, x0=None, **kw):
    """hp.simulate of the same knots: the piecewise-constant input the steps hold."""
    n = us.shape[0]
    ts = np.arange(n) * DT
    return hp.simulate(robot, robot.rest_state() if x0 is None else x0, n * DT, hp.inputs.piecewise_constant(ts, us),
                       method=method, engine="compiled", **kw)


@pytest.mark.parametrize("method, run_kw, step_kw", [
    ("RK4", {"dt": 1e-4}, {"substeps": 10}),
    ("RK45", {}, {}),
    ("ROS23", {}, {}),
    ("RODAS4P2", {}, {}),
])
def test_steps_equal_one_run_of_the_same_held_input_bit_for_bit(paper, method, run_kw, step_kw):
    n = 1000 if method in ("RK4", "RODAS4P2") else 200
    us = _commands(n, paper.m)
    traj = _run(paper, us, method, **run_kw)
    sim = hp.Simulator(paper, method=method, engine="compiled", dt=DT, **step_kw)
    sim.reset()
    for k in range(n):
        ev = sim.step(us[k])
        assert not ev.failed.any()
    assert sim.t == n * DT
    assert np.array_equal(sim.x, traj.states[-1])          # the same arithmetic, bit for bit
    assert np.abs(sim.q - traj.q[-1]).max() <= 1e-8        # the acceptance's bound, trivially met then
    # the views are the trajectory's derived arrays at the last sample
    np.testing.assert_allclose(sim.p_cap, traj.p_cap[-1], rtol=1e-12, atol=1e-3)
    np.testing.assert_allclose(sim.p_head, traj.p_head[-1], rtol=1e-12, atol=1e-3)
    np.testing.assert_allclose(sim.positions, traj.x[-1], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sim.forces, traj.force[-1], rtol=1e-10, atol=1e-6)
    np.testing.assert_array_equal(sim.v, traj.v[-1])


def test_held_input_run_keeps_each_value_over_its_closed_segment(paper):
    """The run integrates knot to knot: one knot's run equals the run of a constant input (the knot's value
    held through the segment end), and the reference engine does the same."""
    u = np.array([[4e-4, -2e-4]])
    const = hp.simulate(paper, paper.rest_state(), 0.05, hp.inputs.piecewise_constant([0.0], u), method="RK4", dt=1e-4,
                        engine="compiled")
    two = np.vstack([u, [[-4e-4, 2e-4]]])
    held = hp.simulate(paper, paper.rest_state(), 0.05, hp.inputs.piecewise_constant([0.0, 0.05], two), method="RK4",
                       dt=1e-4, engine="compiled")
    assert np.array_equal(const.states[-1], held.states[-1])   # the second value starts at 0.05 s: never applied
    ref = hp.simulate(paper, paper.rest_state(), 0.05, hp.inputs.piecewise_constant([0.0, 0.02], two), method="RK4",
                      dt=1e-4, engine="reference")
    com = hp.simulate(paper, paper.rest_state(), 0.05, hp.inputs.piecewise_constant([0.0, 0.02], two), method="RK4",
                      dt=1e-4, engine="compiled")
    np.testing.assert_allclose(ref.states, com.states, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(ref.q, com.q, rtol=0, atol=1e-12)


def test_many_environments_in_one_call_equal_each_alone_and_threads_change_nothing(paper):
    n, N = 100, 5
    us = np.stack([_commands(n, paper.m, seed=s) for s in range(N)], axis=1)    # (n, N, m)
    bigger = paper.replace_cylinder(0, cap_area=1.2 * paper.cylinders[0].cap_area)
    designs = [paper, bigger, paper, bigger, paper]
    # 2, 3 and 5 threads (more blocks than this machine's CPUs: a queue) stepped call by call in turn: one
    # kernel's workers serve blocks of each
    sims = {threads: hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, substeps=10, n_envs=N,
                                  designs=designs, threads=threads) for threads in (1, 2, 3, 5)}
    for sim in sims.values():
        sim.reset()
    for k in range(n):
        for sim in sims.values():
            sim.step(us[k])
    results = {threads: sim.x for threads, sim in sims.items()}
    assert all(np.array_equal(results[1], results[t]) for t in (2, 3, 5))
    # close() (a gymnasium environment's) leaves a threaded Simulator stepping every block
    for sim in sims.values():
        sim.stepper.close()
        sim.step(us[0])
    assert all(np.array_equal(sims[1].x, sims[t].x) for t in (2, 3, 5))
    # one (m,) command held by every environment of every block equals that row given to each
    rowwise = {t: hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, substeps=10, n_envs=N,
                               designs=designs, threads=t) for t in (1, 3)}
    for sim in rowwise.values():   # the same history (the clock sets each step's grid), then the row given to each
        sim.reset()
        for k in [*range(n), 0]:
            sim.step(us[k])
        sim.step(np.tile(us[1, 2], (N, 1)))
    for sim in sims.values():
        sim.step(us[1, 2])
    assert all(np.array_equal(sims[t].x, rowwise[1].x) for t in (1, 2, 3, 5)) and np.array_equal(rowwise[3].x,
                                                                                                rowwise[1].x)
    for b in range(N):
        alone = hp.Simulator(designs[b], method="RK4", engine="compiled", dt=DT, substeps=10)
        alone.reset()
        for k in range(n):
            alone.step(us[k, b])
        assert np.array_equal(alone.x, results[1][b]), b
    assert not np.array_equal(results[1][0], results[1][1])   # the design numbers reach the loop


def test_reset_of_some_environments_and_set_state(paper):
    sim = hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, substeps=10, n_envs=3)
    x_rest = sim.reset()
    assert x_rest.shape == (3, paper.nx)
    u = np.array([5e-4, -5e-4])
    for _ in range(20):
        sim.step(u)
    moved = sim.x
    assert not np.array_equal(moved[1], x_rest[1])
    sim.reset(envs=[1])
    now = sim.x
    assert np.array_equal(now[1], x_rest[1]) and np.array_equal(now[0], moved[0]) and np.array_equal(now[2], moved[2])
    assert sim.t == pytest.approx(20 * DT)       # a partial reset keeps the clock
    sim.set_state(moved[0], envs=np.array([False, False, True]))
    assert np.array_equal(sim.x[2], moved[0])
    sim.reset()
    assert sim.t == 0.0


def test_a_single_environment_gives_a_state_and_flat_views(paper):
    sim = hp.Simulator(paper, method="RODAS4P2", engine="compiled", dt=DT)
    s = sim.reset()
    assert isinstance(s, hp.State)
    rest = paper.rest_state()
    np.testing.assert_allclose(s.p_cap, rest.p_cap, rtol=1e-12)
    assert sim.q.shape == (paper.nq,) and sim.p_cap.shape == (paper.m,)
    q = sim.q
    q[0] = 1.0                              # a copy: the simulator's state is not touched
    assert sim.q[0] != 1.0 and sim.x[0] != 1.0
    sim.step([1e-4, 0.0])                   # a list is accepted
    # the State round-trips: set_state of it gives the same q, v and pressures
    st = sim.state
    other = hp.Simulator(paper, method="RODAS4P2", engine="compiled", dt=DT)
    other.set_state(st)
    np.testing.assert_allclose(other.p_cap, st.p_cap, rtol=1e-12)
    np.testing.assert_array_equal(other.q, st.q)


def test_events_flag_end_stops(paper):
    sim = hp.Simulator(paper, method="RODAS4P2", engine="compiled", dt=0.05, n_envs=2)
    sim.reset()
    drive = np.array([[8e-3, 8e-3], [0.0, 0.0]])   # env 0 wide open: its pistons run into the end stops
    hit = None
    for k in range(400):
        ev = sim.step(drive)
        if ev.failed[0]:
            break
        if ev.end_stop[0]:
            hit = k
            break
    assert hit is not None, "the wide-open valve never reached an end stop"
    assert not ev.end_stop[1] and not ev.failed[1]
    x = np.abs(sim.positions[0])
    half = 0.5 * np.array([c.stroke for c in paper.cylinders])
    assert np.any(x > half)                  # the flag says what the positions say
    assert not ev.cavitation[1]


def test_a_failed_environment_fails_alone_and_waits_for_its_reset(paper_no_stops):
    robot = paper_no_stops      # no end stops: a piston reaching its end cap ends that environment's run
    sim = hp.Simulator(robot, method="RODAS4P2", engine="compiled", dt=0.05, n_envs=2)
    sim.reset()
    drive = np.array([[8e-3, 8e-3], [0.0, 0.0]])
    failed_at = None
    for k in range(400):
        ev = sim.step(drive)
        if ev.failed[0]:
            failed_at = k
            break
    assert failed_at is not None
    assert ev.status[0] == Status.STROKE and ev.stroke[0] and ev.fail_cylinder[0] >= 0
    assert not ev.failed[1]
    assert ev.reason == ["a piston left its stroke", ""] and "reason=['a piston left its stroke', '']" in repr(ev)
    assert np.all(np.abs(sim.positions[0]) < 0.5 * robot.params.stroke)   # the last accepted state, inside
    x_failed = sim.x[0].copy()
    ev = sim.step(np.zeros((2, robot.m)))
    assert ev.failed[0] and not ev.failed[1]
    np.testing.assert_array_equal(sim.x[0], x_failed)   # not stepped on
    sim.reset(envs=[0])
    assert not sim.events.failed[0]
    assert not sim.step(np.zeros((2, robot.m))).failed.any()


@pytest.mark.parametrize("u, match", [
    (np.zeros(3), "shape"),
    ([np.nan, 0.0], "finite"),
    ([True, False], "boolean"),
    ("open", "numbers"),
    (np.array([1e-4 + 1e-4j, 0.0]), "real"),
])
def test_bad_commands_are_refused_by_name(paper, u, match):
    sim = hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, substeps=10)
    sim.reset()
    with pytest.raises(OptionError, match=match):
        sim.step(u)


def test_bad_stepping_set_ups_are_refused_by_name(paper):
    with pytest.raises(OptionError, match="control period"):
        hp.Simulator(paper, method="RK45").step([0.0, 0.0])
    with pytest.raises(OptionError, match="n_envs"):
        hp.Simulator(paper, method="RK45", dt=DT, n_envs=0).reset()
    with pytest.raises(OptionError, match="compiled"):
        hp.Simulator(paper, method="RK45", engine="reference", dt=DT).reset()
    with pytest.raises(OptionError, match="designs"):
        hp.Simulator(paper, method="RK45", dt=DT, n_envs=2, designs=[paper]).reset()
    with pytest.raises(OptionError, match="topology"):
        hp.Simulator(paper, method="RK45", dt=DT, n_envs=2, designs=[paper, hp.load_robot("excavator_3dof")]).reset()
    with pytest.raises(OptionError, match="substeps"):
        hp.Simulator(paper, method="RK45", dt=DT, substeps=4).reset()
    sim = hp.Simulator(paper, method="RK45", dt=DT, n_envs=2)
    with pytest.raises(StateError, match="shape"):
        sim.reset(np.zeros((3, paper.nx)))
    with pytest.raises(OptionError, match="outside"):
        sim.reset(envs=[5])


def test_auto_with_a_control_period(paper):
    sim = hp.Simulator(paper, method="auto", dt=DT)
    sim.reset()
    assert sim.dt == DT and sim.options.dt is None      # dt is the period; the chooser picks the step
    ev = sim.step([1e-4, -1e-4])
    assert not ev.failed.any()
    assert sim.method in ("RK4", "ROS23", "RODAS4P2", "RK45")


def test_a_compiled_controller_steps_to_its_targets_as_a_run_does(paper):
    """Held targets (rates 0) over each period equal a run whose target is a step at t = 0 (constant targets)."""
    final = paper.q_nominal + np.array([0.02, 0.0])
    robot = paper.with_controller(hp.control.position(hp.targets.step(final, t0=0.0), kp=[40.0, 25.0]))
    n = 300
    traj = hp.simulate(robot, robot.rest_state(), n * DT, method="RK4", dt=1e-4, engine="compiled")
    sim = hp.Simulator(robot, method="RK4", engine="compiled", dt=DT, substeps=10)
    sim.reset()
    for _ in range(n):
        assert not sim.step(final).failed.any()     # targets only: their rates are 0
    np.testing.assert_allclose(sim.x, traj.states[-1], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(sim.q, traj.q[-1], rtol=0, atol=1e-11)
    assert abs(sim.q[0] - paper.q_nominal[0]) > 0.01      # it moved toward the target
    with pytest.raises(OptionError, match="targets"):
        sim.step(np.zeros(3))


@pytest.mark.parametrize("offset, touching", [(2e-3, True), (-0.05, False)])
def test_the_contact_flag_follows_the_penetration(paper, offset, touching):
    """A wall through the end effector's rest position, moved along its normal: the flag says whether the
    point is inside (Pinocchio's frame placement, computed here independently)."""
    import pinocchio as pin

    frame = paper.model.frames[paper.end_effector_id].name
    data = paper.model.createData()
    pin.framesForwardKinematics(paper.model, data, paper.q_nominal)
    p = data.oMf[paper.end_effector_id].translation.copy()
    normal = np.array([1.0, 0.0, 0.0])
    wall = hp.environment.wall(frame, normal=normal, origin=p + offset * normal)
    robot = paper.with_environment(wall)
    sim = hp.Simulator(robot, method="RODAS4P2", engine="compiled", dt=DT, n_envs=2)
    sim.reset()
    ev = sim.step(np.zeros((2, robot.m)))
    pin.framesForwardKinematics(paper.model, data, sim.q[0])
    inside = -normal @ (data.oMf[paper.end_effector_id].translation - (p + offset * normal)) > 0
    assert bool(inside) == touching
    assert ev.contact.tolist() == [touching, touching]


def test_a_sampled_controller_steps_as_its_run(paper):
    """A controller sampled at 1 kHz: its sample instants start every step of dt = 1 ms, as in the run."""
    final = paper.q_nominal + np.array([0.02, 0.0])
    robot = paper.with_controller(hp.control.position(hp.targets.step(final, t0=0.0), kp=[40.0, 25.0], rate=1000.0))
    n = 200
    traj = hp.simulate(robot, robot.rest_state(), n * DT, method="RK4", dt=1e-4, engine="compiled")
    sim = hp.Simulator(robot, method="RK4", engine="compiled", dt=DT, substeps=10)
    sim.reset()
    for _ in range(n):
        sim.step(final)
    np.testing.assert_allclose(sim.x, traj.states[-1], rtol=1e-12, atol=1e-9)
    with pytest.raises(OptionError, match="sample periods"):
        hp.Simulator(robot, method="RK4", engine="compiled", dt=1.5e-3, substeps=10).reset()


@pytest.mark.parametrize("threads", [1, 2])
def test_a_command_that_is_not_finite_runs_nothing(paper, threads):
    """The common path (a float array of the full width) is checked by the loop before it runs anything: the
    refusal names the command, and no environment, clock or step size has moved."""
    sim = hp.Simulator(paper, method="RK45", engine="compiled", dt=DT, n_envs=3, threads=threads)
    sim.reset()
    sim.step(np.full((3, paper.m), 1e-4))
    x, t = sim.x, sim.t
    for bad in (np.nan, np.inf):
        u = np.full((3, paper.m), 1e-4)
        u[2, 1] = bad
        with pytest.raises(OptionError, match="finite"):
            sim.step(u)
        np.testing.assert_array_equal(sim.x, x)
        assert sim.t == t
    with pytest.raises(OptionError, match="finite"):
        hp.Simulator(paper, method="RK4", engine="compiled", dt=DT).step(np.array([0.0, np.nan]))
    ev = sim.step(np.full((3, paper.m), 1e-4))   # a good command goes on from where it was
    assert not ev.failed.any() and sim.t == 2 * DT
    # the loop keeps its own clock: a refused command did not advance it, and a reset sets it back
    assert [(b.options.t0, b.options.t1) for b in sim.stepper._blocks] == [(DT, 2 * DT)] * len(sim.stepper._blocks)
    sim.reset()
    sim.step(np.full((3, paper.m), 1e-4))
    assert [(b.options.t0, b.options.t1) for b in sim.stepper._blocks] == [(0.0, DT)] * len(sim.stepper._blocks)
    assert sim.t == DT


@pytest.mark.parametrize("substeps", [1, 3])
def test_a_fixed_step_period_evaluates_the_rhs_four_times_per_substep(paper, substeps):
    """RK4 over a control period needs f at its start and three stages per substep; the derivative at the
    period's end (read only by output samples and a next step within the same call) is not evaluated, and
    the states still equal those of one run, bit for bit."""
    from hydropin.engines.abi import STATS_COLUMNS

    us = _commands(50, paper.m, seed=4)
    traj = _run(paper, us, "RK4", dt=DT / substeps, t_eval=np.arange(51) * DT)
    sim = hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, substeps=substeps)
    sim.reset()
    counts = []
    for k in range(50):
        sim.step(us[k])
        counts.append(int(sim.stepper._stats[0, STATS_COLUMNS.index("rhs_count")]))
        np.testing.assert_array_equal(sim.x, traj.states[k + 1])
    assert counts == [4 * substeps] * 50


@pytest.mark.parametrize("threads", [1, 2])
def test_an_explicit_method_crawling_on_an_end_stop_is_announced_once(paper, threads):
    """The valves wide open drive a piston onto its end stop: RK45 then needs thousands of steps per period (the
    stop's spring is stiff). The step finishes, and says so once, naming method='auto'; ROS23 does not crawl."""
    import warnings

    from hydropin.errors import HydropinWarning

    u = np.full((2, paper.m), 1.0)
    sim = hp.Simulator(paper, engine="compiled", dt=DT, n_envs=2, threads=threads)
    assert sim.method == "RK45"
    sim.reset()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        taken = 0
        while taken < 400 and not caught:
            ev = sim.step(u)
            taken += 1
        assert not ev.failed.any()
        said = [w for w in caught if issubclass(w.category, HydropinWarning)]
        assert len(said) == 1 and "method='auto'" in str(said[0].message) and "RK45 steps" in str(said[0].message)
        assert ev.end_stop.any()
        steps = int(str(said[0].message).split(" took ")[1].split()[0])
        assert steps > 1000
        for _ in range(5):   # still crawling, not said again
            sim.step(u)
        assert len(caught) == 1
    implicit = hp.Simulator(paper, engine="compiled", dt=DT, method="ROS23")
    implicit.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error", HydropinWarning)
        for _ in range(taken + 20):
            implicit.step(u[0])
    assert implicit.events.end_stop.any()


def test_the_overpressure_flag_is_find_problems_test_of_the_step_end(paper):
    """RK4 at 1 ms with the valves wide open is too long a step for the chambers' stiffness: pressures swing far
    outside [tank, supply]. The flag is exactly 'some chamber above 1.5 x the supply pressure' at each step's end."""
    sim = hp.Simulator(paper, method="RK4", engine="compiled", dt=DT, n_envs=2)
    sim.reset()
    u = np.array([[1.0, 1.0], [0.0, 0.0]])    # the second environment stays at rest
    seen = 0
    for _ in range(40):
        ev = sim.step(u)
        if ev.failed.any():
            break
        top = np.maximum(sim.p_cap, sim.p_head).max(axis=1)
        np.testing.assert_array_equal(ev.overpressure, top > 1.5 * paper.fluid.supply_pressure)
        seen += int(ev.overpressure[0])
        assert not ev.overpressure[1]
    assert seen > 0


def _rk4_warnings(robot, **kw):
    import warnings

    sim = hp.Simulator(robot, method="RK4", engine="compiled", **kw)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sim.reset()    # the first use builds the stepping loop, and checks its step
    return sim, [str(w.message) for w in caught if "RK4 with a step" in str(w.message)]


def test_an_rk4_step_beyond_its_stability_is_announced_with_the_substeps_that_hold(paper):
    # paper_2dof's fastest mode at rest is about 1.7e3 rad/s: RK4's region ends near h|λ| = 2.8
    sim, said = _rk4_warnings(paper, dt=2e-3)
    assert len(said) == 1 and "substeps=2" in said[0] and "paper_2dof" in said[0], said
    # the warning is right: from rest, the 2 ms step blows up and two 1 ms sub-steps do not
    for _ in range(100):
        events = sim.step(np.zeros(paper.m))
    assert events.failed.all()
    held, said = _rk4_warnings(paper, dt=2e-3, substeps=2)
    assert not said
    for _ in range(100):
        events = held.step(np.zeros(paper.m))
    assert not events.failed.any() and np.all(np.isfinite(held.x))
    assert not _rk4_warnings(paper, dt=1e-3)[1]
