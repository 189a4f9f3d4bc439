"""The fourth-order Rosenbrock methods against ROS23 on the slow input (issue 25, item 1).

paper_2dof, 1 s from the rest state, u = 0.001 sin(2π t) (1 Hz), 1001 output samples, err_q the largest
joint error against compiled RK45 at rtol 1e-12. Each method is scanned over tolerances; a row gives its
steps (accepted, rejected), RHS evaluations, err_q, the C loop (``stats["wall_time"]``) and the whole
``hp.simulate`` call with the input built inline, as users write it (medians over the trials; the rows
of one round run back to back, rounds interleaved). The last table picks, per method, the loosest scanned
tolerance meeting err_q <= 1e-6 rad and gives its call time and the ratio to ROS23's, both from this run,
and the ``method="auto"`` call at ``accuracy=1e-6``.

Usage::

    python benchmarks/bench_rodas.py [--trials 31]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
from _common import machine

import hydropin as hp

RTOLS = {"ROS23": (1e-4, 3e-5, 1e-5, 3e-6, 1e-6), "RODAS4": (1e-4, 3e-5, 1e-5, 3e-6, 1e-6),
         "RODAS4P2": (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 1e-6)}
T_EVAL = np.linspace(0.0, 1.0, 1001)
TARGET = 1e-6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=31)
    args = ap.parse_args()
    warnings.simplefilter("ignore", hp.HydropinWarning)
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    ref = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", method="RK45", rtol=1e-12,
                      t_eval=T_EVAL)
    rows = [(m, {"method": m, "rtol": r}) for m, rs in RTOLS.items() for r in rs]
    rows.append(("auto", {"method": "auto", "accuracy": TARGET}))
    facts, loops, calls = {}, {k: [] for k in range(len(rows))}, {k: [] for k in range(len(rows))}
    for k, (_, opts) in enumerate(rows):      # warm: kernels built, memo filled
        tr = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=T_EVAL, **opts)
        facts[k] = (tr.stats, float(np.abs(tr.q - ref.q).max()))
    for _ in range(args.trials):
        for k, (_, opts) in enumerate(rows):
            start = time.perf_counter()
            tr = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=T_EVAL, **opts)
            calls[k].append(time.perf_counter() - start)
            loops[k].append(tr.stats["wall_time"])
    med = statistics.median
    print(f"# RODAS4 / RODAS4P2 against ROS23: paper_2dof, 1 s of the 1 Hz sine\n\n{machine()}\n")
    print("| method | rtol | steps | rejected | RHS | err_q [rad] | loop [ms] | call [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    for k, (name, _) in enumerate(rows):
        st, err = facts[k]
        label = name if name != "auto" else f"auto: {st['method']}"
        print(f"| {label} | {st['rtol']:.3g} | {st['steps']} | {st['rejected_steps']} | {st['rhs_count']} | "
              f"{err:.2e} | {med(loops[k]) * 1e3:.3f} | {med(calls[k]) * 1e3:.3f} |")
    best = {}
    for k, (name, _) in enumerate(rows):
        looser = name not in best or facts[k][0]["rtol"] > rows[best[name]][1]["rtol"]
        if name != "auto" and facts[k][1] <= TARGET and looser:
            best[name] = k
    base = med(calls[best["ROS23"]]) if "ROS23" in best else float("nan")
    print(f"\nLoosest scanned tolerance meeting err_q <= {TARGET:g} rad, and auto:\n")
    print("| method | rtol | steps | err_q [rad] | call [ms] | call / ROS23's |")
    print("|---|---|---|---|---|---|")
    for k in [*best.values(), len(rows) - 1]:
        st, err = facts[k]
        name = rows[k][0] if rows[k][0] != "auto" else f"auto: {st['method']}"
        print(f"| {name} | {st['rtol']:.3g} | {st['steps']} | {err:.2e} | {med(calls[k]) * 1e3:.3f} | "
              f"{med(calls[k]) / base:.2f} |")
    print(f"\ntrials: {args.trials}")


if __name__ == "__main__":
    main()
