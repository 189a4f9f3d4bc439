"""Trajectory checks at the door of the replay: does ``traj`` belong to the robot, can it be drawn.

Run before anything is sampled or drawn (by :mod:`.replay_robot` and :mod:`.sampling`): a
trajectory file may come from elsewhere, be damaged or belong to another robot, and each of
these gives one :class:`~hydropin.viz.errors.VizError` naming the column, cylinder and time.
"""
from __future__ import annotations

import numpy as np

from .adapter import RobotView
from .errors import VizError

#: Trajectory columns drawn per cylinder, with their units (for messages).
CYLINDER_COLUMNS = {"x": "m", "p_cap": "Pa", "p_head": "Pa", "force": "N"}


def column(traj, name):
    """Trajectory column ``name`` as a float array, None when absent; VizError for non-real dtypes."""
    a = getattr(traj, name, None)
    if a is None:
        return None
    a = np.asarray(a)
    if a.dtype.kind not in "iuf":  # str, complex, bool, object: not a replayable number array
        raise VizError(
            f"trajectory `{name}` must hold real numbers, got an array of dtype {a.dtype}; "
            "the file is damaged or was not written by hydropin. Fix: re-run the simulation and save it again"
        )
    return a.astype(float)


def check_identity(name: str, fingerprint: str | None, traj) -> None:
    """Same robot name and (when both are known) the same structure fingerprint, else :class:`VizError`."""
    saved = getattr(traj, "robot_name", None)
    if saved is not None and str(saved) != name:
        raise VizError(
            f"trajectory was saved for robot '{saved}' but the robot to draw is '{name}'; "
            f"fix: load the matching robot (hp.load_robot('{saved}'), CLI `--robot {saved}`)"
        )
    fp = getattr(traj, "robot_fingerprint", "") or ""
    if fp and fingerprint and fp != fingerprint:
        raise VizError(
            f"trajectory of robot '{name}' was simulated with a different model (fingerprint {fp}, "
            f"this robot: {fingerprint}: other joints or cylinders); fix: load the URDF/annotations "
            "it was simulated with"
        )


def _check_finite(view: RobotView, key: str, a: np.ndarray, t: np.ndarray) -> None:
    """:class:`VizError` naming the first cylinder and time at which column ``key`` is NaN or inf."""
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    rows = np.nonzero(bad.any(axis=1))[0]
    col = int(np.argmax(bad[rows[0]]))
    name = view.cylinders[col].name if col < view.m else str(col)
    raise VizError(
        f"trajectory `{key}` of robot '{view.name}' is NaN or inf for cylinder '{name}' from "
        f"t = {t[rows[0]]:.6g} s ({rows.size} of {t.size} samples); expected finite values "
        f"[{CYLINDER_COLUMNS[key]}]. The simulation diverged or the file is damaged; fix: re-run the "
        "simulation (e.g. a smaller `max_step` or another method) and save it again"
    )


def check_trajectory(view: RobotView, traj) -> None:
    """Validate that ``traj`` can be replayed on ``view`` (non-empty, same robot, right shapes).

    Parameters
    ----------
    view : RobotView
    traj : hydropin.Trajectory
        ``t`` (N,) [s] non-decreasing and finite, ``q`` (N, nq) finite, each of ``x`` [m],
        ``p_cap``, ``p_head`` [Pa], ``force`` [N] absent, empty or (N, m) and finite.

    Raises
    ------
    VizError
        Names the column, the cylinder and the first time at which the check fails.
    """
    t = column(traj, "t")
    q = column(traj, "q")
    if t is None or q is None:
        raise VizError(
            f"`traj` must be a hydropin.Trajectory with `t` and `q`, got {type(traj).__name__}; "
            "fix: pass hp.simulate(...) output or hp.Trajectory.load(path)"
        )
    check_identity(view.name, view.fingerprint, traj)
    if t.ndim != 1 or t.size == 0:
        raise VizError(
            f"trajectory of robot '{view.name}' is empty (`t` has shape {t.shape}); "
            "expected at least one sample. Fix: simulate with duration > 0 or check the saved file"
        )
    nq = view.model.nq
    if q.shape != (t.size, nq):
        raise VizError(
            f"trajectory `q` has shape {q.shape}, expected ({t.size}, {nq}) for robot '{view.name}' "
            f"(nq = {nq}); fix: replay it on the robot it was simulated with"
        )
    if not np.all(np.isfinite(t)):
        raise VizError(f"trajectory `t` of robot '{view.name}' contains NaN or inf; the file is damaged")
    if not np.all(np.isfinite(q)):
        rows = np.nonzero(~np.isfinite(q).all(axis=1))[0]
        raise VizError(
            f"trajectory `q` of robot '{view.name}' contains NaN or inf from t = {t[rows[0]]:.6g} s "
            f"({rows.size} of {t.size} samples); the simulation diverged. Fix: re-run it (e.g. a smaller "
            "`max_step` or another method) and save it again"
        )
    if t.size > 1 and np.any(np.diff(t) < 0):
        raise VizError("trajectory `t` must be non-decreasing")
    for key in CYLINDER_COLUMNS:
        a = column(traj, key)
        if a is not None and a.size and a.shape != (t.size, view.m):
            raise VizError(
                f"trajectory `{key}` has shape {a.shape}, expected ({t.size}, {view.m}) for the "
                f"{view.m} cylinder(s) of robot '{view.name}'; fix: replay it on the robot it was simulated with"
            )
        if a is not None and a.size:
            _check_finite(view, key, a, t)
