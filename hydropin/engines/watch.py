"""The watched quantities every engine reduces over a run's output samples, and how (the summary contract).

Step of the data flow: *engines -> summary -> validity / design*. Every engine reduces the same
*watched quantities* (:func:`watch_layout`) over a run's output samples (the ``t_eval`` grid, or
every accepted step when there is none): the compiled engine in its C time loop, as each output
sample is written (``hp_watch`` of ``engines/c/hp_driver.c``, generated from the single-source
physics like the RHS), the reference engine from its derived arrays (:func:`reduce_samples`, the
definition). The statistics of each entry are :data:`WATCH_STATS`.

Two levels: ``"check"`` (q, x, pressures, supply pressure, moment arms: what the validity
warnings read) runs after every simulation; ``"full"`` adds cylinder forces, flows, the supply
power and the endpoint force (the design objectives), and is what
:func:`hydropin.simulate_batch` reduces with ``keep="summary"``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["WATCH_STATS", "WATCH_LEVELS", "watch_layout", "watch_size", "watch_values", "reduce_samples"]

#: Statistics of each watched entry over the output samples, in the column order of a summary table.
#: ``before_max`` / ``after_max``: the samples next to the (first) maximum (NaN at an end), for a
#: parabola through the peak; ``integral``: trapezoid rule over the samples; ``index_max``: its sample.
WATCH_STATS = ("first", "last", "min", "max", "t_min", "t_max", "before_max", "after_max", "integral", "index_max")
WATCH_LEVELS = ("check", "full")
_COL = {name: k for k, name in enumerate(WATCH_STATS)}


def watch_layout(robot, level: str = "full") -> list[tuple[str, int]]:
    """Names and sizes of the watched quantities of ``robot``, in order (a prefix for ``"check"``).

    ``G`` is the (m, nv) moment-arm matrix flattened column-major (entry ``G[i, j]`` at ``j m + i``).
    ``supply_power`` is p_s Σ Q_supply [W] (its integral: the energy drawn from the supply);
    ``ee_force`` = pinv(J_eᵀ) Gᵀ f [N] and its norm exist with an end effector.
    """
    if level not in WATCH_LEVELS:
        raise ValueError(f"unknown watch level {level!r}; choose one of {WATCH_LEVELS}")
    m, nv, nq = robot.m, robot.nv, robot.nq
    out = [("q", nq), ("x", m), ("p_cap", m), ("p_head", m), ("p_supply", 1), ("G", m * nv)]
    if level == "full":
        out += [("force", m), ("flow_cap", m), ("flow_head", m), ("supply_power", 1)]
        if robot.end_effector_id is not None:
            out += [("ee_force", 3), ("ee_force_norm", 1)]
    return out


def watch_size(robot, level: str = "full") -> int:
    """Number of watched entries, Σ sizes of :func:`watch_layout`."""
    return sum(k for _, k in watch_layout(robot, level))


def watch_values(robot, t: np.ndarray, columns: dict, level: str = "full") -> np.ndarray:
    """The watched quantities at N samples from a trajectory's arrays (the reference definition).

    Parameters
    ----------
    robot : Robot
    t : (N,) array [s]
    columns : mapping
        Trajectory arrays (a :class:`~hydropin.Trajectory` or its derived dict): ``q``, ``x``,
        ``p_cap``, ``p_head``, ``p_supply``, ``force``, ``flow_cap``, ``flow_head``, ``flow_supply``,
        ``ee_force`` and ``G`` (N, m, nv).

    Returns
    -------
    (N, W) array, columns as :func:`watch_layout`.
    """
    get = columns.__getitem__ if isinstance(columns, dict) else (lambda k: getattr(columns, k))
    n = np.asarray(t).shape[0]
    m = robot.m
    p_s = get("p_supply")
    p_s = np.full(n, robot.fluid.supply_pressure) if p_s is None else np.asarray(p_s, float).reshape(n)
    G = np.asarray(get("G"), float)
    parts = [get("q"), get("x"), get("p_cap"), get("p_head"), p_s[:, None],
             G.transpose(0, 2, 1).reshape(n, -1)]
    if level == "full":
        flow_supply = get("flow_supply")
        flow_supply = np.zeros((n, m)) if flow_supply is None else flow_supply
        parts += [get("force"), get("flow_cap"), get("flow_head"), (p_s * np.sum(flow_supply, axis=1))[:, None]]
        if robot.end_effector_id is not None:
            F = np.asarray(get("ee_force"), float)
            parts += [F, np.linalg.norm(F, axis=1)[:, None]]
    return np.concatenate([np.asarray(p, float).reshape(n, -1) for p in parts], axis=1)


def reduce_samples(t: np.ndarray, W: np.ndarray) -> np.ndarray:
    """The statistics :data:`WATCH_STATS` of each column of ``W`` (N, k) over times ``t`` (N,) [s].

    The definition the C loop follows sample by sample: the first minimum and maximum win ties.

    Returns
    -------
    (k, len(WATCH_STATS)) array.
    """
    t = np.asarray(t, dtype=float)
    W = np.asarray(W, dtype=float)
    n, k = W.shape
    out = np.full((k, len(WATCH_STATS)), np.nan)
    if n == 0:
        return out
    cols = np.arange(k)
    i_min, i_max = np.argmin(W, axis=0), np.argmax(W, axis=0)
    out[:, _COL["first"]], out[:, _COL["last"]] = W[0], W[-1]
    out[:, _COL["min"]], out[:, _COL["max"]] = W[i_min, cols], W[i_max, cols]
    out[:, _COL["t_min"]], out[:, _COL["t_max"]] = t[i_min], t[i_max]
    has_before, has_after = i_max > 0, i_max < n - 1
    out[has_before, _COL["before_max"]] = W[i_max[has_before] - 1, cols[has_before]]
    out[has_after, _COL["after_max"]] = W[i_max[has_after] + 1, cols[has_after]]
    out[:, _COL["integral"]] = (0.5 * np.diff(t)[:, None] * (W[1:] + W[:-1])).sum(axis=0) if n > 1 else 0.0
    out[:, _COL["index_max"]] = i_max
    return out
