"""The command line: ``hydropin robots | simulate | paper | replay | optimize | sweep``.

Every hydropin error is printed as one line (no traceback) with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from hydropin.errors import HydropinError


def _non_negative_int(text: str) -> int:
    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if val < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return val


def _cmd_robots(args) -> int:
    import hydropin as hp

    rows = []
    for name, path in hp.bundled_robots().items():
        try:
            r = hp.load_robot(name)
            rows.append((name, str(r.nq), str(r.m), ", ".join(r.cylinder_names), path.name))
        except HydropinError as exc:
            rows.append((name, "-", "-", f"unavailable: {exc}", path.name))
    head = ("robot", "nq", "m", "cylinders", "file")
    widths = [max(len(r[i]) for r in rows + [head]) for i in range(5)]
    for row in [head] + rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
    return 0


#: Most memory [bytes] `hydropin simulate` may ask for up front: the trajectory it returns, and the
#: state history of the reference engine's fixed-step methods (checked before anything runs).
MEMORY_BUDGET_BYTES = 2 << 30


def _check_memory_budget(robot, args) -> None:
    """Refuse, at the door, a run whose requested output (or fixed-step grid) cannot fit the budget."""
    import math

    from hydropin.errors import SimulationError

    budget = MEMORY_BUDGET_BYTES
    # a trajectory row: the state plus its derived columns (q, v, tau, 10 per cylinder, 3-vectors, powers)
    width = robot.nx + 3 * robot.nv + 10 * robot.m + 9 + 6
    if args.samples:
        need = args.samples * width * 8
        if need > budget:
            raise SimulationError(
                f"--samples {args.samples}: the trajectory would hold {args.samples:.4g} samples x {width} values x 8 bytes "
                f"= {need / 1e9:.4g} GB, above the budget of {budget / 1e9:.3g} GB; fix: ask for at most "
                f"{budget // (width * 8)} --samples."
            )
    if args.method in ("RK4", "ABM4") and math.isfinite(args.duration) and args.duration > 0 \
            and (args.dt is None or (math.isfinite(args.dt) and args.dt > 0)):
        dt = args.dt if args.dt is not None else 1e-5
        steps = args.duration / dt
        if not args.samples and (steps + 1) * width * 8 > budget:  # --samples 0: every step is an output
            raise SimulationError(
                f"--samples 0 with --method {args.method} --duration {args.duration:g} and a step of {dt:g} s records "
                f"{steps + 1:.4g} samples x {width} values x 8 bytes = {(steps + 1) * width * 8 / 1e9:.4g} GB, above the "
                f"budget of {budget / 1e9:.3g} GB; fix: pass --samples N (at most {budget // (width * 8)}) or raise --dt."
            )
        need = 2 * (steps + 1) * robot.nx * 8  # the reference engine keeps states and derivatives at every step
        if args.engine == "reference" and need > budget:
            raise SimulationError(
                f"--method {args.method} --duration {args.duration:g} with a step of {dt:g} s takes {steps:.4g} steps; the "
                f"reference engine keeps 2 x {steps + 1:.4g} x {robot.nx} states x 8 bytes = {need / 1e9:.4g} GB, above the "
                f"budget of {budget / 1e9:.3g} GB; fix: shorten --duration, raise --dt, or use an adaptive --method "
                "(RK45) or --engine compiled."
            )


def _cmd_simulate(args) -> int:
    import numpy as np

    import hydropin as hp
    from hydropin.inputs import parse_spec

    from hydropin.errors import StateError

    from hydropin.paths import check_output_file

    for option, target in (("--out", args.out), ("--plot", args.plot)):
        if target:
            check_output_file(target, option)
    robot = hp.load_robot(args.robot, annotations=args.annotations)
    _check_memory_budget(robot, args)
    inp = parse_spec(args.input) if args.input else None
    try:
        x0 = robot.rest_state()
    except StateError:
        x0 = robot.rest_state(strict=False)
        print(f"note: the {robot.m} cylinders of '{robot.name}' cannot balance gravity on all {robot.nv} joints; "
              "starting from the least-squares balance (unactuated joints will move).", file=sys.stderr)
    t_eval = np.linspace(0.0, args.duration, args.samples) if args.samples else None
    traj = hp.simulate(robot, x0, args.duration, inp, representation=args.representation, method=args.method,
                       rtol=args.rtol, dt=args.dt, t_eval=t_eval, engine=args.engine,
                       progress=None if not args.quiet else False)
    s = traj.stats
    print(f"{robot.name}: {args.duration:g} s, {args.representation}, {args.method}: {len(traj)} samples, "
          f"{s.get('rhs_count')} RHS evaluations, {s.get('wall_time', 0):.3f} s wall")
    print("final q [rad]:", np.array2string(traj.q[-1], precision=6))
    if args.out:
        print("saved", traj.save(args.out))
    if args.plot:
        traj.plot(args.plot)
        print("plot", args.plot)
    return 0


def _cmd_paper(args) -> int:
    from hydropin.paper import run_paper

    from hydropin.paths import check_output_dir

    check_output_dir(args.out, "--out")
    report = run_paper(args.out, quick=args.quick, engine=args.engine, method=args.method, rtol=args.rtol,
                       plots=not args.no_plots, quiet=args.quiet)
    print(f"report written to {report}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from hydropin.integrators import FIXED_STEP_METHODS, SCIPY_METHODS
    from hydropin.representations import REPRESENTATIONS

    parser = argparse.ArgumentParser(prog="hydropin", description="Hydraulic robots on Pinocchio.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("robots", help="list the bundled robots")
    p.set_defaults(func=_cmd_robots)

    p = sub.add_parser("simulate", help="simulate a robot from its gravity-balanced rest state")
    p.add_argument("robot", help="bundled robot name, URDF or sidecar .hydro.toml")
    p.add_argument("--annotations", help="sidecar TOML for a URDF without annotations")
    p.add_argument("--representation", default="pressure", choices=sorted(REPRESENTATIONS))
    p.add_argument("--input", help="sine:AMP,FREQ | step:AMP | zero | file.csv (t,u1,...)")
    p.add_argument("--duration", type=float, default=1.0, help="[s]")
    p.add_argument("--method", default="RK45", choices=SCIPY_METHODS + FIXED_STEP_METHODS + ("ROS23",))
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--dt", type=float, help="step of RK4/ABM4 [s] (default 1e-5)")
    p.add_argument("--samples", type=_non_negative_int, default=1001, help="output samples (0: every solver step)")
    p.add_argument("--engine", default="reference", choices=["reference", "compiled"])
    p.add_argument("--out", help="save the trajectory (.npz)")
    p.add_argument("--plot", help="write the q / p+ / p− figure (PNG)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("paper", help="the paper's experiments on paper_2dof, with a report")
    p.add_argument("--out", default="hydropin-paper", help="output folder")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    p.add_argument("--engine", default="reference", choices=["reference", "compiled"])
    p.add_argument("--method", default="RK45")
    p.add_argument("--rtol", type=float, default=1e-7)
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_paper)

    from hydropin.viz.cli import add_arguments as replay_arguments, run as replay_run

    p = sub.add_parser("replay", help="replay a saved trajectory: self-contained HTML (--html) or live (--serve)")
    replay_arguments(p)
    p.set_defaults(func=replay_run)

    from hydropin.design.cli import add_optimize_arguments, add_sweep_arguments, run_optimize, run_sweep

    p = sub.add_parser("optimize", help="optimise cylinder attachments (paper §V): PSO, scipy DE or pymoo")
    add_optimize_arguments(p)
    p.set_defaults(func=run_optimize)
    p = sub.add_parser("sweep", help="grid / random / LHS design sweep into a resumable SQLite file")
    add_sweep_arguments(p)
    p.set_defaults(func=run_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HydropinError as exc:
        print(f"hydropin: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hydropin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
