"""Visual geometry of a robot: its URDF -> a Pinocchio ``GeometryModel`` whose files may be embedded.

The first step of drawing a robot's links (used by :func:`hydropin.viz.adapter.robot_view`). A
replay HTML is shareable, so every mesh and every Collada texture must exist and resolve inside
the URDF's folder or a package folder (``package_dirs``, ``HYDROPIN_PACKAGE_DIRS``,
example-robot-data's share folder) before anything is drawn.
"""
from __future__ import annotations

import importlib.metadata as md
import os
import xml.etree.ElementTree as Et
from pathlib import Path

import pinocchio as pin

from .errors import VizError

#: File endings of DAE textures that may be embedded (Pinocchio embeds them as base64 images).
_TEXTURE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tga", ".tif", ".tiff", ".webp"}


def share_dirs() -> list[str]:
    """Folders that resolve ``package://`` URIs: example-robot-data's share dir, if installed.

    ``HYDROPIN_PACKAGE_DIRS`` (``os.pathsep``-separated) is searched first.
    """
    dirs = [d for d in os.environ.get("HYDROPIN_PACKAGE_DIRS", "").split(os.pathsep) if d]
    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        return dirs
    for f in dist.files or ():
        if f.as_posix().endswith("share/example-robot-data/package.xml"):
            dirs.append(str(Path(dist.locate_file(f)).resolve().parent.parent))
            break
    return dirs


def _inside(path: Path, roots) -> bool:
    return any(path == r or r in path.parents for r in roots)


def _confined(path, roots, what: str, where: str) -> Path:
    """``path`` resolved (symlinks followed), or :class:`VizError` if it lies outside every root.

    A replay HTML is shareable: anything it embeds leaves the machine. A URDF (or a mesh) from
    elsewhere must therefore not pull files from arbitrary places (``package://../../``,
    absolute paths, a symlink out of the package) into it.
    """
    real = Path(path).resolve()
    if not _inside(real, roots):
        raise VizError(
            f"{what} in {where} resolves to '{real}', outside the URDF's folder and package folders "
            f"{[str(r) for r in roots]}; refusing to embed it in the replay. Fix: keep meshes inside the "
            "robot's package, or add their folder to `package_dirs` / HYDROPIN_PACKAGE_DIRS if you trust it"
        )
    return real


def _dae_textures(dae: Path) -> list[str]:
    """Texture file references (``library_images/.../init_from``) of a Collada file, as written."""
    try:
        root = Et.parse(dae).getroot()
    except (Et.ParseError, OSError, UnicodeDecodeError) as exc:
        raise VizError(
            f"mesh '{dae}' is not a readable Collada (.dae) file: {exc}; fix: re-export the mesh"
        ) from None
    lib = root.find("{http://www.collada.org/2005/11/COLLADASchema}library_images")
    if lib is None:
        return []
    return [e.text or "" for e in lib.iter() if "init_from" in str(e.tag)]


def check_mesh_files(gm: pin.GeometryModel, roots, where: str = "the robot's URDF") -> None:
    """Every mesh (and every texture of a ``.dae`` mesh) of ``gm`` exists and lies inside ``roots``.

    Raises
    ------
    VizError
        Names the visual, the mesh or texture, where it resolves and the allowed folders.
    """
    roots = [Path(r).resolve() for r in roots]
    for g in gm.geometryObjects:
        mp = g.meshPath
        if not mp or not Path(mp).suffix:
            continue  # Pinocchio stores a placeholder path without extension for primitives
        if not Path(mp).is_file():
            raise VizError(
                f"mesh of visual '{g.name}' in {where} not found: '{mp}'. Searched package folders: "
                f"{[str(r) for r in roots]}. Fix: install the meshes or set HYDROPIN_PACKAGE_DIRS"
            )
        real = _confined(mp, roots, f"mesh '{mp}' of visual '{g.name}'", where)
        if real.suffix.lower() != ".dae":
            continue
        for ref in _dae_textures(real):
            tex = Path(ref[len("file://"):] if ref.startswith("file://") else ref)
            tex = tex if tex.is_absolute() else Path(mp).parent / tex
            what = f"texture '{ref}' of mesh '{mp}' (visual '{g.name}')"
            tex_real = _confined(tex, roots, what, where)
            if tex_real.suffix.lower() not in _TEXTURE_SUFFIXES:
                raise VizError(
                    f"{what} in {where} is not an image file (expected one of {sorted(_TEXTURE_SUFFIXES)}); "
                    "refusing to embed it in the replay. Fix: reference an image texture"
                )
            if not tex_real.is_file():
                raise VizError(
                    f"{what} in {where} not found at '{tex_real}'; fix: install the textures or re-export the mesh"
                )


def load_visual_model(model: pin.Model, urdf_path=None, urdf_xml=None, package_dirs=None) -> pin.GeometryModel:
    """Visual ``GeometryModel`` of ``model`` from its URDF, with meshes checked to exist and to lie
    inside the URDF's folder or a package folder (``package_dirs``, ``HYDROPIN_PACKAGE_DIRS``,
    example-robot-data's share folder).

    Raises
    ------
    VizError
        A mesh file cannot be found, or a mesh or texture lies outside those folders (names the
        mesh, the URDF and the folders).
    """
    dirs = list(package_dirs) if package_dirs is not None else []
    if urdf_path is not None:
        dirs.append(str(Path(urdf_path).resolve().parent))
    dirs += share_dirs()
    dirs = [d for d in dict.fromkeys(dirs) if d]  # keep order, drop repeats and empties
    where = f"URDF {urdf_path}" if urdf_path is not None else "the robot's URDF text"
    try:
        if urdf_path is not None:
            gm = pin.buildGeomFromUrdf(model, str(urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs)
        else:
            gm = pin.buildGeomFromUrdfString(model, urdf_xml, pin.GeometryType.VISUAL, package_dirs=dirs)
    except (RuntimeError, ValueError, OSError) as exc:
        raise VizError(
            f"cannot load the visual geometry of {where}: {str(exc).rstrip('. ')}. Searched package folders: {dirs}. "
            "Fix: install the package that holds the meshes (e.g. `pip install example-robot-data`) "
            "or set HYDROPIN_PACKAGE_DIRS to the folder that contains it"
        ) from exc
    check_mesh_files(gm, dirs, where)
    return gm
