"""Batches of designs: N parameter sets of one robot topology in one compiled call.

Step of the data flow: *simulate* (the optimisation workload). All designs share the Pinocchio
model and the compiled kernel; each design contributes one row of runtime parameters and one
initial state. Without an executor the whole batch runs in one call into the compiled loop;
with a ``concurrent.futures``-compatible executor (``ThreadPoolExecutor`` works in parallel
because the compiled call releases the GIL; ``ProcessPoolExecutor`` and dask's
``client.get_executor()`` also work) the batch is split into chunks, one call per chunk.

Results are stacked time-major per design: ``states`` is ``(B, N, nx)``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from hydropin.circuit import Circuit
from hydropin.derived import trajectory_from_states
from hydropin.engines import get_engine, model_fingerprint
from hydropin.engines.base import Stats, failure_message, fixed_grid
from hydropin.errors import DesignError, HydropinError, OptionError, SimulationError
from hydropin.robot import Robot, State
from hydropin.schema import check_params, pack_params
from hydropin.simulate import default_atol, initial_vector, make_representation, prepare_run
from hydropin.summary import SUMMARY_SCALARS, WATCH_STATS, Summary, summarize, watch_size
from hydropin.validity import check_batch, states_problems

__all__ = ["BatchResult", "apply_design", "simulate_batch"]

DEFAULT_SAMPLES = 101


def apply_design(robot, design) -> Any:
    """A design variant of ``robot``.

    Parameters
    ----------
    robot : Robot
    design : Robot or mapping
        A Robot (used as is; it must share ``robot``'s topology), or a mapping whose keys are
        cylinder names or indices (values: keyword arguments of :meth:`Robot.replace_cylinder`,
        e.g. ``{"cyl1": {"base_point": (0, 0, 0.12)}}``), ``"all"`` (fields applied to every
        cylinder) and ``"fluid"`` (keyword arguments of :meth:`Robot.with_fluid`).

    Returns
    -------
    Robot
    """
    if isinstance(design, Robot):
        return design
    if not isinstance(design, Mapping):
        raise DesignError(
            "a design must be a Robot or a mapping {cylinder: {field: value}, 'fluid': {...}}; "
            f"got {type(design).__name__}."
        )
    # The batch mapping is a shorthand for a design table (Robot.with_design builds every variant).
    table: dict[str, Any] = {"cylinders": []}
    for key, changes in design.items():
        if not isinstance(changes, Mapping):
            raise DesignError(f"design entry {key!r} must map field names to values, got {changes!r}.")
        if key == "fluid":
            table["fluid"] = dict(changes)
        elif key == "all":
            table["cylinders"] += [{"name": name, **changes} for name in robot.cylinder_names]
        else:
            table["cylinders"].append({"name": robot.cylinders[robot.cylinder_index(key)].name, **changes})
    return robot.with_design(table)


@dataclass
class BatchResult:
    """Stacked results of a batch of designs.

    Attributes
    ----------
    t : (N,) array [s]
        Output times (shared by all designs).
    states : (B, N, nx) array
        State vectors ``[q, v, h1, h2]`` of ``representation`` (NaN rows for failed designs when
        ``on_failure="nan"``); (B, 0, nx) with ``keep="summary"``.
    representation : str
    robots : list of Robot
        The design variants, in order.
    summary_table : (B, W, len(WATCH_STATS)) array or None
        The loop's reductions (:mod:`hydropin.summary`); see :attr:`summaries`.
    rhs_count, steps, rejected_steps, status : (B,) int arrays
        Per-design integrator statistics; status 0 = ok, -1 max_steps reached, -2 step size
        underflow, -3 non-finite state, -6 a piston left its stroke.
    t_stop : (B,) float array [s]
        Time each design reached (``duration`` unless it failed).
    failures : list of (str or None)
        Per design: None if it finished, else the message a single run would raise (what
        failed, when, which cylinder, and the fix); states after ``t_stop`` are NaN.
    stats : dict
        Batch-level: wall_time [s] (kernel calls only), setup_time [s], method, engine, chunks.
    """

    t: np.ndarray
    states: np.ndarray
    representation: str
    robots: list
    rhs_count: np.ndarray
    steps: np.ndarray
    rejected_steps: np.ndarray
    status: np.ndarray
    t_stop: np.ndarray | None = None
    failures: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    summary_table: np.ndarray | None = None
    _options: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def summaries(self) -> list:
        """Per design, its :class:`~hydropin.summary.Summary` (None for a failed design).

        Full level (forces, flows, supply energy, endpoint force) with ``keep="summary"``, else the
        check level the loop reduced for the validity warnings (None entries without it).
        """
        tab = self.summary_table
        if tab is None:
            return [None] * len(self)
        return [Summary(r, tab[b], self.t) if self.status[b] == 0 and np.isfinite(tab[b, 0, 0]) else None
                for b, r in enumerate(self.robots)]

    def summary(self, name: str) -> np.ndarray:
        """One objective scalar of :class:`~hydropin.summary.Summary` for every design, (B,) or (B, m)
        (NaN for failed designs), e.g. ``result.summary("peak_pressure")``."""
        if name not in SUMMARY_SCALARS:
            raise OptionError(f"unknown summary scalar {name!r}; choose one of {list(SUMMARY_SCALARS)} "
                              "(or read result.summaries[b][quantity] for any watched quantity).")
        vals = [None if s is None else getattr(s, name) for s in self.summaries]
        ref = next((np.asarray(v, float) for v in vals if v is not None), np.array(np.nan))
        return np.array([np.full(ref.shape, np.nan) if v is None else np.asarray(v, float) for v in vals])

    @property
    def q(self) -> np.ndarray:
        """(B, N, nq) joint positions."""
        nq = self.robots[0].nq
        return self.states[:, :, :nq]

    @property
    def v(self) -> np.ndarray:
        """(B, N, nv) joint velocities."""
        r = self.robots[0]
        return self.states[:, :, r.nq:r.nq + r.nv]

    @property
    def ok(self) -> np.ndarray:
        """(B,) bool: designs that finished."""
        return self.status == 0

    def _rep(self, i: int):
        return make_representation(self.robots[i], self._options.get("rep", self.representation),
                                   self._options.get("casimir_reference", "mid"))

    def pressures(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(p_cap, p_head), each (N, m) [Pa], of design ``i`` (computed from its states)."""
        robot = self.robots[i]
        rep = self._rep(i)
        n, m = robot.nq + robot.nv, robot.m
        X = self.states[i]
        out = [rep.pressures_from_state(robot, x[:robot.nq], x[n:n + m], x[n + m:n + 2 * m]) for x in X]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def rerun_findings(self, i: int) -> list:
        """The validity findings of design ``i`` from a rerun that keeps its samples (a batch run with
        ``keep="summary"`` has none to look at); :func:`hydropin.validity.states_problems`."""
        run = self._options["rerun"]
        k = run["index"][i]
        opts = dataclasses.replace(run["options"], watch=None, keep_states=True, atol=run["options"].atol[k])
        robot, rep = self.robots[i], self._rep(i)
        raw = get_engine(run["engine"]).run(robot, rep, run["X0"][k][None], run["P"][k][None], opts)
        return states_problems(robot, rep, self.t, raw.X[0])

    def trajectory(self, i: int):
        """The full :class:`hydropin.Trajectory` (derived quantities) of design ``i``."""
        stats = {"engine": self.stats.get("engine"), "method": self.stats.get("method"),
                 "representation": self.representation, "rhs_count": int(self.rhs_count[i]),
                 "steps": int(self.steps[i]), "batch_index": i}
        return trajectory_from_states(self.robots[i], self.t, self.states[i], representation=self._rep(i),
                                      inputs=self._options.get("inputs"), stats=stats,
                                      external_force=self._options.get("external_force"))


def _initial_state(r, x0, b: int, B: int, rep, initial_representation: str, casimir_reference: str):
    """Initial state vector of design ``b`` (robot ``r``) in ``rep``."""
    if x0 is None:   # rest_state builds its State through Robot.state, which checks it: no second check
        return r.rest_state().vector(r, rep)
    if callable(x0):
        return initial_vector(r, x0(r), rep, initial_representation, casimir_reference)
    if isinstance(x0, State):
        return initial_vector(r, x0, rep, initial_representation, casimir_reference)
    if isinstance(x0, Sequence) and len(x0) == B and all(isinstance(s, State) for s in x0):
        return initial_vector(r, x0[b], rep, initial_representation, casimir_reference)
    arr = np.asarray(x0, dtype=float)
    nx = r.nx
    if arr.shape == (nx,):
        arr = np.broadcast_to(arr, (B, nx))
    if arr.shape != (B, nx):
        raise OptionError(
            f"`x0` must be None (rest states), a State, a callable robot -> State, a list of {B} States, "
            f"or an array ({nx},) / ({B}, {nx}) of {initial_representation!r} vectors; got shape {arr.shape}."
        )
    return initial_vector(r, arr[b], rep, initial_representation, casimir_reference)


def _run_chunk(payload: dict):
    """Worker: one engine call for a chunk of designs (module level, so processes can import it)."""
    run = get_engine(payload["engine"]).run(payload["robot"], payload["rep"], payload["X0"], payload["P"],
                                            payload["options"])
    return run


def simulate_batch(robot, designs: Sequence, x0=None, *, duration: float = 1.0, inputs=None,
                   representation: str = "pressure", method: str = "RK45", rtol: float = 1e-8, atol=None,
                   t_eval=None, dt: float | None = None, executor=None, chunks: int | None = None,
                   initial_representation: str = "pressure", casimir_reference: str = "mid",
                   external_force=None, max_step: float = np.inf, max_steps: int = 50_000_000,
                   on_failure: str = "raise", compiler: str | None = None, engine: str = "compiled",
                   max_wall_time: float = math.inf, warn: bool = True, keep: str = "states",
                   accuracy: float | None = None, controller=None, environment=None) -> BatchResult:
    """Simulate many designs of one robot topology with the compiled engine.

    Parameters
    ----------
    robot : Robot
        The base design (its Pinocchio model and cylinder topology are shared by all designs).
    designs : sequence of Robot or mappings
        See :func:`apply_design`. Designs may change attachment points, areas, stroke, dead
        volumes, valve coefficient, friction, mid-stroke length and the fluid (supply/tank
        pressure, bulk modulus), but not which links the cylinders join.
    x0 : None, State, callable robot -> State, list of States, or (nx,) / (B, nx) array
        Initial states; default: each design's gravity-balanced rest state at ``q_nominal``.
    duration : float [s]
    inputs : hydropin.inputs.Input or None
        One input shared by all designs (sine, step, sampled, piecewise_constant).
    representation, method, rtol, atol, dt, max_step, max_steps, max_wall_time, accuracy :
        As :func:`hydropin.simulate`. ``method="auto"`` chooses per design and runs the batch with
        the most demanding choice (RK4 at the smallest step when every design chose RK4, else
        ROS23 at the smallest tolerance), so ``accuracy`` holds for every design.
    engine : {"compiled", "reference"}
        The compiled engine runs the whole batch in one call per chunk; the reference engine
        loops over the designs in Python (slow; the ground truth).
    t_eval : (N,) array [s], optional
        Output times shared by all designs; default 101 evenly spaced samples of [0, duration].
    executor : concurrent.futures.Executor-like, optional
        Anything with ``map(fn, iterable)``; the batch is split into ``chunks`` parts
        (default: the executor's worker count, else ``os.cpu_count()``).
    on_failure : {"raise", "nan"}
        Raise on the first failed design, or keep NaN states, its status code and the message
        in ``failures`` (an invalid design gets status -8 and does not stop the others).
    compiler : str, optional
        C compiler (``"none"``: casadi fallback).
    warn : bool
        Check every finished design's output samples and issue one
        :class:`~hydropin.errors.HydropinWarning` per cause for the whole batch, naming how many
        designs show it and the first one (:func:`hydropin.validity.check_batch`); failed designs
        are not checked. False skips the check.
    keep : {"states", "summary"}
        ``"states"``: every design's samples (``states``, (B, N, nx)). ``"summary"``: only the
        reductions of :mod:`hydropin.summary` over the samples (``summaries``: peak pressures,
        stroke margins, forces, flows, supply energy, endpoint force), computed in the C loop as
        it goes; memory does not grow with N, and no trajectory is made.
    controller, environment : optional
        As in :func:`hydropin.simulate`: every design runs under the controller (its gains are runtime
        parameters, so ``designs`` may vary them through the robot's elements) and with the loads. The
        designs share one target input; a target without an explicit ``start`` begins where the first
        design's channels are at its initial state.

    Returns
    -------
    BatchResult
        ``states`` of shape ``(B, N, nx)``.
    """
    setup = time.perf_counter()
    if keep not in ("states", "summary"):
        raise OptionError(f"`keep` must be 'states' or 'summary', got {keep!r}.")
    if on_failure not in ("raise", "nan"):
        raise OptionError(f"`on_failure` must be 'raise' or 'nan', got {on_failure!r}.")
    designs = list(designs)
    if not designs:
        raise DesignError("`designs` is empty; give at least one design.")
    eng = get_engine(engine)
    rep = make_representation(robot, representation, casimir_reference)
    if environment is not None:
        robot = robot.with_environment(environment)
    if controller is not None:
        robot = robot.with_controller(controller)
    if robot.controller is not None and inputs is not None:
        raise OptionError(f"robot '{robot.name}' runs under a {robot.controller.kind} controller: its targets are "
                          "the input; pass `inputs=None`.")
    te = np.linspace(0.0, duration, DEFAULT_SAMPLES) if t_eval is None and isinstance(duration, (int, float)) \
        and not isinstance(duration, bool) and np.isfinite(duration) and duration > 0 else t_eval
    B = len(designs)
    auto = method == "auto"
    if auto and dt is not None:
        raise OptionError("method='auto' chooses the step itself; drop `dt`, or pick a fixed method.")
    if not auto and accuracy is not None:
        raise OptionError(f"`accuracy` is the target of method='auto'; with method={method!r} set `rtol` or `dt` "
                          "instead, or pass method='auto'.")
    opts, d_const = prepare_run(
        robot, eng, rep, duration=duration, method="RK45" if auto else method, rtol=rtol, atol=atol, t_eval=te, dt=dt,
        max_step=max_step, first_step=None, max_steps=max_steps, inputs=inputs, external_force=external_force,
        external_force_frame=None, max_wall_time=max_wall_time, designs=B,
        engine_options={} if compiler is None else {"compiler": compiler})
    te = opts.t_eval
    # Each design on its own: one bad design is reported (on_failure="nan") and the rest still run.
    robots, X0, P, atols, failures = [], [], [], [], [None] * B
    variants: list = []
    for b, design in enumerate(designs):
        try:
            variants.append(_variant(robot, design, b))
        except OptionError:
            raise
        except (HydropinError, ValueError, TypeError) as exc:
            variants.append(exc)
    # One kernel for the batch: the optional circuit terms of every design are compiled in (a term with
    # zero coefficients is exact), so no design's friction or leakage is silently left out.
    union = robot.circuit
    for r in variants:
        if isinstance(r, Robot):
            union = union.union(r.circuit)
    if union != robot.circuit:
        forced = Circuit(**{f: getattr(union, f) for f in Circuit.OPTIONAL})
        robot = dataclasses.replace(robot, effects=forced)
        rep = make_representation(robot, representation, casimir_reference)
        variants = [dataclasses.replace(r, effects=forced) if isinstance(r, Robot) else r for r in variants]
    for b, design in enumerate(designs):
        try:
            r = variants[b]
            if not isinstance(r, Robot):
                raise r
            rb = make_representation(r, rep)
            x0_b = _initial_state(r, x0, b, B, rb, initial_representation, casimir_reference)
            Pb = pack_params(r, external_force=d_const)
            check_params(r, Pb, f" (design {b})")
            X0.append(x0_b)
            P.append(Pb)
            atols.append(default_atol(r, rb, rtol) if atol is None else opts.atol)
        except OptionError:
            raise
        except (HydropinError, ValueError, TypeError) as exc:  # unknown cylinder/field, NaN, impossible value
            msg = str(exc) if str(exc).startswith("design ") else f"design {b} ({design!r}) is invalid: {exc}"
            if on_failure == "raise":
                raise DesignError(msg) from None
            failures[b] = msg
            r = robot
        robots.append(r)
    good = [b for b in range(B) if failures[b] is None]
    if robot.controller is not None and good:
        # One target input for the batch; a target without an explicit start begins where the first
        # design's channels are at its initial state (give `start=` when the designs start elsewhere).
        from hydropin.simulate import measured_channels

        r0 = robots[good[0]]
        target = r0.controller.target_input(r0, measured_channels(r0, make_representation(r0, rep), X0[0]))
        opts = dataclasses.replace(opts, inputs=target)
    choice_stats: dict = {}
    if auto and good:
        method, rtol, dt, choice_stats = _auto_for_batch(robots, good, X0, P, opts, accuracy, eng, rep)
        opts = dataclasses.replace(opts, method=method, rtol=rtol, dt=dt)
        if atol is None:
            atols = [default_atol(robots[b], make_representation(robots[b], rep), rtol) for b in good]
    nx, N = robot.nx, te.size
    keep_states = keep == "states"
    X = np.full((B, N if keep_states else 0, nx), np.nan)
    W = watch_size(robot, "full" if not keep_states else "check") if robot.m else 0
    table = np.full((B, W, len(WATCH_STATS)), np.nan) if W and (warn or not keep_states) else None
    opts = dataclasses.replace(opts, watch=None if table is None else "full" if not keep_states else "check",
                               keep_states=keep_states)
    stats_rows = [Stats(status=-8, t_stop=0.0) for _ in range(B)]
    setup = time.perf_counter() - setup
    start = time.perf_counter()
    n_chunks, info = 0, {}
    if good:
        X0g, Pg = np.stack(X0), np.stack(P)
        opts = dataclasses.replace(opts, atol=np.stack(atols))
        if executor is None:
            parts = [_run_chunk({"engine": eng.name, "robot": robot, "rep": rep, "X0": X0g, "P": Pg, "options": opts})]
        else:
            n_chunks = chunks or getattr(executor, "_max_workers", None) or os.cpu_count() or 1
            n_chunks = max(1, min(int(n_chunks), len(good)))
            bounds = np.linspace(0, len(good), n_chunks + 1).astype(int)
            payloads = [{"engine": eng.name, "robot": robot, "rep": rep, "X0": X0g[a:b], "P": Pg[a:b],
                         "options": dataclasses.replace(opts, atol=opts.atol[a:b])}
                        for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
            parts = list(executor.map(_run_chunk, payloads))
        n_chunks = max(n_chunks, 1)
        st_g = [s for p in parts for s in p.stats]
        info = parts[0].info
        if keep_states:
            Xg = np.concatenate([np.asarray(p.X) for p in parts], axis=0)
            X[good] = Xg
        if table is not None:
            table[good] = _chunk_summaries(parts, rep, robots, good, te, opts, keep_states)
        for k, b in enumerate(good):
            stats_rows[b] = st_g[k]
    wall = time.perf_counter() - start
    for b in good:
        st = stats_rows[b]
        if not st.ok:
            failures[b] = failure_message(robots[b], method, eng.name, st, f" (design {b})")
            if on_failure == "raise":
                raise SimulationError(failures[b])
    stats = {"engine": eng.name, "method": method, "representation": rep.name, "wall_time": wall,
             "setup_time": setup, "chunks": n_chunks, "designs": B, "rtol": rtol, "duration": opts.duration, **info,
             **choice_stats}
    if opts.method in ("RK4", "ABM4"):
        stats["dt"] = fixed_grid(opts.duration, opts.dt)[1]
    col = lambda name: np.array([getattr(s, name) for s in stats_rows])  # noqa: E731
    result = BatchResult(t=te, states=X, representation=rep.name, robots=robots, rhs_count=col("rhs_count"),
                         steps=col("steps"), rejected_steps=col("rejected_steps"), status=col("status"),
                         t_stop=col("t_stop").astype(float), failures=failures, stats=stats, summary_table=table,
                         _options={"inputs": opts.inputs, "external_force": external_force, "rep": rep,
                                   "rerun": {"engine": eng.name, "options": opts, "index": {b: k for k, b in
                                                                                       enumerate(good)},
                                             "X0": X0, "P": P},
                                   "casimir_reference": casimir_reference})
    if warn:
        check_batch(result)
    return result


def _auto_for_batch(robots, good, X0, P, opts, accuracy, eng, rep):
    """One method for the batch from every design's choice (:func:`hydropin.auto.choose_methods`, the
    designs' :func:`~hydropin.auto.choose_method` as arrays): RK4 at the smallest chosen step when every
    design chose RK4, else ROS23 at the smallest chosen tolerance (on the reference engine, Radau), so
    the accuracy holds for every design."""
    from hydropin.auto import choose_methods  # only method="auto" loads the chooser

    target = 1e-6 if accuracy is None else accuracy
    choices = choose_methods([robots[b] for b in good], [make_representation(robots[b], rep) for b in good],
                             np.stack(X0), np.stack(P), opts.inputs, opts.duration, target, engine=eng.name)
    rk4 = [c for c in choices if c.method == "RK4"]
    if len(rk4) == len(choices):
        method, rtol, dt = "RK4", opts.rtol, min(c.dt for c in rk4)
    else:
        ros = [c for c in choices if c.method != "RK4"]
        method, rtol, dt = "ROS23", min(c.rtol for c in ros), None
    if method == "ROS23" and "ROS23" not in eng.methods:
        method = "Radau"
    stats = {"requested_method": "auto", "auto_accuracy": target,
             "auto_error_estimate": max(c.error_estimate for c in choices),
             "auto_methods": {m: sum(c.method == m for c in choices) for m in ("RK4", "ROS23")},
             "auto_reason": f"{len(rk4)} of {len(choices)} designs chose RK4; the batch runs {method} at "
                            + (f"dt = {dt:.3g} s" if dt else f"rtol = {rtol:.3g}") + " (the most demanding design)"}
    return method, rtol, dt, stats


def _chunk_summaries(parts, rep, robots, good, te, opts, keep_states: bool) -> np.ndarray:
    """(len(good), W, K) reductions of the good designs: the engine's own, else from their samples."""
    if all(p.summary is not None for p in parts):
        return np.concatenate([p.summary for p in parts], axis=0)
    # An engine without the loop's reductions (the reference engine, casadi's VM): the definition,
    # from the derived arrays of each design's samples.
    level = "check" if keep_states else "full"
    Xg = np.concatenate([np.asarray(p.X) for p in parts], axis=0)
    out = []
    for k, b in enumerate(good):
        r = robots[b]
        tr = trajectory_from_states(r, te, Xg[k], representation=make_representation(r, rep), inputs=opts.inputs)
        out.append(summarize(r, tr, level).table)
    return np.stack(out)


def _variant(robot, design, b: int):
    """Design ``b`` as a robot variant of ``robot``'s topology (DesignError naming the design)."""
    try:
        r = apply_design(robot, design)
    except DesignError as exc:
        raise DesignError(f"design {b}: {exc}") from None
    except (HydropinError, ValueError, TypeError) as exc:
        raise DesignError(f"design {b} ({design!r}) is invalid: {exc}") from None
    if r.model is not robot.model and model_fingerprint(r.model) != model_fingerprint(robot.model):
        raise DesignError(
            f"design {b} ('{r.name}') has another topology than '{robot.name}' (the model differs); "
            "a batch shares one compiled kernel: split it by topology."
        )
    if (r.params.base_joint != robot.params.base_joint).any() or (r.params.rod_joint != robot.params.rod_joint).any():
        raise DesignError(f"design {b}: cylinders attach to other joints than in '{robot.name}'; split the batch.")
    mine, base = r.circuit, robot.circuit
    if not mine.same_layout(base):
        raise DesignError(f"design {b}: its circuit has other states or another fluid model than '{robot.name}' "
                          f"({mine.key()} vs {base.key()}: spool orders, pump supply, relief, accumulator, air, "
                          "cavitation and β(p) change the state vector or the equations); a batch shares one "
                          "kernel: give the base robot the same spool dynamics and supply, or split the batch.")
    return r
