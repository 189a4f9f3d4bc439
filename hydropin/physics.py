"""Step 4 of the data flow: the hydraulic right-hand side, written once for both engines.

:func:`cylinder_geometry` (lengths and G = ∂l/∂q from pin-point positions and Jacobians),
:func:`hydraulic_terms` (volumes, pressures, valve flows, force and the representation's
rates) and :func:`joint_torque` are called with numbers by the reference engine and with casadi
symbols by the compiled engine's code generator: the equations exist once (physics.md §1–§4).
What differs between the engines is only the rigid-body part they are handed: Pinocchio's
kinematics and ``pin.aba`` with numbers, a symbolic Featherstone ABA for generated code.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from hydropin import hydraulics

__all__ = ["HydraulicTerms", "cylinder_geometry", "hydraulic_terms", "joint_torque", "split_state"]


def split_state(x, nq: int, nv: int, m: int):
    """``(q, v, h1, h2)`` views of a state vector ``[q (nq), v (nv), h1 (m), h2 (m)]``."""
    return x[:nq], x[nq:nq + nv], x[nq + nv:nq + nv + m], x[nq + nv + m:nq + nv + 2 * m]


def cylinder_geometry(xp, points, params, m: int, nv: int):
    """Pin-to-pin lengths and their Jacobian for ``m`` cylinders (physics.md §1).

    Parameters
    ----------
    xp : array namespace
    points : object
        ``points.point(joint, point) -> (r (3,), J (3, nv) or None)``: world position of a point
        fixed in a joint frame (joint 0 = the world) and its linear Jacobian. A symbolic points
        object returns ``J = None`` and provides ``derivative(l) -> ∂l/∂q`` instead (automatic
        differentiation of the very lengths computed here; measured 4 % faster in generated code
        than the chain rule below).
    params : CylinderParams or symbolic equivalent
        ``base_joint``, ``rod_joint`` (ints) and ``base_point[i]``, ``rod_point[i]`` (3,) [m].

    Returns
    -------
    l : (m,) [m]
    G : (m, nv) [m/rad or m/m]
        ``G_i = e_iᵀ (J_rod − J_base)``, ``e_i`` the unit vector from base to rod-end point.
    r_base, r_rod : lists of (3,) [m]
        World positions of the pin points.
    """
    lengths, rows, r_base, r_rod = [], [], [], []
    for i in range(m):
        rb, Jb = points.point(int(params.base_joint[i]), params.base_point[i])
        rr, Jr = points.point(int(params.rod_joint[i]), params.rod_point[i])
        d = rr - rb
        li = xp.sqrt(xp.dot(d, d))
        lengths.append(li)
        if Jb is not None:
            rows.append(xp.vecmat(d / li, Jr - Jb))
        r_base.append(rb)
        r_rod.append(rr)
    if not m:
        return xp.zeros(0), xp.zeros(0, nv), r_base, r_rod
    l = xp.stack(lengths)
    return l, (xp.stack_rows(rows) if rows else points.derivative(l)), r_base, r_rod


class HydraulicTerms(NamedTuple):
    """Hydraulic quantities at one state, each ``(m,)`` (SI units)."""

    x: Any            # piston displacement from mid-stroke [m]
    vol_cap: Any      # chamber volumes [m³]
    vol_head: Any
    p_cap: Any        # chamber pressures [Pa]
    p_head: Any
    flow_cap: Any     # valve flow into the cap chamber [m³/s]
    flow_head: Any    # valve flow out of the head chamber [m³/s]
    force: Any        # cylinder force, rod pushed out positive [N]
    dh1: Any          # rates of the representation's states (None when not asked for)
    dh2: Any


def hydraulic_terms(xp, rep, l, xdot, h1, h2, u, *, rates: bool = True) -> HydraulicTerms:
    """Volumes, pressures, flows, force and state rates of all cylinders (physics.md §2–§4).

    Parameters
    ----------
    xp : array namespace
    rep : Representation
        Reads its parameters from ``rep.params`` / ``rep.fluid`` (numbers or symbols).
    l, xdot : (m,) [m], [m/s]
        Pin-to-pin lengths and piston velocities.
    h1, h2 : (m,)
        The hydraulic state in ``rep``.
    u : (m,) [m]
        Spool positions.
    rates : bool
        Also compute (ḣ1, ḣ2).
    """
    p, fl = rep.params, rep.fluid
    x = l - p.mid_length
    vol_cap, vol_head = hydraulics.volumes(xp, p, x)
    p_cap, p_head = rep.pressures(xp, vol_cap, vol_head, h1, h2)
    flow_cap, flow_head = hydraulics.valve_flows(xp, u, p_cap, p_head, p.flow_coefficient, fl.supply_pressure,
                                                 fl.tank_pressure, fl.valve_regularization)
    force = rep.force(xp, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2)
    dh1 = dh2 = None
    if rates:
        dh1, dh2 = rep.rates(xp, xdot, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, h1, h2)
    return HydraulicTerms(x, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, force, dh1, dh2)


def joint_torque(xp, G, force, damping, v):
    """τ = Gᵀ f − D v: cylinder forces mapped to the joints, minus joint damping (nv,) [N·m or N]."""
    return xp.matvec(xp.transpose(G), force) - damping * v
