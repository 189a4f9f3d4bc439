"""Issue 24, B.7 / B.10 / E.21 / E.23 / E.24: ``method="auto"`` finishes wherever a fixed setting does and
agrees with it; a valve held open against a stop no longer collapses the step; failures name the state
component; sampled-controller rates and loop gains are checked at the door.

Every run has a ``max_wall_time``: a hang fails the test (SimulationInterrupted) instead of hanging it.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin import errors
from hydropin.engines.abi import Status
from hydropin.engines.base import Stats, failure_message, state_component
from hydropin.physics import hydraulics
from hydropin.physics.cylinders import ROOT_FLOOR, valve_root_width

WALL = 120.0   # [s] per run: far above what each takes, far below a hang


def _quiet(fn, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", errors.HydropinWarning)
        return fn(*a, **kw)


# ------------------------------------------------------------------ B.7: auto finishes where fixed settings do
@pytest.mark.parametrize("name, inputs, duration", [
    ("paper_2dof", hp.inputs.step(0.05), 3.0),             # the case: both pistons rest on a stop
    ("paper_2dof", hp.inputs.step(-0.03, t0=0.01), 2.0),   # the other way, a jump inside the run
    ("arm_1dof", hp.inputs.step(0.05), 1.0),
    ("paper_2dof", hp.inputs.sine(0.02, 5.0), 1.0),        # a wide-open sine slamming both stops
])
def test_auto_finishes_and_agrees_with_a_fixed_setting(name, inputs, duration):
    robot = hp.load_robot(name)
    x0 = robot.rest_state()
    auto = _quiet(hp.simulate, robot, x0, duration=duration, inputs=inputs, method="auto", max_wall_time=WALL)
    fixed = _quiet(hp.simulate, robot, x0, duration=duration, inputs=inputs, method="RK45", rtol=1e-7,
                   max_wall_time=WALL)
    assert auto.stats["requested_method"] == "auto"
    # the auto run's promise: |q error| <= accuracy (1e-6 rad), with margin for the fixed run's own error
    assert np.max(np.abs(auto.q[-1] - fixed.q[-1])) < 2e-5
    assert np.all(np.isfinite(auto.q)) and np.all(np.isfinite(auto.p_cap))


@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_a_valve_held_open_against_the_stops_is_cheap(engine):
    """The rest on the stops with the valve wide open (p_cap -> p_s, p_head -> p_t) took ~1e5 steps per
    simulated second and collapsed ROS23 (an infinite Jacobian at zero pressure drop)."""
    robot = hp.load_robot("paper_2dof")
    # the reference engine's Radau is a Python loop: a shorter rest on the stops (they are reached at ~1.6 s),
    # on soft, lightly damped stops (the default ones, critically damped, stop the pistons within
    # 0.1 ms, and Radau's finite-difference Newton then needs minutes for the impact; this test is about
    # the orifice at zero pressure drop, which both kinds of stop bring about)
    method, duration, rtol = ("ROS23", 3.0, 1e-7) if engine == "compiled" else ("Radau", 1.9, 1e-5)
    if engine == "reference":
        robot = robot.replace_cylinders({i: {"end_stop_damping": 1e4, "end_stop_transition": 1e-4}
                                         for i in range(robot.m)})
    tr = _quiet(hp.simulate, robot, robot.rest_state(), duration=duration, inputs=hp.inputs.step(0.05),
                method=method, rtol=rtol, engine=engine, max_wall_time=WALL)
    # the pistons on their stops rest there: the cap at supply, the head at tank pressure
    fl = robot.fluid
    at = np.abs(tr.x[-1]) >= 0.5 * np.asarray(robot.params.stroke)
    assert at[0] and (engine == "reference" or at.all())
    assert np.all(np.abs(tr.p_cap[-1][at] - fl.supply_pressure) < 1e3)
    assert np.all(np.abs(tr.p_head[-1][at] - fl.tank_pressure) < 1e3)
    assert tr.stats["steps"] < 20_000


@pytest.mark.parametrize("dp", [-5e6, -1e3, -2.0, -0.5, -1e-3, 0.0, 1e-3, 0.25, 0.5, 2.0, 1e3, 7e6])
def test_the_root_floor_changes_the_orifice_only_below_one_pascal(dp):
    """The valve root with the floor against the exact Bernoulli root sign(z)·√|z| computed here."""
    width = valve_root_width(np, 0.0)
    assert width == ROOT_FLOOR == 1.0
    got = float(hydraulics.signed_sqrt(np, np.float64(dp), width))
    exact = np.sign(dp) * np.sqrt(abs(dp))
    if abs(dp) >= ROOT_FLOOR:
        assert got == exact
    else:   # the linear zone: within a quarter of a root-pascal, and Lipschitz
        assert abs(got - exact) <= 0.25 + 1e-15
        h = 1e-6
        slope = (float(hydraulics.signed_sqrt(np, np.float64(dp + h), width))
                 - float(hydraulics.signed_sqrt(np, np.float64(dp - h), width))) / (2 * h)
        assert np.isfinite(slope) and slope == pytest.approx(1.0 / np.sqrt(ROOT_FLOOR))
    # a regularisation above the floor is the user's
    assert valve_root_width(np, 1e4) == 1e4


# ------------------------------------------------------------------ B.7: a wide-open command is warned about
@pytest.mark.parametrize("inputs, warned", [
    (hp.inputs.step(0.05), True), (hp.inputs.sine(0.02, 5.0), True), (hp.inputs.sine(0.009, 5.0, offset=0.002), True),
    (hp.inputs.step(1e-3), False), (hp.inputs.sine(1e-3, 300.0), False),
])
def test_a_spool_command_beyond_any_valve_travel_is_warned_at_the_door(paper, inputs, warned):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        hp.simulate(paper, paper.rest_state(), duration=0.01, inputs=inputs, max_wall_time=WALL)
    spool = [w for w in caught if issubclass(w.category, errors.HydropinWarning) and "spool travel" in str(w.message)]
    assert bool(spool) == warned
    if warned:
        assert "cyl1" in str(spool[0].message)


def test_a_spool_limit_that_clips_the_command_silences_the_warning(paper):
    robot = paper
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, spool_limit=2e-3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        hp.simulate(robot, robot.rest_state(), duration=0.01, inputs=hp.inputs.step(0.05), max_wall_time=WALL)
    assert not [w for w in caught if "spool travel" in str(w.message)]


# ------------------------------------------------------------------ B.10: a failure names the state component
def test_every_state_component_has_a_name(paper):
    names = [state_component(paper, i, "pressure") for i in range(paper.nx)]
    joints = list(paper.model.names)[1:]
    for k, j in enumerate(joints):
        assert f"joint '{j}'" in names[k] and "position" in names[k]
        assert f"joint '{j}'" in names[paper.nq + k] and "velocity" in names[paper.nq + k]
    n = paper.nq + paper.nv
    for i, c in enumerate(paper.cylinder_names):
        assert f"cylinder '{c}'" in names[n + i] and "cap" in names[n + i]
        assert f"cylinder '{c}'" in names[n + paper.m + i] and "head" in names[n + paper.m + i]
    assert len(set(names)) == paper.nx


def test_a_controller_state_is_named(paper):
    robot = paper.with_controller(hp.control.position(hp.targets.constant([0.0, -1.0]), kp=20.0, ki=5.0))
    last = state_component(robot, robot.nx - 1)
    assert "integrator" in last


@pytest.mark.parametrize("status, phrase", [(Status.STEP_UNDERFLOW, "the step collapsed on"),
                                            (Status.NON_FINITE, "first non-finite")])
@pytest.mark.parametrize("component", [0, 3, 4, 7])
def test_a_failure_message_names_the_component(paper, status, phrase, component):
    st = Stats(status=int(status), t_stop=1.5, fail_component=component)
    msg = failure_message(paper, "ROS23", "compiled", st, representation="pressure")
    assert phrase in msg and state_component(paper, component, "pressure") in msg
    # without a component: no clause, the message stands
    bare = failure_message(paper, "ROS23", "compiled", Stats(status=int(status), t_stop=1.5))
    assert phrase not in bare


def test_the_loop_reports_a_component_column():
    from hydropin.engines.abi import STATS_COLUMNS

    assert STATS_COLUMNS[-2:] == ("fail_component", "causes")   # the loop's validity verdict after it
    assert Stats.ROW.index("fail_component") == len(STATS_COLUMNS) - 2 and Stats.ROW[-1] == "t_stop"


# ------------------------------------------------------------------ E.23: non-finite linearisation
@pytest.mark.parametrize("engine", ["compiled", "reference"])
def test_auto_on_a_non_finite_linearisation_names_it(paper, engine):
    x = np.array(paper.rest_state().vector(paper, "pressure"), dtype=float)
    x[paper.nq:paper.nq + paper.nv] = 1e200        # the derivative overflows
    with pytest.raises(errors.SimulationError) as info:
        _quiet(hp.simulate, paper, x, duration=0.1, inputs=hp.inputs.step(1e-3), method="auto", engine=engine,
               max_wall_time=WALL)
    msg = str(info.value)
    assert "method='auto' chose" in msg and "not finite" in msg and "joint" in msg


def test_choose_method_on_a_non_finite_state_picks_ros23(paper):
    from hydropin.simulation.auto import choose_method
    from hydropin.simulation.preparation import make_representation, packed_params

    rep = make_representation(paper, "pressure")
    x = np.array(paper.rest_state().vector(paper, "pressure"), dtype=float)
    x[paper.nq] = 1e200
    choice = choose_method(paper, rep, x, packed_params(paper, None), hp.inputs.step(1e-3), 0.1, 1e-6,
                           engine="reference")
    assert choice.method == "ROS23" and 0 < choice.rtol < 1e-3 and "not finite" in choice.reason


# ------------------------------------------------------------------ E.21: sampled-controller rates
@pytest.mark.parametrize("rate", [1e20, 1e8, 1e-308, 1e-4, 0.0, -5.0, float("inf"), float("nan"), True])
def test_implausible_sample_rates_are_refused(rate):
    with pytest.raises(errors.ModelError, match="`rate` must be a positive sample rate"):
        hp.control.position(hp.targets.constant(0.0), kp=20.0, rate=rate)


@pytest.mark.parametrize("rate", [1e-3, 1.0, 1e3, 1e7])
def test_plausible_sample_rates_are_taken(rate):
    assert hp.control.position(hp.targets.constant(0.0), kp=20.0, rate=rate).rate == rate


@pytest.mark.parametrize("method, engine", [("RK45", "compiled"), ("ROS23", "compiled"), ("RK45", "reference")])
def test_sample_instants_count_against_the_step_budget(arm, method, engine):
    ctrl = hp.control.position(hp.targets.constant(0.2), kp=20.0, rate=1e6)
    robot = arm.with_controller(ctrl)
    with pytest.raises(errors.OptionError, match="sample instants"):
        hp.simulate(robot, robot.rest_state(), duration=10.0, method=method, engine=engine, max_steps=100_000,
                    max_wall_time=WALL)


def test_the_reference_sampled_loop_honours_max_wall_time(arm):
    ctrl = hp.control.position(hp.targets.constant(0.2), kp=20.0, rate=1e5)
    robot = arm.with_controller(ctrl)
    import time

    start = time.monotonic()
    with pytest.raises(errors.SimulationInterrupted):
        _quiet(hp.simulate, robot, robot.rest_state(), duration=5.0, method="RK45", engine="reference",
               max_wall_time=1.0)
    assert time.monotonic() - start < 20.0


# ------------------------------------------------------------------ E.24: gains
@pytest.mark.parametrize("maker, gains, culprit", [
    (hp.control.position, dict(kp=1e12), "kp"), (hp.control.position, dict(kp=20.0, kd=1e300), "kd"),
    (hp.control.position, dict(kp=20.0, ki=1e15), "ki"), (hp.control.position, dict(kp=20.0, feedforward=1e9),
                                                          "feedforward"),
    (hp.control.force, dict(kp=1e3), "kp"), (hp.control.force, dict(kp=1e-5, ki=1e9), "ki"),
    (hp.control.force, dict(kp=1e-5, velocity_gain=1e9), "velocity_gain"),
])
def test_implausible_gains_are_refused_when_bound(paper, maker, gains, culprit):
    ctrl = maker(hp.targets.constant([0.0, 0.0]), space="cylinder", **gains)
    with pytest.raises(errors.ModelError, match=f"`{culprit}` = .* beyond any plausible gain"):
        paper.with_controller(ctrl)


def test_tuned_gains_are_taken(paper):
    kp = hp.control.position_gains(paper, 1e-3)       # a fast, tuned loop
    paper.with_controller(hp.control.position(hp.targets.constant([0.0, -1.0]), kp=kp, kd=0.1 * kp))
    kf = 1.0 / (1e-3 * hp.control.force_gain(paper))
    paper.with_controller(hp.control.force(hp.targets.constant([0.0, 0.0]), kp=kf, ki=10 * kf))


# ------------------------------------------------------------------ E.24: stiffness estimated at the door
def _with(robot, **fields):
    for i in range(robot.m):
        robot = robot.replace_cylinder(i, **fields)
    return robot


@pytest.mark.parametrize("fields, culprit", [
    (dict(spool_time_constant=1e-12), "spool[cyl1]"),
    (dict(coulomb_friction=1e7, static_friction=1e7), "velocity of joint"),
])
def test_an_explicit_run_too_stiff_for_its_budget_is_refused_at_the_door(paper, fields, culprit):
    """Values inside the documented ranges that make RK45 (the default) need more than max_steps: refused at
    once, naming the stiff state, with the spectral radius checked against an independent estimate."""
    import time

    robot = _with(paper, **fields)
    start = time.monotonic()
    with pytest.raises(errors.OptionError, match="method='auto'") as info:
        hp.simulate(robot, robot.rest_state(), duration=1.0, inputs=hp.inputs.sine(1e-3, 10.0), max_wall_time=WALL)
    assert time.monotonic() - start < 30.0
    msg = str(info.value)
    assert culprit in msg and "max_steps" in msg
    if "spool_time_constant" in fields:   # the first-order spool's own rate, 1/τ
        rho = float(msg.split("|λ| = ")[1].split(" rad/s")[0])
        assert rho == pytest.approx(1.0 / fields["spool_time_constant"], rel=1e-2)


def test_a_stiff_but_affordable_explicit_run_is_warned_about(paper):
    robot = _with(paper, spool_time_constant=1e-7)     # ρ = 1/τ = 1e7 rad/s: ~3e6 RK45 steps per second
    x0, sine = robot.rest_state(), hp.inputs.sine(1e-3, 10.0)
    with pytest.raises(errors.OptionError, match="max_steps = 1000000"):   # beyond a smaller budget: refused
        hp.simulate(robot, x0, duration=1.0, inputs=sine, max_steps=1_000_000, max_wall_time=WALL)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(errors.SimulationInterrupted):      # within it: warned, then run (cut short here)
            hp.simulate(robot, x0, duration=2.0, inputs=sine, max_wall_time=1.0)
    assert [w for w in caught if "stiffer than an explicit method" in str(w.message)]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tr = hp.simulate(robot, x0, duration=2.0, inputs=sine, method="auto", max_wall_time=WALL)
    assert tr.stats["method"] == "RODAS4P2"     # a sine: the fourth-order L-stable Rosenbrock
    assert not [w for w in caught if "stiffer than an explicit method" in str(w.message)]


@pytest.mark.parametrize("fields", [dict(spool_time_constant=1e-12), dict(coulomb_friction=1e7, static_friction=1e7)])
def test_auto_runs_what_the_default_refuses(paper, fields):
    robot = _with(paper, **fields)
    tr = _quiet(hp.simulate, robot, robot.rest_state(), duration=0.2, inputs=hp.inputs.sine(1e-3, 10.0),
                method="auto", max_wall_time=WALL)
    assert tr.stats["method"] == "RODAS4P2" and np.all(np.isfinite(tr.q))
