"""The full hydraulic RHS as a casadi Function, generated from the single-source physics.

Step of the data flow: *engines / compiled*. :func:`build_rhs_function` calls the very functions
the reference engine calls (:mod:`hydropin.physics.cylinders`, the representation's methods,
:mod:`hydropin.physics.hydraulics`) with casadi SX symbols instead of numbers, and adds the symbolic
rigid-body part: pin-point positions from a symbolic forward kinematics, their Jacobians by
casadi differentiation, and a symbolic Featherstone ABA. No equation is restated here and no
representation name is tested.

The Function is ``hp_rhs(x (nx), u (m), p (np)) -> xdot (nx)``. Everything about the rigid bodies,
*which* joints the cylinders attach to and the representation's structure is baked in (the
topology, :func:`topology_key`); every design number is in ``p`` (:class:`hydropin.physics.schema.ParamLayout`),
so one compiled binary serves the whole sweep.
"""

from __future__ import annotations

import hashlib

import numpy as np

from hydropin.engines.compiled.symbolic import SymbolicRobot, model_fingerprint
from hydropin.engines.watch import WATCH_LEVELS, watch_size
from hydropin.physics.cylinders import cylinder_geometry, element_state, extra_state, split_state, stroke_ratio
from hydropin.physics.plant.elements import plant_key
from hydropin.physics.representations import get_representation
from hydropin.physics.schema import (
    CYL_WIDTH,
    CYLINDER_FIELDS,
    FLUID_FIELDS,
    ParamLayout,
    element_block,
    pack_params,
    symbolic_params,
)
from hydropin.physics.system import system_terms, system_update
from hydropin.physics.xp import casadi_namespace

__all__ = ["ParamLayout", "CYLINDER_FIELDS", "CYL_WIDTH", "FLUID_FIELDS", "topology_key", "build_rhs_function",
           "pack_params"]


def _ee_point(robot):
    """(joint id, point in that joint's frame) of the end-effector frame origin."""
    frame = robot.model.frames[robot.end_effector_id]
    return int(frame.parentJoint), np.array(frame.placement.translation, dtype=float)


def topology_key(robot, representation, *, with_external_force: bool) -> str:
    """Hash of what the generated code bakes in (model, attachment joints, representation, options).

    ``representation`` is a name or a Representation; its :meth:`~Representation.key` covers its
    class, source and options.
    """
    p = robot.params
    rep = get_representation(representation, robot)
    parts = [
        model_fingerprint(robot.model), rep.key(), robot.circuit.key(), f"m={robot.m}",
        "base=" + ",".join(str(int(j)) for j in p.base_joint),
        "rod=" + ",".join(str(int(j)) for j in p.rod_joint),
        f"ext={with_external_force}", f"plant={plant_key(robot)}",
    ]
    if with_external_force:
        jid, pt = _ee_point(robot)
        parts.append(f"ee={jid}:" + ",".join(f"{v:.17g}" for v in pt))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


class _SymbolicPoints:
    """Pin points from a symbolic world map, for :func:`hydropin.physics.cylinders.cylinder_geometry`: the
    length Jacobian G is the exact derivative of the generated lengths (casadi differentiation).

    ``tangent`` (nq, nv): ∂q̇/∂v of a model with nq != nv (continuous joints, a floating base), so that
    derivatives are taken along the velocity space: ``∂l/∂q · ∂q̇/∂v``."""

    def __init__(self, ca, world, q, tangent=None, relative=None):
        self._ca, self._world, self._q, self._tangent, self._relative = ca, world, q, tangent, relative

    def point(self, joint: int, point):
        return self._world(joint, point), None

    def difference(self, joint_a: int, point_a, joint_b: int, point_b):
        """``r_b − r_a`` in the nearest frame both points move with: a rotation of the world difference, of
        the same length, made of the joints between them only (the placement above them, a floating base's
        included, drops out of the lengths and of their derivatives)."""
        if self._relative is None:
            return self._world(joint_b, point_b) - self._world(joint_a, point_a)
        return self._relative(joint_a, point_a, joint_b, point_b)

    def derivative(self, l):
        J = self._ca.jacobian(l, self._q)
        return J if self._tangent is None else self._ca.mtimes(J, self._tangent)

    def motion(self, joint: int, point):
        r = self._world(joint, point)
        return r, self.derivative(r)


def _or(value, default):
    return default if value is None else value


def _live_rows(robot, samples: int = 4) -> list[int]:
    """Rows of the end-effector Jacobian that are not zero at every posture (a planar arm's
    out-of-plane row is), from the numeric model at random postures (seeded: the same every build)."""
    from hydropin.physics.configuration import normalize_configuration
    from hydropin.physics.kinematics import point_jacobian_frame

    rng = np.random.default_rng(0)
    data = robot.data()
    # a free-flyer's limits are ±1.8e308: "no limits", like inf; quaternions and (cos, sin) pairs normalised
    lo, hi = np.asarray(robot.model.lowerPositionLimit), np.asarray(robot.model.upperPositionLimit)
    lo = np.where(np.isfinite(lo) & (np.abs(lo) < 1e6), lo, -np.pi)
    hi = np.where(np.isfinite(hi) & (np.abs(hi) < 1e6), hi, np.pi)
    live = np.zeros(3, dtype=bool)
    for _ in range(samples):
        q = normalize_configuration(robot.model, lo + (hi - lo) * rng.random(robot.nq))
        live |= np.any(np.abs(point_jacobian_frame(robot, data, q)) > 1e-12, axis=1)
    return [int(i) for i in np.flatnonzero(live)]


def endpoint_force_symbolic(ca, Je, tau, live: list[int]):
    """pinv(J_eᵀ) τ (3,) in casadi, as :func:`hydropin.physics.endpoint.endpoint_force` (rows of J_e that
    are zero everywhere dropped; the Gram matrix of the full-rank side solved): a singular posture
    gives non-finite values here where the numpy version falls back to an SVD."""
    A = Je[live, :].T                                   # (nv, k) = J_eᵀ on the live rows
    nv, k = A.shape
    if nv >= k:
        F_live = ca.solve(ca.mtimes(A.T, A), ca.mtimes(A.T, tau))
    else:
        F_live = ca.mtimes(A.T, ca.solve(ca.mtimes(A, A.T), tau))
    F = ca.SX.zeros(3, 1)
    for j, row in enumerate(live):
        F[row] = F_live[j]
    return F


def _function(ca, name: str, inputs: list, outputs: list, names: list[str]):
    """``name(x_in, u_in, p_in) -> outputs`` with common subexpressions merged.

    The symbolic physics builds equal subexpressions more than once (the moment arms differentiate the
    cylinder lengths, whose sines and cosines the lengths already hold); merging them leaves every value
    bit for bit as it was (each merged node is the same operation on the same operands) and makes the
    generated C shorter and faster."""
    return ca.Function(name, inputs, ca.cse(outputs), ["x_in", "u_in", "p_in"], names)


def _watch_function(ca, robot, name, level, X, U, P, q, st, world, points):
    """``name(x, u, p) -> w (W,)``: the watched quantities of :func:`hydropin.results.summary.watch_layout`."""
    m = robot.m
    ht, G = st.ht, st.G
    parts = [q, ht.x, ht.p_cap, ht.p_head, ht.p_supply + ca.SX.zeros(1, 1), ca.vec(G)]
    if level == "full":
        flow_supply = ca.SX.zeros(m, 1) if ht.flow_supply is None else ht.flow_supply
        parts += [ht.force, ht.flow_cap, ht.flow_head, ht.p_supply * ca.sum1(flow_supply)]
        if robot.end_effector_id is not None:
            jid, pt_ee = _ee_point(robot)
            Je = points.derivative(world(jid, ca.DM(pt_ee)))
            F = endpoint_force_symbolic(ca, Je, ca.mtimes(G.T, ht.force), _live_rows(robot))
            parts += [F, ca.norm_2(F)]
    w = ca.densify(ca.vertcat(*parts))
    if w.shape[0] != watch_size(robot, level):   # guards watch_layout against this builder
        raise RuntimeError(f"watch layout mismatch: {w.shape[0]} != {watch_size(robot, level)}")
    return _function(ca, name, [X, U, P], [w], ["w"])


def _jacobian_function(ca, name: str, sr, X, U, P, q, v, a, g):
    """``name(x, u, p) -> (J, Fu, M)``: the exact Jacobian of the RHS through the inverse dynamics.

    The accelerations ``a = ABA(q, v, τ(x, u))`` satisfy ``RNEA(q, v, a) = τ(x, u)``; differentiating that
    identity gives their rows of the Jacobian as ``M(q)⁻¹ (∂τ/∂(x, u) − ∂RNEA/∂(q, v))``, with RNEA's
    derivatives taken at the accelerations. Those are far smaller expressions than casadi's derivatives
    through the articulated-body recursion, and M is factored in C (``toolchain.jacobian_units``).

    ``g`` is the RHS with τ in place of the accelerations. Returns ``J`` and ``Fu`` with the
    acceleration rows holding ``∂τ/∂(x, u) − ∂RNEA/∂(q, v)`` (the other rows exact), and ``M`` (nv, nv).
    """
    nq, nv, nx = q.shape[0], v.shape[0], X.shape[0]
    A = ca.SX.sym("a", nv)
    r = sr.rnea(q, v, A)
    dr = ca.substitute(ca.jacobian(r, ca.vertcat(q, v)), A, a)     # RNEA's derivatives at the accelerations
    J = ca.jacobian(g, X) - ca.vertcat(ca.SX(nq, nx), ca.horzcat(dr, ca.SX(nv, nx - nq - nv)),
                                       ca.SX(nx - nq - nv, nx))
    M = ca.jacobian(r, A)      # RNEA is linear in a: M(q)
    return _function(ca, name, [X, U, P], [ca.densify(J), ca.densify(ca.jacobian(g, U)), ca.densify(M)],
                     ["J", "Fu", "M"])


def build_rhs_function(robot, representation, *, with_external_force: bool = False,
                       name: str = "hp_rhs", outputs: str = "rhs", mechanics=None):
    """casadi Function of the full hydraulic RHS of ``robot`` in ``representation``.

    Parameters
    ----------
    robot : Robot
        Only its topology is baked in (model, attachment joints, end-effector frame, whether β is
        constant); all design numbers come from the parameter input.
    representation : str or Representation
        Any registered representation (its methods are called with symbols).
    with_external_force : bool
        Add ``J_eᵀ d`` with ``d`` read from the parameter vector (needs an end effector).
    name : str
    outputs : {"rhs", "all", "stroke", "check", "full", "update", "jacobian"}
        ``"rhs"``: one dense output ``xdot``. ``"all"``: also ``l, x, xdot, G (m x nv, column-major),
        p_cap, p_head, flow_cap, flow_head, force, tau, vol_cap, vol_head, Gt_force`` and energies
        (for tests and derived quantities). ``"stroke"``: only ``r (m,) = x / (L/2)``, the piston
        positions relative to half the stroke (the compiled loop's end-cap check). ``"check"`` /
        ``"full"``: the watched quantities of :func:`hydropin.results.summary.watch_layout` at that level.
        ``"update"``: a sampled controller's jump. ``"jacobian"``: ``(J (nx, nx), Fu (nx, m), M (nv, nv))``
        of :func:`_jacobian_function`, the exact Jacobian but for its acceleration rows, which are ``M⁻¹``
        times those given (with ``mechanics``: ``(J, Fu)`` exact, differentiated through its ``aba``).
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

    known = ("rhs", "all", "stroke", "update", "jacobian", *WATCH_LEVELS)
    if outputs not in known:   # an unknown value would otherwise build the plain RHS, silently
        raise ValueError(f"build_rhs_function: unknown outputs={outputs!r}; expected one of {known}.")
    xp = casadi_namespace()
    model = robot.model
    nq, nv, m = model.nq, model.nv, robot.m
    n_extra = robot.circuit.n_extra
    nx = robot.nx
    lay = ParamLayout.of(robot)
    X = ca.SX.sym("x", nx)
    U = ca.SX.sym("u", robot.nu)
    P = ca.SX.sym("p", lay.size)
    q, v, h1, h2 = split_state(X, nq, nv, m)
    z = extra_state(X, nq, nv, m, n_extra)
    ze = element_state(X, nq, nv, m, n_extra)
    params, fluid, damping, dvec = symbolic_params(robot, P)
    pe = element_block(robot, P)
    rep = get_representation(representation, robot).with_params(params, fluid)
    qdot, tangent = v, None
    if mechanics is None:
        sr = SymbolicRobot(model)
        loc = sr.local_placements(q)
        oM = sr.forward_kinematics(q, loc)
        if nq != nv:   # continuous joints or a floating base: q̇ = V(q) v, derivatives along v
            qdot = sr.configuration_rate(q, v)
            tangent = ca.jacobian(qdot, v)

        def world(joint, point):
            if joint == 0:  # the world itself: the point is already in world coordinates
                return point
            return sr.point_position(oM, joint, point)

        def relative(joint_a, point_a, joint_b, point_b):
            frame = sr.common_ancestor(joint_a, joint_b)
            if frame == 0:
                return world(joint_b, point_b) - world(joint_a, point_a)
            return sr.point_in(loc, frame, joint_b, point_b) - sr.point_in(loc, frame, joint_a, point_a)

        aba = sr.aba
    else:
        def world(joint, point):
            return mechanics.world(q, joint, point)

        relative = None
        aba = mechanics.aba

    points = _SymbolicPoints(ca, world, q, tangent, relative)
    if outputs == "stroke":  # r_i >= 1: past an end cap (no end stop) or a crushed chamber
        l, _, _, _ = cylinder_geometry(xp, points, params, m, nv)
        r = stroke_ratio(xp, params, l - params.mid_length)
        return _function(ca, name, [X, U, P], [ca.densify(r)], ["r"])
    if outputs == "update":   # a sampled controller's states just after a sample instant
        zn = system_update(xp, robot, rep, points, q, v, h1, h2, ze, U, pe)
        new = ca.densify(ca.vertcat(X[:nx - ze.shape[0]], *zn))
        return _function(ca, name, [X, U, P], [new], ["x_new"])
    st = system_terms(xp, robot, rep, points, q, v, h1, h2, z, ze, U, pe, damping, rates=outputs not in WATCH_LEVELS)
    if outputs in WATCH_LEVELS:
        return _watch_function(ca, robot, name, outputs, X, U, P, q, st, world, points)
    ht, G, tau = st.ht, st.G, st.tau
    if with_external_force:
        jid, pt_ee = _ee_point(robot)
        r_e = world(jid, ca.DM(pt_ee))
        tau = tau + ca.mtimes(points.derivative(r_e).T, dvec)
    rest = [ht.dh1, ht.dh2, *([] if ht.dz is None else [ht.dz]), *st.d_elements]
    a = aba(q, v, tau)
    if outputs == "jacobian":
        if mechanics is not None:   # no inverse dynamics to differentiate: casadi's derivatives of the RHS
            dx = ca.densify(ca.vertcat(qdot, a, *rest))
            return _function(ca, name, [X, U, P], [ca.densify(ca.jacobian(dx, X)), ca.densify(ca.jacobian(dx, U))],
                             ["J", "Fu"])
        return _jacobian_function(ca, name, sr, X, U, P, q, v, a, ca.vertcat(qdot, tau, *rest))
    dx = ca.densify(ca.vertcat(qdot, a, *rest))
    outs = [dx]
    names = ["dx"]
    if outputs == "all":
        xdot = st.xdot
        extra = {"l": st.l, "x": ht.x, "xdot": xdot, "G": ca.vec(G), "p_cap": ht.p_cap, "p_head": ht.p_head,
                 "flow_cap": ht.flow_cap, "flow_head": ht.flow_head, "force": ht.force, "tau": tau,
                 "vol_cap": ht.vol_cap, "vol_head": ht.vol_head, "Gt_force": ca.mtimes(G.T, ht.force)}
        zero = ca.SX.zeros(m, 1)
        extra.update(spool=ht.spool, p_supply=ht.p_supply + 0 * ca.SX.zeros(1, 1),
                     flow_supply=_or(ht.flow_supply, zero),
                     leak_internal=_or(ht.leak_internal, zero), leak_cap=_or(ht.leak_cap, zero),
                     leak_head=_or(ht.leak_head, zero), friction=_or(ht.friction, zero),
                     end_stop=_or(ht.end_stop, zero), relief=_or(ht.relief, ca.SX.zeros(1, 1)),
                     u_applied=st.u + zero,
                     tau_loads=_or(st.tau_loads, ca.SX.zeros(nv, 1)))
        if mechanics is None:
            extra["kinetic"] = sr.kinetic_energy(q, v)
            extra["potential"] = sr.potential_energy(q)
            if robot.end_effector_id is not None:
                jid, pt_ee = _ee_point(robot)
                r_e = world(jid, ca.DM(pt_ee))
                extra["ee_position"] = r_e
                extra["ee_jacobian"] = ca.vec(points.derivative(r_e))   # (3, nv) column-major
        outs += [ca.densify(e) for e in extra.values()]
        names += list(extra)
    return _function(ca, name, [X, U, P], outs, names)
