"""Legged robots on the ground: a stance set-up (contacts, servos, leg position control) and motions.

Step of the data flow: *robot -> simulate* (a convenience over :mod:`hydropin.environment` and
:mod:`hydropin.control`). :func:`ground_stance` puts a floating-base robot on penalty ground contacts at
its feet, holds joints without cylinders with a PD servo, and starts from :func:`hydropin.environment.
standing_state` (the contacts carry the base; the cylinders balance the rest; the servos' feed-forward
takes what the cylinders cannot). :func:`leg_controller` closes a joint-space position loop on the joints
the cylinders drive, with gains from the hydraulics (:func:`hydropin.control.position_gains`).
:func:`hyq` does both for the bundled ``hyq_floating`` (8 cylinders on the HFE/KFE joints; the four HAA
hip-abduction joints are electric on the real HyQ and are held by the servo here).
"""

from __future__ import annotations

import numpy as np

from hydropin.errors import ModelError
from hydropin.physics.plant.control import PositionController, position, position_gains
from hydropin.physics.plant.stance import Stance, ground_stance
from hydropin.physics.plant.targets import Target, constant, sampled
from hydropin.robots import HYQ_FEET

__all__ = ["Stance", "ground_stance", "leg_controller", "squat_targets", "hyq", "HYQ_FEET"]


#: The most target samples :func:`squat_targets` makes (their arrays are (samples, joints) each).
MAX_TARGET_SAMPLES = 2_000_000


def _real(value, name: str, positive: bool = True, zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_)) \
        and np.isfinite(value) and (not positive or value > 0 or (zero and value == 0))
    if not ok:
        want = "a finite number" + (" >= 0" if positive and zero else " > 0" if positive else "")
        raise ModelError(f"squat_targets: `{name}` must be {want} (not text or a boolean), got {value!r}.")
    return float(value)


def leg_controller(stance: Stance, targets: Target | None = None, *, time_constant: float = 0.06,
                   integral_time: float = 0.5, rate: float | None = None) -> PositionController:
    """A joint-space position PI loop on the driven joints, ``kp`` from
    :func:`~hydropin.control.position_gains` for ``time_constant`` [s], ``ki = kp / integral_time``,
    velocity feed-forward ``1/K_v`` (the target's rate becomes the piston speed it needs); targets default
    to holding the start posture.

    The valve gains are the exact ones of each cylinder at the stance's own forces
    (:func:`~hydropin.control.valve_gains`): a leg cylinder holding the body extends and retracts at
    different speeds per spool travel, K_v+ and K_v− (their ratio is about 1.25 on hyq's hips and 2.1 to 3.1
    on its knees). One gain per channel cannot give one time constant both ways: ``kp`` and the feed-forward
    use the mean gain, (K_v+ + K_v−)/2, so ``time_constant`` is the mean direction's. The faster direction runs
    at ``time_constant·K_v,mean/K_v,max`` and the slower one at ``time_constant·K_v,mean/K_v,min``. The
    feed-forward is off by ``±(K_v+ − K_v−)/(K_v+ + K_v−)`` of the speed asked for, opposite ways in the two
    directions, and the feedback takes the rest.

    The default 0.06 s keeps the faster direction below the legs' hydraulic resonance (Merritt: the P loop's
    bandwidth must stay below about 2ζω_h; on hyq, 0.05 s already rings for the whole 2 s after a disturbed
    landing, measured in docs/control.md §7)."""
    if not (isinstance(integral_time, (int, float)) and integral_time > 0):
        raise ModelError(f"leg_controller: `integral_time` must be a positive time [s], got {integral_time!r}.")
    r = stance.robot
    load = r.params.cap_area * stance.state.p_cap - r.params.head_area * stance.state.p_head   # [N], each cylinder
    joints = stance.driven_joints
    kp = position_gains(r, time_constant, joints=joints, direction="mean", force=load)
    ff = position_gains(r, 1.0, joints=joints, direction="mean", force=load)     # 1/K_v,mean [s]
    return position(constant(stance.posture()) if targets is None else targets, kp=kp, ki=kp / integral_time,
                    feedforward=ff, joints=joints, rate=rate)


def squat_targets(stance: Stance, knee: float = 0.3, *, hip_ratio: float = 0.5, period: float = 1.0, cycles: int = 1,
                  start: float = 0.1, samples: int = 400) -> Target:
    """Squats: every knee bends by ``knee`` [rad] more (hips by ``hip_ratio`` × that, the other way) along a
    minimum-jerk profile down in half a ``period`` [s] and back up in the other half, ``cycles`` times,
    after ``start`` [s]; sampled with exact rates (``samples`` per period)."""
    knee, hip_ratio = _real(knee, "knee", positive=False), _real(hip_ratio, "hip_ratio", positive=False)
    period, start = _real(period, "period"), _real(start, "start", zero=True)
    for name, value in (("cycles", cycles), ("samples", samples)):
        if not (isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_)) and value >= 1):
            raise ModelError(f"squat_targets: `{name}` must be a whole number >= 1, got {value!r}.")
    total = int(samples) * (int(cycles) + 1) + 1
    if total > MAX_TARGET_SAMPLES:
        raise ModelError(f"squat_targets: {samples} samples per period over {cycles} cycles make "
                         f"{total:.3g} target samples, more than {MAX_TARGET_SAMPLES:.0e}; "
                         "fix: fewer `samples` per period (a minimum-jerk profile needs few: the targets carry exact "
                         "rates) or fewer `cycles`.")
    names = stance.driven_joints
    q0 = stance.posture()
    # the knee bends further from straight; the hip turns back by hip_ratio of it (0.5 keeps a foot under its
    # hip for equal link lengths: Δθ_hip = −Δθ_knee/2, and hip and knee angles have opposite signs)
    direction = np.array([np.sign(q0[k]) * (1.0 if "kfe" in n or "knee" in n else hip_ratio)
                          for k, n in enumerate(names)])
    t = np.linspace(0.0, start + cycles * period + 0.2, int(samples * (cycles + 1)) + 1)
    phase = np.clip((t - start) / (0.5 * period), 0.0, 2.0 * cycles)
    k = np.floor(phase)
    tau = phase - k
    s = tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
    ds = 30 * tau ** 2 * (1 - tau) ** 2 / (0.5 * period)
    moving = phase < 2.0 * cycles          # after the last cycle: back at the start posture, at rest
    down = (k % 2 == 0) & moving
    level = np.where(moving, np.where(down, s, 1.0 - s), 0.0)
    rate = np.where(down, ds, -ds) * moving
    return sampled(t, q0 + knee * level[:, None] * direction, rates=knee * rate[:, None] * direction)


def hyq(**options) -> Stance:
    """The bundled ``hyq_floating`` standing on its four feet (:func:`ground_stance` options)."""
    from hydropin.model.loader import load_robot

    return ground_stance(load_robot("hyq_floating"), HYQ_FEET, **options)
