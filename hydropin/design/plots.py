"""Matplotlib figures of design results (matplotlib imported lazily; needs the `plot` extra).

* :func:`plot_convergence` — each design variable per particle over the iterations (the paper's
  Figs. 7–10) plus the best score;
* :func:`draw_arm` — a planar drawing of one or more designs with their cylinders (Figs. 5–6);
* :func:`plot_objective_map` — an objective over two design variables from a sweep.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from hydropin.design.results import load_dataframe
from hydropin.errors import DesignError
from hydropin.physics.kinematics import cylinder_kinematics, point_jacobian_frame
from hydropin.results.plotting import pyplot


def _save(fig, path):
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def plot_convergence(result, path=None, *, title: str | None = None, units: str = "m"):
    """Design variables of every particle against the iteration, one panel per variable.

    Parameters
    ----------
    result : OptimizationResult
        ``positions`` (K+1, P, dim) and ``best_score`` (K+1,) are drawn.
    path : str or Path, optional
        Output file; the figure is returned either way.
    """
    plt = pyplot()
    pos = np.asarray(result.positions)
    dim = pos.shape[2]
    ncol = 2 if dim > 1 else 1
    nrow = int(np.ceil((dim + 1) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 2.6 * nrow), sharex=True, squeeze=False)
    it = np.arange(pos.shape[0])
    for d in range(dim):
        ax = axes.flat[d]
        for p in range(pos.shape[1]):
            ax.plot(it, pos[:, p, d], lw=1.0, alpha=0.85)
        ax.plot(it, result.best_x[:, d], "k--", lw=1.2, label="best")
        ax.set_ylabel(f"{result.names[d]} [{units}]")
        ax.grid(alpha=0.3)
    ax = axes.flat[dim]
    ax.plot(it, result.best_score, "k-", lw=1.5)
    ax.set_ylabel("best score F")
    ax.grid(alpha=0.3)
    for ax in list(axes.flat)[dim + 1:]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("iteration")
    axes.flat[0].legend(loc="best", fontsize=8)
    fig.suptitle(title or f"{result.method}: {pos.shape[1]} particles, {pos.shape[0] - 1} iterations")
    fig.tight_layout()
    return _save(fig, path)


def _planar_axes(robot) -> tuple[int, int]:
    """World axes (i, j) of the plane the arm moves in (largest spread of the end-effector Jacobian)."""
    if robot.end_effector_id is None:
        return 0, 2
    J = point_jacobian_frame(robot, robot.data(), robot.q_nominal)
    order = np.argsort(-np.linalg.norm(J, axis=1))
    return tuple(sorted(order[:2].tolist()))  # type: ignore[return-value]


def draw_arm(robots: Sequence, path=None, *, labels: Sequence[str] | None = None, q=None, title: str | None = None,
             ax=None):
    """Planar drawing of designs at their nominal posture: links, joints, cylinders (barrel + rod).

    Parameters
    ----------
    robots : Robot or sequence of Robot
        Designs of one robot (same model); drawn side by side.
    labels : sequence of str, optional
    q : (nq,) array, optional
        Posture (default: each robot's ``q_nominal``).
    """
    plt = pyplot()
    robots = [robots] if not isinstance(robots, (list, tuple)) else list(robots)
    if ax is None:
        fig, axes = plt.subplots(1, len(robots), figsize=(4.6 * len(robots), 4.0), squeeze=False)
        axes = list(axes.flat)
    else:
        fig, axes = ax.figure, [ax]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for n, (robot, axn) in enumerate(zip(robots, axes)):
        i0, i1 = _planar_axes(robot)
        model, data = robot.model, robot.data()
        qn = robot.q_nominal if q is None else np.asarray(q, dtype=float)
        pin.forwardKinematics(model, data, qn)
        pin.updateFramePlacements(model, data)
        # pedestal: from the floor to joint 1
        o1 = data.oMi[1].translation
        axn.plot([o1[i0], o1[i0]], [0.0, o1[i1]], color="0.45", lw=8, solid_capstyle="butt", zorder=1)
        for j in range(1, model.njoints):
            a = data.oMi[j].translation
            children = [c for c in range(j + 1, model.njoints) if model.parents[c] == j]
            ends = [data.oMi[c].translation for c in children]
            if not ends and robot.end_effector_id is not None:
                ends = [data.oMf[robot.end_effector_id].translation]
            for b in ends:
                axn.plot([a[i0], b[i0]], [a[i1], b[i1]], color="C1", lw=5, solid_capstyle="round", zorder=2)
            axn.plot(a[i0], a[i1], "o", color="k", ms=7, zorder=4)
        if robot.end_effector_id is not None:
            tip = data.oMf[robot.end_effector_id].translation
            axn.plot(tip[i0], tip[i1], "o", color="C3", ms=7, zorder=4)
        kin = cylinder_kinematics(robot, qn, data=data)
        for c, cyl in enumerate(robot.cylinders):
            rb, rr = kin.r_base[c], kin.r_rod[c]
            e = (rr - rb) / kin.l[c]
            # barrel from the base pin: closed length minus a stub; the rod fills the rest
            barrel = 0.5 * cyl.mid_length + 0.25 * cyl.stroke
            pb = rb + e * min(barrel, 0.8 * kin.l[c])
            col = colors[(c + 2) % len(colors)]
            axn.plot([rb[i0], pb[i0]], [rb[i1], pb[i1]], color=col, lw=7, solid_capstyle="butt", zorder=3, alpha=0.9)
            axn.plot([pb[i0], rr[i0]], [pb[i1], rr[i1]], color="0.2", lw=2, zorder=3)
            for p in (rb, rr):
                axn.plot(p[i0], p[i1], "o", mfc="white", mec="k", ms=5, zorder=5)
            axn.annotate(cyl.name, (0.5 * (rb[i0] + rr[i0]), 0.5 * (rb[i1] + rr[i1])), fontsize=8,
                         xytext=(6, -10), textcoords="offset points")
        axn.set_aspect("equal")
        axn.grid(alpha=0.3)
        axn.set_xlabel("xyz"[i0] + " [m]")
        axn.set_ylabel("xyz"[i1] + " [m]")
        if labels is not None:
            axn.set_title(labels[n], fontsize=10)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_objective_map(db_or_frame, x: str, y: str, path=None, *, z: str = "score", title: str | None = None):
    """An objective (default the score) over two design variables of a sweep.

    Grids are drawn as a pcolormesh of the best value per (x, y) cell over the other variables;
    scattered samples (random, LHS) as coloured points. Infeasible designs are marked with ×.
    """
    plt = pyplot()
    if isinstance(db_or_frame, (str, Path)):
        df = load_dataframe(db_or_frame)
    else:
        df = db_or_frame
    for col in (x, y, z):
        if col not in df.columns:
            raise DesignError(f"column {col!r} is not in the sweep; columns: {list(df.columns)}.")
    ok = df[df["status"] == "ok"]
    bad = df[df["status"] != "ok"]
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    xs, ys = np.unique(ok[x]), np.unique(ok[y])
    if len(xs) * len(ys) <= len(ok) and len(xs) > 1 and len(ys) > 1:
        table = ok.groupby([y, x])[z].max().unstack()
        mesh = ax.pcolormesh(table.columns.values, table.index.values, table.values, shading="nearest", cmap="viridis")
        title = title or f"best {z} over the other variables: {len(ok)} feasible of {len(df)} designs"
    else:
        mesh = ax.scatter(ok[x], ok[y], c=ok[z], cmap="viridis", s=28, edgecolors="none")
    fig.colorbar(mesh, ax=ax, label=z)
    if len(bad):
        ax.scatter(bad[x], bad[y], marker="x", color="red", s=30, label="infeasible / error")
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title or f"{z} over ({x}, {y}): {len(ok)} feasible of {len(df)} designs")
    fig.tight_layout()
    return _save(fig, path)
