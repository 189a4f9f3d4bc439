"""Reference engine: the full hydraulic RHS in numpy + ``pinocchio.aba`` (physics.md §1–§4).

Readable on purpose: it is the ground truth the compiled engine is tested against, state by
state. Validation happens at the door (``simulate``, ``Robot.state``), never here.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np
import pinocchio as pin

from hydropin import hydraulics
from hydropin.kinematics import cylinder_kinematics, point_jacobian_frame
from hydropin.representations import get_representation


class Evaluation(NamedTuple):
    """Everything the RHS computes at one state (used for derived trajectory quantities)."""

    dx: np.ndarray
    kin: object
    v_cap: np.ndarray
    v_head: np.ndarray
    p_cap: np.ndarray
    p_head: np.ndarray
    q_cap: np.ndarray
    q_head: np.ndarray
    u: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    external_force: np.ndarray
    force_jacobian: np.ndarray | None   # (3, nv) linear Jacobian of the external force's frame


def external_force_function(robot, external_force) -> Callable[[float], np.ndarray] | None:
    """Normalise an external force (None, constant (3,), or callable d(t) -> (3,) [N], world frame)."""
    from hydropin.errors import SimulationError

    if external_force is None:
        return None
    if callable(external_force):
        def force(t: float) -> np.ndarray:
            try:
                d = np.asarray(external_force(t), dtype=float)
            except (TypeError, ValueError) as exc:
                raise SimulationError(f"`external_force` at t = {t:.6g} s did not return numbers: {exc}.") from None
            if d.shape != (3,) or not np.all(np.isfinite(d)):
                raise SimulationError(f"`external_force` returned {d!r} at t = {t:.6g} s; expected a finite (3,) world-frame force [N].")
            return d

        return force
    try:
        d = np.asarray(external_force, dtype=float)
    except (TypeError, ValueError):
        d = np.full(1, np.nan)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise SimulationError(f"`external_force` must be a finite (3,) world-frame force [N] or a callable d(t); got {external_force!r}.")
    return lambda t: d


class ReferenceRHS:
    """Callable ``f(t, x) -> ẋ`` for one robot, representation, input and external force.

    Parameters
    ----------
    robot : Robot
    representation : str or Representation
    inputs : hydropin.inputs.Input
    external_force : (3,) array or callable d(t) -> (3,) [N], optional
        World-frame force at the origin of ``external_force_frame``.
    casimir_reference : {"mid", "area"}
    external_force_frame : str, optional
        Frame the force acts at; default the robot's end effector.

    Attributes
    ----------
    count : int
        Number of RHS evaluations so far.
    """

    def __init__(self, robot, representation, inputs, external_force=None, casimir_reference: str = "mid",
                 external_force_frame: str | None = None):
        from hydropin.errors import HydropinError, SimulationError
        from hydropin.kinematics import frame_id

        self.robot = robot
        self.rep = get_representation(representation, robot, reference=casimir_reference)
        self.inputs = inputs
        self.external_force = external_force_function(robot, external_force)
        self.force_frame = None
        if self.external_force is not None:
            try:
                self.force_frame = frame_id(robot, external_force_frame)
            except HydropinError as exc:
                raise SimulationError(f"`external_force`: {exc} Pass `external_force_frame=` a frame name.") from None
        self.data = robot.data()
        self.count = 0
        self._nq, self._nv, self._m = robot.nq, robot.nv, robot.m

    def evaluate(self, t: float, x: np.ndarray, dynamics: bool = True) -> Evaluation:
        """All intermediate quantities at state ``x`` (nx,) and time ``t`` [s].

        With ``dynamics=False`` the accelerations and rates are skipped (``dx`` is None).
        """
        robot, p, fl = self.robot, self.robot.params, self.robot.fluid
        nq, nv, m = self._nq, self._nv, self._m
        q, v = x[:nq], x[nq:nq + nv]
        h1, h2 = x[nq + nv:nq + nv + m], x[nq + nv + m:]
        kin = cylinder_kinematics(robot, self.data, q, v)
        v_cap, v_head = hydraulics.volumes(p, kin.x)
        p_cap, p_head = self.rep.pressures(v_cap, v_head, h1, h2)
        u = np.broadcast_to(self.inputs(t, x), (m,)).astype(float)
        q_cap, q_head = hydraulics.valve_flows(u, p_cap, p_head, p.flow_coefficient, fl.supply_pressure,
                                               fl.tank_pressure, fl.valve_regularization)
        force = self.rep.force(kin.x, kin.xdot, v_cap, v_head, p_cap, p_head, h1, h2)
        tau = kin.G.T @ force - robot.joint_damping * v
        d = np.zeros(3)
        Je = None
        if self.external_force is not None:
            d = self.external_force(t)
            Je = point_jacobian_frame(robot, self.data, q, self.force_frame, kinematics_done=True)
            tau = tau + Je.T @ d
        dx = None
        if dynamics:
            a = pin.aba(robot.model, self.data, q, v, tau)
            dh1, dh2 = self.rep.rates(kin.xdot, v_cap, v_head, p_cap, p_head, q_cap, q_head, h1, h2)
            dx = np.concatenate([v, a, dh1, dh2])
        return Evaluation(dx, kin, v_cap, v_head, p_cap, p_head, q_cap, q_head, u, force, tau, d, Je)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        self.count += 1
        # A fresh array every call: scipy's RK keeps references to returned arrays (style.md).
        return self.evaluate(t, x).dx
