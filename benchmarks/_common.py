"""Shared helpers of the benchmarks: machine description, medians, tight references, errors.

Every benchmark is a command that prints a markdown table (run from the repository root, e.g.
``python benchmarks/bench_tables.py``). Wall times are medians over trials, measured in-process
with ``time.perf_counter``; ratios come from the same run.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without install

import hydropin as hp


def machine() -> str:
    """One line describing the machine and the versions used."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import casadi
    import pinocchio
    import scipy

    gcc = "none"
    try:
        import subprocess

        gcc = subprocess.run(["gcc", "-dumpfullversion"], capture_output=True, text=True).stdout.strip() or "?"
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} logical CPUs, Python {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}, pin {pinocchio.__version__}, casadi {casadi.__version__}, gcc {gcc}")


def median_time(fn, trials: int = 5):
    """(median wall seconds, last result) of ``fn()`` over ``trials`` runs."""
    times, out = [], None
    for _ in range(trials):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def sine_input(frequency: float) -> "hp.inputs.Sine":
    """The paper's inputs: u = 0.001 sin(2π f t) on both cylinders."""
    return hp.inputs.sine(1e-3, frequency)


def tight_reference(robot, inputs, duration: float, t_eval: np.ndarray) -> np.ndarray:
    """States (N, nx) in the pressure form from the compiled RK45 at rtol 1e-12 (validated by the
    benchmarks against the reference engine's DOP853)."""
    x0 = robot.rest_state()
    traj = hp.simulate(robot, x0, duration=duration, inputs=inputs, representation="pressure", method="RK45",
                       rtol=1e-12, t_eval=t_eval, engine="compiled")
    return traj.states


def errors(robot, t_eval, states, representation: str, ref_pressure_states) -> tuple[float, float]:
    """(err_q [rad], err_p [relative to supply pressure]) against a pressure-form reference."""
    from hydropin.physics.representations import get_representation

    nq, n, m = robot.nq, robot.nq + robot.nv, robot.m
    err_q = float(np.max(np.abs(states[:, :nq] - ref_pressure_states[:, :nq])))
    if representation == "casimir-area":  # the paper's Casimir offset ln(V/A)
        rep = get_representation("casimir", robot, reference="area")
    else:
        rep = get_representation(representation, robot)
    ps = robot.fluid.supply_pressure
    worst = 0.0
    for k in range(0, len(t_eval), max(1, len(t_eval) // 50)):
        x = states[k]
        pc, ph = rep.pressures_from_state(robot, x[:nq], x[n:n + m], x[n + m:])
        worst = max(worst, np.max(np.abs(pc - ref_pressure_states[k, n:n + m])),
                    np.max(np.abs(ph - ref_pressure_states[k, n + m:])))
    return err_q, worst / ps


def fmt(x: float, digits: int = 3) -> str:
    if x == 0 or not np.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"
