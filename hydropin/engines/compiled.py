"""Compiled engine: the whole time loop (RHS + integrator + output sampling) in generated C.

Step of the data flow: *engines*. For a robot topology and representation, the full hydraulic
RHS is expressed in casadi SX (:mod:`hydropin.engines._casadi_rhs`, a symbolic Featherstone ABA
built from the Pinocchio model), generated as C, ``#include``-d into a hand-written driver
(:mod:`hydropin.engines._codegen_driver`: RK4, ABM4, scipy-exact RK45 / RK23 with error control
and dense output, and the linearly implicit Rosenbrock ROS23 with the exact Jacobian), compiled once with gcc and cached (:mod:`hydropin.engines._codegen`).
Python calls the library once per simulation (or per batch); it never runs per step.

Design parameters (attachment points, areas, stroke, dead volumes, valve coefficient, supply and
tank pressure, bulk modulus, mid-stroke length, friction, damping, a constant end-effector force)
are runtime inputs: every design of a sweep reuses one binary.

Without a C compiler the engine falls back to casadi's own virtual machine (a one-line warning):
fixed-step methods run as a casadi ``mapaccum`` over all steps and the adaptive methods are
replaced by casadi's CVODES (Adams for RK45/RK23, BDF with the exact Jacobian for ROS23) with the
same tolerances — still no Python per step.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np

from hydropin.engines._casadi_rhs import ParamLayout, build_rhs_function, pack_params, topology_key
from hydropin.engines._codegen import (METHOD_CODES, STATUS_TEXT, CompiledKernel, build_kernel,
                                       find_compiler, kernel_key)
from hydropin.errors import SimulationError

__all__ = ["simulate_compiled", "get_kernel", "encode_input", "COMPILED_METHODS", "INPUT_KINDS", "run_kernel"]

COMPILED_METHODS = tuple(METHOD_CODES)
#: Input kinds of :mod:`hydropin.inputs` -> code of the C driver and layout of its data.
INPUT_KINDS = {
    "zero": (0, "no data"),
    "sine": (1, "amplitude (m), frequency (m) [Hz], phase (m) [rad], offset (m) [m]"),
    "step": (2, "amplitude (m), t0 (m) [s]"),
    "sampled": (3, "t (K) [s], u (K, m) row-major; linear, end values held outside"),
    "piecewise_constant": (4, "t (K) [s], u (K, m) row-major; zero-order hold"),
}
DEFAULT_DT = 1e-5
RECORD_CAPACITY = 4096


def encode_input(inputs, m: int) -> tuple[int, int, np.ndarray]:
    """Translate a :mod:`hydropin.inputs` object into the driver's ``(kind, n, data)``.

    Parameters
    ----------
    inputs : hydropin.inputs.Input or None
    m : int
        Number of cylinders (per-cylinder values are broadcast to ``(m,)``).

    Raises
    ------
    SimulationError
        For a callable input (reference engine only) or an unknown kind.
    """
    if inputs is None:
        return 0, 0, np.zeros(1)
    kind = getattr(inputs, "kind", "callable")
    if kind not in INPUT_KINDS:
        raise SimulationError(
            f"engine='compiled' cannot evaluate a {kind!r} input (a Python callable u(t) would run per step); "
            "use hp.inputs.sine/step/sampled/piecewise_constant, or engine='reference' for arbitrary callables."
        )
    code = INPUT_KINDS[kind][0]
    par = inputs.params
    if kind == "zero":
        return 0, 0, np.zeros(1)
    if kind == "sine":
        cols = [np.broadcast_to(np.asarray(par[k], float), (m,)) for k in ("amplitude", "frequency", "phase", "offset")]
        return code, 0, np.concatenate(cols)
    if kind == "step":
        a = np.broadcast_to(np.asarray(par["amplitude"], float), (m,))
        t0 = np.broadcast_to(np.asarray(par["t0"], float), (m,))
        return code, 0, np.concatenate([a, t0])
    t = np.asarray(par["t"], dtype=float).ravel()
    u = np.asarray(par["u"], dtype=float).reshape(t.size, -1)
    u = np.broadcast_to(u, (t.size, m))
    return code, t.size, np.concatenate([t, np.ascontiguousarray(u).ravel()])


def _external_force_vector(robot, external_force) -> np.ndarray | None:
    if external_force is None:
        return None
    if callable(external_force):
        raise SimulationError(
            "engine='compiled' takes a constant `external_force` (3,) [N]; a callable d(t) needs engine='reference'."
        )
    if robot.end_effector_id is None:
        raise SimulationError(
            f"robot '{robot.name}': `external_force` needs an end-effector frame; set `end_effector` in its annotations."
        )
    d = np.asarray(external_force, dtype=float)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise SimulationError(f"`external_force` must be a finite (3,) world-frame force [N]; got {external_force!r}.")
    return d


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


_kernels: dict[str, _Kernel] = {}
_warned_fallback = False


def get_kernel(robot, representation: str, *, with_external_force: bool = False,
               compiler: str | None = None, with_jacobian: bool = False) -> _Kernel:
    """The compiled kernel for a robot topology and representation (memory -> disk cache -> gcc).

    Parameters
    ----------
    robot : Robot
    representation : {"pressure", "casimir", "reduced"}
    with_external_force : bool
    compiler : str, optional
        C compiler; default ``$CC``/gcc/cc/clang. ``"none"`` forces the casadi fallback.
    with_jacobian : bool
        Also compile the exact Jacobian and the Rosenbrock method (``method="ROS23"``); another
        binary, built on first use.
    """
    global _warned_fallback
    start = time.perf_counter()
    topo = topology_key(robot, representation, with_external_force=with_external_force)
    key = kernel_key(topo, "jacobian" if with_jacobian else "rhs")
    if key in _kernels and compiler != "none":
        k = _kernels[key]
        return _Kernel(k.impl, "memory", time.perf_counter() - start, k.function_factory, k.stroke_factory)
    nx, m, nq = robot.nx, robot.m, robot.nq
    lay = ParamLayout(m, robot.nv)

    def factory():
        return build_rhs_function(robot, representation, with_external_force=with_external_force)

    def stroke_factory():
        return build_rhs_function(robot, representation, name="hp_stroke", outputs="stroke")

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

    impl = build_kernel(key, factory, nx=nx, nu=max(m, 1), np_=lay.size, nq=nq, compiler=cc,
                        with_jacobian=with_jacobian, make_stroke=stroke_factory if m else None)
    k = _Kernel(impl, "built" if impl.built else "disk", time.perf_counter() - start, factory,
                stroke_factory if m else None)
    _kernels[key] = k
    return k


def _fixed_grid(duration: float, dt: float | None) -> tuple[int, float]:
    """Step count and size exactly as the reference engine: n = ceil(T/dt − 1e-9), h = T/n."""
    n = max(1, int(np.ceil(duration / (dt or DEFAULT_DT) - 1e-9)))
    return n, duration / n


def run_kernel(kernel: _Kernel, method: str, X0: np.ndarray, P: np.ndarray, *, duration: float,
               dt: float | None, rtol: float, atol: np.ndarray, t_eval: np.ndarray | None,
               input_code: tuple[int, int, np.ndarray], max_step: float = np.inf,
               first_step: float | None = None, max_steps: int = 50_000_000):
    """Run a batch through a kernel (compiled or fallback).

    Returns
    -------
    t : (N,) array or list of (N_b,) arrays
        Output times (a list only for adaptive runs without ``t_eval``, where each design has its
        own steps).
    X : (B, N, nx) array, or list of (N_b, nx) arrays (same case)
    stats : (B, 8) float array
        RHS count, accepted steps, rejected steps, status, outputs, Jacobian evaluations, the
        cylinder that left its stroke (status -6, else -1), and the time reached [s].
    wall : float
        Seconds spent in the loop.
    """
    kind, n_in, data = input_code
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise SimulationError(f"`max_steps` must be a positive integer, got {max_steps!r}.")
    if first_step is not None and not (np.isfinite(first_step) and 0.0 < first_step <= duration):
        raise SimulationError(f"`first_step` must be None (automatic) or a number in (0, duration = {duration:g}] s, "
                              f"got {first_step!r}.")
    fixed = method in ("RK4", "ABM4")
    if fixed:
        n, h = _fixed_grid(duration, dt)
        if n > max_steps:
            raise SimulationError(
                f"{method} with dt = {h:.3g} s needs {n} steps for {duration:g} s, more than max_steps = {max_steps}; "
                "use a larger `dt` or raise `max_steps`."
            )
        t_out = h * np.arange(n + 1) if t_eval is None else np.asarray(t_eval, dtype=float)
    else:
        n, h = 0, 0.0
        t_out = None if t_eval is None else np.asarray(t_eval, dtype=float)
    if kernel.impl is None:
        from hydropin.engines._casadi_fallback import run_fallback

        t_f, X_f, st_f, wall_f = run_fallback(kernel.function(), method, X0, P, duration=duration, n=n, h=h,
                                              rtol=rtol, atol=atol, t_out=t_out, input_code=input_code,
                                              max_step=max_step, max_steps=max_steps)
        return t_f, X_f, _fallback_stats(kernel, st_f, t_f, X_f, P, duration), wall_f
    impl: CompiledKernel = kernel.impl
    cap = RECORD_CAPACITY
    t_stop = np.empty(X0.shape[0])
    while True:
        start = time.perf_counter()
        t_rec, X, stats = impl.simulate(
            method, X0, P, t0=0.0, t1=duration, dt=h, rtol=rtol, atol=atol,
            first_step=0.0 if first_step is None else first_step, max_step=max_step, max_steps=max_steps,
            input_kind=kind, input_n=n_in, input_data=data, t_eval=t_out, capacity=cap, t_stop=t_stop)
        wall = time.perf_counter() - start
        if t_rec is None or not np.any(stats[:, 3] == -4):
            break
        cap = int(stats[:, 4].max()) + 1
    stats = np.concatenate([stats.astype(float), t_stop[:, None]], axis=1)
    if t_rec is not None:
        counts = stats[:, 4].astype(int)
        return ([t_rec[b, :counts[b]] for b in range(X.shape[0])],
                [X[b, :counts[b]] for b in range(X.shape[0])], stats, wall)
    return t_out, X, stats, wall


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
        if k_nan < Xb.shape[0] and out[b, 3] == 0:
            out[b, 3], out[b, 7] = -3, float(tb[k_nan])
        if g is None or k_nan == 0:
            continue
        r = np.array(g.map(k_nan)(Xb[:k_nan].T, 0.0, np.tile(P[b][:, None], (1, k_nan)))).T
        outside = np.abs(r) >= 1.0
        bad = np.flatnonzero(outside.any(axis=1))
        if bad.size:   # a piston left its stroke (at or before the first non-finite sample)
            k = int(bad[0])
            out[b, 3], out[b, 6], out[b, 7] = -6, int(np.flatnonzero(outside[k])[0]), float(tb[k])
            Xb[k:] = np.nan  # as the compiled loop: nothing after the failure
    return out


def failure_message(robot, method: str, row: np.ndarray, who: str = "") -> str:
    """Why one design failed, from its row of :func:`run_kernel` statistics (with the fix)."""
    code, t_stop = int(row[3]), float(row[7])
    where = f"'{robot.name}'{who}"
    if not np.isfinite(t_stop):  # the casadi fallback's CVODES does not report where it gave up
        return (f"{method} on engine='compiled' (casadi fallback, CVODES) failed for {where}: {STATUS_TEXT.get(code, code)}"
                " or the solver gave up, usually at a singularity (a piston at an end cap); reduce the input amplitude "
                "or the duration, or install a C compiler for the compiled loop's diagnostics.")
    if code == -6:
        i = int(row[6])
        name = robot.cylinders[i].name if 0 <= i < robot.m else f"#{i}"
        return (f"the simulation of {where} stopped at t = {t_stop:.6g} s: cylinder '{name}' left its stroke "
                f"(|x| reached L/2 = {0.5 * robot.cylinders[i].stroke:.4g} m, an end cap); reduce the input amplitude "
                "or the duration, or change the design (stroke, mid_length, attachment points).")
    if code == -3:
        return (f"the simulation of {where} produced non-finite values at t = {t_stop:.6g} s (a pressure blow-up or a "
                "piston at its stroke end); reduce `dt`/`rtol`, the input amplitude, or the duration.")
    if code == -1:
        return (f"{method} on engine='compiled' stopped at t = {t_stop:.6g} s for {where}: the maximum number of "
                f"steps (max_steps) was reached after {int(row[1])} steps; raise `max_steps`, loosen `rtol`/`atol`, "
                "or use method='ROS23' if the run is stiff.")
    if code == -2:
        return (f"{method} on engine='compiled' failed at t = {t_stop:.6g} s for {where}: the step size fell below "
                "the minimum (10 ulp of t), usually a state approaching a singularity (a piston at an end cap, "
                "a chamber volume near zero); reduce the input amplitude, or loosen `rtol`/`atol`.")
    return (f"{method} on engine='compiled' failed at t = {t_stop:.6g} s for {where}: "
            f"{STATUS_TEXT.get(code, code)} (status {code}).")


def _check_status(robot, method: str, stats: np.ndarray, labels=None) -> None:
    bad = np.flatnonzero(stats[:, 3] != 0)
    if bad.size:
        b = int(bad[0])
        who = "" if labels is None else f" (design {labels[b]})"
        raise SimulationError(failure_message(robot, method, stats[b], who))


def check_params(robot, P: np.ndarray, label: str = "") -> None:
    """Raise DesignError if a packed parameter vector holds NaN/inf (names the field)."""
    from hydropin.engines._casadi_rhs import CYL_FIELDS, CYL_WIDTH, GLOBAL_FIELDS
    from hydropin.errors import DesignError

    bad = np.flatnonzero(~np.isfinite(P))
    if not bad.size:
        return
    k = int(bad[0])
    lay = ParamLayout(robot.m, robot.nv)
    if k < lay.global_offset:
        i, off = divmod(k, CYL_WIDTH)
        for name, w in CYL_FIELDS:
            if off < w:
                break
            off -= w
        what = f"cylinder '{robot.cylinders[i].name}' `{name}`"
    elif k < lay.damping_offset:
        what = f"fluid `{GLOBAL_FIELDS[k - lay.global_offset]}`"
    elif k < lay.force_offset:
        what = f"`joint_damping[{k - lay.damping_offset}]`"
    else:
        what = "`external_force`"
    raise DesignError(f"robot '{robot.name}'{label}: {what} is {P[k]!r}; design parameters must be finite. "
                      "Fix the design (or the value it was computed from).")


def prepare(robot, *, representation: str, method: str, rtol: float, atol, external_force,
            compiler: str | None = None):
    """Shared argument handling of single and batched compiled runs."""
    from hydropin.simulate import default_atol

    if method not in COMPILED_METHODS:
        raise SimulationError(
            f"method {method!r} is not available on engine='compiled'; choose one of {list(COMPILED_METHODS)} "
            "(RK45/RK23 reproduce scipy's step control; ROS23 is linearly implicit with the exact Jacobian), "
            "or use engine='reference'."
        )
    if representation == "reduced" and not robot.fluid.constant_bulk_modulus:
        raise SimulationError(
            f"robot '{robot.name}': the reduced representation needs a constant bulk modulus "
            f"(bulk_modulus_slope = {robot.fluid.bulk_modulus_slope:g}); use representation='casimir'."
        )
    d = _external_force_vector(robot, external_force)
    atol_v = default_atol(robot, representation, rtol) if atol is None else np.broadcast_to(
        np.asarray(atol, dtype=float), (robot.nx,)).copy()
    kernel = get_kernel(robot, representation, with_external_force=d is not None, compiler=compiler,
                        with_jacobian=method == "ROS23")
    return kernel, d, atol_v


def simulate_compiled(robot, x0, *, duration: float, inputs=None, representation: str = "pressure",
                      method: str = "RK45", rtol: float = 1e-8, atol=None, t_eval=None, dt=None,
                      external_force=None, casimir_reference: str = "mid", max_step: float = np.inf,
                      first_step: float | None = None, max_steps: int = 50_000_000,
                      compiler: str | None = None, raw: bool = False, derived: str = "compiled",
                      **unknown: Any):
    """Simulate with the compiled engine (``hp.simulate(..., engine="compiled")`` calls this).

    Parameters
    ----------
    robot : Robot
    x0 : (nx,) array
        Initial state vector of ``representation`` (``hp.simulate`` converts it).
    duration : float [s]
    inputs : hydropin.inputs.Input or None
        sine, step, sampled, piecewise_constant or zero; callables raise SimulationError.
    representation : {"pressure", "casimir", "reduced"}
    method : {"RK4", "ABM4", "RK45", "RK23", "ROS23"}
        Fixed-step (``dt``, default 1e-5 s, grid as the reference engine) or error-controlled
        (``rtol``, per-component ``atol``; default ``hydropin.simulate.default_atol``). ``ROS23``
        is the Shampine–Reichelt Rosenbrock (2,3) pair (MATLAB's ode23s) with the exact Jacobian
        of the generated RHS: L-stable, for large steps on slow inputs.
    t_eval : (N,) array [s], optional
        Output times (dense output / cubic Hermite between steps); default: every step.
    external_force : (3,) array [N], optional
        Constant world-frame force at the end-effector frame.
    casimir_reference : {"mid", "area"}
    max_step, first_step, max_steps : adaptive-step controls (scipy's meaning).
    compiler : str, optional
        C compiler path; ``"none"`` forces the casadi fallback.
    raw : bool
        Return ``(t, X, stats)`` instead of a Trajectory (skips the derived quantities).
    derived : {"compiled", "reference"}
        How the Trajectory's derived quantities (pressures, forces, energy, powers, end-effector
        outputs) are computed: all samples at once from the same casadi expressions (default), or
        per sample by :func:`hydropin.trajectory.trajectory_from_states` (Python reference RHS).

    Returns
    -------
    Trajectory, or (t (N,), X (N, nx), stats dict) with ``raw=True``.
    """
    if unknown:
        raise SimulationError(f"unknown options {sorted(unknown)} for engine='compiled'; "
                              "known: max_step, first_step, max_steps, compiler, raw, derived.")
    if derived not in ("compiled", "reference"):
        raise SimulationError(f"`derived` must be 'compiled' or 'reference', got {derived!r}.")
    kernel, d, atol_v = prepare(robot, representation=representation, method=method, rtol=rtol, atol=atol,
                                external_force=external_force, compiler=compiler)
    P = pack_params(robot, casimir_reference=casimir_reference, external_force=d)
    check_params(robot, P)
    x0 = np.asarray(x0, dtype=float).reshape(1, robot.nx)
    code = encode_input(inputs, robot.m)
    t, X, st, wall = run_kernel(kernel, method, x0, P[None, :], duration=duration, dt=dt, rtol=rtol,
                                atol=atol_v, t_eval=None if t_eval is None else np.asarray(t_eval, float),
                                input_code=code, max_step=max_step, first_step=first_step, max_steps=max_steps)
    _check_status(robot, method, st)
    if isinstance(X, list):
        t, X = t[0], X[0]
    else:
        X = X[0]
    if not np.all(np.isfinite(X)):
        raise SimulationError(
            f"the simulation of '{robot.name}' produced non-finite values (a piston at its stroke end or a "
            "pressure blow-up); reduce `dt`/`rtol`, the input amplitude, or the duration."
        )
    stats = {"engine": "compiled", "method": method, "representation": representation, "rtol": rtol,
             "atol": None if atol is None else np.asarray(atol).tolist(), "rhs_count": int(st[0, 0]),
             "steps": int(st[0, 1]), "rejected_steps": int(st[0, 2]), "jacobian_count": int(st[0, 5]), "wall_time": wall,
             "duration": duration, "kernel": kernel.source, "kernel_time": kernel.build_time}
    if method in ("RK4", "ABM4"):
        stats["dt"] = _fixed_grid(duration, dt)[1]
    if raw:
        return t, X, stats
    if derived == "reference":
        from hydropin.trajectory import trajectory_from_states

        return trajectory_from_states(robot, t, X, representation=representation, inputs=inputs, stats=stats,
                                      external_force=external_force, casimir_reference=casimir_reference)
    from hydropin.engines._casadi_derived import compiled_trajectory

    return compiled_trajectory(robot, t, X, representation=representation, inputs=inputs, stats=stats,
                               external_force=d, casimir_reference=casimir_reference, compiler=compiler,
                               params=P)
