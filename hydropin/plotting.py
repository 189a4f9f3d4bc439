"""Matplotlib figures of trajectories (imported lazily; needs the `plot` extra)."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend, or a HydropinError with the install hint."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:
        from hydropin.errors import HydropinError

        raise HydropinError("plotting needs matplotlib: pip install 'hydropin[plot]'.") from None
    return plt


def plot_trajectory(traj, path=None, *, title: str | None = None):
    """The paper's Fig. 3 panels: joint motion, cap p+ and head p− pressures [MPa] over time.

    The joints are drawn as q − q(0) in mrad (the legend gives q(0)): the hydraulic motions are
    small against the posture, and on a common rad axis they would look flat.

    Parameters
    ----------
    traj : Trajectory
    path : str or Path, optional
        Where to write the figure (PNG, PDF, SVG …); the figure is returned either way.
    """
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for j in range(traj.q.shape[1]):
        name = traj.joint_names[j] if j < len(traj.joint_names) else f"q{j + 1}"
        axes[0].plot(traj.t, 1e3 * (traj.q[:, j] - traj.q[0, j]), label=f"{name} (q0 = {traj.q[0, j]:+.4f})")
    for i in range(traj.p_cap.shape[1]):
        name = traj.cylinder_names[i] if i < len(traj.cylinder_names) else f"cyl{i + 1}"
        axes[1].plot(traj.t, traj.p_cap[:, i] / 1e6, label=name)
        axes[2].plot(traj.t, traj.p_head[:, i] / 1e6, label=name)
    axes[0].set_ylabel("q − q(0) [mrad]")
    axes[1].set_ylabel("p+ (cap) [MPa]")
    axes[2].set_ylabel("p− (head) [MPa]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(title or f"{traj.robot_name}: {traj.representation} representation")
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return fig
