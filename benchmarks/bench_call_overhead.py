"""The C loop against the whole ``hp.simulate`` call: what the Python around the loop costs.

paper_2dof, 1 s from the rest state, the paper's two inputs (u = 0.001 sin(2π f t), f = 300 Hz with
compiled RK45, f = 1 Hz with compiled ROS23, rtol 1e-6), 101 output samples. *loop* is
``stats["wall_time"]`` (the compiled time loop), *call* the wall time of the whole call, measured
around it (it includes the checks, the derived quantities, the energy terms and the validity
warnings). Medians over the trials; the kernel is built and warmed first.

Only the public API is used, so the same command runs on an older checkout (``git worktree add``),
and the two results compare releases on one machine.

Usage::

    python benchmarks/bench_call_overhead.py [--trials 51]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

from _common import machine

import hydropin as hp

CASES = (("300 Hz", 300.0, "RK45"), ("1 Hz", 1.0, "ROS23"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=51)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    print(f"Machine: {machine()}\n")
    print("| input | method | loop [ms] | call [ms] | call / loop | RHS |")
    print("|---|---|---:|---:|---:|---:|")
    warnings.simplefilter("ignore")
    for label, freq, method in CASES:
        inputs = hp.inputs.sine(1e-3, freq)
        hp.simulate(robot, x0, 1.0, inputs, engine="compiled", method=method, rtol=1e-6)
        loops, calls = [], []
        for _ in range(args.trials):
            start = time.perf_counter()
            tr = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", method=method, rtol=1e-6)
            calls.append(time.perf_counter() - start)
            loops.append(tr.stats["wall_time"])
        loop, call = statistics.median(loops), statistics.median(calls)
        print(f"| {label} | {method} | {loop * 1e3:.3f} | {call * 1e3:.3f} | {call / loop:.2f} | "
              f"{tr.stats['rhs_count']} |")
    print(f"\ntrials: {args.trials}")


if __name__ == "__main__":
    main()
