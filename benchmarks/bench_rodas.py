"""The fourth-order Rosenbrock methods against ROS23 on the slow input (issue 25, item 1).

paper_2dof, 1 s from the rest state, u = 0.001 sin(2π t) (1 Hz), 1001 output samples, err_q the largest
joint error against compiled RK45 at rtol 1e-12. Each method is scanned over tolerances (steps, rejected
steps, RHS evaluations, err_q). The second table takes, per method, the loosest scanned tolerance meeting
err_q <= 1e-6 rad, and ``method="auto"`` at ``accuracy=1e-6``, and times them interleaved (each trial runs
every row once): the C loop (``stats["wall_time"]``) and the whole ``hp.simulate`` call with the input
built inline, as users write it; medians over the trials, ratios to ROS23's from the same run.

``--calibrate`` prints instead the scan behind ``RODAS_STEPS`` and the error model of ``method="auto"``
(``hydropin/simulation/auto_model.py``): steps and err_q / rtol of ROS23 and RODAS4P2 on paper_2dof
(u = 0.001 sin(2π f t), f = 1, 3, 10, 30, 100 Hz) and excavator_3dof (u = 1e-4 sin(2π f t), f = 1, 10 Hz),
1 s, rtol 1e-3 ... 1e-6; and the swing through the end stops of docs/speed.md §5.

Usage::

    python benchmarks/bench_rodas.py [--trials 31] [--calibrate]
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
    ap.add_argument("--calibrate", action="store_true")
    args = ap.parse_args()
    warnings.simplefilter("ignore", hp.HydropinWarning)
    if args.calibrate:
        calibrate()
        return
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    ref = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", method="RK45", rtol=1e-12,
                      t_eval=T_EVAL)
    rows = [(m, {"method": m, "rtol": r}) for m, rs in RTOLS.items() for r in rs]
    facts = {}
    for k, (_, opts) in enumerate(rows):      # the scan: steps and errors (kernels built here)
        tr = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=T_EVAL, **opts)
        facts[k] = (tr.stats, float(np.abs(tr.q - ref.q).max()))
    print(f"# RODAS4 / RODAS4P2 against ROS23: paper_2dof, 1 s of the 1 Hz sine\n\n{machine()}\n")
    print("| method | rtol | steps | rejected | RHS | err_q [rad] |")
    print("|---|---|---|---|---|---|")
    for k, (name, _) in enumerate(rows):
        st, err = facts[k]
        print(f"| {name} | {st['rtol']:.3g} | {st['steps']} | {st['rejected_steps']} | {st['rhs_count']} | {err:.2e} |")
    best = {}
    for k, (name, _) in enumerate(rows):
        looser = name not in best or facts[k][0]["rtol"] > rows[best[name]][1]["rtol"]
        if facts[k][1] <= TARGET and looser:
            best[name] = k
    # the timed rows, interleaved (few, so that each call finds its set-up in the memo as a user's would)
    timed = [(name, rows[k][1]) for name, k in best.items()] + [("auto", {"method": "auto", "accuracy": TARGET})]
    loops, calls, last = [[] for _ in timed], [[] for _ in timed], [None] * len(timed)
    for _, opts in timed:      # warm
        hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=T_EVAL, **opts)
    for _ in range(args.trials):
        for k, (_, opts) in enumerate(timed):
            start = time.perf_counter()
            tr = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, 1.0), engine="compiled", t_eval=T_EVAL, **opts)
            calls[k].append(time.perf_counter() - start)
            loops[k].append(tr.stats["wall_time"])
            last[k] = tr
    med = statistics.median
    base_call, base_loop = med(calls[0]), med(loops[0])
    print(f"\nLoosest scanned tolerance meeting err_q <= {TARGET:g} rad, and auto (calls interleaved, input built "
          "inline; medians):\n")
    print("| method | rtol | steps | err_q [rad] | loop [ms] | loop / ROS23's | call [ms] | call / ROS23's |")
    print("|---|---|---|---|---|---|---|---|")
    for k, (name, _) in enumerate(timed):
        st = last[k].stats
        err = float(np.abs(last[k].q - ref.q).max())
        label = name if name != "auto" else f"auto: {st['method']}"
        print(f"| {label} | {st['rtol']:.3g} | {st['steps']} | {err:.2e} | {med(loops[k]) * 1e3:.3f} | "
              f"{med(loops[k]) / base_loop:.2f} | {med(calls[k]) * 1e3:.3f} | {med(calls[k]) / base_call:.2f} |")
    print(f"\ntrials: {args.trials}")


def calibrate() -> None:
    te = np.linspace(0.0, 1.0, 1001)
    print("| robot | f [Hz] | method | rtol | steps | rejected | err_q [rad] | err_q / rtol |")
    print("|---|---|---|---|---|---|---|---|")
    for name, amp, freqs in (("paper_2dof", 1e-3, (1, 3, 10, 30, 100)), ("excavator_3dof", 1e-4, (1, 10))):
        robot = hp.load_robot(name)
        for f in freqs:
            inp = hp.inputs.sine(amp, float(f))
            ref = hp.simulate(robot, robot.rest_state(), 1.0, inp, engine="compiled", method="RK45", rtol=1e-12,
                              t_eval=te)
            for method in ("ROS23", "RODAS4P2"):
                for rtol in (1e-3, 1e-4, 1e-5, 1e-6):
                    tr = hp.simulate(robot, robot.rest_state(), 1.0, inp, engine="compiled", method=method,
                                     rtol=rtol, t_eval=te)
                    err = float(np.abs(tr.q - ref.q).max())
                    print(f"| {name} | {f} | {method} | {rtol:g} | {tr.stats['steps']} | "
                          f"{tr.stats['rejected_steps']} | {err:.2e} | {err / rtol:.3g} |", flush=True)
    robot, T = hp.load_robot("paper_2dof"), 5.0
    te = np.linspace(0.0, T, 251)
    inp = hp.inputs.sine(0.1, 0.2)
    tight = hp.simulate(robot, robot.rest_state(), T, inp, engine="compiled", method="ROS23", rtol=1e-9, t_eval=te)
    print("\nThrough the end stops: paper_2dof, u = 0.1 sin(2π 0.2 t), 5 s, err_q against ROS23 at rtol 1e-9\n")
    print("| method | rtol | steps | rejected | err_q [rad] |")
    print("|---|---|---|---|---|")
    for method, rtol in (("RODAS4P2", 1e-6), ("ROS23", 1e-6), ("RODAS4P2", 1e-8)):
        tr = hp.simulate(robot, robot.rest_state(), T, inp, engine="compiled", method=method, rtol=rtol, t_eval=te)
        print(f"| {method} | {rtol:g} | {tr.stats['steps']} | {tr.stats['rejected_steps']} | "
              f"{float(np.abs(tr.q - tight.q).max()):.2e} |")


if __name__ == "__main__":
    main()
