"""``hydropin replay``: record a saved trajectory to one HTML file and/or serve it live.

Part of the visualisation step. ``hydropin/cli.py`` wires the subcommand with
:func:`add_arguments` and :func:`run`; ``python -m hydropin.apps.replay_cli ARGS`` is ``hydropin replay ARGS``.
:func:`run` raises hydropin errors; ``hydropin``'s entry point prints them (``hydropin: error: ...``,
exit 2) like every other command's.

Examples
--------
``hydropin replay traj.npz --html out.html --fps 30 --speed 0.5``
``hydropin replay traj.npz --serve`` (prints the URL; Ctrl-C or SIGTERM stops the server)
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path

import hydropin as hp
from hydropin import viz
from hydropin.apps.cli_support import HelpFormatter, UsageError, run_main, verbosity
from hydropin.errors import AnnotationError, HydropinError, RobotNotFoundError
from hydropin.io.paths import check_target
from hydropin.viz.errors import VizError


def _positive_number(what: str):
    """An argparse type: a finite number > 0, the message naming ``what``."""
    def parse(text: str) -> float:
        try:
            val = float(text)
        except ValueError:
            val = float("nan")
        if not (val > 0 and math.isfinite(val)):
            raise argparse.ArgumentTypeError(f"expected {what} (a finite number > 0), got {text!r}")
        return val

    return parse


def _seconds(text: str) -> float:
    try:
        val = float(text)
    except ValueError:
        val = float("nan")
    if not (val >= 0 and math.isfinite(val)):
        raise argparse.ArgumentTypeError(f"expected a number of seconds (finite, >= 0), got {text!r}")
    return val


_fps = _positive_number("frames per second")
_speed = _positive_number("a playback speed, 1 = real time")


def _port(text: str) -> int | None:
    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a TCP port 1..65535 (0: first free), got {text!r}") from None
    if not 0 <= val <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 1..65535 (0: first free), got {val}")
    return val or None


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``replay`` options to ``parser`` (a subparser of ``hydropin``)."""
    parser.add_argument("trajectory", type=Path, help="trajectory file written by Trajectory.save (.npz)")
    parser.add_argument("--html", type=Path, default=None, metavar="OUT",
                        help="write a self-contained HTML replay (no server needed to view it)")
    parser.add_argument("--serve", action="store_true",
                        help="serve the replay live with meshcat on 127.0.0.1 (Ctrl-C / SIGTERM stops it)")
    parser.add_argument("--fps", type=_fps, default=30.0, help="frames per second of the replay (default 30)")
    parser.add_argument("--speed", type=_speed, default=1.0,
                        help="playback speed, 1 = real time, 0.1 = ten times slower (default 1)")
    parser.add_argument("--robot", default=None, metavar="NAME",
                        help="bundled robot name, URDF or sidecar path (default: where the trajectory says its "
                             "robot came from; needed only when the robot files moved)")
    parser.add_argument("--annotations", type=Path, default=None, metavar="TOML",
                        help="sidecar annotation file for --robot")
    parser.add_argument("--forces", action="store_true", help="draw cylinder force arrows")
    parser.add_argument("--port", type=_port, default=None,
                        help="web port of --serve, 1..65535 (default or 0: first free from 7000)")
    parser.add_argument("--serve-seconds", type=_seconds, default=None, metavar="S",
                        help="with --serve: stop after S seconds instead of waiting for Ctrl-C")
    return parser


class _Terminated(Exception):
    """Raised from the SIGTERM handler so that ``with`` blocks close the server."""


def _load(args):
    """The trajectory and its robot: ``--robot`` if given, else the robot source saved in the file."""
    # a folder is not "missing" (what Trajectory.load and load_robot would say): name it as such
    for option, value, expected in (("trajectory", args.trajectory, "a .npz file written by Trajectory.save"),
                                    ("--robot", args.robot, "a bundled robot name, a URDF file or a *.hydro.toml"),
                                    ("--annotations", args.annotations, "a *.hydro.toml annotation file")):
        if value is not None and Path(value).is_dir():
            raise VizError(f"{option} '{value}' is a folder; expected {expected}")
    try:
        traj = hp.Trajectory.load(args.trajectory)
    except HydropinError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        # e.g. a `design` or `stats` entry that is not a table: one line, not a traceback
        raise VizError(
            f"trajectory file {args.trajectory} has malformed metadata ({type(exc).__name__}: {exc}); "
            "it is damaged or was edited. Fix: re-run the simulation and save it again"
        ) from None
    if args.robot:
        kwargs = {"annotations": args.annotations} if args.annotations is not None else {}
        return hp.load_robot(args.robot, **kwargs), traj
    return _robot_from_source(traj, Path(args.trajectory), args.annotations), traj


#: What a path recorded in a trajectory file may name (never any file on disk: a URDF or a sidecar).
_ROBOT_SUFFIXES = (".urdf", ".hydro.toml", ".toml", ".xml")


def _robot_from_source(traj, traj_path: Path, annotations=None):
    """Load the robot recorded in ``traj.robot_source`` (absolute paths first, then the paths relative
    to the trajectory file, for a project folder that moved), else by ``traj.robot_name``, which must
    then be a bundled robot (a name read from a file never picks a file to load)."""
    src = traj.robot_source if isinstance(traj.robot_source, dict) else {}
    if not src.get("robot"):
        name = traj.robot_name
        if not isinstance(name, str) or not name:
            raise VizError(f"trajectory {traj_path} does not name its robot; pass `--robot NAME_OR_URDF`"
                           " (and `--annotations TOML` for a URDF without annotations)")
        bundled = hp.bundled_robots()
        if name not in bundled:
            shown = name if len(name) <= 80 else name[:77] + "..."
            raise VizError(
                f"trajectory {traj_path} was made with robot {shown!r} by an older hydropin that did not record "
                f"where the robot came from, and it is not a bundled robot ({sorted(bundled)}); pass "
                "`--robot PATH_OR_NAME` (and `--annotations TOML` for a URDF without annotations)."
            )
        return hp.load_robot(name, **({"annotations": annotations} if annotations else {}))
    folder = traj_path.resolve().parent

    def allowed(val) -> bool:
        # A recorded source is a bundled or example-robot-data name, or a URDF / sidecar path.
        return isinstance(val, str) and (val.lower().endswith(_ROBOT_SUFFIXES) or os.sep not in val)

    def candidates(key):
        val = src.get(key)
        if val is None:
            return [None]
        if not allowed(val):
            raise VizError(f"trajectory {traj_path} records its {key} as {str(val)[:80]!r}, which is not a robot "
                           "name, URDF or *.hydro.toml; pass `--robot PATH_OR_NAME` instead.")
        out = [val]
        rel = src.get(f"{key}_relative")
        if allowed(rel) and os.path.isabs(val):
            out.append(str((folder / rel).resolve()))
        return out

    sidecars = [annotations] if annotations is not None else candidates("annotations")
    # a floating base chosen by load_robot(..., floating_base=...) is recorded in the source (a bool)
    floating = src.get("floating_base") if isinstance(src.get("floating_base"), bool) else None
    tried = []
    for robot in candidates("robot"):
        for side in sidecars:
            if (os.path.isabs(robot) and not os.path.exists(robot)) or (side is not None and not os.path.exists(side)):
                tried.append((robot, side))
                continue
            try:
                return hp.load_robot(robot, annotations=side, floating_base=floating)
            except (RobotNotFoundError, AnnotationError) as exc:
                if "does not exist" not in str(exc) and "no robot" not in str(exc):
                    raise
                tried.append((robot, side))
    first = tried[0] if tried else (src.get("robot"), src.get("annotations"))
    where = f"robot '{first[0]}'" + (f" with annotations '{first[1]}'" if first[1] else "")
    raise VizError(
        f"trajectory {traj_path} was simulated with {where}, which is no longer there (nor beside the "
        "trajectory file); pass `--robot PATH_OR_NAME` (and `--annotations TOML` for a URDF without "
        "annotations) to say where it is now."
    )


def run(args: argparse.Namespace) -> int:
    """Execute ``hydropin replay``; returns the process exit code (0).

    For ``--serve`` the server runs until Ctrl-C or SIGTERM, which stop it cleanly (exit 0).

    Raises
    ------
    VizError, HydropinError
        Nothing to do (neither ``--html`` nor ``--serve``), an unwritable ``--html`` path, a
        trajectory of another robot, ... (``hydropin``'s entry point prints them as one line, exit 2).
    """
    if args.html is None and not args.serve:
        raise VizError("replay: nothing to do: pass --html OUT.html and/or --serve")
    given = [args.trajectory, args.annotations] + ([args.robot] if args.robot and Path(args.robot).exists() else [])
    if args.html is not None:
        from hydropin.viz.recorder import check_output_path  # imports meshcat: only when an HTML file is asked for

        # never one of the inputs (the trajectory itself), never a device or FIFO; before loading and recording
        check_target(args.html, "--html (replay HTML)", inputs=given, error=VizError)
        check_output_path(args.html)
    robot, traj = _load(args)
    if args.html is not None:   # nor the robot files the trajectory names
        check_target(args.html, "--html (replay HTML)", error=VizError,
                     inputs=[robot.urdf_path, (robot.origin or {}).get("annotations")])
    if args.html is not None:
        t0 = time.perf_counter()
        try:
            path = viz.record(robot, traj, args.html, fps=args.fps, speed=args.speed, forces=args.forces)
        except VizError as exc:
            raise VizError(f"replay of {args.trajectory}: {exc}") from exc
        dt = time.perf_counter() - t0
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {dt:.2f} s)", flush=True)
    if args.serve:
        return _serve(robot, traj, args)
    return 0


def _serve(robot, traj, args) -> int:
    def on_term(signum, frame):
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        with viz.serve(port=args.port, quiet=True) as live:
            live.replay(robot, traj, fps=args.fps, speed=args.speed, forces=args.forces)
            print(f"serving replay of '{robot.name}' at {live.url} (loopback only; Ctrl-C to stop)", flush=True)
            live.wait(args.serve_seconds)
    except (KeyboardInterrupt, _Terminated):
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    print("server stopped", flush=True)
    return 0


def main(argv=None) -> int:
    """``python -m hydropin.apps.replay_cli ARGS``: the same as ``hydropin replay ARGS`` (the shared error handler)."""
    parser = argparse.ArgumentParser(
        prog="hydropin replay", formatter_class=HelpFormatter, parents=[verbosity(True)],
        description="Replay a saved trajectory: self-contained HTML (--html) or live (--serve).",
    )
    add_arguments(parser)

    def replay(args):
        if args.html is None and not args.serve:
            raise UsageError("replay: nothing to do: pass --html OUT.html and/or --serve")
        return run(args)

    parser.set_defaults(func=replay)
    return run_main(parser, sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
