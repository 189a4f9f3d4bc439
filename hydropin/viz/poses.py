"""Kinematics of everything drawn: :class:`~hydropin.viz.sampling.Frames` -> world placements per frame.

The step between the frames (:mod:`.sampling`) and the drawing (:mod:`.links`,
:mod:`.cylinders`): link placements ``oMg(q)``, both pins of every cylinder and the joint
origins, plus the rotation helpers the drawing needs (quaternions for meshcat's animation
tracks, cylinder frames along a pin-to-pin axis, local bounding boxes for the camera fit).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .adapter import RobotView
from .sampling import Frames


@dataclass
class Poses:
    """World positions of everything drawn, at every frame (F frames, [m])."""

    geom: np.ndarray  # (F, ng, 4, 4) placements oMg (without mesh scale)
    base: np.ndarray  # (F, m, 3) base pin positions [m]
    rod: np.ndarray  # (F, m, 3) rod pin positions [m]
    joints: np.ndarray  # (F, njoints, 3) joint origins [m]


def compute_poses(view: RobotView, frames: Frames) -> Poses:
    """World placements of the visuals, the cylinder pins and the joints at every frame.

    Parameters
    ----------
    view : RobotView
    frames : Frames
        ``q`` (F, nq) [rad or m].

    Returns
    -------
    Poses
        ``geom`` (F, ng, 4, 4), ``base``, ``rod`` (F, m, 3) [m], ``joints`` (F, njoints, 3) [m].
    """
    model = view.model
    data = model.createData()
    gm = view.visual_model
    gd = gm.createData() if gm is not None else None
    F = frames.q.shape[0]
    ng = len(gm.geometryObjects) if gm is not None else 0
    geom = np.empty((F, ng, 4, 4))
    base = np.empty((F, view.m, 3))
    rod = np.empty((F, view.m, 3))
    joints = np.empty((F, model.njoints, 3))
    for k in range(F):
        pin.forwardKinematics(model, data, frames.q[k])
        if gm is not None:
            pin.updateGeometryPlacements(model, data, gm, gd)
            for j in range(ng):
                geom[k, j] = gd.oMg[j].homogeneous
        for i, c in enumerate(view.cylinders):
            base[k, i] = data.oMi[c.base_joint].act(c.base_point)
            rod[k, i] = data.oMi[c.rod_joint].act(c.rod_point)
        for j in range(model.njoints):
            joints[k, j] = data.oMi[j].translation
    return Poses(geom=geom, base=base, rod=rod, joints=joints)


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations -> (F, 4) quaternions [x, y, z, w], sign-continuous over frames.

    Shepperd's method in numpy (scipy.spatial would add 0.3 s of import to every recording).
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    q = np.empty((len(R), 4))
    # pick, per frame, the largest of w, x, y, z to divide by (numerically safe)
    cand = np.stack([tr, m00, m11, m22], axis=1)
    k = np.argmax(cand, axis=1)
    for case in range(4):
        i = k == case
        if not np.any(i):
            continue
        r = R[i]
        if case == 0:
            s = np.sqrt(1.0 + tr[i]) * 2.0
            q[i] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)
        elif case == 1:
            s = np.sqrt(1.0 + m00[i] - m11[i] - m22[i]) * 2.0
            q[i] = np.stack([0.25 * s, (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                             (r[:, 2, 1] - r[:, 1, 2]) / s], axis=1)
        elif case == 2:
            s = np.sqrt(1.0 + m11[i] - m00[i] - m22[i]) * 2.0
            q[i] = np.stack([(r[:, 0, 1] + r[:, 1, 0]) / s, 0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s,
                             (r[:, 0, 2] - r[:, 2, 0]) / s], axis=1)
        else:
            s = np.sqrt(1.0 + m22[i] - m00[i] - m11[i]) * 2.0
            q[i] = np.stack([(r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for j in range(1, len(q)):
        if np.dot(q[j], q[j - 1]) < 0:
            q[j] = -q[j]
    return q


def axis_frames(u: np.ndarray) -> np.ndarray:
    """(F, 3) unit axes -> (F, 3, 3) rotations whose local y axis is ``u`` (smooth roll)."""
    mean = u.mean(axis=0)
    ref = np.eye(3)[int(np.argmin(np.abs(mean)))]  # least aligned world axis: never parallel
    e3 = ref[None, :] - (u @ ref)[:, None] * u
    e3 /= np.linalg.norm(e3, axis=1, keepdims=True)
    e1 = np.cross(u, e3)
    return np.stack([e1, u, e3], axis=2)


def aabb_corners(g, scale) -> np.ndarray:
    """(8, 3) corners of a geometry's local bounding box, mesh scale applied (origin if unknown)."""
    try:
        geo = g.geometry
        geo.computeLocalAABB()
        lo = np.asarray(geo.aabb_local.min_, dtype=float)
        hi = np.asarray(geo.aabb_local.max_, dtype=float)
    except Exception:  # noqa: BLE001 - a geometry without a box just does not widen the framing
        return np.zeros((1, 3))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return np.zeros((1, 3))
    c = np.array([[a, b, d] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for d in (lo[2], hi[2])])
    return c * scale
