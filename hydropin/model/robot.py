"""Step 2 of the data flow: Pinocchio model + cylinder specs + fluid -> a constant :class:`Robot`.

``load_robot`` reads a URDF once, hands the same text to Pinocchio and to the annotation reader,
resolves every attachment link to a Pinocchio joint and a point in that joint's frame, and applies
the mid-stroke rule. A :class:`Robot` never changes; design variants are new robots made by
:meth:`Robot.with_cylinders` / :meth:`Robot.replace_cylinder` that share the Pinocchio model.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import weakref
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pinocchio as pin

from hydropin.errors import AnnotationError, ModelError, RobotNotFoundError, StateError
from hydropin.io.annotations import (
    END_ALIASES,
    LIMITS,
    RATING_KEYS,
    AttachmentSpec,
    CylinderSpec,
    HydraulicsSpec,
    flow_coefficient_from_rating,
    parse_number,
    read_sidecar,
    read_urdf_annotations,
)
from hydropin.io.locate import (  # noqa: F401 (re-exported)
    ERD_ENV,
    ERD_PREFIX,
    bundled_robots,
    erd_name_available,
    erd_relative,
    example_robot_data_share,
    example_robot_data_urdf,
    resolve_urdf_reference,
    robots_dir,
)
from hydropin.model.circuit import Circuit, circuit_of
from hydropin.model.validation import (  # noqa: F401 (re-exported)
    LIMIT_TOLERANCE,
    PRESSURE_MARGIN,
    SUPPLY_WARN_RANGE,
    check_mass_matrix,
    check_model,
    check_pressures,
    links_of,
    validate_cylinder_numbers,
    validate_robot,
    warn_suspicious,
)
from hydropin.physics.configuration import check_configuration, held_velocity_rows, joint_kind, joint_kind_name
from hydropin.physics.kinematics import FrozenPoints, point_jacobian_frame
from hydropin.physics.kinematics import (
    cylinder_kinematics as _cylinder_kinematics,  # this module's own is the public one
)
from hydropin.physics.plant.base import Element, frame_anchor
from hydropin.physics.plant.elements import (
    controller_of,
    elements_of,
    input_size,
    n_element_states,
    share_default_loads,
)
from hydropin.physics.representations import get_representation
from hydropin.physics.schema import (
    CIRCUIT_CYLINDER_NAMES,
    CIRCUIT_FLUID_NAMES,
    CYLINDER_FIELDS,
    FLUID_FIELDS,
    CylinderCircuit,
    FluidCircuit,
    digest,
)
from hydropin.physics.xp import NUMPY


# --------------------------------------------------------------------------- data classes
@dataclass(frozen=True)
class Fluid(FluidCircuit):
    """Oil and supply: β(p) = bulk_modulus + bulk_modulus_slope·p [Pa]; pressures [Pa].

    ``valve_regularization`` [Pa] is the linear zone of the valve's square root (0 = exact). The
    circuit fields of :class:`hydropin.physics.schema.FluidCircuit` (docs/circuits.md) are keyword-only.
    """

    bulk_modulus: float
    supply_pressure: float
    tank_pressure: float = 0.0
    bulk_modulus_slope: float = 0.0
    valve_regularization: float = 0.0
    # the circuit's fluid and supply fields (air, cavitation, pump, ...) are inherited from FluidCircuit

    @property
    def constant_bulk_modulus(self) -> bool:
        return self.bulk_modulus_slope == 0.0

    @property
    def air(self) -> bool:
        """Entrained air in the effective bulk modulus (structure: changes the generated code)."""
        return self.air_fraction > 0.0

    @property
    def cavitation(self) -> bool:
        """Pressures floored smoothly above the vapour pressure (structure)."""
        return self.vapour_pressure is not None

    @property
    def pump(self) -> bool:
        """A pump into a supply volume instead of the ideal source: the supply pressure is a state."""
        return self.pump_flow is not None


@dataclass(frozen=True)
class Cylinder(CylinderCircuit):
    """A double-acting cylinder resolved against the Pinocchio model. SI units.

    ``base_joint``/``rod_joint`` are Pinocchio joint ids (0 = world) and
    ``base_point_joint``/``rod_point_joint`` the pin points in those joints' frames [m];
    ``base_point``/``rod_point`` are the points as written, in the links' frames.
    ``mid_length`` is the resolved pin-to-pin length at mid-stroke [m];
    ``mid_length_given`` says whether it was explicit (else it follows the nominal posture).
    """

    name: str
    base_link: str
    base_point: tuple[float, float, float]
    rod_link: str
    rod_point: tuple[float, float, float]
    cap_area: float
    head_area: float
    stroke: float
    cap_dead_volume: float
    head_dead_volume: float
    flow_coefficient: float
    viscous_friction: float
    mid_length: float
    mid_length_given: bool
    base_joint: int
    base_point_joint: tuple[float, float, float]
    rod_joint: int
    rod_point_joint: tuple[float, float, float]
    # the circuit fields (leakage, spool, end stops, friction, ...) are inherited from CylinderCircuit

    @property
    def spool_order(self) -> int:
        """0: the spool follows the input; 1: first-order lag; 2: second-order (structure)."""
        return 2 if self.spool_frequency > 0 else (1 if self.spool_time_constant > 0 else 0)




@dataclass(frozen=True)
class CylinderParams:
    """Cylinder data stacked into arrays, shape ``(m,)`` unless noted (what engines read)."""

    cap_area: np.ndarray
    head_area: np.ndarray
    stroke: np.ndarray
    cap_dead_volume: np.ndarray
    head_dead_volume: np.ndarray
    flow_coefficient: np.ndarray
    viscous_friction: np.ndarray
    mid_length: np.ndarray
    base_joint: np.ndarray          # (m,) int
    base_point: np.ndarray          # (m, 3) in the base joint's frame
    rod_joint: np.ndarray           # (m,) int
    rod_point: np.ndarray           # (m, 3) in the rod joint's frame
    internal_leakage: np.ndarray | None = None     # the circuit fields, (m,) each (docs/circuits.md)
    external_leakage: np.ndarray | None = None
    spool_time_constant: np.ndarray | None = None
    spool_frequency: np.ndarray | None = None
    spool_damping: np.ndarray | None = None
    spool_limit: np.ndarray | None = None
    underlap: np.ndarray | None = None
    end_stop_stiffness: np.ndarray | None = None
    end_stop_damping: np.ndarray | None = None
    end_stop_transition: np.ndarray | None = None
    coulomb_friction: np.ndarray | None = None
    static_friction: np.ndarray | None = None
    stribeck_velocity: np.ndarray | None = None
    friction_velocity: np.ndarray | None = None

    @classmethod
    def from_cylinders(cls, cylinders: Sequence[Cylinder]) -> "CylinderParams":
        def col(name: str) -> np.ndarray:
            return np.array([getattr(c, name) for c in cylinders], dtype=float)

        return cls(
            cap_area=col("cap_area"), head_area=col("head_area"), stroke=col("stroke"),
            cap_dead_volume=col("cap_dead_volume"), head_dead_volume=col("head_dead_volume"),
            flow_coefficient=col("flow_coefficient"), viscous_friction=col("viscous_friction"),
            mid_length=col("mid_length"),
            base_joint=np.array([c.base_joint for c in cylinders], dtype=int),
            base_point=np.array([c.base_point_joint for c in cylinders], dtype=float).reshape(-1, 3),
            rod_joint=np.array([c.rod_joint for c in cylinders], dtype=int),
            rod_point=np.array([c.rod_point_joint for c in cylinders], dtype=float).reshape(-1, 3),
            **{name: col(name) for name in CIRCUIT_CYLINDER_NAMES},
        )


@dataclass(frozen=True)
class State:
    """A physical state, independent of representation.

    Attributes
    ----------
    q : (nq,) array [rad or m]
    v : (nv,) array [rad/s or m/s]
    p_cap, p_head : (m,) arrays [Pa]
    """

    q: np.ndarray
    v: np.ndarray
    p_cap: np.ndarray
    p_head: np.ndarray
    spool: np.ndarray | None = None       # (m,) spool positions [m]; None: centred (0)
    spool_rate: np.ndarray | None = None  # (m,) spool velocities [m/s]; None: 0
    p_supply: float | None = None         # supply pressure [Pa] (pump supply); None: the nominal supply_pressure

    def __getstate__(self) -> dict:
        # The mark of Robot.is_checked refers to this process's robot (a weak reference): not pickled.
        state = dict(self.__dict__)
        state.pop("_checked", None)
        return state

    def vector(self, robot: "Robot", representation: str = "pressure") -> np.ndarray:
        """State vector ``[q, v, h1, h2, circuit states, element states]`` of the given representation, shape
        ``(robot.nx,)``; the element states (controller integrators, a held command) start at 0."""
        rep = get_representation(representation, robot) if isinstance(representation, str) else representation
        h1, h2 = rep.state_from_pressures(robot, self.q, self.p_cap, self.p_head)
        return np.concatenate([self.q, self.v, h1, h2, self.circuit_vector(robot, rep),
                               np.zeros(n_element_states(robot))])

    def circuit_vector(self, robot: "Robot", rep) -> np.ndarray:
        """The circuit's extra states (:mod:`hydropin.model.circuit`) of this state in representation ``rep``."""
        c = robot.circuit
        spool = np.zeros(robot.m) if self.spool is None else np.asarray(self.spool, float)
        rate = np.zeros(robot.m) if self.spool_rate is None else np.asarray(self.spool_rate, float)
        parts = [spool[list(c.spool_cylinders)], rate[list(c.second_order_cylinders)]]
        if c.pump:
            ps = robot.fluid.supply_pressure if self.p_supply is None else float(self.p_supply)
            parts.append([float(rep.supply_from_pressure(NUMPY, ps))])
        return np.concatenate(parts) if parts else np.zeros(0)


def _state_numbers(state: State) -> bytes:
    """The numbers of a State, as bytes (what :meth:`Robot.is_checked` compares)."""
    parts = [np.asarray(a, dtype=float).tobytes() for a in (state.q, state.v, state.p_cap, state.p_head)]
    parts += [b"-" if a is None else np.asarray(a, dtype=float).tobytes()
              for a in (state.spool, state.spool_rate, state.p_supply)]
    return b"|".join(parts)


def _memoised(store: dict, key: tuple, make: Callable[[], Any]) -> Any:
    """``store[key]``, made by ``make()`` on a miss (arrays made read-only; the store starts over at
    :data:`MEMO_SIZE` entries)."""
    try:
        return store[key]
    except KeyError:
        pass
    value = make()
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    if len(store) >= MEMO_SIZE:
        store.clear()
    store[key] = value
    return value


#: Entries :meth:`Robot.memo` keeps per design.
MEMO_SIZE = 64


@dataclass(frozen=True, eq=False)
class Robot:
    """A hydraulic robot: Pinocchio model, cylinders, fluid and joint damping. Immutable.

    Attributes
    ----------
    name : str
    model : pinocchio.Model
        Kinematics and rigid-body dynamics; shared between design variants.
    cylinders : tuple of Cylinder
    fluid : Fluid
    joint_damping : (nv,) array [N·m·s/rad or N·s/m]
        Per joint: the annotation's ``[damping]`` entry, else ``joint_damping``, else the URDF's
        ``<dynamics damping>`` (docs/annotations.md).
    q_nominal : (nq,) array
        The nominal posture (mid-stroke for cylinders without an explicit ``mid_length``); joints
        the annotation leaves out sit at 0, or at the midpoint of their limits when 0 is outside.
    end_effector : str or None
        Frame of external forces and end-effector outputs.
    urdf_path : Path or None
    package_dirs : list of str
        Where ``package://`` meshes resolve (viewer).
    origin : dict
        How :func:`load_robot` found it: ``{"robot": bundled name, absolute path or
        "example-robot-data:<path>", "annotations": absolute sidecar path or None}`` (empty for a
        robot built by hand). Saved with trajectories; ``hydropin replay`` uses it.
    """

    name: str
    model: Any
    cylinders: tuple[Cylinder, ...]
    fluid: Fluid
    joint_damping: np.ndarray
    q_nominal: np.ndarray
    end_effector: str | None = None
    urdf_path: Path | None = None
    urdf_text: str | None = field(default=None, repr=False)
    package_dirs: tuple[str, ...] = ()
    source: str = ""
    origin: dict = field(default_factory=dict, compare=False)
    #: Optional circuit terms switched on although their coefficients are zero (:meth:`with_effects`).
    effects: Any = None
    #: Loads and a controller attached to the robot (:mod:`hydropin.environment`,
    #: :mod:`hydropin.control`);
    #: the joint-limit torque and the URDF's joint friction are added unless given
    #: (:mod:`hydropin.physics.plant.elements`).
    elements: tuple = ()

    def __post_init__(self) -> None:
        # Every robot -- loaded, a design variant, or made by dataclasses.replace -- passes the same
        # checks (numbers only, no kinematics: cheap enough for every design of a sweep).
        validate_robot(self)

    # ------------------------------------------------------------------ derived, cached
    @property
    def m(self) -> int:
        """Number of cylinders."""
        return len(self.cylinders)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def nx(self) -> int:
        """Length of a state vector ``[q, v, h1, h2, circuit states, element states]`` (:mod:`hydropin.model.circuit`,
        :mod:`hydropin.physics.plant.elements`)."""
        return self.model.nq + self.model.nv + 2 * self.m + self.circuit.n_extra + n_element_states(self)

    @property
    def nu(self) -> int:
        """Length of the engines' input vector: one valve command per cylinder, or the controller's targets
        and their rates."""
        return input_size(self)

    @property
    def controller(self):
        """The attached controller (bound to this robot), or None."""
        return controller_of(self)

    def with_environment(self, *loads: Any) -> "Robot":
        """The robot with environment loads added (springs, contacts, walls, ground;
        :mod:`hydropin.environment`).

        Lists (e.g. :func:`hydropin.environment.ground`'s) are flattened. Each load's numbers are runtime
        parameters; which loads, at which frames, is structure (one binary per set of loads).
        """
        flat = []
        for item in loads:
            flat += list(item) if isinstance(item, (list, tuple)) else [item]
        for item in flat:
            if not isinstance(item, Element) or item.role != "load":
                raise ModelError(f"with_environment: expected loads (hp.environment.spring/contact/ground/wall), got "
                                 f"{item!r}.")
        out = dataclasses.replace(self, elements=tuple(self.elements) + tuple(flat))
        elements_of(out)   # checks every load against the robot now (frames exist)
        return out

    def with_controller(self, controller: Any) -> "Robot":
        """The robot under ``controller`` (:mod:`hydropin.control`; replaces an attached one; None
        removes it)."""
        if controller is not None and not (isinstance(controller, Element) and controller.role == "controller"):
            raise ModelError(f"with_controller: expected an hp.control.position(...) or hp.control.force(...) "
                             f"controller, got {controller!r}.")
        kept = tuple(e for e in self.elements if e.role != "controller")
        out = dataclasses.replace(self, elements=kept + (() if controller is None else (controller,)))
        elements_of(out)
        return out

    def with_joint_limits(self, enabled: bool = True, **options: Any) -> "Robot":
        """The robot with the joint-limit torque on (its stiffness, damping, transition) or off
        (:class:`hydropin.environment.JointLimits`)."""
        from hydropin.physics.plant.environment import JointLimits

        kept = tuple(e for e in self.elements if not isinstance(e, JointLimits))
        out = dataclasses.replace(self, elements=kept + (JointLimits(enabled, **options),))
        elements_of(out)
        return out

    def with_gravity(self, gravity: Any) -> "Robot":
        """The robot under another gravity vector (3,) [m/s²] (world frame; default (0, 0, −9.81))."""
        g = _vector(gravity, 3, "gravity")
        model = self.model.copy()
        model.gravity = pin.Motion(g, np.zeros(3))
        return dataclasses.replace(self, model=model)

    def with_payload(self, mass: float, frame: str, *, point: Any = (0.0, 0.0, 0.0), inertia: Any = None) -> "Robot":
        """The robot carrying a payload of ``mass`` [kg] at ``point`` [m] of ``frame`` (its centre of mass),
        with rotational ``inertia`` (3, 3) [kg·m²] about that point in the frame's axes (default: a point mass).

        The payload is added to the inertia of the frame's parent joint (Pinocchio's model is copied), so
        the rigid-body dynamics of both engines carry it; it changes the model, hence the compiled binary.
        """
        if not (isinstance(mass, (int, float, np.integer, np.floating)) and np.isfinite(mass) and mass > 0):
            raise ModelError(f"with_payload: `mass` must be a positive number of kg, got {mass!r}.")
        I = np.zeros((3, 3)) if inertia is None else np.asarray(inertia, dtype=float)
        if I.shape != (3, 3) or not np.all(np.isfinite(I)) or np.min(np.linalg.eigvalsh(0.5 * (I + I.T))) < -1e-12:
            raise ModelError(f"with_payload: `inertia` must be a symmetric positive semi-definite (3, 3) matrix "
                             f"[kg·m²], got {inertia!r}.")
        jid, local = frame_anchor(self, frame, point, what="with_payload")
        f = self.model.frames[self.model.getFrameId(frame)]
        R = np.asarray(f.placement.rotation)
        model = self.model.copy()
        model.inertias[jid] = model.inertias[jid] + pin.Inertia(float(mass), local, R @ I @ R.T)
        return dataclasses.replace(self, model=model)

    @cached_property
    def circuit(self):
        """The circuit's structure: spool orders, supply state, optional terms
        (:class:`hydropin.model.circuit.Circuit`)."""
        return circuit_of(self, self.effects)

    def with_effects(self, *names: str) -> "Robot":
        """The same robot with optional circuit terms compiled in although their coefficients are zero.

        A design sweep that starts at zero friction or leakage shares one kernel with the designs
        that have them (zero coefficients give exactly the ideal terms). Names: ``"leakage"``,
        ``"friction"``, ``"four_edge"``, ``"saturated"``, ``"end_stops"``.
        """
        allowed = Circuit.OPTIONAL
        bad = sorted(set(names) - set(allowed))
        if bad:
            raise ModelError(f"robot '{self.name}': unknown effect(s) {bad}; optional terms are {list(allowed)}.")
        forced = dataclasses.replace(self.effects or Circuit(), **{n: True for n in names})
        return dataclasses.replace(self, effects=forced)

    @cached_property
    def params(self) -> CylinderParams:
        return CylinderParams.from_cylinders(self.cylinders)

    def memo(self, key: tuple, make: Callable[[], Any]) -> Any:
        """``make()``, computed once per ``key`` for this (immutable) design and kept with it.

        What a run derives from the design alone (packed parameters, the kernel's topology key,
        a checked initial vector) is computed on the first run and reused by the next ones: about
        0.5 ms of every ``simulate`` call otherwise. Arrays kept here are made read-only. At most
        :data:`MEMO_SIZE` entries (then it starts over).
        """
        return _memoised(self.__dict__.setdefault("_memo", {}), key, make)

    @cached_property
    def end_effector_id(self) -> int | None:
        return None if self.end_effector is None else self.model.getFrameId(self.end_effector)

    @property
    def cylinder_names(self) -> list[str]:
        return [c.name for c in self.cylinders]

    def data(self):
        """A fresh ``pinocchio.Data`` (one per thread or process)."""
        return self.model.createData()

    def cylinder_index(self, name_or_index: str | int) -> int:
        if isinstance(name_or_index, (int, np.integer)):
            if not 0 <= int(name_or_index) < self.m:
                raise ModelError(f"cylinder index {name_or_index} out of range 0..{self.m - 1}.")
            return int(name_or_index)
        names = self.cylinder_names
        if name_or_index not in names:
            raise ModelError(f"robot '{self.name}' has no cylinder '{name_or_index}'; cylinders: {names}.")
        return names.index(name_or_index)

    # ------------------------------------------------------------------ variants
    def replace_cylinder(self, which: str | int, **changes: Any) -> "Robot":
        """A new robot with one cylinder's fields changed (mid-stroke rule re-applied).

        Accepted fields: ``base_point``, ``rod_point`` (in the links' frames [m]; aliases
        ``rod_end_point``, ``base_xyz``, ``rod_end_xyz``), ``cap_area``,
        ``head_area``, ``stroke``, ``cap_dead_volume``, ``head_dead_volume``, ``flow_coefficient``,
        ``viscous_friction``, ``mid_length`` (None restores the nominal-posture rule), the circuit
        fields of docs/circuits.md (leakage, spool dynamics, underlap, end stops, friction), and
        ``rated_flow`` + ``rated_pressure_drop`` + ``rated_opening`` (together, instead of
        ``flow_coefficient``: datasheet sizing).
        """
        i = self.cylinder_index(which)
        specs = [_spec_of(c) for c in self.cylinders]
        specs[i] = self._changed_spec(i, specs[i], changes)
        return self._with_specs(specs)

    def replace_cylinders(self, changes: Mapping[str | int, Mapping[str, Any]]) -> "Robot":
        """A new robot with several cylinders changed in one step (the design tools' fast path).

        The same robot, errors and first error as one :meth:`replace_cylinder` call per entry of
        ``changes`` (in its order), but built once: each changed cylinder's numbers are checked
        (spec, nominal-posture stroke rule, then the resolved cylinder), the unchanged cylinders,
        fluid, damping and nominal posture are those of this already validated robot and are not
        checked again, and the forward kinematics at ``q_nominal`` is computed once per model.
        The variant shares :meth:`model_memo` with this robot (same model, posture, end effector).

        Parameters
        ----------
        changes : mapping cylinder name or index -> mapping field -> value
            The fields of :meth:`replace_cylinder` (pin points in the links' frames [m], areas
            [m²], stroke [m], ...).

        Raises
        ------
        ModelError, AnnotationError
            Unknown cylinders or fields, numbers outside their plausible ranges, a piston outside
            its stroke at the nominal posture.
        """
        cylinders = list(self.cylinders)
        where = f"robot '{self.name}'"
        oMi = self.nominal_placements()
        # link -> (joint, placement): a fact of the model, found once for all variants (a cache)
        anchors = self.model_memo(("link_anchors",), dict)
        for which, ch in changes.items():
            i = self.cylinder_index(which)
            spec = self._changed_spec(i, _spec_of(cylinders[i]), ch, check=False)
            try:
                cyl = _resolve_cylinder(self.model, spec, self.q_nominal, self.source, oMi=oMi, anchors=anchors)
                # what validate_robot checks of a resolved cylinder: the spec's numbers (copied
                # unchanged) and the mid-stroke length, so the spec needs no check of its own ...
                validate_cylinder_numbers(cyl, where, points_only=_POINT_KEYS.issuperset(
                    END_ALIASES.get(k, k) for k in ch))
            except Exception:
                # ... except for the message: replace_cylinder checks the spec first, so an invalid
                # spec reports its own error; a valid one lets the resolve/cylinder error through.
                validate_cylinder_numbers(spec, where)
                raise
            cylinders[i] = cyl
        new = self._unchecked_variant({"cylinders": tuple(cylinders)})
        warn_suspicious(new)   # the rest of validate_robot: warnings only, for the changed numbers
        return new

    def _unchecked_variant(self, changes: Mapping[str, Any]) -> "Robot":
        """This robot with some fields replaced (``field -> value``), not validated again: the caller checked
        the new values (:meth:`replace_cylinders`; a design a batch's worker set up). The variant shares
        :meth:`model_memo` unless the model, the nominal posture or the end effector is among the changes."""
        new = object.__new__(type(self))
        mine = self.__dict__
        new.__dict__.update({name: changes[name] if name in changes else mine[name] for name in _ROBOT_FIELDS})
        if not {"model", "q_nominal", "end_effector"} & set(changes):
            new.__dict__["_model_memo"] = self.__dict__.setdefault("_model_memo", {})
        return new

    def _points_variant(self, changes: Mapping[int, Mapping[str, Any]]) -> "Robot | None":
        """:meth:`replace_cylinders` for changes of attachment points only, without its per-field work;
        None for other changes, or where any of its checks would fail or warn (the caller then takes
        :meth:`replace_cylinders` for the message).

        Parameters
        ----------
        changes : mapping cylinder index -> mapping field -> value
            As :meth:`replace_cylinders`, keyed by index; fields ``base_point``, ``rod_point`` and their
            aliases [m] in the links' frames.

        The numbers come from the same calls as :func:`_resolve_cylinder` (bit-identical cylinders);
        ``params`` and ``circuit`` are filled in (a points-only variant's circuit is this robot's), and
        without explicit elements the default loads, bound to the model only, are shared with this robot.
        """
        lo, hi = SUPPLY_WARN_RANGE
        if not lo <= self.fluid.supply_pressure <= hi:   # warn_suspicious warns for every variant
            return None
        points = {}
        for i, ch in changes.items():
            ends = [None, None]
            for key, val in ch.items():   # in order: a later alias of the same point wins, as in _changed_spec
                key = END_ALIASES.get(key, key)
                if key not in _POINT_KEYS:
                    return None
                try:
                    ends[key == "rod_point"] = _vector(val, 3, key)
                except ModelError:
                    return None
            points[i] = ends
        oMi = self.nominal_placements()
        anchors = self.model_memo(("link_anchors",), dict)
        lo, hi = LIMITS["xyz"][:2]
        mlo, mhi = LIMITS["mid_length"][:2]
        cylinders = list(self.cylinders)
        for i, (bp, rp) in points.items():
            c = cylinders[i]
            base = c.base_point if bp is None else tuple(bp)
            rod = c.rod_point if rp is None else tuple(rp)
            if not all(lo <= float(v) <= hi for v in base + rod):
                return None
            ends = [anchors.get(link) or anchors.setdefault(link, _link_anchor(self.model, link, ""))
                    for link in (c.base_link, c.rod_link)]
            pb, pr, length = _pins(oMi, *ends, base, rod)
            mid = c.mid_length if c.mid_length_given else length
            if length < 1e-9 or abs(length - mid) >= 0.5 * c.stroke or not mlo <= float(mid) <= mhi:
                return None
            new = object.__new__(Cylinder)
            new.__dict__.update(c.__dict__)
            new.__dict__.update(base_point=base, rod_point=rod, mid_length=float(mid),
                                base_point_joint=tuple(map(float, pb)), rod_point_joint=tuple(map(float, pr)))
            cylinders[i] = new
        if any(c.mid_length < c.stroke for c in cylinders):   # warn_suspicious would warn
            return None
        variant = self._unchecked_variant({"cylinders": tuple(cylinders)})
        params = object.__new__(CylinderParams)
        params.__dict__.update(self.params.__dict__)
        params.__dict__.update(
            mid_length=np.array([c.mid_length for c in cylinders], dtype=float),
            base_point=np.array([c.base_point_joint for c in cylinders], dtype=float).reshape(-1, 3),
            rod_point=np.array([c.rod_point_joint for c in cylinders], dtype=float).reshape(-1, 3))
        variant.__dict__.update(params=params, circuit=self.circuit)
        if not self.elements:
            share_default_loads(self, variant)
        return variant

    def model_memo(self, key: tuple, make: Callable[[], Any]) -> Any:
        """Like :meth:`memo`, for what depends only on the model, ``q_nominal`` and the end effector.

        Shared by this robot and the variants :meth:`replace_cylinders` makes from it (their
        cylinders differ, nothing else), e.g. the joint placements at the nominal posture.
        Values must not be mutated (arrays kept here are made read-only).
        """
        return _memoised(self.__dict__.setdefault("_model_memo", {}), key, make)

    def __getstate__(self) -> dict:
        # memo and model_memo are caches holding objects that do not pickle (a representation's
        # array-module lambdas, Pinocchio placements): a robot shipped to a worker process
        # rebuilds them there on first use.
        state = dict(self.__dict__)
        state.pop("_memo", None)
        state.pop("_model_memo", None)
        return state

    def nominal_placements(self) -> tuple:
        """The joint placements ``oMi`` (``pinocchio.SE3``, world <- joint) at ``q_nominal``, one per
        joint (index 0 = world), shared by the variants :meth:`replace_cylinders` makes; read-only."""
        return self.model_memo(("oMi_nominal",), self._nominal_placements)

    def _nominal_placements(self) -> tuple:
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, self.q_nominal)
        return tuple(pin.SE3(M) for M in data.oMi)

    def _changed_spec(self, i: int, spec: CylinderSpec, changes: Mapping[str, Any], *,
                      check: bool = True) -> CylinderSpec:
        """Cylinder ``i``'s spec with ``changes`` applied (fields and types checked) and, with
        ``check``, its numbers checked too (replace_cylinder's rules)."""
        changes = {END_ALIASES.get(k, k): v for k, v in changes.items()}  # rod_end_point -> rod_point, ...
        rating = {k: changes.pop(k) for k in RATING_KEYS if k in changes}
        if rating:
            where = f"robot '{self.name}': cylinder '{self.cylinders[i].name}'"
            if len(rating) < 3 or "flow_coefficient" in changes:
                raise ModelError(f"{where}: give all of {list(RATING_KEYS)} (datasheet sizing) or `flow_coefficient`, "
                                 f"not a mix; got {sorted(rating) + sorted({'flow_coefficient'} & set(changes))}.")
            changes["flow_coefficient"] = flow_coefficient_from_rating(
                *(_as_float(rating[k], where, k) for k in RATING_KEYS), where, error=ModelError)
        allowed = _SPEC_NUMBERS
        new: dict[str, Any] = {}   # one dataclasses.replace for all fields (about 10 µs each)
        for key, val in changes.items():
            if key == "base_point":
                new["base"] = AttachmentSpec(spec.base.link, _point3(val, key))
            elif key == "rod_point":
                new["rod_end"] = AttachmentSpec(spec.rod_end.link, _point3(val, key))
            elif key in allowed:
                new[key] = None if val is None else _as_float(val, f"robot '{self.name}': cylinder '{spec.name}'", key)
            else:
                raise ModelError(f"cannot change cylinder field `{key}`; allowed: "
                                 f"{sorted(allowed | {'base_point', 'rod_point'})}.")
        spec = dataclasses.replace(spec, **new) if new else spec
        if check:
            validate_cylinder_numbers(spec, f"robot '{self.name}'")
        return spec

    def with_fluid(self, **changes: Any) -> "Robot":
        """A new robot with fluid fields changed (e.g. ``supply_pressure``, ``valve_regularization``)."""
        allowed = [f.name for f in dataclasses.fields(Fluid)]
        unknown = sorted(set(changes) - set(allowed))
        if unknown:
            raise ModelError(f"unknown fluid field(s) {unknown}; allowed: {allowed}.")
        optional = {f.name for f in FLUID_FIELDS if f.optional}
        values = {k: None if (v is None and k in optional) else parse_number(v, f"robot '{self.name}': fluid", k,
                                                                         error=ModelError)
                  for k, v in changes.items()}
        fluid = dataclasses.replace(self.fluid, **values)
        return dataclasses.replace(self, fluid=fluid)  # checked by validate_robot

    def with_joint_damping(self, joint_damping: Any) -> "Robot":
        """A new robot with another joint damping: a number (every joint) or one per joint, shape ``(nv,)``."""
        if isinstance(joint_damping, bool) or (isinstance(joint_damping, (list, tuple))
                                               and any(isinstance(x, bool) for x in joint_damping)):
            raise ModelError(f"robot '{self.name}': `joint_damping` must be numbers (N·m·s/rad), "
                             f"got {joint_damping!r}.")
        d = np.full(self.nv, joint_damping) if np.ndim(joint_damping) == 0 else joint_damping
        # checked by validate_robot
        return dataclasses.replace(self, joint_damping=_vector(d, self.nv, "joint_damping"))

    def with_nominal(self, q_nominal: Any) -> "Robot":
        """A new robot with another nominal posture (mid-stroke lengths recomputed)."""
        q = _vector(q_nominal, self.nq, "q_nominal")
        return dataclasses.replace(self, q_nominal=q)._with_specs([_spec_of(c) for c in self.cylinders])

    # ------------------------------------------------------------------ the design table
    def design_table(self) -> dict[str, Any]:
        """Every number a design variant may change, JSON-ready (the schema of :mod:`hydropin.physics.schema`).

        Returns
        -------
        dict
            ``cylinders``: one row per cylinder, ``name`` plus the fields of
            :data:`~hydropin.physics.schema.CYLINDER_FIELDS` (pin points in the links' frames [m]) and
            ``mid_length_given``; ``fluid``: :data:`~hydropin.physics.schema.FLUID_FIELDS` [Pa, -];
            ``joint_damping`` (nv,) [N·m·s/rad]; ``q_nominal`` (nq,) [rad or m].
        """
        # Circuit fields appear only where they differ from their defaults: the table (and its digest) of a
        # design without them is the one saved files and sweep databases already hold.
        return {
            "cylinders": [{"name": c.name, **{f.name: _plain(getattr(c, f.name)) for f in CYLINDER_FIELDS
                                              if f.default is None or getattr(c, f.name) != f.default},
                           "mid_length_given": c.mid_length_given} for c in self.cylinders],
            "fluid": {f.name: _plain_or_none(getattr(self.fluid, f.name)) for f in FLUID_FIELDS
                      if f.name not in CIRCUIT_FLUID_NAMES or getattr(self.fluid, f.name) != f.default},
            "joint_damping": [float(d) for d in self.joint_damping],
            "q_nominal": [float(q) for q in self.q_nominal],
        }

    def fingerprint(self) -> str:
        """Hash of the structure a trajectory belongs to: name, joints, cylinder names (16 hex digits)."""
        model = self.model
        return digest("|".join([self.name, str(model.nq), str(model.nv), ",".join(model.names),
                                ",".join(self.cylinder_names)]))

    def design_fingerprint(self) -> str:
        """Hash of :meth:`design_table` (16 hex digits): equal designs, equal fingerprints."""
        return self._design_digest

    @cached_property
    def _design_digest(self) -> str:
        # A Robot never changes, so its table's digest is computed once (it is in every Trajectory).
        return digest(self.design_table())

    def with_design(self, table: Mapping[str, Any]) -> "Robot":
        """The design variant a (partial) design table describes: the one way variants are built.

        Parameters
        ----------
        table : mapping
            Any part of :meth:`design_table`'s result: ``cylinders`` rows (by ``name``; only the
            fields given change; a row with ``mid_length_given`` false, or ``mid_length`` None,
            follows the nominal-posture rule), ``fluid``, ``joint_damping``, ``q_nominal``.
            The nominal posture applies first, so mid-stroke lengths follow it.

        Raises
        ------
        ModelError, AnnotationError
            Unknown keys, cylinders or fields, or numbers outside their plausible ranges.
        """
        if not isinstance(table, Mapping):
            raise ModelError(f"robot '{self.name}': a design table is a mapping with keys {sorted(DESIGN_KEYS)}, "
                             f"got {type(table).__name__}.")
        unknown = sorted(set(table) - DESIGN_KEYS)
        if unknown:
            raise ModelError(f"robot '{self.name}': unknown design table key(s) {unknown}; known: "
                             f"{sorted(DESIGN_KEYS)}.")
        variant = self
        if table.get("q_nominal") is not None:
            variant = variant.with_nominal(table["q_nominal"])
        rows = table.get("cylinders") or []
        if not isinstance(rows, (list, tuple)) or not all(isinstance(r, Mapping) and "name" in r for r in rows):
            raise ModelError(f"robot '{self.name}': design table `cylinders` must be rows with a `name` "
                             f"(one of {self.cylinder_names}).")
        merged: dict[str, dict[str, Any]] = {}
        for row in rows:
            changes = {k: v for k, v in row.items() if k not in ("name", "mid_length_given")}
            if row.get("mid_length_given") is False:
                changes["mid_length"] = None
            # A later row of the same cylinder overrides its fields, as one replace_cylinder per row would.
            merged.setdefault(row["name"], {}).update(changes)
        if merged:   # one step for all rows (a sweep builds thousands of variants)
            variant = variant.replace_cylinders(merged)
        if table.get("fluid"):
            fluid = table["fluid"]
            if not isinstance(fluid, Mapping):
                raise ModelError(f"robot '{self.name}': design table `fluid` must map field names to numbers.")
            variant = variant.with_fluid(**fluid)
        if table.get("joint_damping") is not None:
            variant = variant.with_joint_damping(table["joint_damping"])
        return variant

    # ------------------------------------------------------------------ writing the design back
    def save_sidecar(self, path: str | os.PathLike, *, urdf: str | os.PathLike | None = None) -> Path:
        """Write this design as a sidecar ``.hydro.toml`` that ``hp.load_robot(path)`` loads back
        to the same design (:func:`hydropin.io.writeback.save_sidecar`; docs/annotations.md).

        Parameters
        ----------
        path : str or PathLike
            The file to write, conventionally ``NAME.hydro.toml``.
        urdf : str or PathLike, optional
            The URDF reference to write instead of this robot's own URDF.

        Returns
        -------
        Path
        """
        from hydropin.io.writeback import save_sidecar  # lazy: writeback imports what robot.py imports

        return save_sidecar(self, path, urdf=urdf)

    def save_urdf(self, path: str | os.PathLike, *, check_meshes: bool = True) -> Path:
        """Write this robot's URDF with the design as inline ``<hydro:hydraulics>`` annotations
        (:func:`hydropin.io.writeback.save_urdf`; relative mesh paths rewritten for the new folder).

        Parameters
        ----------
        path : str or PathLike
            The ``.urdf`` file to write.
        check_meshes : bool
            Refuse (ModelError) a URDF whose mesh files do not exist.

        Returns
        -------
        Path
        """
        from hydropin.io.writeback import save_urdf  # lazy, as save_sidecar

        return save_urdf(self, path, check_meshes=check_meshes)

    def _with_specs(self, specs: Sequence[CylinderSpec]) -> "Robot":
        # Changed specs were checked by their caller (replace_cylinder); the new Robot's
        # __post_init__ checks every cylinder once more (validate_robot), so no third pass here.
        cylinders = tuple(_resolve_cylinder(self.model, s, self.q_nominal, self.source) for s in specs)
        return dataclasses.replace(self, cylinders=cylinders)

    # ------------------------------------------------------------------ kinematics
    def cylinder_state(self, q: Any = None, v: Any = None):
        """Cylinder kinematics at ``q`` (default ``q_nominal``): lengths, piston positions, moment arms.

        The same as :func:`hydropin.cylinder_kinematics` ``(self, q, v)``; see
        :class:`hydropin.physics.kinematics.CylinderKinematics` for the fields, shapes and units.
        """
        return cylinder_kinematics(self, q, v)

    # ------------------------------------------------------------------ states
    def state(self, q: Any = None, v: Any = None, p_cap: Any = None, p_head: Any = None, *, spool: Any = None,
              spool_rate: Any = None, p_supply: Any = None) -> State:
        """A checked physical state; defaults: q_nominal, v = 0, rest pressures (least-squares balance),
        centred spools at rest, the nominal supply pressure.

        ``q`` has shape ``(nq,)`` and ``v`` ``(nv,)``: with continuous joints ``(cos θ, sin θ)``, with a
        floating base position + quaternion (x, y, z, w) then the joints, and ``v`` the base's
        linear and angular velocity in its own frame then the joint rates. Unit blocks are checked,
        not normalised silently: a pair or quaternion off norm 1 by more than
        :data:`hydropin.physics.configuration.UNIT_TOLERANCE` is refused (normalise it with
        :func:`hydropin.physics.configuration.normalize_configuration`).

        Raises
        ------
        StateError
            Wrong shapes, non-finite values, a unit block of q not of norm 1 (naming the joint), or a
            piston outside its stroke at q.
        """
        return self._state(q, v, p_cap, p_head, spool=spool, spool_rate=spool_rate, p_supply=p_supply)

    def _state(self, q: Any = None, v: Any = None, p_cap: Any = None, p_head: Any = None, *, spool: Any = None,
               spool_rate: Any = None, p_supply: Any = None, kin=None) -> State:
        # state()'s work; ``kin``: the cylinder kinematics at q when the caller has them (rest_state)
        q = self.q_nominal.copy() if q is None else _vector(q, self.nq, "q", StateError)
        v = np.zeros(self.nv) if v is None else _vector(v, self.nv, "v", StateError)
        check_configuration(self.model, q, where=f"robot '{self.name}'")   # unit (cos, sin) pairs, quaternions
        kin = _cylinder_kinematics(self, self.data(), q) if kin is None else kin
        half = 0.5 * self.params.stroke
        bad = (np.abs(kin.x) >= half).nonzero()[0]   # = np.flatnonzero (1-D), without its dispatch
        if bad.size:
            i = int(bad[0])
            raise StateError(
                f"cylinder '{self.cylinders[i].name}' is outside its stroke at q = {np.round(q, 6).tolist()}: "
                f"x = {kin.x[i]:+.4g} m, but |x| must be < L/2 = {half[i]:.4g} m. Choose a posture closer to the "
                "nominal one."
            )
        if p_cap is None or p_head is None:
            # Least squares: a robot with joints no cylinder drives still gets a state (as the CLI does).
            rest = self.rest_state(q, strict=False)
            p_cap = rest.p_cap if p_cap is None else p_cap
            p_head = rest.p_head if p_head is None else p_head
        p_cap, p_head = _vector(p_cap, self.m, "p_cap", StateError), _vector(p_head, self.m, "p_head", StateError)
        check_pressures(self, p_cap, p_head)
        spool = None if spool is None else _vector(spool, self.m, "spool", StateError)
        spool_rate = None if spool_rate is None else _vector(spool_rate, self.m, "spool_rate", StateError)
        if p_supply is not None:
            if not self.circuit.pump:
                raise StateError(f"robot '{self.name}': `p_supply` is a state only with a pump supply; this robot has "
                                 "the ideal constant-pressure source (`supply_pressure`). Set the fluid's `pump_flow` "
                                 "(m³/s), or leave `p_supply` out.")
            p_supply = float(_vector([p_supply], 1, "p_supply", StateError)[0])
            check_pressures(self, np.array([p_supply]), np.array([self.fluid.supply_pressure]))
        return self._mark_checked(State(q, v, p_cap, p_head, spool, spool_rate, p_supply))

    def _mark_checked(self, state: State) -> State:
        """Record that ``state`` passed :meth:`state`'s checks for this design, with its numbers then
        (a run skips the second check while they are unchanged)."""
        object.__setattr__(state, "_checked", (weakref.ref(self), _state_numbers(state)))
        return state

    def is_checked(self, state: State) -> bool:
        """True if ``state`` was made (checked) by this design's :meth:`state` or :meth:`rest_state`
        and its numbers have not changed since."""
        mark = state.__dict__.get("_checked")
        return mark is not None and mark[0]() is self and mark[1] == _state_numbers(state)

    def rest_state(self, q: Any = None, *, balance: bool = True, external_force: Any = None,
                   strict: bool = True) -> State:
        """Gravity-balanced state at rest (physics.md §8).

        Cylinder forces solve ``Gᵀ f = g(q) − J_eᵀ d`` and each cylinder's pressures are split so
        that ``p+ + p− = ps + pt``. With ``balance=False`` the net cylinder forces are zero instead
        (the start of the paper's Fig. 3).

        A floating base (``floating_base = true``) is held: the cylinders act between the robot's
        own bodies and cannot carry its weight, so only the joint rows of ``v`` after the base's six
        (:func:`hydropin.physics.configuration.held_velocity_rows`) are balanced, with the base where ``q``
        puts it — the gravity torques of a fixed-base robot at the same joint angles. The base's
        six rows (weight, wrench about the base) are left to ground contacts or a fixture, which
        hydropin does not model; ``v`` is zero, the base included.

        Parameters
        ----------
        q : (nq,) array, optional
            Posture; default ``q_nominal``. Its unit blocks ((cos θ, sin θ) pairs, quaternions) must
            have norm 1 (:func:`hydropin.physics.configuration.check_configuration`).
        balance : bool
            Balance gravity (and ``external_force``) or start with zero cylinder force.
        external_force : (3,) array [N], optional
            World-frame force at the end-effector frame to balance as well.
        strict : bool
            Raise if the cylinders cannot balance the load exactly (fewer cylinders than loaded
            joints), or only with a chamber pressure outside [tank, supply] (a load the cylinders
            cannot hold at this supply). With ``False`` the least-squares forces are used and such
            pressures are returned as they are (within :func:`~hydropin.model.validation.check_pressures`'
            wider margin): :meth:`state` starts from them, and a simulation from them shows the
            load sinking or the cylinders pushing at the supply's limit.

        Raises
        ------
        StateError
            ``strict=True`` and the load cannot be balanced, or needs a chamber pressure outside
            [tank, supply], naming the cylinder, the pressure, the interval and the fix.
        """
        q = self.q_nominal.copy() if q is None else _vector(q, self.nq, "q", StateError)
        check_configuration(self.model, q, where=f"robot '{self.name}'")
        d = _vector(external_force, 3, "external_force", StateError) if balance and external_force is not None \
            else None
        if q.tobytes() != self.q_nominal.tobytes():
            return self._rest_state(q, bool(balance), d, bool(strict))
        # At q_nominal, memoised per design and arguments: a design sweep asks for the same rest
        # state in its feasibility check, as the simulation's start and in state(); copies keep
        # the memo intact. (Other postures are not kept: a loop over postures would flush the memo.)
        key = ("rest_state", bool(balance), None if d is None else d.tobytes(), bool(strict))
        s = self.memo(key, lambda: self._rest_state(q, bool(balance), d, bool(strict)))
        return self._mark_checked(State(s.q.copy(), s.v.copy(), s.p_cap.copy(), s.p_head.copy(),
                                        None if s.spool is None else s.spool.copy(),
                                        None if s.spool_rate is None else s.spool_rate.copy(), s.p_supply))

    def _kept_rest_state(self) -> State | None:
        """The strict, balanced rest state at q_nominal without a force if :meth:`rest_state` has made it
        (read-only, memoised), else None."""
        return self.__dict__.get("_memo", {}).get(("rest_state", True, None, True))

    def _rest_state(self, q: np.ndarray, balance: bool, d: np.ndarray | None, strict: bool) -> State:
        # rest_state's computation (checked q and external force d [N], or None)
        nominal = q.tobytes() == self.q_nominal.tobytes()
        # at q_nominal (without a force) all it reads is memoised: no Data to allocate (12 µs)
        data = None if nominal and d is None else self.data()
        kin = self._nominal_kinematics() if nominal else _cylinder_kinematics(self, data, q)
        load = None
        if balance:
            if nominal:   # the same for every variant of the model
                load = self._nominal_gravity().copy()
            else:
                load = pin.computeGeneralizedGravity(self.model, data, q).copy()
            if d is not None:
                load -= point_jacobian_frame(self, data, q).T @ d
        p_cap = self._rest_pressures(q, kin.G, load, strict)
        total = self.fluid.supply_pressure + self.fluid.tank_pressure
        return self._state(q, None, p_cap, total - p_cap, kin=kin)

    def _nominal_gravity(self) -> np.ndarray:
        """The generalized gravity g(q_nominal) (nv,) [N·m or N], shared by the variants (read-only)."""
        return self.model_memo(("gravity_nominal",), lambda: pin.computeGeneralizedGravity(
            self.model, self.model.createData(), self.q_nominal).copy())

    def _rest_pressures(self, q: np.ndarray, G: np.ndarray, load: np.ndarray | None, strict: bool) -> np.ndarray:
        """Cap pressures (m,) [Pa] of the rest state at ``q`` with moment arms ``G`` (m, nv) balancing
        ``load`` (nv,) [N·m or N] (None: zero cylinder force); the head pressures are ``ps + pt − p_cap``.
        Raises :class:`StateError` as :meth:`rest_state` with ``strict``."""
        balance = load is not None
        if balance:
            # A floating base is held (its 6 rows are carried by contacts or a fixture, not by cylinders)
            rows = held_velocity_rows(self.model)
            GT, load = G.T[rows], load[rows]
            f, *_ = np.linalg.lstsq(GT, load, rcond=None)
            resid = _norm(GT @ f - load)
            if strict and resid > 1e-9 * max(1.0, _norm(load)):
                raise StateError(
                    f"robot '{self.name}': the cylinders cannot balance the static load at q = "
                    f"{np.round(q, 6).tolist()} (residual torque {resid:.3g} N·m on joints without a cylinder, "
                    "or a zero moment arm). "
                    "Use rest_state(..., strict=False) for the least-squares balance, or give pressures with state()."
                )
        else:
            f = np.zeros(self.m)
        p = self.params
        fl = self.fluid
        total = fl.supply_pressure + fl.tank_pressure
        p_cap = (f + p.head_area * total) / (p.cap_area + p.head_area)
        # p_cap + p_head = ps + pt: one chamber leaves [pt, ps] exactly when the other does.
        out = ((p_cap < fl.tank_pressure) | (p_cap > fl.supply_pressure)).nonzero()[0]   # = np.flatnonzero (1-D)
        if strict and balance and out.size:
            i = int(out[0])
            side, val = ("p_cap", p_cap[i]) if p_cap[i] < fl.tank_pressure else ("p_head", total - p_cap[i])
            raise StateError(
                f"robot '{self.name}': cylinder '{self.cylinders[i].name}' cannot hold the static load at q = "
                f"{np.round(q, 6).tolist()}: it needs a force of {f[i]:.4g} N, so `{side}` = {val:.4g} Pa, outside "
                f"[tank, supply] = [{fl.tank_pressure:.4g}, {fl.supply_pressure:.4g}] Pa. Raise the supply pressure "
                "(with_fluid(supply_pressure=...)), use a bigger cylinder (cap_area, head_area) or a longer moment "
                "arm, or lighten the load; rest_state(..., strict=False) returns these pressures anyway."
            )
        return p_cap

    def _nominal_kinematics(self):
        """``kinematics.cylinder_kinematics`` at ``q_nominal``, memoised per design (read-only
        arrays): the rest state and the design tools' feasibility check and e1 read the same one."""
        def make():
            # the joint frames at q_nominal are the model's: read once for all variants
            points = self.model_memo(("points_nominal",), lambda: FrozenPoints(self.model, self.q_nominal))
            kin = _cylinder_kinematics(self, None, self.q_nominal, points=points)
            for a in kin:
                if isinstance(a, np.ndarray):
                    a.flags.writeable = False
            return kin
        return self.memo(("nominal_kinematics",), make)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, cylinders={self.cylinder_names})"


# --------------------------------------------------------------------------- public kinematics
def cylinder_kinematics(robot: Robot, q: Any = None, v: Any = None):
    """Cylinder lengths, piston positions, moment arms and strokes of ``robot`` at ``q`` (checked inputs).

    Parameters
    ----------
    robot : Robot
    q : (nq,) array [rad or m], optional
        Configuration; default ``robot.q_nominal``.
    v : (nv,) array [rad/s or m/s], optional
        Joint velocities; give them for the piston velocities ``xdot`` (else zeros).

    Returns
    -------
    hydropin.physics.kinematics.CylinderKinematics
        ``l``, ``x``, ``G`` (= ``moment_arms``), ``xdot``, ``e``, ``r_base``, ``r_rod`` and ``stroke``,
        ``margin``; shapes ``(m,)``, ``(m, nv)``, ``(m, 3)``, SI units (see its docstring).

    Notes
    -----
    Allocates a ``pinocchio.Data`` per call (about 0.1 ms); in a loop, use the low-level
    ``hydropin.physics.kinematics.cylinder_kinematics(robot, data, q, v)`` with one data of your own.
    """
    q = robot.q_nominal.copy() if q is None else _vector(q, robot.nq, "q", StateError)
    v = None if v is None else _vector(v, robot.nv, "v", StateError)
    check_configuration(robot.model, q, where=f"robot '{robot.name}'")
    return _cylinder_kinematics(robot, robot.data(), q, v)._replace(stroke=robot.params.stroke.copy())


# --------------------------------------------------------------------------- helpers
#: The top-level keys of a design table (:meth:`Robot.design_table`).
DESIGN_KEYS = frozenset({"cylinders", "fluid", "joint_damping", "q_nominal"})


def _plain_or_none(value: Any) -> Any:
    return None if value is None else _plain(value)


def _plain(value: Any) -> Any:
    """A JSON-ready number or list of numbers."""
    return [float(v) for v in value] if isinstance(value, (tuple, list, np.ndarray)) else float(value)


def _vector(value: Any, n: int, name: str, error: type = ModelError) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(f"`{name}` must be an array of {n} numbers, got {value!r}.") from None
    if arr.shape != (n,):
        raise error(f"`{name}` must have shape ({n},), got shape {np.shape(value)}.")
    if not np.isfinite(arr).all():   # the method: np.all's dispatch cost more than the test (~2 µs a call)
        raise error(f"`{name}` must be finite, got {arr.tolist()}.")
    return arr


def _norm(x: np.ndarray) -> np.floating:
    """``np.linalg.norm(x)`` of a float vector, by the operations of its fast path (``ravel``, ``dot``,
    ``sqrt``) without its argument handling (~2 µs a call)."""
    x = x.ravel(order="K")
    return np.sqrt(x.dot(x))


def _as_float(value: Any, where: str, key: str) -> float:
    """A float (NaN and inf included: the range checks name them); bools and text are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise AnnotationError(f"{where}: `{key}` must be a number, got {value!r} ({type(value).__name__}).")
    return float(value)


def _point3(value: Any, name: str) -> tuple[float, float, float]:
    return tuple(_vector(value, 3, name))  # type: ignore[return-value]


#: The dataclass fields of a Robot (what :meth:`Robot._unchecked_variant` copies).
_ROBOT_FIELDS = tuple(f.name for f in dataclasses.fields(Robot))
#: The cylinder spec's number fields a variant may change (besides the two attachment points).
_SPEC_NUMBERS = frozenset(f.name for f in dataclasses.fields(CylinderSpec)) - {"name", "base", "rod_end"}
#: A change of only these leaves every number of a validated cylinder as it was, except its mid-stroke length.
_POINT_KEYS = frozenset({"base_point", "rod_point"})


def _spec_of(c: Cylinder) -> CylinderSpec:
    return CylinderSpec(
        name=c.name, base=AttachmentSpec(c.base_link, c.base_point), rod_end=AttachmentSpec(c.rod_link, c.rod_point),
        cap_area=c.cap_area, head_area=c.head_area, stroke=c.stroke, cap_dead_volume=c.cap_dead_volume,
        head_dead_volume=c.head_dead_volume, flow_coefficient=c.flow_coefficient,
        viscous_friction=c.viscous_friction, mid_length=c.mid_length if c.mid_length_given else None,
        **{name: getattr(c, name) for name in CIRCUIT_CYLINDER_NAMES},
    )


def _link_anchor(model, link: str, where: str) -> tuple[int, pin.SE3]:
    """Joint id and placement (in that joint's frame) of a link's body frame."""
    if link == "world" and not model.existFrame("world"):
        return 0, pin.SE3.Identity()
    if model.existFrame(link, pin.FrameType.BODY):
        frame = model.frames[model.getFrameId(link, pin.FrameType.BODY)]
        return int(frame.parentJoint), frame.placement
    links = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY} | {"world"})
    raise AnnotationError(f"{where}: unknown link '{link}'. Links of this URDF: {links}.")


def _pins(oMi: Sequence, base: tuple, rod: tuple, base_xyz, rod_xyz) -> tuple[np.ndarray, np.ndarray, float]:
    """A cylinder's pins in their joints' frames, (3,) each [m], and the pin-to-pin length [m] at the joint
    placements ``oMi``; ``base`` and ``rod`` are the links' anchors ``(joint, placement)``, the points
    ``*_xyz`` are in the links' frames."""
    (jb, Mb), (jr, Mr) = base, rod
    pb = Mb.act(np.asarray(base_xyz, dtype=float))
    pr = Mr.act(np.asarray(rod_xyz, dtype=float))
    return pb, pr, float(_norm(oMi[jr].act(pr) - oMi[jb].act(pb)))


def _resolve_cylinder(model, s: CylinderSpec, q_nominal: np.ndarray, source: str, *,
                      oMi: Sequence | None = None, anchors: dict | None = None) -> Cylinder:
    """The Cylinder of a spec (mid-stroke rule at ``q_nominal``); ``oMi`` reuses the joint
    placements at ``q_nominal`` and ``anchors`` the links' anchors found before, ``link -> (joint,
    placement)`` (:meth:`Robot.replace_cylinders`: two Pinocchio frame look-ups per pin otherwise)."""
    where = f"{source}: cylinder '{s.name}'"

    def anchor(link: str, end: str) -> tuple[int, pin.SE3]:
        if anchors is None:
            return _link_anchor(model, link, f"{where} `{end}`")
        hit = anchors.get(link)
        if hit is None:
            hit = anchors[link] = _link_anchor(model, link, f"{where} `{end}`")
        return hit

    jb, Mb = anchor(s.base.link, "base")
    jr, Mr = anchor(s.rod_end.link, "rod_end")
    if jb == jr:
        raise AnnotationError(
            f"{where}: base ('{s.base.link}') and rod end ('{s.rod_end.link}') are on the same rigid body, "
            "so the cylinder can never move. Attach the ends to bodies separated by at least one joint."
        )
    if oMi is None:
        data = model.createData()
        pin.forwardKinematics(model, data, q_nominal)
        oMi = data.oMi
    pb, pr, length_nominal = _pins(oMi, (jb, Mb), (jr, Mr), s.base.xyz, s.rod_end.xyz)
    if length_nominal < 1e-9:
        raise AnnotationError(
            f"{where}: zero pin-to-pin length at the nominal posture (both points coincide); move an attachment point."
        )
    mid = s.mid_length if s.mid_length is not None else length_nominal
    if abs(length_nominal - mid) >= 0.5 * s.stroke:
        raise AnnotationError(
            f"{where}: at the nominal posture the piston is outside its stroke (x = {length_nominal - mid:+.4g} m, "
            f"|x| must be < L/2 = {0.5 * s.stroke:.4g} m). Adjust `mid_length` or `stroke`."
        )
    return Cylinder(
        name=s.name, base_link=s.base.link, base_point=tuple(s.base.xyz), rod_link=s.rod_end.link,
        rod_point=tuple(s.rod_end.xyz), cap_area=s.cap_area, head_area=s.head_area, stroke=s.stroke,
        cap_dead_volume=s.cap_dead_volume, head_dead_volume=s.head_dead_volume,
        flow_coefficient=s.flow_coefficient, viscous_friction=s.viscous_friction, mid_length=float(mid),
        mid_length_given=s.mid_length is not None, base_joint=jb, base_point_joint=tuple(map(float, pb)),
        rod_joint=jr, rod_point_joint=tuple(map(float, pr)),
        **{name: getattr(s, name) for name in CIRCUIT_CYLINDER_NAMES},
    )


def default_nominal(model) -> np.ndarray:
    """The nominal posture of joints that ``[nominal]`` leaves out, shape (nq,) [rad or m].

    1-DOF joints: 0 (Pinocchio's neutral configuration) when 0 lies within the joint's limits, else
    the midpoint of the limits: a posture the URDF forbids would put every mid-stroke length in the
    wrong place. Limits with lower >= upper (e.g. 0/0) or infinite ones count as "no limits".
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
    return q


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


def _build(urdf_path: Path, package_dirs: Sequence[str], spec: HydraulicsSpec, name: str | None, *,
           floating_base: bool = False) -> Robot:
    """The Robot of a URDF and its annotations; ``floating_base``: the URDF's root link hangs on a
    Pinocchio free-flyer joint named ``"root_joint"`` (q gains 7 entries, v 6)."""
    source = spec.source
    text = urdf_path.read_text(encoding="utf-8")
    try:
        # The free-flyer is Pinocchio's own root joint (name "root_joint"); nothing else changes in the tree.
        model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer()) if floating_base else \
            pin.buildModelFromXML(text)
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"{urdf_path}: Pinocchio could not build the model: {exc}") from None
    check_model(model, str(urdf_path))
    q_nom = default_nominal(model)
    for joint, value in spec.nominal.items():
        if joint == "root_joint" and spec.floating_base and not floating_base:
            continue   # load_robot(..., floating_base=False) fixed the base the annotation lets float
        if not model.existJointName(joint):
            raise AnnotationError(f"{source}: nominal posture names unknown joint '{joint}'; joints: "
                                  f"{list(model.names)[1:]}.")
        jid = model.getJointId(joint)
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
        jid = model.getJointId(joint)
        damping[model.idx_vs[jid]:model.idx_vs[jid] + max(model.joints[jid].nv, 1)] = value   # every DOF of it
    if spec.end_effector is not None and not model.existFrame(spec.end_effector):
        frames = sorted({f.name for f in model.frames})
        raise AnnotationError(f"{source}: unknown end_effector frame '{spec.end_effector}'; frames: {frames}.")
    check_mass_matrix(model, q_nom, str(urdf_path))
    for c in spec.cylinders:
        validate_cylinder_numbers(c, source)
    cylinders = tuple(_resolve_cylinder(model, c, q_nom, source) for c in spec.cylinders)
    fluid = Fluid(spec.bulk_modulus, spec.supply_pressure, spec.tank_pressure, spec.bulk_modulus_slope,
                  spec.valve_regularization, **spec.circuit)
    return Robot(
        name=name or model.name or urdf_path.stem, model=model, cylinders=cylinders, fluid=fluid,
        joint_damping=damping, q_nominal=q_nom, end_effector=spec.end_effector, urdf_path=urdf_path,
        urdf_text=text, package_dirs=tuple(package_dirs), source=source,
    )


def _no_annotations(urdf_path: Path, shown: str, text: str) -> AnnotationError:
    """The error for a URDF without cylinders: what to write, with the joint and link names it needs."""
    try:
        model = pin.buildModelFromXML(text)
        joints = [f"{model.names[j]} ({joint_kind_name(model.joints[j].shortname())})" for j in range(1, model.njoints)]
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


def load_robot(robot: str | os.PathLike, annotations: str | os.PathLike | None = None, *,
               package_dirs: Sequence[str] = (), floating_base: bool | None = None) -> Robot:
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
    annotations : str or path, optional
        A sidecar TOML for a URDF that carries no (or other) annotations; it wins over the URDF's.
    package_dirs : sequence of str
        Extra folders for ``package://`` mesh lookup (viewer only).
    floating_base : bool, optional
        None (default): what the annotation says (``floating_base = true``, default false).
        True: the URDF's root link hangs on a free-flyer joint ``"root_joint"`` (q gains
        position + quaternion (x, y, z, w), 7 entries; v gains 6, linear then angular velocity in
        the base frame); False: a fixed base even if the annotation says otherwise.

    Returns
    -------
    Robot
        Its ``origin`` records how it was found (saved with every trajectory, so that
        ``hydropin replay`` finds the robot again); ``origin["floating_base"]`` is there when the
        base floats or the keyword overrode the annotation (a reload passes it back).

    Raises
    ------
    RobotNotFoundError, AnnotationError, ModelError
    """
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
    sidecar: HydraulicsSpec | None = read_sidecar(annotations) if annotations is not None else None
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
    origin = {"robot": origin_robot,
              "annotations": None if annotations is None else str(Path(annotations).resolve())}
    if floating_base is not None and not isinstance(floating_base, (bool, np.bool_)):
        raise ModelError(f"load_robot({key!r}): `floating_base` must be True, False or None (the annotation's "
                         f"choice), got {floating_base!r} ({type(floating_base).__name__}).")
    floating = spec.floating_base if floating_base is None else bool(floating_base)
    if floating or floating_base is not None:   # recorded only then: fixed-base origins stay as they were
        origin["floating_base"] = floating
    built = _build(urdf_path, list(dirs) + list(package_dirs), spec, name, floating_base=floating)
    return dataclasses.replace(built, origin=origin)
