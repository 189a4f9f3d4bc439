"""The gymnasium environments' machinery: a :class:`Task` (what an environment is), one environment
(:class:`HydraulicEnv`) and many in one C call (:class:`HydraulicVectorEnv`).

A task is written once for ``n`` rows (environments): its robot and integrator options, its observation
and action boxes, its start states, its observation, reward and extra termination, all vectorised numpy
over rows. The single environment is the task with one row on a ``hp.Simulator(n_envs=1)``; the vector
environment is the same task with ``num_envs`` rows on one ``hp.Simulator(n_envs=num_envs)``, whose
``step`` advances every environment in one C call (no Python per environment).

Every quantity is SI: valve commands [m], angles [rad], pressures [Pa], forces [N] (docs/stepping.md).
"""

from __future__ import annotations

import inspect
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hydropin.engines.abi import Status
from hydropin.errors import OptionError

__all__ = ["Task", "HydraulicEnv", "HydraulicVectorEnv", "rows", "EVENT_FLAGS"]

_OK, _STROKE = int(Status.OK), int(Status.STROKE)
#: The step's event flags (``sim.events``) that end an episode (terminated), in the order info reports them.
EVENT_FLAGS = ("failed", "stroke", "end_stop")


def rows(value, n: int) -> np.ndarray:
    """``value`` as an (n, k) array: the Simulator gives (k,) for one environment and (n, k) for many."""
    return np.reshape(np.asarray(value, dtype=float), (n, -1))


class Task:
    """What an environment is, for ``n`` rows at once (subclasses fill it in).

    Attributes
    ----------
    robot : Robot
        The simulated robot (its loads, spool limits and fluid set by the task).
    dt : float [s]
        The control period: one ``step`` holds the command this long.
    episode_seconds : float [s]
        Episode length; ``max_episode_steps = round(episode_seconds / dt)``.
    sim_options : dict
        Integrator options of the ``hp.Simulator`` (``method``, ``substeps``, ``rtol``, ...).
    obs_names : list of str
        One name per observation entry (with its unit).
    obs_low, obs_high : (k,) arrays
        The observation box. An environment whose observation leaves it is terminated
        (``info["out_of_bounds"]``) and its last observation is clipped into the box.
    """

    dt = 1e-3
    episode_seconds = 2.0
    sim_options: dict = {}

    def __init__(self, n: int) -> None:
        self.n = int(n)

    # ------------------------------------------------------------------ subclasses implement
    def start_states(self, rng: np.random.Generator, which: np.ndarray) -> np.ndarray:
        """Start states (len(which), nx) of the rows ``which`` (indices), drawing the rows' episode numbers."""
        raise NotImplementedError

    def observe(self, sim) -> np.ndarray:
        """The raw observation (n, k) of every row from the Simulator's read-only views."""
        raise NotImplementedError

    def reward(self, sim, u: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The reward (n,) of the step just taken with the commands ``u`` (n, m) [m]."""
        raise NotImplementedError

    def violated(self, sim, obs: np.ndarray) -> np.ndarray:
        """(n,) bool: a task limit is broken (terminates the episode). Default: none."""
        return np.zeros(self.n, dtype=bool)

    def task_info(self, sim, obs: np.ndarray) -> dict:
        """Extra per-row info arrays (n,) (e.g. the contact force)."""
        return {}

    def piston_positions(self, sim, obs: np.ndarray) -> np.ndarray:
        """Piston positions from mid-stroke (n, m) [m] (default: the Simulator's view)."""
        return rows(sim.positions, self.n)

    # ------------------------------------------------------------------ shared
    @property
    def half_stroke(self) -> np.ndarray:
        """(m,) half strokes [m]: a piston beyond is on an end stop."""
        return 0.5 * np.asarray(self.robot.params.stroke, dtype=float)

    @property
    def max_episode_steps(self) -> int:
        return int(round(self.episode_seconds / self.dt))

    def observation_box(self) -> spaces.Box:
        return spaces.Box(self.obs_low.astype(np.float32), self.obs_high.astype(np.float32), dtype=np.float32)

    def action_box(self, spool_limit: np.ndarray) -> spaces.Box:
        """The valves' commands [m] within ± the spools' limits (beyond them the physics clips)."""
        u = np.asarray(spool_limit, dtype=float)
        if not np.all(np.isfinite(u)):
            raise OptionError(f"{type(self).__name__}: the robot's spool limits {u} must be finite to bound the "
                              "action space; fix: robot.replace_cylinder(i, spool_limit=...) [m].")
        return spaces.Box(-u.astype(np.float32), u.astype(np.float32), dtype=np.float32)

    def outcome(self, sim, u: np.ndarray):
        """(obs (n, k) float32 in the box, reward (n,), terminated (n,), info) after a step."""
        raw = self.observe(sim)
        with np.errstate(invalid="ignore"):
            out = ~np.all((raw >= self.obs_low) & (raw <= self.obs_high), axis=1)
        reward = self.reward(sim, u, raw)
        ev = sim.events
        status = np.reshape(ev.status, (self.n,))
        flags = {"failed": status != _OK, "stroke": status == _STROKE}
        # a piston on an end stop (|x| > L/2), as StepEvents.end_stop, from the positions alone (the events'
        # own flag also looks for contacts, one forward kinematics per environment)
        with np.errstate(invalid="ignore"):
            flags["end_stop"] = np.any(np.abs(self.piston_positions(sim, raw)) > self.half_stroke, axis=1)
        broken = self.violated(sim, raw)
        terminated = out | broken | np.logical_or.reduce(list(flags.values()))
        # a failed step leaves a state that may not be finite: the observation stays in the box, the flag says why
        finite = np.isfinite(raw).all()
        obs = np.clip(raw if finite else np.nan_to_num(raw, nan=0.0), self.obs_low, self.obs_high).astype(np.float32)
        if not finite:
            reward = np.where(np.isfinite(reward), reward, -1e3 * self.dt)
        info = {**flags, "out_of_bounds": out, "task_limit": broken, **self.task_info(sim, raw)}
        return obs, reward, terminated, info

    def first_observation(self, sim) -> np.ndarray:
        return np.clip(self.observe(sim), self.obs_low, self.obs_high).astype(np.float32)


def make_simulator(task: Task, n_envs: int, threads: int = 1):
    """The ``hp.Simulator`` of a task's robot for ``n_envs`` environments, at the task's control period."""
    import hydropin as hp

    # the observations read q, v and the chamber pressures straight from the pressure representation's states
    return hp.Simulator(task.robot, dt=task.dt, n_envs=n_envs, threads=threads, representation="pressure",
                        **task.sim_options)


def make_task(env, n: int, render_mode: str | None, task_options: dict) -> Task:
    """The task of ``env`` for ``n`` rows, after the gymnasium keywords are checked: a ``render_mode`` (the
    environments draw nothing while they step) or an option the task does not take is refused by name."""
    name = type(env).__name__
    if render_mode is not None:
        raise OptionError(f"{name}: render_mode={render_mode!r}: hydropin's environments draw nothing while they "
                          "step (metadata['render_modes'] is empty); leave render_mode out, and replay an episode's "
                          "states with hp.viz.record(robot, traj, 'episode.html') (docs/stepping.md).")
    takes = [p for p in inspect.signature(env.task_class.__init__).parameters if p not in ("self", "n")]
    unknown = sorted(set(task_options) - set(takes))
    if unknown:
        raise OptionError(f"{name}: unknown option(s) {unknown}; it takes {takes}, max_episode_steps and threads.")
    return env.task_class(n, **task_options)


def check_action(action, shape: tuple, name: str) -> np.ndarray:
    dtype = np.asarray(action).dtype
    if dtype.kind not in "fiu":
        raise OptionError(f"{name}.step: the action must be real numbers (valve commands [m]), got an array of "
                          f"{dtype} (booleans, complex numbers and objects are refused).")
    u = np.asarray(action, dtype=float)
    if u.shape != shape:
        raise OptionError(f"{name}.step: the action must be valve commands of shape {shape} [m], got shape {u.shape}; "
                          "fix: pass env.action_space.sample()-shaped arrays.")
    return u


class HydraulicEnv(gymnasium.Env):
    """One environment of a :class:`Task` on ``hp.Simulator(n_envs=1)``.

    ``reset(seed=, options=)`` draws the episode (start state and the task's numbers) from ``np_random``;
    ``step(action)`` holds the valve commands ``action`` (m,) [m] for ``dt`` in one C call and returns
    ``(obs, reward, terminated, truncated, info)``. Truncation at ``max_episode_steps`` comes from
    gymnasium's ``TimeLimit`` (set at registration), or from ``max_episode_steps=`` given here.
    """

    metadata = {"render_modes": []}
    task_class: type = Task

    def __init__(self, max_episode_steps: int | None = None, threads: int = 1, render_mode: str | None = None,
                 **task_options: Any) -> None:
        self.render_mode = render_mode
        self.task = make_task(self, 1, render_mode, task_options)
        self.sim = make_simulator(self.task, 1, threads)
        self.action_space = self.task.action_box(self.task.robot.params.spool_limit)
        self.observation_space = self.task.observation_box()
        self.max_episode_steps = max_episode_steps
        self._steps = 0
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        x0 = self.task.start_states(self.np_random, np.array([0]))
        self.sim.reset(x0=x0[0])
        self._started = True
        self._steps = 0
        return self.task.first_observation(self.sim)[0], {}

    def step(self, action):
        u = check_action(action, self.action_space.shape, type(self).__name__)
        self.sim.step(u)
        self._steps += 1
        obs, reward, terminated, info = self.task.outcome(self.sim, u[None, :])
        truncated = self.max_episode_steps is not None and self._steps >= self.max_episode_steps
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated and not terminated[0]), \
            {k: v[0].item() for k, v in info.items()}

    @property
    def t(self) -> float:
        """The simulated time of the episode [s]."""
        return float(self.sim.t)

    def close(self) -> None:
        close_simulator(self)
        super().close()


def close_simulator(env) -> None:
    """Close an environment's Simulator (built by its first reset): :meth:`Stepper.close`."""
    if env._started:
        env.sim.stepper.close()


class HydraulicVectorEnv(VectorEnv):
    """``num_envs`` environments of a :class:`Task` on one ``hp.Simulator(n_envs=num_envs)``.

    ``step(actions)`` with actions (num_envs, m) [m] advances every environment in one C call (``threads``
    worker threads inside it). Autoreset is ``AutoresetMode.SAME_STEP``: an environment that terminates or
    truncates is reset within the same ``step``; its last observation and info are in
    ``info["final_obs"]`` / ``info["final_info"]`` (masks ``info["_final_obs"]``), and the returned
    observation is the new episode's first one.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}
    task_class: type = Task

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = None, threads: int = 1,
                 render_mode: str | None = None, **task_options: Any) -> None:
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise OptionError(f"{type(self).__name__}: `num_envs` must be a whole number >= 1, got {num_envs!r}.")
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.task = make_task(self, self.num_envs, render_mode, task_options)
        self.sim = make_simulator(self.task, self.num_envs, threads)
        self.single_action_space = self.task.action_box(self.task.robot.params.spool_limit)
        self.single_observation_space = self.task.observation_box()
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.max_episode_steps = self.task.max_episode_steps if max_episode_steps is None else int(max_episode_steps)
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._all = np.arange(self.num_envs)
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        x0 = self.task.start_states(self.np_random, self._all)
        self.sim.reset(x0=x0)
        self._started = True
        self._steps[:] = 0
        return self.task.first_observation(self.sim), {}

    def step(self, actions):
        u = check_action(actions, self.action_space.shape, type(self).__name__)
        self.sim.step(u)
        self._steps += 1
        obs, reward, terminated, info = self.task.outcome(self.sim, u)
        truncated = (self._steps >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        if done.any():
            which = np.flatnonzero(done)
            final = np.full(self.num_envs, None, dtype=object)
            final[which] = list(obs[which])
            info = {**info, "final_obs": final, "_final_obs": done,
                    "final_info": {k: v for k, v in info.items()}, "_final_info": done}
            x0 = self.task.start_states(self.np_random, which)
            self.sim.reset(x0=x0, envs=which)
            self._steps[which] = 0
            obs[which] = self.task.first_observation(self.sim)[which]
        return obs, reward, terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        close_simulator(self)
