"""The result of a batch of designs: :class:`BatchResult` (stacked states, statistics, summaries, failures)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from hydropin.engines import get_engine
from hydropin.errors import OptionError
from hydropin.results.derived import trajectory_from_states
from hydropin.results.summary import SUMMARY_SCALARS, Summary
from hydropin.results.validity import states_problems
from hydropin.simulation.preparation import make_representation

__all__ = ["BatchResult"]


@dataclass
class BatchResult:
    """Stacked results of a batch of designs.

    Attributes
    ----------
    t : (N,) array [s]
        Output times (shared by all designs).
    states : (B, N, nx) array
        State vectors ``[q, v, h1, h2]`` of ``representation`` (NaN rows for failed designs when
        ``on_failure="nan"``); (B, 0, nx) with ``keep="summary"``.
    representation : str
    robots : list of Robot
        The design variants, in order.
    summary_table : (B, W, len(WATCH_STATS)) array or None
        The loop's reductions (:mod:`hydropin.results.summary`); see :attr:`summaries`.
    rhs_count, steps, rejected_steps, status : (B,) int arrays
        Per-design integrator statistics; status 0 = ok, -1 max_steps reached, -2 step size
        underflow, -3 non-finite state, -6 a piston left its stroke.
    t_stop : (B,) float array [s]
        Time each design reached (``duration`` unless it failed).
    failures : list of (str or None)
        Per design: None if it finished, else the message a single run would raise (what
        failed, when, which cylinder, and the fix); states after ``t_stop`` are NaN.
    stats : dict
        Batch-level: wall_time [s] (kernel calls only), setup_time [s], method, engine, chunks.
    """

    t: np.ndarray
    states: np.ndarray
    representation: str
    robots: list
    rhs_count: np.ndarray
    steps: np.ndarray
    rejected_steps: np.ndarray
    status: np.ndarray
    t_stop: np.ndarray | None = None
    failures: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)
    summary_table: np.ndarray | None = None
    _options: dict = field(default_factory=dict, repr=False)

    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def summaries(self) -> list:
        """Per design, its :class:`~hydropin.results.summary.Summary` (None for a failed design).

        Full level (forces, flows, supply energy, endpoint force) with ``keep="summary"``, else the
        check level the loop reduced for the validity warnings (None entries without it).
        """
        tab = self.summary_table
        if tab is None:
            return [None] * len(self)
        return [Summary(r, tab[b], self.t) if self.status[b] == 0 and np.isfinite(tab[b, 0, 0]) else None
                for b, r in enumerate(self.robots)]

    def summary(self, name: str) -> np.ndarray:
        """One objective scalar of :class:`~hydropin.results.summary.Summary` for every design, (B,) or (B, m)
        (NaN for failed designs), e.g. ``result.summary("peak_pressure")``."""
        if name not in SUMMARY_SCALARS:
            raise OptionError(f"unknown summary scalar {name!r}; choose one of {list(SUMMARY_SCALARS)} "
                              "(or read result.summaries[b][quantity] for any watched quantity).")
        vals = [None if s is None else getattr(s, name) for s in self.summaries]
        ref = next((np.asarray(v, float) for v in vals if v is not None), np.array(np.nan))
        return np.array([np.full(ref.shape, np.nan) if v is None else np.asarray(v, float) for v in vals])

    @property
    def q(self) -> np.ndarray:
        """(B, N, nq) joint positions."""
        nq = self.robots[0].nq
        return self.states[:, :, :nq]

    @property
    def v(self) -> np.ndarray:
        """(B, N, nv) joint velocities."""
        r = self.robots[0]
        return self.states[:, :, r.nq:r.nq + r.nv]

    @property
    def ok(self) -> np.ndarray:
        """(B,) bool: designs that finished."""
        return self.status == 0

    def _rep(self, i: int):
        return make_representation(self.robots[i], self._options.get("rep", self.representation),
                                   self._options.get("casimir_reference", "mid"))

    def pressures(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(p_cap, p_head), each (N, m) [Pa], of design ``i`` (computed from its states)."""
        robot = self.robots[i]
        rep = self._rep(i)
        n, m = robot.nq + robot.nv, robot.m
        X = self.states[i]
        out = [rep.pressures_from_state(robot, x[:robot.nq], x[n:n + m], x[n + m:n + 2 * m]) for x in X]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])

    def rerun_findings(self, i: int) -> list:
        """The validity findings of design ``i`` from a rerun that keeps its samples (a batch run with
        ``keep="summary"`` has none to look at); :func:`hydropin.results.validity.states_problems`."""
        run = self._options["rerun"]
        g, j, k = run["index"][i]       # design i ran in run g, as its j-th design, the k-th valid one
        opts = dataclasses.replace(run["runs"][g], watch=None, keep_states=True, atol=run["runs"][g].atol[j])
        robot, rep = self.robots[i], self._rep(i)
        raw = get_engine(run["engine"]).run(robot, rep, run["X0"][k][None], run["P"][k][None], opts)
        return states_problems(robot, rep, self.t, raw.X[0])

    def trajectory(self, i: int):
        """The full :class:`hydropin.Trajectory` (derived quantities) of design ``i``."""
        run = self._options.get("rerun")
        method = (run["runs"][run["index"][i][0]].method if run and i in run["index"]
                  else self.stats.get("method"))
        stats = {"engine": self.stats.get("engine"), "method": method,
                 "representation": self.representation, "rhs_count": int(self.rhs_count[i]),
                 "steps": int(self.steps[i]), "batch_index": i}
        return trajectory_from_states(self.robots[i], self.t, self.states[i], representation=self._rep(i),
                                      inputs=self._options.get("inputs"), stats=stats,
                                      external_force=self._options.get("external_force"))
