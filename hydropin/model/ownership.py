"""The Pinocchio models robots own, and the check that none was changed in place.

A Pinocchio model cannot be made read-only: ``robot.model.gravity.linear[:] = 0`` writes into it. What a
robot derives from its model (rest states, nominal kinematics, kernel keys) is cached beside it, the
compiled engine re-keys its binary on the model's numbers and a worker process gets a pickled copy, so an
in-place edit would give every entry point another answer. Each owned model's numbers are therefore
digested when a robot takes it, and every entry point that runs or ships a robot
(:func:`check_model`: a run's set-up, a batch's designs, pickling) refuses a model whose numbers moved,
naming what moved and the variant to build instead.
"""

from __future__ import annotations

import hashlib
import threading
import weakref
from typing import Any

import numpy as np

from hydropin.errors import ModelError

__all__ = ["own_model", "check_model", "model_digest"]

#: What each part of the digest covers, and the variant that changes it properly.
_PARTS = {
    "gravity": "robot.with_gravity(g)",
    "inertias": "robot.with_payload(...) or a URDF with other inertias",
    "joint placements": "a URDF with other joint origins",
    "frame placements": "a URDF with other frames",
    "joint limits": "robot.with_joint_limits(...) or a URDF with other limits",
    "joint damping, friction and armature": "robot.with_joint_damping(...) or a joint_friction element",
    "sizes": "another robot (hp.load_robot)",
}


def _parts(model: Any) -> dict[str, bytes]:
    def digest(*arrays) -> bytes:
        h = hashlib.sha256()
        for a in arrays:
            h.update(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes())
        return h.digest()

    nj = model.njoints
    return {
        "gravity": digest(model.gravity.vector),
        "inertias": digest(*(model.inertias[j].toDynamicParameters() for j in range(nj))),
        "joint placements": digest(*(model.jointPlacements[j].homogeneous for j in range(nj))),
        "frame placements": digest(*(f.placement.homogeneous for f in model.frames)),
        "joint limits": digest(model.lowerPositionLimit, model.upperPositionLimit, model.velocityLimit,
                               model.effortLimit),
        "joint damping, friction and armature": digest(model.damping, model.friction, model.armature,
                                                       model.rotorInertia, model.rotorGearRatio),
        "sizes": repr((nj, model.nq, model.nv, model.nframes, list(model.parents))).encode(),
    }


def model_digest(model: Any) -> dict[str, bytes]:
    """Per part of ``model`` (gravity, inertias, placements, limits, ...), a digest of its numbers."""
    return _parts(model)


class _OwnedModels:
    """The Pinocchio models robots own, by identity (a model's ``==`` compares whole models, so no set of
    them), each with the digest of its numbers when it was taken; an entry dies with its model (weak
    references), and a look-up checks it is that very object."""

    def __init__(self) -> None:
        self._models: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
        self._digests: dict[int, dict] = {}
        self._lock = threading.Lock()

    def __contains__(self, model: Any) -> bool:
        return self._models.get(id(model)) is model

    def add(self, model: Any) -> None:
        key, parts = id(model), _parts(model)
        with self._lock:
            self._models[key] = model
            self._digests[key] = parts
        weakref.finalize(model, self._forget, key)

    def _forget(self, key: int) -> None:
        with self._lock:
            if key not in self._models:
                self._digests.pop(key, None)

    def digest(self, model: Any) -> dict | None:
        with self._lock:
            return self._digests.get(id(model)) if self._models.get(id(model)) is model else None


_OWNED = _OwnedModels()


def own_model(model: Any, *, fresh: bool = False) -> Any:
    """A Pinocchio model a robot may keep: ``model`` itself if a robot owns it already or it is ``fresh``
    (built or copied by the caller, who hands it over), else a copy (so no one else can change it). Its
    numbers are digested now: :func:`check_model` compares them later."""
    if model not in _OWNED:
        if not fresh:
            model = model.copy()
        _OWNED.add(model)
    return model


def check_model(robot: Any, where: str = "") -> None:
    """Raise :class:`~hydropin.errors.ModelError` if ``robot``'s Pinocchio model was changed in place since
    the robot took it (``robot.model.gravity.linear[:] = 0``): a Robot is constant, and a changed model
    would give each engine, the batch and a worker process another answer.

    Parameters
    ----------
    robot : Robot
    where : str
        The entry point, for the message (e.g. ``"hp.simulate"``).
    """
    model = getattr(robot, "model", None)
    if model is None:
        return
    before = _OWNED.digest(model)
    if before is None:   # a model no robot took (a robot built around the checks): nothing to compare
        return
    now = _parts(model)
    moved = [part for part, d in now.items() if before.get(part) != d]
    if moved:
        fixes = "; ".join(f"{p}: {_PARTS[p]}" for p in moved)
        raise ModelError(
            f"{where + ': ' if where else ''}the Pinocchio model of robot '{getattr(robot, 'name', '?')}' was changed "
            f"in place ({', '.join(moved)}) after the robot took it; a Robot is constant and its model is not to "
            f"be edited. Fix: load the robot again and build a variant instead ({fixes})."
        )
