"""Replays draw big meshes from their triangles, decimated, not as embedded text (issue 24, D.18)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh  # in the viz extra
from conftest import erd_param

import hydropin as hp
from hydropin.viz import meshes


@pytest.mark.parametrize("subdivisions,budget", [(5, 2000), (6, 10_000), (4, 500)])
def test_decimation_keeps_the_shape_within_its_budget(subdivisions, budget):
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.1)
    v, f, c = meshes.decimate(np.asarray(sphere.vertices), np.asarray(sphere.faces), None, budget)
    assert c is None and 0 < len(f) <= budget and f.max() < len(v)
    r = np.linalg.norm(v, axis=1)
    cell = 0.2 * np.sqrt(3) / np.sqrt(budget / 2.0) * 2   # the coarsest grids' size, with margin
    assert np.all(np.abs(r - 0.1) < cell), (r.min(), r.max())
    n = meshes.vertex_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert np.mean(np.sum(n * v, axis=1) > 0) > 0.95   # outward


@pytest.mark.parametrize("n_tri", [10, 500])
def test_coincident_vertices_merge_and_colours_follow(n_tri, rng):
    """A Collada-like soup (three vertices of its own per triangle): merged to the shared vertices, the
    triangles kept, each vertex with its colour."""
    grid = trimesh.creation.box().subdivide().subdivide()
    faces = np.asarray(grid.faces)[:n_tri]
    soup_v = np.asarray(grid.vertices)[faces.reshape(-1)]
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    colors = (soup_v - soup_v.min(axis=0)) / np.ptp(soup_v, axis=0).max()
    v, f, c = meshes.decimate(soup_v, soup_f, colors, 10**6)
    assert len(f) == len(faces) and len(v) == len(np.unique(faces))
    np.testing.assert_allclose(c, (v - soup_v.min(axis=0)) / np.ptp(soup_v, axis=0).max(), atol=1e-12)
    np.testing.assert_allclose(v[f], soup_v[soup_f], atol=1e-9)


@pytest.mark.parametrize("name", [erd_param("panda_3cyl")])
def test_a_big_collada_link_is_compacted(name):
    robot = hp.load_robot(name)
    from hydropin.viz.meshes import load_visual_model

    gm = load_visual_model(robot.model, robot.urdf_path, package_dirs=robot.package_dirs)
    big = [g.meshPath for g in gm.geometryObjects if g.meshPath and Path(g.meshPath).suffix == ".dae"
           and Path(g.meshPath).stat().st_size > meshes.COMPACT_BYTES]
    assert big
    path = big[0]
    m = meshes.compact_mesh(path)
    assert m is meshes.compact_mesh(path)   # read once per file
    assert 0 < len(m.faces) <= meshes.MAX_FACES and m.vertices.dtype == np.float32
    ref = trimesh.load(path, force="mesh")
    np.testing.assert_allclose(m.vertices.min(axis=0), ref.bounds[0], atol=0.02 * ref.scale)
    np.testing.assert_allclose(m.vertices.max(axis=0), ref.bounds[1], atol=0.02 * ref.scale)
    nbytes = m.vertices.nbytes + m.faces.nbytes + m.normals.nbytes + (0 if m.colors is None else m.colors.nbytes)
    assert nbytes < 0.5 * Path(path).stat().st_size


@pytest.mark.parametrize("name", [erd_param("panda_3cyl")])
def test_a_drawing_is_smaller_than_its_mesh_files(name):
    """Embedding every Collada file as text made the page as big as the files (15 MB for the Panda)."""
    robot = hp.load_robot(name)
    from hydropin.viz.meshes import load_visual_model

    gm = load_visual_model(robot.model, robot.urdf_path, package_dirs=robot.package_dirs)
    files = {g.meshPath for g in gm.geometryObjects if g.meshPath and Path(g.meshPath).suffix}
    total = sum(Path(p).stat().st_size for p in files)
    page = hp.viz.draw(robot)
    assert len(page.encode()) < 0.5 * total + 2e6, (len(page), total)   # + the viewer's script


@pytest.mark.parametrize("name", [erd_param("panda_3cyl"), erd_param("ur5")])
def test_visuals_read_with_yourdfpy_where_pinocchio_fails(name, monkeypatch):
    """The fallback reader gives the visuals Pinocchio's loader gives: the same meshes at the same placements
    on the same joints."""
    import pinocchio as pin

    robot = hp.load_robot(name)
    ref = meshes.load_visual_model(robot.model, robot.urdf_path, package_dirs=robot.package_dirs)

    def refuse(*args, **kw):
        raise RuntimeError("assimp: cannot read the mesh")

    monkeypatch.setattr(pin, "buildGeomFromUrdf", refuse)
    got = meshes.load_visual_model(robot.model, robot.urdf_path, package_dirs=robot.package_dirs)
    key = lambda g: (Path(g.meshPath).resolve().as_posix(), g.parentJoint)  # noqa: E731
    want = sorted(((key(g), g.placement.homogeneous) for g in ref.geometryObjects if Path(g.meshPath).suffix),
                  key=lambda kv: kv[0])
    have = sorted(((key(g), g.placement.homogeneous) for g in got.geometryObjects), key=lambda kv: kv[0])
    assert [k for k, _ in have] == [k for k, _ in want]
    for (_, a), (_, b) in zip(have, want):
        np.testing.assert_allclose(a, b, atol=1e-12)
    monkeypatch.setattr(meshes, "visuals_with_yourdfpy", lambda *a: None)
    with pytest.raises(hp.viz.VizError, match="cannot load the visual geometry.*assimp"):
        meshes.load_visual_model(robot.model, robot.urdf_path, package_dirs=robot.package_dirs)
