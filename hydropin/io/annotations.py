"""Step 1 of the data flow: read cylinder annotations (URDF elements or a sidecar TOML).

Both sources are turned into the same plain :class:`HydraulicsSpec`; :mod:`hydropin.model.robot`
resolves the link names against the Pinocchio model. The format is documented in
``docs/annotations.md`` (version 1). Nothing here executes code from the files it reads.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from hydropin.errors import AnnotationError
from hydropin.physics.schema import (
    CIRCUIT_CYLINDER_FIELDS,
    CIRCUIT_FLUID_FIELDS,
    CYLINDER_CHOICE_NAMES,
    CYLINDER_CHOICES,
    CYLINDER_FIELDS,
    FLUID_FIELDS,
    JOINT_FIELDS,
    CylinderCircuit,
)

NAMESPACE = "https://hydropin.org/schema/1"
FORMAT_VERSION = 1

_ROBOT_KEYS = {
    "version", "urdf", "bulk_modulus", "bulk_modulus_slope", "supply_pressure", "tank_pressure",
    "joint_damping", "end_effector", "nominal", "damping", "cylinder", "valve_regularization", "floating_base",
    "name", "joint_friction", "joint_friction_velocity",
    *(f.name for f in CIRCUIT_FLUID_FIELDS),
}
_CYLINDER_NUMBERS = {
    # name: (required, sign rule: "positive", "nonnegative" or "finite")
    "cap_area": (True, "positive"),
    "head_area": (True, "nonnegative"),
    "stroke": (True, "positive"),
    "cap_dead_volume": (True, "positive"),
    "head_dead_volume": (True, "positive"),
    "flow_coefficient": (True, "nonnegative"),
    "viscous_friction": (False, "nonnegative"),
    "mid_length": (False, "positive"),
    **{f.name: (False, f.rule) for f in CIRCUIT_CYLINDER_FIELDS},   # underlap: "finite" (overlap < 0)
}
#: Valve sizing from a datasheet, an alternative to ``flow_coefficient`` (all three together).
RATING_KEYS = ("rated_flow", "rated_pressure_drop", "rated_opening")
_CYLINDER_KEYS = set(_CYLINDER_NUMBERS) | {"name", "base", "rod_end"} | set(RATING_KEYS) | set(CYLINDER_CHOICES)

#: One naming scheme for the two ends of a cylinder, in files and in Python: ``base_link`` /
#: ``base_point`` and ``rod_link`` / ``rod_point`` (the names of :class:`hydropin.Cylinder`, of
#: ``Robot.replace_cylinder`` and of design spaces). The nested version-1 spelling
#: ``base = {link, xyz}`` / ``rod_end = {link, xyz}`` (URDF: ``<hydro:base link xyz/>``,
#: ``<hydro:rod_end .../>``) stays accepted; so are ``rod_end_link`` / ``rod_end_point``.
END_KEYS = {"base": ("base_link", "base_point"), "rod_end": ("rod_link", "rod_point")}
END_ALIASES = {"rod_end_link": "rod_link", "rod_end_point": "rod_point", "base_xyz": "base_point",
               "rod_xyz": "rod_point", "rod_end_xyz": "rod_point"}
_FLAT_END_KEYS = {k for pair in END_KEYS.values() for k in pair} | set(END_ALIASES)


@dataclass(frozen=True)
class AttachmentSpec:
    """A pin point: a link name (``"world"`` allowed) and a point in that link's frame [m]."""

    link: str
    xyz: tuple[float, float, float]


@dataclass(frozen=True)
class CylinderSpec(CylinderCircuit):
    """One cylinder as written in the annotation, units SI (see ``docs/annotations.md``); the circuit
    fields (docs/circuits.md) are inherited, keyword-only, with their defaults."""

    name: str
    base: AttachmentSpec
    rod_end: AttachmentSpec
    cap_area: float
    head_area: float
    stroke: float
    cap_dead_volume: float
    head_dead_volume: float
    flow_coefficient: float
    viscous_friction: float = 0.0
    mid_length: float | None = None


@dataclass(frozen=True)
class HydraulicsSpec:
    """Robot-level hydraulic data plus its cylinders, as read from one source."""

    source: str
    bulk_modulus: float
    supply_pressure: float
    tank_pressure: float = 0.0
    bulk_modulus_slope: float = 0.0
    joint_damping: float | None = None   # None: the URDF's <dynamics damping> per joint
    end_effector: str | None = None
    #: Joint name -> a number (1-DOF joint [rad or m]; continuous joint: its angle θ [rad]) or a
    #: tuple of numbers (a free-flyer's 7: x, y, z [m], quaternion x, y, z, w).
    nominal: dict[str, float | tuple[float, ...]] = field(default_factory=dict)
    damping: dict[str, float] = field(default_factory=dict)
    cylinders: tuple[CylinderSpec, ...] = ()
    urdf: str | None = None
    valve_regularization: float = 0.0
    #: The circuit's fluid and supply fields given (names of ``CIRCUIT_FLUID_FIELDS``); the rest default.
    circuit: dict[str, float | None] = field(default_factory=dict)
    #: ``floating_base = true``: the URDF's root link is free (a Pinocchio free-flyer joint "root_joint").
    floating_base: bool = False
    #: The robot's name (default: from the file names, see :func:`hydropin.model.loader.robot_name`).
    name: str | None = None
    #: ``joint_friction = F``: the Coulomb joint friction [N·m or N] of every joint, replacing the URDF's
    #: ``<dynamics friction>`` (0 drops it); None: the URDF's. ``friction``: per-joint values (a table), winning.
    joint_friction: float | None = None
    friction: dict[str, float] = field(default_factory=dict)
    #: Regularisation velocity v_f [rad/s or m/s] of the joint friction ``−F_c tanh(q̇/v_f)``; None: the default.
    joint_friction_velocity: float | None = None


#: Plausible range of every number, checked wherever a number enters (annotation files, design
#: variants, design spaces): key -> (low, high, unit, typical value). Values outside are refused
#: with the unit in the message: they are typing errors (1.5e9 in the wrong field, 1e300), and
#: they make the integrators hang or overflow. Signs are checked first (the ``_CYLINDER_NUMBERS``
#: and robot-level rules), so these bounds only catch magnitudes.
LIMITS: dict[str, tuple[float, float, str, str]] = {
    # the design numbers, from the one schema table (hydropin.physics.schema)
    **{f.name: (f.lower, f.upper, f.unit, f.typical) for f in FLUID_FIELDS + JOINT_FIELDS + CYLINDER_FIELDS
       if f.width == 1},
    # per component of an attachment point, a nominal posture, a per-joint damping
    "xyz": (-1e3, 1e3, "m", "within a few metres of the link frame"),
    "nominal": (-1e3, 1e3, "rad or m", "within the joint limits"),
    "damping": (0.0, 1e7, "N·m·s/rad", "10 to 5000"),
    "joint_friction": (0.0, 1e6, "N·m or N", "0.1 to 100"),
    "joint_friction_velocity": (1e-6, 1e3, "rad/s or m/s", "0.01 to 0.1"),
}


def parse_number(value: Any, where: str, key: str, *, error: type = AnnotationError) -> float:
    """``value`` as a finite float inside ``LIMITS[limit or key]`` (when listed); bools are refused."""
    unit = f" in {LIMITS[key][2]}" if key in LIMITS else ""
    if isinstance(value, bool):  # TOML `true` is not 1 m²
        raise error(f"{where}: `{key}` must be a number, got the boolean {str(value).lower()}. "
                    f"Write it as a plain decimal{unit}, e.g. 7.0e-4.")
    try:
        out = float(value)
    except (TypeError, ValueError, OverflowError):
        raise error(
            f"{where}: `{key}` must be a number, got {value!r:.80}. Write it as a plain decimal{unit}, e.g. 7.0e-4."
        ) from None
    # +inf is a value only where the field's plausible range is unbounded (``spool_limit``: no limit)
    if not math.isfinite(out) and not (out == math.inf and key in LIMITS and LIMITS[key][1] == math.inf):
        raise error(f"{where}: `{key}` must be finite, got {value!r}. Replace it with a real value{unit}.")
    return out


def check_range(value: float, where: str, key: str, *, error: type = AnnotationError,
                limit: str | None = None) -> float:
    """Raise ``error`` unless ``value`` lies in the plausible range ``LIMITS[limit or key]`` (unit named)."""
    lo, hi, unit, typical = LIMITS[limit or key]
    if not lo <= value <= hi:
        raise error(f"{where}: `{key}` = {value:g} {unit} is outside the plausible range [{lo:g}, {hi:g}] {unit} "
                    f"(typical: {typical}); check the value and its unit.")
    return value


def check_fluid_numbers(b: float, slope: float, ps: float, pt: float, reg: float, where: str, *,
                        error: type = AnnotationError) -> None:
    """The robot-level fluid rules, shared by annotation files and :meth:`Robot.with_fluid`.

    Signs first (the messages the docs list), then the plausible ranges of :data:`LIMITS`, then the
    pairs: tank below supply, β(p) = b + slope·p > 0 over [tank, supply], regularisation below the
    supply span.
    """
    vals = {"bulk_modulus": b, "bulk_modulus_slope": slope, "supply_pressure": ps, "tank_pressure": pt,
            "valve_regularization": reg}
    for key, val in vals.items():
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise error(f"{where}: `{key}` must be a finite number, got {val!r}.")
    if b <= 0:
        raise error(f"{where}: `bulk_modulus` must be > 0 Pa, got {b:g}. Typical mineral oil: 1.5e9.")
    if slope < 0:
        raise error(
            f"{where}: `bulk_modulus_slope` must be >= 0 (oil stiffens with pressure; typical 5 to 11), got {slope:g}."
        )
    if reg < 0:
        raise error(f"{where}: `valve_regularization` must be >= 0 Pa, got {reg:g}.")
    if ps <= pt:
        raise error(f"{where}: `supply_pressure` ({ps:g} Pa) must exceed `tank_pressure` ({pt:g} Pa).")
    for key, val in vals.items():
        check_range(val, where, key, error=error)
    beta = min(b + slope * pt, b + slope * ps)
    if beta <= 0:
        raise error(f"{where}: the bulk modulus β(p) = {b:g} + {slope:g}·p Pa is {beta:g} Pa (not > 0) within "
                    f"[tank, supply] = [{pt:g}, {ps:g}] Pa; raise `bulk_modulus` or the tank pressure.")
    if reg > ps - pt:
        raise error(f"{where}: `valve_regularization` ({reg:g} Pa) must not exceed the supply span "
                    f"supply - tank = {ps - pt:g} Pa; typical 0 or about 1e4 Pa.")


#: How far below 0 gauge (and the tank pressure) a vapour pressure must lie [Pa].
MIN_VAPOUR_DEPTH = 1e3


def check_circuit_numbers(values: dict[str, Any], ps: float, pt: float, where: str, *,
                          error: type = AnnotationError) -> None:
    """The rules of the fluid and supply effects (docs/circuits.md): signs, plausible ranges, and the pairs
    (relief above supply, accumulator precharge below relief, vapour pressure below tank)."""
    for f in CIRCUIT_FLUID_FIELDS:
        val = values.get(f.name, f.default)
        if val is None:
            continue
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise error(f"{where}: `{f.name}` must be a finite number ({f.unit}), got {val!r}.")
        if (f.rule == "positive" and val <= 0) or (f.rule == "nonnegative" and val < 0):
            raise error(f"{where}: `{f.name}` must be {'> 0' if f.rule == 'positive' else '>= 0'} {f.unit}, "
                        f"got {val:g}.")
        check_range(val, where, f.name, error=error)
    vp, relief = values.get("vapour_pressure"), values.get("relief_pressure")
    pa = values.get("atmospheric_pressure", 101325.0)
    if vp is not None and not -pa < vp <= min(pt, 0.0) - MIN_VAPOUR_DEPTH:
        # below 0 gauge: hydraulic oils boil far below atmospheric pressure, and the stored energy's reference
        # pressure (0 gauge) must lie where the fluid is plain liquid; just below 0 (-5e-324 Pa) the energy's
        # quadrature from p_v would span hundreds of e-folds (NaN, or a per-cent low)
        raise error(f"{where}: `vapour_pressure` ({vp:g} Pa gauge) must lie between absolute zero (-{pa:g} Pa gauge) "
                    f"and {MIN_VAPOUR_DEPTH:g} Pa below the lower of 0 Pa gauge and the tank pressure ({pt:g} Pa); "
                    "oil cavitates near -1e5 Pa gauge (a few kPa absolute).")
    if relief is not None and (relief <= pt or relief < ps):
        raise error(f"{where}: `relief_pressure` ({relief:g} Pa) must be at least the supply pressure ({ps:g} Pa) "
                    f"and above the tank pressure ({pt:g} Pa): a relief valve that cracks below the supply pressure "
                    "holds the supply under its nominal value; typically 1.1 to 1.2 times the supply pressure.")
    if values.get("pump_flow") is None and (relief is not None or values.get("accumulator_volume", 0.0) > 0):
        raise error(f"{where}: a relief valve or an accumulator needs a pump supply: set `pump_flow` (m³/s); "
                    "without it the supply is the ideal constant-pressure source.")
    if values.get("accumulator_volume", 0.0) > 0:
        pre = values.get("accumulator_precharge", 0.0)
        if not pre > pt:
            raise error(f"{where}: an accumulator needs `accumulator_precharge` (gauge Pa) above the tank pressure "
                        f"({pt:g} Pa), got {pre:g}; typically 0.6 to 0.9 times the supply pressure.")


def check_cylinder_numbers(values: dict[str, Any], where: str, *, error: type = AnnotationError) -> dict[str, float]:
    """The cylinder number rules (type, sign, plausible range, head below cap), shared by annotation
    files and design variants; returns the numbers as floats (absent optional ones left out)."""
    out: dict[str, float] = {}
    rating = [k for k in RATING_KEYS if values.get(k) is not None]
    if rating:
        if len(rating) < 3 or values.get("flow_coefficient") is not None:
            raise error(f"{where}: size the valve either by `flow_coefficient` or by all of {list(RATING_KEYS)} "
                        f"(a datasheet's rated flow at a rated pressure drop per metering edge and a rated spool "
                        f"opening); got "
                        f"{sorted(rating + (['flow_coefficient'] if 'flow_coefficient' in values else []))}.")
        values = {**values, "flow_coefficient": flow_coefficient_from_rating(
            *(parse_number(values[k], where, k, error=error) for k in RATING_KEYS), where, error=error)}
    for key, (required, rule) in _CYLINDER_NUMBERS.items():
        val = values.get(key)
        if val is None:
            if required:
                raise error(f"{where}: missing required field `{key}` (see docs/annotations.md).")
            continue
        val = parse_number(val, where, key, error=error)
        if rule == "positive" and val <= 0:
            raise error(f"{where}: `{key}` must be > 0, got {val:g}.")
        if rule == "nonnegative" and val < 0:
            raise error(f"{where}: `{key}` must be >= 0, got {val:g}.")
        out[key] = check_range(val, where, key, error=error)
    if out.get("spool_time_constant", 0.0) > 0 and out.get("spool_frequency", 0.0) > 0:
        raise error(f"{where}: give the spool either a first-order `spool_time_constant` or a second-order "
                    "`spool_frequency` (with `spool_damping`), not both.")
    if out.get("static_friction", 0.0) < out.get("coulomb_friction", 0.0):
        raise error(f"{where}: `static_friction` ({out.get('static_friction', 0.0):g} N) must be >= "
                    f"`coulomb_friction` ({out['coulomb_friction']:g} N): the breakaway force is at least the sliding "
                    "force (equal: no Stribeck peak).")
    if out["head_area"] > out["cap_area"]:
        raise error(
            f"{where}: `head_area` ({out['head_area']:g} m²) must be at most `cap_area` "
            f"({out['cap_area']:g} m²): the rod takes up part of the piston on the head side (equal: a double-rod "
            "cylinder; 0: a plunger)."
        )
    return out


def check_friction_model(model: Any, coulomb_friction: float, static_friction: float, where: str, *,
                         error: type = AnnotationError) -> str:
    """The cylinder's ``friction_model`` (``"stribeck"`` or ``"lugre"``, docs/friction.md); LuGre needs a sliding
    friction ``coulomb_friction`` > 0 (its bristle law divides by the friction force)."""
    allowed, _ = CYLINDER_CHOICES["friction_model"]
    if not isinstance(model, str) or model not in allowed:
        raise error(f"{where}: `friction_model` must be one of {list(allowed)}, got {model!r:.80}.")
    if model == "lugre" and not coulomb_friction > 0:
        raise error(f"{where}: `friction_model = \"lugre\"` needs `coulomb_friction` > 0 N (got "
                    f"{coulomb_friction:g}; `static_friction` {static_friction:g}): the bristle law "
                    "ż = ẋ − σ0|ẋ|z/g(ẋ) divides by the friction force. Set the sliding friction (1 to 5 % of the "
                    "stall force), or use friction_model = \"stribeck\".")
    return model


def flow_coefficient_from_rating(rated_flow: float, rated_pressure_drop: float, rated_opening: float,
                                 where: str = "", *, error: type = AnnotationError) -> float:
    """Valve flow coefficient k [m²/(s·√Pa)] from a datasheet: ``Q_rated = k · u_rated · √Δp_rated``.

    Parameters
    ----------
    rated_flow : float [m³/s]
        Flow through one metering edge at the rated opening (e.g. 40 L/min = 6.67e-4 m³/s).
    rated_pressure_drop : float [Pa]
        Pressure drop across that edge (a servo valve rated at 70 bar valve drop: 35e5 Pa per edge).
    rated_opening : float [m]
        Spool opening at which the rating holds (usually the full stroke).
    """
    for key, val in zip(RATING_KEYS, (rated_flow, rated_pressure_drop, rated_opening)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise error(f"{where}: `{key}` must be > 0 and finite (m³/s, Pa, m), got {val!r}.")
    return rated_flow / (rated_opening * math.sqrt(rated_pressure_drop))


def _xyz(value: Any, where: str) -> tuple[float, float, float]:
    if isinstance(value, str):
        parts: list[Any] = value.split()
    elif isinstance(value, (list, tuple)):
        parts = list(value)
    else:
        parts = []
    if len(parts) != 3:
        raise AnnotationError(f"{where}: `xyz` must have 3 numbers (x y z in metres), got {value!r}.")
    return tuple(check_range(parse_number(p, where, "xyz"), where, "xyz") for p in parts)  # type: ignore[return-value]


def _attachment(raw: Any, where: str) -> AttachmentSpec:
    if not isinstance(raw, dict) or "link" not in raw or "xyz" not in raw:
        raise AnnotationError(
            f"{where}: expected a link name and a point, e.g. {{ link = \"link1\", xyz = [0.2, 0, 0] }}, got {raw!r}."
        )
    link = raw["link"]
    if not isinstance(link, str) or not link:
        raise AnnotationError(f"{where}: `link` must be a link name, got {link!r}.")
    return AttachmentSpec(link, _xyz(raw["xyz"], where))


def spec_from_mapping(raw: dict[str, Any], source: str) -> HydraulicsSpec:
    """Validate a plain mapping (the ``[hydraulics]`` table) into a :class:`HydraulicsSpec`.

    Parameters
    ----------
    raw : dict
        Keys as in ``docs/annotations.md``; numbers may be strings (from XML attributes).
    source : str
        File (and element) the mapping came from, used in error messages.
    """
    unknown = set(raw) - _ROBOT_KEYS
    if unknown:
        raise AnnotationError(
            f"{source}: unknown hydraulics field(s) {sorted(unknown)}; allowed: {sorted(_ROBOT_KEYS)}."
        )
    version = raw.get("version")
    if version is None:
        raise AnnotationError(f"{source}: missing `version`; add version = {FORMAT_VERSION}.")
    if str(version).strip() != str(FORMAT_VERSION):
        raise AnnotationError(
            f"{source}: annotation format version {version!r} is not supported; this hydropin reads version "
            f"{FORMAT_VERSION}."
        )
    for key in ("bulk_modulus", "supply_pressure"):
        if key not in raw:
            raise AnnotationError(f"{source}: missing required hydraulics field `{key}` (Pa).")
    b = parse_number(raw["bulk_modulus"], source, "bulk_modulus")
    slope = parse_number(raw.get("bulk_modulus_slope", 0.0), source, "bulk_modulus_slope")
    ps = parse_number(raw["supply_pressure"], source, "supply_pressure")
    pt = parse_number(raw.get("tank_pressure", 0.0), source, "tank_pressure")
    reg = parse_number(raw.get("valve_regularization", 0.0), source, "valve_regularization")
    check_fluid_numbers(b, slope, ps, pt, reg, source)
    circuit = {f.name: (None if f.optional and raw[f.name] in (None, "none", "None", "off") else
                        parse_number(raw[f.name], source, f.name)) for f in CIRCUIT_FLUID_FIELDS if f.name in raw}
    check_circuit_numbers(circuit, ps, pt, source)
    # None: the URDF's <dynamics damping> per joint (documented in docs/annotations.md).
    damping = None if raw.get("joint_damping") is None else parse_number(raw["joint_damping"], source, "joint_damping")
    if damping is not None and damping < 0:
        raise AnnotationError(f"{source}: `joint_damping` must be >= 0, got {damping:g}.")
    if damping is not None:
        check_range(damping, source, "joint_damping")
    ee = raw.get("end_effector")
    if ee is not None and (not isinstance(ee, str) or not ee):
        raise AnnotationError(f"{source}: `end_effector` must be a frame name, got {ee!r}.")

    def table(key: str) -> dict[str, float]:
        val = raw.get(key, {}) or {}
        if not isinstance(val, dict):
            raise AnnotationError(f"{source}: `{key}` must be a table of joint name -> number, got {val!r}.")
        return {str(k): parse_number(v, f"{source} [{key}]", str(k)) for k, v in val.items()}

    nominal = _nominal_table(raw.get("nominal", {}), source)
    per_joint = table("damping")
    for name, val in per_joint.items():
        if val < 0:
            raise AnnotationError(f"{source}: damping of joint '{name}' must be >= 0, got {val:g}.")
        check_range(val, f"{source} [damping]", name, limit="damping")

    name = raw.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip() or len(name) > 200 or "\x00" in name):
        raise AnnotationError(f"{source}: `name` must be a robot name (a non-empty string of at most 200 characters, "
                              f"no NUL), got {name!r:.80}.")
    joint_friction, friction = _joint_friction(raw.get("joint_friction"), source)
    v_f = raw.get("joint_friction_velocity")
    if v_f is not None:
        v_f = parse_number(v_f, source, "joint_friction_velocity")
        if not v_f > 0:
            raise AnnotationError(f"{source}: `joint_friction_velocity` must be > 0 (rad/s or m/s), got {v_f:g}.")
        check_range(v_f, source, "joint_friction_velocity")

    raw_cyls = raw.get("cylinder", [])
    if not isinstance(raw_cyls, list) or not raw_cyls:
        raise AnnotationError(f"{source}: no cylinder declared; add at least one [[hydraulics.cylinder]].")
    cylinders = tuple(_cylinder(c, source, i) for i, c in enumerate(raw_cyls))
    names = [c.name for c in cylinders]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise AnnotationError(f"{source}: cylinder names must be unique; repeated: {dupes}.")
    urdf = raw.get("urdf")
    if urdf is not None and not isinstance(urdf, str):
        raise AnnotationError(f"{source}: `urdf` must be a path string, got {urdf!r}.")
    return HydraulicsSpec(
        source=source, bulk_modulus=b, supply_pressure=ps, tank_pressure=pt, bulk_modulus_slope=slope,
        joint_damping=damping, end_effector=ee, nominal=nominal, damping=per_joint,
        cylinders=cylinders, urdf=urdf, valve_regularization=reg, circuit=circuit,
        floating_base=_flag(raw.get("floating_base", False), source, "floating_base"),
        name=None if name is None else name.strip(), joint_friction=joint_friction, friction=friction,
        joint_friction_velocity=v_f,
    )


def _joint_friction(val: Any, source: str) -> tuple[float | None, dict[str, float]]:
    """``joint_friction``: one number for every joint, or a table joint name -> number [N·m or N], >= 0."""
    if val is None:
        return None, {}
    if isinstance(val, dict):
        out = {}
        for k, v in val.items():
            f = parse_number(v, f"{source} [joint_friction]", str(k))
            if f < 0:
                raise AnnotationError(f"{source}: joint_friction of joint '{k}' must be >= 0 (N·m or N), got {f:g}.")
            check_range(f, f"{source} [joint_friction]", str(k), limit="joint_friction")
            out[str(k)] = f
        return None, out
    f = parse_number(val, source, "joint_friction")
    if f < 0:
        raise AnnotationError(f"{source}: `joint_friction` must be >= 0 (N·m or N; 0 drops the URDF's "
                              f"<dynamics friction>), got {f:g}.")
    check_range(f, source, "joint_friction")
    return f, {}


def _flag(value: Any, where: str, key: str) -> bool:
    """A TOML boolean, or the XML attribute text ``"true"`` / ``"false"``; anything else is an error."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    raise AnnotationError(f"{where}: `{key}` must be true or false, got {value!r:.80} ({type(value).__name__}). "
                          f"Write `{key} = true` (TOML) or {key}=\"true\" (URDF attribute).")


def _nominal_table(val: Any, source: str) -> dict[str, float | tuple[float, ...]]:
    """``[nominal]``: joint name -> a number, or a list of numbers (a free-flyer's 7: x y z [m] then the
    quaternion x y z w; in a URDF attribute, space-separated). Lengths are checked against the joint
    when the model is built (:func:`hydropin.model.robot._build`)."""
    val = val or {}
    if not isinstance(val, dict):
        raise AnnotationError(f"{source}: `nominal` must be a table of joint name -> number, got {val!r}.")
    out: dict[str, float | tuple[float, ...]] = {}
    where = f"{source} [nominal]"
    for k, v in val.items():
        name = str(k)
        parts = v.split() if isinstance(v, str) and len(v.split()) > 1 else v
        if isinstance(parts, (list, tuple)):
            if not parts:
                raise AnnotationError(f"{where}: joint '{name}' has an empty list; give a number (1-DOF or "
                                      "continuous joint) or 7 numbers (free-flyer: x y z qx qy qz qw).")
            out[name] = tuple(check_range(parse_number(x, where, name), where, name, limit="nominal") for x in parts)
        else:
            out[name] = check_range(parse_number(parts, where, name), where, name, limit="nominal")
    return out


def _cylinder(raw: Any, source: str, index: int) -> CylinderSpec:
    if not isinstance(raw, dict):
        raise AnnotationError(f"{source}: cylinder #{index} must be a table, got {raw!r}.")
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise AnnotationError(f"{source}: cylinder #{index} has no `name`; give every cylinder a unique name.")
    where = f"{source}: cylinder '{name}'"
    raw = _nest_ends(raw, where)
    unknown = set(raw) - _CYLINDER_KEYS
    if unknown:
        allowed = sorted((_CYLINDER_KEYS - {"base", "rod_end"}) | {"base_link", "base_point", "rod_link", "rod_point"})
        raise AnnotationError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {allowed} "
                              "(or the nested base = {{link, xyz}}, rod_end = {{link, xyz}}).")
    for key in ("base", "rod_end"):
        if key not in raw:
            link, point = END_KEYS[key]
            raise AnnotationError(f"{where}: missing `{link}` and `{point}` (a link name and a point xyz in metres).")
    values = check_cylinder_numbers(raw, where)
    choices = {k: raw[k] for k in CYLINDER_CHOICE_NAMES if k in raw}
    check_friction_model(choices.get("friction_model", CYLINDER_CHOICES["friction_model"][1]),
                         values.get("coulomb_friction", 0.0), values.get("static_friction", 0.0), where)
    return CylinderSpec(
        name=name, base=_attachment(raw["base"], f"{where} `base`"),
        rod_end=_attachment(raw["rod_end"], f"{where} `rod_end`"), **values, **choices,
    )


def _nest_ends(raw: dict[str, Any], where: str) -> dict[str, Any]:
    """Map the flat end names (``base_link``, ``base_point``, ``rod_link``, ``rod_point`` and their
    aliases) onto the nested ``base`` / ``rod_end`` tables; an end given both ways is an error."""
    if not _FLAT_END_KEYS & set(raw):
        return raw
    out = {k: v for k, v in raw.items() if k not in _FLAT_END_KEYS}
    flat = {END_ALIASES.get(k, k): (k, v) for k, v in raw.items() if k in _FLAT_END_KEYS}
    for end, (link_key, point_key) in END_KEYS.items():
        given = [k for k in (link_key, point_key) if k in flat]
        if not given:
            continue
        if end in raw:
            raise AnnotationError(f"{where}: the {end} end is given twice (`{end}` and `{flat[given[0]][0]}`); "
                                  "keep one.")
        missing = [k for k in (link_key, point_key) if k not in flat]
        if missing:
            raise AnnotationError(f"{where}: `{flat[given[0]][0]}` needs `{missing[0]}` as well (a link name and a "
                                  "point xyz in metres).")
        out[end] = {"link": flat[link_key][1], "xyz": flat[point_key][1]}
    return out


def read_sidecar(path: str | Path) -> HydraulicsSpec:
    """Read a sidecar annotation file (TOML, ``[hydraulics]`` table).

    Parameters
    ----------
    path : str or Path
        The ``*.hydro.toml`` file.
    """
    path = Path(path)
    if path.is_dir():
        raise AnnotationError(f"annotation file {path} is a folder; pass the .hydro.toml file.")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AnnotationError(f"annotation file {path} does not exist; check the path.") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(f"annotation file {path} cannot be read: {exc}.") from None
    if sys.version_info >= (3, 11):   # here: a robot without a sidecar file never needs the TOML parser
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AnnotationError(f"annotation file {path} is not valid TOML: {exc}.") from None
    if "hydraulics" not in doc or not isinstance(doc["hydraulics"], dict):
        raise AnnotationError(f"annotation file {path}: expected a [hydraulics] table (see docs/annotations.md).")
    return spec_from_mapping(doc["hydraulics"], str(path))


def _local(tag: Any) -> str:
    return tag.split("}", 1)[1] if isinstance(tag, str) and tag.startswith("{") else str(tag)


def read_urdf_annotations(xml_text: str, source: str) -> HydraulicsSpec | None:
    """Read ``<hydro:hydraulics>`` from URDF text, or return ``None`` when there is none.

    Parameters
    ----------
    xml_text : str
        The URDF file's text (the same bytes Pinocchio parses).
    source : str
        File name used in error messages.
    """
    from lxml import etree

    # resolve_entities/no_network: loading a file never fetches or expands anything from it.
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(xml_text.encode("utf-8"), parser)
    except etree.XMLSyntaxError as exc:
        msg = str(exc)
        if "Namespace prefix" in msg:
            raise AnnotationError(
                f"{source}: {msg}. Declare the namespace on <robot>: "
                f'<robot name="..." xmlns:hydro="{NAMESPACE}">.'
            ) from None
        raise AnnotationError(f"{source}: not well-formed XML: {msg}.") from None
    if _local(root.tag) != "robot":
        raise AnnotationError(f"{source}: the root element is <{_local(root.tag)}>, expected <robot>.")
    blocks = root.findall(f"{{{NAMESPACE}}}hydraulics")
    # A foreign namespace URI with our element name is a typo worth reporting, not silently ignoring.
    for el in root:
        if _local(el.tag) == "hydraulics" and el.tag != f"{{{NAMESPACE}}}hydraulics":
            raise AnnotationError(
                f"{source} line {el.sourceline}: <hydraulics> is not in the hydropin namespace "
                f"(got {el.tag!r}); declare xmlns:hydro=\"{NAMESPACE}\" and write <hydro:hydraulics>."
            )
    if not blocks:
        return None
    if len(blocks) > 1:
        raise AnnotationError(f"{source}: found {len(blocks)} <hydro:hydraulics> elements; write exactly one.")
    block = blocks[0]
    raw: dict[str, Any] = dict(block.attrib)
    raw["nominal"], raw["damping"], raw["cylinder"] = {}, {}, []
    for el in block:
        if not isinstance(el.tag, str):
            continue  # comments
        tag = _local(el.tag)
        where = f"{source} line {el.sourceline}: <hydro:{tag}>"
        if el.tag != f"{{{NAMESPACE}}}{tag}":
            raise AnnotationError(f"{where} is not in the hydropin namespace {NAMESPACE}.")
        if tag == "nominal":
            raw["nominal"][_require(el, "joint", where)] = _require(el, "position", where)
        elif tag == "damping":
            raw["damping"][_require(el, "joint", where)] = _require(el, "value", where)
        elif tag == "cylinder":
            cyl: dict[str, Any] = dict(el.attrib)
            cwhere = f"{source} line {el.sourceline}: cylinder '{cyl.get('name', '?')}'"
            for child in el:
                if not isinstance(child.tag, str):
                    continue
                ctag = _local(child.tag)
                if ctag not in ("base", "rod_end"):
                    raise AnnotationError(
                        f"{cwhere}: unexpected child <{ctag}>; a cylinder holds <hydro:base> and <hydro:rod_end>."
                    )
                cyl[ctag] = {"link": _require(child, "link", f"{cwhere} <{ctag}>"),
                             "xyz": _require(child, "xyz", f"{cwhere} <{ctag}>")}
            raw["cylinder"].append(cyl)
        else:
            raise AnnotationError(
                f"{where}: unknown element; <hydro:hydraulics> holds <hydro:cylinder>, <hydro:nominal> and "
                "<hydro:damping>."
            )
    return spec_from_mapping(raw, source)


def _require(el: Any, attr: str, where: str) -> str:
    val = el.get(attr)
    if val is None:
        raise AnnotationError(f"{where}: missing attribute `{attr}`.")
    return val


def read_annotations(annotations: Any) -> HydraulicsSpec:
    """The annotations of :func:`hydropin.load_robot`'s ``annotations=``: a sidecar file, or a Python mapping.

    Parameters
    ----------
    annotations : str, PathLike, Mapping or HydraulicsSpec
        A ``*.hydro.toml`` path; a mapping as the TOML file would parse, either the whole document
        (``{"hydraulics": {...}}``) or its ``[hydraulics]`` table (``{"version": 1, "cylinder": [...], ...}``);
        or a spec already read.
    """
    if isinstance(annotations, HydraulicsSpec):
        return annotations
    if isinstance(annotations, Mapping):
        raw = annotations.get("hydraulics", annotations) if set(annotations) <= {"hydraulics"} else annotations
        if not isinstance(raw, Mapping):
            raise AnnotationError(f"annotations dict: `hydraulics` must be a table (dict), got {raw!r:.80}.")
        return spec_from_mapping(dict(raw), "annotations (dict)")
    if isinstance(annotations, (str, os.PathLike)):
        if isinstance(annotations, str) and (not annotations or "\x00" in annotations):
            raise AnnotationError(f"annotations: {annotations!r:.80} is no file name; pass a .hydro.toml path "
                                  "or a dict.")
        return read_sidecar(annotations)
    raise AnnotationError(f"annotations: expected a .hydro.toml path or a dict of the [hydraulics] table, got "
                          f"{type(annotations).__name__}.")
