"""meshcat building blocks of the drawing: colours, materials, unit cylinders and spheres.

Used by :mod:`.links` and :mod:`.cylinders`. meshcat is imported at module level: :mod:`hydropin.viz`
imports the drawing modules only after it has checked the pinned meshcat version.
"""
from __future__ import annotations

import meshcat.geometry as mg

DARK = 0x303236  # end caps, pistons, glands, eyes
SILVER = 0xC8CCD2  # rods
ARROW = 0x20B040  # force arrows
GREY = 0x9A9CA4  # chambers without pressures (still drawings)


def cylinder_geometry(radius, height=1.0):
    """A meshcat cylinder along its local y axis, ``radius`` [m], ``height`` [m] (1: scaled per frame)."""
    return mg.Cylinder(height, radius)


def sphere_geometry(r):
    """A meshcat sphere of radius ``r`` [m]."""
    return mg.Sphere(r)


def material(color, opacity=1.0):
    """Lambert material of colour ``color`` (0xRRGGBB), transparent when ``opacity`` < 1."""
    kw = {"color": int(color)}
    if opacity < 1.0:
        kw.update(transparent=True, opacity=float(opacity))
    return mg.MeshLambertMaterial(**kw)


def rgb_int(rgb) -> int:
    """(3,) RGB in 0..1 -> 0xRRGGBB."""
    r, g, b = (int(round(255 * float(c))) for c in rgb)
    return (r << 16) + (g << 8) + b
