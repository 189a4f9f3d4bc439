"""Validity warnings (:mod:`hydropin.results.validity`, :func:`hydropin.model.validation.warn_suspicious`) and the
rest state's pressure check.

Each cause is provoked physically where the model can reach it (an arm swung against closed
valves cavitates one chamber and over-pressures the other; a heavy end load needs more than the
supply), else by moving a real run's samples (a posture path through a dead point, past the joint
limits, a piston on its end stop: the engines stop a run whose piston leaves its stroke).
"""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

import hydropin as hp
from hydropin.physics.kinematics import cylinder_kinematics
from hydropin.results.validity import CAUSES, check_trajectory
from hydropin.simulation.batch import simulate_batch


def recorded(fn, *args, **kw):
    """(result, the HydropinWarnings fn issued), every warning recorded (no once-per-location filter)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kw)
    return out, [w for w in caught if issubclass(w.category, hp.HydropinWarning)]


def texts(caught) -> list[str]:
    return [str(w.message) for w in caught]


@pytest.fixture(scope="module")
def swung(paper):
    """Joint 1 of paper_2dof swung at 2 rad/s against closed valves (0.05 s, reference engine).

    The oil brakes the arm: cyl1's cap chamber expands below the vapour pressure within 0.5 ms
    and its head chamber is compressed above 1.5 x supply at about 1 ms.
    """
    rest = paper.rest_state()
    start = paper.state(rest.q, [2.0, 0.0], rest.p_cap, rest.p_head)
    return start, recorded(hp.simulate, paper, start, 0.05)


@pytest.fixture(scope="module")
def normal(paper):
    """The paper's Table III run (u = 1 mm sin 2πt), shortened to 0.5 s: inside the model's range."""
    return hp.simulate(paper, paper.rest_state(), 0.5, inputs=hp.inputs.sine(0.001, 1.0), warn=False)


def test_public_names():
    assert issubclass(hp.HydropinWarning, UserWarning) and "HydropinWarning" in hp.__all__
    assert not issubclass(hp.HydropinWarning, hp.HydropinError)


def test_a_normal_run_warns_nothing(paper):
    traj, caught = recorded(hp.simulate, paper, paper.rest_state(), 0.5, inputs=hp.inputs.sine(0.001, 1.0))
    assert len(traj) > 10 and caught == []


def test_a_normal_batch_warns_nothing(paper):
    designs = [{}, {"cyl1": {"cap_area": 1.1 * paper.cylinders[0].cap_area}}]
    res, caught = recorded(simulate_batch, paper, designs, duration=0.2, inputs=hp.inputs.sine(0.001, 1.0))
    assert res.ok.all() and caught == []


@pytest.mark.parametrize("robot_name", ["arm_1dof", "paper_2dof", "excavator_3dof"])
def test_bundled_robots_load_without_warnings(robot_name):
    _, caught = recorded(hp.load_robot, robot_name)
    assert caught == []


# --------------------------------------------------------------------------- pressures
def test_cavitation_and_overpressure_warn_once_each(swung, paper):
    _, (traj, caught) = swung
    msgs = texts(caught)
    assert len(msgs) == 2, msgs
    cav, over = msgs
    # The times the warnings name are the first samples beyond the thresholds.
    k_cav = int(np.argmax((traj.p_cap < -1e5).any(axis=1) | (traj.p_head < -1e5).any(axis=1)))
    k_over = int(np.argmax((np.maximum(traj.p_cap, traj.p_head) > 1.5 * 7e6).any(axis=1)))
    assert 0 < traj.t[k_cav] < traj.t[k_over] < 0.01
    assert "cylinder 'cyl1'" in cav and "`p_cap`" in cav and "vapour pressure" in cav
    assert f"t = {traj.t[k_cav]:.6g} s" in cav and f"{traj.p_cap[k_cav, 0]:.4g} Pa" in cav
    assert "cylinder 'cyl1'" in over and "`p_head`" in over and "1.5 x the supply pressure (1.05e+07 Pa)" in over
    assert f"t = {traj.t[k_over]:.6g} s" in over
    # The warning points at the caller's line, not into hydropin.
    assert all(w.filename.endswith("test_validity.py") for w in caught)


def test_vapour_and_relief_pressure_of_the_fluid_are_used(swung, paper):
    _, (traj, _) = swung
    pmin = min(traj.p_cap.min(), traj.p_head.min())
    # a relief valve far above: no overpressure; the cavitation model's vapour pressure decides cavitation
    limits = paper.with_fluid(pump_flow=1e-3, relief_pressure=1e8, vapour_pressure=-1.01e5, cavitation_width=1.0)
    msgs = check_trajectory(limits, traj, warn=False)
    assert not [m for m in msgs if "above" in m]
    assert any("has reached the vapour pressure" in m for m in msgs) == bool(pmin < -1.01e5 + 3.0)
    assert len(check_trajectory(paper, traj, warn=False)) == 2      # the defaults: -1e5 Pa, 1.5 x supply
    relief = paper.with_fluid(pump_flow=1e-3, relief_pressure=7e6)  # 1.5 x relief = 1.5 x supply
    assert len(check_trajectory(relief, traj, warn=False)) == 2


def test_supply_pressure_series_sets_the_overpressure_threshold(swung, paper):
    _, (traj, _) = swung
    peak = max(traj.p_cap.max(), traj.p_head.max())
    varied = dataclasses.replace(traj)
    varied.p_supply = np.full(len(traj), peak / 1.5 * 1.01)   # the supply's maximum decides
    assert [m for m in check_trajectory(paper, varied, warn=False) if "above" in m] == []


def test_compiled_engine_warns_the_same(swung, paper):
    # The compiled run hands its own moment arms (derived quantities) to the check.
    start, (_, ref) = swung
    traj, caught = recorded(hp.simulate, paper, start, 0.05, engine="compiled")
    culprit = lambda msg: msg.split(" = ")[0]     # noqa: E731  "robot '…': cylinder 'cyl1': `p_cap`"
    assert len(caught) == 2 and [culprit(m) for m in texts(caught)] == [culprit(m) for m in texts(ref)]


def test_engine_moment_arms_equal_the_vectorised_kinematics(paper, excavator):
    from hydropin.engines.compiled.derived import derived_arrays
    from hydropin.results.validity import batch_kinematics

    for robot in (paper, excavator):
        u = hp.inputs.sine(0.002, 3.0)
        traj = hp.simulate(robot, robot.rest_state(), 0.2, u, engine="compiled", t_eval=np.linspace(0, 0.2, 21))
        G = derived_arrays(robot, "pressure", traj.t, traj.states, u)["G"]
        np.testing.assert_allclose(G, batch_kinematics(robot).cylinders(traj.q, robot.params)[1], atol=1e-14)


def test_warn_false_and_raw_runs(swung, paper):
    start, _ = swung
    _, caught = recorded(hp.simulate, paper, start, 0.05, warn=False)
    assert caught == []
    (t, X, _), caught = recorded(hp.simulate, paper, start, 0.05, raw=True)
    assert len(caught) == 2 and "cylinder 'cyl1'" in texts(caught)[0]


def test_batch_warns_once_per_cause_naming_designs(paper, swung):
    start, _ = swung
    rest = paper.rest_state()
    x0 = [rest, start, start]   # design 0 at rest, designs 1 and 2 swung
    res, caught = recorded(simulate_batch, paper, [{}, {}, {}], x0, duration=0.05)
    msgs = texts(caught)
    assert res.ok.all() and len(msgs) == 2, msgs
    for msg in msgs:
        assert msg.startswith("batch of 3 designs (3 finished): 2 of them show") and "first design 1" in msg
        assert "cylinder 'cyl1'" in msg and re.search(r"t = [0-9.e-]+ s", msg)
    _, caught = recorded(simulate_batch, paper, [{}, {}, {}], x0, duration=0.05, warn=False)
    assert caught == []


def test_failed_designs_are_not_checked(paper, swung):
    start, _ = swung
    # Design 1 cannot start (mid_length moved so far that the piston is off its stroke): status -8.
    res, caught = recorded(simulate_batch, paper, [{}, {"cyl1": {"mid_length": 0.5}}], [start, start],
                           duration=0.05, on_failure="nan")
    assert list(res.status) == [0, -8]
    assert len(caught) == 2 and all("(1 finished): 1 of them" in m and "first design 0" in m for m in texts(caught))


# --------------------------------------------------------------------------- kinematics
def _with_q(traj, q):
    out = dataclasses.replace(traj)
    out.q = q
    return out


def test_dead_point_warns_at_the_first_sign_change(paper, normal):
    # Swing joint 1 through a full turn: cyl1's moment arm about it (G = ab sin θ / l) passes zero
    # where its pins line up with the joint. The reference times come from Pinocchio.
    n = len(normal)
    q = np.column_stack([np.linspace(-3.0, 3.0, n), np.full(n, normal.q[0, 1])])
    data = paper.data()
    G = np.array([cylinder_kinematics(paper, qk, data=data).G for qk in q])
    sign = np.sign(G[:, 0, 0])
    k = int(np.argmax(sign != sign[0]))
    assert k > 0
    msgs = check_trajectory(paper, _with_q(normal, q), warn=False)
    dead = [m for m in msgs if "dead point" in m]
    assert len(dead) == 1, msgs
    assert "cylinder 'cyl1'" in dead[0] and f"t = {normal.t[k]:.6g} s" in dead[0] and "joint 'joint1'" in dead[0]
    assert f"{G[k - 1, 0, 0]:+.4g} -> {G[k, 0, 0]:+.4g} m/rad" in dead[0]


def test_joint_limits_warn_and_unlimited_joints_do_not(paper, normal):
    q = normal.q.copy()
    k = len(q) // 3
    q[k:, 1] = np.pi + 0.1      # past joint2's URDF upper limit (π)
    msgs = [m for m in check_trajectory(paper, _with_q(normal, q), warn=False) if "URDF limits" in m]
    assert len(msgs) == 1 and "joint 'joint2'" in msgs[0] and f"t = {normal.t[k]:.6g} s" in msgs[0]
    # A model whose limits are both 0 (a URDF without <limit>) has no limits to leave.
    model = paper.model.copy()
    model.lowerPositionLimit = np.zeros(2)
    model.upperPositionLimit = np.zeros(2)
    free = dataclasses.replace(paper, model=model)
    assert [m for m in check_trajectory(free, _with_q(normal, q), warn=False) if "URDF limits" in m] == []


def test_end_stop_warns_once(paper, normal):
    x = normal.x.copy()
    k = len(x) // 2
    x[k:, 1] = 0.5 * paper.params.stroke[1] + 1e-4     # on the stop (end stops allow slightly past L/2)
    moved = dataclasses.replace(normal)
    moved.x = x
    msgs = check_trajectory(paper, moved, warn=False)
    assert len(msgs) == 1 and "cylinder 'cyl2'" in msgs[0] and "end stop" in msgs[0]
    assert f"t = {normal.t[k]:.6g} s" in msgs[0] and f"x = {x[k, 1]:+.4g} m" in msgs[0]


def test_a_robot_without_cylinders_is_checked_for_its_joints_only(paper):
    bare = dataclasses.replace(paper, cylinders=(), joint_damping=np.zeros(2))
    # Joint2 turning at 2 rad/s from 3.1 rad passes its upper limit (π) after about 20 ms.
    traj, caught = recorded(hp.simulate, bare, np.array([0.0, 3.1, 0.0, 2.0]), 0.1, None)
    assert traj.q[:, 1].max() > np.pi
    assert [("URDF limits" in m, "joint 'joint2'" in m) for m in texts(caught)] == [(True, True)], texts(caught)


def test_causes_are_the_documented_ones():
    assert CAUSES == ("cavitation", "overpressure", "supply_sag", "end_stop", "dead_point", "joint_limit")


# --------------------------------------------------------------------------- at load
def test_supply_pressure_in_the_wrong_unit_warns(paper):
    for ps, word in ((7000.0, "below"), (2e8, "above")):       # 7000: kPa; 2e8: beyond any hydraulic supply
        robot, caught = recorded(paper.with_fluid, supply_pressure=ps)
        assert robot.fluid.supply_pressure == ps
        assert len(caught) == 1 and f"`supply_pressure` = {ps:.4g} Pa is {word}" in texts(caught)[0]
        assert "bar" in texts(caught)[0] and caught[0].filename.endswith("test_validity.py")
    # In bar outright: below the hard limit, an error (unchanged) naming the unit.
    with pytest.raises(hp.HydropinError, match=r"`supply_pressure` = 70 Pa .*unit"):
        paper.with_fluid(supply_pressure=70)


def test_cylinder_shorter_than_its_stroke_warns(paper):
    robot, caught = recorded(paper.replace_cylinder, "cyl2", mid_length=0.2, stroke=0.25)
    assert len(caught) == 1
    assert "cylinder 'cyl2'" in texts(caught)[0] and "shorter than the stroke L = 0.25 m" in texts(caught)[0]
    _, caught = recorded(dataclasses.replace, paper)
    assert caught == []


# --------------------------------------------------------------------------- rest state
def test_rest_state_refuses_a_load_the_cylinders_cannot_hold(paper):
    # 1 kN down at the end effector needs about 6.5 kN from cyl1: p_head ≈ -1.3 MPa at 7 MPa supply.
    with pytest.raises(hp.errors.StateError,
                       match=r"cylinder 'cyl1' cannot hold .* `p_head` = -1\.\d+e\+06 Pa, outside \[tank, supply\] "
                             r"= \[0, 7e\+06\] Pa\. Raise the supply pressure"):
        paper.rest_state(external_force=[0.0, 0.0, -1000.0])
    # strict=False returns the pressures anyway (documented), and more supply holds the load.
    loose = paper.rest_state(external_force=[0.0, 0.0, -1000.0], strict=False)
    assert loose.p_head[0] < 0
    strong = paper.with_fluid(supply_pressure=2.1e7).rest_state(external_force=[0.0, 0.0, -1000.0])
    assert all(np.all((p >= 0) & (p <= 2.1e7)) for p in (strong.p_cap, strong.p_head))
    # The unloaded rest state is inside [tank, supply] for every bundled robot (checked by loading it).
    assert np.all((paper.rest_state().p_cap > 0) & (paper.rest_state().p_cap < 7e6))
