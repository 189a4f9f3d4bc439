"""Step 3 of the data flow: chamber volumes, valve flows, bulk modulus (physics.md §2, §3, §5).

Pure numpy on stacked per-cylinder arrays of shape ``(m,)``; shared by the reference engine,
the representations and the derived trajectory quantities.
"""

from __future__ import annotations

import numpy as np


def volumes(params, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Chamber volumes V+ (cap) and V− (head).

    Parameters
    ----------
    params : CylinderParams
        Stacked cylinder data of the robot.
    x : (m,) array [m]
        Piston displacement from mid-stroke.

    Returns
    -------
    v_cap, v_head : (m,) arrays [m³]
    """
    half = 0.5 * params.stroke
    return (params.cap_dead_volume + params.cap_area * (half + x),
            params.head_dead_volume + params.head_area * (half - x))


def reference_volumes(params) -> tuple[np.ndarray, np.ndarray]:
    """Chamber volumes at mid-stroke, V±(x = 0) [m³], the default Casimir reference."""
    return volumes(params, np.zeros_like(params.stroke))


def signed_sqrt(z: np.ndarray, regularization: float = 0.0) -> np.ndarray:
    """Sign-preserving root ``sign(z)·√|z|``; linear for ``|z| < regularization`` [Pa].

    The regularised branch ``z/√δ`` meets the root at ``|z| = δ`` (C⁰, with a Lipschitz RHS);
    ``regularization = 0`` is the exact Bernoulli orifice.
    """
    z = np.asarray(z, dtype=float)
    root = np.sign(z) * np.sqrt(np.abs(z))
    if regularization > 0.0:
        root = np.where(np.abs(z) < regularization, z / np.sqrt(regularization), root)
    return root


def valve_flows(u: np.ndarray, p_cap: np.ndarray, p_head: np.ndarray, flow_coefficient: np.ndarray,
                supply_pressure: float, tank_pressure: float,
                regularization: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Critical-centre 4-way valve flows (physics.md §2).

    Parameters
    ----------
    u : (m,) array [m]
        Spool displacement; ``u > 0`` connects the cap chamber to supply and the head to tank.
    p_cap, p_head : (m,) arrays [Pa]
    flow_coefficient : (m,) array [m²/(s·√Pa)]
    supply_pressure, tank_pressure : float [Pa]
    regularization : float [Pa]
        Width of the linear zone of the root; 0 for the exact orifice.

    Returns
    -------
    q_cap : (m,) array [m³/s]
        Flow into the cap chamber.
    q_head : (m,) array [m³/s]
        Flow out of the head chamber.
    """
    mean = 0.5 * (supply_pressure + tank_pressure)
    delta = 0.5 * (supply_pressure - tank_pressure)
    s = np.sign(u)
    ku = flow_coefficient * u
    return (ku * signed_sqrt(delta + s * (mean - p_cap), regularization),
            ku * signed_sqrt(delta - s * (mean - p_head), regularization))


def bulk_modulus(p: np.ndarray, b0: float, b1: float) -> np.ndarray:
    """Pressure-dependent bulk modulus β(p) = b0 + b1·p [Pa]."""
    return b0 + b1 * np.asarray(p, dtype=float)


def psi(p: np.ndarray, b0: float, b1: float) -> np.ndarray:
    """ψ(p) = ∫₀ᵖ b0/β(s) ds [Pa]; ψ(p) = p for constant bulk modulus (physics.md §3)."""
    p = np.asarray(p, dtype=float)
    if b1 == 0.0:
        return p
    return (b0 / b1) * np.log1p(b1 * p / b0)


def psi_inverse(c: np.ndarray, b0: float, b1: float) -> np.ndarray:
    """Inverse of :func:`psi`: pressure [Pa] from ψ [Pa]."""
    c = np.asarray(c, dtype=float)
    if b1 == 0.0:
        return c
    return (b0 / b1) * np.expm1(b1 * c / b0)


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
    big_psi = psi(p, b, b1)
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
