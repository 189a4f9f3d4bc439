"""Design spaces: named, bounded design variables that map a vector to a :class:`~hydropin.Robot`.

A :class:`DesignVariable` sets one number of one cylinder (a coordinate of an attachment point,
an area, the stroke, a dead volume, the valve coefficient, the friction) or of the fluid
(``supply_pressure``) through an affine map ``field = offset + scale * value``, so that a
variable can be the paper's "distance a below the joint" (``offset = H0``, ``scale = -1``) rather
than a raw coordinate. :meth:`DesignSpace.robot_at` applies a design vector with
:func:`hydropin.model.variants.cylinder_variants` (``Robot.replace_cylinders``: the Pinocchio model is
shared, nothing is re-read and the mid-stroke rule is re-applied per design) and raises
:class:`InfeasibleDesignError` with a reason when the design cannot work (piston outside its stroke at
the nominal posture, zero pin-to-pin length, a zero moment arm at the nominal posture, a static load
the cylinders cannot hold).

Spaces are written in Python or in TOML (``[[variables]]`` tables, see :func:`space_from_mapping`).
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from hydropin.cache import ObjectCache
from hydropin.design.fastkin import nominal_kinematics
from hydropin.errors import AnnotationError, DesignError, HydropinError, HydropinWarning, ModelError, StateError
from hydropin.io.annotations import LIMITS
from hydropin.model.variants import cylinder_variants
from hydropin.physics import schema

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The design variables are the schema's runtime design numbers (hydropin.physics.schema), one place for
# names and units; the fluid ones a design space may vary are the pressures and the bulk modulus.
POINT_FIELDS = tuple(f.name for f in schema.CYLINDER_FIELDS if f.width == 3)
SCALAR_FIELDS = tuple(f.name for f in schema.CYLINDER_FIELDS if f.width == 1)
FLUID_FIELDS = ("supply_pressure", "tank_pressure", "bulk_modulus")
FIELDS = POINT_FIELDS + SCALAR_FIELDS + FLUID_FIELDS
_COMPONENTS = {"x": 0, "y": 1, "z": 2, 0: 0, 1: 1, 2: 2}
_UNITS = {f.name: f.unit for f in schema.CYLINDER_FIELDS + schema.FLUID_FIELDS if f.name in FIELDS}

#: Top-level keys of a design space file: the space itself, and the tables read by the sweep tools.
TOP_LEVEL_KEYS = frozenset({"name", "robot", "variables", "variable", "sweep", "objectives", "step", "constraints"})

#: What a design space derives from its variables (its bounds as arrays), kept beside it.
_SPACE_CACHE = ObjectCache("design space", per_object=4)

#: relative threshold on the smallest singular value of G (scaled by the attachment size) below
#: which a design is reported as having a zero moment arm
MOMENT_ARM_TOL = 1e-6


class InfeasibleDesignError(DesignError):
    """A design vector that maps to a robot that cannot work; ``reason`` says why (one line)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class DesignVariable:
    """One bounded design variable.

    Parameters
    ----------
    name : str
        Identifier (letters, digits, underscores), e.g. ``"a1"``.
    lower, upper : float
        Bounds of the *variable* (not of the field) in its unit; ``lower < upper``.
    cylinder : str or None
        Cylinder name for cylinder fields; None for fluid fields.
    field : str
        One of :data:`FIELDS`.
    component : int or None
        0, 1, 2 (or "x", "y", "z") for ``base_point`` / ``rod_point``; None for scalars.
    offset, scale : float
        ``field value = offset + scale * variable`` (``scale != 0``).
    description : str
    """

    name: str
    lower: float
    upper: float
    field: str
    cylinder: str | None = None
    component: int | None = None
    offset: float = 0.0
    scale: float = 1.0
    description: str = ""

    def __post_init__(self) -> None:
        where = f"design variable '{self.name}'"
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise DesignError(f"design variable name {self.name!r} must be an identifier (letters, digits, '_').")
        for key in ("lower", "upper", "offset", "scale"):
            val = getattr(self, key)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(float(val)):
                raise DesignError(f"{where}: `{key}` must be a finite number, got {val!r}.")
            object.__setattr__(self, key, float(val))
        for key in ("field", "description"):
            if not isinstance(getattr(self, key), str):
                raise DesignError(f"{where}: `{key}` must be text, got {getattr(self, key)!r}.")
        if self.cylinder is not None and not isinstance(self.cylinder, str):
            raise DesignError(f"{where}: `cylinder` must be a cylinder name, got {self.cylinder!r}.")
        if isinstance(self.component, bool) or not isinstance(self.component, (str, int, type(None))):
            raise DesignError(f"{where}: `component` must be x, y or z (0, 1, 2), got {self.component!r}.")
        if not self.lower < self.upper:
            kind = "empty" if self.lower == self.upper else "inverted"
            raise DesignError(
                f"{where}: bounds [{self.lower:g}, {self.upper:g}] are {kind}; `lower` must be < `upper`. "
                "Swap or widen them (fix a value by leaving the variable out of the space)."
            )
        if self.scale == 0.0:
            raise DesignError(f"{where}: `scale` must be non-zero.")
        if self.field not in FIELDS:
            raise DesignError(f"{where}: unknown field {self.field!r}; choose one of {list(FIELDS)}.")
        if self.field in POINT_FIELDS:
            if self.component not in _COMPONENTS:
                raise DesignError(f"{where}: field `{self.field}` needs `component` = x, y or z (0, 1, 2), "
                                  f"got {self.component!r}.")
            object.__setattr__(self, "component", _COMPONENTS[self.component])
        elif self.component is not None:
            raise DesignError(f"{where}: field `{self.field}` is a scalar; remove `component` ({self.component!r}).")
        if self.field in FLUID_FIELDS:
            if self.cylinder is not None:
                raise DesignError(f"{where}: `{self.field}` is a fluid field; remove `cylinder` ({self.cylinder!r}).")
        elif not self.cylinder:
            raise DesignError(f"{where}: field `{self.field}` needs `cylinder` (a cylinder name).")
        # the robot numbers at both bounds must be plausible (the ranges of annotation files)
        key = "xyz" if self.field in POINT_FIELDS else self.field
        lo, hi, unit, _ = LIMITS[key]
        for bound in (self.lower, self.upper):
            fv = self.field_value(bound)
            if not (math.isfinite(fv) and lo <= fv <= hi):
                raise DesignError(
                    f"{where}: at the bound {bound:g} the variable sets `{self.field}` = {fv:g} {unit}, outside the "
                    f"plausible range [{lo:g}, {hi:g}] {unit}; check `bounds`, `offset` and `scale`."
                )

    @property
    def unit(self) -> str:
        return _UNITS[self.field]

    def field_value(self, value: float) -> float:
        """The robot number this variable value sets."""
        return self.offset + self.scale * float(value)

    def value_of(self, field_value: float) -> float:
        """Inverse map: the variable value for a given robot number."""
        return (float(field_value) - self.offset) / self.scale


@dataclass(frozen=True)
class DesignSpace:
    """An ordered set of design variables; a design vector ``x`` has shape ``(dim,)``.

    Parameters
    ----------
    variables : sequence of DesignVariable
    name : str
    robot : str or None
        Name of the robot the space was written for (checked by :meth:`check_robot` if given).
    """

    variables: tuple[DesignVariable, ...]
    name: str = "space"
    robot: str | None = None
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        vars_ = tuple(self.variables)
        if not vars_:
            raise DesignError(f"design space '{self.name}' has no variables; add at least one [[variables]] entry.")
        names = [v.name for v in vars_]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DesignError(f"design space '{self.name}': variable names {dup} appear more than once.")
        targets = [(v.cylinder, v.field, v.component) for v in vars_]
        clash = [names[i] for i, t in enumerate(targets) if targets.count(t) > 1]
        if clash:
            raise DesignError(f"design space '{self.name}': variables {clash} set the same robot number; keep one.")
        object.__setattr__(self, "variables", vars_)

    # ------------------------------------------------------------------ basics
    @property
    def dim(self) -> int:
        return len(self.variables)

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    @property
    def lower(self) -> np.ndarray:
        return np.array([v.lower for v in self.variables])

    @property
    def upper(self) -> np.ndarray:
        return np.array([v.upper for v in self.variables])

    @property
    def bounds(self) -> np.ndarray:
        """(dim, 2) array of [lower, upper]."""
        return np.stack([self.lower, self.upper], axis=1)

    def index(self, name: str) -> int:
        if name not in self.names:
            raise DesignError(f"design space '{self.name}' has no variable '{name}'; variables: {self.names}.")
        return self.names.index(name)

    def __repr__(self) -> str:
        inner = ", ".join(f"{v.name}∈[{v.lower:g},{v.upper:g}]" for v in self.variables)
        return f"DesignSpace({self.name!r}: {inner})"

    def to_dict(self) -> dict:
        """Plain data (TOML/JSON-able); :func:`space_from_mapping` reads it back."""
        out: dict[str, Any] = {"name": self.name, "variables": []}
        if self.robot is not None:
            out["robot"] = self.robot
        for v in self.variables:
            d = {k: val for k, val in asdict(v).items() if val is not None and val != ""}
            d["bounds"] = [d.pop("lower"), d.pop("upper")]
            out["variables"].append(d)
        return out

    def fingerprint(self) -> str:
        """Hash of the space definition (used to tie a sweep database to its space)."""
        return schema.digest(self.to_dict())

    # ------------------------------------------------------------------ vectors
    def check_vector(self, x: Any, *, tol: float = 1e-12) -> np.ndarray:
        """A checked float copy of ``x``: shape ``(dim,)``, finite, inside the bounds.

        Raises
        ------
        DesignError
        """
        try:
            arr = np.asarray(x, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise DesignError(f"a design vector for space '{self.name}' must be {self.dim} numbers {self.names}, "
                              f"got {x!r}.") from None
        if arr.shape != (self.dim,):
            raise DesignError(f"a design vector for space '{self.name}' must have shape ({self.dim},) for "
                              f"{self.names}, got shape {np.shape(x)}.")
        if not np.all(np.isfinite(arr)):
            raise DesignError(f"design vector {arr.tolist()} has non-finite entries.")
        lower, upper = self._bound_arrays
        span = upper - lower
        bad = np.flatnonzero((arr < lower - tol * span) | (arr > upper + tol * span))
        if bad.size:
            v = self.variables[int(bad[0])]
            raise DesignError(f"design variable '{v.name}' = {arr[bad[0]]:g} is outside its bounds "
                              f"[{v.lower:g}, {v.upper:g}].")
        return arr

    @property
    def _bound_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`lower` and :attr:`upper`, built once (read-only): every design vector is checked against them."""
        def make():
            hit = (self.lower, self.upper)
            for a in hit:
                a.flags.writeable = False
            return hit
        return _SPACE_CACHE.get(self, "bound_arrays", make)

    def as_dict(self, x: Any) -> dict[str, float]:
        arr = np.asarray(x, dtype=float).reshape(-1)
        return {n: float(val) for n, val in zip(self.names, arr)}

    def from_dict(self, values: Mapping[str, float]) -> np.ndarray:
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise DesignError(f"unknown design variables {unknown}; space '{self.name}' has {self.names}.")
        missing = [n for n in self.names if n not in values]
        if missing:
            raise DesignError(f"design values for {missing} are missing (space '{self.name}').")
        return np.array([float(values[n]) for n in self.names])

    def clip(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, self.lower, self.upper)

    def to_unit(self, x: np.ndarray) -> np.ndarray:
        return (np.asarray(x) - self.lower) / (self.upper - self.lower)

    def from_unit(self, z: np.ndarray) -> np.ndarray:
        return self.lower + np.asarray(z) * (self.upper - self.lower)

    # ------------------------------------------------------------------ robots
    def check_robot(self, robot) -> None:
        """Raise :class:`DesignError` if a variable names a cylinder or field the robot lacks."""
        if self.robot is not None and self.robot != robot.name:
            raise DesignError(
                f"design space '{self.name}' was written for robot '{self.robot}', not '{robot.name}'; "
                "load that robot, or remove/adjust `robot` in the space file."
            )
        names = robot.cylinder_names
        for v in self.variables:
            if v.cylinder is not None and v.cylinder not in names:
                raise DesignError(
                    f"design variable '{v.name}': robot '{robot.name}' has no cylinder '{v.cylinder}'; "
                    f"cylinders: {robot.cylinder_names}. The space does not fit this robot."
                )

    def nominal(self, robot) -> np.ndarray:
        """The variable values of ``robot`` as loaded, shape ``(dim,)`` (may lie outside the bounds)."""
        self.check_robot(robot)
        out = []
        for v in self.variables:
            if v.cylinder is None:
                val = getattr(robot.fluid, v.field)
            else:
                cyl = robot.cylinders[robot.cylinder_index(v.cylinder)]
                if v.field in POINT_FIELDS:
                    val = getattr(cyl, v.field)[v.component]
                elif v.field == "mid_length":
                    val = cyl.mid_length
                else:
                    val = getattr(cyl, v.field)
            out.append(v.value_of(val))
        return np.array(out)

    def robot_at(self, robot, x: Any, *, check_bounds: bool = True) -> Any:
        """The robot of design ``x`` (a new Robot on the same Pinocchio model).

        Parameters
        ----------
        robot : Robot
            The base design; fields not in the space keep its values.
        x : (dim,) array
        check_bounds : bool
            Reject vectors outside the bounds (DesignError).

        Raises
        ------
        DesignError
            Wrong shape, out of bounds, or a space that does not fit the robot.
        InfeasibleDesignError
            The design maps to a robot that cannot work (reason in the message).
        """
        self.check_robot(robot)
        arr = self.check_vector(x) if check_bounds else np.asarray(x, dtype=float).reshape(-1)
        out = self._variant(robot, arr)
        check_feasible(out)
        return out

    def _variant(self, robot, arr: np.ndarray) -> Any:
        """The robot of ``arr`` (checked) through ``with_fluid`` and one population of cylinder changes
        (:func:`hydropin.model.variants.cylinder_variants`), their errors as :class:`InfeasibleDesignError`
        (not yet checked for feasibility). No load-time HydropinWarnings from here: a sweep builds
        hundreds of variants whose warnings would flood stderr without naming the design; feasibility
        (:func:`check_feasible`) is the design tools' verdict."""
        changes: dict[int, dict[str, Any]] = {}
        fluid: dict[str, float] = {}
        index = {name: i for i, name in enumerate(robot.cylinder_names)}   # check_robot found every name
        for v, val in zip(self.variables, arr):
            fv = v.field_value(val)
            if v.cylinder is None:
                fluid[v.field] = fv
                continue
            i = index[v.cylinder]
            ch = changes.setdefault(i, {})
            if v.field in POINT_FIELDS:
                point = list(ch.get(v.field, getattr(robot.cylinders[i], v.field)))
                point[v.component] = fv
                ch[v.field] = tuple(point)
            else:
                ch[v.field] = fv
        out = robot
        if fluid:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", HydropinWarning)
                    out = out.with_fluid(**fluid)
            except (AnnotationError, ModelError, StateError) as exc:
                raise InfeasibleDesignError(_one_line(exc)) from None
        if changes:
            # one step, one check per changed cylinder (the errors of one replace_cylinder per cylinder,
            # in this order), the model's placements shared with the base
            out = cylinder_variants(out, [changes], warn=False)[0]
            if isinstance(out, (AnnotationError, ModelError, StateError)):
                raise InfeasibleDesignError(_one_line(out)) from None
            if isinstance(out, BaseException):
                raise out
        return out


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def check_feasible(robot) -> None:
    """Raise :class:`InfeasibleDesignError` if ``robot`` cannot hold or move its nominal posture.

    Checks: every piston strictly inside its stroke at ``q_nominal``; the moment-arm matrix
    G(q_nominal) has full rank ``min(m, nv)`` (smallest singular value above
    :data:`MOMENT_ARM_TOL` times the largest attachment distance); the gravity-balanced rest state
    exists (``Robot.rest_state``, exact when m ≥ nv, least squares otherwise).
    """
    kin = nominal_kinematics(robot)   # memoised: e1 reads the same G
    half = 0.5 * robot.params.stroke
    for i, c in enumerate(robot.cylinders):
        if abs(kin.x[i]) >= half[i]:
            raise InfeasibleDesignError(
                f"cylinder '{c.name}' is outside its stroke at the nominal posture "
                f"(x = {kin.x[i]:+.4g} m, L/2 = {half[i]:.4g} m)")
    sv = np.linalg.svd(kin.G, compute_uv=False)
    scale = max(1e-3, float(np.abs(robot.params.rod_point).max()), float(np.abs(robot.params.base_point).max()))
    if sv.size == 0 or sv[-1] < MOMENT_ARM_TOL * scale:
        weakest = int(np.argmin(np.linalg.norm(kin.G, axis=1)))
        raise InfeasibleDesignError(
            f"zero moment arm at the nominal posture: G(q_nominal) is singular (smallest singular value "
            f"{sv[-1] if sv.size else 0.0:.3g} m/rad; weakest cylinder '{robot.cylinders[weakest].name}', "
            f"|G_i| = {np.linalg.norm(kin.G[weakest]):.3g} m/rad) — the cylinder line passes through its joint")
    try:
        robot.rest_state(strict=robot.m >= robot.nv)
    except (StateError, HydropinError) as exc:
        raise InfeasibleDesignError(_one_line(exc)) from None


# --------------------------------------------------------------------------- construction
def space_from_mapping(raw: Mapping[str, Any], source: str = "<mapping>") -> DesignSpace:
    """A space from plain data (a parsed TOML file or :meth:`DesignSpace.to_dict`).

    Format (TOML)::

        name = "paper"              # optional
        robot = "paper_2dof"        # optional: the space refuses other robots
        [[variables]]
        name = "a1"
        cylinder = "cyl1"
        field = "base_point"        # base_point, rod_point, cap_area, ..., supply_pressure
        component = "z"             # x, y, z for points
        offset = 0.3                # field = offset + scale * value
        scale = -1.0
        bounds = [0.10, 0.25]       # or lower = ..., upper = ...

    Other top-level tables (``[sweep]``, ``[objectives]``) are kept in ``space.extra``.
    """
    if not isinstance(raw, Mapping):
        raise DesignError(f"{source}: a design space must be a table, got {type(raw).__name__}.")
    unknown = sorted(set(raw) - TOP_LEVEL_KEYS)
    if unknown:
        raise DesignError(f"{source}: unknown top-level table(s) or key(s) {unknown}; a design space holds "
                          f"{sorted(TOP_LEVEL_KEYS)}. Check the spelling.")
    for key in ("sweep", "objectives", "step", "constraints"):
        if key in raw and not isinstance(raw[key], Mapping):
            raise DesignError(f"{source}: `{key}` must be a table ([{key}]), got {raw[key]!r}.")
    for key in ("name", "robot"):
        if key in raw and not isinstance(raw[key], str):
            raise DesignError(f"{source}: `{key}` must be text, got {raw[key]!r}.")
    if "variables" in raw and "variable" in raw:
        raise DesignError(f"{source}: give the variables once, as [[variables]] (not also [[variable]]).")
    entries = raw.get("variables", raw.get("variable"))
    if not isinstance(entries, list) or not entries:
        raise DesignError(f"{source}: no [[variables]] entries; give at least one design variable.")
    allowed = {"name", "lower", "upper", "bounds", "cylinder", "field", "component", "offset", "scale", "description"}
    variables = []
    for k, ent in enumerate(entries):
        if not isinstance(ent, Mapping):
            raise DesignError(f"{source}: variables[{k}] must be a table.")
        where = f"{source}: variable '{ent.get('name', k)}'"
        unknown = sorted(set(ent) - allowed)
        if unknown:
            raise DesignError(f"{where}: unknown keys {unknown}; allowed: {sorted(allowed)}.")
        ent = dict(ent)
        if "bounds" in ent:
            b = ent.pop("bounds")
            if not (isinstance(b, (list, tuple)) and len(b) == 2):
                raise DesignError(f"{where}: `bounds` must be [lower, upper], got {b!r}.")
            ent["lower"], ent["upper"] = b
        for key in ("name", "field", "lower", "upper"):
            if key not in ent:
                raise DesignError(f"{where}: missing `{key}`.")
        try:
            variables.append(DesignVariable(**ent))
        except DesignError as exc:
            raise DesignError(f"{source}: {exc}") from None
    extra = {k: v for k, v in raw.items() if k not in ("variables", "variable", "name", "robot")}
    return DesignSpace(tuple(variables), name=str(raw.get("name", "space")), robot=raw.get("robot"), extra=extra)


def load_space(path: str | Path) -> DesignSpace:
    """Read a design space TOML file (see :func:`space_from_mapping`)."""
    path = Path(path)
    if path.is_dir():
        raise DesignError(f"design space file {path} is a folder; pass the space .toml file.")
    if not path.is_file():
        raise DesignError(f"design space file {path} does not exist.")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DesignError(f"design space file {path} cannot be read ({exc.strerror or exc}).") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise DesignError(f"{path}: not valid TOML ({exc}).") from None
    except RecursionError:   # arrays or tables nested thousands deep: no design space nests beyond a few
        raise DesignError(f"{path}: nested too deeply to be a design space (arrays or tables inside one another "
                          "hundreds of levels deep); fix: write the variables as flat tables.") from None
    return space_from_mapping(raw, str(path))


def planar_arm_space(robot, *, a_bounds: Sequence[float] = (0.10, 0.25), b_bounds: Sequence[float] = (0.15, 0.30),
                     name: str = "paper") -> DesignSpace:
    """The paper's design space (physics.md §9) for a planar arm built as physics.md §8.

    ``a_i`` is the distance of cylinder i's base point *before* its joint (below joint 1 on the
    pedestal, along link i−1 before joint i), ``b_i`` the distance of its rod end along link i.
    Offsets are read off the Pinocchio model (joint placements), so the same function serves
    ``arm_1dof`` and ``paper_2dof``.
    """
    model = robot.model
    variables: list[DesignVariable] = []
    for i, cyl in enumerate(robot.cylinders, start=1):
        jr = cyl.rod_joint
        placement = model.jointPlacements[jr].translation
        if cyl.base_joint == 0:
            # base on the pedestal, below the joint: base z = H0 - a  (pedestal frame = world here)
            off, comp = float(placement[2]), 2
        else:
            # base on the previous link, a before the joint: base x = l_{i-1} - a
            off, comp = float(placement[0]), 0
        variables.append(DesignVariable(f"a{i}", *a_bounds, field="base_point", cylinder=cyl.name, component=comp,
                                        offset=off, scale=-1.0,
                                        description=f"base of {cyl.name}: distance before joint {i} [m]"))
    for i, cyl in enumerate(robot.cylinders, start=1):
        variables.append(DesignVariable(f"b{i}", *b_bounds, field="rod_point", cylinder=cyl.name, component=0,
                                        description=f"rod end of {cyl.name}: distance along link {i} [m]"))
    # the paper's order (a1, a2, b1, b2)
    return DesignSpace(tuple(variables), name=name, robot=robot.name)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, np.floating, np.integer)):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else str(int(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise DesignError(f"cannot write {v!r} to TOML.")


def space_to_toml(space: DesignSpace, **tables: Mapping[str, Any]) -> str:
    """TOML text of a space (read back by :func:`load_space`); ``tables`` adds e.g. ``sweep={...}``."""
    d = space.to_dict()
    lines = ["# hydropin design space (hydropin.design.space)", f"name = {_toml_value(d['name'])}"]
    if "robot" in d:
        lines.append(f"robot = {_toml_value(d['robot'])}")
    for name, table in tables.items():
        lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
    for var in d["variables"]:
        lines += ["", "[[variables]]"] + [f"{k} = {_toml_value(v)}" for k, v in var.items()]
    return "\n".join(lines) + "\n"
