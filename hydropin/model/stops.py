"""End-stop damping derived from the mass each piston moves (docs/circuits.md §3).

A stop's damping only means something against the mass it brakes: 1e4 N·s/m is nearly critical on a
1 kg finger and almost undamped on a 500 kg boom (ζ = 0.07 and a restitution of 0.8 on 50 kg). A
cylinder that leaves ``end_stop_damping`` out therefore gets ``ζ · 2 sqrt(k m)``, with ``k`` its
``end_stop_stiffness`` and ``m`` the mass its piston moves at the nominal posture, ``ζ`` =
:data:`END_STOP_DAMPING_RATIO`: a stop that brakes without bouncing, like a cushioned cylinder end.

The number is derived once, when the cylinder is built, and design variants keep it (a stop's damper
does not follow the attachment points). Files and design tables leave a damping out exactly when it is
the one its design derives, so a file round-trips to the same numbers and a default design keeps the
table (and digest) it had before the damping was derived.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
import pinocchio as pin

from hydropin.cache import memo
from hydropin.model.parts import Cylinder
from hydropin.physics.kinematics import PinocchioPoints

__all__ = ["END_STOP_DAMPING_RATIO", "derived_damping", "moving_masses", "with_derived_damping", "left_out"]

#: Damping ratio ζ of a derived end stop, against its spring and the moving mass at the nominal posture.
END_STOP_DAMPING_RATIO = 1.0
#: Largest derived damping [N·s/m]: the top of the field's plausible range.
_MAX_DAMPING = 1e10


def moving_masses(model, q: np.ndarray, cylinders: Sequence[Cylinder]) -> np.ndarray:
    """The mass each piston moves at posture ``q`` [kg], (m,).

    ``m_i = 1 / (g_i M(q)⁻¹ g_iᵀ)``, with ``g_i = ∂ℓ_i/∂q`` the cylinder's length Jacobian (1, nv) and
    ``M`` the joint-space inertia: the inertia the piston feels when every other cylinder is free.
    A cylinder at a dead point (``g_i = 0``, it moves nothing there) gets the robot's total mass.
    """
    if not len(cylinders):
        return np.zeros(0)
    data = model.createData()
    points = PinocchioPoints(model, data, q)   # the joint Jacobians at q, as the cylinder kinematics read them
    mass = np.reshape(pin.crba(model, data, q), (model.nv, model.nv))
    mass = np.triu(mass) + np.triu(mass, 1).T
    rows = []
    for c in cylinders:
        pb, jb = points.point(c.base_joint, np.asarray(c.base_point_joint, dtype=float))
        pr, jr = points.point(c.rod_joint, np.asarray(c.rod_point_joint, dtype=float))
        rows.append((pr - pb) / max(float(np.linalg.norm(pr - pb)), 1e-300) @ (jr - jb))
    # one solve per cylinder: a cylinder's number must not depend on which others are derived with it
    # (a blocked solve of several right-hand sides may round differently)
    mobility = np.array([float(g @ np.linalg.solve(mass, g)) for g in rows])   # g M⁻¹ gᵀ [1/kg]
    total = float(pin.computeTotalMass(model))
    with np.errstate(divide="ignore"):
        return np.where(np.isfinite(mobility) & (mobility > 1e-12 / max(total, 1e-12)), 1.0 / mobility, total)


def derived_damping(model, q: np.ndarray, cylinders: Sequence[Cylinder],
                    ratio: float = END_STOP_DAMPING_RATIO) -> np.ndarray:
    """The end-stop damping each cylinder would derive at posture ``q`` [N·s/m], (m,):
    ``ratio · 2 sqrt(k m)`` with :func:`moving_masses` (0 for a cylinder without a stop, k = 0)."""
    stiffness = np.array([c.end_stop_stiffness for c in cylinders], dtype=float)
    return np.minimum(ratio * 2.0 * np.sqrt(stiffness * moving_masses(model, q, cylinders)), _MAX_DAMPING)


def with_derived_damping(model, q: np.ndarray, cylinders: Sequence[Cylinder]) -> tuple[Cylinder, ...]:
    """``cylinders`` with every left-out ``end_stop_damping`` (None) derived (:func:`derived_damping` at
    posture ``q`` (nq,)); the given ones unchanged."""
    todo = [i for i, c in enumerate(cylinders) if c.end_stop_damping is None]
    if not todo:
        return tuple(cylinders)
    out = list(cylinders)
    for i, value in zip(todo, derived_damping(model, q, [cylinders[i] for i in todo])):
        out[i] = dataclasses.replace(cylinders[i], end_stop_damping=float(value))
    return tuple(out)


def left_out(robot) -> tuple[bool, ...]:
    """Per cylinder: its ``end_stop_damping`` is the one its design derives (the robot's model, nominal
    posture and pins), so a file or a design table leaves it out and a reload derives it again."""
    def make():
        if not robot.cylinders:
            return ()
        derived = derived_damping(robot.model, robot.q_nominal, robot.cylinders)
        return tuple(bool(c.end_stop_damping == d) for c, d in zip(robot.cylinders, derived))
    return memo(robot, ("end_stop_damping_left_out",), make)
