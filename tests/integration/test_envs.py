"""gymnasium environments (issue 26 item 5): hydropin.envs on the step-by-step Simulator.

- Every registered environment passes ``gymnasium.utils.env_checker.check_env``.
- The vector form (``make_vec(..., vectorization_mode="vector_entry_point")``) is one Simulator call per step,
  and its environments follow ``hp.simulate`` of the same piecewise-constant commands from the same start.
- Autoreset (same step), truncation by episode length, termination by an end stop and by a force limit.
- The dig task's wall force is the contact law at the teeth, checked against Pinocchio's forward kinematics.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

gymnasium = pytest.importorskip("gymnasium")

import hydropin as hp  # noqa: E402
import hydropin.envs as henvs  # noqa: E402
from hydropin.errors import OptionError  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(henvs.ENV_IDS))
def test_check_env_passes_on_every_registered_env(env_id):
    from gymnasium.utils.env_checker import check_env

    assert env_id in gymnasium.registry
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    low, high = env.action_space.low, env.action_space.high
    # the valves' spool limits [m]
    np.testing.assert_allclose(high, env.unwrapped.task.robot.params.spool_limit, rtol=1e-6)
    np.testing.assert_array_equal(low, -high)
    env.close()


def test_every_hydropin_env_is_registered():
    ours = {k for k in gymnasium.registry if k.startswith("hydropin/")}
    assert ours == set(henvs.ENV_IDS) >= {"hydropin/PaperArmReach-v0", "hydropin/ExcavatorDig-v0",
                                          "hydropin/HyQStand-v0"}


def test_the_vector_env_follows_simulate_of_the_same_commands():
    n, steps = 3, 40
    venv = gymnasium.make_vec("hydropin/PaperArmReach-v0", num_envs=n, vectorization_mode="vector_entry_point")
    obs, _ = venv.reset(seed=7)
    inner = venv.unwrapped
    robot, dt = inner.task.robot, inner.task.dt
    x0 = np.array(inner.sim.state, dtype=float).reshape(n, -1)
    rng = np.random.default_rng(0)
    us = rng.uniform(-1.0, 1.0, (steps, n, robot.m)) * inner.single_action_space.high
    q = np.empty((steps, n, robot.nq))
    for k in range(steps):
        obs, reward, terminated, truncated, _ = venv.step(us[k].astype(np.float32))
        assert not terminated.any() and not truncated.any()
        q[k] = obs[:, :robot.nq]
    ts = dt * np.arange(steps)
    for i in range(n):
        ref = hp.simulate(robot, x0[i], dt * steps, hp.inputs.piecewise_constant(ts, us[:, i].astype(np.float32)),
                          method="RK4", dt=dt, engine="compiled", t_eval=dt * np.arange(1, steps + 1))
        # float32 observations: ~1e-7 relative
        np.testing.assert_allclose(q[:, i], ref.q, atol=1e-6)
    assert np.ptp(q[-1, :, 0]) > 1e-4   # the environments really differ


def test_a_vector_step_is_one_simulator_call():
    venv = henvs.PaperArmReachVectorEnv(num_envs=64)
    venv.reset(seed=0)
    calls = []
    step = venv.sim.step
    venv.sim.step = lambda u: (calls.append(np.shape(u)), step(u))[1]
    observe = venv.task.observe
    seen = []
    venv.task.observe = lambda sim: (seen.append(1), observe(sim))[1]
    for _ in range(5):
        venv.step(venv.action_space.sample())
    assert calls == [(64, 2)] * 5
    assert len(seen) == 5


def test_autoreset_in_the_same_step_after_truncation():
    venv = gymnasium.make_vec("hydropin/PaperArmReach-v0", num_envs=4, vectorization_mode="vector_entry_point",
                              max_episode_steps=3)
    obs0, _ = venv.reset(seed=1)
    action = np.tile(venv.unwrapped.single_action_space.high, (4, 1))
    for _ in range(3):
        obs, reward, terminated, truncated, info = venv.step(action)
    assert truncated.all() and not terminated.any()
    assert info["_final_obs"].all()
    moved = np.stack(info["final_obs"])
    assert np.all(np.abs(moved[:, :2] - obs0[:, :2]) > 1e-6)   # the final observations moved ...
    x_rest = venv.unwrapped.task.x_rest
    # ... and the new episodes start at rest
    np.testing.assert_allclose(obs[:, :2], np.tile(x_rest[:2], (4, 1)), atol=1e-6)
    _, _, _, truncated, _ = venv.step(action)
    assert not truncated.any()


def test_an_end_stop_terminates_the_episode():
    env = gymnasium.make("hydropin/ExcavatorDig-v0")
    env.reset(seed=0)
    u_max = env.action_space.high
    action = np.array([-u_max[0], 0.0, 0.0], dtype=np.float32)    # the boom retracts all the way
    stroke = float(env.unwrapped.task.robot.params.stroke[0])
    for _ in range(env.spec.max_episode_steps):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert terminated, "not terminated within the episode"
    assert info["end_stop"] or info["stroke"]
    x_boom = np.atleast_1d(env.unwrapped.sim.positions)[0]
    assert x_boom < -0.45 * stroke     # the piston is at its retracted end (x from mid-stroke [m])


def test_the_force_limit_terminates_the_dig():
    env = henvs.ExcavatorDigEnv(target_force=100.0, force_limit=500.0)
    env.reset(seed=0)
    u_max = env.action_space.high
    action = np.array([0.0, -u_max[1], u_max[2]], dtype=np.float32)    # stick and bucket push the teeth forward
    for _ in range(3000):
        obs, reward, terminated, truncated, info = env.step(action)
        if terminated:
            break
    assert terminated and info["task_limit"], info
    assert info["normal_force"] > 500.0
    assert reward == pytest.approx(-abs(info["normal_force"] - 100.0) / 100.0, rel=1e-9)


def test_the_wall_force_is_the_contact_law_at_the_teeth():
    task = henvs.DigTask(5)
    robot, wall = task.robot, task.wall
    rng = np.random.default_rng(2)
    data = robot.model.createData()
    fid = robot.end_effector_id
    pin.computeJointJacobians(robot.model, data, robot.q_nominal)
    J = pin.computeFrameJacobian(robot.model, data, robot.q_nominal, fid, pin.LOCAL_WORLD_ALIGNED)[[0, 2]]
    forward = np.linalg.pinv(J) @ np.array([0.1, 0.0])       # the teeth 10 cm forward (to first order): into the wall
    q = robot.q_nominal + rng.uniform(0.6, 0.9, (5, 1)) * forward + rng.normal(0.0, 0.002, (5, 3))
    v = rng.normal(0.0, 0.2, (5, 3))
    delta, fn = henvs.tasks.tip_contact(task.kinematics, wall, q, v)
    for i in range(5):
        pin.framesForwardKinematics(robot.model, data, q[i])
        r = data.oMf[fid].translation
        r = r.copy()
        h = 1e-6
        ends = []
        for sign in (1.0, -1.0):
            pin.framesForwardKinematics(robot.model, data, q[i] + sign * h * v[i])
            ends.append(data.oMf[fid].translation.copy())
        rd = (ends[0] - ends[1]) / (2 * h)
        d = -wall.normal @ (r - wall.origin)
        dd = -wall.normal @ rd
        want = max(wall.stiffness * d + wall.damping * dd * min(d / wall.transition, 1.0), 0.0) if d > 0 else 0.0
        assert delta[i] == pytest.approx(d, abs=1e-12)
        assert fn[i] == pytest.approx(want, rel=1e-5, abs=1e-3)
    assert (delta > 0).sum() >= 2 and (fn > 0).sum() >= 2   # the check saw the wall push


def test_a_wrong_action_shape_says_what_is_expected():
    env = henvs.PaperArmReachEnv()
    env.reset(seed=0)
    with pytest.raises(OptionError, match=r"shape \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(OptionError, match="num_envs"):
        henvs.PaperArmReachVectorEnv(num_envs=0)


def test_gymnasium_keywords_and_actions_are_checked_by_name():
    """render_mode (nothing is drawn while stepping), an option the task does not take, and actions that are not
    real numbers are refused with a message naming them; render_mode=None is accepted."""
    import gymnasium

    env = gymnasium.make("hydropin/PaperArmReach-v0", render_mode=None)
    env.reset(seed=0)
    for bad in ([True, False], np.array([1e-3 + 1e-3j, 0.0]), ["a", "b"]):
        with pytest.raises(OptionError, match="real numbers"):
            env.step(bad)
    env.close()
    with pytest.raises(OptionError, match="render_mode='human'.*draw nothing"):
        gymnasium.make("hydropin/PaperArmReach-v0", render_mode="human")
    with pytest.raises(OptionError, match=r"unknown option\(s\) \['spool_limt'\]; it takes \['spool_limit'"):
        gymnasium.make("hydropin/PaperArmReach-v0", spool_limt=0.1)
    with pytest.raises(OptionError, match="render_mode"):
        henvs.PaperArmReachVectorEnv(num_envs=2, render_mode="rgb_array")


@pytest.mark.parametrize("task_class", [henvs.ReachTask, henvs.DigTask])
def test_the_planar_piston_positions_are_the_simulators(task_class):
    task = task_class(4)
    sim = hp.Simulator(task.robot, dt=1e-3, n_envs=4, method="RK4", substeps=4)
    sim.reset()
    rng = np.random.default_rng(1)
    for _ in range(30):
        sim.step(rng.uniform(-1.0, 1.0, (4, task.robot.m)) * task.robot.params.spool_limit)
    obs = task.observe(sim)
    np.testing.assert_allclose(task.piston_positions(sim, obs), sim.positions, atol=1e-12)
    assert np.ptp(sim.positions, axis=0).max() > 1e-5


def test_two_threads_step_the_same_environments():
    runs = []
    for threads in (1, 2):
        venv = henvs.ExcavatorDigVectorEnv(num_envs=6, threads=threads)
        obs, _ = venv.reset(seed=4)
        rng = np.random.default_rng(5)
        for _ in range(20):
            obs, reward, *_ = venv.step((rng.uniform(-1, 1, (6, 3)) * venv.single_action_space.high).astype(np.float32))
        runs.append((obs, reward))
        venv.close()   # a threaded Simulator closes too (it raised AttributeError once its pool moved into C)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_without_gymnasium_the_import_says_how_to_get_it():
    import subprocess
    import sys

    code = ("import sys\nsys.modules['gymnasium'] = None\ntry:\n    import hydropin.envs\nexcept ImportError as e:\n"
            "    print(e)\n")
    import os
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert 'pip install "hydropin[rl]"' in res.stdout, res.stdout + res.stderr


def test_the_reach_reward_is_the_documented_one():
    venv = henvs.PaperArmReachVectorEnv(num_envs=5)
    venv.reset(seed=11)
    rng = np.random.default_rng(3)
    u_max = venv.task.robot.params.spool_limit
    for _ in range(30):
        u = rng.uniform(-1.0, 1.0, (5, 2)) * u_max
        obs, reward, *_ = venv.step(u.astype(np.float32))
    u = np.asarray(u.astype(np.float32), dtype=float)
    q = np.asarray(venv.sim.q)
    target = obs[:, 8:10].astype(float)                # q* as observed (float32)
    want = -np.sum((q - target) ** 2, axis=1) / 0.05 ** 2 - 0.01 * np.sum((u / u_max) ** 2, axis=1)
    np.testing.assert_allclose(reward, want, rtol=1e-5)
    assert np.all(np.abs(target - venv.task.q_rest) <= 0.1 + 1e-6) and np.ptp(target[:, 0]) > 0.01


def test_the_hyq_push_is_a_horizontal_base_velocity():
    venv = henvs.HyQStandVectorEnv(num_envs=8, push=0.4)
    venv.reset(seed=2)
    v = np.asarray(venv.sim.v)
    speed = np.hypot(v[:, 0], v[:, 1])
    assert np.all((speed >= 0.2 - 1e-12) & (speed <= 0.4 + 1e-12)), speed
    np.testing.assert_array_equal(v[:, 2:], 0.0)
    obs, reward, terminated, truncated, info = venv.step(np.zeros((8, 8), dtype=np.float32))
    assert not terminated.any()
    assert np.all(np.abs(info["base_height"] - venv.task.q_stance[2]) < 0.01)
