"""LuGre dynamic friction on the piston: a bristle state per cylinder that sticks (docs/friction.md).

The regularised Stribeck law of :func:`hydropin.physics.hydraulics.friction_force` is zero at zero speed,
so a load F below breakaway creeps at ``v_f·atanh(F/F_s)``. The LuGre model (Canudas de Wit, Olsson,
Åström, Lischinsky 1995) adds the mean bristle deflection z [m] of the seal contact:

``ż = ẋ − σ0 |ẋ| z / g(ẋ)``,  ``g(ẋ) = F_c + (F_s − F_c) exp(−(ẋ/v_s)²)``,
``F = σ0 z + σ1 ż`` (+ ``σ2 ẋ``, the cylinder's ``viscous_friction``, kept in the representation's force).

At rest (ẋ = 0) ż = 0 for any z: a load below breakaway deflects the bristles by F/σ0 and holds exactly.
In steady sliding z = g(ẋ) sign(ẋ)/σ0 and F = g(ẋ) sign(ẋ): the Stribeck curve without its tanh.
The bristles store ``σ0 z²/2`` and the friction dissipates ``F ẋ − σ0 z ż``.

Each function is written once against ``xp`` (numbers in the reference engine, casadi symbols in the
compiled one) and works elementwise on arrays of any shape; ``params`` has the cylinder fields of
:class:`hydropin.model.parts.CylinderParams`.
"""

from __future__ import annotations

import numpy as np

from hydropin.physics.xp import NUMPY

__all__ = ["PRESLIDING_DISPLACEMENT", "bristle_energy", "bristle_parameters", "lugre_force", "lugre_rate",
           "stribeck_curve"]

#: Bristle deflection at breakaway that the default stiffness gives, [m]: ``σ0 = max(F_s, F_c)/10 µm``
#: (pre-sliding displacements of hydraulic seals are a few to some tens of µm).
PRESLIDING_DISPLACEMENT = 1e-5
#: Floor of g(ẋ) [N]: keeps ż finite where a cylinder has no friction (its z stays 0 there).
_G_FLOOR = 1e-9


def stribeck_curve(xp, params, xdot):
    """g(ẋ) = F_c + (F_s − F_c) exp(−(ẋ/v_s)²) [N], the steady sliding friction's magnitude."""
    fc, fs = params.coulomb_friction, params.static_friction
    ratio = xdot / params.stribeck_velocity
    return fc + (fs - fc) * xp.exp(-ratio * ratio)


def bristle_parameters(xp, params):
    """(σ0 [N/m], σ1 [N·s/m]) of each cylinder: the given ``bristle_stiffness`` / ``bristle_damping``, or
    where they are 0 the defaults ``σ0 = max(F_s, F_c)/PRESLIDING_DISPLACEMENT`` and ``σ1 = F_c/v_s``.

    σ1 = F_c/v_s keeps the friction passive (dissipation ``F ẋ − σ0 z ż >= 0``) for every |ẋ| up to 4 v_s,
    the range where the bristle dynamics matter, and bounds the damping transient σ1 ż at breakaway by
    about F_c at the Stribeck velocity.
    """
    s0, s1 = params.bristle_stiffness, params.bristle_damping
    fb = xp.maximum(params.static_friction, params.coulomb_friction)
    return (xp.where(s0 > 0, s0, fb / PRESLIDING_DISPLACEMENT),
            xp.where(s1 > 0, s1, params.coulomb_friction / params.stribeck_velocity))


def lugre_rate(xp, params, xdot, z):
    """ż = ẋ − σ0 |ẋ| z / g(ẋ) [m/s] of the bristle deflections ``z`` [m] at piston velocities ``xdot``."""
    s0, _ = bristle_parameters(xp, params)
    g = xp.maximum(stribeck_curve(xp, params, xdot), _G_FLOOR)
    return xdot - s0 * xp.abs(xdot) * z / g


def lugre_force(xp, params, xdot, z):
    """The LuGre friction force σ0 z + σ1 ż [N] opposing the motion (the viscous σ2 ẋ is not included), and ż."""
    s0, s1 = bristle_parameters(xp, params)
    rate = lugre_rate(xp, params, xdot, z)
    return s0 * z + s1 * rate, rate


def bristle_energy(params, z: np.ndarray) -> np.ndarray:
    """Energy stored in the bristles, σ0 z²/2 [J], elementwise (``z`` (..., m) [m]); numpy."""
    s0, _ = bristle_parameters(NUMPY, params)
    return 0.5 * s0 * np.asarray(z, dtype=float) ** 2
