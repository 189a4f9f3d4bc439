"""Design constraints: what a design must satisfy over its step response (feasible when g <= 0).

A constraint is a function ``g(robot, trajectory) -> float``, with the design acceptable when ``g <= 0``. A
:class:`~hydropin.design.problem.DesignProblem` evaluates its constraints with the objectives, and
every optimiser handles them. PSO and scipy's differential evolution subtract a penalty of the
total violation Σ max(g, 0) from the score (:data:`PENALTY`). pymoo receives each g as an
inequality constraint of its own (native handling).

The built-ins read the step response's :class:`~hydropin.results.summary.Summary`, reduced in the compiled
loop, so they cost nothing more than the run, on the same samples and against the same thresholds
(:class:`~hydropin.results.validity.Limits`) as the validity warnings (:mod:`hydropin.results.validity`):

=============  ==============================================================  ======
name           g (acceptable when <= 0)                                        unit
=============  ==============================================================  ======
stroke         −min_i (1 − max_t |x_i| / (L_i/2)): no piston at a stroke end    1
overpressure   max_t p / (1.5 p_limit) − 1, p_limit the relief (else supply)    1
cavitation     (p_v − min_t p) / p_s, p_v the vapour threshold of validity      1
dead_point     −min_i min_t s_i G_i,dom(t) (s_i: sign of the first sample)       m/rad
joint_limits   max_j max(q_j − upper_j, lower_j − q_j) over limited joints      rad
=============  ==============================================================  ======
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hydropin.errors import DesignError
from hydropin.results.summary import summarize
from hydropin.results.validity import dominant_joints, limits

__all__ = ["Constraint", "BUILTIN_CONSTRAINTS", "get_constraint", "PENALTY"]

#: Score subtracted per unit of total violation Σ max(g, 0) by the penalty methods (PSO, DE). Scores
#: are weighted sums of objectives normalised to about 1, so any violation costs more than any gain.
PENALTY = 1.0e3


@dataclass(frozen=True)
class Constraint:
    """A named design constraint ``g(robot, trajectory) <= 0``.

    Parameters
    ----------
    name : str
    func : callable g(robot, trajectory) -> float
        ``trajectory`` as for :class:`~hydropin.design.objectives.Objective`; module-level to run in
        worker processes.
    uses_summary : bool
        ``func`` reads only ``trajectory.summary`` (the compiled batch then keeps no samples).
    unit, description : str
    supports : callable f(robot) -> str or None, optional
        Why the constraint cannot be evaluated for a robot (checked before any simulation).
    """

    name: str
    func: Callable
    uses_summary: bool = False
    unit: str = ""
    description: str = ""
    supports: Callable | None = None
    needs_trajectory: bool = True

    def __call__(self, robot, trajectory) -> float:
        return float(self.func(robot, trajectory))

    def refusal(self, robot) -> str | None:
        """Why this constraint cannot be evaluated for ``robot``, or None."""
        return None if self.supports is None else self.supports(robot)


def _summary(robot, trajectory):
    """The step response's summary: the loop's, or reduced from its samples."""
    if trajectory is None:
        raise DesignError("the built-in constraints need the step response.")
    got = getattr(trajectory, "summary", None)
    return got if got is not None else summarize(robot, trajectory)


def _stroke(robot, trajectory) -> float:
    return float(-np.min(_summary(robot, trajectory).stroke_margin))


def _overpressure(robot, trajectory) -> float:
    return _summary(robot, trajectory).peak_pressure / limits(robot).overpressure() - 1.0


def _cavitation(robot, trajectory) -> float:
    return (limits(robot).vapour - _summary(robot, trajectory).min_pressure) / robot.fluid.supply_pressure


def _dead_point(robot, trajectory) -> float:
    g = _summary(robot, trajectory)["G"]
    m, nv = robot.m, robot.nv
    dom = dominant_joints(g.first.reshape(nv, m).T)    # column-major (m, nv): entry [i, j] at j m + i
    k = dom * m + np.arange(m)
    sign = np.sign(g.first[k])
    low = np.where(sign >= 0, g.min[k], -g.max[k])    # min_t s_i G_i,dom(t)
    return float(-np.min(low))


def _joint_limits(robot, trajectory) -> float:
    q, lim = _summary(robot, trajectory)["q"], limits(robot)
    if not lim.limited.any():
        return -1.0       # nothing to leave: always acceptable
    over = np.maximum(q.max - lim.q_high, lim.q_low - q.min)
    return float(np.max(over[lim.limited]))


def _has_cylinders(robot) -> str | None:
    return None if robot.m else f"robot '{robot.name}' has no cylinders"


BUILTIN_CONSTRAINTS = {c.name: c for c in (
    Constraint("stroke", _stroke, True, "1", "no piston reaches a stroke end over the step response",
               _has_cylinders),
    Constraint("overpressure", _overpressure, True, "1", "chamber pressures stay below 1.5 x relief (or supply)",
               _has_cylinders),
    Constraint("cavitation", _cavitation, True, "1", "chamber pressures stay above the vapour threshold",
               _has_cylinders),
    Constraint("dead_point", _dead_point, True, "m/rad", "no cylinder passes a dead point (moment arm keeps its "
               "sign)", _has_cylinders),
    Constraint("joint_limits", _joint_limits, True, "rad", "every joint stays inside its URDF limits",
               _has_cylinders),
)}


def get_constraint(obj) -> Constraint:
    """A :class:`Constraint` from a built-in name or a Constraint."""
    if isinstance(obj, Constraint):
        return obj
    if isinstance(obj, str) and obj in BUILTIN_CONSTRAINTS:
        return BUILTIN_CONSTRAINTS[obj]
    raise DesignError(f"unknown constraint {obj!r}; built-ins are {sorted(BUILTIN_CONSTRAINTS)}, or pass a "
                      "Constraint(name, g(robot, trajectory)) (acceptable when g <= 0).")
