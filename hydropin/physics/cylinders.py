"""The hydraulic right-hand side, written once for both engines.

:func:`cylinder_geometry` (lengths and G = ∂l/∂q from pin-point positions and Jacobians),
:func:`hydraulic_terms` (volumes, pressures, valve flows, force and the representation's
rates) and :func:`joint_torque` are called with numbers by the reference engine and with casadi
symbols by the compiled engine's code generator: the equations exist once (physics.md §1–§4).
What differs between the engines is only the rigid-body part they are handed: Pinocchio's
kinematics and ``pin.aba`` with numbers, a symbolic Featherstone ABA for generated code.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from hydropin.physics import hydraulics, lugre

__all__ = ["HydraulicTerms", "ROOT_FLOOR", "valve_root_width",
           "cylinder_geometry", "cylinder_force", "hydraulic_terms", "joint_torque",
           "split_state", "extra_state", "element_state", "spool_terms", "stroke_ratio", "friction_terms",
           "bristle_states"]


#: Smallest linear zone of the valve's square root [Pa] (``valve_regularization`` below it, 0 included, uses
#: it). The exact orifice ``√Δp`` is not Lipschitz at Δp = 0, which a valve held open against an end stop
#: or a contact reaches and then sits at (the chamber is driven to the supply or tank pressure): every
#: integrator's step collapses there (hundreds of thousands of steps per second, an infinite Jacobian for
#: ROS23). One pascal against supplies of MPa moves the flow only where |Δp| < 1 Pa, by at most
#: ``k·s·0.25 √Pa`` (a ten-thousandth of the flow at 7 MPa at most), and makes the rest state smooth.
ROOT_FLOOR = 1.0


def valve_root_width(xp, regularization):
    """The linear-zone width the valve laws use [Pa]: ``max(valve_regularization, ROOT_FLOOR)``."""
    if isinstance(regularization, (int, float)):
        return max(float(regularization), ROOT_FLOOR)
    return xp.maximum(regularization, ROOT_FLOOR)


def split_state(x, nq: int, nv: int, m: int):
    """``(q, v, h1, h2)`` views of a state vector ``[q (nq), v (nv), h1 (m), h2 (m), ...]``."""
    return x[:nq], x[nq:nq + nv], x[nq + nv:nq + nv + m], x[nq + nv + m:nq + nv + 2 * m]


def extra_state(x, nq: int, nv: int, m: int, n_extra: int):
    """The circuit's states after ``h2`` (spool positions, spool velocities, supply), :mod:`hydropin.model.circuit`."""
    start = nq + nv + 2 * m
    return x[start:start + n_extra]


def element_state(x, nq: int, nv: int, m: int, n_extra: int):
    """The elements' states (controller integrators, held commands; :mod:`hydropin.physics.plant.elements`) after the
    circuit's."""
    return x[nq + nv + 2 * m + n_extra:]


def cylinder_geometry(xp, points, params, m: int, nv: int):
    """Pin-to-pin lengths and their Jacobian for ``m`` cylinders (physics.md §1).

    Parameters
    ----------
    xp : array namespace
    points : object
        ``points.point(joint, point) -> (r (3,), J (3, nv) or None)``: world position of a point
        fixed in a joint frame (joint 0 = the world) and its linear Jacobian. A symbolic points
        object returns ``J = None`` and provides ``derivative(l) -> ∂l/∂q`` instead (automatic
        differentiation of the very lengths computed here, which makes leaner generated code
        than the chain rule below) and ``difference(joint_a, point_a, joint_b, point_b)``, the vector
        between two points in any frame (the lengths use it).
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
        jb, jr = int(params.base_joint[i]), int(params.rod_joint[i])
        rb, Jb = points.point(jb, params.base_point[i])
        rr, Jr = points.point(jr, params.rod_point[i])
        # a symbolic points object gives the pin-to-pin vector in the two links' nearest common frame:
        # the length then holds only the joints between them, and so do its generated derivatives
        d = points.difference(jb, params.base_point[i], jr, params.rod_point[i]) if Jb is None else rr - rb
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
    """Hydraulic quantities at one state, each ``(m,)`` unless noted (SI units)."""

    x: Any            # piston displacement from mid-stroke [m]
    vol_cap: Any      # chamber volumes [m³]
    vol_head: Any
    p_cap: Any        # chamber pressures [Pa]
    p_head: Any
    flow_cap: Any     # valve flow into the cap chamber [m³/s]
    flow_head: Any    # valve flow out of the head chamber [m³/s]
    force: Any        # cylinder force on the rod, pushed out positive, friction and stops included [N]
    dh1: Any          # rates of the representation's states (None when not asked for)
    dh2: Any
    spool: Any = None          # spool positions [m]
    p_supply: Any = None       # supply pressure (scalar) [Pa]
    flow_supply: Any = None    # flow each valve draws from supply [m³/s]
    leak_internal: Any = None  # cap -> head leakage [m³/s]
    leak_cap: Any = None       # cap -> tank, head -> tank leakage [m³/s]
    leak_head: Any = None
    friction: Any = None       # Coulomb/Stribeck or LuGre friction force (opposing ẋ; viscous not included) [N]
    end_stop: Any = None       # end-stop force on the rod, pushed out positive [N]
    relief: Any = None         # relief valve flow (scalar) [m³/s]
    dz: Any = None             # rates of the circuit's extra states (n_extra,)


def spool_terms(xp, circuit, params, u, z):
    """Spool positions s (m,) [m] and the rates of the spool states (docs/circuits.md).

    Order 0: ``s = sat(u)``; order 1: ``ṡ = (sat(u) − s)/τ``; order 2:
    ``s̈ = ω² (sat(u) − s) − 2ζω ṡ``, ω = 2π f. ``sat`` clips to ±``spool_limit`` when one is finite.
    """
    cmd = hydraulics.clip_spool(xp, u, params.spool_limit) if circuit.saturated else u
    if not circuit.n_spool:
        return cmd, []
    n1 = len(circuit.spool_cylinders)
    items = [cmd[i] for i in range(circuit.m)]
    pos_rates, vel_rates = [], []
    k2 = 0
    for j, i in enumerate(circuit.spool_cylinders):
        s_i = z[j]
        if circuit.spool_orders[i] == 1:
            pos_rates.append((cmd[i] - s_i) / params.spool_time_constant[i])
        else:
            w = 2.0 * xp.pi * params.spool_frequency[i]
            v_i = z[n1 + k2]
            k2 += 1
            pos_rates.append(v_i)
            vel_rates.append(w * w * (cmd[i] - s_i) - 2.0 * params.spool_damping[i] * w * v_i)
        items[i] = s_i
    return xp.stack(items), pos_rates + vel_rates


def bristle_states(xp, circuit, z, m: int):
    """The bristle deflections of all ``m`` cylinders (m,) [m] from the extra states ``z`` (:func:`extra_state`):
    the LuGre cylinders' states in their places, 0 for the others (docs/friction.md)."""
    start = circuit.bristle_offset
    return xp.scatter(xp.stack([z[start + j] for j in range(circuit.n_bristle)]), circuit.lugre, m)


def friction_terms(xp, circuit, params, xdot, bristle=None):
    """Coulomb/Stribeck friction of every cylinder [N] (opposing ẋ; the viscous term is the representation's),
    LuGre (σ0 z + σ1 ż) on the cylinders of ``circuit.lugre``, and those cylinders' bristle rates.

    Parameters
    ----------
    xdot : (m,) or (N, m) [m/s]
    bristle : like ``xdot`` [m], optional
        Bristle deflections of all cylinders (:func:`bristle_states`; 0 where the model is Stribeck);
        required when ``circuit.lugre`` is not empty.

    Returns
    -------
    friction : like ``xdot`` [N]
    rates : list
        ż [m/s] of each LuGre cylinder, in the order of ``circuit.lugre`` (1-D ``xdot`` only; else []).
    """
    if not circuit.lugre:
        return hydraulics.friction_force(xp, params, xdot), []
    if bristle is None:
        raise ValueError("friction_terms: the circuit has LuGre cylinders; pass their bristle states")
    dynamic, rate = lugre.lugre_force(xp, params, xdot, bristle)
    if len(circuit.lugre) == len(circuit.spool_orders):   # all LuGre: no Stribeck term to blend
        friction = dynamic
    else:   # a 0/1 constant per cylinder selects the model (exact: the other term is multiplied by 0)
        mask = xp.const([1.0 if i in circuit.lugre else 0.0 for i in range(len(circuit.spool_orders))])
        friction = mask * dynamic + (1.0 - mask) * hydraulics.friction_force(xp, params, xdot)
    rates = [rate[i] for i in circuit.lugre] if len(getattr(xdot, "shape", (0,))) <= 1 or xp.symbolic else []
    return friction, rates


def cylinder_force(xp, rep, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2, bristle=None):
    """Force on the rod [N], pushed out positive: the representation's (pressures and viscous
    friction) minus Coulomb/Stribeck or LuGre friction plus the end stops (docs/circuits.md §3–4,
    docs/friction.md).

    ``bristle``: the bristle deflections of all cylinders [m] (:func:`bristle_states`), needed when the
    circuit has LuGre cylinders.

    Returns
    -------
    force, friction, end_stop : (m,) [N]
        ``friction`` and ``end_stop`` are None when the circuit has none.
    """
    force, friction, end_stop, _ = _cylinder_force(xp, rep, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2,
                                                   bristle)
    return force, friction, end_stop


def _cylinder_force(xp, rep, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2, bristle):
    """:func:`cylinder_force` and the LuGre cylinders' bristle rates (list)."""
    p = rep.params
    force = rep.force(xp, x, xdot, vol_cap, vol_head, p_cap, p_head, h1, h2)
    friction = None
    rates: list = []
    if rep.circuit.friction or rep.circuit.lugre:
        friction, rates = friction_terms(xp, rep.circuit, p, xdot, bristle)
        force = force - friction
    end_stop = None
    if rep.circuit.end_stops:   # zero inside the stroke: exact ideal results there
        end_stop = hydraulics.end_stop_force(xp, p, x, xdot)
        force = force + end_stop
    return force, friction, end_stop, rates


def stroke_ratio(xp, params, x):
    """Piston position relative to where the run must stop, (m,): ``>= 1`` means past the end cap
    (no end stop) or a chamber crushed to zero volume (through a too-soft end stop)."""
    out, inward = hydraulics.stroke_limits(xp, params)
    return xp.maximum(x / out, -x / inward)


def hydraulic_terms(xp, rep, l, xdot, h1, h2, u, z=None, *, rates: bool = True) -> HydraulicTerms:
    """Volumes, pressures, flows, force and state rates of all cylinders (physics.md §2–§4, docs/circuits.md).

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
        Valve commands (spool position demands).
    z : (n_extra,), optional
        The circuit's extra states (:func:`extra_state`); needed when ``rep.circuit.n_extra > 0``.
    rates : bool
        Also compute (ḣ1, ḣ2) and the extra states' rates ``dz``.
    """
    p, fl, c = rep.params, rep.fluid, rep.circuit
    x = l - p.mid_length
    vol_cap, vol_head = hydraulics.volumes(xp, p, x)
    p_cap, p_head = rep.pressures(xp, vol_cap, vol_head, h1, h2)
    s, spool_rates = spool_terms(xp, c, p, u, z)
    zs = z[c.n_spool] if c.pump else None
    p_s = rep.supply_pressure(xp, zs) if c.pump else fl.supply_pressure
    # a plunger (A− = 0) has no head chamber: no flow through its head port or leakage paths (× 1.0 otherwise)
    head = hydraulics.head_port(xp, p)
    width = valve_root_width(xp, fl.valve_regularization)
    if c.four_edge:
        flow_cap, flow_head, flow_supply = hydraulics.four_edge_flows(
            xp, s, p_cap, p_head, p.flow_coefficient, p.underlap, p_s, fl.tank_pressure, width, head=head)
    else:
        flow_cap, flow_head = hydraulics.valve_flows(xp, s, p_cap, p_head, p.flow_coefficient, p_s,
                                                     fl.tank_pressure, width)
        flow_head = head * flow_head
        flow_supply = hydraulics.critical_supply_flow(xp, s, flow_cap, flow_head)   # also without a pump: supply energy
    net_cap, net_head = flow_cap, flow_head
    leaks = (None, None, None)
    if c.leakage:   # they enter the mass balances (and Ċ) exactly like the valve flows
        leaks = hydraulics.leakage_flows(xp, p, p_cap, p_head, fl.tank_pressure)
        leaks = (head * leaks[0], leaks[1], head * leaks[2])
        net_cap = flow_cap - leaks[0] - leaks[1]
        net_head = flow_head - leaks[0] + leaks[2]
    bristle = bristle_states(xp, c, z, c.m) if c.lugre else None
    force, friction, end_stop, bristle_rates = _cylinder_force(xp, rep, x, xdot, vol_cap, vol_head, p_cap, p_head,
                                                               h1, h2, bristle)
    dh1 = dh2 = dz = relief = None
    if c.relief:
        relief = hydraulics.relief_flow(xp, fl, p_s)
    if rates:
        dh1, dh2 = rep.rates(xp, xdot, vol_cap, vol_head, p_cap, p_head, net_cap, net_head, h1, h2)
        parts = list(spool_rates)
        if c.pump:
            net = fl.pump_flow - xp.total(flow_supply) - (relief if c.relief else 0.0)
            parts.append(rep.supply_rate(xp, p_s, net, zs))
        parts += bristle_rates
        dz = xp.stack(parts) if parts else None
    return HydraulicTerms(x, vol_cap, vol_head, p_cap, p_head, flow_cap, flow_head, force, dh1, dh2, s, p_s,
                          flow_supply, leaks[0], leaks[1], leaks[2], friction, end_stop, relief, dz)


def joint_torque(xp, G, force, damping, v):
    """τ = Gᵀ f − D v: cylinder forces mapped to the joints, minus joint damping (nv,) [N·m or N]."""
    return xp.matvec(xp.transpose(G), force) - damping * v
