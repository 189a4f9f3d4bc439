"""The tables and the error model behind ``method="auto"`` (:mod:`hydropin.simulation.auto`).

The calibrated constants of the cost rule and of the ROS23 tolerance model (their comments give the
measurements they come from), and the exact error of fixed-step RK4 on a forced linear system, per
eigenmode, for many designs at once: numpy only, no robot.
"""

from __future__ import annotations

import numpy as np

from hydropin.cache import Cache

__all__ = ["STABILITY_MARGIN", "RK4_SAFETY", "ROS23_ERROR_PER_RTOL", "ROS23_ERROR_PER_RTOL_RAD", "ROS23_SAFETY",
           "ROS23_STEPS", "ROS23_STEPS_RTOL", "ROS23_RTOL_PER_OCTAVE", "ROS23_STEP_COST", "RODAS_STEPS",
           "RODAS_STEPS_RTOL", "RODAS_STEP_COST", "LADDER_MANTISSAS",
           "TRANSIENT_SAMPLES", "FD_STEP", "rk4_linear_error", "rk4_error", "rk4_stable", "eig_many", "ladder_for",
           "first_stable", "rtol_ladder"]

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
#: Cost of a ROS23 step in RK4 steps (a Jacobian and an LU besides the stages; measured on paper_2dof,
#: docs/speed.md §2).
ROS23_STEP_COST = 3.0
#: RODAS4P2 steps over a run of ``ω_in T`` input radians at rtol RODAS_STEPS_RTOL: RODAS_STEPS (ω_in T)^(2/3),
#: scaling as rtol^(-1/4) (fourth order). Measured on paper_2dof, rtol 1e-5, 1 s: 22, 46, 91, 203, 802 steps
#: at 1, 3, 10, 30, 100 Hz (5.8–10.9 × (ω T)^(2/3); 6.5 up to 30 Hz, where it competes with RK4;
#: ``python benchmarks/bench_rodas.py --calibrate``). Its err_q / rtol stays within ROS23's model.
RODAS_STEPS = 7.0
RODAS_STEPS_RTOL = 1e-5
#: Cost of a RODAS4P2 step in RK4 steps: six stages (six RHS and six triangular solves) besides the Jacobian
#: and the LU: about twice a ROS23 step (measured 2.1x, 100 Hz, 3000–4300 steps, one run on a loaded machine).
RODAS_STEP_COST = 6.0
#: Step-count mantissas of the RK4 ladder: n = mantissa × 10^k steps over the run.
LADDER_MANTISSAS = (1.0, 1.25, 1.6, 2.0, 2.5, 3.2, 4.0, 5.0, 6.4, 8.0)
#: Time samples (log-spaced step indices) at which the transient error is evaluated.
TRANSIENT_SAMPLES = 12
#: Central-difference step relative to each component's scale (optimal ~ eps^(1/3) of the RHS).
FD_STEP = 1e-6


def rtol_ladder(rtol: np.ndarray) -> np.ndarray:
    """``rtol`` rounded down to the ladder 2^(k / ROS23_RTOL_PER_OCTAVE), k an integer."""
    return np.exp2(np.floor(np.log2(rtol) * ROS23_RTOL_PER_OCTAVE) / ROS23_RTOL_PER_OCTAVE)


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
    lam, V, Vinv = eig_many(np.asarray(A, dtype=float)[None])
    h = np.atleast_1d(np.asarray(h, dtype=float))
    G = np.asarray(G, dtype=complex)[None]
    return rk4_error(lam, V, Vinv, G, omega, h[None], duration, rows, exact=exact)[0]


def rk4_error(lam, V, Vinv, G, omega, h, duration, rows, *, exact: bool) -> np.ndarray:
    """:func:`rk4_linear_error` for D designs with their eigendecompositions ``A_d = V_d diag(lam_d) V_d⁻¹``.

    Shapes: lam (D, J), V (D, n, J), Vinv (D, J, n), G (D, n, K), omega (K,), h (D, L) (each
    design its own steps); returns (D, L, r).
    """
    # Written for small arrays (L ≤ 8 steps, J = nx modes, K forcing terms) of many designs at once:
    # the cost is the number of numpy calls, so it is one set of calls for the whole batch.
    with np.errstate(all="ignore"):
        return _rk4_error_of(lam, V, Vinv, G, omega, h, duration, rows, exact)


def _rk4_error_of(lam, V, Vinv, G, omega, h, duration, rows, exact):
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


_GRID = np.linspace(0.0, 1.0, TRANSIENT_SAMPLES)


def _ladder(duration: float) -> np.ndarray:
    """Candidate RK4 steps [s], largest first: ``duration / n`` for n = mantissa × 10^k ≥ 1."""
    n = np.sort(np.outer(10.0 ** np.arange(0, 9), LADDER_MANTISSAS).ravel())
    return duration / n


_LADDERS = Cache("simulation.auto.ladders", 64)


def rk4_stable(h: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """(D, L) bool: RK4 at the steps h (D, L), with the margin, does not amplify any mode of lam (D, J)
    more than the ODE does."""
    mu = h[:, :, None] * lam[:, None, :] / STABILITY_MARGIN
    R = 1.0 + mu * (1.0 + mu * (0.5 + mu * (1.0 / 6.0 + mu / 24.0)))
    # A linearisation that grows (Re λ > 0, e.g. a load past its balance) may grow as fast as the ODE.
    bound = np.maximum(1.0, np.exp(np.minimum(mu.real, 700.0))) * (1.0 + 1e-9)
    return np.all(np.abs(R) <= bound, axis=2)


def eig_many(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (D, n), eigenvector matrices V (D, n, n) and V⁻¹ (D, n, n) of A (D, n, n), complex.

    A defective A (a Jordan block: e.g. λ = 0 twice with one eigenvector, a joint without
    stiffness) has no eigenbasis; its zero block is split by a diagonal perturbation of 1e-9 ρ
    (distinct per component), which moves the RK4 error by a relative O(1e-9 ρ t) and makes V
    invertible (the slow cluster's large modal amplitudes are summed exactly, see rk4_error).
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


def ladder_for(duration: float) -> np.ndarray:
    """:func:`_ladder` of ``duration``, kept (read-only)."""
    return _LADDERS.get(float(duration).hex(), lambda: _ladder(duration))


def first_stable(ladder: np.ndarray, lam: np.ndarray) -> np.ndarray:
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
        ok = rk4_stable(padded[idx], lam[todo]) & (idx < ladder.size)
        hit = ok.any(axis=1)
        out[todo[hit]] = idx[hit, np.argmax(ok[hit], axis=1)]
        start[todo] += 12
        todo = todo[~hit & (start[todo] < ladder.size)]
    return out
