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

import numpy as np
import pinocchio as pin

from hydropin.model.validation import yourdfpy_urdf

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
        # Pinocchio's own loader (assimp) refused: read the visuals with yourdfpy and the meshes with trimesh
        gm = visuals_with_yourdfpy(model, urdf_path, urdf_xml, dirs)
        if gm is None:
            raise VizError(
                f"cannot load the visual geometry of {where}: {str(exc).rstrip('. ')}. Searched package folders: "
                f"{dirs}. Fix: install the package that holds the meshes (e.g. `pip install example-robot-data`) "
                "or set HYDROPIN_PACKAGE_DIRS to the folder that contains it"
            ) from exc
    check_mesh_files(gm, dirs, where)
    return gm


def resolve_mesh_uri(uri: str, urdf_dir: Path | None, dirs) -> Path:
    """The file a URDF mesh ``filename`` names: ``package://PKG/REST`` under a package folder (``DIR/PKG/REST``,
    or ``DIR/REST`` for a folder that is the package), ``file://``, or a path relative to the URDF's folder."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        pkg, _, tail = rest.partition("/")
        for d in dirs:
            for cand in (Path(d) / pkg / tail, Path(d) / tail):
                if cand.is_file():
                    return cand
        return Path(dirs[0]) / rest if dirs else Path(rest)
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    p = Path(uri)
    return p if p.is_absolute() or urdf_dir is None else urdf_dir / p


def visuals_with_yourdfpy(model: pin.Model, urdf_path, urdf_xml, dirs) -> pin.GeometryModel | None:
    """The visual meshes of a URDF read with yourdfpy as a Pinocchio ``GeometryModel`` on ``model`` (each
    visual at its link's body frame times its ``<origin>``, a box of the mesh's extent as its geometry), or
    None without yourdfpy / coal or when the URDF cannot be read so."""
    try:
        import coal
        import yourdfpy
    except ImportError:
        return None
    urdf_dir = Path(urdf_path).resolve().parent if urdf_path is not None else None
    handler = lambda f: str(resolve_mesh_uri(f, urdf_dir, dirs))  # noqa: E731
    try:
        urdf = (yourdfpy.URDF.load(str(urdf_path), build_scene_graph=False, load_meshes=False, filename_handler=handler)
                if urdf_path is not None else yourdfpy_urdf(urdf_xml, filename_handler=handler))
    except Exception:  # noqa: BLE001 - yourdfpy raises many kinds: the caller reports Pinocchio's error
        return None
    gm = pin.GeometryModel()
    for link in urdf.robot.links:
        if not model.existFrame(link.name, pin.BODY):
            continue
        fid = model.getFrameId(link.name, pin.BODY)
        frame = model.frames[fid]
        for k, vis in enumerate(link.visuals):
            mesh = getattr(vis.geometry, "mesh", None)
            if mesh is None:
                continue
            path = resolve_mesh_uri(mesh.filename, urdf_dir, dirs)
            scale = np.broadcast_to(np.asarray(1.0 if mesh.scale is None else mesh.scale, dtype=float), (3,)).copy()
            origin = np.eye(4) if vis.origin is None else np.asarray(vis.origin, dtype=float)
            placement = frame.placement * pin.SE3(origin[:3, :3], origin[:3, 3])
            packed = compact_mesh(path) if path.is_file() else None
            extent = np.ptp(packed.vertices, axis=0).astype(float) if packed is not None else np.full(3, 0.05)
            obj = pin.GeometryObject(f"{link.name}_{k}", int(frame.parentJoint), int(fid), placement,
                                     coal.Box(*np.maximum(extent, 1e-6)), str(path), scale)
            color = getattr(getattr(vis, "material", None), "color", None)
            if color is not None and getattr(color, "rgba", None) is not None:
                obj.meshColor = np.asarray(color.rgba, dtype=float)
            gm.addGeometryObject(obj)
    return gm


# ----------------------------------------------------------------------------- compact meshes
#: A mesh file bigger than this [bytes] is drawn from its triangles (read with trimesh, decimated to
#: :data:`MAX_FACES`, sent as binary float32 arrays) rather than embedded as its text: a Collada file
#: of an example-robot-data arm is a few MB of XML per link.
COMPACT_BYTES = 256 * 1024
#: Triangle budget of one compacted mesh (a viewer needs no more for a link).
MAX_FACES = 10_000

_COMPACT = None


def compact_mesh(path) -> "CompactMesh | None":
    """The triangles of the mesh file ``path`` as a :class:`CompactMesh` (kept per file and version), or
    None when trimesh is not installed or cannot read it (the caller embeds the file as it is)."""
    global _COMPACT
    from hydropin.cache import Cache

    if _COMPACT is None:
        _COMPACT = Cache("viz.compact_meshes", 64)
    p = Path(path).resolve()
    st = p.stat()
    return _COMPACT.get((str(p), st.st_mtime_ns, st.st_size, MAX_FACES), lambda: _read_compact(p))


class CompactMesh:
    """A triangle mesh: ``vertices`` (V, 3) float32 [file units], ``faces`` (F, 3) uint32, ``normals`` (V, 3)
    float32, ``colors`` (V, 3) float32 in [0, 1] or None; ``source_faces``: the file's triangle count."""

    def __init__(self, vertices, faces, normals, colors, source_faces: int):
        self.vertices, self.faces, self.normals, self.colors = vertices, faces, normals, colors
        self.source_faces = int(source_faces)


def _read_compact(p: Path):
    try:
        import trimesh  # optional (the viz extra): a big mesh is embedded as its file without it
    except ImportError:
        return None
    try:
        mesh = trimesh.load(str(p), force="mesh")
        vertices = np.asarray(mesh.vertices, dtype=float)
        faces = np.asarray(mesh.faces, dtype=np.int64)
    except Exception:  # noqa: BLE001 - trimesh raises many kinds on odd files: embed the file instead
        return None
    if not len(faces) or not np.all(np.isfinite(vertices)):
        return None
    colors = None
    try:
        c = np.asarray(mesh.visual.to_color().vertex_colors, dtype=float)[:, :3] / 255.0
        if c.shape == vertices.shape and np.ptp(c, axis=0).max() > 0:
            colors = c
    except Exception:  # noqa: BLE001 - no colour information: the visual's material colour is used
        colors = None
    source = len(faces)
    # coincident vertices (a Collada file repeats them per face) merged, then coarser until the budget holds
    vertices, faces, colors = decimate(vertices, faces, colors, MAX_FACES)
    normals = vertex_normals(vertices, faces)
    return CompactMesh(vertices.astype(np.float32), faces.astype(np.uint32), normals.astype(np.float32),
                       None if colors is None else colors.astype(np.float32), source)


def decimate(vertices: np.ndarray, faces: np.ndarray, colors, max_faces: int):
    """Vertex clustering: vertices merged on a grid (their mean; colours too), collapsed and repeated
    triangles dropped, the grid coarsened until at most ``max_faces`` triangles remain. The first grid is
    fine (1e-5 of the mesh's size): it merges the coincident vertices only.

    Returns ``(vertices (V', 3), faces (F', 3), colors (V', 3) or None)``.
    """
    lo = vertices.min(axis=0)
    size = float(np.linalg.norm(vertices.max(axis=0) - lo)) or 1.0
    cell, coarse = 1e-5 * size, size * np.sqrt(max_faces / 2.0) ** -1   # about max_faces / 2 vertices
    while True:
        keys = np.floor((vertices - lo) / cell).astype(np.int64)
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        n = len(counts)
        v = np.zeros((n, 3))
        np.add.at(v, inverse, vertices)
        v /= counts[:, None]
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_faces or cell > size:
            break
        cell = coarse if cell < coarse else 1.3 * cell
    c = None
    if colors is not None:
        c = np.zeros((n, 3))
        np.add.at(c, inverse, colors)
        c /= counts[:, None]
    used = np.unique(f)
    remap = np.full(n, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[f], None if c is None else c[used]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normals (V, 3) per vertex: the area-weighted sum of its triangles' normals."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    out = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(out, faces[:, k], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.where(norm > 0, norm, 1.0)
