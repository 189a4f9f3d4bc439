"""The constant :class:`Robot`: a Pinocchio model, cylinders, fluid and joint damping (step 2 of the data flow).

A Robot never changes: its arrays are read-only and its Pinocchio model its own. Design variants are
new robots (:meth:`Robot.replace_cylinder`, :meth:`Robot.with_design`, ...; :mod:`hydropin.model.variants`)
that share the model; states and rest states are :mod:`hydropin.model.statics`; a URDF becomes a
Robot in :mod:`hydropin.model.loader`. This module re-exports the names users import from it.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import InitVar, dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from hydropin.cache import memo
from hydropin.errors import ModelError
from hydropin.io.annotations import parse_number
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
from hydropin.model import statics, stops, variants
from hydropin.model.circuit import Circuit, circuit_of
from hydropin.model.ownership import check_model, own_model
from hydropin.model.parts import Checked, Cylinder, CylinderParams, Fluid, owned_array
from hydropin.model.statics import State
from hydropin.model.validation import validate_robot
from hydropin.physics.frames import resolve_frame
from hydropin.physics.kinematics import checked_vector, cylinder_kinematics, nominal_placements
from hydropin.physics.plant.base import Element, frame_anchor
from hydropin.physics.plant.elements import controller_of, elements_of, input_size, n_element_states
from hydropin.physics.schema import CIRCUIT_FLUID_NAMES, CYLINDER_CHOICES, CYLINDER_FIELDS, FLUID_FIELDS, digest

__all__ = ["Robot", "Cylinder", "CylinderParams", "Fluid", "State", "Checked", "bundled_robots",
           "cylinder_kinematics", "own_model", "DESIGN_KEYS"]

DESIGN_KEYS = variants.DESIGN_KEYS


@dataclass(frozen=True, eq=False)
class Robot:
    """A hydraulic robot: Pinocchio model, cylinders, fluid and joint damping. Immutable.

    Attributes
    ----------
    name : str
    model : pinocchio.Model
        Kinematics and rigid-body dynamics: the robot's own (a model handed in is copied), shared by its
        design variants, never changed.
    cylinders : tuple of Cylinder
    fluid : Fluid
    joint_damping : (nv,) array [N·m·s/rad or N·s/m], read-only
        Per joint: the annotation's ``[damping]`` entry, else ``joint_damping``, else the URDF's
        ``<dynamics damping>`` (docs/annotations.md).
    q_nominal : (nq,) array, read-only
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
    params : CylinderParams
        The cylinders' numbers stacked into read-only arrays (what engines read).
    circuit : Circuit
        The circuit's structure: spool orders, supply state, optional terms.
    end_effector_id : int or None
        Pinocchio frame id of ``end_effector``.

    Per-design derived values (packed parameters, kernels' keys, rest states) are kept beside the
    robot by :mod:`hydropin.cache`, never in it; states and statics are the free functions of
    :mod:`hydropin.model.statics`, variants those of :mod:`hydropin.model.variants`.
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
    #: Loads and a controller attached to the robot (:mod:`hydropin.environment`, :mod:`hydropin.control`);
    #: the joint-limit torque and the URDF's joint friction are added unless given
    #: (:mod:`hydropin.physics.plant.elements`).
    elements: tuple = ()
    params: CylinderParams = field(init=False, repr=False)
    circuit: Circuit = field(init=False, repr=False)
    end_effector_id: int | None = field(init=False, repr=False)
    #: Given by :mod:`hydropin.model.variants` for a variant whose changed numbers it checked.
    checked: InitVar[Checked | None] = None

    def __post_init__(self, checked: Checked | None) -> None:
        # The frozen dataclass's own initialisation: what it keeps, owned and read-only, and what it derives.
        init = object.__setattr__
        base = None if checked is None else checked.base
        if base is not None and self.model is base.model and self.q_nominal is base.q_nominal \
                and self.joint_damping is base.joint_damping and type(self.cylinders) is tuple:
            # a variant of a robot on its model, posture and damping: owned and read-only already
            init(self, "params", checked.params)
            init(self, "circuit", circuit_of(self, self.effects) if checked.circuit is None else checked.circuit)
            init(self, "end_effector_id", base.end_effector_id if self.end_effector == base.end_effector else
                 None if self.end_effector is None else self._end_effector_frame())
            return
        if checked is None:
            # Every robot -- loaded, replaced, built by hand -- passes the same checks (numbers only).
            validate_robot(self)
        for name, own in (("model", own_model), ("cylinders", tuple), ("joint_damping", owned_array),
                          ("q_nominal", owned_array)):
            value = getattr(self, name)
            kept = own(value)
            if kept is not value:
                init(self, name, kept)
        init(self, "params", CylinderParams.from_cylinders(self.cylinders) if checked is None else checked.params)
        init(self, "circuit", circuit_of(self, self.effects) if checked is None or checked.circuit is None
             else checked.circuit)
        init(self, "end_effector_id", None if self.end_effector is None else self._end_effector_frame())

    def _end_effector_frame(self) -> int:
        # a link and a joint may share the name (Z1's gripperStator): resolved by kind, body frame first
        return resolve_frame(self.model, self.end_effector, what=f"robot '{self.name}': end_effector")

    def __getstate__(self) -> dict:
        # What a worker process gets: refused if the model was edited in place (it would run other numbers).
        check_model(self, "pickling a robot")
        return self.__dict__

    def __setstate__(self, state: dict) -> None:
        # Unpickled (another process): its model is its own, its arrays read-only again.
        self.__dict__.update(state)
        own_model(self.model, fresh=True)
        for name in ("joint_damping", "q_nominal"):
            value = state[name]
            if isinstance(value, np.ndarray) and value.base is None:
                value.flags.writeable = False
            else:
                self.__dict__[name] = owned_array(value)

    # ------------------------------------------------------------------ sizes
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

    @property
    def cylinder_names(self) -> list[str]:
        return [c.name for c in self.cylinders]

    def cylinder_index(self, name_or_index: str | int) -> int:
        if isinstance(name_or_index, (int, np.integer)):
            if not 0 <= int(name_or_index) < self.m:
                raise ModelError(f"cylinder index {name_or_index} out of range 0..{self.m - 1}.")
            return int(name_or_index)
        names = self.cylinder_names
        if name_or_index not in names:
            raise ModelError(f"robot '{self.name}' has no cylinder '{name_or_index}'; cylinders: {names}.")
        return names.index(name_or_index)

    def create_data(self):
        """A new ``pinocchio.Data`` of the model (scratch for Pinocchio calls; one per thread)."""
        return self.model.createData()

    #: Another name of :meth:`create_data`.
    data = create_data

    def nominal_placements(self) -> tuple:
        """The joint placements ``oMi`` at ``q_nominal`` (:func:`hydropin.physics.kinematics.nominal_placements`)."""
        return nominal_placements(self)

    # ------------------------------------------------------------------ variants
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
        g = checked_vector(gravity, 3, "gravity")
        model = self.model.copy()
        model.gravity = pin.Motion(g, np.zeros(3))
        return dataclasses.replace(self, model=own_model(model, fresh=True))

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
        f = self.model.frames[resolve_frame(self.model, frame, what="with_payload")]
        R = np.asarray(f.placement.rotation)
        model = self.model.copy()
        model.inertias[jid] = model.inertias[jid] + pin.Inertia(float(mass), local, R @ I @ R.T)
        return dataclasses.replace(self, model=own_model(model, fresh=True))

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
        return variants.replace_cylinders(self, {self.cylinder_index(which): changes})

    def replace_cylinders(self, changes: Mapping[str | int, Mapping[str, Any]]) -> "Robot":
        """A new robot with several cylinders changed in one step: the robot, errors and first error of
        one :meth:`replace_cylinder` call per entry of ``changes`` (in its order), built once
        (:func:`hydropin.model.variants.cylinder_variants`, which takes a population of such changes).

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
        return variants.replace_cylinders(self, changes)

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
        return dataclasses.replace(self, joint_damping=checked_vector(d, self.nv, "joint_damping"))

    def with_nominal(self, q_nominal: Any) -> "Robot":
        """A new robot with another nominal posture (mid-stroke lengths recomputed)."""
        return variants.with_nominal(self, q_nominal)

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
        derived = stops.left_out(self)   # an end-stop damping the design derives is left out, as a file does
        return {
            "cylinders": [{"name": c.name, **{f.name: _plain(getattr(c, f.name)) for f in CYLINDER_FIELDS
                                              if not (f.derived and derived[i])
                                              and (f.default is None or getattr(c, f.name) != f.default)},
                           **{k: getattr(c, k) for k, (_, d) in CYLINDER_CHOICES.items() if getattr(c, k) != d},
                           "mid_length_given": c.mid_length_given} for i, c in enumerate(self.cylinders)],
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
        return memo(self, ("design_digest",), lambda: digest(self.design_table()))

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
        return variants.with_design(self, table)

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

    # ------------------------------------------------------------------ kinematics and states
    def cylinder_state(self, q: Any = None, v: Any = None):
        """:func:`hydropin.cylinder_kinematics` ``(self, q, v)`` (another spelling of it)."""
        return cylinder_kinematics(self, q, v)

    def state(self, q: Any = None, v: Any = None, p_cap: Any = None, p_head: Any = None, *, spool: Any = None,
              spool_rate: Any = None, p_supply: Any = None) -> State:
        """A checked physical state (:func:`hydropin.model.statics.state`); defaults: q_nominal, v = 0, rest
        pressures (least-squares balance), centred spools at rest, the nominal supply pressure.

        Raises
        ------
        StateError
            Wrong shapes, non-finite values, a unit block of q not of norm 1 (naming the joint), or a
            piston outside its stroke at q.
        """
        return statics.state(self, q, v, p_cap, p_head, spool=spool, spool_rate=spool_rate, p_supply=p_supply)

    def rest_state(self, q: Any = None, *, balance: bool = True, external_force: Any = None,
                   strict: bool | None = None) -> State:
        """Gravity-balanced state at rest (physics.md §8; :func:`hydropin.model.statics.rest_state`):
        cylinder forces solve ``Gᵀ f = g(q) − J_eᵀ d``, each cylinder's pressures split so that
        ``p+ + p− = ps + pt``; ``balance=False``: zero net cylinder forces.

        Parameters
        ----------
        q : (nq,) array, optional
            Posture; default ``q_nominal``.
        balance : bool
            Balance gravity (and ``external_force``) or start with zero cylinder force.
        external_force : (3,) array [N], optional
            World-frame force at the end-effector frame to balance as well.
        strict : bool or None
            None: joints no cylinder spans keep their load as ``State.residual`` (warned once); the
            cylinders' own joints must balance within [tank, supply]. ``True``: every loaded joint
            balanced by cylinders; ``False``: the least-squares forces and pressures as they are.

        Raises
        ------
        StateError
            A load refused as ``strict`` says, naming the cylinder or joints, the numbers and the fix.
        """
        return statics.rest_state(self, q, balance=balance, external_force=external_force, strict=strict)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, cylinders={self.cylinder_names})"


def _plain_or_none(value: Any) -> Any:
    return None if value is None else _plain(value)


def _plain(value: Any) -> Any:
    """A JSON-ready number or list of numbers."""
    return [float(v) for v in value] if isinstance(value, (tuple, list, np.ndarray)) else float(value)
