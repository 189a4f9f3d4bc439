"""The energy and the power terms of a run: H = T + U_g + stored fluid energy, and dH/dt's parts
(physics.md §3, §5; docs/circuits.md §7).

:func:`mechanical_energy` and :func:`joint_power` are one sample's; :func:`fluid_columns` works on
numpy arrays of per-sample columns, so every engine's derived arrays share it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hydropin.physics import hydraulics, lugre
from hydropin.physics.representations.casimir import CasimirRepresentation
from hydropin.physics.xp import NUMPY

__all__ = ["bristle_deflections", "fluid_columns", "joint_power", "mechanical_energy"]


def mechanical_energy(model, data, q, v) -> float:
    """T + U_g [J] of the rigid bodies at (q, v) (nq,), (nv,): Pinocchio's kinetic and potential energies
    (``data`` is written)."""
    return pin.computeKineticEnergy(model, data, q, v) + pin.computePotentialEnergy(model, data, q)


def joint_power(v, tau) -> float:
    """vᵀ τ [W]: the power of a joint torque ``tau`` (nv,) [N·m or N] at the velocities ``v`` (nv,)."""
    return v @ tau


def bristle_deflections(robot, states: np.ndarray) -> np.ndarray:
    """The LuGre bristle deflections z of every cylinder over N samples, (N, m) [m] (0 for Stribeck cylinders;
    docs/friction.md), from state vectors ``states`` (N, nx)."""
    states = np.atleast_2d(np.asarray(states, dtype=float))
    c = robot.circuit
    out = np.zeros((states.shape[0], robot.m))
    start = robot.nq + robot.nv + 2 * robot.m + c.bristle_offset
    out[:, list(c.lugre)] = states[:, start:start + c.n_bristle]
    return out


def fluid_columns(robot, v, columns: dict[str, np.ndarray], kinetic_potential=None) -> dict[str, np.ndarray]:
    """Casimirs, stored fluid energy and power terms over N samples (physics.md §3, §5; docs/circuits.md §7).

    Parameters
    ----------
    robot : Robot
    v : (N, nv) array [rad/s or m/s]
    columns : dict
        ``xdot``, ``vol_cap``, ``vol_head``, ``p_cap``, ``p_head``, ``flow_cap``, ``flow_head`` (N, m)
        (SI), ``bristle`` (N, m) [m] when the circuit has LuGre cylinders (:func:`bristle_deflections`), and
        the circuit's columns of :data:`~hydropin.io.trajectory_file.CIRCUIT_ARRAYS` (absent
        ones count as zero, the supply pressure as the nominal one).
    kinetic_potential : (N,) array [J], optional
        T + U_g at the samples (:func:`mechanical_energy`): then ``energy`` H too.

    Returns
    -------
    dict with ``casimir_cap``, ``casimir_head`` (N, m) [Pa], ``fluid_energy`` (N,) [J], ``energy`` (N,)
    [J] when ``kinetic_potential`` is given, and the power arrays of
    :data:`~hydropin.io.trajectory_file.POWER_TERMS` except ``power_external`` and ``power_loads`` (N,) [W].
    """
    fl, circuit = robot.fluid, robot.circuit
    xdot, vol_cap, vol_head = columns["xdot"], columns["vol_cap"], columns["vol_head"]
    p_cap, p_head, flow_cap, flow_head = columns["p_cap"], columns["p_head"], columns["flow_cap"], columns["flow_head"]
    n = xdot.shape[0]

    def col(name, shape=xdot.shape):
        got = columns.get(name)
        return np.zeros(shape) if got is None else got

    # The Casimirs are the casimir form's own states (reference volume at mid-stroke).
    casimir_cap, casimir_head = CasimirRepresentation.casimirs_of(robot, vol_cap, vol_head, p_cap, p_head)
    phi_cap, phi_head = hydraulics.fluid_enthalpy_factor(p_cap, fl), hydraulics.fluid_enthalpy_factor(p_head, fl)
    if fl.air or fl.cavitation:   # e = φ − p: the quadrature runs once
        e_cap, e_head = phi_cap - p_cap, phi_head - p_head
    else:                         # the liquid's closed form (exact, no quadrature)
        e_cap, e_head = hydraulics.fluid_energy_density(p_cap, fl), hydraulics.fluid_energy_density(p_head, fl)
    fluid_energy = np.sum(vol_cap * e_cap + vol_head * e_head, axis=1)
    hydraulic = np.sum(phi_cap * flow_cap - phi_head * flow_head, axis=1)
    q_int = col("leak_internal")
    out = {
        "casimir_cap": casimir_cap,
        "casimir_head": casimir_head,
        "power_damping": -np.einsum("ij,ij->i", v, robot.joint_damping * v),
        "power_friction": -np.sum(robot.params.viscous_friction * xdot ** 2 + col("friction_force") * xdot, axis=1),
        "power_leakage": -np.sum(phi_cap * (q_int + col("leak_cap")) - phi_head * (q_int - col("leak_head")), axis=1),
        "power_end_stop": np.sum(col("end_stop_force") * xdot, axis=1),
        "power_pump": np.zeros(n),
        "power_relief": np.zeros(n),
    }
    if circuit.pump:   # the supply line stores oil (and gas); the pump, the relief and the valves move enthalpy
        p_s = col("p_supply", (n,))
        phi_s = hydraulics.fluid_enthalpy_factor(p_s, fl)
        e_s = phi_s - p_s if (fl.air or fl.cavitation) else hydraulics.fluid_energy_density(p_s, fl)
        oil = fl.supply_volume + hydraulics.accumulator_oil(NUMPY, fl, p_s)[0]
        fluid_energy = fluid_energy + oil * e_s + hydraulics.accumulator_gas_energy(p_s, fl)
        hydraulic = hydraulic - phi_s * np.sum(col("flow_supply"), axis=1)
        out["power_pump"] = phi_s * fl.pump_flow
        out["power_relief"] = -phi_s * col("relief_flow", (n,))
    out.update(fluid_energy=fluid_energy, power_hydraulic=hydraulic)
    stored = 0.0
    if circuit.lugre:   # the bristles store σ0 z²/2: friction dissipates F ẋ − σ0 z ż (docs/friction.md)
        z = columns["bristle"]
        s0 = lugre.bristle_parameters(NUMPY, robot.params)[0]
        stored = np.sum(lugre.bristle_energy(robot.params, z), axis=1)
        out["power_friction"] = out["power_friction"] + np.sum(
            s0 * z * lugre.lugre_rate(NUMPY, robot.params, xdot, z), axis=1)
    if kinetic_potential is not None:
        out["energy"] = kinetic_potential + fluid_energy + stored
    return out
