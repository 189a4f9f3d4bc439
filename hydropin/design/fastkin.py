"""Cylinder and end-effector kinematics for *many* configurations at once (numpy, no Python per sample).

The design objectives evaluate kinematics on hundreds of configurations per design (e2's
quadrature nodes, e3's output samples) with :class:`BatchKinematics`, which lives in the core
(:mod:`hydropin.physics.batch_kinematics`, so that ``simulate``'s validity checks can use it without
importing the design tools) and is re-exported here.

Also :func:`endpoint_forces`: ``F_e = pinv(J_eᵀ) Gᵀ f`` (:func:`hydropin.physics.endpoint.endpoint_force`)
for a raw state series of any representation, the quantity behind e3, without building a full Trajectory.
"""

from __future__ import annotations

import numpy as np

from hydropin.physics import hydraulics
from hydropin.physics.batch_kinematics import BatchKinematics
from hydropin.physics.cylinders import cylinder_force
from hydropin.physics.endpoint import endpoint_force
from hydropin.physics.energy import bristle_deflections
from hydropin.physics.kinematics import nominal_kinematics  # kept per design; re-exported
from hydropin.physics.representations import get_representation
from hydropin.physics.xp import NUMPY

__all__ = ["BatchKinematics", "endpoint_forces", "nominal_kinematics"]


def endpoint_forces(robot, states: np.ndarray, representation: str = "pressure", *, kin: BatchKinematics | None = None,
                    casimir_reference: str = "mid") -> np.ndarray:
    """World endpoint force ``pinv(J_eᵀ) Gᵀ f`` [N] for raw states, shape (N, 3).

    The cylinder forces of the single-source hydraulics, on (N, m) arrays, and
    :func:`hydropin.physics.endpoint.endpoint_force`, the formula of the Trajectory's ``ee_force``.

    Parameters
    ----------
    robot : Robot
    states : (N, nx) array
        ``[q, v, h1, h2]`` of ``representation``.
    kin : BatchKinematics, optional
        Reused across the designs of one topology.
    """
    X = np.atleast_2d(np.asarray(states, dtype=float))
    nq, nv, m = robot.nq, robot.nv, robot.m
    kin = kin or BatchKinematics(robot)
    Q, V = X[:, :nq], X[:, nq:nq + nv]
    h1, h2 = X[:, nq + nv:nq + nv + m], X[:, nq + nv + m:nq + nv + 2 * m]
    params = robot.params
    R, p = kin.placements(Q)
    L, G = kin.cylinders(Q, params, frames=(R, p))
    x = L - params.mid_length
    xdot = np.einsum("nmv,nv->nm", G, V)
    vc, vh = hydraulics.volumes(NUMPY, params, x)
    rep = get_representation(representation, robot, reference=casimir_reference)
    pc, ph = rep.pressures(NUMPY, vc, vh, h1, h2)
    bristle = bristle_deflections(robot, X) if robot.circuit.lugre else None   # LuGre friction's states
    f = cylinder_force(NUMPY, rep, x, xdot, vc, vh, pc, ph, h1, h2, bristle)[0]
    _, Je = kin.end_effector(Q, R, p)
    return endpoint_force(Je, np.einsum("nmv,nm->nv", G, f))
