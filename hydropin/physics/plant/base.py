"""The plant around the cylinders: loads and a controller attached to a robot, written once for both engines.

Step of the data flow: *robot -> engines*. A :class:`Robot` carries a tuple of *elements*
(``robot.elements``, plus the joint-limit torque that is on by default): environment loads (springs,
penalty contacts with friction, joint limits and friction, :mod:`hydropin.environment`) and at most
one controller (:mod:`hydropin.control`). Each element is

- structure, baked into generated code and listed by :meth:`Element.key` (which frames, which
  joints, which control law, continuous or sampled);
- runtime numbers (:meth:`Element.numbers`: stiffnesses, gains, the sample period), appended to the
  design's parameter vector after the external force (:mod:`hydropin.physics.schema`), so a sweep over gains
  or contact stiffness reuses one binary;
- states appended to the state vector after the circuit's (a controller's integrators, its held
  command).

Its equations are methods taking the array namespace ``xp`` first (numbers in the reference engine,
casadi symbols in the compiled engine's code generator), like :mod:`hydropin.physics.cylinders`. The RHS of
both engines is then

``u = controller(q, v, G, x, ẋ, p±, z_c, r(t), ṙ(t))`` (or the valve input when there is none),
``τ = Gᵀ f − D v + Σ loads(q, v) + J_eᵀ d``, ``v̇ = ABA(q, v, τ)``.

A state vector is ``[q, v, h1, h2, circuit states, element states]``; the input vector of the
generated code holds the valve commands (no controller) or the controller's targets and their rates.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from hydropin.errors import ModelError
from hydropin.physics.frames import resolve_frame

__all__ = ["Element", "Controller", "PlantContext", "frame_anchor"]


class PlantContext(NamedTuple):
    """What an element's equations read at one state (numbers or symbols; SI units).

    Attributes
    ----------
    q, v : (nq,), (nv,)
    G : (m, nv) cylinder Jacobian ∂l/∂q [m/rad or m/m]
    x, xdot : (m,) piston positions from mid-stroke [m] and velocities [m/s]
    force : (m,) the pressure force A+ p+ − A− p− [N] (what pressure sensors measure)
    spool_limit : (m,) spool travel limits [m] (1e300: none)
    point : callable ``(joint, point) -> (r (3,), J (3, nv))``: world position and linear Jacobian
        of a point fixed in a joint frame.
    """

    q: Any
    v: Any
    G: Any
    x: Any
    xdot: Any
    force: Any
    spool_limit: Any
    point: Any


class Element:
    """One load or controller. Subclasses set ``role`` and implement the methods they need."""

    #: "load" (adds joint torque) or "controller" (computes the valve commands).
    role = "load"
    #: Short name used in messages and state names.
    kind = "element"

    def check(self, robot) -> None:
        """Raise ModelError (naming the element and the fix) if it does not fit ``robot``; may keep what
        the equations need about the robot (joint indices, anchors) on ``self``: only bound copies
        (:meth:`bound`) are used in equations."""

    def bound(self, robot) -> "Element":
        """A copy checked against (and bound to) ``robot``: one element object may serve several robots."""
        import copy

        out = copy.copy(self)
        out.check(robot)
        return out

    def key(self, robot) -> str:
        """The structure generated code bakes in (numbers that are runtime parameters excluded)."""
        raise NotImplementedError

    def numbers(self, robot) -> np.ndarray:
        """Runtime numbers of this element (appended to the parameter vector)."""
        return np.zeros(0)

    def n_state(self, robot) -> int:
        return 0

    def state_names(self, robot) -> list[str]:
        return []

    def state_scale(self, robot) -> np.ndarray:
        """Typical magnitude of each state (the default absolute tolerance is rtol times this)."""
        return np.ones(self.n_state(robot))

    def torque(self, xp, ctx: PlantContext, p):
        """Joint torque (nv,) [N·m or N] of a load, from its numbers ``p``."""
        raise NotImplementedError


class Controller(Element):
    """A controller: computes the valve commands from the state and its targets
    (:mod:`hydropin.control`)."""

    role = "controller"
    kind = "controller"
    #: Sample period [s] (None: continuous time). Sampled controllers hold their command (zero-order hold).
    rate: float | None = None

    def n_input(self, robot) -> int:
        """Columns of the target input the controller reads (targets, then their rates)."""
        raise NotImplementedError

    def command(self, xp, ctx: PlantContext, p, z, r):
        """``(u (m,) [m], rates of z (list))`` of a continuous controller; a sampled one returns the held
        command and no rates."""
        raise NotImplementedError

    def update(self, xp, ctx: PlantContext, p, z, r):
        """The states after a sample instant (sampled controllers): ``z⁺`` as a list of entries."""
        raise NotImplementedError


def frame_anchor(robot, frame, point=(0.0, 0.0, 0.0), *, what: str) -> tuple[int, np.ndarray]:
    """(joint id, point in that joint's frame) of a point given in a named frame's coordinates [m]."""
    model = robot.model
    if isinstance(frame, str):
        fid = resolve_frame(model, frame, what=f"{what}: robot '{robot.name}'")
    else:
        raise ModelError(f"{what}: `frame` must be a frame name (str), got {frame!r}.")
    f = model.frames[fid]
    pt = np.asarray(point, dtype=float)
    if pt.shape != (3,) or not np.all(np.isfinite(pt)):
        raise ModelError(f"{what}: `point` must be 3 finite numbers [m] in frame '{frame}', got {point!r}.")
    return int(f.parentJoint), np.asarray(f.placement.act(pt), dtype=float)
