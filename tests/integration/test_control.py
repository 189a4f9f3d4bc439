"""Controllers in both engines (issue 12, item 1) against a controller and RHS written here.

- The PID laws (position in joint and cylinder space, force, with saturation and back-calculation
  anti-windup) are written again below from docs/control.md and put on the independent RHS of
  tests/test_rhs_independent.py (own kinematics, dynamics, valve and chamber equations); both
  engines' RHS must agree at random states, and whole runs must agree to 1e-9 rad.
- A 0.2 rad joint step settles within the documented tolerance; a force loop tracks a force step.
- A sampled controller holds its command: checked against a zero-order hold computed by hand from
  the trajectory's own states at the sample instants.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_rhs_independent import PS, own_rhs, planar_setup

import hydropin as hp
from hydropin.engines.compiled.engine import get_kernel
from hydropin.engines.reference import ReferenceRHS
from hydropin.physics.schema import pack_params

KV = 1.63e-7 * np.sqrt(PS / 2) / 7.0e-4       # valve flow gain over the cap area [(m/s)/m]: a feed-forward choice
#: The exact extending valve gain of paper_2dof's cylinders (A+ = 7e-4, A− = 5.4e-4 m², p_t = 0) from flow
#: continuity, docs/control.md §6: k √((A+ p_s − A− p_t)/(A+³ + A−³)).
KV_EXTEND = 1.63e-7 * np.sqrt(7.0e-4 * PS / (7.0e-4 ** 3 + 5.4e-4 ** 3))


def own_position_law(q, v, l_minus_mid, xdot, G, I, r, rd, g, space, lim):
    """u and İ of the position PID, from docs/control.md (numbers only)."""
    if space == "joint":
        y, yd = q, v
    else:
        y, yd = l_minus_mid, xdot
    e = r - y
    w = g["kp"] * e + I + g["kd"] * (rd - yd) + g["kff"] * rd
    u_raw = G @ w if space == "joint" else w
    u = np.clip(u_raw, -lim, lim)
    kaw = np.where(g["ki"] > 0, g["ki"] / np.where(g["kp"] > 0, g["kp"], 1.0), 0.0)
    du = u - u_raw
    back = (G.T @ du) / np.sum(G * G, axis=0) if space == "joint" else du
    return u, g["ki"] * e + kaw * back


def own_controlled_rhs(hyd, kin, dyn, x, r, rd, g, space, lim, nq, m, damping):
    """ẋ of [q, v, p+, p−, I] under the position PID (pressure form)."""
    q, v = x[:nq], x[nq:2 * nq]
    I = x[2 * nq + 2 * m:]
    l, G, _ = kin(q)
    u, dI = own_position_law(q, v, l - hyd.lmid, G @ v, G, I, r, rd, g, space, lim)
    base = own_rhs(hyd, kin, dyn, x[:2 * nq + 2 * m], u, np.zeros(3), nq, m, damping=damping)
    return np.concatenate([base, dI])


GAINS = {"kp": np.array([40.0, 25.0]), "ki": np.array([8.0, 0.0]), "kd": np.array([0.05, 0.02]),
         "kff": np.array([0.1, 0.0])}


def _controller(space, targets, rate=None, limit=None):
    return hp.control.position(targets, kp=GAINS["kp"], ki=GAINS["ki"], kd=GAINS["kd"], feedforward=GAINS["kff"],
                               space=space, limit=limit, rate=rate)


@pytest.mark.parametrize("space", ["joint", "cylinder"])
@pytest.mark.parametrize("limit", [None, 2e-4])
def test_position_controller_rhs_equals_independent(space, limit, rng):
    kin, dyn, hyd, qnom, m = planar_setup("paper_2dof")
    robot = hp.load_robot("paper_2dof").with_controller(_controller(space, hp.targets.constant([0.0, 0.0]),
                                                                    limit=limit))
    P = pack_params(robot)
    kernel = get_kernel(robot, "pressure").impl
    lim = np.inf if limit is None else limit
    checked = 0
    while checked < 8:
        q = qnom + rng.uniform(-0.2, 0.2, 2)
        if np.any(np.abs(kin(q)[0] - hyd.lmid) >= 0.4 * 0.075):
            continue
        x = np.concatenate([q, rng.uniform(-0.5, 0.5, 2), rng.uniform(0.1, 0.9, 4) * PS, rng.uniform(-1e-3, 1e-3, 2)])
        r, rd = qnom + rng.uniform(-0.3, 0.3, 2), rng.uniform(-1, 1, 2)
        if space == "cylinder":
            r, rd = rng.uniform(-0.02, 0.02, 2), rng.uniform(-0.1, 0.1, 2)
        want = own_controlled_rhs(hyd, kin, dyn, x, r, rd, GAINS, space, lim, 2, m, robot.joint_damping)
        u_vec = np.concatenate([r, rd])
        ref = ReferenceRHS(robot, "pressure", hp.inputs.step(u_vec), params=P)
        got_ref = ref(1.0, x)
        got_c = kernel.eval_rhs(x, u_vec, P)
        for got, what in ((got_ref, "reference"), (got_c, "compiled")):
            for sl in (slice(0, 2), slice(2, 4), slice(4, 8), slice(8, 10)):
                scale = np.abs(want[sl]).max() + 1e-300
                np.testing.assert_allclose(got[sl], want[sl], rtol=1e-9, atol=1e-10 * scale, err_msg=f"{what} {sl}")
        checked += 1


def test_position_run_equals_independent_in_both_engines():
    """A whole controlled run (min-jerk move of joint 1, joint 2 held): both engines and the own RHS agree
    to 1e-9 rad at every output."""
    kin, dyn, hyd, qnom, m = planar_setup("paper_2dof")
    robot = hp.load_robot("paper_2dof")
    target = hp.targets.minimum_jerk(qnom + np.array([0.15, 0.0]), duration=0.3, t0=0.05)
    ctrl = _controller("joint", target)
    x0 = robot.rest_state()
    te = np.linspace(0.0, 0.6, 61)
    T, r1, t0 = 0.3, qnom + np.array([0.15, 0.0]), 0.05

    def targets(t):
        tau = np.clip((t - t0) / T, 0.0, 1.0)
        s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
        ds = 30 * tau ** 2 * (1 - tau) ** 2 / T
        return qnom + (r1 - qnom) * s, (r1 - qnom) * ds

    y0 = np.concatenate([x0.q, x0.v, x0.p_cap, x0.p_head, np.zeros(2)])
    sol = solve_ivp(lambda t, x: own_controlled_rhs(hyd, kin, dyn, x, *targets(t), GAINS, "joint", np.inf, 2, m,
                                                    robot.joint_damping),
                    (0, 0.6), y0, method="DOP853", rtol=1e-12, atol=1e-12 * np.r_[1, 1, 1, 1, [PS] * 4, 1e-3, 1e-3],
                    t_eval=te, max_step=0.05 / 8)   # max_step: the target's kink at t0 is seen
    assert sol.success
    runs = {eng: hp.simulate(robot, x0, 0.6, controller=ctrl, engine=eng, method="RK45", rtol=1e-11, t_eval=te,
                             max_step=0.05 / 8) for eng in ("reference", "compiled")}
    for eng, tr in runs.items():
        assert np.max(np.abs(tr.q - sol.y[:2].T)) < 1e-9, eng
        np.testing.assert_allclose(tr.target, np.array([targets(t)[0] for t in te]), atol=1e-15)
    assert np.max(np.abs(runs["reference"].states - runs["compiled"].states)[:, :4]) < 1e-9
    # traj.u is the command applied: the own law at the recorded states
    tr = runs["compiled"]
    for k in (0, 20, 40):
        l, G, _ = kin(tr.q[k])
        u, _ = own_position_law(tr.q[k], tr.v[k], l - hyd.lmid, G @ tr.v[k], G, tr.states[k, 8:], *targets(te[k]),
                                GAINS, "joint", np.inf)
        np.testing.assert_allclose(tr.u[k], u, rtol=1e-8, atol=1e-12)


def test_joint_step_settles():
    """kp = 1/(τ_c K_v) (docs/control.md; in joint space G cancels), τ_c = 40 ms, K_v the exact extending gain
    (the step extends cylinder 1, and "both" takes the larger, extending gain of a single-rod cylinder).

    A small step (0.02 rad, where the valve's flow gain holds) falls to e^-1 within τ_c ± 30 %. The
    0.2 rad step of joint 1 (joint 2 held) is slower at first (the joint damping's torque at the speed
    asked for exceeds the stall force, so the pressures saturate) and settles within 1 % (2 mrad) after
    0.4 s, with no more than 5 % overshoot and joint 2 within 1 mrad."""
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    tau_c = 0.04
    kp = 1.0 / (tau_c * KV_EXTEND)
    np.testing.assert_allclose(hp.control.position_gains(robot, tau_c), kp, rtol=1e-12)
    np.testing.assert_allclose(hp.control.position_gains(robot, tau_c, direction="extend"), kp, rtol=1e-12)
    for eng in ("reference", "compiled"):
        for size, check in ((0.02, "time constant"), (0.2, "settling")):
            final = robot.q_nominal + np.array([size, 0.0])
            ctrl = hp.control.position(hp.targets.step(final, t0=0.02), kp=kp)
            tr = hp.simulate(robot, x0, 0.5, controller=ctrl, engine=eng, method="RK45", rtol=1e-8,
                             t_eval=np.linspace(0, 0.5, 1001))
            e = tr.q - final
            if check == "time constant":
                t63 = tr.t[np.argmax(np.abs(e[:, 0]) < size * np.exp(-1.0))] - 0.02
                assert 0.7 * tau_c < t63 < 1.3 * tau_c, (eng, t63)
            else:
                assert np.max(np.abs(e[tr.t >= 0.4, 0])) < 2e-3, eng
                assert np.max(tr.q[:, 0] - final[0]) < 0.05 * size, eng
                assert np.max(np.abs(e[:, 1])) < 1e-3, eng


def test_force_loop_tracks_a_force_step():
    """A cylinder-force PI loop on arm_1dof, its tip touching a wall above it: with the documented rule
    kp = 1/(τ_c K_f), K_f = k √(p_s/2) β (A+/V+ + A−/V−), ki = kp/T_i, the measured force A+p+ − A−p−
    is within 1 % of a 2 kN step after 0.3 s, in both engines."""
    robot = hp.load_robot("arm_1dof")
    tip = robot.end_effector
    x0 = robot.rest_state()
    wall = hp.environment.wall(tip, normal=(0, 0, -1), origin=_frame_position(robot, tip, robot.q_nominal),
                               stiffness=2e6, damping=5e3)
    p, fl = robot.params, robot.fluid
    Vp, Vm = p.cap_dead_volume + p.cap_area * p.stroke / 2, p.head_dead_volume + p.head_area * p.stroke / 2
    Kf = float((p.flow_coefficient * np.sqrt(fl.supply_pressure / 2) * fl.bulk_modulus
                * (p.cap_area / Vp + p.head_area / Vm))[0])
    kp = 1.0 / (0.01 * Kf)
    f0 = float(p.cap_area[0] * x0.p_cap[0] - p.head_area[0] * x0.p_head[0])
    target = hp.targets.step(f0 + 2000.0, t0=0.05)          # start: the measured force at x0
    ctrl = hp.control.force(target, kp=kp, ki=kp / 0.05, space="cylinder")
    for eng in ("reference", "compiled"):
        tr = hp.simulate(robot, x0, 0.5, controller=ctrl, environment=wall, engine=eng, method="RK45", rtol=1e-8,
                         t_eval=np.linspace(0, 0.5, 101))
        f = p.cap_area * tr.p_cap - p.head_area * tr.p_head
        late = tr.t >= 0.35
        np.testing.assert_allclose(f[late, 0], f0 + 2000.0, rtol=0.01, err_msg=eng)
        np.testing.assert_allclose(tr.target[late, 0], f0 + 2000.0)
        np.testing.assert_allclose(tr.target[tr.t < 0.05, 0], f0)
        assert abs(f[tr.t < 0.05, 0] - f0).max() < 1.0


def _frame_position(robot, frame, q):
    import pinocchio as pin

    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array(data.oMf[robot.model.getFrameId(frame)].translation)


@pytest.mark.parametrize("engine", ["reference", "compiled"])
def test_sampled_controller_is_a_zero_order_hold(engine):
    """rate = 200 Hz: between sample instants the applied command is constant and equals the law evaluated
    by hand at the state of the last instant; the integrator advances by T_s İ (forward Euler)."""
    kin, dyn, hyd, qnom, m = planar_setup("paper_2dof")
    robot = hp.load_robot("paper_2dof")
    rate, Ts = 200.0, 1 / 200.0
    final = qnom + np.array([0.1, 0.0])
    ctrl = _controller("joint", hp.targets.step(final, t0=0.0), rate=rate)
    te = np.arange(0, 41) * (Ts / 4)        # four outputs per sample period, the instants included
    tr = hp.simulate(robot, robot.rest_state(), te[-1], controller=ctrl, engine=engine, method="RK4", dt=Ts / 20,
                     t_eval=te)
    held, integ = tr.states[:, 8:10], tr.states[:, 10:12]
    for k in range(0, 40, 4):                # sample instant k, then three outputs inside the period
        # the law reads the state at the instant with the integrator held during the period before
        I_prev = integ[k - 4] if k else np.zeros(2)
        l, G, _ = kin(tr.q[k])
        u, dI = own_position_law(tr.q[k], tr.v[k], l - hyd.lmid, G @ tr.v[k], G, I_prev, final, np.zeros(2), GAINS,
                                 "joint", np.inf)
        np.testing.assert_allclose(integ[k], I_prev + Ts * dI, rtol=1e-9, atol=1e-15)
        for j in range(k, k + 4):
            np.testing.assert_allclose(held[j], u, rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(tr.u[j], u, rtol=1e-9, atol=1e-15)
    assert np.ptp(tr.u[:, 0]) > 1e-6                    # the command did change between periods


def test_sampled_engines_agree():
    robot = hp.load_robot("paper_2dof")
    ctrl = _controller("joint", hp.targets.step(robot.q_nominal + np.array([0.1, -0.05]), t0=0.01), rate=500.0)
    runs = [hp.simulate(robot, robot.rest_state(), 0.2, controller=ctrl, engine=e, method="RK45", rtol=1e-10)
            for e in ("reference", "compiled")]
    np.testing.assert_array_equal(runs[0].t, runs[1].t)
    assert np.max(np.abs(runs[0].q - runs[1].q)) < 1e-9


def test_controller_errors_name_the_culprit():
    robot = hp.load_robot("paper_2dof")
    with pytest.raises(hp.HydropinError, match="no joint 'elbow'"):
        robot.with_controller(hp.control.position([0.0], kp=1.0, joints=["elbow"]))
    with pytest.raises(hp.HydropinError, match="`kp` must be a number >= 0 or 2"):
        robot.with_controller(hp.control.position([0.0, 0.0], kp=[1.0, 2.0, 3.0]))
    with pytest.raises(hp.HydropinError, match="unknown space"):
        hp.control.position([0.0], kp=1.0, space="task")
    with pytest.raises(hp.HydropinError, match="`rate` must be a positive"):
        hp.control.position([0.0], kp=1.0, rate=-5)
    with pytest.raises(hp.HydropinError, match="targets are the input"):
        hp.simulate(robot, robot.rest_state(), 0.1, hp.inputs.step(1e-4),
                    controller=hp.control.position(hp.targets.step([0.1, 0.0]), kp=10.0))


def test_from_trajectory_follows_a_recording():
    """A recorded run as the target: the target input reproduces the recorded q at its samples, and a
    second loop follows it within 2 mrad."""
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    kp = hp.control.position_gains(robot, 0.04)
    first = hp.simulate(robot, x0, 0.4, controller=hp.control.position(
        hp.targets.minimum_jerk(robot.q_nominal + [0.02, -0.01], 0.2, t0=0.05), kp=kp), engine="compiled",
        method="RK45", rtol=1e-9, t_eval=np.linspace(0, 0.4, 201))
    follow = hp.control.position(hp.targets.from_trajectory(first), kp=kp, feedforward=1.0 / KV)
    second = hp.simulate(robot, x0, 0.4, controller=follow, engine="compiled", method="RK45", rtol=1e-9,
                         t_eval=first.t)
    np.testing.assert_allclose(second.target, first.q, atol=1e-15)
    assert np.max(np.abs(second.q - first.q)) < 2e-3


def test_force_loop_with_outer_position_loop():
    """A force loop with an outer position loop (cylinder space, paper_2dof): both engines agree, and the
    command applied is the law by hand at the recorded states."""
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    f0 = robot.params.cap_area * x0.p_cap - robot.params.head_area * x0.p_head
    kp = 1.0 / (0.01 * hp.control.force_gain(robot))     # the documented rules (docs/control.md)
    ki, kv = kp / 0.05, 1.0 / hp.control.valve_gain(robot)
    kpo, kio, kdo = 2e5, 2e4, 1e4
    outer = hp.control.position(hp.targets.step([0.004, -0.002], t0=0.02), kp=kpo, ki=kio, kd=kdo, space="cylinder")
    ctrl = hp.control.force(hp.targets.constant(f0), kp=kp, ki=ki, velocity_gain=kv, outer=outer)
    te = np.linspace(0, 0.3, 31)
    runs = [hp.simulate(robot, x0, 0.3, controller=ctrl, engine=e, method="RK45", rtol=1e-10, t_eval=te)
            for e in ("reference", "compiled")]
    assert np.max(np.abs(runs[0].q - runs[1].q)) < 1e-9
    tr = runs[1]
    assert np.ptp(tr.x[:, 0]) > 1e-3                       # the outer loop moved the pistons
    ri = np.array([0.004, -0.002])
    for k in (5, 15, 30):
        f = robot.params.cap_area * tr.p_cap[k] - robot.params.head_area * tr.p_head[k]
        I, Io = tr.states[k, 8:10], tr.states[k, 10:12]
        ref = f0 + kpo * (ri - tr.x[k]) + Io + kdo * (0.0 - tr.xdot[k])
        u = kp * (ref - f) + I + kv * tr.xdot[k]
        np.testing.assert_allclose(tr.u[k], u, rtol=1e-8, atol=1e-13)


def test_gains_are_runtime_parameters_and_batches_run_controllers():
    """Two gain sets share one compiled kernel; simulate_batch runs a controlled robot over designs and
    gives each design's single run; a robot under a controller pickles (process pools)."""
    import pickle

    from hydropin.engines.compiled.rhs import topology_key

    robot = hp.load_robot("paper_2dof")
    target = hp.targets.step(robot.q_nominal + [0.02, 0.0], t0=0.01)
    a = robot.with_controller(hp.control.position(target, kp=20.0, ki=1.0))
    b = robot.with_controller(hp.control.position(target, kp=60.0, ki=4.0))
    assert topology_key(a, "pressure", with_external_force=False) == topology_key(b, "pressure",
                                                                                    with_external_force=False)
    assert not np.array_equal(pack_params(a), pack_params(b))
    designs = [{"cyl1": {"cap_area": 7e-4 * s}} for s in (0.9, 1.0, 1.1)]
    res = hp.simulate_batch(a, designs, duration=0.2, method="RK45", rtol=1e-9)
    for k, d in enumerate(designs):
        r = a.replace_cylinder("cyl1", **d["cyl1"])
        one = hp.simulate(r, r.rest_state(), 0.2, engine="compiled", method="RK45", rtol=1e-9, t_eval=res.t)
        np.testing.assert_allclose(res.states[k], one.states, rtol=1e-9, atol=1e-12)
    back = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(pack_params(back), pack_params(a))


def test_auto_method_holds_its_accuracy_under_a_controller():
    """method="auto" reads a controller's targets (step, minimum-jerk, sine) and linearises the closed loop:
    err_q ≤ 1e-6 rad against RK45 at rtol 1e-12, in both engines."""
    robot = hp.load_robot("paper_2dof")
    kp = hp.control.position_gains(robot, 0.04)
    te = np.linspace(0, 0.5, 501)
    for target in (hp.targets.step(robot.q_nominal + [0.02, 0.0], t0=0.05),
                   hp.targets.minimum_jerk(robot.q_nominal + [0.05, -0.02], 0.3, t0=0.05), hp.targets.sine(0.01, 2.0)):
        ctrl = hp.control.position(target, kp=kp, ki=2 * kp, feedforward=1.0 / KV)
        ref = hp.simulate(robot, robot.rest_state(), 0.5, controller=ctrl, engine="compiled", method="RK45", rtol=1e-12,
                          t_eval=te)
        for engine in ("compiled", "reference"):
            tr = hp.simulate(robot, robot.rest_state(), 0.5, controller=ctrl, engine=engine, method="auto", t_eval=te)
            assert tr.stats["requested_method"] == "auto"
            assert np.max(np.abs(tr.q - ref.q)) <= 1e-6, (target.kind, engine)
