"""Workspace objectives: e2, the area (3-D: volume) of the tip positions reachable within the strokes.

* :func:`workspace_area`: the exact Gauss–Legendre quadrature of √det(J_eᵀ J_e) over the
  :func:`~hydropin.design.objectives.kinematic.stroke_box`, on the paper's form of arm (2-DOF, one
  cylinder per joint); :func:`workspace_areas` scores a population at once.
* :func:`workspace_estimate` / :func:`workspace_volume`: the same measure sampled on any arm
  (randomised quasi-Monte Carlo, or an occupancy grid for a redundant arm), with a stated error.
* :func:`workspace_measure` (e2) takes the exact one where it applies, the sampled one elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from hydropin.cache import Cache, model_memo
from hydropin.design.fastkin import BatchKinematics
from hydropin.design.objectives.base import Objective, has_cylinders, needs_end_effector
from hydropin.design.objectives.kinematic import (
    batch_kinematics,
    cylinder_joints,
    driven_velocities,
    ee_jacobian,
    joint_support,
    stroke_box,
    stroke_edges,
    stroke_probes,
)
from hydropin.errors import DesignError, HydropinError

__all__ = ["E2", "GAUSS_ORDER", "WORKSPACE_MAX_SAMPLES", "WORKSPACE_METHODS", "WORKSPACE_REPLICATES",
           "WORKSPACE_SAMPLES", "WORKSPACE_VOLUME", "WorkspaceEstimate", "workspace_area", "workspace_areas",
           "workspace_estimate", "workspace_measure", "workspace_measures", "workspace_volume"]

#: Gauss–Legendre nodes per joint of e2's exact quadrature.
GAUSS_ORDER = 16


# --------------------------------------------------------------------------- e2 on the paper's arm (exact)
def _check_area_robot(robot) -> None:
    if robot.nv != 2:
        raise DesignError(f"workspace_area (e2's exact quadrature) is defined for 2-DOF arms; robot '{robot.name}' "
                          f"has nv = {robot.nv}: workspace_volume samples any arm.")
    if robot.end_effector_id is None:
        raise DesignError(f"e2 needs an end effector; robot '{robot.name}' has none.")


#: The tensor Gauss–Legendre rules by order (numpy recomputes ``leggauss`` on every call).
_GAUSS_GRIDS = Cache("design.gauss_grid", maxsize=8)


def _gauss_grid(order: int) -> tuple[np.ndarray, np.ndarray]:
    """The tensor Gauss–Legendre rule on [-1, 1]²: nodes (order², 2) and weights (order²,), read-only."""
    return _GAUSS_GRIDS.get(order, partial(_make_gauss_grid, order))


def _make_gauss_grid(order: int) -> tuple[np.ndarray, np.ndarray]:
    nodes, weights = np.polynomial.legendre.leggauss(order)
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
    _, Je = batch_kinematics(robot).end_effector(Q)
    return float(np.sum(W * _area_element(Je)) * h[0] * h[1])


def workspace_areas(robots, *, order: int = GAUSS_ORDER) -> list:
    """e2 of many designs [m²]: per robot the float :func:`workspace_area` returns, or the
    :class:`~hydropin.errors.HydropinError` it raises (an instance, not raised).

    The quadrature postures of all designs that share one model go through one batched
    end-effector Jacobian (its rows are independent, so the numbers are those of one call per
    design); the stroke box stays per design.
    """
    out: list = [None] * len(robots)
    groups: dict[BatchKinematics, list] = {}   # designs by their (shared) batched kinematics
    for k, robot in enumerate(robots):
        try:
            _check_area_robot(robot)
            Q, h, W = _area_nodes(stroke_box(robot), order)
        except HydropinError as exc:
            out[k] = exc
            continue
        groups.setdefault(batch_kinematics(robot), []).append((k, Q, h, W))
    for kin, items in groups.items():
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


#: Scrambled Sobol' point sets by (k, m, replicates, seed): every design of a study reuses them.
_SOBOL_POINTS = Cache("design.sobol_points", maxsize=16)


def _sobol_points(k: int, m: int, replicates: int, seed: int) -> np.ndarray:
    """``replicates`` independently scrambled Sobol' sets of 2^m points in [0, 1)^k, stacked
    (replicates, 2^m, k), read-only. They depend on (k, m, replicates, seed) only, so every design of a
    study reuses them (and evaluating a design again reproduces its value bit for bit)."""
    return _SOBOL_POINTS.get((k, m, replicates, seed), partial(_make_sobol_points, k, m, replicates, seed))


def _make_sobol_points(k: int, m: int, replicates: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc  # scipy is a core dependency; imported here to keep `import hydropin` lean

    streams = np.random.SeedSequence(seed).spawn(replicates)
    # bits=52: scipy's default 30 bits puts every point on a 2^-30 lattice, a bias of ~2^-31 relative
    # (4e-10 on paper_2dof against its exact quadrature), far above the replicate spread at 2^14 points
    return np.stack([qmc.Sobol(k, scramble=True, bits=52, rng=np.random.default_rng(s)).random_base2(m)
                     for s in streams])


def _workspace_joints(robot) -> list[int]:
    """Pinocchio ids of the joints the cylinders move *and* that move the end effector, in velocity order.

    A cylinder-driven joint off the tip's kinematic chain (another leg of HyQ) only changes the strokes of
    its own cylinders, which are feasible at q_nominal: holding it there leaves the workspace as it is and
    keeps the sampled dimension that of the tip's chain (12 joints onto 3-D on hyq would be hopeless)."""
    model = robot.model
    S = set(driven_velocities(robot))
    ee = joint_support(model, int(model.frames[robot.end_effector_id].parentJoint))
    return [j for j in range(1, model.njoints) if model.idx_vs[j] in S and j in ee]


def _workspace_refusal(robot) -> str | None:
    """Why the sampled workspace cannot be computed for ``robot`` (None: it can). Model facts only."""
    reason = needs_end_effector(robot) or has_cylinders(robot)
    if reason:
        return reason
    kin = batch_kinematics(robot)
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
    sv = np.linalg.svd(ee_jacobian(robot, None, None)[:, S], compute_uv=False) if S else np.zeros(1)
    if sv[0] <= 1e-12:
        return (f"robot '{robot.name}': the end effector does not move with the cylinder-driven joints "
                f"{[model.names[j] for j in joints]} at q_nominal (tip Jacobian zero); move `end_effector` "
                "beyond those joints or choose another q_nominal")
    return None


def _workspace_dimension(robot) -> int:
    """d: the rank of the tip position Jacobian J_e,S on the driven joints at q_nominal."""
    S = [robot.model.idx_vs[j] for j in _workspace_joints(robot)]
    sv = np.linalg.svd(ee_jacobian(robot, None, None)[:, S], compute_uv=False)
    return int(np.sum(sv > 1e-10 * max(sv[0], 1e-300)))


def _workspace_box(robot, joints: list[int]) -> np.ndarray:
    """The sampling box (k, 2) [rad or m] of the driven joints' coordinates (the angle for a continuous
    joint): URDF limits, q_nominal ± π for revolute joints, tightened for a joint that a cylinder spans
    alone by that cylinder's exact stroke/dead-point interval
    (:func:`~hydropin.design.objectives.kinematic.stroke_edges`). Every feasible posture lies inside; the
    per-sample test decides."""
    model, kin, params = robot.model, batch_kinematics(robot), robot.params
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
                                     partial(stroke_probes, kin, q0, probe, kinds))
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
                a, b = stroke_edges(lengths[3 * p:3 * p + 3, i] ** 2, kind == "R",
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
    model, kin, params = robot.model, batch_kinematics(robot), robot.params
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
    # blocks of _WORKSPACE_BLOCK rows, so the kinematics' (3N, 3) products stay in the CPU cache; rows are
    # independent, so the numbers do not change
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
    Values and errors at the defaults (the cost of an evaluation: docs/design.md):

    ==============  ============  ===========  =============================
    robot           method, d     value        error
    ==============  ============  ===========  =============================
    panda           jacobian, 3   0.020784 m³  1.6e-7 m³ (8e-6 relative)
    paper_2dof      jacobian, 2   0.120866 m²  1.9e-10 m² (8e-11 from exact)
    excavator_3dof  occupancy, 2  2.62 m²      0.23 m² (8.8 %)
    ==============  ============  ===========  =============================

    On panda and paper_2dof every cylinder spans one joint alone, so the tightened box is the
    feasible set and the integrand is smooth (hence the tiny error); cylinders spanning several
    joints cut the box and the error grows. The occupancy bracket narrows as samples^(−1/d)
    (excavator_3dof: 5 % at 2^16, 3.3 % at 2^18 samples).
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


def _e2_supports(robot) -> str | None:
    """e2 needs an end effector, a cylinder and a tip that the cylinder-driven joints move (the paper's
    2-DOF form takes the exact quadrature, any other arm the sampled :func:`workspace_volume`)."""
    return _workspace_refusal(robot)


E2 = Objective("e2", workspace_measure, needs_trajectory=False, unit="m² or m³",
               description="workspace area (planar) or volume within the strokes, limits and dead points",
               batch=workspace_measures, supports=_e2_supports)
WORKSPACE_VOLUME = Objective("workspace_volume", workspace_volume, needs_trajectory=False, unit="m² or m³",
                             description="sampled workspace area or volume (randomised QMC or occupancy)",
                             supports=_workspace_refusal)
