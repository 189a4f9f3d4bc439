"""The Simulator: one robot, one set of options, and the checked, bound set-ups of its runs.

``sim = hp.Simulator(robot, method="auto")`` checks the options once (:class:`SimOptions`);
``sim.run(x0, duration, inputs)`` sets a run up (the engine, the representation, the packed parameters,
the input bound to the robot, the engine's own set-up through :meth:`Engine.bind`), keeps that set-up by
value and returns a :class:`~hydropin.results.trajectory.Trajectory`; a later run with equal arguments
(an equal input built afresh included) runs the loop only. ``sim.run_batch(designs, ...)`` runs many
designs of the robot's topology (:mod:`hydropin.simulation.batch`). ``hp.simulate``, ``hp.prepare`` and
``hp.simulate_batch`` are thin wrappers over it.

A set-up is kept when everything it reads can be compared by value: the input (kind and numbers; a
callable by identity), the duration, the force, the options, and the initial state where the set-up
reads it (a controller's targets, ``method="auto"``). Runs with a controller or loads (on the robot or
passed to the call: a target may be the caller's array), a representation instance or a callable force
are set up on every call.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import operator
import time
import warnings
from typing import Any, NamedTuple

import numpy as np

from hydropin.cache import Cache, memo
from hydropin.engines.abi import Status
from hydropin.engines.base import Engine, RunOptions, failure_message, fixed_grid
from hydropin.engines.compiled.derived import pressure_columns
from hydropin.engines.integrators import FIXED_STEP_METHODS, ROSENBROCK_METHODS
from hydropin.engines.reference import constant_force
from hydropin.errors import HydropinError, OptionError, SimulationError, SimulationInterrupted, StateError, warn
from hydropin.model.robot import Robot, State
from hydropin.physics.inputs import Input
from hydropin.physics.plant.elements import sample_period
from hydropin.physics.representations import Representation
from hydropin.progress import Progress, stderr_is_terminal
from hydropin.results.derived import RunArrays, RunSource
from hydropin.results.plotting import contact_planes
from hydropin.results.trajectory import Trajectory
from hydropin.results.validity import check_plan, check_states, check_trajectory, check_vector, summary_causes
from hydropin.simulation.options import DEFAULT_MAX_STEPS, SimOptions, positive, value_key
from hydropin.simulation.preparation import (
    choose_engine,
    initial_vector,
    input_of,
    make_representation,
    measured_channels,
    packed_params,
    prepare_run,
    sampled_grid,
)

__all__ = ["Simulator", "PreparedRun", "RunSetup", "build_setup", "execute", "run_key", "state_key",
           "SIMULATOR_SETUPS", "PREPARED_STATES"]

#: Set-ups a :class:`Simulator` keeps (the least recently used goes first).
SIMULATOR_SETUPS = 16
#: How many initial states a :class:`PreparedRun` keeps a set-up for when its set-up reads x0.
PREPARED_STATES = 8
_NAMES = itertools.count()


class RunSetup(NamedTuple):   # a tuple: built on every set-up, where a frozen dataclass costs microseconds
    """Everything a run needs that does not change with x0 (once checked)."""

    robot: Any
    eng: Engine
    rep: Representation
    opts: RunOptions
    P: np.ndarray
    method: str
    rtol: float
    dt: Any
    atol: Any
    auto: Any             # the auto choice's stats entries, or None
    initial_representation: Any
    casimir_reference: str
    progress: Any
    warn: bool
    run: Any              # eng.bind(robot, rep, P, opts): the engine's run from X0, its set-up done once
    robot_stats: dict     # stats entries read from the robot alone (controller targets, contact planes)
    check_plan: Any       # the validity checks' thresholds (results.validity.check_plan), or None without checks
    stats: dict           # a run's stats entries known before it runs, in order (execute copies and fills them)
    arrays: RunSource     # what the runs' derived arrays read besides the samples
    sizes: tuple          # (nq, nv)


def build_setup(robot, options: SimOptions, x0, duration, inputs, *, controller=None, environment=None,
                external_force=None, external_force_frame=None) -> RunSetup:
    """Check a run against the robot and build it (x0 is read only by a controller's targets and by
    ``method="auto"``)."""
    o = options
    if environment is not None:
        robot = robot.with_environment(environment)
    if controller is not None:
        robot = robot.with_controller(controller)
    rep = make_representation(robot, o.representation, o.casimir_reference)
    ctrl = robot.controller
    method, rtol, dt, t_eval = o.method, o.rtol, o.dt, o.t_eval
    eng = choose_engine(o.engine, robot, method=method, inputs=inputs, external_force=external_force,
                        external_force_frame=external_force_frame, compiler=o.compiler)
    if ctrl is not None:
        if inputs is not None:
            raise OptionError(f"robot '{robot.name}' runs under a {ctrl.kind} controller: its targets are the input; "
                              "pass `inputs=None` (a feed-forward belongs in the controller's `feedforward`).")
        y_ctrl = initial_vector(robot, x0, rep, o.initial_representation, o.casimir_reference)
        inputs = ctrl.target_input(robot, measured_channels(robot, rep, y_ctrl))
        period = sample_period(robot)
        if period and t_eval is None:   # a hybrid system: outputs where the state is defined at the jumps
            t_eval = sampled_grid(duration, period, method, dt, o.max_steps)
    auto = None
    if method == "auto":
        auto = _auto_choice(robot, eng, rep, x0, o, duration, inputs, external_force)
        method, rtol, dt = auto.method, (auto.rtol if auto.rtol is not None else rtol), auto.dt
        if method in ROSENBROCK_METHODS and method not in eng.methods:
            method = "Radau"      # the reference engine's L-stable implicit method, at the same tolerance
    if method in EXPLICIT_STABILITY:
        check_stiffness(robot, rep, x0, o, method, duration, inputs, external_force, compiled=eng.name == "compiled")
    # compiler and derived are the compiled engine's; "auto" drops them where it chose the reference engine
    engine_options = o.engine_options() if o.engine != "auto" or eng.name == "compiled" else {}
    opts, d_const = prepare_run(
        robot, eng, rep, duration=duration, method=method, rtol=rtol, atol=o.atol, t_eval=t_eval, dt=dt,
        max_step=o.max_step, first_step=o.first_step, max_steps=o.max_steps, inputs=inputs,
        external_force=external_force, external_force_frame=external_force_frame, max_wall_time=o.max_wall_time,
        engine_options=engine_options, max_output_bytes=o.max_output_bytes,
        watch="check" if o.warn else None)   # the loop reduces what the validity checks read (results.summary)
    if o.warn:   # and compares them with the thresholds (Stats.causes; None without cylinders)
        opts = dataclasses.replace(opts, check=check_vector(robot))
    derived = opts.engine_options.get("derived", "compiled")
    auto_stats = None if auto is None else {**auto.as_stats(), "requested_method": "auto",
                                            "auto_accuracy": o.target_accuracy}
    P = packed_params(robot, d_const)
    force = external_force if external_force is None or callable(external_force) else np.array(external_force)
    stats = {"engine": eng.name, "method": method, "representation": rep.name, "rtol": rtol, "atol": None,
             **dict.fromkeys(("rhs_count", "steps", "rejected_steps", "jacobian_count", "wall_time")),
             "duration": opts.duration}
    if method in FIXED_STEP_METHODS:
        stats["dt"] = fixed_grid(opts.duration, dt)[1]
    stats.update(auto_stats or {})
    return RunSetup(robot, eng, rep, opts, P, method, rtol, dt, o.atol, auto_stats,
                    o.initial_representation, o.casimir_reference, o.progress, bool(o.warn),
                    eng.bind(robot, rep, P[None, :], opts), _robot_stats(robot),
                    check_plan(robot) if o.warn and robot.m else None, stats,
                    RunSource(robot, rep, P, opts, eng.name, derived, force, pressure_columns(robot, rep)),
                    (robot.nq, robot.nv))


def _robot_stats(robot) -> dict:
    """The stats entries a run takes from its robot alone: what ``traj.target``'s columns are (plots) and the
    contact planes (the replay draws them as a ground)."""
    out: dict = {}
    ctrl = robot.controller
    if getattr(ctrl, "space", None) is not None:
        out.update(target_space=ctrl.space, target_channels=list(ctrl.channels))
    planes = contact_planes(robot)
    if planes:
        out["contact_planes"] = planes
    return out


#: Explicit adaptive methods and the reach of their stability region on the negative real axis, h|λ|.
EXPLICIT_STABILITY = {"RK45": 3.3, "RK23": 2.5, "DOP853": 6.0}
#: Predicted steps above which an explicit run is announced as slow (a warning naming method='auto').
STIFF_WARNING_STEPS = 5_000_000
#: An explicit method's steps per simulated second above which a finished run says it crawled (a stiff phase on
#: the way, such as an end stop, which the check at the start cannot foresee), and at least this many steps.
CRAWL_STEPS_PER_SECOND, CRAWL_MIN_STEPS = 1e6, 100_000


def check_stiffness(robot, rep, x0, o: SimOptions, method: str, duration, inputs, external_force, *,
                    compiled: bool = False) -> None:
    """Estimate an explicit method's steps from the stiffness at the start, ``ρ T / (h|λ|)_max`` with ``ρ`` the
    spectral radius of ∂f/∂x (the compiled run's derived-quantity evaluator, which its trajectory builds
    anyway, or the reference RHS), and refuse a run beyond ``max_steps`` (a warning beyond
    :data:`STIFF_WARNING_STEPS`), naming the stiff state and the fix. Only robots with effects that add
    rates without bound are checked (leakage, friction, spool dynamics, air, a pump, elements).

    Raises
    ------
    OptionError
        The run would exceed its step budget at the stability limit alone.
    """
    from hydropin.simulation.auto import linearise
    from hydropin.simulation.stability import mode_component

    c = robot.circuit
    # The ideal circuit's modes (oil columns, end stops) are what explicit methods are tuned on; the effects
    # below add rates without bound (leakage β c/V, friction F_c/(v_f m), a spool 1/τ, a loop's gains). The
    # cavitation floor (on by default) is not one: it only softens the oil, and only near p_v, never at a rest
    # start, so it would cost every default run a linearisation that cannot find anything.
    if not (c.leakage or c.friction or c.n_spool or c.air or c.pump or robot.elements):
        return
    if callable(external_force) or (inputs is not None and not isinstance(inputs, Input) and callable(inputs)):
        return
    inp = input_of(robot, inputs)
    if inp.kind == "callable":
        return
    try:
        T = positive(duration, "duration", " of seconds")
        y0 = initial_vector(robot, x0, rep, o.initial_representation, o.casimir_reference)
        P = packed_params(robot, None if external_force is None else constant_force(external_force))
        u0 = np.asarray(inp.value(0.0), dtype=float).reshape(-1)
        with np.errstate(all="ignore"):
            _, A, _ = memo(robot, ("door_linearisation", rep.key(), y0.tobytes(), P.tobytes(), u0.tobytes(),
                                   compiled), lambda: linearise(robot, rep, y0, P, u0, compiled=compiled))
            if not np.all(np.isfinite(A)):
                return            # the run reports a non-finite model by name
            lam, vec = np.linalg.eig(A)
    except (HydropinError, np.linalg.LinAlgError, ValueError, TypeError):
        return                    # the run's own checks say what is wrong, by name
    k = int(np.argmax(np.abs(lam)))
    rho = float(np.abs(lam[k]))
    steps = rho * T / EXPLICIT_STABILITY[method]
    budget = o.max_steps or DEFAULT_MAX_STEPS
    if steps <= min(budget, STIFF_WARNING_STEPS):
        return
    where = mode_component(robot, rep, vec[:, k])
    text = (f"{method} needs about {steps:.3g} steps for {T:g} s of robot '{robot.name}': its fastest mode at the "
            f"start, |λ| = {rho:.3g} rad/s, mostly {where}, is stiffer than an explicit method can step over "
            "(a large leakage, friction, gain or a fast spool)")
    fix = "use method='auto' (or 'ROS23' on engine='compiled', 'Radau' on the reference engine)"
    if steps > budget:
        raise OptionError(f"{text}; that is more than max_steps = {budget}: {fix}, or check the parameters.")
    warn(f"{text}: {fix} for a faster run.")


def _auto_choice(robot, eng, rep, x0, o: SimOptions, duration, inputs, external_force):
    """:func:`hydropin.simulation.auto.choose_method` for one run (its arguments checked as a run checks them)."""
    from hydropin.simulation.auto import choose_method  # only runs with method="auto" load the chooser

    if external_force is not None and callable(external_force):
        raise OptionError("method='auto' linearises a constant external force only; pass a fixed method for a "
                          "time-varying `external_force`.")
    duration = positive(duration, "duration", " of seconds")
    inp = input_of(robot, inputs)   # under a controller: its targets
    if inp.kind == "callable":
        raise OptionError("method='auto' needs an input it can analyse (hp.inputs.sine/step/sampled/"
                          "piecewise_constant or None), not a Python callable; pass a fixed method.")
    y0 = initial_vector(robot, x0, rep, o.initial_representation, o.casimir_reference)
    P = packed_params(robot, None if external_force is None else constant_force(external_force))
    return choose_method(robot, rep, y0, P, inp, duration, o.target_accuracy, engine=eng.name)


def execute(setup: RunSetup, x0, *, raw: bool = False, start: float | None = None, y0: np.ndarray | None = None):
    """One run of a checked set-up from ``x0``: the engine's loop, the validity checks, the Trajectory (or
    ``(t, X, stats)`` with ``raw``). ``y0``: ``x0`` as the run's state vector, when the caller has it."""
    start = time.perf_counter() if start is None else start
    robot, eng, rep, opts, P, method = setup.robot, setup.eng, setup.rep, setup.opts, setup.P, setup.method
    warn = setup.warn
    if y0 is None:
        y0 = initial_vector(robot, x0, rep, setup.initial_representation, setup.casimir_reference)
    # A bar in simulated seconds (None: on a terminal, once the run has taken AUTO_DELAY seconds). The C loop
    # writes the time it reached where a thread reads it; the reference engine calls the bar itself.
    shown = setup.progress if setup.progress is not None else stderr_is_terminal()
    bar = Progress(f"simulate {robot.name} [{rep.name}, {method}]", opts.duration, setup.progress, unit="s") \
        if shown else None
    if bar is None:
        run = setup.run(y0[None, :])      # the engine's set-up was done once, in build_setup
    else:
        try:
            if eng.name == "compiled":
                run = setup.run(y0[None, :], progress=bar)
            else:
                run = eng.run(robot, rep, y0[None, :], P[None, :], dataclasses.replace(opts, progress=bar))
        finally:
            bar.close()
    st = run.stats[0]
    if not st.ok:
        cls = SimulationInterrupted if st.status == Status.INTERRUPTED else SimulationError
        message = failure_message(robot, method, eng.name, st, representation=rep.name)
        if method == "RK4" and cls is SimulationError:   # a step beyond RK4's stability: said, with the step that holds
            from hydropin.simulation.stability import rk4_step_problem

            problem = rk4_step_problem(robot, rep, y0, fixed_grid(opts.duration, setup.dt)[1])
            if problem is not None:
                message += f" The likely cause: {problem}"
        if setup.auto is not None and cls is SimulationError:   # the tolerances were auto's, not the user's
            chose = (f"dt = {setup.dt:.3g} s" if setup.dt is not None else f"rtol = {setup.rtol:.3g}")
            message += (f" (method='auto' chose {method} at {chose} for accuracy = {setup.auto['auto_accuracy']:g}: "
                        f"{setup.auto['auto_reason']}; a looser `accuracy`, or a fixed method, changes that.)")
        raise cls(message)
    t = run.t[0] if isinstance(run.t, list) else run.t
    X = run.X[0]
    stats = setup.stats.copy()   # the entries made once in build_setup, in order; then this run's
    stats["rhs_count"], stats["steps"], stats["rejected_steps"] = st.rhs_count, st.steps, st.rejected_steps
    stats["jacobian_count"], stats["wall_time"] = st.jacobian_count, run.wall_time
    stats.update(run.info)
    if setup.atol is not None:   # the caller's own list (a run's stats are the caller's to change)
        stats["atol"] = np.asarray(setup.atol).tolist()
    if setup.robot_stats:
        stats.update(copy.deepcopy(setup.robot_stats))
    check = None if run.summary is None else run.summary[0]   # the loop's reductions: a summary table
    if warn and method in EXPLICIT_STABILITY and \
            st.steps > max(CRAWL_MIN_STEPS, CRAWL_STEPS_PER_SECOND * opts.duration):
        _warn_crawl(robot, method, st.steps, opts.duration)
    if raw:
        if warn and (check is None or _shows_causes(robot, st, check, setup.check_plan)):
            check_states(robot, rep, t, X)
        stats["call_time"] = time.perf_counter() - start
        return t, X, stats

    arrays = RunArrays(setup.arrays, t, X, stats)   # computed on first access, from the set-up's bound input
    nq, nv = setup.sizes
    traj = Trajectory.deferred(t, X, nq, nv, rep.name, stats, arrays.compute, arrays.describe,
                               summary=arrays.summarize, alone=arrays.alone)
    if warn:
        if check is None:      # an engine without the loop's reductions: the samples, from the states
            check_states(robot, rep, t, X)
        elif _shows_causes(robot, st, check, setup.check_plan):   # rare: the messages need the samples
            _ = traj.x   # computes the derived arrays, with the moment arms
            check_trajectory(robot, traj, G=traj.moment_arms)
    # wall_time is the time loop alone; call_time the whole call (checks included) [s]. The derived
    # arrays are computed on first access, outside call_time.
    stats["call_time"] = time.perf_counter() - start
    return traj


def _shows_causes(robot, st, summary, plan) -> bool:
    """Whether a finished run's summary shows a validity cause: the loop's verdict (``st.causes``), else
    :func:`summary_causes` of the summary table."""
    return st.causes > 0 if st.causes >= 0 else bool(summary_causes(robot, summary, plan))


def _warn_crawl(robot, method: str, steps: int, duration: float) -> None:
    warn(f"robot '{robot.name}': the run took {steps:.3g} {method} steps for {duration:g} s "
         f"({steps / duration:.3g} per second): a stiff phase on the way (an end stop, a contact, a closed chamber), "
         "where an explicit method needs tiny steps. method='auto' (or 'ROS23' on the compiled engine, 'Radau' on "
         "the reference engine) takes far fewer there.")


# ------------------------------------------------------------------------------------------ keys
_STATE_FIELDS = operator.attrgetter(*(f.name for f in dataclasses.fields(State)))
_FLOAT, _ARRAY = np.dtype(float), np.ndarray


def state_key(x0) -> tuple:
    """An exact, hashable image of an initial state (a State's arrays, or a vector)."""
    if isinstance(x0, State):   # each array's float64 bytes in C order (its own where it has them)
        return ("state", *[None if a is None else a.tobytes() if type(a) is _ARRAY and a.dtype is _FLOAT
                           else np.asarray(a, dtype=float).tobytes() for a in _STATE_FIELDS(x0)])
    try:
        return ("vector", np.asarray(x0, dtype=float).tobytes())
    except (TypeError, ValueError):
        raise StateError(f"an initial state must be a State or a vector of numbers, got {type(x0).__name__}.") from None


def input_key(inputs) -> Any:
    """The input by value (kind and numbers; a callable by identity), or raises TypeError when it cannot be
    compared by value (a user's Input subclass)."""
    if inputs is None:
        return None
    if isinstance(inputs, Input):
        key = inputs.value_key()
        if key is None:
            raise TypeError("an input that cannot be compared by value")
        return key
    if callable(inputs):
        return ("callable", inputs)
    return ("constant", value_key(inputs))


def run_key(robot, x0, duration, inputs, external_force, external_force_frame, *, dynamic: bool) -> tuple | None:
    """A key of what a set-up reads besides the options, by value, or None when the run cannot be kept (a
    robot with a controller or loads, a callable force, an argument that cannot be keyed)."""
    if not isinstance(robot, Robot) or robot.elements or callable(external_force):
        return None
    try:
        return (value_key(duration), input_key(inputs), None if external_force is None else value_key(external_force),
                external_force_frame, state_key(x0) if dynamic else None)
    except (TypeError, ValueError, OverflowError, HydropinError):   # an argument the set-up will refuse, by name
        return None


def options_keyable(options) -> bool:
    """Whether a set-up of these options may be kept: representations by name, no progress bar."""
    get = options.get if isinstance(options, dict) else lambda k, d: getattr(options, k)
    return (isinstance(get("representation", "pressure"), str)
            and isinstance(get("initial_representation", "pressure"), str)
            and get("progress", False) in (False, None))


# ------------------------------------------------------------------------------------------ Simulator

class _Unbuilt:
    """A Simulator's ``_stepper`` before its first use: any attribute read builds the Stepper (the ``stepper``
    property) and reads it there."""

    __slots__ = ("_sim",)

    def __init__(self, sim: "Simulator") -> None:
        self._sim = sim

    def __getattr__(self, name: str):
        if name.startswith("__"):    # copy / pickle probing for their hooks: no Stepper built for them
            raise AttributeError(name)
        return getattr(self._sim.stepper, name)


def _stepping_view(name: str, doc: str) -> property:
    """A Simulator property reading the Stepper's ``name`` (read once per control period, so without a Python
    frame of its own: ``attrgetter`` reads ``_stepper.name``, building the Stepper on first use)."""
    return property(operator.attrgetter(f"_stepper.{name}"), doc=doc)

class Simulator:
    """A robot with one set of options, for many runs: ``sim = hp.Simulator(robot, method="auto")``, then
    ``sim.run(x0, 1.0, hp.inputs.sine(1e-3, 300.0))``.

    Parameters
    ----------
    robot : Robot
    options : SimOptions, optional
        The run options (default ``SimOptions()``: every option at its documented default).
    n_envs : int
        Environments advanced together by :meth:`step` (default 1).
    designs : sequence of Robot, optional
        One design of the robot's topology per environment (default: the robot for all).
    threads : int
        Blocks of environments :meth:`step` runs at once, one C call each (default 1).
    substeps : int, optional
        Steps of a fixed-step method per control period ``dt`` (default 1; the chooser's with ``method="auto"``).
    **option_overrides
        Fields of :class:`SimOptions` to change (``Simulator(robot, engine="reference", rtol=1e-10)``). ``dt`` is
        also the control period of :meth:`step` (with ``method="auto"`` only that).

    Attributes
    ----------
    robot : Robot
    options : SimOptions
    dt : float or None
        The control period [s] of :meth:`step`.

    Notes
    -----
    The options are checked here, once; what depends on a run (its duration, input, force, the
    robot's numbers) when it is first set up. Set-ups are kept by value (the last
    :data:`SIMULATOR_SETUPS`), so repeated runs, with equal inputs built afresh too, pay only the loop,
    the validity filter and the Trajectory.
    """

    def __init__(self, robot, options: SimOptions | None = None, *, n_envs: int = 1, designs=None, threads: int = 1,
                 substeps: int | None = None, **option_overrides) -> None:
        self._init(robot, options, option_overrides, dict(n_envs=n_envs, designs=designs, threads=threads,
                                                          substeps=substeps))

    @classmethod
    def for_run(cls, robot, options: SimOptions | None = None, **option_values) -> "Simulator":
        """A Simulator for whole runs, as ``hp.simulate``, ``prepare`` and ``simulate_batch`` make it: every
        keyword is a run option (``dt`` the fixed-step size, even with ``method="auto"``, which refuses it)."""
        sim = cls.__new__(cls)
        sim._init(robot, options, option_values, None)
        return sim

    def _init(self, robot, options, option_overrides: dict, stepping: dict | None) -> None:
        if not isinstance(robot, Robot):
            raise OptionError(f"a Simulator runs a hydropin Robot (hp.load_robot(...)), got {type(robot).__name__}.")
        method = option_overrides.get("method", options.method if isinstance(options, SimOptions) else "RK45")
        option_overrides = dict(option_overrides)
        # with method="auto" the step is the chooser's: dt is then the control period of step() alone
        control_dt = option_overrides.pop("dt") if stepping is not None and method == "auto" and \
            "dt" in option_overrides else option_overrides.get("dt", options.dt if isinstance(options, SimOptions)
                                                               else None)
        if options is None:
            options = SimOptions.from_keywords(option_overrides, what="hp.Simulator")
        elif not isinstance(options, SimOptions):
            raise OptionError(f"`options` must be an hp.SimOptions, got {type(options).__name__}; pass the options "
                              "as keywords, or hp.SimOptions(**options).")
        elif option_overrides:
            options = options.replace(**option_overrides)
        self.robot = robot
        self.options = options
        self.dt = control_dt
        if stepping is not None:   # checked now, not at the first step (the Stepper itself is built then)
            from hydropin.simulation.stepping import check_stepping

            given = (stepping["n_envs"], stepping["threads"], stepping["substeps"]) != (1, 1, None)
            check_stepping(stepping["n_envs"], stepping["threads"], stepping["substeps"], options, explicit=given)
        self._stepping = stepping if stepping is not None else dict(n_envs=1, designs=None, threads=1, substeps=None)
        self._stepper: Any = _Unbuilt(self)
        try:
            self._key = options.key() if options_keyable(options) else None
        except (TypeError, ValueError, OverflowError):
            self._key = None
        self._setups = Cache(f"simulation.simulator.{next(_NAMES)}", SIMULATOR_SETUPS)

    def __repr__(self) -> str:
        return f"Simulator({self.robot.name!r}, {self.options!r})"

    def __getstate__(self) -> dict:
        # what a Simulator is: its robot, options and stepping set-up (kept set-ups are rebuilt where it is unpickled)
        return {"robot": self.robot, "options": self.options, "dt": self.dt, "stepping": self._stepping}

    def __setstate__(self, state: dict) -> None:
        self._init(state["robot"], state["options"], {}, state.get("stepping"))
        self.dt = state.get("dt", self.options.dt)

    # ------------------------------------------------------------------ step by step
    @property
    def stepper(self):
        """The :class:`hydropin.simulation.stepping.Stepper` behind :meth:`step` (built on first use: the
        compiled loop, the environments' parameters and buffers)."""
        if type(self._stepper) is _Unbuilt:
            from hydropin.simulation.stepping import Stepper

            if self.dt is None:
                raise OptionError("step-by-step runs need the control period: hp.Simulator(robot, dt=1e-3, ...) "
                                  "(the command is held over each dt).")
            self._stepper = Stepper(self.robot, self.options, self.dt, **self._stepping)
            self.step = self._stepper.step   # the call of every control period: no wrapper in between
        return self._stepper

    def reset(self, x0=None, envs=None):
        """Environments back to ``x0`` (default: each design's rest state); all of them also reset the clock.
        Returns :attr:`state` (:meth:`hydropin.simulation.stepping.Stepper.reset`)."""
        return self.stepper.reset(x0, envs)

    def step(self, u):
        """Advance by ``dt`` with the valve commands ``u`` held ((m,) or (n_envs, m) [m]); returns the
        :class:`~hydropin.simulation.stepping.StepEvents` (:meth:`hydropin.simulation.stepping.Stepper.step`)."""
        return self.stepper.step(u)

    def set_state(self, x, envs=None) -> None:
        """Set environments' states (a State, a vector, or one row per environment)."""
        self.stepper.set_state(x, envs)

    @property
    def n_envs(self) -> int:
        return int(self._stepping["n_envs"])

    # the stepping views are the Stepper's (:class:`hydropin.simulation.stepping.Stepper`)
    t = _stepping_view("t", "The clock [s] of step(): k dt.")
    state = _stepping_view("state", "A State (one environment) or the (n_envs, nx) vectors.")
    x = _stepping_view("x", "State vectors, (nx,) or (n_envs, nx).")
    # q and v, read at every control period by most loops: the Stepper's arrays copied in one frame
    q = property(lambda self: self._stepper._q_read(), doc="Joint positions [rad or m], (nq,) or (n_envs, nq).")
    v = property(lambda self: self._stepper._v_read(),
                 doc="Joint velocities [rad/s or m/s], (nv,) or (n_envs, nv).")
    p_cap = _stepping_view("p_cap", "Cap-side pressures [Pa], (m,) or (n_envs, m).")
    p_head = _stepping_view("p_head", "Head-side pressures [Pa], (m,) or (n_envs, m).")
    positions = _stepping_view("positions", "Piston positions [m], (m,) or (n_envs, m).")
    forces = _stepping_view("forces", "Cylinder forces [N], (m,) or (n_envs, m).")
    events = _stepping_view("events", "StepEvents of the last step (None before one).")
    method = _stepping_view("method", "The integrator of step() (method='auto' resolved).")
    substeps = _stepping_view("substeps", "Steps of a fixed-step method per period.")

    def setup(self, x0=None, duration: float = 1.0, inputs=None, *, controller=None, environment=None,
              external_force=None, external_force_frame: str | None = None) -> RunSetup:
        """The checked, bound set-up of a run (kept by value; ``x0`` matters only to a controller's targets and
        ``method="auto"``: None stands for the robot's rest state there)."""
        if x0 is None and (self.options.method == "auto" or self.robot.controller is not None
                           or controller is not None):
            x0 = self._rest(controller)

        def make():
            return build_setup(self.robot, self.options, x0, duration, inputs, controller=controller,
                               environment=environment, external_force=external_force,
                               external_force_frame=external_force_frame)

        dynamic = self.options.method == "auto"
        key = None if self._key is None or controller is not None or environment is not None else run_key(
            self.robot, x0, duration, inputs, external_force, external_force_frame, dynamic=dynamic)
        return make() if key is None else self._setups.get(key, make)

    def _rest(self, controller):
        robot = self.robot if controller is None else self.robot.with_controller(controller)
        return robot.rest_state(strict=False)

    def run(self, x0, duration: float = 1.0, inputs=None, *, controller=None, environment=None,
            external_force=None, external_force_frame: str | None = None):
        """Simulate from ``x0`` for ``duration`` seconds.

        Parameters
        ----------
        x0 : State or (nx,) array
            Initial state: a :class:`State` (e.g. ``robot.rest_state(q)``), or a vector of
            ``options.initial_representation``.
        duration : float [s]
        inputs : Input, callable u(t[, x]), constant, or None
            Valve spool input [m]; None closes the valves.
        controller : hp.control.position(...) or hp.control.force(...), optional
            Closes the loop around the valves (both engines); its targets replace ``inputs`` (which must then
            be None). Same as ``robot.with_controller(...)``: ``traj.u`` is the command applied and
            ``traj.target`` the targets; a sampled controller's outputs default to its sample instants.
        environment : load or list of loads, optional
            Springs, contacts, walls, ground (:mod:`hydropin.environment`); same as
            ``robot.with_environment(...)``.
        external_force : None, (3,) array or callable d(t) [N]
            World-frame force at the origin of ``external_force_frame``.
        external_force_frame : str, optional
            Any frame of the model (link, joint or operational frame); default the end effector.

        Returns
        -------
        Trajectory
            A :class:`~hydropin.results.trajectory.Trajectory`: ``t``, ``q``, ``v``, ``states`` and
            ``stats`` are there when the call returns, every derived array is computed on first access.

        Raises
        ------
        OptionError
            An invalid argument (a ValueError).
        SimulationError
            The run failed (a piston left its stroke, non-finite values, a budget ran out), naming when,
            which cylinder and the fix.
        """
        start = time.perf_counter()
        setup = self.setup(x0, duration, inputs, controller=controller, environment=environment,
                           external_force=external_force, external_force_frame=external_force_frame)
        return execute(setup, x0, start=start)

    def run_batch(self, designs, x0=None, duration: float = 1.0, inputs=None, *, controller=None, environment=None,
                  external_force=None, executor=None, chunks: int | None = None, on_failure: str = "raise",
                  keep: str = "states"):
        """Simulate many designs of the robot's topology: :func:`hydropin.simulation.batch.simulate_batch` with
        this simulator's robot as the base design and its options. Returns a BatchResult."""
        from hydropin.simulation.batch import run_batch

        return run_batch(self.robot, self.options, designs, x0, duration=duration, inputs=inputs,
                         controller=controller, environment=environment, external_force=external_force,
                         executor=executor, chunks=chunks, on_failure=on_failure, keep=keep)

    def prepare(self, duration: float = 1.0, inputs=None, *, raw: bool = False, controller=None, environment=None,
                external_force=None, external_force_frame: str | None = None) -> "PreparedRun":
        """A run checked and built once, for many initial states (:class:`PreparedRun`)."""
        return PreparedRun(self, duration, inputs, raw=raw, controller=controller, environment=environment,
                           external_force=external_force, external_force_frame=external_force_frame)


class PreparedRun:
    """A simulation checked and built once, run from many initial states: ``run = hp.prepare(robot, 1.0, inputs,
    **options)``, then ``run(x0)`` returns what ``hp.simulate(robot, x0, 1.0, inputs, **options)`` returns.

    The options, the kernel, the packed parameters and the input are set up when it is made; a call runs the
    loop, the validity checks and builds the Trajectory only, so repeated runs (rollouts, Monte-Carlo over
    initial states, a receding-horizon loop) pay the Python around the loop once. A controller's targets and
    ``method="auto"`` depend on x0: such runs keep one set-up per initial state, for the last
    :data:`PREPARED_STATES` distinct ones (the same x0 again reuses its set-up exactly; ``run.prepared`` is
    then False; the options are checked at prepare time on the robot's rest state). The input is used as it
    was when the run was prepared: change it and prepare again.
    """

    def __init__(self, simulator: Simulator, duration: float, inputs, *, raw: bool = False, controller=None,
                 environment=None, external_force=None, external_force_frame: str | None = None) -> None:
        self.simulator = simulator
        robot, options = simulator.robot, simulator.options
        self._raw = bool(raw)
        if raw:
            warnings.warn(RAW_DEPRECATED, DeprecationWarning, stacklevel=3)
        # the input as it is now (a later change to the caller's arrays does not reach this run)
        inputs = inputs.snapshot() if isinstance(inputs, Input) else inputs
        if isinstance(external_force, (list, tuple, np.ndarray)):
            external_force = np.array(external_force, dtype=float)
        self._args = (duration, inputs, controller, environment, external_force, external_force_frame)
        dynamic = options.method == "auto" or robot.controller is not None or controller is not None
        self._by_state = Cache(f"simulation.prepared.{next(_NAMES)}", PREPARED_STATES) if dynamic else None
        self._setup = None if dynamic else self._build(None)
        if dynamic:
            # Checked now, as a static run is: the set-up at the robot's rest state (kept: a common start)
            try:
                probe = (robot if controller is None else robot.with_controller(controller)).rest_state(strict=False)
            except HydropinError:
                probe = None   # no rest state to check at (e.g. a floating base off the ground): the first call checks
            if probe is not None:
                self._setup_for(probe)

    def _build(self, x0) -> RunSetup:
        duration, inputs, controller, environment, force, frame = self._args
        sim = self.simulator
        return build_setup(sim.robot, sim.options, x0, duration, inputs, controller=controller,
                           environment=environment, external_force=force, external_force_frame=frame)

    def _setup_for(self, x0) -> RunSetup:
        """The set-up of a run whose set-up reads x0 (a controller, method="auto"): one per distinct x0."""
        return self._by_state.get(state_key(x0), lambda: self._build(x0))

    @property
    def prepared(self) -> bool:
        """True when the set-up is kept between calls (no controller, no ``method="auto"``)."""
        return self._setup is not None

    def __call__(self, x0):
        """Run from ``x0`` (a State or a vector of ``initial_representation``); see :meth:`Simulator.run`."""
        start = time.perf_counter()
        setup = self._setup if self._setup is not None else self._setup_for(x0)
        return execute(setup, x0, raw=self._raw, start=start)


#: The message of ``raw=True`` (kept working, with the old return value).
RAW_DEPRECATED = ("`raw=True` is deprecated: the Trajectory gives its arrays at no cost (traj.t, traj.states, "
                  "traj.stats; derived arrays are computed on first access); drop `raw=True`.")
