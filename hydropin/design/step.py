"""The step response behind e3 and the response objectives: its settings, its start and its runs.

:class:`StepResponse` holds the settings (a valve step of ``amplitude`` from the rest state, for
``duration``, sampled at ``n_samples`` points); :func:`rest_state` is its start, :func:`tip_wall` the wall
of ``StepResponse(wall=True)``. :func:`default_simulator` runs the step responses of a population: one
:func:`hydropin.simulation.simulate` call per design on the reference engine, one
:func:`hydropin.simulation.batch.simulate_batch` call for all on the compiled one, whose raw states come
back as :class:`StepTrajectory` (or, reduced in the loop, as :class:`StepSummary`). A robot with a
controller runs its task instead of the valve step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from hydropin.design.fastkin import endpoint_forces
from hydropin.engines import resolve_engine
from hydropin.errors import DesignError, HydropinError, SimulationError
from hydropin.physics import inputs as hp_inputs
from hydropin.physics.plant import environment
from hydropin.results.derived import trajectory_from_states
from hydropin.results.trajectory import ARRAYS, CIRCUIT_ARRAYS, OPTIONAL_ARRAYS
from hydropin.simulation.batch import simulate_batch
from hydropin.simulation.simulate import simulate

__all__ = ["MAX_STEP_SAMPLES", "STEP_ACCURACY", "STEP_RTOL", "STEP_SCORE_AGREEMENT", "WALL_PROBE", "StepResponse",
           "StepSummary", "StepTrajectory", "compiled_batch", "default_simulator", "rest_state", "tip_wall"]

#: Most output samples of one design's step response (and 100x that many fixed steps).
MAX_STEP_SAMPLES = 1_000_000


#: Target max |q error| [rad] of the step response's default integrator (``method="auto"``). On the paper's
#: designs, excavator_3dof and an example-robot-data Z1, the scores agree with the former default (RK45 at
#: rtol 1e-7) to :data:`STEP_SCORE_AGREEMENT` relative (tests/unit/design/test_step_auto_default.py).
STEP_ACCURACY = 1e-7
#: How closely (relative) the default step response's scores match RK45 at rtol 1e-7.
STEP_SCORE_AGREEMENT = 1e-4
#: The tolerance of a fixed adaptive method when none is given (the former default's).
STEP_RTOL = 1e-7


@dataclass(frozen=True)
class StepResponse:
    """The simulation behind e3 (and user objectives): a valve step from the rest state.

    Parameters
    ----------
    amplitude : float [m]
        Spool step applied on every valve at t = 0 (physics.md §9: +0.001).
    duration : float [s]
    n_samples : int
        Output samples on a uniform grid over [0, duration] (0.5 ms spacing by default).
    method : str or None
        Integrator (any method of :func:`hydropin.simulation.simulate`). Default None: ``"auto"`` (the
        integrator and its tolerance chosen per design for ``accuracy``: ROS23 on stiff arms, where RK45
        crawls), or ``"RK45"`` when ``rtol`` or ``dt`` is given.
    rtol : float or None
        Relative tolerance of a fixed adaptive method (default :data:`STEP_RTOL`, 1e-7); not with "auto".
    accuracy : float [rad] or None
        Target max |q error| of ``method="auto"`` (default :data:`STEP_ACCURACY`, 1e-7 rad: the scores
        agree with RK45 at rtol 1e-7 to :data:`STEP_SCORE_AGREEMENT` relative); only with "auto".
    dt : float or None
        Step of fixed-step methods (RK4/ABM4) [s].
    wall : bool
        Run the step with the tip against a wall (:func:`tip_wall`): e3 then measures the force the
        cylinders build up at a blocked tip, which depends on the attachments, instead of the free
        arm's (mostly gravity's) endpoint force.
    """

    amplitude: float = 1e-3
    duration: float = 0.2
    n_samples: int = 401
    method: str | None = None
    rtol: float | None = None
    dt: float | None = None
    wall: bool = False
    accuracy: float | None = None

    def __post_init__(self) -> None:
        # checked here, kept as given (an int or a numpy number is a number): to_dict writes plain floats
        def real(key, lo, hi, unit):
            val = getattr(self, key)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(val) or not lo < float(val) <= hi:
                raise DesignError(f"[step] `{key}` must be a number in ({lo:g}, {hi:g}] {unit}, got {val!r}.")

        if self.method is None:   # the default: "auto", unless a tolerance or a step says which method is meant
            fixed = self.rtol is not None or self.dt is not None
            object.__setattr__(self, "method", "RK45" if fixed else "auto")
        if not isinstance(self.method, str):
            raise DesignError(f"[step] `method` must be a method name such as \"auto\" or \"RK45\", "
                              f"got {self.method!r}.")
        if self.method == "auto":
            if self.rtol is not None or self.dt is not None:
                raise DesignError("[step] method \"auto\" chooses its own tolerance or step from `accuracy`; drop "
                                  "`rtol` / `dt`, or name a method (method = \"RK45\").")
            if self.accuracy is None:
                object.__setattr__(self, "accuracy", STEP_ACCURACY)
            real("accuracy", 0.0, 1.0, "rad (the target max |q error| of method \"auto\")")
        else:
            if self.accuracy is not None:
                raise DesignError(f"[step] `accuracy` is the target of method \"auto\"; with method {self.method!r} "
                                  "set `rtol` (or `dt`), or use method \"auto\".")
            if self.rtol is None:
                object.__setattr__(self, "rtol", STEP_RTOL)
            real("rtol", 0.0, 0.5, "(relative)")
        amp = self.amplitude
        if isinstance(amp, bool) or not isinstance(amp, (int, float, np.integer, np.floating)) \
                or not np.isfinite(amp) or not abs(float(amp)) <= 1.0:
            raise DesignError(f"[step] `amplitude` must be a spool step with |amplitude| <= 1 m, got {amp!r} "
                              "(the paper's: 1e-3 m).")
        real("duration", 0.0, 1e4, "s")
        n = self.n_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 2 <= n <= MAX_STEP_SAMPLES:
            raise DesignError(f"[step] `n_samples` must be a whole number in [2, {MAX_STEP_SAMPLES}], got {n!r}.")
        if not isinstance(self.wall, bool):
            raise DesignError(f"[step] `wall` must be true or false, got {self.wall!r}.")
        if self.dt is not None:
            real("dt", 0.0, self.duration, "s (at most `duration`)")
            if self.duration / self.dt > MAX_STEP_SAMPLES * 100:
                raise DesignError(f"[step] `dt` = {self.dt:g} s needs {self.duration / self.dt:.3g} steps over "
                                  f"{self.duration:g} s, above {MAX_STEP_SAMPLES * 100:.3g}; use a larger `dt`.")

    def solver(self) -> dict:
        """The integrator keywords of :func:`hydropin.simulation.simulate` / ``simulate_batch``: ``method`` and
        ``accuracy`` for "auto", else ``method``, ``rtol`` and ``dt``."""
        if self.method == "auto":
            return {"method": "auto", "accuracy": float(self.accuracy)}
        return {"method": self.method, "rtol": float(self.rtol), "dt": self.dt}

    def t_eval(self) -> np.ndarray:
        """The output grid (n_samples,) [s], uniform over [0, duration]."""
        return np.linspace(0.0, float(self.duration), int(self.n_samples))

    def to_dict(self) -> dict:
        """Plain data (floats, an int, a str): what a sweep database stores and compares. A fixed method is
        described by its ``rtol`` and ``dt`` (as before ``auto`` was the default), ``auto`` by its ``accuracy``."""
        out = {"amplitude": float(self.amplitude), "duration": float(self.duration), "n_samples": int(self.n_samples),
               "method": self.method}
        if self.method == "auto":
            out["accuracy"] = float(self.accuracy)
        else:
            out.update(rtol=float(self.rtol), dt=None if self.dt is None else float(self.dt))
        return {**out, "wall": True} if self.wall else out   # a free step is described without the key



#: The probe of :func:`tip_wall`: the valve step's first milliseconds give the direction the tip starts in.
WALL_PROBE = 2e-3


def tip_wall(robot, amplitude: float = 1e-3, *, stiffness: float = 1e7, damping: float = 1e4,
             friction: float = 0.8):
    """A wall touching the tip at rest, facing the way the valve step starts to move it.

    The wall passes through the end effector's position in the rest state at q_nominal. Its normal
    is opposite to the tip's displacement over the first :data:`WALL_PROBE` s of the valve step of
    ``amplitude`` [m], less its displacement with the valves closed (a robot with fewer cylinders than
    joints sags from its least-squares rest state; reference engine, rtol 1e-10). Every design of a
    space shares the base robot's kinematics, so one wall serves them all. The contact is a penalty contact
    (:func:`hydropin.environment.wall`) of ``stiffness`` [N/m], ``damping`` [N·s/m] and Coulomb
    ``friction`` [-].

    Returns
    -------
    hydropin.environment.Contact
    """
    if robot.end_effector_id is None:
        raise DesignError(f"tip_wall: robot '{robot.name}' has no end effector (set `end_effector`).")
    if robot.controller is not None:
        raise DesignError(f"tip_wall ([step] wall = true): robot '{robot.name}' runs a controller task, and the wall "
                          "is for the valve step; put a task's wall in the task "
                          "(robot.with_environment(hp.environment.wall(...))).")
    x0 = rest_state(robot)

    def tip_after(u: float) -> np.ndarray:
        # the reference engine defines the wall (one wall for every engine the problem runs on)
        tr = simulate(robot, x0, WALL_PROBE, hp_inputs.step(u), method="RK45", rtol=1e-10, warn=False,
                      t_eval=np.array([0.0, WALL_PROBE]), engine="reference", progress=False)
        return np.asarray(tr.ee_position, dtype=float)

    moved, still = tip_after(float(amplitude)), tip_after(0.0)
    # What the valves do, without what the rest state does on its own (a robot whose cylinders cannot hold
    # every joint sags from its least-squares balance: that drift is not the direction the step pushes).
    d = (moved[-1] - moved[0]) - (still[-1] - still[0])
    scale = np.linalg.norm(moved[-1] - moved[0]) + np.linalg.norm(still[-1] - still[0])
    if not np.linalg.norm(d) > 1e-9 * max(scale, 1e-300):
        raise DesignError(f"tip_wall: the valve step of {amplitude!r} m does not move the tip of '{robot.name}' "
                          "(beyond its drift from the rest state); there is no direction to face. Use a non-zero "
                          "[step] amplitude.")
    return environment.wall(robot.end_effector, normal=-d / np.linalg.norm(d), origin=moved[0],
                            stiffness=stiffness, damping=damping, friction=friction)


def rest_state(robot):
    """The start of the step response: the gravity-balanced rest state at q_nominal.

    Exact when the cylinders can hold every joint (m ≥ nv); otherwise the least-squares balance.
    """
    return robot.rest_state(strict=robot.m >= robot.nv)


class StepTrajectory:
    """A light step-response result built from raw states (what the compiled engine returns).

    Has the attributes objectives usually need — ``t`` (N,), ``states`` (N, nx), ``q``, ``v``,
    ``ee_force`` (N, 3) = pinv(J_eᵀ) Gᵀ f [N] (vectorised, :func:`hydropin.design.fastkin.endpoint_forces`),
    ``stats``, ``representation`` — and :meth:`full` for the complete
    :class:`~hydropin.Trajectory` (all derived quantities, slower).
    """

    def __init__(self, robot, t, states, representation: str, stats: dict, inputs=None):
        self.robot = robot
        self.t = np.asarray(t, dtype=float)
        self.states = np.asarray(states, dtype=float)
        self.representation = representation
        self.stats = dict(stats)
        self.inputs = inputs
        self.q = self.states[:, :robot.nq]
        self.v = self.states[:, robot.nq:robot.nq + robot.nv]
        self.ee_force = endpoint_forces(robot, self.states, representation)

    def full(self):
        """The complete Trajectory (re-evaluates the reference RHS at every sample; cached)."""
        if self.__dict__.get("_full") is None:
            self._full = trajectory_from_states(self.robot, self.t, self.states, representation=self.representation,
                                                inputs=self.inputs, stats=self.stats)
        return self._full

    def __getattr__(self, name: str):
        # Any other Trajectory array (p_cap, force, energy, …, a controller's targets) comes from the full trajectory.
        if name in ARRAYS or name in CIRCUIT_ARRAYS or name in OPTIONAL_ARRAYS:
            return getattr(self.full(), name)
        raise AttributeError(name)

    def __len__(self) -> int:
        return int(self.t.shape[0])


class StepSummary:
    """A step response reduced in the compiled loop (``simulate_batch(keep="summary")``): no samples.

    Attributes
    ----------
    t : (N,) array [s]
        The output grid the reductions ran over.
    summary : hydropin.results.summary.Summary
        Peak pressures, stroke margins, forces, flows, supply energy, endpoint force.
    stats : dict
    """

    def __init__(self, robot, t, summary, stats: dict):
        self.robot, self.t, self.summary, self.stats = robot, np.asarray(t, dtype=float), summary, dict(stats)

    def __getattr__(self, name: str):
        if name in ARRAYS:
            raise DesignError(f"this step response was reduced in the compiled loop and keeps no `{name}`; an "
                              "objective that reads arrays must say so (Objective(..., uses_summary=False)).")
        raise AttributeError(name)


def default_simulator(robots: Sequence[Any], *, representation: str, engine: str, step: StepResponse,
                      summary: bool = False) -> list:
    """Step responses of several designs.

    ``engine="reference"``: one :func:`hydropin.simulation.simulate` call per design, full Trajectories
    (``"auto"`` is the compiled engine when casadi imports, else the reference one).
    ``engine="compiled"``: one :func:`hydropin.simulation.batch.simulate_batch` call for the whole batch
    (falling back to ``hydropin.simulation.simulate`` per design), raw states wrapped in a
    :class:`StepTrajectory`, so no Python runs per step or per sample. The seam for a batched
    engine: ``DesignProblem(batch_simulator=f)`` replaces this with any
    ``f(robots, representation=, engine=, step=) -> list`` returning, per robot, an object with
    ``t``, ``ee_force`` and ``stats`` (or an Exception instance). ``summary=True`` (every objective
    reads only :class:`~hydropin.results.summary.Summary` scalars): the compiled batch keeps no samples and
    returns :class:`StepSummary` objects.
    """
    engine = resolve_engine(engine)
    out: list = []
    controlled = bool(robots) and robots[0].controller is not None
    # Under a controller the run is its task: the targets drive it (no valve step), its loads act on it.
    inputs = None if controlled else hp_inputs.step(step.amplitude)
    if engine == "compiled" and (len(robots) > 1 or summary):
        batched = compiled_batch(robots, representation, step, inputs, summary)
        if batched is not None:
            return batched
    for robot in robots:
        try:
            x0 = rest_state(robot)
            res = simulate(robot, x0, step.duration, inputs, representation=representation, t_eval=step.t_eval(),
                           engine=engine, **step.solver())
            if engine == "compiled":   # the raw states, wrapped: the derived arrays the objectives read come from them
                res = StepTrajectory(robot, res.t, res.states, representation, res.stats,
                                     _target_input(robot, representation, x0) if controlled else inputs)
            out.append(res)
        except HydropinError as exc:
            out.append(exc)
    return out


def compiled_batch(robots: Sequence[Any], representation: str, step: StepResponse, inputs,
                    summary: bool = False) -> list | None:
    """All step responses in one call of :func:`hydropin.simulation.batch.simulate_batch` (None if it cannot run
    them)."""
    try:
        # x0=None is the rest state of rest_state() when it is strict (m >= nv): simulate_batch then sets up
        # the points-only variants of a design space as arrays
        start = None if robots[0].m >= robots[0].nv else rest_state
        res = simulate_batch(robots[0], list(robots), start, duration=step.duration, inputs=inputs,
                             representation=representation, t_eval=step.t_eval(), on_failure="nan",
                             keep="summary" if summary else "states", **step.solver())
    except HydropinError:
        return None  # e.g. a design the batch cannot take: fall back to one call per design
    out: list = []
    summaries = res.summaries if summary else None
    # a batch shares one target input, built from the first design's start (hydropin.simulation.batch.simulate_batch)
    target = _target_input(robots[0], representation, rest_state(robots[0])) if inputs is None else None
    for k, robot in enumerate(robots):
        if int(res.status[k]) != 0 or (summaries[k] is None if summary else not np.all(np.isfinite(res.states[k]))):
            out.append(SimulationError(f"compiled step response failed (status {int(res.status[k])})"))
            continue
        stats = {"engine": "compiled", "method": step.method, "representation": representation,
                 **({"auto_accuracy": float(step.accuracy)} if step.method == "auto" else {}),
                 "rhs_count": int(res.rhs_count[k]), "steps": int(res.steps[k]),
                 "wall_time": float(res.stats.get("wall_time", np.nan)) / len(robots), "batch": len(robots)}
        out.append(StepSummary(robot, res.t, summaries[k], stats) if summary else
                   StepTrajectory(robot, res.t, res.states[k], representation, stats,
                                  inputs if inputs is not None else target))
    return out


def _target_input(robot, representation: str, x0):
    """The controller's target input of a task run from ``x0`` (as :func:`hydropin.simulation.simulate` builds it)."""
    from hydropin.simulation.simulate import initial_vector, make_representation, measured_channels

    rep = make_representation(robot, representation)
    return robot.controller.target_input(robot, measured_channels(robot, rep, initial_vector(robot, x0, rep)))

