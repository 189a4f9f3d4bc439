"""Replay recording: HTML size and recording time (issue 5 limits: 2-DOF, 2 s, 30 fps -> <= 1.5 MB, <= 1 s).

Measures, for each robot, the size of the written file, the warm recording time (median of
``--repeat`` calls of ``hp.viz.record`` in this process: frames, kinematics, scene, HTML) and the
cold time of a fresh process that imports hydropin + meshcat and records once (what
``hydropin replay --html`` costs beyond loading the trajectory). The trajectory is the synthetic
one of :func:`hydropin.viz.testing.synthetic_trajectory` (2 s, 401 samples), so no simulation time
is included.

Usage: python benchmarks/bench_viz.py [--robots paper_2dof,ur5] [--repeat 5] [--check]
``--check`` exits with status 1 if paper_2dof breaks a limit.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import hydropin as hp
from hydropin.viz.testing import synthetic_trajectory

LIMIT_BYTES = 1.5e6
LIMIT_SECONDS = 1.0

COLD = """
import time; t0 = time.perf_counter()
import hydropin as hp
from hydropin.viz.testing import synthetic_trajectory
robot = hp.load_robot({name!r}); traj = synthetic_trajectory(robot)
t1 = time.perf_counter()
hp.viz.record(robot, traj, {out!r}, fps=30)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="paper_2dof,arm_1dof,excavator_3dof,hyq,ur5")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    ok = True
    print(f"{'robot':16s} {'size MB':>8s} {'warm s':>8s} {'cold rec s':>10s} {'cold import+load s':>18s}")
    with tempfile.TemporaryDirectory() as d:
        for name in args.robots.split(","):
            try:
                robot = hp.load_robot(name)
            except hp.HydropinError as exc:
                print(f"{name:16s} skipped: {exc}")
                continue
            traj = synthetic_trajectory(robot, duration=2.0, amplitude=0.1)
            out = Path(d) / f"{name}.html"
            hp.viz.record(robot, traj, out, fps=30)  # first call pays meshcat's import
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                hp.viz.record(robot, traj, out, fps=30)
                times.append(time.perf_counter() - t0)
            warm = statistics.median(times)
            size = out.stat().st_size
            res = subprocess.run([sys.executable, "-c", COLD.format(name=name, out=str(out))],
                                 capture_output=True, text=True, check=True)
            cold_load, cold_rec = map(float, res.stdout.split())
            print(f"{name:16s} {size / 1e6:8.3f} {warm:8.3f} {cold_rec:10.3f} {cold_load:18.3f}")
            if name == "paper_2dof":
                ok = size <= LIMIT_BYTES and warm <= LIMIT_SECONDS and cold_rec <= LIMIT_SECONDS
    print(f"limits for paper_2dof: size <= {LIMIT_BYTES / 1e6} MB, recording <= {LIMIT_SECONDS} s:",
          "met" if ok else "NOT MET")
    return 0 if (ok or not args.check) else 1


if __name__ == "__main__":
    sys.exit(main())
