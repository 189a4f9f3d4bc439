"""Matplotlib figures of trajectories (matplotlib is imported on first use; needs the `plot` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hydropin.errors import HydropinError
from hydropin.model.loader import load_robot
from hydropin.physics.configuration import joint_kind

#: Above this many curves a panel's legend moves out of the axes (to their right), in small type.
LEGEND_INSIDE_MAX = 6


def pyplot():
    """matplotlib.pyplot on the Agg backend, or a HydropinError with the install hint."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:
        raise HydropinError("plotting needs matplotlib: pip install 'hydropin[plot]'.") from None
    return plt


def joint_kinds(model) -> list[str]:
    """``"revolute"`` or ``"prismatic"`` per configuration entry of a Pinocchio model (nq entries).

    Unit blocks are ``"unit"`` (a continuous joint's (cos θ, sin θ), a quaternion): they are not
    angles and are not plotted; a free-flyer's position entries are ``"prismatic"``.
    """
    kinds: list[str] = []
    for j in range(1, model.njoints):
        joint = model.joints[j]
        kind = getattr(joint_kind(joint), "kind", "revolute")
        if kind == "free":
            kinds += ["prismatic"] * 3 + ["unit"] * 4
        elif joint.nq != joint.nv:   # continuous, spherical
            kinds += ["unit"] * joint.nq
        else:
            kinds += ["prismatic" if kind == "prismatic" else "revolute"] * joint.nq
    return kinds


def q_labels(model) -> list[str]:
    """A label per configuration entry (nq): the joint name, suffixed for joints with several entries
    (``root_joint.x`` … ``root_joint.qw``, ``joint2.cos``, ``joint2.sin``)."""
    labels: list[str] = []
    for j in range(1, model.njoints):
        name, nq = model.names[j], model.joints[j].nq
        suffix = {7: ["x", "y", "z", "qx", "qy", "qz", "qw"], 4: ["qx", "qy", "qz", "qw"], 2: ["cos", "sin"]}
        labels += [name] if nq == 1 else [f"{name}.{s}" for s in suffix.get(nq, [str(k) for k in range(nq)])]
    return labels


def _robot_of(traj):
    """The trajectory's robot, reloaded from its recorded source (milliseconds), or None."""
    src = getattr(traj, "robot_source", None) or {}
    if not src.get("robot"):
        return None
    try:
        robot = load_robot(src["robot"], annotations=src.get("annotations"),
                           floating_base=src.get("floating_base"))
    except Exception:  # moved files, missing extras: fall back to the saved design table
        return None
    return robot if robot.nq == traj.q.shape[1] and robot.m == traj.x.shape[1] else None


def _legend(ax, n: int) -> None:
    if n == 0:
        return
    if n <= LEGEND_INSIDE_MAX:
        ax.legend(loc="best", fontsize=7)
    else:  # many joints (a 9-joint panda): outside the axes, so it hides no curve
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, ncol=1 + n // 13,
                  borderaxespad=0.0, handlelength=1.2)


def contact_planes(robot) -> list:
    """The distinct planes of a robot's contact elements, ``[[normal (3), origin (3)], ...]`` as lists [m]
    (what a replay draws as the ground), in the order first met."""
    out: list = []
    for e in getattr(robot, "elements", ()) or ():
        if getattr(e, "kind", None) != "contact":
            continue
        plane = [[float(v) for v in e.normal], [float(v) for v in e.origin]]
        if plane not in out:
            out.append(plane)
    return out


def target_columns(traj, robot, jnames: list, cnames: list) -> tuple[str | None, dict]:
    """``(space, {column: target (N,)})`` of a controlled run's ``traj.target``: the q column (joint space) or
    cylinder index (cylinder or force space) each target is drawn over; ``(None, {})`` without targets or
    when their channels are unknown. The channels come from the run's stats (``target_space``,
    ``target_channels``), else from the robot's controller."""
    target = getattr(traj, "target", None)
    if target is None or not np.size(target):
        return None, {}
    target = np.asarray(target, dtype=float).reshape(len(traj.t), -1)
    space, channels = traj.stats.get("target_space"), traj.stats.get("target_channels")
    ctrl = getattr(robot, "controller", None) if robot is not None else None
    if (space is None or channels is None) and getattr(ctrl, "space", None) is not None:
        try:
            space, channels = ctrl.space, list(ctrl.channels)
        except Exception:  # noqa: BLE001 - a controller not yet checked against the robot: no overlay
            return None, {}
    if space is None or channels is None or len(channels) != target.shape[1]:
        return None, {}
    names = jnames if space == "joint" else cnames
    out = {names.index(c): target[:, k] for k, c in enumerate(channels) if c in names}
    return space, out


def _joint_scale(kind: str, span: float) -> tuple[float, str]:
    """Factor and unit for a motion of size ``span``: mrad / rad, or mm / m."""
    if kind == "prismatic":
        return (1e3, "mm") if span < 0.05 else (1.0, "m")
    return (1e3, "mrad") if span < 0.05 else (1.0, "rad")


def plot_trajectory(traj, path=None, *, title: str | None = None, robot=None):
    """What a hydraulics user checks first, over time, one panel each.

    1. joint motion q − q(0), in mrad or rad for revolute joints and mm or m for prismatic ones
       (the legend gives q(0) with its unit); revolute and prismatic joints get separate panels;
    2. valve inputs u(t) [mm];
    3. piston positions x(t) [mm] with the stroke band ±L/2 (the end caps) shaded;
    4. cylinder forces [N or kN], rod pushed out positive;
    5. cap p+ (solid) and head p− (dashed) pressures [MPa].

    Legends with more than :data:`LEGEND_INSIDE_MAX` entries are drawn beside the panel.

    Parameters
    ----------
    traj : Trajectory
    path : str or Path, optional
        Where to write the figure (PNG, PDF, SVG …); the figure is returned either way.
    title : str, optional
    robot : Robot, optional
        Gives the joint types; default: the robot reloaded from ``traj.robot_source`` (else all
        joints are drawn as revolute). The strokes come from the design table saved with the
        trajectory (else from ``robot``).
    """
    plt = pyplot()
    nq, m = traj.q.shape[1], traj.x.shape[1]
    if robot is None:
        robot = _robot_of(traj)
    kinds = joint_kinds(robot.model) if robot is not None else list(traj.stats.get("joint_kinds") or [])
    if len(kinds) != nq:
        kinds = ["revolute"] * nq
    # the strokes the trajectory was simulated with (a design variant may differ from the loaded robot)
    strokes = np.array([c.get("stroke", np.nan) for c in traj.design.get("cylinders", [])], dtype=float)
    if strokes.shape != (m,) and robot is not None:
        strokes = np.asarray(robot.params.stroke, dtype=float)
    if strokes.shape != (m,):
        strokes = np.full(m, np.nan)
    groups = [k for k in ("revolute", "prismatic") if k in kinds]
    panels = [("q", k) for k in groups] + ([("u", None), ("x", None), ("force", None), ("p", None)] if m else [])
    width = 8.5 if max(nq, m) > LEGEND_INSIDE_MAX else 7
    fig, axes = plt.subplots(len(panels), 1, figsize=(width, 1.9 * len(panels) + 1.2), sharex=True, squeeze=False)
    axes = axes[:, 0]
    jnames = [traj.joint_names[j] if j < len(traj.joint_names) else f"q{j + 1}" for j in range(nq)]
    if robot is not None and robot.nq == nq and robot.nq != robot.nv:   # q entries are not one per joint
        jnames = q_labels(robot.model)
    cnames = [traj.cylinder_names[i] if i < len(traj.cylinder_names) else f"cyl{i + 1}" for i in range(m)]
    t = traj.t
    space, targets = target_columns(traj, robot, jnames, cnames)
    for ax, (what, kind) in zip(axes, panels):
        if what == "q":
            idx = [j for j in range(nq) if kinds[j] == kind]
            dq = traj.q[:, idx] - traj.q[0, idx]
            shown = {j: targets[j] - traj.q[0, j] for j in idx if space == "joint" and j in targets}
            span = max([float(np.max(np.abs(dq))) if dq.size else 0.0]
                       + [float(np.max(np.abs(r))) for r in shown.values()])
            scale, unit = _joint_scale(kind, span)
            base = "rad" if kind == "revolute" else "m"
            for k, j in enumerate(idx):
                ln, = ax.plot(t, scale * dq[:, k], label=f"{jnames[j]} (q0 = {traj.q[0, j]:+.4f} {base})")
                if j in shown:   # the controller's target over the measured joint
                    ax.plot(t, scale * shown[j], ls="--", lw=0.9, color=ln.get_color(), label=f"{jnames[j]} target")
            ax.set_ylabel(f"q − q(0) [{unit}]\n{kind}")
            _legend(ax, len(idx) + len(shown))
        elif what == "u":
            for i in range(m):
                ax.plot(t, 1e3 * traj.u[:, i], label=cnames[i])
            ax.set_ylabel("u (spool) [mm]")
            _legend(ax, m)
        elif what == "x":
            lines = []
            for i in range(m):
                lines += ax.plot(t, 1e3 * traj.x[:, i], label=cnames[i])
                if space == "cylinder" and i in targets:
                    ax.plot(t, 1e3 * targets[i], ls="--", lw=0.9, color=lines[-1].get_color(),
                            label=f"{cnames[i]} target")
            if np.all(np.isfinite(strokes)):
                half = 500.0 * strokes
                for i, ln in enumerate(lines):
                    ax.axhline(half[i], color=ln.get_color(), ls=":", lw=0.8)
                    ax.axhline(-half[i], color=ln.get_color(), ls=":", lw=0.8)
                ax.axhspan(-half.max(), half.max(), color="0.85", alpha=0.35, lw=0,
                           label="stroke ±L/2" if m <= LEGEND_INSIDE_MAX else None)
                ax.set_ylim(-1.1 * half.max(), 1.1 * half.max())
            ax.set_ylabel("piston x [mm]\n(end caps dotted)")
            _legend(ax, m + (1 if m <= LEGEND_INSIDE_MAX else 0))
        elif what == "force":
            big = float(np.max(np.abs(traj.force))) >= 1e3 if traj.force.size else False
            for i in range(m):
                ln, = ax.plot(t, traj.force[:, i] / (1e3 if big else 1.0), label=cnames[i])
                if space == "force" and i in targets:
                    ax.plot(t, targets[i] / (1e3 if big else 1.0), ls="--", lw=0.9, color=ln.get_color(),
                            label=f"{cnames[i]} target")
            ax.set_ylabel(f"cylinder force [{'kN' if big else 'N'}]\n(rod out +)")
            _legend(ax, m)
        else:
            for i in range(m):
                ln, = ax.plot(t, traj.p_cap[:, i] / 1e6, label=f"{cnames[i]} p+")
                ax.plot(t, traj.p_head[:, i] / 1e6, ls="--", color=ln.get_color(), label=f"{cnames[i]} p−")
            ax.set_ylabel("p+ solid, p− dashed\n[MPa]")
            _legend(ax, 2 * m)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or f"{traj.robot_name}: {traj.representation} representation")
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
    return fig
