"""Replays draw the ground of a robot's contacts and turn a floating base (issue 24, D.18)."""

from __future__ import annotations

import meshcat  # noqa: E402,F401 -- in the viz extra: missing it is a failure
import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import hydropin as hp
from hydropin.viz import adapter, compose, recorder, sampling


def _paths(robot, traj=None):
    """The scene paths a recording of ``robot`` (a still drawing, or a replay of ``traj``) sets objects at."""
    view = adapter.robot_view(robot)
    if traj is None:
        frames = sampling.still_frames(view)
    else:
        view = adapter.with_planes(view, traj.stats.get("contact_planes"))
        frames = sampling.sample_frames(view, traj, fps=10)
    vis = recorder.recording_visualizer()
    compose.build_scenes(vis, [("", view, frames)])
    out = {}
    for blob in vis.window.commands():
        d = umsgpack.unpackb(blob)
        if d.get("type") == "set_object":
            out[d["path"]] = d
    return out, view


@pytest.mark.parametrize("normal,origin", [((0, 0, 1), (0, 0, -0.4)), ((0, 0.6, 0.8), (0.1, 0.0, -0.3)),
                                           ((1, 0, 0), (0.7, 0, 0))])
def test_the_plane_slab_lies_on_the_contact_plane(normal, origin, rng):
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    pts = rng.uniform(-0.5, 0.5, (50, 3))
    T, side = compose.plane_pose(n, np.asarray(origin, float), pts)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], n, atol=1e-12)   # the slab's z is the normal
    top = T[:3, 3] + 0.5 * compose.PLANE_THICKNESS * n
    assert abs(np.dot(top - np.asarray(origin, float), n)) < 1e-12   # its top face is the plane
    flat = pts - np.outer((pts - top) @ n, n)
    local = (flat - top) @ R[:, :2]
    assert np.all(np.abs(local) <= side / 2)   # wide enough for everything drawn


def test_a_robot_with_ground_contacts_gets_a_floor(paper):
    plain, _ = _paths(paper)
    assert not any("ground" in p for p in plain)
    grounded = paper.with_environment(hp.environment.ground(["link2"], height=-0.6))
    paths, view = _paths(grounded)
    assert len(view.planes) == 1 and [p for p in paths if p.endswith("/ground_0")]
    twice = grounded.with_environment(hp.environment.ground(["link1"], height=-0.6))
    assert len(adapter.robot_view(twice).planes) == 1   # one plane, however many contacts


def test_a_run_with_an_environment_replays_its_floor(paper, tmp_path):
    env = hp.environment.ground(["link2"], height=-0.6)
    tr = hp.simulate(paper, paper.rest_state(), 0.01, None, environment=env, t_eval=np.linspace(0, 0.01, 3),
                     warn=False)
    assert tr.stats["contact_planes"] == [[[0.0, 0.0, 1.0], [0.0, 0.0, -0.6]]]
    loaded = hp.Trajectory.load(tr.save(tmp_path / "run.npz"))
    paths, _ = _paths(paper, loaded)
    assert [p for p in paths if p.endswith("/ground_0")]


def test_a_floating_base_turns_in_the_replay():
    """The base's quaternion reaches the drawing: every visual turns with the base."""
    try:
        hyq_floating = hp.load_robot("hyq_floating")
    except hp.errors.HydropinError:
        pytest.skip("example-robot-data is not installed")
    view = adapter.robot_view(hyq_floating)
    q0 = hyq_floating.q_nominal.copy()
    q1 = q0.copy()
    rot = pin.Quaternion(pin.rpy.rpyToMatrix(0.3, -0.2, 1.1))
    q1[3:7] = rot.coeffs()
    frames = sampling.still_frames(view, q0)
    turned = sampling.still_frames(view, q1)
    from hydropin.viz.poses import compute_poses

    a, b = compute_poses(view, frames).geom[0], compute_poses(view, turned).geom[0]
    R = rot.matrix()
    for Ta, Tb in zip(a, b):   # Tb = base(q1) base(q0)^-1 Ta
        expected = R @ (Ta[:3, 3] - q0[:3]) + q0[:3]
        np.testing.assert_allclose(Tb[:3, 3], expected, atol=1e-9)
        np.testing.assert_allclose(Tb[:3, :3], R @ Ta[:3, :3], atol=1e-9)
