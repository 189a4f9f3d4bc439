"""The C loop against the whole ``hp.simulate`` call: what the Python around the loop costs.

paper_2dof, 1 s from the rest state, the paper's two inputs (u = 0.001 sin(2π f t), f = 300 Hz and
1 Hz). Rows: the fixed settings of earlier releases (compiled RK45 at 300 Hz, ROS23 at 1 Hz, rtol
1e-6) and ``method="auto"`` at ``accuracy=1e-6`` (its choice printed). *loop* is
``stats["wall_time"]`` (the compiled time loop, which now includes the validity reductions),
*call* the wall time of the whole call measured around it (checks, validity warnings, the
Trajectory), calls back to back; the derived arrays are computed on first access, timed apart in
further runs as *derived* (the first read of ``traj.p_cap``). Medians
over the trials and the median of the per-call ratio; the kernel is built and warmed first.
*err_q* is the largest joint error at 101 samples against compiled RK45 at rtol 1e-12 (one more
run per row). Targets (issue 14): call ≤ 1.0 ms at 300 Hz and ≤ 0.3 ms at 1 Hz at err_q ≤ 1e-6
rad; call ≤ 1.3x loop. *prepared* is the same run through ``run = hp.prepare(robot, 1.0, inputs,
**options)``, ``run(x0)`` (checked and built once; the calls alternate with the ``hp.simulate`` ones,
so both see the same machine state), its call and ratio to its own loop. *inline + pressures* is the call as
users write it, timed in the same trials: the input built in the call and ``traj.p_cap`` read after it,
against its own loop (issue 25: ≤ 1.3x, the first read of the pressures included).

A second table, timed after the first, interleaves three ways of calling ``hp.simulate`` (each trial
runs all three in turn): the input object *reused* (as above); the input built *inline*, afresh in the
loop (``hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, f), ...)``, timed with its construction); and
*raw*, ``raw=True`` returning ``(t, X, stats)``, against the Trajectory (a lazy one: its arrays are
there, derived ones computed on first access). Medians over the trials, and in brackets the median of
the per-trial ratios. Target (issue 23): inline / reused ≤ 1.2.

Only the public API is used, so the same command runs on an older checkout (``git worktree add``;
rows it cannot run print n/a), and the two results compare releases on one machine.

Usage::

    python benchmarks/bench_call_overhead.py [--trials 101]
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import numpy as np
from _common import machine

import hydropin as hp

CASES = (("300 Hz", 300.0, {"method": "RK45", "rtol": 1e-6}), ("300 Hz", 300.0, {"method": "auto", "accuracy": 1e-6}),
         ("1 Hz", 1.0, {"method": "ROS23", "rtol": 1e-6}), ("1 Hz", 1.0, {"method": "auto", "accuracy": 1e-6}))
T_EVAL = np.linspace(0.0, 1.0, 101)


def _setting(stats: dict, options: dict) -> str:
    if options["method"] != "auto":
        return f"{options['method']} rtol {options['rtol']:g}"
    chosen = stats["method"]
    return f"auto: {chosen} " + (f"dt {stats['dt']:.3g}" if stats.get("dt") else f"rtol {stats['rtol']:.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=101)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    x0 = robot.rest_state()
    print(f"Machine: {machine()}\n")
    print("| input | setting | loop [ms] | call [ms] | call / loop | prepared call [ms] | prepared / loop | "
          "derived [ms] | inline + pressures [ms] | / loop | err_q [rad] | RHS |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    warnings.simplefilter("ignore")
    for label, freq, options in CASES:
        inputs = hp.inputs.sine(1e-3, freq)
        try:
            tr = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", **options)
        except (TypeError, hp.errors.HydropinError) as exc:     # an older release without this option
            print(f"| {label} | {options['method']} | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | "
                  f"{type(exc).__name__} |")
            continue
        prepared = getattr(hp, "prepare", None)
        run = prepared(robot, 1.0, inputs, engine="compiled", **options) if prepared else None
        loops, calls, ratios, derived, p_calls, p_ratios, r_calls, r_ratios = [], [], [], [], [], [], [], []
        for _ in range(args.trials):     # calls back to back, as the earlier releases were timed
            start = time.perf_counter()
            tr = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", **options)
            call = time.perf_counter() - start
            calls.append(call)
            loops.append(tr.stats["wall_time"])
            ratios.append(call / tr.stats["wall_time"])
            start = time.perf_counter()     # as users write it: the input inline, the pressures read
            tr = hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, freq), engine="compiled", **options)
            _ = tr.p_cap
            call = time.perf_counter() - start
            r_calls.append(call)
            r_ratios.append(call / tr.stats["wall_time"])
            if run is not None:
                start = time.perf_counter()
                tp = run(x0)
                call = time.perf_counter() - start
                p_calls.append(call)
                p_ratios.append(call / tp.stats["wall_time"])
        for _ in range(max(5, args.trials // 4)):   # then the derived arrays' first access, apart
            tr = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", **options)
            start = time.perf_counter()
            _ = tr.p_cap        # the derived arrays (computed on first access since issue 14)
            derived.append(time.perf_counter() - start)
        ref = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", method="RK45", rtol=1e-12, t_eval=T_EVAL)
        err = np.abs(hp.simulate(robot, x0, 1.0, inputs, engine="compiled", t_eval=T_EVAL, **options).q - ref.q).max()
        pc = f"{statistics.median(p_calls) * 1e3:.3f} | {statistics.median(p_ratios):.2f}" if p_calls else "n/a | n/a"
        print(f"| {label} | {_setting(tr.stats, options)} | {statistics.median(loops) * 1e3:.3f} | "
              f"{statistics.median(calls) * 1e3:.3f} | {statistics.median(ratios):.2f} | {pc} | "
              f"{statistics.median(derived) * 1e3:.3f} | {statistics.median(r_calls) * 1e3:.3f} | "
              f"{statistics.median(r_ratios):.2f} | {err:.1e} | {tr.stats['rhs_count']} |")
    print("\n| input | setting | reused input [ms] | inline input [ms] | inline / reused | raw=True [ms] | "
          "raw / Trajectory |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, freq, options in CASES:
        print(_inline_and_raw(robot, x0, freq, options, args.trials, label))
    print(f"\ntrials: {args.trials}")


def _inline_and_raw(robot, x0, freq: float, options: dict, trials: int, label: str) -> str:
    """One row of the second table: reused, inline and raw calls, interleaved."""
    inputs = hp.inputs.sine(1e-3, freq)
    reused, inline, raws, inline_ratios, raw_ratios = [], [], [], [], []
    for _ in range(trials):
        start = time.perf_counter()
        tr = hp.simulate(robot, x0, 1.0, inputs, engine="compiled", **options)
        call = time.perf_counter() - start
        start = time.perf_counter()
        hp.simulate(robot, x0, 1.0, hp.inputs.sine(1e-3, freq), engine="compiled", **options)
        fresh = time.perf_counter() - start
        start = time.perf_counter()
        hp.simulate(robot, x0, 1.0, inputs, engine="compiled", raw=True, **options)
        raw = time.perf_counter() - start
        reused.append(call)
        inline.append(fresh)
        raws.append(raw)
        inline_ratios.append(fresh / call)
        raw_ratios.append(raw / call)
    med = statistics.median
    return (f"| {label} | {_setting(tr.stats, options)} | {med(reused) * 1e3:.3f} | {med(inline) * 1e3:.3f} | "
            f"{med(inline) / med(reused):.2f} ({med(inline_ratios):.2f}) | {med(raws) * 1e3:.3f} | "
            f"{med(raws) / med(reused):.3f} ({med(raw_ratios):.3f}) |")


if __name__ == "__main__":
    main()
