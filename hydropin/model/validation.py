"""The checks every robot passes, however it was built (step 2 of the data flow, at the door).

Numbers of cylinders and fluid (type, sign, plausible range with the unit in the message), the
joint damping and nominal posture against the model, the Pinocchio model's joints and mass
matrix, and the pressures of a state. :class:`hydropin.model.robot.Robot` runs :func:`validate_robot` on
construction, so a loaded robot, a design variant and a ``dataclasses.replace`` copy are checked
alike; nothing here runs inside an engine's time loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from hydropin.errors import AnnotationError, ModelError, StateError, warn
from hydropin.io.annotations import (
    LIMITS,
    CylinderSpec,
    check_circuit_numbers,
    check_cylinder_numbers,
    check_fluid_numbers,
    check_friction_model,
    check_range,
)
from hydropin.physics.configuration import JOINT_KINDS, check_configuration
from hydropin.physics.schema import CIRCUIT_CYLINDER_NAMES, CIRCUIT_FLUID_NAMES

__all__ = ["PRESSURE_MARGIN", "LIMIT_TOLERANCE", "SUPPLY_WARN_RANGE", "check_pressures", "validate_robot",
           "warn_suspicious", "check_model", "check_mass_matrix", "validate_cylinder_numbers", "check_mid_length",
           "pressure_band", "pressures_accepted", "check_urdf_structure", "yourdfpy_findings", "yourdfpy_urdf"]


def validate_cylinder_numbers(s: CylinderSpec | Any, where: str, *, points_only: bool = False) -> None:
    """Type, sign, plausible range (unit in the message) of every number of a cylinder, head area below
    cap area, attachment points within reach; the rules of annotation files (:mod:`annotations`).

    ``points_only``: ``s`` has the numbers of a validated cylinder and other attachment points (a design
    variant's commonest change): only what those change is checked, the points and a given mid-stroke
    length, with the same rules and messages.
    """
    cw = f"{where}: cylinder '{s.name}'"
    if points_only:
        if s.mid_length is not None:
            check_mid_length(s.mid_length, where, s.name)
        _check_points(s, cw)
        return
    for key in ("cap_area", "head_area", "stroke", "cap_dead_volume", "head_dead_volume"):
        val = getattr(s, key)
        if isinstance(val, bool) or not np.isfinite(val) or val < 0 or (val == 0 and key != "head_area"):
            rule = ">= 0 (0: a plunger)" if key == "head_area" else "> 0"
            raise AnnotationError(f"{where}: cylinder '{s.name}': `{key}` must be {rule} and finite, got {val:g}.")
    for key in ("flow_coefficient", "viscous_friction"):
        val = getattr(s, key)
        if isinstance(val, bool) or not np.isfinite(val) or val < 0:
            raise AnnotationError(f"{where}: cylinder '{s.name}': `{key}` must be >= 0 and finite, got {val:g}.")
    if s.mid_length is not None and (not np.isfinite(s.mid_length) or s.mid_length <= 0):
        raise AnnotationError(f"{where}: cylinder '{s.name}': `mid_length` must be > 0 and finite (m), "
                              f"got {s.mid_length:g}.")
    check_cylinder_numbers({k: getattr(s, k) for k in (
        "cap_area", "head_area", "stroke", "cap_dead_volume", "head_dead_volume", "flow_coefficient",
        "viscous_friction", "mid_length", *CIRCUIT_CYLINDER_NAMES)}, cw)
    check_friction_model(getattr(s, "friction_model", "stribeck"), s.coulomb_friction, s.static_friction, cw)
    _check_points(s, cw)


_MID_RANGE = LIMITS["mid_length"][:2]


def check_mid_length(mid_length: float, where: str, name: str) -> None:
    """The mid-stroke length [m] of cylinder ``name`` must be finite, > 0 and plausible (the messages of
    :func:`validate_cylinder_numbers`)."""
    lo, hi = _MID_RANGE
    if mid_length > 0 and lo <= mid_length <= hi:   # check_range's test (False for NaN)
        return
    cw = f"{where}: cylinder '{name}'"
    if not np.isfinite(mid_length) or mid_length <= 0:
        raise AnnotationError(f"{cw}: `mid_length` must be > 0 and finite (m), got {mid_length:g}.")
    check_range(float(mid_length), cw, "mid_length")


_XYZ_RANGE = LIMITS["xyz"][:2]


def _check_points(s: CylinderSpec | Any, cw: str) -> None:
    points = ((s.base.xyz, s.rod_end.xyz) if isinstance(s, CylinderSpec) else (s.base_point, s.rod_point))
    lo, hi = _XYZ_RANGE
    for name, xyz in zip(("base", "rod_end"), points):
        for c in xyz:
            if not lo <= float(c) <= hi:   # check_range's test; its message names the point (NaN too)
                check_range(float(c), f"{cw} `{name}`", "xyz")


#: Pressures of a state may leave [tank, supply] (a load or a closing valve can push a chamber
#: above supply, suction pulls below tank; the linear oil model allows both) by at most this many
#: supply spans (supply − tank) on either side; further out they are typing or unit errors.
PRESSURE_MARGIN = 3.0


def pressure_band(fl) -> tuple[float, float]:
    """The chamber pressures [Pa] a state may hold: :data:`PRESSURE_MARGIN` supply spans beyond tank and supply."""
    span = fl.supply_pressure - fl.tank_pressure
    return fl.tank_pressure - PRESSURE_MARGIN * span, fl.supply_pressure + PRESSURE_MARGIN * span


def pressures_accepted(fl, p: np.ndarray) -> np.ndarray:
    """Elementwise: the pressures ``p`` [Pa] :func:`check_pressures` accepts (inside :func:`pressure_band`,
    β(p) > 0); False for NaN (a caller on a fast path then takes the checked one)."""
    lo, hi = pressure_band(fl)
    return (p >= lo) & (p <= hi) & (fl.bulk_modulus + fl.bulk_modulus_slope * p > 0)


def check_pressures(robot, p_cap: np.ndarray, p_head: np.ndarray) -> None:
    """Raise :class:`StateError` for chamber pressures far outside [tank, supply] (more than
    :data:`PRESSURE_MARGIN` supply spans beyond either end) or where β(p) ≤ 0."""
    fl = robot.fluid
    lo, hi = pressure_band(fl)
    for side, p in (("p_cap", p_cap), ("p_head", p_head)):
        bad = np.flatnonzero((p < lo) | (p > hi))
        if bad.size:
            i = int(bad[0])
            raise StateError(
                f"robot '{robot.name}': cylinder '{robot.cylinders[i].name}': `{side}` = {p[i]:.4g} Pa is far outside "
                f"[tank, supply] = [{fl.tank_pressure:.4g}, {fl.supply_pressure:.4g}] Pa "
                f"(allowed: {PRESSURE_MARGIN:g} supply spans beyond either end, [{lo:.4g}, {hi:.4g}] Pa). "
                "Give pressures in Pa; if this is the balanced rest state, the load needs more supply pressure "
                "or bigger cylinders."
            )
        beta = fl.bulk_modulus + fl.bulk_modulus_slope * p
        if np.any(beta <= 0):
            i = int(np.flatnonzero(beta <= 0)[0])
            raise StateError(f"robot '{robot.name}': cylinder '{robot.cylinders[i].name}': β({side} = {p[i]:.4g} Pa) = "
                             f"{beta[i]:.4g} Pa is not > 0; raise the pressure or `bulk_modulus`.")


def unlimited_mask(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Joints without usable limits: lower = upper = 0 (URDF without <limit>), non-finite, or huge."""
    return ((lower == 0) & (upper == 0)) | ~np.isfinite(lower) | ~np.isfinite(upper) | (np.abs(lower) > 1e300)


#: How far [rad or m] the nominal posture may lie outside the URDF joint limits (rounding only).
LIMIT_TOLERANCE = 1e-6


def validate_robot(robot) -> None:
    """The checks every :class:`Robot` passes on construction (loaded, variant, or replaced).

    Fluid (:func:`~hydropin.io.annotations.check_fluid_numbers`), every cylinder's numbers, the joint
    damping (shape ``(nv,)``, finite, >= 0, plausible), the nominal posture (shape ``(nq,)``,
    finite, unit (cos, sin) pairs and quaternions, inside the URDF joint limits up to
    :data:`LIMIT_TOLERANCE`; a joint with
    lower = upper = 0 counts as unlimited). Then :func:`warn_suspicious`: warnings, not errors, for
    a supply pressure in the wrong unit and a cylinder shorter than its stroke.
    """
    where = f"robot '{robot.name}'"
    fl = robot.fluid
    check_fluid_numbers(fl.bulk_modulus, fl.bulk_modulus_slope, fl.supply_pressure, fl.tank_pressure,
                        fl.valve_regularization, f"{where}: fluid", error=ModelError)
    check_circuit_numbers({name: getattr(fl, name) for name in CIRCUIT_FLUID_NAMES}, fl.supply_pressure,
                          fl.tank_pressure, f"{where}: fluid", error=ModelError)

    for c in robot.cylinders:
        validate_cylinder_numbers(c, where)
    model = robot.model
    d = robot.joint_damping
    if not isinstance(d, np.ndarray) or d.shape != (model.nv,) or not np.issubdtype(d.dtype, np.number) \
            or np.iscomplexobj(d) or d.dtype == bool:
        raise ModelError(f"{where}: `joint_damping` must be {model.nv} real numbers (one per joint velocity), "
                         f"got {np.asarray(d).dtype} of shape {np.shape(d)}.")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ModelError(f"{where}: `joint_damping` must be finite and >= 0 N·m·s/rad, got {d.tolist()}.")
    for k, val in enumerate(d):
        check_range(float(val), where, f"joint_damping[{k}]", error=ModelError, limit="damping")
    q = robot.q_nominal
    if not isinstance(q, np.ndarray) or q.shape != (model.nq,) or not np.all(np.isfinite(q)):
        raise ModelError(f"{where}: `q_nominal` must be {model.nq} finite numbers, got {np.asarray(q).tolist()}.")
    try:   # (cos θ, sin θ) pairs and quaternions of unit norm: a posture Pinocchio's kinematics mean
        check_configuration(model, q)
    except StateError as exc:
        raise ModelError(f"{where}: `q_nominal`: {exc}") from None
    lower, upper = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    free = unlimited_mask(lower, upper)
    # unlimited entries (a free-flyer's ±1.8e308) left out of the span first: upper − lower would overflow
    tol = LIMIT_TOLERANCE * np.maximum(1.0, np.abs(np.where(free, 0.0, upper) - np.where(free, 0.0, lower)))
    out = np.flatnonzero(~free & ((q < lower - tol) | (q > upper + tol)))
    if out.size:
        i = int(out[0])
        joint = next((model.names[j] for j in range(1, model.njoints)
                      if model.idx_qs[j] <= i < model.idx_qs[j] + model.nqs[j]), str(i))
        raise AnnotationError(
            f"{robot.source or where}: the nominal posture of joint '{joint}' ({q[i]:.6g} rad or m) is outside its "
            f"URDF limits [{lower[i]:.6g}, {upper[i]:.6g}] (tolerance {tol[i]:.1g}); fix the nominal posture or the "
            "limits."
        )
    warn_suspicious(robot)


#: Supply pressures [Pa] outside this interval are allowed (the hard limits are wider, see
#: :mod:`hydropin.physics.schema`) but warned about: mobile and industrial hydraulics run at about 1 to
#: 40 MPa, so 70 or 21 here is most likely bar or MPa (errors), and 7000 kPa (a warning).
SUPPLY_WARN_RANGE = (2.0e5, 1.0e8)


def warn_suspicious(robot) -> None:
    """Warn (:class:`HydropinWarning`) about numbers that are allowed but probably not meant.

    A supply pressure outside :data:`SUPPLY_WARN_RANGE` (a unit mistake), and a cylinder whose
    mid-stroke pin-to-pin length is shorter than its stroke (no real cylinder is: its body holds
    the whole stroke, so the fully retracted length ``mid_length − L/2`` exceeds ``L/2``).
    """
    where = f"robot '{robot.name}'"
    ps = robot.fluid.supply_pressure
    lo, hi = SUPPLY_WARN_RANGE
    if not lo <= ps <= hi:
        warn(f"{where}: `supply_pressure` = {ps:.4g} Pa is {'below' if ps < lo else 'above'} "
             f"{lo if ps < lo else hi:.4g} Pa; hydraulic supplies run at about 1e6 to 4e7 Pa. Did you give "
             "bar, kPa or MPa instead of Pa? (70 bar = 7e6 Pa, 21 MPa = 2.1e7 Pa.)")
    for c in robot.cylinders:
        if c.mid_length < c.stroke:
            warn(f"{where}: cylinder '{c.name}': the mid-stroke length `mid_length` = {c.mid_length:.4g} m is "
                 f"shorter than the stroke L = {c.stroke:.4g} m, but a cylinder's body holds its whole stroke, "
                 "so its pin-to-pin length is always longer than L. Check the attachment points (`mid_length` "
                 "follows them when it is not given), `mid_length` and `stroke`, and their units (m).")


def links_of(model, j: int) -> list[str]:
    """Names of the links (body frames) moved by joint ``j`` (its own name when there are none)."""
    return [f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint == j] or [model.names[j]]


#: Joints with one coordinate per velocity (``nq == nv == 1``).
ONE_DOF_JOINTS = frozenset(s for s, k in JOINT_KINDS.items() if k.kind in ("revolute", "prismatic"))
#: Joints whose configuration is longer than their velocity (``nq > nv``), with unit-norm blocks
#: (:func:`hydropin.physics.configuration.unit_groups`): continuous (``(cos θ, sin θ)``), free-flyer
#: (position + quaternion x, y, z, w) and spherical (quaternion). The set the compiled engine's
#: :func:`hydropin.engines.compiled.symbolic.joint_table` accepts.
MULTI_COORDINATE_JOINTS = frozenset(s for s, k in JOINT_KINDS.items() if k.kind in ("continuous", "free", "spherical"))


def check_model(model, source: str) -> None:
    """Joint types, finite and plausible placements, physical inertias (mass >= 0, a positive
    semi-definite rotational inertia).

    Joint types: revolute and prismatic (axis-aligned or not), continuous (Pinocchio's RUBX/Y/Z and
    RevoluteUnboundedUnaligned, ``q = (cos θ, sin θ)``), free-flyer and spherical joints. Others
    (planar, translation, helical, composite, universal …) raise :class:`ModelError` naming the
    joint. URDF ``<mimic>`` joints: Pinocchio builds them as independent joints unless asked for
    ``mimic=True`` (:func:`hydropin.model.robot.load_robot` never asks), so hydropin treats a mimicking
    joint as a joint of its own, with its own coordinate, velocity and damping (the mimic relation is
    not enforced: see docs/annotations.md); a ``JointModelMimic`` in a model built by hand is refused.
    """
    for j in range(model.njoints):
        links = links_of(model, j)
        t = np.asarray(model.jointPlacements[j].translation)
        if not np.all(np.isfinite(t)) or np.any(np.abs(t) > 1e4):
            raise ModelError(f"{source}: joint '{model.names[j]}' is placed at {t.tolist()} m; every <origin> must be "
                             "finite and within 1e4 m.")
        inertia = model.inertias[j]
        mass, rot = float(inertia.mass), np.asarray(inertia.inertia)
        if not np.isfinite(mass) or mass < 0 or mass > 1e7:
            raise ModelError(f"{source}: the links {links} moved by joint '{model.names[j]}' have a mass of "
                             f"{mass:g} kg; a <mass> must be >= 0 and at most 1e7 kg. Fix their <inertial> elements.")
        if not np.all(np.isfinite(rot)) or not np.all(np.isfinite(np.asarray(inertia.lever))):
            raise ModelError(f"{source}: the links {links} moved by joint '{model.names[j]}' have a non-finite "
                             "<inertia> or <origin>; fix their <inertial> elements.")
        eig = np.linalg.eigvalsh(0.5 * (rot + rot.T))
        if eig.size and eig[0] < -1e-9 * max(1e-12, float(np.max(np.abs(eig)))):
            raise ModelError(f"{source}: the links {links} moved by joint '{model.names[j]}' have a rotational inertia "
                             f"that is not positive semi-definite (eigenvalues {np.round(eig, 12).tolist()} kg·m²); "
                             "fix ixx..izz in their <inertia> elements.")
    for j in range(1, model.njoints):
        joint = model.joints[j]
        short = joint.shortname()
        if joint.nq != joint.nv and short not in MULTI_COORDINATE_JOINTS:
            raise ModelError(
                f"{source}: joint '{model.names[j]}' ({short}) has nq={joint.nq} != nv={joint.nv}; hydropin "
                "supports revolute, prismatic, continuous (RUB*), free-flyer and spherical joints, not "
                f"{short.replace('JointModel', '')}. Make it revolute or prismatic (type=\"revolute\" with "
                "<limit>), continuous, or fixed in the URDF."
            )
        if short not in MULTI_COORDINATE_JOINTS and short not in ONE_DOF_JOINTS:
            raise ModelError(
                f"{source}: joint '{model.names[j]}' is a {short} (nq={joint.nq}, nv={joint.nv}); hydropin supports "
                "revolute, prismatic, continuous (RUB*), free-flyer and spherical joints. Change its type in "
                "the URDF (a mimic joint: load it without mimic=True, as load_robot does)."
            )


def check_mass_matrix(model, q: np.ndarray, source: str) -> None:
    """Refuse a model whose joint-space mass matrix M(q_nominal) is singular: a joint that moves no
    mass or inertia (a massless moving link) makes the dynamics undefined (NaN accelerations)."""
    if model.nv == 0:
        return
    data = model.createData()
    M = np.array(pin.crba(model, data, q))
    M = np.triu(M) + np.triu(M, 1).T
    if not np.all(np.isfinite(M)):
        raise ModelError(f"{source}: the mass matrix at the nominal posture is not finite; "
                         "check the <inertial> elements.")
    eig = np.linalg.eigvalsh(M)
    if eig[0] <= 1e-12 * max(1.0, float(eig[-1])):
        v = model.idx_vs
        weakest = int(np.argmin(np.diag(M)))
        joint = next((model.names[j] for j in range(1, model.njoints) if v[j] <= weakest < v[j] + model.nvs[j]), "?")
        raise ModelError(
            f"{source}: the joint-space mass matrix is singular at the nominal posture (smallest eigenvalue "
            f"{eig[0]:.3g}): joint '{joint}' moves no mass or inertia (a massless moving link). Give the links "
            "it moves a <mass> and an <inertia>, or make the joint fixed."
        )




def yourdfpy_urdf(text: str, **options: Any):
    """``yourdfpy.URDF.load`` of a URDF text (meshes and scene graphs not loaded unless ``options`` ask).

    The text goes in as UTF-8 bytes: lxml refuses a ``str`` that carries an ``<?xml ... encoding=...?>``
    declaration (as many example-robot-data files do), and yourdfpy's fallback then fails on a text stream.
    yourdfpy's own log lines are kept quiet meanwhile (its parse errors are raised, and reported by the caller).
    Raises ImportError without yourdfpy.
    """
    import io
    import logging

    import yourdfpy

    kwargs = dict(load_meshes=False, build_scene_graph=False, load_collision_meshes=False,
                  build_collision_scene_graph=False)
    kwargs.update(options)
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(io.BytesIO(text.encode("utf-8")), **kwargs)
    finally:
        log.setLevel(level)


def yourdfpy_findings(text: str) -> list[str]:
    """yourdfpy's validation of a URDF text (``URDF.load(...).validate()``, meshes not loaded): its findings,
    one string each; ``[]`` when it finds nothing or is not installed. Imported here, lazily: its import
    (trimesh) costs seconds, so :func:`check_urdf_structure` calls it only once a defect is found."""
    try:
        import yourdfpy  # noqa: F401 -- present?
    except ImportError:   # a dependency; without it the structural checks still run
        return []
    found: list[str] = []
    try:
        urdf = yourdfpy_urdf(text)
        urdf.validate(lambda errors: found.extend(str(e) for e in errors) or not errors)
    except Exception as exc:   # noqa: BLE001 -- yourdfpy's own parse errors are findings too
        found.append(f"{type(exc).__name__}: {exc}")
    return found


def check_urdf_structure(text: str, source: str) -> None:
    """Refuse a URDF whose tree Pinocchio would reject with a raw exception (or build wrongly), before it parses.

    Every ``<joint>`` has a name, a type, one ``<parent link>`` and one ``<child link>`` naming links of the
    file; link and joint names are unique; no link is the child of two joints; the tree has exactly one root
    link; revolute and prismatic joints have a ``<limit>``. On a defect, yourdfpy's findings
    (:func:`yourdfpy_findings`) are added to the :class:`ModelError`.
    """
    from lxml import etree

    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(text.encode("utf-8"), parser)
    except etree.XMLSyntaxError as exc:
        raise ModelError(f"{source}: not well-formed XML: {exc}.") from None
    problems: list[str] = []
    links = [el.get("name") for el in root.findall("link")]
    joints = root.findall("joint")
    for kind, names in (("link", links), ("joint", [j.get("name") for j in joints])):
        if any(not n for n in names):
            problems.append(f"a <{kind}> without a name")
        dupes = sorted({n for n in names if n and names.count(n) > 1})
        if dupes:
            problems.append(f"{kind} name(s) used twice: {dupes}")
    known, children = set(links), {}
    for j in joints:
        name = j.get("name") or "?"
        if j.get("type") is None:
            problems.append(f"joint '{name}' has no type")
        for end in ("parent", "child"):
            els = j.findall(end)
            if len(els) != 1 or not els[0].get("link"):
                problems.append(f"joint '{name}' needs exactly one <{end} link=\"...\"/>")
            elif els[0].get("link") not in known:
                problems.append(f"joint '{name}': {end} link '{els[0].get('link')}' is not a <link> of the file")
            elif end == "child":
                children.setdefault(els[0].get("link"), []).append(name)
        if j.get("type") in ("revolute", "prismatic") and j.find("limit") is None:
            problems.append(f"joint '{name}' ({j.get('type')}) has no <limit lower upper effort velocity>")
    problems += [f"link '{link}' is the child of several joints {names}" for link, names in children.items()
                 if len(names) > 1]
    roots = [n for n in dict.fromkeys(links) if n and n not in children]
    if links and len(roots) != 1:
        problems.append(f"the tree needs one root link, found {len(roots)}: {roots[:8]} (connect them with joints)")
    if not problems:
        return
    extra = yourdfpy_findings(text)
    raise ModelError(f"{source}: this URDF is not a valid kinematic tree: " + "; ".join(problems) + "."
                     + (f" yourdfpy: {'; '.join(extra)}." if extra else "")
                     + " Fix the URDF (Pinocchio would refuse it or build another robot).")
