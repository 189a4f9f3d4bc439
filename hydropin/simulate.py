"""Step 5 of the data flow: ``simulate`` checks its arguments once, runs an engine, returns a Trajectory.

Methods: every scipy ``solve_ivp`` method (RK45, RK23, DOP853, Radau, BDF, LSODA) and the
fixed-step RK4 and ABM4 (PECE, the paper's). Default absolute tolerances are per component,
``rtol`` times a typical magnitude (1 rad, 1 rad/s, p_s for every hydraulic entry), so the
pressure and Casimir forms are compared at matched tolerances (physics.md §7).
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np

from hydropin.engines import ENGINES
from hydropin.errors import SimulationError, StateError
from hydropin.inputs import as_input
from hydropin.kinematics import cylinder_kinematics
from hydropin.integrators import FIXED_STEP, FIXED_STEP_METHODS, SCIPY_METHODS, hermite
from hydropin.representations import REPRESENTATIONS, convert_state, get_representation
from hydropin.robot import State
from hydropin.trajectory import Trajectory, trajectory_from_states

COMPILED_ONLY_METHODS = ("ROS23",)
METHODS = SCIPY_METHODS + FIXED_STEP_METHODS + COMPILED_ONLY_METHODS
DEFAULT_DT = 1e-5


class Progress:
    """A one-line progress report on stderr, at most twice a second (off when not a TTY)."""

    def __init__(self, label: str, total: float, enabled: bool | None = None):
        self.label, self.total = label, total
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._last = 0.0

    def __call__(self, done: float, total: float | None = None) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.5:
            return
        self._last = now
        frac = done / (total or self.total)
        sys.stderr.write(f"\r{self.label}: {100 * min(frac, 1.0):5.1f} %")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self._last:
            sys.stderr.write(f"\r{self.label}: done      \n")


def initial_vector(robot, x0: Any, representation: str, initial_representation: str = "pressure",
                   casimir_reference: str = "mid") -> np.ndarray:
    """State vector of ``representation`` from a :class:`State` or a vector of ``initial_representation``."""
    if initial_representation not in REPRESENTATIONS:
        raise SimulationError(f"unknown `initial_representation` {initial_representation!r}; choose one of {sorted(REPRESENTATIONS)}.")
    if isinstance(x0, State):
        x0 = robot.state(x0.q, x0.v, x0.p_cap, x0.p_head)  # a hand-made State is checked like any other
        return x0.vector(robot, representation) if casimir_reference == "mid" else convert_state(
            robot, x0.vector(robot, "pressure"), "pressure", representation, reference=casimir_reference)
    try:
        x = np.asarray(x0, dtype=float)
    except (TypeError, ValueError):
        raise StateError(f"`x0` must be a hydropin State or a vector of {robot.nx} numbers, got {type(x0).__name__}.") from None
    if x.shape != (robot.nx,):
        raise StateError(
            f"`x0` must have shape ({robot.nx},) = [q ({robot.nq}), v ({robot.nv}), 2 x {robot.m} hydraulic entries] "
            f"for robot '{robot.name}', got shape {x.shape}."
        )
    if not np.all(np.isfinite(x)):
        raise StateError(f"`x0` must be finite; entries {np.flatnonzero(~np.isfinite(x)).tolist()} are not.")
    n = robot.nq + robot.nv
    rep = get_representation(initial_representation, robot, reference=casimir_reference)
    pc, ph = rep.pressures_from_state(robot, x[:robot.nq], x[n:n + robot.m], x[n + robot.m:])
    robot.state(x[:robot.nq], x[robot.nq:n], pc, ph)  # checks the stroke at q0
    return convert_state(robot, x, initial_representation, representation, reference=casimir_reference)


def default_atol(robot, representation: str, rtol: float) -> np.ndarray:
    """Per-component absolute tolerance: rtol × (1 for q and v, p_s for hydraulic entries)."""
    rep = get_representation(representation, robot)
    return rtol * np.concatenate([np.ones(robot.nq + robot.nv), rep.scale()])


def _positive(value, name: str, unit: str, allow_inf: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    val = float(value) if ok else float("nan")
    if not (val > 0 and (np.isfinite(val) or (allow_inf and val == np.inf))):
        raise SimulationError(f"`{name}` must be a positive number{unit}, got {value!r}.")
    return val


def _check_options(robot, duration, method, rtol, atol, t_eval, dt, representation, engine, max_step,
                   casimir_reference):
    from hydropin.representations.casimir import REFERENCES

    for name, value, allowed in (("engine", engine, ENGINES), ("representation", representation, sorted(REPRESENTATIONS)),
                                 ("method", method, METHODS), ("casimir_reference", casimir_reference, REFERENCES)):
        if not isinstance(value, str) or value not in allowed:
            raise SimulationError(f"unknown {name} {value!r}; choose one of {list(allowed)}.")
    if method in COMPILED_ONLY_METHODS and engine != "compiled":
        raise SimulationError(f"method {method!r} (Rosenbrock with the exact Jacobian) needs engine='compiled'.")
    duration = _positive(duration, "duration", " of seconds")
    _positive(rtol, "rtol", "")
    _positive(max_step, "max_step", " of seconds", allow_inf=True)
    if atol is not None:
        try:
            a = np.asarray(atol, dtype=float)
        except (TypeError, ValueError):
            a = np.full(1, np.nan)
        if a.shape not in ((), (robot.nx,)) or not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise SimulationError(f"`atol` must be a positive scalar or a ({robot.nx},) array, got {atol!r}.")
    if dt is not None and not (_positive(dt, "dt", " of seconds") <= duration):
        raise SimulationError(f"`dt` must be in (0, duration], got {dt!r}.")
    if t_eval is not None:
        try:
            te = np.asarray(t_eval, dtype=float)
        except (TypeError, ValueError):
            raise SimulationError("`t_eval` must be a 1-dimensional array of times [s].") from None
        if te.ndim != 1 or te.size == 0:
            raise SimulationError("`t_eval` must be a non-empty 1-dimensional array of times [s].")
        if not np.all(np.isfinite(te)) or np.any(np.diff(te) < 0) or te[0] < 0 or te[-1] > duration * (1 + 1e-12):
            raise SimulationError(f"`t_eval` must be finite, sorted and within [0, duration={duration}].")
    return duration


def _integrate(rhs, y0, duration, method, rtol, atol_v, t_eval, dt, max_step, bar):
    """Run the reference time loop; returns (t_out, y_out, info)."""
    try:
        if method in FIXED_STEP_METHODS:
            n = max(1, int(np.ceil(duration / (dt or DEFAULT_DT) - 1e-9)))
            h = duration / n
            tg, yg, dyg = FIXED_STEP[method](rhs, 0.0, y0, h, n, progress=lambda i, k: bar(i, k))
            if t_eval is None:
                t_out, y_out = tg, yg
            else:
                t_out = np.asarray(t_eval, dtype=float)
                y_out = hermite(tg, yg, dyg, t_out)
            info = {"steps": n, "dt": h}
        else:
            from scipy.integrate import solve_ivp

            def f(t, y):
                bar(t)
                return rhs(t, y)

            # Dense output instead of t_eval: the same interpolant scipy uses, and the step count stays known.
            sol = solve_ivp(f, (0.0, duration), y0, method=method, rtol=rtol, atol=atol_v,
                            dense_output=t_eval is not None, max_step=max_step)
            if sol.status < 0:
                x_end = cylinder_kinematics(rhs.robot, rhs.data, sol.y[:rhs.robot.nq, -1]).x
                # Most failures are a piston running into its end cap: say so when it is the case.
                check_stroke(rhs.robot, np.array([sol.t[-1]]), np.abs(x_end)[None, :] * (1 + 1e-6))
                raise SimulationError(f"{method} failed at t = {sol.t[-1]:.6g} s: {sol.message}")
            if t_eval is None:
                t_out, y_out = sol.t, sol.y.T
            else:
                t_out = np.asarray(t_eval, dtype=float)
                y_out = sol.sol(t_out).T
            info = {"steps": int(sol.t.size - 1), "njev": int(sol.njev), "nlu": int(sol.nlu)}
    finally:
        bar.close()
    return t_out, y_out, info


def simulate(robot, x0, duration: float = 1.0, inputs=None, *, representation: str = "pressure",
             method: str = "RK45", rtol: float = 1e-8, atol=None, t_eval=None, dt: float | None = None,
             engine: str = "reference", initial_representation: str = "pressure", external_force=None,
             casimir_reference: str = "mid", max_step: float = np.inf, progress: bool | None = False,
             external_force_frame: str | None = None, **engine_options) -> Trajectory:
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
    representation : {"pressure", "casimir", "reduced"}
    method : str
        A ``solve_ivp`` method, ``"RK4"`` / ``"ABM4"`` (fixed step ``dt``, default 1e-5 s), or
        ``"ROS23"`` (Rosenbrock 2(3) with the exact Jacobian; compiled engine only). The compiled
        engine runs RK4, ABM4, RK45, RK23 and ROS23 in generated C.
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
    max_step : float [s]
        Largest step of adaptive methods (default: unlimited).
    progress : bool or None
        One-line progress on stderr; None shows it when stderr is a terminal.
    **engine_options
        Passed to the compiled engine (e.g. ``compiler="none"``); none for the reference engine.

    Returns
    -------
    Trajectory
    """
    duration = _check_options(robot, duration, method, rtol, atol, t_eval, dt, representation, engine, max_step,
                              casimir_reference)
    inp = as_input(inputs, robot.m)
    y0 = initial_vector(robot, x0, representation, initial_representation, casimir_reference)
    if engine == "compiled":
        from hydropin.engines.compiled import simulate_compiled

        if external_force_frame not in (None, robot.end_effector):
            raise SimulationError(
                f"the compiled engine applies `external_force` at the end effector ('{robot.end_effector}') only; "
                f"use engine='reference' for frame '{external_force_frame}'."
            )
        return simulate_compiled(robot, y0, duration=duration, inputs=inp, representation=representation,
                                 method=method, rtol=rtol, atol=atol, t_eval=t_eval, dt=dt,
                                 external_force=external_force, casimir_reference=casimir_reference,
                                 max_step=max_step, **engine_options)
    if engine_options:
        raise SimulationError(f"unknown options {sorted(engine_options)} for the reference engine.")
    from hydropin.engines.reference import ReferenceRHS

    rhs = ReferenceRHS(robot, representation, inp, external_force, casimir_reference, external_force_frame)
    atol_v = default_atol(robot, representation, rtol) if atol is None else atol
    bar = Progress(f"simulate {robot.name} [{representation}, {method}]", duration, progress)
    start = time.perf_counter()
    # Rejected trial steps may leave the stroke (log/expm1 of nonsense); the result is checked below.
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        t_out, y_out, info = _integrate(rhs, y0, duration, method, rtol, atol_v, t_eval, dt, max_step, bar)
    wall = time.perf_counter() - start
    if not np.all(np.isfinite(y_out)):
        raise SimulationError(
            f"the simulation of '{robot.name}' produced non-finite values (a piston at its stroke end or a "
            "pressure blow-up); reduce `dt`/`rtol`, the input amplitude, or the duration."
        )
    stats = {"engine": "reference", "method": method, "representation": representation, "rtol": rtol,
             "atol": None if atol is None else np.asarray(atol).tolist(), "rhs_count": rhs.count,
             "wall_time": wall, "duration": duration, **info}
    traj = trajectory_from_states(robot, t_out, y_out, representation=representation, inputs=inp, stats=stats,
                                  external_force=external_force, casimir_reference=casimir_reference,
                                  external_force_frame=external_force_frame)
    check_stroke(robot, traj.t, traj.x)
    return traj


def check_stroke(robot, t: np.ndarray, x: np.ndarray) -> None:
    """Raise if a piston left its stroke at an output sample (the compiled engine checks every step).

    Parameters
    ----------
    t : (N,) array [s]; x : (N, m) array [m] piston displacements.
    """
    half = 0.5 * robot.params.stroke
    bad = np.abs(x) >= half
    if bad.any():
        k, i = np.argwhere(bad)[0]
        raise SimulationError(
            f"cylinder '{robot.cylinders[i].name}' left its stroke at t = {t[k]:.6g} s (x = {x[k, i]:+.4g} m, "
            f"|x| must stay < L/2 = {half[i]:.4g} m): the piston hit its end cap, which this model does not include. "
            "Reduce the input amplitude or the duration, or start closer to mid-stroke."
        )
