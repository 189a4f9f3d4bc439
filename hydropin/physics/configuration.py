"""Joint types, and configuration vectors with unit-norm blocks: rates, renormalisation and the blocks.

:data:`JOINT_KINDS` is the one table of the joint types hydropin handles (Pinocchio's shortname ->
kind, nq, nv, aligned axis); every module that asks what a joint is reads it (:func:`joint_kind`,
:func:`joint_axis`). The numeric twin of
:meth:`hydropin.engines.compiled.symbolic.SymbolicRobot.configuration_rate` follows: with continuous
joints (``q = (cos θ, sin θ)``), free-flyer joints (position, quaternion ``(x, y, z, w)``) and
spherical joints (quaternion) the configuration ``q`` (``nq``) is longer than the velocity ``v``
(``nv``), so ``dq/dt`` is not ``v`` and an integrated ``q`` slowly leaves the unit circle / sphere.
Conventions are Pinocchio's: ``v`` of a free-flyer is ``(linear, angular)``, both in the local body
frame; to first order ``q + dt configuration_rate(model, q, v)`` is ``pin.integrate(model, q, v dt)``.

Joints handled: revolute and prismatic (RX/RY/RZ/PX/PY/PZ/unaligned), continuous
(RUBX/RUBY/RUBZ/RevoluteUnboundedUnaligned), free-flyer, spherical, and mimic joints (``nq == nv
== 0`` in Pinocchio 4: nothing to do here; the model checks refuse them). Others raise
:class:`hydropin.errors.ModelError` naming the joint.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hydropin.cache import ObjectCache
from hydropin.errors import ModelError, StateError

__all__ = ["JOINT_KINDS", "JointKind", "UNIT_TOLERANCE", "check_configuration", "configuration_rate",
           "held_velocity_rows", "is_floating_base", "joint_axis", "joint_kind", "joint_kind_name",
           "normalize_configuration", "unit_groups"]


class JointKind(NamedTuple):
    """What a Pinocchio joint type is to hydropin.

    Attributes
    ----------
    kind : str
        ``"revolute"``, ``"prismatic"``, ``"continuous"`` (a revolute joint without limits, ``q = (cos θ,
        sin θ)``), ``"free"`` (free-flyer: position and quaternion), ``"spherical"`` (quaternion) or
        ``"mimic"``.
    nq, nv : int
        Its configuration and velocity widths (a mimic joint's are Pinocchio 4's: 0).
    axis : str or None
        ``"X"``, ``"Y"`` or ``"Z"`` for an axis-aligned revolute, prismatic or continuous joint; None
        for an unaligned one (its own axis: :func:`joint_axis`) and for joints without one axis.
    """

    kind: str
    nq: int
    nv: int
    axis: str | None = None


#: Pinocchio's joint shortname -> :class:`JointKind`, for every joint type hydropin handles.
JOINT_KINDS: dict[str, JointKind] = {
    **{f"JointModelR{a}": JointKind("revolute", 1, 1, a) for a in "XYZ"},
    "JointModelRevoluteUnaligned": JointKind("revolute", 1, 1),
    **{f"JointModelP{a}": JointKind("prismatic", 1, 1, a) for a in "XYZ"},
    "JointModelPrismaticUnaligned": JointKind("prismatic", 1, 1),
    **{f"JointModelRUB{a}": JointKind("continuous", 2, 1, a) for a in "XYZ"},
    "JointModelRevoluteUnboundedUnaligned": JointKind("continuous", 2, 1),
    "JointModelFreeFlyer": JointKind("free", 7, 6),
    "JointModelSpherical": JointKind("spherical", 4, 3),
    "JointModelMimic": JointKind("mimic", 0, 0),
}

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def joint_kind(joint) -> JointKind | None:
    """The :class:`JointKind` of a Pinocchio joint model (``model.joints[j]``), None for a type outside
    :data:`JOINT_KINDS`."""
    return JOINT_KINDS.get(joint.shortname())


def joint_kind_name(shortname: str) -> str:
    """The kind of a joint type by its shortname (``"revolute"``, ``"continuous"`` …), else the
    shortname without ``JointModel`` (``"Planar"``): for messages."""
    got = JOINT_KINDS.get(shortname)
    return got.kind if got is not None else shortname.replace("JointModel", "")


def joint_axis(joint) -> np.ndarray | None:
    """The axis (3,) in the joint's frame of a revolute, prismatic or continuous joint (as Pinocchio stores
    it, not renormalised), None for free-flyer, spherical and mimic joints.

    Raises
    ------
    ModelError
        For a joint type outside :data:`JOINT_KINDS`.
    """
    info = joint_kind(joint)
    if info is None:
        raise ModelError(f"joint type {joint.shortname()} is not one hydropin handles; supported are revolute, "
                         "prismatic, continuous, free-flyer and spherical joints.")
    if info.axis is not None:
        return np.array(_AXES[info.axis])
    if info.kind in ("revolute", "prismatic"):
        return np.asarray(joint.extract().axis, dtype=float).copy()
    if info.kind == "continuous":
        # The binding does not expose a RevoluteUnboundedUnaligned's axis: the angular part of its
        # motion subspace S at the neutral configuration.
        data = joint.createData()
        joint.calc(data, np.array([1.0, 0.0]))
        return np.asarray(data.S, dtype=float).ravel()[3:6].copy()
    return None


#: (joint name, kind, idx_q, idx_v) per joint with coordinates, per Pinocchio model.
_TABLES = ObjectCache("configuration_joints", per_object=4)


def _table(model) -> list[tuple[str, str, int, int]]:
    """(joint name, kind, idx_q, idx_v) per joint with coordinates, cached per model object."""
    return _TABLES.get(model, (int(model.njoints), int(model.nq), int(model.nv)), lambda: _make_table(model))


def _make_table(model) -> list[tuple[str, str, int, int]]:
    table = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        info = joint_kind(jm)
        if info is None:
            raise ModelError(
                f"joint '{model.names[jid]}' is a {jm.shortname()} (nq={jm.nq}, nv={jm.nv}); configuration rates "
                "are defined for revolute, prismatic, continuous (RUB*), free-flyer, spherical and mimic "
                "joints. Fix: use pin.integrate for other joint types."
            )
        if info.kind != "mimic":
            table.append((model.names[jid], info.kind, int(jm.idx_q), int(jm.idx_v)))
    return table


def _vector(model, x, n: int, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise StateError(f"model '{model.name}': {what} has shape {arr.shape}; expected ({n},).")
    return arr


def _quat_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) of the normalised quaternion ``(x, y, z, w)``."""
    x, y, z, w = quat
    k = 2.0 / float(quat @ quat)
    return np.array([
        [1 - k * (y * y + z * z), k * (x * y - z * w), k * (x * z + y * w)],
        [k * (x * y + z * w), 1 - k * (x * x + z * z), k * (y * z - x * w)],
        [k * (x * z - y * w), k * (y * z + x * w), 1 - k * (x * x + y * y)],
    ])


def _quat_rate(quat: np.ndarray, w: np.ndarray) -> np.ndarray:
    """½ quat ⊗ (ω, 0) for ``quat = (x, y, z, w)`` and local angular velocity ω [rad/s]."""
    u, qw = quat[:3], quat[3]
    return 0.5 * np.concatenate([qw * w + np.cross(u, w), [-float(u @ w)]])


def configuration_rate(model, q, v) -> np.ndarray:
    """Time derivative of the configuration, ``dq/dt = f(q, v)``.

    Parameters
    ----------
    model : pinocchio.Model
    q : (nq,) array_like
        Configuration (Pinocchio layout).
    v : (nv,) array_like
        Velocity [rad/s, m/s] (Pinocchio's tangent: local frame for free-flyer and spherical joints).

    Returns
    -------
    (nq,) ndarray
        ``v`` for 1-DOF joints; ``ω (−q1, q0)`` for a continuous joint's pair [1/s]; for a free-flyer
        ``R(quat) v_lin`` [m/s] then ``½ quat ⊗ (ω, 0)`` [1/s]; for a spherical joint
        ``½ quat ⊗ (ω, 0)``. Rates of a unit block scale with its current norm (as ``pin.integrate``).

    Raises
    ------
    ModelError
        For a joint type outside the handled set (message names the joint).
    StateError
        When ``q`` or ``v`` has the wrong shape.
    """
    table = _table(model)
    q = _vector(model, q, model.nq, "q")
    v = _vector(model, v, model.nv, "v")
    out = np.empty(model.nq)
    for _, kind, iq, iv in table:
        if kind in ("revolute", "prismatic"):
            out[iq] = v[iv]
        elif kind == "continuous":
            out[iq] = -q[iq + 1] * v[iv]
            out[iq + 1] = q[iq] * v[iv]
        elif kind == "free":
            quat = q[iq + 3:iq + 7]
            out[iq:iq + 3] = _quat_matrix(quat) @ v[iv:iv + 3]
            out[iq + 3:iq + 7] = _quat_rate(quat, v[iv + 3:iv + 6])
        else:  # spherical
            out[iq:iq + 4] = _quat_rate(q[iq:iq + 4], v[iv:iv + 3])
    return out


def unit_groups(model) -> list[tuple[int, int]]:
    """The blocks of ``q`` that must keep unit norm.

    Parameters
    ----------
    model : pinocchio.Model

    Returns
    -------
    list of (start, length)
        ``(idx_q, 2)`` per continuous joint, ``(idx_q + 3, 4)`` per free-flyer quaternion and
        ``(idx_q, 4)`` per spherical joint, in joint order (empty for a 1-DOF-only model).

    Raises
    ------
    ModelError
        For a joint type outside the handled set (message names the joint).
    """
    groups = []
    for _, kind, iq, _ in _table(model):
        if kind == "continuous":
            groups.append((iq, 2))
        elif kind == "free":
            groups.append((iq + 3, 4))
        elif kind == "spherical":
            groups.append((iq, 4))
    return groups


def normalize_configuration(model, q) -> np.ndarray:
    """Project ``q`` back onto the configuration manifold.

    Parameters
    ----------
    model : pinocchio.Model
    q : (nq,) array_like

    Returns
    -------
    (nq,) ndarray
        A copy of ``q`` with every block of :func:`unit_groups` divided by its norm (other
        coordinates unchanged).

    Raises
    ------
    StateError
        When ``q`` has the wrong shape, or a unit block is zero or not finite (no direction to keep).
    """
    out = _vector(model, q, model.nq, "q").copy()
    names = {iq: name for name, _, iq, _ in _table(model)}
    for start, length in unit_groups(model):
        blk = out[start:start + length]
        r = float(np.linalg.norm(blk))
        if not (np.isfinite(r) and r > 0.0):
            joint = names.get(start, names.get(start - 3))
            raise StateError(f"joint '{joint}': q[{start}:{start + length}] = {blk} has norm {r}; expected a "
                             "non-zero finite (cos, sin) pair or quaternion.")
        out[start:start + length] = blk / r
    return out


#: How far [-] a unit block of a configuration may be from norm 1 in :func:`check_configuration`
#: (rounding of saved or hand-typed values; an integrator's drift over a run stays far below it).
UNIT_TOLERANCE = 1e-6


def check_configuration(model, q: np.ndarray, *, tol: float = UNIT_TOLERANCE, where: str = "") -> None:
    """Raise :class:`StateError` unless every unit block of ``q`` has norm 1 within ``tol``.

    Parameters
    ----------
    model : pinocchio.Model
    q : (nq,) ndarray
        A configuration of the right shape (checked by the caller).
    tol : float
        Allowed ``|‖block‖ − 1|`` [-].
    where : str
        Prefix of the message (e.g. ``"robot 'hyq_floating'"``).

    Raises
    ------
    StateError
        Naming the joint, the block, its norm and the fix (:func:`normalize_configuration`, or
        ``(cos θ, sin θ)`` for a continuous joint).
    """
    groups = unit_groups(model)
    if not groups:
        return
    names = {iq: name for name, _, iq, _ in _table(model)}
    for start, length in groups:
        blk = q[start:start + length]
        r = float(np.sqrt(blk @ blk))
        if abs(r - 1.0) > tol:
            joint = names.get(start, names.get(start - 3))
            what = "(cos θ, sin θ) pair" if length == 2 else "quaternion (x, y, z, w)"
            raise StateError(
                f"{where + ': ' if where else ''}joint '{joint}': q[{start}:{start + length}] = "
                f"{np.round(blk, 9).tolist()} is its {what} and must have norm 1, got {r:.9g} "
                f"(tolerance {tol:g}). Fix: pass hydropin.physics.configuration.normalize_configuration(model, q), or "
                "build q with pinocchio.neutral / pinocchio.integrate."
            )


def is_floating_base(model) -> bool:
    """True when the model's first joint is a free-flyer on the world (``load_robot(...,
    floating_base=True)``, sidecar ``floating_base = true``)."""
    return model.njoints > 1 and model.parents[1] == 0 and getattr(joint_kind(model.joints[1]), "kind", "") == "free"


def held_velocity_rows(model) -> slice:
    """The velocity entries a gravity balance of the cylinders acts on, as a slice of ``v`` (nv).

    A floating base's six entries (its weight and the wrench about it) are carried by whatever holds
    the base (ground contacts, a fixture), never by the cylinders, which act between the robot's own
    bodies: they are left out (``slice(6, None)``). Every entry otherwise (``slice(None)``).
    """
    return slice(6, None) if is_floating_base(model) else slice(None)
