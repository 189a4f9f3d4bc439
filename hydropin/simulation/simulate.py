"""Step 5 of the data flow: ``simulate`` checks its arguments once, runs an engine, returns a Trajectory.

Methods: every scipy ``solve_ivp`` method (RK45, RK23, DOP853, Radau, BDF, LSODA) and the
fixed-step RK4 and ABM4 (PECE, the paper's) on the reference engine; RK4, ABM4, RK45, RK23 and
ROS23 in generated C on the compiled engine. Default absolute tolerances are per component,
``rtol`` times a typical magnitude (1 rad, 1 rad/s, p_s for every hydraulic entry), so the
pressure and Casimir forms are compared at matched tolerances (physics.md §7).

Everything an engine needs is checked here, once, for every engine (:func:`prepare_run`); the
engines (:mod:`hydropin.engines`) trust what they get. A single simulation is a batch of one.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import threading
import time
from typing import Any, NamedTuple

import numpy as np

from hydropin.cache import memo
from hydropin.engines import get_engine
from hydropin.engines.base import DEFAULT_DT, MAX_OUTPUT_BYTES, Engine, RunOptions, failure_message, fixed_grid
from hydropin.engines.integrators import FIXED_STEP_METHODS, SCIPY_METHODS
from hydropin.engines.reference import constant_force
from hydropin.errors import HydropinError, OptionError, SimulationError, SimulationInterrupted, StateError
from hydropin.model.robot import State
from hydropin.physics.hydraulics import rod_force
from hydropin.physics.inputs import Input, as_input
from hydropin.physics.kinematics import frame_id
from hydropin.physics.plant.elements import element_scale, sample_period
from hydropin.physics.representations import (
    REFERENCES,
    REPRESENTATIONS,
    Representation,
    convert_state,
    get_representation,
)
from hydropin.physics.schema import pack_params
from hydropin.progress import Progress
from hydropin.results.derived import trajectory
from hydropin.results.summary import summarize
from hydropin.results.trajectory import Trajectory, robot_metadata
from hydropin.results.validity import check_states, check_trajectory, summary_causes

__all__ = ["simulate", "prepare", "PreparedRun", "simulate_compiled",
           "initial_vector", "default_atol", "prepare_run", "make_representation",
           "METHODS", "DEFAULT_DT"]

COMPILED_ONLY_METHODS = ("ROS23",)
METHODS = SCIPY_METHODS + FIXED_STEP_METHODS + COMPILED_ONLY_METHODS
DEFAULT_MAX_STEPS = 50_000_000


def make_representation(robot, representation, casimir_reference: str = "mid", *,
                        what: str = "representation") -> Representation:
    """The representation object of a run (a name, a registered class's name, or an instance)."""
    if isinstance(representation, Representation):
        # An instance made for another design of the topology reads that design's numbers: rebind it.
        return representation if representation._robot is robot else representation.for_robot(robot)
    if not isinstance(representation, str) or representation not in REPRESENTATIONS:
        raise OptionError(f"unknown {what} {representation!r}; choose one of {sorted(REPRESENTATIONS)} "
                          "(or register your own with hydropin.representations.register).")
    # One instance per design and form (its key and the auto chooser's plan are kept with it).
    cls = REPRESENTATIONS[representation]
    return memo(robot, ("representation", representation, id(cls), casimir_reference),
                      lambda: get_representation(representation, robot, reference=casimir_reference))


def initial_vector(robot, x0: Any, representation, initial_representation="pressure",
                   casimir_reference: str = "mid") -> np.ndarray:
    """State vector of ``representation`` from a :class:`State` or a vector of ``initial_representation``."""
    rep = make_representation(robot, representation, casimir_reference)
    if isinstance(x0, State):
        # Checked and converted once per design and state (the State's numbers are the key).
        key = ("x0", rep.key(), *(None if a is None else np.asarray(a, float).tobytes()
                                 for a in (x0.q, x0.v, x0.p_cap, x0.p_head, x0.spool, x0.spool_rate, x0.p_supply)))
        return memo(robot, key, lambda: _state_vector(robot, x0, rep)).copy()
    src = make_representation(robot, initial_representation, casimir_reference, what="`initial_representation`")
    if isinstance(x0, np.ndarray) and x0.dtype == float and x0.shape == (robot.nx,):
        return memo(robot, ("x0", rep.key(), src.key(), x0.tobytes()),
                          lambda: _vector_state(robot, x0, src, rep)).copy()
    return _vector_state(robot, x0, src, rep)


def _state_vector(robot, x0: State, rep) -> np.ndarray:
    # every State is checked against the design it starts (once per design and numbers: initial_vector's memo)
    x0 = robot.state(x0.q, x0.v, x0.p_cap, x0.p_head, spool=x0.spool, spool_rate=x0.spool_rate, p_supply=x0.p_supply)
    return x0.vector(robot, rep)


def _vector_state(robot, x0, src, rep) -> np.ndarray:
    try:
        x = np.asarray(x0, dtype=float)
    except (TypeError, ValueError):
        raise StateError(f"`x0` must be a hydropin State or a vector of {robot.nx} numbers, "
                         f"got {type(x0).__name__}.") from None
    if x.shape != (robot.nx,):
        extra = robot.circuit.n_extra
        raise StateError(
            f"`x0` must have shape ({robot.nx},) = [q ({robot.nq}), v ({robot.nv}), 2 x {robot.m} hydraulic entries"
            + (f", {extra} circuit states ({', '.join(robot.circuit.state_names(robot.cylinder_names))})" if extra
               else "") + f"] for robot '{robot.name}', got shape {x.shape}."
        )
    if not np.all(np.isfinite(x)):
        raise StateError(f"`x0` must be finite; entries {np.flatnonzero(~np.isfinite(x)).tolist()} are not "
                         "(a NaN initial state, not a step-size problem).")
    n = robot.nq + robot.nv
    pc, ph = src.pressures_from_state(robot, x[:robot.nq], x[n:n + robot.m], x[n + robot.m:n + 2 * robot.m])
    robot.state(x[:robot.nq], x[robot.nq:n], pc, ph)  # checks the stroke and the pressures at q0
    if type(src) is type(rep) and src.options == rep.options:
        return x.copy()   # already in the run's representation: no round trip through pressures
    return convert_state(robot, x, src, rep)


def default_atol(robot, representation, rtol: float) -> np.ndarray:
    """Per-component absolute tolerance: rtol × (1 for q and v, p_s for hydraulic entries)."""
    rep = make_representation(robot, representation)
    return rtol * np.concatenate([np.ones(robot.nq + robot.nv), rep.scale(), element_scale(robot)])


def _positive(value, name: str, unit: str, allow_inf: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    val = float(value) if ok else float("nan")
    if not (val > 0 and (np.isfinite(val) or (allow_inf and val == np.inf))):
        raise OptionError(f"`{name}` must be a positive number{unit}, got {value!r}.")
    return val


def _check_choice(name: str, value, allowed) -> None:
    if not isinstance(value, str) or value not in allowed:
        raise OptionError(f"unknown {name} {value!r}; choose one of {list(allowed)}.")


def _output_bytes(robot, n_samples: int) -> int:
    """Bytes a run's outputs take: states plus the derived arrays of a Trajectory."""
    per_sample = robot.nx + 14 * robot.m + 3 * robot.nv + 20
    return 8 * n_samples * per_sample


def check_output_budget(robot, n_samples: int, *, grid_bytes: int = 0, designs: int = 1,
                        what: str | None = None, fix: str | None = None) -> None:
    """Refuse a run whose outputs (and a Python loop's grid) would exceed :data:`MAX_OUTPUT_BYTES`.

    Raises
    ------
    OptionError
        With the sizes, the budget and ``fix`` (default: the Python API's options).
    """
    need = designs * (_output_bytes(robot, int(n_samples)) + grid_bytes)
    if need > MAX_OUTPUT_BYTES:
        what = what or f"the requested output ({designs} x {int(n_samples)} samples)"
        fix = fix or "pass fewer `t_eval` samples, a larger `dt`, or a shorter `duration`"
        raise OptionError(f"{what} would take {need / 1e9:.3g} GB, more than the {MAX_OUTPUT_BYTES / 1e9:.3g} GB "
                          f"budget; {fix}.")


def prepare_run(robot, engine: Engine, rep: Representation, *, duration, method, rtol, atol, t_eval, dt,
                max_step, first_step, max_steps, inputs, external_force, external_force_frame,
                max_wall_time, progress=None, engine_options=None, designs=1, watch=None):
    """Check every option once for any engine; returns ``(RunOptions, constant force or None)``.

    Raises
    ------
    OptionError
        Naming the argument, what was expected and what to use instead.
    """
    engine_options = dict(engine_options or {})
    if robot.m == 0 and not engine.runs_without_cylinders:
        raise OptionError(f"robot '{robot.name}' has no cylinders; engine='{engine.name}' needs at least one "
                          "(use engine='reference' for the bare rigid-body model).")
    _check_choice("method", method, METHODS)
    if method not in engine.methods:
        other = "compiled" if engine.name == "reference" else "reference"
        raise OptionError(f"method {method!r} is not available on engine='{engine.name}' "
                          f"(it has {list(engine.methods)}); use engine='{other}'.")
    unknown = sorted(set(engine_options) - set(engine.option_names))
    if unknown:
        raise OptionError(f"unknown options {unknown} for the {engine.name} engine; "
                          f"known: {list(engine.option_names)}.")
    duration = _positive(duration, "duration", " of seconds")
    _positive(rtol, "rtol", "")
    max_step = _positive(max_step, "max_step", " of seconds", allow_inf=True)
    max_wall_time = _positive(max_wall_time, "max_wall_time", " of seconds", allow_inf=True)
    if max_steps is None:
        max_steps = DEFAULT_MAX_STEPS
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise OptionError(f"`max_steps` must be a positive integer, got {max_steps!r}.")
    if first_step is not None and not (_positive(first_step, "first_step", " of seconds") <= duration):
        raise OptionError(f"`first_step` must be None (automatic) or a number in (0, duration = {duration:g}] s, "
                          f"got {first_step!r}.")
    if atol is None:
        atol_v = memo(robot, ("atol", rep.key(), float(rtol)), lambda: default_atol(robot, rep, rtol))
    else:
        try:
            a = np.asarray(atol, dtype=float)
        except (TypeError, ValueError):
            a = np.full(1, np.nan)
        if a.shape not in ((), (robot.nx,)) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise OptionError(f"`atol` must be a positive scalar or a ({robot.nx},) array, got {atol!r}.")
        atol_v = np.broadcast_to(a, (robot.nx,)).copy()
    if dt is not None and not (_positive(dt, "dt", " of seconds") <= duration):
        raise OptionError(f"`dt` must be in (0, duration], got {dt!r}.")
    te = None
    if t_eval is not None:
        try:
            te = np.array(t_eval, dtype=float)   # a copy: a prepared run must not see the caller change it later
            te.flags.writeable = False
        except (TypeError, ValueError):
            raise OptionError("`t_eval` must be a 1-dimensional array of times [s].") from None
        if te.ndim != 1 or te.size == 0:
            raise OptionError("`t_eval` must be a non-empty 1-dimensional array of times [s].")
        if not np.all(np.isfinite(te)) or np.any(np.diff(te) < 0) or te[0] < 0 or te[-1] > duration * (1 + 1e-12):
            raise OptionError(f"`t_eval` must be finite, sorted and within [0, duration={duration}].")
    # Budgets: steps and output memory, known before anything is allocated.
    if method in FIXED_STEP_METHODS:
        n, h = fixed_grid(duration, dt)
        if n > max_steps:
            raise OptionError(f"{method} with dt = {h:.3g} s needs {n} steps for {duration:g} s, more than max_steps = "
                              f"{max_steps}; use a larger `dt`, a shorter `duration`, or raise `max_steps`.")
        n_out = n + 1 if te is None else te.size
        # A Python loop keeps every grid state and derivative, 2 x (n + 1, nx) numbers.
        grid = 16 * (n + 1) * robot.nx if engine.stores_grid else 0
    else:
        if np.isfinite(max_step) and duration / max_step > max_steps:
            raise OptionError(f"`max_step` = {max_step:.3g} s needs at least {duration / max_step:.3g} steps for "
                              f"{duration:g} s, more than max_steps = {max_steps}; use a larger `max_step`.")
        n_out = te.size if te is not None else 0
        grid = 0
    check_output_budget(robot, n_out, grid_bytes=grid, designs=designs)
    inp = as_input(inputs, robot.nu if robot.controller is not None else robot.m)
    if inp.kind == "callable" and not engine.callable_inputs:
        raise OptionError(f"engine='{engine.name}' cannot evaluate a Python callable input (it would run per step); "
                          "use hp.inputs.sine/step/sampled/piecewise_constant, or engine='reference'.")
    force_fn, d_const, frame = None, None, None
    if external_force is not None:
        if callable(external_force):
            if not engine.callable_force:
                raise OptionError(f"engine='{engine.name}' takes a constant `external_force` (3,) [N]; a callable "
                                  "d(t) needs engine='reference'.")
            force_fn = external_force
        else:
            d_const = constant_force(external_force)
        if (external_force_frame is not None and external_force_frame != robot.end_effector
                and not engine.any_force_frame):
            raise OptionError(f"engine='{engine.name}' applies `external_force` at the end effector "
                              f"('{robot.end_effector}') only; use engine='reference' for frame "
                              f"'{external_force_frame}'.")
        try:
            frame = frame_id(robot, external_force_frame)
        except HydropinError as exc:
            raise OptionError(f"`external_force`: {exc} Pass `external_force_frame=` a frame name.") from None
    opts = RunOptions(method=method, duration=duration, rtol=float(rtol), atol=atol_v, t_eval=te, dt=dt,
                      max_step=max_step, first_step=first_step, max_steps=int(max_steps), inputs=inp,
                      external_force=force_fn, external_force_frame=frame, progress=progress,
                      max_wall_time=max_wall_time, engine_options=engine_options, watch=watch)
    return opts, d_const


def simulate(robot, x0, duration: float = 1.0, inputs=None, *, representation="pressure",
             method: str = "RK45", rtol: float = 1e-8, atol=None, t_eval=None, dt: float | None = None,
             engine: str = "reference", initial_representation="pressure", external_force=None,
             casimir_reference: str = "mid", max_step: float = np.inf, progress: bool | None = False,
             external_force_frame: str | None = None, first_step: float | None = None,
             max_steps: int | None = None, max_wall_time: float = math.inf, raw: bool = False,
             warn: bool = True, accuracy: float | None = None, controller=None, environment=None,
             **engine_options):
    """Simulate a hydraulic robot.

    Parameters
    ----------
    robot : Robot
    x0 : State or (nx,) array
        Initial state: a :class:`State` (e.g. ``robot.rest_state(q)``), or a vector of
        ``initial_representation``.
    duration : float [s]
    inputs : Input, callable u(t[, x]), constant, or None
        Valve spool input [m]; None closes the valves.
    representation : str or Representation
        ``"pressure"``, ``"casimir"``, ``"reduced"``, a registered user form, or an instance.
    method : str
        A ``solve_ivp`` method, ``"RK4"`` / ``"ABM4"`` (fixed step ``dt``, default 1e-5 s),
        ``"ROS23"`` (Rosenbrock 2(3) with the exact Jacobian; compiled engine only), or ``"auto"``:
        the integrator and its step or tolerance chosen from the linearised stiffness and the
        input's bandwidth for a target ``accuracy`` (:func:`hydropin.simulation.auto.choose_method`: RK4 at the
        stability/accuracy-limited step for fast inputs, ROS23 for slow ones; ``rtol`` and ``dt``
        are then chosen, and the choice is in ``stats["auto_*"]``). The compiled engine runs RK4,
        ABM4, RK45, RK23 and ROS23 in generated C; the reference engine runs an auto choice of ROS23
        as Radau at the same tolerance.
    accuracy : float [rad], optional
        With ``method="auto"``: the target max |q error| over the run (default 1e-6 rad).
    rtol, atol : float, float or (nx,) array
        Tolerances of adaptive methods; ``atol=None`` uses :func:`default_atol`.
    t_eval : (N,) array [s], optional
        Output times; default: the solver's steps (adaptive) or every step (fixed).
    engine : {"reference", "compiled"}
    external_force : None, (3,) array or callable d(t) [N]
        World-frame force at the origin of ``external_force_frame``.
    external_force_frame : str, optional
        Any frame of the model (link, joint or operational frame); default the end effector.
    casimir_reference : {"mid", "area"}
        Reference volume of the Casimir forms (physics.md §3, errata 10).
    max_step, first_step : float [s]
        Largest and first step of adaptive methods (default: unlimited, automatic).
    max_steps : int, optional
        Step budget (default 5e7); the run stops with a message beyond it.
    max_wall_time : float [s]
        Wall-clock budget (default: none); Ctrl-C stops any engine within milliseconds.
    progress : bool or None
        One-line progress on stderr; None shows it when stderr is a terminal.
    raw : bool
        Return ``(t (N,), X (N, nx), stats dict)`` instead of a Trajectory.
    warn : bool
        Check the finished run's output samples and issue one :class:`~hydropin.errors.HydropinWarning`
        per cause (a cavitating or over-pressured chamber, a piston on its end stop, a cylinder
        through a dead point, a joint past its URDF limits; :mod:`hydropin.results.validity`). The compiled
        loop reduces what the check reads as it writes the samples, so it costs microseconds there
        (the samples are looked at only when a cause shows); the reference engine checks its
        samples (0.3-0.7 ms). False skips the check. ``raw=True`` runs are checked too.
    controller : hp.control.position(...) or hp.control.force(...), optional
        Closes the loop around the valves (both engines, in generated C on the compiled one); its
        targets replace ``inputs`` (which must then be None). Same as ``robot.with_controller(...)``.
        ``traj.u`` is then the command applied and ``traj.target`` the targets. A sampled
        controller's outputs default to its sample instants (adaptive methods) or the step grid.
    environment : load or list of loads, optional
        Springs, contacts, walls, ground (:mod:`hydropin.environment`); same as
        ``robot.with_environment(...)``.
    **engine_options
        Compiled engine: ``compiler`` (``"none"`` forces casadi's VM) and ``derived``
        (``"compiled"`` or ``"reference"``: how the derived quantities are computed).

    Returns
    -------
    Trajectory, or ``(t, X, stats)`` with ``raw=True``.

    Raises
    ------
    OptionError
        An invalid argument (a ValueError).
    SimulationError
        The run failed (a piston left its stroke, non-finite values, a budget ran out), naming
        when, which cylinder and the fix.
    """
    start = time.perf_counter()
    key = _setup_key(robot, x0, duration, inputs, representation, method, rtol, atol, t_eval, dt, engine,
                     initial_representation, external_force, casimir_reference, max_step, progress,
                     external_force_frame, first_step, max_steps, max_wall_time, warn, accuracy, controller,
                     environment, engine_options)
    hit = None if key is None else _SETUPS.get(key)
    if hit is not None and hit[0] is robot and hit[1] is inputs:
        setup = hit[2]
    else:
        setup = _setup(robot, x0, duration, inputs, representation=representation, method=method, rtol=rtol,
                       atol=atol, t_eval=t_eval, dt=dt, engine=engine, initial_representation=initial_representation,
                       external_force=external_force, casimir_reference=casimir_reference, max_step=max_step,
                       progress=progress, external_force_frame=external_force_frame, first_step=first_step,
                       max_steps=max_steps, max_wall_time=max_wall_time, warn=warn, accuracy=accuracy,
                       controller=controller, environment=environment, engine_options=engine_options)
        if key is not None:
            with _SETUPS_LOCK:     # simulate may run in several threads
                while len(_SETUPS) >= SETUP_MEMO:
                    _SETUPS.pop(next(iter(_SETUPS)))
                # the entry keeps the robot, the input and its parameters alive: the ids in the key stay theirs
                _SETUPS[key] = (robot, inputs, setup, None if inputs is None else tuple(inputs.params.values()))
    return _execute(setup, x0, raw=raw, warn=warn, start=start)


#: How many checked set-ups :func:`simulate` keeps (a loop calling it with the same arguments pays the
#: checks once, as a :class:`PreparedRun` does).
SETUP_MEMO = 8
_SETUPS: dict = {}
_SETUPS_LOCK = threading.Lock()


def _setup_key(robot, x0, duration, inputs, representation, method, rtol, atol, t_eval, dt, engine,
               initial_representation, external_force, casimir_reference, max_step, progress, external_force_frame,
               first_step, max_steps, max_wall_time, warn, accuracy, controller, environment,
               engine_options) -> tuple | None:
    """A key of everything :func:`_setup` reads, by value (arrays by their bytes, an input by its parameters'
    values: one changed in place gets a new key), or None when an argument cannot be keyed safely: a
    callable or an object a caller could change in place (a controller or loads, passed here or attached
    to the robot: their targets and numbers may be the caller's arrays), a representation instance, an
    input that is not a built-in one."""
    if controller is not None or environment is not None or callable(external_force) or progress not in (False, None):
        return None
    if robot.elements:
        return None
    if not (isinstance(representation, str) and isinstance(initial_representation, str)):
        return None
    if inputs is not None and (not isinstance(inputs, Input) or inputs.code is None):
        return None
    try:
        arrays = (_arg_key(atol), _arg_key(t_eval), _arg_key(external_force))
        options = tuple(sorted(engine_options.items())) if engine_options else ()
        values = (duration, method, rtol, dt, engine, representation, initial_representation, casimir_reference,
                  max_step, external_force_frame, first_step, max_steps, max_wall_time, warn, accuracy)
        # with their types: True == 1 == 1.0, but a bool duration is refused and 1.0 is not
        scalars = (values, tuple(map(type, values)))
        hash((options, scalars))
        # method="auto" reads x0: one setup per initial state
        state = _state_key(x0) if method == "auto" else None
    except (TypeError, ValueError, HydropinError):   # an argument _setup will refuse, by name
        return None
    return (id(robot), id(inputs), None if inputs is None else inputs._token(robot.m), arrays, options, scalars,
            state)


def _arg_key(a) -> Any:
    """A hashable image of an argument by value: a number as a float (its object may be freed and its id
    reused), an array or a list by its shape and bytes."""
    if a is None or isinstance(a, (str, bool)):
        return a
    if isinstance(a, (int, float, np.integer, np.floating)):
        return ("number", float(a))
    arr = np.asarray(a, dtype=float)
    return (arr.shape, arr.tobytes())


class _Setup(NamedTuple):   # a tuple: built on every hp.simulate call, where a frozen dataclass costs microseconds
    """Everything a run needs that does not change with x0 (once checked): what :func:`simulate` prepares and
    :class:`PreparedRun` keeps between calls."""

    robot: Any
    eng: Engine
    rep: Representation
    opts: RunOptions
    P: np.ndarray
    derived: str
    method: str
    rtol: float
    dt: Any
    atol: Any
    auto: Any             # the auto choice's stats entries, or None
    external_force: Any
    initial_representation: Any
    casimir_reference: str
    progress: Any
    run: Any              # eng.bind(robot, rep, P, opts): the engine's run from X0, its set-up done once


def _setup(robot, x0, duration, inputs, *, representation, method, rtol, atol, t_eval, dt, engine,
           initial_representation, external_force, casimir_reference, max_step, progress, external_force_frame,
           first_step, max_steps, max_wall_time, warn, accuracy, controller, environment, engine_options) -> _Setup:
    """Check the options and build the run of :func:`simulate` (x0 is read only by a controller's targets and by
    ``method="auto"``)."""
    eng = get_engine(engine)
    _check_choice("casimir_reference", casimir_reference, REFERENCES)
    if environment is not None:
        robot = robot.with_environment(environment)
    if controller is not None:
        robot = robot.with_controller(controller)
    rep = make_representation(robot, representation, casimir_reference)
    ctrl = robot.controller
    if ctrl is not None:
        if inputs is not None:
            raise OptionError(f"robot '{robot.name}' runs under a {ctrl.kind} controller: its targets are the input; "
                              "pass `inputs=None` (a feed-forward belongs in the controller's `feedforward`).")
        y_ctrl = initial_vector(robot, x0, rep, initial_representation, casimir_reference)
        inputs = ctrl.target_input(robot, measured_channels(robot, rep, y_ctrl))
        period = sample_period(robot)
        if period and t_eval is None:   # a hybrid system: outputs where the state is defined at the jumps
            t_eval = _sampled_grid(duration, period, method, dt)
    if not isinstance(initial_representation, Representation):
        _check_choice("`initial_representation`", initial_representation, sorted(REPRESENTATIONS))
    auto = None
    if method == "auto":
        auto = _auto_choice(robot, eng, rep, x0, initial_representation, casimir_reference, duration, inputs,
                            external_force, dt, accuracy)
        method, rtol, dt = auto.method, (auto.rtol if auto.rtol is not None else rtol), auto.dt
        if method == "ROS23" and "ROS23" not in eng.methods:
            method = "Radau"      # the reference engine's L-stable implicit method, at the same tolerance
    elif accuracy is not None:
        raise OptionError(f"`accuracy` is the target of method='auto'; with method={method!r} set `rtol` or `dt` "
                          "instead, or pass method='auto'.")
    opts, d_const = prepare_run(
        robot, eng, rep, duration=duration, method=method, rtol=rtol, atol=atol, t_eval=t_eval, dt=dt,
        max_step=max_step, first_step=first_step, max_steps=max_steps, inputs=inputs, external_force=external_force,
        external_force_frame=external_force_frame, max_wall_time=max_wall_time, engine_options=engine_options,
        watch="check" if warn else None)   # the loop reduces what the validity checks read (hydropin.results.summary)
    # An engine option (the reference engine refuses it in prepare_run): how derived quantities are computed.
    derived = opts.engine_options.get("derived", "compiled")
    if derived not in ("compiled", "reference"):
        raise OptionError(f"`derived` must be 'compiled' or 'reference', got {derived!r}.")
    # The input as it is now, for the loop and the derived arrays alike: a caller may change it later (also
    # between the calls of a prepared run).
    opts = dataclasses.replace(opts, inputs=opts.inputs.snapshot())
    auto_stats = None if auto is None else {**auto.as_stats(), "requested_method": "auto",
                                            "auto_accuracy": 1e-6 if accuracy is None else accuracy}
    P = _packed(robot, d_const)
    return _Setup(robot, eng, rep, opts, P, derived, method, rtol, dt, atol, auto_stats, external_force,
                  initial_representation, casimir_reference, progress, eng.bind(robot, rep, P[None, :], opts))


def _execute(setup: _Setup, x0, *, raw: bool, warn: bool, start: float):
    """One run of a checked setup from ``x0``: the engine's loop, the validity checks, the Trajectory."""
    robot, eng, rep, opts, P, method = setup.robot, setup.eng, setup.rep, setup.opts, setup.P, setup.method
    y0 = initial_vector(robot, x0, rep, setup.initial_representation, setup.casimir_reference)
    bar = None if setup.progress is False else Progress(f"simulate {robot.name} [{rep.name}, {method}]",
                                                        opts.duration, setup.progress, unit="s")
    if bar is None or not bar.enabled:
        run = setup.run(y0[None, :])      # the engine's set-up was done once, in _setup
    else:
        try:
            run = eng.run(robot, rep, y0[None, :], P[None, :], dataclasses.replace(opts, progress=bar))
        finally:
            bar.close()
    st = run.stats[0]
    if not st.ok:
        cls = SimulationInterrupted if st.status == -7 else SimulationError
        raise cls(failure_message(robot, method, eng.name, st))
    t = run.t[0] if isinstance(run.t, list) else run.t
    X = run.X[0]
    atol = setup.atol
    stats = {"engine": eng.name, "method": method, "representation": rep.name, "rtol": setup.rtol,
             "atol": None if atol is None else np.asarray(atol).tolist(), "rhs_count": st.rhs_count,
             "steps": st.steps, "rejected_steps": st.rejected_steps, "jacobian_count": st.jacobian_count,
             "wall_time": run.wall_time, "duration": opts.duration, **run.info}
    if method in FIXED_STEP_METHODS:
        stats["dt"] = fixed_grid(opts.duration, setup.dt)[1]
    if setup.auto is not None:
        stats.update(setup.auto)     # the choice's stats entries, made once in _setup
    check = None if run.summary is None else run.summary[0]   # the loop's reductions: a summary table
    if raw:
        if warn and (check is None or summary_causes(robot, check)):
            check_states(robot, rep, t, X)
        stats["call_time"] = time.perf_counter() - start
        return t, X, stats

    frozen = opts        # the derived arrays, computed later, read the input snapshot of _setup
    external_force = setup.external_force
    force = external_force if external_force is None or callable(external_force) else np.array(external_force)
    derived = setup.derived

    def derive():   # (Trajectory, moment arms G or None)
        return trajectory(robot, rep, t, X, P, frozen, stats, engine=eng.name, derived=derived, external_force=force)

    traj = Trajectory.deferred(t, X, robot.nq, robot.nv, rep.name, stats, derive, lambda: robot_metadata(robot),
                                   summary=lambda tr: summarize(robot, tr))
    if warn:
        if check is None:      # an engine without the loop's reductions: the samples, from the states
            check_states(robot, rep, t, X)
        elif summary_causes(robot, check):   # rare: the messages need the samples
            _ = traj.x   # computes the derived arrays, with the moment arms
            check_trajectory(robot, traj, G=traj.moment_arms)
    # wall_time is the time loop alone; call_time the whole call (checks included) [s]. The derived
    # arrays are computed on first access, outside call_time.
    stats["call_time"] = time.perf_counter() - start
    return traj


class PreparedRun:
    """A simulation checked and built once, run from many initial states: ``run = hp.prepare(robot, 1.0, inputs,
    **options)``, then ``run(x0)`` returns what ``hp.simulate(robot, x0, 1.0, inputs, **options)`` returns.

    The options, the kernel, the packed parameters and the input are set up in :func:`prepare`; a call runs the
    loop, the validity checks and builds the Trajectory only, so repeated runs (rollouts, Monte-Carlo over
    initial states, a receding-horizon loop) pay the Python around the loop once. A controller's targets and
    ``method="auto"`` depend on x0: such runs keep one setup per initial state, for the last
    :data:`PREPARED_STATES` distinct ones (the same x0 again reuses its setup exactly; ``run.prepared`` is
    then False; the options are checked at prepare time on the robot's rest state). The input is used as it
    was when the run was prepared: change it and prepare again.
    """

    def __init__(self, robot, duration: float, inputs, options: dict) -> None:
        self._raw = bool(options.pop("raw", False))
        self._warn = bool(options.pop("warn", True))
        self._args = (robot, duration, inputs)
        self._options = options
        dynamic = (options.get("method", "RK45") == "auto" or robot.controller is not None
                   or options.get("controller") is not None)
        engine_options = {k: options.pop(k) for k in list(options) if k not in _SIMULATE_OPTIONS}
        self._engine_options = engine_options
        self._by_state: dict = {}
        self._setup = None if dynamic else self._build(None)
        if dynamic:
            # Checked now, as a static run is: the setup at the robot's rest state (kept: a common start)
            try:
                probe = (robot if options.get("controller") is None
                         else robot.with_controller(options["controller"])).rest_state(strict=False)
            except HydropinError:
                probe = None   # no rest state to check at (e.g. a floating base off the ground): the first call checks
            if probe is not None:
                self._setup_for(probe)

    def _build(self, x0) -> _Setup:
        robot, duration, inputs = self._args
        return _setup(robot, x0, duration, inputs, warn=self._warn, engine_options=self._engine_options,
                      **{**_SIMULATE_DEFAULTS, **self._options})

    def _setup_for(self, x0) -> _Setup:
        """The setup of a run whose set-up reads x0 (a controller, method="auto"): one per distinct x0."""
        key = _state_key(x0)
        setup = self._by_state.pop(key, None)
        if setup is None:
            setup = self._build(x0)
            while len(self._by_state) >= PREPARED_STATES:
                self._by_state.pop(next(iter(self._by_state)))
        self._by_state[key] = setup        # most recent last
        return setup

    @property
    def prepared(self) -> bool:
        """True when the setup is kept between calls (no controller, no ``method="auto"``)."""
        return self._setup is not None

    def __call__(self, x0):
        """Run from ``x0`` (a State or a vector of ``initial_representation``); see :func:`simulate`."""
        start = time.perf_counter()
        setup = self._setup if self._setup is not None else self._setup_for(x0)
        return _execute(setup, x0, raw=self._raw, warn=self._warn, start=start)


_STATE_FIELDS = tuple(f.name for f in dataclasses.fields(State))   # (dataclasses.fields costs µs per call)
#: How many initial states a :class:`PreparedRun` keeps a setup for when its setup reads x0.
PREPARED_STATES = 8


def _state_key(x0) -> tuple:
    """An exact, hashable image of an initial state (a State's arrays, or a vector)."""
    if isinstance(x0, State):
        return ("state",) + tuple(None if (a := getattr(x0, name)) is None else np.asarray(a, dtype=float).tobytes()
                                  for name in _STATE_FIELDS)
    try:
        return ("vector", np.asarray(x0, dtype=float).tobytes())
    except (TypeError, ValueError):
        raise StateError(f"an initial state must be a State or a vector of numbers, got {type(x0).__name__}.") from None


def prepare(robot, duration: float = 1.0, inputs=None, **options) -> PreparedRun:
    """Check and build a simulation once for many runs: ``prepare(robot, duration, inputs, **options)(x0)``
    equals ``simulate(robot, x0, duration, inputs, **options)`` (same options, same result, same errors at
    prepare time instead of at the first call), with the Python set-up paid once (:class:`PreparedRun`)."""
    unknown = sorted(set(options) - set(_SIMULATE_OPTIONS) - {"raw", "warn", "compiler", "derived"})
    if unknown:
        raise OptionError(f"prepare: unknown options {unknown}; it takes hp.simulate's options.")
    return PreparedRun(robot, duration, inputs, dict(options))


#: simulate's keyword options (but raw and warn) and their defaults, for :func:`prepare`: read from its signature,
#: so the two cannot drift apart.
_SIMULATE_DEFAULTS = {k: p.default for k, p in inspect.signature(simulate).parameters.items()
                      if p.kind is inspect.Parameter.KEYWORD_ONLY and k not in ("raw", "warn")}
_SIMULATE_OPTIONS = tuple(_SIMULATE_DEFAULTS)


def measured_channels(robot, rep, y0: np.ndarray) -> dict:
    """What a controller measures at the state vector ``y0``: ``joint`` q (nq,), ``cylinder`` x (m,) [m],
    ``force`` A+p+ − A−p− (m,) [N] and ``torque`` Gᵀ f (nv,) [N·m] (the targets' default start)."""
    from hydropin.physics.kinematics import cylinder_kinematics

    q = y0[:robot.nq]
    n, m = robot.nq + robot.nv, robot.m
    kin = cylinder_kinematics(robot, q)
    pc, ph = rep.pressures_from_state(robot, q, y0[n:n + m], y0[n + m:n + 2 * m])
    f = rod_force(robot.params, pc, ph)
    return {"joint": q, "cylinder": kin.x, "force": f, "torque": kin.G.T @ f}


def _sampled_grid(duration, period: float, method: str, dt) -> np.ndarray:
    """Default outputs of a sampled controller's run: the step grid (fixed steps), else its sample instants."""
    T = _positive(duration, "duration", " of seconds")
    if method in FIXED_STEP_METHODS:
        n, h = fixed_grid(T, dt)
        return h * np.arange(n + 1)
    k = np.arange(int(np.ceil(T / period - 1e-9)))
    return np.append(k * period, T)


def _packed(robot, d: np.ndarray | None) -> np.ndarray:
    """The design's packed parameters with the constant end-effector force ``d`` [N] (memoised)."""
    return memo(robot, ("params", None if d is None else d.tobytes()), lambda: pack_params(robot, external_force=d))


def _auto_choice(robot, eng, rep, x0, initial_representation, casimir_reference, duration, inputs, external_force,
                 dt, accuracy):
    """:func:`hydropin.simulation.auto.choose_method` for one run (its arguments checked as a run checks them)."""
    from hydropin.simulation.auto import choose_method  # only runs with method="auto" load the chooser

    if dt is not None:
        raise OptionError("method='auto' chooses the step itself; drop `dt`, or pick a fixed method "
                          "(method='RK4', dt=...).")
    if external_force is not None and callable(external_force):
        raise OptionError("method='auto' linearises a constant external force only; pass a fixed method for a "
                          "time-varying `external_force`.")
    duration = _positive(duration, "duration", " of seconds")
    inp = as_input(inputs, robot.nu if robot.controller is not None else robot.m)   # a controller: its targets
    if inp.kind == "callable":
        raise OptionError("method='auto' needs an input it can analyse (hp.inputs.sine/step/sampled/"
                          "piecewise_constant or None), not a Python callable; pass a fixed method.")
    y0 = initial_vector(robot, x0, rep, initial_representation, casimir_reference)
    P = _packed(robot, None if external_force is None else constant_force(external_force))
    return choose_method(robot, rep, y0, P, inp, duration, 1e-6 if accuracy is None else accuracy,
                         engine=eng.name)


def simulate_compiled(robot, x0, *, duration: float, inputs=None, representation: str = "pressure", **options: Any):
    """``hp.simulate(..., engine="compiled")`` with ``x0`` a state vector of ``representation``.

    Kept for scripts written before the engine interface; every keyword of :func:`hydropin.simulation.simulate`
    is accepted (``raw=True`` returns ``(t, X, stats)``).
    """
    options.setdefault("initial_representation", representation)
    return simulate(robot, x0, duration, inputs, representation=representation, engine="compiled", **options)
