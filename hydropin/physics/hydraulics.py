"""Chamber volumes, valve flows, rod force, bulk modulus (physics.md §2, §3, §5).

Each equation is written once against an array namespace ``xp`` (:mod:`hydropin.physics.xp`): numpy
in the reference engine, casadi SX when the compiled engine generates C from the very same
function. Per-cylinder arrays have shape ``(m,)``; ``params`` is anything with the fields of
:class:`hydropin.model.robot.CylinderParams` (numbers or symbols). The stored-energy functions at the
end are post-processing only (numpy).
"""

from __future__ import annotations

import numpy as np

from hydropin.errors import OptionError
from hydropin.physics.xp import NUMPY

#: Floor of the regularisation width inside the root's linear branch: keeps ``z/√δ`` finite when
#: δ = 0 (that branch is then never selected, but both branches of ``where`` are evaluated).
_TINY = 1e-300


def volumes(xp, params, x):
    """Chamber volumes V+ (cap) and V− (head).

    Parameters
    ----------
    xp : array namespace
    params : CylinderParams (or symbolic fields of the same names)
    x : (m,) array [m]
        Piston displacement from mid-stroke.

    Returns
    -------
    vol_cap, vol_head : (m,) arrays [m³]
    """
    half = 0.5 * params.stroke
    return (params.cap_dead_volume + params.cap_area * (half + x),
            params.head_dead_volume + params.head_area * (half - x))


def rod_force(params, p_cap, p_head):
    """The pressure force on the rod, A+ p+ − A− p− [N], pushed out positive (physics.md §2).

    Parameters
    ----------
    params : CylinderParams (or symbolic fields of the same names)
        ``cap_area`` A+ and ``head_area`` A− [m²].
    p_cap, p_head : (m,) or (N, m) arrays [Pa]
        Chamber pressures (numbers or symbols).

    Returns
    -------
    (m,) or (N, m) array [N]
        What pressure sensors measure; friction and end stops are not included.
    """
    return params.cap_area * p_cap - params.head_area * p_head


def reference_volumes(xp, params):
    """Chamber volumes at mid-stroke, V±(x = 0) [m³], the default Casimir reference."""
    return volumes(xp, params, 0.0 * params.stroke)


def signed_sqrt(xp, z, regularization=0.0):
    """Sign-preserving root ``sign(z)·√|z|``; linear for ``|z| < regularization`` [Pa].

    The regularised branch ``z/√δ`` meets the root at ``|z| = δ`` (C⁰, with a Lipschitz RHS);
    ``regularization = 0`` is the exact Bernoulli orifice (the condition is then never true).
    """
    root = xp.sign(z) * xp.sqrt(xp.abs(z))
    if isinstance(regularization, (int, float)) and regularization == 0.0:
        return root   # a number (not a symbol) and the exact orifice: nothing to select
    # + _TINY rather than max(): equal for any real width (δ + 1e-300 == δ), and no libm fmax call per
    # evaluation in generated code (this runs in the inner loop).
    return xp.where(xp.abs(z) < regularization, z / xp.sqrt(regularization + _TINY), root)


def valve_flows(xp, u, p_cap, p_head, flow_coefficient, supply_pressure, tank_pressure,
                regularization=0.0):
    """Critical-centre 4-way valve flows (physics.md §2).

    Parameters
    ----------
    xp : array namespace
    u : (m,) array [m]
        Spool displacement; ``u > 0`` connects the cap chamber to supply and the head to tank.
    p_cap, p_head : (m,) arrays [Pa]
    flow_coefficient : (m,) array [m²/(s·√Pa)]
    supply_pressure, tank_pressure : float [Pa]
    regularization : float [Pa]
        Width of the linear zone of the root; 0 for the exact orifice.

    Returns
    -------
    flow_cap : (m,) array [m³/s]
        Flow into the cap chamber.
    flow_head : (m,) array [m³/s]
        Flow out of the head chamber.
    """
    mean = 0.5 * (supply_pressure + tank_pressure)
    delta = 0.5 * (supply_pressure - tank_pressure)
    s = xp.sign(u)
    ku = flow_coefficient * u
    return (ku * signed_sqrt(xp, delta + s * (mean - p_cap), regularization),
            ku * signed_sqrt(xp, delta - s * (mean - p_head), regularization))


def bulk_modulus(xp, p, b0, b1):
    """Pressure-dependent bulk modulus β(p) = b0 + b1·p [Pa]."""
    return b0 + b1 * p


def psi(xp, p, b0, b1, constant: bool):
    """ψ(p) = ∫₀ᵖ b0/β(s) ds [Pa]; ψ(p) = p for constant bulk modulus (physics.md §3).

    ``constant`` (β independent of p) is a property of the topology, not a runtime number.
    """
    if constant:
        return p
    return (b0 / b1) * xp.log1p(b1 * p / b0)


def psi_inverse(xp, c, b0, b1, constant: bool):
    """Inverse of :func:`psi`: pressure [Pa] from ψ [Pa]."""
    if constant:
        return c
    return (b0 / b1) * xp.expm1(b1 * c / b0)


def oil_energy_density(p: np.ndarray, b: float, b1: float = 0.0) -> np.ndarray:
    """Stored energy per unit volume e(p) [J/m³] of a barotropic oil with β = b + b1·p.

    Constant b (physics.md §5): e(p) = b(e^{p/b} − 1) − p. In general e = ρ u(ρ) with
    dρ/ρ = dp/β, i.e. ρ/ρ0 = e^{ψ(p)/b}, and u = ∫ p/ρ² dρ, which integrates in closed form:
    e = e^{Ψ/b} (1/b1) [b/(b1−1) (e^{(b1−1)Ψ/b} − 1) + b (e^{−Ψ/b} − 1)],  Ψ = ψ(p).
    (Loses about eps/b1 relative accuracy for tiny non-zero b1.)
    """
    p = np.asarray(p, dtype=float)
    if b1 == 0.0:
        return b * np.expm1(p / b) - p
    big_psi = psi(NUMPY, p, b, b1, constant=False)
    first = big_psi if b1 == 1.0 else b / (b1 - 1.0) * np.expm1((b1 - 1.0) * big_psi / b)
    return np.exp(big_psi / b) * (first + b * np.expm1(-big_psi / b)) / b1


def enthalpy_factor(p: np.ndarray, b: float, b1: float = 0.0) -> np.ndarray:
    """e(p) + p [Pa]: the factor multiplying flow in the exact hydraulic power (§5).

    For constant b this is b(e^{p/b} − 1); it is the enthalpy per unit volume of the oil.
    """
    p = np.asarray(p, dtype=float)
    if b1 == 0.0:
        return b * np.expm1(p / b)
    return oil_energy_density(p, b, b1) + p


# --------------------------------------------------------------------------- the real circuit
# (docs/circuits.md; issue "Real hydraulic circuits"). Each effect is one function against ``xp``,
# called by :func:`hydropin.physics.cylinders.hydraulic_terms` in both engines.

def clip_spool(xp, u, limit):
    """sat(u) = clip(u, −limit, limit) [m] (``limit`` (m,) [m])."""
    return xp.minimum(xp.maximum(u, -limit), limit)


def four_edge_flows(xp, s, p_cap, p_head, flow_coefficient, underlap, supply_pressure, tank_pressure,
                    regularization=0.0, head=1.0):
    """Four-edge spool valve with underlap u0 (negative: overlap; 0: critical centre).

    ``Q+ = k [max(u0 + s, 0)·ssqrt(ps − p+) − max(u0 − s, 0)·ssqrt(p+ − pt)]``,
    ``Q− = k [max(u0 + s, 0)·ssqrt(p− − pt) − max(u0 − s, 0)·ssqrt(ps − p−)]``.

    ``head`` (m,) multiplies the two head edges: 0 for a plunger (:func:`head_port`), else 1.

    Returns
    -------
    flow_cap, flow_head : (m,) [m³/s]
        Into the cap chamber, out of the head chamber.
    flow_supply : (m,) [m³/s]
        Drawn from the supply line (both edges that touch it).
    """
    k = flow_coefficient
    open_p = k * xp.maximum(underlap + s, 0.0)
    open_m = k * xp.maximum(underlap - s, 0.0)
    from_supply_cap = open_p * signed_sqrt(xp, supply_pressure - p_cap, regularization)
    from_supply_head = head * open_m * signed_sqrt(xp, supply_pressure - p_head, regularization)
    flow_cap = from_supply_cap - open_m * signed_sqrt(xp, p_cap - tank_pressure, regularization)
    flow_head = head * open_p * signed_sqrt(xp, p_head - tank_pressure, regularization) - from_supply_head
    return flow_cap, flow_head, from_supply_cap + from_supply_head


def head_port(xp, params):
    """1 where the cylinder has a head chamber (A− > 0), 0 for a plunger (A− = 0), (m,).

    A plunger's head side is no chamber: its valve port and leakage paths carry no flow (multiplying by
    this factor), so its head "pressure" state stays where it started and, with A− = 0, exerts no force.
    Equal areas (a double-rod cylinder, A− = A+) need nothing special: every equation holds as written.
    """
    return xp.where(params.head_area > 0, 1.0, 0.0)


def critical_supply_flow(xp, s, flow_cap, flow_head):
    """Flow drawn from supply by a critical-centre valve [m³/s]: the cap edge for s > 0, the head edge
    for s < 0 (``flow_head`` leaves the head chamber, so the head's supply flow is −Q−)."""
    return xp.where(s > 0, flow_cap, -flow_head)


def leakage_flows(xp, params, p_cap, p_head, tank_pressure):
    """Laminar leakage [m³/s]: ``Q_int = c_i (p+ − p−)`` cap → head, ``Q_ext± = c_e (p± − pt)`` to tank."""
    ci, ce = params.internal_leakage, params.external_leakage
    return ci * (p_cap - p_head), ce * (p_cap - tank_pressure), ce * (p_head - tank_pressure)


def friction_force(xp, params, xdot):
    """Coulomb + Stribeck friction on the piston [N] (the viscous term is the representation's):
    ``(F_c + (F_s − F_c) exp(−(ẋ/v_s)²)) tanh(ẋ/v_f)``, opposing the motion."""
    fc, fs = params.coulomb_friction, params.static_friction
    ratio = xdot / params.stribeck_velocity
    return (fc + (fs - fc) * xp.exp(-ratio * ratio)) * xp.tanh(xdot / params.friction_velocity)


def end_stop_force(xp, params, x, xdot):
    """Force of the mechanical end stops on the piston [N] (positive pushes the rod out).

    Past an end (penetration δ = |x| − L/2 > 0) a spring k·δ plus a damper c·ẋ_in whose strength
    ramps in over ``end_stop_transition`` (no force step at contact); the stop only pushes, never
    pulls. Zero inside the stroke, so the ideal model's results are unchanged there. Written with
    one sign and three min/max (cheaper in generated code than the two ends written out separately).
    """
    side = xp.sign(x)                                        # +1 past +L/2, −1 past −L/2
    pen = xp.maximum(xp.abs(x) - 0.5 * params.stroke, 0.0)
    inward = side * xdot                                      # > 0: moving further into the stop
    push = params.end_stop_stiffness * pen + params.end_stop_damping * inward * xp.minimum(
        pen / params.end_stop_transition, 1.0)
    return -side * xp.maximum(push, 0.0)


def stroke_limits(xp, params):
    """How far the piston may go before the run fails [m], (m,) each way: ±L/2 without an end stop,
    else the point where a chamber's volume reaches zero (the stop was too soft for the load)."""
    half = 0.5 * params.stroke
    has_stop = params.end_stop_stiffness > 0
    # a plunger (A− = 0) has no head chamber to crush: its limit that way is beyond any reach (1e-300: no 0/0)
    out = half + xp.where(has_stop, params.head_dead_volume / xp.maximum(params.head_area, _TINY), 0.0)
    inward = half + xp.where(has_stop, params.cap_dead_volume / params.cap_area, 0.0)
    return out, inward


def relief_flow(xp, fluid, p_supply):
    """Relief valve flow to tank [m³/s]: ``g_r · max(p_s − p_relief, 0)``."""
    return fluid.relief_gradient * xp.maximum(p_supply - fluid.relief_pressure, 0.0)


def accumulator_oil(xp, fluid, p):
    """Oil volume in the gas accumulator and its pressure derivative, at gauge pressure ``p``.

    Polytropic gas ``p_abs V_gas^n = const`` precharged to ``p0`` (gauge) at the full volume
    ``V_a``: below the precharge the accumulator holds no oil.

    Returns
    -------
    volume : [m³]
    compliance : dV/dp [m³/Pa]
    """
    pa, va, n = fluid.atmospheric_pressure, fluid.accumulator_volume, fluid.accumulator_index
    gas = va * xp.exp(xp.log((fluid.accumulator_precharge + pa) / xp.maximum(p + pa, 1.0)) / n)
    charged = p > fluid.accumulator_precharge
    return xp.where(charged, va - gas, 0.0), xp.where(charged, gas / (n * (p + pa)), 0.0)


# -- fluid models: ψ(p) = b0 ln(ρ(p)/ρ(0)) and β(p) = ρ dp/dρ for liquid, entrained air, cavitation.
# The Casimir C = ψ(p) + b0 ln(V/Vr) is b0 times the log of the chamber's oil mass for any of them.

def _liquid_r(xp, p, b0, b1, constant):
    """ln(ρ/ρ0) of the pure liquid, β = b0 + b1 p."""
    return p / b0 if constant else xp.log1p(b1 * p / b0) / b1


def _air_terms(xp, p, fluid, constant):
    """e^{−r(p)} of the air–liquid mixture (volume per mass relative to p = 0) and dr/dp = 1/β."""
    b0, b1, a, n, pa = (fluid.bulk_modulus, fluid.bulk_modulus_slope, fluid.air_fraction, fluid.polytropic_index,
                        fluid.atmospheric_pressure)
    liquid = (1.0 - a) * xp.exp(-_liquid_r(xp, p, b0, b1, constant))
    gas = a * xp.exp(-xp.log1p(p / pa) / n)
    beta_l = b0 if constant else b0 + b1 * p
    volume = liquid + gas
    return volume, (liquid / beta_l + gas / (n * (pa + p))) / volume


def _base_r(xp, p, fluid):
    if fluid.air:
        return -xp.log(_air_terms(xp, p, fluid, fluid.constant_bulk_modulus)[0])
    return _liquid_r(xp, p, fluid.bulk_modulus, fluid.bulk_modulus_slope, fluid.constant_bulk_modulus)


def _base_beta(xp, p, fluid):
    if fluid.air:
        return 1.0 / _air_terms(xp, p, fluid, fluid.constant_bulk_modulus)[1]
    return bulk_modulus(xp, p, fluid.bulk_modulus, fluid.bulk_modulus_slope)


def _softplus(xp, y):
    return xp.maximum(y, 0.0) + xp.log1p(xp.exp(-xp.abs(y)))


def _unfloored(xp, p, fluid):
    """Cavitation: the base fluid's pressure p̃ behind p = p_v + w·softplus((p̃ − p_v)/w), and g'(p̃)."""
    w, pv = fluid.cavitation_width, fluid.vapour_pressure
    # p ≤ p_v happens only through integration error, but then β = 0 would freeze the chamber for
    # good (oil flowing in, pressure not changing). Flooring z at 1e-9 keeps β ≥ 1e-9 β̃ there, so a
    # chamber at the floor refills (within about 20 floor time constants w V/(β̃ Q)).
    z = xp.maximum((p - pv) / w, 1e-9)
    return pv + w * (z + xp.log(-xp.expm1(-z))), -xp.expm1(-z)


def fluid_bulk_modulus(xp, p, fluid):
    """Effective bulk modulus β(p) [Pa] of the fluid model (liquid, + air, + cavitation)."""
    if fluid.cavitation:
        base, slope = _unfloored(xp, p, fluid)
        if fluid.air:   # the mixture formula needs p̃ above absolute zero
            base = xp.maximum(base, 1e-9 * fluid.atmospheric_pressure - fluid.atmospheric_pressure)
        return _base_beta(xp, base, fluid) * slope
    if fluid.air:
        return _base_beta(xp, p, fluid)
    return fluid.bulk_modulus if fluid.constant_bulk_modulus else \
        bulk_modulus(xp, p, fluid.bulk_modulus, fluid.bulk_modulus_slope)


def fluid_psi(xp, p, fluid):
    """ψ(p) = b0 ln(ρ(p)/ρ(0)) [Pa] of the fluid model (= :func:`psi` for the plain liquid)."""
    if fluid.cavitation:
        p = _unfloored(xp, p, fluid)[0]
        if fluid.air:   # as in fluid_bulk_modulus: the mixture formula needs p̃ above absolute zero
            p = xp.maximum(p, 1e-9 * fluid.atmospheric_pressure - fluid.atmospheric_pressure)
    if fluid.air:
        return fluid.bulk_modulus * _base_r(xp, p, fluid)
    return psi(xp, p, fluid.bulk_modulus, fluid.bulk_modulus_slope, fluid.constant_bulk_modulus)


def fluid_psi_inverse(xp, c, fluid):
    """Pressure [Pa] from ψ [Pa]; closed form for the liquid with or without cavitation (entrained
    air has none: the representations that need it refuse air)."""
    if fluid.air:   # reached only by a representation that declares "air" in fluid_models and needs ψ⁻¹
        raise OptionError("the pressure from ψ has no closed form with entrained air (`air_fraction` > 0): a "
                          "representation that needs ψ⁻¹ must not list \"air\" in its fluid_models; use "
                          "representation='pressure'.")
    p = psi_inverse(xp, c, fluid.bulk_modulus, fluid.bulk_modulus_slope, fluid.constant_bulk_modulus)
    if fluid.cavitation:
        w, pv = fluid.cavitation_width, fluid.vapour_pressure
        p = pv + w * _softplus(xp, (p - pv) / w)
    return p


# -- stored energy of every fluid model (post-processing only, numpy; docs/circuits.md §7).
# With v(p) = ρ(0)/ρ(p) = e^{−ψ(p)/b0} the volume per mass, the enthalpy per unit volume is
# φ(p) = (1/v(p)) ∫₀ᵖ v(s) ds and the stored energy per unit volume e(p) = φ(p) − p.

#: Gauss–Legendre rule of the cavitation quadrature: ``_GL_PANELS`` panels of ``_GL_NODES`` nodes.
_GL_NODES, _GL_PANELS = 10, 16
#: Depth of the log-variable below the vapour-pressure end that the quadrature skips: the skipped
#: part of ∫ v ds is below e^{−40} ≈ 4e-18 of the cavitation width w times v.
_GL_DEPTH = 40.0


def _liquid_volume_integral(p, fluid):
    """∫₀ᵖ v_l(s) ds [Pa] of the pure liquid, v_l = e^{−ψ_l/b0}: closed form."""
    b0, b1 = fluid.bulk_modulus, fluid.bulk_modulus_slope
    if fluid.constant_bulk_modulus:
        return -b0 * np.expm1(-p / b0)
    # v_l = (1 + b1 p/b0)^{−1/b1}; ∫ = b0/(b1 − 1) [(1 + b1 p/b0)^{1 − 1/b1} − 1], b0 ln(1 + p/b0) for b1 = 1
    lg = np.log1p(b1 * p / b0)
    if b1 == 1.0:
        return b0 * lg
    return b0 / (b1 - 1.0) * np.expm1((1.0 - 1.0 / b1) * lg)


def _air_volume_integral(p, fluid):
    """∫₀ᵖ (p_a/(p_a + s))^{1/n} ds [Pa]: p_a ln(1 + p/p_a) for n = 1, else
    p_a n/(n − 1) [(1 + p/p_a)^{(n−1)/n} − 1]."""
    n, pa = fluid.polytropic_index, fluid.atmospheric_pressure
    lg = np.log1p(p / pa)
    if n == 1.0:
        return pa * lg
    return pa * n / (n - 1.0) * np.expm1((n - 1.0) / n * lg)


def _enthalpy_quadrature(p, fluid):
    """φ(p) = ∫₀ᵖ e^{(ψ(p) − ψ(s))/b0} ds by fixed Gauss–Legendre panels, vectorised (cavitation).

    Near the vapour pressure the integrand has structure of width w (``cavitation_width``) and a
    weak log singularity at p_v, so the integral runs in u = ln((s − p_v)/w), where it is smooth and
    ``_GL_PANELS`` uniform panels per sample give ~1e-14 relative accuracy; the part within
    w·e^{u(0) − 40} of p_v is left out (below 1e-17 relative).
    """
    pv, w, b0 = fluid.vapour_pressure, fluid.cavitation_width, fluid.bulk_modulus
    if not pv < 0.0:
        raise ValueError(f"the stored energy with cavitation needs `vapour_pressure` below 0 Pa gauge (the "
                         f"energy's reference pressure), got {pv:g} Pa")
    x, wts = np.polynomial.legendre.leggauss(_GL_NODES)
    u0 = np.log((0.0 - pv) / w)
    up = np.log(np.maximum(p - pv, 1e-300) / w)
    up = np.maximum(up, u0 - _GL_DEPTH)
    flat = up.reshape(-1, 1, 1)
    h = (flat - u0) / _GL_PANELS                                   # signed panel width in u
    k = np.arange(_GL_PANELS).reshape(1, -1, 1)
    u = u0 + h * (k + 0.5 * (x.reshape(1, 1, -1) + 1.0))           # (n, panels, nodes)
    s = pv + w * np.exp(u)
    psi_p = fluid_psi(NUMPY, p.reshape(-1), fluid).reshape(-1, 1, 1)
    f = np.exp((psi_p - fluid_psi(NUMPY, s, fluid)) / b0) * (s - pv)   # ds = (s − p_v) du
    return (0.5 * h[:, 0, 0] * np.einsum("npk,k->n", f, wts)).reshape(p.shape)


def fluid_enthalpy_factor(p, fluid) -> np.ndarray:
    """φ(p) = ρ(p) ∫₀ᵖ ds/ρ(s) [Pa], the enthalpy per unit volume of the fluid model at gauge ``p``.

    It multiplies every volume flow in the exact power balance (docs/circuits.md §7). Closed forms
    for the liquid (= :func:`enthalpy_factor`) and entrained air; Gauss–Legendre quadrature with
    cavitation.
    """
    p = np.asarray(p, dtype=float)
    if fluid.cavitation:
        return _enthalpy_quadrature(p, fluid)
    if not fluid.air:
        return enthalpy_factor(p, fluid.bulk_modulus, fluid.bulk_modulus_slope)
    a = fluid.air_fraction
    integral = (1.0 - a) * _liquid_volume_integral(p, fluid) + a * _air_volume_integral(p, fluid)
    return integral * np.exp(fluid_psi(NUMPY, p, fluid) / fluid.bulk_modulus)


def fluid_energy_density(p, fluid) -> np.ndarray:
    """Stored energy per unit volume e(p) = φ(p) − p [J/m³] of the fluid model at gauge ``p``
    (= :func:`oil_energy_density` for the plain liquid)."""
    p = np.asarray(p, dtype=float)
    if not (fluid.air or fluid.cavitation):
        return oil_energy_density(p, fluid.bulk_modulus, fluid.bulk_modulus_slope)
    return fluid_enthalpy_factor(p, fluid) - p


def accumulator_gas_energy(p, fluid) -> np.ndarray:
    """Energy stored in the accumulator's gas [J], gauge terms: ∫ p dV_acc from the precharge to ``p``.

    With P = p + p_a, P0 = p0 + p_a (absolute) and V_acc = V_a (1 − (P0/P)^{1/n}):
    ∫_{p0}^{p} (s + p_a) dV_acc = V_a P0/(n − 1) [(P/P0)^{(n−1)/n} − 1] (V_a P0 ln(P/P0) for n = 1),
    minus p_a V_acc(p). Zero at or below the precharge (no oil in the accumulator).
    """
    p = np.asarray(p, dtype=float)
    pa, va, n, p0 = (fluid.atmospheric_pressure, fluid.accumulator_volume, fluid.accumulator_index,
                     fluid.accumulator_precharge)
    big_p0 = p0 + pa
    lg = np.log(np.maximum(p + pa, big_p0) / big_p0)
    absolute = va * big_p0 * (lg if n == 1.0 else np.expm1((n - 1.0) / n * lg) / (n - 1.0))
    oil = accumulator_oil(NUMPY, fluid, p)[0]
    return np.where(p > p0, absolute - pa * oil, 0.0)
