"""Frames and joints by name: the one look-up every place that names a frame or a joint goes through.

A URDF link and a URDF joint may share a name (Unitree Z1's ``gripperStator`` is both a fixed joint
and the link it carries). Pinocchio then holds two frames of that name, a ``FIXED_JOINT`` (or
``JOINT``) frame and a ``BODY`` frame, and its ``getFrameId(name)`` raises "Several frames match the
filter". :func:`resolve_frame` picks one by kind -- the link's body frame first, which is what a user
naming an end effector, a contact or a payload point means -- or the kind asked for
(``kind="joint"`` or the prefix ``"joint:gripperStator"``). Callers resolve once, at the door, and keep
the frame id.

:func:`resolve_joint` refuses Pinocchio's ``"universe"`` (joint 0, the fixed world: it has no
coordinate, and its ``idx_q = -1`` would silently index the last joint's coordinate).
"""

from __future__ import annotations

import pinocchio as pin

from hydropin.errors import HydropinError, ModelError

__all__ = ["FRAME_KINDS", "KIND_ORDER", "frame_names", "resolve_frame", "resolve_joint", "joint_names"]

#: Frame kinds a user may ask for by name (``kind=`` or the ``"<kind>:<name>"`` prefix).
FRAME_KINDS = {
    "body": pin.FrameType.BODY,
    "link": pin.FrameType.BODY,
    "joint": pin.FrameType.JOINT,
    "fixed_joint": pin.FrameType.FIXED_JOINT,
    "op": pin.FrameType.OP_FRAME,
    "sensor": pin.FrameType.SENSOR,
}

#: Which frame a shared name means when no kind is asked for: the link (body frame) first, then an
#: operational frame, then the joint frames (a fixed joint's frame coincides with the link it carries;
#: a moving joint's frame is the joint's own).
KIND_ORDER = (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT, pin.FrameType.JOINT,
              pin.FrameType.SENSOR)

_KIND_NAME = {pin.FrameType.BODY: "body", pin.FrameType.JOINT: "joint", pin.FrameType.FIXED_JOINT: "fixed_joint",
              pin.FrameType.OP_FRAME: "op", pin.FrameType.SENSOR: "sensor"}


def frame_names(model) -> list[str]:
    """Sorted distinct frame names of a Pinocchio model (for messages)."""
    return sorted({f.name for f in model.frames})


def joint_names(model) -> list[str]:
    """Joint names of a Pinocchio model without ``"universe"`` (joint 0, the world)."""
    return list(model.names)[1:]


def _short_list(names: list[str], limit: int = 40) -> str:
    return ", ".join(names[:limit]) + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def resolve_frame(model, name, *, what: str, kind: str | None = None,
                  error: type[HydropinError] = ModelError) -> int:
    """The Pinocchio frame id of the frame called ``name``.

    Parameters
    ----------
    model : pinocchio.Model
    name : str
        A frame name; ``"<kind>:<name>"`` (kind one of :data:`FRAME_KINDS`) asks for that kind when
        the whole string is no frame name itself.
    what : str
        Who asks (``"robot 'z1': end_effector"``), named in the error.
    kind : str, optional
        ``"body"`` (or ``"link"``), ``"joint"``, ``"fixed_joint"``, ``"op"``, ``"sensor"``. Default: the
        first kind of :data:`KIND_ORDER` that has a frame of that name (the link's body frame first).
    error : HydropinError subclass
        Raised for an unknown name or kind (default :class:`ModelError`).

    Returns
    -------
    int
        The frame id.
    """
    if not isinstance(name, str) or not name:
        raise error(f"{what}: a frame is named by a non-empty string (a URDF link or joint name), got {name!r}.")
    if kind is None and ":" in name and not any(f.name == name for f in model.frames):
        prefix, rest = name.split(":", 1)
        if prefix in FRAME_KINDS:
            kind, name = prefix, rest
    if kind is not None and kind not in FRAME_KINDS:
        raise error(f"{what}: unknown frame kind {kind!r}; expected one of {sorted(FRAME_KINDS)}.")
    hits = [(i, f.type) for i, f in enumerate(model.frames) if f.name == name]
    if not hits:
        raise error(f"{what} has no frame '{name}'; frames: {frame_names(model)} (URDF links and joints). "
                    "Fix: name one of these.")
    if kind is not None:
        wanted = FRAME_KINDS[kind]
        chosen = [i for i, t in hits if t == wanted]
        if not chosen:
            have = sorted({_KIND_NAME.get(t, str(t)) for _, t in hits})
            raise error(f"{what}: frame '{name}' has no {kind} frame; it is a {' and a '.join(have)} frame. Fix: "
                        f"drop the kind or ask for {' or '.join(repr(h + ':' + name) for h in have)}.")
        return chosen[0]
    for t in KIND_ORDER:
        for i, ti in hits:
            if ti == t:
                return i
    return hits[0][0]


def resolve_joint(model, name, *, what: str, error: type[HydropinError] = ModelError) -> int:
    """The Pinocchio joint id of the joint called ``name``; ``"universe"`` (the world) is refused.

    Parameters
    ----------
    model : pinocchio.Model
    name : str
    what : str
        Who asks, named in the error.
    error : HydropinError subclass
        Raised for a non-string, ``"universe"`` or an unknown name (default :class:`ModelError`).
    """
    joints = joint_names(model)
    if not isinstance(name, str):
        raise error(f"{what}: a joint is named by a string, got {name!r} ({type(name).__name__}); joints: "
                    f"{_short_list(joints)}.")
    if name == model.names[0]:
        raise error(f"{what}: '{name}' is Pinocchio's name for the fixed world (joint 0), not a joint of the "
                    f"robot: it has no coordinate to drive. Fix: name one of the joints {_short_list(joints)}.")
    if not model.existJointName(name):
        raise error(f"{what}: no joint '{name}'; joints: {_short_list(joints)}. Fix: name one of these "
                    "(URDF <joint name>, fixed joints excluded).")
    return int(model.getJointId(name))
