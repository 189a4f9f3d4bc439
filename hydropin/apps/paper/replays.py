"""The replay section of the `hydropin paper` report: one self-contained HTML replay per main run."""

from __future__ import annotations

import sys
from pathlib import Path

from hydropin.errors import HydropinError

__all__ = ["paper_section"]


def paper_section(robot, runs, out_dir, options=None, *, playback: float = 10.0, fps: float = 30.0) -> list[str]:
    """``hydropin paper`` report section: one replay HTML per main run, linked from the report.

    Matches :data:`hydropin.apps.paper.SECTIONS` (callables ``(robot, runs, out_dir, options) -> lines``).
    Each run's pressure-representation trajectory (else its first one) is replayed in slow motion
    lasting ``playback`` seconds, with force arrows, as ``<out_dir>/replay_<key>.html``. Without
    meshcat the section says so instead of failing the whole report.

    Parameters
    ----------
    robot : hydropin.Robot
    runs : list of hydropin.apps.paper.PaperRun
        ``key``, ``title``, ``trajectories`` (dict representation -> Trajectory).
    out_dir : str or Path
    options : dict, optional
        ``quiet`` suppresses progress messages.
    playback : float [s]
        Length of each replay; speed = simulated duration / playback.

    Returns
    -------
    list of str
        Markdown lines.
    """
    quiet = bool((options or {}).get("quiet", False))
    lines = ["## Replays", ""]
    try:
        import hydropin.viz as viz  # the viewer (meshcat) is optional; viz imports hydropin, never the reverse

        viz.require_meshcat()
        from hydropin.viz.recorder import html_text  # imports meshcat: only once it is known to be there
    except (ImportError, HydropinError) as exc:
        return lines + [f"Replays skipped: {exc}.", ""]

    out = Path(out_dir)
    lines += ["Self-contained HTML files (open in any browser; slider and play under *Animations*); "
              "chambers coloured by pressure from tank (dark blue) to supply (yellow), green force arrows.", ""]
    for run in runs:
        trajs = run.trajectories
        traj = trajs.get("pressure") or next(iter(trajs.values()))
        span = float(traj.t[-1] - traj.t[0]) if len(traj.t) else 0.0
        speed = span / playback if span > 0 else 1.0
        if not quiet:
            print(f"[paper] replay {run.key} ({speed:g}x)", file=sys.stderr, flush=True)
        path = viz.record(robot, traj, out / f"replay_{run.key}.html", fps=fps, speed=speed, forces=True,
                      title=f"hydropin paper: {run.title}")
        # the report may be rendered as HTML: a title is text there too (markdown keeps entities)
        link_text = html_text(run.title).replace("[", "&#91;").replace("]", "&#93;")
        lines.append(f"- [{link_text}]({path.name}) ({path.stat().st_size / 1e6:.1f} MB, played at {speed:g}x)")
    return lines + [""]
