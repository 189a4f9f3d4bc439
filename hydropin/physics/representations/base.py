"""The representation contract: how the hydraulic half of a state vector maps to pressures.

Every state vector is ``[q (nq), v (nv), h1 (m), h2 (m)]``; a representation fixes what (h1, h2)
mean and how they evolve. A subclass sets ``name`` and implements, for the *same* physics
(physics.md §2–§4), with the array namespace ``xp`` first (numpy numbers in the reference engine,
casadi symbols when the compiled engine generates C from the very same methods):

1. ``from_pressures(xp, vol_cap, vol_head, p_cap, p_head) -> (h1, h2)`` and its exact inverse
   ``pressures(xp, vol_cap, vol_head, h1, h2) -> (p_cap, p_head)``;
2. ``rates(xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2) -> (ḣ1, ḣ2)``,
   written in the representation's own equations (not by the chain rule through pressures);
3. optionally ``force(xp, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2)``: the cylinder
   force f [N] (default ``A+ p+ − A− p− − c_f ẋ``).

Parameters are read from ``self.params`` (cylinder fields, see :class:`hydropin.model.robot.CylinderParams`)
and ``self.fluid`` (``bulk_modulus``, ``bulk_modulus_slope``, ``supply_pressure``, …): numbers or
symbols, the code must not care. Structure that the generated code may bake in (options such as
the Casimir reference, whether β is constant) is fixed in ``__init__`` and listed by :meth:`key`.
Rules: use only ``xp`` functions and arithmetic on the arrays (no ``np.`` calls, no ``if`` on
values, no in-place writes); return fresh arrays.

All per-cylinder arrays have shape ``(m,)``; units: pressures and Casimirs in Pa, volumes in m³,
flows in m³/s (``flow_cap`` into the cap chamber, ``flow_head`` out of the head chamber).
"""

from __future__ import annotations

import functools
import hashlib
import inspect

import numpy as np

from hydropin.errors import OptionError
from hydropin.physics import hydraulics, lugre
from hydropin.physics.kinematics import cylinder_lengths
from hydropin.physics.xp import NUMPY


class Representation:
    """Base class; see the module docstring for the subclass contract.

    Parameters
    ----------
    robot : Robot
        Gives the topology (and, by default, the parameters).
    params : CylinderParams or symbolic equivalent, optional
        Cylinder parameters (default ``robot.params``).
    fluid : Fluid or symbolic equivalent, optional
        Fluid parameters (default ``robot.fluid``).
    """

    name: str = ""
    #: Names of constructor keyword options (part of :meth:`key`).
    option_names: tuple[str, ...] = ()
    #: Fluid models the representation's equations are exact for ("liquid", "air", "cavitation"); a
    #: robot with another one is refused with a clear error instead of a silently wrong result.
    fluid_models: tuple[str, ...] = ("liquid",)
    #: Whether the supply state (pump supply) may have a gas accumulator in this form.
    supports_accumulator: bool = True

    def __init__(self, robot, params=None, *, fluid=None, **options):
        unknown = sorted(set(options) - set(self.option_names))
        if unknown:
            raise OptionError(f"representation {self.name!r} has no option(s) {unknown}; "
                              f"its options are {list(self.option_names)}.")
        self.params = robot.params if params is None else params
        self.fluid = robot.fluid if fluid is None else fluid
        #: β independent of p: structure, so known even when the numbers are symbols.
        self.constant_bulk_modulus = bool(robot.fluid.constant_bulk_modulus)
        #: The circuit's structure (extra states, optional terms), docs/circuits.md.
        self.circuit = robot.circuit
        fl = robot.fluid
        for model, on in (("air", fl.air), ("cavitation", fl.cavitation)):
            if on and model not in self.fluid_models:
                hint = ("entrained air has no closed-form ψ⁻¹" if model == "air" else "the closed form needs the plain "
                        "liquid")
                off = ("; or switch the cavitation floor off (on by default): robot.with_fluid(vapour_pressure=None), "
                       "`vapour_pressure = \"off\"` in the file" if model == "cavitation" else "")
                raise OptionError(f"robot '{robot.name}': representation {self.name!r} is not exact with {model} "
                                  f"({hint}); use representation='pressure'"
                                  + (" or 'casimir'" if model == "cavitation" else "") + off + ".")
        if self.circuit.accumulator and not self.supports_accumulator:
            raise OptionError(f"robot '{robot.name}': representation {self.name!r} has no closed-form supply "
                              "pressure with a gas accumulator (its oil volume depends on the pressure); use "
                              "representation='pressure'.")
        self.options = dict(options)
        self._robot = robot

    def with_params(self, params, fluid) -> "Representation":
        """The same representation (same options) reading other parameters, e.g. symbols."""
        return type(self)(self._robot, params, fluid=fluid, **self.options)

    def for_robot(self, robot) -> "Representation":
        """The same representation (same options) for another design of the topology."""
        return type(self)(robot, **self.options)

    def key(self) -> str:
        """What generated code bakes in: class, its source, options and whether β is constant."""
        got = self.__dict__.get("_key")   # read several times per run; an instance's options are fixed
        if got is None:
            got = self.__dict__["_key"] = self._make_key()
        return got

    def _make_key(self) -> str:
        cls = type(self)
        parts = [f"{cls.__module__}.{cls.__qualname__}", repr(sorted(self.options.items())),
                 f"constant_b={self.constant_bulk_modulus}", self.circuit.key()]
        for klass in cls.__mro__:
            if klass is Representation or klass is object:
                break
            parts.append(_source_digest(klass))
        return "|".join(parts)

    # -- conversions at a configuration q (numbers)
    def _volumes_at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, r = np.asarray(q, dtype=float), self._robot
        if q.tobytes() == r.q_nominal.tobytes():   # a start at rest: the placements every variant shares
            l = cylinder_lengths(r, None, q, params=self.params, placements=r.nominal_placements())
        else:
            l = cylinder_lengths(r, None, q, params=self.params)   # None: this thread's scratch data
        return hydraulics.volumes(NUMPY, self.params, l - self.params.mid_length)

    def state_from_pressures(self, robot, q, p_cap, p_head) -> tuple[np.ndarray, np.ndarray]:
        """(h1, h2), each (m,) [Pa], from q (nq,) and chamber pressures p_cap, p_head (m,) [Pa]."""
        vc, vh = self._volumes_at(q)
        return self.from_pressures(NUMPY, vc, vh, np.asarray(p_cap, float), np.asarray(p_head, float))

    def pressures_from_state(self, robot, q, h1, h2) -> tuple[np.ndarray, np.ndarray]:
        """(p_cap, p_head), each (m,) [Pa], from q (nq,) and the hydraulic state (h1, h2) (m,) [Pa]."""
        vc, vh = self._volumes_at(q)
        return self.pressures(NUMPY, vc, vh, np.asarray(h1, float), np.asarray(h2, float))

    # -- to implement
    def from_pressures(self, xp, vol_cap, vol_head, p_cap, p_head):
        raise NotImplementedError(f"representation {self.name!r} must implement from_pressures")

    def pressures(self, xp, vol_cap, vol_head, h1, h2):
        raise NotImplementedError(f"representation {self.name!r} must implement pressures")

    def force(self, xp, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2):
        p = self.params
        return hydraulics.rod_force(p, p_cap, p_head) - p.viscous_friction * xdot

    def rates(self, xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2):
        raise NotImplementedError(f"representation {self.name!r} must implement rates")

    # -- the supply line's state (pump supply only); default: the pressure p_s itself [Pa]
    def supply_from_pressure(self, xp, p_supply):
        """The supply state from the supply pressure [Pa]."""
        return 1.0 * p_supply

    def supply_pressure(self, xp, h):
        """The supply pressure [Pa] from the supply state."""
        return h

    def supply_rate(self, xp, p_supply, net_flow, h):
        """Rate of the supply state: oil mass balance of the supply line (and accumulator).

        ``ṗ_s = Q / ((V_s + V_acc)/β(p_s) + dV_acc/dp)``, Q the pump flow minus relief and valve
        flows [m³/s], V_acc the accumulator's oil volume.
        """
        fl = self.fluid
        beta = hydraulics.fluid_bulk_modulus(xp, p_supply, fl)
        if not self.circuit.accumulator:
            return beta * net_flow / fl.supply_volume
        oil, compliance = hydraulics.accumulator_oil(xp, fl, p_supply)
        return net_flow / ((fl.supply_volume + oil) / beta + compliance)

    # -- tolerance scale of (h1, h2): Pa for every form, so tolerances match per component (§7)
    def scale(self) -> np.ndarray:
        """Tolerance scale of ``(h1, h2)`` and the circuit's extra states: Pa for pressures and Casimirs,
        the spool limit (else 1 mm) for spool positions, that per τ or ω for spool velocities, the
        deflection at breakaway max(F_s, F_c)/σ0 for LuGre bristles."""
        ps = float(self.fluid.supply_pressure)
        m = np.shape(self.params.stroke)[0]
        c = self.circuit
        p = self.params
        lim = np.where(np.isfinite(p.spool_limit), p.spool_limit, 1e-3)
        pos = [lim[i] for i in c.spool_cylinders]
        vel = [lim[i] * 2 * np.pi * p.spool_frequency[i] for i in c.second_order_cylinders]
        bristle = []
        if c.lugre:
            s0 = lugre.bristle_parameters(NUMPY, p)[0]
            reach = np.maximum(p.static_friction, p.coulomb_friction) / np.where(s0 > 0, s0, 1.0)
            bristle = [reach[i] if reach[i] > 0 else lugre.PRESLIDING_DISPLACEMENT for i in c.lugre]
        return np.concatenate([np.full(2 * m, ps), pos, vel, [ps] * c.n_supply, bristle])


@functools.lru_cache(maxsize=None)
def _source_digest(klass) -> str:
    """Digest of a class's source (user classes change between runs; the kernel cache must see it).

    Cached per class object: reading the source costs milliseconds, and a class edited and run
    again is a new class object.
    """
    try:
        text = inspect.getsource(klass)
    except (OSError, TypeError):  # defined interactively: no source, so never reuse a cached kernel
        text = f"{klass.__qualname__}@{id(klass)}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]
