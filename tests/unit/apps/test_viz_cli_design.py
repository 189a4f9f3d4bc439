"""`hydropin replay`: errors through hydropin's one handler, early output checks, frame cap, ports,
and design-variant trajectories replayed with the variant's attachments."""
from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

import hydropin as hp
from hydropin.apps import cli

pytest.importorskip("meshcat")
from hydropin.viz import VizError, sampling, scene
from hydropin.viz.testing import synthetic_trajectory

UNWRITABLE = "/proc/hydropin-test"  # /proc refuses new files even for root


@pytest.fixture(scope="module")
def paper():
    return hp.load_robot("paper_2dof")


@pytest.fixture(scope="module")
def variant(paper):
    base = np.asarray(paper.cylinders[0].base_point, dtype=float)
    return paper.replace_cylinder(0, base_point=base + np.array([0.05, -0.04, 0.0]))


@pytest.fixture(scope="module")
def traj_file(paper, tmp_path_factory):
    return synthetic_trajectory(paper, duration=0.5, n=26).save(tmp_path_factory.mktemp("t") / "t.npz")


def _run(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr().err.strip().splitlines()


def _one_error_line(code, err, *needles, expected=1):
    assert code == expected, err       # 1: the command failed, 2: usage error
    assert len(err) == 1 and err[0].startswith("hydropin: error: "), err  # same prefix as every command
    for n in needles:
        assert n in err[0], err


# ------------------------------------------------------------------------------- CLI errors
def test_replay_errors_use_hydropin_prefix(traj_file, capsys):
    _one_error_line(*_run(["replay", str(traj_file)], capsys), "nothing to do", expected=2)
    _one_error_line(*_run(["replay", str(traj_file), "--html", "o.html", "--robot", "arm_1dof"], capsys),
                    "saved for robot 'paper_2dof'")


def test_run_raises_instead_of_printing(traj_file):
    import argparse

    from hydropin.apps import replay_cli as viz_cli

    args = viz_cli.add_arguments(argparse.ArgumentParser()).parse_args([str(traj_file)])
    with pytest.raises(VizError, match="nothing to do"):
        viz_cli.run(args)


def test_huge_fps_is_capped_with_a_clear_error(traj_file, tmp_path, capsys):
    out = tmp_path / "o.html"
    code, err = _run(["replay", str(traj_file), "--html", str(out), "--fps", "1e9"], capsys)
    _one_error_line(code, err, "frames", str(scene.MAX_FRAMES), "--fps")
    assert not out.exists()


def test_frame_cap_in_the_api(paper, tmp_path):
    traj = synthetic_trajectory(paper, duration=0.5, n=26)
    view = scene.robot_view(paper)
    fps_at_cap = scene.MAX_FRAMES / 0.5
    assert len(scene.sample_frames(view, traj, fps=fps_at_cap / 100).t) == scene.MAX_FRAMES // 100 + 1
    with pytest.raises(VizError, match="more than the limit"):
        scene.sample_frames(view, traj, fps=fps_at_cap * 1.01)


@pytest.mark.parametrize("value", ["99999", "-1", "http"])
def test_bad_port_is_rejected(traj_file, value, capsys):
    with pytest.raises(SystemExit) as ex:
        cli.main(["replay", str(traj_file), "--serve", "--port", value])
    assert ex.value.code == 2 and "argument --port" in capsys.readouterr().err


def test_port_zero_means_automatic():
    from hydropin.apps import replay_cli as viz_cli
    from hydropin.viz.server import LiveViewer

    assert viz_cli._port("0") is None and viz_cli._port("8123") == 8123
    with pytest.raises(hp.viz.ViewerServerError, match="1..65535"):
        LiveViewer(port=99999)
    assert LiveViewer(port=0)._port_request is None


def test_unwritable_html_fails_before_loading(tmp_path, capsys):
    # the trajectory does not even exist: the output path is checked first
    code, err = _run(["replay", str(tmp_path / "missing.npz"), "--html", f"{UNWRITABLE}/o.html"], capsys)
    _one_error_line(code, err, "/proc/hydropin-test/o.html", "--html")
    code, err = _run(["replay", str(tmp_path / "missing.npz"), "--html", str(tmp_path)], capsys)
    _one_error_line(code, err, "is a folder")


def test_record_checks_the_path_before_recording(paper, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("scene recorded before the output path was checked")

    monkeypatch.setattr(sampling, "sample_frames", boom)  # where hp.viz.record looks it up
    with pytest.raises(VizError, match=r"--html \(replay HTML\) file .*cannot write into folder"):
        hp.viz.record(paper, synthetic_trajectory(paper, n=5), f"{UNWRITABLE}/x.html")


def test_module_entry_point_is_hydropin_replay(traj_file):
    r = subprocess.run([sys.executable, "-m", "hydropin.apps.replay_cli", str(traj_file)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == "hydropin: error: replay: nothing to do: pass --html OUT.html and/or --serve"


# ------------------------------------------------------------------------------- design variants
def _cylinder_track(html_path, name="cyl1"):
    """Decoded recorded commands that draw cylinder ``name`` (objects, transforms, animation tracks)."""
    import base64
    import json
    import re

    import umsgpack

    text = html_path.read_text()
    cmds = [umsgpack.unpackb(base64.b64decode(c))
            for c in json.loads(re.search(r"var hydropin_commands = (\[.*?\]);", text).group(1))]
    return [_no_uuid(c) for c in cmds if f"cylinders/{name}" in repr(c)]


def _no_uuid(obj):
    """Drop three.js uuids (fresh in every recording) so equal drawings compare equal."""
    if isinstance(obj, dict):
        return {k: _no_uuid(v) for k, v in obj.items() if k not in ("uuid", "geometry", "material")
                or not isinstance(v, str)}
    if isinstance(obj, list):
        return [_no_uuid(v) for v in obj]
    return obj


def test_variant_trajectory_replays_with_the_variants_attachments(paper, variant, tmp_path):
    assert (scene.robot_view(variant).cylinders[0].base_point.tolist()
            != scene.robot_view(paper).cylinders[0].base_point.tolist())
    traj = synthetic_trajectory(variant, duration=0.5, n=26)
    assert traj.design_fingerprint and traj.robot_fingerprint == synthetic_trajectory(paper, n=2).robot_fingerprint
    name = paper.cylinders[0].name
    on_nominal = hp.viz.record(paper, traj, tmp_path / "nominal_robot.html")  # robot loaded by name
    on_variant = hp.viz.record(variant, traj, tmp_path / "variant_robot.html")
    legacy = dataclasses.replace(traj, design_fingerprint="", design={})  # no design data: nominal drawing
    drawn_nominal = hp.viz.record(paper, legacy, tmp_path / "legacy.html")
    a, b, c = (_cylinder_track(p, name) for p in (on_nominal, on_variant, drawn_nominal))
    assert a and a == b  # the variant was rebuilt from the saved cylinder table
    assert a != c  # and differs where the cylinder is drawn
    # the scene resolves to the variant's attachment point
    assert np.allclose(scene.robot_view(scene.robot_for_replay(paper, traj)).cylinders[0].base_point,
                       scene.robot_view(variant).cylinders[0].base_point)
    assert scene.robot_for_replay(paper, synthetic_trajectory(paper, n=2)) is paper


def test_variant_trajectory_file_through_the_cli(paper, variant, tmp_path, capsys):
    f = synthetic_trajectory(variant, duration=0.5, n=26).save(tmp_path / "variant.npz")
    assert cli.main(["replay", str(f), "--html", str(tmp_path / "cli.html")]) == 0
    direct = hp.viz.record(variant, hp.Trajectory.load(f), tmp_path / "direct.html")
    name = paper.cylinders[0].name
    assert _cylinder_track(tmp_path / "cli.html", name) == _cylinder_track(direct, name)


def test_structural_mismatch_stays_a_clear_error(paper, variant, tmp_path):
    traj = synthetic_trajectory(variant, n=5)
    other = dataclasses.replace(traj, robot_fingerprint="0123456789abcdef")
    with pytest.raises(VizError, match="different model"):
        hp.viz.record(paper, other, tmp_path / "x.html")
    renamed = dataclasses.replace(traj, robot_name="arm_1dof")
    with pytest.raises(VizError, match="saved for robot 'arm_1dof'"):
        hp.viz.record(paper, renamed, tmp_path / "x.html")
    arm = hp.load_robot("arm_1dof")
    with pytest.raises(VizError, match="arm_1dof"):
        hp.viz.record(arm, traj, tmp_path / "x.html")
