"""Per-run summaries of the watched quantities: the scalars a check or a design needs, without a Trajectory.

Step of the data flow: *engines -> summary -> validity / design*. What is watched and how the
samples are reduced is the engines' contract (:mod:`hydropin.engines.watch`); a :class:`Summary`
reads those tables. Two levels: ``"check"`` (q, x, pressures, supply pressure, moment arms: what
the validity warnings read) runs after every simulation; ``"full"`` adds cylinder forces, flows,
the supply power and the endpoint force (the design objectives), and is what
:func:`hydropin.simulate_batch` reduces with ``keep="summary"``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydropin.cache import model_memo
from hydropin.engines.watch import WATCH_STATS, reduce_samples, watch_layout, watch_values
from hydropin.physics.batch_kinematics import batch_kinematics

__all__ = ["Summary", "summarize", "refined_peak", "SUMMARY_SCALARS"]

#: The objective scalars of a :class:`Summary` (its properties; the check level has the first three).
SUMMARY_SCALARS = ("peak_pressure", "min_pressure", "stroke_margin", "peak_force", "peak_flow", "supply_energy",
                   "peak_ee_force")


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
        self.layout, self.level, self._slices = model_memo(robot, ("summary_layout", robot.m, self.table.shape[0]),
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
