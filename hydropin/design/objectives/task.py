"""Task objectives: a robot with a controller (``robot.with_controller(...)``) runs its task instead of the
valve step; the controller's targets drive the run, its loads (walls, payloads) act on it.

:func:`tracking` scores how closely the controlled channels follow their targets, :func:`saturation_time`
how long a valve command sits at its limit. Both are maximised, so they enter with a minus sign. (The
ratings of the run, peak pressure, flow and energy, are in :mod:`hydropin.design.objectives.response`.)
"""

from __future__ import annotations

import numpy as np

from hydropin.design.objectives.base import Objective, has_cylinders
from hydropin.errors import DesignError
from hydropin.physics.kinematics import cylinder_kinematics

__all__ = ["SATURATION_TIME", "TRACKING", "saturation_time", "tracking"]


def tracking(robot, trajectory, *, until: float | None = None) -> float:
    """Minus the largest tracking error max_t,j |y_j(t) − r_j(t)| of the controller's channels [rad, m, N].

    Position loops: joint angles or piston positions against the targets; force loops: the measured
    force A+p+ − A−p− (or Gᵀf) against the force targets. ``until`` [s]: only the samples up to that
    time (e.g. the free-air part of a task that then pushes against an obstacle).
    """
    if trajectory is None:
        raise DesignError("tracking needs the task's trajectory.")
    ctrl = robot.controller
    on = slice(None) if until is None else np.asarray(trajectory.t, dtype=float) <= until
    target = np.asarray(trajectory.target, dtype=float)[on]
    space = ctrl._target_space()
    if space == "joint":
        y = np.asarray(trajectory.q)[on][:, ctrl._iq]
    elif space == "cylinder":
        y = np.asarray(trajectory.x)[on][:, ctrl._iv]
    else:
        p = robot.params
        f = p.cap_area * np.asarray(trajectory.p_cap)[on] - p.head_area * np.asarray(trajectory.p_head)[on]
        if space == "torque":   # Gᵀ f at every sample
            data = robot.data()
            f = np.stack([cylinder_kinematics(robot, q, data=data).G.T @ fk
                          for q, fk in zip(np.asarray(trajectory.q)[on], f)])
        y = f[:, ctrl._iv]
    return -float(np.max(np.abs(y - target[:, :y.shape[1]])))


def saturation_time(robot, trajectory) -> float:
    """Minus the time some valve command sits at its limit [s] (trapezoid over the samples; the limit is the
    smaller of the spool limit and the controller's ``limit``)."""
    if trajectory is None:
        raise DesignError("saturation_time needs the task's trajectory.")
    lim = np.asarray(robot.params.spool_limit, dtype=float)
    ctrl = robot.controller
    if ctrl is not None and ctrl.limit is not None:
        lim = np.minimum(lim, ctrl.limit)
    u = np.abs(np.asarray(trajectory.u, dtype=float))
    at = np.any(u >= lim * (1.0 - 1e-9), axis=1).astype(float)
    t = np.asarray(trajectory.t, dtype=float)
    return -float(np.sum(0.5 * (at[1:] + at[:-1]) * np.diff(t)))


def _needs_controller(robot) -> str | None:
    if robot.controller is None:
        return (f"robot '{robot.name}' has no controller: `tracking` scores a task; attach one with "
                "robot.with_controller(hp.control.position(...)) (docs/control.md)")
    return has_cylinders(robot)


def _needs_a_limit(robot) -> str | None:
    lim = np.asarray(robot.params.spool_limit, dtype=float)
    ctrl = robot.controller
    if np.all(~np.isfinite(lim)) and (ctrl is None or ctrl.limit is None):
        return (f"robot '{robot.name}': no valve has a spool limit (and no controller `limit`), so nothing "
                "saturates; give the cylinders `spool_limit` or the controller `limit=`")
    return has_cylinders(robot)


TRACKING = Objective("tracking", tracking, needs_trajectory=True, unit="rad, m or N",
                     description="minus the largest tracking error of the controller's task",
                     supports=_needs_controller)
SATURATION_TIME = Objective("saturation_time", saturation_time, needs_trajectory=True, unit="s",
                            description="minus the time a valve command sits at its limit", supports=_needs_a_limit)
