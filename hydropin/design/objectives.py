"""Design objectives of paper §V, made precise in physics.md §9 (all to be *maximised*).

=====  ==========================================================  =========  ===================
name   formula                                                     unit       needs
=====  ==========================================================  =========  ===================
e1     √det(J_cᵀ J_c),  J_c = J_e G⁻¹ at q_nominal                 m/m (1)    kinematics
e2     area of {p_tip(q) : |x_i(q)| ≤ L_i/2 ∀ i}                    m²         kinematics
e3     max_t ‖J_e^{−T} Gᵀ f(t)‖₂ over a valve step response         N          a simulation
=====  ==========================================================  =========  ===================

* J_e is the 3×nv linear Jacobian of the end-effector frame (LOCAL_WORLD_ALIGNED), G = ∂l/∂q the
  m×nv moment-arm matrix. For a planar arm J_c has a zero row (the joint-axis direction) and
  √det(J_cᵀ J_c) equals |det| of the planar 2×2 map — the paper's √det(J_c J_cᵀ) in the plane
  (tip velocity per unit cylinder velocity). Needs m = nv (G square).
* e2 integrates the area element √det(J_eᵀ J_e) (= |det J_planar|) over the joint-space set
  within the strokes. That set is a box when every cylinder spans exactly one joint and every
  joint has one cylinder (paper_2dof): its edges are found per joint by root finding on x_i(q_j)
  (the connected interval containing q_nominal), and the integral uses Gauss–Legendre quadrature.
  The area is exact when the tip map is one-to-one on the box (no elbow flip through q_2 = 0
  inside it, which holds on the paper's design space); nv = 2 only (an area).
* e3: the step u = +``amplitude`` on every valve from the gravity-balanced rest state at
  q_nominal for ``duration``; ``ee_force`` of the Trajectory is pinv(J_eᵀ) Gᵀ f (= J_e^{−T} Gᵀ f on
  the planar 2×2 part). The maximum is taken over the output samples and refined by a parabola
  through the largest sample and its neighbours (uniform output grid).

User objectives are :class:`Objective` objects wrapping ``f(robot, trajectory) -> float``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hydropin.errors import DesignError

GAUSS_ORDER = 16


@dataclass(frozen=True)
class Objective:
    """A named scalar design objective (maximised).

    Parameters
    ----------
    name : str
    func : callable f(robot, trajectory) -> float
        ``trajectory`` is the step response (see :class:`hydropin.design.problem.StepResponse`)
        when ``needs_trajectory``, else None. Must be a module-level function to run in worker
        processes. It may raise :class:`~hydropin.design.space.InfeasibleDesignError`.
    needs_trajectory : bool
    unit, description : str
    """

    name: str
    func: Callable
    needs_trajectory: bool = True
    unit: str = ""
    description: str = ""

    def __call__(self, robot, trajectory=None) -> float:
        return float(self.func(robot, trajectory))


# --------------------------------------------------------------------------- e1
def cylinder_jacobian(robot, q=None, data=None) -> np.ndarray:
    """J_c = J_e G⁻¹, shape (3, m): tip velocity [m/s] per cylinder velocity [m/s]."""
    from hydropin.kinematics import cylinder_kinematics, point_jacobian_frame

    if robot.m != robot.nv:
        raise DesignError(f"e1 needs as many cylinders as joints (G square); robot '{robot.name}' has m = {robot.m}, nv = {robot.nv}.")
    if robot.end_effector_id is None:
        raise DesignError(f"e1/e2/e3 need an end effector; robot '{robot.name}' has none (set `end_effector` in its annotations).")
    data = robot.data() if data is None else data
    q = robot.q_nominal if q is None else q
    G = cylinder_kinematics(robot, data, q).G
    Je = point_jacobian_frame(robot, data, q)
    return np.linalg.solve(G.T, Je.T).T


def manipulability(robot, trajectory=None, *, q=None) -> float:
    """e1 = √det(J_cᵀ J_c) at ``q`` (default q_nominal) [dimensionless]."""
    Jc = cylinder_jacobian(robot, q)
    sv = np.linalg.svd(Jc, compute_uv=False)
    return float(np.prod(sv[: min(Jc.shape)]))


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


def stroke_box(robot, *, step: float = 0.01) -> np.ndarray:
    """Joint intervals (nv, 2) [rad or m] on which every piston stays within ±L/2.

    Needs each cylinder to span exactly one joint and each joint to carry exactly one cylinder;
    returns, per joint, the connected interval around q_nominal (bounded by the URDF limits).
    """
    from scipy.optimize import brentq

    from hydropin.kinematics import cylinder_lengths

    model = robot.model
    spans = cylinder_joints(robot)
    joints = [next(iter(s)) for s in spans if len(s) == 1]
    if len(joints) != len(spans) or sorted(joints) != list(range(1, model.njoints)) or robot.nq != robot.nv:
        raise DesignError(
            f"e2 (workspace) needs every cylinder to span exactly one joint and every joint to carry one cylinder; "
            f"robot '{robot.name}' has cylinders spanning joints {[sorted(s) for s in spans]} of {model.njoints - 1}."
        )
    data = robot.data()
    half = 0.5 * robot.params.stroke
    mid = robot.params.mid_length
    q0 = robot.q_nominal
    box = np.empty((robot.nv, 2))
    for i, j in enumerate(joints):
        k = model.idx_qs[j]

        def g(t: float, sign: float) -> float:
            q = q0.copy()
            q[k] = t
            return sign * (cylinder_lengths(robot, data, q)[i] - mid[i]) - half[i]

        lo_lim = max(float(model.lowerPositionLimit[k]), q0[k] - np.pi) if np.isfinite(model.lowerPositionLimit[k]) else q0[k] - np.pi
        hi_lim = min(float(model.upperPositionLimit[k]), q0[k] + np.pi) if np.isfinite(model.upperPositionLimit[k]) else q0[k] + np.pi
        for col, direction, limit in ((0, -1.0, lo_lim), (1, 1.0, hi_lim)):
            t_prev, t = q0[k], q0[k]
            edge = limit
            while (t - limit) * direction < 0:
                t = q0[k] + direction * min(abs(limit - q0[k]), abs(t - q0[k]) + step)
                hit = [s for s in (1.0, -1.0) if g(t, s) >= 0]
                if hit:
                    edge = brentq(g, t_prev, t, args=(hit[0],), xtol=1e-13)
                    break
                t_prev = t
            box[i, col] = edge
    return box


def workspace_area(robot, trajectory=None, *, order: int = GAUSS_ORDER) -> float:
    """e2: area [m²] of the tip positions reachable with every piston within its stroke."""
    from hydropin.kinematics import point_jacobian_frame

    if robot.nv != 2:
        raise DesignError(f"e2 (workspace area) is defined for 2-DOF arms; robot '{robot.name}' has nv = {robot.nv}.")
    if robot.end_effector_id is None:
        raise DesignError(f"e2 needs an end effector; robot '{robot.name}' has none.")
    box = stroke_box(robot)
    nodes, weights = np.polynomial.legendre.leggauss(order)
    data = robot.data()
    c = 0.5 * (box[:, 1] + box[:, 0])
    h = 0.5 * (box[:, 1] - box[:, 0])
    total = 0.0
    for a, wa in zip(nodes, weights):
        for b, wb in zip(nodes, weights):
            q = c + h * np.array([a, b])
            Je = point_jacobian_frame(robot, data, q)
            total += wa * wb * np.sqrt(max(np.linalg.det(Je.T @ Je), 0.0))
    return float(total * h[0] * h[1])


# --------------------------------------------------------------------------- e3
def peak(t: np.ndarray, y: np.ndarray) -> float:
    """max(y), refined by a parabola through the largest sample and its neighbours (uniform t)."""
    y = np.asarray(y, dtype=float)
    i = int(np.argmax(y))
    if 0 < i < y.size - 1:
        dt = np.diff(t[i - 1:i + 2])
        if abs(dt[0] - dt[1]) <= 1e-9 * abs(dt[0]):
            den = 2.0 * y[i] - y[i - 1] - y[i + 1]
            if den > 0:
                return float(y[i] + (y[i + 1] - y[i - 1]) ** 2 / (8.0 * den))
    return float(y[i])


def endpoint_force(robot, trajectory) -> float:
    """e3: peak of ‖J_e^{−T} Gᵀ f(t)‖₂ over the step response [N]."""
    if trajectory is None:
        raise DesignError("e3 needs the step-response trajectory.")
    F = np.asarray(trajectory.ee_force)
    if F.ndim != 2 or F.shape[1] != 3:
        raise DesignError(f"e3 needs `ee_force` of shape (N, 3) in the trajectory (an end effector), got {F.shape}.")
    return peak(np.asarray(trajectory.t), np.linalg.norm(F, axis=1))


E1 = Objective("e1", manipulability, needs_trajectory=False, unit="1",
               description="cylinder-space manipulability √det(J_cᵀJ_c) at q_nominal")
E2 = Objective("e2", workspace_area, needs_trajectory=False, unit="m²",
               description="workspace area within the strokes")
E3 = Objective("e3", endpoint_force, needs_trajectory=True, unit="N",
               description="peak endpoint force of the valve step response")

BUILTIN = {"e1": E1, "e2": E2, "e3": E3}


def get_objective(obj) -> Objective:
    """An :class:`Objective` from a built-in name ('e1', 'e2', 'e3') or an Objective."""
    if isinstance(obj, Objective):
        return obj
    if isinstance(obj, str):
        if obj not in BUILTIN:
            raise DesignError(f"unknown objective {obj!r}; built-ins are {sorted(BUILTIN)}, or pass an Objective(name, f(robot, traj)).")
        return BUILTIN[obj]
    if callable(obj):
        name = getattr(obj, "__name__", "user")
        return Objective(name, obj)
    raise DesignError(f"an objective must be a name {sorted(BUILTIN)}, an Objective or a callable f(robot, traj); got {obj!r}.")
