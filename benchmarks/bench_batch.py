"""Batch throughput: 1000 designs of paper_2dof × 1 s in one call, serial and on both cores.

Designs: the paper's design vector (a1, a2, b1, b2) drawn uniformly in its bounds (physics.md §9),
u = 0.001 sin(2π·300 t), each from its own gravity-balanced rest state. Integrators: compiled
RK45 at rtol 1e-6 (err_q ≤ 1e-6 rad on the nominal design, see bench_speedup.py), ABM4 with
dt = 1e-4, and ``method="auto"`` at accuracy 1e-6 (every design that chose RK4 at its own step, one
kernel call per step; its setup includes one linearisation per design), with all states kept and with
``keep="summary"`` (only the loop's reductions). Reported: total wall (design set-up in Python +
integration), integration only, and designs per second; five designs per fixed integrator are
re-run singly and must equal their batch rows bit for bit. The thread and process pools (2 workers,
2 chunks) start once, before the timings, and each case warms them with a 4-design batch (a sweep
keeps its pool; starting one costs about 0.1 s); with processes the designs are set up in the
workers too (``set-up workers``).

Usage::

    python benchmarks/bench_batch.py [--designs 1000]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
from _common import machine, sine_input

import hydropin as hp
from hydropin.simulation.batch import apply_design, simulate_batch
from hydropin.simulation.simulate import initial_vector, simulate_compiled


def designs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for a1, a2, b1, b2 in rng.uniform([0.10, 0.10, 0.15, 0.15], [0.25, 0.25, 0.30, 0.30], size=(n, 4)):
        out.append({0: {"base_point": (0.0, 0.0, 0.3 - a1), "rod_point": (b1, 0.0, 0.0)},
                    1: {"base_point": (0.5 - a2, 0.0, 0.0), "rod_point": (b2, 0.0, 0.0)}})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=1000)
    args = ap.parse_args()
    robot = hp.load_robot("paper_2dof")
    inp = sine_input(300.0)
    ds = designs(args.designs)
    print(f"Machine: {machine()}\n")
    print("| integrator | execution | designs | total [s] | integration [s] | designs/s | failed |")
    print("|---|---|---:|---:|---:|---:|---:|")
    cases = [("RK45 rtol=1e-6", {"method": "RK45", "rtol": 1e-6}), ("ABM4 dt=1e-4", {"method": "ABM4", "dt": 1e-4}),
             ("auto, accuracy 1e-6", {"method": "auto", "accuracy": 1e-6}),
             ("auto, accuracy 1e-6, keep=summary", {"method": "auto", "accuracy": 1e-6, "keep": "summary"})]
    # The pools start once, outside the timings (a sweep keeps its pool): each case warms them with a
    # small batch, so the workers have imported hydropin and loaded the kernel before the timed call.
    with ThreadPoolExecutor(max_workers=2) as threads, ProcessPoolExecutor(max_workers=2) as processes:
        pools = {"serial": None, "2 threads": threads, "2 processes": processes}
        for label, kw in cases:
            for mode, ex in pools.items():
                kw_run = dict(duration=1.0, inputs=inp, representation="pressure", on_failure="nan", **kw)
                try:
                    simulate_batch(robot, ds[:4], executor=ex, chunks=2, **kw_run)
                except TypeError:        # an older release without this option
                    print(f"| {label} | {mode} | n/a |||||")
                    continue
                start = time.perf_counter()
                res = simulate_batch(robot, ds, executor=ex, chunks=2, **kw_run)
                total = time.perf_counter() - start
                chosen = (" (" + ", ".join(f"{len(g['designs'])} {g['method']} "
                                           + (f"dt {g['dt']:.3g}" if g["dt"] else f"rtol {g['rtol']:.3g}")
                                           for g in res.stats["auto_groups"]) + ")"
                          if "auto_groups" in res.stats else
                          f" ({res.stats['method']} dt {res.stats['dt']:.3g})" if kw.get("method") == "auto"
                          and res.stats.get("dt") else "")
                where = f", set-up {res.stats['setup_in']}" if "setup_in" in res.stats and ex is not None else ""
                print(f"| {label}{chosen} | {mode}{where} | {len(ds)} | {total:.2f} | {res.stats['wall_time']:.2f} | "
                      f"{len(ds) / total:.0f} | "
                      f"{int(np.sum(~res.ok))} |", flush=True)
            _check_single(robot, ds, res, kw, kw_run)
    print("\n(five designs per integrator re-run singly: identical to their batch rows)")


def _check_single(robot, ds, res, kw, kw_run) -> None:
    """Five designs of a fixed-step or adaptive row re-run singly must equal their batch rows bit for bit."""
    if kw.get("method") == "auto":
        return        # the auto rows' own checks: tests/test_auto.py (accuracy across designs)
    for b in (0, 1, len(ds) // 2, len(ds) - 2, len(ds) - 1):   # batched = single
        r = apply_design(robot, ds[b])
        y0 = initial_vector(r, r.rest_state(), "pressure")
        X = simulate_compiled(r, y0, t_eval=res.t, **{k: v for k, v in kw_run.items() if k != "on_failure"}).states
        assert np.array_equal(X, res.states[b]), f"design {b}: batch row differs from the single run"


if __name__ == "__main__":
    main()
