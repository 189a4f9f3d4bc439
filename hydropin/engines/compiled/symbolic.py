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

Supported joints:

* revolute about x/y/z or an unaligned axis, prismatic along x/y/z or an unaligned axis
  (``nq == nv == 1``);
* continuous (unbounded revolute) joints ``RUBX/RUBY/RUBZ`` and ``RevoluteUnboundedUnaligned``
  (``nq == 2``: the pair ``(cos θ, sin θ)``, ``nv == 1``); the transform uses the pair divided by its
  norm, so a slightly non-unit pair still gives a rotation;
* free-flyer joints (``nq == 7``: position, then the quaternion ``(x, y, z, w)``; ``nv == 6``: linear
  then angular velocity, both in the local body frame), anywhere in the tree (usually the root);
* spherical joints (``nq == 4``: quaternion ``(x, y, z, w)``; ``nv == 3``: local angular velocity).

Quaternions enter the rotation divided by their squared norm, so the rotation is that of the
normalised quaternion. With ``nq != nv`` the state's ``q`` does not move with ``v``:
:meth:`SymbolicRobot.configuration_rate` gives ``dq/dt`` (numeric twin:
:mod:`hydropin.physics.configuration`). Fixed joints are already folded by Pinocchio. Anything else
(planar, helical, universal, translation, spherical-ZYX, mimic, composite) raises
:class:`hydropin.errors.ModelError` naming the joint.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import partial

import numpy as np

from hydropin.cache import ObjectCache
from hydropin.errors import ModelError
from hydropin.physics.configuration import joint_axis, joint_kind

__all__ = ["JointInfo", "SymbolicRobot", "joint_table", "model_fingerprint"]


@dataclass(frozen=True)
class JointInfo:
    """One supported joint of a Pinocchio model.

    Attributes
    ----------
    kind : {"R", "P", "RUB", "FF", "S"}
        Revolute, prismatic, continuous (unbounded revolute, ``q = (cos θ, sin θ)``), free-flyer or
        spherical.
    axis : (3,) tuple of float
        Unit axis in the joint frame (``()`` for the free-flyer and spherical joints).
    aligned : str or None
        ``"X"``, ``"Y"`` or ``"Z"`` when the axis is a coordinate axis (cheaper expressions).
    idx_q, idx_v : int
        Index of the joint's first coordinate in ``q`` and ``v``.
    nq, nv : int
        Widths of the joint's blocks of ``q`` and ``v`` (1, 1 for "R"/"P"; 2, 1 for "RUB"; 7, 6 for
        "FF"; 4, 3 for "S").
    """

    kind: str
    axis: tuple
    aligned: str | None
    idx_q: int
    idx_v: int
    nq: int = 1
    nv: int = 1

    @property
    def revolute(self) -> bool:
        """True for a 1-DOF rotation about ``axis`` ("R" or "RUB": the same motion subspace)."""
        return self.kind in ("R", "RUB")


# Columns of the 6-vector (linear-first) that a multi-DOF joint's motion subspace S selects: S is
# that column selection of the 6x6 identity, so S^T x and M S are plain indexing.
_MULTI_COLS = {"FF": list(range(6)), "S": [3, 4, 5]}
#: This module's codes of the joint kinds of :data:`hydropin.physics.configuration.JOINT_KINDS`.
_CODES = {"revolute": "R", "prismatic": "P", "continuous": "RUB", "free": "FF", "spherical": "S"}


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
        info = joint_kind(jm)
        kind = _CODES.get(info.kind) if info is not None else None
        if kind is None or (jm.nq, jm.nv) != (info.nq, info.nv):
            extra = " (pin.aba refuses mimic joints too)" if short == "JointModelMimic" else ""
            raise ModelError(
                f"joint '{name}' is a {short} (nq={jm.nq}, nv={jm.nv}){extra}; the compiled engine "
                "handles revolute and prismatic joints (RX/RY/RZ/PX/PY/PZ/unaligned), continuous joints "
                "(RUBX/RUBY/RUBZ/RevoluteUnboundedUnaligned), free-flyer and spherical (quaternion) "
                "joints; planar, helical, universal, translation, spherical-ZYX, mimic and composite "
                "joints are not supported. Fix: use engine='reference', or replace the joint in the "
                "URDF (e.g. a mimic joint by an independent 'revolute' joint)."
            )
        aligned, axis = info.axis, joint_axis(jm)
        if kind in _MULTI_COLS:
            out.append(JointInfo(kind, (), None, int(jm.idx_q), int(jm.idx_v), int(jm.nq), int(jm.nv)))
            continue
        if aligned is None and not float(np.linalg.norm(axis)) > 0.0:
            raise ModelError(f"joint '{name}': axis {axis} has zero length; expected a unit vector.")
        # The axis is used exactly as Pinocchio stores it (it does not renormalise a prismatic
        # axis either), so both agree even for a non-unit axis built by hand.
        out.append(JointInfo(kind, tuple(float(a) for a in axis), aligned, int(jm.idx_q), int(jm.idx_v),
                             int(jm.nq), int(jm.nv)))
    return out


#: (numeric digest, fingerprint) per live Pinocchio model (the entry dies with its model).
_FINGERPRINTS = ObjectCache("engines.compiled.model_fingerprint", per_object=1)


def _numeric_digest(model) -> bytes:
    """Cheap digest of the model's numbers (placements, inertias, gravity, sizes), a small part of the
    full fingerprint's work, so an in-place edit of a memoised model is seen."""
    h = hashlib.sha256(repr((model.njoints, model.nq, model.nv, model.nframes)).encode())
    for jid in range(1, model.njoints):
        h.update(model.jointPlacements[jid].homogeneous.tobytes())
        h.update(model.inertias[jid].toDynamicParameters().tobytes())
    h.update(np.asarray(model.gravity.vector).tobytes())
    return h.digest()


def model_fingerprint(model) -> str:
    """Hash of everything the symbolic dynamics bakes in as constants (memoised per model object).

    The full fingerprint is computed once per ``pinocchio.Model`` object and reused while the
    model's numbers are unchanged (checked by :func:`_numeric_digest` on every call).
    """
    digest = _numeric_digest(model)
    hit = _FINGERPRINTS.peek(model, "fingerprint")
    if hit is not None and hit[0] == digest:
        return hit[1]
    fp = _full_fingerprint(model)
    _FINGERPRINTS.put(model, "fingerprint", (digest, fp))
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


def _quat_matrix(ca, quat):
    """Rotation (3,3) of the quaternion ``(x, y, z, w)`` after normalisation (Pinocchio's storage
    order). Dividing by the squared norm instead of normalising first needs no square root."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    k = 2.0 / (x * x + y * y + z * z + w * w)
    return ca.vertcat(
        ca.horzcat(1 - k * (y * y + z * z), k * (x * y - z * w), k * (x * z + y * w)),
        ca.horzcat(k * (x * y + z * w), 1 - k * (x * x + z * z), k * (y * z - x * w)),
        ca.horzcat(k * (x * z - y * w), k * (y * z + x * w), 1 - k * (x * x + y * y)),
    )


def _quat_rate(ca, quat, w):
    """½ quat ⊗ (ω, 0): the rate (4,1) of a quaternion ``(x, y, z, w)`` under local angular
    velocity ω [rad/s] (scaled with the quaternion's current norm, like ``pin.integrate``)."""
    u, qw = quat[0:3], quat[3]
    return 0.5 * ca.vertcat(qw * w + ca.cross(u, w), -ca.dot(u, w))


# ----------------------------------------------------------------- spatial algebra of the recursions
def _act_inv_motion(ca, M, lin, ang):
    """A motion (linear, angular) given in M's parent frame, expressed in M's own frame."""
    R, p = M
    Rt = R.T
    return ca.mtimes(Rt, lin - ca.cross(p, ang)), ca.mtimes(Rt, ang)


def _act_force(ca, M, f, n_):
    """A force (force, moment) given in M's own frame, expressed in its parent's."""
    R, p = M
    f2 = ca.mtimes(R, f)
    return f2, ca.mtimes(R, n_) + ca.cross(p, f2)


def _sub(ca, j: JointInfo, vec6):
    """S^T x: the joint's component of a spatial vector (linear-first layout)."""
    a = ca.DM(j.axis)
    if j.revolute:
        part = vec6[3:6]
    else:
        part = vec6[0:3]
    if j.aligned is not None:
        return part["XYZ".index(j.aligned)]
    return ca.dot(a, part)


def _col(ca, j: JointInfo, mat6):
    """mat @ S: column of a 6x6 matrix along the joint's motion subspace."""
    if j.aligned is not None:
        k = "XYZ".index(j.aligned) + (3 if j.revolute else 0)
        return mat6[:, k]
    a = ca.DM(j.axis)
    blk = mat6[:, 3:6] if j.revolute else mat6[:, 0:3]
    return ca.mtimes(blk, a)


def _S_times(ca, j: JointInfo, s):
    """S s: the joint's motion (linear, angular) for joint rates ``s``."""
    zero3 = ca.SX.zeros(3, 1)
    if j.kind in _MULTI_COLS:
        s6 = ca.vertcat(ca.SX.zeros(3, 1), s) if j.kind == "S" else s
        return s6[0:3], s6[3:6]
    a = ca.DM(j.axis)
    if j.revolute:
        return zero3, a * s
    return a * s, zero3


def _v_of(j: JointInfo, x):
    """The joint's block of a velocity-sized vector (a scalar for a 1-DOF joint)."""
    return x[j.idx_v] if j.nv == 1 else x[j.idx_v:j.idx_v + j.nv]


class SymbolicRobot:
    """Featherstone ABA and forward kinematics of a Pinocchio model in casadi SX.

    Parameters
    ----------
    model : pinocchio.Model
        Tree of supported joints (see module docstring), fixed-base or with a free-flyer root.

    Attributes
    ----------
    nq, nv : int
        Configuration and velocity dimensions (``nq > nv`` with continuous, free-flyer or spherical
        joints: see :meth:`configuration_rate`).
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
        self.parents = [int(p) for p in model.parents]
        self._placements = [
            (np.array(model.jointPlacements[j].rotation), np.array(model.jointPlacements[j].translation))
            for j in range(model.njoints)
        ]
        self._inertias = [np.array(model.inertias[j].matrix()) for j in range(model.njoints)]
        self._gravity = np.array(model.gravity.linear, dtype=float)

    # ----------------------------------------------------------------- joint motion
    def _joint_transform(self, j: JointInfo, q):
        """(R, p) of the joint motion XJ(q): child coordinates -> joint-placement coordinates."""
        ca = self._ca
        if j.kind in _MULTI_COLS:
            R = _quat_matrix(ca, q[j.idx_q + j.nq - 4:j.idx_q + j.nq])
            p = q[j.idx_q:j.idx_q + 3] if j.kind == "FF" else ca.SX.zeros(3, 1)
            return R, p
        qj = q[j.idx_q]
        if j.revolute:
            if j.kind == "RUB":
                # (cos θ, sin θ) divided by the pair's norm: a rotation even for a drifted pair
                q1 = q[j.idx_q + 1]
                r = ca.sqrt(qj * qj + q1 * q1)
                c, s = qj / r, q1 / r
            else:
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
            RJ, pJ = self._joint_transform(j, q)
            R = ca.mtimes(ca.DM(R0), RJ)
            p = ca.mtimes(ca.DM(R0), pJ) + ca.DM(p0)
            out.append((R, p))
        return out

    def _joint_velocity(self, j: JointInfo, v):
        """(linear, angular) joint velocity S v_j in the child frame; None for a zero part (so a
        1-DOF joint's expressions stay those of a single axis term)."""
        ca = self._ca
        if j.kind == "FF":
            return v[j.idx_v:j.idx_v + 3], v[j.idx_v + 3:j.idx_v + 6]
        if j.kind == "S":
            return None, v[j.idx_v:j.idx_v + 3]
        a = ca.DM(j.axis)
        if j.revolute:
            return None, a * v[j.idx_v]
        return a * v[j.idx_v], None

    def configuration_rate(self, q, v):
        """Time derivative of the configuration, ``dq/dt = f(q, v)``.

        Parameters
        ----------
        q : casadi SX (nq, 1)
        v : casadi SX (nv, 1)
            Joint velocities (Pinocchio's tangent convention: local frame for free-flyer and
            spherical joints).

        Returns
        -------
        casadi SX (nq, 1)
            ``v`` for 1-DOF joints [rad/s or m/s]; ``ω (−q1, q0)`` for a continuous joint's pair
            [1/s]; for a free-flyer ``R(quat) v_lin`` [m/s] then ``½ quat ⊗ (ω, 0)`` [1/s]; for a
            spherical joint ``½ quat ⊗ (ω, 0)``. To first order ``q + dt dq/dt`` is
            ``pin.integrate(model, q, v dt)``.
        """
        ca = self._ca
        out = [None] * self.nq
        for j in self.joints:
            iq, iv = j.idx_q, j.idx_v
            if j.kind in ("R", "P"):
                blk = [v[iv]]
            elif j.kind == "RUB":
                blk = [-q[iq + 1] * v[iv], q[iq] * v[iv]]
            else:
                quat = q[iq + j.nq - 4:iq + j.nq]
                w = v[iv + j.nv - 3:iv + j.nv]
                parts = [_quat_rate(ca, quat, w)]
                if j.kind == "FF":
                    parts.insert(0, ca.mtimes(_quat_matrix(ca, quat), v[iv:iv + 3]))
                rate = ca.vertcat(*parts)
                blk = [rate[k] for k in range(j.nq)]
            out[iq:iq + j.nq] = blk
        return ca.vertcat(*out)

    # ----------------------------------------------------------------- kinematics
    def forward_kinematics(self, q, loc=None):
        """World placements oMi of all joint frames.

        Parameters
        ----------
        q : casadi SX (nq, 1)
        loc : list of (R, p), optional
            The local placements of ``q`` already built (:meth:`local_placements`), shared with other
            expressions.

        Returns
        -------
        list of (R (3,3) SX, p (3,1) SX)
            ``oMi`` for joints ``0..njoints-1`` (0 = universe, identity), such that a point ``r``
            fixed in joint frame ``i`` is at ``R @ r + p`` in the world.
        """
        ca = self._ca
        loc = self._local_placements(q) if loc is None else loc
        oM = [loc[0]]
        for jid in range(1, len(loc)):
            Rp, pp = oM[self.parents[jid]]
            Rl, pl = loc[jid]
            oM.append((ca.mtimes(Rp, Rl), ca.mtimes(Rp, pl) + pp))
        return oM

    def local_placements(self, q):
        """liMi of every joint frame in its parent's: list of (R (3,3) SX, p (3,1) SX), index 0 the world."""
        return self._local_placements(q)

    def common_ancestor(self, a: int, b: int) -> int:
        """The deepest joint frame that both joint ``a`` and joint ``b`` move with or below (0: the world)."""
        up = set(self._chain(a))
        return next(j for j in self._chain(b) if j in up)

    def _chain(self, j: int) -> list[int]:
        out = [j]
        while j > 0:
            j = self.parents[j]
            out.append(j)
        return out

    def point_in(self, loc, frame: int, joint: int, point):
        """Position of a point fixed in joint frame ``joint``, in the frame of ``frame``, one of its
        ancestors: the placements from ``frame`` down to ``joint`` only (``loc`` from
        :meth:`local_placements`)."""
        ca = self._ca
        r = point
        while joint != frame:
            R, p = loc[joint]
            r = ca.mtimes(R, r) + p
            joint = self.parents[joint]
        return r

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
            vj_lin, vj_ang = self._joint_velocity(j, v)
            if vj_lin is not None:
                lin = lin + vj_lin
            if vj_ang is not None:
                ang = ang + vj_ang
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
            Joint accelerations [rad/s² or m/s²], the same quantity as ``pin.aba`` (for a free-flyer
            the local-frame ``(linear, angular)`` acceleration [m/s², rad/s²], Pinocchio's ``dv/dt``).
            Unit blocks of ``q`` enter normalised, so the result at a drifted ``q`` is ``pin.aba``
            at ``hydropin.physics.configuration.normalize_configuration(model, q)``.
        """
        ca = self._ca
        n = len(self.joints)
        loc = self._local_placements(q)
        zero3 = ca.SX.zeros(3, 1)

        act_inv_motion, act_force = partial(_act_inv_motion, ca), partial(_act_force, ca)
        sub, col, S_times = partial(_sub, ca), partial(_col, ca), partial(_S_times, ca)
        v_of = _v_of

        vel = [(zero3, zero3)] * (n + 1)
        cbias = [None] * (n + 1)
        IA = [None] * (n + 1)
        pA = [None] * (n + 1)
        for jid, j in enumerate(self.joints, start=1):
            vj_lin, vj_ang = S_times(j, v_of(j, v))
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
            if j.kind in _MULTI_COLS:
                # S selects columns: U = IA S (6 x k), D = S^T IA S (k x k, symmetric positive
                # definite), inverted once symbolically and reused in both passes
                cols = _MULTI_COLS[j.kind]
                U[jid] = IA[jid][:, cols]
                D = U[jid][cols, :]
                Dinv[jid] = ca.solve(D, ca.SX.eye(len(cols)))
                uu[jid] = tau[j.idx_v:j.idx_v + j.nv] - pA[jid][cols]
            else:
                U[jid] = col(j, IA[jid])
                D = sub(j, U[jid])
                Dinv[jid] = 1.0 / D
                uu[jid] = tau[j.idx_v] - sub(j, pA[jid])
            par = self.parents[jid]
            if par > 0:
                if j.kind in _MULTI_COLS:
                    UD = ca.mtimes(U[jid], Dinv[jid])
                    Ia = IA[jid] - ca.mtimes(UD, U[jid].T)
                    pa = pA[jid] + ca.mtimes(Ia, cbias[jid]) + ca.mtimes(UD, uu[jid])
                else:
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
            if j.kind in _MULTI_COLS:
                qddj = ca.mtimes(Dinv[jid], uu[jid] - ca.mtimes(U[jid].T, a6))
                qdd[j.idx_v:j.idx_v + j.nv] = [qddj[k] for k in range(j.nv)]
            else:
                qddj = (uu[jid] - ca.dot(U[jid], a6)) * Dinv[jid]
                qdd[j.idx_v] = qddj
            sl, sa = S_times(j, qddj)
            acc[jid] = (a6[0:3] + sl, a6[3:6] + sa)
        return ca.vertcat(*qdd)

    def rnea(self, q, v, a):
        """Inverse dynamics with gravity: ``tau = M(q) a + c(q, v) + g(q)``, the torques for which
        :meth:`aba` gives ``a`` (Featherstone's recursive Newton-Euler algorithm, the same spatial
        conventions as :meth:`aba`).

        Parameters
        ----------
        q, v, a : casadi SX (nq, 1), (nv, 1), (nv, 1)

        Returns
        -------
        casadi SX (nv, 1)
            Joint torques and forces [N m or N] (a free-flyer's block: the local-frame wrench, force first).
        """
        ca = self._ca
        n = len(self.joints)
        loc = self._local_placements(q)
        zero3 = ca.SX.zeros(3, 1)
        vel = [(zero3, zero3)] * (n + 1)
        acc = [None] * (n + 1)
        acc[0] = (ca.DM(-self._gravity), ca.DM.zeros(3, 1))
        f = [None] * (n + 1)
        for jid, j in enumerate(self.joints, start=1):
            vj_lin, vj_ang = _S_times(ca, j, _v_of(j, v))
            pl, pa = _act_inv_motion(ca, loc[jid], *vel[self.parents[jid]])
            lin, ang = pl + vj_lin, pa + vj_ang
            vel[jid] = (lin, ang)
            al, aa = _act_inv_motion(ca, loc[jid], *acc[self.parents[jid]])
            sl, sa = _S_times(ca, j, _v_of(j, a))
            al = al + ca.cross(ang, vj_lin) + ca.cross(lin, vj_ang) + sl
            aa = aa + ca.cross(ang, vj_ang) + sa
            acc[jid] = (al, aa)
            I6 = ca.DM(self._inertias[jid])
            h = ca.mtimes(I6, ca.vertcat(lin, ang))
            hf, hn = h[0:3], h[3:6]
            bias = ca.vertcat(ca.cross(ang, hf), ca.cross(ang, hn) + ca.cross(lin, hf))   # v x* (I v)
            f[jid] = ca.mtimes(I6, ca.vertcat(al, aa)) + bias
        tau = [None] * self.nv
        for jid in range(n, 0, -1):
            j = self.joints[jid - 1]
            if j.kind in _MULTI_COLS:
                tau[j.idx_v:j.idx_v + j.nv] = [f[jid][c] for c in _MULTI_COLS[j.kind]]
            else:
                tau[j.idx_v] = _sub(ca, j, f[jid])
            par = self.parents[jid]
            if par > 0:
                f2, n2 = _act_force(ca, loc[jid], f[jid][0:3], f[jid][3:6])
                f[par] = f[par] + ca.vertcat(f2, n2)
        return ca.vertcat(*tau)
