"""A full-opening slam into the end stops: steps and wall time per method and valve regularisation.

paper_2dof, 1 s, every spool commanded to 1 m (``hp.inputs.step(1.0)``, far past full opening), from
the rest state, compiled engine, rtol 1e-6. At about 0.28 s both pistons reach their extension stops
and rest there with the valve open. The chamber pressure then goes to the supply pressure and the
drop across the metering edge to zero, where the exact square-root orifice is infinitely stiff
(docs/circuits.md §3). One trial per row: the slowest row takes seconds.

Usage::

    python benchmarks/bench_end_stop_slam.py
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from _common import machine

import hydropin as hp

ROWS = (("RK45", 0.0), ("RK45", 1e4), ("ROS23", 1e4), ("ROS23", 1e5))


def main() -> None:
    paper = hp.load_robot("paper_2dof")
    print(f"Machine: {machine()}\n")
    print("| method | valve_regularization [Pa] | steps | RHS | wall [s] | final x [mm] | stop force [kN] |")
    print("|---|---:|---:|---:|---:|---|---|")
    for method, reg in ROWS:
        robot = paper.with_fluid(valve_regularization=reg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")   # the end-stop warning is the point of the run
            hp.simulate(robot, robot.rest_state(), 0.01, hp.inputs.step(1.0), engine="compiled", method=method)
            start = time.perf_counter()
            tr = hp.simulate(robot, robot.rest_state(), 1.0, hp.inputs.step(1.0), engine="compiled",
                             method=method, rtol=1e-6, max_wall_time=120.0)
            wall = time.perf_counter() - start
        x = np.round(tr.x[-1] * 1e3, 4).tolist()
        force = np.round(tr.end_stop_force[-1] * 1e-3, 3).tolist()
        print(f"| {method} | {reg:g} | {tr.stats['steps']} | {tr.stats['rhs_count']} | {wall:.3g} | {x} | {force} |")


if __name__ == "__main__":
    main()
