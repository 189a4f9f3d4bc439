"""The registry of built-in objectives (:data:`BUILTIN`, :func:`get_objective`) and posture sets of them
(:func:`over_postures`).

A new built-in objective goes into the module of its kind (kinematic, workspace, response, task) with
its :class:`~hydropin.design.objectives.base.Objective` record, and into :data:`BUILTIN` here.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from hydropin.design.objectives.base import Objective
from hydropin.design.objectives.kinematic import E1, FORCE_CAPACITY, MOMENT_ARM, e1_structure_refusal
from hydropin.design.objectives.response import E3, HYDRAULIC_ENERGY, PEAK_FLOW, PEAK_PRESSURE, STROKE_MARGIN
from hydropin.design.objectives.task import SATURATION_TIME, TRACKING
from hydropin.design.objectives.workspace import E2, WORKSPACE_VOLUME
from hydropin.errors import DesignError

__all__ = ["BUILTIN", "get_objective", "over_postures"]

#: The built-in objectives by name.
BUILTIN = {"e1": E1, "e2": E2, "e3": E3, "workspace_volume": WORKSPACE_VOLUME, "stroke_margin": STROKE_MARGIN,
           "moment_arm": MOMENT_ARM,
           "force_capacity": FORCE_CAPACITY, "tracking": TRACKING, "peak_pressure": PEAK_PRESSURE,
           "peak_flow": PEAK_FLOW, "hydraulic_energy": HYDRAULIC_ENERGY, "saturation_time": SATURATION_TIME}


def _at_postures(func, postures, reduce, robot, trajectory=None) -> float:
    values = [func(robot, None, q=np.asarray(q, dtype=float)) for q in postures]
    return float(np.min(values) if reduce == "min" else np.mean(values))


def over_postures(objective, postures, *, reduce: str = "min", name: str | None = None) -> Objective:
    """A posture-set version of a posture objective (``"e1"``, ``"force_capacity"`` or an Objective whose
    function takes ``q=``): the worst (``reduce="min"``) or the mean value over ``postures`` (K, nq).

    A design must then work everywhere in the set, not only at q_nominal. Postures are checked against
    the robot (shape, finiteness) when the problem is built.
    """
    base = get_objective(objective)
    if base.needs_trajectory:
        raise DesignError(f"over_postures: objective {base.name!r} reads a trajectory; only posture objectives "
                          "(e1, force_capacity, or your own f(robot, trajectory, q=)) take a posture set.")
    if reduce not in ("min", "mean"):
        raise DesignError(f"over_postures: `reduce` must be 'min' or 'mean', got {reduce!r}.")
    try:
        Q = np.atleast_2d(np.asarray(postures, dtype=float))
    except (TypeError, ValueError):
        Q = np.full((1, 1), np.nan)
    if Q.ndim != 2 or Q.shape[0] == 0 or not np.all(np.isfinite(Q)):
        raise DesignError(f"over_postures: `postures` must be a finite (K, nq) array of joint positions, got "
                          f"shape {np.shape(postures)}.")

    func = partial(_at_postures, base.func, tuple(map(tuple, Q)), reduce)    # picklable: worker processes
    return Objective(name or f"{base.name}_{reduce}", func, needs_trajectory=False, unit=base.unit,
                     description=f"{reduce} of {base.name} over {Q.shape[0]} postures",
                     supports=partial(_postures_supported, base, Q.shape[1]))


def _postures_supported(base: Objective, width: int, robot) -> str | None:
    """over_postures' refusal: postures of the robot's width, and what the posture objective itself refuses."""
    if width != robot.nq:
        return f"over_postures: the postures have {width} coordinates, robot '{robot.name}' has nq = {robot.nq}"
    if base is E1:   # e1 at q_nominal does not matter here: the set's postures are scored (zero values: nominal_values)
        return e1_structure_refusal(robot)
    return base.refusal(robot)


def get_objective(obj) -> Objective:
    """An :class:`Objective` from a built-in name ('e1', 'e2', 'e3') or an Objective."""
    if isinstance(obj, Objective):
        return obj
    if isinstance(obj, str):
        if obj not in BUILTIN:
            raise DesignError(f"unknown objective {obj!r}; built-ins are {sorted(BUILTIN)}, "
                              "or pass an Objective(name, f(robot, traj)).")
        return BUILTIN[obj]
    if callable(obj):
        name = getattr(obj, "__name__", "user")
        return Objective(name, obj)
    raise DesignError(f"an objective must be a name {sorted(BUILTIN)}, an Objective or a callable "
                      f"f(robot, traj); got {obj!r}.")
