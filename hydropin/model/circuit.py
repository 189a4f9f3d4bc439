"""The structure of a robot's hydraulic circuit: which effects exist, and the extra states they add.

Step of the data flow: *robot -> engines*. The numbers of every effect are runtime parameters
(:mod:`hydropin.physics.schema`); what the generated code must know before it sees numbers is here: the
order of each valve's spool dynamics, whether the supply pressure is a state, which optional terms
are present (so the ideal circuit costs nothing extra), and the fluid model. A state vector is

``[q (nq), v (nv), h1 (m), h2 (m), spool positions (n1), spool velocities (n2), supply (0 or 1),
bristles (nb)]``

where ``n1`` counts the cylinders with first- or second-order spools, ``n2`` the second-order
ones (in cylinder order), the supply state is the supply pressure in the representation's
form (``p_s``, or its Casimir), and ``nb`` counts the cylinders with LuGre friction (their bristle
deflections z [m], in cylinder order; docs/friction.md). docs/circuits.md gives the equations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Circuit", "circuit_of"]


@dataclass(frozen=True)
class Circuit:
    """What a circuit has (structure only; every number is a runtime parameter).

    Attributes
    ----------
    spool_orders : tuple of int, one per cylinder
        0: the spool position is the (clipped) input; 1: first-order lag; 2: second order.
    saturated : bool
        Some spool has a finite ``spool_limit`` (the command is clipped).
    leakage, friction, four_edge, end_stops : bool
        Leakage flows, Coulomb/Stribeck friction, the four-edge valve with under/overlap, end stops
        (on by default) are present.
    air, cavitation, constant_bulk_modulus : bool
        The fluid model (entrained air; smooth floor above the vapour pressure; β independent of p).
    pump, relief, accumulator : bool
        A pump into a supply volume (the supply pressure is a state), with a relief valve, with a
        gas accumulator.
    """

    spool_orders: tuple[int, ...] = ()
    saturated: bool = False
    leakage: bool = False
    friction: bool = False
    four_edge: bool = False
    end_stops: bool = False
    air: bool = False
    cavitation: bool = False
    constant_bulk_modulus: bool = True
    pump: bool = False
    relief: bool = False
    accumulator: bool = False
    #: Cylinders with LuGre friction (``friction_model = "lugre"``): a bristle state each, in order.
    lugre: tuple[int, ...] = ()
    # Derived at construction (the reference engine's RHS reads them on every evaluation):
    #: Cylinders whose spool position is a state (order 1 or 2), in order.
    spool_cylinders: tuple[int, ...] = field(init=False, compare=False, repr=False)
    #: Cylinders with a second-order spool (its velocity is a state too), in order.
    second_order_cylinders: tuple[int, ...] = field(init=False, compare=False, repr=False)
    #: Spool states, supply states, bristle states, and all states after ``h2``.
    n_spool: int = field(init=False, compare=False, repr=False)
    n_supply: int = field(init=False, compare=False, repr=False)
    n_bristle: int = field(init=False, compare=False, repr=False)
    n_extra: int = field(init=False, compare=False, repr=False)
    _key: str = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        # The frozen dataclass's own initialisation: its derived counts and key.
        init = object.__setattr__
        init(self, "spool_cylinders", tuple(i for i, o in enumerate(self.spool_orders) if o > 0))
        init(self, "second_order_cylinders", tuple(i for i, o in enumerate(self.spool_orders) if o == 2))
        init(self, "n_spool", len(self.spool_cylinders) + len(self.second_order_cylinders))
        init(self, "n_supply", 1 if self.pump else 0)
        init(self, "n_bristle", len(self.lugre))
        init(self, "n_extra", self.n_spool + self.n_supply + self.n_bristle)
        init(self, "_key", self._make_key())

    @property
    def m(self) -> int:
        return len(self.spool_orders)

    @property
    def ideal(self) -> bool:
        """The paper's circuit: no extra state and no optional term (end stops aside, which act only past
        the stroke ends)."""
        return self == Circuit(spool_orders=self.spool_orders, constant_bulk_modulus=self.constant_bulk_modulus,
                               end_stops=self.end_stops) and not any(self.spool_orders)

    def key(self) -> str:
        """What the generated code bakes in (part of the kernel's topology key)."""
        return self._key

    def _make_key(self) -> str:
        flags = ("saturated", "leakage", "friction", "four_edge", "end_stops", "air", "cavitation", "pump", "relief",
                 "accumulator")
        on = [f for f in flags if getattr(self, f)]
        key = "spool=" + "".join(map(str, self.spool_orders)) + ";" + ",".join(on)
        return key + (";lugre=" + ",".join(map(str, self.lugre)) if self.lugre else "")

    @property
    def bristle_offset(self) -> int:
        """Index of the first bristle state among the extra states (after the spools and the supply)."""
        return self.n_spool + self.n_supply

    #: What must be equal for two designs to share generated code (states and equations).
    LAYOUT = ("spool_orders", "air", "cavitation", "constant_bulk_modulus", "pump", "relief", "accumulator", "lugre")
    #: Terms that code may carry with zero coefficients (exact), so a batch compiles in their union.
    OPTIONAL = ("saturated", "leakage", "friction", "four_edge", "end_stops")

    def same_layout(self, other: "Circuit") -> bool:
        """The same states and fluid equations (optional terms aside)."""
        return all(getattr(self, f) == getattr(other, f) for f in self.LAYOUT)

    def union(self, other: "Circuit") -> "Circuit":
        """This structure with the optional terms of ``other`` switched on as well."""
        import dataclasses

        return dataclasses.replace(self, **{f: getattr(self, f) or getattr(other, f) for f in self.OPTIONAL})

    def state_names(self, cylinder_names) -> list[str]:
        """Names of the extra states, e.g. ``["spool[cyl1]", "spool_rate[cyl1]", "p_supply"]``."""
        names = [f"spool[{cylinder_names[i]}]" for i in self.spool_cylinders]
        names += [f"spool_rate[{cylinder_names[i]}]" for i in self.second_order_cylinders]
        return names + (["supply"] if self.pump else []) + [f"bristle[{cylinder_names[i]}]" for i in self.lugre]


def circuit_of(robot, forced: Circuit | None = None) -> Circuit:
    """The circuit structure of ``robot``'s numbers (union with ``forced`` optional terms)."""
    p, fl = robot.params, robot.fluid
    m = robot.m
    orders = tuple(int(c.spool_order) for c in robot.cylinders)
    c = Circuit(
        spool_orders=orders,
        saturated=bool(m and np.any(np.isfinite(p.spool_limit))),
        leakage=bool(m and (np.any(p.internal_leakage > 0) or np.any(p.external_leakage > 0))),
        friction=bool(m and (np.any(p.coulomb_friction > 0) or np.any(p.static_friction > 0))),
        four_edge=bool(m and np.any(p.underlap != 0)),
        end_stops=bool(m and (np.any(p.end_stop_stiffness > 0) or np.any(p.end_stop_damping > 0))),
        air=bool(fl.air), cavitation=bool(fl.cavitation), constant_bulk_modulus=bool(fl.constant_bulk_modulus),
        pump=bool(fl.pump), relief=bool(fl.pump and fl.relief_pressure is not None),
        accumulator=bool(fl.pump and fl.accumulator_volume > 0),
        lugre=tuple(i for i, cyl in enumerate(robot.cylinders) if cyl.friction_model == "lugre"),
    )
    return c if forced is None else c.union(forced)

