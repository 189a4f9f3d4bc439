"""Cylinder and end-effector kinematics for *many* configurations at once (numpy, no Python per sample).

The design objectives evaluate kinematics on hundreds of configurations per design (e2's
quadrature nodes, e3's output samples). :func:`hydropin.kinematics.cylinder_kinematics` costs
tens of µs per configuration in Pinocchio calls; :class:`BatchKinematics` does the same forward
kinematics and point Jacobians for a stack ``Q (N, nq)`` in vectorised numpy. Revolute and
prismatic joints (axis-aligned or unaligned) are supported — the joints hydropin allows. Tested
against :func:`~hydropin.kinematics.cylinder_kinematics` (``tests/test_design.py``).

Also :func:`endpoint_forces`: ``F_e = pinv(J_eᵀ) Gᵀ f`` for a raw state series of any
representation, the quantity behind e3, without building a full Trajectory.
"""

from __future__ import annotations

import numpy as np

from hydropin import hydraulics
from hydropin.errors import DesignError
from hydropin.representations import get_representation
from hydropin.xp import NUMPY

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


def _joint_axis(joint) -> tuple[str, np.ndarray]:
    name = joint.shortname()
    for kind, prefix in (("R", "JointModelR"), ("P", "JointModelP")):
        if name in (prefix + "X", prefix + "Y", prefix + "Z"):
            return kind, _AXES[name[-1]]
    if name == "JointModelRevoluteUnaligned":
        return "R", np.asarray(joint.extract().axis, dtype=float).copy()
    if name == "JointModelPrismaticUnaligned":
        return "P", np.asarray(joint.extract().axis, dtype=float).copy()
    raise DesignError(f"batched kinematics supports revolute and prismatic joints only, got {name}.")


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
        self.kinds, self.axes, self.iq, self.iv = [None], [None], [-1], [-1]
        self.place_R = [np.eye(3)]
        self.place_p = [np.zeros(3)]
        for j in range(1, model.njoints):
            kind, axis = _joint_axis(model.joints[j])
            self.kinds.append(kind)
            self.axes.append(axis)
            self.iq.append(int(model.idx_qs[j]))
            self.iv.append(int(model.idx_vs[j]))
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
        for j in range(1, self.njoints):
            par = self.parents[j]
            Rp = R[par] @ self.place_R[j]
            pj = p[par] + R[par] @ self.place_p[j]
            q = Q[:, self.iq[j]]
            a = self.axes[j]
            if self.kinds[j] == "R":
                K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
                rot = np.eye(3) + np.sin(q)[:, None, None] * K + (1.0 - np.cos(q))[:, None, None] * (K @ K)
                R.append(Rp @ rot)
                p.append(pj)
            else:
                R.append(Rp)
                p.append(pj + (Rp @ a) * q[:, None])
        return R, p

    def point(self, R: list, p: list, joint: int, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World position (N, 3) and linear Jacobian (N, 3, nv) of a point fixed in a joint frame."""
        n = p[0].shape[0]
        J = np.zeros((n, 3, self.nv))
        if joint == 0:
            return np.broadcast_to(np.asarray(point, float), (n, 3)).copy(), J
        r = p[joint] + R[joint] @ np.asarray(point, dtype=float)
        for k in self.support[joint]:
            w = R[k] @ self.axes[k]
            J[:, :, self.iv[k]] = np.cross(w, r - p[k]) if self.kinds[k] == "R" else w
        return r, J

    def cylinders(self, Q: np.ndarray, params) -> tuple[np.ndarray, np.ndarray]:
        """Lengths l (N, m) [m] and moment arms G = ∂l/∂q (N, m, nv)."""
        R, p = self.placements(Q)
        m = params.mid_length.shape[0]
        n = p[0].shape[0]
        L = np.empty((n, m))
        G = np.empty((n, m, self.nv))
        for i in range(m):
            rb, Jb = self.point(R, p, int(params.base_joint[i]), params.base_point[i])
            rr, Jr = self.point(R, p, int(params.rod_joint[i]), params.rod_point[i])
            d = rr - rb
            L[:, i] = np.sqrt(np.einsum("nk,nk->n", d, d))
            e = d / L[:, i:i + 1]
            G[:, i] = np.einsum("nk,nkv->nv", e, Jr - Jb)
        return L, G

    def end_effector(self, Q: np.ndarray, R=None, p=None) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (N, 3) and linear Jacobian (N, 3, nv)."""
        if self.ee is None:
            raise DesignError("the robot has no end effector (set `end_effector` in its annotations).")
        if R is None:
            R, p = self.placements(Q)
        return self.point(R, p, *self.ee)


def endpoint_forces(robot, states: np.ndarray, representation: str = "pressure", *, kin: BatchKinematics | None = None,
                    casimir_reference: str = "mid") -> np.ndarray:
    """World endpoint force ``pinv(J_eᵀ) Gᵀ f`` [N] for raw states, shape (N, 3).

    Parameters
    ----------
    robot : Robot
    states : (N, nx) array
        ``[q, v, h1, h2]`` of ``representation``.
    """
    X = np.atleast_2d(np.asarray(states, dtype=float))
    nq, nv, m = robot.nq, robot.nv, robot.m
    kin = kin or BatchKinematics(robot)
    Q, V = X[:, :nq], X[:, nq:nq + nv]
    h1, h2 = X[:, nq + nv:nq + nv + m], X[:, nq + nv + m:]
    params = robot.params
    R, p = kin.placements(Q)
    L = np.empty((X.shape[0], m))
    G = np.empty((X.shape[0], m, nv))
    for i in range(m):
        rb, Jb = kin.point(R, p, int(params.base_joint[i]), params.base_point[i])
        rr, Jr = kin.point(R, p, int(params.rod_joint[i]), params.rod_point[i])
        d = rr - rb
        L[:, i] = np.sqrt(np.einsum("nk,nk->n", d, d))
        G[:, i] = np.einsum("nk,nkv->nv", d / L[:, i:i + 1], Jr - Jb)
    x = L - params.mid_length
    xdot = np.einsum("nmv,nv->nm", G, V)
    # The single-source hydraulics, on (N, m) arrays (they broadcast against the (m,) parameters).
    vc, vh = hydraulics.volumes(NUMPY, params, x)
    rep = get_representation(representation, robot, reference=casimir_reference)
    pc, ph = rep.pressures(NUMPY, vc, vh, h1, h2)
    f = rep.force(NUMPY, x, xdot, vc, vh, pc, ph, h1, h2)
    tau = np.einsum("nmv,nm->nv", G, f)
    _, Je = kin.end_effector(Q, R, p)
    # pinv(J_eᵀ) τ, the same least-squares / min-norm solution as the Trajectory's lstsq (also for
    # planar arms with nv = 3, where J_e has a zero row and J_eᵀ is rank deficient)
    JeT = np.swapaxes(Je, 1, 2)
    tol = np.finfo(float).eps * max(JeT.shape[1:])
    return np.einsum("nkv,nv->nk", np.linalg.pinv(JeT, rtol=tol), tau)
