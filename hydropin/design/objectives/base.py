"""The :class:`Objective` record every design objective is, and the refusals several kinds share.

An objective is a named scalar to *maximise*, computed from a design (a Robot) and, when it needs one,
the design's step response (or controller task). Its ``supports`` names what it cannot compute for a
robot before anything is simulated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["Objective", "has_cylinders", "needs_end_effector"]


@dataclass(frozen=True)
class Objective:
    """A named scalar design objective (maximised).

    Parameters
    ----------
    name : str
    func : callable f(robot, trajectory) -> float
        ``trajectory`` is the step response (see :class:`hydropin.design.step.StepResponse`)
        when ``needs_trajectory``, else None: a :class:`~hydropin.Trajectory` on the reference
        engine, a :class:`~hydropin.design.step.StepTrajectory` on the compiled one (``t``,
        ``q``, ``v``, ``states``, ``ee_force`` directly; any other Trajectory array on first use).
        Must be a module-level function to run in worker processes. It may raise
        :class:`~hydropin.design.space.InfeasibleDesignError`.
    needs_trajectory : bool
    unit, description : str
    uses_summary : bool
        ``func`` reads only ``trajectory.summary`` (:class:`hydropin.results.summary.Summary`) when the
        trajectory has one: the compiled engine then reduces the step response in its loop and
        keeps no samples (:class:`~hydropin.design.step.StepSummary`).
    supports : callable f(robot) -> str or None, optional
        Why the objective cannot be computed for a robot (None: it can); a
        :class:`~hydropin.design.problem.DesignProblem` asks before it simulates anything.
    batch : callable f(robots) -> list, optional
        For objectives without a trajectory: the values of many designs at once, one float or
        exception instance (what ``func`` would raise) per robot, the same numbers as ``func``.
        :class:`~hydropin.design.problem.DesignProblem` scores a population with it.
    """

    name: str
    func: Callable
    needs_trajectory: bool = True
    unit: str = ""
    description: str = ""
    uses_summary: bool = False
    batch: Callable | None = None
    supports: Callable | None = None

    def __call__(self, robot, trajectory=None) -> float:
        return float(self.func(robot, trajectory))

    def refusal(self, robot) -> str | None:
        """Why this objective cannot be computed for ``robot`` (checked before any simulation), or None."""
        return None if self.supports is None else self.supports(robot)


def has_cylinders(robot) -> str | None:
    """Why an objective over the cylinders cannot be computed for ``robot`` (None: it has cylinders)."""
    return None if robot.m else f"robot '{robot.name}' has no cylinders"


def needs_end_effector(robot) -> str | None:
    """Why an objective of the tip cannot be computed for ``robot`` (None: it has an end effector)."""
    if robot.end_effector_id is None:
        return f"robot '{robot.name}' has no end effector (set `end_effector` in its annotations)"
    return None
