"""Scene composition: robot views + frames -> meshcat commands (objects, camera, animation) -> SceneInfo.

The last step before the commands are recorded (:mod:`.recorder`) or served (:mod:`.server`):
each robot is drawn (:mod:`.links`, :mod:`.cylinders`, at :mod:`.poses` of its :mod:`.sampling`
frames), several robots are laid side by side, one camera frames them all (:mod:`.camera`) and
their tracks become one animation (:mod:`.animation`).
"""
from __future__ import annotations

from dataclasses import dataclass

import meshcat.transformations as mtf
import numpy as np

from .adapter import RobotView
from .animation import Track, build_animation
from .camera import Framing, frame_camera, place_camera
from .cylinders import draw_cylinders
from .links import draw_links
from .poses import compute_poses
from .sampling import Frames
from .scene_paths import ROOT


@dataclass
class SceneInfo:
    """What was drawn (paths, framing), used by tests, the HTML legend and the CLI."""

    robot: str
    frames: int
    duration: float  # [s] playback duration
    sim_duration: float  # [s]
    fps: float
    speed: float
    framing: Framing
    cylinder_paths: dict
    tank_pressure: float
    supply_pressure: float
    tracks: int = 0
    pressures: bool = False  # chambers coloured by pressure (else grey)


@dataclass
class DrawnRobot:
    """One robot drawn under its node, before it is placed beside the others."""

    name: str  # "" for a single robot drawn directly under /meshcat/<ROOT>
    view: RobotView
    frames: Frames
    root: object  # meshcat.Visualizer node of the robot
    tracks: list  # of Track, paths relative to ``root``
    points: np.ndarray  # (P, 3) [m] centres of spheres bounding everything drawn, in ``root``'s frame
    radii: np.ndarray  # (P,) [m]
    cylinder_paths: dict  # cylinder name -> scene path


def draw_robot(root, view: RobotView, frames: Frames, *, forces: bool, name: str = "") -> DrawnRobot:
    """Draw one robot (links, then cylinders) under the visualizer node ``root``.

    The bounding spheres are the joint origins, the corners of the visuals' boxes and both pins
    of every cylinder, over all frames.
    """
    poses = compute_poses(view, frames)
    F = frames.q.shape[0]
    tracks: list[Track] = []
    points, radii = [poses.joints.reshape(-1, 3)], [np.full(F * view.model.njoints, 0.0)]
    if view.visual_model is not None:
        link_tracks, link_points, link_radii = draw_links(root, view.visual_model, poses)
        tracks += link_tracks
        points += link_points
        radii += link_radii
    cyl_tracks, cyl_points, cyl_radii, cyl_paths = draw_cylinders(root, view, frames, poses, forces=forces)
    tracks += cyl_tracks
    points += cyl_points
    radii += cyl_radii
    for k, (normal, origin) in enumerate(getattr(view, "planes", ())):
        draw_plane(root[f"ground_{k}"], normal, origin, np.concatenate(points))
    return DrawnRobot(name, view, frames, root, tracks, np.concatenate(points), np.concatenate(radii), cyl_paths)


#: Thickness [m] of a drawn ground plane (a slab whose top face is the contact plane).
PLANE_THICKNESS = 0.004


def plane_pose(normal: np.ndarray, origin: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """``(T (4, 4), side [m])``: the pose of a square slab on the plane through ``origin`` with unit
    ``normal`` (its local z) under the drawn ``points`` (P, 3), centred below their mean and wide enough for
    all of them (1.5 x their spread on the plane, at least 0.5 m); its top face lies on the plane."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    o = np.asarray(origin, float)
    mean = points.mean(axis=0) if len(points) else o
    centre = mean - np.dot(mean - o, n) * n
    flat = points - np.outer((points - o) @ n, n) - centre if len(points) else np.zeros((1, 3))
    side = max(0.5, 3.0 * float(np.max(np.linalg.norm(flat, axis=1))))
    # a rotation taking z to n
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, n)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    T[:3, 3] = centre - 0.5 * PLANE_THICKNESS * n
    return T, side


def draw_plane(node, normal, origin, points) -> None:
    """A ground slab for the contact plane (``normal``, ``origin``) under the drawn points."""
    import meshcat.geometry as mg

    T, side = plane_pose(normal, origin, points)
    node.set_object(mg.Box([side, side, PLANE_THICKNESS]),
                    mg.MeshPhongMaterial(color=0xB8B8B0, transparent=True, opacity=0.7))
    node.set_transform(T)


def build_scene(vis, view: RobotView, frames: Frames, *, forces: bool = False, loop: bool = True) -> SceneInfo:
    """Write the robot, its cylinders, the camera and (for several frames) the animation to ``vis``.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Any visualizer: a live one or one whose window records commands (:mod:`.recorder`).
    view : RobotView
    frames : Frames
        One frame gives a still drawing; several give an animation with meshcat's time slider.
    forces : bool
        Draw force arrows (needs ``frames.force``).
    loop : bool
        Loop the animation (else it plays once and stops at the end).
    """
    return build_scenes(vis, [("", view, frames)], forces=forces, loop=loop)


def build_scenes(vis, items, *, forces: bool = False, loop: bool = True, gap: float = 0.25) -> SceneInfo:
    """Several robots side by side (e.g. designs to compare), one camera, one animation.

    Parameters
    ----------
    items : list of (name, RobotView, Frames)
        Drawn left to right under ``/meshcat/hydropin/<name>`` (the first with name ``""`` directly
        under ``/meshcat/hydropin``); all share the playback clock.
    gap : float
        Space between neighbours as a fraction of the widest robot.
    """
    top = vis[ROOT]
    drawn = [draw_robot(top[name] if name else top, view, frames, forces=forces, name=name)
             for name, view, frames in items]
    # side by side along world x, which is the screen's horizontal for arms moving in x-z
    all_pts, all_rad = [], []
    if len(drawn) > 1:
        widths = [float(np.ptp(d.points[:, 0]) + 2 * d.radii.max()) for d in drawn]
        step = (1.0 + gap) * max(widths)
    for k, d in enumerate(drawn):
        offset = np.zeros(3)
        if len(drawn) > 1:
            offset[0] = k * step - float(d.points[:, 0].min())
            d.root.set_transform(mtf.translation_matrix(offset))
        all_pts.append(d.points + offset)
        all_rad.append(d.radii)
    fr = frame_camera(np.concatenate(all_pts), np.concatenate(all_rad))
    place_camera(vis, fr)

    F = max(d.frames.q.shape[0] for d in drawn)
    if F > 1:
        anim = build_animation([(d.root, d.frames.key, d.tracks) for d in drawn], drawn[0].frames.fps)
        vis.set_animation(anim, play=True, repetitions=(10**9 if loop else 1))
    first = drawn[0]
    return SceneInfo(
        robot=" | ".join(d.view.name if not d.name else d.name for d in drawn),
        frames=F,
        duration=float(max(d.frames.key[-1] for d in drawn) / first.frames.fps),
        sim_duration=float(max(d.frames.t[-1] - d.frames.t[0] for d in drawn)),
        fps=first.frames.fps,
        speed=first.frames.speed,
        framing=fr,
        cylinder_paths={(f"{d.name}/" if d.name else "") + c: p for d in drawn for c, p in d.cylinder_paths.items()},
        tank_pressure=first.view.tank_pressure,
        supply_pressure=first.view.supply_pressure,
        tracks=sum(len(d.tracks) for d in drawn),
        pressures=any(d.frames.p_cap is not None or d.frames.p_head is not None for d in drawn),
    )
