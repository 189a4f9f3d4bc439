"""Robot adapter: a :class:`hydropin.Robot` -> :class:`RobotView`, everything the drawing needs.

The first step of every drawing (after :mod:`.replay_robot` picked the design to draw): the
Pinocchio model, the visual geometry (:mod:`.meshes`), each cylinder's pins and areas, the
fluid's pressure scale and the robot's fingerprint. Tests build a :class:`RobotView` directly.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from hydropin.results.plotting import contact_planes
from hydropin.results.trajectory import robot_fingerprint

from .errors import VizError
from .meshes import load_visual_model


@dataclass(frozen=True)
class CylinderView:
    """Geometry of one cylinder as the drawing needs it (SI units, joint frames)."""

    name: str
    base_joint: int
    base_point: np.ndarray  # (3,) [m] in the frame of joint ``base_joint``
    rod_joint: int
    rod_point: np.ndarray  # (3,) [m] in the frame of joint ``rod_joint``
    cap_area: float  # [m^2]
    head_area: float  # [m^2]
    stroke: float  # [m]
    mid_length: float  # [m] pin-to-pin length at mid-stroke


@dataclass
class RobotView:
    """Everything the drawing needs: Pinocchio model, visual geometry, cylinders, pressure scale."""

    name: str
    model: pin.Model
    visual_model: pin.GeometryModel | None
    cylinders: tuple = ()
    tank_pressure: float = 0.0  # [Pa]
    supply_pressure: float = 1.0  # [Pa]
    q_nominal: np.ndarray | None = None
    fingerprint: str | None = None  # hydropin.results.trajectory.robot_fingerprint of the robot, if known
    #: Planes of ground contacts, drawn as a floor: ((normal (3,), origin (3,) [m]), ...)
    planes: tuple = ()

    @property
    def m(self) -> int:
        """Number of cylinders."""
        return len(self.cylinders)


def _urdf_of(robot):
    """(path or None, xml text or None) of a hydropin Robot (``urdf_path`` / ``urdf_text``)."""
    p = getattr(robot, "urdf_path", None)
    if p is not None and Path(p).is_file():
        return Path(p), None
    s = getattr(robot, "urdf_text", None)
    if isinstance(s, str) and "<robot" in s:
        return None, s
    return None, None


def fingerprint_of(robot) -> str | None:
    """:func:`hydropin.results.trajectory.robot_fingerprint` of ``robot``, or None for duck-typed robots."""
    try:
        return robot_fingerprint(robot)
    except Exception:  # noqa: BLE001 - robots without the fields are matched by name only
        return None


def robot_view(robot, *, visual_model=None, package_dirs=None) -> RobotView:
    """Adapter: a :class:`hydropin.Robot` (or a :class:`RobotView`) -> :class:`RobotView`.

    Parameters
    ----------
    robot : hydropin.Robot or RobotView
    visual_model : pin.GeometryModel, optional
        Use this visual geometry instead of re-reading the robot's URDF.
    package_dirs : list of str, optional
        Extra folders to resolve ``package://`` mesh URIs.

    Returns
    -------
    RobotView
        ``robot`` itself when it is one already.

    Raises
    ------
    VizError
        ``robot`` has no Pinocchio model, or its meshes cannot be found or lie outside the
        allowed folders (:func:`hydropin.viz.meshes.load_visual_model`).
    """
    if isinstance(robot, RobotView):
        return robot
    model = getattr(robot, "model", None)
    if not isinstance(model, pin.Model):
        raise VizError(
            f"`robot` must be a hydropin.Robot (from hp.load_robot), got {type(robot).__name__}; "
            "fix: pass hp.load_robot(name_or_urdf)"
        )
    if visual_model is None:
        visual_model = getattr(robot, "visual_model", None)
    if visual_model is None:
        path, xml = _urdf_of(robot)
        dirs = list(package_dirs or ()) + list(getattr(robot, "package_dirs", ()) or ())
        if path is not None or xml is not None:
            visual_model = load_visual_model(model, path, xml, dirs)
    cyls = []
    for c in getattr(robot, "cylinders", ()):
        cyls.append(
            CylinderView(
                name=str(c.name),
                base_joint=int(c.base_joint),
                base_point=np.asarray(c.base_point_joint, dtype=float).reshape(3),
                rod_joint=int(c.rod_joint),
                rod_point=np.asarray(c.rod_point_joint, dtype=float).reshape(3),
                cap_area=float(c.cap_area),
                head_area=float(c.head_area),
                stroke=float(c.stroke),
                mid_length=float(c.mid_length),
            )
        )
    fluid = getattr(robot, "fluid", None)
    return RobotView(
        name=str(getattr(robot, "name", model.name)),
        model=model,
        visual_model=visual_model,
        cylinders=tuple(cyls),
        tank_pressure=float(getattr(fluid, "tank_pressure", 0.0)),
        supply_pressure=float(getattr(fluid, "supply_pressure", 1.0)),
        q_nominal=getattr(robot, "q_nominal", None),
        fingerprint=fingerprint_of(robot),
        planes=tuple((np.array(n, float), np.array(o, float)) for n, o in contact_planes(robot)),
    )


def with_planes(view: RobotView, planes) -> RobotView:
    """``view`` with the contact planes ``[[normal, origin], ...]`` of a run (its ``stats["contact_planes"]``)."""
    import dataclasses

    extra = []
    for item in planes or ():
        try:
            n, o = (np.asarray(v, dtype=float).reshape(3) for v in item)
        except (TypeError, ValueError):
            continue   # a malformed entry of a file: no floor rather than no replay
        if np.all(np.isfinite(n)) and np.all(np.isfinite(o)) and np.linalg.norm(n) > 0:
            extra.append((n / np.linalg.norm(n), o))
    known = [(tuple(n), tuple(o)) for n, o in view.planes]
    new = tuple(p for p in extra if (tuple(p[0]), tuple(p[1])) not in known)
    return dataclasses.replace(view, planes=view.planes + new) if new else view
