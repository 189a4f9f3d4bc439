"""``hp.simulate`` and ``hp.prepare``: one run, or one run set up for many starts, through a :class:`Simulator`.

Methods: every scipy ``solve_ivp`` method (RK45, RK23, DOP853, Radau, BDF, LSODA) and the
fixed-step RK4 and ABM4 (PECE, the paper's) on the reference engine; RK4, ABM4, RK45, RK23 and
ROS23 in generated C on the compiled engine. Default absolute tolerances are per component,
``rtol`` times a typical magnitude (1 rad, 1 rad/s, p_s for every hydraulic entry), so the
pressure and Casimir forms are compared at matched tolerances (physics.md §7).

The options are :class:`~hydropin.simulation.options.SimOptions` fields, given as keywords (or as one
``options=``); everything an engine needs is checked once, for every engine
(:mod:`hydropin.simulation.preparation`). A single simulation is a batch of one.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

from hydropin.cache import Cache
from hydropin.engines.base import DEFAULT_DT
from hydropin.errors import OptionError
from hydropin.simulation.options import FIELDS, METHODS, SimOptions, value_key
from hydropin.simulation.preparation import (
    check_output_budget,
    default_atol,
    initial_vector,
    make_representation,
    measured_channels,
    prepare_run,
)
from hydropin.simulation.simulator import (
    PREPARED_STATES,
    RAW_DEPRECATED,
    PreparedRun,
    Simulator,
    execute,
    options_keyable,
    run_key,
)

__all__ = ["simulate", "prepare", "PreparedRun", "simulate_compiled", "initial_vector", "default_atol", "prepare_run",
           "make_representation", "measured_channels", "check_output_budget", "METHODS", "DEFAULT_DT",
           "SETUP_MEMO", "PREPARED_STATES"]

#: How many checked set-ups :func:`simulate` keeps (a loop calling it with equal arguments pays the
#: checks once, as a :class:`PreparedRun` does).
SETUP_MEMO = 8
#: ``hp.simulate``'s kept set-ups, by value: (robot, options, what the run reads) -> RunSetup.
SETUPS = Cache("simulation.simulate", SETUP_MEMO)


def simulate(robot, x0, duration: float = 1.0, inputs=None, *, options: SimOptions | None = None,
             controller=None, environment=None, external_force=None, external_force_frame: str | None = None,
             raw: bool = False, **option_values: Any):
    """Simulate a hydraulic robot: ``hp.Simulator(robot, options, **option_values).run(x0, duration, inputs)``.

    Parameters
    ----------
    robot : Robot
    x0 : State or (nx,) array
        Initial state: a :class:`State` (e.g. ``robot.rest_state(q)``), or a vector of
        ``initial_representation``.
    duration : float [s]
    inputs : Input, callable u(t[, x]), constant, or None
        Valve spool input [m]; None closes the valves.
    options : SimOptions, optional
        The run options; keywords below change them.
    controller, environment, external_force, external_force_frame :
        See :meth:`hydropin.Simulator.run`.
    **option_values
        Fields of :class:`~hydropin.simulation.options.SimOptions`, each with one documented default:
        ``engine`` ("auto"), ``method`` ("RK45"), ``rtol`` (1e-8), ``atol``, ``dt``, ``accuracy``,
        ``representation`` ("pressure"), ``initial_representation``, ``casimir_reference``, ``t_eval``,
        ``max_step``, ``first_step``, ``max_steps``, ``max_wall_time``, ``max_output_bytes``,
        ``progress`` (None: on a terminal, after 2 s), ``warn`` (True), ``compiler``, ``derived``.
    raw : bool
        Deprecated: ``(t (N,), X (N, nx), stats dict)`` instead of the Trajectory, which gives the same
        arrays (``traj.t``, ``traj.states``, ``traj.stats``) at no cost.

    Returns
    -------
    Trajectory
        A lazy Trajectory (its derived arrays are computed on first access).

    Raises
    ------
    OptionError
        An invalid argument (a ValueError).
    SimulationError
        The run failed (a piston left its stroke, non-finite values, a budget ran out), naming when,
        which cylinder and the fix.

    Notes
    -----
    The last :data:`SETUP_MEMO` set-ups are kept by value (the options, the input's kind and numbers, the
    duration, the force, and x0 where the set-up reads it): a loop calling ``simulate`` with equal
    arguments, an input built afresh in the loop included, pays the checks once.
    """
    start = time.perf_counter()
    if raw:
        warnings.warn(RAW_DEPRECATED, DeprecationWarning, stacklevel=2)
    return _simulate(robot, x0, duration, inputs, options, controller, environment, external_force,
                     external_force_frame, raw, option_values, start)


def _simulate(robot, x0, duration, inputs, options, controller, environment, external_force, external_force_frame,
              raw, option_values, start):
    key = None if controller is not None or environment is not None else _call_key(
        robot, x0, duration, inputs, external_force, external_force_frame, options, option_values)
    if key is None:
        setup = _build(robot, options, option_values, x0, duration, inputs, controller, environment,
                       external_force, external_force_frame)
        return execute(setup, x0, raw=raw, start=start)
    with_start = key[-1][-1] is not None   # run_key's last entry: the start's key, where the set-up reads it
    setup, y0 = SETUPS.get(key, _build_kept, robot, options, option_values, x0, duration, inputs, external_force,
                           external_force_frame, with_start)
    return execute(setup, x0, raw=raw, start=start, y0=None if y0 is None else y0.copy())


def _build_kept(robot, options, option_values, x0, duration, inputs, external_force, external_force_frame,
                with_start: bool):
    """A set-up to keep, with the start vector when the key holds the start (the call's own copy is taken)."""
    setup = _build(robot, options, option_values, x0, duration, inputs, None, None, external_force,
                   external_force_frame)
    if not with_start:
        return setup, None
    y0 = initial_vector(robot, x0, setup.rep, setup.initial_representation, setup.casimir_reference)
    y0.flags.writeable = False
    return setup, y0


def _build(robot, options, option_values, x0, duration, inputs, controller, environment, external_force,
           external_force_frame):
    sim = Simulator.for_run(robot, options, **option_values)
    return sim.setup(x0, duration, inputs, controller=controller, environment=environment,
                     external_force=external_force, external_force_frame=external_force_frame)


def _call_key(robot, x0, duration, inputs, external_force, external_force_frame, options, option_values: dict):
    """The key of a call's set-up by value, or None when it cannot be kept (:func:`run_key`)."""
    if not options_keyable(option_values) or (options is not None and not options_keyable(options)):
        return None
    try:
        opts = (*option_values, *map(value_key, option_values.values()))   # the names in the caller's order
        base = None if options is None else options.key()
    except (TypeError, ValueError, OverflowError):
        return None
    method = option_values.get("method", "RK45" if options is None else options.method)
    run = run_key(robot, x0, duration, inputs, external_force, external_force_frame, dynamic=method == "auto")
    return None if run is None else (robot, base, opts, run)


def prepare(robot, duration: float = 1.0, inputs=None, **options) -> PreparedRun:
    """Check and build a simulation once for many runs: ``prepare(robot, duration, inputs, **options)(x0)``
    equals ``simulate(robot, x0, duration, inputs, **options)`` (same options, same result, same errors at
    prepare time instead of at the first call), with the Python set-up paid once (:class:`PreparedRun`).

    ``options`` are :func:`simulate`'s keywords: the :class:`SimOptions` fields (or ``options=``), ``controller``,
    ``environment``, ``external_force``, ``external_force_frame`` and ``raw``.
    """
    run_args = {k: options.pop(k) for k in _RUN_ARGUMENTS if k in options}
    unknown = sorted(set(options) - set(FIELDS) - {"options"})
    if unknown:
        raise OptionError(f"prepare: unknown options {unknown}; it takes hp.simulate's options.")
    base = options.pop("options", None)
    sim = Simulator.for_run(robot, base, **options)
    return PreparedRun(sim, duration, inputs, **run_args)


_RUN_ARGUMENTS = ("raw", "controller", "environment", "external_force", "external_force_frame")


def simulate_compiled(robot, x0, *, duration: float, inputs=None, representation: str = "pressure", **options: Any):
    """``hp.simulate(..., engine="compiled")`` with ``x0`` a state vector of ``representation``.

    A shorthand for a vector start on the compiled engine; every keyword of :func:`simulate` is accepted.
    """
    start = time.perf_counter()
    options.setdefault("initial_representation", representation)
    raw = options.pop("raw", False)
    if raw:
        warnings.warn(RAW_DEPRECATED, DeprecationWarning, stacklevel=2)
    run = {k: options.pop(k, None) for k in ("options", "controller", "environment", "external_force",
                                             "external_force_frame")}
    return _simulate(robot, x0, duration, inputs, run["options"], run["controller"], run["environment"],
                     run["external_force"], run["external_force_frame"], raw,
                     {**options, "representation": representation, "engine": "compiled"}, start)
