"""Scene building of the replay: robot + trajectory -> meshcat commands (objects, camera, animation).

Part of the visualisation step (``viz/``, imports hydropin, never the reverse). This module imports
meshcat and is itself imported lazily by :mod:`hydropin.viz`.

What is drawn
-------------
* **Links** from the URDF's visual geometry (Pinocchio ``GeometryModel``; meshes through
  ``package://`` resolution, primitives otherwise) at their placements ``oMg(q)``.
* **Cylinders**, each in a frame whose local ``y`` axis runs from the base pin to the rod pin:
  base eye and end cap (dark grey), the **cap chamber** (between end cap and piston), the piston
  (dark ring), the **head chamber** (between piston and gland), the gland (dark ring), the rod
  (silver) and the rod eye. The piston sits at ``d0 + k (x + L/2)`` from the base pin, so the
  drawing follows the extension ``x(t)``; both chambers are coloured by their pressure with
  :func:`hydropin.viz.colormap.rgb_from_pressure` (tank -> supply, *plasma*). The barrel length is
  the stroke ``L`` (``k = 1``) unless the pins are too close for it, then it is shortened
  (``k < 1``) so that the drawing stays inside the pin-to-pin distance.
* Optional **force arrows** at the rod eye along the cylinder axis, length proportional to the
  cylinder force (pushing = pointing away from the base).
* The camera is framed automatically on the bounding sphere of everything drawn over the whole
  replay, viewing a planar arm perpendicular to its plane of motion. meshcat 0.3.2 cannot move the
  orbit target, so the whole scene (robot and grid) is shifted to put the robot's centre at the
  origin, and the camera is placed through ``/Cameras/default/rotated/<object>``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .colormap import rgb_from_pressure
from .errors import VizError

ROOT = "hydropin"  # scene-tree node under /meshcat that holds everything we draw

_DARK = 0x303236
_SILVER = 0xC8CCD2
_ARROW = 0x20B040


# --------------------------------------------------------------------------------------------
# What the drawing needs from a robot (adapter over hydropin.Robot, also used by tests)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CylinderView:
    """Geometry of one cylinder as the drawing needs it (SI units, joint frames)."""

    name: str
    base_joint: int
    base_point: np.ndarray  # (3,) [m] in the frame of joint ``base_joint``
    rod_joint: int
    rod_point: np.ndarray  # (3,) [m] in the frame of joint ``rod_joint``
    cap_area: float  # [m^2]
    head_area: float  # [m^2]
    stroke: float  # [m]
    mid_length: float  # [m] pin-to-pin length at mid-stroke


@dataclass
class RobotView:
    """Everything the drawing needs: Pinocchio model, visual geometry, cylinders, pressure scale."""

    name: str
    model: pin.Model
    visual_model: pin.GeometryModel | None
    cylinders: tuple = ()
    tank_pressure: float = 0.0  # [Pa]
    supply_pressure: float = 1.0  # [Pa]
    q_nominal: np.ndarray | None = None
    fingerprint: str | None = None  # hydropin.trajectory.robot_fingerprint of the robot, if known

    @property
    def m(self) -> int:
        return len(self.cylinders)


def share_dirs() -> list[str]:
    """Folders that resolve ``package://`` URIs: example-robot-data's share dir, if installed.

    ``HYDROPIN_PACKAGE_DIRS`` (``os.pathsep``-separated) is searched first.
    """
    import importlib.metadata as md
    import os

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


def _urdf_of(robot):
    """(path or None, xml text or None) of a hydropin Robot (``urdf_path`` / ``urdf_text``)."""
    p = getattr(robot, "urdf_path", None)
    if p is not None and Path(p).is_file():
        return Path(p), None
    s = getattr(robot, "urdf_text", None)
    if isinstance(s, str) and "<robot" in s:
        return None, s
    return None, None


#: File endings of DAE textures that may be embedded (Pinocchio embeds them as base64 images).
_TEXTURE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tga", ".tif", ".tiff", ".webp"}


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
    import xml.etree.ElementTree as Et

    try:
        root = Et.parse(dae).getroot()
    except (Et.ParseError, OSError, UnicodeDecodeError) as exc:
        raise VizError(f"mesh '{dae}' is not a readable Collada (.dae) file: {exc}; fix: re-export the mesh") from None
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
                raise VizError(f"{what} in {where} not found at '{tex_real}'; fix: install the textures or re-export the mesh")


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


def robot_view(robot, *, visual_model=None, package_dirs=None) -> RobotView:
    """Adapter: a :class:`hydropin.Robot` (or a :class:`RobotView`) -> :class:`RobotView`.

    Parameters
    ----------
    robot : hydropin.Robot or RobotView
    visual_model : pin.GeometryModel, optional
        Use this visual geometry instead of re-reading the robot's URDF.
    package_dirs : list of str, optional
        Extra folders to resolve ``package://`` mesh URIs.
    """
    if isinstance(robot, RobotView):
        return robot
    model = getattr(robot, "model", None)
    if not isinstance(model, pin.Model):
        raise VizError(
            f"`robot` must be a hydropin.Robot (from hp.load_robot), got {type(robot).__name__}; "
            "fix: pass hp.load_robot(name_or_urdf)"
        )
    if visual_model is None:
        visual_model = getattr(robot, "visual_model", None)
    if visual_model is None:
        path, xml = _urdf_of(robot)
        dirs = list(package_dirs or ()) + list(getattr(robot, "package_dirs", ()) or ())
        if path is not None or xml is not None:
            visual_model = load_visual_model(model, path, xml, dirs)
    cyls = []
    for c in getattr(robot, "cylinders", ()):
        cyls.append(
            CylinderView(
                name=str(c.name),
                base_joint=int(c.base_joint),
                base_point=np.asarray(c.base_point_joint, dtype=float).reshape(3),
                rod_joint=int(c.rod_joint),
                rod_point=np.asarray(c.rod_point_joint, dtype=float).reshape(3),
                cap_area=float(c.cap_area),
                head_area=float(c.head_area),
                stroke=float(c.stroke),
                mid_length=float(c.mid_length),
            )
        )
    fluid = getattr(robot, "fluid", None)
    return RobotView(
        name=str(getattr(robot, "name", model.name)),
        model=model,
        visual_model=visual_model,
        cylinders=tuple(cyls),
        tank_pressure=float(getattr(fluid, "tank_pressure", 0.0)),
        supply_pressure=float(getattr(fluid, "supply_pressure", 1.0)),
        q_nominal=getattr(robot, "q_nominal", None),
        fingerprint=_fingerprint(robot),
    )


def _fingerprint(robot):
    try:
        from hydropin.trajectory import robot_fingerprint

        return robot_fingerprint(robot)
    except Exception:  # noqa: BLE001 - robots without the fields are matched by name only
        return None


# --------------------------------------------------------------------------------------------
# Frames of the replay: trajectory resampled at the playback frame rate
# --------------------------------------------------------------------------------------------
MAX_FRAMES = 100_000  # frames of one replay (~30 min at 60 fps); beyond, HTML files and memory explode


@dataclass
class Frames:
    """Trajectory sampled at the replay's frames.

    ``key`` are the animation key times in frames (playback time * fps); ``t`` the simulated times.
    """

    key: np.ndarray  # (F,)
    t: np.ndarray  # (F,) [s]
    q: np.ndarray  # (F, nq)
    x: np.ndarray | None  # (F, m) [m]
    p_cap: np.ndarray | None  # (F, m) [Pa]
    p_head: np.ndarray | None  # (F, m) [Pa]
    force: np.ndarray | None  # (F, m) [N]
    fps: float
    speed: float


def _arr(traj, name):
    a = getattr(traj, name, None)
    if a is None:
        return None
    a = np.asarray(a)
    if a.dtype.kind not in "iuf":  # str, complex, bool, object: not a replayable number array
        raise VizError(
            f"trajectory `{name}` must hold real numbers, got an array of dtype {a.dtype}; "
            "the file is damaged or was not written by hydropin. Fix: re-run the simulation and save it again"
        )
    return a.astype(float)


#: Trajectory columns drawn per cylinder, with their units (for messages).
_CYLINDER_COLUMNS = {"x": "m", "p_cap": "Pa", "p_head": "Pa", "force": "N"}


def _check_finite(view: "RobotView", key: str, a: np.ndarray, t: np.ndarray) -> None:
    """:class:`VizError` naming the first cylinder and time at which column ``key`` is NaN or inf."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    rows = np.nonzero(bad.any(axis=1))[0]
    col = int(np.argmax(bad[rows[0]]))
    name = view.cylinders[col].name if col < view.m else str(col)
    raise VizError(
        f"trajectory `{key}` of robot '{view.name}' is NaN or inf for cylinder '{name}' from "
        f"t = {t[rows[0]]:.6g} s ({rows.size} of {t.size} samples); expected finite values "
        f"[{_CYLINDER_COLUMNS[key]}]. The simulation diverged or the file is damaged; fix: re-run the "
        "simulation (e.g. a smaller `max_step` or another method) and save it again"
    )


def _design_error(what: str, expected: str, got) -> VizError:
    text = repr(got)
    if len(text) > 60:
        text = text[:57] + "..."
    return VizError(
        f"the trajectory's design table is malformed: `{what}` must be {expected}, got {text}. "
        "The file is damaged or was edited; fix: re-run the simulation and save it again"
    )


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_numbers(what: str, v, n: int | None) -> None:
    """``v`` is a finite number (``n`` None) or a list of ``n`` finite numbers, else VizError."""
    if n is None:
        if not _is_number(v):
            raise _design_error(what, "a finite number", v)
        return
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(_is_number(x) for x in v)):
        raise _design_error(what, f"a list of {n} finite numbers", v)


def check_design_table(robot, design) -> None:
    """Types and sizes of a trajectory's design table (``Trajectory.design``), before it is applied.

    The table comes from a file: a hand-edited or damaged one must give one clear message, not
    a ``KeyError`` or ``TypeError`` from deep inside :func:`hydropin.trajectory.robot_for_trajectory`.
    Values (positive areas, ...) are checked by the robot itself when the variant is built.
    """
    from collections.abc import Mapping

    if not isinstance(design, Mapping):
        raise _design_error("design", "a table (mapping)", design)
    names = list(getattr(robot, "cylinder_names", [c.name for c in getattr(robot, "cylinders", ())]))
    rows = design.get("cylinders", [])
    if not isinstance(rows, (list, tuple)):
        raise _design_error("cylinders", "a list of cylinder tables", rows)
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise _design_error(f"cylinders[{i}]", "a cylinder table", row)
        name = row.get("name")
        if not isinstance(name, str) or name not in names:
            raise _design_error(f"cylinders[{i}].name", f"one of the robot's cylinders {names}", name)
        for k, v in row.items():  # every other field is a number, the two pins are 3-vectors [m]
            if k == "name":
                continue
            if k == "mid_length_given":
                if not isinstance(v, bool):
                    raise _design_error(f"cylinders[{i}].mid_length_given", "true or false", v)
                continue
            _check_numbers(f"cylinders[{i}].{k} (cylinder '{name}')", v,
                           3 if k in ("base_point", "rod_point") else None)
    fluid = design.get("fluid", {})
    if not isinstance(fluid, Mapping):
        raise _design_error("fluid", "a table of fluid settings", fluid)
    for k, v in fluid.items():
        _check_numbers(f"fluid.{k}", v, None)
    model = robot.model
    if "joint_damping" in design:
        _check_numbers("joint_damping", design["joint_damping"], model.nv)
    if "q_nominal" in design:
        _check_numbers("q_nominal", design["q_nominal"], model.nq)


def _check_identity(name: str, fingerprint: str | None, traj) -> None:
    """Same robot name and (when both are known) the same structure fingerprint, else :class:`VizError`."""
    saved = getattr(traj, "robot_name", None)
    if saved is not None and str(saved) != name:
        raise VizError(
            f"trajectory was saved for robot '{saved}' but the robot to draw is '{name}'; "
            f"fix: load the matching robot (hp.load_robot('{saved}'), CLI `--robot {saved}`)"
        )
    fp = getattr(traj, "robot_fingerprint", "") or ""
    if fp and fingerprint and fp != fingerprint:
        raise VizError(
            f"trajectory of robot '{name}' was simulated with a different model (fingerprint {fp}, "
            f"this robot: {fingerprint}: other joints or cylinders); fix: load the URDF/annotations "
            "it was simulated with"
        )


def robot_for_replay(robot, traj):
    """The design ``traj`` was simulated with, given the robot loaded by name.

    A trajectory of a design variant (``robot.replace_cylinder(...)``, an optimised design) stores
    its cylinder table; :func:`hydropin.trajectory.robot_for_trajectory` rebuilds that variant so the
    replay draws the variant's attachments, not the nominal ones. Returns ``robot`` itself when the
    designs match, for a :class:`RobotView`, or for trajectories without design data.

    Raises
    ------
    VizError
        The trajectory belongs to another robot (name) or another structure (joints, cylinders).
    """
    if isinstance(robot, RobotView) or not isinstance(getattr(robot, "model", None), pin.Model):
        return robot  # robot_view() reports non-robots
    if not getattr(traj, "design_fingerprint", ""):
        return robot  # older files / duck-typed trajectories: drawn with the given design
    _check_identity(str(getattr(robot, "name", robot.model.name)), _fingerprint(robot), traj)
    from hydropin.errors import HydropinError
    from hydropin.trajectory import robot_for_trajectory

    check_design_table(robot, getattr(traj, "design", {}))
    try:
        return robot_for_trajectory(robot, traj)
    except HydropinError as exc:
        raise VizError(f"cannot replay this trajectory on robot '{robot.name}': {exc}") from exc
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        # what check_design_table does not foresee still gets one line, not a traceback
        raise VizError(
            f"cannot replay this trajectory on robot '{robot.name}': its design table is malformed "
            f"({type(exc).__name__}: {exc}); fix: re-run the simulation and save it again"
        ) from exc


def check_trajectory(view: RobotView, traj) -> None:
    """Validate that ``traj`` can be replayed on ``view`` (non-empty, same robot, right shapes)."""
    t = _arr(traj, "t")
    q = _arr(traj, "q")
    if t is None or q is None:
        raise VizError(
            f"`traj` must be a hydropin.Trajectory with `t` and `q`, got {type(traj).__name__}; "
            "fix: pass hp.simulate(...) output or hp.Trajectory.load(path)"
        )
    _check_identity(view.name, view.fingerprint, traj)
    if t.ndim != 1 or t.size == 0:
        raise VizError(
            f"trajectory of robot '{view.name}' is empty (`t` has shape {t.shape}); "
            "expected at least one sample. Fix: simulate with duration > 0 or check the saved file"
        )
    nq = view.model.nq
    if q.shape != (t.size, nq):
        raise VizError(
            f"trajectory `q` has shape {q.shape}, expected ({t.size}, {nq}) for robot '{view.name}' "
            f"(nq = {nq}); fix: replay it on the robot it was simulated with"
        )
    if not np.all(np.isfinite(t)):
        raise VizError(f"trajectory `t` of robot '{view.name}' contains NaN or inf; the file is damaged")
    if not np.all(np.isfinite(q)):
        rows = np.nonzero(~np.isfinite(q).all(axis=1))[0]
        raise VizError(
            f"trajectory `q` of robot '{view.name}' contains NaN or inf from t = {t[rows[0]]:.6g} s "
            f"({rows.size} of {t.size} samples); the simulation diverged. Fix: re-run it (e.g. a smaller "
            "`max_step` or another method) and save it again"
        )
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise VizError("trajectory `t` must be non-decreasing")
    for key in _CYLINDER_COLUMNS:
        a = _arr(traj, key)
        if a is not None and a.size and a.shape != (t.size, view.m):
            raise VizError(
                f"trajectory `{key}` has shape {a.shape}, expected ({t.size}, {view.m}) for the "
                f"{view.m} cylinder(s) of robot '{view.name}'; fix: replay it on the robot it was simulated with"
            )
        if a is not None and a.size:
            _check_finite(view, key, a, t)


def sample_frames(view: RobotView, traj, *, fps: float = 30.0, speed: float = 1.0) -> Frames:
    """Resample ``traj`` at ``fps`` playback frames per second, playing ``speed`` x real time.

    Frame ``k`` shows simulated time ``t0 + k * speed / fps``; the last sample is always shown.
    Configurations are interpolated on the manifold (``pin.interpolate``) when ``nq != nv``.
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise VizError(f"`fps` must be a positive number of frames per second, got {fps!r}")
    if not (speed > 0 and math.isfinite(speed)):
        raise VizError(f"`speed` must be a positive playback factor (1 = real time), got {speed!r}")
    check_trajectory(view, traj)
    t = _arr(traj, "t")
    q = _arr(traj, "q")
    t0, t1 = float(t[0]), float(t[-1])
    n_float = (t1 - t0) / speed * fps
    if not n_float <= MAX_FRAMES:  # also catches inf / NaN; a huge fps would exhaust memory
        raise VizError(
            f"the replay would have {n_float:.3g} frames ({t1 - t0:.3g} s simulated at speed {speed:g} and "
            f"{fps:g} fps), more than the limit of {MAX_FRAMES}; fix: lower `fps` (CLI --fps) or raise "
            "`speed` (--speed)"
        )
    n = int(math.floor(n_float + 1e-9)) + 1
    ts = t0 + np.arange(n) * (speed / fps)
    key = np.arange(n, dtype=float)
    if t1 - ts[-1] > 1e-9 * max(1.0, abs(t1)):
        ts = np.append(ts, t1)
        key = np.append(key, (t1 - t0) / speed * fps)
    if t.size == 1:
        idx = np.zeros(ts.size, dtype=int)
        alpha = np.zeros(ts.size)
    else:
        idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
        dt = t[idx + 1] - t[idx]
        alpha = np.where(dt > 0, (ts - t[idx]) / np.where(dt > 0, dt, 1.0), 0.0).clip(0.0, 1.0)

    def lerp(a):
        if a is None or a.size == 0:
            return None
        if t.size == 1:
            return np.repeat(a[:1], ts.size, axis=0)
        return a[idx] + alpha[:, None] * (a[idx + 1] - a[idx])

    if view.model.nq == view.model.nv or t.size == 1:
        qs = lerp(q)
    else:
        qs = np.array([pin.interpolate(view.model, q[i], q[i + 1], a) for i, a in zip(idx, alpha)])
    return Frames(
        key=key, t=ts, q=qs, x=lerp(_arr(traj, "x")), p_cap=lerp(_arr(traj, "p_cap")),
        p_head=lerp(_arr(traj, "p_head")), force=lerp(_arr(traj, "force")), fps=float(fps), speed=float(speed),
    )


def still_frames(view: RobotView, q=None, *, p_cap=None, p_head=None) -> Frames:
    """A single frame at configuration ``q`` (default: the robot's nominal posture, else neutral).

    ``p_cap``, ``p_head`` (m,) [Pa] colour the chambers; without them they are drawn grey.
    """
    if q is None:
        q = view.q_nominal if view.q_nominal is not None else pin.neutral(view.model)
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (view.model.nq,):
        raise VizError(
            f"`q` has shape {q.shape}, expected ({view.model.nq},) for robot '{view.name}'"
        )
    pc = None if p_cap is None else np.asarray(p_cap, dtype=float).reshape(1, view.m)
    ph = None if p_head is None else np.asarray(p_head, dtype=float).reshape(1, view.m)
    return Frames(key=np.zeros(1), t=np.zeros(1), q=q[None, :], x=None, p_cap=pc, p_head=ph,
                  force=None, fps=30.0, speed=1.0)


# --------------------------------------------------------------------------------------------
# Kinematics of everything drawn, per frame
# --------------------------------------------------------------------------------------------
@dataclass
class Poses:
    geom: np.ndarray  # (F, ng, 4, 4) placements oMg (without mesh scale)
    base: np.ndarray  # (F, m, 3) base pin positions [m]
    rod: np.ndarray  # (F, m, 3) rod pin positions [m]
    joints: np.ndarray  # (F, njoints, 3) joint origins [m]


def compute_poses(view: RobotView, frames: Frames) -> Poses:
    model = view.model
    data = model.createData()
    gm = view.visual_model
    gd = gm.createData() if gm is not None else None
    F = frames.q.shape[0]
    ng = len(gm.geometryObjects) if gm is not None else 0
    geom = np.empty((F, ng, 4, 4))
    base = np.empty((F, view.m, 3))
    rod = np.empty((F, view.m, 3))
    joints = np.empty((F, model.njoints, 3))
    for k in range(F):
        pin.forwardKinematics(model, data, frames.q[k])
        if gm is not None:
            pin.updateGeometryPlacements(model, data, gm, gd)
            for j in range(ng):
                geom[k, j] = gd.oMg[j].homogeneous
        for i, c in enumerate(view.cylinders):
            base[k, i] = data.oMi[c.base_joint].act(c.base_point)
            rod[k, i] = data.oMi[c.rod_joint].act(c.rod_point)
        for j in range(model.njoints):
            joints[k, j] = data.oMi[j].translation
    return Poses(geom=geom, base=base, rod=rod, joints=joints)


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations -> (F, 4) quaternions [x, y, z, w], sign-continuous over frames.

    Shepperd's method in numpy (scipy.spatial would add 0.3 s of import to every recording).
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = m00 + m11 + m22
    q = np.empty((len(R), 4))
    # pick, per frame, the largest of w, x, y, z to divide by (numerically safe)
    cand = np.stack([tr, m00, m11, m22], axis=1)
    k = np.argmax(cand, axis=1)
    for case in range(4):
        i = k == case
        if not np.any(i):
            continue
        r = R[i]
        if case == 0:
            s = np.sqrt(1.0 + tr[i]) * 2.0
            q[i] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s, 0.25 * s], axis=1)
        elif case == 1:
            s = np.sqrt(1.0 + m00[i] - m11[i] - m22[i]) * 2.0
            q[i] = np.stack([0.25 * s, (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                             (r[:, 2, 1] - r[:, 1, 2]) / s], axis=1)
        elif case == 2:
            s = np.sqrt(1.0 + m11[i] - m00[i] - m22[i]) * 2.0
            q[i] = np.stack([(r[:, 0, 1] + r[:, 1, 0]) / s, 0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s,
                             (r[:, 0, 2] - r[:, 2, 0]) / s], axis=1)
        else:
            s = np.sqrt(1.0 + m22[i] - m00[i] - m11[i]) * 2.0
            q[i] = np.stack([(r[:, 0, 2] + r[:, 2, 0]) / s, (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for j in range(1, len(q)):
        if np.dot(q[j], q[j - 1]) < 0:
            q[j] = -q[j]
    return q


def _axis_frames(u: np.ndarray) -> np.ndarray:
    """(F, 3) unit axes -> (F, 3, 3) rotations whose local y axis is ``u`` (smooth roll)."""
    mean = u.mean(axis=0)
    ref = np.eye(3)[int(np.argmin(np.abs(mean)))]  # least aligned world axis: never parallel
    e3 = ref[None, :] - (u @ ref)[:, None] * u
    e3 /= np.linalg.norm(e3, axis=1, keepdims=True)
    e1 = np.cross(u, e3)
    return np.stack([e1, u, e3], axis=2)


# --------------------------------------------------------------------------------------------
# Camera framing
# --------------------------------------------------------------------------------------------
@dataclass
class Framing:
    center: np.ndarray  # (3,) world point put at the origin of the view
    radius: float  # [m] bounding-sphere radius around center
    direction: np.ndarray  # (3,) unit vector from center towards the camera
    distance: float  # [m] camera distance from center
    fov: float  # [deg] vertical field of view


def frame_camera(points: np.ndarray, radii: np.ndarray, *, fov: float = 40.0, min_aspect: float = 1.2) -> Framing:
    """Camera that sees all spheres (``points`` (P, 3), ``radii`` (P,)) from the side of the motion.

    ``fov`` is the vertical field of view [deg]; the fit holds for windows at least ``min_aspect``
    times wider than high (the 4:3 and 16:9 of usual browser windows).
    """
    lo = (points - radii[:, None]).min(axis=0)
    hi = (points + radii[:, None]).max(axis=0)
    center = 0.5 * (lo + hi)
    radius = float(np.max(np.linalg.norm(points - center, axis=1) + radii))
    radius = max(radius, 1e-3)
    # Plane of motion: the direction of least spread of the drawn points (PCA).
    cov = np.cov((points - points.mean(axis=0)).T) if len(points) > 2 else np.eye(3)
    w, V = np.linalg.eigh(cov)
    if w[1] > 0 and w[0] < 0.05 * w[1]:
        n = V[:, 0]
        if np.dot(n, [0.3, -1.0, 0.0]) < 0:  # look from the front (-y), x to the right
            n = -n
        d = n + 0.35 * np.array([0.0, 0.0, 1.0]) + 0.25 * np.cross([0.0, 0.0, 1.0], n)
    else:
        d = np.array([1.0, -1.6, 0.9])  # generic 3/4 view from the front right
    d /= np.linalg.norm(d)
    # Tight fit: extents of the spheres across the view (right, up) and along it (towards the
    # camera); near points look bigger, so each one is fitted at its own depth.
    up = np.array([0.0, 0.0, 1.0]) - d[2] * d
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(d, up) * -1.0
    rel = points - center
    tan_v = math.tan(math.radians(fov) / 2.0)
    tan_h = tan_v * min_aspect
    depth = rel @ d  # towards the camera
    need_v = (np.abs(rel @ up) + radii) / tan_v + depth + radii
    need_h = (np.abs(rel @ right) + radii) / tan_h + depth + radii
    dist = 1.05 * float(max(need_v.max(), need_h.max(), 1e-3))

    def extents(c, dist):
        # screen extents in units of the half field of view (|.| <= 1 is visible)
        v = points - (c + d * dist)
        z = np.maximum(-(v @ d) - radii, 1e-9)  # depth of each sphere's nearest point
        xr, yr = v @ right, v @ up
        return ((xr - radii) / (z * tan_h)).min(), ((xr + radii) / (z * tan_h)).max(), \
            ((yr - radii) / (z * tan_v)).min(), ((yr + radii) / (z * tan_v)).max()

    # Perspective makes the nearer side look bigger: recentre on the projected box and refit the
    # distance a few times (converges in 2-3 steps; the sphere fit above is the safe start).
    for _ in range(6):
        x0, x1, y0, y1 = extents(center, dist)
        center = center + right * (0.5 * (x0 + x1) * dist * tan_h) + up * (0.5 * (y0 + y1) * dist * tan_v)
        x0, x1, y0, y1 = extents(center, dist)
        fill = max(x1 - x0, y1 - y0) / 2.0
        dist *= float(np.clip(fill / 0.92, 0.5, 2.0))
    x0, x1, y0, y1 = extents(center, dist)
    if max(-x0, x1, -y0, y1) > 1.0:  # never cut anything off: fall back towards the safe fit
        dist *= max(-x0, x1, -y0, y1) / 0.95
    return Framing(center=center, radius=radius, direction=d, distance=dist, fov=fov)


# --------------------------------------------------------------------------------------------
# Scene writing
# --------------------------------------------------------------------------------------------
@dataclass
class Track:
    path: str  # scene path below /meshcat/<ROOT>
    prop: str
    jstype: str
    values: np.ndarray  # (F, k)


@dataclass
class SceneInfo:
    """What was drawn (paths, framing), used by tests, the HTML legend and the CLI."""

    robot: str
    frames: int
    duration: float  # [s] playback duration
    sim_duration: float  # [s]
    fps: float
    speed: float
    framing: Framing
    cylinder_paths: dict
    tank_pressure: float
    supply_pressure: float
    tracks: int = 0
    pressures: bool = False  # chambers coloured by pressure (else grey)


def _cyl_geom(radius, height=1.0):
    import meshcat.geometry as mg

    return mg.Cylinder(height, radius)


def _material(color, opacity=1.0):
    import meshcat.geometry as mg

    kw = {"color": int(color)}
    if opacity < 1.0:
        kw.update(transparent=True, opacity=float(opacity))
    return mg.MeshLambertMaterial(**kw)


def _rgb_int(rgb) -> int:
    r, g, b = (int(round(255 * float(c))) for c in rgb)
    return (r << 16) + (g << 8) + b


def _load_geometry_object(vis_node, g: pin.GeometryObject):
    """Put one pin GeometryObject into ``vis_node`` (meshes read from file, primitives as shapes)."""
    import meshcat.geometry as mg
    from pinocchio.visualize import meshcat_visualizer as pmv

    ext = Path(g.meshPath).suffix.lower() if g.meshPath else ""
    obj = None
    if ext in (".dae", ".obj", ".stl"):
        if not Path(g.meshPath).is_file():
            raise VizError(f"mesh of visual '{g.name}' not found: '{g.meshPath}'")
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
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            obj = pmv.loadPrimitive(g)
        if obj is None:
            raise VizError(
                f"visual '{g.name}' has an unsupported geometry ({type(g.geometry).__name__}, "
                f"mesh '{g.meshPath}'); expected a box, sphere, cylinder, capsule or a .dae/.obj/.stl mesh"
            )
    rgba = np.asarray(g.meshColor, dtype=float)
    material = mg.MeshPhongMaterial(color=_rgb_int(rgba[:3]))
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


def path_segment(name: str, taken=None) -> str:
    """A user name (link, cylinder) as one meshcat scene-path segment.

    ``/`` would split it into several nodes and ``<object>`` is meshcat's own node name; both are
    replaced. With ``taken`` (a set), a name already used gets a ``~2``, ``~3``... suffix (then
    added to ``taken``). The viewer shows segments as text (dat.GUI text nodes), so no HTML
    escaping is done here: that happens where text enters the page (:mod:`.recorder`).
    """
    seg = str(name).replace("/", "_") or "_"
    if seg == "<object>":
        seg = "_object_"
    if taken is not None:
        base, k = seg, 2
        while seg in taken:
            seg, k = f"{base}~{k}", k + 1
        taken.add(seg)
    return seg


def node_path(node) -> str:
    """Scene path (``/meshcat/...``) of a visualizer node."""
    return node.path.lower()


def _draw_robot(root, view: RobotView, frames: Frames, *, forces: bool):
    """Draw one robot under the visualizer node ``root``.

    Returns (tracks, points, radii, cylinder_paths); track paths are relative to ``root``, points
    (P, 3) and radii (P,) bound everything drawn, in ``root``'s frame.
    """
    poses = compute_poses(view, frames)
    F = frames.q.shape[0]
    tracks: list[Track] = []

    # ---- links --------------------------------------------------------------------------------
    sphere_pts, sphere_r = [poses.joints.reshape(-1, 3)], [np.full(F * view.model.njoints, 0.0)]
    gm = view.visual_model
    if gm is not None:
        links: set = set()
        for j, g in enumerate(gm.geometryObjects):
            path = f"robot/{path_segment(g.name, links)}"
            _load_geometry_object(root[path], g)
            scale = np.asarray(g.meshScale, dtype=float).reshape(3)
            T0 = poses.geom[0, j] @ np.diag(np.append(scale, 1.0))
            root[path].set_transform(T0)  # also sets the node's static scale (animation keeps it)
            if F > 1:
                tracks.append(Track(path, "position", "vector3", poses.geom[:, j, :3, 3]))
                tracks.append(Track(path, "quaternion", "quaternion", _quat_xyzw(poses.geom[:, j, :3, :3])))
            corners = _aabb_corners(g, scale)  # (8, 3) in the geometry frame
            pts = np.einsum("fij,cj->fci", poses.geom[:, j, :3, :3], corners) + poses.geom[:, j, None, :3, 3]
            sphere_pts.append(pts.reshape(-1, 3))
            sphere_r.append(np.zeros(pts.shape[0] * pts.shape[1]))

    # ---- cylinders ----------------------------------------------------------------------------
    cyl_paths = {}
    cyl_segments: set = set()
    span = None
    if view.m:
        allp = np.concatenate([poses.base.reshape(-1, 3), poses.rod.reshape(-1, 3), poses.joints.reshape(-1, 3)])
        span = float(np.max(np.ptp(allp, axis=0))) if len(allp) > 1 else 1.0
    fmax = None
    if forces and frames.force is not None:
        fmax = float(np.max(np.abs(frames.force))) or 1.0
    for i, c in enumerate(view.cylinders):
        p_b, p_r = poses.base[:, i], poses.rod[:, i]
        axis = p_r - p_b
        length = np.linalg.norm(axis, axis=1)
        if np.any(length < 1e-9):
            raise VizError(f"cylinder '{c.name}': base and rod pins coincide in some frame; cannot draw its axis")
        u = axis / length[:, None]
        R = _axis_frames(u)
        L = c.stroke
        r_b = max(math.sqrt(c.cap_area / math.pi), 0.004 * span)
        r_r = max(min(math.sqrt(max(c.cap_area - c.head_area, 0.0) / math.pi), 0.8 * r_b), 0.4 * r_b)
        l_min = float(min(length.min(), c.mid_length - L / 2))
        d0 = min(0.12 * c.mid_length, max(2.0 * r_b, 0.03 * c.mid_length))
        gap = 0.04 * c.mid_length + 2.0 * r_b
        Lv = min(L, max(l_min - d0 - gap, 0.3 * l_min))
        k = Lv / L
        x = frames.x[:, i] if frames.x is not None else length - c.mid_length
        x = np.clip(x, -L / 2, L / 2)
        s_p = d0 + k * (x + L / 2)  # piston position along the axis from the base pin
        s_e = d0 + Lv  # gland (head end of the barrel)
        t_p = max(0.06 * Lv, 0.3 * r_b)  # piston thickness (drawn, not physical)
        base = f"cylinders/{path_segment(c.name, cyl_segments)}"
        cyl_paths[c.name] = node_path(root[base])
        node = root[base]
        rgb = {}
        for name, p in (("cap", frames.p_cap), ("head", frames.p_head)):
            if p is None:  # no pressures (still drawing): neutral grey chambers
                rgb[name] = None
            else:
                rgb[name] = rgb_from_pressure(p[:, i], view.tank_pressure, view.supply_pressure)
        c0 = {n: (_rgb_int(v[0]) if v is not None else 0x9A9CA4) for n, v in rgb.items()}
        parts = {
            "base_eye": (mg_sphere(1.15 * r_b), _material(_DARK)),
            "end_cap": (_cyl_geom(1.04 * r_b), _material(_DARK)),
            "cap": (_cyl_geom(r_b), _material(c0["cap"])),
            "piston": (_cyl_geom(1.1 * r_b, t_p), _material(_DARK)),
            "head": (_cyl_geom(r_b), _material(c0["head"])),
            "gland": (_cyl_geom(1.12 * r_b, max(0.05 * Lv, 0.25 * r_b)), _material(_DARK)),
            "rod": (_cyl_geom(r_r), _material(_SILVER)),
            "rod_eye": (mg_sphere(1.0 * r_b), _material(_DARK)),
        }
        for name, (geom, mat) in parts.items():
            node[name].set_object(geom, mat)
        T = np.tile(np.eye(4), (F, 1, 1))
        T[:, :3, :3] = R
        T[:, :3, 3] = p_b
        node.set_transform(T[0])
        if F > 1:
            tracks.append(Track(base, "position", "vector3", p_b))
            tracks.append(Track(base, "quaternion", "quaternion", _quat_xyzw(R)))

        def seg(name, a, b, animate):
            a = np.broadcast_to(np.asarray(a, dtype=float), (F,))
            b = np.broadcast_to(np.asarray(b, dtype=float), (F,))
            ln = np.maximum(b - a, 1e-6)
            pos = np.zeros((F, 3))
            pos[:, 1] = 0.5 * (a + b)
            sc = np.ones((F, 3))
            sc[:, 1] = ln
            M = np.diag([1.0, ln[0], 1.0, 1.0])
            M[1, 3] = pos[0, 1]
            node[name].set_transform(M)
            if animate and F > 1:
                tracks.append(Track(f"{base}/{name}", "position", "vector3", pos))
                tracks.append(Track(f"{base}/{name}", "scale", "vector3", sc))

        def at(name, s, animate):
            s = np.broadcast_to(np.asarray(s, dtype=float), (F,))
            M = np.eye(4)
            M[1, 3] = s[0]
            node[name].set_transform(M)
            if animate and F > 1:
                pos = np.zeros((F, 3))
                pos[:, 1] = s
                tracks.append(Track(f"{base}/{name}", "position", "vector3", pos))

        at("base_eye", 0.0, False)
        seg("end_cap", 0.0, d0, False)
        seg("cap", d0, s_p - t_p / 2, True)
        at("piston", s_p, True)
        seg("head", s_p + t_p / 2, s_e, True)
        at("gland", s_e, False)
        seg("rod", s_p, length, True)
        at("rod_eye", length, True)
        for name, v in rgb.items():
            if F > 1 and v is not None:
                tracks.append(Track(f"{base}/{name}/<object>", "material.color", "color", v))
        if fmax is not None:
            alen = 0.18 * span
            arrow = node["force"]
            shaft = _cyl_geom(0.45 * r_r)
            arrow["shaft"].set_object(shaft, _material(_ARROW))
            Ms = np.diag([1.0, 0.75, 1.0, 1.0])
            Ms[1, 3] = 0.375
            arrow["shaft"].set_transform(Ms)
            from pinocchio.visualize.meshcat_visualizer import Cone

            arrow["head"].set_object(Cone(1.0, 1.3 * r_r), _material(_ARROW))
            Mh = np.diag([1.0, 0.25, 1.0, 1.0])
            Mh[1, 3] = 0.875
            arrow["head"].set_transform(Mh)
            sy = frames.force[:, i] / fmax * alen
            sy = np.where(np.abs(sy) < 1e-6, 1e-6, sy)
            pos = np.zeros((F, 3))
            pos[:, 1] = length
            sc = np.ones((F, 3))
            sc[:, 1] = sy
            # static pose with a positive scale: a negative one would be decomposed by three.js
            # into a 180-degree turn that the scale track would then flip a second time
            M = np.diag([1.0, abs(sy[0]), 1.0, 1.0])
            M[1, 3] = length[0]
            arrow.set_transform(M)
            if F > 1:
                tracks.append(Track(f"{base}/force", "position", "vector3", pos))
                tracks.append(Track(f"{base}/force", "scale", "vector3", sc))
        sphere_pts += [p_b, p_r]
        sphere_r += [np.full(F, 1.2 * r_b), np.full(F, 1.2 * r_b)]

    pts = np.concatenate(sphere_pts)
    rad = np.concatenate(sphere_r)
    return tracks, pts, rad, cyl_paths


def build_scene(vis, view: RobotView, frames: Frames, *, forces: bool = False, loop: bool = True) -> SceneInfo:
    """Write the robot, its cylinders, the camera and (for several frames) the animation to ``vis``.

    Parameters
    ----------
    vis : meshcat.Visualizer
        Any visualizer: a live one or one whose window records commands (:mod:`.recorder`).
    view : RobotView
    frames : Frames
        One frame gives a still drawing; several give an animation with meshcat's time slider.
    forces : bool
        Draw force arrows (needs ``frames.force``).
    loop : bool
        Loop the animation (else it plays once and stops at the end).
    """
    return build_scenes(vis, [("", view, frames)], forces=forces, loop=loop)


def build_scenes(vis, items, *, forces: bool = False, loop: bool = True, gap: float = 0.25) -> SceneInfo:
    """Several robots side by side (e.g. designs to compare), one camera, one animation.

    Parameters
    ----------
    items : list of (name, RobotView, Frames)
        Drawn left to right under ``/meshcat/hydropin/<name>`` (the first with name ``""`` directly
        under ``/meshcat/hydropin``); all share the playback clock.
    gap : float
        Space between neighbours as a fraction of the widest robot.
    """
    import meshcat.transformations as mtf
    from meshcat.animation import Animation, AnimationClip, AnimationTrack

    top = vis[ROOT]
    drawn = []
    for name, view, frames in items:
        root = top[name] if name else top
        tracks, pts, rad, cyl_paths = _draw_robot(root, view, frames, forces=forces)
        drawn.append((name, view, frames, root, tracks, pts, rad, cyl_paths))
    # side by side along world x, which is the screen's horizontal for arms moving in x-z
    all_pts, all_rad = [], []
    if len(drawn) > 1:
        widths = [float(np.ptp(p[:, 0]) + 2 * r.max()) for *_, p, r, _ in drawn]
        step = (1.0 + gap) * max(widths)
    for k, (name, view, frames, root, tracks, pts, rad, cyl_paths) in enumerate(drawn):
        offset = np.zeros(3)
        if len(drawn) > 1:
            offset[0] = k * step - float(pts[:, 0].min())
            root.set_transform(mtf.translation_matrix(offset))
        all_pts.append(pts + offset)
        all_rad.append(rad)
    fr = frame_camera(np.concatenate(all_pts), np.concatenate(all_rad))
    _place_camera(vis, top, fr)

    F = max(f.q.shape[0] for _, _, f, *_ in drawn)
    if F > 1:
        fps = drawn[0][2].fps
        anim = Animation(default_framerate=fps)
        for name, view, frames, root, tracks, *_ in drawn:
            times = [float(v) for v in frames.key]
            n = len(times)
            for tr in tracks:
                p = root[tr.path].path
                clip = anim.clips.get(p)
                if clip is None:
                    clip = anim.clips[p] = AnimationClip(fps=fps)
                vals = [[float(v) for v in row] for row in np.asarray(tr.values).reshape(n, -1)]
                clip.tracks[tr.prop] = AnimationTrack(tr.prop, tr.jstype, list(times), vals)
        vis.set_animation(anim, play=True, repetitions=(10**9 if loop else 1))
    name, view, frames, root, tracks, pts, rad, cyl_paths = drawn[0]
    return SceneInfo(
        robot=" | ".join(v.name if not n else n for n, v, *_ in drawn),
        frames=F,
        duration=float(max(f.key[-1] for _, _, f, *_ in drawn) / frames.fps),
        sim_duration=float(max(f.t[-1] - f.t[0] for _, _, f, *_ in drawn)),
        fps=frames.fps,
        speed=frames.speed,
        framing=fr,
        cylinder_paths={(f"{n}/" if n else "") + c: p for n, *_rest in drawn for c, p in _rest[-1].items()},
        tank_pressure=view.tank_pressure,
        supply_pressure=view.supply_pressure,
        tracks=sum(len(d[4]) for d in drawn),
        pressures=any(f.p_cap is not None or f.p_head is not None for _, _, f, *_ in drawn),
    )


def _place_camera(vis, top, fr: Framing) -> None:
    import meshcat.transformations as mtf

    # meshcat 0.3.2 cannot move the orbit target from the origin: shift the scene instead
    shift = mtf.translation_matrix(-fr.center)
    vis["/meshcat"].set_transform(shift)
    vis["/Grid"].set_transform(shift)
    vis["/Axes"].set_property("visible", False)
    # light background: the pressure colours (dark blue .. yellow) stay readable against it
    vis["/Background"].set_property("top_color", [0.98, 0.98, 0.98])
    vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
    cam = fr.direction * fr.distance  # world offset of the camera from the centre
    vis["/Cameras/default"].set_transform(np.eye(4))
    # the camera lives in a frame rotated by +90 deg about x (three.js is y-up): world (a, b, c)
    # is local (a, c, -b)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(cam[0]), float(cam[2]), float(-cam[1])])
    vis["/Cameras/default/rotated/<object>"].set_property("fov", float(fr.fov))
    vis["/Cameras/default/rotated/<object>"].set_property("near", float(max(fr.distance - 4 * fr.radius, fr.radius * 0.01)))
    vis["/Cameras/default/rotated/<object>"].set_property("far", float(fr.distance + 8 * fr.radius))


def _aabb_corners(g, scale) -> np.ndarray:
    """(8, 3) corners of a geometry's local bounding box, mesh scale applied (origin if unknown)."""
    try:
        geo = g.geometry
        geo.computeLocalAABB()
        lo = np.asarray(geo.aabb_local.min_, dtype=float)
        hi = np.asarray(geo.aabb_local.max_, dtype=float)
    except Exception:  # noqa: BLE001 - a geometry without a box just does not widen the framing
        return np.zeros((1, 3))
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return np.zeros((1, 3))
    c = np.array([[a, b, d] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for d in (lo[2], hi[2])])
    return c * scale


def mg_sphere(r):
    import meshcat.geometry as mg

    return mg.Sphere(r)
