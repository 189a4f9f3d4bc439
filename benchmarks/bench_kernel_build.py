"""Cold kernel build per bundled robot and method: a new robot's first compiled call.

Every build runs in a fresh Python process with ``$HYDROPIN_CACHE_DIR`` set to a new temporary folder
(removed afterwards), so nothing is found in memory or on disk: the time is the robot's expression
graph, the generated C and gcc. The explicit methods (RK4, ABM4, RK23, RK45) share one kernel; the
Rosenbrock method (ROS23) needs a second kernel with the exact Jacobian; ``RK4 lanes`` is the kernel of
``hp.Simulator(robot, n_envs=N)`` with N ≥ 8 (RK4 periods of many environments in vector lanes, the vectorised
gymnasium environments' kernel). ``+ controller`` puts the
robot under a joint-space position PI controller on every joint a cylinder spans (its integrator
states enlarge the state and the Jacobian). Reported: wall time of ``get_kernel`` (what the first
``hp.simulate`` call waits for), the CPU time of the compiler processes (all units, every core), and
the generated instructions of the RHS and of its Jacobian.

Usage::

    python benchmarks/bench_kernel_build.py [--robots hyq_floating paper_2dof] [--controller hyq_floating]
        [--methods RK45 ROS23] [--source PATH]

``--source`` imports hydropin from another checkout (e.g. an older commit unpacked with ``git archive``),
to compare builds before and after a change on the same machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import machine

ROBOTS = ("arm_1dof", "paper_2dof", "excavator_3dof", "ur5", "panda_3cyl", "hyq", "hyq_floating")
METHODS = {"RK45": (False, False), "ROS23": (True, False), "RK4 lanes": (False, True)}   # -> (Jacobian, lanes)

_CHILD = r"""
import json, os, resource, sys, time
sys.path.insert(0, sys.argv[4])
import casadi as ca
import hydropin as hp
from hydropin.engines.compiled import engine as ce
from hydropin.engines.compiled.rhs import build_rhs_function
name, jac, ctrl, lanes = sys.argv[1], sys.argv[2] == "1", sys.argv[3] == "1", sys.argv[5] == "1"
robot = hp.load_robot(name)
if ctrl:
    from hydropin.physics.plant.control import spanned_joints
    n = len(spanned_joints(robot))
    robot = robot.with_controller(hp.control.position(hp.targets.constant([0.0] * n), kp=20.0, ki=5.0))
t0 = time.perf_counter()
kernel = ce.get_kernel(robot, "pressure", with_jacobian=jac, **({"lanes": True} if lanes else {}))
wall = time.perf_counter() - t0
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
assert kernel.source == "built", kernel.source
f = build_rhs_function(robot, "pressure")
j = build_rhs_function(robot, "pressure", outputs="jacobian")   # the Jacobian the kernel compiles
if j.n_out() != 3:   # a checkout before it (--source), whose build_rhs_function returns the RHS: casadi's derivatives
    xs, us, ps = f.sx_in()
    dx = f(xs, us, ps)
    j = ca.Function("j", [xs, us, ps], [ca.jacobian(dx, xs), ca.jacobian(dx, us)])
print(json.dumps({"wall": wall, "cc_cpu": ru.ru_utime + ru.ru_stime, "nx": robot.nx,
                  "rhs": f.n_instructions(), "jac": j.n_instructions()}))
"""


def cold_build(robot: str, with_jacobian: bool, controller: bool, source: str | None = None,
               lanes: bool = False) -> dict:
    """One cold build in a fresh process and a fresh cache folder; its measurements."""
    folder = tempfile.mkdtemp(prefix="hydropin-bench-build-")
    try:
        env = dict(os.environ, HYDROPIN_CACHE_DIR=folder)
        root = source or str(Path(__file__).resolve().parent.parent)
        out = subprocess.run([sys.executable, "-c", _CHILD, robot, str(int(with_jacobian)), str(int(controller)),
                              root, str(int(lanes))], env=env, capture_output=True, text=True, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="*", default=list(ROBOTS))
    ap.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--controller", nargs="*", default=["hyq_floating"],
                    help="robots also built under a position controller")
    ap.add_argument("--source", default=None, help="folder holding the hydropin package to import")
    args = ap.parse_args()
    print(machine())
    if args.source:
        print(f"hydropin imported from {args.source}")
    print(f"load average before: {os.getloadavg()[0]:.1f} (1 min), {os.cpu_count()} CPUs\n")
    print("| robot | nx | method | RHS instr. | Jacobian instr. | cold build [s] | compiler CPU [s] |")
    print("|---|---:|---|---:|---:|---:|---:|")
    cases = [(r, False) for r in args.robots] + [(r, True) for r in args.controller]
    for robot, ctrl in cases:
        for method in args.methods:
            jac, lanes = METHODS[method]
            m = cold_build(robot, jac, ctrl, args.source, lanes)
            label = robot + (" + controller" if ctrl else "")
            print(f"| {label} | {m['nx']} | {method} | {m['rhs']} | {m['jac'] if jac else '-'} | {m['wall']:.2f} | "
                  f"{m['cc_cpu']:.2f} |", flush=True)
    print(f"\nload average after: {os.getloadavg()[0]:.1f} (1 min)")


if __name__ == "__main__":
    main()
