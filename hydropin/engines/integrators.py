"""Fixed-step integrators of the reference engine: RK4 and Adams–Bashforth–Moulton 4 (PECE), and the lists of
integrator names.

The fixed-step integrators take ``f(t, y) -> ẏ`` and return the grid, the states and the derivatives at the grid
(used for cubic Hermite output at arbitrary times). scipy's ``solve_ivp`` methods are used
directly by :mod:`hydropin.simulation.simulate`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

FIXED_STEP_METHODS = ("RK4", "ABM4")
SCIPY_METHODS = ("RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
#: Linearly implicit Rosenbrock methods with the exact generated Jacobian (compiled engine only): ROS23, the
#: Shampine-Reichelt 2(3) pair; RODAS4, Hairer-Wanner's L-stable, stiffly accurate 4(3) method; RODAS4P2,
#: Steinebach's improvement of it, which keeps order 4 where the input drives a stiff mode.
ROSENBROCK_METHODS = ("ROS23", "RODAS4", "RODAS4P2")


def _rk4_step(f, t, y, h, k1):
    k2 = f(t + 0.5 * h, y + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
    k4 = f(t + h, y + h * k3)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _grid(f: Callable, t0: float, y0: np.ndarray, h: float, n: int):
    """Time grid, state and derivative buffers with the initial point filled in."""
    t = t0 + h * np.arange(n + 1)
    y = np.empty((n + 1, y0.size))
    dy = np.empty_like(y)
    y[0] = y0
    dy[0] = f(t[0], y0)
    return t, y, dy


def rk4(f: Callable, t0: float, y0: np.ndarray, h: float, n: int, progress=None):
    """Classical Runge–Kutta, ``n`` steps of size ``h``; 4 RHS evaluations per step.

    Returns
    -------
    t : (n+1,) array, y : (n+1, ny) array, dy : (n+1, ny) array
    """
    t, y, dy = _grid(f, t0, y0, h, n)
    for i in range(n):
        y[i + 1] = _rk4_step(f, t[i], y[i], h, dy[i])
        dy[i + 1] = f(t[i + 1], y[i + 1])
        if progress is not None:
            progress(i + 1, n)
    return t, y, dy


def abm4(f: Callable, t0: float, y0: np.ndarray, h: float, n: int, progress=None):
    """Adams–Bashforth–Moulton 4th order, PECE, started with three RK4 steps.

    Two RHS evaluations per step after the start (the paper's method).
    """
    t, y, dy = _grid(f, t0, y0, h, n)
    for i in range(n):
        if i < 3:
            y[i + 1] = _rk4_step(f, t[i], y[i], h, dy[i])
        else:
            yp = y[i] + (h / 24.0) * (55.0 * dy[i] - 59.0 * dy[i - 1] + 37.0 * dy[i - 2] - 9.0 * dy[i - 3])
            fp = f(t[i + 1], yp)
            y[i + 1] = y[i] + (h / 24.0) * (9.0 * fp + 19.0 * dy[i] - 5.0 * dy[i - 1] + dy[i - 2])
        dy[i + 1] = f(t[i + 1], y[i + 1])
        if progress is not None:
            progress(i + 1, n)
    return t, y, dy


FIXED_STEP = {"RK4": rk4, "ABM4": abm4}


def hermite(t_grid: np.ndarray, y: np.ndarray, dy: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of grid states at ``t_out`` (4th-order-consistent output)."""
    k = np.clip(np.searchsorted(t_grid, t_out, side="right") - 1, 0, t_grid.size - 2)
    h = t_grid[k + 1] - t_grid[k]
    s = ((t_out - t_grid[k]) / h)[:, None]
    h = h[:, None]
    h00 = (1 + 2 * s) * (1 - s) ** 2
    h10 = s * (1 - s) ** 2
    h01 = s * s * (3 - 2 * s)
    h11 = s * s * (s - 1)
    return h00 * y[k] + h10 * h * dy[k] + h01 * y[k + 1] + h11 * h * dy[k + 1]
