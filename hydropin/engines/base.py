"""The engine interface: what every engine takes and returns.

Step of the data flow: *simulate -> engines*. ``simulate`` and ``simulate_batch`` validate their
arguments once, then call :meth:`Engine.run` with

- ``robot``: the topology (Pinocchio model, attachment joints, end effector);
- ``representation``: a :class:`hydropin.representations.Representation` instance;
- ``X0``: ``(B, nx)`` initial states of that representation;
- ``params``: ``(B, np)`` runtime design parameters (:mod:`hydropin.physics.schema`);
- ``options``: a :class:`RunOptions`.

and get a :class:`RawRun` back: output times, states and one :class:`Stats` per design. A single
simulation is a batch of one. :meth:`Engine.bind` fixes everything but ``X0``, for a caller that runs one
setting from many starts (``hp.prepare``, ``hp.simulate``'s kept set-ups): the compiled engine finds its
kernel and converts the loop's arguments there, once. Budgets (steps, output memory, wall clock /
Ctrl-C) and the failure messages are defined here once for every engine.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from hydropin.engines.abi import STATS_COLUMNS, STATUS_TEXT, Status
from hydropin.engines.integrators import ROSENBROCK_METHODS

__all__ = ["Engine", "RawRun", "RunOptions", "Stats", "Status", "STATUS_TEXT", "failure_message", "state_component",
           "DEFAULT_DT",
           "fixed_grid", "MAX_OUTPUT_BYTES"]

#: Default step of the fixed-step methods [s].
DEFAULT_DT = 1e-5
#: Largest output an engine is asked to hold (states and derived arrays), bytes.
MAX_OUTPUT_BYTES = 2 * 1024 ** 3

# The status codes of a run and their messages (shared by every engine and the C loop) are the table
# hydropin.engines.abi.Status; STATUS_TEXT maps each code to its message.
_N_COUNTS = len(STATS_COLUMNS)


@dataclass
class Stats:
    """Statistics of one design's run.

    Attributes
    ----------
    rhs_count, steps, rejected_steps, jacobian_count : int
    status : int
        A :class:`hydropin.engines.abi.Status` code (0 finished; messages: :data:`STATUS_TEXT`).
    outputs : int
        Output samples written.
    fail_cylinder : int
        Cylinder that left its stroke (``Status.STROKE``), else -1.
    fail_component : int
        State component that failed the run, else -1: the one with the largest scaled error when the
        step collapsed (``Status.STEP_UNDERFLOW``), the first non-finite one (``Status.NON_FINITE``).
    causes : int
        The validity causes the loop found in the run's summary, bit k for ``hydropin.results.validity.CAUSES[k]``;
        -1: not compared in the loop (:attr:`RunOptions.check`).
    t_stop : float [s]
        Time reached (the duration unless the run failed; NaN when the solver did not say).
    """

    rhs_count: int = 0
    steps: int = 0
    rejected_steps: int = 0
    status: int = 0
    outputs: int = 0
    jacobian_count: int = 0
    fail_cylinder: int = -1
    fail_component: int = -1
    causes: int = -1
    t_stop: float = math.nan
    #: What exactly was not finite, when the engine knows.
    detail: str = ""

    #: Columns of the compiled loop's statistics rows (:data:`hydropin.engines.abi.STATS_COLUMNS`) and the time
    #: reached, in order.
    ROW = (*STATS_COLUMNS, "t_stop")

    @classmethod
    def from_row(cls, row) -> "Stats":
        """From one row of the compiled loop's statistics (columns :data:`ROW`, the first fields in order)."""
        return cls(*[int(row[i]) for i in range(_N_COUNTS)], float(row[_N_COUNTS]))

    @property
    def ok(self) -> bool:
        return self.status == Status.OK


@dataclass
class RawRun:
    """What an engine returns.

    Attributes
    ----------
    t : (N,) array, or list of B (N_b,) arrays
        Output times [s] (a list when each design kept its own steps).
    X : (B, N, nx) array, or list of B (N_b, nx) arrays
        States of the run's representation; NaN after a failure.
    stats : list of Stats
        One per design.
    wall_time : float [s]
        Time spent in the time loop.
    info : dict
        Engine-level facts (kernel source and build time, fixed step, …).
    summary : (B, W, len(WATCH_STATS)) array or None
        The reductions of :mod:`hydropin.results.summary` over the output samples when the engine computed
        them in its loop (``RunOptions.watch``); None: the caller reduces the samples itself.
    """

    t: Any
    X: Any
    stats: list
    wall_time: float = 0.0
    info: dict = field(default_factory=dict)
    summary: Any = None


@dataclass(frozen=True)
class RunOptions:
    """Options of one run, checked by ``simulate`` before an engine sees them.

    Attributes
    ----------
    method : str
    duration : float [s]
    rtol : float
    atol : (nx,) or (B, nx) array
        Absolute tolerances (already defaulted).
    t_eval : (N,) array [s] or None
    dt : float [s] or None
        Fixed step (default :data:`DEFAULT_DT`).
    max_step, first_step : float [s] (first_step None = automatic)
    max_steps : int
        Step budget per design.
    inputs : hydropin.inputs.Input
    external_force : callable d(t) -> (3,) [N], or None
        A time-varying force (a constant one is part of the parameters).
    external_force_frame : int or None
        Pinocchio frame id of the external force (None: no external force).
    progress : callable(done, total) or None
    max_wall_time : float [s]
        Wall-clock budget (inf: none); Ctrl-C always stops a run.
    engine_options : dict
        Engine-specific (``compiler`` for the compiled engine).
    watch : {"check", "full"} or None
        Reductions of :mod:`hydropin.results.summary` wanted over the output samples.
    keep_states : bool
        False: only the reductions are wanted (an engine may then return the samples of one
        design only, with memory independent of the batch size).
    check : (K,) array or None
        The validity thresholds (:func:`hydropin.results.validity.check_vector`, shared by every design) an
        engine with the loop's reductions compares each design's summary with (:attr:`Stats.causes`); None:
        the caller compares.
    """

    method: str
    duration: float
    rtol: float
    atol: np.ndarray
    t_eval: np.ndarray | None = None
    dt: float | None = None
    max_step: float = math.inf
    first_step: float | None = None
    max_steps: int = 50_000_000
    inputs: Any = None
    external_force: Callable | None = None
    external_force_frame: int | None = None
    progress: Callable | None = None
    max_wall_time: float = math.inf
    engine_options: dict = field(default_factory=dict)
    watch: str | None = None
    keep_states: bool = True
    check: np.ndarray | None = None


def fixed_grid(duration: float, dt: float | None) -> tuple[int, float]:
    """Step count and size of the fixed-step methods: n = ceil(T/dt − 1e-9), h = T/n."""
    n = max(1, int(np.ceil(duration / (dt or DEFAULT_DT) - 1e-9)))
    return n, duration / n


class Engine:
    """Base class of engines.

    Subclasses set ``name`` and ``methods`` and implement :meth:`run`; the capability flags say
    what ``simulate`` may hand them (it refuses the rest with a message naming the engine to use).
    """

    name = ""
    methods: tuple[str, ...] = ()
    #: A Python callable u(t, x) as input.
    callable_inputs = False
    #: A callable external force d(t), and a force at any frame (else: the end effector only).
    callable_force = False
    any_force_frame = False
    #: Keyword options it accepts through ``simulate(**engine_options)``.
    option_names: tuple[str, ...] = ()
    #: Fixed-step loops keep every grid state and derivative in memory (counted in the budget).
    stores_grid = False
    #: Robots without cylinders (m = 0) can run.
    runs_without_cylinders = True

    def run(self, robot, representation, X0: np.ndarray, params: np.ndarray, options: RunOptions) -> RawRun:
        raise NotImplementedError

    def bind(self, robot, representation, params: np.ndarray, options: RunOptions) -> Callable[[np.ndarray], RawRun]:
        """:meth:`run` with everything but the initial states fixed: ``bind(robot, rep, P, options)(X0)``
        equals ``run(robot, rep, X0, P, options)``. An engine with per-run set-up of its own (the compiled
        one: the kernel, its arguments) does it once here, for a caller that runs one setting from many
        starts; this default calls :meth:`run` each time."""
        return functools.partial(self.run, robot, representation, params=params, options=options)


def state_component(robot, i: int, representation: str | None = None) -> str:
    """What state component ``i`` of ``robot``'s state vector is, in words: ``"the angle of joint
    'shoulder' (q[0])"``, ``"the cap-chamber hydraulic state h1 of cylinder 'cyl1'
    (pressure form) (x[4])"``, ...

    Parameters
    ----------
    robot : Robot
    i : int
        Index into the state ``[q (nq), v (nv), h1 (m), h2 (m), circuit extras, element states]``.
    representation : str, optional
        The run's representation name, said with the hydraulic entries (in the pressure form h1 and h2
        are the cap and head pressures).
    """
    nq, nv, m = robot.nq, robot.nv, robot.m
    model = robot.model
    if 0 <= i < nq + nv:
        vel = i >= nq
        k = i - nq if vel else i
        idx, size = (model.idx_vs, model.nvs) if vel else (model.idx_qs, model.nqs)
        joint = next((j for j in range(1, model.njoints) if idx[j] <= k < idx[j] + size[j]), None)
        name = model.names[joint] if joint is not None else f"#{k}"
        what = "velocity" if vel else "position"
        comp = f" (coordinate {k - idx[joint]} of {size[joint]})" if joint is not None and size[joint] > 1 else ""
        return f"the {what} of joint '{name}'{comp} ({'v' if vel else 'q'}[{k}])"
    k = i - nq - nv
    if 0 <= k < 2 * m:
        side = "cap" if k < m else "head"
        cyl = robot.cylinders[k % m].name
        h = f"h{1 if k < m else 2}"
        what = f"{side}-chamber hydraulic state {h}" + (f" ({representation} form)" if representation else "")
        return f"the {what} of cylinder '{cyl}' (x[{i}])"
    k -= 2 * m
    extra = list(robot.circuit.state_names(robot.cylinder_names))
    from hydropin.physics.plant.elements import element_state_names

    extra += element_state_names(robot)
    if 0 <= k < len(extra):
        return f"the state {extra[k]} (x[{i}])"
    return f"state component x[{i}]"


def _component_clause(robot, st: Stats, representation: str | None, collapsed: bool) -> str:
    """`` in <component>`` for a failure that names one, else ``""``."""
    i = getattr(st, "fail_component", -1)
    if not (0 <= i < robot.nx):
        return ""
    what = state_component(robot, i, representation)
    return f"; the step collapsed on {what}" if collapsed else f"; first non-finite: {what}"


def failure_message(robot, method: str, engine: str, st: Stats, who: str = "",
                    representation: str | None = None) -> str:
    """Why one design failed, from its :class:`Stats` (with the fix); every status of
    :class:`hydropin.engines.abi.Status` has a message, an unknown code says so."""
    code, t_stop = st.status, st.t_stop
    where = f"'{robot.name}'{who}"
    on = f"engine='{engine}'"
    if not np.isfinite(t_stop):  # the casadi fallback's CVODES does not report where it gave up
        return (f"{method} on {on} (casadi fallback, CVODES) failed for {where}: {_text(code)}"
                " or the solver gave up, usually at a singularity (a piston at an end cap); reduce the input amplitude "
                "or the duration, or install a C compiler for the compiled loop's diagnostics.")
    if code == Status.STROKE:
        i = st.fail_cylinder
        name = robot.cylinders[i].name if 0 <= i < robot.m else f"#{i}"
        cyl = robot.cylinders[i] if 0 <= i < robot.m else None
        if cyl is not None and cyl.end_stop_stiffness > 0:
            return (f"the simulation of {where} stopped at t = {t_stop:.6g} s: cylinder '{name}' crushed a chamber "
                    f"through its end stop at t = {t_stop:.6g} s (the piston passed L/2 + V0/A, where a chamber's "
                    f"volume is zero; end_stop_stiffness = {cyl.end_stop_stiffness:.4g} N/m). Either the stop is "
                    "too soft for the load (raise `end_stop_stiffness`), or the integration went unstable (a "
                    "fixed step too large for the stiff contact: reduce `dt`, or use an adaptive or implicit "
                    "method such as ROS23 with `valve_regularization` of about 1e4 Pa).")
        return (f"the simulation of {where} stopped at t = {t_stop:.6g} s: cylinder '{name}' left its stroke "
                f"at t = {t_stop:.6g} s (|x| reached L/2 = {0.5 * robot.cylinders[i].stroke:.4g} m: the piston hit "
                "its end cap, and its end stop is switched off, end_stop_stiffness = 0). Reduce the input amplitude "
                "or the duration, start closer to mid-stroke, or change the design (stroke, mid_length, attachment "
                "points).")
    if code == Status.NON_FINITE and st.detail:
        return (f"the state derivative of {where} is {st.detail}; this is the model or the initial state, not the "
                "step size: fix the named links, cylinders or values.")
    if code == Status.NON_FINITE and t_stop == 0.0:
        return (f"the state derivative of {where} is not finite at t = 0 (a moving link without mass or inertia, a "
                "chamber volume at or below zero, or a non-finite design number); this is the model or the initial "
                "state, not the step size.")
    if code == Status.NON_FINITE:
        return (f"the simulation of {where} produced non-finite values at t = {t_stop:.6g} s (a pressure blow-up or a "
                f"piston at its stroke end{_component_clause(robot, st, representation, False)}); reduce `dt`/`rtol`, "
                "the input amplitude, or the duration.")
    if code == Status.MAX_STEPS:
        stiff = ("" if method in ROSENBROCK_METHODS
                 else ", or use method='ROS23' (engine='compiled') if the run is stiff")
        return (f"{method} on {on} stopped at t = {t_stop:.6g} s for {where}: the maximum number of steps "
                f"(max_steps) was reached after {st.steps} steps; raise `max_steps` or loosen `rtol`/`atol`{stiff}.")
    if code == Status.STEP_UNDERFLOW:
        return (f"{method} on {on} failed at t = {t_stop:.6g} s for {where}: the step size fell below "
                f"the minimum (10 ulp of t){_component_clause(robot, st, representation, True)}; usually a state "
                "approaching a singularity (a piston at an end cap, a chamber volume near zero, a valve wide open "
                "against a stop); reduce the input amplitude, loosen `rtol`/`atol`, or try another method.")
    if code == Status.INTERRUPTED:
        return (f"the simulation of {where} was interrupted at t = {t_stop:.6g} s (Ctrl-C, SIGTERM or the "
                "`max_wall_time` budget); raise `max_wall_time` or shorten the run.")
    return f"{method} on {on} failed at t = {t_stop:.6g} s for {where}: {_text(code)} (status {code})."


def _text(code: int) -> str:
    return STATUS_TEXT.get(code, f"an unknown status {code} (a kernel of another hydropin version?)")
