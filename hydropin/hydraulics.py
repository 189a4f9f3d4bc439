"""Step 3 of the data flow: chamber volumes, valve flows, bulk modulus (physics.md §2, §3, §5).

Each equation is written once against an array namespace ``xp`` (:mod:`hydropin.xp`): numpy
in the reference engine, casadi SX when the compiled engine generates C from the very same
function. Per-cylinder arrays have shape ``(m,)``; ``params`` is anything with the fields of
:class:`hydropin.robot.CylinderParams` (numbers or symbols). The stored-energy functions at the
end are post-processing only (numpy).
"""

from __future__ import annotations

import numpy as np

from hydropin.xp import NUMPY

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
    # evaluation in generated code (measured: 2 fmax calls cost about 4 % of a compiled RK45 run).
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
