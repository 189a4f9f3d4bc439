"""The report's figures of the three cases, scaled to the data with a zoom inset where the motion is fast.

The general :func:`hydropin.results.plotting.plot_trajectory` draws pistons on their whole stroke
(±37.5 mm) and a 300 Hz input over a whole second: on the paper's cases the pistons move a few µm
and the input fills the panel. Here each panel takes the unit its data needs (rad, mrad or µrad;
mm or µm), motion is drawn relative to the start, the pressure form is solid and the Casimir form
dashed (the paper's Fig. 3 overlays its two forms the same way), and a zoom inset shows either a
few input periods (a fast input) or the initial transient (a response that settles early).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hydropin.results.plotting import pyplot

__all__ = ["plot_case", "scale_for", "zoom_window"]

ANGLE_UNITS = ((1.0, "rad"), (1e3, "mrad"), (1e6, "µrad"), (1e9, "nrad"))
LENGTH_UNITS = ((1.0, "m"), (1e3, "mm"), (1e6, "µm"), (1e9, "nm"))


def scale_for(values, units=LENGTH_UNITS) -> tuple[float, str]:
    """The (factor, unit) from ``units`` that puts the largest |value| between 1 and 1000 (the finest unit
    for data that is all zero or below the finest range)."""
    peak = float(np.nanmax(np.abs(values))) if np.size(values) else 0.0
    for factor, unit in units:
        if peak * factor >= 1.0:
            return factor, unit
    return units[-1]


def zoom_window(t, u, signals) -> tuple[float, float] | None:
    """A time window worth a zoom inset, or None.

    A fast input (more than 40 zero crossings of ``u`` over the run) gets three of its periods around
    the middle of the run; otherwise a response that settles within the first 30 % of the run (every
    signal within 5 % of its range of its final value) gets its transient.

    Parameters
    ----------
    t : (N,) [s]
    u : (N, m) inputs
    signals : list of (N, k) arrays
    """
    t = np.asarray(t, float)
    if t.size < 3:
        return None
    span = float(t[-1] - t[0])
    u = np.asarray(u, float).reshape(len(t), -1)
    crossings = int(np.max(np.sum(np.diff(np.signbit(u), axis=0) != 0, axis=0))) if u.size else 0
    if crossings > 40:
        period = 2.0 * span / crossings
        start = t[0] + 0.5 * span
        return start, min(start + 3.0 * period, float(t[-1]))
    settle = t[0]
    for y in signals:
        y = np.asarray(y, float).reshape(len(t), -1)
        rng = np.ptp(y, axis=0)
        off = np.abs(y - y[-1]) > 0.05 * np.where(rng > 0, rng, np.inf)
        rows = np.nonzero(np.any(off, axis=1))[0]
        if rows.size:
            settle = max(settle, float(t[rows[-1]]))
    if t[0] < settle < t[0] + 0.3 * span:
        return float(t[0]), float(min(t[0] + 1.5 * (settle - t[0]), t[-1]))
    return None


def _draw(ax, t, ys, styles, labels, window):
    for y, style in zip(ys, styles):
        for j in range(y.shape[1]):
            ax.plot(t, y[:, j], style, color=f"C{j}", lw=1.0,
                    label=labels[j] if style == styles[0] else None)
    if window is None:
        return
    inset = ax.inset_axes([0.60, 0.52, 0.38, 0.44])
    sel = (t >= window[0]) & (t <= window[1])
    for y, style in zip(ys, styles):
        for j in range(y.shape[1]):
            inset.plot(t[sel], y[sel, j], style, color=f"C{j}", lw=1.0)
    inset.set_xlim(*window)
    inset.tick_params(labelsize=6)
    inset.set_title(f"zoom {1e3 * window[0]:.0f}–{1e3 * window[1]:.0f} ms", fontsize=7)
    inset.grid(alpha=0.3)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")


def plot_case(run, path: str | Path, *, title: str | None = None):
    """Draw one report case (:class:`hydropin.apps.paper.PaperRun`) to ``path``; returns the figure.

    Panels: joint motion q − q(0), spool u, piston motion x − x(0), cap p+ and head p− pressures [MPa];
    pressure form solid, Casimir form dashed (when present).
    """
    plt = pyplot()
    trajs = run.trajectories
    ref = trajs.get("pressure") or next(iter(trajs.values()))
    others = [trajs[k] for k in ("casimir",) if k in trajs and trajs[k] is not ref]
    styles = ["-"] + ["--"] * len(others)
    t = np.asarray(ref.t)
    window = zoom_window(t, ref.u, [ref.q, ref.x, ref.p_cap, ref.p_head])
    fig, axes = plt.subplots(5, 1, figsize=(8, 12), sharex=True)
    jn = list(ref.joint_names) or [f"joint{j + 1}" for j in range(ref.q.shape[1])]
    cn = list(ref.cylinder_names) or [f"cyl{i + 1}" for i in range(ref.x.shape[1])]

    dq = [np.asarray(tr.q) - np.asarray(ref.q)[0] for tr in [ref] + others]
    f, unit = scale_for(dq[0], ANGLE_UNITS)
    _draw(axes[0], t, [f * y for y in dq], styles, [f"{n} (q0 = {q0:+.4f} rad)" for n, q0 in zip(jn, ref.q[0])],
          window)
    axes[0].set_ylabel(f"q − q(0) [{unit}]")

    u = np.asarray(ref.u)
    if not np.any(u):
        axes[1].text(0.5, 0.5, "u = 0 on every valve (valves closed)", ha="center", va="center",
                     transform=axes[1].transAxes)
        axes[1].set_yticks([])
    else:
        fu, uu = scale_for(u, LENGTH_UNITS)
        _draw(axes[1], t, [fu * u], ["-"], cn, window)
        axes[1].set_ylabel(f"u (spool) [{uu}]")

    dx = [np.asarray(tr.x) - np.asarray(ref.x)[0] for tr in [ref] + others]
    fx, ux = scale_for(dx[0], LENGTH_UNITS)
    _draw(axes[2], t, [fx * y for y in dx], styles, cn, window)
    axes[2].set_ylabel(f"piston x − x(0) [{ux}]")

    for ax, name, key in ((axes[3], "p+ (cap)", "p_cap"), (axes[4], "p− (head)", "p_head")):
        _draw(ax, t, [1e-6 * np.asarray(getattr(tr, key)) for tr in [ref] + others], styles, cn, window)
        ax.set_ylabel(f"{name} [MPa]")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left")
    forms = "pressure form solid" + (", Casimir form dashed" if others else "")
    axes[0].set_title(f"{title or run.title}\n({forms})", fontsize=10)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return fig
