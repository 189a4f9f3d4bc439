"""What every run is set up from, checked once for every engine: the engine ``"auto"`` stands for, the
representation, the initial vector, the tolerances, the budgets and the engine's :class:`RunOptions`.

The engines (:mod:`hydropin.engines`) trust what they get from here. :class:`hydropin.Simulator` and
:func:`hydropin.simulate_batch` both set their runs up with these functions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hydropin.cache import Cache, memo
from hydropin.engines import ENGINES, get_engine, resolve_engine
from hydropin.engines.base import MAX_OUTPUT_BYTES, Engine, RunOptions, fixed_grid
from hydropin.engines.integrators import FIXED_STEP_METHODS
from hydropin.engines.reference import constant_force
from hydropin.errors import HydropinError, OptionError, StateError, warn
from hydropin.model.ownership import check_model
from hydropin.model.robot import State
from hydropin.physics.hydraulics import rod_force
from hydropin.physics.inputs import Callback, Input, as_input
from hydropin.physics.kinematics import frame_id
from hydropin.physics.plant.elements import element_scale, sample_period
from hydropin.physics.representations import (
    REPRESENTATIONS,
    Representation,
    convert_state,
    get_representation,
)
from hydropin.physics.schema import pack_params
from hydropin.simulation.options import DEFAULT_MAX_STEPS, METHODS, check_choice, positive

__all__ = ["make_representation", "initial_vector", "default_atol", "check_output_budget", "prepare_run",
           "choose_engine", "compiled_refusal", "measured_channels", "sampled_grid", "check_sample_instants",
           "check_spool_command", "PLAUSIBLE_SPOOL", "packed_params", "input_of"]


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
    return memo(robot, ("representation", representation, cls, casimir_reference),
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


def _output_bytes(robot, n_samples: int) -> int:
    """Bytes a run's outputs take: states plus the derived arrays of a Trajectory."""
    per_sample = robot.nx + 14 * robot.m + 3 * robot.nv + 20
    return 8 * n_samples * per_sample


def check_output_budget(robot, n_samples: int, *, grid_bytes: int = 0, designs: int = 1,
                        what: str | None = None, fix: str | None = None, budget: float = MAX_OUTPUT_BYTES) -> None:
    """Refuse a run whose outputs (and a Python loop's grid) would exceed ``budget`` bytes.

    Raises
    ------
    OptionError
        With the sizes, the budget and ``fix`` (default: the Python API's options).
    """
    need = designs * (_output_bytes(robot, int(n_samples)) + grid_bytes)
    if need > budget:
        what = what or f"the requested output ({designs} x {int(n_samples)} samples)"
        fix = fix or "pass fewer `t_eval` samples, a larger `dt`, or a shorter `duration`"
        raise OptionError(f"{what} would take {need / 1e9:.3g} GB, more than the {budget / 1e9:.3g} GB "
                          f"budget; {fix}.")


# ------------------------------------------------------------------------------------------ the engine
#: Whether casadi can be imported (what "auto" needs for the compiled engine), asked once.
_CASADI = Cache("simulation.casadi", maxsize=1)


def compiled_refusal(robot, *, method: str, inputs, external_force, external_force_frame,
                     compiler: str | None = None) -> str | None:
    """Why the compiled engine cannot run this, or None when it can (what ``engine="auto"`` asks).

    The compiled engine needs casadi, at least one cylinder, one of its methods, an input law it has in C
    (not a Python callable), a constant force at the end effector, joints it can generate code for, and a
    C compiler for a sampled controller.
    """
    eng = ENGINES["compiled"]
    if _CASADI.get("compiled", lambda: resolve_engine("auto")) != "compiled":
        return "casadi is not installed"
    if robot.m == 0 and not eng.runs_without_cylinders:
        return "the robot has no cylinders"
    if method != "auto" and method not in eng.methods:
        return f"method {method!r} is not one of its methods"
    if inputs is not None and not isinstance(inputs, Input) and callable(inputs):
        return "a Python callable input"
    if isinstance(inputs, Input) and (isinstance(inputs, Callback) or inputs.code is None):
        return f"a {inputs.kind!r} input"
    if external_force is not None:
        if callable(external_force) and not eng.callable_force:
            return "a callable external force"
        if (external_force_frame is not None and external_force_frame != robot.end_effector
                and not eng.any_force_frame):
            return f"a force at frame {external_force_frame!r}"
    if not memo(robot, ("compiled_joints",), lambda: _joints_compile(robot)):
        return "a joint the code generator does not handle"
    if sample_period(robot):
        from hydropin.engines.compiled.codegen import find_compiler

        if compiler == "none" or (compiler is None and find_compiler() is None):
            return "a sampled controller without a C compiler"
    return None


def _joints_compile(robot) -> bool:
    from hydropin.engines.compiled.symbolic import joint_table

    try:
        joint_table(robot.model)
    except HydropinError:
        return False
    return True


def choose_engine(name: str, robot, *, method: str, inputs, external_force, external_force_frame,
                  compiler: str | None = None) -> Engine:
    """The engine of a run: ``name``, or for ``"auto"`` the compiled engine unless :func:`compiled_refusal`
    gives a reason, then the reference engine."""
    if name != "auto":
        return get_engine(name)
    why = compiled_refusal(robot, method=method, inputs=inputs, external_force=external_force,
                           external_force_frame=external_force_frame, compiler=compiler)
    return ENGINES["reference"] if why else ENGINES["compiled"]


# ------------------------------------------------------------------------------------------ the options
def prepare_run(robot, engine: Engine, rep: Representation, *, duration, method, rtol, atol, t_eval, dt,
                max_step, first_step, max_steps, inputs, external_force, external_force_frame,
                max_wall_time, progress=None, engine_options=None, designs=1, watch=None,
                max_output_bytes=MAX_OUTPUT_BYTES):
    """Check every option once for any engine; returns ``(RunOptions, constant force or None)``.

    Raises
    ------
    OptionError
        Naming the argument, what was expected and what to use instead.
    """
    engine_options = dict(engine_options or {})
    check_model(robot, "a run's set-up")   # a model edited in place would give each engine another answer
    if robot.m == 0 and not engine.runs_without_cylinders:
        raise OptionError(f"robot '{robot.name}' has no cylinders; engine='{engine.name}' needs at least one "
                          "(use engine='reference' for the bare rigid-body model).")
    check_choice("method", method, METHODS)
    if method not in engine.methods:
        other = "compiled" if engine.name == "reference" else "reference"
        raise OptionError(f"method {method!r} is not available on engine='{engine.name}' "
                          f"(it has {list(engine.methods)}); use engine='{other}'.")
    unknown = sorted(set(engine_options) - set(engine.option_names))
    if unknown:
        raise OptionError(f"unknown options {unknown} for the {engine.name} engine; "
                          f"known: {list(engine.option_names)}.")
    duration = positive(duration, "duration", " of seconds")
    positive(rtol, "rtol", "")
    max_step = positive(max_step, "max_step", " of seconds", allow_inf=True)
    max_wall_time = positive(max_wall_time, "max_wall_time", " of seconds", allow_inf=True)
    if max_steps is None:
        max_steps = DEFAULT_MAX_STEPS
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise OptionError(f"`max_steps` must be a positive integer, got {max_steps!r}.")
    if first_step is not None and not (positive(first_step, "first_step", " of seconds") <= duration):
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
    if dt is not None and not (positive(dt, "dt", " of seconds") <= duration):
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
    check_output_budget(robot, n_out, grid_bytes=grid, designs=designs, budget=max_output_bytes)
    period = sample_period(robot)
    if period:
        check_sample_instants(duration, period, max_steps)
    inp = input_of(robot, inputs)
    if robot.controller is None:
        check_spool_command(robot, inp, duration)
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


#: Largest spool travel of real servo and proportional valves [m] (a few mm; schema's spool_limit: 1e-4 to
#: 1e-2 m). A command beyond it (and beyond the cylinder's `spool_limit`) is a unit mistake, or a valve wide
#: open that drives the pistons into their stops.
PLAUSIBLE_SPOOL = 0.01


def check_spool_command(robot, inp: Input, duration: float) -> None:
    """Warn (a :class:`hydropin.errors.HydropinWarning`) when a valve command exceeds :data:`PLAUSIBLE_SPOOL`
    on a cylinder whose ``spool_limit`` does not clip it, naming the cylinder and the largest command [m]."""
    if robot.m == 0 or inp.kind == "callable" or inp.kind == "zero":
        return
    try:
        peak = inp.peak(duration)
    except (HydropinError, TypeError, ValueError, AttributeError):   # a user's Input subclass: no warning
        return
    peak = np.broadcast_to(peak, (robot.m,))
    limit = np.asarray(robot.params.spool_limit, dtype=float)
    bad = np.flatnonzero((np.minimum(peak, limit) > PLAUSIBLE_SPOOL) & np.isfinite(peak))
    if bad.size:
        i = int(bad[np.argmax(peak[bad])])
        warn(f"the valve command reaches {peak[i]:.4g} m on cylinder '{robot.cylinders[i].name}'"
                      + (f" and {bad.size - 1} other(s)" if bad.size > 1 else "")
                      + f", beyond any plausible spool travel ({PLAUSIBLE_SPOOL:g} m; valve commands are spool "
                      "positions in metres): the valve is wide open and drives the pistons into their stops. If "
                      "meant, set the cylinder's `spool_limit`, or scale the input to millimetres (e.g. 1e-3).")


def input_of(robot, inputs) -> Input:
    """The run's input bound to the robot: its valve commands (m), or under a controller its targets (nu)."""
    return as_input(inputs, robot.nu if robot.controller is not None else robot.m)


# ------------------------------------------------------------------------------------------ helpers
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


def check_sample_instants(duration: float, period: float, max_steps) -> int:
    """The number of sample instants of a sampled controller's run, refused beyond ``max_steps`` (each
    instant is at least one step of the loop).

    Raises
    ------
    OptionError
        Naming the rate, the instants and the fix.
    """
    budget = DEFAULT_MAX_STEPS if max_steps is None else max_steps
    n = math.ceil(duration / period - 1e-9)
    if n > budget:
        raise OptionError(f"the sampled controller at {1.0 / period:.4g} Hz has {n:.4g} sample instants in "
                          f"{duration:g} s, more than max_steps = {budget} (each instant is a step); lower the "
                          "controller's `rate`, shorten `duration`, or raise `max_steps`.")
    return n


def sampled_grid(duration, period: float, method: str, dt, max_steps=None) -> np.ndarray:
    """Default outputs of a sampled controller's run: the step grid (fixed steps), else its sample instants
    (at most ``max_steps``, :func:`check_sample_instants`)."""
    T = positive(duration, "duration", " of seconds")
    check_sample_instants(T, period, max_steps)
    if method in FIXED_STEP_METHODS:
        n, h = fixed_grid(T, dt)
        return h * np.arange(n + 1)
    k = np.arange(int(np.ceil(T / period - 1e-9)))
    return np.append(k * period, T)


def packed_params(robot, d: np.ndarray | None) -> np.ndarray:
    """The design's packed parameters with the constant end-effector force ``d`` [N] (kept per design)."""
    return memo(robot, ("params", None if d is None else d.tobytes()), lambda: pack_params(robot, external_force=d))
