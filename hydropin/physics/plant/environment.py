"""Environment loads: springs and dampers, penalty contacts with friction, joint limits and joint friction.

Step of the data flow: *robot -> engines* (elements of :mod:`hydropin.physics.plant.base`). Each load is a
state-dependent joint torque written once against ``xp``; both engines evaluate it (the compiled
engine in generated C), and every stiffness, damping and friction number is a runtime parameter.
Attach loads with ``robot.with_environment(...)``; the joint-limit torque is on by default for every
joint with finite URDF limits (``robot.with_joint_limits(False)`` turns it off), and the URDF's
``<dynamics friction>`` becomes a joint Coulomb friction.

Conventions (docs/control.md): forces in the world frame [N], at a point fixed in a named frame
(coordinates in that frame [m]); the joint torque is ``Jᵀ F`` with ``J`` the point's linear Jacobian.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from hydropin.cache import memo, model_memo
from hydropin.errors import ModelError, StateError
from hydropin.physics.frames import resolve_joint
from hydropin.physics.plant.base import Element, PlantContext, frame_anchor

__all__ = ["Spring", "Contact", "JointLimits", "JointFriction", "JointServo", "MimicCoupling", "urdf_mimics", "spring",
           "contact", "ground", "wall",
           "joint_servo",
           "default_loads", "limited_joints", "LIMIT_FREQUENCY", "LIMIT_PENETRATION", "stall_torque", "standing_state"]

#: Default natural frequency of the joint-limit spring on the joint's own inertia [Hz] (critically damped).
LIMIT_FREQUENCY = 50.0
#: Penetration past a limit at which the default limit spring holds the cylinders' stall torque [rad or m].
LIMIT_PENETRATION = 1e-3
#: The deepest a robot may stand in its penalty contacts (:func:`standing_state`) [m].
MAX_SINK = 0.05


def _is_real(value) -> bool:
    """A real number (Python or numpy), not a bool and not text ("1e6" or True would pass float())."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _reals(value, name: str, what: str) -> np.ndarray:
    """``value`` as a float array, refusing booleans and text (also inside a sequence) by name."""
    arr = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
    items = arr.ravel().tolist() if arr.dtype == object else None
    if isinstance(value, (str, bytes, bool, np.bool_)) or arr.dtype.kind in "bUSO" and (
            items is None or not all(_is_real(v) for v in items)):
        raise ModelError(f"{what}: `{name}` must be numbers (not text or booleans), got {value!r:.80}.")
    return np.asarray(value, dtype=float)


def _positive_number(value, name: str, what: str, allow_zero: bool = True) -> float:
    if not _is_real(value) and not (isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iuf"):
        raise ModelError(f"{what}: `{name}` must be a finite number {'>= 0' if allow_zero else '> 0'} (not text or "
                         f"a boolean), got {value!r}.")
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = float("nan")
    if not (np.isfinite(x) and (x >= 0 if allow_zero else x > 0)):
        raise ModelError(f"{what}: `{name}` must be a finite number {'>= 0' if allow_zero else '> 0'}, "
                         f"got {value!r}.")
    return x


def _vec3(value, name: str, what: str, unit: bool = False) -> np.ndarray:
    try:
        a = _reals(value, name, what)
    except (TypeError, ValueError):
        a = np.full(1, np.nan)
    if a.shape == ():
        a = np.full(3, float(a))
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ModelError(f"{what}: `{name}` must be 3 finite numbers, got {value!r}.")
    if unit:
        # scaled by its largest entry first: the norm of (1e300, 1e300, 1e300) overflows to inf (and the
        # direction to zero), that of (1e-200, ...) underflows to 0
        big = float(np.max(np.abs(a)))
        if not big > 0:
            raise ModelError(f"{what}: `{name}` must be a non-zero direction, got {value!r}.")
        a = a / big
        a = a / float(np.linalg.norm(a))
    return a


def _point_motion(ctx: PlantContext, joint: int, point, xp):
    """World position r (3,), velocity ṙ (3,) and linear Jacobian J (3, nv) of a point fixed in a joint frame."""
    r, J = ctx.point(joint, xp.const(point))
    return r, xp.matvec(J, ctx.v), J


class Spring(Element):
    """Spring and damper from a point of a frame to a world anchor: ``F = −K (r − r₀) − D ṙ`` [N].

    ``K``, ``D`` are per world axis (3,) [N/m], [N·s/m]; ``r₀`` the anchor [m] (default: where the
    point is at the robot's nominal posture).
    """

    kind = "spring"

    def __init__(self, frame: str, stiffness, damping=0.0, *, point=(0.0, 0.0, 0.0), anchor=None) -> None:
        what = f"spring at '{frame}'"
        self.frame, self.point = frame, _vec3(point, "point", what)
        self.stiffness = _vec3(stiffness, "stiffness", what)
        self.damping = _vec3(damping, "damping", what)
        if np.any(self.stiffness < 0) or np.any(self.damping < 0):
            raise ModelError(f"{what}: `stiffness` and `damping` must be >= 0 (per world axis).")
        self.anchor = None if anchor is None else _vec3(anchor, "anchor", what)

    def _anchor(self, robot):
        return frame_anchor(robot, self.frame, self.point, what=f"spring at '{self.frame}'")

    def check(self, robot) -> None:
        self._joint, self._pt = self._anchor(robot)

    def key(self, robot) -> str:
        jid, pt = self._anchor(robot)
        return f"{jid}:" + ",".join(f"{v:.17g}" for v in pt)

    def numbers(self, robot) -> np.ndarray:
        anchor = self.anchor
        if anchor is None:
            import pinocchio as pin

            jid, pt = self._anchor(robot)
            data = robot.model.createData()
            pin.forwardKinematics(robot.model, data, robot.q_nominal)
            anchor = data.oMi[jid].act(pt)
        return np.concatenate([self.stiffness, self.damping, anchor])

    def torque(self, xp, ctx, p):
        jid, pt = self._joint, self._pt
        r, rd, J = _point_motion(ctx, jid, pt, xp)
        F = -p[0:3] * (r - p[6:9]) - p[3:6] * rd
        return xp.matvec(xp.transpose(J), F)


class Contact(Element):
    """Unilateral penalty contact of a point with a plane, with regularised Coulomb friction.

    Penetration ``δ = −n·(r − o)`` (> 0 inside), normal force
    ``F_n = max(k δ + c δ̇ min(δ/δ_t, 1), 0)`` for δ > 0 (the damping ramps in over ``transition``
    δ_t, so the force has no step at touch-down, and the contact never pulls), friction
    ``F_t = −μ F_n v_t / √(|v_t|² + v_s²)`` with ``v_t`` the tangential point velocity.

    Parameters
    ----------
    frame : str
        Frame the contact point is fixed in; ``point`` its coordinates there [m].
    normal : (3,) direction
        Plane normal, pointing out of the obstacle (world frame).
    origin : (3,) [m]
        A point of the plane.
    stiffness [N/m], damping [N·s/m], friction [-], slip_velocity [m/s], transition [m]
    """

    kind = "contact"

    def __init__(self, frame: str, point=(0.0, 0.0, 0.0), *, normal=(0.0, 0.0, 1.0), origin=(0.0, 0.0, 0.0),
                 stiffness: float = 1e6, damping: float = 2e3, friction: float = 0.8, slip_velocity: float = 1e-3,
                 transition: float = 1e-4) -> None:
        what = f"contact at '{frame}'"
        self.frame, self.point = frame, _vec3(point, "point", what)
        self.normal = _vec3(normal, "normal", what, unit=True)
        self.origin = _vec3(origin, "origin", what)
        self.stiffness = _positive_number(stiffness, "stiffness", what, allow_zero=False)
        self.damping = _positive_number(damping, "damping", what)
        self.friction = _positive_number(friction, "friction", what)
        self.slip_velocity = _positive_number(slip_velocity, "slip_velocity", what, allow_zero=False)
        self.transition = _positive_number(transition, "transition", what, allow_zero=False)

    def check(self, robot) -> None:
        self._joint, self._pt = frame_anchor(robot, self.frame, self.point, what=f"contact at '{self.frame}'")

    def anchor(self, robot) -> tuple[int, np.ndarray]:
        """The contact point on ``robot``: ``(joint index, (3,) point in that joint's frame [m])`` (checked)."""
        self.check(robot)
        return self._joint, np.asarray(self._pt, dtype=float)

    def key(self, robot) -> str:
        self.check(robot)
        return f"{self._joint}:" + ",".join(f"{v:.17g}" for v in self._pt)

    def numbers(self, robot) -> np.ndarray:
        return np.concatenate([self.normal, self.origin, [self.stiffness, self.damping, self.transition,
                                                          self.friction, self.slip_velocity]])

    def forces(self, xp, ctx, p):
        """``(F (3,) world force [N], F_n normal force [N], δ penetration [m], J (3, nv))``."""
        r, rd, J = _point_motion(ctx, self._joint, self._pt, xp)
        n, o = p[0:3], p[3:6]
        k, c, dt, mu, vs = p[6], p[7], p[8], p[9], p[10]
        delta = -xp.dot(n, r - o)
        ddelta = -xp.dot(n, rd)
        pen = xp.maximum(delta, 0.0)
        fn = xp.where(delta > 0, xp.maximum(k * pen + c * ddelta * xp.minimum(pen / dt, 1.0), 0.0), 0.0 * delta)
        vt = rd - n * xp.dot(n, rd)
        ft = -(mu * fn / xp.sqrt(xp.dot(vt, vt) + vs * vs)) * vt
        return n * fn + ft, fn, delta, J

    def torque(self, xp, ctx, p):
        F, _, _, J = self.forces(xp, ctx, p)
        return xp.matvec(xp.transpose(J), F)


def contact(frame: str, point=(0.0, 0.0, 0.0), **options: Any) -> Contact:
    """A penalty contact of a frame point with a plane (see :class:`Contact`)."""
    return Contact(frame, point, **options)


def ground(frames: Sequence[str] | str, *, height: float = 0.0, points=None, **options: Any) -> list[Contact]:
    """Contacts of each frame's point with the horizontal ground ``z = height`` (normal +z)."""
    names = [frames] if isinstance(frames, str) else list(frames)
    if not _is_real(height) or not np.isfinite(height):
        raise ModelError(f"ground: `height` must be a finite number of metres (not text or a boolean), got {height!r}.")
    pts = [(0.0, 0.0, 0.0)] * len(names) if points is None else list(points)
    if len(pts) != len(names):
        raise ModelError(f"ground: {len(names)} frames but {len(pts)} points; give one point per frame.")
    return [Contact(f, p, normal=(0.0, 0.0, 1.0), origin=(0.0, 0.0, float(height)), **options)
            for f, p in zip(names, pts)]


def wall(frame: str, point=(0.0, 0.0, 0.0), *, normal, origin, **options: Any) -> Contact:
    """A penalty contact with a wall: the plane through ``origin`` [m] with outward ``normal``."""
    return Contact(frame, point, normal=normal, origin=origin, **options)


def spring(frame: str, stiffness, damping=0.0, **options: Any) -> Spring:
    """A spring and damper from a frame point to a world anchor (see :class:`Spring`)."""
    return Spring(frame, stiffness, damping, **options)


# ----------------------------------------------------------------------------- joints
def limited_joints(model) -> list[tuple[int, int, float, float]]:
    """``(joint id, v index, lower, upper)`` of the 1-DOF joints with finite limits lower < upper
    (0/0 limits, as in example-robot-data's double pendulum, count as none)."""
    out = []
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    for jid in range(1, model.njoints):
        j = model.joints[jid]
        if j.nq != 1 or j.nv != 1:
            continue
        a, b = float(lo[j.idx_q]), float(hi[j.idx_q])
        if np.isfinite(a) and np.isfinite(b) and a < b:
            out.append((jid, int(j.idx_v), a, b))
    return out


def _joint_inertia(robot) -> np.ndarray:
    """Diagonal of the mass matrix at the nominal posture (nv,) [kg·m² or kg]."""
    import pinocchio as pin

    def make():
        data = robot.model.createData()
        return np.diag(pin.crba(robot.model, data, robot.q_nominal)).copy()

    return model_memo(robot, ("joint_inertia",), make)


def stall_torque(robot) -> np.ndarray:
    """Σ_i |G_ij| max(A+, A−)(p_s − p_t) per joint at the nominal posture (nv,) [N·m or N]: the most
    the cylinders can push a joint with."""
    def make():
        if not robot.m:
            return np.zeros(robot.nv)
        from hydropin.physics.kinematics import nominal_kinematics  # Pinocchio-backed: imported on use

        G = nominal_kinematics(robot).G    # the rest state's kinematics at q_nominal: kept per design
        p, fl = robot.params, robot.fluid
        force = np.maximum(p.cap_area, p.head_area) * max(fl.supply_pressure - fl.tank_pressure, 0.0)
        return np.abs(G).T @ force

    return memo(robot, ("stall_torque",), make)


class JointLimits(Element):
    """Smooth torque at the URDF joint position limits: past a limit (penetration δ), a spring ``k δ``
    and a damper ``c q̇`` whose strength ramps in over ``transition`` [rad or m]; it only pushes back.
    Zero inside the limits, so results there are those of the free joint.

    Default stiffness: the larger of a :data:`LIMIT_FREQUENCY` oscillator on the joint's own inertia at
    the nominal posture, ``M_jj ω²``, and the cylinders' stall torque on the joint over
    :data:`LIMIT_PENETRATION` (so a cylinder pushing at full supply pressure goes at most about that far
    past the limit); damping critical on that inertia, ``c = 2 √(k M_jj)``.

    Parameters
    ----------
    enabled : bool
        False: no limit torque at all.
    stiffness, damping : float or mapping joint name -> value, optional
    transition : float [rad or m]
    """

    kind = "joint_limits"

    def __init__(self, enabled: bool = True, *, stiffness=None, damping=None, transition: float = 1e-3) -> None:
        self.enabled = bool(enabled)
        self.stiffness, self.damping = stiffness, damping
        self.transition = _positive_number(transition, "transition", "joint limits", allow_zero=False)

    def _joints(self, robot):
        return model_memo(robot, ("limited_joints",), lambda: limited_joints(robot.model)) if self.enabled else []

    def key(self, robot) -> str:
        return ",".join(str(iv) for _, iv, _, _ in self._joints(robot))

    def _per_joint(self, robot, joints: list, value, default: np.ndarray, name: str) -> np.ndarray:
        if value is None:
            return default
        if isinstance(value, dict):
            out = default.copy()
            names = [robot.model.names[j] for j, _, _, _ in joints]
            for k, v in value.items():
                if k not in names:
                    raise ModelError(f"joint limits: `{name}` names '{k}', which is not a limited joint of robot "
                                     f"'{robot.name}' (limited joints: {names}).")
                out[names.index(k)] = _positive_number(v, name, "joint limits")
            return out
        return np.full(len(joints), _positive_number(value, name, "joint limits"))

    def numbers(self, robot) -> np.ndarray:
        joints = self._joints(robot)
        if not joints:
            return np.zeros(0)
        iv = [i for _, i, _, _ in joints]
        M = _joint_inertia(robot)[iv]
        w = 2.0 * np.pi * LIMIT_FREQUENCY
        k = self._per_joint(robot, joints, self.stiffness,
                            np.maximum(M * w * w, stall_torque(robot)[iv] / LIMIT_PENETRATION), "stiffness")
        c = self._per_joint(robot, joints, self.damping, 2.0 * np.sqrt(k * M), "damping")
        lo = np.array([a for _, _, a, _ in joints])
        hi = np.array([b for _, _, _, b in joints])
        return np.concatenate([lo, hi, k, c, [self.transition]])

    def torques(self, xp, ctx, p):
        """Per limited joint: the limit torque (n,) [N·m or N] (joint order of :func:`limited_joints`)."""
        n = len(self._index)
        q, v = ctx.q[self._iq], ctx.v[self._index]     # fancy indexing: numpy arrays and casadi SX alike
        lo, hi, k, c, dt = p[0:n], p[n:2 * n], p[2 * n:3 * n], p[3 * n:4 * n], p[4 * n]
        pen = xp.maximum(q - hi, 0.0) + xp.maximum(lo - q, 0.0)
        side = xp.where(q > hi, 1.0, 0.0) - xp.where(q < lo, 1.0, 0.0)   # +1 past upper, −1 past lower, 0 inside
        push = k * pen + c * (side * v) * xp.minimum(pen / dt, 1.0)
        return -side * xp.maximum(push, 0.0)

    def check(self, robot) -> None:
        joints = self._joints(robot)
        self._index = [iv for _, iv, _, _ in joints]
        self._iq = [int(robot.model.joints[j].idx_q) for j, _, _, _ in joints]
        self._nv = robot.nv

    def torque(self, xp, ctx, p):
        if not self._index:
            return None
        if not xp.symbolic:   # numbers inside every limit: the law gives exactly 0 there; skip it (hot path)
            n = len(self._index)
            q = ctx.q[self._iq]
            if ((q <= p[n:2 * n]) & (q >= p[0:n])).all():
                return None
        t = self.torques(xp, ctx, p)
        return xp.scatter(t, self._index, self._nv)


class JointServo(Element):
    """A joint-torque servo for joints without cylinders (electric drives, e.g. HyQ's hip abduction):
    ``τ_j = kp_j (q_ref,j − q_j) − kd_j q̇_j + τ_ff,j`` [N·m or N], numbers per joint (runtime).

    Parameters
    ----------
    joints : names of 1-DOF joints
    kp [N·m/rad], kd [N·m·s/rad] : float or one per joint
    reference : float or one per joint, optional
        Set points [rad or m] (default: the robot's nominal posture).
    feedforward : float or one per joint [N·m or N]
    """

    kind = "joint_servo"

    def __init__(self, joints: Sequence[str], kp, kd=0.0, *, reference=None, feedforward=0.0) -> None:
        self.joints = [joints] if isinstance(joints, str) else list(joints)
        if not self.joints:
            raise ModelError("joint servo: `joints` is empty; name the joints it holds.")
        if len(set(map(repr, self.joints))) != len(self.joints):
            raise ModelError(f"joint servo: `joints` {self.joints} names a joint twice (its gain would count twice); "
                             "name each joint once.")
        for name, value in (("kp", kp), ("kd", kd), ("reference", reference), ("feedforward", feedforward)):
            if value is not None:
                _reals(value, name, "joint servo")
        self.kp, self.kd, self.reference, self.feedforward = kp, kd, reference, feedforward

    def check(self, robot) -> None:
        model = robot.model
        self._iq, self._iv = [], []
        for name in self.joints:
            j = model.joints[resolve_joint(model, name, what=f"joint servo: robot '{robot.name}'")]
            if j.nq != 1 or j.nv != 1:
                raise ModelError(f"joint servo: joint '{name}' has nq = {j.nq}, nv = {j.nv}; it takes 1-DOF joints.")
            self._iq.append(int(j.idx_q))
            self._iv.append(int(j.idx_v))
        self._nv = robot.nv

    def key(self, robot) -> str:
        return ",".join(map(str, self._iv))

    def _values(self, value, name: str) -> np.ndarray:
        n = len(self._iv)
        a = np.atleast_1d(_reals(value, name, "joint servo"))
        if a.ndim != 1 or a.size not in (1, n) or not np.all(np.isfinite(a)):
            raise ModelError(f"joint servo: `{name}` must be a finite number or {n} of them, got {value!r}.")
        return np.broadcast_to(a, (n,)).astype(float)

    def numbers(self, robot) -> np.ndarray:
        ref = robot.q_nominal[self._iq] if self.reference is None else self._values(self.reference, "reference")
        kp, kd = self._values(self.kp, "kp"), self._values(self.kd, "kd")
        if np.any(kp < 0) or np.any(kd < 0):
            raise ModelError("joint servo: `kp` and `kd` must be >= 0.")
        return np.concatenate([kp, kd, ref, self._values(self.feedforward, "feedforward")])

    def torque(self, xp, ctx, p):
        n = len(self._iv)
        q, v = ctx.q[self._iq], ctx.v[self._iv]
        t = p[0:n] * (p[2 * n:3 * n] - q) - p[n:2 * n] * v + p[3 * n:4 * n]
        return xp.scatter(t, self._iv, self._nv)


def joint_servo(joints: Sequence[str], kp, kd=0.0, **options: Any) -> JointServo:
    """A PD joint-torque servo for joints without cylinders (see :class:`JointServo`)."""
    return JointServo(joints, kp, kd, **options)


#: Default regularisation velocity v_f [rad/s or m/s] of the joint friction: below it the friction acts as a
#: viscous damper of slope F_c / v_f. The URDF's ``<dynamics friction>`` of a small arm (1 to 2 N·m on links of
#: 1e-3 kg·m²) at 1e-3 rad/s makes time constants of microseconds (an explicit integrator crawls); at 0.05 rad/s
#: (3 °/s) the friction is still full above a few degrees per second. See docs/annotations.md.
DEFAULT_FRICTION_VELOCITY = 0.05


class JointFriction(Element):
    """Coulomb joint friction ``τ_f = −F_c tanh(q̇ / v_f)`` [N·m or N], from the URDF's
    ``<dynamics friction>`` (Pinocchio's ``model.friction``, as the annotations' ``joint_friction`` left it)
    unless given; ``velocity`` v_f default :data:`DEFAULT_FRICTION_VELOCITY`."""

    kind = "joint_friction"

    def __init__(self, friction=None, *, velocity: float = DEFAULT_FRICTION_VELOCITY) -> None:
        self.friction = None if friction is None else np.asarray(friction, dtype=float)
        self.velocity = _positive_number(velocity, "velocity", "joint friction", allow_zero=False)

    def _values(self, robot) -> np.ndarray:
        f = np.asarray(robot.model.friction, dtype=float) if self.friction is None else self.friction
        f = np.broadcast_to(f, (robot.nv,)).astype(float)
        if not (np.all(np.isfinite(f)) and np.all(f >= 0)):
            raise ModelError(f"joint friction of robot '{robot.name}': expected nv = {robot.nv} finite numbers >= 0 "
                             f"[N·m or N], got {f!r}.")
        return f

    def check(self, robot) -> None:
        self._values(robot)

    def key(self, robot) -> str:
        return "on"

    def numbers(self, robot) -> np.ndarray:
        return np.concatenate([self._values(robot), [self.velocity]])

    def torque(self, xp, ctx, p):
        nv = p.shape[0] - 1
        return -p[:nv] * xp.tanh(ctx.v / p[nv])


def urdf_mimics(text: str | None) -> list[tuple[str, str, float, float]]:
    """``(joint, mimicked joint, multiplier, offset)`` of every URDF ``<mimic>`` element (none without text)."""
    if not text or "<mimic" not in text:
        return []
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return []
    out = []
    for joint in root.iter("joint"):
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") in ("fixed", None):
            continue
        try:
            out.append((joint.get("name"), mimic.get("joint"), float(mimic.get("multiplier", 1.0)),
                        float(mimic.get("offset", 0.0))))
        except ValueError:
            raise ModelError(f"URDF <mimic> of joint '{joint.get('name')}': multiplier and offset must be numbers, got "
                             f"{mimic.get('multiplier')!r} and {mimic.get('offset')!r}.") from None
    return out


class MimicCoupling(Element):
    """URDF ``<mimic>`` joints as a stiff spring-damper on the constraint ``e = q_m − (r q_j + o)``
    (a soft equality constraint, as MuJoCo's): ``τ_m = −(k e + c ė)`` on the mimic joint and ``+r (k e + c ė)``
    on the joint it follows, so the coupling does no net work but its damping's. Default ``k``: a
    :data:`LIMIT_FREQUENCY` × 2 oscillator on the mimic joint's inertia, critically damped.

    Pinocchio 4 builds exact mimic joints only with ``mimic=True``, and its ``aba`` refuses them; hydropin
    loads mimic joints as independent joints and couples them with this load (on by default when the URDF
    has ``<mimic>`` elements; ``robot.with_environment(MimicCoupling(enabled=False))`` turns it off).
    """

    kind = "mimic"

    def __init__(self, enabled: bool = True, *, stiffness=None, damping=None) -> None:
        self.enabled = bool(enabled)
        self.stiffness, self.damping = stiffness, damping

    def _pairs(self, robot):
        if not self.enabled:
            return []
        model = robot.model
        out = []
        for name, ref, mult, off in urdf_mimics(getattr(robot, "urdf_text", None)):
            if not (model.existJointName(name) and model.existJointName(ref)):
                continue
            jm, jr = model.joints[model.getJointId(name)], model.joints[model.getJointId(ref)]
            if jm.nq != 1 or jm.nv != 1 or jr.nq != 1 or jr.nv != 1:
                raise ModelError(f"mimic joint '{name}' (of '{ref}'): only 1-DOF joints can be coupled.")
            out.append((int(jm.idx_q), int(jm.idx_v), int(jr.idx_q), int(jr.idx_v), mult, off))
        return out

    def check(self, robot) -> None:
        self._p = self._pairs(robot)
        self._nv = robot.nv

    def key(self, robot) -> str:
        return ";".join(f"{a},{b},{c},{d}" for a, b, c, d, _, _ in self._p)

    def numbers(self, robot) -> np.ndarray:
        if not self._p:
            return np.zeros(0)
        M = _joint_inertia(robot)[[iv for _, iv, _, _, _, _ in self._p]]
        w = 4.0 * np.pi * LIMIT_FREQUENCY
        k = np.full(len(self._p), float(self.stiffness)) if self.stiffness is not None else np.maximum(M, 1e-6) * w * w
        c = (np.full(len(self._p), float(self.damping)) if self.damping is not None
             else 2.0 * np.sqrt(k * np.maximum(M, 1e-6)))
        return np.concatenate([[m for *_, m, _ in self._p], [o for *_, o in self._p], k, c])

    def torque(self, xp, ctx, p):
        n = len(self._p)
        if not n:
            return None
        tau = None
        for i, (qm, vm, qr, vr, _, _) in enumerate(self._p):
            r, o, k, c = p[i], p[n + i], p[2 * n + i], p[3 * n + i]
            e = ctx.q[qm] - (r * ctx.q[qr] + o)
            de = ctx.v[vm] - r * ctx.v[vr]
            push = k * e + c * de
            t = xp.scatter(xp.stack([-push, r * push]), [vm, vr], self._nv)
            tau = t if tau is None else tau + t
        return tau


def default_loads(robot, given: Sequence[Element]) -> list[Element]:
    """The loads a robot has unless told otherwise: joint limits, the URDF's joint friction and mimic couplings."""
    out: list[Element] = []
    if not any(isinstance(e, JointLimits) for e in given):
        lim = JointLimits()
        if lim._joints(robot):
            out.append(lim)
    if not any(isinstance(e, JointFriction) for e in given):
        if np.any(np.asarray(robot.model.friction, dtype=float) > 0):
            out.append(JointFriction())
    if not any(isinstance(e, MimicCoupling) for e in given):
        mimic = MimicCoupling()
        if mimic._pairs(robot):
            out.append(mimic)
    return out


def _check_sink(robot, contacts, fn: np.ndarray, k: np.ndarray) -> None:
    """Refuse a stance whose penalty contacts would sink deeper than :data:`MAX_SINK` (a contact holds its
    load only at δ = F/k: a soft ground stands the robot far inside it)."""
    depth = fn / k
    if np.max(depth) > MAX_SINK:
        worst = int(np.argmax(depth))
        raise ModelError(
            f"standing_state: robot '{robot.name}' would stand {depth[worst]:.3g} m deep in the ground at contact "
            f"'{contacts[worst].frame}' (normal force {fn[worst]:.4g} N on stiffness {k[worst]:.4g} N/m); a penalty "
            f"contact is meant to sink a few millimetres at most (here up to {MAX_SINK} m). Fix: a stiffness of at "
            f"least {fn[worst] / 2e-3:.3g} N/m (2 mm) for these loads.")


def standing_state(robot, q=None):
    """A static start on the robot's contacts: contact forces that carry the floating base, the base lowered
    so the penalty springs hold them, and chamber pressures whose cylinder forces balance the rest.

    The base is lowered and tilted (roll, pitch) until the penalty springs' normal forces
    ``F_n = k δ`` (one per contact of ``robot.elements``; at rest the regularised friction is zero)
    carry it: the base's six equilibrium rows ``Σ J_c,baseᵀ n F_n = g_base(q)`` hold to 1e-9. The
    cylinder forces then solve the remaining rows ``Gᵀ f = g(q) − Σ J_cᵀ n F_n`` in least squares and
    the pressures split as in ``rest_state`` (``p+ + p− = p_s + p_t``).

    Parameters
    ----------
    robot : Robot
        With a floating base and contacts (``with_environment(hp.environment.ground(...))``).
    q : (nq,) array, optional
        The posture (default: the nominal one, feet on the contact planes).

    Returns
    -------
    state : State
    info : dict
        ``normal_forces`` (k,) [N], ``lowered`` [m], ``tilt`` (roll, pitch) [rad] and ``residual`` (nv,)
        [N·m or N], the torque the
        cylinders leave on joints they do not span (a joint servo's ``feedforward``).
    """
    import pinocchio as pin

    from hydropin.physics.configuration import held_velocity_rows, is_floating_base
    from hydropin.physics.kinematics import PinocchioPoints, cylinder_kinematics

    model = robot.model
    if not is_floating_base(model):
        raise ModelError(f"standing_state: robot '{robot.name}' has a fixed base; use rest_state (load it with "
                         "floating_base=True to stand it on contacts).")
    contacts = [e.bound(robot) for e in robot.elements if isinstance(e, Contact)]
    if not contacts:
        raise ModelError(f"standing_state: robot '{robot.name}' has no contacts; add them with "
                         "robot.with_environment(hp.environment.ground([...feet frames...])).")
    q = robot.q_nominal if q is None else _reals(q, "q", "standing_state")
    q = np.array(q, dtype=float)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise StateError(f"standing_state: `q` must be {robot.nq} finite numbers (the configuration of robot "
                         f"'{robot.name}', with the base's position and unit quaternion first), got shape "
                         f"{q.shape}{'' if q.shape != (robot.nq,) else ' with non-finite entries'}.")
    quat = np.linalg.norm(q[3:7])
    if not abs(quat - 1.0) < 1e-6:
        raise StateError(f"standing_state: the base quaternion q[3:7] = {q[3:7].tolist()} has norm {quat:.6g}, "
                         "not 1; fix: normalise it (x, y, z, w).")
    rows = np.arange(robot.nv)[held_velocity_rows(model)]
    base = [i for i in range(robot.nv) if i not in set(rows.tolist())]

    def normal_columns(qq):
        data = model.createData()
        pts = PinocchioPoints(model, data, qq)
        cols, deltas = [], []
        for c in contacts:
            r, J = pts.motion(c._joint, c._pt)
            cols.append(J.T @ c.normal)
            deltas.append(-float(c.normal @ (r - c.origin)))
        return np.stack(cols, axis=1), np.array(deltas)

    k = np.array([c.stiffness for c in contacts])

    def posed(s):
        """q with the base lowered by s[0] [m] and turned by roll s[1], pitch s[2] [rad] (world axes)."""
        out = q.copy()
        out[2] -= s[0]
        turn = pin.Quaternion(pin.rpy.rpyToMatrix(s[1], s[2], 0.0)) * pin.Quaternion(out[6], *out[3:6])
        out[3:7] = turn.coeffs()
        return out

    def imbalance(s):
        qq = posed(s)
        A, delta = normal_columns(qq)
        fn = k * np.maximum(delta, 0.0)
        g = pin.computeGeneralizedGravity(model, model.createData(), qq)
        return (g - A @ fn)[base], fn

    # Penalty springs hold the forces only at their own penetrations: find the base height and tilt whose
    # penetrations carry the base (Gauss-Newton on the six base rows; three unknowns, so the forces are
    # statically determined by the contact plane).
    g0 = pin.computeGeneralizedGravity(model, model.createData(), q)
    A0, _ = normal_columns(q)
    fn0, *_ = np.linalg.lstsq(A0[base], g0[base], rcond=None)   # at rest: A F_n = g on the base rows
    if np.any(fn0 <= 0):
        raise ModelError(f"standing_state: the contacts cannot carry robot '{robot.name}' at this posture (normal "
                         f"forces {np.round(fn0, 3).tolist()} N); put the contact points under the centre of mass.")
    _check_sink(robot, contacts, fn0, k)
    s = np.array([float(np.mean(fn0 / k)), 0.0, 0.0])
    for _ in range(20):
        res, fn = imbalance(s)
        if np.linalg.norm(res) < 1e-9 * max(1.0, float(np.linalg.norm(g0[base]))):
            break
        J = np.stack([(imbalance(s + h)[0] - imbalance(s - h)[0]) / (2e-7) for h in np.eye(3) * 1e-7], axis=1)
        s = s - np.linalg.lstsq(J, res, rcond=None)[0]
    else:
        raise ModelError(f"standing_state: no base height and tilt balance robot '{robot.name}' on its contacts "
                         f"(residual {np.linalg.norm(res):.3g} N); check the contact frames and stiffness.")
    lowered = float(s[0])
    _check_sink(robot, contacts, fn, k)
    q = posed(s)
    A, _ = normal_columns(q)
    g = pin.computeGeneralizedGravity(model, model.createData(), q)
    load = g - A @ fn
    G = cylinder_kinematics(robot, q, check=False).G
    f, *_ = np.linalg.lstsq(G.T[rows], load[rows], rcond=None)
    residual = load - G.T @ f
    residual[base] = 0.0
    p, fl = robot.params, robot.fluid
    total = fl.supply_pressure + fl.tank_pressure
    p_cap = (f + p.head_area * total) / (p.cap_area + p.head_area)
    return robot.state(q, None, p_cap, total - p_cap), {"normal_forces": fn, "lowered": lowered,
                                                        "tilt": (float(s[1]), float(s[2])), "residual": residual}
