"""Step 3 of the data flow: cylinder kinematics l(q), x(q), G(q) = ∂l/∂q and ẋ = G v (physics.md §1).

Attachment points are fixed in Pinocchio *joint* frames (resolved once by :mod:`hydropin.model.variants`),
so design changes never touch the Pinocchio model. Point Jacobians are LOCAL_WORLD_ALIGNED.

:func:`cylinder_kinematics` is the one query (``hp.cylinder_kinematics``); what depends on the nominal
posture alone (:func:`nominal_kinematics`, :func:`nominal_gravity`, :func:`nominal_placements`) is kept
per design or per model in :mod:`hydropin.cache`, and :func:`scratch_data` hands each thread its own
``pinocchio.Data``.
"""

from __future__ import annotations

import threading
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin

from hydropin.cache import MODEL_CACHE, memo, model_memo
from hydropin.errors import ModelError, StateError
from hydropin.physics.configuration import check_configuration
from hydropin.physics.cylinders import cylinder_geometry
from hydropin.physics.frames import resolve_frame
from hydropin.physics.xp import NUMPY

__all__ = ["CylinderKinematics", "Kin", "PinocchioPoints", "FrozenPoints", "cylinder_kinematics", "cylinder_lengths",
           "nominal_kinematics", "nominal_gravity", "nominal_placements", "nominal_points", "scratch_data",
           "checked_vector", "euclidean_norm", "frame_id", "point_jacobian_frame", "frame_position"]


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
        The strokes L (read-only: the design's own); None in a tuple built by hand.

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
            raise ValueError("`margin` needs the strokes (hydropin.cylinder_kinematics(robot, q) fills them).")
        return 0.5 * self.stroke - np.abs(self.x)


#: Another name of :class:`CylinderKinematics` (importable under it).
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
        # v_point = v_origin + ω × (R p) = v_origin − [R p]× ω, as a skew-matrix product (faster here
        # than np.cross); the (3, 3) array builds faster from the same numbers as Python floats
        o = offset.tolist()
        skew = np.array([[0.0, -o[2], o[1]], [o[2], 0.0, -o[0]], [-o[1], o[0], 0.0]])
        return origin + offset, J[:3] - skew @ J[3:]

    #: Position and linear Jacobian of a point (the loads' and controllers' name for :meth:`point`).
    motion = point


class FrozenPoints(PinocchioPoints):
    """:class:`PinocchioPoints` at one configuration, kept for reuse: each joint's frame is read from
    Pinocchio once. The design variants of a model at its nominal posture share one
    (:func:`nominal_points`; their kinematics then skip the Data allocation and
    ``computeJointJacobians``); its arrays are read-only."""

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


def checked_vector(value: Any, n: int, name: str, error: type = ModelError) -> np.ndarray:
    """``value`` as a float vector of shape ``(n,)``, finite; else ``error`` naming ``name``, the shape or the
    entries."""
    if _has_bool(value):   # True is 1.0 to numpy: a flag where a number belongs is a mistake, not a value
        raise error(f"`{name}` must be {'a number' if n == 1 else f'an array of {n} numbers'}, got a boolean "
                    f"{value!r:.80}.")
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"`{name}` must be an array of {n} numbers, got {value!r}.") from None
    if arr.shape != (n,):
        raise error(f"`{name}` must have shape ({n},), got shape {np.shape(value)}.")
    if not np.isfinite(arr).all():   # the array method: np.all's dispatch costs more than the test
        raise error(f"`{name}` must be finite, got {arr.tolist()}.")
    return arr


def _has_bool(value: Any) -> bool:
    """``value`` is a bool, a bool array or a (nested) list or tuple holding one."""
    if isinstance(value, (bool, np.bool_)):
        return True
    dtype = getattr(value, "dtype", None)
    if dtype is not None:
        return getattr(dtype, "kind", "") == "b"
    return isinstance(value, (list, tuple)) and any(_has_bool(v) for v in value)


def euclidean_norm(x: np.ndarray) -> np.floating:
    """``np.linalg.norm(x)`` of a float vector by the operations of its fast path (``ravel``, ``dot``,
    ``sqrt``; the same number), without its argument handling."""
    x = x.ravel(order="K")
    return np.sqrt(x.dot(x))


def scratch_data(robot) -> Any:
    """A ``pinocchio.Data`` of ``robot.model`` for this thread alone (kept per model and thread, reused by
    the next call in the same thread): overwritten by every call that takes it, so read what it holds
    before calling anything else that may take it. ``robot.create_data()`` gives one of your own."""
    model = robot.model
    return MODEL_CACHE.get(model, ("scratch_data", threading.get_ident()), model.createData)


def cylinder_kinematics(robot, q: Any = None, v: Any = None, *, data: Any = None, params=None,
                        points: PinocchioPoints | None = None, check: bool = True) -> CylinderKinematics:
    """Cylinder lengths, piston positions, moment arms and strokes of ``robot`` at ``q`` (``hp.cylinder_kinematics``).

    Parameters
    ----------
    robot : Robot
    q : (nq,) array [rad or m], optional
        Configuration; default ``robot.q_nominal``.
    v : (nv,) array [rad/s or m/s], optional
        Joint velocities; give them for the piston velocities ``xdot`` (else zeros).
    data : pinocchio.Data, optional
        Scratch data of ``robot.model`` (overwritten: joint placements and Jacobians at ``q``); default this
        thread's (:func:`scratch_data`).
    params : CylinderParams, optional
        Override ``robot.params`` (design variants on a shared model).
    points : PinocchioPoints, optional
        The joint frames at ``q`` already computed (a :class:`FrozenPoints`); ``data`` is then unused.
    check : bool
        Check ``q`` and ``v`` (shapes, finite, unit blocks of ``q``: :class:`~hydropin.errors.StateError`);
        ``False`` for a caller that checked them.

    Returns
    -------
    CylinderKinematics
        ``l``, ``x``, ``G`` (= ``moment_arms``), ``xdot``, ``e``, ``r_base``, ``r_rod`` and ``stroke``,
        ``margin``; shapes ``(m,)``, ``(m, nv)``, ``(m, 3)``, SI units (see its docstring).
    """
    model = robot.model
    if q is None:
        q = robot.q_nominal
    elif check:
        q = checked_vector(q, model.nq, "q", StateError)
    if check:
        v = None if v is None else checked_vector(v, model.nv, "v", StateError)
        check_configuration(model, q, where=f"robot '{robot.name}'")
    p = robot.params if params is None else params
    m = p.mid_length.shape[0]
    if points is None:
        points = PinocchioPoints(model, scratch_data(robot) if data is None else data, q)
    l, G, rb, rr = cylinder_geometry(NUMPY, points, p, m, model.nv)
    rb = np.array(rb).reshape(m, 3)
    rr = np.array(rr).reshape(m, 3)
    e = (rr - rb) / l[:, None] if m else np.zeros((0, 3))
    xdot = G @ v if v is not None else np.zeros(m)
    return CylinderKinematics(l, l - p.mid_length, G, xdot, e, rb, rr, p.stroke)


# ----------------------------------------------------------------------------- at the nominal posture
def nominal_points(robot) -> FrozenPoints:
    """The joint frames at ``q_nominal`` (:class:`FrozenPoints`), shared by the design variants of a model."""
    return model_memo(robot, ("points_nominal",), lambda: FrozenPoints(robot.model, robot.q_nominal))


def nominal_kinematics(robot) -> CylinderKinematics:
    """:func:`cylinder_kinematics` at ``q_nominal``, kept per design (read-only arrays): the rest state, the
    design tools' feasibility check, e1 and the joint-limit stiffness read the same one."""
    def make():
        kin = cylinder_kinematics(robot, robot.q_nominal, points=nominal_points(robot), check=False)
        for a in kin:
            if isinstance(a, np.ndarray):
                a.flags.writeable = False
        return kin
    return memo(robot, ("nominal_kinematics",), make)


def nominal_gravity(robot) -> np.ndarray:
    """The generalized gravity g(q_nominal) (nv,) [N·m or N], shared by the design variants (read-only)."""
    return model_memo(robot, ("gravity_nominal",), lambda: pin.computeGeneralizedGravity(
        robot.model, robot.model.createData(), robot.q_nominal).copy())


def nominal_placements(robot) -> tuple:
    """The joint placements ``oMi`` (``pinocchio.SE3``, world <- joint) at ``q_nominal``, one per joint (index
    0 = world), shared by the design variants of a model; not to be changed."""
    def make():
        data = robot.model.createData()
        pin.forwardKinematics(robot.model, data, robot.q_nominal)
        return tuple(pin.SE3(M) for M in data.oMi)
    return model_memo(robot, ("oMi_nominal",), make)


def cylinder_lengths(robot, data, q: np.ndarray, *, params=None, placements=None) -> np.ndarray:
    """Pin-to-pin lengths l(q), shape (m,) [m] (forward kinematics only, into ``data``, default this thread's
    :func:`scratch_data`; ``placements``: the joint placements ``oMi`` at ``q`` already computed, e.g.
    :func:`nominal_placements`)."""
    p = robot.params if params is None else params
    if placements is None:
        data = scratch_data(robot) if data is None else data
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
    return resolve_frame(robot.model, frame, what=f"robot '{robot.name}'")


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
