"""Speed-up at equal accuracy: compiled engine vs the reference engine + scipy RK45, same run.

paper_2dof, 1 s, u = 0.001 sin(2π·300 t), from the rest state, outputs at 1001 times. For each
contender the loosest tolerance (or largest step) whose measured error satisfies
err_q = max_t |q − q_tight| ≤ 1e-6 rad is found by a sweep, then timed (median of trials).
The tight solution is the compiled RK45 at rtol 1e-12 (pressure form), itself checked against
the reference engine's DOP853 at rtol 1e-10.

Times reported: *loop* = the integration only (``stats["wall_time"]``); *call* = the whole
``hp.simulate(...)`` call returning a Trajectory with all derived quantities (the reference
engine computes them per sample in Python; the compiled engine in one vectorised casadi call).

Usage::

    python benchmarks/bench_speedup.py [--trials 5] [--compiled-trials 21]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import errors, fmt, machine, sine_input

import hydropin as hp
from hydropin.simulation.simulate import initial_vector, simulate_compiled

T = 1.0
TE = np.linspace(0.0, T, 1001)
TARGET = 1e-6


def loop(robot, rep, method, inputs, engine, **kw):
    """(states, stats) of one run; the loop time is stats['wall_time']."""
    if engine == "compiled":
        y0 = initial_vector(robot, robot.rest_state(), rep)
        res = simulate_compiled(robot, y0, duration=T, inputs=inputs, representation=rep, method=method, t_eval=TE,
                                **kw)
        return res.states, res.stats
    from bench_tables import _reference

    return _reference(robot, rep, method, inputs, rtol=kw.get("rtol", 1e-8), atol=None, dt=kw.get("dt"))


def call(robot, rep, method, inputs, engine, **kw):
    """Wall of a user-level call returning a Trajectory (rest state, conversion, run, derived)."""
    start = time.perf_counter()
    if engine == "compiled" and method == "ROS23":
        # what hp.simulate(engine="compiled") does, for a method hp.simulate does not list yet
        y0 = initial_vector(robot, robot.rest_state(), rep)
        simulate_compiled(robot, y0, duration=T, inputs=inputs, representation=rep, method=method, t_eval=TE, **kw)
    else:
        hp.simulate(robot, robot.rest_state(), duration=T, inputs=inputs, representation=rep, method=method,
                    t_eval=TE, engine=engine, **kw)
    return time.perf_counter() - start


def loosest(robot, rep, method, inputs, engine, key, values, ref):
    """First setting (loosest first) with err_q <= TARGET: (value, err_q, err_p, stats)."""
    for val in values:
        X, st = loop(robot, rep, method, inputs, engine, **{key: val})
        eq, ep = errors(robot, TE, X, rep, ref)
        print(f"  sweep {engine} {method} {rep} {key}={val:g}: err_q {fmt(eq)} rad, RHS {st['rhs_count']}", flush=True)
        if eq <= TARGET:
            return val, eq, ep, st
    raise SystemExit(f"{engine} {method} {rep}: no setting reached err_q <= {TARGET}")


def timed(fn, trials):
    walls = []
    for _ in range(trials):
        walls.append(fn())
    return float(np.median(walls))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5, help="trials of the reference engine")
    ap.add_argument("--compiled-trials", type=int, default=21)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    inputs = sine_input(300.0)
    print(f"Machine: {machine()}")
    y0 = initial_vector(robot, robot.rest_state(), "pressure")
    ref = simulate_compiled(robot, y0, duration=T, inputs=inputs, representation="pressure", method="RK45",
                            rtol=1e-12, t_eval=TE).states
    Xd, _ = loop(robot, "pressure", "DOP853", inputs, "reference", rtol=1e-10)
    eq, _ = errors(robot, TE, Xd, "pressure", ref)
    print(f"tight reference (compiled RK45 rtol 1e-12) vs reference-engine DOP853 rtol 1e-10: err_q {fmt(eq)} rad")

    contenders = [
        ("reference + scipy RK45", "reference", "pressure", "RK45", "rtol", [1e-4, 1e-5, 1e-6, 1e-7, 1e-8]),
        ("compiled RK45", "compiled", "pressure", "RK45", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]),
        ("compiled RK45", "compiled", "casimir", "RK45", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8]),
        ("compiled RK23", "compiled", "pressure", "RK23", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]),
        ("compiled ROS23", "compiled", "pressure", "ROS23", "rtol", [1e-3, 1e-4, 1e-5, 1e-6, 1e-7]),
        ("compiled ABM4", "compiled", "pressure", "ABM4", "dt", [1e-4, 8e-5, 6e-5, 4e-5, 2e-5, 1e-5]),
        ("compiled RK4", "compiled", "pressure", "RK4", "dt", [1e-4, 8e-5, 6e-5, 4e-5, 2e-5, 1e-5]),
    ]
    rows = []
    for label, engine, rep, method, key, values in contenders:
        val, eq, ep, st = loosest(robot, rep, method, inputs, engine, key, values, ref)
        n = args.trials if engine == "reference" else args.compiled_trials
        setting = {key: val}
        wall_loop = timed(lambda rep=rep, method=method, engine=engine, setting=setting:
                          loop(robot, rep, method, inputs, engine, **setting)[1]["wall_time"], n)
        wall_call = timed(lambda rep=rep, method=method, engine=engine, setting=setting:
                          call(robot, rep, method, inputs, engine, **setting), max(3, n // 4))
        rows.append((label, rep, f"{key}={val:g}", eq, st["rhs_count"], wall_loop, wall_call))

    base_loop, base_call = rows[0][5], rows[0][6]
    print(f"\n### Equal accuracy (err_q <= {TARGET:g} rad), paper_2dof, 1 s, 300 Hz input\n")
    print("| contender | form | setting | err_q [rad] | RHS | loop [ms] | call [ms] | loop speed-up | call speed-up |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for label, rep, setting, eq, rhs, wl, wc in rows:
        print(f"| {label} | {rep} | {setting} | {fmt(eq)} | {rhs} | {wl * 1e3:.3g} | {wc * 1e3:.3g} | "
              f"{base_loop / wl:.0f}x | {base_call / wc:.0f}x |")
    print(f"\nreference trials: {args.trials}, compiled trials: {args.compiled_trials} (loop), "
          "call = median of max(3, trials/4)")


if __name__ == "__main__":
    main()
