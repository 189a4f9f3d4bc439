"""The parts of a robot: the fluid, the cylinders resolved against the Pinocchio model, and their stacked
numbers (:class:`CylinderParams`, what the engines read). Frozen dataclasses; SI units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np

from hydropin.physics.schema import CIRCUIT_CYLINDER_NAMES, CylinderCircuit, FluidCircuit

__all__ = ["Fluid", "Cylinder", "CylinderParams", "Checked", "owned_array"]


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
    # the circuit fields (leakage, spool, end stops, friction, ...) are inherited from CylinderCircuit, and
    # ``friction_model``: "stribeck" (regularised, the default) or "lugre" (a bristle state, docs/friction.md)

    @property
    def spool_order(self) -> int:
        """0: the spool follows the input; 1: first-order lag; 2: second-order (structure)."""
        return 2 if self.spool_frequency > 0 else (1 if self.spool_time_constant > 0 else 0)



@dataclass(frozen=True)
class CylinderParams:
    """Cylinder data stacked into arrays, shape ``(m,)`` unless noted (what engines read); a robot's are
    read-only (:meth:`from_cylinders`, :meth:`with_points`)."""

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
    bristle_stiffness: np.ndarray | None = None    # LuGre σ0 [N/m], σ1 [N·s/m]; 0: derived (docs/friction.md)
    bristle_damping: np.ndarray | None = None

    def __setstate__(self, state: dict) -> None:
        # Unpickled arrays are writeable again: read-only, as made.
        self.__dict__.update(state)
        for value in state.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False

    @classmethod
    def from_cylinders(cls, cylinders: Sequence[Cylinder]) -> "CylinderParams":
        """The stacked numbers of ``cylinders`` (new, read-only arrays: a robot's numbers never change in place)."""
        def col(name: str) -> np.ndarray:
            return _read_only(np.array([getattr(c, name) for c in cylinders], dtype=float))

        return cls(
            cap_area=col("cap_area"), head_area=col("head_area"), stroke=col("stroke"),
            cap_dead_volume=col("cap_dead_volume"), head_dead_volume=col("head_dead_volume"),
            flow_coefficient=col("flow_coefficient"), viscous_friction=col("viscous_friction"),
            mid_length=col("mid_length"),
            base_joint=_read_only(np.array([c.base_joint for c in cylinders], dtype=int)),
            base_point=_pins(cylinders, "base_point_joint"),
            rod_joint=_read_only(np.array([c.rod_joint for c in cylinders], dtype=int)),
            rod_point=_pins(cylinders, "rod_point_joint"),
            **{name: col(name) for name in CIRCUIT_CYLINDER_NAMES},
        )

    def with_points(self, cylinders: Sequence[Cylinder]) -> "CylinderParams":
        """These numbers with the pins and mid-stroke lengths of ``cylinders`` (the same cylinders but for their
        attachment points: a design variant's commonest change); the other arrays shared."""
        return CylinderParams(**{**vars(self), "mid_length": _read_only(np.array(
            [c.mid_length for c in cylinders], dtype=float)), "base_point": _pins(cylinders, "base_point_joint"),
            "rod_point": _pins(cylinders, "rod_point_joint")})


class Checked(NamedTuple):
    """What the builder of a design variant (:mod:`hydropin.model.variants`) checked and derived, handed to
    ``Robot(..., checked=...)``: the robot is then not validated again and takes these numbers.

    Attributes
    ----------
    params : CylinderParams
        The stacked numbers of the variant's cylinders.
    circuit : Circuit or None
        Its circuit structure (a points-only variant's is its base's); None: derived from the numbers.
    base : Robot or None
        The robot it is a variant of (what it shares with it is not derived again).
    """

    params: "CylinderParams"
    circuit: Any = None
    base: Any = None


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _pins(cylinders: Sequence[Cylinder], name: str) -> np.ndarray:
    """The pins ``name`` (in their joints' frames) of ``cylinders``, (m, 3) [m], read-only."""
    return _read_only(np.array([getattr(c, name) for c in cylinders], dtype=float).reshape(-1, 3))


def owned_array(value: Any) -> Any:
    """``value`` if it is a read-only array that owns its numbers (a robot's own), else a read-only copy:
    what a robot keeps cannot be changed in place, by it or through the array it was given."""
    if isinstance(value, np.ndarray) and not value.flags.writeable and value.base is None:
        return value
    if not isinstance(value, np.ndarray):
        return value   # the robot's checks name what is wrong with it
    out = np.array(value)
    out.flags.writeable = False
    return out
