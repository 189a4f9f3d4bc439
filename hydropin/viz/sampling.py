"""Frames of the replay: a trajectory (checked by :mod:`.checks`) resampled at the playback frame rate.

The step between the robot adapter (:mod:`.adapter`) and the kinematics of the drawing
(:mod:`.poses`): ``traj`` (N samples) -> :class:`Frames` (F frames), or one still frame at a
configuration ``q``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .adapter import RobotView
from .checks import check_trajectory, column
from .errors import VizError

MAX_FRAMES = 100_000  # frames of one replay (~30 min at 60 fps); beyond, HTML files and memory explode


@dataclass
class Frames:
    """Trajectory sampled at the replay's frames.

    ``key`` are the animation key times in frames (playback time * fps); ``t`` the simulated times.
    """

    key: np.ndarray  # (F,)
    t: np.ndarray  # (F,) [s]
    q: np.ndarray  # (F, nq)
    x: np.ndarray | None  # (F, m) [m]
    p_cap: np.ndarray | None  # (F, m) [Pa]
    p_head: np.ndarray | None  # (F, m) [Pa]
    force: np.ndarray | None  # (F, m) [N]
    fps: float
    speed: float


def sample_frames(view: RobotView, traj, *, fps: float = 30.0, speed: float = 1.0) -> Frames:
    """Resample ``traj`` at ``fps`` playback frames per second, playing ``speed`` x real time.

    Frame ``k`` shows simulated time ``t0 + k * speed / fps``; the last sample is always shown.
    Configurations are interpolated on the manifold (``pin.interpolate``) when ``nq != nv``, the
    cylinder columns linearly.

    Parameters
    ----------
    view : RobotView
    traj : hydropin.Trajectory
        ``t`` (N,) [s], ``q`` (N, nq) and, when present, ``x`` (N, m) [m], ``p_cap``, ``p_head``
        (N, m) [Pa], ``force`` (N, m) [N]; checked by :func:`hydropin.viz.checks.check_trajectory`.
    fps : float [1/s]
        Frames per second of playback.
    speed : float
        Playback speed (1 = real time).

    Returns
    -------
    Frames
        F = floor((t[-1] - t[0]) / speed * fps) + 1 frames, plus one for the last sample if needed.

    Raises
    ------
    VizError
        Bad ``fps`` or ``speed``, a trajectory that cannot be replayed on ``view``, or more than
        :data:`MAX_FRAMES` frames.
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise VizError(f"`fps` must be a positive number of frames per second, got {fps!r}")
    if not (speed > 0 and math.isfinite(speed)):
        raise VizError(f"`speed` must be a positive playback factor (1 = real time), got {speed!r}")
    check_trajectory(view, traj)
    t = column(traj, "t")
    q = column(traj, "q")
    t0, t1 = float(t[0]), float(t[-1])
    n_float = (t1 - t0) / speed * fps
    if not n_float <= MAX_FRAMES:  # also catches inf / NaN; a huge fps would exhaust memory
        raise VizError(
            f"the replay would have {n_float:.3g} frames ({t1 - t0:.3g} s simulated at speed {speed:g} and "
            f"{fps:g} fps), more than the limit of {MAX_FRAMES}; fix: lower `fps` (CLI --fps) or raise "
            "`speed` (--speed)"
        )
    n = int(math.floor(n_float + 1e-9)) + 1
    ts = t0 + np.arange(n) * (speed / fps)
    key = np.arange(n, dtype=float)
    if t1 - ts[-1] > 1e-9 * max(1.0, abs(t1)):
        ts = np.append(ts, t1)
        key = np.append(key, (t1 - t0) / speed * fps)
    if t.size == 1:
        idx = np.zeros(ts.size, dtype=int)
        alpha = np.zeros(ts.size)
    else:
        idx = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 2)
        dt = t[idx + 1] - t[idx]
        alpha = np.where(dt > 0, (ts - t[idx]) / np.where(dt > 0, dt, 1.0), 0.0).clip(0.0, 1.0)

    def lerp(a):
        if a is None or a.size == 0:
            return None
        if t.size == 1:
            return np.repeat(a[:1], ts.size, axis=0)
        return a[idx] + alpha[:, None] * (a[idx + 1] - a[idx])

    if view.model.nq == view.model.nv or t.size == 1:
        qs = lerp(q)
    else:
        qs = np.array([pin.interpolate(view.model, q[i], q[i + 1], a) for i, a in zip(idx, alpha)])
    return Frames(
        key=key, t=ts, q=qs, x=lerp(column(traj, "x")), p_cap=lerp(column(traj, "p_cap")),
        p_head=lerp(column(traj, "p_head")), force=lerp(column(traj, "force")), fps=float(fps), speed=float(speed),
    )


def still_frames(view: RobotView, q=None, *, p_cap=None, p_head=None) -> Frames:
    """A single frame at configuration ``q`` (default: the robot's nominal posture, else neutral).

    Parameters
    ----------
    view : RobotView
    q : (nq,) array [rad or m], optional
    p_cap, p_head : (m,) array [Pa], optional
        Colour the chambers; without them they are drawn grey.
    """
    if q is None:
        q = view.q_nominal if view.q_nominal is not None else pin.neutral(view.model)
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (view.model.nq,):
        raise VizError(
            f"`q` has shape {q.shape}, expected ({view.model.nq},) for robot '{view.name}'"
        )
    pc = None if p_cap is None else np.asarray(p_cap, dtype=float).reshape(1, view.m)
    ph = None if p_head is None else np.asarray(p_head, dtype=float).reshape(1, view.m)
    return Frames(key=np.zeros(1), t=np.zeros(1), q=q[None, :], x=None, p_cap=pc, p_head=ph,
                  force=None, fps=30.0, speed=1.0)
