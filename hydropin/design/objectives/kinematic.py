"""Kinematic objectives: e1 (cylinder-space manipulability), the moment arms and the static force capacity,
and the joint box within the strokes that e2 integrates over (:func:`stroke_box`).

All read the design at a posture (q_nominal by default) and need no simulation. What depends on the
model, q_nominal and the end effector only (J_e at q_nominal, the probe postures of the stroke box,
the batched kinematics) is kept once per base robot by :func:`hydropin.cache.model_memo`, shared by
every design variant of a space.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import numpy as np

from hydropin.cache import model_memo
from hydropin.design.fastkin import BatchKinematics, nominal_kinematics
from hydropin.design.objectives.base import Objective, has_cylinders, needs_end_effector
from hydropin.errors import DesignError, HydropinError
from hydropin.physics.kinematics import cylinder_kinematics, point_jacobian_frame

__all__ = ["E1", "E1_DEGENERATE", "FORCE_CAPACITY", "MOMENT_ARM", "batch_kinematics", "cylinder_jacobian",
           "cylinder_joints", "driven_task_rank", "driven_velocities", "e1_structure_refusal", "ee_jacobian",
           "force_capacity", "joint_support", "manipulability", "moment_arm", "stroke_box", "stroke_edges",
           "stroke_probes"]


# --------------------------------------------------------------------------- e1
def driven_velocities(robot) -> list[int]:
    """Velocity indices of the joints the cylinders move (the union of the joints between each cylinder's
    two bodies); the other joints are held (by their own drives, or locked) in e1 and force_capacity."""
    def make():
        model = robot.model
        out = set()
        for js in cylinder_joints(robot):
            for j in js:
                out.update(range(model.idx_vs[j], model.idx_vs[j] + model.joints[j].nv))
        return sorted(out)

    return model_memo(robot, ("driven_velocities", tuple((c.base_joint, c.rod_joint) for c in robot.cylinders)), make)


def cylinder_jacobian(robot, q=None, data=None) -> np.ndarray:
    """J_c = J_e,S G_S⁻¹, shape (3, m): tip velocity [m/s] per cylinder velocity [m/s], the joints S the
    cylinders move free and every other joint held (all joints when m = nv and the cylinders span them)."""
    reason = _square_on_driven(robot)
    if reason:
        raise DesignError(reason)
    if robot.end_effector_id is None:
        raise DesignError(f"e1/e2/e3 need an end effector; robot '{robot.name}' has none "
                          "(set `end_effector` in its annotations).")
    S = driven_velocities(robot)
    if q is None:
        # at q_nominal: G of the design's memo (shared with check_feasible), J_e of the model's
        G, Je = nominal_kinematics(robot).G, ee_jacobian(robot, None, None)
    else:
        data = robot.data() if data is None else data
        G, Je = cylinder_kinematics(robot, q, data=data).G, ee_jacobian(robot, data, q)
    return np.linalg.solve(G[:, S].T, Je[:, S].T).T


def _square_on_driven(robot) -> str | None:
    """Why G restricted to the driven joints is not square (None: it is)."""
    S = driven_velocities(robot) if robot.m else []
    if robot.m == 0 or len(S) != robot.m:
        return (f"e1 and force_capacity need as many cylinders as the joints they move (G square on them); robot "
                f"'{robot.name}' has m = {robot.m} cylinders moving {len(S)} joint velocities")
    return None


def ee_jacobian(robot, data, q) -> np.ndarray:
    """J_e (3, nv) [m/rad or m/m] at ``q``; at q_nominal (None) it depends on the model only, so design
    variants share one (:func:`hydropin.cache.model_memo`): the same Pinocchio call, once per base robot."""
    if q is None:
        return model_memo(robot, ("ee_jacobian_nominal",),
                                lambda: point_jacobian_frame(robot, robot.data(), robot.q_nominal))
    return point_jacobian_frame(robot, data, q)


def batch_kinematics(robot) -> BatchKinematics:
    """The robot's :class:`BatchKinematics`, one per model and end effector: it reads only those (the pin
    points come from ``params`` at call time), so every variant of ``replace_cylinders`` shares it."""
    return model_memo(robot, ("batch_kinematics",), lambda: BatchKinematics(robot))



def manipulability(robot, trajectory=None, *, q=None) -> float:
    """e1 at ``q`` (default q_nominal) [dimensionless]: the product of the singular values of J_c
    in the task space the cylinders drive, i.e. √det(J_c J_cᵀ) restricted to the directions the tip
    moves in when the cylinder-driven joints S move: the rank of J_e,S (2 for a planar arm, and for an
    arm whose cylinders turn parallel axes, such as a Panda's joints 2, 4, 6, whatever nv). The held
    joints' columns of J_e do not count: the cylinders cannot move the tip along them, and a rank taken
    over them multiplies in singular values of J_c that are round-off."""
    data = None if q is None else robot.data()
    Jc = cylinder_jacobian(robot, q, data)
    sv = np.linalg.svd(Jc, compute_uv=False)
    rank = driven_task_rank(robot, q, data)
    return float(np.prod(sv[:rank])) if rank else 0.0   # a tip the cylinders cannot move: zero, not the empty product


def driven_task_rank(robot, q=None, data=None) -> int:
    """The dimension of the task space the cylinders drive at ``q`` (default q_nominal): the rank of
    J_e restricted to the cylinder-driven joints' columns, J_e,S (3, |S|)."""
    S = driven_velocities(robot)
    if q is None:   # J_e at q_nominal is the model's: its rank too (one SVD per model, not per design)
        return model_memo(robot, ("driven_rank_nominal", tuple(S)),
                          lambda: _task_rank(ee_jacobian(robot, None, None)[:, S]))
    data = robot.data() if data is None else data
    return _task_rank(ee_jacobian(robot, data, q)[:, S])


def _task_rank(Je: np.ndarray) -> int:
    """The rank of an end-effector Jacobian (3, k): the directions the tip can move in (0 when it cannot move)."""
    if Je.size == 0:
        return 0
    sv_e = np.linalg.svd(Je, compute_uv=False)
    if not sv_e[0] > 1e-12:
        return 0
    return int(np.sum(sv_e > 1e-10 * sv_e[0]))


#: e1 at the nominal design is round-off when the smallest singular value it multiplies is below this
#: fraction of the largest (a dead or singular posture): normalising by it would optimise noise.
E1_DEGENERATE = 1e-8


def _e1_degenerate(robot) -> str | None:
    """Why e1 is zero or round-off at the base design's q_nominal (None: it is a usable number)."""
    S = driven_velocities(robot)
    names = [robot.model.names[j] for j in sorted(set().union(*cylinder_joints(robot)))]
    if driven_task_rank(robot) == 0:
        return (f"e1 is zero at q_nominal of robot '{robot.name}': its end effector '{robot.end_effector}' does not "
                f"move when the cylinder-driven joints {names} move (their columns of the tip Jacobian are zero); "
                "move `end_effector` beyond those joints or choose another q_nominal")
    try:
        sv = np.linalg.svd(cylinder_jacobian(robot), compute_uv=False)
    except (HydropinError, np.linalg.LinAlgError):
        return None   # an infeasible base design: the problem says so with its reason (nominal_values)
    r = driven_task_rank(robot)
    if not np.all(np.isfinite(sv)) or not sv[r - 1] > E1_DEGENERATE * sv[0]:
        return (f"e1 is round-off at q_nominal of robot '{robot.name}' (singular values of J_c {sv.tolist()} over "
                f"the {r} task directions the {len(S)} driven joints span): q_nominal is a singular posture of the "
                "cylinders; choose another q_nominal, or use force_capacity or moment_arm instead of e1")
    return None



# --------------------------------------------------------------------------- stroke box (e2's joint box)
def joint_support(model, j: int) -> set[int]:
    """The Pinocchio joint ids from joint ``j`` up to the root (``j`` included, the universe 0 not)."""
    out = set()
    while j > 0:
        out.add(j)
        j = model.parents[j]
    return out


def cylinder_joints(robot) -> list[set[int]]:
    """For each cylinder, the Pinocchio joint ids between its two bodies (its length depends on these)."""
    model = robot.model
    return [joint_support(model, c.rod_joint) ^ joint_support(model, c.base_joint) for c in robot.cylinders]


def stroke_box(robot) -> np.ndarray:
    """Joint intervals (nv, 2) [rad or m] on which every piston stays within ±L/2.

    Needs each cylinder to span exactly one joint and each joint to carry exactly one cylinder;
    returns, per joint, the connected interval around q_nominal on which the piston stays inside
    its stroke *and* the moment arm ∂l/∂q keeps its sign (a cylinder cannot drive its joint
    through a dead point, where its line passes through the joint axis), bounded by the URDF
    limits (and q_nominal ± π for revolute joints). Exact: about one revolute joint the squared pin distance
    is ``l²(q) = A + B cos δ + C sin δ`` (δ = q − q_nominal; a quadratic in δ for a prismatic
    joint), so three evaluations give A, B, C and the stroke ends ``l = l_mid ± L/2`` are solved
    in closed form.
    """
    pairs = tuple((c.base_joint, c.rod_joint) for c in robot.cylinders)
    plan = model_memo(robot, ("stroke_box_plan", pairs), partial(_stroke_plan, robot))
    if plan.joints is None:
        raise DesignError(
            f"e2 (workspace) needs every cylinder to span exactly one joint and every joint to carry one cylinder; "
            f"robot '{robot.name}' has cylinders spanning joints {[sorted(s) for s in plan.spans]} of "
            f"{robot.model.njoints - 1}."
        )
    params = robot.params
    half = 0.5 * params.stroke
    mid = params.mid_length
    q0 = robot.q_nominal
    box = np.empty((robot.nv, 2))
    for i, (j, k, revolute, (lo_lim, hi_lim)) in enumerate(zip(plan.joints, plan.iq, plan.kinds, plan.limits)):
        lengths = plan.kin.pins(*plan.frames, params, i)[3]   # at every probe posture (3 nv,)
        lo_root, hi_root = stroke_edges(lengths[3 * i:3 * i + 3] ** 2, revolute, mid[i], half[i])
        lo_edge = max(lo_root, lo_lim)
        hi_edge = min(hi_root, hi_lim)
        if not (np.isfinite(lo_edge) and np.isfinite(hi_edge)):
            raise DesignError(f"e2: joint '{robot.model.names[j]}' has no stroke end and no position limit; "
                              "its range is unbounded.")
        box[i] = q0[k] + lo_edge, q0[k] + hi_edge
    return box


class _StrokePlan(NamedTuple):
    """What :func:`stroke_box` reads of the model, its q_nominal and the cylinders' pin joints: the same
    for every design variant (kept in :func:`hydropin.cache.model_memo`)."""

    spans: list            # per cylinder, the joint ids it spans
    joints: list | None    # per cylinder, its one joint (None: not the form stroke_box covers)
    iq: list               # per cylinder, the q index of its joint
    kinds: tuple           # per cylinder, True for a revolute joint
    limits: list           # per cylinder, the joint's (lower, upper) offsets from q_nominal [rad or m]
    kin: BatchKinematics | None
    frames: tuple | None   # the probes' joint placements (BatchKinematics.placements)


def _stroke_plan(robot) -> _StrokePlan:
    """stroke_box's model facts: the joints the cylinders span, their limits as offsets from q_nominal
    (the URDF limits, within ±π for revolute joints), the probe postures' placements."""
    model = robot.model
    spans = cylinder_joints(robot)
    joints = [next(iter(s)) for s in spans if len(s) == 1]
    if len(joints) != len(spans) or sorted(joints) != list(range(1, model.njoints)) or robot.nq != robot.nv:
        return _StrokePlan(spans, None, [], (), [], None, None)
    kin = batch_kinematics(robot)
    q0 = robot.q_nominal
    kinds = tuple(kin.kinds[j] == "R" for j in joints)
    iq, limits = [], []
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    for j, revolute in zip(joints, kinds):
        k = model.idx_qs[j]
        lo_lim = float(lower[k]) - q0[k] if np.isfinite(lower[k]) else -np.inf
        hi_lim = float(upper[k]) - q0[k] if np.isfinite(upper[k]) else np.inf
        if revolute:
            lo_lim, hi_lim = max(lo_lim, -np.pi), min(hi_lim, np.pi)
        iq.append(k)
        limits.append((lo_lim, hi_lim))
    _, frames = stroke_probes(kin, q0, joints, kinds)
    return _StrokePlan(spans, joints, iq, kinds, limits, kin, frames)


def stroke_edges(f: np.ndarray, revolute: bool, mid: float, half: float) -> tuple[float, float]:
    """The offsets (δ_lo ≤ 0, δ_hi ≥ 0) [rad or m] from q_nominal at which a cylinder spanning one joint
    reaches an end of its stroke or a dead point first (±inf: none on that side).

    ``f`` (3,) holds l² [m²] at the three probes of :func:`_probe` (δ = 0, π/2, π for a revolute joint,
    δ = 0, 0.1, −0.1 for a prismatic one); ``mid`` and ``half`` [m] are l_mid and L/2.
    """
    targets = [t for t in (mid + half, mid - half) if t > 0]
    roots = []
    if revolute and targets:
        # A, B, C and the dead points depend on l² only: once per joint, not per stroke end
        A, B = 0.5 * (f[0] + f[2]), 0.5 * (f[0] - f[2])
        C = f[1] - A
        R = np.hypot(B, C)
        if R > 0:
            phi = np.arctan2(C, B)
            # dead points: l² extremal at δ = φ and φ + π (zero moment arm)
            roots += [_wrapped(phi + s) for s in (0.0, np.pi)]
            for target in targets:
                T = target ** 2
                if abs(T - A) <= R:
                    # min/max: np.clip's value on a scalar, without its array dispatch
                    a = np.arccos(min(max((T - A) / R, -1.0), 1.0))
                    roots += [_wrapped(phi + s * a) for s in (1.0, -1.0)]
    if not revolute:
        for target in targets:
            T = target ** 2
            c0 = f[0]
            b1 = (f[1] - f[2]) / 0.2
            a2 = (f[1] + f[2] - 2 * c0) / 0.02
            poly = np.roots([a2, b1, c0 - T]) if a2 != 0 else np.array([(T - c0) / b1]) if b1 != 0 else []
            roots += [float(r.real) for r in np.atleast_1d(poly) if abs(r.imag) < 1e-12]
            if a2 != 0:
                roots.append(-b1 / (2 * a2))  # dead point of a prismatic joint
    neg = [r for r in roots if r < 0]
    pos = [r for r in roots if r > 0]
    return (max(neg) if neg else -np.inf), (min(pos) if pos else np.inf)


def _wrapped(angle) -> float:
    """``angle`` [rad] wrapped into (−π, π] as ``np.angle(np.exp(1j * angle))``: the same two ufunc calls
    (``np.angle`` is ``arctan2(z.imag, z.real)``) without np.angle's array conversion."""
    z = np.exp(1j * angle)
    return float(np.arctan2(z.imag, z.real))


def stroke_probes(kin: BatchKinematics, q0: np.ndarray, joints: list[int], kinds: tuple[bool, ...]) -> tuple:
    """stroke_box's probe postures of every joint, stacked (3 nv, nq), and their joint placements.

    They depend on the model and q_nominal only (kept in :func:`hydropin.cache.model_memo`); every joint's three
    probes go through one kin.cylinders call per design (its rows are independent)."""
    Q = np.concatenate([_probe(q0, kin.iq[j], rev) for j, rev in zip(joints, kinds)])
    Q.flags.writeable = False
    return Q, kin.placements(Q)


def _probe(q0: np.ndarray, k: int, revolute: bool) -> np.ndarray:
    """The three postures (3, nq) stroke_box samples l² at: q_nominal with q_k moved by the probe."""
    probe = np.array([0.0, 0.5 * np.pi, np.pi]) if revolute else np.array([0.0, 0.1, -0.1])
    Q = np.repeat(q0[None, :], 3, axis=0)
    Q[:, k] += probe
    return Q



# --------------------------------------------------------------------------- moment arms and force capacity
def moment_arm(robot, trajectory=None) -> float:
    """The weakest cylinder's moment arm at q_nominal [m/rad or m/m]: min over cylinders of the
    norm of its row of G = ∂l/∂q (0 at a dead point, where the cylinder cannot move its joints)."""
    return float(np.min(np.linalg.norm(nominal_kinematics(robot).G, axis=1)))


# --------------------------------------------------------------------------- force capacity
def force_capacity(robot, trajectory=None, *, q=None) -> float:
    """The static endpoint force the arm can push with in *every* task-space direction at ``q``
    (default q_nominal) [N], from the supply pressure, the areas and the moment arms (analytic).

    Each cylinder force lies in [p_t A+ − p_s A−, p_s A+ − p_t A−] (each chamber at tank or supply).
    Pushing with F on its surroundings while holding gravity needs Gᵀ f = g(q) + J_eᵀ F, so
    f = G⁻ᵀ g + G⁻ᵀ J_eᵀ F, and the forces F the cylinders can hold form a polytope bounded by
    two planes per cylinder. Its distance from F = 0 (the radius of the largest ball of forces
    around 0 inside it) is ``min_i min(f_max,i − b_i, b_i − f_min,i) / |r_i|`` with b = G⁻ᵀ g and
    r_i the rows of G⁻ᵀ J_eᵀ restricted to the directions the tip can move in. It is negative when
    the cylinders cannot hold the arm against gravity at q.
    """
    import pinocchio as pin  # the gravity load (Pinocchio is imported by the robot anyway)

    if q is None:
        G, Je = nominal_kinematics(robot).G, ee_jacobian(robot, None, None)
        q = robot.q_nominal
    else:
        data = robot.data()
        G, Je = cylinder_kinematics(robot, q, data=data).G, ee_jacobian(robot, data, q)
    g = pin.computeGeneralizedGravity(robot.model, robot.data(), np.asarray(q, dtype=float))
    # joints the cylinders do not move are held by their own drives: only the driven rows balance
    S = driven_velocities(robot)
    G, Je, g = G[:, S], Je[:, S], g[S]
    # the task space: J_e's row space (for a planar arm, its plane)
    U, sv, _ = np.linalg.svd(Je, full_matrices=False)
    basis = U[:, sv > 1e-10 * max(sv[0], 1e-300)]                   # (3, k) orthonormal directions
    R = np.linalg.solve(G.T, Je.T @ basis)                            # (m, k): f per unit force
    b = np.linalg.solve(G.T, g)                                       # (m,): f holding gravity
    p, fl = robot.params, robot.fluid
    f_max = fl.supply_pressure * p.cap_area - fl.tank_pressure * p.head_area
    f_min = fl.tank_pressure * p.cap_area - fl.supply_pressure * p.head_area
    norm = np.linalg.norm(R, axis=1)
    margin = np.minimum(f_max - b, b - f_min)
    used = norm > 1e-12 * max(norm.max(), 1e-300)     # a cylinder the tip force does not load bounds nothing
    if np.any(margin[~used] < 0):                     # ... unless it cannot hold gravity
        return float(margin[~used].min())
    return float(np.min(margin[used] / norm[used]))


def _force_capacity_supports(robot) -> str | None:
    return _square_on_driven(robot) or needs_end_effector(robot)


def e1_structure_refusal(robot) -> str | None:
    """Why e1 cannot be computed for ``robot`` at any posture (an end effector, G square on the driven joints)."""
    return _square_on_driven(robot) or needs_end_effector(robot)


def _e1_supports(robot) -> str | None:
    """e1 is J_e,S G_S⁻¹: an end effector, G square on the joints S the cylinders move, and a tip that those
    joints move at q_nominal (else e1 is zero or round-off there, and no design can be normalised by it)."""
    return e1_structure_refusal(robot) or _e1_degenerate(robot)


E1 = Objective("e1", manipulability, needs_trajectory=False, unit="1",
               description="cylinder-space manipulability √det(J_cᵀJ_c) at q_nominal", supports=_e1_supports)
MOMENT_ARM = Objective("moment_arm", moment_arm, needs_trajectory=False, unit="m/rad",
                       description="weakest cylinder's moment arm min_i |G_i| at q_nominal", supports=has_cylinders)
FORCE_CAPACITY = Objective("force_capacity", force_capacity, needs_trajectory=False, unit="N",
                           description="static endpoint force available in every direction at q_nominal",
                           supports=_force_capacity_supports)
