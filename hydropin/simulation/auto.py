"""``method="auto"``: the integrator and its step or tolerance from the linearised stiffness and the input.

:func:`choose_method` linearises the RHS at the initial state and the initial input,
``A = ∂f/∂x`` (nx, nx) and ``B = ∂f/∂u`` (nx, m), by central finite differences of the compiled
RHS (all evaluations in one C call), and compares the input's bandwidth ``ω_in`` [rad/s] with the
spectral radius ``ρ = max |eig(A)|`` [rad/s] through the cost of each method:

* a sine whose RK4 run is cheaper than ROS23's (RK4 at its stability limit takes ~ρT/2.2 steps;
  ROS23 takes ~``ROS23_STEPS (ω_in T)^(2/3)`` steps, each costing ``ROS23_STEP_COST`` RK4 steps; on
  paper_2dof the crossover is ω_in ≈ ρ/50, about 5 Hz): explicit fixed-step RK4 at the largest
  step of a ladder ``duration / n`` that is stable along the whole spectrum (with the margin
  ``STABILITY_MARGIN``) and whose *predicted* q-error is at most ``accuracy / RK4_SAFETY``. The
  prediction is exact for the linearised system ``x' = A x + B δu(t)`` started at rest: the RK4
  one-step map of a forced linear system, ``x⁺ = M x + N b e^{iωt}`` with ``M = R(hA)``, has the
  discrete steady state ``X_d = (e^{iωh} − M)⁻¹ N b``, the exact one is ``X = (iωI − A)⁻¹ b``, and
  the transients ``−X_d M^n`` and ``−X e^{nhA}`` differ too (:func:`rk4_linear_error`);
* a slow sine, no input, a step, a piecewise-constant or a sampled input: the L-stable adaptive
  Rosenbrock ROS23 at ``rtol = accuracy / (ratio · ROS23_SAFETY)``, ``ratio = err_q / rtol`` measured
  across designs and robots and growing with the predicted q range (``ROS23_ERROR_PER_RTOL``,
  ``ROS23_ERROR_PER_RTOL_RAD``), rounded down to a ladder of four tolerances per octave; a sine
  takes the fourth-order RODAS4P2 at the same tolerance instead where its predicted cost is lower
  (``RODAS_STEPS (ω_in T)^(2/3)`` steps at ``RODAS_STEPS_RTOL``, ∝ rtol^(-1/4), each costing
  ``RODAS_STEP_COST`` RK4 steps; its err_q / rtol stays within ROS23's model). Inputs with jumps and
  steady runs keep ROS23: a step restarts the integration at every jump, where a higher order does
  not pay.

The constants below are calibrated by measurement (their comments give the numbers).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from hydropin.cache import Cache
from hydropin.errors import OptionError
from hydropin.physics.inputs import Input, MinimumJerk, Sampled, Sine, Step, Zero
from hydropin.physics.plant.elements import element_scale
from hydropin.simulation.auto_model import (  # noqa: F401  (the constants are this module's tables too)
    FD_STEP,
    RK4_SAFETY,
    RODAS_STEP_COST,
    RODAS_STEPS,
    RODAS_STEPS_RTOL,
    ROS23_ERROR_PER_RTOL,
    ROS23_ERROR_PER_RTOL_RAD,
    ROS23_RTOL_PER_OCTAVE,
    ROS23_SAFETY,
    ROS23_STEP_COST,
    ROS23_STEPS,
    ROS23_STEPS_RTOL,
    STABILITY_MARGIN,
    eig_many,
    first_stable,
    ladder_for,
    rk4_error,
    rk4_linear_error,
    rk4_stable,
    rtol_ladder,
)
from hydropin.simulation.options import check_accuracy

__all__ = ["AutoChoice", "choose_method", "choose_methods", "linearise", "linearise_many", "rk4_linear_error",
           "input_components", "auto_groups"]

@dataclass(frozen=True)
class AutoChoice:
    """The integrator picked by :func:`choose_method`.

    Attributes
    ----------
    method : str
        ``"RK4"`` (fixed step), ``"ROS23"`` or ``"RODAS4P2"`` (adaptive, L-stable Rosenbrock).
    dt : float or None
        RK4 step [s] (None for ROS23).
    rtol : float or None
        ROS23 relative tolerance (None for RK4); atol is the default ``rtol × scale``.
    error_estimate : float
        Predicted max |q error| over the run [rad].
    reason : str
        One sentence saying why.
    spectral_radius : float
        ρ = max |eig(∂f/∂x)| at the initial state [rad/s].
    input_bandwidth : float
        ω_in [rad/s] (inf for an input with jumps).
    """

    method: str
    dt: float | None
    rtol: float | None
    error_estimate: float
    reason: str
    spectral_radius: float
    input_bandwidth: float

    def as_stats(self) -> dict[str, Any]:
        """The choice as ``{"auto_<field>": value}`` entries for a trajectory's stats."""
        # the fields directly: asdict would deep-copy them
        return {f"auto_{f.name}": getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------------------------------- checks
def _check_duration(duration) -> float:
    ok = isinstance(duration, (int, float, np.integer, np.floating)) and not isinstance(duration, (bool, np.bool_))
    val = float(duration) if ok else float("nan")
    if not (val > 0 and np.isfinite(val)):
        raise OptionError(f"`duration` must be a positive finite number of seconds, got {duration!r}.")
    return val


# -------------------------------------------------------------------------------------- linearisation
class _Evaluator:
    """f(X, U, P) at many (x, u, p) rows for one topology and representation:
    ``(N, nx), (N, nu), (N, np) -> (N, nx)``.

    Compiled: the derived-quantity evaluator of :mod:`hydropin.engines.compiled.derived` (its first
    output is the RHS), which a run reading its trajectory builds anyway, so ``method="auto"`` compiles
    nothing of its own; all rows, of every design of a batch, in one C call. Reference: the reference
    RHS row by row (slow).
    """

    def __init__(self, robot, representation, compiled: bool = True) -> None:
        self.robot = robot
        self.nu = robot.nu
        self._reference = representation
        self._compiled = compiled

    def __call__(self, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        if self._compiled:
            from hydropin.engines.compiled.derived import evaluate_outputs

            return evaluate_outputs(self.robot, self._reference, X, U, P, names=("dx",))["dx"]
        return self._reference_rows(X, U, P)

    def _reference_rows(self, X, U, P) -> np.ndarray:
        # The reference engine's RHS with a constant input per row.
        from hydropin.engines.reference import ReferenceRHS

        out = np.empty_like(X)
        P = np.broadcast_to(P, (X.shape[0], P.shape[-1]))
        made: dict = {}   # one RHS per distinct (u, p): a linearisation's state rows share theirs
        for r, (x, u) in enumerate(zip(X, U)):
            key = (u.tobytes(), P[r].tobytes())
            rhs = made.get(key)
            if rhs is None:
                rhs = made[key] = ReferenceRHS(self.robot, self._reference, Step(u[: self.nu], 0.0), params=P[r])
            out[r] = rhs(0.0, x)
        return out


class _Plan:
    """What a linearisation of one topology and representation reuses: the evaluator and the
    perturbation pattern (built once; a call then fills two arrays and makes one C call)."""

    def __init__(self, robot, representation, compiled: bool = True) -> None:
        self.robot, self.representation = robot, representation
        self.evaluator = _Evaluator(robot, representation, compiled)
        nx, nu = robot.nx, self.evaluator.nu
        self.controlled = robot.controller is not None
        m = nu if self.controlled else robot.m     # the inputs: valve commands, or a controller's targets and rates
        self.n = n = nx + m
        self.nx, self.m, self.nu, self.n_mech = nx, m, nu, robot.nq + robot.nv
        # Row 0: (x0, u0); rows 1..n: + perturbation of x_i then u_j; rows n+1..2n: − perturbation.
        self.sign = np.zeros((2 * n + 1, n))
        self.sign[1 + np.arange(n), np.arange(n)] = 1.0
        self.sign[1 + n + np.arange(n), np.arange(n)] = -1.0
        #: The choices made with this plan, by the numbers they depend on.
        self.memo = Cache(f"simulation.auto.choices.{next(_NAMES)}", CHOICES_PER_PLAN)

    def steps(self, robot, representation) -> tuple[np.ndarray, np.ndarray]:
        """One design's scales of the FD steps: ``sx`` (nx,) (1 for q and v, the representation's and
        the elements' state scales for the rest: ``simulate.default_atol`` at rtol 1) and the input
        steps ``du`` (nu,)."""
        sx = np.ones(self.nx)
        scale = np.concatenate([np.asarray(representation.scale(), dtype=float), element_scale(robot)])
        sx[self.n_mech:] = scale[: self.nx - self.n_mech]
        return sx, self.input_steps(robot, representation)

    def input_steps(self, robot, representation) -> np.ndarray:
        """One design's input steps ``du`` (nu,) of :meth:`steps`."""
        lim = (np.asarray(representation.params.spool_limit, dtype=float) if robot.m and not self.controlled
               else np.ones(1))
        return FD_STEP * np.where(np.isfinite(lim), lim, 1e-3 if not self.controlled else 1.0) * np.ones(self.nu)


#: Plans kept (a sweep over many designs: the least recently used goes first), by robot and representation.
_plans = Cache("simulation.auto.plans", 64)
#: Choices one plan keeps.
CHOICES_PER_PLAN = 4096
_NAMES = itertools.count()


def _plan(robot, representation, compiled: bool = True) -> _Plan:
    return _plans.get((robot, representation, compiled), lambda: _Plan(robot, representation, compiled))


def linearise(robot, representation, x0: np.ndarray, params: np.ndarray,
              u0: np.ndarray, compiled: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``f(x0, u0)``, ``A = ∂f/∂x`` and ``B = ∂f/∂u`` by central differences of the compiled RHS.

    Parameters
    ----------
    robot : Robot
    representation : Representation
    x0 : (nx,) array
        State of ``representation`` ([q (nq), v (nv), h1 (m), h2 (m), circuit extras]).
    params : (np,) array
        Packed parameters (:func:`hydropin.physics.schema.pack_params`).
    u0 : (m,) array
        Spool positions [m].

    Returns
    -------
    f0 : (nx,) array
    A : (nx, nx) array [1/s in the state's units]
    B : (nx, max(m, 1)) array

    Notes
    -----
    Perturbations are scaled per component (1 for q and v, ``representation.scale()`` for the
    hydraulic entries, the spool limit or 1 mm for u), so a pressure and an angle are perturbed by
    the same relative amount; all 2 (nx + m) + 1 rows go to C in one call. :func:`linearise_many`
    does the same for many designs of one topology in one call.
    """
    f0, A, B = linearise_many([robot], [representation], np.asarray(x0, dtype=float)[None],
                              np.asarray(params, dtype=float)[None], u0, compiled)
    return f0[0], A[0], B[0]


def linearise_many(robots, representations, X0: np.ndarray, P: np.ndarray, u0: np.ndarray,
                   compiled: bool = True,
                   scales: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`linearise` for D designs of one topology (a batch), all rows in one C call.

    Parameters
    ----------
    robots : sequence of D Robot
        Design variants sharing the first one's kernel (:func:`hydropin.simulation.batch.simulate_batch`'s rule).
    representations : sequence of D Representation
    X0 : (D, nx) array
    P : (D, np) array
        Each design's packed parameters.
    u0 : (m,) array
        The input at the linearisation point (shared).
    compiled : bool
        The compiled RHS (one C call), else the reference RHS.
    scales : (D, nx) array, optional
        The designs' state scales (``simulate.default_atol`` at rtol 1), when the caller has them
        (a batch's set-up): not computed again.

    Returns
    -------
    f0 : (D, nx) array
    A : (D, nx, nx) array
    B : (D, nx, max(m, 1)) array
    """
    pl = _plan(robots[0], representations[0], compiled)
    nx, m, n = pl.nx, pl.m, pl.n
    X0 = np.asarray(X0, dtype=float)
    D = X0.shape[0]
    if scales is None:
        steps = [pl.steps(r, rep) for r, rep in zip(robots, representations)]
        SX, DU = np.array([s[0] for s in steps]), np.array([s[1] for s in steps])
    else:
        SX = np.asarray(scales, dtype=float).reshape(D, nx)
        DU = np.array([pl.input_steps(r, rep) for r, rep in zip(robots, representations)])
    dx = FD_STEP * np.maximum(SX, np.abs(X0))                        # (D, nx)
    X = X0[:, None, :] + pl.sign[None, :, :nx] * dx[:, None, :]       # (D, 2n + 1, nx)
    U = np.zeros((D, 2 * n + 1, pl.nu))
    if m:
        U[:] = np.asarray(u0, dtype=float).reshape(m)
        U[:, :, :m] += pl.sign[None, :, nx:] * DU[:, None, :m]
    rows = 2 * n + 1
    if compiled:    # every design's rows in one call: the evaluator reads a parameter row per row
        F = pl.evaluator(X.reshape(D * rows, nx), U.reshape(D * rows, pl.nu),
                         np.repeat(np.asarray(P, dtype=float), rows, axis=0)).reshape(D, rows, nx)
    else:           # the reference RHS reads its robot's own numbers too: each design on its own
        F = np.stack([_plan(r, rep, False).evaluator(X[d], U[d], np.asarray(P[d], dtype=float))
                      for d, (r, rep) in enumerate(zip(robots, representations))])
    Dm = (F[:, 1:1 + n] - F[:, 1 + n:]).transpose(0, 2, 1)            # (D, nx, n): f(+) − f(−) per input
    A = Dm[:, :, :nx] / (2.0 * dx[:, None, :])
    B = Dm[:, :, nx:] / (2.0 * DU[:, None, :m]) if m else np.zeros((D, nx, 1))
    return F[:, 0], A, B


# ----------------------------------------------------------------------------------------- the input
def input_components(inputs: Input, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sine input as a sum of complex exponentials around its initial value.

    Parameters
    ----------
    inputs : Sine
    m : int
        Number of cylinders.

    Returns
    -------
    u0 : (m,) array
        u(0) [m] (the linearisation point).
    omega : (K,) array
        Angular frequencies [rad/s] (±ω per cylinder, and 0).
    c : (K, m) complex array
        ``u(t) − u(0) = Σ_k c_k e^{i ω_k t}`` [m] (a real sum: conjugate pairs).
    """
    amp, freq, ph, off = inputs._columns("amplitude", "frequency", "phase", "offset")
    u0 = off + amp * np.sin(ph)
    on = np.nonzero((amp != 0.0) & (freq != 0.0))[0]
    k = np.arange(on.size)
    c = np.zeros((2 * on.size + 1, m), complex)
    half = amp[on] * np.exp(1j * ph[on]) / 2j                           # sin θ = (e^{iθ} − e^{−iθ}) / 2i
    c[2 * k, on] = half
    c[2 * k + 1, on] = np.conj(half)                                     # the −ω term: −(e^{−iφ}/2i) = conj
    c[-1] = -(amp * np.sin(ph))                                          # δu(0) = 0
    w = 2.0 * np.pi * freq[on]
    omega = np.zeros(2 * on.size + 1)
    omega[2 * k], omega[2 * k + 1] = w, -w
    return u0, omega, c


def _bandwidth(inputs: Input, m: int, duration: float) -> tuple[float, bool, str]:
    """``(ω_in [rad/s], has_jumps, description)`` of an input.

    A sine: 2π × its largest frequency (cylinders with a nonzero amplitude). A step or a
    piecewise-constant sequence with changes inside the run: jumps (inf). A linearly interpolated
    sampled input: ``max |du/dt| / (half the range of u)`` per cylinder, the largest, over the
    segments inside the run; this is exactly ω for a sampled sine (``a ω / a``), and a ramp of
    one segment gets ``2 / Δt`` — a quantity in rad/s comparable to ρ without an FFT of samples
    that need not be uniform.
    """
    if isinstance(inputs, Zero):
        return 0.0, False, "no input"
    if isinstance(inputs, Sine):
        amp, freq = inputs._columns("amplitude", "frequency")
        active = (amp != 0.0) & (freq != 0.0)
        w = float(2.0 * np.pi * np.abs(freq[active]).max()) if active.any() else 0.0
        return w, False, f"sine input ({w / (2 * np.pi):.3g} Hz)"
    if isinstance(inputs, Step):
        t0 = float(inputs.params["t0"])
        amp = np.asarray(inputs.params["amplitude"], dtype=float)
        jumps = 0.0 < t0 < duration and np.any(amp != 0.0)
        return (math.inf if jumps else 0.0), bool(jumps), "step input" if jumps else "constant input"
    if isinstance(inputs, MinimumJerk):       # a controller's moves: a step when T = 0
        n = m // 2
        r0, r1, t0, T = (inputs._channel(k) for k in ("start", "final", "t0", "duration"))
        moving = (r1 != r0) & (t0 + T > 0.0) & (t0 < duration)
        if not moving.any():
            return 0.0, False, "constant target"
        if np.any(moving & (T == 0.0) & (t0 > 0.0)):
            return math.inf, True, "step target"
        # s(τ) = 10τ³ − 15τ⁴ + 6τ⁵: max |ṡ| / half its range = (15/8)/T / (1/2) = 3.75/T
        w = float(np.max(np.where(moving & (T > 0), 3.75 / np.where(T > 0, T, 1.0), 0.0)))
        return w, False, f"minimum-jerk target ({n} channels)"
    if isinstance(inputs, Sampled):
        t = inputs.t
        u = np.broadcast_to(inputs.u, (t.size, m)) if inputs.u.shape[1] == 1 else inputs.u
        inside = (t > 0.0) & (t < duration)
        if inputs.hold:
            changes = np.any(np.diff(u, axis=0) != 0.0, axis=1)
            jumps = bool(np.any(changes & inside[1:]))
            return (math.inf if jumps else 0.0), jumps, "piecewise-constant input"
        if t.size < 2:
            return 0.0, False, "constant sampled input"
        seg = (t[1:] > 0.0) & (t[:-1] < duration)
        if not seg.any():
            return 0.0, False, "constant sampled input"
        rate = np.abs(np.diff(u, axis=0)) / np.diff(t)[:, None]
        half_range = 0.5 * (u.max(axis=0) - u.min(axis=0))
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(half_range > 0, rate[seg].max(axis=0) / half_range, 0.0)
        return float(w.max()), False, "sampled input"
    raise OptionError(f"method='auto' cannot read a {inputs.kind!r} input (a Python callable); give "
                      "method= and dt=/rtol= explicitly, or use hp.inputs.sine/step/sampled.")


def choose_method(robot, representation, x0: np.ndarray, params: np.ndarray, inputs, duration: float,
                  accuracy: float = 1e-6, engine: str = "compiled") -> AutoChoice:
    """Pick the integrator and its step (RK4) or tolerance (ROS23) for a run.

    Parameters
    ----------
    robot : Robot
    representation : Representation
        The run's state representation (its :meth:`~Representation.scale` sets the FD steps).
    x0 : (nx,) array
        Initial state in ``representation``.
    params : (np,) array
        Packed parameters (:func:`hydropin.physics.schema.pack_params`).
    inputs : Input or None
        The valve input (``None``: valves closed). Python callables cannot be analysed.
    duration : float
        Run length [s].
    accuracy : float
        Target max |q error| over the run [rad] (or m for prismatic joints).
    engine : str
        The engine that will run it: "compiled" linearises with the compiled RHS (one C call),
        "reference" with the reference RHS (nothing compiled; milliseconds). The choice is the same.

    Returns
    -------
    AutoChoice

    Raises
    ------
    OptionError
        ``accuracy`` or ``duration`` is not a positive finite number; the input is a callable.

    Notes
    -----
    Calibration (paper_2dof nominal and 8 random designs of :func:`hydropin.design.planar_arm_space`,
    sine amplitude 1e-3 m at 1, 3, 10, 100, 300 Hz and a 2e-4 m step, 1 s, err_q against RK45 at
    rtol 1e-12; excavator_3dof and arm_1dof as checks): the worst err_q / accuracy was 0.35 at
    accuracy 1e-6 and 1e-5. The choice is memoised per (robot, representation) on its numbers.
    :func:`choose_methods` makes the same choices for many designs at once.
    """
    return choose_methods([robot], [representation], np.asarray(x0, dtype=float)[None],
                          np.asarray(params, dtype=float)[None], inputs, duration, accuracy, engine)[0]


def choose_methods(robots, representations, X0: np.ndarray, P: np.ndarray, inputs, duration: float,
                   accuracy: float = 1e-6, engine: str = "compiled", *,
                   scales: np.ndarray | None = None) -> list[AutoChoice]:
    """:func:`choose_method` for D designs of one topology under one input, as arrays (a batch).

    The same choices as one :func:`choose_method` call per design (``tests/test_auto.py`` compares
    them), from one C call for every design's linearisation, stacked eigendecompositions and the RK4
    error model evaluated for all designs together (docs/speed.md §2 has the timings).

    Parameters
    ----------
    robots : sequence of D Robot
        Variants of one topology (they share the first one's compiled kernel).
    representations : sequence of D Representation
    X0 : (D, nx) array
        Initial states.
    P : (D, np) array
        Packed parameters.
    inputs, duration, accuracy, engine :
        As :func:`choose_method` (one input for all designs).
    scales : (D, nx) array, optional
        The designs' state scales, when the caller has them (:func:`linearise_many`).

    Returns
    -------
    list of D AutoChoice
    """
    from hydropin.physics.inputs import as_input

    accuracy = check_accuracy(accuracy)
    duration = _check_duration(duration)
    robot = robots[0]
    # Under a controller the input is its targets and their rates (the closed loop is in the linearisation).
    m = robot.nu if robot.controller is not None else robot.m
    inp = as_input(inputs, m)   # an input bound to this robot already is used as is
    compiled = engine == "compiled"
    X0, P = np.asarray(X0, dtype=float), np.asarray(P, dtype=float)
    # The choice is a function of these numbers only: a repeated call (a batch of runs of one
    # design, a notebook re-run) is answered from a small memo of the topology's plan.
    pl = _plan(robot, representations[0], compiled)
    tail = (_input_key(inp), duration, accuracy)
    keys = [(x.tobytes(), p.tobytes(), *tail) for x, p in zip(X0, P)]
    out: list = [pl.memo.peek(k) for k in keys]
    todo = [d for d, c in enumerate(out) if c is None]
    if todo:
        omega_in, jumps, what = _bandwidth(inp, m, duration)
        if isinstance(inp, Sine):
            u0, omega, c = input_components(inp, m)
        else:
            u0, omega, c = (np.asarray(inp.value(0.0), dtype=float) * np.ones(m) if m else np.zeros(0),
                            None, None)
        new = _choose([robots[d] for d in todo], [representations[d] for d in todo], X0[todo], P[todo], inp,
                      u0, omega, c, omega_in, jumps, what, duration, accuracy, compiled,
                      None if scales is None else np.asarray(scales, dtype=float)[todo])
        for d, choice in zip(todo, new):
            out[d] = pl.memo.get(keys[d], lambda c=choice: c)
    return out


def _input_key(inp: Input) -> tuple:
    return (inp.kind, *(np.asarray(v, dtype=float).tobytes() for v in inp.params.values()))


def _choose(robots, representations, X0, P, inp, u0, omega, c, omega_in, jumps, what, duration,
            accuracy, compiled: bool = True, scales=None) -> list[AutoChoice]:
    f0, A, B = linearise_many(robots, representations, X0, P, u0, compiled, scales)
    # A non-finite linearisation (an overflowing gain, a state at the edge of the model's domain) has no
    # eigenvalues to read: those designs take ROS23 at the tolerance of a unit q range, and say why; the
    # run itself then reports a non-finite model by name.
    bad = ~(np.isfinite(f0).all(axis=1) & np.isfinite(A).all(axis=(1, 2)) & np.isfinite(B).all(axis=(1, 2)))
    good = np.flatnonzero(~bad)
    out: list = [None] * len(robots)
    if good.size:
        sub = _choose_linear([robots[d] for d in good], inp, u0, omega, c, omega_in, jumps, what, duration,
                             accuracy, f0[good], A[good], B[good])
        for d, choice in zip(good, sub):
            out[d] = choice
    for d in np.flatnonzero(bad):
        out[d] = _non_finite_choice(robots[d], X0[d], f0[d], A[d], B[d], accuracy, omega_in, what)
    return out


def _non_finite_choice(robot, x0, f0, A, B, accuracy, omega_in, what) -> AutoChoice:
    """ROS23 for a design whose linearisation is not finite, with the culprit named in the reason."""
    from hydropin.engines.base import state_component

    per_rtol = ROS23_ERROR_PER_RTOL + ROS23_ERROR_PER_RTOL_RAD
    rtol = float(rtol_ladder(np.array([min(max(accuracy / (per_rtol * ROS23_SAFETY), 1e-13), 1e-3)]))[0])
    rows = np.flatnonzero(~np.isfinite(f0))
    cols = np.flatnonzero(~np.isfinite(A).all(axis=0))
    if rows.size:
        where = f"the state derivative of {state_component(robot, int(rows[0]))}"
    elif cols.size:
        where = f"the derivative with respect to {state_component(robot, int(cols[0]))}"
    else:
        where = "the derivative with respect to the input"
    return AutoChoice("ROS23", None, rtol, per_rtol * rtol,
                      f"{what}: the linearisation at the initial state is not finite ({where} overflows: a gain "
                      "or a parameter too large, or a state at the edge of the model); the adaptive, L-stable "
                      "ROS23 at the tolerance of a unit q range", math.inf, omega_in)


def _choose_linear(robots, inp, u0, omega, c, omega_in, jumps, what, duration, accuracy, f0, A, B
                   ) -> list[AutoChoice]:
    robot = robots[0]
    lam, V, Vinv = eig_many(A)
    rho = np.abs(lam).max(axis=1, initial=0.0)
    span = _q_span(robot, inp, lam, V, Vinv, f0, B, u0, omega, c, duration)
    per_rtol = ROS23_ERROR_PER_RTOL + ROS23_ERROR_PER_RTOL_RAD * span
    rtol = rtol_ladder(np.minimum(np.maximum(accuracy / (per_rtol * ROS23_SAFETY), 1e-13), 1e-3))
    D = len(robots)
    ros = [AutoChoice("ROS23", None, float(rtol[d]), float(per_rtol[d] * rtol[d]), "", float(rho[d]), omega_in)
           for d in range(D)]
    if omega is None or jumps or omega_in == 0.0:
        if jumps:
            return [replace(r, reason=f"{what} with jumps: the adaptive, L-stable ROS23 (max |λ| = "
                                      f"{r.spectral_radius:.2g} rad/s)") for r in ros]
        return [replace(r, reason=f"{what}, steady: ROS23 (L-stable, max |λ| = {r.spectral_radius:.2g} rad/s) "
                                  "takes steps set by the accuracy, not by the stiffness") for r in ros]
    # Cost rule: the cheapest of RK4, ROS23 and RODAS4P2 by predicted steps times the cost of a step
    # (in RK4 steps: a Jacobian and an LU besides the stages); the Rosenbrock step counts follow the input.
    n_ros = ROS23_STEPS * (omega_in * duration) ** (2.0 / 3.0) * (rtol / ROS23_STEPS_RTOL) ** (-1.0 / 3.0)
    n_rodas = RODAS_STEPS * (omega_in * duration) ** (2.0 / 3.0) * (rtol / RODAS_STEPS_RTOL) ** (-1.0 / 4.0)
    rodas = RODAS_STEP_COST * n_rodas < ROS23_STEP_COST * n_ros
    ros = [replace(r, method="RODAS4P2") if rodas[d] else r for d, r in enumerate(ros)]
    n_ros = np.where(rodas, n_rodas, n_ros)                # the chosen Rosenbrock method's steps and cost
    step_cost = np.where(rodas, RODAS_STEP_COST, ROS23_STEP_COST)
    ladder = ladder_for(duration)
    first = first_stable(ladder, lam)
    n_rk4 = np.where(first < ladder.size, duration / ladder[np.minimum(first, ladder.size - 1)], math.inf)
    try_rk4 = np.flatnonzero(step_cost * n_ros >= n_rk4)
    rk4 = dict(zip(try_rk4, _rk4_choices(robot, lam[try_rk4], V[try_rk4], Vinv[try_rk4], f0[try_rk4],
                                         B[try_rk4], omega, c, ladder, first[try_rk4], duration, accuracy,
                                         rho[try_rk4], omega_in, what))) if try_rk4.size else {}
    out = []
    for d in range(D):
        why = (f"{what} slow against the hydraulic modes (ω_in = {omega_in:.2g} rad/s, max |λ| = {rho[d]:.2g} "
               f"rad/s): {ros[d].method} (~{n_ros[d]:.0f} steps) is cheaper than RK4 at its stability limit "
               f"({n_rk4[d]:.0f} steps)")
        if d in rk4:
            choice = rk4[d]
            if choice is not None and duration / choice.dt <= step_cost[d] * n_ros[d]:
                out.append(choice)
                continue
            why = (f"{what} near the hydraulic modes (max |λ| = {rho[d]:.2g} rad/s), but RK4 would need "
                   f"{'more than ' if choice is None else ''}"
                   f"{duration / (choice.dt if choice else ladder[-1]):.0f} steps for the accuracy: {ros[d].method} "
                   f"(~{n_ros[d]:.0f} steps)")
        out.append(replace(ros[d], reason=why))
    return out


def _q_span(robot, inp, lam, V, Vinv, f0, B, u0, omega, c, duration) -> np.ndarray:
    """(D,) predicted range of q over the run [rad] from each design's linearisation (scales ROS23's error).

    A sine: twice the steady amplitude of q. Any other input: |q(T) − q(0)| of the linear response
    to the largest deviation of u from u0 held over the run (and the start's drift f0).
    """
    nq = robot.nq
    if omega is not None:
        G = B[:, :, : c.shape[1]] @ c.T if B.shape[2] else np.zeros((B.shape[0], B.shape[1], omega.size), complex)
        moving = omega != 0.0
        Gm = Vinv @ G[:, :, moving]
        amp = np.abs(V[:, :nq] @ (Gm / (1j * omega[moving] - lam[:, :, None]))).sum(axis=2)
        return 2.0 * amp.max(axis=1, initial=0.0)
    du = np.zeros(B.shape[2])
    if robot.controller is not None and not isinstance(inp, Zero):   # targets: their largest deviation
        tg = np.linspace(0.0, duration, 257)
        du[:] = np.abs(inp.values(tg)[:, :du.size] - u0).max(axis=0)
    elif robot.m and not isinstance(inp, Zero):
        if isinstance(inp, Sampled):
            us = np.broadcast_to(inp.u, (inp.t.size, robot.m))
            du[: robot.m] = np.abs(us - u0).max(axis=0)
        else:
            a = inp._columns("amplitude")[0]          # a step takes the values 0 and a
            du[: robot.m] = np.maximum(np.abs(a - u0), np.abs(u0))
    g = B @ du + np.abs(f0)                                              # (D, nx)
    mu = lam * duration
    small = np.abs(mu) < 1e-8
    phi = np.where(small, duration, (np.exp(np.where(small, 0.0, mu)) - 1.0) / np.where(small, 1.0, lam))
    x_T = V[:, :nq] @ (phi * (Vinv @ g[:, :, None])[:, :, 0])[:, :, None]
    return np.abs(x_T[:, :, 0]).max(axis=1, initial=0.0)


def _rk4_choices(robot, lam, V, Vinv, f0, B, omega, c, ladder, first, duration, accuracy, rho, omega_in,
                 what) -> list[AutoChoice | None]:
    """Per design, the largest stable ladder step whose predicted linear error is ≤ accuracy / RK4_SAFETY
    (an :class:`AutoChoice`), or None; every design's search step in the same numpy calls."""
    G = B[:, :, : c.shape[1]] @ c.T if B.shape[2] else np.zeros((B.shape[0], B.shape[1], omega.size), complex)
    G[:, :, omega == 0.0] += f0[:, :, None]    # a non-equilibrium start: constant forcing
    D = lam.shape[0]
    rows = np.arange(robot.nq)
    target = accuracy / RK4_SAFETY
    # One estimate for three ladder steps from the stability limit down (a factor 1.6 in h, ~6 in
    # error: the usual answer); beyond them RK4's h^4 law extrapolates where to look next.
    window = 3
    i = np.array(first)
    found, est_at = np.full(D, -1), np.full(D, np.nan)
    todo = np.flatnonzero(i < ladder.size)
    padded = np.concatenate([ladder, np.full(window, ladder[-1])])
    while todo.size:
        idx = i[todo, None] + np.arange(window)                           # (d, window)
        valid = idx < ladder.size
        h = padded[idx]
        est = rk4_error(lam[todo], V[todo], Vinv[todo], G[todo], omega, h, duration, rows, exact=False).max(axis=2)
        ok = (est <= target) & rk4_stable(h, lam[todo]) & valid
        hit = ok.any(axis=1)
        k = np.argmax(ok, axis=1)
        found[todo[hit]] = idx[hit, k[hit]]
        est_at[todo[hit]] = est[hit, k[hit]]
        # the window's last valid step: RK4's h^4 law from its estimate to the target
        last_k = valid.sum(axis=1) - 1
        last = est[np.arange(todo.size), last_k]
        h_last = h[np.arange(todo.size), last_k]
        with np.errstate(divide="ignore", invalid="ignore"):
            guess = np.where(np.isfinite(last) & (last > 0), h_last * (target / last) ** 0.25, h_last * 0.25)
        nxt = np.maximum(i[todo] + window, np.searchsorted(-ladder, -guess * 1.3))
        i[todo] = np.where(hit, i[todo], nxt)
        todo = todo[~hit & (i[todo] < ladder.size)]
    out: list[AutoChoice | None] = []
    for d in range(D):
        if found[d] < 0:
            out.append(None)
            continue
        limit = "stability" if found[d] == first[d] else "accuracy"
        why = (f"fast {what} near the hydraulic modes (ω_in = {omega_in:.2g} rad/s, max |λ| = {rho[d]:.2g} "
               f"rad/s): RK4 at the {limit}-limited step")
        out.append(AutoChoice("RK4", float(ladder[found[d]]), None, float(est_at[d]), why, float(rho[d]), omega_in))
    return out


def auto_groups(choices: list, opts, target: float, eng) -> tuple[list, dict]:
    """The runs of a ``method="auto"`` batch from every design's choice
    (:func:`hydropin.simulation.auto.choose_methods`):
    one per distinct choice, so every design runs as it would alone. RK4 steps and Rosenbrock tolerances
    come from short ladders, so a few runs cover a batch (on the reference engine they run as Radau).

    Returns
    -------
    groups : list of (method, rtol, dt, positions)
        The RK4 runs from the largest step down, then the Rosenbrock runs (ROS23, then RODAS4P2) from the
        largest tolerance down;
        ``positions`` index ``choices``.
    stats : dict
        The batch's ``auto_*`` entries; ``auto_groups`` lists the runs with their designs' positions.
    """
    by_choice: dict = {}
    for k, c in enumerate(choices):
        by_choice.setdefault((c.method == "RK4", c.method, c.dt or 0.0, c.rtol or 0.0), []).append(k)
    groups = [("RK4", opts.rtol, dt, ks) if rk4 else (m if m in eng.methods else "Radau", rtol, None, ks)
              for (rk4, m, dt, rtol), ks in sorted(by_choice.items(), reverse=True)]
    n_rk4 = sum(len(ks) for m, _, _, ks in groups if m == "RK4")
    n_rodas = sum(c.method == "RODAS4P2" for c in choices)
    runs = "; ".join(f"{len(ks)} {m} at " + (f"dt = {d:.3g} s" if d else f"rtol = {r:.3g}") for m, r, d, ks in groups)
    stats = {"requested_method": "auto", "auto_accuracy": target,
             "auto_error_estimate": max(c.error_estimate for c in choices),
             "auto_methods": {"RK4": n_rk4, "ROS23": len(choices) - n_rk4 - n_rodas, "RODAS4P2": n_rodas},
             "auto_reason": f"{n_rk4} of {len(choices)} designs chose RK4; each design runs at its own choice: {runs}",
             "auto_groups": [{"method": m, "rtol": None if d else r, "dt": d, "designs": ks}
                             for m, r, d, ks in groups]}
    return groups, stats
