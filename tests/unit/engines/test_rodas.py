"""The fourth-order Rosenbrock methods of the C loop, RODAS4 and RODAS4P2 (issue 25, item 1).

- The tableaus as written in ``c/hp_driver.c`` (parsed from the source) are of order 4 with a continuous
  extension of order 3 on a smooth non-autonomous problem; RODAS4P2 keeps its order on the
  Prothero-Robinson problem, where RODAS4 loses it.
- In the compiled loop, at fixed steps: order 4 on paper_2dof under a step input for both; under a sine
  (a stiff mode driven by the input) RODAS4P2 stays at order 4 and RODAS4 drops to order 2.
- Adaptive: the issue's target (1 s of the 1 Hz sine, err_q <= 1e-6 rad in <= 40 steps), agreement with
  the reference engine state by state (paper_2dof in every representation, excavator_3dof with leakage,
  spool dynamics and end stops), a slam into the end stops without step-size collapse, the casadi fallback,
  and ``method="auto"`` choosing RODAS4P2 where it is cheaper.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from conftest import REPRESENTATIONS

import hydropin as hp
from hydropin.engines.compiled.codegen import find_compiler
from hydropin.engines.compiled.driver import c_source
from hydropin.simulation.simulate import default_atol, initial_vector, simulate_compiled

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")
RODAS = ("RODAS4", "RODAS4P2")


# ------------------------------------------------------------------------------- 1. the tableaus
def _tableau(name: str) -> dict:
    """The C source's ``{name}_TAB`` initialiser: c (6), d (6), a (6, 5), C (6, 5), H (2, 5)."""
    text = c_source("hp_driver.c")
    body = re.search(rf"{name}_TAB = \{{(.*?)\}};", text, re.S).group(1)
    nums = np.array([float(x) for x in re.findall(r"-?\d+\.?\d*(?:[eE][-+]?\d+)?", body)])
    assert nums.size == 6 + 6 + 30 + 30 + 10
    c, d, a, cc, hd = np.split(nums, [6, 12, 42, 72])
    return {"c": c, "d": d, "a": a.reshape(6, 5), "cc": cc.reshape(6, 5), "h": hd.reshape(2, 5)}


def _rodas_scalar(tab, lam: float, n: int, theta: float | None = None) -> float:
    """y' = lam (y - sin 5t) + 5 cos 5t, y(0) = 1 (exact: sin 5t + e^{lam t}) over [0, 1] in n steps, as
    hp_rodas computes it (W = 1 - h gamma J, J = lam); with theta, the dense output at theta h of the
    first step instead. Returns the error."""
    def f(t, y):
        return lam * (y - np.sin(5 * t)) + 5 * np.cos(5 * t)

    def ft(t):
        return -5 * lam * np.cos(5 * t) - 25 * np.sin(5 * t)

    g, h, t, y = 0.25, 1.0 / n, 0.0, 1.0
    for _ in range(1 if theta is not None else n):
        k = np.zeros(6)
        for s in range(6):
            arg = y + tab["a"][s, :s] @ k[:s]
            rhs = f(t + tab["c"][s] * h, arg) + h * tab["d"][s] * ft(t) + tab["cc"][s, :s] @ k[:s] / h
            k[s] = h * g * rhs / (1.0 - h * g * lam)
        y1 = arg + k[5]
        if theta is not None:
            d2, d3 = tab["h"][0] @ k[:5], tab["h"][1] @ k[:5]
            out = (1 - theta) * y + theta * (y1 + (1 - theta) * (d2 + theta * d3))
            return abs(out - (np.sin(5 * theta * h) + np.exp(lam * theta * h)))
        y, t = y1, t + h
    return abs(y - (np.sin(5.0) + np.exp(lam)))


@pytest.mark.parametrize("name", ["RODAS4", "RODAS4P2"])
def test_the_c_tableaus_are_of_order_four_with_a_third_order_dense_output(name):
    tab = _tableau(name)
    assert np.all(tab["c"][4:] == 1.0) and np.all(tab["d"][4:] == 0.0) and tab["d"][0] == 0.25   # stiffly accurate
    np.testing.assert_array_equal(tab["a"][5, :4], tab["a"][4, :4])
    assert tab["a"][5, 4] == 1.0
    err = np.array([_rodas_scalar(tab, -1.0, n) for n in (20, 40, 80, 160)])
    ratio = err[:-1] / err[1:]
    assert np.all((ratio > 14.5) & (ratio < 20.0)), ratio          # 2^4 = 16
    dense = np.array([_rodas_scalar(tab, -1.0, n, theta=0.4) for n in (10, 20, 40, 80)])
    # local error of the continuous extension: O(h^4) or better for RODAS4P2 (ratio ~32 measured), O(h^3)
    # for RODAS4 on this non-autonomous problem (ratio 8.8-13)
    assert np.all(dense[:-1] / dense[1:] > (14.0 if name == "RODAS4P2" else 7.0))


def test_rodas4p2_keeps_its_order_on_the_prothero_robinson_problem():
    """A stiff mode (lam = -1e4) driven by a smooth forcing: RODAS4P2 converges at order >= 2.8 and is
    10x more accurate than RODAS4, whose error falls at order ~1 (order reduction)."""
    errs = {m: np.array([_rodas_scalar(_tableau(m), -1e4, n) for n in (20, 40, 80)]) for m in RODAS}
    assert np.all(errs["RODAS4P2"][:-1] / errs["RODAS4P2"][1:] > 7.0)
    assert np.all(errs["RODAS4"][:-1] / errs["RODAS4"][1:] < 3.0)
    assert np.all(errs["RODAS4P2"] < 0.1 * errs["RODAS4"])


# -------------------------------------------------------------------------- 2. order in the C loop
def _fixed_step_errors(paper, method, inp, T=0.05, ns=(20, 40, 80, 160)):
    """Max scaled state error at T against a tight RK45 run, at fixed steps T / n (rtol, atol huge: every
    step accepted; first_step = max_step = h)."""
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    scale = default_atol(paper, "pressure", 1.0)
    te = np.array([0.0, T])
    ref = simulate_compiled(paper, y0, duration=T, inputs=inp, method="RK45", rtol=1e-13, t_eval=te).states[-1]
    out = []
    for n in ns:
        tr = simulate_compiled(paper, y0, duration=T, inputs=inp, method=method, rtol=1e9, atol=1e9,
                               first_step=T / n, max_step=T / n, t_eval=te)
        assert tr.stats["steps"] == n
        out.append(np.max(np.abs(tr.states[-1] - ref) / scale))
    return np.array(out)


@needs_cc
@pytest.mark.parametrize("method", RODAS)
def test_order_four_in_the_c_loop_under_a_step_input(paper, method):
    err = _fixed_step_errors(paper, method, hp.inputs.step(5e-3, 0.0))
    ratio = err[:-1] / err[1:]
    assert np.all((ratio > 13.0) & (ratio < 24.0)), ratio


@needs_cc
def test_under_a_sine_rodas4p2_keeps_order_four_and_rodas4_drops_to_two(paper):
    inp = hp.inputs.sine(5e-3, 20.0)
    p2 = _fixed_step_errors(paper, "RODAS4P2", inp)
    assert np.all(p2[:-1] / p2[1:] > 13.0), p2
    r4 = _fixed_step_errors(paper, "RODAS4", inp, ns=(40, 80, 160))
    assert np.all(r4[:-1] / r4[1:] < 5.0), r4
    assert p2[-1] < 0.1 * r4[-1]


# ------------------------------------------------------------------------------- 3. adaptive runs
@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_the_slow_sine_target_in_at_most_40_steps(paper, rep):
    """1 s of the 1 Hz sine at err_q <= 1e-6 rad: RODAS4P2 in <= 40 steps (ROS23 needs 69 at rtol 1e-5),
    with its dense output at 1001 samples."""
    T, te = 1.0, np.linspace(0.0, 1.0, 1001)
    inp = hp.inputs.sine(1e-3, 1.0)
    tight = hp.simulate(paper, paper.rest_state(), T, inp, engine="compiled", method="RK45", rtol=1e-12, t_eval=te)
    y0 = initial_vector(paper, paper.rest_state(), rep)
    tr = simulate_compiled(paper, y0, duration=T, inputs=inp, representation=rep, method="RODAS4P2", rtol=1e-4,
                           t_eval=te)
    ros = simulate_compiled(paper, y0, duration=T, inputs=inp, representation=rep, method="ROS23", rtol=1e-5,
                            t_eval=te)
    assert np.max(np.abs(tr.q - tight.q)) <= 1e-6 and np.max(np.abs(ros.q - tight.q)) <= 1e-6
    assert tr.stats["steps"] <= 40 and tr.stats["steps"] < ros.stats["steps"] / 2
    assert tr.stats["jacobian_count"] == tr.stats["steps"]


def _state_by_state(a, b, robot, rep: str, tol: float) -> None:
    """q, v [rad, rad/s] within tol; every other component within tol of its scale (pressures: Pa)."""
    scale = default_atol(robot, rep, 1.0)
    err = np.max(np.abs(a.states - b.states), axis=0) / np.maximum(scale, np.abs(b.states).max(axis=0) * 1e-3)
    assert np.all(err <= tol), (np.argmax(err), err.max())


@needs_cc
@pytest.mark.parametrize("rep", REPRESENTATIONS)
def test_agrees_with_the_reference_engine_on_paper_2dof(paper, rep):
    te = np.linspace(0.0, 0.2, 21)
    inp = hp.inputs.sine(2e-3, 3.0)
    ref = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="reference", method="DOP853", rtol=1e-11,
                      representation=rep, t_eval=te)
    for method in RODAS:
        tr = hp.simulate(paper, paper.rest_state(), 0.2, inp, engine="compiled", method=method, rtol=1e-9,
                         representation=rep, t_eval=te)
        assert tr.stats["method"] == method and tr.stats["representation"] == rep
        _state_by_state(tr, ref, paper, rep, 1e-6)


@needs_cc
def test_agrees_with_the_reference_engine_on_excavator_with_circuit_effects():
    """excavator_3dof with internal and external leakage, first-order spool dynamics and its end stops."""
    robot = hp.load_robot("excavator_3dof")
    for name in robot.cylinder_names:
        robot = robot.replace_cylinder(name, internal_leakage=2e-13, external_leakage=1e-13, spool_time_constant=5e-3)
    te = np.linspace(0.0, 0.3, 31)
    inp = hp.inputs.sine(2e-4, 2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)
        ref = hp.simulate(robot, robot.rest_state(), 0.3, inp, engine="reference", method="Radau", rtol=1e-10,
                          t_eval=te)
        tr = hp.simulate(robot, robot.rest_state(), 0.3, inp, engine="compiled", method="RODAS4P2", rtol=1e-8,
                         t_eval=te)
    assert tr.states.shape[1] == ref.states.shape[1] > 12                                  # the spool states are there
    assert np.ptp(tr.q, axis=0).max() > 1e-4                     # it moved
    _state_by_state(tr, ref, robot, "pressure", 1e-5)


@needs_cc
@pytest.mark.slow
def test_hyq_floating_on_the_ground_agrees_with_a_tight_ros23_run():
    """hyq_floating on its four penalty contacts under joint position control, dropped from 1 mm with the knee
    pressures 10 % off the balance: RODAS4P2 at rtol 1e-6 agrees with ROS23 at rtol 1e-8 (which agrees with
    the reference engine's Radau at rtol 1e-8 to 3e-8 rad, measured) in half the ROS23 steps at rtol 1e-6."""
    from hydropin.apps.quadruped import hyq, leg_controller

    stance = hyq()
    s = stance.state
    pc = s.p_cap.copy()
    pc[[i for i, n in enumerate(stance.robot.cylinder_names) if "kfe" in n]] *= 1.1
    q = s.q.copy()
    q[2] += 0.001
    start = stance.robot.state(q, s.v, pc, s.p_head)
    kw = dict(controller=leg_controller(stance), engine="compiled", t_eval=np.linspace(0, 0.5, 51), warn=False)
    tight = hp.simulate(stance.robot, start, 0.5, method="ROS23", rtol=1e-8, **kw)
    tr = hp.simulate(stance.robot, start, 0.5, method="RODAS4P2", rtol=1e-6, **kw)
    ros = hp.simulate(stance.robot, start, 0.5, method="ROS23", rtol=1e-6, **kw)
    assert np.ptp(tr.q[:, 2]) > 1e-4                                   # it landed
    assert np.max(np.abs(tr.q - tight.q)) < 1e-6
    assert tr.stats["steps"] < ros.stats["steps"]


@needs_cc
@pytest.mark.parametrize("method", RODAS)
def test_a_slam_into_the_end_stops_does_not_collapse_the_step(method):
    """A valve held wide open drives both pistons into their end stops (~1.6 s) and holds them there (the
    cap at supply, the head at tank pressure): no step-size collapse, a few thousand steps."""
    robot = hp.load_robot("paper_2dof")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)       # a valve command beyond the spool travel
        tr = hp.simulate(robot, robot.rest_state(), 3.0, hp.inputs.step(0.05), engine="compiled", method=method,
                         rtol=1e-7, warn=False)
    at = np.abs(tr.x[-1]) >= 0.5 * np.asarray(robot.params.stroke)
    assert at.all()
    fl = robot.fluid
    assert np.all(np.abs(tr.p_cap[-1] - fl.supply_pressure) < 1e3)
    assert np.all(np.abs(tr.p_head[-1] - fl.tank_pressure) < 1e3)
    assert tr.stats["steps"] < 20_000 and tr.stats["rejected_steps"] < tr.stats["steps"]


@needs_cc
def test_a_sine_through_the_end_stops_agrees_with_ros23():
    """A large slow sine swings the pistons into their stops and out again: RODAS4P2 at a moderate tolerance
    agrees with a tight ROS23 run and takes fewer steps than ROS23 at the same tolerance."""
    robot = hp.load_robot("paper_2dof")
    T = 5.0
    te = np.linspace(0.0, T, 251)
    inp = hp.inputs.sine(0.1, 0.2)
    kw = dict(engine="compiled", t_eval=te, warn=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", hp.HydropinWarning)       # a valve command beyond the spool travel
        tight = hp.simulate(robot, robot.rest_state(), T, inp, method="ROS23", rtol=1e-9, **kw)
        tr = hp.simulate(robot, robot.rest_state(), T, inp, method="RODAS4P2", rtol=1e-6, **kw)
        ros = hp.simulate(robot, robot.rest_state(), T, inp, method="ROS23", rtol=1e-6, **kw)
    half = 0.5 * np.asarray(robot.params.stroke)
    assert np.all(np.abs(tight.x).max(axis=0) >= half) and np.all(np.abs(tight.x[-1]) < half)   # in and out
    assert np.max(np.abs(tr.q - tight.q)) < 1e-4
    assert tr.stats["steps"] < ros.stats["steps"]


def test_the_fallback_runs_rodas_as_cvodes_bdf(paper):
    te = np.linspace(0, 0.5, 6)
    inp = hp.inputs.sine(1e-3, 1.0)
    tight = hp.simulate(paper, paper.rest_state(), 0.5, inp, method="DOP853", rtol=1e-11, t_eval=te)
    y0 = initial_vector(paper, paper.rest_state(), "pressure")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        tr = simulate_compiled(paper, y0, duration=0.5, inputs=inp, method="RODAS4P2", rtol=1e-8, t_eval=te,
                               compiler="none")
    assert tr.stats["kernel"] == "casadi-fallback"
    assert np.max(np.abs(tr.q - tight.q)) <= 1e-6


# ------------------------------------------------------------------------------------- 4. auto
@needs_cc
def test_auto_picks_rodas4p2_on_the_slow_sine_and_keeps_ros23_for_a_step(paper):
    te = np.linspace(0.0, 1.0, 1001)
    inp = hp.inputs.sine(1e-3, 1.0)
    tight = hp.simulate(paper, paper.rest_state(), 1.0, inp, engine="compiled", method="RK45", rtol=1e-12, t_eval=te)
    tr = hp.simulate(paper, paper.rest_state(), 1.0, inp, engine="compiled", method="auto", accuracy=1e-6, t_eval=te)
    ros = hp.simulate(paper, paper.rest_state(), 1.0, inp, engine="compiled", method="ROS23",
                      rtol=tr.stats["auto_rtol"], t_eval=te)
    assert tr.stats["method"] == "RODAS4P2" and "RODAS4P2" in tr.stats["auto_reason"]
    assert np.max(np.abs(tr.q - tight.q)) <= 1e-6
    assert tr.stats["steps"] <= 40 and tr.stats["rhs_count"] < ros.stats["rhs_count"]
    step = hp.simulate(paper, paper.rest_state(), 0.5, hp.inputs.step(2e-4, 0.1), engine="compiled",
                       method="auto", accuracy=1e-6)
    assert step.stats["method"] == "ROS23"
    ref = hp.simulate(paper, paper.rest_state(), 0.3, inp, engine="reference", method="auto", accuracy=1e-6)
    assert ref.stats["method"] == "Radau" and ref.stats["auto_method"] == "RODAS4P2"
