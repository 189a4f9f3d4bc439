"""Visualisation: replay a Trajectory on its robot with meshcat (recorded HTML, still drawings, live).

The last step of the data flow (``viz/`` imports hydropin, never the reverse). meshcat is an
optional dependency (``pip install hydropin[viz]``, pinned to 0.3.2) and is imported only when a
function here is called, never when ``hydropin.viz`` is imported.

* :func:`record` -- one self-contained HTML file replaying a trajectory (no server to record or view).
* :func:`draw` -- a still drawing of a robot (or an optimised design) at a configuration.
* :func:`serve` -- a live meshcat server bound to 127.0.0.1 (context manager, stops on exit).

Drawing conventions (see :mod:`hydropin.viz.links` and :mod:`hydropin.viz.cylinders`): links from
the URDF's visual geometry; every cylinder as a barrel (base end cap, cap chamber, piston, head
chamber, gland) and a rod between its two pins, the piston following ``x(t)``; chambers coloured by
pressure with the *plasma* map from tank (dark blue) to supply pressure (yellow),
:mod:`hydropin.viz.colormap`.

The data flow of a replay, one module per step: :mod:`.replay_robot` (the design the trajectory was
simulated with) -> :mod:`.adapter` (robot -> :class:`~hydropin.viz.adapter.RobotView`, meshes from
:mod:`.meshes`) -> :mod:`.sampling` (trajectory, checked by :mod:`.checks`, -> frames) -> :mod:`.compose`
(:mod:`.poses`, :mod:`.links`, :mod:`.cylinders`, :mod:`.camera`, :mod:`.animation` -> meshcat commands)
-> :mod:`.recorder` (one HTML file) or :mod:`.server` (live). :mod:`.scene` re-exports the older names.
"""
from __future__ import annotations

import tempfile
from collections.abc import Mapping
from pathlib import Path

from . import adapter, replay_robot, sampling
from .colormap import rgb_from_pressure
from .errors import ViewerServerError, VizError
from .scene_paths import ROOT

__all__ = ["record", "draw", "serve", "write_replays", "require_meshcat", "rgb_from_pressure", "VizError",
           "ViewerServerError"]


def _need_meshcat():
    try:
        import meshcat  # noqa: F401
    except ImportError as exc:
        raise VizError(
            "hydropin.viz needs meshcat: `pip install hydropin[viz]` (meshcat==0.3.2)"
        ) from exc
    import meshcat as _m

    version = getattr(_m, "__version__", None)
    if version is None:
        import importlib.metadata as md

        version = md.version("meshcat")
    if version != "0.3.2":
        raise VizError(
            f"hydropin.viz records through meshcat internals tested with meshcat 0.3.2, found {version}; "
            "fix: `pip install meshcat==0.3.2`"
        )



#: Raises VizError (with the install command) when meshcat is missing: for callers that want to
#: know before they start (the `hydropin paper` report skips its replays).
require_meshcat = _need_meshcat

def record(robot, traj, path, fps: float = 30.0, speed: float = 1.0, *, forces: bool = False,
           loop: bool = True, title: str | None = None, visual_model=None, package_dirs=None) -> Path:
    """Record a trajectory replay as one self-contained HTML file.

    Parameters
    ----------
    robot : hydropin.Robot
        The robot the trajectory was simulated with (``traj.robot_name`` must equal ``robot.name``).
        For a trajectory of a design variant (``robot.replace_cylinder(...)``), the nominal robot
        is enough: the variant is rebuilt from the cylinder table saved with the trajectory.
    traj : hydropin.Trajectory
        Uses ``t`` (N,) [s], ``q`` (N, nq), ``x`` (N, m) [m], ``p_cap``, ``p_head`` (N, m) [Pa] and,
        with ``forces=True``, ``force`` (N, m) [N].
    path : str or Path
        Output ``.html`` file (folders are created).
    fps : float
        Frames per second of the replay (playback time).
    speed : float
        Playback speed: 1 = real time, 0.1 = ten times slower (frame k shows t0 + k speed / fps).
    forces : bool
        Draw cylinder force arrows.
    loop : bool
        Loop the animation in the viewer.
    title : str, optional
        Page title.
    visual_model : pin.GeometryModel, optional
        Visual geometry to draw instead of the URDF's.
    package_dirs : list of str, optional
        Extra folders for ``package://`` meshes (``HYDROPIN_PACKAGE_DIRS`` works too).

    Returns
    -------
    Path
        The written file. The page exposes ``viewer`` (meshcat), ``window.hydropin_ready`` and
        ``window.hydropin_info`` (robot, frames, duration, cylinder scene paths).

    Raises
    ------
    VizError
        Trajectory of another robot or structure, empty trajectory, wrong shapes, missing mesh,
        bad fps/speed or more than :data:`hydropin.viz.sampling.MAX_FRAMES` frames, unwritable ``path``.
    """
    _need_meshcat()
    from . import compose, recorder  # they import meshcat: only after the version check

    recorder.check_output_path(path)  # before the (possibly long) recording
    robot = replay_robot.robot_for_replay(robot, traj)  # a design variant's trajectory shows the variant
    view = adapter.robot_view(robot, visual_model=visual_model, package_dirs=package_dirs)
    view = adapter.with_planes(view, (getattr(traj, "stats", None) or {}).get("contact_planes"))   # the ground
    frames = sampling.sample_frames(view, traj, fps=fps, speed=speed)
    vis = recorder.recording_visualizer()
    info = compose.build_scene(vis, view, frames, forces=forces, loop=loop)
    return recorder.write_html(vis.window, path, info, title=title)


def _still(robot, view, q, rest_pressures):
    """Still frame; chambers coloured by the gravity-balanced rest pressures when available."""
    pc = ph = None
    if rest_pressures and view.m and hasattr(robot, "rest_state"):
        try:
            st = robot.rest_state(q=q, strict=False)
            pc, ph = st.p_cap, st.p_head
        except Exception:  # noqa: BLE001 - a posture the cylinders cannot hold is still drawable
            pc = ph = None
    return sampling.still_frames(view, q, p_cap=pc, p_head=ph)


def draw(robot, q=None, path=None, *, viewer=None, title: str | None = None, rest_pressures: bool = True,
         visual_model=None, package_dirs=None):
    """Still drawing of a robot (or a design: pass ``robot.replace_cylinder(...)``) at configuration ``q``.

    Parameters
    ----------
    robot : hydropin.Robot, or mapping name -> Robot
        A mapping draws several robots or designs side by side, left to right in its order
        (e.g. ``{"nominal": robot, "optimised": robot.replace_cylinder("cyl1", base_point=...)}``).
    q : (nq,) array [rad or m], or mapping name -> array, optional
        Configuration; default ``robot.q_nominal`` (mid-stroke posture).
    path : str or Path, optional
        Write a self-contained HTML file there.
    viewer : meshcat.Visualizer or LiveViewer, optional
        Draw into this (live) viewer instead.
    rest_pressures : bool
        Colour the chambers by the gravity-balanced rest pressures at ``q``
        (``robot.rest_state(q, strict=False)``); else they are grey.

    Returns
    -------
    Path, or str
        The written path; the HTML text when neither ``path`` nor ``viewer`` is given; with
        ``viewer``, the scene info.
    """
    _need_meshcat()
    from . import compose, recorder  # they import meshcat: only after the version check

    if isinstance(robot, Mapping):  # several designs, side by side, left to right
        items = []
        for name, r in robot.items():
            view = adapter.robot_view(r, visual_model=visual_model, package_dirs=package_dirs)
            qi = q.get(name) if isinstance(q, Mapping) else q
            safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name)) or "design"
            items.append((safe, view, _still(r, view, qi, rest_pressures)))
        if not items:
            raise VizError("`robot` is an empty mapping: nothing to draw")
    else:
        view = adapter.robot_view(robot, visual_model=visual_model, package_dirs=package_dirs)
        items = [("", view, _still(robot, view, q, rest_pressures))]
    if viewer is not None:
        vis = getattr(viewer, "visualizer", viewer)
        vis[ROOT].delete()
        return compose.build_scenes(vis, items)
    vis = recorder.recording_visualizer()
    info = compose.build_scenes(vis, items)
    if path is not None:
        return recorder.write_html(vis.window, path, info, title=title)
    with tempfile.TemporaryDirectory() as d:
        p = recorder.write_html(vis.window, Path(d) / "still.html", info, title=title)
        return p.read_text(encoding="utf-8")


def serve(*, port: int | None = None, quiet: bool = False):
    """Start a live meshcat server bound to 127.0.0.1 only; use as a context manager.

    Example
    -------
    >>> with hp.viz.serve() as live:            # doctest: +SKIP
    ...     live.replay(robot, traj)
    ...     print(live.url); live.wait()        # until Ctrl-C / SIGTERM

    The server runs in a thread of this process (tornado + zmq, meshcat 0.3.2's bridge with its web
    port bound to loopback), so it cannot outlive the process; leaving the ``with`` block stops it.
    """
    _need_meshcat()
    from .server import LiveViewer  # imports meshcat: only after the version check

    return LiveViewer(port=port, quiet=quiet)


def write_replays(runs, out_dir, *, fps: float = 30.0, speed: float = 1.0, forces: bool = False) -> list[Path]:
    """Write one replay HTML per run (the hook of ``hydropin paper``).

    Parameters
    ----------
    runs : mapping name -> (robot, traj)
        E.g. ``{"fig3_gravity": (robot, traj), ...}``; names become file names ``<name>.html``.
    out_dir : str or Path

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    paths = []
    for name, (robot, traj) in dict(runs).items():
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name))
        paths.append(record(robot, traj, out / f"{safe}.html", fps=fps, speed=speed, forces=forces,
                            title=f"hydropin replay: {name}"))
    return paths
