"""Configuration vectors with unit-norm blocks: rates, renormalisation and the blocks themselves.

Step of the data flow: *state* — the numeric twin of
:meth:`hydropin.engines.compiled.symbolic.SymbolicRobot.configuration_rate`. With continuous joints
(``q = (cos θ, sin θ)``), free-flyer joints (position, quaternion ``(x, y, z, w)``) and spherical
joints (quaternion) the configuration ``q`` (``nq``) is longer than the velocity ``v`` (``nv``), so
``dq/dt`` is not ``v`` and an integrated ``q`` slowly leaves the unit circle / sphere. Conventions
are Pinocchio's: ``v`` of a free-flyer is ``(linear, angular)``, both in the local body frame; to
first order ``q + dt configuration_rate(model, q, v)`` is ``pin.integrate(model, q, v dt)``.

Joints handled (the compiled engine's set): revolute and prismatic (RX/RY/RZ/PX/PY/PZ/unaligned),
continuous (RUBX/RUBY/RUBZ/RevoluteUnboundedUnaligned), free-flyer, spherical, and mimic joints
(``nq == nv == 0`` in Pinocchio 4: nothing to do). Others raise :class:`hydropin.errors.ModelError`
naming the joint.
"""

from __future__ import annotations

import numpy as np

from hydropin.errors import ModelError, StateError

__all__ = ["UNIT_TOLERANCE", "check_configuration", "configuration_rate", "held_velocity_rows", "is_floating_base",
           "normalize_configuration", "unit_groups"]

_ONE_DOF = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelPX", "JointModelPY", "JointModelPZ",
            "JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"}
_KINDS = {"JointModelRUBX": "RUB", "JointModelRUBY": "RUB", "JointModelRUBZ": "RUB",
          "JointModelRevoluteUnboundedUnaligned": "RUB", "JointModelFreeFlyer": "FF",
          "JointModelSpherical": "S", "JointModelMimic": "mimic", **{s: "1" for s in _ONE_DOF}}

# id(model) -> (model, (njoints, nq, nv), table); the model is kept so the id stays unique
_tables: dict[int, tuple] = {}


def _table(model) -> list[tuple[str, str, int, int]]:
    """(joint name, kind, idx_q, idx_v) per joint with coordinates, cached per model object."""
    key = (int(model.njoints), int(model.nq), int(model.nv))
    hit = _tables.get(id(model))
    if hit is not None and hit[0] is model and hit[1] == key:
        return hit[2]
    table = []
    for jid in range(1, model.njoints):
        jm = model.joints[jid]
        short = jm.shortname()
        kind = _KINDS.get(short)
        if kind is None:
            raise ModelError(
                f"joint '{model.names[jid]}' is a {short} (nq={jm.nq}, nv={jm.nv}); configuration rates "
                "are defined for revolute, prismatic, continuous (RUB*), free-flyer, spherical and mimic "
                "joints. Fix: use pin.integrate for other joint types."
            )
        if kind != "mimic":
            table.append((model.names[jid], kind, int(jm.idx_q), int(jm.idx_v)))
    if len(_tables) > 256:  # bound the memory (the cached models are kept alive)
        _tables.clear()
    _tables[id(model)] = (model, key, table)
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
        if kind == "1":
            out[iq] = v[iv]
        elif kind == "RUB":
            out[iq] = -q[iq + 1] * v[iv]
            out[iq + 1] = q[iq] * v[iv]
        elif kind == "FF":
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
        if kind == "RUB":
            groups.append((iq, 2))
        elif kind == "FF":
            groups.append((iq + 3, 4))
        elif kind == "S":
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
    return model.njoints > 1 and model.parents[1] == 0 and model.joints[1].shortname() == "JointModelFreeFlyer"


def held_velocity_rows(model) -> slice:
    """The velocity entries a gravity balance of the cylinders acts on, as a slice of ``v`` (nv).

    A floating base's six entries (its weight and the wrench about it) are carried by whatever holds
    the base (ground contacts, a fixture), never by the cylinders, which act between the robot's own
    bodies: they are left out (``slice(6, None)``). Every entry otherwise (``slice(None)``).
    """
    return slice(6, None) if is_floating_base(model) else slice(None)
