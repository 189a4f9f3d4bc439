"""The design schema: every runtime design number, its unit and sign rule, in one table.

Step of the data flow: *robot -> engines*. A design (one robot variant) is a flat parameter
vector ``P`` laid out by :class:`ParamLayout` from :data:`CYLINDER_FIELDS` and
:data:`FLUID_FIELDS`; both engines read exactly this vector (the reference engine unpacks it into
numbers with :func:`unpack_params`, the compiled engine into symbols with
:func:`symbolic_params`), so one compiled binary per topology serves a whole sweep and the two
engines cannot disagree about what a design is. The trajectory's design table and the messages
about bad parameters are derived from the same table.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from hydropin.errors import DesignError

__all__ = ["Field", "CYLINDER_FIELDS", "FLUID_FIELDS", "ParamLayout", "pack_params", "with_placeholders",
           "unpack_params",
           "symbolic_params", "element_block", "describe_index", "check_params", "digest", "CIRCUIT_CYLINDER_FIELDS",
           "CIRCUIT_FLUID_FIELDS", "CIRCUIT_CYLINDER_NAMES", "CIRCUIT_FLUID_NAMES", "CylinderCircuit", "FluidCircuit",
           "CYLINDER_CHOICES", "CYLINDER_CHOICE_NAMES", "check_choice"]


@dataclass(frozen=True)
class Field:
    """One design number.

    Attributes
    ----------
    name : str
        Attribute name (``CylinderParams``, ``Fluid``, annotations, design tables, design spaces).
    width : int
        Numbers it takes in the parameter vector (3 for points).
    unit : str
        SI unit.
    rule : {"positive", "nonnegative", "finite"}
        Sign rule checked at the door.
    doc : str
    lower, upper : float
        Plausible range (per component for points), checked at the door: outside it a value is a
        typing or unit error (1.5e9 in the wrong field, 1e300) that would make an integrator hang.
    typical : str
        A typical value, named in the message.
    """

    name: str
    width: int
    unit: str
    rule: str
    doc: str
    lower: float
    upper: float
    typical: str
    #: Value when a file or a call leaves the field out (None: required, or "off" for ``optional``).
    default: float | None = None
    #: None is a value ("this effect is off"); it is packed as 0 and the structure flag says "off".
    optional: bool = False
    #: How the model derives the value when a file or a call leaves it out (default None): the derived
    #: number is what the cylinder holds, so the parameter vector never sees None.
    derived: str = ""


#: The cavitation floor every fluid has unless it says "off" [Pa gauge]: about 1.3 kPa absolute at the
#: default atmosphere, where oil releases its gas and boils; without it a chamber's pressure may fall below
#: absolute zero (a liquid in tension), which no real circuit does.
DEFAULT_VAPOUR_PRESSURE = -1e5
#: Per-cylinder circuit effects (docs/circuits.md); defaults give the paper's ideal circuit, except the
#: end stops, which are on (they only act past the stroke ends, where the ideal model fails).
CIRCUIT_CYLINDER_FIELDS = (
    Field("internal_leakage", 1, "m³/(s·Pa)", "nonnegative", "leakage coefficient c_i from cap to head",
          0.0, 1e-6, "1e-13 to 1e-11", default=0.0),
    Field("external_leakage", 1, "m³/(s·Pa)", "nonnegative", "leakage coefficient c_e from each chamber to tank",
          0.0, 1e-6, "1e-14 to 1e-12", default=0.0),
    Field("spool_time_constant", 1, "s", "nonnegative", "first-order spool time constant τ (0: the spool is the input)",
          0.0, 10.0, "0, or 1e-3 to 2e-2", default=0.0),
    Field("spool_frequency", 1, "Hz", "nonnegative", "second-order spool natural frequency (0: not second order)",
          0.0, 1e5, "0, or 20 to 300", default=0.0),
    Field("spool_damping", 1, "-", "nonnegative", "second-order spool damping ratio", 0.0, 100.0, "0.5 to 1",
          default=0.7),
    Field("spool_limit", 1, "m", "positive",
          "command limit of the spool (the command is clipped to ±limit before the spool dynamics: no spool stop; "
          "inf: none)", 1e-8, float("inf"), "1e-4 to 1e-2, or inf", default=float("inf")),
    Field("underlap", 1, "m", "finite", "valve underlap u0 (negative: overlap; 0: critical centre)", -0.1, 0.1,
          "0, or ±1e-6 to 1e-4", default=0.0),
    Field("end_stop_stiffness", 1, "N/m", "nonnegative", "end-stop contact stiffness (0: no stop, leaving the stroke "
          "is an error)", 0.0, 1e13, "1e8 to 1e10", default=1e8),
    Field("end_stop_damping", 1, "N·s/m", "nonnegative", "end-stop contact damping (full past the transition depth)",
          0.0, 1e10, "1e3 to 1e6", default=None,
          derived="critical damping 2·sqrt(k·m) of the stop's spring k with the cylinder's moving mass m at the "
                  "nominal posture"),
    Field("end_stop_transition", 1, "m", "positive", "penetration over which the stop damping ramps in",
          1e-9, 0.1, "1e-6 to 1e-3", default=1e-5),
    Field("coulomb_friction", 1, "N", "nonnegative", "Coulomb (sliding) friction force F_c", 0.0, 1e7,
          "0, or 1 to 5 % of the stall force", default=0.0),
    Field("static_friction", 1, "N", "nonnegative", "static (breakaway) friction force F_s >= F_c", 0.0, 1e7,
          "1 to 1.5 F_c", default=0.0),
    Field("stribeck_velocity", 1, "m/s", "positive", "Stribeck velocity v_s", 1e-7, 10.0, "1e-3 to 0.1",
          default=0.01),
    Field("friction_velocity", 1, "m/s", "positive", "velocity scale v_f of the smooth sign tanh(ẋ/v_f)", 1e-9, 1.0,
          "1e-4 to 1e-2", default=1e-3),
    # LuGre (friction_model = "lugre", docs/friction.md); 0 derives them from the friction fields above
    Field("bristle_stiffness", 1, "N/m", "nonnegative", "LuGre bristle stiffness σ0 (0: max(F_s, F_c) / 10 µm)",
          0.0, 1e13, "0, or 1e5 to 1e8", default=0.0),
    Field("bristle_damping", 1, "N·s/m", "nonnegative", "LuGre bristle damping σ1 (0: F_c / v_s)", 0.0, 1e10,
          "0, or 1e2 to 1e5", default=0.0),
)
#: Per-cylinder choices of a model (text: structure, not runtime numbers; they change the states and the
#: equations): name -> (allowed values, default).
CYLINDER_CHOICES = {"friction_model": (("stribeck", "lugre"), "stribeck")}
CYLINDER_CHOICE_NAMES = tuple(CYLINDER_CHOICES)
#: Robot-level fluid and supply effects (docs/circuits.md); defaults give the paper's ideal circuit.
CIRCUIT_FLUID_FIELDS = (
    Field("air_fraction", 1, "-", "nonnegative", "entrained-air volume fraction at atmospheric pressure", 0.0, 0.5,
          "0, or 0.001 to 0.02", default=0.0),
    Field("polytropic_index", 1, "-", "positive", "polytropic index of entrained air", 0.5, 2.0,
          "1 (isothermal) to 1.4 (adiabatic)", default=1.0),
    Field("atmospheric_pressure", 1, "Pa", "positive", "absolute pressure at gauge 0", 1e4, 2e5, "101325",
          default=101325.0),
    Field("vapour_pressure", 1, "Pa", "finite", "cavitation pressure, gauge (None, \"off\" in files: no cavitation "
          "model)", -1.01325e5, 0.0, "-1e5 (about 1 kPa absolute)", default=DEFAULT_VAPOUR_PRESSURE, optional=True),
    Field("cavitation_width", 1, "Pa", "positive", "pressure width over which the fluid softens above the vapour "
          "pressure", 1.0, 1e6, "1e3 to 2e4", default=1e4),
    Field("pump_flow", 1, "m³/s", "nonnegative", "pump flow into the supply volume (None: ideal constant-pressure "
          "supply)", 0.0, 10.0, "1e-4 to 1e-2", default=None, optional=True),
    Field("supply_volume", 1, "m³", "positive", "oil volume of the supply line (pump supply)", 1e-9, 10.0,
          "1e-4 to 1e-2", default=1e-3),
    Field("relief_pressure", 1, "Pa", "positive", "relief valve cracking pressure (None: no relief valve)", 1e3, 5e8,
          "1.1 to 1.2 times the supply pressure", default=None, optional=True),
    Field("relief_gradient", 1, "m³/(s·Pa)", "positive", "relief flow per pressure above cracking", 1e-15, 1.0,
          "1e-10 to 1e-8", default=1e-9),
    Field("accumulator_volume", 1, "m³", "nonnegative", "gas accumulator volume (0: none)", 0.0, 10.0,
          "0, or 1e-4 to 1e-2", default=0.0),
    Field("accumulator_precharge", 1, "Pa", "nonnegative", "accumulator gas precharge, gauge", 0.0, 5e8,
          "0.6 to 0.9 times the supply pressure", default=0.0),
    Field("accumulator_index", 1, "-", "positive", "polytropic index of the accumulator gas", 1.0, 2.0,
          "1 to 1.4", default=1.4),
)
def check_choice(value, name: str, where: str, error: type = DesignError) -> str:
    """``value`` if it is one of the allowed texts of the choice field ``name`` (:data:`CYLINDER_CHOICES`), else
    ``error`` naming the field, the value and the choices."""
    allowed = CYLINDER_CHOICES[name][0]
    if not isinstance(value, str) or value not in allowed:
        raise error(f"{where}: `{name}` must be one of {list(allowed)}, got {value!r:.80}.")
    return value


def _circuit_mixin(name: str, fields, doc: str, choices=None):
    """A frozen, keyword-only dataclass of circuit fields with the table's defaults: the one place the
    defaults live (annotation specs, cylinders and fluids inherit it; keyword-only, so their own
    required fields keep their positions). ``choices``: text fields, name -> (allowed, default)."""
    cls = dataclasses.make_dataclass(
        name, [(f.name, "float | None" if f.optional or f.derived else "float", dataclasses.field(default=f.default))
               for f in fields] + [(k, "str", dataclasses.field(default=d)) for k, (_, d) in (choices or {}).items()],
        frozen=True, kw_only=True)
    cls.__doc__ = doc
    cls.__module__ = __name__
    return cls


#: Per-cylinder runtime parameters, in the order of the parameter vector.
CYLINDER_FIELDS = (
    Field("base_point", 3, "m", "finite", "base pin point, in the base joint's frame", -1e3, 1e3,
          "within a few metres of the link frame"),
    Field("rod_point", 3, "m", "finite", "rod-end pin point, in the rod joint's frame", -1e3, 1e3,
          "within a few metres of the link frame"),
    Field("cap_area", 1, "m²", "positive", "piston area on the cap side A+", 1e-9, 10.0, "1e-4 to 1e-2"),
    Field("head_area", 1, "m²", "nonnegative", "annulus area on the rod side A− (<= A+; = A+: double rod; 0: plunger)",
          0.0, 10.0, "1e-4 to 1e-2"),
    Field("stroke", 1, "m", "positive", "stroke L", 1e-5, 100.0, "0.05 to 2"),
    Field("cap_dead_volume", 1, "m³", "nonnegative", "dead volume of the cap chamber", 1e-12, 10.0, "1e-6 to 1e-4"),
    Field("head_dead_volume", 1, "m³", "nonnegative", "dead volume of the head chamber", 1e-12, 10.0,
          "1e-6 to 1e-4"),
    Field("flow_coefficient", 1, "m²/(s·√Pa)", "nonnegative", "valve flow coefficient k", 0.0, 0.1, "1e-7 to 1e-4"),
    Field("viscous_friction", 1, "N·s/m", "nonnegative", "viscous friction c_f", 0.0, 1e8, "0 to 1e4"),
    Field("mid_length", 1, "m", "positive", "pin-to-pin length at mid-stroke", 1e-4, 1e3, "0.1 to 3"),
    # -- the real circuit (issue 11); every default reproduces the ideal circuit of the paper
    *CIRCUIT_CYLINDER_FIELDS,
)
#: Robot-level fluid parameters after the cylinder blocks; joint damping (nv) and the external
#: end-effector force (3) follow them.
FLUID_FIELDS = (
    Field("supply_pressure", 1, "Pa", "positive", "supply pressure p_s", 1e3, 5e8, "7e6 to 35e6"),
    Field("tank_pressure", 1, "Pa", "finite", "tank pressure p_t", -1.01325e5, 5e8,
          "0; a gauge pressure, vacuum is -1.01325e5 Pa"),
    Field("bulk_modulus", 1, "Pa", "positive", "bulk modulus b0 (β at p = 0)", 1e6, 1e11, "mineral oil: 1.5e9"),
    Field("bulk_modulus_slope", 1, "(dimensionless dβ/dp)", "finite", "slope b1 of β(p) = b0 + b1 p", 0.0, 100.0,
          "5 to 11"),
    Field("valve_regularization", 1, "Pa", "nonnegative", "width of the valve root's linear zone", 0.0, 5e8,
          "0, or about 1e4"),
    *CIRCUIT_FLUID_FIELDS,
)
#: Their names (the same attributes on Cylinder, CylinderSpec, CylinderParams and Fluid).
CIRCUIT_CYLINDER_NAMES = tuple(f.name for f in CIRCUIT_CYLINDER_FIELDS)
CIRCUIT_FLUID_NAMES = tuple(f.name for f in CIRCUIT_FLUID_FIELDS)
#: The circuit fields of a cylinder and of the fluid, with their defaults (docs/circuits.md).
CylinderCircuit = _circuit_mixin("CylinderCircuit", CIRCUIT_CYLINDER_FIELDS,
                                 "A cylinder's circuit fields (leakage, spool, valve edges, end stops, friction), SI.",
                                 CYLINDER_CHOICES)
FluidCircuit = _circuit_mixin("FluidCircuit", CIRCUIT_FLUID_FIELDS,
                              "The fluid and supply circuit fields (air, cavitation, pump, relief, accumulator), SI.")
#: The joint-space numbers that are not in the per-design vector's cylinder/fluid blocks.
JOINT_FIELDS = (
    Field("joint_damping", 1, "N·m·s/rad", "nonnegative", "viscous joint damping D (one per joint)", 0.0, 1e7,
          "10 to 5000"),
)
CYL_WIDTH = sum(f.width for f in CYLINDER_FIELDS)


@dataclass(frozen=True)
class ParamLayout:
    """Where each design parameter sits in the flat parameter vector ``P``.

    Layout: ``m`` blocks of :data:`CYLINDER_FIELDS` (``CYL_WIDTH`` numbers each), then
    :data:`FLUID_FIELDS`, then joint damping ``(nv,)`` [N·m·s/rad], then the external end-effector
    force ``(3,)`` [N] (world frame; zeros when unused), then the numbers of the robot's loads and
    controller (``n_elements``, :func:`hydropin.physics.plant.base.element_numbers`).
    """

    m: int
    nv: int
    #: Runtime numbers of the robot's loads and controller (:mod:`hydropin.physics.plant.base`), after the force.
    n_elements: int = 0

    @classmethod
    def of(cls, robot) -> "ParamLayout":
        """The layout of ``robot``'s parameter vector (with its elements' block)."""
        from hydropin.physics.plant.elements import n_element_params

        return cls(robot.m, robot.nv, n_element_params(robot))

    @property
    def size(self) -> int:
        return self.m * CYL_WIDTH + len(FLUID_FIELDS) + self.nv + 3 + self.n_elements

    @property
    def element_offset(self) -> int:
        return self.force_offset + 3

    def cylinder_offset(self, i: int, field: str) -> int:
        off = i * CYL_WIDTH
        for f in CYLINDER_FIELDS:
            if f.name == field:
                return off
            off += f.width
        raise KeyError(field)

    def fluid_offset(self, field: str) -> int:
        return self.global_offset + [f.name for f in FLUID_FIELDS].index(field)

    @property
    def global_offset(self) -> int:
        return self.m * CYL_WIDTH

    @property
    def damping_offset(self) -> int:
        return self.global_offset + len(FLUID_FIELDS)

    @property
    def force_offset(self) -> int:
        return self.damping_offset + self.nv


def pack_params(robot, *, external_force=None, **_ignored) -> np.ndarray:
    """Flat runtime parameter vector of one robot design, shape ``(ParamLayout.size,)``.

    "Off" (None) and "no limit" (inf) become finite placeholders (0, ±1e300); the structure
    (:mod:`hydropin.model.circuit`) says the effect is off or unlimited.

    Parameters
    ----------
    robot : Robot
    external_force : (3,) array [N], optional
        Constant world-frame force at the end-effector frame.
    """
    from hydropin.physics.plant.elements import element_numbers

    p, m, nv = robot.params, robot.m, robot.nv
    elements = element_numbers(robot)
    lay = ParamLayout(m, nv, elements.size)
    out = np.empty(lay.size)
    if m:
        # One (m, CYL_WIDTH) block filled column by column (called once per design of a sweep).
        block = out[: m * CYL_WIDTH].reshape(m, CYL_WIDTH)
        k = 0
        for f in CYLINDER_FIELDS:   # the fields are (m,) or (m, w) arrays: a method call, not np.reshape
            block[:, k:k + f.width] = getattr(p, f.name).reshape(m, f.width)
            k += f.width
    fl = robot.fluid
    out[lay.global_offset: lay.damping_offset] = [0.0 if (v := getattr(fl, f.name)) is None else v
                                                  for f in FLUID_FIELDS]
    out[lay.damping_offset: lay.force_offset] = np.broadcast_to(np.asarray(robot.joint_damping, float), (nv,))
    out[lay.force_offset:lay.element_offset] = (0.0 if external_force is None
                                                else np.asarray(external_force, dtype=float).reshape(3))
    out[lay.element_offset:] = elements
    return with_placeholders(out)


def with_placeholders(P: np.ndarray) -> np.ndarray:
    """``P`` (packed rows) with "no limit" (±inf) as the finite placeholders ±1e300, in place; returns ``P``."""
    inf = np.isinf(P)
    if inf.any():
        P[inf] = np.copysign(1e300, P[inf])
    return P


def unpack_params(robot, P: np.ndarray):
    """Numbers of one design from its parameter vector.

    Returns
    -------
    params : CylinderParams
        ``robot.params`` with the runtime fields of ``P`` (attachment joints from ``robot``).
    fluid : Fluid
    damping : (nv,) array [N·m·s/rad]
    external_force : (3,) array [N]
    """
    m, nv = robot.m, robot.nv
    lay = ParamLayout(m, nv)
    P = np.asarray(P, dtype=float)
    block = P[: m * CYL_WIDTH].reshape(m, CYL_WIDTH)
    cols, k = {}, 0
    for f in CYLINDER_FIELDS:
        cols[f.name] = block[:, k:k + f.width].copy() if f.width > 1 else block[:, k].copy()
        k += f.width
    params = dataclasses.replace(robot.params, **cols)
    # An optional field that is off (None) stays None: its packed 0 is a placeholder.
    fluid = dataclasses.replace(robot.fluid, **{f.name: float(P[lay.fluid_offset(f.name)]) for f in FLUID_FIELDS
                                                if not (f.optional and getattr(robot.fluid, f.name) is None)})
    return params, fluid, P[lay.damping_offset:lay.force_offset].copy(), P[lay.force_offset:lay.force_offset + 3].copy()


def element_block(robot, P):
    """The elements' numbers (:mod:`hydropin.physics.plant.base`) of a parameter vector (numbers or symbols)."""
    return P[ParamLayout(robot.m, robot.nv).element_offset:]


def symbolic_params(robot, P):
    """Symbols of one design from a casadi SX parameter vector ``P`` (np, 1).

    Returns the same four items as :func:`unpack_params`, with fields as SX column vectors
    ``(m, 1)`` and the pin points as lists of ``(3, 1)`` SX (one per cylinder); the attachment
    joints (topology) stay numbers.
    """
    import casadi as ca

    m, nv = robot.m, robot.nv
    lay = ParamLayout(m, nv)
    fields = {}
    for f in CYLINDER_FIELDS:
        offs = [lay.cylinder_offset(i, f.name) for i in range(m)]
        if f.width > 1:
            fields[f.name] = [P[o:o + f.width] for o in offs]
        else:
            fields[f.name] = ca.vertcat(*[P[o] for o in offs]) if m else ca.SX(0, 1)
    params = SimpleNamespace(base_joint=robot.params.base_joint, rod_joint=robot.params.rod_joint, **fields)
    fl = robot.fluid
    fluid = SimpleNamespace(constant_bulk_modulus=fl.constant_bulk_modulus, air=fl.air, cavitation=fl.cavitation,
                            pump=fl.pump, **{f.name: P[lay.fluid_offset(f.name)] for f in FLUID_FIELDS})
    for f in FLUID_FIELDS:   # "off" is structure, known without numbers
        if f.optional and getattr(robot.fluid, f.name) is None:
            setattr(fluid, f.name, None)
    return params, fluid, P[lay.damping_offset:lay.force_offset], P[lay.force_offset:lay.force_offset + 3]


def check_params(robot, P: np.ndarray, label: str = "") -> None:
    """Raise DesignError if a parameter vector holds NaN or inf, naming the field and its unit."""
    bad = np.flatnonzero(~np.isfinite(P))
    if bad.size:
        k = int(bad[0])
        raise DesignError(f"robot '{robot.name}'{label}: {describe_index(robot, k)} is {P[k]!r}; design parameters "
                          "must be finite. Fix the design (or the value it was computed from).")


def digest(content, size: int = 16) -> str:
    """The one fingerprint: SHA-256 of ``content`` (a string, or a JSON-ready value hashed as JSON
    with sorted keys), as ``size`` hex digits. Files and sweep databases store these, so the
    recipe never changes."""
    text = content if isinstance(content, str) else json.dumps(content, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:size]


def describe_index(robot, k: int) -> str:
    """Which design number sits at index ``k`` of the parameter vector (for error messages)."""
    lay = ParamLayout(robot.m, robot.nv)
    if k < lay.global_offset:
        i, off = divmod(k, CYL_WIDTH)
        for f in CYLINDER_FIELDS:
            if off < f.width:
                return f"cylinder '{robot.cylinders[i].name}' `{f.name}` [{f.unit}]"
            off -= f.width
    if k < lay.damping_offset:
        f = FLUID_FIELDS[k - lay.global_offset]
        return f"fluid `{f.name}` [{f.unit}]"
    if k < lay.force_offset:
        return f"`joint_damping[{k - lay.damping_offset}]`"
    if k < lay.element_offset:
        return "`external_force` [N]"
    return f"number {k - lay.element_offset} of the robot's loads and controller (robot.elements)"
