"""Hostile and careless inputs to the viewer (issue 9: items 1, 8, 12, 17).

One group per class of defect, each with several variants:

* user names (robot, cylinders, links, titles) in the recorded HTML never become markup or script
  (``</script>``, ``<img onerror>``, quotes, ``<!--``, U+2028), checked by parsing the page and,
  in headless Chromium, by payloads that would set ``window.__pwned`` or ``document.title``;
* mesh and texture references are confined to the URDF's folder and package folders
  (``package://../..``, absolute paths, ``file://``, relative ``..``, symlinks out of the package);
* the live server refuses foreign Host and Origin headers (DNS rebinding) and keeps its zmq
  command socket away from other local users;
* ``hydropin replay`` of a damaged trajectory (NaN pressures, malformed design table, odd
  dtypes, a robot name that is a path) prints one ``hydropin: error:`` line, never a traceback.
"""
from __future__ import annotations

import base64
import dataclasses
import html
import json
import os
import re
import socket
import stat
import struct
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from _content import assert_replay

import hydropin as hp
import hydropin.apps.paper.replays

pytest.importorskip("meshcat")
from hydropin.viz import VizError, recorder, scene
from hydropin.viz.testing import require_browser, synthetic_trajectory

REPO = Path(__file__).resolve().parents[2]
PAPER_URDF = REPO / "hydropin" / "robots" / "paper_2dof.urdf"

#: Names that would break out of a <script>, an attribute or element text if written unescaped.
#: Each payload, if it ran, would set window.__pwned or change document.title.
HOSTILE = {
    "script_close": {
        "robot": 'r</script><script>window.__pwned=1;document.title="pwned"</script>',
        "cyl1": "c</SCRIPT ><script>window.__pwned=11</script>",
        "cyl2": "<img src=x onerror=\"window.__pwned=12\">",
        "link1": "l</script><img src=x onerror=window.__pwned=13>",
    },
    "img_onerror": {
        "robot": "<img src=x onerror=\"window.__pwned=2;document.title='pwned'\">",
        "cyl1": "<svg onload=window.__pwned=21>",
        "cyl2": "b\"><img src=x onerror=window.__pwned=22>",
        "link1": "<iframe srcdoc='<script>parent.__pwned=23</script>'>",
    },
    "quotes_comment_u2028": {
        "robot": "q\"uo'te`s <!-- <script>window.__pwned=3</script> -->",
        "cyl1": "line\u2028sep\u2029arator</script>",
        "cyl2": "&lt;amp&amp; \\\" \\u003c <!--",
        "link1": "]]></title><script>document.title='pwned'</script>",
    },
}


def _xml_attr(text: str) -> str:
    return html.escape(text, quote=True)  # &lt; &gt; &amp; &quot; &#x27; are valid XML too


def hostile_urdf(folder: Path, names: dict, *, mesh: str | None = None) -> Path:
    """paper_2dof's URDF with the robot, both cylinders and link1 renamed (and an optional mesh on link2)."""
    text = PAPER_URDF.read_text(encoding="utf-8")
    text = text.replace('<robot name="paper_2dof"', f'<robot name="{_xml_attr(names["robot"])}"')
    for key in ("cyl1", "cyl2"):
        text = text.replace(f'name="{key}"', f'name="{_xml_attr(names[key])}"')
    text = text.replace('"link1"', f'"{_xml_attr(names["link1"])}"')
    if mesh is not None:
        text = text.replace(
            '<material name="link_blue"/>\n    </visual>',
            '<material name="link_blue"/>\n    </visual>\n    <visual><geometry>'
            f'<mesh filename="{_xml_attr(mesh)}"/></geometry></visual>', 1)
        assert mesh in html.unescape(text)
    path = folder / "robot.urdf"
    path.write_text(text, encoding="utf-8")
    return path


class _Page(HTMLParser):
    """What an HTML parser makes of the page: elements, script bodies, title and legend text."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags, self.scripts, self.attrs = [], [], []
        self.title = self.legend = ""
        self._stack = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [k for k, _ in attrs]
        self._stack.append((tag, dict(attrs).get("id")))
        if tag == "script":
            self.scripts.append("")

    def handle_endtag(self, tag):
        while self._stack:
            if self._stack.pop()[0] == tag:
                break

    def handle_data(self, data):
        if not self._stack:
            return
        tag, _ = self._stack[-1]
        if tag == "script":
            self.scripts[-1] += data
        elif tag == "title":
            self.title += data
        if any(i == "hydropin-legend" for _, i in self._stack):
            self.legend += data


def _parse(text: str) -> _Page:
    p = _Page()
    p.feed(text)
    p.close()
    return p


def _info(page: _Page) -> dict:
    m = re.search(r"window\.hydropin_info = (\{.*?\});\n", page.scripts[-1], re.S)
    assert m, "no hydropin_info in the last script"
    return json.loads(m.group(1))


@pytest.fixture(scope="module", params=sorted(HOSTILE))
def hostile(request, tmp_path_factory):
    names = HOSTILE[request.param]
    folder = tmp_path_factory.mktemp(request.param)
    robot = hp.load_robot(hostile_urdf(folder, names))
    assert robot.name == names["robot"] and robot.cylinder_names == [names["cyl1"], names["cyl2"]]
    traj = synthetic_trajectory(robot, duration=0.5, n=26)
    return names, robot, traj, folder


# ------------------------------------------------------------------ 1. names in the HTML
def test_script_json_round_trips_and_hides_markup(rng):
    alphabet = list("<>&/!-'\"`\\ \u2028\u2029scriptSCRIPT\u00e9\U0001f600")
    samples = ["".join(rng.choice(alphabet, size=int(rng.integers(0, 40)))) for _ in range(300)]
    samples += [s for names in HOSTILE.values() for s in names.values()]
    for s in samples:
        obj = {"name": s, "list": [s, 1.5], s: s}
        text = recorder.script_json(obj)
        assert not set(text) & set("<>&\u2028\u2029"), text
        assert json.loads(text) == obj


def test_recorded_page_keeps_names_as_text(hostile, tmp_path):
    names, robot, traj, _ = hostile
    title = names["link1"] + " / " + names["cyl2"]
    path = hp.viz.record(robot, traj, tmp_path / "r.html", title=title)
    text = path.read_text(encoding="utf-8")
    page = _parse(text)
    # exactly the page's own elements: two scripts (viewer, replay), no injected tags or handlers
    assert page.tags.count("script") == 2, page.tags
    assert not {"img", "svg", "iframe"} & set(page.tags)
    assert not [a for a in page.attrs if a.startswith("on")]
    assert page.title == title  # shown as text, exactly
    assert page.legend.startswith(names["robot"])
    info = _info(page)
    assert info["robot"] == names["robot"]
    assert {names["cyl1"], names["cyl2"]} <= set(info["cylinders"])
    # nothing in the replay script can end it early or open a comment/escape state
    tail = page.scripts[-1]
    assert not re.search(r"</script|<!--|-->|\u2028|\u2029", tail, re.I)


def _commands(path: Path) -> list[dict]:
    import umsgpack

    page = _parse(path.read_text(encoding="utf-8"))
    m = re.search(r"var hydropin_commands = (\[.*?\]);\n", page.scripts[-1], re.S)
    return [umsgpack.unpackb(base64.b64decode(c)) for c in json.loads(m.group(1))]


def test_scene_paths_keep_names_as_one_segment(hostile, tmp_path):
    names, robot, traj, _ = hostile
    paths = {c.get("path", "") for c in _commands(hp.viz.record(robot, traj, tmp_path / "r.html"))}
    for key in ("cyl1", "cyl2"):
        seg = scene.path_segment(names[key])
        assert "/" not in seg
        assert f"/meshcat/hydropin/cylinders/{seg}" in paths, (seg, sorted(paths)[:5])


def test_still_drawing_and_replays_escape_names(hostile, tmp_path):
    names, robot, traj, _ = hostile
    text = hp.viz.draw(robot)
    page = _parse(text)
    assert page.tags.count("script") == 2 and "img" not in page.tags
    assert page.legend.startswith(names["robot"])
    (out,) = hp.viz.write_replays({names["cyl1"]: (robot, traj)}, tmp_path / "many")
    assert out.parent == tmp_path / "many" and "/" not in out.name and "<" not in out.name
    page = _parse(out.read_text(encoding="utf-8"))
    assert page.title == f"hydropin replay: {names['cyl1']}" and "img" not in page.tags


@pytest.mark.parametrize("name", ["a/b", "<object>", "", "x/../../y"])
def test_path_segment_variants(name):
    seg = scene.path_segment(name)
    assert seg and "/" not in seg and seg != "<object>"
    taken = set()
    assert scene.path_segment(name, taken) == seg
    assert scene.path_segment(name, taken) != seg  # a repeat gets its own node


# ------------------------------------------------------------------ 12. mesh confinement
def _stl(path: Path, size: float = 0.1) -> Path:
    tri = np.array([[0, 0, 0], [size, 0, 0], [0, size, 0]], dtype=np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", 1) + struct.pack("<12fH", 0, 0, 1, *tri.ravel(), 0))
    return path


#: A one-triangle Collada file whose material texture is ``{texture}``.
_DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_images><image id="tex"><init_from>{texture}</init_from></image></library_images>
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="9">0 0 0 0.1 0 0 0 0.1 0</float_array>
      <technique_common><accessor source="#pa" count="3" stride="3">
        <param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/>
      </accessor></technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="1"><input semantic="VERTEX" source="#v" offset="0"/><p>0 1 2</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n">
    <instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


@pytest.fixture()
def tree(tmp_path):
    """pkgroot/mypkg/meshes/ok.stl (inside), outside/secret.stl and outside/id_rsa (outside), robot/."""
    pkg = tmp_path / "pkgroot"
    _stl(pkg / "mypkg" / "meshes" / "ok.stl")
    _stl(tmp_path / "outside" / "secret.stl", 0.2)
    (tmp_path / "outside" / "id_rsa").write_text("PRIVATE KEY")
    (tmp_path / "outside" / "tex.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "robot").mkdir()
    return tmp_path


def _load(tree, mesh, names=None):
    urdf = hostile_urdf(tree / "robot", names or {"robot": "paper_2dof", "cyl1": "cyl1", "cyl2": "cyl2",
                                                   "link1": "link1"}, mesh=mesh)
    return hp.load_robot(urdf, package_dirs=[str(tree / "pkgroot")])


def test_mesh_inside_the_package_is_embedded(tree, tmp_path):
    robot = _load(tree, "package://mypkg/meshes/ok.stl")
    view = scene.robot_view(robot)
    assert any(g.meshPath.endswith("ok.stl") for g in view.visual_model.geometryObjects)
    out = hp.viz.record(robot, synthetic_trajectory(robot, duration=0.2, n=5), tmp_path / "ok.html")
    assert_replay(out)


@pytest.mark.parametrize("mesh", [
    "package://mypkg/../../outside/secret.stl",
    "package://../outside/secret.stl",
    "package://mypkg/meshes/../../../outside/secret.stl",
    "{tree}/outside/secret.stl",
    "file://{tree}/outside/secret.stl",
    "../outside/secret.stl",
])
def test_mesh_outside_the_package_is_refused(tree, mesh):
    mesh = mesh.format(tree=tree)
    robot = _load(tree, mesh)
    with pytest.raises(VizError, match=r"secret\.stl.*outside the URDF's folder and package folders"):
        scene.robot_view(robot)


def test_symlink_out_of_the_package_is_refused(tree):
    link = tree / "pkgroot" / "mypkg" / "meshes" / "link.stl"
    link.symlink_to(tree / "outside" / "secret.stl")
    robot = _load(tree, "package://mypkg/meshes/link.stl")
    with pytest.raises(VizError, match=r"link\.stl.*resolves to .*secret\.stl.*outside"):
        scene.robot_view(robot)


@pytest.mark.parametrize("texture, match", [
    ("../../../outside/tex.png", r"texture '\.\./\.\./\.\./outside/tex\.png'.*outside"),
    ("{tree}/outside/tex.png", r"texture .*tex\.png.*outside"),
    ("file://{tree}/outside/id_rsa", r"texture .*id_rsa.*outside"),
    ("ok.stl", r"texture 'ok\.stl'.*not an image file"),
])
def test_dae_texture_outside_the_package_is_refused(tree, texture, match):
    dae = tree / "pkgroot" / "mypkg" / "meshes" / "m.dae"
    dae.write_text(_DAE.format(texture=texture.format(tree=tree)))
    robot = _load(tree, "package://mypkg/meshes/m.dae")
    with pytest.raises(VizError, match=match):
        scene.robot_view(robot)


def test_broken_dae_is_a_clear_error(tree):
    dae = tree / "pkgroot" / "mypkg" / "meshes" / "bad.dae"
    dae.write_text("<COLLADA><unclosed>")
    robot = _load(tree, "package://mypkg/meshes/bad.dae")
    with pytest.raises(VizError, match=r"bad\.dae") as err:
        scene.robot_view(robot)
    assert "\n" not in str(err.value)  # Pinocchio's multi-line text is kept on one line


def test_dae_texture_inside_the_package_is_embedded(tree, tmp_path):
    (tree / "pkgroot" / "mypkg" / "meshes" / "t.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    dae = tree / "pkgroot" / "mypkg" / "meshes" / "m.dae"
    dae.write_text(_DAE.format(texture="t.png"))
    robot = _load(tree, "package://mypkg/meshes/m.dae")
    out = hp.viz.record(robot, synthetic_trajectory(robot, duration=0.2, n=5), tmp_path / "ok.html")
    resources = [c["object"]["object"].get("resources", {}) for c in _commands(out)
                 if c.get("type") == "set_object" and c["object"]["object"].get("format") == "dae"]
    assert resources == [{"t.png": "data:image/png;base64," + base64.b64encode(b"\x89PNG\r\n\x1a\n").decode()}]


# ------------------------------------------------------------------ 8. CLI: damaged trajectories
@pytest.fixture(scope="module")
def paper_traj():
    robot = hp.load_robot("paper_2dof")
    return synthetic_trajectory(robot, duration=0.5, n=26)


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "hydropin.apps.cli", "replay", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def _one_line(r, *needles):
    # 1: the run failed on the data (2 is kept for usage errors, as argparse's)
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hydropin: error: "), r.stderr
    for n in needles:
        assert re.search(n, lines[0]), (n, lines[0])


def _nan_from(a, start):
    a = np.array(a, dtype=float)
    a[start:] = np.nan
    return a


@pytest.mark.parametrize("field, change, needles", [
    ("p_cap", lambda t: np.full_like(t.p_cap, np.nan), [r"`p_cap`", r"t = 0 s", "26 of 26"]),
    ("p_head", lambda t: _nan_from(t.p_head, 13), [r"`p_head`", r"t = 0\.26 s", "13 of 26"]),
    ("x", lambda t: np.where(np.arange(2) == 1, np.inf, t.x), [r"`x`", r"cylinder 'cyl2'"]),
    ("q", lambda t: _nan_from(t.q, 20), [r"`q`", r"t = 0\.4 s"]),
    ("p_cap", lambda t: t.p_cap.astype(complex), [r"`p_cap`", "complex"]),
])
def test_cli_replay_of_nonfinite_or_odd_arrays(paper_traj, tmp_path, field, change, needles):
    f = dataclasses.replace(paper_traj, **{field: change(paper_traj)}).save(tmp_path / "bad.npz")
    _one_line(_cli(f, "--html", tmp_path / "o.html"), *needles)
    assert not (tmp_path / "o.html").exists()


def _design(paper_traj, edit):
    d = json.loads(json.dumps(paper_traj.design))
    return edit(d)


@pytest.mark.parametrize("edit, needles", [
    (lambda d: {**d, "cylinders": "x"}, [r"`cylinders`", "cyl1"]),
    (lambda d: {**d, "cylinders": [{"cap_area": 1e-3}]}, [r"`cylinders`", "cyl1"]),
    (lambda d: {**d, "cylinders": [{"name": "nope"}]}, [r"`cylinders`", "cyl1"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "cap_area": "big"}]}, [r"cap_area", "'big'"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "base_point": [0, 0]}]}, [r"base_point", "3 finite"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "stroke": None}]}, [r"stroke", "None"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "cap_area": True}]}, [r"cap_area", "True"]),
    (lambda d: {**d, "fluid": 5}, [r"`fluid`"]),
    (lambda d: {**d, "fluid": {"supply_pressure": "high"}}, [r"supply_pressure", "'high'"]),
    (lambda d: {**d, "fluid": {"bogus": 1.0}}, [r"bogus"]),
    (lambda d: {**d, "joint_damping": [1, 2, 3, 4, 5]}, [r"`joint_damping`", "2 numbers"]),
    (lambda d: {**d, "q_nominal": "abc"}, [r"`q_nominal`"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "cap_area": -1.0}]}, [r"cap_area", "-1"]),
    (lambda d: [1, 2], [r"malformed"]),
    (lambda d: {**d, "cylinders": [{**d["cylinders"][0], "stroke": 1e308}]}, [r"stroke", "plausible range"]),
])
def test_cli_replay_of_malformed_design_table(paper_traj, tmp_path, edit, needles):
    bad = dataclasses.replace(paper_traj, design=_design(paper_traj, edit), design_fingerprint="0" * 16)
    f = bad.save(tmp_path / "bad.npz")
    _one_line(_cli(f, "--html", tmp_path / "o.html"), *needles)


_ODD = [None, 5, "x", [1], {"a": 1}, True, 1e308, -1.0, [], {}, "../../etc/passwd"]


def test_replay_of_mutated_files_never_raises_a_non_hydropin_error(paper_traj, tmp_path, capsys):
    """Every metadata field, design field and array replaced by odd values: a result or one
    ``hydropin: error:`` line (in-process: any other exception fails the test with its traceback)."""
    from hydropin.apps import cli
    from hydropin.results.trajectory import ARRAYS

    src = paper_traj.save(tmp_path / "src.npz")
    with np.load(src, allow_pickle=False) as z:
        base = {k: z[k] for k in z.files}
    meta = json.loads(str(base["meta"]))
    cases = []
    for k in meta:
        cases += [({**meta, k: v}, {}) for v in _ODD]
    for k in ("cylinders", "fluid", "joint_damping", "q_nominal"):
        cases += [({**meta, "design_fingerprint": "f" * 16, "design": {**meta["design"], k: v}}, {}) for v in _ODD]
    for k in meta["design"]["cylinders"][0]:
        for v in _ODD:
            row = {**meta["design"]["cylinders"][0], k: v}
            cases.append(({**meta, "design_fingerprint": "f" * 16, "design": {**meta["design"], "cylinders": [row]}},
                          {}))
    n = base["t"].shape[0]
    for k in ARRAYS:
        a = base[k]
        for b in (a.astype(str), a.astype(complex), np.full(a.shape, np.nan), np.full(a.shape, 1e300),
                  np.zeros((n, 7))):
            cases.append((meta, {k: b}))
    f, out = tmp_path / "f.npz", tmp_path / "f.html"
    for m, arrays in cases:
        np.savez(f, **{**base, **arrays, "meta": np.array(json.dumps(m))})
        code = cli.main(["replay", str(f), "--html", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code in (0, 1), (m, arrays.keys())
        if code == 1:
            assert len(err) == 1 and err[0].startswith("hydropin: error: "), err
    assert len(cases) > 200


@pytest.mark.parametrize("name", ["../../etc/passwd", "/etc/hostname", "robots/paper_2dof.urdf", "x" * 300])
def test_cli_replay_never_loads_a_file_named_by_the_trajectory(paper_traj, tmp_path, name):
    # As an older file would be: no recorded source, only the (hostile) name.
    f = dataclasses.replace(paper_traj, robot_name=name, robot_source={}).save(tmp_path / "t.npz")
    r = subprocess.run([sys.executable, "-m", "hydropin.apps.cli", "replay", str(f), "--html", str(tmp_path /
    "o.html")],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    _one_line(r, "not a bundled robot", r"--robot")


@pytest.mark.parametrize("which", ["trajectory", "--robot", "--annotations"])
def test_cli_replay_names_a_folder_as_a_folder(paper_traj, tmp_path, which):
    f = paper_traj.save(tmp_path / "t.npz")
    args = {"trajectory": [tmp_path], "--robot": [f, "--robot", tmp_path],
            "--annotations": [f, "--annotations", tmp_path]}[which]
    _one_line(_cli(*args, "--html", tmp_path / "o.html"), f"{which} '{re.escape(str(tmp_path))}' is a folder; expected")


def test_paper_section_link_text_is_escaped(paper_traj, tmp_path):
    robot = hp.load_robot("paper_2dof")
    run = type("Run", (), {"key": "k", "title": "<img src=x onerror=alert(1)> [x](javascript:alert(1))",
                           "trajectories": {"pressure": paper_traj}})()
    lines = hydropin.apps.paper.replays.paper_section(robot, [run], tmp_path, {"quiet": True})
    (link,) = [ln for ln in lines if ln.startswith("- [")]
    assert "<img" not in link and "](javascript" not in link and "(replay_k.html)" in link


@pytest.mark.parametrize("value", ["nan", "-1", "inf", "x"])
def test_cli_serve_seconds_is_checked(paper_traj, tmp_path, value):
    f = paper_traj.save(tmp_path / "t.npz")
    r = _cli(f, "--serve", "--serve-seconds", value)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--serve-seconds" in r.stderr


def test_api_record_of_nan_pressures_names_the_column(paper_traj, tmp_path):
    robot = hp.load_robot("paper_2dof")
    bad = dataclasses.replace(paper_traj, p_cap=np.full_like(paper_traj.p_cap, np.nan))
    with pytest.raises(VizError, match=r"`p_cap` of robot 'paper_2dof' is NaN or inf for cylinder 'cyl1'"):
        hp.viz.record(robot, bad, tmp_path / "o.html")


# ------------------------------------------------------------------ 17. live server
@pytest.fixture(scope="module")
def live():
    robot = hp.load_robot("paper_2dof")
    with hp.viz.serve(quiet=True) as lv:
        lv.replay(robot, synthetic_trajectory(robot, duration=0.5, n=26))
        yield lv


def _request(port, path="/static/", *, host="", origin=None, websocket=False, http10=False):
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    if http10:
        conn._http_vsn, conn._http_vsn_str = 10, "HTTP/1.0"
    try:
        conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
        if host is not None:
            conn.putheader("Host", host or f"127.0.0.1:{port}")
        if origin is not None:
            conn.putheader("Origin", origin)
        if websocket:
            conn.putheader("Upgrade", "websocket")
            conn.putheader("Connection", "Upgrade")
            conn.putheader("Sec-WebSocket-Key", base64.b64encode(os.urandom(16)).decode())
            conn.putheader("Sec-WebSocket-Version", "13")
        conn.endheaders()
        return conn.getresponse().status
    finally:
        conn.close()


def test_server_accepts_its_own_names(live):
    port = live.port
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}"):
        assert _request(port, host=host) == 200, host
        assert _request(port, "/", host=host, websocket=True) == 101, host
    assert _request(port, "/", websocket=True, origin=f"http://127.0.0.1:{port}") == 101
    assert _request(port, "/", websocket=True, origin=f"http://localhost:{port}") == 101


@pytest.mark.parametrize("host", ["evil.com", "evil.com:{port}", "127.0.0.1.evil.com:{port}",
                                  "localhost.evil.com:{port}",
                                  "127.0.0.1:{other}", "127.0.0.1", "[::1]:{port}", "0.0.0.0:{port}"])
@pytest.mark.parametrize("path, websocket", [("/static/", False), ("/static/main.min.js", False), ("/", True)])
def test_server_refuses_foreign_host(live, host, path, websocket):
    host = host.format(port=live.port, other=live.port + 1)
    assert _request(live.port, path, host=host, websocket=websocket) == 403


@pytest.mark.parametrize("http10", [False, True])
def test_server_refuses_missing_host(live, http10):
    assert _request(live.port, "/static/", host=None, http10=http10) in (400, 403)


@pytest.mark.parametrize("origin", ["http://evil.com", "http://127.0.0.1.evil.com:{port}", "null",
                                    "https://127.0.0.1:{port}", "http://127.0.0.1:{other}", "file://"])
@pytest.mark.parametrize("path, websocket", [("/static/", False), ("/", True)])
def test_server_refuses_foreign_origin(live, origin, path, websocket):
    origin = origin.format(port=live.port, other=live.port + 1)
    assert _request(live.port, path, origin=origin, websocket=websocket) == 403


def test_zmq_socket_is_private(live):
    assert live.zmq_url.startswith("ipc://")
    sock = Path(live.zmq_url[len("ipc://"):])
    folder = sock.parent
    st = folder.stat()
    assert st.st_uid == os.getuid() and stat.S_IMODE(st.st_mode) == 0o700, oct(st.st_mode)
    assert stat.S_ISSOCK(sock.stat().st_mode) and stat.S_IMODE(sock.stat().st_mode) & 0o077 == 0
    # this user can connect ...
    with socket.socket(socket.AF_UNIX) as s:
        s.connect(str(sock))
    if os.geteuid() != 0:
        return  # cannot become another user; the modes above are what keeps them out
    # ... another local user cannot (forked child that drops to nobody; only socket calls, then _exit)
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            with socket.socket(socket.AF_UNIX) as s:
                s.connect(str(sock))
            os._exit(0)  # connected: the socket is open to other users
        except PermissionError:
            os._exit(13)
        except BaseException:  # noqa: BLE001
            os._exit(1)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 13, "another local user could reach the zmq socket"


def test_websocket_messages_do_not_reach_zmq(live, monkeypatch):
    """meshcat forwards a websocket message to the zmq socket as a captured image; ours drops it."""
    from hydropin.viz import server

    sent = []
    monkeypatch.setattr(server._LoopbackBridge, "send_image", lambda self, data: sent.append(data))
    server._WebSocketHandler.on_message(type("H", (), {"bridge": live._bridge})(), '{"data": "x,AAAA"}')
    assert sent == []


# ------------------------------------------------------------------ 1. in a real browser
_PAGE_STATE = """() => {
  const titles = [...document.querySelectorAll('.dg li.title')].map(e => e.textContent);
  return {pwned: window.__pwned === undefined ? null : String(window.__pwned), title: document.title,
          legend: (document.getElementById('hydropin-legend') || {}).textContent || null,
          handlers: document.querySelectorAll('[onerror],[onload],iframe,svg image').length,
          scripts: document.scripts.length, folders: titles};
}"""


def _check_page_state(state, names, *, title=None, scripts=None):
    assert state["pwned"] is None, f"an injected script ran (window.__pwned = {state['pwned']})"
    assert state["title"] != "pwned", "an injected script changed document.title"
    assert state["ready"], f"the viewer did not finish loading: {state['errors']}"
    assert state["handlers"] == 0, "an injected element with an event handler is in the page"
    if scripts is not None:
        assert state["scripts"] == scripts
    if title is not None:
        assert state["title"] == title
    # the scene panel shows every cylinder and link name as plain text (dat.GUI text nodes)
    for key in ("cyl1", "cyl2"):
        assert scene.path_segment(names[key]) in state["folders"], (names[key], state["folders"])
    assert any(f.startswith(scene.path_segment(names["link1"])) for f in state["folders"]), state["folders"]


class _Browser:
    """Headless Chromium (same flags as :mod:`hydropin.viz.testing`); ``state(url, ready)`` loads a
    page, waits until ``ready`` holds *or an injected script ran*, and returns :data:`_PAGE_STATE`."""

    def __enter__(self):
        from playwright.sync_api import sync_playwright

        from hydropin.viz.testing import CHROMIUM_FLAGS, chromium_path

        self._pw = sync_playwright().start()
        self.browser = self._pw.chromium.launch(executable_path=chromium_path(), headless=True,
                                                args=CHROMIUM_FLAGS[1:])
        return self

    def state(self, url, ready):
        page = self.browser.new_page(viewport={"width": 640, "height": 480})
        errors = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        try:
            from playwright.sync_api import TimeoutError as PlaywrightTimeout

            page.goto(url)
            try:
                page.wait_for_function(f"({ready}) || window.__pwned !== undefined || document.title === 'pwned'",
                                       timeout=20000)
            except PlaywrightTimeout:
                pass  # a broken page: reported below as not ready
            page.wait_for_timeout(300)  # let <img onerror> / <svg onload> fire, were they elements
            return {**page.evaluate(_PAGE_STATE), "errors": errors, "ready": page.evaluate(f"() => !!({ready})"),
                    "info": page.evaluate("() => window.hydropin_info || null")}
        finally:
            page.close()

    def __exit__(self, *exc):
        try:
            self.browser.close()
        finally:
            self._pw.stop()


@pytest.mark.browser
@pytest.mark.parametrize("key", sorted(HOSTILE))
def test_recorded_replay_runs_no_injected_script(key, tmp_path):
    require_browser()
    names = HOSTILE[key]
    robot = hp.load_robot(hostile_urdf(tmp_path, names))
    title = names["cyl2"] + " | " + names["robot"]
    path = hp.viz.record(robot, synthetic_trajectory(robot, duration=0.5, n=26), tmp_path / "r.html", title=title)
    with _Browser() as b:
        state = b.state(path.as_uri(), "window.hydropin_ready === true")
    _check_page_state(state, names, title=title, scripts=2)
    assert state["legend"].startswith(names["robot"])  # the legend shows the name as text
    info = state["info"]
    assert info["robot"] == names["robot"] and {names["cyl1"], names["cyl2"]} <= set(info["cylinders"])
    assert not state["errors"], state["errors"]


@pytest.mark.browser
def test_live_replay_runs_no_injected_script(tmp_path):
    require_browser()
    names = HOSTILE["script_close"]
    robot = hp.load_robot(hostile_urdf(tmp_path, names))
    with hp.viz.serve(quiet=True) as lv, _Browser() as b:
        lv.replay(robot, synthetic_trajectory(robot, duration=0.5, n=26))
        state = b.state(lv.url, "viewer.animator.actions.length > 0")
    _check_page_state(state, names)


def test_socket_folder_of_a_killed_server_is_removed_later(tmp_path):
    """SIGKILL leaves the 0700 folder behind; the next server removes it once it is stale."""
    import tempfile

    from hydropin.viz import server

    base = tempfile.gettempdir() if len(tempfile.gettempdir()) <= 60 else "/tmp"
    stale = Path(tempfile.mkdtemp(prefix=server._IPC_PREFIX, dir=base))
    with socket.socket(socket.AF_UNIX) as s:  # a socket file nobody listens on any more
        s.bind(str(stale / "zmq"))
    fresh = Path(tempfile.mkdtemp(prefix=server._IPC_PREFIX, dir=base))  # a server starting right now
    old = os.stat(stale).st_mtime - 120
    os.utime(stale, (old, old))
    try:
        with hp.viz.serve(quiet=True) as lv:
            mine = Path(lv.zmq_url[len("ipc://"):]).parent
            assert not stale.exists() and fresh.exists() and mine.exists()
        assert not mine.exists()
    finally:
        for d in (stale, fresh):
            if d.exists():
                import shutil

                shutil.rmtree(d)


@pytest.mark.parametrize("source", [{"robot": "/etc/passwd"}, {"robot": "../../../../etc/shadow"},
                                    {"robot": "paper_2dof", "annotations": "/etc/hosts"}])
def test_cli_replay_loads_only_robot_files_recorded_in_the_trajectory(paper_traj, tmp_path, source):
    # The recorded source may name a bundled robot, a URDF or a sidecar, never another file.
    f = dataclasses.replace(paper_traj, robot_source=source).save(tmp_path / "t.npz")
    r = subprocess.run([sys.executable, "-m", "hydropin.apps.cli", "replay", str(f), "--html", str(tmp_path /
    "o.html")],
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    _one_line(r, "not a robot name, URDF or \\*.hydro.toml", r"--robot")
