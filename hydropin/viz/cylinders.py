"""Cylinders of the drawing: pins, extension and pressures per frame -> barrel, piston, rod, force arrow.

A step of drawing one robot (:func:`hydropin.viz.compose.draw_robot`), after :mod:`.poses`. Each
cylinder is drawn in a frame whose local ``y`` axis runs from the base pin to the rod pin: base eye
and end cap (dark grey), the **cap chamber** (between end cap and piston), the piston (dark ring),
the **head chamber** (between piston and gland), the gland (dark ring), the rod (silver) and the
rod eye. The piston sits at ``d0 + k (x + L/2)`` from the base pin, so the drawing follows the
extension ``x(t)``; both chambers are coloured by their pressure with
:func:`hydropin.viz.colormap.rgb_from_pressure` (tank -> supply, *plasma*). The barrel length is
the stroke ``L`` (``k = 1``) unless the pins are too close for it, then it is shortened
(``k < 1``) so that the drawing stays inside the pin-to-pin distance. Optional **force arrows** at
the rod eye along the axis have a length proportional to the cylinder force (pushing = pointing
away from the base).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pinocchio.visualize.meshcat_visualizer import Cone

from .adapter import CylinderView, RobotView
from .animation import Track
from .colormap import rgb_from_pressure
from .errors import VizError
from .poses import Poses, axis_frames, quat_xyzw
from .sampling import Frames
from .scene_paths import node_path, path_segment
from .shapes import ARROW, DARK, GREY, SILVER, cylinder_geometry, material, rgb_int, sphere_geometry


@dataclass
class CylinderLayout:
    """Where the parts of one cylinder sit along its axis, per frame (F frames, lengths in [m])."""

    base_pin: np.ndarray  # (F, 3) base pin positions
    rod_pin: np.ndarray  # (F, 3) rod pin positions
    rotation: np.ndarray  # (F, 3, 3) frame whose local y axis runs from the base pin to the rod pin
    length: np.ndarray  # (F,) pin-to-pin distance
    barrel_radius: float
    rod_radius: float
    end_cap: float  # length of the end cap (from the base pin to the cap chamber)
    barrel: float  # drawn barrel length Lv = k L
    piston: np.ndarray  # (F,) piston position from the base pin
    piston_thickness: float  # drawn, not physical


def cylinder_layout(c: CylinderView, base_pin, rod_pin, x, span: float) -> CylinderLayout:
    """Layout of cylinder ``c`` with pins ``base_pin``, ``rod_pin`` (F, 3) [m] at extensions ``x`` (F,) [m].

    ``x`` None uses the pin distance minus the mid-stroke length. ``span`` [m], the size of the
    robot, sets the smallest drawn barrel radius.
    """
    axis = rod_pin - base_pin
    length = np.linalg.norm(axis, axis=1)
    if np.any(length < 1e-9):
        raise VizError(f"cylinder '{c.name}': base and rod pins coincide in some frame; cannot draw its axis")
    u = axis / length[:, None]
    L = c.stroke
    r_b = max(math.sqrt(c.cap_area / math.pi), 0.004 * span)
    r_r = max(min(math.sqrt(max(c.cap_area - c.head_area, 0.0) / math.pi), 0.8 * r_b), 0.4 * r_b)
    l_min = float(min(length.min(), c.mid_length - L / 2))
    d0 = min(0.12 * c.mid_length, max(2.0 * r_b, 0.03 * c.mid_length))
    gap = 0.04 * c.mid_length + 2.0 * r_b
    Lv = min(L, max(l_min - d0 - gap, 0.3 * l_min))
    k = Lv / L
    x = x if x is not None else length - c.mid_length
    x = np.clip(x, -L / 2, L / 2)
    return CylinderLayout(
        base_pin=base_pin, rod_pin=rod_pin, rotation=axis_frames(u), length=length, barrel_radius=r_b,
        rod_radius=r_r, end_cap=d0, barrel=Lv, piston=d0 + k * (x + L / 2),
        piston_thickness=max(0.06 * Lv, 0.3 * r_b),
    )


def _segment(node, path: str, name: str, a, b, F: int, animate: bool) -> list[Track]:
    """Stretch the unit-height part ``name`` from ``a`` to ``b`` along y [m]; its tracks if animated."""
    a = np.broadcast_to(np.asarray(a, dtype=float), (F,))
    b = np.broadcast_to(np.asarray(b, dtype=float), (F,))
    ln = np.maximum(b - a, 1e-6)
    pos = np.zeros((F, 3))
    pos[:, 1] = 0.5 * (a + b)
    sc = np.ones((F, 3))
    sc[:, 1] = ln
    M = np.diag([1.0, ln[0], 1.0, 1.0])
    M[1, 3] = pos[0, 1]
    node[name].set_transform(M)
    if animate and F > 1:
        return [Track(f"{path}/{name}", "position", "vector3", pos),
                Track(f"{path}/{name}", "scale", "vector3", sc)]
    return []


def _at(node, path: str, name: str, s, F: int, animate: bool) -> list[Track]:
    """Put part ``name`` at ``s`` along y [m]; its track if animated."""
    s = np.broadcast_to(np.asarray(s, dtype=float), (F,))
    M = np.eye(4)
    M[1, 3] = s[0]
    node[name].set_transform(M)
    if animate and F > 1:
        pos = np.zeros((F, 3))
        pos[:, 1] = s
        return [Track(f"{path}/{name}", "position", "vector3", pos)]
    return []


def _draw_force_arrow(node, path: str, lay: CylinderLayout, sy: np.ndarray) -> list[Track]:
    """Arrow at the rod eye along y with signed length ``sy`` (F,) [m]; its tracks if animated."""
    F = sy.shape[0]
    arrow = node["force"]
    r_r = lay.rod_radius
    arrow["shaft"].set_object(cylinder_geometry(0.45 * r_r), material(ARROW))
    Ms = np.diag([1.0, 0.75, 1.0, 1.0])
    Ms[1, 3] = 0.375
    arrow["shaft"].set_transform(Ms)
    arrow["head"].set_object(Cone(1.0, 1.3 * r_r), material(ARROW))
    Mh = np.diag([1.0, 0.25, 1.0, 1.0])
    Mh[1, 3] = 0.875
    arrow["head"].set_transform(Mh)
    sy = np.where(np.abs(sy) < 1e-6, 1e-6, sy)
    pos = np.zeros((F, 3))
    pos[:, 1] = lay.length
    sc = np.ones((F, 3))
    sc[:, 1] = sy
    # static pose with a positive scale: a negative one would be decomposed by three.js
    # into a 180-degree turn that the scale track would then flip a second time
    M = np.diag([1.0, abs(sy[0]), 1.0, 1.0])
    M[1, 3] = lay.length[0]
    arrow.set_transform(M)
    if F > 1:
        return [Track(f"{path}/force", "position", "vector3", pos), Track(f"{path}/force", "scale", "vector3", sc)]
    return []


def draw_cylinder(node, path: str, lay: CylinderLayout, rgb: dict, force_length=None) -> list[Track]:
    """Draw one cylinder into ``node`` (scene path ``path`` relative to the robot's node).

    Parameters
    ----------
    lay : CylinderLayout
    rgb : dict ``"cap"``/``"head"`` -> (F, 3) array in 0..1, or None
        Chamber colours per frame; None draws the chamber grey.
    force_length : (F,) array [m], optional
        Signed force-arrow length per frame; None draws no arrow.

    Returns
    -------
    list of Track
        The cylinder's animation tracks (none for a single frame), paths relative to the robot's node.
    """
    F = lay.length.shape[0]
    r_b, r_r, d0, Lv = lay.barrel_radius, lay.rod_radius, lay.end_cap, lay.barrel
    s_p, t_p = lay.piston, lay.piston_thickness
    s_e = d0 + Lv  # gland (head end of the barrel)
    c0 = {n: (rgb_int(v[0]) if v is not None else GREY) for n, v in rgb.items()}
    parts = {
        "base_eye": (sphere_geometry(1.15 * r_b), material(DARK)),
        "end_cap": (cylinder_geometry(1.04 * r_b), material(DARK)),
        "cap": (cylinder_geometry(r_b), material(c0["cap"])),
        "piston": (cylinder_geometry(1.1 * r_b, t_p), material(DARK)),
        "head": (cylinder_geometry(r_b), material(c0["head"])),
        "gland": (cylinder_geometry(1.12 * r_b, max(0.05 * Lv, 0.25 * r_b)), material(DARK)),
        "rod": (cylinder_geometry(r_r), material(SILVER)),
        "rod_eye": (sphere_geometry(1.0 * r_b), material(DARK)),
    }
    for name, (geom, mat) in parts.items():
        node[name].set_object(geom, mat)
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, :3] = lay.rotation
    T[:, :3, 3] = lay.base_pin
    node.set_transform(T[0])
    tracks: list[Track] = []
    if F > 1:
        tracks.append(Track(path, "position", "vector3", lay.base_pin))
        tracks.append(Track(path, "quaternion", "quaternion", quat_xyzw(lay.rotation)))
    tracks += _at(node, path, "base_eye", 0.0, F, False)
    tracks += _segment(node, path, "end_cap", 0.0, d0, F, False)
    tracks += _segment(node, path, "cap", d0, s_p - t_p / 2, F, True)
    tracks += _at(node, path, "piston", s_p, F, True)
    tracks += _segment(node, path, "head", s_p + t_p / 2, s_e, F, True)
    tracks += _at(node, path, "gland", s_e, F, False)
    tracks += _segment(node, path, "rod", s_p, lay.length, F, True)
    tracks += _at(node, path, "rod_eye", lay.length, F, True)
    for name, v in rgb.items():
        if F > 1 and v is not None:
            tracks.append(Track(f"{path}/{name}/<object>", "material.color", "color", v))
    if force_length is not None:
        tracks += _draw_force_arrow(node, path, lay, force_length)
    return tracks


def draw_cylinders(root, view: RobotView, frames: Frames, poses: Poses, *, forces: bool):
    """Draw every cylinder of ``view`` under ``root/cylinders``.

    Parameters
    ----------
    root : meshcat.Visualizer
        Node of the robot.
    view : RobotView
    frames : Frames
        ``x`` (F, m) [m] places the pistons, ``p_cap``, ``p_head`` (F, m) [Pa] colour the chambers,
        ``force`` (F, m) [N] scales the arrows.
    poses : Poses
        ``base``, ``rod`` (F, m, 3) [m] pin positions, ``joints`` (F, njoints, 3) [m].
    forces : bool
        Draw force arrows (needs ``frames.force``); the largest |force| is 18 % of the robot's size.

    Returns
    -------
    tracks : list of Track
        Paths relative to ``root``.
    points : list of (F, 3) arrays [m]
        Both pins of each cylinder, bounding the camera fit with ``radii``.
    radii : list of (F,) arrays [m]
    cylinder_paths : dict name -> str
        Scene path of each cylinder's node.
    """
    tracks: list[Track] = []
    points, radii = [], []
    paths = {}
    if not view.m:
        return tracks, points, radii, paths
    allp = np.concatenate([poses.base.reshape(-1, 3), poses.rod.reshape(-1, 3), poses.joints.reshape(-1, 3)])
    span = float(np.max(np.ptp(allp, axis=0))) if len(allp) > 1 else 1.0
    fmax = None
    if forces and frames.force is not None:
        fmax = float(np.max(np.abs(frames.force))) or 1.0
    taken: set = set()
    for i, c in enumerate(view.cylinders):
        x = frames.x[:, i] if frames.x is not None else None
        lay = cylinder_layout(c, poses.base[:, i], poses.rod[:, i], x, span)
        path = f"cylinders/{path_segment(c.name, taken)}"
        paths[c.name] = node_path(root[path])
        rgb = {}
        for name, p in (("cap", frames.p_cap), ("head", frames.p_head)):
            # no pressures (still drawing): neutral grey chambers
            rgb[name] = None if p is None else rgb_from_pressure(p[:, i], view.tank_pressure, view.supply_pressure)
        force_length = None if fmax is None else frames.force[:, i] / fmax * (0.18 * span)
        tracks += draw_cylinder(root[path], path, lay, rgb, force_length)
        eye = np.full(lay.length.shape[0], 1.2 * lay.barrel_radius)  # both eyes, a little wider than the barrel
        points += [lay.base_pin, lay.rod_pin]
        radii += [eye, eye]
    return tracks, points, radii, paths
