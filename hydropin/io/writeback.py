"""Writing a design back: a :class:`~hydropin.model.robot.Robot` -> a sidecar ``.hydro.toml`` or a URDF.

The reverse of :mod:`hydropin.io.annotations`. An optimised or hand-made design variant lives only in
memory; :func:`save_sidecar` and :func:`save_urdf` write it in the annotation format of
docs/annotations.md so that ``hp.load_robot(path)`` rebuilds the same design: the same
:meth:`~hydropin.model.robot.Robot.design_table` (hence the same ``design_fingerprint()``) and therefore
bit-identical simulations and objective values.

How exactness is kept: every float is written as ``repr(float)`` (the shortest text that parses
back to the same double), every field that differs from its default is written (circuit fields
equal to their defaults are left out, as the design table does), ``joint_damping`` is always
explicit (so the URDF's ``<dynamics damping>`` cannot leak in) with per-joint exceptions, and the
nominal posture is written for every joint. Both writers are atomic (a temporary file in the target
folder, then :func:`os.replace`): a failed write leaves the old file as it was.
"""

from __future__ import annotations

import math
import os
import re
import uuid
from collections import Counter
from importlib import metadata
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from hydropin.errors import ModelError, OutputError, RobotNotFoundError
from hydropin.io.annotations import FORMAT_VERSION, NAMESPACE
from hydropin.io.locate import ERD_PREFIX, example_robot_data_share
from hydropin.io.paths import check_target
from hydropin.physics.configuration import is_floating_base, joint_kind
from hydropin.physics.schema import CIRCUIT_CYLINDER_FIELDS, CIRCUIT_FLUID_FIELDS, CYLINDER_CHOICES

#: A :class:`hydropin.model.robot.Robot`. Not imported, not even for type checking: robot.py imports this
#: module (inside its save methods), and the project keeps its import graph free of cycles.
Robot = Any

__all__ = ["save_sidecar", "save_urdf", "sidecar_toml", "urdf_xml", "toml_string"]

#: Always written, in this order (they are required or short, and the bundled files write them).
_FLUID_ALWAYS = ("bulk_modulus", "bulk_modulus_slope", "supply_pressure", "tank_pressure", "valve_regularization")
_CYLINDER_ALWAYS = ("cap_area", "head_area", "stroke", "cap_dead_volume", "head_dead_volume", "flow_coefficient",
                    "viscous_friction")
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


# --------------------------------------------------------------------------- values as text
def _num(value: float) -> str:
    """A float as the shortest text that parses back to the same double (TOML and XML alike)."""
    value = float(value)
    if math.isnan(value):  # validate_robot refuses NaN, so this is a programming error, said clearly
        raise ModelError("cannot write NaN into an annotation file; every design number must be finite or inf.")
    return repr(value)  # 'inf' / '-inf' are TOML floats and what float() reads from an XML attribute


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped.

    Non-ASCII characters are kept as they are (the file is UTF-8), so names round-trip exactly.
    """
    out = []
    for ch in str(text):
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:   # TOML forbids raw control characters in strings
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _comment(text: str) -> str:
    """``text`` safe inside a TOML comment: a newline in a robot name or path would end the comment."""
    return "".join("?" if ord(ch) < 0x20 or ord(ch) == 0x7F else ch for ch in str(text))


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else toml_string(key)


def _toml_point(p: Iterable[float]) -> str:
    return "[" + ", ".join(_num(v) for v in p) + "]"


def _xml_point(p: Iterable[float]) -> str:
    return " ".join(_num(v) for v in p)


def _version() -> str:
    try:
        return metadata.version("hydropin")
    except metadata.PackageNotFoundError:  # a source checkout that is not installed
        return "(source)"


# --------------------------------------------------------------------------- the design as fields
def _joint_entries(robot: Robot) -> tuple[float, dict[str, float], dict[str, float]]:
    """``joint_damping`` (the most common value), per-joint damping exceptions and the nominal
    posture of every joint (name -> value), from the robot's arrays."""
    model = robot.model
    joints = [j for j in range(1, model.njoints) if model.joints[j].nv]
    damping = {model.names[j]: float(robot.joint_damping[model.idx_vs[j]]) for j in joints}
    # A robot without joints has no damping to write; 0 is then as good as any value.
    common = Counter(damping.values()).most_common(1)[0][0] if damping else 0.0
    exceptions = {name: d for name, d in damping.items() if d != common}
    nominal = {model.names[j]: _nominal_entry(model, robot.q_nominal, j) for j in range(1, model.njoints)
               if model.joints[j].nq}
    return common, exceptions, nominal


def _nominal_entry(model, q: np.ndarray, j: int) -> float | list[float]:
    """What ``[nominal]`` holds for joint ``j`` (as :func:`hydropin.model.robot._nominal_block` reads it back):
    the coordinate of a 1-DOF joint, a continuous joint's angle atan2(sin, cos) [rad] (reloaded as
    (cos θ, sin θ): equal to the last bit or so), a free-flyer's 7 / a spherical joint's 4 numbers."""
    iq, nq = int(model.idx_qs[j]), int(model.nqs[j])
    if getattr(joint_kind(model.joints[j]), "kind", "") == "continuous":
        return float(np.arctan2(q[iq + 1], q[iq]))
    if nq == 1:
        return float(q[iq])
    return [float(x) for x in q[iq:iq + nq]]


def _nominal_text(value: float | list[float], sep: str) -> str:
    """A nominal entry as TOML (``sep=", "``: a number or ``[a, b, ...]``) or an XML attribute (``sep=" "``)."""
    if isinstance(value, list):
        body = sep.join(_num(v) for v in value)
        return f"[{body}]" if sep == ", " else body
    return _num(value)


def _fluid_fields(robot: Robot) -> list[tuple[str, float | str]]:
    """The fluid numbers a file gives; an optional effect that is on by default (the cavitation floor)
    and off here is written as ``"off"``."""
    fl = robot.fluid
    out: list[tuple[str, float | str]] = [(name, float(getattr(fl, name))) for name in _FLUID_ALWAYS]
    for f in CIRCUIT_FLUID_FIELDS:
        val = getattr(fl, f.name)
        if val is None:   # "off": the default of most optional effects, which a file says by leaving the key out
            if f.default is not None:
                out.append((f.name, "off"))
        elif f.default is None or val != f.default:
            out.append((f.name, float(val)))
    return out


def _value(value: float | str, toml: bool) -> str:
    """A number as :func:`_num` writes it; ``"off"`` as a TOML string or a bare attribute text."""
    if isinstance(value, str):
        return toml_string(value) if toml else value
    return _num(value)


def _derived(robot: Robot) -> list[bool]:
    """Per cylinder: its end-stop damping is the one its design derives (the design table leaves it out)."""
    return ["end_stop_damping" not in row for row in robot.design_table()["cylinders"]]


def _cylinder_fields(c: Any, derived: bool = False) -> list[tuple[str, float]]:
    """The numbers a file gives for cylinder ``c``; ``derived``: its end-stop damping is the one its design
    derives (left out, so that the reload derives it again)."""
    out = [(name, float(getattr(c, name))) for name in _CYLINDER_ALWAYS]
    if c.mid_length_given:   # else the mid-stroke rule recomputes it from the nominal posture
        out.append(("mid_length", float(c.mid_length)))
    out += [(f.name, float(getattr(c, f.name))) for f in CIRCUIT_CYLINDER_FIELDS
            if not (f.derived and derived) and getattr(c, f.name) != f.default]
    return out


def _cylinder_choices(c: Any) -> list[tuple[str, str]]:
    """The text fields of a cylinder that differ from their defaults (``friction_model``)."""
    return [(k, getattr(c, k)) for k, (_, d) in CYLINDER_CHOICES.items() if getattr(c, k) != d]


# --------------------------------------------------------------------------- the URDF reference
def _erd_reference(urdf: Path) -> str | None:
    """``example-robot-data:<path>`` for a URDF under the installed example-robot-data, else None."""
    try:
        robots = (example_robot_data_share() / "example-robot-data" / "robots").resolve()
    except RobotNotFoundError:   # not installed: the URDF cannot be one of its files
        return None
    try:
        return ERD_PREFIX + urdf.resolve().relative_to(robots).as_posix()
    except ValueError:
        return None


def _urdf_reference(robot: Robot, folder: Path, urdf: str | os.PathLike | None) -> str:
    """The sidecar's ``urdf = "..."``: relative to the sidecar's folder when the URDF lies inside
    it (the pair moves together), ``example-robot-data:<path>`` for its files (valid on every
    machine with it installed), else the absolute path (a sidecar written elsewhere, e.g. into an
    optimisation's output folder, keeps pointing at the original URDF)."""
    if isinstance(urdf, str) and (urdf.startswith(ERD_PREFIX) or not Path(urdf).is_absolute()):
        return urdf   # as the caller wrote it: load_robot reads it relative to the sidecar
    if urdf is not None:
        target = Path(urdf).resolve()
    else:
        origin = str(robot.origin.get("robot", "")) if robot.origin else ""
        if origin.startswith(ERD_PREFIX):
            return origin
        if robot.urdf_path is None:
            raise ModelError(f"robot '{robot.name}' has no URDF file (built by hand?); pass save_sidecar(..., "
                             "urdf='path/to/robot.urdf') to name the URDF the sidecar annotates.")
        target = Path(robot.urdf_path).resolve()
        erd = _erd_reference(target)
        if erd is not None:
            return erd
    folder = folder.resolve()
    try:
        return target.relative_to(folder).as_posix()
    except ValueError:
        return str(target)


# --------------------------------------------------------------------------- sidecar
def sidecar_toml(robot: Robot, path: str | os.PathLike, *, urdf: str | os.PathLike | None = None) -> str:
    """The sidecar TOML of ``robot`` as it would be written to ``path`` (the URDF reference depends
    on the file's folder). See :func:`save_sidecar`."""
    path = Path(path)
    ref = _urdf_reference(robot, path.absolute().parent, urdf)
    common, exceptions, nominal = _joint_entries(robot)
    origin = robot.origin.get("robot") if robot.origin else None
    lines = [
        f"# hydropin sidecar (annotation format v{FORMAT_VERSION}), written by hydropin {_version()}",
        _comment(f"# robot '{robot.name}'" + (f" (loaded as {origin})" if origin else ""))
        + f", design fingerprint {robot.design_fingerprint()}. All quantities SI (docs/annotations.md).",
        "",
        "[hydraulics]",
        f"version = {FORMAT_VERSION}",
        f"name = {toml_string(robot.name)}",   # the robot keeps its name (not the file's, e.g. "optimum")
        f"urdf = {toml_string(ref)}",
    ]
    lines += [f"{name} = {_value(val, True)}" for name, val in _fluid_fields(robot)]
    lines.append(f"joint_damping = {_num(common)}")
    if robot.end_effector is not None:
        lines.append(f"end_effector = {toml_string(robot.end_effector)}")
    if is_floating_base(robot.model):
        lines.append("floating_base = true")
    friction = {robot.model.names[j]: float(robot.model.friction[robot.model.idx_vs[j]])
                for j in range(1, robot.model.njoints) if robot.model.joints[j].nv}
    if not any(friction.values()) and "friction=" in (robot.urdf_text or ""):
        lines.append("joint_friction = 0.0")   # dropped: the URDF's <dynamics friction> must not come back
    velocity = [e.velocity for e in robot.elements if getattr(e, "kind", "") == "joint_friction"]
    if velocity and any(friction.values()):
        lines.append(f"joint_friction_velocity = {_num(velocity[0])}")
    if nominal:
        lines += ["", "[hydraulics.nominal]"] + [f"{_toml_key(k)} = {_nominal_text(v, ', ')}"
                                                 for k, v in nominal.items()]
    if exceptions:
        lines += ["", "[hydraulics.damping]"] + [f"{_toml_key(k)} = {_num(v)}" for k, v in exceptions.items()]
    if any(friction.values()):   # the joint friction the robot has (the URDF's, or as the annotations changed it)
        lines += ["", "[hydraulics.joint_friction]"] + [f"{_toml_key(k)} = {_num(v)}" for k, v in friction.items()]
    for c, derived in zip(robot.cylinders, _derived(robot)):
        lines += ["", "[[hydraulics.cylinder]]", f"name = {toml_string(c.name)}",
                  f"base_link = {toml_string(c.base_link)}", f"base_point = {_toml_point(c.base_point)}",
                  f"rod_link = {toml_string(c.rod_link)}", f"rod_point = {_toml_point(c.rod_point)}"]
        lines += [f"{name} = {_num(val)}" for name, val in _cylinder_fields(c, derived)]
        lines += [f"{name} = {toml_string(val)}" for name, val in _cylinder_choices(c)]
    return "\n".join(lines) + "\n"


def save_sidecar(robot: Robot, path: str | os.PathLike, *, urdf: str | os.PathLike | None = None) -> Path:
    """Write ``robot``'s design as a sidecar ``.hydro.toml`` that ``hp.load_robot(path)`` loads back.

    Parameters
    ----------
    robot : Robot
    path : str or PathLike
        The file to write (conventionally ``NAME.hydro.toml``: ``load_robot`` names the robot
        ``NAME``). Its folder is created.
    urdf : str or PathLike, optional
        The URDF the sidecar annotates, instead of the robot's own: a string is written as given
        (relative to the sidecar's folder, or ``example-robot-data:<path>``), a path as below.
        Default: ``example-robot-data:<path>`` for example-robot-data's files, the URDF's path
        relative to the sidecar's folder when it lies inside it, else its absolute path.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputError
        The file cannot be written (names the path and the fix); nothing is left half-written.
    ModelError
        The robot has no URDF file and no ``urdf`` is given.
    """
    path = check_target(path, "sidecar", inputs=_inputs_of(robot))
    if urdf is not None and (isinstance(urdf, bytes) or not isinstance(urdf, (str, os.PathLike))):
        raise OutputError(f"save_sidecar: `urdf` must be a path (str or pathlib.Path) of the URDF the sidecar "
                          f"annotates, or None for the robot's own; got {type(urdf).__name__} {urdf!r:.60}.")
    if urdf is not None and "\x00" in os.fspath(urdf):
        raise OutputError(f"save_sidecar: `urdf` {os.fspath(urdf)!r:.80} has a NUL character; fix: pass the URDF's "
                          "path.")
    return _write_atomic(path, sidecar_toml(robot, path, urdf=urdf), "sidecar")


# --------------------------------------------------------------------------- URDF
def _mesh_path(uri: str, base: Path, package_dirs: list[str]) -> Path | None:
    """Where a ``<mesh filename>`` points on this machine, or None if nothing there exists."""
    if uri.startswith("package://"):
        rest = uri[len("package://"):]
        for d in package_dirs:
            cand = Path(d) / rest
            if cand.is_file():
                return cand
        return None
    local = uri[len("file://"):] if uri.startswith("file://") else uri
    cand = Path(local) if Path(local).is_absolute() else base / local
    return cand if cand.is_file() else None


def _package_dirs(robot: Robot) -> list[str]:
    """The folders Pinocchio and the viewer resolve ``package://`` URIs with, for this robot."""
    dirs = list(robot.package_dirs)
    for env in ("HYDROPIN_PACKAGE_DIRS", "ROS_PACKAGE_PATH"):
        dirs += [d for d in os.environ.get(env, "").split(os.pathsep) if d]
    try:
        dirs.append(str(example_robot_data_share()))  # the viewer looks there too (viz.meshes.share_dirs)
    except RobotNotFoundError:
        pass
    return dirs


def _remove_keeping_layout(el: Any) -> None:
    """Remove ``el`` from its parent; the whitespace before it gives way to the one after it (so
    no blank line is left), and text around it is kept."""
    parent, prev = el.getparent(), el.getprevious()
    before = prev.tail if prev is not None else parent.text
    joined = (before if before and before.strip() else "") + (el.tail or "")
    if prev is not None:
        prev.tail = joined
    else:
        parent.text = joined
    parent.remove(el)


def _annotation_element(robot: Robot, etree: Any, indent: str) -> Any:
    """The ``<hydro:hydraulics>`` element of the current design (flat end attributes)."""
    def q(tag: str) -> str:
        return f"{{{NAMESPACE}}}{tag}"

    common, exceptions, nominal = _joint_entries(robot)
    attrs = {"version": str(FORMAT_VERSION), **{k: _value(v, False) for k, v in _fluid_fields(robot)},
             "joint_damping": _num(common)}
    if robot.end_effector is not None:
        attrs["end_effector"] = robot.end_effector
    if is_floating_base(robot.model):
        attrs["floating_base"] = "true"
    velocity = [e.velocity for e in robot.elements if getattr(e, "kind", "") == "joint_friction"]
    if velocity and np.any(np.asarray(robot.model.friction) > 0):
        attrs["joint_friction_velocity"] = _num(velocity[0])
    block = etree.Element(q("hydraulics"), attrs)
    inner = indent * 2
    children = [etree.Element(q("nominal"), {"joint": k, "position": _nominal_text(v, " ")})
                for k, v in nominal.items()]
    children += [etree.Element(q("damping"), {"joint": k, "value": _num(v)}) for k, v in exceptions.items()]
    for c, derived in zip(robot.cylinders, _derived(robot)):
        children.append(etree.Element(q("cylinder"), {
            "name": c.name, "base_link": c.base_link, "base_point": _xml_point(c.base_point),
            "rod_link": c.rod_link, "rod_point": _xml_point(c.rod_point),
            **{k: _num(v) for k, v in _cylinder_fields(c, derived)}, **dict(_cylinder_choices(c))}))
    block.text = "\n" + inner
    for k, child in enumerate(children):
        child.tail = "\n" + (inner if k < len(children) - 1 else indent)
        block.append(child)
    return block


def _write_joint_friction(robot: Robot, root: Any, etree: Any) -> None:
    """The robot's joint friction [N·m or N] written into the URDF's ``<dynamics friction>`` (where
    Pinocchio reads it): what a sidecar's ``joint_friction`` changed survives an inline write. Joints
    whose friction is the file's keep their element untouched."""
    model = robot.model
    for joint in root.iter("joint"):
        name = joint.get("name")
        if not name or not model.existJointName(name):
            continue
        jid = model.getJointId(name)
        if not model.joints[jid].nv:
            continue
        value = float(model.friction[model.idx_vs[jid]])
        dyn = joint.find("dynamics")
        written = 0.0 if dyn is None or dyn.get("friction") is None else _float_or_none(dyn.get("friction"))
        if written == value:
            continue
        if dyn is None:   # a new last child, indented as its siblings are
            last = joint[-1] if len(joint) else None
            dyn = etree.SubElement(joint, "dynamics")
            if last is not None:
                dyn.tail = last.tail
                last.tail = joint[0].tail if len(joint) > 2 else joint.text
        dyn.set("friction", _num(value))


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def urdf_xml(robot: Robot, path: str | os.PathLike, *, check_meshes: bool = True) -> str:
    """The URDF of ``robot`` with its design inline, as :func:`save_urdf` writes it to ``path``."""
    from lxml import etree  # lazy: only the writers need it (the reader imports it lazily too)

    if robot.urdf_path is None and robot.urdf_text is None:
        raise ModelError(f"robot '{robot.name}' has no URDF (built by hand?); it cannot be written as a URDF.")
    text = robot.urdf_text if robot.urdf_text is not None else Path(robot.urdf_path).read_text(encoding="utf-8")
    base = Path(robot.urdf_path).resolve().parent if robot.urdf_path is not None else Path.cwd()
    new_dir = Path(path).absolute().parent
    # The reader's hardened parser (no entities, no network); comments and layout are kept so that
    # the new file differs from the original only where the design is.
    parser = etree.XMLParser(resolve_entities=False, no_network=True, remove_comments=False)
    root = etree.fromstring(text.encode("utf-8"), parser)
    for el in list(root.iter(f"{{{NAMESPACE}}}*")):
        parent = el.getparent()
        if parent is not None and not str(parent.tag).startswith(f"{{{NAMESPACE}}}"):
            _remove_keeping_layout(el)   # the outermost hydro elements only: their children go with them
    dirs = _package_dirs(robot)
    # <mesh> geometry and <texture> images of materials: the files a viewer of the new URDF opens
    for mesh in root.iter("mesh", "texture"):
        uri = mesh.get("filename")
        if not uri:
            continue
        found = _mesh_path(uri, base, dirs)
        if found is None and check_meshes:
            raise ModelError(
                f"robot '{robot.name}': {mesh.tag} '{uri}' of the URDF {robot.urdf_path} does not exist (searched "
                f"{'the package folders ' + str(dirs) if uri.startswith('package://') else 'from ' + str(base)}); "
                "the written URDF would reference a missing file. Fix: install the meshes or pass their folder "
                "in load_robot(..., package_dirs=[...]) / $HYDROPIN_PACKAGE_DIRS, or save_urdf(..., "
                "check_meshes=False) to write the URDF without meshes checked.")
        if uri.startswith("package://") or found is None:
            continue   # package:// resolves through the package folders, wherever the file is
        if uri.startswith("file://") or Path(uri).is_absolute():
            continue   # absolute already: valid from any folder
        # a relative reference was relative to the old file: make it relative to the new one
        # abspath, not resolve: a mesh reached through a symlinked folder keeps that path
        mesh.set("filename", Path(os.path.relpath(os.path.abspath(found), os.path.abspath(new_dir))).as_posix())
    _write_joint_friction(robot, root, etree)
    indent = "  "
    last = root[-1] if len(root) else None
    try:
        block = _annotation_element(robot, etree, indent)
    except ValueError as exc:   # lxml: a control character in a name cannot be stored in XML 1.0
        raise ModelError(f"robot '{robot.name}': a name cannot be written into a URDF ({exc}); XML 1.0 has no "
                         "control characters. Fix: rename it, or write a sidecar (save_sidecar escapes it).") from None
    if last is not None:
        block.tail = last.tail if last.tail is not None else "\n"
        last.tail = "\n" + indent
    else:
        root.text, block.tail = "\n" + indent, "\n"
    root.append(block)
    # The hydro prefix declared on <robot> (docs/annotations.md), other declarations kept as they are.
    keep = [p for p in root.nsmap if p]
    etree.cleanup_namespaces(root, top_nsmap={"hydro": NAMESPACE} if NAMESPACE not in root.nsmap.values() else None,
                             keep_ns_prefixes=keep)
    # Comments before and after <robot> (licence, "generated by xacro") stay, one per line: lxml
    # keeps no whitespace outside the root, so the line breaks between them are written here.
    before = [etree.tostring(n, encoding="unicode") for n in reversed(list(root.itersiblings(preceding=True)))]
    after = [etree.tostring(n, encoding="unicode") for n in root.itersiblings()]
    root.tail = None
    parts = [*before, etree.tostring(root, encoding="unicode", with_tail=False), *after]
    return '<?xml version="1.0" encoding="utf-8"?>\n' + "\n".join(p.strip("\n") for p in parts) + "\n"


def save_urdf(robot: Robot, path: str | os.PathLike, *, check_meshes: bool = True) -> Path:
    """Write the robot's URDF with its current design as inline ``<hydro:hydraulics>`` annotations.

    The original URDF (the text Pinocchio parsed) is kept as it is, comments included, except
    that any ``hydro`` annotation elements are replaced by the current design and relative mesh
    paths are rewritten relative to the new file's folder. ``package://`` and absolute mesh
    references are kept.

    Parameters
    ----------
    robot : Robot
    path : str or PathLike
        The ``.urdf`` file to write; its folder is created.
    check_meshes : bool
        Check that every ``<mesh filename>`` exists (``package://`` through the robot's package
        folders, ``$HYDROPIN_PACKAGE_DIRS``, ``$ROS_PACKAGE_PATH`` and example-robot-data).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ModelError
        A mesh the URDF references does not exist (names it and the fix), or the robot has no URDF.
    OutputError
        The file cannot be written; nothing is left half-written.
    """
    path = check_target(path, "URDF", inputs=_inputs_of(robot))
    return _write_atomic(path, urdf_xml(robot, path, check_meshes=check_meshes), "URDF")


def _inputs_of(robot: Robot) -> list:
    """The files a written design is made from, which a writer must not replace: the robot's URDF (a
    sidecar names it; a URDF written over it would lose the user's own file)."""
    return [robot.urdf_path] if robot.urdf_path is not None else []


# --------------------------------------------------------------------------- atomic write
def _write_atomic(path: Path, text: str, what: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file in the same folder and :func:`os.replace`
    (readers never see half a file), or raise :class:`OutputError` naming the path and the fix."""
    if path.is_dir():
        raise OutputError(f"{what} '{path}' is a folder; fix: pass a file path (e.g. {path / 'robot'}"
                          f"{'.hydro.toml' if what == 'sidecar' else '.urdf'}).")
    check_target(path, what)   # a device, FIFO or socket is never renamed over
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # os.open with 0o666: the file gets the user's umask, as a plain open() would (mkstemp: 0600)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise OutputError(f"cannot write the {what} '{path}' ({exc.strerror or exc}); fix: pass a path in a "
                          "writable folder.") from None
    return path
