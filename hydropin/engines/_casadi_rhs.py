"""The full hydraulic right-hand side as a casadi Function with design parameters as inputs.

Step of the data flow: *engines / compiled*. Mirrors :class:`hydropin.engines.reference.ReferenceRHS`
equation by equation (physics.md §1–§4): cylinder kinematics from symbolic forward kinematics,
``G = ∂l/∂q`` by casadi differentiation, chamber volumes, valve flows, representation-specific
pressures / force / rates, ``τ = Gᵀ f − D v (+ J_eᵀ d)`` and the symbolic ABA.

The Function is ``hp_rhs(x (nx), u (m), p (np)) -> xdot (nx)``. Everything about the rigid bodies
and *which* joints the cylinders attach to is baked in (the topology); everything a design sweep
changes is in ``p`` (see :class:`ParamLayout`), so one compiled binary serves the whole sweep.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from hydropin.engines._casadi_model import SymbolicRobot, model_fingerprint

__all__ = ["ParamLayout", "CYL_FIELDS", "topology_key", "build_rhs_function", "pack_params"]

#: Per-cylinder runtime parameters, in order (3-vectors take three slots).
CYL_FIELDS = (
    ("base_point", 3), ("rod_point", 3), ("cap_area", 1), ("head_area", 1), ("stroke", 1),
    ("cap_dead_volume", 1), ("head_dead_volume", 1), ("flow_coefficient", 1),
    ("viscous_friction", 1), ("mid_length", 1), ("vr_cap", 1), ("vr_head", 1),
)
CYL_WIDTH = sum(w for _, w in CYL_FIELDS)
#: Robot-level runtime parameters after the cylinder block; damping (nv) and external force (3) follow.
GLOBAL_FIELDS = ("supply_pressure", "tank_pressure", "bulk_modulus", "bulk_modulus_slope", "valve_regularization")


@dataclass(frozen=True)
class ParamLayout:
    """Where each design parameter sits in the flat parameter vector ``p``.

    Layout: ``m`` blocks of :data:`CYL_FIELDS` (``CYL_WIDTH`` numbers each), then
    :data:`GLOBAL_FIELDS`, then joint damping ``(nv,)``, then the external end-effector force
    ``(3,)`` [N] (world frame; zeros when unused).
    """

    m: int
    nv: int

    @property
    def size(self) -> int:
        return self.m * CYL_WIDTH + len(GLOBAL_FIELDS) + self.nv + 3

    def cylinder_offset(self, i: int, field: str) -> int:
        off = i * CYL_WIDTH
        for name, w in CYL_FIELDS:
            if name == field:
                return off
            off += w
        raise KeyError(field)

    @property
    def global_offset(self) -> int:
        return self.m * CYL_WIDTH

    @property
    def damping_offset(self) -> int:
        return self.global_offset + len(GLOBAL_FIELDS)

    @property
    def force_offset(self) -> int:
        return self.damping_offset + self.nv


def _reference_volumes(params, casimir_reference: str):
    if casimir_reference == "area":
        return params.cap_area.copy(), params.head_area.copy()
    half = 0.5 * params.stroke
    return params.cap_dead_volume + params.cap_area * half, params.head_dead_volume + params.head_area * half


def pack_params(robot, *, casimir_reference: str = "mid", external_force=None) -> np.ndarray:
    """Flat runtime parameter vector of one robot design, shape ``(ParamLayout.size,)``.

    Parameters
    ----------
    robot : Robot
    casimir_reference : {"mid", "area"}
        Reference volumes of the Casimir forms (as the reference engine).
    external_force : (3,) array [N], optional
        Constant world-frame force at the end-effector frame.
    """
    p = robot.params
    m, nv = robot.m, robot.nv
    lay = ParamLayout(m, nv)
    out = np.zeros(lay.size)
    vr_cap, vr_head = _reference_volumes(p, casimir_reference)
    cols = {
        "base_point": p.base_point, "rod_point": p.rod_point, "cap_area": p.cap_area,
        "head_area": p.head_area, "stroke": p.stroke, "cap_dead_volume": p.cap_dead_volume,
        "head_dead_volume": p.head_dead_volume, "flow_coefficient": p.flow_coefficient,
        "viscous_friction": p.viscous_friction, "mid_length": p.mid_length,
        "vr_cap": vr_cap, "vr_head": vr_head,
    }
    block = np.concatenate([np.reshape(cols[name], (m, w)) for name, w in CYL_FIELDS], axis=1)
    out[: m * CYL_WIDTH] = block.ravel()
    fl = robot.fluid
    out[lay.global_offset: lay.damping_offset] = [fl.supply_pressure, fl.tank_pressure, fl.bulk_modulus,
                                                  fl.bulk_modulus_slope, fl.valve_regularization]
    out[lay.damping_offset: lay.force_offset] = np.broadcast_to(np.asarray(robot.joint_damping, float), (nv,))
    if external_force is not None:
        out[lay.force_offset:] = np.asarray(external_force, dtype=float).reshape(3)
    return out


def _ee_point(robot):
    """(joint id, point in that joint's frame) of the end-effector frame origin."""
    frame = robot.model.frames[robot.end_effector_id]
    return int(frame.parentJoint), np.array(frame.placement.translation, dtype=float)


def topology_key(robot, representation: str, *, with_external_force: bool) -> str:
    """Hash of what the generated code bakes in (model, attachment joints, form, options)."""
    p = robot.params
    parts = [
        model_fingerprint(robot.model), representation, f"m={robot.m}",
        "base=" + ",".join(str(int(j)) for j in p.base_joint),
        "rod=" + ",".join(str(int(j)) for j in p.rod_joint),
        f"constant_b={robot.fluid.constant_bulk_modulus}",
        f"ext={with_external_force}",
    ]
    if with_external_force:
        jid, pt = _ee_point(robot)
        parts.append(f"ee={jid}:" + ",".join(f"{v:.17g}" for v in pt))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def build_rhs_function(robot, representation: str, *, with_external_force: bool = False,
                       name: str = "hp_rhs", outputs: str = "rhs", mechanics=None):
    """casadi Function of the full hydraulic RHS of ``robot`` in ``representation``.

    Parameters
    ----------
    robot : Robot
        Only its topology is baked in (model, attachment joints, end-effector frame, whether β is
        constant); all design numbers come from the parameter input.
    representation : {"pressure", "casimir", "reduced"}
    with_external_force : bool
        Add ``J_eᵀ d`` with ``d`` read from the parameter vector (needs an end effector).
    name : str
    outputs : {"rhs", "all", "stroke"}
        ``"rhs"``: one dense output ``xdot``. ``"all"``: also ``l, x, G (m x nv, column-major),
        p_cap, p_head, q_cap, q_head, force, tau`` (for tests and derived quantities).
        ``"stroke"``: only ``r (m,) = x / (L/2)``, the piston positions relative to half the
        stroke (the compiled loop's end-cap check).
    mechanics : object, optional
        Replaces the generic rigid-body part (used by the closed-form benchmark floor): it must
        provide ``world(q, joint, point) -> (3,) SX`` (a point fixed in a joint frame, in world
        coordinates) and ``aba(q, v, tau) -> (nv,) SX``. Default: :class:`SymbolicRobot`.

    Returns
    -------
    casadi.Function
        ``name(x (nx,), u (m,), p (np,)) -> xdot (nx,)`` [SI, per the representation].
    """
    import casadi as ca

    model = robot.model
    nq, nv, m = model.nq, model.nv, robot.m
    nx = nq + nv + 2 * m
    lay = ParamLayout(m, nv)
    X = ca.SX.sym("x", nx)
    U = ca.SX.sym("u", max(m, 1))
    P = ca.SX.sym("p", lay.size)
    q, v = X[:nq], X[nq:nq + nv]
    h1, h2 = X[nq + nv:nq + nv + m], X[nq + nv + m:]

    def cyl(i, field, w=1):
        o = lay.cylinder_offset(i, field)
        return P[o:o + w]

    g0 = lay.global_offset
    ps, pt, b0, b1, reg = (P[g0 + k] for k in range(5))
    damping = P[lay.damping_offset:lay.force_offset]
    par = robot.params
    if mechanics is None:
        sr = SymbolicRobot(model)
        oM = sr.forward_kinematics(q)

        def world(joint, point):
            if joint == 0:  # the world itself: the point is already in world coordinates
                return point
            return sr.point_position(oM, joint, point)

        aba = sr.aba
    else:
        def world(joint, point):
            return mechanics.world(q, joint, point)

        aba = mechanics.aba

    lengths = []
    for i in range(m):
        rb = world(int(par.base_joint[i]), cyl(i, "base_point", 3))
        rr = world(int(par.rod_joint[i]), cyl(i, "rod_point", 3))
        d = rr - rb
        lengths.append(ca.sqrt(ca.dot(d, d)))
    l = ca.vertcat(*lengths)
    G = ca.jacobian(l, q)                      # (m, nv), nq == nv for supported joints
    xdot = ca.mtimes(G, v)
    get = lambda f: ca.vertcat(*[cyl(i, f) for i in range(m)])  # noqa: E731
    A_c, A_h, L = get("cap_area"), get("head_area"), get("stroke")
    V0_c, V0_h = get("cap_dead_volume"), get("head_dead_volume")
    k_v, c_f, l_mid = get("flow_coefficient"), get("viscous_friction"), get("mid_length")
    vr_c, vr_h = get("vr_cap"), get("vr_head")
    xs = l - l_mid
    if outputs == "stroke":  # piston positions relative to half the stroke: |r_i| >= 1 is past an end cap
        return ca.Function(name, [X, U, P], [ca.densify(xs / (0.5 * L))], ["x_in", "u_in", "p_in"], ["r"])
    V_c = V0_c + A_c * (0.5 * L + xs)
    V_h = V0_h + A_h * (0.5 * L - xs)
    constant_b = robot.fluid.constant_bulk_modulus

    def psi_inv(c):
        return c if constant_b else (b0 / b1) * ca.expm1(b1 * c / b0)

    lc = b0 * ca.log(V_c / vr_c)
    lh = b0 * ca.log(V_h / vr_h)
    if representation == "pressure":
        p_c, p_h = h1, h2
    elif representation == "casimir":
        p_c, p_h = psi_inv(h1 - lc), psi_inv(h2 - lh)
    elif representation == "reduced":
        norm = ca.sqrt(A_c * A_c + A_h * A_h)   # hypot; no overflow risk at these magnitudes
        rc, rh = A_c / norm, A_h / norm
        C_c, C_h = rc * h1 + rh * h2, -rh * h1 + rc * h2
        p_c, p_h = psi_inv(C_c - lc), psi_inv(C_h - lh)
    else:  # validated by the caller
        raise ValueError(representation)

    uu = U[:m]
    mean, delta = 0.5 * (ps + pt), 0.5 * (ps - pt)
    s = ca.sign(uu)

    def ssqrt(z):
        root = ca.sign(z) * ca.sqrt(ca.fabs(z))
        # Linear below `reg` (0 = exact orifice: the condition is then never true).
        return ca.if_else(ca.fabs(z) < reg, z / ca.sqrt(reg), root)

    ku = k_v * uu
    Q_c = ku * ssqrt(delta + s * (mean - p_c))
    Q_h = ku * ssqrt(delta - s * (mean - p_h))

    if representation == "reduced":
        force = norm * h1 - (A_c * lc - A_h * lh) - c_f * xdot
    else:
        force = A_c * p_c - A_h * p_h - c_f * xdot
    tau = ca.mtimes(G.T, force) - damping * v
    if with_external_force:
        jid, pt_ee = _ee_point(robot)
        r_e = world(jid, ca.DM(pt_ee))
        dvec = P[lay.force_offset:lay.force_offset + 3]
        tau = tau + ca.mtimes(ca.jacobian(r_e, q).T, dvec)
    a = aba(q, v, tau)

    if representation == "pressure":
        beta_c = b0 + b1 * p_c if not constant_b else b0
        beta_h = b0 + b1 * p_h if not constant_b else b0
        dh1 = beta_c / V_c * (Q_c - A_c * xdot)
        dh2 = beta_h / V_h * (-Q_h + A_h * xdot)
    else:
        dcp, dcm = b0 * Q_c / V_c, -b0 * Q_h / V_h
        if representation == "casimir":
            dh1, dh2 = dcp, dcm
        else:
            dh1, dh2 = rc * dcp - rh * dcm, rh * dcp + rc * dcm
    dx = ca.densify(ca.vertcat(v, a, dh1, dh2))
    outs = [dx]
    names = ["dx"]
    if outputs == "all":
        extra = {"l": l, "x": xs, "xdot": xdot, "G": ca.vec(G), "p_cap": p_c, "p_head": p_h, "q_cap": Q_c,
                 "q_head": Q_h, "force": force, "tau": tau, "v_cap": V_c, "v_head": V_h,
                 "Gt_force": ca.mtimes(G.T, force)}
        if mechanics is None:
            extra["kinetic"] = sr.kinetic_energy(q, v)
            extra["potential"] = sr.potential_energy(q)
            if robot.end_effector_id is not None:
                jid, pt_ee = _ee_point(robot)
                r_e = world(jid, ca.DM(pt_ee))
                extra["ee_position"] = r_e
                extra["ee_jacobian"] = ca.vec(ca.jacobian(r_e, q))   # (3, nv) column-major
        outs += [ca.densify(e) for e in extra.values()]
        names += list(extra)
    return ca.Function(name, [X, U, P], outs, ["x_in", "u_in", "p_in"], names)
