"""Checks of the bundled robot files with Pinocchio, lxml and tomllib only (not hydropin).

The numbers of ``arm_1dof`` and ``paper_2dof`` must be exactly those of docs/physics.md §8
(tests of the physics rely on them); the other robots are checked for consistency (names exist,
non-zero moment arms, the nominal posture lies well inside every stroke).
"""
from __future__ import annotations

import importlib.metadata as md
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from lxml import etree

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

ROBOTS = Path(__file__).resolve().parents[3] / "hydropin" / "robots"
NS = "https://hydropin.org/schema/1"
H = f"{{{NS}}}"

TABLE_I = {
    "cap_area": 7.0e-4, "head_area": 5.4e-4, "stroke": 75e-3, "cap_dead_volume": 2.0e-6,
    "head_dead_volume": 2.0e-6, "flow_coefficient": 1.63e-7, "viscous_friction": 0.0,
}
R_ROD = 0.02
H0 = 0.3


# ----------------------------------------------------------------------------------- helpers
def _read_urdf(name: str):
    text = (ROBOTS / name).read_text()
    model = pin.buildModelFromXML(text)
    root = etree.fromstring(text.encode())
    return text, model, root


def _hydraulics(root):
    hyd = root.find(f"{H}hydraulics")
    assert hyd is not None, "no <hydro:hydraulics> element"
    return hyd


def _xyz(s: str) -> np.ndarray:
    return np.array([float(c) for c in s.split()])


def _urdf_spec(root) -> dict:
    """The annotation of a URDF as a dict shaped like the sidecar's [hydraulics] table."""
    hyd = _hydraulics(root)
    spec = {k: hyd.get(k) for k in hyd.keys()}
    spec["nominal"] = {e.get("joint"): float(e.get("position")) for e in hyd.findall(f"{H}nominal")}
    spec["damping"] = {e.get("joint"): float(e.get("value")) for e in hyd.findall(f"{H}damping")}
    cyls = []
    for c in hyd.findall(f"{H}cylinder"):
        d = {k: c.get(k) for k in c.keys()}
        b, r = c.find(f"{H}base"), c.find(f"{H}rod_end")
        d["base"] = {"link": b.get("link"), "xyz": _xyz(b.get("xyz"))}
        d["rod_end"] = {"link": r.get("link"), "xyz": _xyz(r.get("xyz"))}
        cyls.append(d)
    spec["cylinder"] = cyls
    return spec


def _erd_robots_dir() -> Path:
    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed")
    files = dist.files or []
    f = next((f for f in files if f.as_posix().endswith("share/example-robot-data/package.xml")), None)
    if f is None:
        pytest.skip("example-robot-data is installed but its share directory was not found")
    return Path(dist.locate_file(f)).resolve().parent / "robots"


def _sidecar(name: str):
    spec = tomllib.loads((ROBOTS / name).read_text())["hydraulics"]
    prefix, _, rel = spec["urdf"].partition(":")
    assert prefix == "example-robot-data", spec["urdf"]
    path = _erd_robots_dir() / rel
    assert path.is_file(), path
    model = pin.buildModelFromUrdf(str(path))
    return spec, model, path


def _q_nominal(model, spec) -> np.ndarray:
    q = pin.neutral(model)
    for joint, value in spec.get("nominal", {}).items():
        assert model.existJointName(joint), joint
        q[model.idx_qs[model.getJointId(joint)]] = float(value)
    return q


def _body_point(model, data, link: str, xyz) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) and LOCAL_WORLD_ALIGNED linear Jacobian (3, nv) of a point of a link."""
    if link == "world":
        return np.asarray(xyz, float), np.zeros((3, model.nv))
    fid = model.getFrameId(link, pin.BODY)
    assert fid < len(model.frames), f"link {link!r} is not a BODY frame of {model.name}"
    frame = model.frames[fid]
    oMj = data.oMi[frame.parentJoint]
    p = oMj.act(frame.placement.act(np.asarray(xyz, float)))
    # reshape: for nv = 1 the binding returns the 6x1 Jacobian as a vector
    J = np.reshape(pin.getJointJacobian(model, data, frame.parentJoint, pin.LOCAL_WORLD_ALIGNED), (6, model.nv))
    return p, J[:3] - pin.skew(p - oMj.translation) @ J[3:]


def _lengths(model, cylinders, q) -> tuple[np.ndarray, np.ndarray]:
    """Pin-to-pin lengths l (m,) and G = dl/dq (m, nv) at q."""
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    ls, G = [], []
    for c in cylinders:
        pb, Jb = _body_point(model, data, c["base"]["link"], c["base"]["xyz"])
        pr, Jr = _body_point(model, data, c["rod_end"]["link"], c["rod_end"]["xyz"])
        d = pr - pb
        ls.append(np.linalg.norm(d))
        G.append(d / ls[-1] @ (Jr - Jb))
    return np.array(ls), np.array(G)


def _check_stroke_neighbourhood(model, spec, q_nom, dq: float, min_arm: float):
    """Every cylinder: positive l_mid, moment arm >= min_arm, |x| < L/2 for |q_j - q_nom_j| <= dq."""
    cyls = spec["cylinder"]
    l_mid, G = _lengths(model, cyls, q_nom)
    assert np.all(l_mid > 0)
    arms = np.linalg.norm(G, axis=1)
    assert np.all(arms >= min_arm), dict(zip([c["name"] for c in cyls], arms))
    rng = np.random.default_rng(1)
    for i, c in enumerate(cyls):
        half = float(c["stroke"]) / 2
        joints = np.flatnonzero(np.abs(G[i]) > 1e-9)
        corners = np.array(np.meshgrid(*[[-dq, 0.0, dq]] * len(joints))).reshape(len(joints), -1).T
        samples = np.vstack([corners, rng.uniform(-dq, dq, (50, len(joints)))])
        for s in samples:
            q = q_nom.copy()
            q[joints] += s  # revolute joints only here: idx_q == idx_v
            x = _lengths(model, [c], q)[0][0] - l_mid[i]
            assert abs(x) < half, (c["name"], s, x, half)


def _check_cylinder_fields(spec):
    names = [c["name"] for c in spec["cylinder"]]
    assert len(set(names)) == len(names)
    for c in spec["cylinder"]:
        a_cap, a_head = float(c["cap_area"]), float(c["head_area"])
        assert 0 < a_head < a_cap
        assert float(c["stroke"]) > 0
        assert float(c["cap_dead_volume"]) > 0 and float(c["head_dead_volume"]) > 0
        assert float(c["flow_coefficient"]) > 0
        assert "mid_length" not in c  # every bundled robot uses the mid-stroke rule
    assert float(spec["supply_pressure"]) > float(spec.get("tank_pressure", 0.0))
    assert float(spec["bulk_modulus"]) > 0


# ------------------------------------------------------------------------------- paper robots
PAPER = {
    "arm_1dof.urdf": dict(l=[0.5], m=[4.0], a=[0.15], b=[0.20], q_nom=[0.0]),
    "paper_2dof.urdf": dict(l=[0.5, 0.5], m=[4.0, 3.0], a=[0.15, 0.15], b=[0.20, 0.20],
                            q_nom=[0.0, -math.pi / 3]),
}


@pytest.mark.parametrize("fname", sorted(PAPER))
def test_paper_robot_matches_physics_section_8(fname):
    p = PAPER[fname]
    n = len(p["l"])
    _, model, root = _read_urdf(fname)
    assert model.nq == model.nv == n
    assert list(model.names) == ["universe"] + [f"joint{i + 1}" for i in range(n)]
    for link in ["pedestal", *[f"link{i + 1}" for i in range(n)], "tip"]:
        assert model.existBodyName(link), link
    np.testing.assert_array_equal(model.gravity.linear, [0.0, 0.0, -9.81])

    for i in range(n):
        jid = i + 1
        placement = model.jointPlacements[jid]
        expected = [0.0, 0.0, H0] if i == 0 else [p["l"][i - 1], 0.0, 0.0]
        np.testing.assert_allclose(placement.translation, expected, rtol=0, atol=1e-15)
        np.testing.assert_allclose(placement.rotation, np.eye(3), atol=1e-15)
        l, m = p["l"][i], p["m"][i]
        inertia = model.inertias[jid]
        assert inertia.mass == pytest.approx(m, rel=1e-15)
        np.testing.assert_allclose(inertia.lever, [l / 2, 0, 0], rtol=1e-14, atol=1e-15)
        Iyy = m * (3 * R_ROD**2 + l**2) / 12
        np.testing.assert_allclose(inertia.inertia, np.diag([0.5 * m * R_ROD**2, Iyy, Iyy]),
                                   rtol=1e-13, atol=1e-15)

    # axis -y: positive q raises the link (the tip moves up from the horizontal posture)
    data = model.createData()
    tip = model.getFrameId("tip", pin.BODY)
    assert model.frames[tip].parentJoint == n
    np.testing.assert_allclose(model.frames[tip].placement.translation, [p["l"][-1], 0, 0], atol=1e-15)
    pin.framesForwardKinematics(model, data, np.zeros(n))
    np.testing.assert_allclose(data.oMf[tip].translation, [sum(p["l"]), 0, H0], atol=1e-14)
    for i in range(n):
        q = np.zeros(n)
        q[i] = 0.1
        pin.framesForwardKinematics(model, data, q)
        assert data.oMf[tip].translation[2] > H0
        assert abs(data.oMf[tip].translation[1]) < 1e-15

    spec = _urdf_spec(root)
    assert spec["version"] == "1"
    assert float(spec["bulk_modulus"]) == 1.5e9
    assert float(spec["bulk_modulus_slope"]) == 0.0
    assert float(spec["supply_pressure"]) == 7.0e6
    assert float(spec["tank_pressure"]) == 0.0
    assert float(spec["joint_damping"]) == 363.0
    assert spec["end_effector"] == "tip"
    assert spec["damping"] == {}
    np.testing.assert_array_equal(_q_nominal(model, spec), p["q_nom"])

    cyls = spec["cylinder"]
    assert [c["name"] for c in cyls] == [f"cyl{i + 1}" for i in range(n)]
    for i, c in enumerate(cyls):
        for key, value in TABLE_I.items():
            assert float(c[key]) == value, (c["name"], key)
        if i == 0:
            assert c["base"]["link"] == "pedestal"
            np.testing.assert_array_equal(c["base"]["xyz"], [0, 0, H0 - p["a"][0]])
        else:
            assert c["base"]["link"] == f"link{i}"
            np.testing.assert_array_equal(c["base"]["xyz"], [p["l"][i - 1] - p["a"][i], 0, 0])
        assert c["rod_end"]["link"] == f"link{i + 1}"
        np.testing.assert_array_equal(c["rod_end"]["xyz"], [p["b"][i], 0, 0])
    _check_cylinder_fields(spec)

    # the pedestal frame is the world frame, so cylinder 1's base point is world (0, 0, H0 - a1)
    q_nom = np.array(p["q_nom"])
    l_mid, G = _lengths(model, cyls, q_nom)
    a1, b1 = p["a"][0], p["b"][0]
    assert l_mid[0] == pytest.approx(math.hypot(a1, b1), rel=1e-14)
    assert G[0, 0] == pytest.approx(a1 * b1 / math.hypot(a1, b1), rel=1e-12)
    assert np.all(np.abs(np.diag(G)) > 0.05)


def test_paper_2dof_second_cylinder_length_at_nominal():
    """Independent planar geometry: cylinder 2 from (l1 - a2) on link 1 to b2 on link 2."""
    _, model, root = _read_urdf("paper_2dof.urdf")
    spec = _urdf_spec(root)
    q2 = -math.pi / 3
    rel = np.array([0.15 + 0.2 * math.cos(q2), 0.2 * math.sin(q2)])
    l_mid, G = _lengths(model, spec["cylinder"], _q_nominal(model, spec))
    assert l_mid[1] == pytest.approx(np.linalg.norm(rel), rel=1e-13)
    assert G[1, 0] == pytest.approx(0.0, abs=1e-14)  # base and rod end move together with joint 1
    # dl/dq2 = e . (d rod / d q2), rod point on a circle of radius b2 about joint 2
    drod = 0.2 * np.array([-math.sin(q2), math.cos(q2)])
    assert G[1, 1] == pytest.approx(rel @ drod / np.linalg.norm(rel), rel=1e-12)


# -------------------------------------------------------------------------------- all URDFs
URDFS = {
    "arm_1dof.urdf": (1, ["link1"]),
    "paper_2dof.urdf": (2, ["link1", "link2"]),
    "excavator_3dof.urdf": (3, ["boom", "stick", "bucket"]),
}


@pytest.mark.parametrize("fname", sorted(URDFS))
def test_urdf_loads_with_visuals_namespace_and_massless_tip(fname):
    nq, links = URDFS[fname]
    text, model, root = _read_urdf(fname)
    assert model.nq == model.nv == nq
    assert root.nsmap.get("hydro") == NS  # declared on <robot>, as the format requires
    for link in ["world", "pedestal", *links, "tip"]:
        assert model.existBodyName(link), link
    tip_link = next(e for e in root.findall("link") if e.get("name") == "tip")
    assert tip_link.find("inertial") is None
    # every moving link and the pedestal have something to draw, with a material colour
    visual = pin.buildGeomFromUrdfString(model, text, pin.VISUAL)
    drawn = {model.frames[g.parentFrame].name for g in visual.geometryObjects}
    assert {"pedestal", *links, "tip"} <= drawn
    materials = {m.get("name") for m in root.findall("material")}
    for v in root.iter("visual"):
        assert v.find("material").get("name") in materials
    # the hydro elements do not change the model: same model without them
    stripped = etree.fromstring(text.encode())
    for e in stripped.findall(f"{H}hydraulics"):
        stripped.remove(e)
    bare = pin.buildModelFromXML(etree.tostring(stripped).decode())
    assert bare == model


def test_excavator_geometry():
    _, model, root = _read_urdf("excavator_3dof.urdf")
    spec = _urdf_spec(root)
    _check_cylinder_fields(spec)
    assert list(model.names) == ["universe", "boom_joint", "stick_joint", "bucket_joint"]
    assert spec["end_effector"] == "tip"
    assert float(spec["supply_pressure"]) == 20.0e6
    assert set(spec["damping"]) <= set(model.names)
    q_nom = _q_nominal(model, spec)
    np.testing.assert_array_equal(q_nom, [0.6, -1.7, -0.9])
    names = [c["name"] for c in spec["cylinder"]]
    assert names == ["boom", "stick", "bucket"]
    bucket = spec["cylinder"][2]
    assert (bucket["base"]["link"], bucket["rod_end"]["link"]) == ("boom", "bucket")
    _, G = _lengths(model, spec["cylinder"], q_nom)
    # the bucket cylinder spans two joints: its row of G has two non-zero entries
    assert abs(G[2, 0]) < 1e-12 and abs(G[2, 1]) > 0.05 and abs(G[2, 2]) > 0.05
    assert abs(np.linalg.det(G)) > 1e-3
    _check_stroke_neighbourhood(model, spec, q_nom, dq=0.5, min_arm=0.05)
    # gravity at q_nom can be held well inside the force range of the cylinders
    data = model.createData()
    f = np.linalg.solve(G.T, pin.computeGeneralizedGravity(model, data, q_nom))
    ps = float(spec["supply_pressure"])
    for fi, c in zip(f, spec["cylinder"]):
        assert -0.5 * float(c["head_area"]) * ps < fi < 0.5 * float(c["cap_area"]) * ps


# ------------------------------------------------------------------- example-robot-data sidecars
def test_hyq_sidecar():
    spec, model, _ = _sidecar("hyq.hydro.toml")
    assert model.nq == model.nv == 12
    assert spec["version"] == 1
    _check_cylinder_fields(spec)
    legs = ["lf", "lh", "rf", "rh"]
    assert sorted(c["name"] for c in spec["cylinder"]) == sorted(f"{l}_{j}" for l in legs for j in ("hfe", "kfe"))
    for c in spec["cylinder"]:
        leg, joint = c["name"].split("_")
        base, rod = c["base"]["link"], c["rod_end"]["link"]
        assert (base, rod) == (("trunk", f"{leg}_upperleg") if joint == "hfe"
                               else (f"{leg}_upperleg", f"{leg}_lowerleg"))
        assert model.existBodyName(base) and model.existBodyName(rod)
    assert model.existFrame(spec["end_effector"])
    for joint in list(spec["nominal"]) + list(spec.get("damping", {})):
        assert model.existJointName(joint), joint
    q_nom = _q_nominal(model, spec)
    # nominal posture inside the joint limits, feet below the hips (a standing posture)
    assert np.all(q_nom >= model.lowerPositionLimit) and np.all(q_nom <= model.upperPositionLimit)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_nom)
    for leg in legs:
        foot = data.oMf[model.getFrameId(f"{leg}_foot")].translation
        hip = data.oMi[model.getJointId(f"{leg}_hfe_joint")].translation
        assert foot[2] < hip[2] - 0.4 and abs(foot[0] - hip[0]) < 0.05
    _, G = _lengths(model, spec["cylinder"], q_nom)
    # each cylinder drives its own joint only (hfe bases lie on the haa axis)
    for i, c in enumerate(spec["cylinder"]):
        own = model.getJointId(c["name"] + "_joint") - 1
        others = np.delete(G[i], own)
        assert abs(G[i, own]) >= 0.02 and np.all(np.abs(others) < 1e-12), (c["name"], G[i])
    _check_stroke_neighbourhood(model, spec, q_nom, dq=0.5, min_arm=0.02)


def test_ur5_sidecar():
    spec, model, _ = _sidecar("ur5.hydro.toml")
    assert model.nq == model.nv == 6
    _check_cylinder_fields(spec)
    assert spec["end_effector"] == "tool0" and model.existFrame("tool0")
    for c in spec["cylinder"]:
        assert model.existBodyName(c["base"]["link"]) and model.existBodyName(c["rod_end"]["link"])
    for joint in list(spec["nominal"]) + list(spec.get("damping", {})):
        assert model.existJointName(joint), joint
    q_nom = _q_nominal(model, spec)
    _, G = _lengths(model, spec["cylinder"], q_nom)
    lift, elbow = model.getJointId("shoulder_lift_joint") - 1, model.getJointId("elbow_joint") - 1
    assert abs(G[0, lift]) > 0.03 and abs(G[1, elbow]) > 0.03
    assert np.count_nonzero(np.abs(G) > 1e-12) == 2
    _check_stroke_neighbourhood(model, spec, q_nom, dq=0.5, min_arm=0.03)


def test_undeclared_prefix_is_detectable():
    """Guard for the format rule: with an undeclared hydro prefix lxml refuses the file."""
    text = (ROBOTS / "arm_1dof.urdf").read_text().replace(f' xmlns:hydro="{NS}"', "")
    with pytest.raises(etree.XMLSyntaxError):
        etree.fromstring(text.encode())
