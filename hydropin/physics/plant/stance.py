"""A floating-base robot standing on the ground: penalty contacts at its feet, a PD servo on the joints no
cylinder moves, and the static start where the contacts carry the base.

Step of the data flow: *robot -> simulate* (a set-up of :mod:`hydropin.physics.plant.environment`'s elements).
:func:`ground_stance` serves the legged robots' application (:mod:`hydropin.apps.quadruped`) and the
gymnasium environments (:mod:`hydropin.envs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hydropin.errors import ModelError
from hydropin.physics.frames import resolve_joint
from hydropin.physics.plant.environment import ground, joint_servo, standing_state

__all__ = ["Stance", "ground_stance"]


@dataclass(frozen=True)
class Stance:
    """A robot standing on its contacts.

    Attributes
    ----------
    robot : Robot
        With the ground contacts and servos attached (no controller).
    state : State
        The static start (:func:`hydropin.environment.standing_state`).
    normal_forces : (k,) array [N]
    driven_joints : list of str
        Joints the cylinders move (the leg controller's channels).
    servo_joints : list of str
        Joints held by the PD servo.
    """

    robot: object
    state: object
    normal_forces: np.ndarray
    driven_joints: list
    servo_joints: list

    def posture(self, joints: Sequence[str] | None = None) -> np.ndarray:
        """The start's angles of ``joints`` (default: the driven joints) [rad]."""
        model = self.robot.model
        names = self.driven_joints if joints is None else list(joints)
        return np.array([self.state.q[model.joints[model.getJointId(n)].idx_q] for n in names])


def ground_stance(robot, feet: Sequence[str], *, servo_joints: Sequence[str] | None = None, stiffness: float = 2e5,
                  damping: float = 2e3, friction: float = 0.8, slip_velocity: float = 1e-3, servo_kp: float = 3000.0,
                  servo_kd: float = 60.0, height: float = 0.0) -> Stance:
    """A floating-base robot on ground contacts at ``feet``, joints without cylinders held by a PD servo.

    Parameters
    ----------
    robot : Robot
        Floating base (``load_robot(..., floating_base=True)``), nominal posture with the feet on the ground.
    feet : frame names
    servo_joints : joint names, optional
        Default: every 1-DOF joint no cylinder moves.
    stiffness [N/m], damping [N·s/m], friction [-], slip_velocity [m/s] : the ground contacts
        (:class:`hydropin.environment.Contact`).
    servo_kp [N·m/rad], servo_kd [N·m·s/rad] : the servo's gains.
    height : float [m]
        Ground height.
    """
    from hydropin.physics.plant.control import spanned_joints

    model = robot.model
    driven = spanned_joints(robot)
    feet = _names(feet, "feet", "frame")
    if servo_joints is None:
        servo_joints = [model.names[j] for j in range(1, model.njoints)
                        if model.joints[j].nq == 1 and model.joints[j].nv == 1 and model.names[j] not in driven]
    else:
        servo_joints = _names(servo_joints, "servo_joints", "joint")
        for name in servo_joints:   # checked before the standing state is searched for
            resolve_joint(model, name, what=f"ground_stance: robot '{robot.name}', `servo_joints`")
    on_ground = robot.with_environment(ground(list(feet), height=height, stiffness=stiffness, damping=damping,
                                              friction=friction, slip_velocity=slip_velocity))
    state, info = standing_state(on_ground)
    servo_joints = [servo_joints] if isinstance(servo_joints, str) else list(servo_joints)
    ids = [resolve_joint(model, n, what="ground_stance: `servo_joints`") for n in servo_joints]
    if servo_joints:
        iq = [model.joints[j].idx_q for j in ids]
        iv = [model.joints[j].idx_v for j in ids]
        on_ground = on_ground.with_environment(joint_servo(servo_joints, kp=servo_kp, kd=servo_kd,
                                                           reference=state.q[iq], feedforward=info["residual"][iv]))
        state = on_ground.state(state.q, state.v, state.p_cap, state.p_head)
    return Stance(on_ground, state, info["normal_forces"], driven, list(servo_joints))


def _names(value, name: str, kind: str) -> list[str]:
    """A list of distinct names from one name or a sequence of them (a bare string is one name, never its
    characters)."""
    names = [value] if isinstance(value, str) else value
    if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
        raise ModelError(f"ground_stance: `{name}` must be a {kind} name or a list of them, got {value!r:.80}.")
    if len(set(names)) != len(names):
        raise ModelError(f"ground_stance: `{name}` {list(names)} names a {kind} twice; name each once.")
    return list(names)
