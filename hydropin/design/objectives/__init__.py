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
  the product of J_c's singular values over the rank of the task space the cylinders drive (that of
  J_e,S, the tip Jacobian's columns of the cylinder-driven joints S: an arm whose cylinders turn
  parallel axes, such as Unitree Z1's joints 2-4, has a planar e1 however many other joints it has;
  a base design where e1 is zero or round-off is refused when the problem is built), which for a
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

The objectives live by kind: :mod:`~hydropin.design.objectives.kinematic` (e1, moment arm, force
capacity, the stroke box), :mod:`~hydropin.design.objectives.workspace` (e2: exact area, sampled
volume), :mod:`~hydropin.design.objectives.response` (e3, stroke margin, peak pressure and flow,
supply energy), :mod:`~hydropin.design.objectives.task` (tracking, saturation time of a controller's
task); :mod:`~hydropin.design.objectives.registry` names the built-ins (:data:`BUILTIN`,
:func:`get_objective`) and makes posture sets (:func:`over_postures`). Every name is importable from
this package.
"""

from hydropin.design.objectives.base import Objective
from hydropin.design.objectives.kinematic import (
    E1,
    FORCE_CAPACITY,
    MOMENT_ARM,
    batch_kinematics,
    cylinder_jacobian,
    cylinder_joints,
    driven_velocities,
    force_capacity,
    manipulability,
    moment_arm,
    stroke_box,
    stroke_probes,
)
from hydropin.design.objectives.registry import BUILTIN, get_objective, over_postures
from hydropin.design.objectives.response import (
    E3,
    HYDRAULIC_ENERGY,
    PEAK_FLOW,
    PEAK_PRESSURE,
    STROKE_MARGIN,
    endpoint_force,
    hydraulic_energy,
    peak,
    peak_flow,
    peak_pressure,
    stroke_margin,
)
from hydropin.design.objectives.task import SATURATION_TIME, TRACKING, saturation_time, tracking
from hydropin.design.objectives.workspace import (
    E2,
    GAUSS_ORDER,
    WORKSPACE_MAX_SAMPLES,
    WORKSPACE_METHODS,
    WORKSPACE_REPLICATES,
    WORKSPACE_SAMPLES,
    WORKSPACE_VOLUME,
    WorkspaceEstimate,
    workspace_area,
    workspace_areas,
    workspace_estimate,
    workspace_measure,
    workspace_measures,
    workspace_volume,
)

#: The names tests/test_design_speed.py imports (the batched kinematics and the stroke box's probes).
_batch_kinematics, _probes = batch_kinematics, stroke_probes

__all__ = ["BUILTIN", "E1", "E2", "E3", "FORCE_CAPACITY", "GAUSS_ORDER", "HYDRAULIC_ENERGY", "MOMENT_ARM",
           "Objective", "PEAK_FLOW", "PEAK_PRESSURE", "SATURATION_TIME", "STROKE_MARGIN", "TRACKING",
           "WORKSPACE_MAX_SAMPLES", "WORKSPACE_METHODS", "WORKSPACE_REPLICATES", "WORKSPACE_SAMPLES",
           "WORKSPACE_VOLUME", "WorkspaceEstimate", "batch_kinematics", "cylinder_jacobian", "cylinder_joints",
           "driven_velocities", "endpoint_force", "force_capacity", "get_objective", "hydraulic_energy",
           "manipulability", "moment_arm", "over_postures", "peak", "peak_flow", "peak_pressure", "saturation_time",
           "stroke_box", "stroke_margin", "stroke_probes", "tracking", "workspace_area", "workspace_areas",
           "workspace_estimate", "workspace_measure", "workspace_measures", "workspace_volume"]
