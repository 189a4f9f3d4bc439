"""Step 2 of the data flow: a URDF and its annotations -> a :class:`~hydropin.model.robot.Robot`.

:func:`load_robot` reads a URDF once, hands the same text to Pinocchio and to the annotation reader
(:mod:`hydropin.io.annotations`), resolves every attachment link to a Pinocchio joint and a point in
that joint's frame (:func:`hydropin.model.variants.resolve_cylinder`), and applies the mid-stroke rule.
Bundled robots and example-robot-data names are found by :mod:`hydropin.io.locate`.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from hydropin.errors import AnnotationError, ModelError, RobotNotFoundError
from hydropin.io.annotations import (
    HydraulicsSpec,
    check_range,
    parse_number,
    read_annotations,
    read_sidecar,
    read_urdf_annotations,
)
from hydropin.io.locate import (
    ERD_NAMES,
    ERD_PREFIX,
    bundled_robots,
    erd_name_available,
    erd_relative,
    example_robot_data_share,
    example_robot_data_urdf,
    resolve_urdf_reference,
)
from hydropin.model.parts import Fluid
from hydropin.model.robot import Robot, own_model
from hydropin.model.stops import with_derived_damping
from hydropin.model.validation import (
    check_mass_matrix,
    check_model,
    check_urdf_structure,
    validate_cylinder_numbers,
    yourdfpy_findings,
)
from hydropin.model.variants import resolve_cylinder
from hydropin.physics.configuration import joint_kind, joint_kind_name
from hydropin.physics.frames import resolve_frame, resolve_joint
from hydropin.physics.plant.environment import DEFAULT_FRICTION_VELOCITY, JointFriction
from hydropin.progress import announce

__all__ = ["load_robot", "bundled_robots", "default_nominal", "locate_robot", "robot_name"]


def default_nominal(model) -> np.ndarray:
    """The nominal posture of joints that ``[nominal]`` leaves out, shape (nq,) [rad or m].

    1-DOF joints: 0 (Pinocchio's neutral configuration) when 0 lies within the joint's limits, else
    the midpoint of the limits: a posture the URDF forbids would put every mid-stroke length in the
    wrong place. A 0 exactly on a limit (a gripper closed on its stop) is moved inside by
    :data:`NOMINAL_LIMIT_MARGIN` of the range, so that a joint sagging from rest is not past its limit.
    Limits with lower >= upper (e.g. 0/0) or infinite ones count as "no limits".
    Joints with ``nq != nv`` sit at ``pin.neutral``: a continuous joint at θ = 0, i.e. ``(1, 0)``;
    a free-flyer (floating base) at the origin with the identity quaternion ``(0, 0, 0, 0, 0, 0, 1)``
    (give its standing height in ``[nominal]``); a spherical joint at the identity quaternion.
    """
    q = pin.neutral(model).copy()
    lo = np.asarray(model.lowerPositionLimit, dtype=float)
    hi = np.asarray(model.upperPositionLimit, dtype=float)
    for j in range(1, model.njoints):
        if model.nqs[j] != 1 or model.nvs[j] != 1:
            continue   # unit blocks (cos, sin) / quaternions: the neutral value is the only sensible default
        k = model.idx_qs[j]
        limited = np.isfinite(lo[k]) and np.isfinite(hi[k]) and lo[k] < hi[k]
        if limited and not lo[k] <= q[k] <= hi[k]:
            q[k] = 0.5 * (lo[k] + hi[k])
        elif limited and q[k] in (lo[k], hi[k]):
            q[k] += NOMINAL_LIMIT_MARGIN * (hi[k] - lo[k]) * (1.0 if q[k] == lo[k] else -1.0)
    return q


#: Fraction of a joint's range by which a default nominal posture on a limit is moved inside.
NOMINAL_LIMIT_MARGIN = 1e-2


def _nominal_block(model, jid: int, value: Any, source: str) -> np.ndarray:
    """The q entries (nq of the joint) of an annotation's ``[nominal]`` value for joint ``jid``.

    A number for a 1-DOF joint [rad or m]; a continuous joint's angle θ [rad] -> ``(cos θ, sin θ)``;
    7 numbers for a free-flyer (x, y, z [m], quaternion x, y, z, w) and 4 for a spherical joint
    (quaternion). Quaternions are normalised (written values are rounded); one far from norm 1
    (by more than 1e-3) is a typing error.
    """
    joint = model.joints[jid]
    short, name = joint.shortname(), model.names[jid]
    nq, nv = int(joint.nq), int(joint.nv)
    vals = np.atleast_1d(np.asarray(value, dtype=float))
    expected = {1: "one number [rad or m]"}.get(nq, "")
    if nq == 2 and nv == 1:  # continuous: the angle
        if vals.shape == (1,):
            return np.array([np.cos(vals[0]), np.sin(vals[0])])
        expected = "its angle θ in rad (one number; hydropin stores (cos θ, sin θ))"
    elif nq == 1 and vals.shape == (1,):
        return vals
    elif nq in (4, 7) and vals.shape == (nq,):
        out = vals.copy()
        quat = out[nq - 4:]
        r = float(np.linalg.norm(quat))
        if abs(r - 1.0) > 1e-3:
            raise AnnotationError(f"{source}: nominal posture of joint '{name}': the quaternion (x, y, z, w) = "
                                  f"{quat.tolist()} has norm {r:.6g}; expected 1 (identity: 0, 0, 0, 1).")
        out[nq - 4:] = quat / r
        return out
    else:
        expected = expected or ("7 numbers: x, y, z [m] then the quaternion x, y, z, w" if nq == 7 else
                                "4 numbers: the quaternion x, y, z, w")
    raise AnnotationError(f"{source}: nominal posture of joint '{name}' ({short}) is {vals.tolist()}; expected "
                          f"{expected}.")


def robot_name(spec: HydraulicsSpec, urdf_path: Path, sidecar_name: str | None = None,
               urdf_name: str = "") -> str:
    """The one name of a robot, whichever way it is loaded.

    In this order: ``name`` in the annotations; the stem of the sidecar that annotates it
    (``z1_3cyl.hydro.toml`` -> ``z1_3cyl``; a bundled sidecar's is its bundled name); for an
    example-robot-data URDF (by name, prefix or path) its example-robot-data name
    (:data:`~hydropin.io.locate.ERD_NAMES`: ``ur5_robot.urdf`` -> ``ur5``, else the file's stem:
    ``z1.urdf`` -> ``z1``); for another URDF its ``<robot name>`` (``urdf_name``) without a ``_description``
    suffix, else the file's stem. A renamed or moved URDF file keeps its robot's name.
    """
    if spec.name:
        return spec.name
    if sidecar_name:
        return sidecar_name
    posix = urdf_path.resolve().as_posix()
    try:
        share = (example_robot_data_share() / "example-robot-data" / "robots").resolve().as_posix() + "/"
    except RobotNotFoundError:
        share = None
    if share is not None and posix.startswith(share):
        rel = posix[len(share):]
        return next((key for key, value in ERD_NAMES.items() if value == rel), urdf_path.stem)
    name = urdf_name[: -len("_description")] if urdf_name.endswith("_description") else urdf_name
    return name or urdf_path.stem


def _joint_friction(model, spec: HydraulicsSpec, source: str) -> np.ndarray:
    """The Coulomb joint friction F_c per velocity (nv,) [N·m or N]: the URDF's ``<dynamics friction>``
    (Pinocchio's ``model.friction``), replaced on every joint by ``joint_friction = F`` and per joint by a
    ``joint_friction`` table. A floating base has none."""
    f = np.asarray(model.friction, dtype=float).copy()
    if spec.joint_friction is not None:
        f[:] = spec.joint_friction
    for joint, value in spec.friction.items():
        jid = resolve_joint(model, joint, what=f"{source}: joint_friction", error=AnnotationError)
        f[model.idx_vs[jid]:model.idx_vs[jid] + model.joints[jid].nv] = value
    for jid in range(1, model.njoints):
        if getattr(joint_kind(model.joints[jid]), "kind", "") == "free" and model.names[jid] not in spec.friction:
            f[model.idx_vs[jid]:model.idx_vs[jid] + model.joints[jid].nv] = 0.0
    return f


def _say_friction(name: str, model, spec: HydraulicsSpec) -> None:
    """One line at load when the robot carries joint Coulomb friction (from the URDF or the annotations)."""
    f = np.asarray(model.friction, dtype=float)
    if not np.any(f > 0):
        return
    v_f = DEFAULT_FRICTION_VELOCITY if spec.joint_friction_velocity is None else spec.joint_friction_velocity
    on = [(model.names[j], float(f[model.idx_vs[j]])) for j in range(1, model.njoints)
          if model.joints[j].nv and f[model.idx_vs[j]] > 0]
    given = spec.joint_friction is not None or spec.friction
    origin = "the annotations'" if given else "the URDF's <dynamics friction>"
    listed = ", ".join(f"{n} {v:g}" for n, v in on[:8]) + (", ..." if len(on) > 8 else "")
    announce(f"robot '{name}': {origin} joint Coulomb friction −F_c·tanh(q̇/v_f), v_f = {v_f:g} rad/s, on "
             f"{len(on)} joint(s) [N·m or N]: {listed}; `joint_friction = 0` in the annotations (or "
             "load_robot(..., joint_friction=0)) drops it (docs/annotations.md).")


def _build(urdf_path: Path, package_dirs: Sequence[str], spec: HydraulicsSpec, name: str | None, *,
           floating_base: bool = False) -> Robot:
    """The Robot of a URDF and its annotations; ``floating_base``: the URDF's root link hangs on a
    Pinocchio free-flyer joint named ``"root_joint"`` (q gains 7 entries, v 6)."""
    source = spec.source
    text = urdf_path.read_text(encoding="utf-8")
    check_urdf_structure(text, str(urdf_path))   # clear messages before Pinocchio's raw exceptions
    try:
        # The free-flyer is Pinocchio's own root joint (name "root_joint"); nothing else changes in the tree.
        model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer()) if floating_base else \
            pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        found = yourdfpy_findings(text)
        raise ModelError(f"{urdf_path}: Pinocchio could not build the model: {exc}"
                         + (f" (yourdfpy: {'; '.join(found)})" if found else "")) from None
    check_model(model, str(urdf_path))
    q_nom = default_nominal(model)
    for joint, value in spec.nominal.items():
        if joint == "root_joint" and spec.floating_base and not floating_base:
            continue   # load_robot(..., floating_base=False) fixed the base the annotation lets float
        if not model.existJointName(joint):
            raise AnnotationError(f"{source}: nominal posture names unknown joint '{joint}'; joints: "
                                  f"{list(model.names)[1:]}.")
        jid = resolve_joint(model, joint, what=f"{source}: nominal posture", error=AnnotationError)
        iq = model.idx_qs[jid]
        q_nom[iq:iq + model.nqs[jid]] = _nominal_block(model, jid, value, source)
    # A Pinocchio user expects the URDF's <dynamics damping> (model.damping) to be the joint damping;
    # an explicit `joint_damping` replaces it on every joint, per-joint [damping] entries win over both.
    if spec.joint_damping is None:
        damping = np.asarray(model.damping, dtype=float).copy()
    else:
        damping = np.full(model.nv, spec.joint_damping)
        urdf_d = np.asarray(model.damping, dtype=float)
        replaced = [model.names[j] for j in range(1, model.njoints) if model.joints[j].nv
                    and urdf_d[model.idx_vs[j]] not in (0.0, spec.joint_damping)
                    and model.names[j] not in spec.damping]
        if replaced:  # documented (docs/annotations.md), so a log line (`hydropin -v`), not a warning
            logging.getLogger("hydropin").info(
                "%s: `joint_damping` = %g replaces the URDF's <dynamics damping> of %d joint(s) (%s); remove "
                "`joint_damping` to keep the URDF's values, or give per-joint [damping] entries.",
                source, spec.joint_damping, len(replaced),
                ", ".join(replaced[:4]) + (", ..." if len(replaced) > 4 else ""))
    # A floating base is no joint: `joint_damping` (a drag on the whole robot) does not apply to it.
    for jid in range(1, model.njoints):
        if getattr(joint_kind(model.joints[jid]), "kind", "") == "free" and model.names[jid] not in spec.damping:
            damping[model.idx_vs[jid]:model.idx_vs[jid] + model.joints[jid].nv] = 0.0
    for joint, value in spec.damping.items():
        if not model.existJointName(joint):
            raise AnnotationError(f"{source}: damping names unknown joint '{joint}'; joints: {list(model.names)[1:]}.")
        jid = resolve_joint(model, joint, what=f"{source}: [damping]", error=AnnotationError)
        damping[model.idx_vs[jid]:model.idx_vs[jid] + max(model.joints[jid].nv, 1)] = value   # every DOF of it
    if spec.end_effector is not None:   # by kind, body frame first (a link and a joint may share the name)
        try:
            resolve_frame(model, spec.end_effector, what=f"{source}: end_effector", error=AnnotationError)
        except AnnotationError:
            if ":" in spec.end_effector:   # "joint:NAME": resolve_frame's message names the kinds
                raise
            raise AnnotationError(f"{source}: unknown end_effector frame '{spec.end_effector}'; frames: "
                                  f"{sorted({f.name for f in model.frames})}.") from None
    model.friction[:] = _joint_friction(model, spec, source)
    check_mass_matrix(model, q_nom, str(urdf_path))
    for c in spec.cylinders:
        validate_cylinder_numbers(c, source)
    cylinders = tuple(resolve_cylinder(model, c, q_nom, source) for c in spec.cylinders)
    cylinders = with_derived_damping(model, q_nom, cylinders)   # stops left undamped in the file
    fluid = Fluid(spec.bulk_modulus, spec.supply_pressure, spec.tank_pressure, spec.bulk_modulus_slope,
                  spec.valve_regularization, **spec.circuit)
    elements = () if spec.joint_friction_velocity is None or not np.any(model.friction > 0) else \
        (JointFriction(velocity=spec.joint_friction_velocity),)
    name = robot_name(spec, urdf_path, name, model.name)
    _say_friction(name, model, spec)
    return Robot(
        name=name, elements=elements, model=own_model(model), cylinders=cylinders, fluid=fluid,
        joint_damping=damping, q_nominal=q_nom, end_effector=spec.end_effector, urdf_path=urdf_path,
        urdf_text=text, package_dirs=tuple(package_dirs), source=source,
    )


def _with_friction_arguments(spec: HydraulicsSpec, friction: Any, velocity: Any, key: str) -> HydraulicsSpec:
    """``spec`` with load_robot's ``joint_friction`` / ``joint_friction_velocity`` arguments (checked as the
    annotation keys are) in place of the annotations' own."""
    where = f"load_robot({key!r})"
    changes: dict[str, Any] = {}
    if friction is not None:
        if isinstance(friction, Mapping):
            table = {}
            for joint, value in friction.items():
                f = parse_number(value, f"{where}: joint_friction", str(joint))
                if f < 0:
                    raise AnnotationError(f"{where}: joint_friction of joint '{joint}' must be >= 0 (N·m or N), "
                                          f"got {f:g}.")
                check_range(f, f"{where}: joint_friction", str(joint), limit="joint_friction")
                table[str(joint)] = f
            changes.update(joint_friction=None, friction=table)
        else:
            f = parse_number(friction, where, "joint_friction")
            if f < 0:
                raise AnnotationError(f"{where}: `joint_friction` must be >= 0 (N·m or N; 0 drops the URDF's "
                                      f"<dynamics friction>), got {f:g}.")
            check_range(f, where, "joint_friction")
            changes.update(joint_friction=f, friction={})
    if velocity is not None:
        v = parse_number(velocity, where, "joint_friction_velocity")
        if not v > 0:
            raise AnnotationError(f"{where}: `joint_friction_velocity` must be > 0 (rad/s or m/s), got {v:g}.")
        check_range(v, where, "joint_friction_velocity")
        changes["joint_friction_velocity"] = v
    return dataclasses.replace(spec, **changes) if changes else spec


def _no_annotations(urdf_path: Path, shown: str, text: str) -> AnnotationError:
    """The error for a URDF without cylinders: what to write, with the joint and link names it needs."""
    try:
        model = pin.buildModelFromXML(text)
        joints = [f"{model.names[j]} ({joint_kind_name(model.joints[j].shortname())})"
                  for j in range(1, model.njoints)]
        links = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY})
        names = f" Joints: {', '.join(joints)}. Links: {', '.join(links)}."
    except (RuntimeError, ValueError):
        names = ""
    stem = Path(shown).stem if not shown.startswith(ERD_PREFIX) else shown[len(ERD_PREFIX):].split("/")[0]
    stem = stem.replace("_description", "")
    return AnnotationError(
        f"{shown}: no hydraulic annotations. Add a <hydro:hydraulics> element with at least one cylinder "
        f"(docs/annotations.md), or write a sidecar {stem}.hydro.toml (docs/tutorial.md) and pass it: "
        f"`hydropin simulate {shown} --annotations {stem}.hydro.toml` (Python: "
        f"`load_robot({shown!r}, annotations='{stem}.hydro.toml')`).{names}"
    )


def locate_robot(robot: str | os.PathLike) -> tuple[Path, str | None, str, str, list[str]]:
    """Where :func:`load_robot` finds ``robot`` (nothing parsed): ``(file, bundled name or None, origin, shown,
    example-robot-data folders)``; the file is a URDF or a sidecar ``.toml``. Raises RobotNotFoundError."""
    key = str(robot)
    path = Path(robot)
    name: str | None = None
    if path.is_dir():
        raise RobotNotFoundError(f"{path} is a folder, not a robot file; pass a URDF, a sidecar .hydro.toml, or a "
                                 f"bundled robot name ({sorted(bundled_robots())}).")
    erd_dirs: list[str] = []
    if key.startswith(ERD_PREFIX):
        path = example_robot_data_urdf(key)
        erd_dirs = [str(example_robot_data_share())]
        origin_robot = ERD_PREFIX + erd_relative(key)
        shown = key
    elif path.exists():
        origin_robot, shown = str(path.resolve()), key
    else:
        bundled = bundled_robots()
        if key in bundled:
            path, name = bundled[key], key
            origin_robot, shown = key, key
        elif erd_name_available(key):
            path = example_robot_data_urdf(key)
            erd_dirs = [str(example_robot_data_share())]
            origin_robot = ERD_PREFIX + erd_relative(key)
            shown = key
        else:
            raise RobotNotFoundError(
                f"no robot '{robot}': not a file, and not a bundled robot ({sorted(bundled)}). Pass a URDF path, "
                "a sidecar .hydro.toml, one of the bundled names, or an example-robot-data name (panda, ur10, "
                "z1, ...; needs `pip install 'hydropin[robots]'`)."
            )
    return path, name, origin_robot, shown, erd_dirs


def load_robot(robot: str | os.PathLike, annotations: str | os.PathLike | Mapping[str, Any] | None = None, *,
               package_dirs: Sequence[str] = (), floating_base: bool | None = None,
               joint_friction: float | Mapping[str, float] | None = None,
               joint_friction_velocity: float | None = None) -> Robot:
    """Load a hydraulic robot.

    Parameters
    ----------
    robot : str or path
        One of, in this order of lookup:

        - a URDF file with ``<hydro:hydraulics>`` annotations, or a sidecar ``*.hydro.toml`` that
          names its URDF (``urdf = "..."``);
        - a bundled robot name (see ``hydropin robots``: ``paper_2dof``, ``ur5``, ``hyq`` …);
        - ``"example-robot-data:<path>"`` (a file under example-robot-data's ``robots/`` folder,
          e.g. ``"example-robot-data:panda_description/urdf/panda.urdf"``) or
          ``"example-robot-data:<name>"``, or a bare example-robot-data name (``"panda"``,
          ``"ur10"``, ``"z1"`` …; see :data:`ERD_NAMES`) that is not a bundled name. These URDFs
          carry no cylinders: give ``annotations``.
    annotations : str, path or dict, optional
        A sidecar TOML for a URDF that carries no (or other) annotations; it wins over the URDF's. A dict
        holds what the TOML file would: its ``[hydraulics]`` table (``{"version": 1, "bulk_modulus": ...,
        "cylinder": [...]}``) or the whole document (``{"hydraulics": {...}}``).
    package_dirs : sequence of str
        Extra folders for ``package://`` mesh lookup (viewer only).
    floating_base : bool, optional
        None (default): what the annotation says (``floating_base = true``, default false).
        True: the URDF's root link hangs on a free-flyer joint ``"root_joint"`` (q gains
        position + quaternion (x, y, z, w), 7 entries; v gains 6, linear then angular velocity in
        the base frame); False: a fixed base even if the annotation says otherwise.
    joint_friction : float or dict, optional
        The joint Coulomb friction F_c [N·m or N] of ``−F_c tanh(q̇/v_f)``: one number for every joint
        (0 drops the URDF's ``<dynamics friction>``) or ``{joint: F_c}``; wins over the annotations'
        ``joint_friction``. None (default): the annotations', else the URDF's.
    joint_friction_velocity : float, optional
        Its regularisation velocity v_f > 0 [rad/s or m/s] (default: the annotations', else
        :data:`~hydropin.physics.plant.environment.DEFAULT_FRICTION_VELOCITY`).

    Returns
    -------
    Robot
        Named by :func:`robot_name` (one name whichever way it is loaded). Its ``origin`` records how it
        was found (saved with every trajectory, so that
        ``hydropin replay`` finds the robot again); ``origin["floating_base"]`` is there when the
        base floats or the keyword overrode the annotation (a reload passes it back).

    Raises
    ------
    RobotNotFoundError, AnnotationError, ModelError
    """
    key = str(robot)
    path, name, origin_robot, shown, erd_dirs = locate_robot(robot)
    sidecar: HydraulicsSpec | None = read_annotations(annotations) if annotations is not None else None
    if sidecar is not None and isinstance(annotations, (str, os.PathLike)) \
            and str(annotations).endswith(".hydro.toml"):   # the sidecar names the robot it annotates
        name = Path(annotations).name[: -len(".hydro.toml")]
    if path.name.endswith(".toml"):
        if sidecar is not None:
            raise AnnotationError(
                f"{path} is already an annotation file; pass it alone (`hydropin simulate {path}`), or a URDF "
                "with `--annotations` (Python: `annotations=`)."
            )
        sidecar = read_sidecar(path)
        if sidecar.urdf is None:
            raise AnnotationError(f"{path}: a sidecar loaded on its own needs `urdf = \"...\"` naming the URDF it "
                                  "annotates.")
        urdf_path, dirs = resolve_urdf_reference(sidecar.urdf, path.parent)
        if name is None and path.name.endswith(".hydro.toml"):
            name = path.name[: -len(".hydro.toml")]
    else:
        urdf_path, dirs = path.resolve(), [str(path.resolve().parent), *erd_dirs]
    if not urdf_path.is_file():
        if urdf_path.is_dir():
            raise RobotNotFoundError(f"URDF {urdf_path} is a folder, not a URDF file; name the .urdf file itself.")
        raise RobotNotFoundError(f"URDF {urdf_path} does not exist.")
    try:
        text = urdf_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotNotFoundError(f"URDF {urdf_path} cannot be read: {exc}.") from None
    inline = read_urdf_annotations(text, str(urdf_path))
    spec = sidecar if sidecar is not None else inline
    if spec is None:
        raise _no_annotations(urdf_path, shown, text)
    spec = _with_friction_arguments(spec, joint_friction, joint_friction_velocity, key)
    origin = {"robot": origin_robot, "annotations": str(Path(annotations).resolve())
              if isinstance(annotations, (str, os.PathLike)) else None}
    if floating_base is not None and not isinstance(floating_base, (bool, np.bool_)):
        raise ModelError(f"load_robot({key!r}): `floating_base` must be True, False or None (the annotation's "
                         f"choice), got {floating_base!r} ({type(floating_base).__name__}).")
    floating = spec.floating_base if floating_base is None else bool(floating_base)
    if floating or floating_base is not None:   # recorded only then: fixed-base origins stay as they were
        origin["floating_base"] = floating
    built = _build(urdf_path, list(dirs) + list(package_dirs), spec, name, floating_base=floating)
    return dataclasses.replace(built, origin=origin)
