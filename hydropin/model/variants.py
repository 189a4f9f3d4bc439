"""Design variants: the one implementation that turns changes of cylinder numbers into new robots.

:func:`cylinder_variants` takes a population of changes (``B`` designs, each ``{cylinder: {field:
value}}``) of one base robot and returns its variants, or per design the error the change raises:
every changed number checked with the rules of annotation files, the mid-stroke rule re-applied at
the base's nominal posture (its joint placements and the links' anchors read once per model), the
cylinders, fluid, damping and posture the base's own. ``B = 1`` is ``Robot.replace_cylinder`` /
``replace_cylinders`` / ``with_design``; the design tools (``DesignSpace.robot_at``) and
``simulate_batch``'s set-up call it with their designs. Their rest states come from
:func:`hydropin.model.statics.rest_states`.

Also: the Cylinder of an annotation's spec (:func:`resolve_cylinder`, what :func:`hydropin.model.loader.load_robot`
builds), a new nominal posture, and a design table (:func:`with_design`).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from hydropin.cache import model_memo
from hydropin.errors import AnnotationError, HydropinError, ModelError
from hydropin.io.annotations import (
    END_ALIASES,
    RATING_KEYS,
    AttachmentSpec,
    CylinderSpec,
    flow_coefficient_from_rating,
)
from hydropin.model.parts import Checked, Cylinder, CylinderParams
from hydropin.model.stops import with_derived_damping
from hydropin.model.validation import check_mid_length, validate_cylinder_numbers, warn_suspicious
from hydropin.physics.kinematics import checked_vector, euclidean_norm, nominal_placements
from hydropin.physics.plant.elements import share_default_loads
from hydropin.physics.schema import CIRCUIT_CYLINDER_NAMES, CYLINDER_CHOICE_NAMES, check_choice

__all__ = ["DESIGN_KEYS", "cylinder_variants", "replace_cylinders", "with_nominal", "with_design", "resolve_cylinder",
           "spec_of", "points_variant_of", "rebuilt", "as_float", "POINT_KEYS"]

#: The top-level keys of a design table (:meth:`Robot.design_table`).
DESIGN_KEYS = frozenset({"cylinders", "fluid", "joint_damping", "q_nominal"})
#: The cylinder spec's number fields a variant may change (besides the two attachment points).
SPEC_NUMBERS = frozenset(f.name for f in dataclasses.fields(CylinderSpec)) - {"name", "base", "rod_end"}
#: A change of only these leaves every number of a validated cylinder as it was, except its mid-stroke length.
POINT_KEYS = frozenset({"base_point", "rod_point"})
_SPEC_VALUES = tuple(sorted(SPEC_NUMBERS - {"mid_length"}))
#: The fields of a cylinder and of the cylinder parameters that a change of attachment points changes.
POINT_FIELDS = ("base_point", "rod_point", "mid_length", "base_point_joint", "rod_point_joint")
_CYLINDER_KEPT = tuple(f.name for f in dataclasses.fields(Cylinder) if f.name not in POINT_FIELDS)
#: The fields a Robot derives from the others (tests/unit/model checks the list against Robot's).
ROBOT_DERIVED_FIELDS = ("params", "circuit", "end_effector_id")
#: The fields of a points-only variant that are its base's own objects.
_SHARED_FIELDS = ("name", "model", "fluid", "joint_damping", "q_nominal", "end_effector", "urdf_path", "urdf_text",
                  "package_dirs", "source", "origin", "effects", "elements")
_PARAMS_KEPT = tuple(f.name for f in dataclasses.fields(CylinderParams) if f.name not in POINT_FIELDS)


# ----------------------------------------------------------------------------- the population core
def cylinder_variants(base, population: Sequence[Mapping[Any, Mapping[str, Any]]], *, warn: bool = True) -> list:
    """The design variants of ``base`` for a population of cylinder changes.

    Parameters
    ----------
    base : Robot
    population : sequence of mappings cylinder name or index -> mapping field -> value
        One mapping per design, each as :meth:`Robot.replace_cylinders` takes it: pin points in the
        links' frames [m] (``base_point``, ``rod_point`` and their aliases), areas [m²], stroke [m], dead
        volumes [m³], the valve's ``flow_coefficient`` (or its datasheet rating), friction, ``mid_length``
        [m] (None: the nominal-posture rule), the circuit fields of docs/circuits.md. Entries apply in
        their order, as one ``replace_cylinder`` call each.
    warn : bool
        Warn (:func:`~hydropin.model.validation.warn_suspicious`) about each variant's suspicious numbers.

    Returns
    -------
    list of Robot or Exception
        Per design its variant (the base's model, fluid, damping, posture and unchanged cylinders; a
        variant that moves attachment points only has the base's circuit and, without explicit
        elements, its bound default loads), or the error building it raises: the first of one
        ``replace_cylinder`` call per entry, same type and message.
    """
    oMi, anchors = _frames(base)
    where = f"robot '{base.name}'"
    out: list = []
    moved: list = []   # the variants that move attachment points only
    for changes in population:
        try:
            cylinders = list(base.cylinders)
            points_only = True
            for which, ch in changes.items():
                i = base.cylinder_index(which)
                cylinders[i], points = _changed_cylinder(base, where, cylinders[i], ch, oMi, anchors)
                points_only &= points
            out.append(_variant(base, tuple(cylinders), points_only))
        except (HydropinError, ValueError, TypeError) as exc:
            out.append(exc)
            continue
        if points_only:
            moved.append(out[-1])
        if warn:
            warn_suspicious(out[-1])   # the rest of validate_robot: warnings only
    if moved and not base.elements:
        share_default_loads(base, *moved)
    return out


def replace_cylinders(robot, changes: Mapping[Any, Mapping[str, Any]]):
    """:func:`cylinder_variants` of one design: the variant, or its error raised."""
    out = cylinder_variants(robot, [changes])[0]
    if isinstance(out, BaseException):
        raise out
    return out


def _variant(base, cylinders: tuple, points_only: bool):
    """The robot of the checked ``cylinders`` on ``base`` (not validated again)."""
    fields = dict(vars(base))
    for name in ROBOT_DERIVED_FIELDS:
        del fields[name]
    fields["cylinders"] = cylinders
    if points_only:
        # What moved: the pins and mid-stroke lengths; every other number is the base's (and so its circuit).
        return type(base)(**fields, checked=Checked(base.params.with_points(cylinders), base.circuit, base))
    return type(base)(**fields, checked=Checked(CylinderParams.from_cylinders(cylinders), None, base))


def _changed_cylinder(base, where: str, c: Cylinder, changes: Mapping[str, Any], oMi: Sequence, anchors: dict
                      ) -> tuple[Cylinder, bool]:
    """Cylinder ``c`` of ``base`` with ``changes`` (checked; mid-stroke rule at q_nominal) and whether only its
    attachment points changed. The checks and messages of ``replace_cylinder``: field names and types,
    the numbers of the changed spec, then the resolved cylinder (``where``: ``"robot '<name>'"``)."""
    changes = {END_ALIASES.get(k, k): v for k, v in changes.items()}   # rod_end_point -> rod_point, ...
    new: dict[str, Any] = {}
    if not POINT_KEYS.issuperset(changes):
        cw = f"{where}: cylinder '{c.name}'"
        rating = {k: changes.pop(k) for k in RATING_KEYS if k in changes}
        if rating:
            if len(rating) < 3 or "flow_coefficient" in changes:
                raise ModelError(f"{cw}: give all of {list(RATING_KEYS)} (datasheet sizing) or `flow_coefficient`, "
                                 f"not a mix; got {sorted(rating) + sorted({'flow_coefficient'} & set(changes))}.")
            changes["flow_coefficient"] = flow_coefficient_from_rating(
                *(as_float(rating[k], cw, k) for k in RATING_KEYS), cw, error=ModelError)
        for key, val in changes.items():
            if key in POINT_KEYS:
                new[key] = tuple(checked_vector(val, 3, key))
            elif key in CYLINDER_CHOICE_NAMES:   # text (a model's name), checked with its numbers below
                new[key] = check_choice(val, key, cw, ModelError)
            elif key in SPEC_NUMBERS:
                new[key] = None if val is None else as_float(val, cw, key)
            else:
                raise ModelError(f"cannot change cylinder field `{key}`; allowed: "
                                 f"{sorted(SPEC_NUMBERS | POINT_KEYS)}.")
    else:
        for key, val in changes.items():
            new[key] = tuple(checked_vector(val, 3, key))
    points_only = POINT_KEYS.issuperset(new)
    mid_given = new["mid_length"] if "mid_length" in new else (c.mid_length if c.mid_length_given else None)
    base_xyz, rod_xyz = new.get("base_point", c.base_point), new.get("rod_point", c.rod_point)
    # the changed spec's numbers (the cylinder's own where unchanged, a given mid-stroke length or None)
    numbers = {} if points_only else {k: new[k] if k in new else getattr(c, k) for k in _SPEC_VALUES}
    validate_cylinder_numbers(SimpleNamespace(**numbers, name=c.name, mid_length=mid_given, base_point=base_xyz,
                                              rod_point=rod_xyz), where, points_only=points_only)
    # the mid-stroke rule at the nominal posture
    ends = anchors.get(c.base_link), anchors.get(c.rod_link)
    if ends[0] is None or ends[1] is None:   # not a body frame: "world", or an error naming the link
        ends = tuple(link_anchor(base.model, link, f"{base.source}: cylinder '{c.name}' `{end}`")
                     for link, end in ((c.base_link, "base"), (c.rod_link, "rod_end")))
    pb, pr, mid = _resolved(base.source, c.name, c.base_link, c.rod_link, *ends, oMi, base_xyz, rod_xyz, mid_given,
                            new.get("stroke", c.stroke))
    if mid_given is None:
        check_mid_length(mid, where, c.name)
    resolved = dict(base_point=tuple(base_xyz), rod_point=tuple(rod_xyz), mid_length=mid,
                    base_point_joint=tuple(map(float, pb)), rod_point_joint=tuple(map(float, pr)))
    if not points_only:
        resolved.update({k: v for k, v in new.items() if k not in resolved}, mid_length_given=mid_given is not None)
    out = Cylinder(**{**vars(c), **resolved})
    if out.end_stop_damping is None:   # `end_stop_damping=None`: derive it again, at this variant's pins
        out = with_derived_damping(base.model, base.q_nominal, (out,))[0]
    return out, points_only


# ----------------------------------------------------------------------------- resolving a cylinder
def _frames(robot) -> tuple:
    """The joint placements at q_nominal (:func:`~hydropin.physics.kinematics.nominal_placements`) and the links'
    anchors: link -> (joint id, placement of its body frame in that joint's frame), for every body frame of the
    model (the first of a name, as Pinocchio's look-up finds it); shared by the variants of a model."""
    def make():
        anchors: dict = {}
        for f in robot.model.frames:
            if f.type == pin.FrameType.BODY and f.name not in anchors:
                anchors[f.name] = (int(f.parentJoint), f.placement)
        return nominal_placements(robot), anchors
    return model_memo(robot, ("variant_frames",), make)


def link_anchor(model, link: str, where: str) -> tuple[int, Any]:
    """Joint id and placement (in that joint's frame) of a link's body frame (``"world"``: the world)."""
    if link == "world" and not model.existFrame("world"):
        return 0, pin.SE3.Identity()
    if model.existFrame(link, pin.FrameType.BODY):
        frame = model.frames[model.getFrameId(link, pin.FrameType.BODY)]
        return int(frame.parentJoint), frame.placement
    links = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY} | {"world"})
    raise AnnotationError(f"{where}: unknown link '{link}'. Links of this URDF: {links}.")


def _resolved(source: str, name: str, base_link: str, rod_link: str, base: tuple, rod: tuple, oMi: Sequence,
              base_xyz, rod_xyz, mid_given: float | None, stroke: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The pins in their joints' frames (3,) [m] and the mid-stroke length [m] of cylinder ``name`` between the
    anchors ``base`` and ``rod`` ``(joint, placement)``, the length measured at the placements ``oMi``;
    AnnotationError (naming ``source``) for ends on one body, a zero length or a piston outside its stroke."""
    (jb, Mb), (jr, Mr) = base, rod
    if jb == jr:
        raise AnnotationError(
            f"{source}: cylinder '{name}': base ('{base_link}') and rod end ('{rod_link}') are on the same rigid "
            "body, so the cylinder can never move. Attach the ends to bodies separated by at least one joint."
        )
    pb = Mb.act(np.asarray(base_xyz, dtype=float))
    pr = Mr.act(np.asarray(rod_xyz, dtype=float))
    length = float(euclidean_norm(oMi[jr].act(pr) - oMi[jb].act(pb)))
    if length < 1e-9:
        raise AnnotationError(f"{source}: cylinder '{name}': zero pin-to-pin length at the nominal posture (both "
                              "points coincide); move an attachment point.")
    mid = mid_given if mid_given is not None else length
    if abs(length - mid) >= 0.5 * stroke:
        raise AnnotationError(
            f"{source}: cylinder '{name}': at the nominal posture the piston is outside its stroke (x = "
            f"{length - mid:+.4g} m, |x| must be < L/2 = {0.5 * stroke:.4g} m). Adjust `mid_length` or `stroke`."
        )
    return pb, pr, float(mid)


def resolve_cylinder(model, s: CylinderSpec, q_nominal: np.ndarray, source: str, *, oMi: Sequence | None = None
                     ) -> Cylinder:
    """The Cylinder of a spec (mid-stroke rule at ``q_nominal``; ``oMi``: the joint placements there, if known)."""
    where = f"{source}: cylinder '{s.name}'"
    base = link_anchor(model, s.base.link, f"{where} `base`")
    rod = link_anchor(model, s.rod_end.link, f"{where} `rod_end`")
    if oMi is None:
        data = model.createData()
        pin.forwardKinematics(model, data, q_nominal)
        oMi = data.oMi
    pb, pr, mid = _resolved(source, s.name, s.base.link, s.rod_end.link, base, rod, oMi, s.base.xyz, s.rod_end.xyz,
                            s.mid_length, s.stroke)
    return Cylinder(
        name=s.name, base_link=s.base.link, base_point=tuple(s.base.xyz), rod_link=s.rod_end.link,
        rod_point=tuple(s.rod_end.xyz), cap_area=s.cap_area, head_area=s.head_area, stroke=s.stroke,
        cap_dead_volume=s.cap_dead_volume, head_dead_volume=s.head_dead_volume,
        flow_coefficient=s.flow_coefficient, viscous_friction=s.viscous_friction, mid_length=mid,
        mid_length_given=s.mid_length is not None, base_joint=base[0], base_point_joint=tuple(map(float, pb)),
        rod_joint=rod[0], rod_point_joint=tuple(map(float, pr)),
        **{name: getattr(s, name) for name in CIRCUIT_CYLINDER_NAMES + CYLINDER_CHOICE_NAMES},
    )


def spec_of(c: Cylinder) -> CylinderSpec:
    """The annotation spec a cylinder was resolved from (its mid-stroke length only if it was given)."""
    return CylinderSpec(
        name=c.name, base=AttachmentSpec(c.base_link, c.base_point), rod_end=AttachmentSpec(c.rod_link, c.rod_point),
        cap_area=c.cap_area, head_area=c.head_area, stroke=c.stroke, cap_dead_volume=c.cap_dead_volume,
        head_dead_volume=c.head_dead_volume, flow_coefficient=c.flow_coefficient,
        viscous_friction=c.viscous_friction, mid_length=c.mid_length if c.mid_length_given else None,
        **{name: getattr(c, name) for name in CIRCUIT_CYLINDER_NAMES + CYLINDER_CHOICE_NAMES},
    )


def as_float(value: Any, where: str, key: str) -> float:
    """A float (NaN and inf included: the range checks name them); bools and text are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise AnnotationError(f"{where}: `{key}` must be a number, got {value!r} ({type(value).__name__}).")
    return float(value)


# ----------------------------------------------------------------------------- other variants
def with_nominal(robot, q_nominal: Any):
    """``robot`` at another nominal posture (nq,): every mid-stroke length that follows it recomputed."""
    q = checked_vector(q_nominal, robot.nq, "q_nominal")
    moved = dataclasses.replace(robot, q_nominal=q)   # checked: shape, unit blocks, limits
    cylinders = tuple(resolve_cylinder(moved.model, spec_of(c), moved.q_nominal, moved.source)
                      for c in moved.cylinders)
    return dataclasses.replace(moved, cylinders=cylinders)   # every cylinder checked once more


def with_design(robot, table: Mapping[str, Any]):
    """The design variant a (partial) design table describes (:meth:`Robot.with_design`)."""
    if not isinstance(table, Mapping):
        raise ModelError(f"robot '{robot.name}': a design table is a mapping with keys {sorted(DESIGN_KEYS)}, "
                         f"got {type(table).__name__}.")
    unknown = sorted(set(table) - DESIGN_KEYS)
    if unknown:
        raise ModelError(f"robot '{robot.name}': unknown design table key(s) {unknown}; known: "
                         f"{sorted(DESIGN_KEYS)}.")
    variant = robot
    if table.get("q_nominal") is not None:
        variant = with_nominal(variant, table["q_nominal"])
    rows = table.get("cylinders") or []
    if not isinstance(rows, (list, tuple)) or not all(isinstance(r, Mapping) and "name" in r for r in rows):
        raise ModelError(f"robot '{robot.name}': design table `cylinders` must be rows with a `name` "
                         f"(one of {robot.cylinder_names}).")
    merged: dict[str, dict[str, Any]] = {}
    for row in rows:
        changes = {k: v for k, v in row.items() if k not in ("name", "mid_length_given")}
        if row.get("mid_length_given") is False:
            changes["mid_length"] = None
        # A later row of the same cylinder overrides its fields, as one replace_cylinder per row would.
        merged.setdefault(row["name"], {}).update(changes)
    if merged:   # one step for all rows
        variant = replace_cylinders(variant, merged)
    if table.get("fluid"):
        fluid = table["fluid"]
        if not isinstance(fluid, Mapping):
            raise ModelError(f"robot '{robot.name}': design table `fluid` must map field names to numbers.")
        variant = variant.with_fluid(**fluid)
    if table.get("joint_damping") is not None:
        variant = variant.with_joint_damping(table["joint_damping"])
    return variant


# ----------------------------------------------------------------------------- recognising variants
def points_variant_of(base, robot) -> bool:
    """True if ``robot`` is a variant of ``base`` that moves attachment points only: every field but the
    cylinders (and their stacked numbers) ``base``'s own object, and the cylinders and their numbers equal
    but for the points and mid-stroke lengths (what :func:`cylinder_variants` of points returns)."""
    if robot is base or len(robot.cylinders) != len(base.cylinders):
        return False
    mine, theirs = vars(robot), vars(base)
    if any(mine[name] is not theirs[name] for name in _SHARED_FIELDS):
        return False
    for c, b in zip(robot.cylinders, base.cylinders):
        if c is not b and _kept(vars(c), _CYLINDER_KEPT) != _kept(vars(b), _CYLINDER_KEPT):
            return False
    p, q = vars(robot.params), vars(base.params)
    return all(p[f] is q[f] or np.array_equal(p[f], q[f]) for f in _PARAMS_KEPT)


def _kept(values: dict, names: tuple) -> tuple:
    return tuple(map(values.__getitem__, names))


def rebuilt(base, fields: Mapping[str, Any]):
    """``base`` with some of its fields replaced by those of a design checked elsewhere (a worker process's
    variant, shipped as the fields that differ): not validated again."""
    fields = dict(fields)
    params, circuit = fields.pop("params", base.params), fields.pop("circuit", base.circuit)
    fields.pop("end_effector_id", None)
    return dataclasses.replace(base, **fields, checked=Checked(params, circuit, base))
