"""Replay recording without a browser: lazy import, colour map, frames, HTML content, errors, CLI."""
from __future__ import annotations

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from _content import assert_replay

import hydropin as hp
import hydropin.apps.paper.replays

pytest.importorskip("meshcat")

from hydropin.viz import VizError, colormap, scene
from hydropin.viz.testing import synthetic_trajectory


@pytest.fixture(scope="module")
def paper():
    return hp.load_robot("paper_2dof")


@pytest.fixture(scope="module")
def paper_traj(paper):
    return synthetic_trajectory(paper, duration=2.0)


def _commands(html: str) -> list[dict]:
    import umsgpack

    m = re.search(r"var hydropin_commands = (\[.*?\]);\n", html, re.S)
    assert m, "recorded HTML has no embedded command list"
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(m.group(1))]


# ------------------------------------------------------------------------------------ import
def test_import_does_not_load_meshcat():
    code = "import sys, hydropin, hydropin.viz; print('meshcat' in sys.modules, 'matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


# ------------------------------------------------------------------------------------ colour map
def test_colormap_ends_and_clipping():
    rgb = colormap.rgb_from_pressure([-1e6, 0.0, 7e6, 9e6], 0.0, 7e6)
    np.testing.assert_allclose(rgb[0], colormap.PLASMA_STOPS[0])
    np.testing.assert_allclose(rgb[1], colormap.PLASMA_STOPS[0])
    np.testing.assert_allclose(rgb[2], colormap.PLASMA_STOPS[-1])
    np.testing.assert_allclose(rgb[3], colormap.PLASMA_STOPS[-1])


def test_colormap_luminance_increases_with_pressure():
    p = np.linspace(1e5, 20e6, 200)
    rgb = colormap.rgb_from_pressure(p, 1e5, 20e6)
    lum = rgb @ np.array([0.2126, 0.7152, 0.0722])
    assert np.all(np.diff(lum) > 0)


def test_colormap_matches_matplotlib():
    mpl = pytest.importorskip("matplotlib")
    s = np.linspace(0, 1, 33)
    ref = mpl.colormaps["plasma"](s)[:, :3]
    np.testing.assert_allclose(colormap.rgb_from_pressure(s, 0.0, 1.0), ref, atol=0.03)


def test_colormap_rejects_inverted_scale():
    with pytest.raises(VizError, match="supply_pressure.*must exceed"):
        colormap.rgb_from_pressure(1.0, 2e6, 1e6)


# ------------------------------------------------------------------------------------ frames
def test_frames_count_speed_and_last_sample(paper, paper_traj):
    view = scene.robot_view(paper)
    f = scene.sample_frames(view, paper_traj, fps=30, speed=1.0)
    assert f.q.shape == (61, paper.nq)
    np.testing.assert_allclose(f.t[[0, -1]], [0.0, 2.0])
    slow = scene.sample_frames(view, paper_traj, fps=30, speed=0.5)
    assert slow.q.shape[0] == 121 and slow.key[-1] == pytest.approx(120.0)
    odd = scene.sample_frames(view, paper_traj, fps=7, speed=1.0)  # 2 s * 7 = 14 frames + last
    assert odd.t[-1] == pytest.approx(2.0) and odd.key[-1] == pytest.approx(14.0)


def test_frames_interpolate_the_trajectory(paper, paper_traj, rng):
    view = scene.robot_view(paper)
    f = scene.sample_frames(view, paper_traj, fps=25)
    for k in rng.integers(0, len(f.t), 5):
        for j in range(paper.nq):
            assert f.q[k, j] == pytest.approx(np.interp(f.t[k], paper_traj.t, paper_traj.q[:, j]))
        assert f.p_cap[k, 1] == pytest.approx(np.interp(f.t[k], paper_traj.t, paper_traj.p_cap[:, 1]))


def test_piston_follows_x(paper, paper_traj):
    """The cap-chamber segment length is d0 + k (x + L/2) - piston/2 - d0: linear in x."""
    from hydropin.viz import recorder

    view = scene.robot_view(paper)
    frames = scene.sample_frames(view, paper_traj, fps=30)
    vis = recorder.recording_visualizer()
    scene.build_scene(vis, view, frames)
    anim = [c for c in vis.window.commands() if b"set_animation" in c]
    import umsgpack

    clips = {a["path"]: a["clip"] for a in umsgpack.unpackb(anim[0])["animations"]}
    cap = clips["/meshcat/hydropin/cylinders/cyl1/cap"]
    scale = next(t for t in cap["tracks"] if t["name"] == ".scale")
    length = np.array([k["value"][1] for k in scale["keys"]])
    x = frames.x[:, 0]
    slope, icpt = np.polyfit(x, length, 1)
    assert slope > 0.5  # k > 0.5: the barrel is at least half the stroke
    np.testing.assert_allclose(length, slope * x + icpt, atol=1e-9)


# ------------------------------------------------------------------------------------ recording
def test_record_size_and_self_contained(paper, paper_traj, tmp_path):
    path = hp.viz.record(paper, paper_traj, tmp_path / "sub" / "r.html", fps=30)
    size = path.stat().st_size
    assert size <= 1.5e6, f"2-DOF 2 s 30 fps recording is {size / 1e6:.2f} MB > 1.5 MB"
    html = path.read_text()
    assert "<script src" not in html and "<link" not in html  # nothing fetched from elsewhere
    assert "MeshCat.Viewer" in html and "window.hydropin_ready = true" in html


def test_record_commands_objects_first_animation_last(paper, paper_traj, tmp_path):
    html = hp.viz.record(paper, paper_traj, tmp_path / "r.html", forces=True).read_text()
    cmds = _commands(html)
    kinds = [c["type"] for c in cmds]
    assert kinds[-1] == "set_animation" and kinds.count("set_animation") == 1
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    for name in ("cyl1", "cyl2"):
        for part in ("cap", "head", "piston", "rod", "gland", "force/head"):
            assert f"/meshcat/hydropin/cylinders/{name}/{part}" in paths
    for g in ("pedestal_0", "link1_0", "link2_0", "tip_0"):
        assert f"/meshcat/hydropin/robot/{g}" in paths
    anim = cmds[-1]["animations"]
    assert {len(k["keys"]) for a in anim for k in a["clip"]["tracks"]} == {61}
    colour_tracks = [a for a in anim if a["clip"]["tracks"][0]["name"] == ".material.color"]
    assert len(colour_tracks) == 4  # cap and head of two cylinders
    camera = [c for c in cmds if c["path"] == "/Cameras/default/rotated/<object>" and c["property"] == "position"]
    assert camera and np.linalg.norm(camera[0]["value"]) < 5.0  # framed on a ~1 m arm, not meshcat's default


def test_colour_track_values_follow_pressure(paper, paper_traj, tmp_path):
    html = hp.viz.record(paper, paper_traj, tmp_path / "r.html").read_text()
    anim = _commands(html)[-1]["animations"]
    by_path = {a["path"]: a["clip"]["tracks"][0] for a in anim}
    cap = np.array([k["value"] for k in by_path["/meshcat/hydropin/cylinders/cyl1/cap/<object>"]["keys"]])
    head = np.array([k["value"] for k in by_path["/meshcat/hydropin/cylinders/cyl1/head/<object>"]["keys"]])
    np.testing.assert_allclose(cap[0], colormap.PLASMA_STOPS[0], atol=1e-6)  # tank at t = 0
    np.testing.assert_allclose(cap[-1], colormap.PLASMA_STOPS[-1], atol=1e-6)  # supply at the end
    np.testing.assert_allclose(head[0], colormap.PLASMA_STOPS[-1], atol=1e-6)


def test_record_real_simulation(paper, tmp_path):
    traj = hp.simulate(paper, paper.rest_state(), duration=0.05, inputs=hp.inputs.sine(1e-3, 20.0))
    saved = hp.Trajectory.load(traj.save(tmp_path / "t.npz"))
    path = hp.viz.record(paper, saved, tmp_path / "sim.html", fps=60, speed=0.1)
    assert_replay(path)


def test_still_drawing_of_a_design(paper, tmp_path):
    design = paper.replace_cylinder("cyl1", rod_point=(0.28, 0.0, 0.0))
    path = hp.viz.draw(design, path=tmp_path / "still.html")
    cmds = _commands(path.read_text())
    assert all(c["type"] != "set_animation" for c in cmds)
    html = hp.viz.draw(paper, q=np.array([0.3, -0.5]))
    assert "MeshCat.Viewer" in html


# ------------------------------------------------------------------------------------ errors
def test_error_trajectory_of_another_robot(paper, tmp_path):
    other = hp.load_robot("arm_1dof")
    traj = synthetic_trajectory(other)
    with pytest.raises(VizError, match="saved for robot 'arm_1dof'.*'paper_2dof'"):
        hp.viz.record(paper, traj, tmp_path / "x.html")


def test_error_same_name_other_model(paper, paper_traj, tmp_path):
    import dataclasses

    traj = dataclasses.replace(paper_traj, robot_fingerprint="0123456789abcdef")
    with pytest.raises(VizError, match="different model"):
        hp.viz.record(paper, traj, tmp_path / "x.html")


def test_error_empty_trajectory(paper, paper_traj, tmp_path):
    import dataclasses

    empty = dataclasses.replace(
        paper_traj, **{k: getattr(paper_traj, k)[:0] for k in ("t", "q", "x", "p_cap", "p_head", "force")}
    )
    with pytest.raises(VizError, match="empty"):
        hp.viz.record(paper, empty, tmp_path / "x.html")


@pytest.mark.parametrize("fps,speed,match", [(0, 1, "fps"), (30, -1, "speed"), (float("nan"), 1, "fps")])
def test_error_bad_options(paper, paper_traj, tmp_path, fps, speed, match):
    with pytest.raises(VizError, match=match):
        hp.viz.record(paper, paper_traj, tmp_path / "x.html", fps=fps, speed=speed)


def test_error_missing_mesh(tmp_path):
    src = hp.bundled_robots()["arm_1dof"]
    text = src.read_text()
    mesh = '<geometry><mesh filename="package://nowhere_description/meshes/missing.stl"/></geometry>'
    text = re.sub(r"<geometry>\s*<box[^>]*/>\s*</geometry>", mesh, text, count=1)
    assert "missing.stl" in text
    urdf = tmp_path / "arm_missing_mesh.urdf"
    urdf.write_text(text)
    robot = hp.load_robot(urdf)
    with pytest.raises(VizError, match="missing.stl"):
        hp.viz.draw(robot, path=tmp_path / "x.html")


def test_error_not_a_robot(tmp_path, paper_traj):
    with pytest.raises(VizError, match="hydropin.Robot"):
        hp.viz.record(object(), paper_traj, tmp_path / "x.html")


# ------------------------------------------------------------------------------------ CLI
def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "hydropin.apps.replay_cli", *map(str, args)],
                          capture_output=True, text=True, timeout=120, **kw)


def test_cli_html(paper_traj, tmp_path):
    f = paper_traj.save(tmp_path / "t.npz")
    r = _cli(f, "--html", tmp_path / "out.html", "--fps", 20, "--speed", 0.5, "--forces")
    assert r.returncode == 0, r.stderr
    assert_replay(tmp_path / "out.html")
    assert "wrote" in r.stdout


def test_cli_errors(paper_traj, tmp_path):
    f = paper_traj.save(tmp_path / "t.npz")
    r = _cli(f)
    assert r.returncode == 2 and "nothing to do" in r.stderr
    r = _cli(f, "--html", tmp_path / "o.html", "--robot", "arm_1dof")   # run failures: exit 1
    assert r.returncode == 1 and "saved for robot 'paper_2dof'" in r.stderr
    r = _cli(tmp_path / "missing.npz", "--html", tmp_path / "o.html")
    assert r.returncode == 1 and "does not exist" in r.stderr


def test_paper_section_writes_linked_replays(paper, paper_traj, tmp_path):
    from types import SimpleNamespace

    runs = [SimpleNamespace(key="fig3", title="Fig. 3", trajectories={"casimir": paper_traj, "pressure": paper_traj}),
            SimpleNamespace(key="table2", title="Table II", trajectories={"pressure": paper_traj})]
    lines = hydropin.apps.paper.replays.paper_section(paper, runs, tmp_path, {"quiet": True}, playback=4.0)
    assert lines[0] == "## Replays"
    for key in ("fig3", "table2"):
        assert_replay(tmp_path / f"replay_{key}.html")
        assert any(f"(replay_{key}.html)" in ln and "0.5x" in ln for ln in lines)


def test_hydropin_cli_wires_replay(paper_traj, tmp_path):
    from hydropin.apps import cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, __import__("argparse")._SubParsersAction))
    assert "replay" in sub.choices  # wired with hydropin.apps.replay_cli.add_arguments / run
    from hydropin.apps import replay_cli as viz_cli

    # hydropin's wrapper checks the usage (exit 2), then calls viz_cli.run
    assert sub.choices["replay"].get_default("func") is cli._cmd_replay and callable(viz_cli.run)
    f = paper_traj.save(tmp_path / "t.npz")
    r = subprocess.run([sys.executable, "-m", "hydropin", "replay", str(f), "--html", str(tmp_path / "o.html")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert_replay(tmp_path / "o.html")


def test_draw_designs_side_by_side(paper, tmp_path):
    design = paper.replace_cylinder("cyl1", rod_point=(0.3, 0.0, 0.0))
    path = hp.viz.draw({"nominal": paper, "optimised/1": design}, path=tmp_path / "cmp.html")
    cmds = _commands(path.read_text())
    roots = {c["path"]: c for c in cmds if c["type"] == "set_transform"}
    a = np.array(roots["/meshcat/hydropin/nominal"]["matrix"]).reshape(4, 4).T
    b = np.array(roots["/meshcat/hydropin/optimised_1"]["matrix"]).reshape(4, 4).T
    assert b[0, 3] - a[0, 3] > 0.9  # side by side along x, no overlap of ~1 m wide arms
    objs = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert "/meshcat/hydropin/optimised_1/cylinders/cyl1/rod" in objs
    with pytest.raises(VizError, match="empty"):
        hp.viz.draw({}, path=tmp_path / "none.html")


def test_quaternions_match_pinocchio(rng):
    import pinocchio as pin

    Rs = np.array([pin.exp3(rng.normal(size=3) * s) for s in (0.1, 1.0, 3.0) for _ in range(30)])
    Rs = np.concatenate([Rs, [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]])
    q = scene._quat_xyzw(Rs)
    for R, qk in zip(Rs, q):
        ref = pin.Quaternion(R).coeffs()  # [x, y, z, w]
        assert min(np.abs(qk - ref).max(), np.abs(qk + ref).max()) < 1e-12
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0)  # no sign flips between frames
