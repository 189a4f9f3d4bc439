"""Step 4 of the data flow, the whole right-hand side but the rigid bodies: controller, hydraulics, loads.

:func:`system_terms` assembles, once for both engines, what :mod:`hydropin.physics.cylinders` (cylinders and
hydraulics) and the robot's elements (:mod:`hydropin.physics.plant.elements`: a controller's command, the loads'
joint torques, the element states' rates) contribute; the engines add the rigid-body dynamics
(``pin.aba`` with numbers, a symbolic ABA for generated code). :func:`system_update` is a sampled
controller's jump at its sample instants.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from hydropin.physics import hydraulics
from hydropin.physics.cylinders import HydraulicTerms, cylinder_geometry, hydraulic_terms, joint_torque
from hydropin.physics.plant import elements
from hydropin.physics.plant.base import PlantContext

__all__ = ["SystemTerms", "system_terms", "system_update"]


class SystemTerms(NamedTuple):
    """One pass of the whole right-hand side before the rigid-body dynamics (SI units)."""

    l: Any             # (m,) pin-to-pin lengths [m]
    G: Any             # (m, nv) cylinder Jacobian
    r_base: Any        # lists of (3,) pin positions [m]
    r_rod: Any
    xdot: Any          # (m,) piston velocities [m/s]
    u: Any             # (m,) valve commands applied (the controller's, else the input) [m]
    ht: HydraulicTerms
    tau: Any           # (nv,) joint torque without the external force [N·m or N]
    tau_loads: Any     # (nv,) the loads' part of tau, or None
    d_elements: list   # rates of the element states
    context: PlantContext


def _pressure_force(xp, rep, l, h1, h2):
    """A+ p+ − A− p− [N] from the chamber states: what a force loop measures (pressure sensors)."""
    p = rep.params
    vol_cap, vol_head = hydraulics.volumes(xp, p, l - p.mid_length)
    p_cap, p_head = rep.pressures(xp, vol_cap, vol_head, h1, h2)
    return hydraulics.rod_force(p, p_cap, p_head)


def _context(xp, robot, rep, points, q, v, l, G, xdot, h1, h2, with_force: bool) -> PlantContext:
    p = rep.params
    force = _pressure_force(xp, rep, l, h1, h2) if with_force else None
    return PlantContext(q, v, G, l - p.mid_length, xdot, force, p.spool_limit, points.motion)


def system_terms(xp, robot, rep, points, q, v, h1, h2, z, z_elements, u_in, p_elements, damping, *,
                 rates: bool = True) -> SystemTerms:
    """Cylinder geometry, the controller's command, hydraulics, the joint torque of cylinders, damping
    and loads, and the element states' rates: everything of the RHS but the rigid-body dynamics.

    Parameters
    ----------
    xp : array namespace
    robot : Robot
        Its structure (elements, circuit); numbers come from ``rep.params`` and ``p_elements``.
    rep : Representation
    points : object
        ``point(joint, point) -> (r, J or None)`` as for :func:`cylinder_geometry`, and
        ``motion(joint, point) -> (r (3,), J (3, nv))`` (the linear Jacobian always).
    q, v, h1, h2, z, z_elements : the state's parts (:func:`split_state`, :func:`extra_state`, :func:`element_state`)
    u_in : (nu,)
        Valve commands (m,) [m], or the controller's targets and rates.
    p_elements : (k,) or list
        The elements' numbers (:func:`hydropin.physics.schema.element_block`), or already split per element
        (:func:`hydropin.physics.plant.elements.split_numbers`: the reference engine splits once per design).
    damping : (nv,) [N·m·s/rad]
    """
    m, nv = robot.m, robot.nv
    l, G, r_base, r_rod = cylinder_geometry(xp, points, rep.params, m, nv)
    xdot = xp.matvec(G, v)
    numbers = p_elements if isinstance(p_elements, list) else elements.split_numbers(robot, p_elements)
    ctrl = elements.controller_of(robot)
    states = elements.split_states(robot, z_elements) if ctrl is not None else None
    ctx = _context(xp, robot, rep, points, q, v, l, G, xdot, h1, h2, with_force=ctrl is not None)
    u, d_ctrl = (elements.controller_command(xp, robot, ctx, numbers, states, u_in) if ctrl is not None
                 else (u_in[:m], []))
    ht = hydraulic_terms(xp, rep, l, xdot, h1, h2, u, z, rates=rates)
    tau = joint_torque(xp, G, ht.force, damping, v)
    tau_loads = elements.loads_torque(xp, robot, ctx, numbers)
    if tau_loads is not None:
        tau = tau + tau_loads
    # Only a controller has states (loads have none): a continuous one's rates, a sampled one's zeros (its
    # states jump at the sample instants, system_update).
    d_el: list = []
    if ctrl is not None:
        d_el = list(d_ctrl) if ctrl.rate is None else [0.0 * q[0]] * ctrl.n_state(robot)
    return SystemTerms(l, G, r_base, r_rod, xdot, u, ht, tau, tau_loads, d_el, ctx)


def system_update(xp, robot, rep, points, q, v, h1, h2, z_elements, u_in, p_elements):
    """The element states just after a sample instant of a sampled controller (list of entries)."""
    m, nv = robot.m, robot.nv
    l, G, _, _ = cylinder_geometry(xp, points, rep.params, m, nv)
    xdot = xp.matvec(G, v)
    ctx = _context(xp, robot, rep, points, q, v, l, G, xdot, h1, h2, with_force=True)
    numbers = p_elements if isinstance(p_elements, list) else elements.split_numbers(robot, p_elements)
    return elements.sampled_update(xp, robot, ctx, numbers,
                                   elements.split_states(robot, z_elements), u_in)
