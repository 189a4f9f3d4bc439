"""Step 3 of the data flow: cylinder kinematics l(q), x(q), G(q) = ∂l/∂q and ẋ = G v (physics.md §1).

Attachment points are fixed in Pinocchio *joint* frames (resolved once by :mod:`hydropin.model.robot`),
so design changes never touch the Pinocchio model. Point Jacobians are LOCAL_WORLD_ALIGNED.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from hydropin.errors import ModelError
from hydropin.physics.cylinders import cylinder_geometry
from hydropin.physics.xp import NUMPY


class CylinderKinematics(NamedTuple):
    """Cylinder kinematics at one configuration (the result of :func:`hydropin.cylinder_kinematics`).

    ``m`` is the number of cylinders, in ``robot.cylinder_names`` order; ``nv`` Pinocchio's.

    Attributes
    ----------
    l : (m,) array [m]
        Pin-to-pin lengths.
    x : (m,) array [m]
        Piston displacement from mid-stroke, ``l − l_mid``; the piston must stay in ``|x| < L/2``.
    G : (m, nv) array [m/rad for revolute joints, m/m for prismatic ones]
        ``∂l/∂q``. For a revolute joint ``G[i, j]`` is the **moment arm** of cylinder ``i`` about
        joint ``j`` (joint torque = ``G[i, j] · f_i``); 0 for joints the cylinder does not span.
    xdot : (m,) array [m/s]
        Piston velocities ``G v`` (zeros when ``v`` is not given).
    e : (m, 3) array
        Unit vectors from the base pin to the rod-end pin, world frame.
    r_base, r_rod : (m, 3) arrays [m]
        World positions of the base and rod-end pins.
    stroke : (m,) array [m] or None
        The strokes L (filled by :func:`hydropin.cylinder_kinematics`; None from the low-level
        :func:`cylinder_kinematics` below, which does not read them).

    Properties ``moment_arms`` (= ``G``) and ``margin`` (``L/2 − |x|`` [m], > 0 inside the stroke).
    """

    l: np.ndarray
    x: np.ndarray
    G: np.ndarray
    xdot: np.ndarray
    e: np.ndarray
    r_base: np.ndarray
    r_rod: np.ndarray
    stroke: np.ndarray | None = None

    @property
    def moment_arms(self) -> np.ndarray:
        """``G``, (m, nv) [m per rad, or m/m for prismatic joints]."""
        return self.G

    @property
    def margin(self) -> np.ndarray:
        """Distance of each piston from its nearer end cap, ``L/2 − |x|``, (m,) [m]; needs ``stroke``."""
        if self.stroke is None:
            raise ValueError("`margin` needs the strokes: use hydropin.cylinder_kinematics(robot, q).")
        return 0.5 * self.stroke - np.abs(self.x)


#: Former name of :class:`CylinderKinematics` (kept: it was importable).
Kin = CylinderKinematics


class PinocchioPoints:
    """Pin points and their Jacobians from Pinocchio (numbers), for
    :func:`hydropin.physics.cylinders.cylinder_geometry`.

    Runs ``pin.computeJointJacobians`` once at ``q`` (joint placements and Jacobians into ``data``).
    """

    def __init__(self, model, data, q: np.ndarray):
        self.model, self.data, self.nv = model, data, model.nv
        pin.computeJointJacobians(model, data, q)

    def _joint(self, joint: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World rotation (3, 3), origin (3,) and LOCAL_WORLD_ALIGNED Jacobian (6, nv) of a joint frame."""
        oMi = self.data.oMi[joint]
        # reshape: for nv = 1 the binding returns a (6,) vector instead of (6, 1)
        J = np.asarray(pin.getJointJacobian(self.model, self.data, joint,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)).reshape(6, self.nv)
        return oMi.rotation, oMi.translation, J

    def point(self, joint: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (3,) and linear point Jacobian (3, nv) of a point fixed in a joint frame."""
        nv = self.nv
        if joint == 0:
            return np.array(point, dtype=float), np.zeros((3, nv))
        R, origin, J = self._joint(joint)
        offset = R @ point
        # v_point = v_origin + ω × (R p) = v_origin − [R p]× ω; the skew-matrix product measured
        # fastest here (np.cross 2.4x slower, a stacked row expression 1.5x slower)
        o = offset.tolist()   # the same numbers as Python floats: the (3, 3) array builds faster from them
        skew = np.array([[0.0, -o[2], o[1]], [o[2], 0.0, -o[0]], [-o[1], o[0], 0.0]])
        return origin + offset, J[:3] - skew @ J[3:]

    #: Position and linear Jacobian of a point (the loads' and controllers' name for :meth:`point`).
    motion = point


class FrozenPoints(PinocchioPoints):
    """:class:`PinocchioPoints` at one configuration, kept for reuse: each joint's frame is read from
    Pinocchio once. The design variants of a model at its nominal posture share one (their
    kinematics then skip the Data allocation and ``computeJointJacobians``: 60 -> 38 µs on
    paper_2dof); its arrays must not be changed."""

    def __init__(self, model, q: np.ndarray):
        super().__init__(model, model.createData(), q)
        self._frames: dict[int, tuple] = {}

    def _joint(self, joint: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self._frames.get(joint)
        if hit is None:
            hit = self._frames[joint] = tuple(np.array(a) for a in super()._joint(joint))
            for a in hit:
                a.flags.writeable = False
        return hit


def cylinder_kinematics(robot, data, q: np.ndarray, v: np.ndarray | None = None, *,
                        params=None, points: PinocchioPoints | None = None) -> CylinderKinematics:
    """Lengths, displacements and Jacobians of all cylinders (low level: your data, unchecked q).

    The public, checked form is :func:`hydropin.cylinder_kinematics` ``(robot, q, v)``, which also
    fills ``stroke``. This one is for loops: it reuses ``data`` and does not validate ``q``.

    Parameters
    ----------
    robot : Robot
    data : pinocchio.Data
        Scratch data of ``robot.model`` (overwritten: joint placements and Jacobians at q).
    q : (nq,) array [rad or m]
    v : (nv,) array [rad/s or m/s], optional
    params : CylinderParams, optional
        Override ``robot.params`` (design variants on a shared model).
    points : PinocchioPoints, optional
        The joint frames at ``q`` already computed (a :class:`FrozenPoints`); ``data`` is then unused.

    Returns
    -------
    CylinderKinematics
        With ``stroke = None``.
    """
    model = robot.model
    p = robot.params if params is None else params
    m = p.mid_length.shape[0]
    points = PinocchioPoints(model, data, q) if points is None else points
    l, G, rb, rr = cylinder_geometry(NUMPY, points, p, m, model.nv)
    rb = np.array(rb).reshape(m, 3)
    rr = np.array(rr).reshape(m, 3)
    e = (rr - rb) / l[:, None] if m else np.zeros((0, 3))
    xdot = G @ v if v is not None else np.zeros(m)
    return CylinderKinematics(l, l - p.mid_length, G, xdot, e, rb, rr)


def cylinder_lengths(robot, data, q: np.ndarray, *, params=None, placements=None) -> np.ndarray:
    """Pin-to-pin lengths l(q), shape (m,) [m] (forward kinematics only; ``placements``: the joint
    placements ``oMi`` at ``q`` already computed, e.g. :meth:`Robot.nominal_placements`)."""
    p = robot.params if params is None else params
    if placements is None:
        pin.forwardKinematics(robot.model, data, q)
        placements = data.oMi

    def world(j: int, pt: np.ndarray) -> np.ndarray:
        return pt if j == 0 else placements[j].act(pt)

    return np.array([np.linalg.norm(world(int(p.rod_joint[i]), p.rod_point[i])
                                    - world(int(p.base_joint[i]), p.base_point[i]))
                     for i in range(p.mid_length.shape[0])])


def frame_id(robot, frame: str | None = None) -> int:
    """Pinocchio id of a frame by name (default: the end effector), with a clear error."""
    if frame is None:
        if robot.end_effector_id is None:
            raise ModelError(f"robot '{robot.name}' has no end_effector; set `end_effector` in its annotations.")
        return robot.end_effector_id
    if not robot.model.existFrame(frame):
        names = sorted({f.name for f in robot.model.frames})
        raise ModelError(f"robot '{robot.name}' has no frame '{frame}'; frames: {names}.")
    return robot.model.getFrameId(frame)


def point_jacobian_frame(robot, data, q: np.ndarray, frame: str | int | None = None, *,
                         kinematics_done: bool = False) -> np.ndarray:
    """Linear Jacobian (3, nv) of a frame origin (default: the end effector), LOCAL_WORLD_ALIGNED.

    ``kinematics_done=True`` reuses the joint Jacobians already in ``data`` for this q
    (after :func:`cylinder_kinematics`) instead of recomputing them.
    """
    fid = frame if isinstance(frame, (int, np.integer)) else frame_id(robot, frame)
    if kinematics_done:
        J = pin.getFrameJacobian(robot.model, data, int(fid), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    else:
        J = pin.computeFrameJacobian(robot.model, data, q, int(fid), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return np.asarray(J).reshape(6, robot.model.nv)[:3].copy()


def frame_position(robot, data, frame_id: int) -> np.ndarray:
    """World position (3,) of a frame after forward kinematics has run on ``data``."""
    pin.updateFramePlacement(robot.model, data, frame_id)
    return data.oMf[frame_id].translation.copy()
