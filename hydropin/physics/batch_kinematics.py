"""Kinematics of *many* configurations at once: step 3 of the data flow, vectorised (numpy, no Python per sample).

:func:`hydropin.physics.kinematics.cylinder_kinematics` costs tens of µs per configuration in Pinocchio
calls; :class:`BatchKinematics` does the same forward kinematics and point Jacobians for a stack
``Q (N, nq)`` in vectorised numpy: the design objectives (hundreds of configurations per design)
and the validity checks after a run (:mod:`hydropin.results.validity`, every output sample) use it.
Revolute and prismatic joints (axis-aligned or unaligned), continuous joints (``(cos θ, sin θ)``),
free-flyer and spherical joints (quaternion ``x, y, z, w``, local-frame velocities) are supported —
the joints hydropin allows. Tested against :func:`~hydropin.physics.kinematics.cylinder_kinematics`
(``tests/test_design.py``).
It lives in the core (not in :mod:`hydropin.design`, which re-exports it) so that ``simulate``
can use it without importing the design tools.
"""

from __future__ import annotations

import numpy as np

from hydropin.cache import ObjectCache
from hydropin.errors import DesignError
from hydropin.physics.configuration import joint_axis, joint_kind

__all__ = ["BatchKinematics", "batch_kinematics"]

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
#: This module's codes of the joint kinds of :data:`hydropin.physics.configuration.JOINT_KINDS`.
_CODES = {"revolute": "R", "prismatic": "P", "continuous": "C", "free": "FF", "spherical": "S"}


def _joint_axis(joint) -> tuple[str, np.ndarray]:
    """Kind and local axis of a joint: ``R``/``P`` (1-DOF), ``C`` (continuous, revolute about the axis),
    ``FF`` (free-flyer) and ``S`` (spherical; no single axis: ``None``)."""
    info = joint_kind(joint)
    kind = _CODES.get(info.kind) if info is not None else None
    if kind is None:
        raise DesignError(f"batched kinematics supports revolute, prismatic, continuous, free-flyer and spherical "
                          f"joints, got {joint.shortname()}.")
    return kind, joint_axis(joint)


def _dofs(kind: str, axis, iv: int) -> list[tuple[str, int, np.ndarray]]:
    """The velocity entries of a joint as (``R`` revolute or ``P`` prismatic, v index, axis in the
    joint's own frame): Pinocchio's free-flyer and spherical velocities are local, so their linear
    and angular parts move along / about the joint frame's own x, y, z."""
    if kind in ("R", "C"):
        return [("R", iv, axis)]
    if kind == "P":
        return [("P", iv, axis)]
    unit = [_AXES[c] for c in "XYZ"]
    if kind == "FF":
        return [("P", iv + c, unit[c]) for c in range(3)] + [("R", iv + 3 + c, unit[c]) for c in range(3)]
    return [("R", iv + c, unit[c]) for c in range(3)]


def _quat_rotations(quat: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) of quaternions (N, 4) ``(x, y, z, w)`` (normalised here)."""
    x, y, z, w = (quat / np.linalg.norm(quat, axis=1, keepdims=True)).T
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=1).reshape(-1, 3, 3)


def _times(R: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``R @ B`` for a stack R (N, 3, 3) and one constant B (3, 3) or (3,), as a single BLAS product."""
    n = R.shape[0]
    out = np.reshape(R, (3 * n, 3)) @ B
    return out.reshape((n, 3, 3) if B.ndim == 2 else (n, 3))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (N, 3) stacks (np.cross's axis handling cost more than the
    product itself at N ~ 100-1000)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


class BatchKinematics:
    """Vectorised forward kinematics and point Jacobians of one robot topology.

    Parameters
    ----------
    robot : Robot
        Only the Pinocchio model's topology and the cylinders' joints are used; attachment
        points come from ``params`` at call time (design variants share one instance).
    """

    def __init__(self, robot):
        model = robot.model
        self.nq, self.nv, self.njoints = model.nq, model.nv, model.njoints
        self.parents = [int(p) for p in model.parents]
        self.kinds, self.axes, self.iq, self.iv, self.dofs = [None], [None], [-1], [-1], [[]]
        self.place_R = [np.eye(3)]
        self.place_p = [np.zeros(3)]
        for j in range(1, model.njoints):
            kind, axis = _joint_axis(model.joints[j])
            self.kinds.append(kind)
            self.axes.append(axis)
            self.iq.append(int(model.idx_qs[j]))
            self.iv.append(int(model.idx_vs[j]))
            self.dofs.append(_dofs(kind, axis, int(model.idx_vs[j])))
            M = model.jointPlacements[j]
            self.place_R.append(np.array(M.rotation))
            self.place_p.append(np.array(M.translation))
        self.support = []
        for j in range(model.njoints):
            s, k = [], j
            while k > 0:
                s.append(k)
                k = self.parents[k]
            self.support.append(s)
        self.ee = None
        if robot.end_effector_id is not None:
            frame = model.frames[robot.end_effector_id]
            self.ee = (int(frame.parentJoint), np.array(frame.placement.translation))

    def placements(self, Q: np.ndarray) -> tuple[list, list]:
        """World rotations (N, 3, 3) and origins (N, 3) of every joint frame (index 0 = world)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        n = Q.shape[0]
        R = [np.broadcast_to(np.eye(3), (n, 3, 3))]
        p = [np.zeros((n, 3))]
        # Products with a constant 3x3 matrix or 3-vector go through one (3N, 3) BLAS product
        # (_times): numpy's stacked matmul loops over the N small matrices.
        for j in range(1, self.njoints):
            par = self.parents[j]
            iq, kind = self.iq[j], self.kinds[j]
            q = Q[:, iq]
            a = self.axes[j]
            if par == 0:   # a joint on the world: its parent placement is constant, no stacked products
                Rp, pj = self.place_R[j], np.broadcast_to(self.place_p[j], (n, 3))
            else:
                Rp, pj = _times(R[par], self.place_R[j]), p[par] + _times(R[par], self.place_p[j])
            if kind in ("FF", "S"):
                off = 3 if kind == "FF" else 0
                Rq = _quat_rotations(Q[:, iq + off:iq + off + 4])
                Rpn = np.broadcast_to(Rp, (n, 3, 3))
                R.append(np.einsum("nij,njk->nik", Rpn, Rq))
                # the free-flyer's position is expressed in its parent frame (Pinocchio's M = (R(quat), xyz))
                p.append(pj + np.einsum("nij,nj->ni", Rpn, Q[:, iq:iq + 3]) if kind == "FF" else pj)
            elif kind in ("R", "C"):
                # continuous: (cos θ, sin θ) stored, normalised here as Pinocchio does
                if kind == "C":
                    c, sn = Q[:, iq], Q[:, iq + 1]
                    r = np.sqrt(c * c + sn * sn)
                    c, sn = c / r, sn / r
                else:
                    c, sn = np.cos(q), np.sin(q)
                # Rp @ (I + sin q K + (1 - cos q) K²) (Rodrigues), without an (N, 3, 3) @ (N, 3, 3) product.
                K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
                if par == 0:   # constant Rp, RpK, RpK²: the rotations are one (N, 3) @ (3, 9) product
                    W = np.stack([np.ones(n), sn, 1.0 - c], axis=1)
                    R.append((W @ np.stack([Rp, Rp @ K, Rp @ K @ K]).reshape(3, 9)).reshape(n, 3, 3))
                else:
                    RK = _times(Rp, K)
                    R.append(Rp + sn[:, None, None] * RK + (1.0 - c)[:, None, None] * _times(RK, K))
                p.append(pj)
            else:
                R.append(np.broadcast_to(Rp, (n, 3, 3)))
                p.append(pj + (Rp @ a if par == 0 else _times(Rp, a)) * q[:, None])
        return R, p

    def point(self, R: list, p: list, joint: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (N, 3) and linear Jacobian (N, 3, nv) of a point fixed in a joint frame."""
        n = p[0].shape[0]
        J = np.zeros((n, 3, self.nv))
        if joint == 0:
            return np.broadcast_to(np.asarray(point, float), (n, 3)).copy(), J
        r = p[joint] + _times(R[joint], np.asarray(point, dtype=float))
        for k in self.support[joint]:
            for kind, iv, axis in self.dofs[k]:
                w = _times(R[k], axis)
                J[:, :, iv] = _cross(w, r - p[k]) if kind == "R" else w
        return r, J

    def cylinders(self, Q: np.ndarray, params, *, frames: tuple[list, list] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Lengths l (N, m) [m] and moment arms G = ∂l/∂q (N, m, nv) [m/rad or m/m] (∂l/∂v along
        ``pin.integrate`` for joints with nq != nv).

        Only the joints that move one pin and not the other enter a row of G: a joint moving both
        pins moves the cylinder rigidly, so its entry is exactly 0 here (Pinocchio's is ~1e-17).
        That also skips their point Jacobians (about half the cross products on paper_2dof).
        ``frames`` reuses ``placements(Q)`` (e.g. slices of one call for several designs).
        """
        R, org = self.placements(Q) if frames is None else frames
        n, m = org[0].shape[0], params.mid_length.shape[0]
        L, G = np.empty((n, m)), np.zeros((n, m, self.nv))
        for i in range(m):
            jb, jr = int(params.base_joint[i]), int(params.rod_joint[i])
            rb, rr, d, L[:, i] = self.pins(R, org, params, i)
            e = d / L[:, i:i + 1]
            sb, sr = set(self.support[jb]), set(self.support[jr])
            for k, r, sign in [(k, rr, 1.0) for k in sr - sb] + [(k, rb, -1.0) for k in sb - sr]:
                for kind, iv, axis in self.dofs[k]:
                    w = _times(R[k], axis)
                    # ∂l/∂v_k = ±e · (w × (r − p_k)) for a revolute dof, ±e · w for a prismatic one.
                    rate = _cross(w, r - org[k]) if kind == "R" else w
                    G[:, i, iv] = sign * np.einsum("nk,nk->n", e, rate)
        return L, G

    def pins(self, R: list, org: list, params, i: int) -> tuple[np.ndarray, ...]:
        """Cylinder ``i``'s base and rod pins (N, 3) [m] in the world at the placements ``R, org``
        (:meth:`placements`), the vector between them ``d`` (N, 3) and its length (N,) [m]."""
        rb = self._position(R, org, int(params.base_joint[i]), params.base_point[i])
        rr = self._position(R, org, int(params.rod_joint[i]), params.rod_point[i])
        d = rr - rb
        return rb, rr, d, np.sqrt(np.einsum("nk,nk->n", d, d))

    @staticmethod
    def _position(R: list, org: list, joint: int, point: np.ndarray) -> np.ndarray:
        """World position (N, 3) of a point fixed in a joint frame (0 = world)."""
        point = np.asarray(point, dtype=float)
        return org[joint] + _times(R[joint], point) if joint else np.broadcast_to(point, org[0].shape)

    def end_effector(self, Q: np.ndarray, R=None, p=None) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (N, 3) and linear Jacobian (N, 3, nv)."""
        if self.ee is None:
            raise DesignError("the robot has no end effector (set `end_effector` in its annotations).")
        if R is None:
            R, p = self.placements(Q)
        return self.point(R, p, *self.ee)


#: The batched kinematics of each Pinocchio model (entries die with their model).
_KINEMATICS = ObjectCache("batch_kinematics", per_object=1, max_objects=16)


def batch_kinematics(robot) -> BatchKinematics:
    """The :class:`BatchKinematics` of ``robot``'s Pinocchio model, built once per model.

    Building one reads the model through Pinocchio's bindings, a good part of a short check; design
    variants share their model, so it is kept per model (:mod:`hydropin.cache`). For
    :meth:`BatchKinematics.cylinders` (the pins come with the parameters passed); its end effector is
    that of the first robot of the model seen.
    """
    return _KINEMATICS.get(robot.model, "batch_kinematics", lambda: BatchKinematics(robot))
