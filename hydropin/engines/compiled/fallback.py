"""Compiled-engine fallback without a C compiler: the time loop runs in casadi's virtual machine.

Step of the data flow: *engines / compiled*. Used when no C compiler is available (a one-line
warning is issued by :func:`hydropin.engines.compiled.engine.get_kernel`). No Python runs per step:

- ``RK4`` / ``ABM4``: one step is a casadi SX Function, ``mapaccum`` chains all ``n`` steps
  (inputs are sampled on the grid beforehand in numpy); outputs by cubic Hermite interpolation
  from the stored grid states and derivatives (as the reference engine).
- ``RK45`` / ``RK23``: replaced by casadi's CVODES (Adams, error controlled) on the state scaled
  by ``atol/rtol``, which reproduces per-component absolute tolerances; the Rosenbrock methods by
  CVODES BDF with Newton iterations on the exact Jacobian. Their steps differ, so the statistics
  differ from the compiled loop.
"""

from __future__ import annotations

import re
import time

import numpy as np

from hydropin.engines.abi import STATS_COLUMNS, Status
from hydropin.engines.integrators import ROSENBROCK_METHODS, hermite

__all__ = ["run_fallback"]


def _hermite(tg, y, dy, t_out):
    return hermite(tg, y, dy, t_out)


_STATUS, _OUTPUTS, _FAIL_CYLINDER = (STATS_COLUMNS.index(c) for c in ("status", "outputs", "fail_cylinder"))
_T_STOP = len(STATS_COLUMNS)   # the time reached follows the loop's columns (Stats.ROW)


def _with_stop(stats: np.ndarray, duration: float, t_fail=None) -> np.ndarray:
    """(B, 6) counts -> the compiled loop's rows (Stats.ROW): + failing cylinder and component (-1, not
    known here) and time reached."""
    out = np.zeros((stats.shape[0], _T_STOP + 1))
    out[:, :_FAIL_CYLINDER] = stats
    out[:, _FAIL_CYLINDER:_T_STOP] = -1
    out[:, _T_STOP] = duration
    if t_fail is not None:  # NaN: CVODES failed without saying where
        failed = stats[:, _STATUS] != Status.OK
        out[failed, _T_STOP] = t_fail[failed]
    return out


def run_fallback(f, method: str, X0: np.ndarray, P: np.ndarray, *, duration: float, n: int, h: float,
                 rtol: float, atol: np.ndarray, t_out, inputs, max_step: float = np.inf,
                 max_steps: int = 500_000):
    """Run a batch of designs in casadi's VM; same return convention as ``run_kernel``.

    ``inputs`` is the checked :class:`hydropin.inputs.Input` (evaluated on the grid in numpy, or as
    a casadi expression of time for CVODES: the same law either way).
    """
    import casadi as ca

    B, nx = X0.shape
    m = f.size1_in(1)
    npar = f.size1_in(2)
    start = time.perf_counter()
    stats = np.zeros((B, _FAIL_CYLINDER), dtype=np.int64)   # the loop's columns before the failing cylinder
    if method in ("RK4", "ABM4"):
        tg = h * np.arange(n + 1)
        x, fx = ca.SX.sym("x", nx), ca.SX.sym("fx", nx)
        um, ue, p = ca.SX.sym("um", m), ca.SX.sym("ue", m), ca.SX.sym("p", npar)
        k2 = f(x + 0.5 * h * fx, um, p)
        k3 = f(x + 0.5 * h * k2, um, p)
        k4 = f(x + h * k3, ue, p)
        xn = x + (h / 6.0) * (fx + 2.0 * k2 + 2.0 * k3 + k4)
        rk = ca.Function("rk4", [ca.vertcat(x, fx), um, ue, p], [ca.vertcat(xn, f(xn, ue, p))])
        u_grid = inputs.values(tg).T                     # (m, n+1)
        u_mid = inputs.values(tg[:-1] + 0.5 * h).T        # (m, n)
        Xs, Fs = np.empty((B, n + 1, nx)), np.empty((B, n + 1, nx))
        for b in range(B):
            x0 = X0[b]
            pb = P[b]
            f0 = np.array(f(x0, u_grid[:, 0], pb)).ravel()
            # The parameter is repeated per step rather than broadcast: casadi's map/mapaccum
            # broadcasting of an input has given wrong results.
            if method == "RK4":
                acc = rk.mapaccum("rk4_all", n)
                out = np.array(acc(np.concatenate([x0, f0]), u_mid, u_grid[:, 1:], np.tile(pb[:, None], (1, n))))
                traj = np.concatenate([np.concatenate([x0, f0])[:, None], out], axis=1).T
                stats[b, 0] = 1 + 4 * n
            else:
                first = [np.concatenate([x0, f0])]
                for k in range(min(3, n)):
                    first.append(np.array(rk(first[-1], u_mid[:, k], u_grid[:, k + 1], pb)).ravel())
                traj = np.array(first)
                if n > 3:
                    hist = ca.SX.sym("hist", 5 * nx)   # x, f_n, f_{n-1}, f_{n-2}, f_{n-3}
                    xx = hist[:nx]
                    fs = [hist[(i + 1) * nx:(i + 2) * nx] for i in range(4)]
                    xp = xx + (h / 24.0) * (55.0 * fs[0] - 59.0 * fs[1] + 37.0 * fs[2] - 9.0 * fs[3])
                    fp = f(xp, ue, p)
                    xc = xx + (h / 24.0) * (9.0 * fp + 19.0 * fs[0] - 5.0 * fs[1] + fs[2])
                    fc = f(xc, ue, p)
                    abm = ca.Function("abm4", [hist, ue, p], [ca.vertcat(xc, fc, fs[0], fs[1], fs[2])])
                    acc = abm.mapaccum("abm4_all", n - 3)
                    h0 = np.concatenate([traj[3, :nx], traj[3, nx:], traj[2, nx:], traj[1, nx:], traj[0, nx:]])
                    out = np.array(acc(h0, u_grid[:, 4:], np.tile(pb[:, None], (1, n - 3))))
                    traj = np.concatenate([traj, out[: 2 * nx].T], axis=0)
                stats[b, 0] = 1 + 4 * min(3, n) + 2 * max(0, n - 3)
            Xs[b], Fs[b] = traj[:, :nx], traj[:, nx:]
            stats[b, 1] = n
        if t_out is None or (t_out.size == n + 1 and np.array_equal(t_out, tg)):
            X = Xs
        else:
            X = np.stack([_hermite(tg, Xs[b], Fs[b], t_out) for b in range(B)])
        stats[:, _STATUS] = np.where(np.all(np.isfinite(X), axis=(1, 2)), Status.OK, Status.NON_FINITE)
        stats[:, _OUTPUTS] = X.shape[1]
        return (tg if t_out is None else t_out), X, _with_stop(stats, duration), time.perf_counter() - start

    # adaptive: CVODES on the scaled state z = x / s, s = atol / rtol, so that CVODES' scalar
    # absolute tolerance `rtol` on z equals the per-component `atol` on x.
    t_grid = np.linspace(0.0, duration, 1001) if t_out is None else np.asarray(t_out, dtype=float)
    atol = np.asarray(atol, dtype=float)
    z, p, t = ca.SX.sym("z", nx), ca.SX.sym("p", npar), ca.SX.sym("t")
    u = inputs.expression(t)
    later = t_grid[t_grid > 0.0]
    # max_num_steps bounds CVODES between two output times (casadi has no total budget); a run that
    # stalls at a singularity (a piston at an end cap) then fails in seconds, not minutes.
    opts = {"abstol": rtol, "reltol": rtol, "max_num_steps": int(min(max_steps, 500_000)),
            "show_eval_warnings": False}
    if method in ROSENBROCK_METHODS:  # stiff: BDF with Newton iterations on the exact (casadi) Jacobian
        opts.update({"linear_multistep_method": "bdf", "nonlinear_solver_iteration": "newton"})
    else:
        opts.update({"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"})
    if np.isfinite(max_step):
        opts["max_step_size"] = float(max_step)
    integrators: dict[bytes, object] = {}
    X = np.empty((B, t_grid.size, nx))
    t_fail = np.full(B, np.nan)
    for b in range(B):
        scale = (atol[b] if atol.ndim == 2 else np.broadcast_to(atol, (nx,))) / rtol
        integ = integrators.get(scale.tobytes())
        if integ is None:
            ode = f(z * scale, u, p) / scale
            integ = ca.integrator("hp_cvodes", "cvodes", {"x": z, "p": p, "t": t, "ode": ode}, 0.0, list(later), opts)
            integrators[scale.tobytes()] = integ
        n0 = t_grid.size - later.size
        X[b, :n0] = X0[b]
        try:
            res = integ(x0=X0[b] / scale, p=P[b])
        except RuntimeError as exc:  # CVODES gave up (no partial result): NaN rows, STEP_UNDERFLOW
            X[b, n0:] = np.nan
            stats[b, _STATUS] = Status.STEP_UNDERFLOW
            found = re.search(r"At t = ([-+0-9.eE]+)", str(exc))
            t_fail[b] = float(found.group(1)) if found else np.nan
            continue
        X[b, n0:] = np.array(res["xf"]).T * scale
        st = integ.stats()
        stats[b, 0] = int(st.get("nfevals", 0) or 0)
        stats[b, 1] = int(st.get("nsteps", 0) or 0)
        stats[b, _STATUS] = Status.OK if np.all(np.isfinite(X[b])) else Status.NON_FINITE
        stats[b, _OUTPUTS] = t_grid.size
    stats[:, _OUTPUTS] = t_grid.size
    return t_grid, X, _with_stop(stats, duration, t_fail), time.perf_counter() - start
