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

import os
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from hydropin.errors import DesignError, SimulationError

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
    from hydropin.robot import Robot

    if isinstance(design, Robot):
        return design
    if not isinstance(design, Mapping):
        raise DesignError(
            f"a design must be a Robot or a mapping {{cylinder: {{field: value}}, 'fluid': {{...}}}}; got {type(design).__name__}."
        )
    out = robot
    for key, changes in design.items():
        if not isinstance(changes, Mapping):
            raise DesignError(f"design entry {key!r} must map field names to values, got {changes!r}.")
        if key == "fluid":
            out = out.with_fluid(**changes)
        elif key == "all":
            for i in range(out.m):
                out = out.replace_cylinder(i, **changes)
        else:
            out = out.replace_cylinder(key, **changes)
    return out


@dataclass
class BatchResult:
    """Stacked results of a batch of designs.

    Attributes
    ----------
    t : (N,) array [s]
        Output times (shared by all designs).
    states : (B, N, nx) array
        State vectors ``[q, v, h1, h2]`` of ``representation`` (NaN rows for failed designs when
        ``on_failure="nan"``).
    representation : str
    robots : list of Robot
        The design variants, in order.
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
    _options: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return self.states.shape[0]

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

    def pressures(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(p_cap, p_head), each (N, m) [Pa], of design ``i`` (computed from its states)."""
        from hydropin.representations import get_representation

        robot = self.robots[i]
        rep = get_representation(self.representation, robot, reference=self._options.get("casimir_reference", "mid"))
        n, m = robot.nq + robot.nv, robot.m
        X = self.states[i]
        out = [rep.pressures_from_state(robot, x[:robot.nq], x[n:n + m], x[n + m:]) for x in X]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def trajectory(self, i: int):
        """The full :class:`hydropin.Trajectory` (derived quantities) of design ``i``."""
        from hydropin.trajectory import trajectory_from_states

        stats = {"engine": self.stats.get("engine"), "method": self.stats.get("method"),
                 "representation": self.representation, "rhs_count": int(self.rhs_count[i]),
                 "steps": int(self.steps[i]), "batch_index": i}
        return trajectory_from_states(self.robots[i], self.t, self.states[i], representation=self.representation,
                                      inputs=self._options.get("inputs"), stats=stats,
                                      external_force=self._options.get("external_force"),
                                      casimir_reference=self._options.get("casimir_reference", "mid"))


def _initial_states(robots, x0, representation: str, initial_representation: str, casimir_reference: str):
    from hydropin.robot import State
    from hydropin.simulate import initial_vector

    B = len(robots)
    if x0 is None:
        return np.stack([initial_vector(r, r.rest_state(), representation, "pressure", casimir_reference) for r in robots])
    if callable(x0):
        return np.stack([initial_vector(r, x0(r), representation, initial_representation, casimir_reference) for r in robots])
    if isinstance(x0, State):
        return np.stack([initial_vector(r, x0, representation, initial_representation, casimir_reference) for r in robots])
    if isinstance(x0, Sequence) and len(x0) == B and all(isinstance(s, State) for s in x0):
        return np.stack([initial_vector(r, s, representation, initial_representation, casimir_reference)
                         for r, s in zip(robots, x0)])
    arr = np.asarray(x0, dtype=float)
    nx = robots[0].nx
    if arr.shape == (nx,):
        arr = np.broadcast_to(arr, (B, nx))
    if arr.shape != (B, nx):
        raise SimulationError(
            f"`x0` must be None (rest states), a State, a callable robot -> State, a list of {B} States, "
            f"or an array ({nx},) / ({B}, {nx}) of {initial_representation!r} vectors; got shape {arr.shape}."
        )
    return np.stack([initial_vector(r, arr[b], representation, initial_representation, casimir_reference)
                     for b, r in enumerate(robots)])


def _run_chunk(payload: dict):
    """Worker: one compiled call for a chunk of designs (module level, so processes can import it)."""
    from hydropin.engines.compiled import get_kernel, run_kernel

    # The same kernel as the caller's prepare(): ROS23 needs the one with the Jacobian compiled in.
    kernel = get_kernel(payload["robot"], payload["representation"], with_external_force=payload["with_ext"],
                        compiler=payload["compiler"], with_jacobian=payload["method"] == "ROS23")
    t, X, st, wall = run_kernel(kernel, payload["method"], payload["X0"], payload["P"], duration=payload["duration"],
                                dt=payload["dt"], rtol=payload["rtol"], atol=payload["atol"], t_eval=payload["t_eval"],
                                input_code=payload["input_code"], max_step=payload["max_step"],
                                max_steps=payload["max_steps"])
    return X, st, wall


def simulate_batch(robot, designs: Sequence, x0=None, *, duration: float = 1.0, inputs=None,
                   representation: str = "pressure", method: str = "RK45", rtol: float = 1e-8, atol=None,
                   t_eval=None, dt: float | None = None, executor=None, chunks: int | None = None,
                   initial_representation: str = "pressure", casimir_reference: str = "mid",
                   external_force=None, max_step: float = np.inf, max_steps: int = 50_000_000,
                   on_failure: str = "raise", compiler: str | None = None) -> BatchResult:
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
    representation, method, rtol, atol, dt, max_step, max_steps :
        As :func:`hydropin.simulate` with ``engine="compiled"``.
    t_eval : (N,) array [s], optional
        Output times shared by all designs; default 101 evenly spaced samples of [0, duration].
    executor : concurrent.futures.Executor-like, optional
        Anything with ``map(fn, iterable)``; the batch is split into ``chunks`` parts
        (default: the executor's worker count, else ``os.cpu_count()``).
    on_failure : {"raise", "nan"}
        Raise on the first failed design, or keep NaN states and its status code.
    compiler : str, optional
        C compiler (``"none"``: casadi fallback).

    Returns
    -------
    BatchResult
        ``states`` of shape ``(B, N, nx)``.
    """
    from hydropin.engines._casadi_rhs import pack_params, topology_key
    from hydropin.engines.compiled import _check_status, check_params, encode_input, failure_message, prepare
    from hydropin.inputs import as_input
    from hydropin.simulate import _check_options

    setup = time.perf_counter()
    if on_failure not in ("raise", "nan"):
        raise SimulationError(f"`on_failure` must be 'raise' or 'nan', got {on_failure!r}.")
    designs = list(designs)
    if not designs:
        raise DesignError("`designs` is empty; give at least one design.")
    te = np.linspace(0.0, duration, DEFAULT_SAMPLES) if t_eval is None else np.asarray(t_eval, dtype=float)
    # The generic checks of hp.simulate; the method itself is checked by the compiled engine (prepare).
    _check_options(robot, duration, "RK45", rtol, atol, te, dt, representation, "compiled", max_step,
                   casimir_reference)
    from hydropin.errors import HydropinError

    robots = []
    for b, design in enumerate(designs):
        try:
            robots.append(apply_design(robot, design))
        except DesignError as exc:
            raise DesignError(f"design {b}: {exc}") from exc
        except (HydropinError, ValueError, TypeError) as exc:  # unknown cylinder/field, NaN, non-positive value
            raise DesignError(f"design {b} ({design!r}) is invalid: {exc}") from exc
    ext = external_force is not None
    key0 = topology_key(robot, representation, with_external_force=ext)
    for b, r in enumerate(robots):
        if r.model is not robot.model and topology_key(r, representation, with_external_force=ext) != key0:
            raise DesignError(
                f"design {b} ('{r.name}') has another topology than '{robot.name}' (model or cylinder joints differ); "
                "a batch shares one compiled kernel: split it by topology."
            )
        if (r.params.base_joint != robot.params.base_joint).any() or (r.params.rod_joint != robot.params.rod_joint).any():
            raise DesignError(f"design {b}: cylinders attach to other joints than in '{robot.name}'; split the batch.")
    inp = as_input(inputs, robot.m)
    kernel, d, atol_v = prepare(robot, representation=representation, method=method, rtol=rtol, atol=atol,
                                external_force=external_force, compiler=compiler)
    if atol is None:
        # Each design's own default (it scales with that design's supply pressure), as a single run would use.
        from hydropin.simulate import default_atol

        atol_v = np.stack([default_atol(r, representation, rtol) for r in robots])
    X0 = _initial_states(robots, x0, representation, initial_representation, casimir_reference)
    P = np.stack([pack_params(r, casimir_reference=casimir_reference, external_force=d) for r in robots])
    for b, r in enumerate(robots):
        check_params(r, P[b], f" (design {b})")
    code = encode_input(inp, robot.m)
    setup = time.perf_counter() - setup
    B = len(robots)
    start = time.perf_counter()
    if executor is None:
        from hydropin.engines.compiled import run_kernel

        _, X, st, _ = run_kernel(kernel, method, X0, P, duration=duration, dt=dt, rtol=rtol, atol=atol_v, t_eval=te,
                                 input_code=code, max_step=max_step, max_steps=max_steps)
        n_chunks = 1
    else:
        n_chunks = chunks or getattr(executor, "_max_workers", None) or os.cpu_count() or 1
        n_chunks = max(1, min(int(n_chunks), B))
        bounds = np.linspace(0, B, n_chunks + 1).astype(int)
        base = {"robot": robot, "representation": representation, "with_ext": d is not None, "compiler": compiler,
                "method": method, "duration": duration, "dt": dt, "rtol": rtol, "atol": atol_v, "t_eval": te,
                "input_code": code, "max_step": max_step, "max_steps": max_steps}
        per_design = np.ndim(atol_v) == 2
        payloads = [dict(base, X0=X0[a:b], P=P[a:b], atol=atol_v[a:b] if per_design else atol_v)
                    for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        parts = list(executor.map(_run_chunk, payloads))
        X = np.concatenate([p[0] for p in parts], axis=0)
        st = np.concatenate([p[1] for p in parts], axis=0)
    wall = time.perf_counter() - start
    if on_failure == "raise":
        _check_status(robot, method, st, labels=list(range(B)))
    failures = [None if st[b, 3] == 0 else failure_message(robots[b], method, st[b], f" (design {b})")
                for b in range(B)]
    stats = {"engine": "compiled", "method": method, "representation": representation, "wall_time": wall,
             "setup_time": setup, "chunks": n_chunks, "designs": B, "kernel": kernel.source,
             "kernel_time": kernel.build_time, "rtol": rtol, "duration": duration}
    return BatchResult(t=te, states=X, representation=representation, robots=robots,
                       rhs_count=st[:, 0].astype(int), steps=st[:, 1].astype(int),
                       rejected_steps=st[:, 2].astype(int), status=st[:, 3].astype(int),
                       t_stop=st[:, 7].copy(), failures=failures, stats=stats,
                       _options={"inputs": inp, "external_force": external_force,
                                 "casimir_reference": casimir_reference})
