"""``hydropin replay``: record a saved trajectory to one HTML file and/or serve it live.

Part of the visualisation step. ``hydropin/cli.py`` wires the subcommand with
:func:`add_arguments` and :func:`run`; ``python -m hydropin.viz.cli`` runs it on its own.

Examples
--------
``hydropin replay traj.npz --html out.html --fps 30 --speed 0.5``
``hydropin replay traj.npz --serve`` (prints the URL; Ctrl-C or SIGTERM stops the server)
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``replay`` options to ``parser`` (a subparser of ``hydropin``)."""
    parser.add_argument("trajectory", type=Path, help="trajectory file written by Trajectory.save (.npz)")
    parser.add_argument("--html", type=Path, default=None, metavar="OUT",
                        help="write a self-contained HTML replay (no server needed to view it)")
    parser.add_argument("--serve", action="store_true",
                        help="serve the replay live with meshcat on 127.0.0.1 (Ctrl-C / SIGTERM stops it)")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second of the replay (default 30)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="playback speed, 1 = real time, 0.1 = ten times slower (default 1)")
    parser.add_argument("--robot", default=None, metavar="NAME",
                        help="bundled robot name or URDF path (default: the trajectory's robot_name)")
    parser.add_argument("--annotations", type=Path, default=None, metavar="TOML",
                        help="sidecar annotation file for --robot")
    parser.add_argument("--forces", action="store_true", help="draw cylinder force arrows")
    parser.add_argument("--port", type=int, default=None, help="web port of --serve (default: first free from 7000)")
    parser.add_argument("--serve-seconds", type=float, default=None, metavar="S",
                        help="with --serve: stop after S seconds instead of waiting for Ctrl-C")
    return parser


class _Terminated(Exception):
    """Raised from the SIGTERM handler so that ``with`` blocks close the server."""


def _load(args):
    import hydropin as hp

    traj = hp.Trajectory.load(args.trajectory)
    name = args.robot or traj.robot_name
    if not name:
        from .errors import VizError

        raise VizError(
            f"trajectory {args.trajectory} does not name its robot; pass `--robot NAME_OR_URDF`"
        )
    kwargs = {"annotations": args.annotations} if args.annotations is not None else {}
    robot = hp.load_robot(name, **kwargs)
    return robot, traj


def run(args: argparse.Namespace) -> int:
    """Execute ``hydropin replay``; returns the process exit code.

    0: done (for ``--serve`` also after Ctrl-C or SIGTERM, which stop the server cleanly);
    2: a hydropin error (message on stderr, as ``hydropin``'s other commands) or nothing to do
    (neither ``--html`` nor ``--serve``).
    """
    from hydropin.errors import HydropinError

    if args.html is None and not args.serve:
        print("hydropin replay: nothing to do: pass --html OUT.html and/or --serve", file=sys.stderr)
        return 2
    try:
        robot, traj = _load(args)
        import hydropin.viz as viz

        if args.html is not None:
            import time

            t0 = time.perf_counter()
            path = viz.record(robot, traj, args.html, fps=args.fps, speed=args.speed, forces=args.forces)
            dt = time.perf_counter() - t0
            print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, {dt:.2f} s)", flush=True)
        if args.serve:
            return _serve(robot, traj, args)
    except HydropinError as exc:
        print(f"hydropin replay: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _serve(robot, traj, args) -> int:
    import hydropin.viz as viz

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
    parser = argparse.ArgumentParser(prog="hydropin replay", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
