"""Per-run reductions of the watched quantities: the scalars a check or a design needs, without a Trajectory.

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

from dataclasses import dataclass

import numpy as np

from hydropin.batch_kinematics import batch_kinematics

__all__ = ["WATCH_STATS", "WATCH_LEVELS", "watch_layout", "watch_values", "reduce_samples", "Summary", "summarize",
           "refined_peak", "SUMMARY_SCALARS"]

#: Statistics of each watched entry over the output samples, in the column order of a summary table.
#: ``before_max`` / ``after_max``: the samples next to the (first) maximum (NaN at an end), for a
#: parabola through the peak; ``integral``: trapezoid rule over the samples; ``index_max``: its sample.
WATCH_STATS = ("first", "last", "min", "max", "t_min", "t_max", "before_max", "after_max", "integral", "index_max")
WATCH_LEVELS = ("check", "full")
#: The objective scalars of a :class:`Summary` (its properties; the check level has the first three).
SUMMARY_SCALARS = ("peak_pressure", "min_pressure", "stroke_margin", "peak_force", "peak_flow", "supply_energy",
                   "peak_ee_force")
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


def refined_peak(t: np.ndarray | None, i: int, before: float, y: float, after: float) -> float:
    """The largest sample ``y`` (sample ``i`` of times ``t``), refined by a parabola through it and its
    neighbours ``before`` and ``after`` when they exist and the grid is uniform there."""
    if t is None or not (np.isfinite(before) and np.isfinite(after)) or not 0 < i < np.size(t) - 1:
        return float(y)
    dt = np.diff(t[i - 1:i + 2])
    if abs(dt[0] - dt[1]) <= 1e-9 * abs(dt[0]):
        den = 2.0 * y - before - after
        if den > 0:
            return float(y + (after - before) ** 2 / (8.0 * den))
    return float(y)


@dataclass(frozen=True)
class Stat:
    """One watched quantity's statistics, each an array of its size (see :data:`WATCH_STATS`)."""

    first: np.ndarray
    last: np.ndarray
    min: np.ndarray
    max: np.ndarray
    t_min: np.ndarray
    t_max: np.ndarray
    before_max: np.ndarray
    after_max: np.ndarray
    integral: np.ndarray
    index_max: np.ndarray


def _layout(robot, rows: int) -> tuple[list, str, dict]:
    """The watched quantities a table of ``rows`` rows holds, its level and each quantity's rows."""
    full = watch_layout(robot, "full")
    layout, k = [], 0
    for name, size in full:
        if k + size > rows:
            break
        layout.append((name, size))
        k += size
    slices, k = {}, 0
    for name, size in layout:
        slices[name] = slice(k, k + size)
        k += size
    return layout, "full" if len(layout) == len(full) else "check", slices


class Summary:
    """The reductions of one run (``traj.summary``, ``BatchResult.summaries[b]``).

    Parameters
    ----------
    robot : Robot
        The design that ran (for the layout, strokes and names).
    table : (W, len(WATCH_STATS)) array
        Rows in :func:`watch_layout` order (a ``"check"`` table has only that prefix).
    t : (N,) array [s], optional
        The output times (the parabola refinement of :attr:`peak_ee_force` needs a uniform grid).

    Examples
    --------
    >>> s = traj.summary                                       # doctest: +SKIP
    >>> s["p_cap"].max, s.peak_pressure, s.stroke_margin       # doctest: +SKIP
    """

    def __init__(self, robot, table: np.ndarray, t: np.ndarray | None = None):
        self.table = np.asarray(table, dtype=float)
        # the layout depends on the model, the number of cylinders and the table's length only: once for
        # all variants of a model (a hot path after every run and for every design of a batch)
        self.layout, self.level, self._slices = robot.model_memo(("summary_layout", robot.m, self.table.shape[0]),
                                                                 lambda: _layout(robot, self.table.shape[0]))
        self.half_stroke = 0.5 * np.asarray(robot.params.stroke, dtype=float)
        self.t = None if t is None else np.asarray(t, dtype=float)

    @property
    def names(self) -> list[str]:
        """The watched quantities this summary has."""
        return [name for name, _ in self.layout]

    def __contains__(self, name: str) -> bool:
        return name in self._slices

    def __getitem__(self, name: str) -> Stat:
        if name not in self._slices:
            raise KeyError(f"the summary has no {name!r}; it has {self.names}"
                           + ("" if self.level == "full" else " (a 'check' summary: run with keep='summary' for "
                                                             "forces, flows and the endpoint force)"))
        rows = self.table[self._slices[name]]
        return Stat(*[rows[:, j] for j in range(len(WATCH_STATS))])

    # ------------------------------------------------------------------ objective scalars
    @property
    def peak_pressure(self) -> float:
        """Largest chamber pressure over the run [Pa]."""
        return float(max(self["p_cap"].max.max(initial=-np.inf), self["p_head"].max.max(initial=-np.inf)))

    @property
    def min_pressure(self) -> float:
        """Smallest chamber pressure over the run [Pa] (cavitation margin)."""
        return float(min(self["p_cap"].min.min(initial=np.inf), self["p_head"].min.min(initial=np.inf)))

    @property
    def stroke_margin(self) -> np.ndarray:
        """1 − max|x| / (L/2) per cylinder (m,) [1]: 0 at an end of the stroke, 1 never left mid-stroke."""
        s = self["x"]
        return 1.0 - np.maximum(s.max, -s.min) / self.half_stroke

    @property
    def peak_force(self) -> np.ndarray:
        """max |f| per cylinder (m,) [N]."""
        s = self["force"]
        return np.maximum(s.max, -s.min)

    @property
    def peak_flow(self) -> np.ndarray:
        """max(|Q_cap|, |Q_head|) per cylinder (m,) [m³/s] (valve sizing)."""
        c, h = self["flow_cap"], self["flow_head"]
        return np.maximum.reduce([c.max, -c.min, h.max, -h.min])

    @property
    def supply_energy(self) -> float:
        """∫ p_s Σ Q_supply dt [J]: the hydraulic energy drawn from the supply (pump sizing)."""
        return float(self["supply_power"].integral[0])

    @property
    def peak_ee_force(self) -> float:
        """max ‖pinv(J_eᵀ) Gᵀ f‖ [N] over the samples, refined by a parabola through the peak and its
        neighbours on a uniform grid (as the design objective e3, :func:`hydropin.design.objectives.peak`)."""
        s = self["ee_force_norm"]
        return refined_peak(self.t, int(s.index_max[0]), float(s.before_max[0]), float(s.max[0]),
                            float(s.after_max[0]))

    def as_dict(self) -> dict[str, object]:
        """The objective scalars of :data:`SUMMARY_SCALARS` this summary's level has, as numbers and lists."""
        names = SUMMARY_SCALARS[:3] if self.level == "check" else \
            [n for n in SUMMARY_SCALARS if n != "peak_ee_force" or "ee_force_norm" in self]
        return {n: (v.tolist() if isinstance(v, np.ndarray) else v) for n in names for v in [getattr(self, n)]}

    def __repr__(self) -> str:
        return f"Summary({self.level}, {len(self.layout)} quantities)"


def summarize(robot, traj, level: str = "full") -> Summary:
    """The :class:`Summary` of any trajectory of ``robot`` from its arrays (:func:`reduce_samples`).

    Uses the moment arms the compiled engine computed with the derived arrays when the trajectory
    has them, else recomputes them from ``traj.q``.
    """
    G = getattr(traj, "_moment_arms", None)
    if G is None:
        G = batch_kinematics(robot).cylinders(np.asarray(traj.q, float), robot.params)[1]
    cols = {name: getattr(traj, name) for name in ("q", "x", "p_cap", "p_head", "p_supply", "force", "flow_cap",
                                                   "flow_head", "flow_supply", "ee_force")}
    cols["G"] = G
    return Summary(robot, reduce_samples(traj.t, watch_values(robot, traj.t, cols, level)), traj.t)
