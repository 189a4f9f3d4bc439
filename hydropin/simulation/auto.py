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
  ``ROS23_ERROR_PER_RTOL_RAD``), rounded down to a ladder of four tolerances per octave.

The constants below are calibrated by measurement (their comments give the numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from hydropin.errors import OptionError
from hydropin.physics.inputs import Input, MinimumJerk, Sampled, Sine, Step, Zero
from hydropin.physics.plant.elements import element_scale

__all__ = ["AutoChoice", "choose_method", "choose_methods", "linearise", "linearise_many", "rk4_linear_error",
           "input_components"]

# The cost rule (below) puts the RK4/ROS23 crossover on paper_2dof (ρ ≈ 1.4e3–2.5e3 rad/s) at accuracy
# 1e-6 at ω_in ≈ ρ/50 (measured: 3 Hz ROS23 215 steps against RK4 800, 10 Hz ROS23 496 against 800);
# the rule itself compares step counts, not that ratio.
#: RK4 steps are kept this far inside the stability region: |R(hλ / margin)| ≤ 1 for every λ.
STABILITY_MARGIN = 0.8
#: The RK4 step is chosen for a predicted error ≤ accuracy / RK4_SAFETY. The estimate is an upper
#: bound of the linear error (1.0–2.7x the exact linear error, which matches paper_2dof to 15 %: 3.5e-7
#: against a measured 3.0e-7 at 300 Hz, dt 1e-3); the margin covers what linearisation misses: on
#: excavator_3dof at 300 Hz the valves' kink at u = 0 rectifies the sine into a drift whose RK4 error
#: grows with t (4.4x the linear error after 1 s at 5e-5 m amplitude, 1.9x at 5e-6 m).
RK4_SAFETY = 1.5
#: Measured max err_q / rtol of ROS23 (default atol = rtol × scale) over paper_2dof designs and inputs.
ROS23_ERROR_PER_RTOL = 0.11
#: ... plus this much per rad of predicted q range (larger motions accumulate more): measured
#: err/rtol 0.07–0.10 on paper_2dof (q ranges 4e-4–6e-3 rad), 0.41–3.1 on excavator_3dof (0.02–0.8 rad).
ROS23_ERROR_PER_RTOL_RAD = 4.0
#: rtol is chosen for a predicted error of accuracy / ROS23_SAFETY.
ROS23_SAFETY = 3.0
#: ROS23 steps over a run of ``ω_in T`` input radians at rtol ROS23_STEPS_RTOL: ROS23_STEPS (ω_in T)^(2/3),
#: scaling as rtol^(-1/3) (third order). Fitted on paper_2dof, rtol 4.5e-6, 1 s, 1–300 Hz:
#: 95, 215, 496, 1024, 2590, 3901 steps at 1, 3, 10, 30, 100, 300 Hz (26–35 × (ω T)^(2/3)).
ROS23_STEPS = 30.0
ROS23_STEPS_RTOL = 4.5e-6
#: ROS23 tolerances are rounded down to a ladder of this many values per factor 2: the designs of a
#: batch share a few tolerances, so each runs at its own choice, as it would alone (``simulate_batch``),
#: at most 16 % tighter than the formula (2^(1/4)), about 6 % more steps (ROS23 steps ∝ rtol^(-1/3)).
ROS23_RTOL_PER_OCTAVE = 4
#: Cost of a ROS23 step in RK4 steps (paper_2dof, nx = 8: 1.6–1.7 µs against 0.55 µs).
ROS23_STEP_COST = 3.0
#: Step-count mantissas of the RK4 ladder: n = mantissa × 10^k steps over the run.
_LADDER_MANTISSAS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.4, 8.0)
#: Time samples (log-spaced step indices) at which the transient error is evaluated.
_TRANSIENT_SAMPLES = 12
#: Central-difference step relative to each component's scale (optimal ~ eps^(1/3) of the RHS).
_FD_STEP = 1e-6


@dataclass(frozen=True)
class AutoChoice:
    """The integrator picked by :func:`choose_method`.

    Attributes
    ----------
    method : str
        ``"RK4"`` (fixed step) or ``"ROS23"`` (adaptive, L-stable).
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
        # Read on every auto run: the fields directly (asdict deep-copies, ~30 µs).
        return {f"auto_{f.name}": getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------------------------------- checks
def _check_accuracy(accuracy) -> float:
    ok = isinstance(accuracy, (int, float, np.integer, np.floating)) and not isinstance(accuracy, (bool, np.bool_))
    val = float(accuracy) if ok else float("nan")
    if not (val > 0 and np.isfinite(val)):
        raise OptionError(
            f"`accuracy` must be a positive finite number, the target max |q error| over the run in rad "
            f"(e.g. 1e-6), got {accuracy!r}; pass accuracy=1e-6, or a fixed method with dt/rtol instead of "
            "method='auto'."
        )
    return val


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
    RHS row by row (ms each).
    """

    def __init__(self, robot, representation, compiled: bool = True) -> None:
        self.robot = robot          # kept alive: the cache is keyed by id(robot)
        self.nu = robot.nu
        self._reference = representation
        self._compiled = compiled

    def __call__(self, X: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        if self._compiled:
            from hydropin.engines.compiled.derived import evaluate_outputs

            return evaluate_outputs(self.robot, self._reference, X, U, P, names=("dx",))["dx"]
        return self._reference_rows(X, U, P)

    def _reference_rows(self, X, U, P) -> np.ndarray:
        # The reference engine's RHS with a constant input per row (slow, ~ms each).
        from hydropin.engines.reference import ReferenceRHS

        out = np.empty_like(X)
        P = np.broadcast_to(P, (X.shape[0], P.shape[-1]))
        for r, (x, u) in enumerate(zip(X, U)):
            rhs = ReferenceRHS(self.robot, self._reference, Step(u[: self.nu], 0.0), params=P[r])
            out[r] = rhs(0.0, x)
        return out


class _Plan:
    """What a linearisation of one topology and representation reuses: the evaluator and the
    perturbation pattern (built once; a call then fills two arrays and makes one C call)."""

    def __init__(self, robot, representation, compiled: bool = True) -> None:
        self.robot, self.representation = robot, representation   # kept alive: keyed by their ids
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
        self.memo: dict[tuple, AutoChoice] = {}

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
        return _FD_STEP * np.where(np.isfinite(lim), lim, 1e-3 if not self.controlled else 1.0) * np.ones(self.nu)


_plans: dict[tuple[int, int], _Plan] = {}


def _plan(robot, representation, compiled: bool = True) -> _Plan:
    key = (id(robot), id(representation), compiled)
    plan = _plans.get(key)
    if plan is None or plan.robot is not robot or plan.representation is not representation:
        if len(_plans) > 64:        # a sweep over many designs: keep the cache bounded
            _plans.clear()
        plan = _plans[key] = _Plan(robot, representation, compiled)
    return plan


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
    dx = _FD_STEP * np.maximum(SX, np.abs(X0))                        # (D, nx)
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


# ------------------------------------------------------------------------------- RK4 on linear systems
def rk4_linear_error(A: np.ndarray, G: np.ndarray, omega: np.ndarray, h, duration: float,
                     rows: np.ndarray | None = None, *, exact: bool = False) -> np.ndarray:
    """Predicted max error of fixed-step RK4 on ``x' = A x + Σ_k G[:, k] e^{iω_k t}``, ``x(0) = 0``.

    Parameters
    ----------
    A : (n, n) array
        Diagonalisable system matrix [1/s].
    G : (n, K) complex array
        Forcing amplitudes (a real forcing: conjugate pairs of columns at ±ω).
    omega : (K,) array
        Angular frequencies [rad/s]; 0 for a constant forcing.
    h : float or (L,) array
        Steps [s].
    duration : float
        Run length [s]; the error is maximised over steps n ≤ duration / h.
    rows : (r,) int array, optional
        Components whose error is wanted (default all).
    exact : bool
        False (the fast estimate): steady-state amplitude plus the transient's maximum over
        log-spaced step indices, summed over modes by magnitude (an upper bound up to the sampling of
        n). True: the error at every step, its exact maximum (O(n) memory; for tests).

    Returns
    -------
    (L, r) array
        max_n |x_RK4(nh) − x(nh)| per step size and component (same units as x).

    Notes
    -----
    In the eigenbasis ``A = V Λ V⁻¹`` every mode j and forcing k is scalar: the exact solution is
    ``Z e^{iωt} − Z e^{λt}`` with ``Z = g / (iω − λ)``; RK4 gives ``Z_d e^{iωt_n} − Z_d R^n`` with
    ``Z_d = N g / (e^{iωh} − R)``. RK4 keeps equilibria of a constant forcing exactly, so at ω = 0
    ``Z_d = Z``, and a mode with λ = 0 under constant forcing (a polynomial) has no error.
    """
    lam, V, Vinv = _eig_many(np.asarray(A, dtype=float)[None])
    h = np.atleast_1d(np.asarray(h, dtype=float))
    G = np.asarray(G, dtype=complex)[None]
    return _rk4_error(lam, V, Vinv, G, omega, h[None], duration, rows, exact=exact)[0]


def _rk4_error(lam, V, Vinv, G, omega, h, duration, rows, *, exact: bool) -> np.ndarray:
    """:func:`rk4_linear_error` for D designs with their eigendecompositions ``A_d = V_d diag(lam_d) V_d⁻¹``.

    Shapes: lam (D, J), V (D, n, J), Vinv (D, J, n), G (D, n, K), omega (K,), h (D, L) (each
    design its own steps); returns (D, L, r).
    """
    # Written for small arrays (L ≤ 8 steps, J = nx modes, K forcing terms) of many designs at once:
    # the cost is the number of numpy calls, so it is one set of calls for the whole batch.
    with np.errstate(all="ignore"):
        return _rk4_error_body(lam, V, Vinv, G, omega, h, duration, rows, exact)


def _rk4_error_body(lam, V, Vinv, G, omega, h, duration, rows, exact):
    Gm = Vinv @ G                                                      # (D, J, K) modal forcing
    rows = np.arange(V.shape[1]) if rows is None else np.asarray(rows)
    Vr = V[:, rows]                                                    # (D, r, J)
    omega = np.asarray(omega, dtype=float)
    mu = h[:, :, None] * lam[:, None, :]                               # (D, L, J)
    s = np.exp(0.5j * h[:, :, None] * omega)                           # (D, L, K) = e^{iωh/2}
    R = 1.0 + mu * (1.0 + mu * (0.5 + mu * (1.0 / 6.0 + mu / 24.0)))  # RK4 growth factor
    m4 = mu[..., None]
    s4 = s[:, :, None, :]
    # RK4's forcing factor N for z' = λz + g e^{iωt} (stages at t, t + h/2, t + h/2, t + h):
    # N = h/6 [1 + 4s + s² + μ(1 + 2s) + μ²(1 + s)/2 + μ³/4]  (h φ₁(μ) truncated at s = 1).
    N = (h / 6.0)[:, :, None, None] * (1.0 + s4 * (4.0 + s4) + m4 * (1.0 + 2.0 * s4 + m4 * (0.5 + 0.5 * s4
                                                                                           + 0.25 * m4)))
    rho = np.maximum(np.abs(lam).max(axis=1), 1e-300)                  # (D,)
    den = 1j * omega - lam[:, :, None]                                 # (D, J, K)
    deg = np.abs(den) <= 1e-12 * np.maximum(rho, np.abs(omega).max(initial=0.0))[:, None, None]
    den[deg] = np.inf                                                  # λ = 0 under constant forcing: no error
    Ze = Gm / den                                                      # (D, J, K)
    Zd = N * (Ze * den)[:, None] / (s4 * s4 - R[..., None])            # (D, L, J, K)
    Zd[np.broadcast_to(deg[:, None], Zd.shape)] = 0.0
    static = omega == 0.0
    Zd[..., static] = Ze[:, None][..., static]                         # exact equilibria (see Notes)
    steady = Vr[:, None] @ (Zd - Ze[:, None])                          # (D, L, r, K)
    ce = Ze.sum(axis=2)                                                # (D, J) −coefficient of e^{λt}
    cd = Zd.sum(axis=3)                                                # (D, L, J) −coefficient of R^n
    n_max = np.maximum(np.floor(duration / h * (1 + 1e-12)), 1.0)      # (D, L)
    logR = np.log(R.astype(complex))
    if exact:
        out = np.empty(h.shape + (rows.size,))
        for d, i in np.ndindex(*h.shape):
            n = np.arange(int(n_max[d, i]) + 1, dtype=float)
            e = (steady[d, i] @ np.exp(1j * np.multiply.outer(omega, n * h[d, i]))
                 + Vr[d] @ (ce[d][:, None] * np.exp(np.multiply.outer(mu[d, i], n))
                            - cd[d, i][:, None] * np.exp(np.multiply.outer(logR[d, i], n))))
            out[d, i] = np.abs(e.real).max(axis=1)
        return out
    n = np.round(np.exp(np.log(n_max)[..., None] * _GRID))[:, :, None, :]   # (D, L, 1, S) log-spaced step indices
    T = ce[:, None, :, None] * np.exp(m4 * n) - cd[..., None] * np.exp(logR[..., None] * n)   # (D, L, J, S)
    # Modes slower than 1e-6 ρ (valves closed: the chambers' pressure levels, a near-defective
    # cluster of λ ≈ 0) have large modal amplitudes that cancel in q: summed exactly. The others
    # oscillate within a sample spacing, so each conjugate pair counts by its envelope 2|V T|.
    slow = (np.abs(lam) <= 1e-6 * rho[:, None])[:, None, :, None]      # (D, 1, J, 1)
    Vd = Vr[:, None]
    trans = (np.abs((Vd @ np.where(slow, T, 0.0)).real)
             + np.abs(Vd) @ np.abs(np.where(slow, 0.0, T))).max(axis=3)   # (D, L, r)
    est = np.abs(steady).sum(axis=3) + trans
    est[~np.isfinite(est)] = np.inf
    return est


_GRID = np.linspace(0.0, 1.0, _TRANSIENT_SAMPLES)


def _ladder(duration: float) -> np.ndarray:
    """Candidate RK4 steps [s], largest first: ``duration / n`` for n = mantissa × 10^k ≥ 1."""
    n = np.sort(np.outer(10.0 ** np.arange(0, 9), _LADDER_MANTISSAS).ravel())
    return duration / n


_LADDER_CACHE: dict[float, np.ndarray] = {}


def _stable(h: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """(D, L) bool: RK4 at the steps h (D, L), with the margin, does not amplify any mode of lam (D, J)
    more than the ODE does."""
    mu = h[:, :, None] * lam[:, None, :] / STABILITY_MARGIN
    R = 1.0 + mu * (1.0 + mu * (0.5 + mu * (1.0 / 6.0 + mu / 24.0)))
    # A linearisation that grows (Re λ > 0, e.g. a load past its balance) may grow as fast as the ODE.
    bound = np.maximum(1.0, np.exp(np.minimum(mu.real, 700.0))) * (1.0 + 1e-9)
    return np.all(np.abs(R) <= bound, axis=2)


def _eig_many(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (D, n), eigenvector matrices V (D, n, n) and V⁻¹ (D, n, n) of A (D, n, n), complex.

    A defective A (a Jordan block: e.g. λ = 0 twice with one eigenvector, a joint without
    stiffness) has no eigenbasis; its zero block is split by a diagonal perturbation of 1e-9 ρ
    (distinct per component), which moves the RK4 error by a relative O(1e-9 ρ t) and makes V
    invertible (the slow cluster's large modal amplitudes are summed exactly, see _rk4_error).
    """
    lam, V = (a.astype(complex) for a in np.linalg.eig(A))
    Vinv = np.empty_like(V)
    ok = np.zeros(A.shape[0], bool)
    try:
        Vinv = np.linalg.inv(V)
        # the 1-norm condition number from the inverse needed anyway (cheaper than cond's SVD)
        ok = np.abs(V).sum(axis=1).max(axis=1) * np.abs(Vinv).sum(axis=1).max(axis=1) < 1e12
    except np.linalg.LinAlgError:   # one singular V in the stack: each design on its own
        for d in range(A.shape[0]):
            try:
                Vinv[d] = np.linalg.inv(V[d])
                ok[d] = np.abs(V[d]).sum(axis=0).max() * np.abs(Vinv[d]).sum(axis=0).max() < 1e12
            except np.linalg.LinAlgError:
                pass
    for d in np.flatnonzero(~ok):
        rho = max(float(np.abs(lam[d]).max()), 1.0)
        split = -1e-9 * rho * np.linspace(1.0, 2.0, A.shape[1])
        lam_d, V_d = np.linalg.eig(A[d] + np.diag(split))
        lam[d], V[d], Vinv[d] = lam_d, V_d, np.linalg.inv(V_d)
    return lam, V, Vinv


def _ladder_for(duration: float) -> np.ndarray:
    ladder = _LADDER_CACHE.get(duration)
    if ladder is None:
        ladder = _LADDER_CACHE[duration] = _ladder(duration)
    return ladder


def _first_stable(ladder: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """(D,) index of each design's largest stable ladder step (``ladder.size`` if none is).

    RK4's stability region lies inside |hλ| < 2.9, so only the ladder from ``2.9 · margin / ρ``
    down is tested (a dozen entries per round, not the whole ladder).
    """
    rho = np.abs(lam).max(axis=1, initial=0.0)
    with np.errstate(divide="ignore"):
        start = np.where(rho == 0.0, 0, np.searchsorted(-ladder, -2.9 * STABILITY_MARGIN / rho))
    out = np.full(lam.shape[0], ladder.size)
    todo = np.flatnonzero(start < ladder.size)
    padded = np.concatenate([ladder, np.full(12, ladder[-1])])
    while todo.size:
        idx = start[todo, None] + np.arange(12)
        ok = _stable(padded[idx], lam[todo]) & (idx < ladder.size)
        hit = ok.any(axis=1)
        out[todo[hit]] = idx[hit, np.argmax(ok[hit], axis=1)]
        start[todo] += 12
        todo = todo[~hit & (start[todo] < ladder.size)]
    return out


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
    error model evaluated for all designs together: about 0.1 ms per design instead of 0.6 ms.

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

    accuracy = _check_accuracy(accuracy)
    duration = _check_duration(duration)
    robot = robots[0]
    # Under a controller the input is its targets and their rates (the closed loop is in the linearisation).
    m = robot.nu if robot.controller is not None else robot.m
    # An Input already checked for this robot is used as is (check() re-validates every parameter).
    inp = inputs if isinstance(inputs, Input) and inputs.m == m else as_input(inputs, m)
    compiled = engine == "compiled"
    X0, P = np.asarray(X0, dtype=float), np.asarray(P, dtype=float)
    # The choice is a function of these numbers only: a repeated call (a batch of runs of one
    # design, a notebook re-run) is answered from a small memo of the topology's plan.
    pl = _plan(robot, representations[0], compiled)
    tail = (_input_key(inp), duration, accuracy)
    keys = [(x.tobytes(), p.tobytes(), *tail) for x, p in zip(X0, P)]
    out: list = [pl.memo.get(k) for k in keys]
    todo = [d for d, c in enumerate(out) if c is None]
    if todo:
        if len(pl.memo) + len(todo) > 4096:
            pl.memo.clear()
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
            out[d] = pl.memo[keys[d]] = choice
    return out


def _input_key(inp: Input) -> tuple:
    return (inp.kind, *(np.asarray(v, dtype=float).tobytes() for v in inp.params.values()))


def _rtol_ladder(rtol: np.ndarray) -> np.ndarray:
    """``rtol`` rounded down to the ladder 2^(k / ROS23_RTOL_PER_OCTAVE), k an integer."""
    return np.exp2(np.floor(np.log2(rtol) * ROS23_RTOL_PER_OCTAVE) / ROS23_RTOL_PER_OCTAVE)


def _choose(robots, representations, X0, P, inp, u0, omega, c, omega_in, jumps, what, duration,
            accuracy, compiled: bool = True, scales=None) -> list[AutoChoice]:
    robot = robots[0]
    f0, A, B = linearise_many(robots, representations, X0, P, u0, compiled, scales)
    lam, V, Vinv = _eig_many(A)
    rho = np.abs(lam).max(axis=1, initial=0.0)
    span = _q_span(robot, inp, lam, V, Vinv, f0, B, u0, omega, c, duration)
    per_rtol = ROS23_ERROR_PER_RTOL + ROS23_ERROR_PER_RTOL_RAD * span
    rtol = _rtol_ladder(np.minimum(np.maximum(accuracy / (per_rtol * ROS23_SAFETY), 1e-13), 1e-3))
    D = len(robots)
    ros = [AutoChoice("ROS23", None, float(rtol[d]), float(per_rtol[d] * rtol[d]), "", float(rho[d]), omega_in)
           for d in range(D)]
    if omega is None or jumps or omega_in == 0.0:
        if jumps:
            return [replace(r, reason=f"{what} with jumps: the adaptive, L-stable ROS23 (max |λ| = "
                                      f"{r.spectral_radius:.2g} rad/s)") for r in ros]
        return [replace(r, reason=f"{what}, steady: ROS23 (L-stable, max |λ| = {r.spectral_radius:.2g} rad/s) "
                                  "takes steps set by the accuracy, not by the stiffness") for r in ros]
    # Cost rule: RK4 when its steps cost less than ROS23's predicted ones (each ROS23 step costs
    # ROS23_STEP_COST RK4 steps: a Jacobian and an LU); ROS23's step count follows the input.
    n_ros = ROS23_STEPS * (omega_in * duration) ** (2.0 / 3.0) * (rtol / ROS23_STEPS_RTOL) ** (-1.0 / 3.0)
    ladder = _ladder_for(duration)
    first = _first_stable(ladder, lam)
    n_rk4 = np.where(first < ladder.size, duration / ladder[np.minimum(first, ladder.size - 1)], math.inf)
    try_rk4 = np.flatnonzero(ROS23_STEP_COST * n_ros >= n_rk4)
    rk4 = dict(zip(try_rk4, _rk4_choices(robot, lam[try_rk4], V[try_rk4], Vinv[try_rk4], f0[try_rk4],
                                         B[try_rk4], omega, c, ladder, first[try_rk4], duration, accuracy,
                                         rho[try_rk4], omega_in, what))) if try_rk4.size else {}
    out = []
    for d in range(D):
        why = (f"{what} slow against the hydraulic modes (ω_in = {omega_in:.2g} rad/s, max |λ| = {rho[d]:.2g} "
               f"rad/s): ROS23 (~{n_ros[d]:.0f} steps) is cheaper than RK4 at its stability limit "
               f"({n_rk4[d]:.0f} steps)")
        if d in rk4:
            choice = rk4[d]
            if choice is not None and duration / choice.dt <= ROS23_STEP_COST * n_ros[d]:
                out.append(choice)
                continue
            why = (f"{what} near the hydraulic modes (max |λ| = {rho[d]:.2g} rad/s), but RK4 would need "
                   f"{'more than ' if choice is None else ''}"
                   f"{duration / (choice.dt if choice else ladder[-1]):.0f} steps for the accuracy: ROS23 "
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
        est = _rk4_error(lam[todo], V[todo], Vinv[todo], G[todo], omega, h, duration, rows, exact=False).max(axis=2)
        ok = (est <= target) & _stable(h, lam[todo]) & valid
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
