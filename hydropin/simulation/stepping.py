"""Step by step: one control period at a time, for many environments in one C call.

``sim = hp.Simulator(robot, method="RK4", dt=1e-3, substeps=10, n_envs=256)``, then ``sim.reset()`` and
``sim.step(u)`` once per control period ``dt``: a fixed-step method takes ``substeps`` steps of ``dt / substeps``
per period, an adaptive or Rosenbrock method its own steps under its tolerances. :class:`Stepper` is what
:meth:`hydropin.Simulator.step` runs.

What is held over a step: the valve commands ``u`` (or a compiled controller's targets), constant on the
closed interval [t, t + dt], exactly as a piecewise-constant input of :func:`hydropin.simulate`
(``hp.inputs.piecewise_constant``), whose run the C loop integrates knot to knot: N steps equal one run
of the same knots bit for bit, with the same integrator and step (an adaptive method carries its step size
from one call to the next as the run does from one knot to the next).

One :meth:`Stepper.step` is one call of the generated C loop (``hp_step``: the options struct, and the command
it copies into its rows) for all environments: each environment's command is its row of one input buffer
(``in_stride``), the loop keeps the clock (the period ``period`` and the periods stepped ``k``), writes the
states reached (``x_end``) and the step sizes to go on with (``h_carry``), keeps its work memory from call to
call (``ctx``), skips the environments that failed (``skip``) and refuses a command that is not finite before
it runs anything. With ``threads > 1`` the environments are split into that many contiguous blocks, stepped at
once by one call (``hp_step_blocks``: the calling thread and the C loop's worker threads take them from a queue,
at most one thread per CPU; the call holds no GIL). Eight environments or more of RK4 periods are stepped four
at a time in vector lanes (:mod:`hydropin.engines.compiled.lanes`), by a kernel of their own.

Step of the data flow: *simulation* (above *engines* and *results*).
"""

from __future__ import annotations

import ctypes
import functools
import math
from typing import Any

import numpy as np

from hydropin.cache import memo
from hydropin.engines.abi import INPUT_CODES, METHOD_CODES, STATS_COLUMNS, STEP_SLOW, Options, Status
from hydropin.engines.compiled.lanes import MIN_ENVS
from hydropin.engines.integrators import FIXED_STEP_METHODS
from hydropin.errors import OptionError, StateError, warn
from hydropin.model.robot import Robot, State
from hydropin.physics.inputs import piecewise_constant
from hydropin.physics.plant.elements import sample_period
from hydropin.physics.schema import check_params
from hydropin.simulation.options import SimOptions, positive
from hydropin.simulation.preparation import (
    choose_engine,
    default_atol,
    initial_vector,
    make_representation,
    packed_params,
    prepare_run,
)
from hydropin.simulation.step_events import StepEvents

__all__ = ["Stepper", "StepEvents"]

_STATUS = STATS_COLUMNS.index("status")
_STEPS = STATS_COLUMNS.index("steps")
#: An explicit adaptive method's steps per simulated second above which a step is announced as slow (once per
#: Simulator): a stiff phase (an end stop, a contact, a closed chamber) where an implicit method takes a few.
SLOW_STEPS_PER_SECOND = 1e6
_FAIL_CYLINDER = STATS_COLUMNS.index("fail_cylinder")
_LONG = np.int64 if ctypes.sizeof(ctypes.c_long) == 8 else np.int32
_HELD = INPUT_CODES["piecewise_constant"]
_F64 = np.dtype(np.float64)
_LINE = 64   # bytes of a cache line


def _address(a: np.ndarray) -> int:
    return a.ctypes.data


class _Block:
    """The C arguments of one contiguous block of environments: an options struct whose times change per step."""

    def __init__(self, lib, base: dict, P, atol, per_env_atol: bool, data, X, H, stats, t_stop, skip, nx: int,
                 wall: float, ctx_size: int, lanes: int = 0) -> None:
        self.P, self.atol, self.data = P, atol, data    # kept alive: the struct holds their addresses
        # the parameters as the lanes read them, group by group of `lanes` environments (laid out once: the loop
        # would otherwise copy every group's rows into lanes at every step)
        groups = P.shape[0] // lanes if lanes else 0
        self.P_lanes = np.ascontiguousarray(P[:groups * lanes].reshape(groups, lanes, -1).transpose(0, 2, 1)) \
            if groups else None
        self.X, self.H, self.stats, self.t_stop, self.skip = X, H, stats, t_stop, skip
        self.ctx = np.zeros(ctx_size + 2 * _LINE, dtype=np.uint8)   # the loop's work memory, this block's own
        ctx = _address(self.ctx)
        ctx += -ctx % _LINE               # aligned, and no line shared with memory another thread writes
        B = X.shape[0]
        # x_end is x0 itself: the loop copies a design's start before it writes where that design ended
        # The struct on cache lines of its own: the loop reads it for every environment and writes its clock at
        # every step, and two blocks' structs made by ctypes (small buffers from one pool) may share a line.
        self._options_memory = np.zeros(ctypes.sizeof(Options) + 3 * _LINE, dtype=np.uint8)
        self.options = Options.from_buffer(self._options_memory, _LINE - _address(self._options_memory) % _LINE)
        fields = dict(nbatch=B, p=_address(P), atol=_address(atol), atol_stride=nx if per_env_atol else 0,
                      in_data=_address(data), in_stride=data.shape[1], x_end=_address(X), h_carry=_address(H),
                      t_eval=_address(_ONE), skip=_address(skip), ctx=ctx, stats=_address(stats),
                      t_stop=_address(t_stop), wall_budget=wall, k=0,
                      p_lanes=0 if self.P_lanes is None else _address(self.P_lanes), **base)
        for name, value in fields.items():
            setattr(self.options, name, value)
        # ``call(u, rows)``: hp_step(options, u, rows), the options' address converted to ctypes once. Its
        # arguments are passed as they are (no argtypes to convert them through at every call): u a bytes
        # object of the doubles or None, rows a small int; the loop's clock (options.k) advances in C.
        step = ctypes.CFUNCTYPE(ctypes.c_int)(ctypes.cast(lib.hp_step, ctypes.c_void_p).value)
        self.call = functools.partial(step, ctypes.c_void_p(ctypes.addressof(self.options)))

    def __call__(self) -> int:
        """Step the block by one period with the commands its rows hold; returns the worst status (0: every
        environment finished)."""
        return self.call(None, 0)


def _block_edges(n: int, threads: int, unit: int) -> np.ndarray:
    """Edges of ``threads`` blocks of ``n`` environments, as equal as can be in whole units of ``unit`` environments
    (what one lane call advances: a unit split between blocks is stepped apart) where each block gets one."""
    if n // unit < threads:
        return np.linspace(0, n, min(threads, n) + 1).round().astype(int)
    edges = (np.linspace(0, n // unit, threads + 1).round() * unit).astype(int)
    edges[-1] = n
    return edges


#: The output times the loop is handed (it writes no output samples).
_ONE = np.zeros(1)


class Stepper:
    """Advance ``n_envs`` copies of a robot one control period ``dt`` at a time (see the module docstring).

    Made by :class:`hydropin.Simulator`; its methods are the Simulator's ``reset``, ``step``, ``set_state``
    and the state views.

    Parameters
    ----------
    robot : Robot
    options : SimOptions
    dt : float [s]
        The control period: the command is held over ``[t, t + dt]``.
    n_envs : int
    designs : sequence of Robot, optional
        One design per environment, all of the robot's topology (e.g. ``robot.replace_cylinder(...)``);
        default the robot itself for all.
    threads : int
        Blocks of environments stepped at once (each by its own call of the C loop).
    substeps : int, optional
        Steps of a fixed-step method (RK4, ABM4) per period (default 1; with ``method="auto"`` the chooser's).
    """

    def __init__(self, robot: Robot, options: SimOptions, dt: float, n_envs: int = 1, designs=None,
                 threads: int = 1, substeps: int | None = None) -> None:
        self.dt = positive(dt, "dt", " of seconds (the control period)")
        self.n_envs, self.threads, substeps = check_stepping(n_envs, threads, substeps, options)
        self.robot, self.options = robot, options
        self.designs = self._designs(robot, designs)
        o = options
        rep = self.rep = make_representation(robot, o.representation, o.casimir_reference)
        hold = piecewise_constant([0.0], np.zeros((1, robot.nu)))
        if o.engine == "reference":
            raise OptionError(_REFERENCE_REFUSED)
        eng = choose_engine(o.engine, robot, method=o.method, inputs=hold, external_force=None,
                            external_force_frame=None, compiler=o.compiler)
        if eng.name != "compiled":
            raise OptionError(f"robot '{robot.name}' cannot be stepped: the compiled engine cannot run it "
                              "(casadi missing, or a part it cannot generate); hp.simulate with engine='reference' "
                              "runs it whole.")
        method, rtol = o.method, o.rtol
        x_rest = None
        if method == "auto":   # the choice for a held command over a period, from the rest state
            x_rest = robot.rest_state(strict=False)
            choice = _auto(robot, eng, rep, x_rest, o, self.dt)
            method, rtol = choice.method, (choice.rtol if choice.rtol is not None else rtol)
            if method in FIXED_STEP_METHODS and substeps is None:
                substeps = max(math.ceil(self.dt / choice.dt - 1e-9), 1)
        if method in FIXED_STEP_METHODS:
            substeps = substeps or 1
            step = self.dt / substeps
        elif substeps is not None:
            raise OptionError(f"`substeps` sets the steps of a fixed-step method per period; method {method!r} "
                              "chooses its own steps (set `rtol`/`max_step`), or use method='RK4'.")
        else:
            step = None
        self.substeps = substeps
        if o.method == "RK4" and o.warn:   # a step beyond RK4's stability blows up within a few periods
            from hydropin.simulation.stability import check_rk4_step

            x_rest = robot.rest_state(strict=False) if x_rest is None else x_rest
            y_rest = initial_vector(robot, x_rest, rep, o.initial_representation, o.casimir_reference)
            check_rk4_step(robot, rep, y_rest, step, dt=self.dt)
        period = sample_period(robot)
        if period and abs(self.dt / period - round(self.dt / period)) > 1e-9:
            raise OptionError(f"`dt` = {self.dt:g} s must be a whole number of the controller's sample periods "
                              f"({period:g} s): it starts a period at every step.")
        opts, _ = prepare_run(robot, eng, rep, duration=self.dt, method=method, rtol=rtol, atol=o.atol, t_eval=None,
                              dt=step, max_step=o.max_step, first_step=o.first_step, max_steps=o.max_steps,
                              inputs=hold, external_force=None, external_force_frame=None,
                              max_wall_time=o.max_wall_time, engine_options=o.engine_options(), watch=None)
        self.method, self.rtol = method, rtol
        # Many environments of RK4 periods are stepped in vector lanes, by a kernel of their own (built once).
        lanes = method == "RK4" and self.n_envs >= MIN_ENVS
        kernel = eng.kernel(robot, rep, opts, lanes=lanes)
        if kernel.impl is None:
            raise OptionError("step-by-step runs need the compiled C loop: no C compiler was found (install gcc, or "
                              "set $CC); hp.simulate still runs whole trajectories in casadi's virtual machine.")
        lib = kernel.impl._lib
        #: environments stepped together per vector (0: one by one; a kernel without lanes, or RK4 not chosen)
        self.lanes = int(lib.hp_lanes())
        nx, nu = robot.nx, max(robot.nu, 1)
        P = np.ascontiguousarray([packed_params(d, None) for d in self.designs], dtype=float)
        for b, d in enumerate(self.designs):
            if d is not robot and (b == 0 or d is not self.designs[b - 1]):
                check_params(d, P[b], f" (environment {b})")
        atol = np.asarray(opts.atol if o.atol is not None else default_atol(robot, rep, rtol), dtype=float)
        per_env = atol.ndim == 2
        self._P = P
        self._atol = np.ascontiguousarray(atol)
        N = self.n_envs
        self._X = np.zeros((N, nx))
        self._H = np.zeros(N)
        self._data = np.zeros((N, 1 + nu))           # per environment: the knot time (0) and the held command
        self._stats = np.zeros((N, len(STATS_COLUMNS)), dtype=_LONG)
        self._t_stop = np.zeros(N)
        self._skip = np.zeros(N, dtype=np.intc)      # 1: failed, not stepped until its reset
        self._skipping = False
        self._ok = np.zeros_like(self._stats)          # the rows of a step every environment finished
        self._ok[:, _FAIL_CYLINDER] = -1
        self._ok.flags.writeable = False
        base = dict(method=METHOD_CODES[method], dt=float(step or 0.0), rtol=float(rtol),
                    first_step=float(opts.first_step or 0.0), max_step=float(opts.max_step),
                    max_steps=int(opts.max_steps), in_kind=_HELD, in_n=1, watch=0, share_out=0,
                    sample_period=float(period or 0.0), period=self.dt,
                    slow_steps=max(1000, int(SLOW_STEPS_PER_SECOND * self.dt)) if method in ("RK45", "RK23") else 0)
        self._blocks = []
        edges = _block_edges(N, self.threads, self.lanes * int(lib.hp_lane_groups()) if self.lanes else 1)
        for a, b in zip(edges[:-1], edges[1:]):
            self._blocks.append(_Block(lib, base, P[a:b], self._atol[a:b] if per_env else self._atol, per_env,
                                       self._data[a:b], self._X[a:b], self._H[a:b], self._stats[a:b],
                                       self._t_stop[a:b], self._skip[a:b], nx, float(o.max_wall_time),
                                       kernel.impl.ctx_size, self.lanes))
        # ``_call(u, rows)``: one period of every environment, hp_step of the one block, or hp_step_blocks(options[], n,
        # u, rows) of several (on this thread and the kernel's workers)
        self._call = self._blocks[0].call
        if len(self._blocks) > 1:
            self._block_ptrs = (ctypes.c_void_p * len(self._blocks))(*[ctypes.addressof(b.options)
                                                                        for b in self._blocks])
            many = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_int)(
                ctypes.cast(lib.hp_step_blocks, ctypes.c_void_p).value)
            self._call = functools.partial(many, self._block_ptrs, len(self._blocks))
        self._u_view = self._data[:, 1:1 + robot.nu]
        self._u_shape, self._u_shapes = (robot.nu,), {(robot.nu,), (self.n_envs, robot.nu)}
        self._single = self.n_envs == 1
        # q and v, copied out of the states (hydropin.Simulator calls these directly: one Python frame per read):
        # one environment's row slice copied, many environments' columns taken by flat index (numpy copies a
        # strided (n_envs, nq) view row by row, several times slower)
        self._q_read = self._reader(0, robot.nq)
        self._v_read = self._reader(robot.nq, robot.nv)
        self._nu = robot.nu
        self._controller_targets = robot.controller is not None
        self._k = 0
        self.t = 0.0
        self._events: StepEvents | None = None
        self._derived: dict | None = None
        self._evaluator = None     # the compiled outputs of the views and flags, found on first read
        self._anchors = None       # the contacts' joints and points, for the contact flag
        self._limits = None
        self._rest: np.ndarray | None = None
        self.reset(None if x_rest is None else x_rest)

    # ------------------------------------------------------------------ set-up
    def _designs(self, robot, designs) -> list:
        if designs is None:
            return [robot] * self.n_envs
        designs = list(designs)
        if len(designs) != self.n_envs:
            raise OptionError(f"`designs` has {len(designs)} entries for n_envs = {self.n_envs}; give one robot per "
                              "environment (or leave it out: every environment is the Simulator's robot).")
        from hydropin.engines.compiled.rhs import topology_key

        o = self.options

        def key(d):   # the kernel's own memo entry (engines.compiled.engine.get_kernel)
            rep = make_representation(d, o.representation, o.casimir_reference)
            return memo(d, ("topology", rep.key(), False), lambda: topology_key(d, rep, with_external_force=False))

        base_key = key(robot)
        seen: dict[int, bool] = {}
        for b, d in enumerate(designs):
            if not isinstance(d, Robot):
                raise OptionError(f"`designs[{b}]` must be a hydropin Robot (a design of the Simulator's robot, e.g. "
                                  f"robot.replace_cylinder(...)), got {type(d).__name__}.")
            if id(d) in seen or d is robot:
                continue
            seen[id(d)] = True
            if d.nx != robot.nx or d.nu != robot.nu or key(d) != base_key:
                raise OptionError(f"`designs[{b}]` ('{d.name}') is not of robot '{robot.name}''s topology (another "
                                  "model, cylinder set, circuit or controller): environments stepped together share "
                                  "one compiled loop. Step it with a Simulator of its own.")
        return designs

    # ------------------------------------------------------------------ state
    def _vector(self, x0, d) -> np.ndarray:
        o = self.options
        return initial_vector(d, x0, self.rep if d is self.robot else make_representation(d, o.representation,
                                                                                           o.casimir_reference),
                              o.initial_representation, o.casimir_reference)

    def _envs(self, envs) -> np.ndarray:
        N = self.n_envs
        if envs is None:
            return np.arange(N)
        idx = np.asarray(envs)
        if idx.dtype == bool:
            if idx.shape != (N,):
                raise OptionError(f"`envs` as a mask must have shape ({N},), got {idx.shape}.")
            return np.flatnonzero(idx)
        if idx.ndim == 0:
            idx = idx[None]
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise OptionError(f"`envs` must be environment indices or a boolean mask of {N}, got {envs!r}.")
        if idx.size and (idx.min() < -N or idx.max() >= N):
            raise OptionError(f"`envs` has an index outside 0..{N - 1}: {idx.tolist()}.")
        return idx % N

    def _states_for(self, x0, idx: np.ndarray, name: str = "x0") -> np.ndarray:
        nx = self.robot.nx
        if x0 is None:
            if self._rest is None:
                self._rest = np.array([self._vector(d.rest_state(strict=False), d) for d in self._unique_designs()])
            return self._rest[self._design_index[idx]]
        if isinstance(x0, State):
            return np.array([self._vector(x0, self.designs[i]) for i in idx]) if idx.size else np.zeros((0, nx))
        x = np.asarray(x0, dtype=float) if not isinstance(x0, (list, tuple)) or not x0 or not isinstance(x0[0], State) \
            else None
        if x is None:   # a list of States, one per environment
            if len(x0) != idx.size:
                raise StateError(f"{len(x0)} States for {idx.size} environments.")
            return np.array([self._vector(s, self.designs[i]) for s, i in zip(x0, idx)])
        if x.shape == (nx,):
            return np.array([self._vector(x, self.designs[i]) for i in idx]) if idx.size else np.zeros((0, nx))
        if x.shape != (idx.size, nx):
            raise StateError(f"`{name}` must be a State, a vector of {nx} numbers or one row per environment set "
                             f"({idx.size}, {nx}), got shape {x.shape}.")
        return np.array([self._vector(x[k], self.designs[i]) for k, i in enumerate(idx)])

    def _unique_designs(self) -> list:
        order: dict[int, int] = {}
        uniq = []
        index = np.empty(self.n_envs, dtype=int)
        for b, d in enumerate(self.designs):
            k = order.get(id(d))
            if k is None:
                k = order[id(d)] = len(uniq)
                uniq.append(d)
            index[b] = k
        self._design_index = index
        return uniq

    def reset(self, x0=None, envs=None):
        """Set environments back to ``x0`` (default each design's rest state) at the clock's time.

        Parameters
        ----------
        x0 : None, State, (nx,) array, (k, nx) array or list of States
            The state(s): a vector is of ``options.initial_representation``.
        envs : None, int array or (n_envs,) bool mask
            The environments to reset (default all, which also sets the clock to 0).

        Returns
        -------
        State or (n_envs, nx) array
            :attr:`state`.
        """
        idx = self._envs(envs)
        X = self._states_for(x0, idx)
        self._X[idx] = X
        self._H[idx] = 0.0
        self._stats[idx] = 0
        self._revive(idx)
        if envs is None:
            self._k, self.t = 0, 0.0
            for blk in self._blocks:   # the loop's own clock
                blk.options.k = 0
        self._invalidate(idx)
        return self.state

    def set_state(self, x, envs=None) -> None:
        """Set the state of environments (as :meth:`reset`, without touching the clock or requiring a rest state)."""
        if x is None:
            raise StateError("`set_state` needs a state (a State, a vector or one row per environment); "
                             "`reset()` goes back to the rest state.")
        idx = self._envs(envs)
        self._X[idx] = self._states_for(x, idx, "x")
        self._H[idx] = 0.0
        self._stats[idx] = 0
        self._revive(idx)
        self._invalidate(idx)

    def _revive(self, idx) -> None:
        self._skip[idx] = 0
        self._skipping = bool(self._skip.any())
        for blk in self._blocks:   # states from outside the loop: the next step checks its starts' strokes
            blk.options.start_checked = 0

    def _invalidate(self, idx) -> None:
        self._derived = None
        ev = self._events
        if ev is not None:   # a reset environment starts without events
            if ev._stats is not self._ok:
                ev._stats[idx] = 0
                ev._stats[idx, _FAIL_CYLINDER] = -1
            ev._flags = None

    # ------------------------------------------------------------------ stepping
    def step(self, u) -> StepEvents:
        """Advance every environment by ``dt`` with ``u`` held: (m,) or (n_envs, m) valve commands [m], or a
        compiled controller's targets ((n,) or (2n,) with their rates; rates default to 0).

        Returns
        -------
        StepEvents
            Also :attr:`events`.
        """
        # the common command, a float array of the full width, is copied by the loop itself (one environment
        # block); the loop checks that every value it is to hold is finite before it runs anything, and _failed
        # then names the culprit. The loop steps from k dt to (k + 1) dt (its own clock, options.k) and writes
        # the states reached over the starts.
        if type(u) is np.ndarray and u.dtype == _F64 and (u.shape == self._u_shape or u.shape in self._u_shapes):
            # (m,) held by every environment, or one row each: copied into the rows by the loop
            worst = self._call(u.tobytes() if self._nu else None, u.ndim - 1)
        else:
            self._set_input(u)
            worst = self._call(None, 0)
        if worst:
            self._failed(worst, u)
        k = self._k = self._k + 1
        self.t = k * self.dt      # the knots of the equivalent run, k dt (not a sum of dt's): the loop's own
        self._derived = None
        # the rows are copied when they say something: every environment finished, they are those of _ok
        ev = self._events = StepEvents(self, k, self._stats.copy() if worst or self._skipping else self._ok)
        return ev

    def _failed(self, worst: int, u) -> None:
        """After a call that did not finish everywhere: a command that is not finite is refused (nothing was
        run), environments that failed are held at the state they failed at (the loop skips them, leaving their
        statistics row) until their reset."""
        if worst == STEP_SLOW:   # finished everywhere, but an explicit method crawled: said once
            steps = self._stats[:, _STEPS] * (self._skip == 0)
            b = int(np.argmax(steps))
            warn(f"a step() of {self.dt:g} s took {int(steps[b])} {self.method} steps (environment {b}): the robot "
                 "is stiff there (an end stop, a contact or a closed chamber), where an explicit method needs tiny "
                 "steps. method='auto' (or 'ROS23', implicit with the exact Jacobian) takes a few: "
                 f"hp.Simulator(robot, dt={self.dt:g}, method='auto'). (Said once per Simulator.)")
            for blk in self._blocks:
                blk.options.slow_steps = 0
            return
        if worst == Status.BAD_INPUT:
            self._set_input(u)      # raises, naming what is wrong
            raise OptionError("`u` must be finite (valve commands [m]).")
        self._skip[self._stats[:, _STATUS] != 0] = 1
        self._skipping = True

    def _set_input(self, u) -> None:
        """Any other command than step()'s common one: checked, with an error naming what is wrong."""
        view = self._u_view
        nu, N = self._nu, self.n_envs
        try:
            complex_u = np.iscomplexobj(u)
        except (TypeError, ValueError):   # a ragged list: refused below
            complex_u = False
        if complex_u:
            raise OptionError("`u` must be real numbers (valve commands [m]), got complex ones.")
        try:
            a = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise OptionError(f"`u` must be numbers (valve commands [m]), got {type(u).__name__}.") from None
        if np.asarray(u).dtype == bool or (isinstance(u, (list, tuple)) and any(isinstance(e, bool) for e in u)):
            raise OptionError("`u` must be numbers (valve commands [m]), not booleans.")
        if self._controller_targets and a.shape[-1:] == (nu // 2,) and nu % 2 == 0:
            view = view[:, :nu // 2]           # targets only: their rates stay 0
        width = view.shape[1]
        if a.shape == (width,) or a.shape == (N, width) or (a.ndim == 0 and width == 1):
            pass
        else:
            if self._controller_targets:
                n = nu // 2
                raise OptionError(f"`u` must be the controller's targets: shape ({n},) or ({N}, {n}), or the targets "
                                  f"and their rates: ({nu},) or ({N}, {nu}); got {a.shape}.")
            raise OptionError(f"`u` must have shape ({width},) or ({N}, {width}) (valve commands, one per cylinder), "
                              f"got {a.shape}.")
        if not np.isfinite(a).all():
            raise OptionError(f"`u` must be finite; got {a.tolist() if a.size <= 8 else 'NaN or inf entries'}.")
        view[...] = a

    @property
    def events(self) -> StepEvents | None:
        """:class:`StepEvents` of the last step (None before the first)."""
        return self._events

    # ------------------------------------------------------------------ views
    def _one(self, a: np.ndarray) -> np.ndarray:
        return a[0] if self._single else a

    @property
    def x(self) -> np.ndarray:
        """State vectors of the run's representation, (nx,) or (n_envs, nx) (a copy: writing into it changes
        nothing here; :meth:`set_state` does)."""
        return self._one(self._X.copy())

    def _reader(self, start: int, n: int):
        """A callable returning a copy of state columns ``start:start + n``, (n,) or (n_envs, n)."""
        if self._single:
            return self._X[0, start:start + n].copy
        index = np.arange(self.n_envs)[:, None] * self._X.shape[1] + np.arange(start, start + n)
        return functools.partial(self._X.reshape(-1).take, index)

    @property
    def q(self) -> np.ndarray:
        """Joint positions [rad or m], (nq,) or (n_envs, nq) (a copy)."""
        return self._q_read()

    @property
    def v(self) -> np.ndarray:
        """Joint velocities [rad/s or m/s], (nv,) or (n_envs, nv)."""
        return self._v_read()

    def _outputs(self) -> dict:
        if self._derived is None:
            if self._evaluator is None:
                from hydropin.engines.compiled.derived import output_evaluator

                self._evaluator = output_evaluator(self.robot, self.rep, self.options.compiler)
            U = np.ascontiguousarray(self._data[:, 1:1 + self._nu]) if self._nu else np.zeros((self.n_envs, 1))
            with np.errstate(all="ignore"):
                self._derived = self._evaluator(self._X, U, self._P)
        return self._derived

    @property
    def p_cap(self) -> np.ndarray:
        """Cap-side chamber pressures [Pa], (m,) or (n_envs, m)."""
        return self._one(self._outputs()["p_cap"].copy())

    @property
    def p_head(self) -> np.ndarray:
        """Head-side chamber pressures [Pa], (m,) or (n_envs, m)."""
        return self._one(self._outputs()["p_head"].copy())

    @property
    def positions(self) -> np.ndarray:
        """Piston positions from mid-stroke [m], (m,) or (n_envs, m)."""
        return self._one(self._outputs()["x"].copy())

    @property
    def forces(self) -> np.ndarray:
        """Cylinder rod forces [N] (positive pushes the rod out), (m,) or (n_envs, m)."""
        return self._one(self._outputs()["force"].copy())

    @property
    def state(self):
        """The state: a :class:`State` (q, v, pressures) for one environment, else the (n_envs, nx) vectors
        (:attr:`x`). The circuit's extra states and a controller's are in :attr:`x` only."""
        if self.n_envs != 1:
            return self.x
        out = self._outputs()
        r = self.robot
        x = self._X[0]
        return State(x[:r.nq].copy(), x[r.nq:r.nq + r.nv].copy(), out["p_cap"][0].copy(), out["p_head"][0].copy())

    def state_flags(self, contact: bool = False) -> dict:
        """``end_stop``, ``cavitation`` and ``overpressure`` (from one evaluation of the outputs), or ``contact``
        (the batched joint frames of every environment), of the current states; (n_envs,) bool each."""
        from hydropin.results.validity import OVERPRESSURE_FACTOR, limits

        if contact:
            return {"contact": self._contacts(self._X)}
        out = self._outputs()
        if self._limits is None:
            uniq = self._unique_designs()
            half = np.array([0.5 * np.asarray(d.params.stroke, float) for d in uniq])[self._design_index]
            lim = [limits(d) for d in uniq]
            vap = np.array([li.vapour for li in lim])[self._design_index]
            relief = np.array([np.nan if li.relief is None else li.relief for li in lim])[self._design_index]
            self._limits = (half, vap, relief)
        half, vap, relief = self._limits
        with np.errstate(invalid="ignore"):
            end = np.any(np.abs(out["x"]) > half, axis=1)
            cav = np.any(np.minimum(out["p_cap"], out["p_head"]) < vap[:, None], axis=1)
            # as find_problems: a chamber far above the supply, which no real circuit reaches (an integrator
            # step too long for the chambers' stiffness, typically)
            top = np.where(np.isnan(relief), OVERPRESSURE_FACTOR * out["p_supply"][:, 0], relief)
            high = np.max(np.maximum(out["p_cap"], out["p_head"]), axis=1) > top
        return {"end_stop": end, "cavitation": cav, "overpressure": high}

    def _contacts(self, X: np.ndarray) -> np.ndarray:
        from hydropin.physics.batch_kinematics import batch_kinematics
        from hydropin.physics.plant.environment import Contact

        robot = self.robot
        if self._anchors is None:   # each contact's joint and point, resolved once (Contact.check)
            contacts = [e for e in robot.elements if isinstance(e, Contact)] if robot.elements else []
            self._anchors = [(*c.anchor(robot), c.origin, c.normal) for c in contacts]
        touch = np.zeros(self.n_envs, dtype=bool)
        if not self._anchors:
            return touch
        Q = X[:, :robot.nq]
        ok = np.all(np.isfinite(Q), axis=1)
        if not ok.any():
            return touch
        bk = batch_kinematics(robot)       # every environment's joint frames at once
        R, p = bk.placements(Q[ok])
        inside = np.zeros(int(ok.sum()), dtype=bool)
        for joint, point, origin, normal in self._anchors:
            r, _ = bk.point(R, p, joint, point)
            inside |= -(r - origin) @ normal > 0.0      # penetration δ = −n·(r − o)
        touch[ok] = inside
        return touch

    def close(self) -> None:
        """Nothing to release: the worker threads of ``threads > 1`` belong to the compiled kernel (shared by
        its Simulators) and sleep on their own a fraction of a millisecond after a step. Kept so that code
        written for a thread pool (a gymnasium environment's ``close``) runs; the Stepper steps on after it."""


def _auto(robot, eng, rep, x0, o: SimOptions, dt: float):
    """method='auto' for stepping: the chooser's answer for a held command over 1000 periods from rest."""
    from hydropin.simulation.auto import choose_method

    T = 1000 * dt
    inp = piecewise_constant([0.0, 0.5 * T], np.zeros((2, robot.nu)))
    y0 = initial_vector(robot, x0, rep, o.initial_representation, o.casimir_reference)
    return choose_method(robot, rep, y0, packed_params(robot, None), inp, T, o.target_accuracy, engine=eng.name)


_REFERENCE_REFUSED = ("step-by-step runs are the compiled C loop's (one call per step for all environments): use "
                      "engine='auto' or 'compiled' (a C compiler and casadi: pip install hydropin[fast]).")


def check_stepping(n_envs: Any, threads: Any, substeps: Any, options: SimOptions,
                   explicit: bool = True) -> tuple[int, int, int | None]:
    """``n_envs``, ``threads`` and ``substeps`` checked against each other and the options: what
    :class:`hydropin.Simulator` checks when it is made (``explicit``: some was given, so stepping is meant) and
    the :class:`Stepper` when it is built.

    Returns
    -------
    (n_envs, threads, substeps) : (int, int, int or None)
    """
    if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
        raise OptionError(f"`n_envs` must be a positive whole number of environments, got {n_envs!r}.")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
        raise OptionError(f"`threads` must be a positive whole number, got {threads!r}.")
    if substeps is not None:
        substeps = check_whole(substeps, "substeps")
        if options.method != "auto" and options.method not in FIXED_STEP_METHODS:
            raise OptionError(f"`substeps` sets the steps of a fixed-step method per period; method "
                              f"{options.method!r} chooses its own steps (set `rtol`/`max_step`), or use method='RK4'.")
    if explicit and options.engine == "reference":
        raise OptionError(_REFERENCE_REFUSED)
    return int(n_envs), int(threads), substeps


def check_whole(value: Any, name: str) -> int:
    """A positive whole number, or an OptionError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1 or not math.isfinite(value):
        raise OptionError(f"`{name}` must be a positive whole number, got {value!r}.")
    return int(value)
