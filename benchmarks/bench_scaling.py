"""Scaling: cost per simulated second from 1 to 12 DOF, compile time, cache-hit time.

Robots: arm_1dof, paper_2dof, excavator_3dof (bundled), ur5 and hyq (example-robot-data +
bundled sidecars). Each robot starts at its rest state (least-squares balance where joints carry
no cylinder) with u = A sin(2π·5 t) on every valve; casimir form. Reported: RHS size, compile time
with a cold cache (gcc, first use), cache-hit time in a fresh process (load of the cached
library), wall time of 1 s with fixed-step RK4 (dt = 1e-5) and with the compiled RK45 at rtol 1e-8,
and the time per RK4 step and per RHS evaluation.

Usage::

    python benchmarks/bench_scaling.py [--trials 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import machine

import hydropin as hp
from hydropin.engines.compiled import engine as ce
from hydropin.simulation.simulate import initial_vector, simulate_compiled

ROBOTS = ("arm_1dof", "paper_2dof", "excavator_3dof", "ur5", "hyq")
AMPLITUDE = {"arm_1dof": 1e-3, "paper_2dof": 1e-3, "excavator_3dof": 5e-4, "ur5": 1e-4, "hyq": 1e-4}

HIT = """
import sys, time
sys.path.insert(0, {root!r})
import hydropin as hp
from hydropin.engines.compiled import engine as ce
robot = hp.load_robot({name!r})
t0 = time.perf_counter()
k = ce.get_kernel(robot, "casimir")
dt = time.perf_counter() - t0
assert k.source == "disk", k.source
print(dt)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=5)
    args = ap.parse_args()
    print(f"Machine: {machine()}\n")
    root = str(Path(__file__).resolve().parent.parent)
    cold = tempfile.mkdtemp(prefix="hydropin-cold-cache-")
    os.environ["HYDROPIN_CACHE_DIR"] = cold   # cold cache: every kernel compiles here once
    print("| robot | nq | m | nx | RHS instr. | compile (cold) [s] | cache hit [ms] | RK4 1 s [ms] | per step [µs] "
          "| per RHS [µs] | RK45 1 s [ms] | RK45 steps | RK45 RHS |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in ROBOTS:
        try:
            robot = hp.load_robot(name)
        except hp.HydropinError as exc:
            print(f"| {name} | skipped: {exc} |")
            continue
        t0 = time.perf_counter()
        k = ce.get_kernel(robot, "casimir")
        compile_s = time.perf_counter() - t0
        assert k.source == "built"
        n_instr = k.function().n_instructions()
        env = dict(os.environ, HYDROPIN_CACHE_DIR=cold)
        hits = [float(subprocess.run([sys.executable, "-c", HIT.format(root=root, name=name)], env=env,
                                     capture_output=True, text=True, check=True).stdout) for _ in range(3)]
        x0 = robot.rest_state(strict=False)
        y0 = initial_vector(robot, x0, "casimir")
        inp = hp.inputs.sine(AMPLITUDE[name], 5.0)
        te = np.linspace(0.0, 1.0, 11)

        def rk4(robot=robot, y0=y0, inp=inp, te=te):
            return simulate_compiled(robot, y0, duration=1.0, inputs=inp, representation="casimir", method="RK4",
                                        dt=1e-5, t_eval=te).stats

        def rk45(robot=robot, y0=y0, inp=inp, te=te):
            return simulate_compiled(robot, y0, duration=1.0, inputs=inp, representation="casimir", method="RK45",
                                        rtol=1e-8, t_eval=te).stats

        w4s = [rk4()["wall_time"] for _ in range(args.trials)]
        st45 = [rk45() for _ in range(args.trials)]
        w4 = float(np.median(w4s))
        w45 = float(np.median([s["wall_time"] for s in st45]))
        print(f"| {name} | {robot.nq} | {robot.m} | {robot.nx} | {n_instr} | {compile_s:.2f} | "
              f"{1e3 * np.median(hits):.1f} | "
              f"{w4 * 1e3:.3g} | {w4 / 1e5 * 1e6:.3g} | {w4 / 4e5 * 1e6:.3g} | {w45 * 1e3:.3g} | {st45[-1]['steps']} | "
              f"{st45[-1]['rhs_count']} |", flush=True)
    print(f"\n(cold cache {cold}; cache hit = get_kernel in a fresh process, median of 3; "
          f"walls = median of {args.trials}, "
          "integration loop only)")


if __name__ == "__main__":
    main()
