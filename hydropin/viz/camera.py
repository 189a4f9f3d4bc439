"""Camera framing: bounding spheres of everything drawn -> :class:`Framing` -> meshcat camera commands.

A step of the scene composition (:mod:`.compose`), after every robot is drawn: the camera sees the
bounding sphere of everything over the whole replay, viewing a planar arm perpendicular to its plane
of motion. meshcat 0.3.2 cannot move the orbit target, so the whole scene (robot and grid) is shifted
to put the robot's centre at the origin, and the camera is placed through
``/Cameras/default/rotated/<object>``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import meshcat.transformations as mtf
import numpy as np


@dataclass
class Framing:
    """Where the camera looks from and how far: the result of :func:`frame_camera`."""

    center: np.ndarray  # (3,) world point put at the origin of the view
    radius: float  # [m] bounding-sphere radius around center
    direction: np.ndarray  # (3,) unit vector from center towards the camera
    distance: float  # [m] camera distance from center
    fov: float  # [deg] vertical field of view


def frame_camera(points: np.ndarray, radii: np.ndarray, *, fov: float = 40.0, min_aspect: float = 1.2) -> Framing:
    """Camera that sees all spheres (``points`` (P, 3), ``radii`` (P,)) from the side of the motion.

    ``fov`` is the vertical field of view [deg]; the fit holds for windows at least ``min_aspect``
    times wider than high (the 4:3 and 16:9 of usual browser windows).

    Returns
    -------
    Framing
    """
    lo = (points - radii[:, None]).min(axis=0)
    hi = (points + radii[:, None]).max(axis=0)
    center = 0.5 * (lo + hi)
    radius = float(np.max(np.linalg.norm(points - center, axis=1) + radii))
    radius = max(radius, 1e-3)
    # Plane of motion: the direction of least spread of the drawn points (PCA).
    cov = np.cov((points - points.mean(axis=0)).T) if len(points) > 2 else np.eye(3)
    w, V = np.linalg.eigh(cov)
    if w[1] > 0 and w[0] < 0.05 * w[1]:
        n = V[:, 0]
        if np.dot(n, [0.3, -1.0, 0.0]) < 0:  # look from the front (-y), x to the right
            n = -n
        d = n + 0.35 * np.array([0.0, 0.0, 1.0]) + 0.25 * np.cross([0.0, 0.0, 1.0], n)
    else:
        d = np.array([1.0, -1.6, 0.9])  # generic 3/4 view from the front right
    d /= np.linalg.norm(d)
    # Tight fit: extents of the spheres across the view (right, up) and along it (towards the
    # camera); near points look bigger, so each one is fitted at its own depth.
    up = np.array([0.0, 0.0, 1.0]) - d[2] * d
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(d, up) * -1.0
    rel = points - center
    tan_v = math.tan(math.radians(fov) / 2.0)
    tan_h = tan_v * min_aspect
    depth = rel @ d  # towards the camera
    need_v = (np.abs(rel @ up) + radii) / tan_v + depth + radii
    need_h = (np.abs(rel @ right) + radii) / tan_h + depth + radii
    dist = 1.05 * float(max(need_v.max(), need_h.max(), 1e-3))

    def extents(c, dist):
        # screen extents in units of the half field of view (|.| <= 1 is visible)
        v = points - (c + d * dist)
        z = np.maximum(-(v @ d) - radii, 1e-9)  # depth of each sphere's nearest point
        xr, yr = v @ right, v @ up
        return ((xr - radii) / (z * tan_h)).min(), ((xr + radii) / (z * tan_h)).max(), \
            ((yr - radii) / (z * tan_v)).min(), ((yr + radii) / (z * tan_v)).max()

    # Perspective makes the nearer side look bigger: recentre on the projected box and refit the
    # distance a few times (converges in 2-3 steps; the sphere fit above is the safe start).
    for _ in range(6):
        x0, x1, y0, y1 = extents(center, dist)
        center = center + right * (0.5 * (x0 + x1) * dist * tan_h) + up * (0.5 * (y0 + y1) * dist * tan_v)
        x0, x1, y0, y1 = extents(center, dist)
        fill = max(x1 - x0, y1 - y0) / 2.0
        dist *= float(np.clip(fill / 0.92, 0.5, 2.0))
    x0, x1, y0, y1 = extents(center, dist)
    if max(-x0, x1, -y0, y1) > 1.0:  # never cut anything off: fall back towards the safe fit
        dist *= max(-x0, x1, -y0, y1) / 0.95
    return Framing(center=center, radius=radius, direction=d, distance=dist, fov=fov)


def place_camera(vis, fr: Framing) -> None:
    """Point meshcat's default camera at ``fr``; also sets the background and hides the axes."""
    # meshcat 0.3.2 cannot move the orbit target from the origin: shift the scene instead
    shift = mtf.translation_matrix(-fr.center)
    vis["/meshcat"].set_transform(shift)
    vis["/Grid"].set_transform(shift)
    vis["/Axes"].set_property("visible", False)
    # light background: the pressure colours (dark blue .. yellow) stay readable against it
    vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])
    vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
    cam = fr.direction * fr.distance  # world offset of the camera from the centre
    vis["/Cameras/default"].set_transform(np.eye(4))
    # the camera lives in a frame rotated by +90 deg about x (three.js is y-up): world (a, b, c)
    # is local (a, c, -b)
    camera = vis["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(cam[0]), float(cam[2]), float(-cam[1])])
    camera.set_property("fov", float(fr.fov))
    camera.set_property("near", float(max(fr.distance - 4 * fr.radius, fr.radius * 0.01)))
    camera.set_property("far", float(fr.distance + 8 * fr.radius))
