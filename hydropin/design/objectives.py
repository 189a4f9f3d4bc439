"""Design objectives of paper §V, made precise in physics.md §9 (all to be *maximised*).

=====  ==========================================================  =========  ===================
name   formula                                                     unit       needs
=====  ==========================================================  =========  ===================
e1     √det(J_c J_cᵀ) in the task plane, J_c = J_e G⁻¹ at q_nom   m/m (1)    kinematics
e2     area (3-D: volume) of {p_tip(q) : |x_i(q)| ≤ L_i/2 ∀ i}     m² or m³   kinematics
e3     max_t ‖J_e^{−T} Gᵀ f(t)‖₂ over a valve step response         N          a simulation
=====  ==========================================================  =========  ===================

* J_e is the 3×nv linear Jacobian of the end-effector frame (LOCAL_WORLD_ALIGNED), G = ∂l/∂q the
  m×nv moment-arm matrix. For a planar arm J_c has a zero row (the joint-axis direction); e1 is
  the product of J_c's singular values over the task-space rank (that of J_e), which for a
  2-DOF planar arm is √det(J_cᵀ J_c) = |det| of the planar 2×2 map — the paper's √det(J_c J_cᵀ)
  in the plane (tip velocity per unit cylinder velocity). Needs G square on the joints the cylinders
  move (the other joints held).
* e2 integrates the area element √det(J_eᵀ J_e) (= |det J_planar|) over the joint-space set
  within the strokes that the cylinders can drive to from q_nominal (not through a dead point of
  zero moment arm, see :func:`stroke_box`). That set is a box when every cylinder spans exactly one joint and every
  joint has one cylinder (paper_2dof): its edges are found per joint by root finding on x_i(q_j)
  (the connected interval containing q_nominal), and the integral uses Gauss–Legendre quadrature.
  The area is exact when the tip map is one-to-one on the box (no elbow flip through q_2 = 0
  inside it, which holds on the paper's design space). On any other arm (more joints, cylinders
  spanning several joints, joints without a cylinder, a spatial workspace) e2 is the sampled
  :func:`workspace_volume` instead: randomised quasi-Monte Carlo of the same integral over the
  feasible set when as many joints move as the tip has dimensions (panda: a volume), an occupancy
  grid of the tip positions when the arm is redundant (excavator_3dof: an area), each with a stated
  error (:class:`WorkspaceEstimate`). ``workspace_volume`` is also an objective of its own (always
  the sampled estimate, also on paper_2dof).
* e3: the step u = +``amplitude`` on every valve from the gravity-balanced rest state at
  q_nominal for ``duration``; ``ee_force`` of the Trajectory is pinv(J_eᵀ) Gᵀ f (= J_e^{−T} Gᵀ f on
  the planar 2×2 part). The maximum is taken over the output samples and refined by a parabola
  through the largest sample and its neighbours (uniform output grid).

User objectives are :class:`Objective` objects wrapping ``f(robot, trajectory) -> float``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache, partial
from typing import Callable, NamedTuple

import numpy as np

from hydropin.cache import model_memo
from hydropin.design.fastkin import BatchKinematics, nominal_kinematics
from hydropin.errors import DesignError, HydropinError
from hydropin.physics.kinematics import cylinder_kinematics, point_jacobian_frame
from hydropin.results.summary import refined_peak

GAUSS_ORDER = 16


@dataclass(frozen=True)
class Objective:
    """A named scalar design objective (maximised).

    Parameters
    ----------
    name : str
    func : callable f(robot, trajectory) -> float
        ``trajectory`` is the step response (see :class:`hydropin.design.problem.StepResponse`)
        when ``needs_trajectory``, else None: a :class:`~hydropin.Trajectory` on the reference
        engine, a :class:`~hydropin.design.problem.StepTrajectory` on the compiled one (``t``,
        ``q``, ``v``, ``states``, ``ee_force`` directly; any other Trajectory array on first use).
        Must be a module-level function to run in worker processes. It may raise
        :class:`~hydropin.design.space.InfeasibleDesignError`.
    needs_trajectory : bool
    unit, description : str
    uses_summary : bool
        ``func`` reads only ``trajectory.summary`` (:class:`hydropin.results.summary.Summary`) when the
        trajectory has one: the compiled engine then reduces the step response in its loop and
        keeps no samples (:class:`~hydropin.design.problem.StepSummary`).
    supports : callable f(robot) -> str or None, optional
        Why the objective cannot be computed for a robot (None: it can); a
        :class:`~hydropin.design.problem.DesignProblem` asks before it simulates anything.
    batch : callable f(robots) -> list, optional
        For objectives without a trajectory: the values of many designs at once, one float or
        exception instance (what ``func`` would raise) per robot, the same numbers as ``func``.
        :class:`~hydropin.design.problem.DesignProblem` scores a population with it.
    """

    name: str
    func: Callable
    needs_trajectory: bool = True
    unit: str = ""
    description: str = ""
    uses_summary: bool = False
    batch: Callable | None = None
    supports: Callable | None = None

    def __call__(self, robot, trajectory=None) -> float:
        return float(self.func(robot, trajectory))

    def refusal(self, robot) -> str | None:
        """Why this objective cannot be computed for ``robot`` (checked before any simulation), or None."""
        return None if self.supports is None else self.supports(robot)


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
        G, Je = nominal_kinematics(robot).G, _ee_jacobian(robot, None, None)
    else:
        data = robot.data() if data is None else data
        G, Je = cylinder_kinematics(robot, q, data=data).G, _ee_jacobian(robot, data, q)
    return np.linalg.solve(G[:, S].T, Je[:, S].T).T


def _square_on_driven(robot) -> str | None:
    """Why G restricted to the driven joints is not square (None: it is)."""
    S = driven_velocities(robot) if robot.m else []
    if robot.m == 0 or len(S) != robot.m:
        return (f"e1 and force_capacity need as many cylinders as the joints they move (G square on them); robot "
                f"'{robot.name}' has m = {robot.m} cylinders moving {len(S)} joint velocities")
    return None


def _ee_jacobian(robot, data, q) -> np.ndarray:
    """J_e (3, nv) at ``q``; at q_nominal (None) it depends on the model only, so design variants
    share one (Robot.model_memo): the same Pinocchio call, computed once per base robot."""
    if q is None:
        return model_memo(robot, ("ee_jacobian_nominal",),
                                lambda: point_jacobian_frame(robot, robot.data(), robot.q_nominal))
    return point_jacobian_frame(robot, data, q)


def _batch_kinematics(robot) -> BatchKinematics:
    # One instance per model and end effector: BatchKinematics reads only those (the pin points
    # come from `params` at call time), so every variant of replace_cylinders shares it.
    return model_memo(robot, ("batch_kinematics",), lambda: BatchKinematics(robot))


@lru_cache(maxsize=8)
def _gauss_legendre(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss–Legendre nodes and weights on [-1, 1] (read-only; numpy recomputes them per call)."""
    nodes, weights = np.polynomial.legendre.leggauss(order)
    nodes.flags.writeable = False
    weights.flags.writeable = False
    return nodes, weights


def manipulability(robot, trajectory=None, *, q=None) -> float:
    """e1 at ``q`` (default q_nominal) [dimensionless]: the product of the singular values of J_c
    in the task space, i.e. √det(J_c J_cᵀ) restricted to the directions the tip can move in
    (rank of J_e: 2 for a planar arm, whatever nv)."""
    data = None if q is None else robot.data()
    Jc = cylinder_jacobian(robot, q, data)
    if q is None:   # J_e at q_nominal is the model's: its rank too (one SVD per model, not per design)
        rank = model_memo(robot, ("ee_rank_nominal",), lambda: _task_rank(_ee_jacobian(robot, None, None)))
    else:
        rank = _task_rank(_ee_jacobian(robot, data, q))
    sv = np.linalg.svd(Jc, compute_uv=False)
    return float(np.prod(sv[:rank]))


def _task_rank(Je: np.ndarray) -> int:
    """The rank of an end-effector Jacobian (3, nv): the directions the tip can move in."""
    sv_e = np.linalg.svd(Je, compute_uv=False)
    return int(np.sum(sv_e > 1e-10 * max(sv_e[0], 1e-300)))


# --------------------------------------------------------------------------- e2
def _support(model, j: int) -> set[int]:
    out = set()
    while j > 0:
        out.add(j)
        j = model.parents[j]
    return out


def cylinder_joints(robot) -> list[set[int]]:
    """For each cylinder, the Pinocchio joint ids between its two bodies (its length depends on these)."""
    model = robot.model
    return [_support(model, c.rod_joint) ^ _support(model, c.base_joint) for c in robot.cylinders]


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
        lo_root, hi_root = _stroke_edges(lengths[3 * i:3 * i + 3] ** 2, revolute, mid[i], half[i])
        lo_edge = max(lo_root, lo_lim)
        hi_edge = min(hi_root, hi_lim)
        if not (np.isfinite(lo_edge) and np.isfinite(hi_edge)):
            raise DesignError(f"e2: joint '{robot.model.names[j]}' has no stroke end and no position limit; "
                              "its range is unbounded.")
        box[i] = q0[k] + lo_edge, q0[k] + hi_edge
    return box


class _StrokePlan(NamedTuple):
    """What :func:`stroke_box` reads of the model, its q_nominal and the cylinders' pin joints: the same
    for every design variant (kept in ``Robot.model_memo``; about half of a stroke box otherwise)."""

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
    kin = _batch_kinematics(robot)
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
    _, frames = _probes(kin, q0, joints, kinds)
    return _StrokePlan(spans, joints, iq, kinds, limits, kin, frames)


def _stroke_edges(f: np.ndarray, revolute: bool, mid: float, half: float) -> tuple[float, float]:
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
                    # min/max: np.clip's value on a scalar without its dispatch (~4 µs)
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
    (``np.angle`` is ``arctan2(z.imag, z.real)``) without np.angle's array conversion (~3 µs a call)."""
    z = np.exp(1j * angle)
    return float(np.arctan2(z.imag, z.real))


def _probes(kin: BatchKinematics, q0: np.ndarray, joints: list[int], kinds: tuple[bool, ...]) -> tuple:
    """stroke_box's probe postures of every joint, stacked (3 nv, nq), and their joint placements.

    They depend on the model and q_nominal only (kept in Robot.model_memo); every joint's three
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


def _check_area_robot(robot) -> None:
    if robot.nv != 2:
        raise DesignError(f"workspace_area (e2's exact quadrature) is defined for 2-DOF arms; robot '{robot.name}' "
                          f"has nv = {robot.nv}: workspace_volume samples any arm.")
    if robot.end_effector_id is None:
        raise DesignError(f"e2 needs an end effector; robot '{robot.name}' has none.")


@lru_cache(maxsize=8)
def _gauss_grid(order: int) -> tuple[np.ndarray, np.ndarray]:
    """The tensor Gauss–Legendre rule on [-1, 1]²: nodes (order², 2) and weights (order²,), read-only."""
    nodes, weights = _gauss_legendre(order)
    A, B = np.meshgrid(nodes, nodes, indexing="ij")
    grid, W = np.stack([A.ravel(), B.ravel()], axis=1), np.outer(weights, weights).ravel()
    grid.flags.writeable = False
    W.flags.writeable = False
    return grid, W


def _area_nodes(box: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quadrature postures (order², 2), half widths (2,) and weights (order²,) on a joint box."""
    grid, W = _gauss_grid(int(order))
    c = 0.5 * (box[:, 1] + box[:, 0])
    h = 0.5 * (box[:, 1] - box[:, 0])
    return c + h * grid, h, W


def _area_element(Je: np.ndarray) -> np.ndarray:
    """√det(J_eᵀ J_e) per posture [m²/rad²] for a stack (N, 3, 2)."""
    return np.sqrt(np.clip(np.linalg.det(np.einsum("nkv,nkw->nvw", Je, Je)), 0.0, None))


def workspace_area(robot, trajectory=None, *, order: int = GAUSS_ORDER) -> float:
    """e2: area [m²] of the tip positions reachable with every piston within its stroke."""
    _check_area_robot(robot)
    Q, h, W = _area_nodes(stroke_box(robot), order)
    _, Je = _batch_kinematics(robot).end_effector(Q)
    return float(np.sum(W * _area_element(Je)) * h[0] * h[1])


def workspace_areas(robots, *, order: int = GAUSS_ORDER) -> list:
    """e2 of many designs [m²]: per robot the float :func:`workspace_area` returns, or the
    :class:`~hydropin.errors.HydropinError` it raises (an instance, not raised).

    The quadrature postures of all designs that share one model go through one batched
    end-effector Jacobian (its rows are independent, so the numbers are those of one call per
    design); the stroke box stays per design.
    """
    out: list = [None] * len(robots)
    groups: dict[int, tuple[BatchKinematics, list]] = {}
    for k, robot in enumerate(robots):
        try:
            _check_area_robot(robot)
            Q, h, W = _area_nodes(stroke_box(robot), order)
        except HydropinError as exc:
            out[k] = exc
            continue
        kin = _batch_kinematics(robot)
        groups.setdefault(id(kin), (kin, []))[1].append((k, Q, h, W))
    for kin, items in groups.values():
        _, Je = kin.end_effector(np.concatenate([Q for _, Q, _, _ in items]))
        dA = _area_element(Je)
        start = 0
        for k, Q, h, W in items:
            out[k] = float(np.sum(W * dA[start:start + len(Q)]) * h[0] * h[1])
            start += len(Q)
    return out


# --------------------------------------------------------------------------- workspace volume (any arm)
WORKSPACE_SAMPLES = 2 ** 14
WORKSPACE_REPLICATES = 8
WORKSPACE_METHODS = ("auto", "jacobian", "occupancy")
_OCCUPANCY_PER_CELL = 24.0   # occupancy grid: first guess of feasible samples per occupied cell
_OCCUPANCY_LOW = 5.0         # ... and the samples its sparsest 5 % of interior cells are sized to hold
_OCCUPANCY_PASSES = 6
_WORKSPACE_BLOCK = 4096       # postures per batched kinematics call


@dataclass(frozen=True)
class WorkspaceEstimate:
    """A sampled workspace measure with its error estimate (see :func:`workspace_estimate`).

    Attributes
    ----------
    value : float
        The measure [m^d]: a length, area or volume.
    error : float
        The stated error [m^d]. ``"jacobian"``: the 95 % half-width of the randomised quasi-Monte
        Carlo estimate (Student t over the independent scrambles). ``"occupancy"``: half the width of
        the bracket [interior cells, occupied cells]·h^d, which holds the true value under the
        coverage assumption (every grid cell meeting the workspace holds a sample).
    dimension : int
        d ∈ {1, 2, 3}: the rank of the tip position Jacobian on the driven joints at q_nominal.
    method : str
        ``"jacobian"`` or ``"occupancy"``.
    samples : int
        Joint-space postures evaluated (feasible or not).
    joints : tuple of str
        The joints that varied (those the cylinders move); every other joint sat at q_nominal.
    feasible : float
        Fraction of the samples inside the feasible set [1].
    cell : float
        Occupancy grid spacing h [m] (0 for ``"jacobian"``).
    """

    value: float
    error: float
    dimension: int
    method: str
    samples: int
    joints: tuple[str, ...]
    feasible: float
    cell: float = 0.0


@lru_cache(maxsize=16)
def _sobol_points(k: int, m: int, replicates: int, seed: int) -> np.ndarray:
    """``replicates`` independently scrambled Sobol' sets of 2^m points in [0, 1)^k, stacked
    (replicates, 2^m, k), read-only. They depend on (k, m, replicates, seed) only, so every design of a
    study reuses them (and evaluating a design again reproduces its value bit for bit)."""
    from scipy.stats import qmc  # scipy is a core dependency; imported here to keep `import hydropin` lean

    streams = np.random.SeedSequence(seed).spawn(replicates)
    # bits=52: scipy's default 30 bits puts every point on a 2^-30 lattice, a bias of ~2^-31 relative
    # (4e-10 on paper_2dof against its exact quadrature), far above the replicate spread at 2^14 points
    U = np.stack([qmc.Sobol(k, scramble=True, bits=52, rng=np.random.default_rng(s)).random_base2(m) for s in streams])
    U.flags.writeable = False
    return U


def _workspace_joints(robot) -> list[int]:
    """Pinocchio ids of the joints the cylinders move *and* that move the end effector, in velocity order.

    A cylinder-driven joint off the tip's kinematic chain (another leg of HyQ) only changes the strokes of
    its own cylinders, which are feasible at q_nominal: holding it there leaves the workspace as it is and
    keeps the sampled dimension that of the tip's chain (12 joints onto 3-D on hyq would be hopeless)."""
    model = robot.model
    S = set(driven_velocities(robot))
    ee = _support(model, int(model.frames[robot.end_effector_id].parentJoint))
    return [j for j in range(1, model.njoints) if model.idx_vs[j] in S and j in ee]


def _workspace_refusal(robot) -> str | None:
    """Why the sampled workspace cannot be computed for ``robot`` (None: it can). Model facts only."""
    reason = _needs_end_effector(robot) or _has_cylinders(robot)
    if reason:
        return reason
    kin = _batch_kinematics(robot)
    model = robot.model
    joints = _workspace_joints(robot)
    odd = [model.names[j] for j in joints if kin.kinds[j] not in ("R", "P", "C")]
    if odd:
        return (f"robot '{robot.name}': the workspace samples 1-DOF joints (revolute, prismatic, continuous); the "
                f"cylinders move multi-DOF joint(s) {odd}; attach the cylinders across 1-DOF joints")
    single = {next(iter(s)) for s in cylinder_joints(robot) if len(s) == 1}
    for j in joints:
        k = model.idx_qs[j]
        if kin.kinds[j] == "P" and j not in single and not (
                np.isfinite(model.lowerPositionLimit[k]) and np.isfinite(model.upperPositionLimit[k])):
            return (f"robot '{robot.name}': prismatic joint '{model.names[j]}' has no position limits and no "
                    "cylinder of its own to bound it, so its workspace is unbounded; give it URDF <limit>s")
    S = [model.idx_vs[j] for j in joints]
    sv = np.linalg.svd(_ee_jacobian(robot, None, None)[:, S], compute_uv=False) if S else np.zeros(1)
    if sv[0] <= 1e-12:
        return (f"robot '{robot.name}': the end effector does not move with the cylinder-driven joints "
                f"{[model.names[j] for j in joints]} at q_nominal (tip Jacobian zero); move `end_effector` "
                "beyond those joints or choose another q_nominal")
    return None


def _workspace_dimension(robot) -> int:
    """d: the rank of the tip position Jacobian J_e,S on the driven joints at q_nominal."""
    S = [robot.model.idx_vs[j] for j in _workspace_joints(robot)]
    sv = np.linalg.svd(_ee_jacobian(robot, None, None)[:, S], compute_uv=False)
    return int(np.sum(sv > 1e-10 * max(sv[0], 1e-300)))


def _workspace_box(robot, joints: list[int]) -> np.ndarray:
    """The sampling box (k, 2) [rad or m] of the driven joints' coordinates (the angle for a continuous
    joint): URDF limits, q_nominal ± π for revolute joints, tightened for a joint that a cylinder spans
    alone by that cylinder's exact stroke/dead-point interval (:func:`_stroke_edges`). Every feasible
    posture lies inside; the per-sample test decides."""
    model, kin, params = robot.model, _batch_kinematics(robot), robot.params
    q0 = robot.q_nominal
    spans = cylinder_joints(robot)
    own = {}   # joint -> cylinders spanning it alone
    for i, s in enumerate(spans):
        if len(s) == 1:
            own.setdefault(next(iter(s)), []).append(i)
    probe = [j for j in joints if j in own and kin.kinds[j] in ("R", "P")]
    kinds = tuple(kin.kinds[j] == "R" for j in probe)
    lengths = None
    if probe:
        Q, frames = model_memo(robot, ("stroke_box_probes", tuple(probe), kinds),
                                     partial(_probes, kin, q0, probe, kinds))
        lengths = kin.cylinders(Q, params, frames=frames)[0]
    box = np.empty((len(joints), 2))
    for n, j in enumerate(joints):
        k, kind = model.idx_qs[j], kin.kinds[j]
        if kind == "C":
            c = float(np.arctan2(q0[k + 1], q0[k]))
            box[n] = c - np.pi, c + np.pi
            continue
        lo = float(model.lowerPositionLimit[k]) - q0[k] if np.isfinite(model.lowerPositionLimit[k]) else -np.inf
        hi = float(model.upperPositionLimit[k]) - q0[k] if np.isfinite(model.upperPositionLimit[k]) else np.inf
        if kind == "R":
            lo, hi = max(lo, -np.pi), min(hi, np.pi)
        if j in probe:
            p = probe.index(j)
            for i in own[j]:
                a, b = _stroke_edges(lengths[3 * p:3 * p + 3, i] ** 2, kind == "R",
                                     params.mid_length[i], 0.5 * params.stroke[i])
                lo, hi = max(lo, a), min(hi, b)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise DesignError(f"workspace: joint '{model.names[j]}' of robot '{robot.name}' has no stroke end and "
                              "no position limit; its range is unbounded.")
        box[n] = q0[k] + lo, q0[k] + hi
    return box


def _workspace_samples(robot, joints: list[int], box: np.ndarray, U: np.ndarray):
    """Postures from unit points U (N, k) mapped into ``box``; their feasibility (N,) bool, tip
    positions (N, 3) [m] and tip Jacobians on the driven joints (N, 3, k) [m/rad or m/m].

    Feasible: every piston inside its stroke, |l_i − l_mid,i| ≤ L_i/2, and every moment arm
    ∂l_i/∂q_j (j a joint cylinder i spans) with its sign at q_nominal (no dead point crossed). The box
    already lies inside the joint limits."""
    model, kin, params = robot.model, _batch_kinematics(robot), robot.params
    q0 = robot.q_nominal
    theta = box[:, 0] + U * (box[:, 1] - box[:, 0])
    Q = np.repeat(q0[None, :], len(U), axis=0)
    for n, j in enumerate(joints):
        k = model.idx_qs[j]
        if kin.kinds[j] == "C":
            Q[:, k], Q[:, k + 1] = np.cos(theta[:, n]), np.sin(theta[:, n])
        else:
            Q[:, k] = theta[:, n]
    S = [model.idx_vs[j] for j in joints]

    def kinematics(Qc):
        R, p = kin.placements(Qc)
        L, G = kin.cylinders(None, params, frames=(R, p))
        x, J = kin.end_effector(None, R, p)
        return L, G, x, J[:, :, S]

    L0, G0, x0, J0 = kinematics(q0[None, :])
    # blocks of _WORKSPACE_BLOCK rows: the kinematics' (3N, 3) products stay in cache (2^16 postures in one
    # call ran 4x slower per posture on excavator_3dof); rows are independent, so the numbers do not change
    blocks = [kinematics(Q[a:a + _WORKSPACE_BLOCK]) for a in range(0, len(Q), _WORKSPACE_BLOCK)]
    L, G, x, J = (np.concatenate(parts) for parts in zip(*blocks))
    ok = np.all(np.abs(L - params.mid_length) <= 0.5 * params.stroke, axis=1)
    for i, s in enumerate(cylinder_joints(robot)):
        for j in s:
            iv = model.idx_vs[j]
            sign = np.sign(G0[0, i, iv])
            if sign != 0:   # a zero arm at q_nominal is refused by check_feasible; nothing to keep here
                ok &= np.sign(G[:, i, iv]) == sign
    return ok, x, J, x0[0], J0[0]


#: The most postures one workspace evaluation takes (2^22: about 1 GB of batched kinematics on a 7-DOF arm).
WORKSPACE_MAX_SAMPLES = 2**22


def _whole(value, name: str, low: int, high: int, why: str) -> int:
    """``value`` as an int in [low, high], or a DesignError naming the argument."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok and isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        value, ok = int(value), True
    if not ok or not low <= int(value) <= high:
        raise DesignError(f"`{name}` must be a whole number in [{low}, {high}] {why}, got {value!r}.")
    return int(value)


def workspace_estimate(robot, trajectory=None, *, samples: int = WORKSPACE_SAMPLES,
                       replicates: int = WORKSPACE_REPLICATES, seed: int = 0,
                       method: str = "auto") -> WorkspaceEstimate:
    """The workspace of the end effector inside the strokes, joint limits and dead points, sampled.

    The joints that vary are those the cylinders move (:func:`driven_velocities`) on the end effector's
    chain (all of them on an arm; one leg of a quadruped); every other joint is held at q_nominal, as in
    e1 and force_capacity. The feasible set F of their coordinates q_S is
    the URDF joint limits (and q_nominal ± π for a revolute joint), every piston within its stroke,
    |l_i(q) − l_mid,i| ≤ L_i/2, and every moment arm ∂l_i/∂q_j (j a joint cylinder i spans) with its
    sign at q_nominal (a cylinder cannot drive through a dead point). Sampling runs in a box around F
    (the limits, tightened by the exact interval of a cylinder that spans one joint alone).

    d is the rank of the tip position Jacobian J_S (3, k) on the k driven joints at q_nominal: the
    value is a length, area or volume [m^d] in the d-dimensional affine hull of the tip positions.

    * ``"jacobian"`` (auto when k == d): V = ∫_F √det(J_Sᵀ J_S) dq_S by randomised quasi-Monte
      Carlo: ``replicates`` independently scrambled Sobol' sets (scipy.stats.qmc, seeded from
      ``seed``) of 2^⌈log2(samples/replicates)⌉ points each; the value is their mean and ``error`` the
      95 % half-width t_0.975,R−1 · s/√R of the replicate estimates. The tip positions are counted with
      multiplicity: V is the workspace volume when the tip map is one-to-one on F (no elbow flip inside
      it), else larger.
    * ``"occupancy"`` (auto when k > d, a redundant arm such as excavator_3dof; valid for any k): all
      sampled feasible tip positions are projected onto the d-dim affine hull (SVD of J_S at q_nominal;
      refused if they leave it, i.e. q_nominal is singular), binned on a grid of spacing h, and the
      value is the midpoint of [interior cells, occupied cells]·h^d (interior: the 2d face neighbours
      are occupied too) with ``error`` half that bracket. h is set from the samples (up to 6 passes) so
      that the sparsest 5 % of the interior cells still hold about 5 samples: the tip density is far
      from uniform, and a cell expecting λ samples stays empty with probability e^−λ. Coverage
      assumption: every cell that meets the workspace holds a sample and every interior cell lies
      inside it; it fails for workspace parts thinner than h or reached by very few postures.

    Deterministic for a given ``seed``: the same design gives the same value bit for bit.

    Parameters
    ----------
    robot : Robot
        With an end effector and at least one cylinder.
    trajectory : None
        Unused (the Objective signature).
    samples : int, default 16384
        Postures per evaluation, split over the replicates (rounded up to a power of two each).
    replicates : int, default 8
        Independent scrambles (≥ 2 for an error estimate).
    seed : int, default 0
    method : {"auto", "jacobian", "occupancy"}

    Returns
    -------
    WorkspaceEstimate

    Notes
    -----
    Cost per evaluation and error at the defaults, measured on 2 shared cores with ``python -m timeit -s
    "import hydropin as hp; from hydropin.design.objectives import workspace_estimate as w;
    r = hp.load_robot('panda_3cyl'); print(w(r))" "w(r)"``:

    ==============  ============  ===========  =============================  =====
    robot           method, d     value        error                          cost
    ==============  ============  ===========  =============================  =====
    panda           jacobian, 3   0.020784 m³  1.6e-7 m³ (8e-6 relative)      29 ms
    paper_2dof      jacobian, 2   0.120866 m²  1.9e-10 m² (8e-11 from exact)  10 ms
    excavator_3dof  occupancy, 2  2.62 m²      0.23 m² (8.8 %)                14 ms
    ==============  ============  ===========  =============================  =====

    On panda and paper_2dof every cylinder spans one joint alone, so the tightened box is the
    feasible set and the integrand is smooth (hence the tiny error); cylinders spanning several
    joints cut the box and the error grows. The occupancy bracket narrows as samples^(−1/d)
    (excavator_3dof: 5 % at 2^16, 3.3 % at 2^18 samples, 0.4 s).
    """
    if not isinstance(method, str) or method not in WORKSPACE_METHODS:
        raise DesignError(f"`method` must be one of {WORKSPACE_METHODS}, got {method!r}.")
    replicates = _whole(replicates, "replicates", 2, 64, "(an error estimate needs two)")
    samples = _whole(samples, "samples", 2 * replicates, WORKSPACE_MAX_SAMPLES,
                     f"(at least 2 per replicate; at most {WORKSPACE_MAX_SAMPLES}, about 1 GB of kinematics)")
    seed = _whole(seed, "seed", 0, 2**63 - 1, "(a non-negative integer)")
    reason = _workspace_refusal(robot)
    if reason:
        raise DesignError(f"workspace: {reason}.")
    joints = _workspace_joints(robot)
    k, d = len(joints), _workspace_dimension(robot)
    if method == "auto":
        method = "jacobian" if k == d else "occupancy"
    if method == "jacobian" and k != d:
        raise DesignError(f"workspace: method 'jacobian' integrates √det(J_SᵀJ_S), which needs as many driven "
                          f"joints as tip dimensions; robot '{robot.name}' has k = {k} joints onto d = {d} "
                          "(redundant): use method='occupancy' (or 'auto').")
    m = max(1, int(np.ceil(np.log2(samples / replicates))))
    U = _sobol_points(k, m, int(replicates), int(seed))
    box = _workspace_box(robot, joints)
    size = float(np.prod(box[:, 1] - box[:, 0]))
    ok, x, J, x0, J0 = _workspace_samples(robot, joints, box, U.reshape(-1, k))
    names = tuple(robot.model.names[j] for j in joints)
    n = U.shape[0] * U.shape[1]
    if method == "jacobian":
        dV = np.zeros(n)
        dV[ok] = np.sqrt(np.clip(np.linalg.det(np.einsum("nkv,nkw->nvw", J[ok], J[ok])), 0.0, None))
        est = size * dV.reshape(U.shape[:2]).mean(axis=1)
        from scipy.stats import t as student_t

        half = float(student_t.ppf(0.975, replicates - 1) * est.std(ddof=1) / np.sqrt(replicates))
        return WorkspaceEstimate(float(est.mean()), half, d, method, n, names, float(ok.mean()))
    value, half, h = _occupancy(robot, x[ok], x0, J0, d)
    return WorkspaceEstimate(value, half, d, method, n, names, float(ok.mean()), h)


def _occupancy(robot, X: np.ndarray, x0: np.ndarray, J0: np.ndarray, d: int) -> tuple[float, float, float]:
    """Occupancy bracket of tip positions X (M, 3) [m] in the d-dim affine hull through x0 spanned by J0's
    leading left singular vectors: (midpoint, half width) [m^d] and the cell size h [m]."""
    if len(X) < 2 ** d:
        raise DesignError(f"workspace: only {len(X)} feasible samples on robot '{robot.name}'; raise `samples`.")
    basis = np.linalg.svd(J0, full_matrices=False)[0][:, :d]
    Y = (X - x0) @ basis
    extent = float(np.max(np.ptp(X, axis=0)))
    off = float(np.max(np.linalg.norm((X - x0) - Y @ basis.T, axis=1)))
    if off > 1e-6 * max(extent, 1e-300):
        raise DesignError(f"workspace: robot '{robot.name}''s tip positions leave the {d}-dim span of its tip "
                          f"Jacobian at q_nominal by {off:.3g} m (q_nominal is singular); choose a regular q_nominal.")
    lo = Y.min(axis=0)
    span = np.maximum(np.ptp(Y, axis=0), 1e-12 * max(extent, 1e-300))
    h = (float(np.prod(span)) * _OCCUPANCY_PER_CELL / len(Y)) ** (1.0 / d)
    for _ in range(_OCCUPANCY_PASSES):
        # The tip density varies over the workspace (the posture-to-tip map stretches some parts): size the
        # cells so that the sparsest 5 % of the interior cells (wholly inside, so their counts measure the
        # density) still expect ~_OCCUPANCY_LOW samples; a cell expecting λ is missed with probability e^-λ.
        grid, inner, counts = _occupancy_grid(Y, lo, h, d)
        low = float(np.quantile(counts[inner], 0.05)) if inner.any() else 0.0
        if 0.8 <= low / _OCCUPANCY_LOW <= 1.25:
            break
        h *= np.clip(_OCCUPANCY_LOW / max(low, 0.5), 0.5, 2.0) ** (1.0 / d)
    else:
        grid, inner, counts = _occupancy_grid(Y, lo, h, d)
    n_occ, n_in = int(grid.sum()), int(inner.sum())
    return float(0.5 * (n_occ + n_in) * h ** d), float(0.5 * (n_occ - n_in) * h ** d), float(h)


def _occupancy_grid(Y: np.ndarray, lo: np.ndarray, h: float, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Occupied cells (boolean grid, one empty cell of padding per side), interior cells (all 2d face
    neighbours occupied) and the samples per cell, for points Y (M, d) [m] on cells of size h [m]."""
    idx = np.floor((Y - lo) / h).astype(np.int64) + 1
    shape = tuple(idx.max(axis=0) + 2)
    counts = np.bincount(np.ravel_multi_index(idx.T, shape), minlength=int(np.prod(shape))).reshape(shape)
    grid = counts > 0
    inner = grid.copy()
    for axis in range(d):   # the padding makes np.roll's wrap-around harmless
        inner &= np.roll(grid, 1, axis=axis) & np.roll(grid, -1, axis=axis)
    return grid, inner, counts


def workspace_volume(robot, trajectory=None, *, samples: int = WORKSPACE_SAMPLES,
                     replicates: int = WORKSPACE_REPLICATES, seed: int = 0, method: str = "auto") -> float:
    """The sampled workspace measure [m^d] (length, area or volume) of :func:`workspace_estimate`'s value."""
    return workspace_estimate(robot, trajectory, samples=samples, replicates=replicates, seed=seed,
                              method=method).value


def _paper_form(robot) -> bool:
    """The arms e2's exact quadrature covers: nv = 2, each cylinder spanning one joint, one per joint."""
    if robot.nv != 2 or robot.end_effector_id is None:
        return False
    spans = cylinder_joints(robot)
    return sorted(len(s) for s in spans) == [1] * robot.m and sorted(next(iter(s)) for s in spans) == [1, 2]


def workspace_measure(robot, trajectory=None) -> float:
    """e2 [m², or m^d]: the exact Gauss–Legendre :func:`workspace_area` on the paper's form of arm (2-DOF,
    one cylinder per joint), the sampled :func:`workspace_volume` at its defaults on any other arm."""
    return workspace_area(robot) if _paper_form(robot) else workspace_volume(robot)


def workspace_measures(robots) -> list:
    """e2 of many designs: per robot the float :func:`workspace_measure` returns or the
    :class:`~hydropin.errors.HydropinError` it raises (an instance); the paper-form designs go through
    the batched :func:`workspace_areas`."""
    out: list = [None] * len(robots)
    paper = [k for k, r in enumerate(robots) if _paper_form(r)]
    for k, v in zip(paper, workspace_areas([robots[k] for k in paper])):
        out[k] = v
    for k, r in enumerate(robots):
        if out[k] is None:
            try:
                out[k] = workspace_volume(r)
            except HydropinError as exc:
                out[k] = exc
    return out


# --------------------------------------------------------------------------- e3
def peak(t: np.ndarray, y: np.ndarray) -> float:
    """max(y), refined by a parabola through the largest sample and its neighbours (uniform t)."""
    y = np.asarray(y, dtype=float)
    i = int(np.argmax(y))
    nb = (lambda k: float(y[k]) if 0 <= k < y.size else np.nan)   # noqa: E731  a neighbour, NaN past an end
    return refined_peak(np.asarray(t, dtype=float), i, nb(i - 1), float(y[i]), nb(i + 1))


def endpoint_force(robot, trajectory) -> float:
    """e3: peak of ‖J_e^{−T} Gᵀ f(t)‖₂ over the step response [N]."""
    if trajectory is None:
        raise DesignError("e3 needs the step-response trajectory.")
    summary = getattr(trajectory, "summary", None)
    if summary is not None and "ee_force_norm" in summary:   # reduced in the compiled loop, same samples
        return summary.peak_ee_force
    F = np.asarray(trajectory.ee_force)
    if F.ndim != 2 or F.shape[1] != 3:
        raise DesignError(f"e3 needs `ee_force` of shape (N, 3) in the trajectory (an end effector), got {F.shape}.")
    return peak(np.asarray(trajectory.t), np.linalg.norm(F, axis=1))


# --------------------------------------------------------------------------- margins
def stroke_margin(robot, trajectory) -> float:
    """The smallest stroke margin over the step response [1]: min over cylinders of
    1 − max_t |x_i(t)| / (L_i/2) (1: never left mid-stroke; 0: reached an end of its stroke).

    Reads the loop's summary when the trajectory has one (:class:`hydropin.results.summary.Summary`), else
    the piston positions ``x`` of the samples (the same numbers on the same samples).
    """
    if trajectory is None:
        raise DesignError("stroke_margin needs the step-response trajectory.")
    summary = getattr(trajectory, "summary", None)
    if summary is not None and "x" in summary:
        return float(np.min(summary.stroke_margin))
    x = np.asarray(trajectory.x, dtype=float)
    return float(np.min(1.0 - np.abs(x).max(axis=0) / (0.5 * robot.params.stroke)))


# --------------------------------------------------------------------------- tasks under a controller
# A robot with a controller (robot.with_controller(...)) runs its task instead of the valve step: the
# controller's targets drive the run, its loads (walls, payloads) act on it. These objectives score that
# run; all are maximised, so costs enter with a minus sign.
def _summary_or_arrays(trajectory, what: str):
    if trajectory is None:
        raise DesignError(f"{what} needs the task's trajectory.")
    return getattr(trajectory, "summary", None)


def tracking(robot, trajectory, *, until: float | None = None) -> float:
    """Minus the largest tracking error max_t,j |y_j(t) − r_j(t)| of the controller's channels [rad, m, N].

    Position loops: joint angles or piston positions against the targets; force loops: the measured
    force A+p+ − A−p− (or Gᵀf) against the force targets. ``until`` [s]: only the samples up to that
    time (e.g. the free-air part of a task that then pushes against an obstacle).
    """
    if trajectory is None:
        raise DesignError("tracking needs the task's trajectory.")
    ctrl = robot.controller
    on = slice(None) if until is None else np.asarray(trajectory.t, dtype=float) <= until
    target = np.asarray(trajectory.target, dtype=float)[on]
    space = ctrl._target_space()
    if space == "joint":
        y = np.asarray(trajectory.q)[on][:, ctrl._iq]
    elif space == "cylinder":
        y = np.asarray(trajectory.x)[on][:, ctrl._iv]
    else:
        p = robot.params
        f = p.cap_area * np.asarray(trajectory.p_cap)[on] - p.head_area * np.asarray(trajectory.p_head)[on]
        if space == "torque":   # Gᵀ f at every sample
            data = robot.data()
            f = np.stack([cylinder_kinematics(robot, q, data=data).G.T @ fk
                          for q, fk in zip(np.asarray(trajectory.q)[on], f)])
        y = f[:, ctrl._iv]
    return -float(np.max(np.abs(y - target[:, :y.shape[1]])))


def peak_pressure(robot, trajectory) -> float:
    """Minus the largest chamber pressure over the run [Pa] (cylinder and hose rating)."""
    summary = _summary_or_arrays(trajectory, "peak_pressure")
    if summary is not None and "p_cap" in summary:
        return -summary.peak_pressure
    return -float(max(np.max(trajectory.p_cap), np.max(trajectory.p_head)))


def peak_flow(robot, trajectory) -> float:
    """Minus the largest valve flow max(|Q+|, |Q−|) over the run and the cylinders [m³/s] (valve sizing)."""
    summary = _summary_or_arrays(trajectory, "peak_flow")
    if summary is not None and "flow_cap" in summary:
        return -float(np.max(summary.peak_flow))
    return -float(max(np.max(np.abs(trajectory.flow_cap)), np.max(np.abs(trajectory.flow_head))))


def hydraulic_energy(robot, trajectory) -> float:
    """Minus the hydraulic energy drawn from the supply ∫ p_s Σ Q_supply dt [J] (pump sizing)."""
    summary = _summary_or_arrays(trajectory, "hydraulic_energy")
    if summary is not None and "supply_power" in summary:
        return -summary.supply_energy
    p_s = np.asarray(trajectory.p_supply, dtype=float)
    power = p_s * np.sum(np.asarray(trajectory.flow_supply), axis=1)
    t = np.asarray(trajectory.t, dtype=float)
    return -float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)))


def saturation_time(robot, trajectory) -> float:
    """Minus the time some valve command sits at its limit [s] (trapezoid over the samples; the limit is the
    smaller of the spool limit and the controller's ``limit``)."""
    if trajectory is None:
        raise DesignError("saturation_time needs the task's trajectory.")
    lim = np.asarray(robot.params.spool_limit, dtype=float)
    ctrl = robot.controller
    if ctrl is not None and ctrl.limit is not None:
        lim = np.minimum(lim, ctrl.limit)
    u = np.abs(np.asarray(trajectory.u, dtype=float))
    at = np.any(u >= lim * (1.0 - 1e-9), axis=1).astype(float)
    t = np.asarray(trajectory.t, dtype=float)
    return -float(np.sum(0.5 * (at[1:] + at[:-1]) * np.diff(t)))


def _needs_controller(robot) -> str | None:
    if robot.controller is None:
        return (f"robot '{robot.name}' has no controller: `tracking` scores a task; attach one with "
                "robot.with_controller(hp.control.position(...)) (docs/control.md)")
    return _has_cylinders(robot)


def _needs_a_limit(robot) -> str | None:
    lim = np.asarray(robot.params.spool_limit, dtype=float)
    ctrl = robot.controller
    if np.all(~np.isfinite(lim)) and (ctrl is None or ctrl.limit is None):
        return (f"robot '{robot.name}': no valve has a spool limit (and no controller `limit`), so nothing "
                "saturates; give the cylinders `spool_limit` or the controller `limit=`")
    return _has_cylinders(robot)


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
        G, Je = nominal_kinematics(robot).G, _ee_jacobian(robot, None, None)
        q = robot.q_nominal
    else:
        data = robot.data()
        G, Je = cylinder_kinematics(robot, q, data=data).G, _ee_jacobian(robot, data, q)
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
    return _square_on_driven(robot) or _needs_end_effector(robot)


def _has_cylinders(robot) -> str | None:
    return None if robot.m else f"robot '{robot.name}' has no cylinders"


def _needs_end_effector(robot) -> str | None:
    if robot.end_effector_id is None:
        return f"robot '{robot.name}' has no end effector (set `end_effector` in its annotations)"
    return None


def _e1_supports(robot) -> str | None:
    """e1 is J_e,S G_S⁻¹: an end effector and G square on the joints S the cylinders move."""
    return _square_on_driven(robot) or _needs_end_effector(robot)


def _e2_supports(robot) -> str | None:
    """e2 needs an end effector, a cylinder and a tip that the cylinder-driven joints move (the paper's
    2-DOF form takes the exact quadrature, any other arm the sampled :func:`workspace_volume`)."""
    return _workspace_refusal(robot)


E1 = Objective("e1", manipulability, needs_trajectory=False, unit="1",
               description="cylinder-space manipulability √det(J_cᵀJ_c) at q_nominal", supports=_e1_supports)
E2 = Objective("e2", workspace_measure, needs_trajectory=False, unit="m² or m³",
               description="workspace area (planar) or volume within the strokes, limits and dead points",
               batch=workspace_measures, supports=_e2_supports)
WORKSPACE_VOLUME = Objective("workspace_volume", workspace_volume, needs_trajectory=False, unit="m² or m³",
                             description="sampled workspace area or volume (randomised QMC or occupancy)",
                             supports=_workspace_refusal)
E3 = Objective("e3", endpoint_force, needs_trajectory=True, unit="N",
               description="peak endpoint force of the valve step response", uses_summary=True,
               supports=_needs_end_effector)

STROKE_MARGIN = Objective("stroke_margin", stroke_margin, needs_trajectory=True, unit="1",
                          description="smallest stroke margin 1 - max|x|/(L/2) over the step response",
                          uses_summary=True, supports=_has_cylinders)
MOMENT_ARM = Objective("moment_arm", moment_arm, needs_trajectory=False, unit="m/rad",
                       description="weakest cylinder's moment arm min_i |G_i| at q_nominal", supports=_has_cylinders)

FORCE_CAPACITY = Objective("force_capacity", force_capacity, needs_trajectory=False, unit="N",
                           description="static endpoint force available in every direction at q_nominal",
                           supports=_force_capacity_supports)

TRACKING = Objective("tracking", tracking, needs_trajectory=True, unit="rad, m or N",
                     description="minus the largest tracking error of the controller's task",
                     supports=_needs_controller)
PEAK_PRESSURE = Objective("peak_pressure", peak_pressure, needs_trajectory=True, unit="Pa", uses_summary=True,
                          description="minus the largest chamber pressure of the run", supports=_has_cylinders)
PEAK_FLOW = Objective("peak_flow", peak_flow, needs_trajectory=True, unit="m³/s", uses_summary=True,
                      description="minus the largest valve flow of the run (valve sizing)", supports=_has_cylinders)
HYDRAULIC_ENERGY = Objective("hydraulic_energy", hydraulic_energy, needs_trajectory=True, unit="J",
                             uses_summary=True, description="minus the energy drawn from the supply (pump sizing)",
                             supports=_has_cylinders)
SATURATION_TIME = Objective("saturation_time", saturation_time, needs_trajectory=True, unit="s",
                            description="minus the time a valve command sits at its limit", supports=_needs_a_limit)

BUILTIN = {"e1": E1, "e2": E2, "e3": E3, "workspace_volume": WORKSPACE_VOLUME, "stroke_margin": STROKE_MARGIN,
           "moment_arm": MOMENT_ARM,
           "force_capacity": FORCE_CAPACITY, "tracking": TRACKING, "peak_pressure": PEAK_PRESSURE,
           "peak_flow": PEAK_FLOW, "hydraulic_energy": HYDRAULIC_ENERGY, "saturation_time": SATURATION_TIME}


def _at_postures(func, postures, reduce, robot, trajectory=None) -> float:
    values = [func(robot, None, q=np.asarray(q, dtype=float)) for q in postures]
    return float(np.min(values) if reduce == "min" else np.mean(values))


def over_postures(objective, postures, *, reduce: str = "min", name: str | None = None) -> Objective:
    """A posture-set version of a posture objective (``"e1"``, ``"force_capacity"`` or an Objective whose
    function takes ``q=``): the worst (``reduce="min"``) or the mean value over ``postures`` (K, nq).

    A design must then work everywhere in the set, not only at q_nominal. Postures are checked against
    the robot (shape, finiteness) when the problem is built.
    """
    base = get_objective(objective)
    if base.needs_trajectory:
        raise DesignError(f"over_postures: objective {base.name!r} reads a trajectory; only posture objectives "
                          "(e1, force_capacity, or your own f(robot, trajectory, q=)) take a posture set.")
    if reduce not in ("min", "mean"):
        raise DesignError(f"over_postures: `reduce` must be 'min' or 'mean', got {reduce!r}.")
    try:
        Q = np.atleast_2d(np.asarray(postures, dtype=float))
    except (TypeError, ValueError):
        Q = np.full((1, 1), np.nan)
    if Q.ndim != 2 or Q.shape[0] == 0 or not np.all(np.isfinite(Q)):
        raise DesignError(f"over_postures: `postures` must be a finite (K, nq) array of joint positions, got "
                          f"shape {np.shape(postures)}.")

    func = partial(_at_postures, base.func, tuple(map(tuple, Q)), reduce)    # picklable: worker processes
    return Objective(name or f"{base.name}_{reduce}", func, needs_trajectory=False, unit=base.unit,
                     description=f"{reduce} of {base.name} over {Q.shape[0]} postures",
                     supports=partial(_postures_supported, base, Q.shape[1]))


def _postures_supported(base: Objective, width: int, robot) -> str | None:
    """over_postures' refusal: postures of the robot's width, and what the posture objective itself refuses."""
    if width != robot.nq:
        return f"over_postures: the postures have {width} coordinates, robot '{robot.name}' has nq = {robot.nq}"
    return base.refusal(robot)


def get_objective(obj) -> Objective:
    """An :class:`Objective` from a built-in name ('e1', 'e2', 'e3') or an Objective."""
    if isinstance(obj, Objective):
        return obj
    if isinstance(obj, str):
        if obj not in BUILTIN:
            raise DesignError(f"unknown objective {obj!r}; built-ins are {sorted(BUILTIN)}, "
                              "or pass an Objective(name, f(robot, traj)).")
        return BUILTIN[obj]
    if callable(obj):
        name = getattr(obj, "__name__", "user")
        return Objective(name, obj)
    raise DesignError(f"an objective must be a name {sorted(BUILTIN)}, an Objective or a callable "
                      f"f(robot, traj); got {obj!r}.")
