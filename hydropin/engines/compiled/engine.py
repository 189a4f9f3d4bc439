"""Compiled engine: the whole time loop (RHS + integrator + output sampling) in generated C.

Step of the data flow: *engines*. For a robot topology and representation, the full hydraulic
RHS is expressed in casadi SX (:mod:`hydropin.engines.compiled.rhs`, a symbolic Featherstone ABA
built from the Pinocchio model), generated as C, ``#include``-d into a hand-written driver
(:mod:`hydropin.engines.compiled.driver`: RK4, ABM4, scipy-exact RK45 / RK23 with error control
and dense output, and the linearly implicit Rosenbrock methods ROS23, RODAS4 and RODAS4P2 with the
exact Jacobian), compiled once with gcc and cached (:mod:`hydropin.engines.compiled.codegen`).
Python calls the library once per simulation (or per batch); it never runs per step.

Design parameters (attachment points, areas, stroke, dead volumes, valve coefficient, supply and
tank pressure, bulk modulus, mid-stroke length, friction, damping, a constant end-effector force)
are runtime inputs: every design of a sweep reuses one binary.

Without a C compiler the engine falls back to casadi's own virtual machine (a one-line warning):
fixed-step methods run as a casadi ``mapaccum`` over all steps and the adaptive methods are
replaced by casadi's CVODES (Adams for RK45/RK23, BDF with the exact Jacobian for the Rosenbrock
methods) with the same tolerances — still no Python per step.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import threading
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from hydropin.cache import Cache, memo
from hydropin.engines.abi import INPUT_CODES, METHOD_CODES, WATCH_CODES, InputKind, Status
from hydropin.engines.base import Engine, RawRun, RunOptions, Stats, fixed_grid
from hydropin.engines.compiled.codegen import build_kernel, find_compiler, kernel_key
from hydropin.engines.compiled.fallback import run_fallback
from hydropin.engines.compiled.rhs import build_rhs_function, topology_key
from hydropin.engines.compiled.toolchain import lane_isa
from hydropin.engines.integrators import ROSENBROCK_METHODS
from hydropin.engines.watch import WATCH_LEVELS
from hydropin.errors import OptionError
from hydropin.physics.plant.elements import sample_period
from hydropin.physics.schema import ParamLayout, check_params

__all__ = ["get_kernel", "encode_input", "COMPILED_METHODS", "INPUT_KINDS", "run_kernel", "BoundKernel",
           "CompiledEngine"]

COMPILED_METHODS = tuple(METHOD_CODES)
#: Input kinds of :mod:`hydropin.physics.inputs` -> code of the C driver and layout of its data
#: (:class:`hydropin.engines.abi.InputKind`).
INPUT_KINDS = {k.kind: (int(k), k.text) for k in InputKind}
#: Steps an adaptive run without output times records before it asks for more room (a bound setting then keeps
#: the room its runs needed).
RECORD_CAPACITY = 4096
_STATUS, _OUTPUTS = Stats.ROW.index("status"), Stats.ROW.index("outputs")
_RECORD_FULL = int(Status.RECORD_FULL)
_FAIL_CYLINDER, _T_STOP = Stats.ROW.index("fail_cylinder"), Stats.ROW.index("t_stop")


def encode_input(inputs, m: int) -> tuple[int, int, np.ndarray]:
    """The driver's ``(kind, n, data)`` of a :mod:`hydropin.physics.inputs` object (None: valves closed).

    The code is the ABI table's for the input's ``kind`` (:data:`hydropin.engines.abi.INPUT_CODES`), the
    data the input's own encoding (its layout: :class:`hydropin.engines.abi.InputKind`).

    Raises
    ------
    OptionError
        For a Python callable input (reference engine only), or an input kind the C loop does not know.
    """
    if inputs is None:
        return int(InputKind.ZERO), 0, np.zeros(1)
    _, n, data = inputs.encoded(m)
    code = INPUT_CODES.get(inputs.kind)
    if code is None:
        raise OptionError(f"engine='compiled' has no input kind {inputs.kind!r}; its C loop knows "
                          f"{sorted(INPUT_CODES)}. Use one of them or engine='reference'.")
    return code, n, data


class _Kernel:
    """A compiled kernel, or its casadi fallback, with provenance (for stats)."""

    def __init__(self, impl, source: str, build_time: float, function_factory, stroke_factory=None):
        self.stroke_factory = stroke_factory
        self.impl = impl
        self.source = source              # "memory", "disk", "built" or "casadi-fallback"
        self.build_time = build_time
        self.function_factory = function_factory
        self._fn = None

    def function(self):
        if self._fn is None:
            self._fn = self.function_factory()
        return self._fn

    def stroke_function(self):
        """casadi ``hp_stroke(x, u, p) -> r (m,)`` (fallback stroke check), or None."""
        return None if self.stroke_factory is None else self.stroke_factory()


#: Kernels found by this process, by cache key.
KERNELS = Cache("engines.compiled.kernels", maxsize=256)
_warned_fallback = False


def get_kernel(robot, representation: str, *, with_external_force: bool = False,
               compiler: str | None = None, with_jacobian: bool = False, lanes: bool = False) -> _Kernel:
    """The compiled kernel for a robot topology and representation (memory -> disk cache -> gcc).

    Parameters
    ----------
    robot : Robot
    representation : {"pressure", "casimir", "reduced"}
    with_external_force : bool
    compiler : str, optional
        C compiler; default ``$CC``/gcc/cc/clang. ``"none"`` forces the casadi fallback.
    with_jacobian : bool
        Also compile the exact Jacobian and the Rosenbrock methods (``method="ROS23"``, ``"RODAS4"``,
        ``"RODAS4P2"``); another binary, built on first use.
    lanes : bool
        Also step environments in vector lanes (:mod:`hydropin.engines.compiled.lanes`; many environments of a
        :class:`hydropin.Simulator` with RK4); another binary, built on first use.
    """
    global _warned_fallback
    start = time.perf_counter()
    rep_key = representation.key() if hasattr(representation, "key") else str(representation)
    topo = memo(robot, ("topology", rep_key, with_external_force),
                lambda: topology_key(robot, representation, with_external_force=with_external_force))
    key = memo(robot, ("kernel_key", topo, with_jacobian, lanes),
               lambda: kernel_key(topo, "jacobian" if with_jacobian else "rhs",
                                  *(["lanes", lane_isa()] if lanes else [])))
    k = None if compiler == "none" else KERNELS.peek(key)
    if k is not None:
        return _Kernel(k.impl, "memory", time.perf_counter() - start, k.function_factory, k.stroke_factory)
    nx, m, nq = robot.nx, robot.m, robot.nq
    lay = ParamLayout.of(robot)

    def factory():
        return build_rhs_function(robot, representation, with_external_force=with_external_force)

    def stroke_factory():
        return build_rhs_function(robot, representation, name="hp_stroke", outputs="stroke")

    def watch_factory():
        return tuple(build_rhs_function(robot, representation, name=f"hp_{level}", outputs=level)
                     for level in WATCH_LEVELS)

    def jacobian_factory():
        return (build_rhs_function(robot, representation, with_external_force=with_external_force,
                                   name="hp_jac_full", outputs="jacobian"), nq)

    def update_factory():
        return build_rhs_function(robot, representation, name="hp_update", outputs="update")

    cc = None if compiler == "none" else (compiler or find_compiler())
    if cc is None:
        if not _warned_fallback:
            why = "compiler='none'" if compiler == "none" else "no C compiler found"
            warnings.warn(f"hydropin: {why}; the compiled engine runs in casadi's virtual machine "
                          "(slower; install gcc for full speed).", RuntimeWarning, stacklevel=3)
            _warned_fallback = True
        k = _Kernel(None, "casadi-fallback", 0.0, factory, stroke_factory if m else None)
        k.build_time = time.perf_counter() - start
        return k

    rep_name = getattr(representation, "name", representation)
    jac_label = ", with the Jacobian for the Rosenbrock methods"
    impl = build_kernel(key, factory, nx=nx, nu=robot.nu, np_=lay.size, nq=nq, compiler=cc,
                        with_jacobian=with_jacobian, make_stroke=stroke_factory if m else None,
                        make_watch=watch_factory if m else None,
                        make_update=update_factory if sample_period(robot) else None, make_jacobian=jacobian_factory,
                        lanes=lanes, label=f"'{robot.name}' ({rep_name}{jac_label if with_jacobian else ''})")
    k = _Kernel(impl, "built" if impl.built else "disk", time.perf_counter() - start, factory,
                stroke_factory if m else None)
    return KERNELS.get(key, lambda: k)


_WAKE: list = []   # [(read, write), poll]: this process's wakeup pipe, and a poll object on its read end


def _forget_wake_pipe() -> None:   # a forked child makes its own: a signal to the child must not stop the parent
    _WAKE.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_wake_pipe)


def _wake_pipe() -> tuple[tuple[int, int], Any]:
    """This process's non-blocking wakeup pipe and a poll object on its read end (None where select.poll is
    missing), made once per process."""
    if not _WAKE:
        pipe = os.pipe()
        for fd in pipe:
            os.set_blocking(fd, False)
        poll = None
        if hasattr(select, "poll"):
            poll = select.poll()
            poll.register(pipe[0], select.POLLIN)
        _WAKE[:] = [pipe, poll]
    return _WAKE[0], _WAKE[1]


class interrupt_fd:
    """``with interrupt_fd() as fd``: a non-blocking fd that becomes readable when a signal arrives (Ctrl-C,
    SIGTERM), or -1.

    Python's C-level signal handler writes to the wakeup fd even while the compiled loop holds the
    thread, so the loop can poll it and stop within milliseconds; the Python-level handler (e.g.
    KeyboardInterrupt) then runs as usual once the call returns. Only the main thread receives
    signals, so elsewhere this gives -1. One pipe per process serves every run (a pipe per run would
    add two system calls to every call); it is drained before a run. A class rather than a generator
    context manager: it is entered around every compiled call.
    """

    __slots__ = ("_old",)

    def __enter__(self) -> int:
        self._old = None
        if threading.current_thread() is not threading.main_thread():
            return -1
        try:
            (r, w), poll = _wake_pipe()
            # bytes of signals a previous run did not read (asked first: an empty read raises, which costs more)
            while poll is None or poll.poll(0):
                try:
                    if not os.read(r, 256):
                        break
                except BlockingIOError:
                    break
            self._old = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        except (ValueError, OSError):   # e.g. an embedded interpreter without signal support
            return -1
        return r

    def __exit__(self, *exc) -> bool:
        if self._old is not None:
            signal.set_wakeup_fd(self._old)
        return False


def run_kernel(kernel: _Kernel, method: str, X0: np.ndarray, P: np.ndarray, *, duration: float,
               dt: float | None, rtol: float, atol: np.ndarray, t_eval: np.ndarray | None,
               inputs, max_step: float = np.inf,
               first_step: float | None = None, max_steps: int = 50_000_000, max_wall_time: float = np.inf,
               watch: str | None = None, keep_states: bool = True, period: float | None = None):
    """Run a batch through a kernel (compiled or fallback); arguments are checked by the caller.

    ``watch`` (``"check"``, ``"full"`` or None) asks the C loop for the reductions of
    :mod:`hydropin.results.summary` over the output samples (the fallback has none: the caller reduces);
    ``keep_states=False`` with it keeps only those (``X`` is then one design's buffer).

    Returns
    -------
    t : (N,) array or list of (N_b,) arrays
        Output times (a list only for adaptive runs without ``t_eval``, where each design has its
        own steps).
    X : (B, N, nx) array, or list of (N_b, nx) arrays (same case)
    stats : list of B Stats
        Each design's counts, status and time reached.
    wall : float
        Seconds spent in the loop.
    summary : (B, W, len(WATCH_STATS)) array or None
    """
    return BoundKernel(kernel, method, P, duration=duration, dt=dt, rtol=rtol, atol=atol, t_eval=t_eval,
                       inputs=inputs, max_step=max_step, first_step=first_step, max_steps=max_steps,
                       max_wall_time=max_wall_time, watch=watch, keep_states=keep_states, period=period)(X0)


class BoundKernel:
    """:func:`run_kernel` with everything but the initial states fixed: ``BoundKernel(kernel, method, P,
    **options)(X0)`` equals ``run_kernel(kernel, method, X0, P, **options)``.

    The input is encoded, the output grid made and the C arguments converted once, so a setting run
    from many starts (a kept ``hp.simulate`` set-up, ``hp.prepare``) pays them once
    (benchmarks/bench_call_overhead.py measures what remains per call).
    """

    def __init__(self, kernel: _Kernel, method: str, P: np.ndarray, *, duration: float, dt: float | None,
                 rtol: float, atol: np.ndarray, t_eval: np.ndarray | None, inputs, max_step: float = np.inf,
                 first_step: float | None = None, max_steps: int = 50_000_000, max_wall_time: float = np.inf,
                 watch: str | None = None, keep_states: bool = True, period: float | None = None,
                 check: np.ndarray | None = None):
        kind, n_in, data = encode_input(inputs, inputs.m)
        if period and kernel.impl is None:
            raise OptionError("a sampled controller (rate=...) needs the compiled loop (a C compiler); without one "
                              "use engine='reference' or a continuous controller (rate=None).")
        if method in ("RK4", "ABM4"):
            n, h = fixed_grid(duration, dt)
            t_out = h * np.arange(n + 1) if t_eval is None else np.asarray(t_eval, dtype=float)
        else:
            n, h = 0, 0.0
            t_out = None if t_eval is None else np.asarray(t_eval, dtype=float)
        self.kernel, self.P, self.max_wall_time = kernel, P, max_wall_time
        if kernel.impl is None:   # casadi's VM: its own loop, called with the same arguments each time
            self._fallback = dict(method=method, duration=duration, n=n, h=h, rtol=rtol, atol=atol, t_out=t_out,
                                  inputs=inputs, max_step=max_step, max_steps=max_steps)
            return
        self._fallback = None
        self._t_out = t_out
        # the recorded steps a run of this setting has room for: grown to what a run needed, so a setting
        # that needs more than RECORD_CAPACITY steps runs its loop twice once, not on every call
        self._capacity = RECORD_CAPACITY
        if watch not in WATCH_CODES:
            raise OptionError(f"`watch` must be one of {list(WATCH_CODES)}, got {watch!r}.")
        level = WATCH_CODES[watch]
        self._call = kernel.impl.bind(
            method, P, t0=0.0, t1=duration, dt=h, rtol=rtol, atol=atol,
            first_step=0.0 if first_step is None else first_step, max_step=max_step, max_steps=max_steps,
            input_kind=kind, input_n=n_in, input_data=data, t_eval=t_out, watch=level, keep_states=keep_states,
            sample_period=period or 0.0, check=check)

    def __call__(self, X0: np.ndarray, progress: Callable[[float], None] | None = None):
        """Run from ``X0`` (B, nx); returns ``(t, X, stats, wall, summary)`` as :func:`run_kernel`.

        ``progress(t)`` is called with the time reached [s], from a thread, a few times a second while the
        C loop runs (the casadi fallback reports nothing).
        """
        if self._fallback is not None:
            kernel, P, args = self.kernel, self.P, dict(self._fallback)
            if args["t_out"] is not None:    # its own times (returned to the caller, who may change them)
                args["t_out"] = args["t_out"].copy()
            duration = args["duration"]
            t_f, X_f, st_f, wall_f = run_fallback(kernel.function(), X0=X0, P=P, **args)
            rows = _fallback_stats(kernel, st_f, t_f, X_f, P, duration).tolist()
            return t_f, X_f, [Stats.from_row(row) for row in rows], wall_f, None
        call = self._call
        B = call.B
        cap = self._capacity
        t_stop = np.empty(B)
        deadline = time.monotonic() + self.max_wall_time
        wall = 0.0
        while True:
            start = time.perf_counter()
            budget = max(deadline - time.monotonic(), 0.0)
            if progress is None:
                with interrupt_fd() as fd:
                    t_rec, X, stats, summary = call(X0, capacity=cap, t_stop=t_stop, irq_fd=fd, wall_budget=budget)
            else:
                with interrupt_fd() as fd, _reporting(progress) as reached:
                    t_rec, X, stats, summary = call(X0, capacity=cap, t_stop=t_stop, irq_fd=fd, wall_budget=budget,
                                                    progress=reached)
            wall += time.perf_counter() - start   # a run that ran out of room counts too
            # the rows as Python ints: cheaper than numpy reductions for the few designs of most calls
            rows = stats.tolist()
            if t_rec is None or _RECORD_FULL not in [row[_STATUS] for row in rows]:
                break
            cap = self._capacity = max(row[_OUTPUTS] for row in rows) + 1
        runs = [Stats(*row, t) for row, t in zip(rows, t_stop.tolist())]   # the loop's counts, the time reached
        if t_rec is not None:
            return [t_rec[b, :row[_OUTPUTS]] for b, row in enumerate(rows)], \
                [X[b, :row[_OUTPUTS]] for b, row in enumerate(rows)], runs, wall, summary
        # a copy: the caller may change its times in place, and the loop reads these for every run
        return (None if self._t_out is None else self._t_out.copy()), X, runs, wall, summary


#: Seconds between two progress reports of a running C loop.
PROGRESS_INTERVAL = 0.2


@contextlib.contextmanager
def _reporting(progress: Callable[[float], None]):
    """The (1,) array the C loop writes the time it reached into, read by a thread that calls ``progress(t)``
    every :data:`PROGRESS_INTERVAL` seconds until the block ends."""
    reached = np.zeros(1)
    done = threading.Event()

    def report() -> None:
        while not done.wait(PROGRESS_INTERVAL):
            progress(float(reached[0]))

    watcher = threading.Thread(target=report, name="hydropin-progress", daemon=True)
    watcher.start()
    try:
        yield reached
    finally:
        done.set()
        watcher.join()


def _fallback_stats(kernel: _Kernel, st: np.ndarray, t, X, P: np.ndarray, duration: float) -> np.ndarray:
    """Widen the fallback's (B, 6) statistics to the compiled loop's (B, 8) and apply the stroke
    check to the output samples (the casadi VM has no per-step hook)."""
    B = st.shape[0]
    out = np.array(st, dtype=float)  # (B, 8) from run_fallback
    g = kernel.stroke_function()
    for b in range(B):
        Xb, tb = (X[b], np.asarray(t[b])) if isinstance(X, list) else (X[b], np.asarray(t))
        finite = np.all(np.isfinite(Xb), axis=1)
        k_nan = int(np.argmin(finite)) if not finite.all() else Xb.shape[0]   # first non-finite sample
        if k_nan < Xb.shape[0] and out[b, _STATUS] == Status.OK:
            out[b, _STATUS], out[b, _T_STOP] = Status.NON_FINITE, float(tb[k_nan])
        if g is None or k_nan == 0:
            continue
        r = np.array(g.map(k_nan)(Xb[:k_nan].T, 0.0, np.tile(P[b][:, None], (1, k_nan)))).T
        outside = np.abs(r) >= 1.0
        bad = np.flatnonzero(outside.any(axis=1))
        if bad.size:   # a piston left its stroke (at or before the first non-finite sample)
            k = int(bad[0])
            out[b, _STATUS], out[b, _T_STOP] = Status.STROKE, float(tb[k])
            out[b, _FAIL_CYLINDER] = int(np.flatnonzero(outside[k])[0])
            Xb[k:] = np.nan  # as the compiled loop: nothing after the failure
    return out


class CompiledEngine(Engine):
    """Generated C time loop (RK4, ABM4, RK45, RK23, ROS23, RODAS4, RODAS4P2); casadi's VM without a C compiler."""

    name = "compiled"
    methods = COMPILED_METHODS
    option_names = ("compiler", "derived")
    runs_without_cylinders = False   # the generated code's inputs are (m,) vectors

    def kernel(self, robot, representation, options: RunOptions, *, lanes: bool = False) -> "_Kernel":
        return get_kernel(robot, representation, with_external_force=options.external_force_frame is not None,
                          compiler=options.engine_options.get("compiler"),
                          with_jacobian=options.method in ROSENBROCK_METHODS, lanes=lanes)

    def run(self, robot, representation, X0, params, options: RunOptions) -> RawRun:
        return self.bind(robot, representation, params, options)(X0)

    def bind(self, robot, representation, params, options: RunOptions):
        kernel = self.kernel(robot, representation, options)
        P = np.atleast_2d(np.asarray(params, dtype=float))
        for b in range(P.shape[0]):
            check_params(robot, P[b], f" (design {b})" if P.shape[0] > 1 else "")
        loop = BoundKernel(
            kernel, options.method, P, duration=options.duration, dt=options.dt,
            rtol=options.rtol, atol=options.atol, t_eval=options.t_eval, inputs=options.inputs,
            max_step=options.max_step, first_step=options.first_step, max_steps=options.max_steps,
            max_wall_time=options.max_wall_time, watch=options.watch, keep_states=options.keep_states,
            period=sample_period(robot), check=options.check)
        info = [{"kernel": kernel.source, "kernel_time": kernel.build_time}]

        def run(X0, progress: Callable[[float], None] | None = None) -> RawRun:
            t, X, st, wall, summary = loop(X0 if getattr(X0, "ndim", 0) == 2 else np.atleast_2d(X0), progress)
            # the first run reports how its kernel was found; later runs found it in memory
            return RawRun(t, X, st, wall, info.pop() if info else {"kernel": "memory", "kernel_time": 0.0},
                          summary)

        return run
