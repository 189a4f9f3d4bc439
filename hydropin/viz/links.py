"""Links of the drawing: the URDF's visual geometry at its placements ``oMg(q)``, frame by frame.

A step of drawing one robot (:func:`hydropin.viz.compose.draw_robot`), after :mod:`.poses`:
each Pinocchio ``GeometryObject`` becomes a meshcat object (meshes read from file, primitives as
shapes) with a position and a quaternion track; its bounding-box corners bound the camera fit.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from pinocchio.visualize import meshcat_visualizer as pmv

from .animation import Track
from .errors import VizError
from .meshes import COMPACT_BYTES, CompactMesh, compact_mesh
from .poses import Poses, aabb_corners, quat_xyzw
from .scene_paths import path_segment
from .shapes import rgb_int


class PackedMeshGeometry(mg.Geometry):
    """A :class:`~hydropin.viz.meshes.CompactMesh` as a three.js BufferGeometry: positions, normals, vertex
    colours (if any) and the triangle index as binary float32 / uint32 arrays."""

    def __init__(self, mesh: CompactMesh):
        super().__init__()
        self.mesh = mesh

    def lower(self, object_data):
        m = self.mesh
        attrs = {"position": mg.pack_numpy_array(m.vertices.T), "normal": mg.pack_numpy_array(m.normals.T)}
        if m.colors is not None:
            attrs["color"] = mg.pack_numpy_array(m.colors.T)
        return {"uuid": self.uuid, "type": "BufferGeometry",
                "data": {"attributes": attrs, "index": mg.pack_numpy_array(m.faces.T)}}


def load_geometry_object(vis_node, g: pin.GeometryObject):
    """Put one pin GeometryObject into ``vis_node`` (meshes read from file, primitives as shapes).

    A mesh file bigger than :data:`~hydropin.viz.meshes.COMPACT_BYTES` is drawn from its triangles, decimated
    (:func:`~hydropin.viz.meshes.compact_mesh`, with trimesh), not embedded as its text."""
    ext = Path(g.meshPath).suffix.lower() if g.meshPath else ""
    obj = None
    if ext in (".dae", ".obj", ".stl", ".ply", ".glb", ".gltf"):
        if not Path(g.meshPath).is_file():
            raise VizError(f"mesh of visual '{g.name}' not found: '{g.meshPath}'")
        packed = compact_mesh(g.meshPath) if Path(g.meshPath).stat().st_size > COMPACT_BYTES \
            or ext not in (".dae", ".obj", ".stl") else None
        if packed is not None:
            _set_packed(vis_node, g, packed)
            return
        if ext not in (".dae", ".obj", ".stl"):
            raise VizError(f"mesh '{g.meshPath}' of visual '{g.name}' needs trimesh to be read "
                           "(`pip install trimesh`), or a .dae/.obj/.stl file")
        if ext == ".dae":
            try:
                obj = pmv.DaeMeshGeometry(g.meshPath)
            except Exception as exc:  # noqa: BLE001 - Pinocchio raises UserWarning, ParseError, OSError
                raise VizError(
                    f"mesh '{g.meshPath}' of visual '{g.name}' cannot be read as Collada (.dae): "
                    f"{type(exc).__name__}: {exc}; fix: re-export the mesh or install its textures"
                ) from None
        elif ext == ".obj":
            obj = mg.ObjMeshGeometry.from_file(g.meshPath)
        else:
            obj = mg.StlMeshGeometry.from_file(g.meshPath)
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = pmv.loadPrimitive(g)
        if obj is None:
            raise VizError(
                f"visual '{g.name}' has an unsupported geometry ({type(g.geometry).__name__}, "
                f"mesh '{g.meshPath}'); expected a box, sphere, cylinder, capsule or a .dae/.obj/.stl mesh"
            )
    rgba = np.asarray(g.meshColor, dtype=float)
    material = mg.MeshPhongMaterial(color=rgb_int(rgba[:3]))
    if rgba[3] < 1.0:
        material.transparent = True
        material.opacity = float(rgba[3])
    if isinstance(obj, pmv.DaeMeshGeometry):
        obj.path = vis_node.path
        if g.overrideMaterial:
            obj.material = material
        vis_node.window.send(obj)
    elif isinstance(obj, mg.Object):
        vis_node.set_object(obj)
    else:
        vis_node.set_object(obj, material)


def _set_packed(vis_node, g: pin.GeometryObject, packed: CompactMesh) -> None:
    rgba = np.asarray(g.meshColor, dtype=float)
    colored = packed.colors is not None and not g.overrideMaterial
    material = mg.MeshPhongMaterial(color=0xFFFFFF if colored else rgb_int(rgba[:3]), vertexColors=colored)
    if rgba[3] < 1.0:
        material.transparent = True
        material.opacity = float(rgba[3])
    vis_node.set_object(PackedMeshGeometry(packed), material)


def draw_links(root, gm: pin.GeometryModel, poses: Poses):
    """Draw every visual of ``gm`` under ``root/robot`` at its placement in the first frame.

    Parameters
    ----------
    root : meshcat.Visualizer
        Node of the robot.
    gm : pin.GeometryModel
        The robot's visual geometry (``RobotView.visual_model``).
    poses : Poses
        ``geom`` (F, ng, 4, 4) placements of the visuals.

    Returns
    -------
    tracks : list of Track
        Position and quaternion tracks of each visual (none for a single frame), relative to ``root``.
    points : list of (P_k, 3) arrays [m]
        Bounding-box corners of each visual over all frames, in ``root``'s frame.
    radii : list of (P_k,) arrays [m]
        Zero radii for those corners.
    """
    F = poses.geom.shape[0]
    tracks: list[Track] = []
    points, radii = [], []
    links: set = set()
    for j, g in enumerate(gm.geometryObjects):
        path = f"robot/{path_segment(g.name, links)}"
        load_geometry_object(root[path], g)
        scale = np.asarray(g.meshScale, dtype=float).reshape(3)
        T0 = poses.geom[0, j] @ np.diag(np.append(scale, 1.0))
        root[path].set_transform(T0)  # also sets the node's static scale (animation keeps it)
        if F > 1:
            tracks.append(Track(path, "position", "vector3", poses.geom[:, j, :3, 3]))
            tracks.append(Track(path, "quaternion", "quaternion", quat_xyzw(poses.geom[:, j, :3, :3])))
        corners = aabb_corners(g, scale)  # (8, 3) in the geometry frame
        pts = np.einsum("fij,cj->fci", poses.geom[:, j, :3, :3], corners) + poses.geom[:, j, None, :3, 3]
        points.append(pts.reshape(-1, 3))
        radii.append(np.zeros(pts.shape[0] * pts.shape[1]))
    return tracks, points, radii
