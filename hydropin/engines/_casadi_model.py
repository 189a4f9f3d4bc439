"""Symbolic rigid-body dynamics (casadi SX) built from a Pinocchio model's data.

Step of the data flow: *engines / compiled* — the symbolic counterpart of ``pin.aba`` and
``pin.forwardKinematics``. The pip ``pin`` wheel has no ``pinocchio.casadi``, so the articulated
body algorithm (Featherstone) is rebuilt here from ``model.parents``, ``model.jointPlacements``,
the joint types/axes and ``model.inertias``. Everything numeric about the rigid bodies becomes a
constant of the expression graph (it does not change in a sweep of cylinder designs); ``q``,
``v`` and ``tau`` stay symbolic.

Conventions follow Pinocchio: spatial motion ``(linear, angular)``, spatial force
``(force, torque)``, ``liMi`` maps joint-``i`` coordinates to parent-joint coordinates, quantities of
body ``i`` are expressed in joint frame ``i``.

Supported joints: revolute about x/y/z or an unaligned axis, prismatic along x/y/z or an unaligned
axis (all with ``nq == nv == 1``). Fixed joints are already folded by Pinocchio. Anything else
(free-flyer, spherical, planar, continuous ``RUB*`` joints with ``nq != nv``, helical, mimic,
composite) raises :class:`hydropin.errors.ModelError` naming the joint.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from hydropin.errors import ModelError

__all__ = ["JointInfo", "SymbolicRobot", "joint_table", "model_fingerprint"]

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class JointInfo:
    """One supported 1-DOF joint of a Pinocchio model.

    Attributes
    ----------
    kind : {"R", "P"}
        Revolute or prismatic.
    axis : (3,) tuple of float
        Unit axis in the joint frame.
    aligned : str or None
        ``"X"``, ``"Y"`` or ``"Z"`` when the axis is a coordinate axis (cheaper expressions).
    idx_q, idx_v : int
        Index of the joint's coordinate in ``q`` and ``v``.
    """

    kind: str
    axis: tuple
    aligned: str | None
    idx_q: int
    idx_v: int


def joint_table(model) -> list[JointInfo]:
    """Classify the joints ``1..njoints-1`` of a Pinocchio model.

    Parameters
    ----------
    model : pinocchio.Model

    Returns
    -------
    list of JointInfo
        One entry per non-universe joint, in Pinocchio's joint order.

    Raises
    ------
    ModelError
        For a joint type the symbolic ABA does not handle (message names the joint).
    """
    out = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        name = model.names[jid]
        short = jm.shortname()
        kind = aligned = None
        axis = None
        if short in ("JointModelRX", "JointModelRY", "JointModelRZ"):
            kind, aligned = "R", short[-1]
        elif short in ("JointModelPX", "JointModelPY", "JointModelPZ"):
            kind, aligned = "P", short[-1]
        elif short == "JointModelRevoluteUnaligned":
            kind = "R"
            axis = np.asarray(jm.extract().axis, dtype=float)
        elif short == "JointModelPrismaticUnaligned":
            kind = "P"
            axis = np.asarray(jm.extract().axis, dtype=float)
        if kind is None or jm.nq != 1 or jm.nv != 1:
            raise ModelError(
                f"joint '{name}' is a {short} (nq={jm.nq}, nv={jm.nv}); the compiled engine "
                "expected revolute (RX/RY/RZ/unaligned) or prismatic joints with nq == nv == 1 "
                "(free-flyer, spherical, planar and continuous/unbounded joints are not supported). "
                "Fix: use engine='reference', or give the joint limits in the URDF (a 'revolute' "
                "joint instead of 'continuous') and load the robot with a fixed base."
            )
        if aligned is not None:
            axis = np.array(_AXES[aligned])
        elif not float(np.linalg.norm(axis)) > 0.0:
            raise ModelError(f"joint '{name}': axis {axis} has zero length; expected a unit vector.")
        # The axis is used exactly as Pinocchio stores it (it does not renormalise a prismatic
        # axis either), so both agree even for a non-unit axis built by hand.
        out.append(JointInfo(kind, tuple(float(a) for a in axis), aligned, int(jm.idx_q), int(jm.idx_v)))
    return out


_fingerprints: dict[int, tuple] = {}


def _numeric_digest(model) -> bytes:
    """Cheap digest of the model's numbers (placements, inertias, gravity, sizes): ~5 µs for a 2-DOF
    arm against ~90 µs for the full fingerprint, so an in-place edit of a memoised model is seen."""
    h = hashlib.sha256(repr((model.njoints, model.nq, model.nv, model.nframes)).encode())
    for jid in range(1, model.njoints):
        h.update(model.jointPlacements[jid].homogeneous.tobytes())
        h.update(model.inertias[jid].toDynamicParameters().tobytes())
    h.update(np.asarray(model.gravity.vector).tobytes())
    return h.digest()


def model_fingerprint(model) -> str:
    """Hash of everything the symbolic dynamics bakes in as constants (memoised per model object).

    The full fingerprint is computed once per ``pinocchio.Model`` object and reused while the
    model's numbers are unchanged (checked by :func:`_numeric_digest` on every call), so
    per-simulation calls cost microseconds.
    """
    digest = _numeric_digest(model)
    hit = _fingerprints.get(id(model))
    if hit is not None and hit[0] is model and hit[1] == digest:
        return hit[2]
    fp = _full_fingerprint(model)
    if len(_fingerprints) > 256:  # keeps the models alive (ids stay unique); bound the memory
        _fingerprints.clear()
    _fingerprints[id(model)] = (model, digest, fp)
    return fp


def _full_fingerprint(model) -> str:
    """Hash of everything the symbolic dynamics bakes in as constants.

    Parameters
    ----------
    model : pinocchio.Model

    Returns
    -------
    str
        Hex SHA-256 of parents, joint types/axes/indices, joint placements, inertias and gravity
        (floats rounded to 15 significant digits so that pickling round-trips hash equal).
    """
    h = hashlib.sha256()
    table = joint_table(model)
    h.update(repr([(j.kind, j.axis, j.aligned, j.idx_q, j.idx_v) for j in table]).encode())
    h.update(repr(list(model.parents)).encode())

    def arr(a):
        h.update(",".join(f"{x:.15e}" for x in np.ravel(a)).encode())

    for jid in range(1, model.njoints):
        M = model.jointPlacements[jid]
        arr(M.rotation)
        arr(M.translation)
        arr(model.inertias[jid].matrix())
    arr(model.gravity.linear)
    arr(model.gravity.angular)
    return h.hexdigest()


def _skew(ca, p):
    return ca.vertcat(
        ca.horzcat(0, -p[2], p[1]),
        ca.horzcat(p[2], 0, -p[0]),
        ca.horzcat(-p[1], p[0], 0),
    )


class SymbolicRobot:
    """Featherstone ABA and forward kinematics of a Pinocchio model in casadi SX.

    Parameters
    ----------
    model : pinocchio.Model
        Fixed-base tree of supported joints (see module docstring).

    Attributes
    ----------
    nq, nv : int
        Configuration and velocity dimensions (equal for supported models).
    joints : list of JointInfo
        Classified joints ``1..njoints-1``.
    """

    def __init__(self, model):
        import casadi as ca

        self._ca = ca
        self.model = model
        self.joints = joint_table(model)
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        if self.nq != self.nv:  # pragma: no cover - joint_table already rejects such joints
            raise ModelError(f"model '{model.name}': nq={self.nq} != nv={self.nv}")
        self.parents = [int(p) for p in model.parents]
        self._placements = [
            (np.array(model.jointPlacements[j].rotation), np.array(model.jointPlacements[j].translation))
            for j in range(model.njoints)
        ]
        self._inertias = [np.array(model.inertias[j].matrix()) for j in range(model.njoints)]
        self._gravity = np.array(model.gravity.linear, dtype=float)

    # ----------------------------------------------------------------- joint motion
    def _joint_transform(self, j: JointInfo, qj):
        """(R, p) of the joint motion XJ(q): child coordinates -> joint-placement coordinates."""
        ca = self._ca
        if j.kind == "R":
            c, s = ca.cos(qj), ca.sin(qj)
            if j.aligned == "X":
                R = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
            elif j.aligned == "Y":
                R = ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
            elif j.aligned == "Z":
                R = ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))
            else:
                a = ca.DM(j.axis)
                R = c * ca.DM.eye(3) + s * _skew(ca, a) + (1 - c) * ca.mtimes(a, a.T)
            p = ca.SX.zeros(3, 1)
        else:
            R = ca.SX.eye(3)
            p = qj * ca.DM(j.axis)
        return R, p

    def _local_placements(self, q):
        """liMi for every joint: list of (R, p), index 0 = identity (universe)."""
        ca = self._ca
        out = [(ca.SX.eye(3), ca.SX.zeros(3, 1))]
        for jid, j in enumerate(self.joints, start=1):
            R0, p0 = self._placements[jid]
            RJ, pJ = self._joint_transform(j, q[j.idx_q])
            R = ca.mtimes(ca.DM(R0), RJ)
            p = ca.mtimes(ca.DM(R0), pJ) + ca.DM(p0)
            out.append((R, p))
        return out

    # ----------------------------------------------------------------- kinematics
    def forward_kinematics(self, q):
        """World placements oMi of all joint frames.

        Parameters
        ----------
        q : casadi SX (nq, 1)

        Returns
        -------
        list of (R (3,3) SX, p (3,1) SX)
            ``oMi`` for joints ``0..njoints-1`` (0 = universe, identity), such that a point ``r``
            fixed in joint frame ``i`` is at ``R @ r + p`` in the world.
        """
        ca = self._ca
        loc = self._local_placements(q)
        oM = [loc[0]]
        for jid in range(1, len(loc)):
            Rp, pp = oM[self.parents[jid]]
            Rl, pl = loc[jid]
            oM.append((ca.mtimes(Rp, Rl), ca.mtimes(Rp, pl) + pp))
        return oM

    @staticmethod
    def point_position(oM, joint: int, point):
        """World position ``R_j r + p_j`` of a point given in joint frame ``joint``."""
        R, p = oM[joint]
        import casadi as ca

        return ca.mtimes(R, point) + p

    # ----------------------------------------------------------------- energies
    def kinetic_energy(self, q, v):
        """T = ½ Σ νᵢᵀ Iᵢ νᵢ [J] (νᵢ body spatial velocities in joint frames), = pin.computeKineticEnergy."""
        ca = self._ca
        loc = self._local_placements(q)
        zero3 = ca.SX.zeros(3, 1)
        vel = [(zero3, zero3)] * (len(self.joints) + 1)
        T = 0
        for jid, j in enumerate(self.joints, start=1):
            R, p = loc[jid]
            lin_p, ang_p = vel[self.parents[jid]]
            ang = ca.mtimes(R.T, ang_p)
            lin = ca.mtimes(R.T, lin_p - ca.cross(p, ang_p))
            a = ca.DM(j.axis)
            if j.kind == "R":
                ang = ang + a * v[j.idx_v]
            else:
                lin = lin + a * v[j.idx_v]
            vel[jid] = (lin, ang)
            nu = ca.vertcat(lin, ang)
            T = T + 0.5 * ca.dot(nu, ca.mtimes(ca.DM(self._inertias[jid]), nu))
        return T

    def potential_energy(self, q):
        """U_g = −Σ mᵢ gᵀ cᵢ(q) [J] (cᵢ world centres of mass), = pin.computePotentialEnergy."""
        ca = self._ca
        oM = self.forward_kinematics(q)
        U = 0
        for jid in range(1, len(oM)):
            inertia = self.model.inertias[jid]
            c = self.point_position(oM, jid, ca.DM(np.array(inertia.lever)))
            U = U - float(inertia.mass) * ca.dot(ca.DM(self._gravity), c)
        return U

    # ----------------------------------------------------------------- dynamics
    def aba(self, q, v, tau):
        """Forward dynamics with gravity: ``a = M(q)^-1 (tau - c(q, v) - g(q))``.

        Parameters
        ----------
        q, v, tau : casadi SX (nq, 1), (nv, 1), (nv, 1)

        Returns
        -------
        casadi SX (nv, 1)
            Joint accelerations [rad/s² or m/s²], the same quantity as ``pin.aba``.
        """
        ca = self._ca
        n = len(self.joints)
        loc = self._local_placements(q)
        zero3 = ca.SX.zeros(3, 1)

        def act_inv_motion(M, lin, ang):
            R, p = M
            Rt = R.T
            return ca.mtimes(Rt, lin - ca.cross(p, ang)), ca.mtimes(Rt, ang)

        def act_force(M, f, n_):
            R, p = M
            f2 = ca.mtimes(R, f)
            return f2, ca.mtimes(R, n_) + ca.cross(p, f2)

        def sub(j: JointInfo, vec6):
            """S^T x: the joint's component of a spatial vector (linear-first layout)."""
            a = ca.DM(j.axis)
            if j.kind == "R":
                part = vec6[3:6]
            else:
                part = vec6[0:3]
            if j.aligned is not None:
                return part["XYZ".index(j.aligned)]
            return ca.dot(a, part)

        def col(j: JointInfo, mat6):
            """mat @ S: column of a 6x6 matrix along the joint's motion subspace."""
            if j.aligned is not None:
                k = "XYZ".index(j.aligned) + (3 if j.kind == "R" else 0)
                return mat6[:, k]
            a = ca.DM(j.axis)
            blk = mat6[:, 3:6] if j.kind == "R" else mat6[:, 0:3]
            return ca.mtimes(blk, a)

        def S_times(j: JointInfo, s):
            a = ca.DM(j.axis)
            if j.kind == "R":
                return zero3, a * s
            return a * s, zero3

        vel = [(zero3, zero3)] * (n + 1)
        cbias = [None] * (n + 1)
        IA = [None] * (n + 1)
        pA = [None] * (n + 1)
        for jid, j in enumerate(self.joints, start=1):
            vj_lin, vj_ang = S_times(j, v[j.idx_v])
            pl, pa = act_inv_motion(loc[jid], *vel[self.parents[jid]])
            lin, ang = pl + vj_lin, pa + vj_ang
            vel[jid] = (lin, ang)
            # c = v x vJ (motion cross product)
            cbias[jid] = ca.vertcat(ca.cross(ang, vj_lin) + ca.cross(lin, vj_ang), ca.cross(ang, vj_ang))
            I6 = ca.SX(ca.DM(self._inertias[jid]))
            IA[jid] = I6
            h = ca.mtimes(I6, ca.vertcat(lin, ang))
            hf, hn = h[0:3], h[3:6]
            # v x* (I v) (force cross product)
            pA[jid] = ca.vertcat(ca.cross(ang, hf), ca.cross(ang, hn) + ca.cross(lin, hf))

        U = [None] * (n + 1)
        Dinv = [None] * (n + 1)
        uu = [None] * (n + 1)
        for jid in range(n, 0, -1):
            j = self.joints[jid - 1]
            U[jid] = col(j, IA[jid])
            D = sub(j, U[jid])
            Dinv[jid] = 1.0 / D
            uu[jid] = tau[j.idx_v] - sub(j, pA[jid])
            par = self.parents[jid]
            if par > 0:
                Ia = IA[jid] - ca.mtimes(U[jid], U[jid].T) * Dinv[jid]
                pa = pA[jid] + ca.mtimes(Ia, cbias[jid]) + U[jid] * (uu[jid] * Dinv[jid])
                R, p = loc[jid]
                Rt = R.T
                # X = motion transform parent -> child: [[R^T, -R^T [p]x], [0, R^T]]
                X = ca.vertcat(
                    ca.horzcat(Rt, -ca.mtimes(Rt, _skew(ca, p))),
                    ca.horzcat(ca.SX.zeros(3, 3), Rt),
                )
                IA[par] = IA[par] + ca.mtimes([X.T, Ia, X])
                f2, n2 = act_force(loc[jid], pa[0:3], pa[3:6])
                pA[par] = pA[par] + ca.vertcat(f2, n2)

        acc = [None] * (n + 1)
        acc[0] = (ca.DM(-self._gravity), ca.DM.zeros(3, 1))
        qdd = [None] * self.nv
        for jid, j in enumerate(self.joints, start=1):
            al, aa = act_inv_motion(loc[jid], *acc[self.parents[jid]])
            a6 = ca.vertcat(al, aa) + cbias[jid]
            qddj = (uu[jid] - ca.dot(U[jid], a6)) * Dinv[jid]
            sl, sa = S_times(j, qddj)
            acc[jid] = (a6[0:3] + sl, a6[3:6] + sa)
            qdd[j.idx_v] = qddj
        return ca.vertcat(*qdd)
